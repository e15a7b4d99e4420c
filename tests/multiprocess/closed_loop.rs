//! The closed loop as its users run it: `rop run` starts every process of the flight
//! demonstration, and the test checks the mission outcome, determinism across runs (one
//! with random delays injected into every process), clean shared memory, that bad
//! scenarios are refused before any process starts, and that malformed samples from a
//! foreign publisher are refused by name while the aircraft flies on.

// Test helpers fail the test on any surprise: unwrap is the point there.
#![allow(clippy::unwrap_used)]

use crate::common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::common::{demo_text, signal, spawn};

const LIMIT: Duration = Duration::from_secs(240);

fn run_demo(tag: &str, extra: &[&str]) -> (serde_json::Value, PathBuf) {
    let out = std::env::temp_dir().join(format!("rop-demo-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut args = vec![
        "run",
        "--quiet",
        "--json",
        "--out",
        out.to_str().expect("utf8"),
    ];
    args.extend_from_slice(extra);
    let done = spawn("rop run", &args).wait(LIMIT).ok("rop run");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary.json"))
            .expect("summary is JSON");
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&done.stdout).expect("stdout is the summary"),
        summary
    );
    (summary, out)
}

#[test]
fn the_flight_demo_flies_around_the_hill_and_the_popup_deterministically() {
    let (a, out) = run_demo("a", &[]);
    assert_eq!(a["mode"], "lockstep");
    assert_eq!(a["mission_complete"], true, "{a:#}");
    assert_eq!(a["end"], "mission complete");
    assert_eq!(a["valid"], true);
    assert!(
        a["replans"].as_u64().unwrap() >= 2,
        "the operator's replan and the pop-up's: {a:#}"
    );
    assert!(
        a["min_obstacle_margin_m"].as_f64().unwrap() > 0.0,
        "flew into an obstacle core: {a:#}"
    );
    assert!(a["rms_cross_track_m"].as_f64().unwrap() <= 5.0, "{a:#}");
    assert!(a["max_cross_track_m"].as_f64().unwrap() <= 10.0, "{a:#}");
    assert!(a["final_miss_m"].as_f64().unwrap() < 5.0, "{a:#}");
    assert_eq!(a["messages_lost"], 0);
    assert_eq!(a["shared_memory_leftovers"], 0);
    assert!(a["sim_s"].as_f64().unwrap() > 100.0);
    for f in [
        "history.csv",
        "map.svg",
        "tracking.svg",
        "planner.json",
        "gcs.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let history = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert!(
        history.lines().count() > 10_000,
        "one history row per control tick"
    );
    // Same scenario again, and once with random delays in every process: same record.
    let (b, _) = run_demo("b", &[]);
    let (c, _) = run_demo("c", &["--jitter", "100"]);
    let sha = a["record_sha256"].as_str().unwrap();
    assert_eq!(sha.len(), 64);
    assert_eq!(
        b["record_sha256"].as_str(),
        Some(sha),
        "two lockstep runs differ"
    );
    assert_eq!(
        c["record_sha256"].as_str(),
        Some(sha),
        "the jittered run differs"
    );
    assert_eq!(a["sim_s"], c["sim_s"]);
    for d in ["a", "b", "c"] {
        let _ = std::fs::remove_dir_all(
            std::env::temp_dir().join(format!("rop-demo-{d}-{}", std::process::id())),
        );
    }
}

/// Starts `rop run --quiet --out OUT EXTRA...` (OUT emptied first).
fn spawn_run(out: &Path, extra: &[&str]) -> common::Proc {
    let _ = std::fs::remove_dir_all(out);
    let mut args = vec!["run", "--quiet", "--json", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    spawn("rop run", &args)
}

/// [`spawn_run`], then waits until the
/// launcher and its six processes are up; the launcher and its run.
fn start_run(out: &Path, extra: &[&str]) -> (common::Proc, rop_bus::bus::RunId) {
    let id = common::Run::new("launch").id.clone();
    let mut args = extra.to_vec();
    args.extend(["--run", id.as_str()]);
    let p = spawn_run(out, &args);
    let run = rop_bus::bus::RunId::new(&id).unwrap();
    wait_for_nodes(&run, 7);
    (p, run)
}

/// Waits (at most 60 s) until `n` nodes of the run are alive: launcher and processes up.
fn wait_for_nodes(run: &rop_bus::bus::RunId, n: usize) {
    let config = run.config().unwrap();
    let clock = rop_bus::clock::Monotonic::start();
    while rop_bus::health::live_node_names(&config)
        .map(|names| names.len())
        .unwrap_or(0)
        < n
    {
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "the run never came up"
        );
        rop_bus::clock::sleep(Duration::from_millis(50));
    }
}

