//! Multi-process tests of `rop bridge`: two runs on one machine stand for two hosts, their
//! bridges talk UDP on loopback. Each test has its own run namespaces and UDP ports, every
//! child a hard time bound, and shared memory is checked clean at the end.

mod common;

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{Run, demo_text, spawn, term};
use rop_bridge::{Encoder, Sample, SampleHeader, WireQos};
use rop_bus::bus::RunId;
use rop_contracts::msg::{ExtMan0, ExtMan1, Header, LinkStatus, Message, PlannedSegment};
use rop_contracts::names::LINK_STATUS;
use rop_record::codec::decode_message;
use rop_record::live;
use rop_record::read_file;

const LIMIT: Duration = Duration::from_secs(120);

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rop-bridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf8 path")
}

/// Starts `rop bridge --run RUN --bind BIND --peer PEER` with `more` arguments.
fn start_bridge(name: &str, run: &str, bind: &str, peer: &str, more: &[&str]) -> common::Proc {
    let mut a = vec!["bridge", "--run", run, "--bind", bind, "--peer", peer];
    a.extend_from_slice(more);
    spawn(name, &a)
}

/// Starts a real-time `rop run` of `scenario` as run `run` into `out`, with a bridge bound to
/// `bind` that talks to `peer`, and `more` bridge arguments (`--bridge-arg=...`).
fn fly_bridged(
    run: &Run,
    out: &Path,
    scenario: &Path,
    bind: &str,
    peer: &str,
    more: &[&str],
) -> common::Proc {
    let (bind, peer) = (
        format!("--bridge-arg=--bind={bind}"),
        format!("--bridge-arg=--peer={peer}"),
    );
    let mut a = vec![
        "run",
        "--quiet",
        "--json",
        "--realtime",
        "--run",
        &run.id,
        "--out",
        s(out),
        s(scenario),
        &bind,
        &peer,
    ];
    a.extend_from_slice(more);
    spawn("rop run", &a)
}

/// A UDP port free right now on loopback.
fn free_addr() -> SocketAddr {
    let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
    sock.local_addr().expect("addr")
}

/// Waits (at most 60 s) until service `name` of the run has at least `n` nodes attached.
fn wait_nodes_on(config: &rop_bus::iceoryx2::config::Config, name: &str, n: usize) {
    let clock = rop_bus::clock::Monotonic::start();
    loop {
        let found = live::discover(config)
            .ok()
            .and_then(|l| l.into_iter().find(|i| i.name == name))
            .map_or(0, |i| i.nodes);
        if found >= n {
            return;
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "{name} never had {n} nodes (has {found})"
        );
        rop_bus::clock::sleep(Duration::from_millis(20));
    }
}

/// Waits (at most 60 s) until `topic` of the run has at least `n` subscribers (a node may
/// have opened a service before its subscriber port exists).
fn wait_subscribers<T: Message>(run: &Run, topic: &rop_contracts::names::Topic<T>, n: usize) {
    let bus = rop_bus::bus::Bus::new(&RunId::new(&run.id).expect("id"), "waiter").expect("bus");
    let service = bus.service(topic).expect("service");
    let clock = rop_bus::clock::Monotonic::start();
    while service.ports().1 < n {
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "{} never had {n} subscribers",
            topic.name
        );
        rop_bus::clock::sleep(Duration::from_millis(20));
    }
}

/// Every sample of a recording, per channel: (header, exact payload bytes).
fn samples(file: &Path) -> BTreeMap<String, Vec<(Header, Vec<u8>)>> {
    let mut out: BTreeMap<String, Vec<(Header, Vec<u8>)>> = BTreeMap::new();
    let report = read_file(file, |r, m| {
        let c = &r.channels[m.channel];
        let (h, raw) = decode_message(&c.message_encoding, m.data).expect("decodable");
        out.entry(c.topic.clone()).or_default().push((h, raw));
    })
    .expect("readable recording");
    assert!(report.complete, "{:?}", report.damage);
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("report")).expect("json")
}

