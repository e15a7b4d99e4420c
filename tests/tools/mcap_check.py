#!/usr/bin/env python3
"""Checks a rop recording with the reference `mcap` Python package and, for CDR channels,
the ROS 2 decoder `mcap-ros2-support` (pip install mcap mcap-ros2-support).

Usage: python3 tests/tools/mcap_check.py FILE.mcap [--expect CHANNEL=COUNT ...] [--dump OUT]
Reads the summary and every message, checks schemas/encodings, decodes every message by its
channel's message encoding (cdr: field by field from the ros2msg schema with mcap-ros2-support;
json: json.loads), checks the decoded header against the message's log time and sequence,
and prints one line per channel: topic, schema, count. With --dump, writes every decoded
message as a JSON line {"topic", "log_time", "message"} to OUT, every number as a string
(integers in decimal, floats as Python's repr, so they compare exactly). Exit 1 on any
mismatch.
"""
import json
import sys

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

ENCODINGS = {"cdr": "ros2msg", "json": "jsonschema"}


class JsonDecoderFactory(McapDecoderFactory):
    """Decodes rop's `--encoding json` channels."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json":
            return lambda data: json.loads(data)
        return None


def header_of(decoded, encoding):
    if encoding == "json":
        return decoded["header"]
    h = decoded.header
    return {"seq": h.seq, "tick": h.tick, "time_ns": h.time_ns, "source": h.source}


def plain(v):
    """A decoded value as JSON-able data, every number as a string."""
    if isinstance(v, bool):
        raise TypeError("rop messages hold no booleans")
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (bytes, bytearray)):
        return [str(b) for b in v]
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    if v is None:
        return "nan"
    raise TypeError(f"unexpected decoded value {v!r}")


def main() -> int:
    args = sys.argv[1:]
    if not args:
        print(__doc__)
        return 2
    path, expect, dump = args[0], {}, None
    rest = iter(args[1:])
    for a in rest:
        if a == "--expect":
            continue
        if a == "--dump":
            dump = open(next(rest), "w")
            continue
        k, v = a.rsplit("=", 1)
        expect[k] = int(v)
    with open(path, "rb") as f:
        reader = make_reader(
            f, decoder_factories=[Ros2DecoderFactory(), JsonDecoderFactory()]
        )
        summary = reader.get_summary()
        header = reader.get_header()
        assert header.profile == "rop", header.profile
        counts = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            enc = channel.message_encoding
            assert enc in ENCODINGS, enc
            assert schema.encoding == ENCODINGS[enc], (enc, schema.encoding)
            if enc == "json":
                assert schema.name == channel.metadata["rop.type"]
            else:
                short = channel.metadata["rop.type"].split(".")[1]
                assert schema.name == f"rop/msg/{short}", schema.name
            h = header_of(decoded, enc)
            assert message.log_time == h["time_ns"], (message.log_time, h)
            assert message.publish_time == h["time_ns"], (message.publish_time, h)
            assert message.sequence == h["seq"] & 0xFFFFFFFF, (message.sequence, h)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if dump is not None:
                if enc == "json":
                    body = dict(decoded["payload"], header=decoded["header"])
                else:
                    body = decoded
                line = {"topic": channel.topic, "log_time": str(message.log_time),
                        "message": plain(body)}
                dump.write(json.dumps(line) + "\n")
        stats = summary.statistics if summary else None
        for cid, ch in sorted((summary.channels if summary else {}).items()):
            n = counts.get(ch.topic, 0)
            print(f"{ch.topic} {summary.schemas[ch.schema_id].name} {n}")
            if stats is not None:
                assert stats.channel_message_counts.get(cid, 0) == n, ch.topic
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        if "rop.summary" in meta:
            print(f"sha256 {meta['rop.summary']['sha256']} lost {meta['rop.summary']['lost']}")
    if dump is not None:
        dump.close()
    bad = {k: (v, counts.get(k, 0)) for k, v in expect.items() if counts.get(k, 0) != v}
    if bad:
        print(f"count mismatch (expected, found): {bad}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
