//! The report's three computers as three network namespaces that the test makes (veth
//! pairs, 5 % random loss on every host's input by iptables): the ground station (gcs),
//! onboard1 (the plant and autopilot) and onboard2 (world database, planner,
//! interpolator), each its own `rop run --only ...` in real time, linked by their bridges
//! over Zenoh with mutual TLS (QUIC). The flight demo ends as on one host, every ground command
//! arrives once and in order on both aircraft hosts, and the link's losses are counted.
//! Where the namespaces or the loss cannot be made, the test fails and says why.

use crate::common;
use crate::common::link;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{Proc, Run, demo_text, s, spawn};
use link::make_certs;
use rop_record::codec::decode_message;
use rop_record::read_file;

/// Bound of each `rop run` of the split flight (the demo flies about 280 s in real time).
const FLIGHT_LIMIT: Duration = Duration::from_secs(900);
const LIMIT: Duration = Duration::from_secs(300);

/// Runs `ip`/`iptables` with `args`; the reason when it fails.
fn sh(cmd: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(cmd)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{cmd} {}: cannot run it: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{cmd} {}: {} {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Three namespaces, a veth pair between each two of them, and 5 % random loss on each
/// one's input; removed (with their links) when dropped.
struct Net {
    names: [String; 3],
    /// `addr[i][j]`: host i's address on its link to host j.
    addr: [[String; 3]; 3],
}

impl Net {
    fn make(tag: u32) -> Result<Self, String> {
        let names = [0, 1, 2].map(|i| format!("rop{tag}h{i}"));
        let net = 100 + tag % 100;
        // Made first, so that what is made is removed whatever fails after.
        let mut me = Self {
            names: names.clone(),
            addr: Default::default(),
        };
        for n in &names {
            let _ = sh("ip", &["netns", "del", n]);
            sh("ip", &["netns", "add", n])?;
            sh("ip", &["-n", n, "link", "set", "lo", "up"])?;
        }
        for (k, (i, j)) in [(0usize, 1usize), (0, 2), (1, 2)].into_iter().enumerate() {
            let (vi, vj) = (format!("r{tag}v{i}{j}"), format!("r{tag}v{j}{i}"));
            sh(
                "ip",
                &["link", "add", &vi, "type", "veth", "peer", "name", &vj],
            )?;
            for (h, v, last) in [(i, &vi, 1), (j, &vj, 2)] {
                let a = format!("10.{net}.{}.{last}", k + 1);
                sh("ip", &["link", "set", v, "netns", &names[h]])?;
                sh(
                    "ip",
                    &["-n", &names[h], "addr", "add", &format!("{a}/30"), "dev", v],
                )?;
                sh("ip", &["-n", &names[h], "link", "set", v, "up"])?;
                me.addr[h][if h == i { j } else { i }] = a;
            }
        }
        for n in &names {
            sh(
                "ip",
                &[
                    "netns",
                    "exec",
                    n,
                    "iptables",
                    "-A",
                    "INPUT",
                    "-m",
                    "statistic",
                    "--mode",
                    "random",
                    "--probability",
                    "0.05",
                    "-j",
                    "DROP",
                ],
            )?;
        }
        Ok(me)
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = sh("ip", &["netns", "del", n]);
        }
    }
}

/// Starts `rop ARGS` inside namespace `ns`.
fn spawn_in(ns: &str, name: &str, args: &[String]) -> Proc {
    let child = Command::new("ip")
        .args(["netns", "exec", ns, env!("CARGO_BIN_EXE_rop")])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
    Proc {
        name: name.to_owned(),
        child,
    }
}

/// Every sample of `topic` in a recording: (sequence, payload bytes).
fn recorded(file: &Path, topic: &str) -> Vec<(u64, Vec<u8>)> {
    let mut out = Vec::new();
    let report = read_file(file, |r, m| {
        let c = &r.channels[m.channel];
        if c.topic == topic {
            let (h, raw) = decode_message(&c.message_encoding, m.data).expect("decodable");
            out.push((h.seq, raw));
        }
    })
    .expect("readable recording");
    assert!(report.complete, "{}: {:?}", file.display(), report.damage);
    out
}

fn summary(done: &common::Done) -> serde_json::Value {
    serde_json::from_str(&done.stdout).expect("rop run --json prints its summary")
}

#[test]
fn the_flight_demo_flies_across_three_hosts_with_a_lossy_link() {
    let tag = std::process::id() % 100_000;
    let net = Net::make(tag).unwrap_or_else(|e| {
        panic!(
            "this test needs three network namespaces with veth pairs and iptables' \
             statistic match (root, the iproute2 and iptables tools): {e}"
        )
    });
    let dir = std::env::temp_dir().join(format!("rop-three-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1,onboard2");
    let scenario = dir.join("demo.toml");
    std::fs::write(&scenario, demo_text()).expect("scenario");

    // The reference: the same scenario on one host.
    let alone = spawn(
        "rop run (one host)",
        &[
            "run",
            "--quiet",
            "--json",
            "--no-record",
            "--out",
            s(&dir.join("alone")),
            s(&scenario),
        ],
    )
    .wait(LIMIT)
    .ok("rop run (one host)");
    let alone = summary(&alone);

    // gcs = 0, onboard1 = 1, onboard2 = 2.
    let hosts = ["gcs", "onboard1", "onboard2"];
    let runs = [Run::new("3hg"), Run::new("3ha"), Run::new("3hb")];
    let outs: Vec<PathBuf> = hosts.iter().map(|h| dir.join(h)).collect();
    let port = 7447;
    // QUIC, mutual TLS with the link's certificates (Zenoh's TLS-over-TCP link shares one
    // TLS session between its reading and writing tasks; with heavy traffic both ways, as
    // between the two onboard computers, it broke its links: docs/decisions.md).
    let tls = |a: &str| format!("quic/{a}:{port}");
    let listen = |h: usize| {
        let mut l: Vec<String> = (0..3)
            .filter(|j| *j != h)
            .map(|j| tls(&net.addr[h][j]))
            .collect();
        l.sort();
        l.join(",")
    };
    let share = |h: usize, only: &str, peers: usize, bridge: Vec<String>| -> Vec<String> {
        let mut a: Vec<String> = [
            "run",
            "--quiet",
            "--json",
            "--realtime",
            "--run",
            &runs[h].id,
            "--out",
            s(&outs[h]),
            "--only",
            only,
            "--await-peers",
            &peers.to_string(),
            s(&scenario),
        ]
        .map(String::from)
        .to_vec();
        let mut b = vec![
            format!("--host={}", hosts[h]),
            format!("--certs={}", s(&certs)),
            format!("--listen={}", listen(h)),
            "--link=three".to_owned(),
            // A host stalled for a second (a loaded test machine) is not a lost link.
            "--link-timeout-s=3".to_owned(),
        ];
        b.extend(bridge);
        a.extend(b.into_iter().map(|x| format!("--bridge-arg={x}")));
        a
    };
    // onboard2 first, then onboard1 once linked to it (the plant flies from its start),
    // then the ground once linked to both (its first command is due 2 s after its start).
    let b = spawn_in(
        &net.names[2],
        "onboard2",
        &share(
            2,
            "wdb,planner,interp",
            0,
            vec![
                format!("--connect={}", tls(&net.addr[1][2])),
                "--send=rop/vehicle/extman1,rop/plan/segment,rop/world/events".into(),
                "--block=rop/plan/segment,rop/world/events".into(),
                "--receive=rop/vehicle/extman0,rop/gcs/commands,rop/world/edits".into(),
            ],
        ),
    );
    let a = spawn_in(
        &net.names[1],
        "onboard1",
        &share(
            1,
            "sitl,autopilot",
            1,
            vec![
                "--send=rop/vehicle/extman0".into(),
                "--receive=rop/vehicle/extman1,rop/gcs/commands".into(),
            ],
        ),
    );
    let g = spawn_in(
        &net.names[0],
        "gcs",
        &share(
            0,
            "gcs",
            2,
            vec![
                format!(
                    "--connect={},{}",
                    tls(&net.addr[1][0]),
                    tls(&net.addr[2][0])
                ),
                "--send=rop/gcs/commands,rop/world/edits".into(),
                "--receive=rop/vehicle/extman0,rop/vehicle/extman1,rop/plan/segment,rop/world/events"
                    .into(),
            ],
        ),
    );
    let g = summary(&g.wait(FLIGHT_LIMIT).ok("gcs"));
    let a = summary(&a.wait(FLIGHT_LIMIT).ok("onboard1"));
    let b = summary(&b.wait(FLIGHT_LIMIT).ok("onboard2"));
    let [sg, sa, sb] = [&g, &a, &b];

    // The link's own figures, for the log.
    for (h, v) in hosts.iter().zip([sg, sa, sb]) {
        let r = &v["bridge"]["received"];
        let l = &v["bridge"]["link"];
        eprintln!(
            "{h}: received {} published {} lost {} stale {} refused {}; outages {} (longest {} s); per service: {}",
            r["samples"],
            r["published"],
            r["lost"],
            r["stale"],
            r["refused"],
            l["outages"],
            l["longest_outage_s"],
            serde_json::to_string(&r["services"]).unwrap_or_default()
        );
        assert_eq!(v["bridge"]["security"], "tls", "{h}");
    }
    // The single-host outcome: the mission (the ground's view), the segments flown (the
    // interpolator's, on onboard2) and the plant's end (onboard1).
    assert_eq!(alone["mission_complete"], true, "{alone}");
    assert_eq!(sg["mission_complete"], alone["mission_complete"], "{sg}");
    assert_eq!(sb["segments_flown"], alone["segments_flown"], "{sb}");
    assert_eq!(sa["end"], alone["end"], "{sa}");
    assert_eq!(sg["share_ended_by"], "mission complete", "{sg}");
    assert_eq!(sb["share_ended_by"], "mission complete", "{sb}");

    // Every ground command arrived once and in order: what each aircraft host's bus
    // carried is exactly what the ground station published.
    for topic in ["rop/gcs/commands", "rop/world/edits"] {
        let sent = recorded(&outs[0].join("run.mcap"), topic);
        let seqs: Vec<u64> = sent.iter().map(|(q, _)| *q).collect();
        assert_eq!(seqs, (1..=sent.len() as u64).collect::<Vec<_>>(), "{topic}");
        let wanted = if topic == "rop/gcs/commands" { 1 } else { 2 };
        for h in 1..3 {
            if wanted == 1 || h == wanted {
                let got = recorded(&outs[h].join("run.mcap"), topic);
                assert!(
                    got == sent,
                    "{topic} on {}: {:?}, the ground sent {seqs:?}",
                    hosts[h],
                    got.iter().map(|(q, _)| *q).collect::<Vec<_>>()
                );
                let r = &[sa, sb][h - 1]["bridge"]["received"]["services"][topic];
                assert_eq!(r["published"], sent.len(), "{topic} on {}: {r}", hosts[h]);
                for k in ["lost", "stale", "refused"] {
                    assert_eq!(r[k].as_u64().unwrap_or(0), 0, "{topic} {k}: {r}");
                }
            }
        }
        let out = &sg["bridge"]["sent"]["services"][topic];
        assert_eq!(out["samples"], sent.len(), "{topic}: {out}");
        assert_eq!(out["unmatched"].as_u64().unwrap_or(0), 0, "{topic}: {out}");
    }
    // Telemetry arrived, and what the link lost is counted (the sequence gaps).
    for (h, v, topic) in [
        (0, sg, "rop/vehicle/extman0"),
        (0, sg, "rop/vehicle/extman1"),
        (2, sb, "rop/vehicle/extman0"),
        (1, sa, "rop/vehicle/extman1"),
    ] {
        let r = &v["bridge"]["received"]["services"][topic];
        assert!(
            r["published"].as_u64().unwrap_or(0) > 1000,
            "{topic} on {}: {r}",
            hosts[h]
        );
        assert!(r["lost"].is_u64(), "{topic} on {}: {r}", hosts[h]);
    }
    for r in &runs {
        r.assert_clean();
    }
    drop(net);
    let _ = std::fs::remove_dir_all(&dir);
}