fn refused(tag: &str, text: &str, expect: &[&str]) {
    let dir = std::env::temp_dir().join(format!("rop-bad-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let done = spawn(
        "rop run",
        &[
            "run",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--json",
        ],
    )
    .wait(LIMIT);
    assert!(
        !done.status.success(),
        "{tag}: a bad scenario must be refused"
    );
    for e in expect {
        assert!(
            done.stderr.contains(e),
            "{tag}: the error should mention {e:?}: {}",
            done.stderr
        );
    }
    assert!(
        done.stderr.contains("bad.toml"),
        "{tag}: names the file: {}",
        done.stderr
    );
    assert!(
        !out.exists(),
        "{tag}: nothing may start before the scenario is checked"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_scenarios_are_refused_before_any_process_starts() {
    let good = demo_text();
    refused(
        "unknown-key",
        &good.replace("seed = 7", "seed = 7\nsede = 8"),
        &["unknown field `sede`", "line"],
    );
    let far = good.replacen(
        "north_m = 1300.0\neast_m = 200.0",
        "north_m = 9300.0\neast_m = 200.0",
        1,
    );
    assert_ne!(far, good);
    refused(
        "outside",
        &far,
        &["line", "waypoint 1", "outside the terrain"],
    );
    refused(
        "obstacle",
        &good.replace("b_m2 = 32500.0", "b_m2 = -1.0"),
        &["line", "obstacle 0", "width b must be positive"],
    );
    refused(
        "popup",
        &good.replace(
            "popup 2 0.0 -1580.0 60.0 20000.0",
            "popup 2 0.0 north 60.0 20000.0",
        ),
        &["line", "event 3", "not a number"],
    );
    let dem = good.replace(
        "[terrain]\nbase_height_m = 0.0",
        "[terrain]\ndem = { file = \"no-such-dem.asc\", origin_lat_deg = 36.3, origin_lon_deg = -84.2 }",
    );
    assert_ne!(dem, good);
    refused("dem", &dem, &["DEM", "no-such-dem.asc"]);
    // 30 km up the airframe cannot fly level: refused by the start's trim, not by the plant
    // and the autopilot failing once everything runs.
    refused(
        "untrimmable",
        &good.replace("start_agl_m = 60.0", "start_agl_m = 30000.0"),
        &[
            "line",
            "vehicle start",
            "cannot fly level",
            "trim did not converge",
        ],
    );
}

#[test]
fn sigterm_to_the_launcher_stops_every_process_and_leaves_nothing() {
    for round in 0..2 {
        let out = std::env::temp_dir().join(format!("rop-term-{round}-{}", std::process::id()));
        // Wait until the processes are up and ticking, then ask the launcher to stop.
        let (p, run) = start_run(&out, &["--jitter", "2000"]);
        rop_bus::clock::sleep(Duration::from_millis(500 + 300 * round));
        signal(p.pid(), "-TERM");
        let done = p.wait(LIMIT);
        assert!(!done.status.success(), "an interrupted run reports failure");
        assert!(done.stderr.contains("interrupted"), "{}", done.stderr);
        let left = rop_bus::health::leftovers(&run.config().unwrap());
        assert!(left.is_empty(), "round {round}: files left: {left:?}");
        assert!(
            rop_bus::health::live_node_names(&run.config().unwrap())
                .unwrap()
                .is_empty()
        );
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn malformed_samples_from_a_foreign_publisher_are_refused_and_the_aircraft_flies_on() {
    use rop_bus::bus::{Bus, RunId, Stamp};
    use rop_contracts::msg::{ActuatorCmd, CommandSource, ExtMan1, GcsCommand, GcsCommandKind};
    use rop_contracts::names::{ACTUATORS, EXTMAN1, GCS_COMMANDS, HEARTBEAT};
    const BAD: u64 = 20;
    let dir = std::env::temp_dir().join(format!("rop-rogue-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("short.toml");
    let text = demo_text().replace("duration_s = 400.0", "duration_s = 4.0");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let id = common::Run::new("rogue").id.clone();
    let p = spawn_run(&out, &[file.to_str().unwrap(), "--realtime", "--run", &id]);
    let run = RunId::new(&id).unwrap();
    // Join only once the launcher has claimed the run id (a live node of another program
    // in it would make the launcher refuse the id).
    wait_for_nodes(&run, 7);
    let sent = {
        let bus = Bus::new(&run, "rogue").unwrap();
        // Every process subscribes before its first heartbeat: wait for all six.
        let mut beats = bus.subscriber(&HEARTBEAT).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        let clock = rop_bus::clock::Monotonic::start();
        while seen.len() < 6 {
            assert!(clock.elapsed() < Duration::from_secs(60), "never came up");
            while let Some(h) = beats.receive().unwrap() {
                seen.insert(rop_contracts::msg::name32_str(&h.name));
            }
            rop_bus::clock::sleep(Duration::from_millis(10));
        }
        let mut commands = bus.publisher(&EXTMAN1).unwrap();
        let mut surfaces = bus.publisher(&ACTUATORS).unwrap();
        // Well-formed, but for a segment the mission does not have: the planner refuses
        // them by its scenario's range, and says so.
        let mut replans = bus.publisher(&GCS_COMMANDS).unwrap();
        for id in 0..3 {
            let c = GcsCommand {
                id: 1000 + id,
                kind: GcsCommandKind::Replan as u32,
                arg: 99,
            };
            replans.send(Stamp::default(), &c).unwrap();
        }
        // Stamped late so that, unchecked, each would be the newest command of its tick.
        let stamp = Stamp {
            tick: u64::MAX / 2,
            time_ns: 0,
        };
        for _ in 0..BAD {
            let cmd = ExtMan1 {
                valid: 1,
                source: CommandSource::Planner as u32,
                pos_ned_m: [f64::NAN, 0.0, -100.0],
                vel_ned_mps: [25.0, 0.0, 0.0],
                airspeed_mps: 25.0,
                ..Default::default()
            };
            commands.send(stamp, &cmd).unwrap();
            let act = ActuatorCmd {
                throttle: f64::INFINITY,
                ..Default::default()
            };
            surfaces.send(stamp, &act).unwrap();
            rop_bus::clock::sleep(Duration::from_millis(50));
        }
        BAD
    };
    let done = p.wait(LIMIT).ok("rop run");
    let summary: serde_json::Value = serde_json::from_str(&done.stdout).unwrap();
    assert_eq!(summary["end"], "duration", "{summary}");
    assert!(done.stderr.contains("refused"), "warned: {}", done.stderr);
    let refused = &summary["refused"];
    let count = |proc: &str, svc: &str| refused[proc][svc]["count"].as_u64().unwrap_or(0);
    assert_eq!(count("autopilot", "rop/vehicle/extman1"), sent, "{refused}");
    assert_eq!(count("sitl", "rop/vehicle/actuators"), sent, "{refused}");
    assert_eq!(count("gcs", "rop/vehicle/extman1"), sent, "{refused}");
    assert_eq!(count("gcs", "rop/vehicle/actuators"), sent, "{refused}");
    assert_eq!(summary["messages_refused"], 4 * sent);
    assert_eq!(summary["messages_lost"], 0);
    let first = refused["autopilot"]["rop/vehicle/extman1"]["first"]
        .as_str()
        .unwrap();
    assert!(
        first.ends_with("pos_ned_m[0] = NaN: not a finite number"),
        "{first}"
    );
    let first = refused["sitl"]["rop/vehicle/actuators"]["first"]
        .as_str()
        .unwrap();
    assert!(
        first.ends_with("throttle = inf: not a finite number"),
        "{first}"
    );
    let planner: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("planner.json")).unwrap()).unwrap();
    assert_eq!(planner["replans_refused"], 3, "{planner}");
    let first = planner["first_refused_replan"].as_str().unwrap_or("");
    assert!(
        first.starts_with("replan 99 ") && first.contains("segments 0.."),
        "{first}"
    );
    assert!(
        rop_bus::health::leftovers(&run.config().unwrap()).is_empty(),
        "nothing left"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_signal_ends_the_launcher_at_once_and_its_processes_follow() {
    let out = std::env::temp_dir().join(format!("rop-twice-{}", std::process::id()));
    // Real time: left alone, the processes would fly for minutes.
    let (p, run) = start_run(&out, &["--realtime", "--no-record"]);
    let config = run.config().unwrap();
    let live = || {
        rop_bus::health::live_node_names(&config)
            .map(|n| n.len())
            .unwrap_or(0)
    };
    // Two signals, both delivered before the launcher runs on: stopped, it gets SIGTERM
    // and SIGINT (two kinds, so they cannot merge into one), then continues. Sent one after
    // the other to a running launcher, the first could finish its orderly stop before the
    // second arrived.
    for sig in ["-STOP", "-TERM", "-INT", "-CONT"] {
        signal(p.pid(), sig);
    }
    let done = p.wait(Duration::from_secs(30));
    assert_eq!(done.status.code(), Some(130), "{}", done.stderr);
    // Each process had the launcher as parent and leaves when it is gone.
    let clock = rop_bus::clock::Monotonic::start();
    while live() > 0 {
        assert!(
            clock.elapsed() < Duration::from_secs(30),
            "processes outlived their launcher: {:?}",
            rop_bus::health::live_node_names(&config)
        );
        rop_bus::clock::sleep(Duration::from_millis(50));
    }
    // The launcher had no time to clean up; `rop clean` does it.
    spawn("rop clean", &["clean", "--run", run.as_str()])
        .wait(Duration::from_secs(60))
        .ok("rop clean");
    let left = rop_bus::health::leftovers(&config);
    assert!(left.is_empty(), "files left: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_process_that_fails_in_flight_is_named_with_its_error() {
    // An airframe the file accepts but that cannot fly: a roll inertia of 1e9 kg m².
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("rop-diverge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ac = std::fs::read_to_string(root.join("config/aircraft/pioneer_gt.toml")).unwrap();
    let heavy = ac.replace("ixx_kgm2 = 7.0838", "ixx_kgm2 = 1e9");
    assert_ne!(heavy, ac);
    std::fs::write(dir.join("heavy.toml"), heavy).unwrap();
    let text = demo_text().replace(
        root.join("config/aircraft/pioneer_gt.toml")
            .to_str()
            .unwrap(),
        dir.join("heavy.toml").to_str().unwrap(),
    );
    let file = dir.join("s.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let done = spawn_run(&out, &[file.to_str().unwrap(), "--no-record"]).wait(LIMIT);
    assert!(!done.status.success());
    assert!(
        done.stderr.contains("sitl exited with")
            && done
                .stderr
                .contains(": the plant state became non-finite at t = ")
            && done.stderr.contains("sitl.log"),
        "{}",
        done.stderr
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `rop run --run ID` refuses an id a live run uses (two runs in one namespace would read
/// each other's samples), before any process starts.
#[test]
fn a_run_id_in_use_is_refused() {
    use rop_bus::bus::{Bus, RunId};
    let run = common::Run::new("taken");
    let out = std::env::temp_dir().join(format!("rop-taken-{}", std::process::id()));
    {
        let _someone = Bus::new(&RunId::new(&run.id).unwrap(), "someone").unwrap();
        let done = spawn_run(&out, &["--run", &run.id, "--no-record"]).wait(LIMIT);
        assert!(!done.status.success());
        assert!(
            done.stderr
                .contains(&format!("--run {}: a run of that id is alive", run.id)),
            "{}",
            done.stderr
        );
    }
    run.assert_clean();
    let _ = std::fs::remove_dir_all(&out);
}
