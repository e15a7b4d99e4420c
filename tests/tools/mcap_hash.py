#!/usr/bin/env python3
"""Recomputes a rop recording's `sha256` from its decoded messages, independently of the
recorder, by the rule rop-record documents (services/record/src/recorder.rs, "The hash"):
SHA-256 over every sample of the hashed channels in canonical order (time_ns, channel
name, source, seq), each as the channel name, one zero byte, the 32-byte header (seq, tick,
time_ns, source as little-endian u64), the payload's length as u64 and the payload: the
message's fields after the header in their C layout (declaration order, little endian, no
padding: every rop message is plain old data).

Usage: python3 tests/tools/mcap_hash.py FILE.mcap
Prints `sha256 <computed> recorded <recorder's>`; exit 1 when they differ. Channels whose
name starts with a `hash_exclude` prefix of the file's `rop.recording` metadata, and those
the recorder's summary marks as not hashed (appeared during a lockstep run), are left out.
Needs the `mcap` and `mcap-ros2-support` packages.
"""
import hashlib
import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

PRIM = {
    "float64": "d", "float32": "f", "uint64": "Q", "int64": "q", "uint32": "I",
    "int32": "i", "uint16": "H", "int16": "h", "uint8": "B", "int8": "b", "byte": "B",
    "char": "B",
}


def parse_schema(text):
    """ros2msg text -> {type name: [(field type, array length or None, field name)]}."""
    types, name, fields = {}, None, []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("====="):
            continue
        if line.startswith("MSG:"):
            if name is not None:
                types[name] = fields
            name, fields = line.split()[1], []
            continue
        ftype, fname = line.split()[:2]
        n = None
        if ftype.endswith("]"):
            ftype, dim = ftype[:-1].split("[")
            if not dim:
                raise ValueError(f"unbounded sequence {fname}: rop messages have none")
            n = int(dim)
        fields.append((ftype, n, fname))
    types[name] = fields
    return types


def pack(value, ftype, types, out):
    if ftype in PRIM:
        if isinstance(value, (bytes, bytearray)):
            out += bytes(value)
        else:
            out += struct.pack("<" + PRIM[ftype], value)
        return
    for t, n, f in types[ftype]:
        v = getattr(value, f)
        if n is None:
            pack(v, t, types, out)
        elif t in PRIM and isinstance(v, (bytes, bytearray)):
            assert len(v) == n, (f, len(v), n)
            out += bytes(v)
        else:
            assert len(v) == n, (f, len(v), n)
            for x in v:
                pack(x, t, types, out)


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        rec = meta["rop.recording"]
        excl = [p for p in rec.get("hash_exclude", "").split(",") if p]
        rsum = json.loads(meta["rop.summary"]["json"])
        not_hashed = {
            name for name, c in rsum.get("channels", {}).items() if not c.get("hashed", True)
        }
        layouts = {}
        for ch in summary.channels.values():
            if ch.message_encoding != "cdr":
                raise SystemExit(f"{ch.topic}: encoding {ch.message_encoding}; only cdr is rehashed")
            sc = summary.schemas[ch.schema_id]
            text = sc.data.decode()
            # The top type has no MSG: line: name it by the schema.
            layouts[ch.topic] = (parse_schema("MSG: " + sc.name + "\n" + text), sc.name,
                                 int(ch.metadata["rop.type_size"]))
        items = []
        for _, ch, _, m in reader.iter_decoded_messages():
            t = ch.topic
            if any(t.startswith(p) for p in excl) or t in not_hashed:
                continue
            types, top, size = layouts[t]
            h = m.header
            head = struct.pack("<QQQQ", h.seq, h.tick, h.time_ns, h.source)
            body = bytearray()
            for ft, n, fname in types[top]:
                if fname == "header":
                    continue
                v = getattr(m, fname)
                if n is None:
                    pack(v, ft, types, body)
                elif ft in PRIM and isinstance(v, (bytes, bytearray)):
                    body += bytes(v)
                else:
                    for x in v:
                        pack(x, ft, types, body)
            if len(body) != size:
                raise SystemExit(f"{t}: rebuilt {len(body)} payload bytes, the type has {size}")
            items.append(((h.time_ns, t.encode(), h.source, h.seq), t, head, bytes(body)))
    items.sort(key=lambda x: x[0])
    d = hashlib.sha256()
    for _, t, head, body in items:
        d.update(t.encode() + b"\0" + head + struct.pack("<Q", len(body)) + body)
    got, want = d.hexdigest(), meta["rop.summary"]["sha256"]
    print(f"sha256 {got} recorded {want} samples {len(items)}")
    return 0 if got == want else 1


if __name__ == "__main__":
    sys.exit(main())
