"""An independent Zenoh client of rop's datalink (Python eclipse-zenoh, no rop code).

It connects to a bridge, asks the link for the schema of a service (the ROS 2 message
definition a bridge answers on rop/LINK/schema/X), subscribes to the service's key, and
decodes each sample (a CDR message, as run.mcap holds) with that schema through the
reference ROS 2 decoder (mcap-ros2-support). It prints one JSON object: the schema it got
and the samples it decoded.

usage: zenoh_client.py ENDPOINT LINK SERVICE COUNT WAIT_S CA [CERT KEY]
"""

import json
import sys
import time

import zenoh
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory


def plain(v):
    """A decoded message as JSON values (nested messages as objects)."""
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, float) and v != v:
        return "NaN"
    return v


def main():
    endpoint, link, service, count, wait_s, ca = sys.argv[1:7]
    cert = sys.argv[7:9]
    count, wait_s = int(count), float(wait_s)
    tls = {"root_ca_certificate": ca, "verify_name_on_connect": False}
    if cert:
        tls["connect_certificate"], tls["connect_private_key"] = cert
        tls["enable_mtls"] = True
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": "peer",
        "listen": {"endpoints": []},
        "connect": {"endpoints": [endpoint], "timeout_ms": -1, "exit_on_failure": False,
                    "retry": {"period_init_ms": 100, "period_max_ms": 500,
                              "period_increase_factor": 2}},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": tls}},
    }))
    rest = service.removeprefix("rop/")
    out = {"schema": None, "schema_name": None, "samples": []}
    with zenoh.open(conf) as session:
        deadline = time.monotonic() + wait_s
        # The schema first (asked again until the link is up or the time is over).
        while out["schema"] is None and time.monotonic() < deadline:
            for reply in session.get(f"rop/{link}/schema/{rest}", timeout=1.0):
                if reply.ok is not None:
                    out["schema"] = reply.ok.payload.to_string()
                    out["schema_name"] = str(reply.ok.encoding).split(";", 1)[1]
            if out["schema"] is None:
                time.sleep(0.2)
        decoder = None
        if out["schema"] is not None:
            schema = Schema(id=1, name=out["schema_name"], encoding="ros2msg",
                            data=out["schema"].encode())
            decoder = DecoderFactory().decoder_for("cdr", schema)
        sub = session.declare_subscriber(f"rop/{link}/{rest}")
        while len(out["samples"]) < count and time.monotonic() < deadline:
            s = sub.try_recv()
            if s is None:
                time.sleep(0.01)
                continue
            if decoder is None:
                out["samples"].append({"undecoded": len(s.payload.to_bytes())})
                continue
            m = decoder(s.payload.to_bytes())
            out["samples"].append({"encoding": str(s.encoding), "fields": plain(m)})
    print(json.dumps(out, default=str))


if __name__ == "__main__":
    main()
