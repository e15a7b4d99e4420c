#!/usr/bin/env bash
# Runs every bench of docs/performance.md on this checkout's release build, writes each
# run's JSON with its provenance to docs/bench/<name>.json, and re-renders the page.
#
#   bash docs/bench/run.sh            # all benches (a few minutes on 2 cores)
#   bash docs/bench/run.sh bus record # only these
#
# Each file: {"name", "command", "commit", "dirty_files", "utc", "machine": {"nproc",
# "cpu", "kernel"}, "load_average_before", "output": <the bench's JSON>}; dirty_files are
# the files that differed from the commit when the bench ran (docs/bench/ not counted).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
cargo build --release --quiet
rop=./target/release/rop

declare -A commands=(
    [bus]="$rop bench bus --json --rounds 3"
    [bus-bridge]="$rop bench bus --json --rounds 3 --transport typed --transport zenoh --transport bridge --mode event"
    [lockstep]="$rop bench lockstep --json"
    [record]="$rop bench record --rounds 5 --json"
)
order=(bus bus-bridge lockstep record)
if [ $# -gt 0 ]; then order=("$@"); fi

for name in "${order[@]}"; do
    cmd="${commands[$name]:-}"
    if [ -z "$cmd" ]; then
        echo "run.sh: unknown bench $name (one of: ${!commands[*]})" >&2
        exit 2
    fi
    echo "run.sh: $cmd" >&2
    load="$(cut -d' ' -f1-3 /proc/loadavg)"
    utc="$(date -u +%Y-%m-%dT%H:%M:%SZ)"
    out="$(mktemp)"
    $cmd >"$out"
    python3 - "$name" "${cmd#./target/release/}" "$utc" "$load" "$out" \
        "docs/bench/$name.json" <<'PY'
import json, os, subprocess, sys

name, command, utc, load, out, dest = sys.argv[1:]
def git(*a):
    return subprocess.run(["git", *a], capture_output=True, text=True, check=True).stdout
cpu = next(
    (l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
    "unknown",
)
run = {
    "name": name,
    "command": command,
    "commit": git("rev-parse", "HEAD").strip(),
    "dirty_files": sorted(
        l[3:] for l in git("status", "--porcelain").splitlines()
        if not l[3:].startswith("docs/bench/")
    ),
    "utc": utc,
    "machine": {"nproc": os.cpu_count(), "cpu": cpu, "kernel": os.uname().release},
    "load_average_before": load,
    "output": json.load(open(out)),
}
with open(dest, "w") as f:
    json.dump(run, f, indent=1)
    f.write("\n")
PY
    rm -f "$out"
done
python3 docs/bench/render.py
echo "run.sh: wrote docs/performance.md" >&2
