//! The datalink over a serial line, multi-process: two bridges, the ground's and the
//! aircraft's, linked by Zenoh's serial transport over a pseudo-terminal pair that `socat`
//! makes (the stand-in for a radio modem), authenticated by the passwords `rop link certs`
//! wrote. Commands go up once and in order, state comes down counted; a ground with a
//! wrong password is refused when it opens the link, and the ground's genuine credentials
//! publishing state are refused by the access control.

use crate::common::commands;
use crate::common::link;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use crate::common::{self, Proc, Run, json, s, term};
use commands::{Aboard, Ground, PROBE, wait_link};
use link::{link_name, make_certs};
use rop_bus::bus::{Bus, RunId, Stamp};
use rop_bus::clock::Monotonic;
use rop_contracts::msg::ExtMan0;
use rop_contracts::names::{EXTMAN0, LINK_STATUS};

const LIMIT: Duration = Duration::from_secs(120);
/// The line's speed, as a radio modem's would be set (a pseudo-terminal ignores it).
const BAUD: u32 = 115_200;

/// A linked pseudo-terminal pair, `DIR/a` and `DIR/b`, the two ends of one serial line;
/// socat is stopped when it is dropped.
struct Line {
    socat: Child,
    a: PathBuf,
    b: PathBuf,
}

impl Line {
    fn new(dir: &Path) -> Self {
        let (a, b) = (dir.join("a"), dir.join("b"));
        let end = |p: &Path| format!("pty,raw,echo=0,link={}", s(p));
        let socat = Command::new("socat")
            .args(["-d", "-d", &end(&a), &end(&b)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot start socat ({e}): the serial link test needs it for its \
                     pseudo-terminal pair (apt-get install -y socat)"
                )
            });
        let mut line = Self { socat, a, b };
        let clock = Monotonic::start();
        while !(line.a.exists() && line.b.exists()) {
            if let Ok(Some(status)) = line.socat.try_wait() {
                panic!("socat ended ({status}) before making the pseudo-terminal pair");
            }
            assert!(
                clock.elapsed() < Duration::from_secs(30),
                "socat made no pseudo-terminal pair within 30 s"
            );
            rop_bus::clock::sleep(Duration::from_millis(10));
        }
        line
    }

    /// The Zenoh endpoint of one end.
    fn endpoint(end: &Path) -> String {
        format!("serial/{}#baudrate={BAUD}", s(end))
    }
}

impl Drop for Line {
    fn drop(&mut self) {
        let _ = self.socat.kill();
        let _ = self.socat.wait();
    }
}

/// `rop bridge --run RUN --link LINK --host HOST --certs CERTS` with `more`, its stderr
/// lines also sent to the returned channel as they come, and `RUST_LOG` set to `log`.
fn bridge(
    name: &str,
    (run, link, host, certs): (&Run, &str, &str, &Path),
    more: &[String],
    log: &str,
) -> (Proc, Receiver<String>) {
    let mut args: Vec<String> = [
        "bridge", "--run", &run.id, "--link", link, "--host", host, "--certs",
    ]
    .map(String::from)
    .to_vec();
    args.push(s(certs).to_owned());
    args.extend_from_slice(more);
    let mut child = common::rop()
        .args(&args)
        .env("RUST_LOG", log)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
    let (tx, rx) = channel();
    let err = child.stderr.take().expect("stderr is piped");
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let proc = Proc {
        name: name.to_owned(),
        child,
    };
    (proc, rx)
}

