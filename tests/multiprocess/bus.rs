//! Multi-process tests of the bus and the lockstep runtime: real `rop` processes, each test
//! in its own iceoryx2 namespace, each child under a hard time bound.

use crate::common;

use std::time::Duration;

use crate::common::{Run, rop, spawn};
use rop_bus::health;
use rop_contracts::msg::{self, Message, TypeVisitor};
use rop_testkit::selftest::{digest_line, pattern};

const LIMIT: Duration = Duration::from_secs(60);

struct Expected;
impl TypeVisitor for Expected {
    type Out = String;
    fn visit<T: Message>(self) -> String {
        digest_line(&pattern::<T>(1))
    }
}

#[test]
fn every_message_type_crosses_from_one_process_to_another_intact() {
    let run = Run::new("types");
    let recv = spawn("recv", &["selftest", "recv", "--run", &run.id]);
    let send = spawn(
        "send",
        &["selftest", "send", "--run", &run.id, "--seed", "1"],
    );
    let recv = recv.wait(LIMIT).ok("recv");
    send.wait(LIMIT).ok("send");
    let lines: Vec<&str> = recv.stdout.lines().collect();
    let expected: Vec<String> = msg::ALL_TYPES
        .iter()
        .filter(|(n, _)| *n != msg::Header::TYPE_NAME)
        .map(|(n, _)| msg::visit_type(n, Expected).expect("known type"))
        .collect();
    assert_eq!(
        lines.len(),
        expected.len(),
        "one line per type:\n{}",
        recv.stdout
    );
    for e in &expected {
        assert!(
            lines.contains(&e.as_str()),
            "missing or altered: {e}\ngot:\n{}",
            recv.stdout
        );
    }
    run.assert_clean();
}

