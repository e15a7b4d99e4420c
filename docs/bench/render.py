#!/usr/bin/env python3
"""Renders docs/performance.md from the bench runs committed under docs/bench/.

Each docs/bench/<name>.json is one `rop bench ... --json` run wrapped by docs/bench/run.sh
with its provenance: the command, the commit, the machine and the UTC time. This script
turns them into the page's tables; the method of each bench is written here, beside the
code that renders its table.

    python3 docs/bench/render.py          # overwrite docs/performance.md
    python3 docs/bench/render.py --check  # exit 1 if docs/performance.md is not what
                                          # the JSON files render to

Exit status 2 when a JSON file cannot be rendered (malformed, or a bench with no renderer).

Python 3.11 standard library only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
PAGE = BENCH_DIR.parent / "performance.md"

# The benches the page shows, in order: file stem, title, method (Markdown).
BENCHES = [
    (
        "bus",
        "Bus latency: typed layer, raw iceoryx2, UDP (`rop bench bus`)",
        """\
One-way latency between two processes: the measuring process sends a probe and waits
for the echo process to send it back; one-way is half the round trip, after a warm-up
of a tenth of the samples. Compared: rop's typed layer (`bus::Publisher` /
`Subscriber`: header, sequence accounting, notifier), iceoryx2 used directly with the
same payload, and the wire frame over a UDP socket on loopback; each with both waiting
modes, `event` (sleep until notified) and `poll` (spin), and two payloads, `ExtMan1`
(a per-tick vehicle state) and a full `PlannedSegment`. Every round measures every case
once, in the same order, so compared cases run side by side under the same load; a
figure is the median over the rounds, and a ratio is taken within each round, then the
median over the rounds. The floor is the same hop with both ends in one thread
(`in_process_hop_ns`: no second core, no wake-up), the software cost alone: a
cross-process latency cannot be below it. Event-mode figures depend on the machine's
state: an idle VM wakes a sleeping process more slowly than a busy one (the typed
`ExtMan1` p50 has been seen at 23.5 µs idle and 6.0 µs with builds on both cores).""",
    ),
    (
        "bus-bridge",
        "Latency through two bridges (`rop bench bus --transport bridge`)",
        """\
