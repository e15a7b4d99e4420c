#!/bin/bash
# CPU that `rop record` (real time) or `rop top` costs next to a publisher of five services
# at 100 Hz for 10 s (README, Performance).
#   bash tests/tools/live_cost.sh ROP_BINARY record|top
# Prints the tool's CPU, the publisher's CPU and, for record, the samples and losses.
set -euo pipefail
rop=$1
what=${2:-record}
run=live$$
out=$(mktemp -d)
trap '"$rop" clean --run "$run" >/dev/null 2>&1 || true; rm -rf "$out"' EXIT
topics=(--topic rop/t/a=ExtMan0 --topic rop/t/b=ExtMan1 --topic rop/t/c=SensorState
  --topic rop/t/d=ActuatorCmd --topic rop/t/e=ClockTick)
case $what in
  record)
    "$rop" record --run "$run" --out "$out/f.mcap" --summary "$out/s.json" --duration-s 12 \
      >/dev/null 2>"$out/tool.err" &
    tool=$!
    sleep 0.3
    /usr/bin/time -f "%U %S" -o "$out/pub.time" "$rop" record-fixture publish --run "$run" \
      "${topics[@]}" --count 1000 --rate-hz 100 --wait-subscribers 1 >/dev/null 2>"$out/pub.err"
    wait "$tool"
    ;;
  top)
    /usr/bin/time -f "%U %S" -o "$out/pub.time" "$rop" record-fixture publish --run "$run" \
      "${topics[@]}" --count 1100 --rate-hz 100 --wait-subscribers 1 >/dev/null 2>"$out/pub.err" &
    pub=$!
    /usr/bin/time -f "%U %S" -o "$out/tool.time" "$rop" top --run "$run" --once --json \
      --interval-s 10 >"$out/top.json" 2>"$out/tool.err"
    wait "$pub"
    ;;
  *) echo "usage: $0 ROP_BINARY record|top" >&2; exit 2 ;;
esac
python3 - "$out" "$what" <<'PY'
import json, sys
d, what = sys.argv[1], sys.argv[2]
pu, ps = open(d + "/pub.time").read().split()
if what == "record":
    s = json.load(open(d + "/s.json"))
    tool = s["cpu"]["user_s"] + s["cpu"]["system_s"]
    extra = "messages %d lost %d woken_by %s" % (s["messages"], s["lost"], s["woken_by"])
else:
    tu, ts = open(d + "/tool.time").read().split()
    tool = float(tu) + float(ts)
    extra = ""
print("%s cpu %.3f s, publisher cpu %.3f s %s" % (what, tool, float(pu) + float(ps), extra))
PY