/// Waits (at most 60 s) for a stderr line containing `text`; returns every line read.
fn wait_stderr(lines: &Receiver<String>, who: &str, text: &str) -> Vec<String> {
    let clock = Monotonic::start();
    let mut seen = Vec::new();
    loop {
        let left = Duration::from_secs(60).saturating_sub(clock.elapsed());
        match lines.recv_timeout(left) {
            Ok(l) => {
                let hit = l.contains(text);
                seen.push(l);
                if hit {
                    return seen;
                }
            }
            Err(_) => panic!("{who} never logged {text:?} within 60 s; it logged:\n{seen:#?}"),
        }
    }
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

/// The ground connects over the serial line, the aircraft listens: the ground's commands
/// arrive aboard once each and in order, every state sample the aircraft sends after the
/// link is up arrives on the ground, and both sides' link status says the peer is up with
/// no IP address (a serial peer has none). The ground's bridge killed, the aircraft calls
/// the link lost when its lease runs out, and up again when the restarted one opens it.
#[test]
fn a_serial_link_carries_commands_up_and_state_down() {
    let dir = common::tmp_dir("link-serial");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    let line = Line::new(&dir);
    let (air, ground) = (Run::new("slair"), Run::new("slgnd"));
    let link = link_name("serial");
    let (air_report, ground_report) = (dir.join("air.json"), dir.join("ground.json"));
    // The aircraft's state service exists before its bridge looks for what to send.
    let air_bus = Bus::new(&RunId::new(&air.id).expect("id"), "aboard").expect("bus");
    let mut state_pub = air_bus.publisher(&EXTMAN0).expect("publisher");
    let (air_bridge, air_log) = bridge(
        "aircraft bridge",
        (&air, &link, "onboard1", &certs),
        &[
            format!("--listen={}", Line::endpoint(&line.a)),
            "--receive=rop/gcs/commands".into(),
            "--send=rop/vehicle/extman0".into(),
            "--block=rop/vehicle/extman0".into(),
            format!("--report={}", s(&air_report)),
        ],
        "warn",
    );
    let ground_bridge = |n: u32| {
        bridge(
            &format!("ground bridge {n}"),
            (&ground, &link, "gcs", &certs),
            &[
                format!("--connect={}", Line::endpoint(&line.b)),
                "--send=rop/gcs/commands".into(),
                "--receive=rop/vehicle/extman0".into(),
                format!("--report={}", s(&ground_report)),
            ],
            "warn",
        )
    };
    let (g1, ground_log) = ground_bridge(1);
    // Both say at start that the line is authenticated but not encrypted.
    for (who, log) in [("aircraft", &air_log), ("ground", &ground_log)] {
        wait_stderr(log, who, "neither encrypted nor integrity-protected");
    }
    let mut aboard = Aboard::on(&air_bus);
    let mut air_status = air_bus.subscriber(&LINK_STATUS).expect("link status");
    let ground_bus = Bus::new(&RunId::new(&ground.id).expect("id"), "ground").expect("bus");
    let mut g = Ground::on(&ground_bus);
    let mut state_sub = ground_bus.subscriber(&EXTMAN0).expect("subscriber");
    let mut ground_status = ground_bus.subscriber(&LINK_STATUS).expect("link status");
    // A serial peer shows no address: the unspecified IP and port 0.
    let no_addr =
        |v: &rop_contracts::msg::LinkStatus| v.up == 1 && v.peer_ip == [0; 16] && v.peer_port == 0;
    wait_link(&mut air_status, "up, the peer with no IP address", no_addr);
    wait_link(
        &mut ground_status,
        "up, the peer with no IP address",
        no_addr,
    );

    // Commands up.
    g.open(&mut aboard);
    let wanted: Vec<u64> = (1..=25).collect();
    for id in 1..=20 {
        g.send(id);
    }
    aboard.wait_for(20);

    // The ground's bridge dies without a word: the aircraft's lease runs out over the
    // line (lost), and the line takes the restarted ground (restored).
    common::signal(g1.pid(), "-9");
    g1.wait(LIMIT);
    wait_link(&mut air_status, "lost (ground bridge killed)", |v| {
        v.up == 0
    });
    let restarted = Monotonic::start();
    let (g2, _) = ground_bridge(2);
    wait_link(&mut air_status, "back (ground bridge restarted)", |v| {
        v.up == 1
    });
    eprintln!(
        "the serial link came back {:?} after the ground bridge's restart",
        restarted.elapsed()
    );
    wait_link(&mut ground_status, "up again on the ground", no_addr);
    g.open(&mut aboard);
    for id in 21..=25 {
        g.send(id);
    }
    aboard.wait_for(25);

    // State down: probes until one arrives, then a counted batch.
    let mut seq = 0;
    let clock = Monotonic::start();
    let probe_seq = 'probe: loop {
        seq += 1;
        state_pub
            .send(Stamp::default(), &state(seq))
            .expect("send state");
        let sent = Monotonic::start();
        while sent.elapsed() < Duration::from_millis(200) {
            if let Some(r) = state_sub.receive().expect("receive") {
                break 'probe r.header().seq;
            }
            rop_bus::clock::sleep(Duration::from_millis(10));
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "no state sample reached the ground within 60 s"
        );
    };
    let batch = 50u64;
    for _ in 0..batch {
        seq += 1;
        state_pub
            .send(Stamp::default(), &state(seq))
            .expect("send state");
    }
    let mut got: Vec<(u64, f64)> = Vec::new();
    let clock = Monotonic::start();
    while got.last().is_none_or(|(s, _)| *s < seq) {
        while let Some(r) = state_sub.receive().expect("receive") {
            got.push((r.header().seq, r.payload().pos_ned_m[0]));
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "the state batch never arrived whole: {} of {batch}, last {:?}",
            got.len(),
            got.last()
        );
        rop_bus::clock::sleep(Duration::from_millis(10));
    }
    // The batch: every sample after the one that got through first, in order, its payload
    // the one sent.
    let after: Vec<(u64, f64)> = got.into_iter().filter(|(s, _)| *s > probe_seq).collect();
    let want: Vec<(u64, f64)> = (probe_seq + 1..=seq).map(|s| (s, s as f64)).collect();
    assert_eq!(after.len() as u64, seq - probe_seq);
    assert_eq!(after, want, "the state batch as sent");

    rop_bus::clock::sleep(Duration::from_millis(500));
    aboard.take();
    term(g2.pid());
    g2.wait(LIMIT).ok("ground bridge 2");
    term(air_bridge.pid());
    air_bridge.wait(LIMIT).ok("aircraft bridge");
    let got = std::mem::take(&mut aboard.got);
    drop((aboard, air_status, state_pub, air_bus));
    drop((g, state_sub, ground_status, ground_bus));
    drop(line);

    assert!(
        got.windows(2).all(|w| w[0].0 < w[1].0),
        "a command was delivered twice or out of order: {got:?}"
    );
    let real: Vec<u64> = got.iter().map(|(_, i)| *i).filter(|i| *i < PROBE).collect();
    assert_eq!(real, wanted, "every command, once, in order");
    let (a, gr) = (json(&air_report), json(&ground_report));
    assert_eq!(a["security"], "tls+usrpwd", "{a}");
    assert_eq!(gr["security"], "tls+usrpwd", "{gr}");
    assert_eq!(
        a["received"]["published"],
        got.len() as u64,
        "{}",
        a["received"]
    );
    assert_eq!(a["received"]["refused"], 0, "{}", a["received"]);
    // Two outages: the ground's bridge killed, and the restarted one's orderly stop
    // before the aircraft's.
    assert_eq!(a["link"]["outages"], 2, "{}", a["link"]);
    assert_eq!(
        a["link"]["peers"]["gcs"]["up_at_end"], false,
        "{}",
        a["link"]
    );
    // The ground counted what it published: every state sample that reached it.
    let published = gr["received"]["published"].as_u64().unwrap_or(0);
    assert!(published > batch, "{}", gr["received"]);
    assert_eq!(gr["received"]["lost"], 0, "{}", gr["received"]);
    assert_eq!(
        gr["link"]["peers"]["onboard1"]["addr"],
        serde_json::Value::Null,
        "{gr}"
    );
    assert_eq!(
        a["link"]["peers"]["gcs"]["addr"],
        serde_json::Value::Null,
        "{a}"
    );
    air.assert_clean();
    ground.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}