The same ping-pong, event mode only, with the echo in a second run and a `rop bridge`
for each run, linked by Zenoh over TCP on loopback (`--insecure`: the bench measures
rop's path, not the cipher): ping → bridge → Zenoh → bridge → echo, and back, rop's
typed layer at both ends. Measured in the same rounds: plain Zenoh between two processes
without rop (`zenoh`: the payload's bytes put on a key, publishers declared as the bridge
declares a non-command service's) and rop's typed layer between two processes (`typed`).
The bridge path is three hops each way (publisher → bridge, Zenoh, bridge → subscriber),
so its baseline is plain Zenoh plus two typed hops; `bridge_over_zenoh_plus_two_hops` is
that ratio, taken per round. The bridge also encodes and decodes CDR, checks every
sample and numbers it per source.""",
    ),
    (
        "lockstep",
        "Lockstep throughput (`rop bench lockstep`)",
        """\
Ticks per second of the lockstep protocol alone: the clock master and idle participant
processes (they acknowledge every tick and do no work), for each wait mode: `hybrid`
(the default: polls 50 µs with `sched_yield`, then sleeps on the event), `event` (only
sleeps) and `poll` (only spins). Each mode is one run of the given number of ticks after
a warm-up of a tenth of them.""",
    ),
    (
        "record",
        "What recording costs a lockstep run (`rop bench record`)",
        """\
The built-in flight demonstration (plant at 1 kHz, 100 Hz ticks, 283 s simulated) run
by `rop run` as child processes: without recording (`--no-record`, the baseline), with
the default recording (ROS 2 CDR, uncompressed chunks) and with each extra variant, every
variant once per round, the order rotating from round to round. Wall time is the
launcher's (process start to last exit), split into start-up (until every participant
joined) and ticking; CPU is the sum over every process of the run. The ratio is taken per
round, to that round's `--no-record` run; the table gives its median and quartiles. A
`--no-record` run alone moves from run to run (its min to max), by ±15 % on a quiet VM
and far more on a loaded one, so a ratio means something only against the baseline of
the same rounds.""",
    ),
]

# Not `rop bench` output: criterion and example figures of the two libraries, as text.
LIBRARIES = """\
## Library benchmarks

Not generated: criterion medians (`cargo bench -p rop-planner --bench solve`,
`cargo bench -p rop-planner --bench extended`) and the plant's example, measured on the
same shared VM under load (criterion medians moved by ±30 % between runs there).

| case | median |
|---|---|
| planner, single hill, pseudo 3-D: LTP K = 0 / K = 1 / simplified K = 0.5 | 0.21 / 0.30 / 0.63 ms |
| planner, DEM (`dem_jacksboro_k1_ltp`) | 19 ms |
| planner, 3-D single hill / varying speed / two waypoints | 1.3 / 4.2 / 1.5 ms |
| planner, 2 / 3 / 4 vehicles pseudo 3-D, 2 vehicles 3-D | 367 / 327 / 487 ms, 485 ms |
| plant, one simulated hour at 1 kHz (`cargo run --release -p rop-sitl --example sim_hour`) | 1.78 to 1.84 s of one core |

`planner/README.md` has the planner's table next to the report's Table 4.1, with
instruction counts (`valgrind --tool=callgrind`), which do not depend on the load.
`cargo bench -p rop-record --bench record_write` measures the recorder's encoding,
writing and hashing per sample (about 0.56 µs).
"""

HEADER = """\
# Performance

<!-- Generated by docs/bench/render.py from docs/bench/*.json: do not edit by hand. -->

What rop's benches measure, how, and the current figures. Every table below is rendered
by `python3 docs/bench/render.py` from the JSON output of one `rop bench ... --json` run
committed under `docs/bench/`, with the commit and the machine it ran on;
`bash docs/bench/run.sh` measures them all again (a few minutes) and re-renders this page;
each bench's own command is under its table (`rop` is `./target/release/rop` after
`cargo build --release`). `python3 docs/bench/render.py --check` fails when this page is
not what the JSON renders to.

The figures come from a shared 2-core VM on which other builds and tests ran at the same
time: they are what was seen there, not guarantees, and they move from run to run; each
table says how loaded the machine was when it was measured. Only cases measured side by
side (in the same rounds of one run) are compared.
Why some paths were chosen over others, with the figures that decided it, is in
[decisions.md](decisions.md).
"""


class BenchError(Exception):
    """A bench file that cannot be rendered."""


def us(ns: float | None) -> str:
    """Nanoseconds as microseconds (milliseconds from 1 ms on), 3 significant digits."""
    if ns is None or (isinstance(ns, float) and math.isnan(ns)):
        return "—"
    v = ns / 1000.0
    if v >= 1000:
        return f"{v / 1000:.2f} ms"
    if v >= 100:
        return f"{v:.0f} µs"
    if v >= 10:
        return f"{v:.1f} µs"
    return f"{v:.2f} µs"


def ratio(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.2f}"


def seconds(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.{digits}f} s"


def thousands(x: float) -> str:
    return f"{round(x):,}"


def need(d: dict, key: str, where: str):
    if not isinstance(d, dict) or key not in d:
        raise BenchError(f"{where}: no {key!r}")
    return d[key]


def provenance(run: dict, where: str) -> str:
    m = need(run, "machine", where)
    commit = need(run, "commit", where)
    dirty = run.get("dirty_files") or []
    dirty_text = (
        f" (uncommitted changes to {', '.join(f'`{f}`' for f in dirty)})" if dirty else ""
    )
    nproc = need(m, "nproc", where)
    load = run.get("load_average_before")
    text = (
        f"Measured at commit `{commit[:12]}`{dirty_text} on {nproc} × "
        f"{need(m, 'cpu', where)}, Linux {need(m, 'kernel', where)}, "
        f"{need(run, 'utc', where)}"
    )
    if load:
        text += f"; load average {load} before the run"
        try:
            busy = float(load.split()[0]) > nproc
        except (ValueError, IndexError):
            busy = False
        if busy:
            text += (
                f". **The machine was oversubscribed** (more runnable tasks than its {nproc} "
                "cores): these figures show that contention as much as rop"
            )
    return f"{text}.\nReproduce: `{need(run, 'command', where)}`"


PAYLOADS = {"extman1": "`ExtMan1`", "segment": "`PlannedSegment`"}
TRANSPORTS = {
    "typed": "rop typed",
    "raw": "raw iceoryx2",
    "udp": "UDP loopback",
    "zenoh": "plain Zenoh",
    "bridge": "through two bridges",
}
MODES = {"event": "event", "poll": "polling"}


def payloads_of(out: dict) -> list[str]:
    return [k for k in PAYLOADS if k in out]


def render_bus(out: dict, where: str) -> str:
    lines = []
    pls = payloads_of(out)
    if not pls:
        raise BenchError(f"{where}: no payload")
    transports = [t for t in TRANSPORTS if t in out[pls[0]] and t != "bridge"]
    modes = [m for m in MODES if m in out[pls[0]][transports[0]]]
    head = ["payload", "mode"] + [TRANSPORTS[t] for t in transports]
    lines.append(
        f"One-way latency, p50 (p99), median over {need(out, 'rounds', where)} rounds:"
    )
    lines.append("")
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for p in pls:
        for m in modes:
            cells = [f"{PAYLOADS[p]} ({out[p]['payload_bytes']:,} B)", MODES[m]]
            for t in transports:
                c = out[p][t][m]
                cells.append(f"{us(c['p50_ns'])} ({us(c['p99_ns'])})")
            lines.append("| " + " | ".join(cells) + " |")
    r = out.get("ratios", {})
    lines.append("")
    lines.append("Ratios of p50, per round, median over the rounds:")
    lines.append("")
    lines.append("| payload | mode | typed / raw | UDP / typed |")
    lines.append("|---|---|---|---|")
    for p in pls:
        for m in modes:
            lines.append(
                f"| {PAYLOADS[p]} | {MODES[m]} | {ratio(r.get(f'{p}_{m}_typed_over_raw_p50'))} "
                f"| {ratio(r.get(f'{p}_{m}_udp_over_typed_p50'))} |"
            )
    floors = [(p, out[p].get("in_process_hop_ns")) for p in pls]
    if any(f for _, f in floors):
        lines.append("")
        lines.append("The floor, one hop in one thread (`in_process_hop_ns`):")
        lines.append("")
        lines.append("| payload | rop typed | raw iceoryx2 |")
        lines.append("|---|---|---|")
        for p, f in floors:
            f = f or {}
            lines.append(f"| {PAYLOADS[p]} | {us(f.get('typed'))} | {us(f.get('raw'))} |")
    return "\n".join(lines)


def render_bus_bridge(out: dict, where: str) -> str:
    pls = payloads_of(out)
    if not pls:
        raise BenchError(f"{where}: no payload")
    transports = [t for t in TRANSPORTS if t in out[pls[0]]]
    if "bridge" not in transports:
        raise BenchError(f"{where}: no bridge transport")
    r = out.get("ratios", {})
    head = ["payload"] + [TRANSPORTS[t] for t in transports] + [
        "bridges / (Zenoh + 2 typed hops)"
    ]
    lines = [
        f"One-way latency in event mode, p50 (p99), median over "
        f"{need(out, 'rounds', where)} rounds; the last column is the ratio per round:",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for p in pls:
        cells = [f"{PAYLOADS[p]} ({out[p]['payload_bytes']:,} B)"]
        for t in transports:
            c = out[p][t]["event"]
            cells.append(f"{us(c['p50_ns'])} ({us(c['p99_ns'])})")
        cells.append(ratio(r.get(f"{p}_event_bridge_over_zenoh_plus_two_hops_p50")))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_lockstep(out: dict, where: str) -> str:
    modes = need(out, "modes", where)
    lines = [
        f"{need(out, 'participants', where)} idle participants:",
        "",
        "| wait mode | ticks/s | per tick | ticks measured |",
        "|---|---|---|---|",
    ]
    for name in ["hybrid", "event", "poll"]:
        if name in modes:
            m = modes[name]
            default = " (default)" if name == "hybrid" else ""
            lines.append(
                f"| `{name}`{default} | {thousands(m['ticks_per_s'])} | "
                f"{m['tick_us']:.1f} µs | {thousands(m['ticks'])} |"
            )
    return "\n".join(lines)


def variant_label(v: dict) -> str:
    name = v["name"]
    if name == "no-record":
        return "`--no-record` (baseline)"
    if name == "record":
        return "recording (default)"
    args = " ".join(v.get("args") or [])
    bin_ = f" with `{v['bin']}`" if v.get("bin") else ""
    return f"{name}: `{args}`{bin_}" if args else f"{name}{bin_}"


def render_record(out: dict, where: str) -> str:
    variants = need(out, "variants", where)
    msgs = next((v["messages_recorded"] for v in variants if v.get("messages_recorded")), None)
    lines = [
        f"Scenario: {need(out, 'scenario', where)}; {need(out, 'rounds', where)} rounds"
        + (f"; {msgs:,} samples recorded per run" if msgs else "")
        + ". Medians over the rounds:",
        "",
        "| variant | wall (min to max) | start-up | ticking | CPU, all processes "
        "| recorder CPU | ratio to `--no-record` (q1 to q3) |",
        "|---|---|---|---|---|---|---|",
    ]
    for v in variants:
        w = v["wall_s"]
        rt = v["ratio_to_no_record"]
        ratio_text = (
            "1"
            if v["name"] == "no-record"
            else f"x{rt['median']:.2f} ({rt['q1']:.2f} to {rt['q3']:.2f})"
        )
        lines.append(
            f"| {variant_label(v)} | {w['median']:.2f} s ({w['min']:.2f} to {w['max']:.2f}) "
            f"| {seconds(v.get('startup_s_median'))} | {seconds(v.get('ticking_s_median'), 2)} "
            f"| {seconds(v.get('cpu_s_median'), 2)} "
            f"| {seconds(v.get('recorder_cpu_s_median'), 2) if v.get('recorder_cpu_s_median') is not None else '—'} "
            f"| {ratio_text} |"
        )
    return "\n".join(lines)


RENDERERS = {
    "bus": render_bus,
    "bus-bridge": render_bus_bridge,
    "lockstep": render_lockstep,
    "record": render_record,
}


def render(bench_dir: Path) -> str:
    known = {stem for stem, _, _ in BENCHES}
    unknown = sorted(p.name for p in bench_dir.glob("*.json") if p.stem not in known)
    if unknown:
        raise BenchError(f"{bench_dir}: no renderer for {', '.join(unknown)}")
    parts = [HEADER]
    for stem, title, method in BENCHES:
        path = bench_dir / f"{stem}.json"
        parts.append(f"## {title}\n\n{method}\n")
        if not path.exists():
            parts.append(f"Not measured yet (no `docs/bench/{path.name}`).\n")
            continue
        where = f"docs/bench/{path.name}"
        try:
            run = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise BenchError(f"{where}: {e}") from e
        try:
            table = RENDERERS[stem](need(run, "output", where), where)
        except (KeyError, TypeError, IndexError) as e:
            raise BenchError(f"{where}: unexpected shape ({e!r})") from e
        parts.append(provenance(run, where) + "\n")
        parts.append(table + "\n")
    parts.append(LIBRARIES)
    return "\n".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--check",
        action="store_true",
        help="exit 1 if docs/performance.md differs from what the JSON renders to",
    )
    args = ap.parse_args()
    try:
        text = render(BENCH_DIR)
    except BenchError as e:
        print(f"render.py: {e}", file=sys.stderr)
        return 2
    if args.check:
        current = PAGE.read_text(encoding="utf-8") if PAGE.exists() else None
        if current != text:
            print(
                f"render.py: {PAGE.relative_to(BENCH_DIR.parent.parent)} is not what "
                "docs/bench/*.json render to; run `python3 docs/bench/render.py`",
                file=sys.stderr,
            )
            return 1
        return 0
    PAGE.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
