#!/usr/bin/env python3
"""Checks a rop recording with the reference `mcap` Python package (pip install mcap).

Usage: python3 tests/tools/mcap_check.py FILE.mcap [--expect CHANNEL=COUNT ...]
Reads the summary and every message, checks schemas/encodings, parses every JSON message,
and prints one line per channel: topic, schema, count. Exit 1 on any mismatch.
"""
import json
import sys

from mcap.reader import make_reader


def main() -> int:
    args = sys.argv[1:]
    if not args:
        print(__doc__)
        return 2
    path, expect = args[0], {}
    for a in args[1:]:
        if a == "--expect":
            continue
        k, v = a.rsplit("=", 1)
        expect[k] = int(v)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        header = reader.get_header()
        assert header.profile == "rop", header.profile
        counts = {}
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema", schema.encoding
            assert channel.message_encoding == "json", channel.message_encoding
            assert schema.name == channel.metadata["rop.type"]
            doc = json.loads(message.data)
            assert message.log_time == doc["header"]["time_ns"]
            assert message.sequence == doc["header"]["seq"] & 0xFFFFFFFF
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        stats = summary.statistics if summary else None
        for cid, ch in sorted((summary.channels if summary else {}).items()):
            n = counts.get(ch.topic, 0)
            print(f"{ch.topic} {summary.schemas[ch.schema_id].name} {n}")
            if stats is not None:
                assert stats.channel_message_counts.get(cid, 0) == n, ch.topic
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        if "rop.summary" in meta:
            print(f"sha256 {meta['rop.summary']['sha256']} lost {meta['rop.summary']['lost']}")
    bad = {k: (v, counts.get(k, 0)) for k, v in expect.items() if counts.get(k, 0) != v}
    if bad:
        print(f"count mismatch (expected, found): {bad}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
