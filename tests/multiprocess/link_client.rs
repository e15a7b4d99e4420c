//! An independent client of the datalink: Python's `eclipse-zenoh` (installed by `.ci/run`;
//! missing, the test fails) with the ground's certificate subscribes to the aircraft's
//! state through its bridge, asks the link for the schema and decodes `ExtMan0` with it
//! through the reference ROS 2 decoder; without a certificate it gets nothing.

use crate::common::link;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::common::{self, Run, s, spawn, term};
use link::{free_port, link_name, make_certs};
use rop_bus::bus::{Bus, RunId, Stamp};
use rop_contracts::msg::ExtMan0;
use rop_contracts::names::EXTMAN0;
use wait_timeout::ChildExt;

const LIMIT: Duration = Duration::from_secs(120);

fn tmp(name: &str) -> PathBuf {
    common::tmp_dir(&format!("client-{name}"))
}

/// Runs the Python client; its JSON answer.
fn client(args: &[&str]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/zenoh_client.py");
    let mut child = Command::new("python3")
        .arg(&script)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3 (the client needs it, and eclipse-zenoh: .ci/run installs it)");
    let status = match child.wait_timeout(LIMIT).expect("wait") {
        Some(st) => st,
        None => {
            let _ = child.kill();
            panic!("the Python client did not finish within {LIMIT:?}");
        }
    };
    let mut out = String::new();
    let mut err = String::new();
    use std::io::Read;
    if let Some(mut o) = child.stdout.take() {
        let _ = o.read_to_string(&mut out);
    }
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    assert!(
        status.success(),
        "the Python client failed ({status}); is eclipse-zenoh installed \
         (`python3 -m pip install eclipse-zenoh==1.10.2`)? stderr:\n{err}"
    );
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"))
}

#[test]
fn a_python_zenoh_client_with_the_ground_certificate_decodes_the_aircraft_state() {
    let dir = tmp("python");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let air = Run::new("lkpy");
    let link = link_name("py");
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    // The aircraft: its state published at 50 Hz, and its bridge sending it.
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
            "--send",
            EXTMAN0.name,
        ],
    );
    let running = Arc::new(AtomicBool::new(true));
    let publishing = {
        let running = Arc::clone(&running);
        let id = RunId::new(&air.id).expect("id");
        std::thread::spawn(move || {
            let bus = Bus::new(&id, "state").expect("bus");
            let mut states = bus.publisher(&EXTMAN0).expect("publisher");
            let mut k = 0u64;
            while running.load(Ordering::Relaxed) {
                k += 1;
                let v = ExtMan0 {
                    time_s: k as f64 * 0.02,
                    pos_ned_m: [k as f64, -2.5, -120.0],
                    airspeed_mps: 31.5,
                    alt_m: 120.0,
                    maneuver: 3,
                    ..Default::default()
                };
                let stamp = Stamp {
                    tick: k,
                    time_ns: k * 20_000_000,
                };
                states.send(stamp, &v).expect("send");
                rop_bus::clock::sleep(Duration::from_millis(20));
            }
        })
    };
    let ca = certs.join("ca.pem");
    let (cert, key) = (certs.join("gcs.pem"), certs.join("gcs.key"));
    let with = client(&[
        &endpoint,
        &link,
        EXTMAN0.name,
        "10",
        "60",
        s(&ca),
        s(&cert),
        s(&key),
    ]);
    assert_eq!(with["schema_name"], "rop/msg/ExtMan0", "{with}");
    let schema = with["schema"].as_str().unwrap_or("");
    assert!(schema.contains("float64[3] pos_ned_m"), "{schema}");
    let got = with["samples"].as_array().cloned().unwrap_or_default();
    assert_eq!(got.len(), 10, "{with}");
    for smp in &got {
        assert_eq!(smp["encoding"], "application/cdr;rop.ExtMan0.v1", "{smp}");
        let f = &smp["fields"];
        // Decoded field by field from the schema: the values the aircraft published.
        let text = f.to_string();
        let find = |k: &str| -> serde_json::Value {
            fn walk(v: &serde_json::Value, k: &str) -> Option<serde_json::Value> {
                match v {
                    serde_json::Value::Object(m) => m
                        .get(k)
                        .cloned()
                        .or_else(|| m.values().find_map(|x| walk(x, k))),
                    _ => None,
                }
            }
            walk(f, k).unwrap_or_else(|| panic!("no field {k} in {text}"))
        };
        let pos = find("pos_ned_m");
        let n = pos[0].as_f64().expect("north");
        assert!(n >= 1.0 && n.fract() == 0.0, "{pos}");
        assert_eq!(pos[1], -2.5);
        assert_eq!(find("airspeed_mps"), 31.5);
        assert_eq!(find("maneuver"), 3);
        // (serde_json reads decimals to within an ulp.)
        let t = find("time_s").as_f64().expect("time");
        assert!((t - n * 0.02).abs() < 1e-12, "{t} {n}");
        assert_eq!(find("seq").as_u64(), Some(n as u64), "{text}");
    }
    // Without a certificate: no connection, no schema, no sample.
    let without = client(&[&endpoint, &link, EXTMAN0.name, "1", "5", s(&ca)]);
    assert_eq!(without["schema"], serde_json::Value::Null, "{without}");
    assert_eq!(
        without["samples"].as_array().map(Vec::len),
        Some(0),
        "{without}"
    );
    running.store(false, Ordering::Relaxed);
    publishing.join().expect("publisher thread");
    term(bridge.pid());
    bridge.wait(LIMIT).ok("aircraft bridge");
    air.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}
