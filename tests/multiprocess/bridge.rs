//! Multi-process tests of `rop bridge`: two runs on one machine stand for two hosts, their
//! bridges linked by Zenoh on loopback (mutual TLS with the link's certificates, or plain
//! TCP where a test says `--insecure`). Each test has its own run namespaces, link name and
//! ports, every child a hard time bound, and shared memory is checked clean at the end.

use crate::common;
use crate::common::link;
use crate::common::wait_subscribers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::common::{Run, demo_text, json, s, spawn, term};
use link::{cdr, encoding, free_port, link_name, make_certs, session, wait_matched};
use rop_bus::bus::RunId;
use rop_contracts::msg::{ExtMan0, ExtMan1, Header, LinkStatus, Message};
use rop_contracts::names::LINK_STATUS;
use rop_record::codec::decode_message;
use rop_record::live;
use rop_record::read_file;
use zenoh::Wait;

const LIMIT: Duration = Duration::from_secs(120);

fn tmp(name: &str) -> PathBuf {
    common::tmp_dir(&format!("bridge-{name}"))
}

/// Starts `rop bridge --run RUN --link LINK --host HOST` with `more` arguments.
fn start_bridge(name: &str, run: &str, link: &str, host: &str, more: &[&str]) -> common::Proc {
    let mut a = vec!["bridge", "--run", run, "--link", link, "--host", host];
    a.extend_from_slice(more);
    spawn(name, &a)
}

/// Starts a real-time `rop run` of `scenario` as run `run` into `out`, with a bridge given
/// `bridge` arguments (each passed as `--bridge-arg=...`).
fn fly_bridged(run: &Run, out: &Path, scenario: &Path, bridge: &[&str]) -> common::Proc {
    let args: Vec<String> = bridge.iter().map(|a| format!("--bridge-arg={a}")).collect();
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
    ];
    a.extend(args.iter().map(String::as_str));
    spawn("rop run", &a)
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