#[test]
fn a_bridge_carries_a_flight_to_another_host_bit_for_bit() {
    let dir = tmp("flight");
    let (addr_a, addr_b) = (free_addr(), free_addr());
    let (a_s, b_s) = (addr_a.to_string(), addr_b.to_string());
    // Host B: a bridge that accepts three services, and a recorder.
    let b = Run::new("brflight");
    let b_report = dir.join("b.json");
    let b_file = dir.join("b.mcap");
    let accept = "rop/vehicle/extman0,rop/vehicle/extman1,rop/plan/segment";
    let bridge_b = start_bridge(
        "bridge B",
        &b.id,
        &b_s,
        &a_s,
        &["--receive", accept, "--report", s(&b_report)],
    );
    let config_b = b.config();
    // The bridge creates the exact names it accepts, so B's readers can subscribe first.
    for name in accept.split(',') {
        wait_nodes_on(&config_b, name, 1);
    }
    let rec_b = spawn("record B", &["record", "--run", &b.id, "--out", s(&b_file)]);
    wait_subscribers(&b, &rop_contracts::names::EXTMAN0, 1);
    wait_subscribers(&b, &rop_contracts::names::EXTMAN1, 1);
    wait_subscribers(&b, &rop_contracts::names::PLANNED_SEGMENT, 1);

    // Host A: a short real-time flight, recorded by `rop run` itself, and its bridge.
    let scenario = dir.join("short.toml");
    std::fs::write(
        &scenario,
        demo_text().replace("duration_s = 400.0", "duration_s = 4.0"),
    )
    .expect("scenario");
    let out_a = dir.join("a");
    let a = Run::new("brflighta");
    // The launcher starts and stops A's bridge with the flight.
    let flight = fly_bridged(
        &a,
        &out_a,
        &scenario,
        &a_s,
        &b_s,
        &["--bridge-arg=--send=rop/vehicle/,rop/plan/segment"],
    );
    let done = flight.wait(LIMIT).ok("rop run");
    let summary: serde_json::Value = serde_json::from_str(&done.stdout).expect("summary");
    assert_eq!(summary["end"], "duration", "{summary}");
    assert!(out_a.join("bridge.json").exists(), "the bridge's report");
    // Loopback delivers into B's socket before A's send returns; each side drains what it
    // holds before it stops.
    term(bridge_b.pid());
    bridge_b.wait(LIMIT).ok("bridge B");
    term(rec_b.pid());
    rec_b.wait(LIMIT).ok("record B");

    let sent = summary["bridge"].clone();
    let got = json(&b_report);
    let recorded_a = samples(&out_a.join("run.mcap"));
    let recorded_b = samples(&b_file);
    for name in accept.split(',') {
        let there = &recorded_a[name];
        let here = recorded_b.get(name).cloned().unwrap_or_default();
        let n_sent = sent["sent"]["services"][name]["samples"]
            .as_u64()
            .unwrap_or(0);
        assert_eq!(
            here.len() as u64,
            n_sent,
            "{name}: every sample sent arrived"
        );
        assert_eq!(
            got["received"]["services"][name]["published"], n_sent,
            "{name}"
        );
        if name == "rop/plan/segment" {
            // History: the bridge gets the newest segment when it subscribes.
            assert!(!there.is_empty() && !here.is_empty(), "a segment crossed");
        } else {
            assert!(here.len() > 100, "{name}: only {} samples", here.len());
        }
        // What B got is exactly A's stream from the first sample both have on: same headers
        // (sequence, tick, time, source), same bytes. (A's recorder may start after the
        // bridge subscribed, and stop before it.)
        // At the end, the bridge may forward a sample published after A's recorder stopped.
        let start = there[0].0.seq.max(here[0].0.seq);
        let end = there[there.len() - 1].0.seq;
        let after = here.iter().filter(|(h, _)| h.seq > end).count();
        assert!(
            after <= 5,
            "{name}: {after} samples after A's recording ended"
        );
        let here: Vec<_> = here
            .into_iter()
            .filter(|(h, _)| (start..=end).contains(&h.seq))
            .collect();
        assert!(!here.is_empty(), "{name}: the streams do not overlap");
        let first = there
            .iter()
            .position(|x| x == &here[0])
            .unwrap_or_else(|| panic!("{name}: B's sample {} is not A's", here[0].0.seq));
        let seqs = |v: &[(Header, Vec<u8>)]| v.iter().map(|(h, _)| h.seq).collect::<Vec<_>>();
        if there[first..] != here[..] {
            let at = there[first..].iter().zip(&here).position(|(a, b)| a != b);
            panic!(
                "{name}: B's samples differ from A's at {at:?} (A has {} from there, B {}); \
                 A's seqs {:?}, B's {:?}; A's recorder: {}",
                there.len() - first,
                here.len(),
                &seqs(&there[first..])[..20.min(there.len() - first)],
                &seqs(&here)[..20.min(here.len())],
                summary["recording"]["summary"]["channels"][name]
            );
        }
    }
    // The services B does not accept were sent and refused there, by name.
    for name in ["rop/vehicle/sensors", "rop/vehicle/actuators"] {
        let n = sent["sent"]["services"][name]["samples"]
            .as_u64()
            .unwrap_or(0);
        assert!(n > 100, "{name} was sent");
        let r = &got["received"]["services"][name];
        assert_eq!(r["refused"], n, "{name}: {r}");
        assert_eq!(r["published"], 0);
        assert!(
            r["first_refusal"]
                .as_str()
                .unwrap_or("")
                .contains("not accepted here"),
            "{r}"
        );
        assert!(
            !recorded_b.contains_key(name),
            "{name} never reached B's bus"
        );
    }
    let r = &got["received"];
    for k in [
        "corrupt",
        "foreign",
        "lost",
        "stale",
        "incomplete",
        "duplicates",
        "datagrams_lost",
    ] {
        assert_eq!(r[k], 0, "{k}: {r}");
    }
    assert_eq!(sent["sent"]["send_errors"], 0, "{sent}");
    assert_eq!(
        r["datagrams"], sent["sent"]["datagrams"],
        "every datagram arrived"
    );
    a.assert_clean();
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Datagrams of one sample, from `enc`.
/// Datagrams of one sample, from `enc`, stamped tick `seq` unless `tick` says otherwise.
fn frames(
    enc: &mut Encoder,
    service: &str,
    type_name: &str,
    seq: u64,
    payload: &[u8],
) -> Vec<Vec<u8>> {
    frames_at(enc, service, type_name, seq, seq, payload)
}

fn frames_at(
    enc: &mut Encoder,
    service: &str,
    type_name: &str,
    seq: u64,
    tick: u64,
    payload: &[u8],
) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    enc.encode(
        &Sample {
            service,
            type_name,
            qos: WireQos::default(),
            header: SampleHeader {
                seq,
                tick,
                time_ns: tick * 10_000_000,
                source: 0xabc,
            },
            payload,
        },
        &mut out,
    )
    .expect("encodable");
    out
}

fn state(seq: u64) -> ExtMan0 {
    ExtMan0 {
        time_s: seq as f64 * 0.01,
        pos_ned_m: [seq as f64, 2.0, -100.0],
        airspeed_mps: 30.0,
        alt_m: 100.0,
        agl_m: f64::NAN,
        ..Default::default()
    }
}

