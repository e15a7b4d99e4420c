#!/bin/bash
# One `rop run --no-record` with tests/tools/burn.c beside it (README, Performance).
#   bash tests/tools/burn.sh ROP_BINARY [SLEEP_US BURST_US SLICE_US]
# Without burner arguments: the run alone. Prints the run's wall time and what burn burnt.
set -euo pipefail
rop=$1; shift
here=$(cd "$(dirname "$0")" && pwd)
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
if [ $# -eq 3 ]; then
  cc -O2 -o "$out/burn" "$here/burn.c"
  "$out/burn" "$@" 2>"$out/burn.txt" &
  b=$!
fi
s=$(date +%s%N)
"$rop" run --no-record --quiet --out "$out/run" >/dev/null
e=$(date +%s%N)
if [ $# -eq 3 ]; then kill -TERM "$b"; wait "$b" || true; fi
printf '%-14s wall %.3f s  %s\n' "${*:-alone}" "$(echo "($e - $s) / 1000000000" | bc -l)" "$(cat "$out/burn.txt" 2>/dev/null || true)"