/// On one serial line: a ground whose password is wrong is refused when it opens the link
/// (the aircraft's Zenoh says why; the link never comes up, nothing reaches the aircraft's
/// bus); then the ground with its genuine credentials links, and what it publishes that
/// only the aircraft may (state) is dropped by the aircraft's access control while its
/// commands arrive.
#[test]
fn a_wrong_password_and_a_ground_publishing_state_are_refused_on_a_serial_link() {
    let dir = common::tmp_dir("link-serial-refused");
    let certs = make_certs(&dir.join("certs"), "gcs,onboard1");
    // The same set-up but the ground's password.
    let wrong = dir.join("wrong");
    std::fs::create_dir_all(&wrong).expect("dir");
    for f in std::fs::read_dir(&certs).expect("certs") {
        let f = f.expect("entry").path();
        std::fs::copy(&f, wrong.join(f.file_name().expect("name"))).expect("copy");
    }
    std::fs::write(wrong.join("gcs.password"), "gcs:not-the-password\n").expect("write");
    let line = Line::new(&dir);
    let (air, ground) = (Run::new("srair"), Run::new("srgnd"));
    let link = link_name("serialrefused");
    let air_report = dir.join("air.json");
    let air_bus = Bus::new(&RunId::new(&air.id).expect("id"), "aboard").expect("bus");
    let (air_bridge, air_log) = bridge(
        "aircraft bridge",
        (&air, &link, "onboard1", &certs),
        &[
            format!("--listen={}", Line::endpoint(&line.a)),
            "--receive=rop/gcs/commands,rop/vehicle/extman0".into(),
            format!("--report={}", s(&air_report)),
        ],
        // Zenoh logs a refused open at debug level.
        "zenoh_transport=debug,warn",
    );
    let ground_bus = Bus::new(&RunId::new(&ground.id).expect("id"), "ground").expect("bus");
    let mut g = Ground::on(&ground_bus);
    // The ground's state service exists before its bridge looks for what to send.
    let mut state_pub = ground_bus.publisher(&EXTMAN0).expect("publisher");
    let ground_args = |report: &Path| -> Vec<String> {
        vec![
            format!("--connect={}", Line::endpoint(&line.b)),
            "--send=rop/gcs/commands,rop/vehicle/extman0".into(),
            format!("--report={}", s(report)),
        ]
    };
    let mut aboard = Aboard::on(&air_bus);
    let mut air_state = air_bus.subscriber(&EXTMAN0).expect("subscriber");
    let mut air_status = air_bus.subscriber(&LINK_STATUS).expect("link status");

    // 1. The wrong password: refused at open, on the aircraft's side.
    let impostor_report = dir.join("impostor.json");
    let (impostor, _impostor_log) = bridge(
        "ground bridge (wrong password)",
        (&ground, &link, "gcs", &wrong),
        &ground_args(&impostor_report),
        "warn",
    );
    g.send(666);
    wait_stderr(&air_log, "aircraft bridge", "Invalid password");
    g.send(667);
    // Refused again on its next try: the line is open to it, the password is not.
    wait_stderr(&air_log, "aircraft bridge", "Invalid password");
    term(impostor.pid());
    let done = impostor.wait(LIMIT).ok("ground bridge (wrong password)");
    let r = json(&impostor_report);
    assert_eq!(
        r["link"]["peers"].as_object().map(|p| p.len()),
        Some(0),
        "the impostor was linked: {r}; {}",
        done.stderr
    );
    aboard.take();
    assert!(aboard.got.is_empty(), "{:?}", aboard.got);
    assert!(
        air_status.receive().expect("receive").is_none(),
        "a link status"
    );
    assert!(
        air_state.receive().expect("receive").is_none(),
        "state aboard"
    );

    // 2. The genuine ground: linked; its commands arrive, its state does not.
    let ground_report = dir.join("ground.json");
    let (ground_bridge, _ground_log) = bridge(
        "ground bridge",
        (&ground, &link, "gcs", &certs),
        &ground_args(&ground_report),
        "warn",
    );
    wait_link(&mut air_status, "up (the genuine ground)", |v| v.up == 1);
    g.open(&mut aboard);
    let states = 20;
    for seq in 1..=states {
        state_pub
            .send(Stamp::default(), &state(seq))
            .expect("send state");
    }
    g.send(1);
    aboard.wait_for(1);
    // A moment for anything else to arrive, were it to.
    rop_bus::clock::sleep(Duration::from_millis(500));
    aboard.take();
    let mut state_aboard = 0;
    while air_state.receive().expect("receive").is_some() {
        state_aboard += 1;
    }
    term(ground_bridge.pid());
    ground_bridge.wait(LIMIT).ok("ground bridge");
    term(air_bridge.pid());
    air_bridge.wait(LIMIT).ok("aircraft bridge");
    let got = std::mem::take(&mut aboard.got);
    drop((aboard, air_state, air_status, air_bus));
    drop((g, state_pub, ground_bus));
    drop(line);

    assert_eq!(state_aboard, 0, "the ground's state was published aboard");
    let ids: Vec<u64> = got.iter().map(|(_, i)| *i).collect();
    assert!(!ids.contains(&666) && !ids.contains(&667), "{ids:?}");
    assert_eq!(ids.last(), Some(&1), "{ids:?}");
    // The ground put its state on the link to a subscriber, and the aircraft's Zenoh
    // dropped it before rop saw it: the aircraft received the commands alone.
    let gr = json(&ground_report);
    let sent = &gr["sent"]["services"]["rop/vehicle/extman0"];
    assert_eq!(sent["samples"], states, "{gr}");
    assert_eq!(sent["unmatched"], 0, "{gr}");
    let a = json(&air_report);
    // Both refusals counted aboard: the impostor's two opening attempts at least, and
    // each of the ground's state samples.
    let z = &a["refused_by_zenoh"];
    assert!(z["connections"].as_u64().is_some_and(|n| n >= 2), "{z}");
    assert_eq!(z["puts"], states, "{z}");
    assert_eq!(
        a["received"]["samples"],
        got.len() as u64,
        "{}",
        a["received"]
    );
    assert_eq!(
        a["received"]["published"],
        got.len() as u64,
        "{}",
        a["received"]
    );
    air.assert_clean();
    ground.assert_clean();
    let _ = std::fs::remove_dir_all(&dir);
}
