//! Captured bytes sent again: the ground's bridge reaches the aircraft's through a relay
//! that keeps every byte the ground sent (its TLS handshake and its commands); once it has
//! gone, those bytes are replayed to the aircraft's port on new connections. Nothing of
//! them is published aboard (a TLS session cannot be replayed), and the link works on for
//! the real ground.

use crate::common::commands;
use crate::common::link;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::common::{Proc, Run, s, spawn, term};
use commands::{Aboard, Ground, wait_link};
use link::{free_port, link_name, make_certs};
use rop_bus::bus::{Bus, RunId};
use rop_contracts::names::LINK_STATUS;

const LIMIT: Duration = Duration::from_secs(120);

/// Forwards one connection on `listener` to `to`, both ways, keeping what the client sent.
fn relay(listener: TcpListener, to: u16, kept: Arc<Mutex<Vec<u8>>>) {
    std::thread::spawn(move || {
        let Ok((client, _)) = listener.accept() else {
            return;
        };
        let Ok(server) = TcpStream::connect(("127.0.0.1", to)) else {
            return;
        };
        let (mut c_in, mut s_out) = (
            client.try_clone().expect("clone"),
            server.try_clone().expect("clone"),
        );
        std::thread::spawn(move || {
            let mut buf = [0u8; 65536];
            while let Ok(n) = c_in.read(&mut buf) {
                if n == 0 || s_out.write_all(&buf[..n]).is_err() {
                    break;
                }
                kept.lock().expect("lock").extend_from_slice(&buf[..n]);
            }
            let _ = s_out.shutdown(std::net::Shutdown::Both);
        });
        let (mut s_in, mut c_out) = (server, client);
        let mut buf = [0u8; 65536];
        while let Ok(n) = s_in.read(&mut buf) {
            if n == 0 || c_out.write_all(&buf[..n]).is_err() {
                break;
            }
        }
        let _ = c_out.shutdown(std::net::Shutdown::Both);
    });
}

/// Sends `bytes` on a new connection to `port` and reads what comes back until the other
/// side closes it (or 5 s); how many bytes came back.
fn replay(port: u16, bytes: &[u8]) -> usize {
    let Ok(mut c) = TcpStream::connect(("127.0.0.1", port)) else {
        return 0;
    };
    let _ = c.set_read_timeout(Some(Duration::from_secs(5)));
    let _ = c.write_all(bytes);
    let mut total = 0;
    let mut buf = [0u8; 65536];
    while let Ok(n) = c.read(&mut buf) {
        if n == 0 {
            break;
        }
        total += n;
    }
    total
}

#[test]
fn replayed_captured_bytes_publish_nothing_aboard() {
    let dir = std::env::temp_dir().join(format!("rop-replay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let (air, ground) = (Run::new("rpair"), Run::new("rpgnd"));
    let link = link_name("replay");
    let port = free_port();
    let listener = TcpListener::bind("127.0.0.1:0").expect("relay port");
    let relay_port = listener.local_addr().expect("addr").port();
    let kept = Arc::new(Mutex::new(Vec::new()));
    relay(listener, port, Arc::clone(&kept));
    let bridge = |run: &Run, host: &str, more: &[String]| -> Proc {
        let mut a: Vec<String> = [
            "bridge",
            "--run",
            &run.id,
            "--link",
            &link,
            "--host",
            host,
            "--certs",
            s(&certs),
        ]
        .map(String::from)
        .to_vec();
        a.extend_from_slice(more);
        spawn(
            &format!("{host} bridge"),
            &a.iter().map(String::as_str).collect::<Vec<_>>(),
        )
    };
    let report = dir.join("air.json");
    let air_bridge = bridge(
        &air,
        "onboard1",
        &[
            format!("--listen=tls/127.0.0.1:{port}"),
            "--receive=rop/gcs/commands".into(),
            format!("--report={}", s(&report)),
        ],
    );
    let air_bus = Bus::new(&RunId::new(&air.id).expect("id"), "aboard").expect("bus");
    let mut aboard = Aboard::on(&air_bus);
    let mut status = air_bus.subscriber(&LINK_STATUS).expect("link status");
    let ground_bus = Bus::new(&RunId::new(&ground.id).expect("id"), "ground").expect("bus");
    let mut g = Ground::on(&ground_bus);
    // The ground, through the relay: its commands arrive, and the relay keeps its bytes.
    let through = bridge(
        &ground,
        "gcs",
        &[
            format!("--connect=tls/127.0.0.1:{relay_port}"),
            "--send=rop/gcs/commands".into(),
        ],
    );
    wait_link(&mut status, "up", |v| v.up == 1);
    g.open(&mut aboard);
    for id in 1..=5 {
        g.send(id);
    }
    aboard.wait_for(5);
    term(through.pid());
    through.wait(LIMIT).ok("ground bridge (relayed)");
    wait_link(&mut status, "lost", |v| v.up == 0);
    aboard.take();
    let before = aboard.got.len();
    let captured = kept.lock().expect("lock").clone();
    assert!(
        captured.len() > 1000,
        "the relay kept {} bytes",
        captured.len()
    );

    // The captured bytes, whole and from the start, twice; then garbage after a valid-looking
    // start. Nothing of it is published aboard.
    let answered: Vec<usize> = [
        captured.clone(),
        captured.clone(),
        [&captured[..captured.len().min(600)], &[0x17u8; 4096][..]].concat(),
    ]
    .iter()
    .map(|b| replay(port, b))
    .collect();
    eprintln!(
        "replayed {} captured bytes; the aircraft's bridge answered {answered:?} bytes",
        captured.len()
    );
    rop_bus::clock::sleep(Duration::from_secs(1));
    aboard.take();
    assert_eq!(
        aboard.got.len(),
        before,
        "replayed bytes published commands aboard: {:?}",
        &aboard.got[before..]
    );

    // The real ground again, straight to the port: the link works on.
    let direct = bridge(
        &ground,
        "gcs",
        &[
            format!("--connect=tls/127.0.0.1:{port}"),
            "--send=rop/gcs/commands".into(),
        ],
    );
    wait_link(&mut status, "up again", |v| v.up == 1);
    g.open(&mut aboard);
    for id in 6..=10 {
        g.send(id);
    }
    aboard.wait_for(10);
    term(direct.pid());
    direct.wait(LIMIT).ok("ground bridge");
    term(air_bridge.pid());
    air_bridge.wait(LIMIT).ok("aircraft bridge");
    drop((aboard.sub, status, air_bus, g.publisher, ground_bus));

    let real: Vec<u64> = aboard
        .got
        .iter()
        .map(|(_, i)| *i)
        .filter(|i| *i < commands::PROBE)
        .collect();
    assert_eq!(real, (1..=10).collect::<Vec<_>>(), "{:?}", aboard.got);
    assert!(
        aboard.got.windows(2).all(|w| w[0].0 < w[1].0),
        "a command twice: {:?}",
        aboard.got
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("json");
    let published = r["received"]["published"].as_u64().unwrap_or(0);
    assert_eq!(published, aboard.got.len() as u64, "{r}");
    air.assert_clean();
    ground.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}