#[test]
fn a_service_of_another_type_is_refused_with_a_clear_error() {
    let run = Run::new("mismatch");
    let svc = "rop/selftest/mismatch";
    let mut hold = spawn(
        "hold",
        &[
            "selftest",
            "hold",
            "--run",
            &run.id,
            "--service",
            svc,
            "--type",
            "ExtMan0",
            "--secs",
            "30",
        ],
    );
    hold.wait_for_line("holding", LIMIT);
    let out = common::fixture()
        .args([
            "selftest",
            "open",
            "--run",
            &run.id,
            "--service",
            svc,
            "--type",
            "ExtMan1",
        ])
        .output()
        .expect("run open");
    let (status, err) = (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(!status.success(), "opening with the wrong type must fail");
    assert!(err.contains(svc), "names the service: {err}");
    assert!(
        err.contains("rop.ExtMan1.v1") && err.contains("rop.ExtMan0.v1"),
        "names both types: {err}"
    );
    assert!(err.contains("136 bytes"), "names the size found: {err}");
    // The right type opens fine.
    let ok = common::fixture()
        .args([
            "selftest",
            "open",
            "--run",
            &run.id,
            "--service",
            svc,
            "--type",
            "ExtMan0",
        ])
        .output()
        .expect("run open");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    unsafe_kill(hold.pid(), 15);
    hold.wait(LIMIT).ok("hold");
    run.assert_clean();
}

fn unsafe_kill(pid: u32, sig: i32) {
    let status = std::process::Command::new("kill")
        .args([format!("-{sig}"), pid.to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
}

fn lockstep_run(tag: &str, ticks: u64, jitter_us: u64) -> Vec<String> {
    let run = Run::new(tag);
    let dir = std::env::temp_dir().join(format!("rop-{}", run.id));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let ticks_s = ticks.to_string();
    let jit = jitter_us.to_string();
    let mut nodes = Vec::new();
    for slot in 0..3 {
        let log = dir.join(format!("node{slot}.log"));
        let seed = format!("{}", 1000 + slot);
        nodes.push((
            log.clone(),
            spawn(
                &format!("node{slot}"),
                &[
                    "selftest",
                    "lockstep-node",
                    "--run",
                    &run.id,
                    "--slot",
                    &slot.to_string(),
                    "--jitter-us",
                    &jit,
                    "--seed",
                    &seed,
                    "--log",
                    log.to_str().expect("utf8"),
                ],
            ),
        ));
    }
    let master = spawn(
        "master",
        &[
            "selftest",
            "lockstep-master",
            "--run",
            &run.id,
            "--participants",
            "3",
            "--ticks",
            &ticks_s,
            "--jitter-us",
            &jit,
        ],
    );
    master.wait(LIMIT).ok("master");
    let mut logs = Vec::new();
    for (log, p) in nodes {
        p.wait(LIMIT).ok("node");
        logs.push(std::fs::read_to_string(&log).expect("node log"));
    }
    let _ = std::fs::remove_dir_all(&dir);
    run.assert_clean();
    logs
}

#[test]
fn three_participants_with_random_delays_give_byte_identical_logs() {
    let ticks = 10_000;
    let a = lockstep_run("ls-a", ticks, 60);
    let b = lockstep_run("ls-b", ticks, 60);
    for (slot, (la, lb)) in a.iter().zip(&b).enumerate() {
        let lines: Vec<&str> = la.lines().collect();
        assert_eq!(lines.len() as u64, ticks, "slot {slot}: one line per tick");
        // Tick 0 sees nothing (nothing was published before it); every later tick sees
        // exactly the three samples of the tick before: the one-tick rule, never same-tick.
        assert!(lines[0].starts_with("0 0 "), "{}", lines[0]);
        for l in &lines[1..] {
            assert_eq!(l.split(' ').nth(1), Some("3"), "slot {slot}: {l}");
        }
        assert!(la == lb, "slot {slot}: the two runs differ");
    }
    assert_ne!(a[0], a[1], "different slots have different states");
}

#[test]
fn a_killed_participant_is_detected_the_others_go_on_and_it_is_cleaned() {
    let run = Run::new("kill");
    let dir = std::env::temp_dir().join(format!("rop-{}", run.id));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let mut nodes = Vec::new();
    for slot in 0..3 {
        let log = dir.join(format!("node{slot}.log"));
        nodes.push((
            log.clone(),
            spawn(
                &format!("node{slot}"),
                &[
                    "selftest",
                    "lockstep-node",
                    "--run",
                    &run.id,
                    "--slot",
                    &slot.to_string(),
                    "--jitter-us",
                    "100",
                    "--log",
                    log.to_str().expect("utf8"),
                ],
            ),
        ));
    }
    let master = spawn(
        "master",
        &[
            "selftest",
            "lockstep-master",
            "--run",
            &run.id,
            "--participants",
            "3",
            "--ticks",
            "6000",
            "--json",
        ],
    );
    // Let the run get going, then kill slot 1 hard.
    let victim = nodes.remove(1);
    let mut waited = 0;
    while waited < 100
        && rop_bus::health::live_node_names(&run.config())
            .map(|n| n.len())
            .unwrap_or(0)
            < 4
    {
        rop_bus::clock::sleep(Duration::from_millis(50));
        waited += 1;
    }
    rop_bus::clock::sleep(Duration::from_millis(300));
    unsafe_kill(victim.1.pid(), 9);
    let killed = victim.1.wait(LIMIT);
    assert!(!killed.status.success());
    let m = master.wait(LIMIT).ok("master");
    let report: serde_json::Value = serde_json::from_str(m.stdout.trim()).expect("master json");
    let all = report["departures"].as_array().expect("departures");
    let deps: Vec<_> = all.iter().filter(|d| d["died"] == true).collect();
    assert_eq!(deps.len(), 1, "exactly one death: {report}");
    // The survivors left normally at the stop tick.
    assert_eq!(
        all.iter()
            .filter(|d| d["died"] == false && d["tick"] == 6000)
            .count(),
        2,
        "{report}"
    );
    assert_eq!(deps[0]["slot"], 1);
    assert_eq!(deps[0]["died"], true);
    let died_at = deps[0]["tick"].as_u64().expect("tick");
    assert!(died_at > 0 && died_at < 6000);
    for (log, p) in nodes {
        p.wait(LIMIT).ok("survivor");
        let text = std::fs::read_to_string(&log).expect("log");
        // The survivors ran to the end and saw slot 1 leave the live set.
        assert!(
            text.lines().any(|l| l.starts_with("5999 ")),
            "survivor did not finish"
        );
        assert!(
            text.contains("live_mask 0x5"),
            "survivor did not see the death:\n{}",
            &text[..200.min(text.len())]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    run.assert_clean();
}

#[test]
fn an_unknown_subcommand_or_option_prints_usage() {
    for args in [
        &["fly-to-the-moon"][..],
        &["plan", "--no-such-option"][..],
        &[][..],
    ] {
        let out = rop().args(args).output().expect("run rop");
        assert!(!out.status.success(), "{args:?} must fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("Usage:"), "{args:?} prints usage: {err}");
    }
}

/// Event-driven ping-pong between two processes, long enough to catch a lost wake-up: the
/// typed layer sleeps in `ppoll` and collects iceoryx2's notification itself, and a
/// collection that races with a notifier must never leave a sleeper without its next
/// wake-up (the bench fails a probe that is not echoed within 2 s). Also checks that the
/// bench reports what was asked and leaves nothing behind.
#[test]
fn event_mode_ping_pong_never_loses_a_wake_up() {
    let run = Run::new("pingpong");
    let samples = 100_000;
    let out = spawn(
        "bench",
        &[
            "bench",
            "bus",
            "--run",
            &run.id,
            "--json",
            "--payload",
            "extman1",
            "--transport",
            "typed",
            "--mode",
            "event",
            "--samples",
            &samples.to_string(),
        ],
    )
    .wait(Duration::from_secs(120))
    .ok("bench bus");
    let v: serde_json::Value =
        serde_json::from_str(out.stdout.trim()).expect("bench bus --json prints one JSON object");
    let e = &v["extman1"]["typed"]["event"];
    assert_eq!(e["samples"], samples, "{v}");
    assert!(e["p50_ns"].as_u64().unwrap() > 0, "{v}");
    assert!(
        v["extman1"].get("udp").is_none(),
        "only the typed transport was asked: {v}"
    );
    run.assert_clean();
}

/// A lagging participant's bound is refused outside `1..=MAX_LAG_TICKS` with an error that
/// names it (the services' buffers hold no more ticks than that), never clamped silently.
#[test]
fn a_lag_bound_outside_the_buffers_is_refused() {
    use rop_bus::bus::{Bus, RunId};
    use rop_bus::lockstep::{Lagging, LockstepError};
    use rop_contracts::names::MAX_LAG_TICKS;
    let run = Run::new("badlag");
    {
        let bus = Bus::new(&RunId::new(&run.id).unwrap(), "lagger").unwrap();
        for lag in [0, MAX_LAG_TICKS + 1] {
            match Lagging::join(&bus, 3, lag) {
                Err(e @ LockstepError::BadLag { .. }) => {
                    let m = e.to_string();
                    assert!(m.contains(&lag.to_string()) && m.contains("slot 3"), "{m}");
                }
                other => panic!("lag {lag}: expected BadLag, got {other:?}"),
            }
        }
    }
    run.assert_clean();
}

#[test]
fn clean_removes_a_killed_run_and_leaves_a_live_one_alone() {
    let dead = Run::new("clean");
    // Its id extends the dead run's: `rop_<dead>_x_…` starts with `rop_<dead>_`.
    let live = Run {
        id: format!("{}_x", dead.id),
    };
    let hold = |run: &Run, name: &str| {
        let mut p = spawn(
            name,
            &[
                "selftest",
                "hold",
                "--run",
                &run.id,
                "--service",
                "rop/selftest/clean",
                "--type",
                "ExtMan0",
                "--secs",
                "30",
            ],
        );
        p.wait_for_line("holding", LIMIT);
        p
    };
    let victim = hold(&dead, "victim");
    let keeper = hold(&live, "keeper");
    unsafe_kill(victim.pid(), 9);
    assert!(!victim.wait(LIMIT).status.success());
    let before = health::leftovers(&dead.config()).len();
    assert!(before > 0, "a killed run leaves files");
    let live_before = health::leftovers(&live.config());
    // A dry run reports the files and removes nothing.
    let dry = rop()
        .args(["clean", "--run", &dead.id, "--dry-run", "--json"])
        .output()
        .expect("rop clean --dry-run");
    assert!(dry.status.success());
    let dv: serde_json::Value = serde_json::from_slice(&dry.stdout).expect("JSON");
    assert_eq!(dv["runs"][0]["files"], before as u64, "{dv}");
    assert_eq!(dv["runs"][0]["removed"], 0, "{dv}");
    assert_eq!(
        health::leftovers(&dead.config()).len(),
        before,
        "dry run removed nothing"
    );
    // The runs are named: a bare `rop clean` would also clean other tests' runs between
    // two of their processes (older than its settling time).
    let out = rop()
        .args(["clean", "--run", &dead.id, "--run", &live.id, "--json"])
        .output()
        .expect("rop clean");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let (d, l) = (&v["runs"][0], &v["runs"][1]);
    assert_eq!(d["run"], dead.id.as_str());
    assert!(d["skipped"].is_null(), "{v}");
    assert_eq!(d["dead_nodes"], 1, "{v}");
    assert!(d["left"].as_array().is_some_and(|a| a.is_empty()), "{v}");
    assert!(d["removed"].as_u64().is_some_and(|n| n > 0), "{v}");
    dead.assert_clean();
    assert!(
        l["skipped"].as_str().is_some_and(|s| s.contains("alive")),
        "{v}"
    );
    assert_eq!(
        health::leftovers(&live.config()),
        live_before,
        "the live run is untouched"
    );
    unsafe_kill(keeper.pid(), 15);
    keeper.wait(LIMIT).ok("keeper");
    live.assert_clean();
}

#[test]
fn a_run_refuses_a_directory_others_may_use() {
    use std::os::unix::fs::PermissionsExt;
    let base = std::env::temp_dir().join(format!("rop-open-root-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir(&base).expect("dir");
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let out_dir = std::env::temp_dir().join(format!("rop-open-root-out-{}", std::process::id()));
    let out = rop()
        .args(["run", "--quiet", "--out"])
        .arg(&out_dir)
        .env("ROP_IOX_ROOT", &base)
        .output()
        .expect("rop run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "ran in a world-writable directory");
    assert!(
        err.contains(&base.display().to_string()) && err.contains("has mode 777"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(&base).expect("list").count(),
        0,
        "nothing was created in the refused directory"
    );
    std::fs::remove_dir_all(&base).expect("cleanup");
    let _ = std::fs::remove_dir_all(&out_dir);
}
