//! The datalink's security, multi-process: an aircraft's bridge on mutual TLS with the
//! link's CA and its access control, attacked by peers of the test's own (Zenoh sessions):
//! one without a certificate, one with a certificate of another CA, the ground publishing
//! what only the aircraft may, the other aircraft computer publishing commands, and garbage
//! bytes sent to its port. None of it reaches the aircraft's bus; the genuine ground and
//! aircraft are heard before and after.

use crate::common::link;
use crate::common::wait_subscribers;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::common::{self, Run, s, spawn, term};
use link::{cdr, encoding, free_port, link_name, make_certs, session, wait_matched};
use rop_bus::bus::{Bus, RunId};
use rop_contracts::msg::{ExtMan1, GcsCommand, Header, Message};
use rop_contracts::names::{EXTMAN1, GCS_COMMANDS};
use zenoh::Wait;

const LIMIT: Duration = Duration::from_secs(120);

fn tmp(name: &str) -> PathBuf {
    common::tmp_dir(&format!("link-{name}"))
}

fn header(seq: u64, source: u64) -> Header {
    Header {
        seq,
        tick: seq,
        time_ns: seq * 10_000_000,
        source,
    }
}

#[test]
fn peers_without_the_right_certificate_or_role_are_refused_and_the_link_goes_on() {
    let dir = tmp("refused");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1,onboard2");
    // Another CA, with a certificate that claims to be the ground.
    let evil = make_certs(&dir.join("evil"), "gcs");
    let ca = certs.join("ca.pem");
    let cert = |d: &Path, h: &str| (d.join(format!("{h}.pem")), d.join(format!("{h}.key")));
    let air = Run::new("lkair");
    let link = link_name("sec");
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let report = dir.join("air.json");
    let bridge = spawn(
        "aircraft bridge",
        &[
            "bridge",
            "--run",
            &air.id,
            "--link",
            &link,
            "--host",
            "onboard1",
            "--listen",
            &endpoint,
            "--certs",
            s(&certs),
            "--receive",
            "rop/gcs/commands,rop/vehicle/extman1",
            "--report",
            s(&report),
        ],
    );
    let bus = Bus::new(&RunId::new(&air.id).expect("id"), "watcher").expect("bus");
    let clock = rop_bus::clock::Monotonic::start();
    let mut commands = loop {
        // The bridge creates the service with rop's settings; open it once it exists.
        match live::exists(&air, GCS_COMMANDS.name) {
            true => break bus.subscriber(&GCS_COMMANDS).expect("subscriber"),
            false => {
                assert!(clock.elapsed() < Duration::from_secs(60), "no bridge");
                rop_bus::clock::sleep(Duration::from_millis(20));
            }
        }
    };
    let mut extman1 = bus.subscriber(&EXTMAN1).expect("subscriber");
    wait_subscribers(&air, &GCS_COMMANDS, 1);
    let key_cmd = format!("rop/{link}/gcs/commands");
    let key_e1 = format!("rop/{link}/vehicle/extman1");
    let cmd = |id: u64| GcsCommand {
        id,
        kind: 1,
        arg: 1,
    };
    let e1 = ExtMan1::default();
    const INTRUDER: u64 = 0xbad;
    // 1. No certificate: TLS refuses the connection; nothing is ever matched.
    let (g_cert, g_key) = cert(&certs, "gcs");
    let (e_cert, e_key) = cert(&evil, "gcs");
    let (o_cert, o_key) = cert(&certs, "onboard2");
    let bare = session(&endpoint, Some((&ca, None)));
    // 2. A certificate of another CA.
    let forged = session(&endpoint, Some((&ca, Some((&e_cert, &e_key)))));
    for (who, z) in [("no certificate", &bare), ("another CA", &forged)] {
        let p = z
            .declare_publisher(key_cmd.clone())
            .wait()
            .expect("publisher");
        assert!(
            !wait_matched(&p, Duration::from_secs(3)),
            "{who}: connected and saw the aircraft's subscription"
        );
        p.put(cdr(&header(1, INTRUDER), &cmd(666)))
            .encoding(encoding(GcsCommand::TYPE_NAME))
            .wait()
            .expect("put");
    }
    // 3. The ground's genuine certificate, publishing what only the aircraft may (the
    // autopilot's command stream); 4. the other aircraft computer's, publishing commands.
    let ground = session(&endpoint, Some((&ca, Some((&g_cert, &g_key)))));
    let onboard2 = session(&endpoint, Some((&ca, Some((&o_cert, &o_key)))));
    let g_e1 = ground
        .declare_publisher(key_e1.clone())
        .wait()
        .expect("publisher");
    let o_cmd = onboard2
        .declare_publisher(key_cmd.clone())
        .wait()
        .expect("publisher");
    assert!(
        wait_matched(&g_e1, Duration::from_secs(60)),
        "the ground never connected"
    );
    assert!(
        wait_matched(&o_cmd, Duration::from_secs(60)),
        "onboard2 never connected"
    );
    g_e1.put(cdr(&header(1, INTRUDER), &e1))
        .encoding(encoding(ExtMan1::TYPE_NAME))
        .wait()
        .expect("put");
    o_cmd
        .put(cdr(&header(1, INTRUDER), &cmd(667)))
        .encoding(encoding(GcsCommand::TYPE_NAME))
        .wait()
        .expect("put");
    // 5. Garbage bytes to the port: the TLS handshake fails, the connection is closed.
    {
        let mut sock = std::net::TcpStream::connect(("127.0.0.1", port)).expect("the port is open");
        sock.set_read_timeout(Some(Duration::from_secs(10)))
            .expect("timeout");
        let junk: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        let _ = sock.write_all(&junk);
        let mut buf = [0u8; 4096];
        let mut total = 0;
        while let Ok(n) = sock.read(&mut buf) {
            if n == 0 {
                break;
            }
            total += n;
            assert!(total < 1 << 20, "the bridge keeps answering garbage");
        }
    }
    // The genuine ground and aircraft, after all that: their samples arrive.
    let g_cmd = ground
        .declare_publisher(key_cmd.clone())
        .wait()
        .expect("publisher");
    let o_e1 = onboard2
        .declare_publisher(key_e1.clone())
        .wait()
        .expect("publisher");
    assert!(wait_matched(&g_cmd, Duration::from_secs(60)));
    assert!(wait_matched(&o_e1, Duration::from_secs(60)));
    g_cmd
        .put(cdr(&header(1, 0x9c5), &cmd(1)))
        .encoding(encoding(GcsCommand::TYPE_NAME))
        .wait()
        .expect("put");
    o_e1.put(cdr(&header(1, 0x0b2), &e1))
        .encoding(encoding(ExtMan1::TYPE_NAME))
        .wait()
        .expect("put");
    let clock = rop_bus::clock::Monotonic::start();
    let (mut got_cmd, mut got_e1) = (Vec::new(), Vec::new());
    while got_cmd.is_empty() || got_e1.is_empty() {
        while let Some(r) = commands.receive().expect("receive") {
            got_cmd.push((*r.header(), *r.payload()));
        }
        while let Some(r) = extman1.receive().expect("receive") {
            got_e1.push(*r.header());
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "the genuine samples never arrived: {got_cmd:?} {got_e1:?}"
        );
        rop_bus::clock::sleep(Duration::from_millis(10));
    }
    // A moment for anything else to arrive, were it to.
    rop_bus::clock::sleep(Duration::from_millis(500));
    while let Some(r) = commands.receive().expect("receive") {
        got_cmd.push((*r.header(), *r.payload()));
    }
    while let Some(r) = extman1.receive().expect("receive") {
        got_e1.push(*r.header());
    }
    assert_eq!(got_cmd.len(), 1, "{got_cmd:?}");
    assert_eq!((got_cmd[0].0.source, got_cmd[0].1.id), (0x9c5, 1));
    assert_eq!(got_e1.len(), 1, "{got_e1:?}");
    assert_eq!(got_e1[0].source, 0x0b2);
    for z in [bare, forged, ground, onboard2] {
        let _ = z.close().wait();
    }
    drop((g_e1, o_cmd, g_cmd, o_e1));
    term(bridge.pid());
    let done = bridge.wait(LIMIT).ok("aircraft bridge");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("json");
    // Zenoh refused the rest before rop saw it: the bridge received the two genuine ones.
    assert_eq!(r["received"]["samples"], 2, "{}", r["received"]);
    assert_eq!(r["received"]["published"], 2, "{}", r["received"]);
    assert_eq!(r["security"], "tls");
    // And counted what it refused: the two peers' handshakes (each retried) and the
    // garbage; the ground's put on the aircraft's key and onboard2's on the commands.
    let z = &r["refused_by_zenoh"];
    let n = |k: &str| z[k].as_u64().unwrap_or(0);
    assert!(n("connections") >= 3, "{z}");
    assert!(n("puts") >= 2, "{z}");
    assert_eq!(n("declarations"), 0, "{z}");
    assert!(
        done.stderr.contains("Zenoh refused"),
        "the refusals are logged: {}",
        done.stderr
    );
    let peers = r["link"]["peers"].as_object().cloned().unwrap_or_default();
    assert!(
        peers.keys().all(|h| h == "gcs" || h == "onboard2"),
        "{peers:?}; {}",
        done.stderr
    );
    drop((commands, extman1, bus));
    air.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

mod live {
    /// Whether service `name` of the run exists.
    pub fn exists(run: &super::Run, name: &str) -> bool {
        rop_record::live::discover(&run.config())
            .map(|l| l.iter().any(|i| i.name == name))
            .unwrap_or(false)
    }
}
