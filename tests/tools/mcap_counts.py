#!/usr/bin/env python3
"""Compares what an MCAP tool read from a recording's summary (`pymcap-cli info-json`)
with what the recorder says it wrote (`record.json`): the same channels, each with the
same message count, and the same total. Exits 1 naming every difference."""
import json
import sys


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: mcap_counts.py INFO.json RECORD.json", file=sys.stderr)
        return 2
    info = json.load(open(sys.argv[1]))
    rec = json.load(open(sys.argv[2]))
    got = {c["topic"]: c["message_count"] for c in info["channels"]}
    want = {name: c["messages"] for name, c in rec["channels"].items()}
    bad = []
    for name in sorted(set(got) | set(want)):
        if got.get(name) != want.get(name):
            bad.append(f"{name}: file summary {got.get(name)}, recorder {want.get(name)}")
    total = info["statistics"]["message_count"]
    if total != rec["messages"]:
        bad.append(f"total: file summary {total}, recorder {rec['messages']}")
    for b in bad:
        print(f"mcap_counts: {b}", file=sys.stderr)
    if bad:
        return 1
    print(f"mcap_counts: {len(got)} channels, {total} messages: the file's summary and the recorder agree")
    return 0


if __name__ == "__main__":
    sys.exit(main())