#[test]
fn a_bridge_refuses_what_it_must_not_publish_and_counts_it() {
    let dir = tmp("refuse");
    let b = Run::new("brrefuse");
    let peer = UdpSocket::bind("127.0.0.1:0").expect("peer socket");
    let foreign = UdpSocket::bind("127.0.0.1:0").expect("foreign socket");
    let addr_b = free_addr();
    let report = dir.join("b.json");
    let file = dir.join("b.mcap");
    let bridge = start_bridge(
        "bridge",
        &b.id,
        &addr_b.to_string(),
        &peer.local_addr().expect("addr").to_string(),
        &["--receive", "rop/vehicle/extman0", "--report", s(&report)],
    );
    let config = b.config();
    wait_nodes_on(&config, "rop/vehicle/extman0", 1);
    let rec = spawn("record", &["record", "--run", &b.id, "--out", s(&file)]);
    wait_subscribers(&b, &rop_contracts::names::EXTMAN0, 1);

    let e0 = ExtMan0::TYPE_NAME;
    let svc = "rop/vehicle/extman0";
    let bytes = |v: &ExtMan0| bytemuck::bytes_of(v).to_vec();
    let mut enc = Encoder::new(rop_bridge::DEFAULT_MTU).expect("encoder");
    let mut other = Encoder::new(rop_bridge::DEFAULT_MTU).expect("encoder");
    let send = |d: &[u8]| {
        peer.send_to(d, addr_b).expect("send");
    };
    // Corrupt: not datagrams of the wire form, and one with a byte flipped.
    send(b"hello");
    send(&[0u8; 40]);
    let mut flipped = frames(&mut other, svc, e0, 1, &bytes(&state(1))).remove(0);
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    send(&flipped);
    // Foreign: well-formed, from an address that is not the peer.
    for d in frames(&mut other, svc, e0, 1, &bytes(&state(1))) {
        foreign.send_to(&d, addr_b).expect("send");
    }
    // Refused: a service not accepted, a malformed sample, a wrong type, an unknown type
    // (each its own sequence number: a sample's datagrams are known by service, source and
    // sequence number).
    let e1 = bytemuck::bytes_of(&ExtMan1::default()).to_vec();
    for d in frames(&mut enc, "rop/vehicle/extman1", ExtMan1::TYPE_NAME, 1, &e1) {
        send(&d);
    }
    let mut bad = state(100);
    bad.pos_ned_m[0] = f64::NAN;
    for d in frames(&mut enc, svc, e0, 100, &bytes(&bad)) {
        send(&d);
    }
    for d in frames(&mut enc, svc, ExtMan1::TYPE_NAME, 101, &e1) {
        send(&d);
    }
    for d in frames(&mut enc, svc, "rop.Nope.v1", 102, &bytes(&state(102))) {
        send(&d);
    }
    // Published: seq 1, 2 (its datagram twice: a duplicate), 3; seq 3 again as a new sample
    // (stale); 6 (4 and 5 lost).
    for seq in [1, 2, 3] {
        for d in frames(&mut enc, svc, e0, seq, &bytes(&state(seq))) {
            send(&d);
            if seq == 2 {
                send(&d);
            }
        }
    }
    for d in frames_at(&mut enc, svc, e0, 3, 50, &bytes(&state(3))) {
        send(&d);
    }
    for d in frames(&mut enc, svc, e0, 6, &bytes(&state(6))) {
        send(&d);
    }
    // A keepalive of the wrong size: refused as a keepalive, never published.
    for d in frames(
        &mut enc,
        LINK_STATUS.name,
        LinkStatus::TYPE_NAME,
        1,
        &[1u8; 10],
    ) {
        send(&d);
    }
    // Incomplete: a large sample whose last fragment never comes.
    let mut seg = PlannedSegment::default();
    bytemuck::bytes_of_mut(&mut seg).fill(7);
    let mut parts = frames(
        &mut enc,
        "rop/plan/segment",
        PlannedSegment::TYPE_NAME,
        1,
        bytemuck::bytes_of(&seg),
    );
    assert!(parts.len() > 2);
    parts.pop();
    for d in &parts {
        send(d);
    }
    // The sends are in the bridge's socket already (loopback); it reads them all first.
    term(bridge.pid());
    bridge.wait(LIMIT).ok("bridge");
    term(rec.pid());
    rec.wait(LIMIT).ok("record");

    let r = json(&report)["received"].clone();
    assert_eq!(r["corrupt"], 3, "{r}");
    assert!(
        r["first_corrupt"]
            .as_str()
            .unwrap_or("")
            .contains("datagram of 5 bytes"),
        "{r}"
    );
    assert_eq!(r["foreign"], 1, "{r}");
    assert_eq!(r["published"], 4, "{r}");
    assert_eq!(r["stale"], 1, "{r}");
    assert_eq!(r["duplicates"], 1, "{r}");
    assert_eq!(r["lost"], 2, "{r}");
    assert_eq!(r["incomplete"], 1, "{r}");
    assert_eq!(r["datagrams_lost"], 0, "{r}");
    assert_eq!(r["refused"], 4, "{r}");
    let first = |name: &str| {
        r["services"][name]["first_refusal"]
            .as_str()
            .unwrap_or("")
            .to_owned()
    };
    assert!(
        first("rop/vehicle/extman1").contains("not accepted here"),
        "{r}"
    );
    assert_eq!(r["services"][svc]["refused"], 3, "{r}");
    assert!(
        first(svc).ends_with("pos_ned_m[0] = NaN: not a finite number"),
        "{}",
        first(svc)
    );
    // Only the four good samples reached B's bus, exactly as sent.
    let got = samples(&file);
    let mine = &got[svc];
    let seqs: Vec<u64> = mine.iter().map(|(h, _)| h.seq).collect();
    assert_eq!(seqs, [1, 2, 3, 6]);
    for (h, raw) in mine {
        assert_eq!(raw, &bytes(&state(h.seq)));
        assert_eq!(
            (h.tick, h.time_ns, h.source),
            (h.seq, h.seq * 10_000_000, 0xabc)
        );
    }
    // Nothing else from the peer; B's own link status, which names the peer.
    let keys: Vec<&String> = got.keys().collect();
    assert_eq!(keys, [LINK_STATUS.name, svc], "nothing else was published");
    for (_, raw) in &got[LINK_STATUS.name] {
        let v: LinkStatus = bytemuck::pod_read_unaligned(raw);
        assert_eq!(v.check(), Ok(()));
        assert_eq!(v.peer(), peer.local_addr().expect("addr"));
        assert_eq!(
            v.peer_hears_us, 0,
            "the crafted peer sent no keepalive: {v:?}"
        );
    }
    let link = json(&report)["link"].clone();
    assert_eq!(link["keepalives_received"], 0, "{link}");
    assert_eq!(link["keepalives_refused"], 1, "{link}");
    assert!(
        link["first_refused_keepalive"]
            .as_str()
            .unwrap_or("")
            .contains("payload of 10 bytes"),
        "{link}"
    );
    assert!(link["first_heard_s"].as_f64().is_some(), "{link}");
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Round trips through two bridges (the bench's bridge case): every probe must come back
/// within 2 s, so a sample lost or stuck anywhere on the way (a fragment of a 32 KiB
/// segment, a missed wake-up) fails the bench; both runs are left clean.
#[test]
fn round_trips_through_two_bridges_lose_nothing() {
    let run = Run::new("brbench");
    let samples = 2000;
    let out = spawn(
        "bench",
        &[
            "bench",
            "bus",
            "--run",
            &run.id,
            "--json",
            "--transport",
            "bridge",
            "--transport",
            "udp",
            "--mode",
            "event",
            "--samples",
            &samples.to_string(),
        ],
    )
    .wait(LIMIT)
    .ok("bench bus");
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).expect("one JSON object");
    assert_eq!(v["extman1"]["bridge"]["event"]["samples"], samples, "{v}");
    assert_eq!(
        v["segment"]["bridge"]["event"]["samples"],
        samples / 4,
        "{v}"
    );
    assert!(
        v["ratios"]["extman1_event_bridge_over_udp_p50"]
            .as_f64()
            .is_some(),
        "{v}"
    );
    run.assert_clean();
    let far = Run {
        id: format!("{}-far", run.id),
    };
    far.assert_clean();
}

/// A lockstep run takes samples by the tick in their header: nothing from another host's
/// clock may enter it. A bridge refuses to start receiving into one, and refuses every
/// sample once a lockstep clock appears in its run.
#[test]
fn a_bridge_publishes_nothing_into_a_lockstep_run() {
    use rop_bus::bus::{Bus, Stamp};
    use rop_contracts::names::CLOCK_TICK;
    let dir = tmp("lockstep");
    let b = Run::new("brlock");
    let id = RunId::new(&b.id).expect("id");
    let peer = UdpSocket::bind("127.0.0.1:0").expect("peer socket");
    let peer_s = peer.local_addr().expect("addr").to_string();
    let addr_b = free_addr();
    let report = dir.join("b.json");
    let bind = addr_b.to_string();
    let bridge = |more: &[&str]| {
        let mut a = vec!["--receive", "rop/vehicle/extman0"];
        a.extend_from_slice(more);
        start_bridge("bridge", &b.id, &bind, &peer_s, &a)
    };
    {
        let bus = Bus::new(&id, "clock").expect("bus");
        let _clock = bus.publisher(&CLOCK_TICK).expect("clock");
        let done = bridge(&["--duration-s", "30"]).wait(LIMIT);
        assert!(!done.status.success(), "it must not start");
        assert!(done.stderr.contains("is in lockstep"), "{}", done.stderr);
    }
    let bridge = bridge(&["--report", s(&report), "--keepalive-s", "0.05"]);
    wait_nodes_on(&b.config(), "rop/vehicle/extman0", 1);
    {
        let watcher = Bus::new(&id, "watcher").expect("bus");
        let mut status = watcher.subscriber(&LINK_STATUS).expect("link status");
        wait_link(&mut status, "before the clock", |_| true);
        let bus = Bus::new(&id, "clock").expect("bus");
        let mut clock = bus.publisher(&CLOCK_TICK).expect("clock");
        clock
            .send(Stamp::default(), &Default::default())
            .expect("tick");
        // The link status stops too: none after a second for the bridge to see the clock
        // (20 status periods).
        let drain = |sub: &mut rop_bus::bus::Subscriber<LinkStatus>| {
            let mut n = 0;
            while sub.receive().expect("receive").is_some() {
                n += 1;
            }
            n
        };
        rop_bus::clock::sleep(Duration::from_secs(1));
        drain(&mut status);
        rop_bus::clock::sleep(Duration::from_secs(1));
        assert_eq!(
            drain(&mut status),
            0,
            "link status published into a lockstep run"
        );
        let mut enc = Encoder::new(rop_bridge::DEFAULT_MTU).expect("encoder");
        for seq in [1, 2] {
            let v = bytemuck::bytes_of(&state(seq)).to_vec();
            for d in frames(&mut enc, "rop/vehicle/extman0", ExtMan0::TYPE_NAME, seq, &v) {
                peer.send_to(&d, addr_b).expect("send");
            }
        }
        term(bridge.pid());
        bridge.wait(LIMIT).ok("bridge");
    }
    let r = json(&report)["received"].clone();
    assert_eq!(r["published"], 0, "{r}");
    assert_eq!(r["refused"], 2, "{r}");
    let first = r["services"]["rop/vehicle/extman0"]["first_refusal"]
        .as_str()
        .unwrap_or("")
        .to_owned();
    assert!(first.contains("is in lockstep"), "{first}");
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A lossy datalink: a relay between the two bridges drops every 29th datagram and
/// sends every 11th twice. Whatever the losses, what reaches the far bus is exactly the
/// samples none of whose datagrams was dropped, each bit for bit as published (a sample
/// missing a fragment is never published, never half-filled), and the far bridge counts
/// the dropped datagrams.
#[test]
fn over_a_lossy_link_only_whole_samples_arrive_bit_for_bit() {
    use rop_bus::bus::{Bus, Stamp};
    use rop_contracts::names::{EXTMAN0, PLANNED_SEGMENT};
    use std::collections::BTreeSet;
    let dir = tmp("lossy");
    let (a, b) = (Run::new("brlossya"), Run::new("brlossyb"));
    let (addr_a, addr_b) = (free_addr(), free_addr());
    // The relay: A sends to `from_a`; the relay sends on to B from `to_b`.
    let from_a = UdpSocket::bind("127.0.0.1:0").expect("relay socket");
    let to_b = UdpSocket::bind("127.0.0.1:0").expect("relay socket");
    let (relay_in, relay_out) = (
        from_a.local_addr().expect("addr").to_string(),
        to_b.local_addr().expect("addr").to_string(),
    );
    let report = dir.join("b.json");
    let file = dir.join("b.mcap");
    let receive = "rop/vehicle/extman0,rop/plan/segment";
    let bridge_b = start_bridge(
        "bridge B",
        &b.id,
        &addr_b.to_string(),
        &relay_out,
        // A timeout the relay's 0.5 s of silence at the end (and a loaded machine) stay
        // well under; a dropped keepalive leaves a gap of 0.5 s.
        &[
            "--receive",
            receive,
            "--report",
            s(&report),
            "--link-timeout-s",
            "3",
        ],
    );
    wait_nodes_on(&b.config(), "rop/plan/segment", 1);
    let rec = spawn("record B", &["record", "--run", &b.id, "--out", s(&file)]);
    wait_subscribers(&b, &EXTMAN0, 1);
    wait_subscribers(&b, &PLANNED_SEGMENT, 1);

    let bus = Bus::new(&RunId::new(&a.id).expect("id"), "source").expect("bus");
    let mut states = bus.publisher(&EXTMAN0).expect("publisher");
    let mut segments = bus.publisher(&PLANNED_SEGMENT).expect("publisher");
    let bridge_a = start_bridge(
        "bridge A",
        &a.id,
        &addr_a.to_string(),
        &relay_in,
        &["--send", receive],
    );
    wait_subscribers(&a, &EXTMAN0, 1);
    wait_subscribers(&a, &PLANNED_SEGMENT, 1);

    // Relay thread: forwards, drops, duplicates; returns the (service, seq) of every sample
    // that lost a datagram, and how many datagrams it dropped.
    from_a
        .set_read_timeout(Some(Duration::from_millis(500)))
        .expect("timeout");
    // Room for every datagram of the test, so the relay's own socket never drops one.
    rustix::net::sockopt::set_socket_recv_buffer_size(&from_a, 4 << 20).expect("buffer");
    let relay = std::thread::spawn(move || {
        let mut buf = vec![0u8; 65_536];
        let (mut n, mut dropped) = (0u64, 0u64);
        let mut hit: BTreeSet<(String, u64)> = BTreeSet::new();
        while let Ok((len, _)) = from_a.recv_from(&mut buf) {
            n += 1;
            let d = &buf[..len];
            if n % 29 == 0 {
                let f = rop_bridge::decode(d).expect("A sends well-formed datagrams");
                hit.insert((f.service.to_owned(), f.header.seq));
                dropped += 1;
                continue;
            }
            to_b.send_to(d, addr_b).expect("relay send");
            if n % 11 == 0 {
                to_b.send_to(d, addr_b).expect("relay send");
            }
        }
        (hit, dropped)
    });

    let mut sent: BTreeMap<(String, u64), Vec<u8>> = BTreeMap::new();
    for k in 1..=300u64 {
        let v = state(k);
        states
            .send(
                Stamp {
                    tick: k,
                    time_ns: k,
                },
                &v,
            )
            .expect("send");
        sent.insert(
            ("rop/vehicle/extman0".into(), k),
            bytemuck::bytes_of(&v).to_vec(),
        );
        if k % 10 == 0 {
            let mut seg = PlannedSegment {
                request_id: k,
                segment: 1,
                valid: 1,
                n_points: 512,
                cost: 1.0,
                tf_s: 51.1,
                ..Default::default()
            };
            for (i, p) in seg.points.iter_mut().enumerate() {
                p.t_s = i as f64 * 0.1;
                p.north_m = (k * 1000 + i as u64) as f64;
                p.speed_mps = 30.0;
            }
            segments
                .send(
                    Stamp {
                        tick: k,
                        time_ns: k,
                    },
                    &seg,
                )
                .expect("send");
            let seq = k / 10;
            sent.insert(
                ("rop/plan/segment".into(), seq),
                bytemuck::bytes_of(&seg).to_vec(),
            );
        }
        // A pace the bridges keep up with (a segment is 31 datagrams).
        rop_bus::clock::sleep(Duration::from_millis(2));
    }
    rop_bus::clock::sleep(Duration::from_millis(200));
    term(bridge_a.pid());
    bridge_a.wait(LIMIT).ok("bridge A");
    let (hit, dropped) = relay.join().expect("relay");
    term(bridge_b.pid());
    bridge_b.wait(LIMIT).ok("bridge B");
    term(rec.pid());
    rec.wait(LIMIT).ok("record B");
    drop((states, segments, bus));

    assert!(dropped >= 10, "the relay dropped {dropped}");
    let got = samples(&file);
    let mut arrived: BTreeSet<(String, u64)> = BTreeSet::new();
    // B's own link status is not the peer's data.
    for (name, list) in got.iter().filter(|(n, _)| *n != LINK_STATUS.name) {
        for (h, raw) in list {
            let key = (name.clone(), h.seq);
            assert_eq!(
                Some(raw),
                sent.get(&key),
                "{name} seq {}: not what was published",
                h.seq
            );
            arrived.insert(key);
        }
    }
    let expected: BTreeSet<(String, u64)> =
        sent.keys().filter(|k| !hit.contains(*k)).cloned().collect();
    assert_eq!(
        arrived, expected,
        "exactly the samples with no datagram dropped"
    );
    let r = json(&report)["received"].clone();
    assert_eq!(r["corrupt"], 0, "{r}");
    // A dropped last datagram shows as no gap: at most one fewer.
    let lost = r["datagrams_lost"].as_u64().unwrap_or(0);
    assert!(
        lost == dropped || lost + 1 == dropped,
        "{lost} of {dropped}: {r}"
    );
    assert!(r["duplicates"].as_u64().unwrap_or(0) > 0, "{r}");
    let incomplete = hit
        .iter()
        .filter(|(name, _)| name == "rop/plan/segment")
        .count() as u64;
    assert_eq!(r["incomplete"], incomplete, "{r}");
    // A's keepalives crossed the same relay: dropped ones leave no outage.
    let link = json(&report)["link"].clone();
    let lost_keepalives = hit.iter().filter(|(n, _)| n == LINK_STATUS.name).count() as u64;
    assert!(
        link["keepalives_received"].as_u64().unwrap_or(0) > lost_keepalives,
        "{link}"
    );
    assert_eq!(link["outages"], 0, "{link}");
    a.assert_clean();
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// From a lockstep run the bridge sends as a lagging participant: the run, 300 times
/// faster than real time, never outruns it, so every sample published goes out (a passive
/// reader lost some before); the run's outcome and the flight processes' hash are those of
/// a run without a bridge.
#[test]
fn a_lockstep_run_sends_every_sample_through_its_bridge() {
    let dir = tmp("lockstep-send");
    let run = Run::new("brlocksend");
    let peer = UdpSocket::bind("127.0.0.1:0").expect("peer socket");
    let (bind, to) = (
        format!("--bridge-arg=--bind={}", free_addr()),
        format!("--bridge-arg=--peer={}", peer.local_addr().expect("addr")),
    );
    let out = dir.join("out");
    let done = spawn(
        "rop run",
        &[
            "run",
            "--quiet",
            "--json",
            "--run",
            &run.id,
            "--out",
            s(&out),
            &bind,
            &to,
            "--bridge-arg=--send=rop/vehicle/extman0,rop/plan/segment",
        ],
    )
    .wait(LIMIT)
    .ok("rop run");
    let summary: serde_json::Value = serde_json::from_str(&done.stdout).expect("summary");
    assert_eq!(summary["mission_complete"], true, "{summary}");
    let sent = &summary["bridge"]["sent"];
    let recorded = &summary["recording"]["summary"]["channels"];
    assert_eq!(sent["lost_before_sending"], 0, "{sent}");
    for name in ["rop/vehicle/extman0", "rop/plan/segment"] {
        let published = recorded[name]["messages"].as_u64().unwrap_or(0);
        assert!(published > 0, "{name}: {recorded}");
        assert_eq!(
            sent["services"][name]["samples"], published,
            "{name}: {sent}"
        );
    }
    // The flight itself is the same as without a bridge.
    let plain = spawn(
        "rop run",
        &[
            "run",
            "--quiet",
            "--json",
            "--no-record",
            "--out",
            s(&dir.join("plain")),
        ],
    )
    .wait(LIMIT)
    .ok("rop run");
    let plain: serde_json::Value = serde_json::from_str(&plain.stdout).expect("summary");
    assert_eq!(summary["gcs_sha256"], plain["gcs_sha256"]);
    run.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--rate`: a 100 Hz stream sent at 10 Hz of its own time arrives as every tenth sample,
/// bit for bit, tick and time as published, numbered 1, 2, 3, ... (so the far side counts
/// no loss), while a service without a rate goes whole; the sender counts what it left out.
#[test]
fn a_rate_limited_service_arrives_decimated_and_numbered_anew() {
    use rop_bus::bus::{Bus, Stamp};
    use rop_contracts::names::{EXTMAN0, EXTMAN1};
    let dir = tmp("rate");
    let (a, b) = (Run::new("brratea"), Run::new("brrateb"));
    let (addr_a, addr_b) = (free_addr().to_string(), free_addr().to_string());
    let (report_a, report_b) = (dir.join("a.json"), dir.join("b.json"));
    let file = dir.join("b.mcap");
    let services = "rop/vehicle/extman0,rop/vehicle/extman1";
    let bridge_b = start_bridge(
        "bridge B",
        &b.id,
        &addr_b,
        &addr_a,
        &["--receive", services, "--report", s(&report_b)],
    );
    wait_nodes_on(&b.config(), EXTMAN0.name, 1);
    let rec = spawn("record B", &["record", "--run", &b.id, "--out", s(&file)]);
    wait_subscribers(&b, &EXTMAN0, 1);
    wait_subscribers(&b, &EXTMAN1, 1);
    let bus = Bus::new(&RunId::new(&a.id).expect("id"), "source").expect("bus");
    let mut states = bus.publisher(&EXTMAN0).expect("publisher");
    let mut commands = bus.publisher(&EXTMAN1).expect("publisher");
    let bridge_a = start_bridge(
        "bridge A",
        &a.id,
        &addr_a,
        &addr_b,
        &[
            "--send",
            services,
            "--rate",
            "rop/vehicle/extman0=10",
            "--report",
            s(&report_a),
        ],
    );
    wait_subscribers(&a, &EXTMAN0, 1);
    wait_subscribers(&a, &EXTMAN1, 1);
    for k in 1..=300u64 {
        let stamp = Stamp {
            tick: k,
            time_ns: k * 10_000_000,
        };
        states.send(stamp, &state(k)).expect("send");
        let c = ExtMan1 {
            time_s: k as f64 * 0.01,
            ..Default::default()
        };
        commands.send(stamp, &c).expect("send");
        // Well within the 64-sample queues of A's reader and B's recorder.
        rop_bus::clock::sleep(Duration::from_millis(3));
    }
    rop_bus::clock::sleep(Duration::from_millis(300));
    term(bridge_a.pid());
    bridge_a.wait(LIMIT).ok("bridge A");
    term(bridge_b.pid());
    bridge_b.wait(LIMIT).ok("bridge B");
    term(rec.pid());
    rec.wait(LIMIT).ok("record B");
    drop((states, commands, bus));

    let sent = json(&report_a)["sent"].clone();
    assert_eq!(sent["lost_before_sending"], 0, "{sent}");
    let got = samples(&file);
    let e0 = &got[EXTMAN0.name];
    assert_eq!(e0.len(), 30, "every tenth of 300");
    for (i, (h, raw)) in e0.iter().enumerate() {
        let k = 10 * i as u64 + 1;
        assert_eq!(
            (h.seq, h.tick, h.time_ns),
            (i as u64 + 1, k, k * 10_000_000),
            "sample {i}"
        );
        assert_eq!(raw, &bytemuck::bytes_of(&state(k)).to_vec(), "sample {i}");
    }
    let e1 = &got[EXTMAN1.name];
    let seqs: Vec<u64> = e1.iter().map(|(h, _)| h.seq).collect();
    assert_eq!(seqs, (1..=300).collect::<Vec<_>>(), "no rate: all of them");
    assert_eq!(sent["services"][EXTMAN0.name]["samples"], 30, "{sent}");
    assert_eq!(sent["services"][EXTMAN0.name]["decimated"], 270, "{sent}");
    assert_eq!(sent["services"][EXTMAN1.name]["decimated"], 0, "{sent}");
    assert_eq!(sent["decimated"], 270, "{sent}");
    let r = json(&report_b)["received"].clone();
    assert_eq!(
        (r["lost"].clone(), r["published"].clone()),
        (0.into(), 330.into()),
        "{r}"
    );
    a.assert_clean();
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Waits (at most 60 s) until a link status that `what` describes arrives on `sub`;
/// returns it.
fn wait_link(
    sub: &mut rop_bus::bus::Subscriber<LinkStatus>,
    what: &str,
    want: impl Fn(&LinkStatus) -> bool,
) -> LinkStatus {
    let clock = rop_bus::clock::Monotonic::start();
    loop {
        while let Some(r) = sub.receive().expect("receive") {
            if want(r.payload()) {
                return *r.payload();
            }
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "no link status {what} within 60 s"
        );
        rop_bus::clock::sleep(Duration::from_millis(10));
    }
}

/// The link supervision: a peer killed outright (no goodbye, UDP says nothing) is called
/// lost once the timeout passes, and restored when it comes back; the far side learns from
/// the keepalives that it is heard. Both show on the bus (`rop/health/link`, recorded) and in
/// the report.
#[test]
fn a_silent_peer_is_called_lost_and_restored_when_it_returns() {
    let dir = tmp("link");
    let (a, b) = (Run::new("brlinka"), Run::new("brlinkb"));
    let (addr_a, addr_b) = (free_addr().to_string(), free_addr().to_string());
    let (report_a, report_b) = (dir.join("a.json"), dir.join("b.json"));
    let file = dir.join("a.mcap");
    // A timeout well above any stall of a loaded CI machine.
    let timing = ["--keepalive-s", "0.1", "--link-timeout-s", "1.0"];
    let mut more_a = vec!["--receive", "rop/vehicle/extman0", "--report", s(&report_a)];
    more_a.extend(timing);
    let bridge_a = start_bridge("bridge A", &a.id, &addr_a, &addr_b, &more_a);
    wait_nodes_on(&a.config(), LINK_STATUS.name, 1);
    let rec = spawn("record A", &["record", "--run", &a.id, "--out", s(&file)]);
    wait_nodes_on(&a.config(), LINK_STATUS.name, 2);
    let bus = rop_bus::bus::Bus::new(&RunId::new(&a.id).expect("id"), "watcher").expect("bus");
    let mut sub = bus.subscriber(&LINK_STATUS).expect("subscriber");

    let mut more_b = vec!["--send", "rop/vehicle/extman0"];
    more_b.extend(timing);
    let first_b = start_bridge("bridge B", &b.id, &addr_b, &addr_a, &more_b);
    let up = wait_link(&mut sub, "up", |v| v.up == 1);
    assert_eq!(up.outages, 0, "{up:?}");
    // B dies without a word.
    common::signal(first_b.pid(), "-9");
    first_b.wait(LIMIT);
    let lost = wait_link(&mut sub, "down", |v| v.up == 0);
    assert_eq!(lost.outages, 1, "{lost:?}");
    assert!(lost.silent_ns > 1_000_000_000, "{lost:?}");
    assert_eq!(lost.peer_hears_us, 0, "{lost:?}");
    // B again, on the same address.
    let mut more_b2 = more_b.clone();
    more_b2.extend(["--report", s(&report_b)]);
    let second_b = start_bridge("bridge B again", &b.id, &addr_b, &addr_a, &more_b2);
    let back = wait_link(&mut sub, "up again", |v| v.up == 1);
    assert_eq!(back.outages, 1, "{back:?}");
    assert!(back.longest_outage_ns > 1_000_000_000, "{back:?}");
    // Until B has heard A's keepalives and said so in its own.
    wait_link(&mut sub, "saying the peer hears us", |v| {
        v.peer_hears_us == 1
    });
    // `rop top` shows the datalink too.
    let top = spawn(
        "top",
        &[
            "top",
            "--run",
            &a.id,
            "--once",
            "--json",
            "--interval-s",
            "0.6",
        ],
    )
    .wait(LIMIT)
    .ok("top");
    let shown: serde_json::Value = serde_json::from_str(top.stdout.trim()).expect("top's JSON");
    let link = &shown["links"][addr_b.as_str()];
    assert_eq!(
        (link["last"]["up"].clone(), link["last"]["outages"].clone()),
        (1.into(), 1.into()),
        "{}",
        shown["links"]
    );
    term(bridge_a.pid());
    bridge_a.wait(LIMIT).ok("bridge A");
    term(second_b.pid());
    second_b.wait(LIMIT).ok("bridge B again");
    term(rec.pid());
    rec.wait(LIMIT).ok("record A");
    drop((sub, bus));

    let link = json(&report_a)["link"].clone();
    assert_eq!(link["outages"], 1, "{link}");
    assert_eq!(link["up_at_end"], true, "{link}");
    assert_eq!(link["peer_hears_us"], true, "{link}");
    assert!(
        link["longest_outage_s"].as_f64().unwrap_or(0.0) > 1.0,
        "{link}"
    );
    assert!(
        link["keepalives_received"].as_u64().unwrap_or(0) > 0,
        "{link}"
    );
    assert_eq!(link["keepalives_refused"], 0, "{link}");
    // Round trips of the keepalives (A's out, B's echo back), on loopback well under 1 s.
    assert!(link["round_trips"].as_u64().unwrap_or(0) > 0, "{link}");
    let rtt = |k: &str| link[k].as_f64().unwrap_or(f64::NAN);
    assert!(
        0.0 < rtt("rtt_min_ms")
            && rtt("rtt_min_ms") <= rtt("rtt_max_ms")
            && rtt("rtt_max_ms") < 1000.0,
        "{link}"
    );
    let link_b = json(&report_b)["link"].clone();
    assert!(link_b["first_heard_s"].as_f64().is_some(), "{link_b}");
    assert!(
        link_b["peer_datagrams_received"].as_u64().unwrap_or(0) > 0,
        "{link_b}"
    );
    // The recording holds the changes in order: up, lost (outage 1), up again.
    let got = samples(&file);
    let states: Vec<LinkStatus> = got[LINK_STATUS.name]
        .iter()
        .map(|(_, raw)| bytemuck::pod_read_unaligned(raw))
        .collect();
    let mut ups: Vec<(u8, u64)> = states.iter().map(|v| (v.up, v.outages)).collect();
    ups.dedup();
    assert!(
        ups.ends_with(&[(1, 0), (0, 1), (1, 1)]),
        "up/outages as recorded: {ups:?}"
    );
    let last = states.last().expect("a status");
    assert!(last.rtt_ns < 1_000_000_000, "{last:?}");
    a.assert_clean();
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// `rop run --bridge-arg` is checked whole before any process starts.
#[test]
fn a_bad_bridge_argument_stops_rop_run_before_anything_starts() {
    let dir = tmp("badarg");
    let out = dir.join("out");
    for (args, want) in [
        (
            vec!["--bridge-arg=--bogus"],
            "unexpected argument '--bogus'",
        ),
        (
            vec![
                "--bridge-arg=--bind=127.0.0.1:0",
                "--bridge-arg=--peer=127.0.0.1:9",
            ],
            "nothing to bridge",
        ),
        (
            vec![
                "--bridge-arg=--bind=127.0.0.1:0",
                "--bridge-arg=--peer=127.0.0.1:9",
                "--bridge-arg=--send=rop/vehicle/",
                "--bridge-arg=--receive=rop/vehicle/extman1",
            ],
            "overlap",
        ),
        (
            vec![
                "--bridge-arg=--bind=127.0.0.1:0",
                "--bridge-arg=--peer=127.0.0.1:9",
                "--bridge-arg=--receive=rop/gcs/commands",
            ],
            "a lockstep run takes nothing from another host",
        ),
        (
            vec![
                "--bridge-arg=--bind=127.0.0.1:0",
                "--bridge-arg=--peer=127.0.0.1:9",
                "--bridge-arg=--send=rop/vehicle/extman0",
                "--bridge-arg=--slot=3",
            ],
            "rop run gives the bridge its lockstep slot itself",
        ),
    ] {
        let mut a = vec!["run", "--quiet", "--json", "--no-record", "--out", s(&out)];
        a.extend(args);
        let done = spawn("rop run", &a).wait(LIMIT);
        assert!(!done.status.success());
        assert!(
            done.stderr.contains("--bridge-arg") && done.stderr.contains(want),
            "{}",
            done.stderr
        );
        assert!(!out.join("logs/sitl.log").exists(), "nothing was started");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The report's datalink (its figure 6.4): a `replan 1` typed at a ground station on one
/// host crosses to the aircraft on another, whose planner replans segment 1, and the
/// planned segment comes back down to the ground station.
#[test]
fn a_replan_typed_on_the_ground_is_planned_aboard_and_its_segment_comes_back() {
    use std::io::Write;
    use std::process::Stdio;
    let dir = tmp("datalink");
    let (addr_air, addr_ground) = (free_addr(), free_addr());
    let (air_s, ground_s) = (addr_air.to_string(), addr_ground.to_string());
    let scenario = dir.join("short.toml");
    // No timed commands: the only command of the flight is the one typed below.
    let text = demo_text().replace("duration_s = 400.0", "duration_s = 10.0");
    let mut kept = Vec::new();
    for block in text.split("\n\n") {
        if !block.trim_start().starts_with("[[events]]") {
            kept.push(block);
        }
    }
    std::fs::write(&scenario, kept.join("\n\n")).expect("scenario");
    // The ground: its bridge, and a ground station.
    let ground = Run::new("brground");
    let down = "rop/vehicle/extman0,rop/plan/segment";
    let bridge_g = start_bridge(
        "ground bridge",
        &ground.id,
        &ground_s,
        &air_s,
        &["--send", "rop/gcs/commands", "--receive", down],
    );
    wait_nodes_on(&ground.config(), "rop/plan/segment", 1);
    let gcs_out = dir.join("ground");
    std::fs::create_dir_all(&gcs_out).expect("dir");
    let mut gcs = common::Proc {
        name: "ground gcs".into(),
        child: common::rop()
            .args(["gcs", "--run", &ground.id, "--realtime", "--interactive"])
            .args(["--scenario", s(&scenario), "--out", s(&gcs_out)])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("ground gcs"),
    };
    wait_subscribers(&ground, &rop_contracts::names::PLANNED_SEGMENT, 1);
    // The aircraft: a real-time flight, its bridge started with it.
    let air = Run::new("brair");
    let out_air = dir.join("air");
    let send = format!("--bridge-arg=--send={down}");
    let flight = fly_bridged(
        &air,
        &out_air,
        &scenario,
        &air_s,
        &ground_s,
        &[&send, "--bridge-arg=--receive=rop/gcs/commands"],
    );
    // The aircraft's planner listens for commands once the run is up.
    let clock = rop_bus::clock::Monotonic::start();
    while rop_bus::health::live_node_names(&air.config()).map_or(0, |n| n.len()) < 8 {
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "the aircraft never came up"
        );
        rop_bus::clock::sleep(Duration::from_millis(20));
    }
    wait_subscribers(&air, &rop_contracts::names::GCS_COMMANDS, 3);
    // The ground bridge reads the commands, besides the ground station itself (they have
    // no history: one typed before the bridge subscribed would be gone).
    wait_subscribers(&ground, &rop_contracts::names::GCS_COMMANDS, 2);
    // What the ground station logs, read as it comes: `status` is typed again until it
    // names the datalink (it may be typed before the station has heard its bridge).
    let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let reader = {
        let mut err = gcs.child.stderr.take().expect("stderr");
        let log = std::sync::Arc::clone(&log);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = std::io::Read::read(&mut err, &mut buf) {
                if n == 0 {
                    break;
                }
                log.lock()
                    .expect("log")
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        })
    };
    let stdin = gcs.child.stdin.as_mut().expect("stdin");
    stdin.write_all(b"replan 1\n").expect("typed");
    let want = format!("datalink={air_s} ");
    let clock = rop_bus::clock::Monotonic::start();
    while !log.lock().expect("log").contains(&want) {
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "the ground station never named the datalink: {}",
            log.lock().expect("log")
        );
        stdin.write_all(b"status\n").expect("typed");
        rop_bus::clock::sleep(Duration::from_millis(250));
    }
    let done = flight.wait(LIMIT).ok("rop run");
    let summary: serde_json::Value = serde_json::from_str(&done.stdout).expect("summary");
    term(gcs.pid());
    gcs.wait(LIMIT).ok("ground gcs");
    reader.join().expect("the log reader");
    // `status` named the datalink to the aircraft's bridge.
    let station = log.lock().expect("log").clone();
    assert!(station.contains(&want), "{station}");
    term(bridge_g.pid());
    bridge_g.wait(LIMIT).ok("ground bridge");

    let planner = json(&out_air.join("planner.json"));
    let replans = planner["replans"].as_array().cloned().unwrap_or_default();
    let ours: Vec<_> = replans
        .iter()
        .filter(|r| r["segment"] == 1 && r["reason"] == "operator")
        .collect();
    let seen = json(&gcs_out.join("gcs.json"));
    assert_eq!(
        ours.len(),
        1,
        "one operator replan of segment 1: {replans:?}; aircraft bridge {}; ground commands {}",
        summary["bridge"],
        seen["commands"]
    );
    assert_eq!(ours[0]["valid"], true, "{:?}", ours[0]);
    assert_eq!(
        summary["bridge"]["received"]["services"]["rop/gcs/commands"]["published"], 1,
        "{}",
        summary["bridge"]
    );
    // The ground station saw the segment planned for its command.
    let plans = seen["plans"].as_array().cloned().unwrap_or_default();
    assert!(
        plans
            .iter()
            .any(|p| p["segment"] == 1 && p["request_id"] == ours[0]["request_id"]),
        "the ground got the plan: {plans:?}"
    );
    // And watched the datalink: one, up, with the aircraft's bridge hearing the ground's.
    let links = seen["links"].as_object().cloned().unwrap_or_default();
    assert_eq!(links.len(), 1, "{links:?}");
    let link = links.values().next().cloned().unwrap_or_default();
    assert_eq!(link["last"]["up"], 1, "{link}");
    assert_eq!(link["last"]["peer_hears_us"], 1, "{link}");
    assert_eq!(link["stale"], false, "{link}");
    air.assert_clean();
    ground.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}