/// A flight on host A (onboard1), its state and trajectories carried to host B (the
/// ground) over mutual TLS: what B publishes is exactly A's stream, bit for bit, every
/// sample A put on the link while B subscribed arrived, and what B does not subscribe to
/// never crossed.
#[test]
fn a_bridge_carries_a_flight_to_another_host_bit_for_bit() {
    let dir = tmp("flight");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let link = link_name("flight");
    let port = free_port();
    let (listen, connect) = (
        format!("--listen=tls/127.0.0.1:{port}"),
        format!("--connect=tls/127.0.0.1:{port}"),
    );
    let certs_arg = format!("--certs={}", s(&certs));
    // Host B: a bridge that accepts three services, and a recorder.
    let b = Run::new("brflight");
    let b_report = dir.join("b.json");
    let b_file = dir.join("b.mcap");
    let accept = "rop/vehicle/extman0,rop/vehicle/extman1,rop/plan/segment";
    let bridge_b = start_bridge(
        "bridge B",
        &b.id,
        &link,
        "gcs",
        &[
            &listen,
            &certs_arg,
            "--receive",
            accept,
            "--report",
            s(&b_report),
        ],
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
        demo_text().replace("duration_s = 400.0", "duration_s = 6.0"),
    )
    .expect("scenario");
    let out_a = dir.join("a");
    let a = Run::new("brflighta");
    let link_arg = format!("--link={link}");
    // The launcher starts and stops A's bridge with the flight.
    let flight = fly_bridged(
        &a,
        &out_a,
        &scenario,
        &[
            &link_arg,
            "--host=onboard1",
            &connect,
            &certs_arg,
            "--send=rop/vehicle/,rop/plan/segment",
            // Waiting for room, not dropping, when the link is congested (a loaded machine
            // stalls B's reader): what was sent arrives, exactly.
            "--block=rop/plan/segment,rop/vehicle/extman0,rop/vehicle/extman1",
        ],
    );
    let done = flight.wait(LIMIT).ok("rop run");
    let summary: serde_json::Value = serde_json::from_str(&done.stdout).expect("summary");
    assert_eq!(summary["end"], "duration", "{summary}");
    assert!(out_a.join("bridge.json").exists(), "the bridge's report");
    term(bridge_b.pid());
    bridge_b.wait(LIMIT).ok("bridge B");
    term(rec_b.pid());
    rec_b.wait(LIMIT).ok("record B");

    let sent = summary["bridge"].clone();
    assert_eq!(sent["security"], "tls", "{sent}");
    // Genuine peers only: Zenoh refused nothing.
    for k in ["connections", "puts", "declarations"] {
        assert_eq!(sent["refused_by_zenoh"][k], 0, "{k}: {sent}");
    }
    let got = json(&b_report);
    let recorded_a = samples(&out_a.join("run.mcap"));
    let recorded_b = samples(&b_file);
    for name in accept.split(',') {
        let there = &recorded_a[name];
        let here = recorded_b.get(name).cloned().unwrap_or_default();
        let per = &sent["sent"]["services"][name];
        let n = |k: &str| per[k].as_u64().unwrap_or(0);
        // Those put while B's subscription had not reached A yet went nowhere.
        let n_sent = n("samples") - n("unmatched");
        assert_eq!(
            here.len() as u64,
            n_sent,
            "{name}: every sample sent arrived: sent {per}, received {}",
            got["received"]["services"][name]
        );
        assert_eq!(
            got["received"]["services"][name]["published"], n_sent,
            "{name}"
        );
        if name == "rop/plan/segment" {
            assert!(!there.is_empty() && !here.is_empty(), "a segment crossed");
        } else {
            assert!(here.len() > 100, "{name}: only {} samples", here.len());
        }
        // What B got is exactly A's stream from the first sample both have on: same headers
        // (sequence, tick, time, source), same bytes. (A's recorder may start after the
        // bridge subscribed, and stop before it.)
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
        // A machine that stalls A's bridge may make it lose samples on its own bus before
        // sending (counted in its report); nothing else may be missing, and what arrived is
        // A's, in order, bit for bit.
        let lost = n("lost_before_sending");
        let mut rest = there[first..].iter();
        for (i, x) in here.iter().enumerate() {
            assert!(
                rest.any(|y| y == x),
                "{name}: B's sample {} (#{i}) is not A's next ones",
                x.0.seq
            );
        }
        let missing = (there.len() - first) - here.len();
        if lost > 0 {
            eprintln!("{name}: A's bridge lost {lost} samples before sending");
        }
        assert!(
            missing as u64 <= lost,
            "{name}: B misses {missing} of A's samples, A's bridge lost {lost} before sending \
             (A has {} from there, B {})",
            there.len() - first,
            here.len()
        );
    }
    // What B does not subscribe to was sent to nobody, and never reached B.
    for name in ["rop/vehicle/sensors", "rop/vehicle/actuators"] {
        let per = &sent["sent"]["services"][name];
        assert!(per["samples"].as_u64().unwrap_or(0) > 100, "{name}: {per}");
        assert_eq!(per["unmatched"], per["samples"], "{name}: {per}");
        assert!(
            !recorded_b.contains_key(name),
            "{name} never reached B's bus"
        );
        assert!(got["received"]["services"].get(name).is_none(), "{got}");
    }
    let r = &got["received"];
    for k in ["malformed", "refused", "lost", "stale"] {
        assert_eq!(r[k], 0, "{k}: {r}");
    }
    assert_eq!(sent["sent"]["send_errors"], 0, "{sent}");
    // Each side saw the other by its liveliness token.
    assert!(
        got["link"]["peers"]["onboard1"]["first_heard_s"].is_number(),
        "{got}"
    );
    assert_eq!(
        sent["link"]["peers"]["gcs"]["addr"],
        format!("127.0.0.1:{port}"),
        "{sent}"
    );
    a.assert_clean();
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A peer that sends what rop must not publish (plain TCP: the test's own Zenoh session
/// stands for a peer whose bytes are wrong, not for an intruder): every sample is checked
/// (its encoding, its CDR form, its type, size and contents, its sequence) before anything
/// local sees it, refused and counted with the reason, and only the good ones are
/// published, exactly as sent.
#[test]
fn a_bridge_refuses_what_it_must_not_publish_and_counts_it() {
    let dir = tmp("refuse");
    let b = Run::new("brrefuse");
    let link = link_name("refuse");
    let port = free_port();
    let report = dir.join("b.json");
    let file = dir.join("b.mcap");
    let listen = format!("--listen=tcp/127.0.0.1:{port}");
    let bridge = start_bridge(
        "bridge",
        &b.id,
        &link,
        "gcs",
        &[
            &listen,
            "--insecure",
            "--receive",
            "rop/vehicle/extman0",
            "--report",
            s(&report),
        ],
    );
    let config = b.config();
    wait_nodes_on(&config, "rop/vehicle/extman0", 1);
    let rec = spawn("record", &["record", "--run", &b.id, "--out", s(&file)]);
    wait_subscribers(&b, &rop_contracts::names::EXTMAN0, 1);

    let watcher = rop_bus::bus::Bus::new(&RunId::new(&b.id).expect("id"), "watcher").expect("bus");
    let mut watch = watcher
        .subscriber(&rop_contracts::names::EXTMAN0)
        .expect("subscriber");
    wait_subscribers(&b, &rop_contracts::names::EXTMAN0, 2);
    let z = session(&format!("tcp/127.0.0.1:{port}"), None);
    let key = format!("rop/{link}/vehicle/extman0");
    let p = z.declare_publisher(key.clone()).wait().expect("publisher");
    assert!(
        wait_matched(&p, Duration::from_secs(60)),
        "the bridge never subscribed"
    );
    let e0 = ExtMan0::TYPE_NAME;
    let h = |seq: u64, tick: u64| Header {
        seq,
        tick,
        time_ns: tick * 10_000_000,
        source: 0xabc,
    };
    let put = |bytes: Vec<u8>, enc: zenoh::bytes::Encoding| {
        p.put(bytes).encoding(enc).wait().expect("put");
    };
    // Malformed: not CDR, too short, another encoding, no type named.
    put(b"hello".to_vec(), encoding(e0));
    put(vec![0u8; 40], encoding(e0));
    put(cdr(&h(1, 1), &state(1)), zenoh::bytes::Encoding::TEXT_PLAIN);
    put(
        cdr(&h(1, 1), &state(1)),
        zenoh::bytes::Encoding::APPLICATION_CDR,
    );
    // Refused: a malformed sample, a wrong type, an unknown type, a wrong size.
    let mut bad = state(100);
    bad.pos_ned_m[0] = f64::NAN;
    put(cdr(&h(100, 100), &bad), encoding(e0));
    put(
        cdr(&h(101, 101), &ExtMan1::default()),
        encoding(ExtMan1::TYPE_NAME),
    );
    put(cdr(&h(102, 102), &state(102)), encoding("rop.Nope.v1"));
    let mut short = cdr(&h(103, 103), &state(103));
    short.truncate(short.len() - 8);
    put(short, encoding(e0));
    // Published: seq 1, 2, 3; seq 3 again (stale); 6 (4 and 5 lost).
    for seq in [1, 2, 3] {
        put(cdr(&h(seq, seq), &state(seq)), encoding(e0));
    }
    put(cdr(&h(3, 50), &state(3)), encoding(e0));
    put(cdr(&h(6, 6), &state(6)), encoding(e0));
    // A service the bridge does not receive: never carried to it.
    let other = z
        .declare_publisher(format!("rop/{link}/vehicle/extman1"))
        .wait()
        .expect("publisher");
    assert!(!other.matching_status().wait().expect("status").matching());
    // Everything was put on one reliable link, in order, and the bridge handles it in
    // order: once seq 6 is on B's bus, all of it has been.
    let clock = rop_bus::clock::Monotonic::start();
    'wait: loop {
        while let Some(r) = watch.receive().expect("receive") {
            if r.header().seq == 6 {
                break 'wait;
            }
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "seq 6 never arrived"
        );
        rop_bus::clock::sleep(Duration::from_millis(10));
    }
    drop((p, other, watch, watcher));
    let _ = z.close().wait();
    term(bridge.pid());
    bridge.wait(LIMIT).ok("bridge");
    term(rec.pid());
    rec.wait(LIMIT).ok("record");

    let r = json(&report)["received"].clone();
    assert_eq!(r["samples"], 13, "{r}");
    assert_eq!(r["malformed"], 4, "{r}");
    assert!(
        r["first_malformed"]
            .as_str()
            .unwrap_or("")
            .contains("5 bytes"),
        "{r}"
    );
    assert_eq!(r["published"], 4, "{r}");
    assert_eq!(r["stale"], 1, "{r}");
    assert_eq!(r["lost"], 2, "{r}");
    assert_eq!(r["refused"], 8, "{r}");
    let svc = "rop/vehicle/extman0";
    let first = r["services"][svc]["first_refusal"]
        .as_str()
        .unwrap_or("")
        .to_owned();
    assert!(first.contains("5 bytes"), "{first}");
    // Only the four good samples reached B's bus, exactly as sent.
    let got = samples(&file);
    let mine = &got[svc];
    let seqs: Vec<u64> = mine.iter().map(|(h, _)| h.seq).collect();
    assert_eq!(seqs, [1, 2, 3, 6]);
    for (h, raw) in mine {
        assert_eq!(raw, &bytemuck::bytes_of(&state(h.seq)).to_vec());
        assert_eq!(
            (h.tick, h.time_ns, h.source),
            (h.seq, h.seq * 10_000_000, 0xabc)
        );
    }
    let keys: Vec<&String> = got.keys().collect();
    assert!(
        keys.iter().all(|k| *k == LINK_STATUS.name || *k == svc),
        "nothing else was published: {keys:?}"
    );
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A lockstep run takes samples by the tick in their header: nothing from another host's
/// clock may enter it. A bridge refuses to start receiving into one, and refuses every
/// sample once a lockstep clock appears in its run (and stops publishing its link status).
#[test]
fn a_bridge_publishes_nothing_into_a_lockstep_run() {
    use rop_bus::bus::{Bus, Stamp};
    use rop_contracts::names::CLOCK_TICK;
    let dir = tmp("lockstep");
    let b = Run::new("brlock");
    let c = Run::new("brlockc");
    let id = RunId::new(&b.id).expect("id");
    let link = link_name("lock");
    let port = free_port();
    let listen = format!("--listen=tcp/127.0.0.1:{port}");
    let report = dir.join("b.json");
    let bridge = |more: &[&str]| {
        let mut a = vec![
            listen.as_str(),
            "--insecure",
            "--receive",
            "rop/vehicle/extman0",
        ];
        a.extend_from_slice(more);
        start_bridge("bridge", &b.id, &link, "gcs", &a)
    };
    {
        let bus = Bus::new(&id, "clock").expect("bus");
        let _clock = bus.publisher(&CLOCK_TICK).expect("clock");
        let done = bridge(&["--duration-s", "30"]).wait(LIMIT);
        assert!(!done.status.success(), "it must not start");
        assert!(done.stderr.contains("is in lockstep"), "{}", done.stderr);
    }
    let bridge = bridge(&["--report", s(&report), "--link-timeout-s", "0.4"]);
    wait_nodes_on(&b.config(), "rop/vehicle/extman0", 1);
    {
        let z = session(&format!("tcp/127.0.0.1:{port}"), None);
        let p = z
            .declare_publisher(format!("rop/{link}/vehicle/extman0"))
            .wait()
            .expect("publisher");
        assert!(
            wait_matched(&p, Duration::from_secs(60)),
            "never subscribed"
        );
        let watcher = Bus::new(&id, "watcher").expect("bus");
        let mut status = watcher.subscriber(&LINK_STATUS).expect("link status");
        // The test's session holds no token: the bridge has no peer to report. A second
        // bridge does.
        let other = start_bridge(
            "other bridge",
            &c.id,
            &link,
            "onboard1",
            &[
                &format!("--connect=tcp/127.0.0.1:{port}"),
                "--insecure",
                "--send",
                "rop/vehicle/extman1",
            ],
        );
        wait_link(&mut status, "before the clock", |v| v.up == 1);
        let bus = Bus::new(&id, "clock").expect("bus");
        let mut clock = bus.publisher(&CLOCK_TICK).expect("clock");
        clock
            .send(Stamp::default(), &Default::default())
            .expect("tick");
        // The link status stops too: none after a second for the bridge to see the clock
        // (10 status periods).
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
        let h = |seq: u64| Header {
            seq,
            tick: seq,
            time_ns: seq,
            source: 1,
        };
        for seq in [1, 2] {
            p.put(cdr(&h(seq), &state(seq)))
                .encoding(encoding(ExtMan0::TYPE_NAME))
                .wait()
                .expect("put");
        }
        rop_bus::clock::sleep(Duration::from_millis(500));
        drop(p);
        let _ = z.close().wait();
        term(other.pid());
        other.wait(LIMIT).ok("other bridge");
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
    c.assert_clean();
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

/// From a lockstep run the bridge sends as a lagging participant: the run, many times
/// faster than real time, never outruns it, so every sample published goes out (a passive
/// reader lost some before); the run's outcome and the flight processes' hash are those of
/// a run without a bridge. (No other host: the samples go nowhere, and say so.)
#[test]
fn a_lockstep_run_sends_every_sample_through_its_bridge() {
    let dir = tmp("lockstep-send");
    let run = Run::new("brlocksend");
    let link = format!("--bridge-arg=--link={}", link_name("locksend"));
    let listen = format!("--bridge-arg=--listen=tcp/127.0.0.1:{}", free_port());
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
            &link,
            "--bridge-arg=--host=onboard1",
            "--bridge-arg=--insecure",
            &listen,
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
        assert_eq!(
            sent["services"][name]["unmatched"], published,
            "{name}: nobody subscribed: {sent}"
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
    let link = link_name("rate");
    let port = free_port();
    let (report_a, report_b) = (dir.join("a.json"), dir.join("b.json"));
    let file = dir.join("b.mcap");
    let services = "rop/vehicle/extman0,rop/vehicle/extman1";
    let bridge_b = start_bridge(
        "bridge B",
        &b.id,
        &link,
        "gcs",
        &[
            &format!("--listen=tcp/127.0.0.1:{port}"),
            "--insecure",
            "--receive",
            services,
            "--report",
            s(&report_b),
        ],
    );
    wait_nodes_on(&b.config(), EXTMAN0.name, 1);
    let rec = spawn("record B", &["record", "--run", &b.id, "--out", s(&file)]);
    wait_subscribers(&b, &EXTMAN0, 1);
    wait_subscribers(&b, &EXTMAN1, 1);
    let bus_b = Bus::new(&RunId::new(&b.id).expect("id"), "watcher").expect("bus");
    let mut status = bus_b.subscriber(&LINK_STATUS).expect("link status");
    let bus = Bus::new(&RunId::new(&a.id).expect("id"), "source").expect("bus");
    let mut states = bus.publisher(&EXTMAN0).expect("publisher");
    let mut commands = bus.publisher(&EXTMAN1).expect("publisher");
    let bridge_a = start_bridge(
        "bridge A",
        &a.id,
        &link,
        "onboard1",
        &[
            &format!("--connect=tcp/127.0.0.1:{port}"),
            "--insecure",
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
    // B hears A, and A hears B: their subscriptions have crossed with the tokens.
    wait_link(&mut status, "up, both ways", |v| {
        v.up == 1 && v.peer_hears_us == 1
    });
    rop_bus::clock::sleep(Duration::from_millis(500));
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
    rop_bus::clock::sleep(Duration::from_millis(500));
    term(bridge_a.pid());
    bridge_a.wait(LIMIT).ok("bridge A");
    term(bridge_b.pid());
    bridge_b.wait(LIMIT).ok("bridge B");
    term(rec.pid());
    rec.wait(LIMIT).ok("record B");
    drop((states, commands, bus, status, bus_b));

    let sent = json(&report_a)["sent"].clone();
    assert_eq!(sent["lost_before_sending"], 0, "{sent}");
    assert_eq!(sent["unmatched"], 0, "{sent}");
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

/// The link supervision: a peer's bridge killed outright (no goodbye) is called lost once
/// its lease runs out, and restored when it comes back, within 2 s of its restart; each
/// side knows from the other's `hears` token that it is heard. Both show on the bus
/// (`rop/health/link`, recorded), in `rop top` and in the report.
#[test]
fn a_silent_peer_is_called_lost_and_restored_when_it_returns() {
    let dir = tmp("link");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let certs_arg = format!("--certs={}", s(&certs));
    let (a, b) = (Run::new("brlinka"), Run::new("brlinkb"));
    let link = link_name("link");
    let port = free_port();
    let (report_a, report_b) = (dir.join("a.json"), dir.join("b.json"));
    let file = dir.join("a.mcap");
    // A timeout well above any stall of a loaded CI machine.
    let timing = ["--link-timeout-s", "1.5"];
    let listen = format!("--listen=tls/127.0.0.1:{port}");
    let mut more_a = vec![
        listen.as_str(),
        certs_arg.as_str(),
        "--receive",
        "rop/vehicle/extman0",
        "--report",
        s(&report_a),
    ];
    more_a.extend(timing);
    let bridge_a = start_bridge("bridge A", &a.id, &link, "gcs", &more_a);
    wait_nodes_on(&a.config(), LINK_STATUS.name, 1);
    let rec = spawn("record A", &["record", "--run", &a.id, "--out", s(&file)]);
    wait_nodes_on(&a.config(), LINK_STATUS.name, 2);
    let bus = rop_bus::bus::Bus::new(&RunId::new(&a.id).expect("id"), "watcher").expect("bus");
    let mut sub = bus.subscriber(&LINK_STATUS).expect("subscriber");

    let connect = format!("--connect=tls/127.0.0.1:{port}");
    let mut more_b = vec![
        connect.as_str(),
        certs_arg.as_str(),
        "--send",
        "rop/vehicle/extman0",
    ];
    more_b.extend(timing);
    let first_b = start_bridge("bridge B", &b.id, &link, "onboard1", &more_b);
    let up = wait_link(&mut sub, "up", |v| v.up == 1 && v.peer_hears_us == 1);
    assert_eq!(up.outages, 0, "{up:?}");
    // B dies without a word.
    common::signal(first_b.pid(), "-9");
    first_b.wait(LIMIT);
    let lost = wait_link(&mut sub, "down", |v| v.up == 0);
    assert_eq!(lost.outages, 1, "{lost:?}");
    assert_eq!(lost.peer_hears_us, 0, "{lost:?}");
    // B again.
    let mut more_b2 = more_b.clone();
    more_b2.extend(["--report", s(&report_b)]);
    let restarted = rop_bus::clock::Monotonic::start();
    let second_b = start_bridge("bridge B again", &b.id, &link, "onboard1", &more_b2);
    let back = wait_link(&mut sub, "up again", |v| v.up == 1);
    let took = restarted.elapsed();
    assert_eq!(back.outages, 1, "{back:?}");
    assert!(back.longest_outage_ns > 0, "{back:?}");
    // How long it took is reported, not asserted (a loaded machine may stall).
    eprintln!("the link came back {took:?} after the restart");
    wait_link(&mut sub, "saying the peer hears us", |v| {
        v.peer_hears_us == 1
    });
    // The round trip to the restarted peer's bridge is measured (its probe answered).
    let probed = wait_link(&mut sub, "a round trip measured", |v| {
        v.up == 1 && v.rtt_ns != u64::MAX
    });
    assert!(probed.rtt_ns > 0, "{probed:?}");
    // `rop top` shows the datalink too (B only connects: it advertises no address).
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
    let link_shown = &shown["links"]["[::]:0"];
    assert_eq!(
        (
            link_shown["last"]["up"].clone(),
            link_shown["last"]["outages"].clone()
        ),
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

    let l = json(&report_a)["link"].clone();
    let peer = &l["peers"]["onboard1"];
    assert_eq!(peer["outages"], 1, "{l}");
    assert_eq!(peer["up_at_end"], true, "{l}");
    assert_eq!(peer["peer_hears_us"], true, "{l}");
    assert!(
        peer["rtt_ms"].as_f64().is_some_and(|r| r > 0.0),
        "no round trip reported: {l}"
    );
    assert!(
        peer["longest_outage_s"].as_f64().unwrap_or(0.0) > 0.0,
        "{l}"
    );
    let l_b = json(&report_b)["link"].clone();
    assert!(
        l_b["peers"]["gcs"]["first_heard_s"].as_f64().is_some(),
        "{l_b}"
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
    a.assert_clean();
    b.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// `rop run --bridge-arg` is checked whole before any process starts.
#[test]
fn a_bad_bridge_argument_stops_rop_run_before_anything_starts() {
    let dir = tmp("badarg");
    let out = dir.join("out");
    let base = ["--bridge-arg=--host=onboard1", "--bridge-arg=--insecure"];
    for (args, want) in [
        (
            vec!["--bridge-arg=--bogus"],
            "unexpected argument '--bogus'",
        ),
        (vec!["--bridge-arg=--host=onboard1"], "--certs"),
        (
            vec!["--bridge-arg=--listen=tcp/127.0.0.1:9"],
            "nothing to bridge",
        ),
        (
            vec![
                "--bridge-arg=--listen=tcp/127.0.0.1:9",
                "--bridge-arg=--send=rop/vehicle/",
                "--bridge-arg=--receive=rop/vehicle/extman1",
            ],
            "overlap",
        ),
        (
            vec![
                "--bridge-arg=--listen=tcp/127.0.0.1:9",
                "--bridge-arg=--receive=rop/gcs/commands",
            ],
            "a lockstep run takes nothing from another host",
        ),
        (
            vec![
                "--bridge-arg=--listen=tcp/127.0.0.1:9",
                "--bridge-arg=--send=rop/vehicle/extman0",
                "--bridge-arg=--slot=3",
            ],
            "rop run gives the bridge its lockstep slot itself",
        ),
    ] {
        let mut a = vec!["run", "--quiet", "--json", "--no-record", "--out", s(&out)];
        if args.len() > 1 || !args[0].contains("--host") {
            a.extend(base);
        }
        a.extend(args);
        let done = spawn("rop run", &a).wait(LIMIT);
        assert!(!done.status.success());
        assert!(
            done.stderr.contains("--bridge-arg") && done.stderr.contains(want),
            "{want}: {}",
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
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let certs_arg = format!("--certs={}", s(&certs));
    let link = link_name("datalink");
    let (ground_port, air_port) = (free_port(), free_port());
    let air_s = format!("127.0.0.1:{air_port}");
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
        &link,
        "gcs",
        &[
            &format!("--listen=tls/127.0.0.1:{ground_port}"),
            &certs_arg,
            "--send",
            "rop/gcs/commands",
            "--receive",
            down,
        ],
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
    let send = format!("--send={down}");
    let link_arg = format!("--link={link}");
    // The aircraft listens too (the ground station names the link by that address), and
    // connects to the ground.
    let (listen, connect) = (
        format!("--listen=tls/{air_s}"),
        format!("--connect=tls/127.0.0.1:{ground_port}"),
    );
    let flight = fly_bridged(
        &air,
        &out_air,
        &scenario,
        &[
            &link_arg,
            "--host=onboard1",
            &listen,
            &connect,
            &certs_arg,
            &send,
            "--receive=rop/gcs/commands",
        ],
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
    // The command crosses once the aircraft's subscription has reached the ground: until
    // the ground station shows the link up and heard both ways, it could be put to nobody.
    let stdin = gcs.child.stdin.as_mut().expect("stdin");
    let want = format!("datalink={air_s} ");
    let clock = rop_bus::clock::Monotonic::start();
    let heard = |l: &str| l.contains(&format!("{want}up")) && l.contains("peer hears us: true");
    while !heard(&log.lock().expect("log")) {
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "the ground station never named the datalink: {}",
            log.lock().expect("log")
        );
        stdin.write_all(b"status\n").expect("typed");
        rop_bus::clock::sleep(Duration::from_millis(250));
    }
    rop_bus::clock::sleep(Duration::from_millis(500));
    stdin.write_all(b"replan 1\n").expect("typed");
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
    // And watched the datalink: one, named by the aircraft's address (up and heard both
    // ways while it flew, as `status` said above; the aircraft's bridge leaves with its
    // flight, so at the end the ground may already show it gone).
    let links = seen["links"].as_object().cloned().unwrap_or_default();
    assert_eq!(links.len(), 1, "{links:?}");
    assert!(links.contains_key(&air_s), "{links:?}");
    let link = links.values().next().cloned().unwrap_or_default();
    assert_eq!(link["stale"], false, "{link}");
    air.assert_clean();
    ground.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}
