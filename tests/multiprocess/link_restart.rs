//! A bridge killed (SIGKILL) and started again, on either side of the link: the link comes
//! back, every ground command sent while both sides were up reaches the aircraft's bus
//! once and in order, and none sent while a side was down is published aboard later (the
//! aircraft cannot act on a stale command). Two runs on loopback stand for the two hosts,
//! mutual TLS with the link's certificates.

use crate::common::commands;
use crate::common::link;

use std::path::PathBuf;
use std::time::Duration;

use crate::common::{Proc, Run, s, signal, spawn, term};
use commands::{Aboard, Ground, PROBE, wait_link};
use link::{free_port, link_name, make_certs};
use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_contracts::names::LINK_STATUS;

const LIMIT: Duration = Duration::from_secs(120);

#[test]
fn a_bridge_killed_and_restarted_delivers_nothing_twice_and_nothing_stale() {
    let dir: PathBuf = std::env::temp_dir().join(format!("rop-restart-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let (air, ground) = (Run::new("rsair"), Run::new("rsgnd"));
    let link = link_name("restart");
    let port = free_port();
    let common = |run: &Run, host: &str| -> Vec<String> {
        [
            "bridge",
            "--run",
            &run.id,
            "--link",
            &link,
            "--host",
            host,
            "--certs",
            s(&certs),
            "--link-timeout-s",
            "1",
        ]
        .map(String::from)
        .to_vec()
    };
    let air_bridge = |n: u32| -> Proc {
        let mut a = common(&air, "onboard1");
        a.extend(
            [
                &format!("--listen=tls/127.0.0.1:{port}"),
                "--receive=rop/gcs/commands",
                "--report",
                s(&dir.join(format!("air{n}.json"))),
            ]
            .map(String::from),
        );
        spawn(
            &format!("aircraft bridge {n}"),
            &a.iter().map(String::as_str).collect::<Vec<_>>(),
        )
    };
    let ground_bridge = |n: u32| -> Proc {
        let mut a = common(&ground, "gcs");
        a.extend(
            [
                &format!("--connect=tls/127.0.0.1:{port}"),
                "--send=rop/gcs/commands",
                "--report",
                s(&dir.join(format!("ground{n}.json"))),
            ]
            .map(String::from),
        );
        spawn(
            &format!("ground bridge {n}"),
            &a.iter().map(String::as_str).collect::<Vec<_>>(),
        )
    };
    let air_bus = Bus::new(&RunId::new(&air.id).expect("id"), "aboard").expect("bus");
    let mut aboard = Aboard::on(&air_bus);
    let mut status = air_bus.subscriber(&LINK_STATUS).expect("link status");
    let ground_bus = Bus::new(&RunId::new(&ground.id).expect("id"), "ground").expect("bus");
    let mut g = Ground::on(&ground_bus);
    let mut wanted: Vec<u64> = Vec::new();
    let mut stale: Vec<u64> = Vec::new();
    let mut batch = |g: &mut Ground, aboard: &mut Aboard, first: u64| {
        for id in first..first + 5 {
            g.send(id);
            wanted.push(id);
        }
        aboard.wait_for(first + 4);
    };

    let a1 = air_bridge(1);
    let g1 = ground_bridge(1);
    wait_link(&mut status, "up", |v| v.up == 1);
    g.open(&mut aboard);
    batch(&mut g, &mut aboard, 1);

    // The ground's bridge dies; commands sent meanwhile go nowhere, now or later.
    signal(g1.pid(), "-9");
    g1.wait(LIMIT);
    wait_link(&mut status, "lost (ground bridge killed)", |v| v.up == 0);
    for id in 101..104 {
        g.send(id);
        stale.push(id);
    }
    let restarted = Monotonic::start();
    let g2 = ground_bridge(2);
    wait_link(&mut status, "back (ground bridge)", |v| v.up == 1);
    eprintln!(
        "the link came back {:?} after the ground bridge's restart",
        restarted.elapsed()
    );
    g.open(&mut aboard);
    batch(&mut g, &mut aboard, 6);

    // The aircraft's bridge dies; the same.
    signal(a1.pid(), "-9");
    a1.wait(LIMIT);
    // Nothing tells the aircraft's bus; the ground's bridge sees its peer go.
    rop_bus::clock::sleep(Duration::from_millis(1500));
    for id in 201..204 {
        g.send(id);
        stale.push(id);
    }
    drop(status);
    let restarted = Monotonic::start();
    let a2 = air_bridge(2);
    let mut status = air_bus.subscriber(&LINK_STATUS).expect("link status");
    wait_link(&mut status, "back (aircraft bridge)", |v| v.up == 1);
    eprintln!(
        "the link came back {:?} after the aircraft bridge's restart",
        restarted.elapsed()
    );
    g.open(&mut aboard);
    batch(&mut g, &mut aboard, 11);
    rop_bus::clock::sleep(Duration::from_millis(500));
    aboard.take();

    term(g2.pid());
    g2.wait(LIMIT).ok("ground bridge 2");
    term(a2.pid());
    a2.wait(LIMIT).ok("aircraft bridge 2");
    drop((aboard.sub, status, air_bus, g.publisher, ground_bus));

    let got = aboard.got;
    eprintln!("aboard: {got:?}");
    // Once each: the sequences aboard only grow (one publisher, numbered as it sent).
    assert!(
        got.windows(2).all(|w| w[0].0 < w[1].0),
        "a command was delivered twice or out of order: {got:?}"
    );
    let real: Vec<u64> = got.iter().map(|(_, i)| *i).filter(|i| *i < PROBE).collect();
    assert_eq!(real, wanted, "every command sent while linked, in order");
    for id in &stale {
        assert!(
            !real.contains(id),
            "stale command {id} was published aboard"
        );
    }
    air.assert_clean();
    ground.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}
