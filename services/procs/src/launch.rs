//! `rop run`: starts every process of a scenario, watches them, stops them cleanly, and
//! writes `summary.json`, the flight history and the plots (the report's `@rop*.inp`
//! start-up sequence and its flight-test figures 6.6 to 6.9).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, bail};
use serde_json::{Value, json};

use rop_bus::bus::{Bus, RunId};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::WaitMode;
use rop_bus::runtime::{LAUNCHER_PID_ENV, Shutdown};
use rop_contracts::names::{EXTMAN0, HEARTBEAT};
use rop_mission::Scenario;

/// Arguments of `rop run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario file; without one, the built-in flight demonstration.
    pub scenario: Option<PathBuf>,
    /// Output directory (summary.json, history.csv, plots, process reports and logs).
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Pace every process at wall-clock time (1x) instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Inject random delays of up to this many µs per tick into every process.
    #[arg(long, value_name = "US", num_args = 0..=1, default_missing_value = "300", default_value_t = 0)]
    pub jitter: u64,
    /// How lockstep processes wait for each other.
    #[arg(long, value_enum, default_value_t = WaitMode::Hybrid)]
    pub wait: WaitMode,
    /// Let the operator type ground-station commands on stdin.
    #[arg(long)]
    pub interactive: bool,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Print the whole summary (summary.json) on stdout instead of a few lines for a person.
    #[arg(long)]
    pub json: bool,
    /// Do not record: without it every service is recorded into OUT/run.mcap (`rop record`
    /// as one more lockstep participant; in real time, a real-time recorder).
    #[arg(long)]
    pub no_record: bool,
    /// One more argument for the recorder (`rop record`), e.g. `--record-arg=--compression=none`;
    /// repeatable.
    #[arg(
        long,
        value_name = "ARG",
        allow_hyphen_values = true,
        conflicts_with = "no_record"
    )]
    pub record_arg: Vec<String>,
    /// Record (the default; kept for scripts that ask for it).
    #[arg(long, conflicts_with = "no_record", hide = true)]
    pub record: bool,
    /// Also start `rop bridge` with this argument (repeatable: `--bridge-arg=--host=gcs
    /// --bridge-arg=--certs=DIR --bridge-arg=--listen=tls/IP:PORT
    /// --bridge-arg=--send=rop/gcs/commands`, and so on); checked
    /// before any process starts, stopped when the others have ended, its report in
    /// OUT/bridge.json and under `bridge` in the summary.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true)]
    pub bridge_arg: Vec<String>,
    /// Run id: the run's iceoryx2 namespace, which `rop top`, `rop echo`, `rop record` and
    /// `rop bridge` take as `--run` (default `run<PID>`, printed at start). Refused while a
    /// run of that id is alive, or has left files (`rop clean --run ID` removes them).
    #[arg(long)]
    pub run: Option<String>,
    /// Start only these of the scenario's processes (comma separated: sitl, autopilot,
    /// interp, planner, wdb, gcs): this host's share of a scenario split across hosts,
    /// linked by a bridge (`--bridge-arg`). Real time only. Without the plant (`sitl`) the
    /// share ends on the ground station's "mission complete" or "shutdown" command, or at
    /// the scenario's duration.
    #[arg(
        long,
        value_name = "PROCS",
        value_delimiter = ',',
        conflicts_with = "without"
    )]
    pub only: Vec<String>,
    /// Start every process of the scenario but these (same names and rules as `--only`).
    #[arg(long, value_name = "PROCS", value_delimiter = ',')]
    pub without: Vec<String>,
    /// Start the bridge first and the processes only once its link is up to this many
    /// other hosts (at most 60 s), so that what they publish first reaches them.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub await_peers: usize,
}

/// The participants, in lockstep slot order (the plant is the clock master).
const PARTICIPANTS: &[&str] = &["autopilot", "interp", "planner", "wdb", "gcs"];

struct Proc {
    name: &'static str,
    child: rop_bus::cpu::Reaped,
}

fn terminate(procs: &mut [Proc]) {
    for p in procs.iter_mut() {
        p.child.terminate();
    }
    let clock = Monotonic::start();
    while clock.elapsed() < Duration::from_secs(15) {
        if procs
            .iter_mut()
            .all(|p| !matches!(p.child.try_wait(), Ok(None)))
        {
            return;
        }
        rop_bus::clock::sleep(Duration::from_millis(20));
    }
    for p in procs.iter_mut() {
        p.child.kill();
        let _ = p.child.wait();
    }
}

fn read_json(dir: &Path, name: &str) -> Value {
    std::fs::read(dir.join(format!("{name}.json")))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null)
}

/// Runs `rop run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    // Everything is checked before any process starts.
    let scenario = match &args.scenario {
        Some(p) => Scenario::load(p)?,
        None => Scenario::builtin()?,
    };
    let only = crate::split::chosen(&args.only, &args.without, args.realtime)?;
    let local = |name: &str| only.as_ref().is_none_or(|l| l.contains(&name));
    if args.await_peers > 0 && args.bridge_arg.is_empty() {
        bail!("--await-peers: there is no bridge (--bridge-arg) whose link to wait for");
    }
    let shutdown = Shutdown::install()?;
    let out = &args.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    for stale in [
        "summary.json",
        "history.csv",
        "sitl.json",
        "autopilot.json",
        "interp.json",
        "planner.json",
        "wdb.json",
        "gcs.json",
    ] {
        let _ = std::fs::remove_file(out.join(stale));
    }
    let record = !args.no_record;
    if !record {
        let _ = std::fs::remove_file(out.join("run.mcap"));
    }
    let _ = std::fs::remove_file(out.join("record.json"));
    let mode = if args.realtime {
        "realtime"
    } else {
        "lockstep"
    };
    let run_id = match &args.run {
        Some(id) => {
            let run = RunId::new(id).with_context(|| format!("--run {id:?}"))?;
            claim(&run)?;
            run
        }
        None => RunId::fresh()?,
    };
    // The user's directory of iceoryx2 files is private, or no process starts.
    run_id.config()?;
    let _ = std::fs::remove_file(out.join("bridge.json"));
    let bridge: Option<Vec<String>> = if args.bridge_arg.is_empty() {
        None
    } else {
        let mut b: Vec<String> = vec!["bridge".into(), "--run".into(), run_id.as_str().into()];
        b.extend(args.bridge_arg.iter().cloned());
        b.push("--report".into());
        b.push(out.join("bridge.json").display().to_string());
        let parsed = rop_bridge::check(&b).context("--bridge-arg")?;
        if !args.realtime && !parsed.receive.is_empty() {
            bail!(
                "--bridge-arg=--receive=...: a lockstep run takes nothing from another host \
                 (its ticks are its own); add --realtime, or only --send"
            );
        }
        // Its link status is stamped by the wall clock: no place among a lockstep run's
        // samples (the bridge would find the clock itself, but maybe only after it began).
        if !args.realtime && !parsed.no_status {
            b.push("--no-status".into());
        }
        // In lockstep it sends as a lagging participant after the recorder's slot, so the
        // run never outruns it (nothing lost before sending).
        if !args.realtime {
            if parsed.slot.is_some() {
                bail!("--bridge-arg=--slot: rop run gives the bridge its lockstep slot itself");
            }
            let slot = PARTICIPANTS.len() + usize::from(record);
            b.extend([
                "--slot".into(),
                slot.to_string(),
                "--await-slots".into(),
                PARTICIPANTS.len().to_string(),
            ]);
        }
        Some(b)
    };
    if !args.quiet {
        eprintln!(
            "rop run: run id {run_id} ({mode}); e.g. `rop top --run {run_id}` in another terminal"
        );
    }
    let exe = std::env::current_exe().context("locating the rop binary")?;
    let wall = Monotonic::start();
    let spawn = |name: &'static str, slot: usize| -> anyhow::Result<Proc> {
        let mut c = Command::new(&exe);
        c.env(LAUNCHER_PID_ENV, std::process::id().to_string());
        c.arg(name)
            .args(["--run", run_id.as_str(), "--slot", &slot.to_string()]);
        c.arg("--out").arg(out);
        c.args([
            "--jitter-us",
            &args.jitter.to_string(),
            "--wait",
            &format!("{:?}", args.wait).to_lowercase(),
        ]);
        if let Some(s) = &args.scenario {
            c.arg("--scenario").arg(s);
        }
        if args.realtime {
            c.arg("--realtime");
        }
        if name == "sitl" {
            let n = PARTICIPANTS.len()
                + usize::from(record && !args.realtime)
                + usize::from(bridge.is_some() && !args.realtime);
            c.args(["--participants", &n.to_string()]);
        }
        if name == "gcs" && args.interactive {
            c.arg("--interactive");
            c.stdin(Stdio::inherit());
        } else {
            c.stdin(Stdio::null());
        }
        let log = std::fs::File::create(logs.join(format!("{name}.log")))?;
        c.stdout(log.try_clone()?).stderr(log);
        let child = c.spawn().with_context(|| format!("starting {name}"))?;
        Ok(Proc {
            name,
            child: rop_bus::cpu::Reaped::new(child),
        })
    };
    let bus = Bus::new(&run_id, "launcher")?;
    // A host without the plant learns the end of the run from the ground station's
    // commands (watched from before any process starts), or the scenario's duration.
    let mut end_watch = if local("sitl") {
        None
    } else {
        Some(crate::split::EndWatch::new(
            &bus,
            scenario.file.run.duration_s,
        )?)
    };
    let spawn_bridge = |b: &[String]| -> anyhow::Result<Proc> {
        let mut c = Command::new(&exe);
        c.env(LAUNCHER_PID_ENV, std::process::id().to_string());
        c.args(b);
        let log = std::fs::File::create(logs.join("bridge.log"))?;
        c.stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
        Ok(Proc {
            name: "bridge",
            child: rop_bus::cpu::Reaped::new(c.spawn().context("starting bridge")?),
        })
    };
    let mut procs = Vec::new();
    if let (Some(b), true) = (&bridge, args.await_peers > 0) {
        procs.push(spawn_bridge(b)?);
        if !args.quiet {
            eprintln!(
                "rop run: waiting for the bridge's link to {} hosts",
                args.await_peers
            );
        }
        let waited = crate::split::await_peers(
            &bus,
            args.await_peers,
            Duration::from_secs(60),
            &shutdown,
            &mut || matches!(procs[0].child.try_wait(), Ok(None)),
        );
        if let Err(e) = waited {
            terminate(&mut procs);
            return Err(e);
        }
    }
    for (slot, name) in PARTICIPANTS.iter().enumerate() {
        if local(name) {
            procs.push(spawn(name, slot)?);
        }
    }
    if local("sitl") {
        procs.push(spawn("sitl", 0)?);
    }
    if record {
        // Started with the others: in lockstep it waits for their `Join`s (they create
        // their services first) before it lists the services and joins as the last slot.
        let mut c = Command::new(&exe);
        c.env(LAUNCHER_PID_ENV, std::process::id().to_string());
        c.args(["record", "--run", run_id.as_str()]);
        if !args.realtime {
            let n = PARTICIPANTS.len().to_string();
            c.args(["--slot", &n, "--await-slots", &n]);
        }
        c.args(&args.record_arg);
        c.arg("--out")
            .arg(out.join("run.mcap"))
            .arg("--summary")
            .arg(out.join("record.json"));
        let log = std::fs::File::create(logs.join("record.log"))?;
        c.stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
        procs.push(Proc {
            name: "record",
            child: rop_bus::cpu::Reaped::new(c.spawn().context("starting record")?),
        });
    }
    if let (Some(b), 0) = (&bridge, args.await_peers) {
        procs.push(spawn_bridge(b)?);
    }
    // Progress from the vehicle state, read passively (no event listener: the autopilot
    // makes no system call for it and the launcher is not woken every tick); the loop
    // sleeps on the heartbeats instead (each process's, every 100 ticks) or 20 ms.
    let mut states = rop_bus::passive::subscribe(&bus, &EXTMAN0)?;
    let mut beats = bus.subscriber(&HEARTBEAT)?;
    // Last heartbeat of each process, by wall time: a process silent for longer than
    // STALE is reported (in lockstep a long solve stalls everyone, so it is a warning).
    let mut last_beat: std::collections::BTreeMap<String, Monotonic> = Default::default();
    const STALE: Duration = Duration::from_secs(5);
    let mut last_print = Monotonic::start();
    let mut last_state = None;
    let mut failure: Option<String> = None;
    let mut stopping = false;
    let mut bridge_stopped = false;
    let mut ended_by: Option<&'static str> = None;
    loop {
        while let Some(s) = states.receive()? {
            last_state = Some(*s.payload());
        }
        while let Some(h) = beats.receive()? {
            last_beat.insert(rop_contracts::msg::name32_str(&h.name), Monotonic::start());
        }
        for (name, t) in last_beat.iter_mut() {
            if t.elapsed() > STALE {
                eprintln!(
                    "rop run: warning: no heartbeat from {name} for {:.0} s",
                    t.elapsed().as_secs_f64()
                );
                *t = Monotonic::start();
            }
        }
        if !args.quiet && last_print.elapsed() > Duration::from_secs(1) {
            if let Some(s) = last_state {
                let w = wall.elapsed().as_secs_f64();
                eprintln!(
                    "rop run: t = {:6.1} s sim, {:6.1} s wall ({:.1}x), segment {}/{}, at ({:.0}, {:.0}) m, {:.0} m MSL",
                    s.time_s,
                    w,
                    s.time_s / w.max(1e-9),
                    s.maneuver,
                    scenario.segments(),
                    s.pos_ned_m[0],
                    s.pos_ned_m[1],
                    s.alt_m
                );
            }
            last_print = Monotonic::start();
        }
        let mut all_done = true;
        for p in procs.iter_mut() {
            match p.child.try_wait()? {
                Some(st) if !st.success() => {
                    failure.get_or_insert_with(|| {
                        let log = logs.join(format!("{}.log", p.name));
                        let why = last_error(&log)
                            .map(|e| format!(": {e}"))
                            .unwrap_or_default();
                        format!("{} exited with {st}{why} (see {})", p.name, log.display())
                    });
                }
                Some(_) => {}
                None => all_done = false,
            }
        }
        if all_done || failure.is_some() || shutdown.requested() {
            break;
        }
        // The bridge runs until told: once every other process has ended, it is.
        if bridge.is_some()
            && !bridge_stopped
            && procs
                .iter_mut()
                .all(|p| p.name == "bridge" || !matches!(p.child.try_wait(), Ok(None)))
        {
            bridge_stopped = true;
            for p in procs.iter_mut().filter(|p| p.name == "bridge") {
                p.child.terminate();
            }
        }
        // In real time nothing ticks the others to a stop: once the plant has ended the
        // run, ask every other process to leave (SIGTERM: they write their reports).
        // Without the plant on this host, its share ends as `EndWatch` says.
        let plant_ended = procs.iter_mut().any(|p| {
            p.name == "sitl" && matches!(p.child.try_wait(), Ok(Some(st)) if st.success())
        });
        let told = match (&mut end_watch, stopping) {
            (Some(w), false) => w.ended()?,
            _ => None,
        };
        if let Some(why) = told {
            ended_by = Some(why);
        }
        if args.realtime && !stopping && (plant_ended || told.is_some()) {
            stopping = true;
            // Not the bridge: it carries what the others publish until they have ended.
            for p in procs.iter_mut().filter(|p| p.name != "bridge") {
                p.child.terminate();
            }
        }
        beats.wait(Duration::from_millis(20))?;
    }
    if shutdown.requested() {
        failure.get_or_insert_with(|| "interrupted".into());
    }
    if failure.is_some() {
        terminate(&mut procs);
    }
    let wall_s = wall.elapsed().as_secs_f64();
    drop(states);
    drop(beats);
    drop(end_watch);
    drop(bus);
    let leftovers = match rop_bus::health::remove_run_domain(&run_id.config()?) {
        Ok(()) => rop_bus::health::leftovers(&run_id.config()?),
        Err(e) => {
            tracing::warn!("cleaning the run's domain: {e}");
            rop_bus::health::leftovers(&run_id.config()?)
        }
    };
    if let Some(f) = failure {
        if !leftovers.is_empty() {
            eprintln!(
                "rop run: {} files of the run remain in shared memory: {:?}",
                leftovers.len(),
                &leftovers[..leftovers.len().min(3)]
            );
        }
        bail!("the run failed: {f}");
    }
    // Every process has been reaped by now: each one's own CPU time, and their sum.
    let cpu_of: Vec<(&str, rop_bus::cpu::CpuTime)> = procs
        .iter()
        .map(|p| (p.name, p.child.cpu().unwrap_or_default()))
        .collect();
    let mut summary = summarise(
        out,
        &scenario,
        mode,
        wall_s,
        leftovers.len(),
        &cpu_of,
        only.as_deref(),
    )?;
    if only.is_some() {
        // This host's share of a split run: what ended it (the plant's own end is `end`).
        summary["share_ended_by"] = json!(ended_by);
        std::fs::write(
            out.join("summary.json"),
            serde_json::to_vec_pretty(&summary)?,
        )?;
    }
    if record {
        let rec = read_json(out, "record");
        if rec.is_null() {
            bail!(
                "the recorder did not write its summary (see {}/record.log)",
                logs.display()
            );
        }
        // The record hash is the recorder's: every hashed service, in canonical order.
        summary["record_sha256"] = rec["sha256"].clone();
        summary["messages_recorded"] = rec["messages"].clone();
        summary["recording"] = json!({ "file": out.join("run.mcap"), "summary": rec });
        std::fs::write(
            out.join("summary.json"),
            serde_json::to_vec_pretty(&summary)?,
        )?;
    }
    if bridge.is_some() {
        let rep = read_json(out, "bridge");
        if rep.is_null() {
            bail!(
                "the bridge did not write its report (see {}/bridge.log)",
                logs.display()
            );
        }
        summary["bridge"] = rep;
        std::fs::write(
            out.join("summary.json"),
            serde_json::to_vec_pretty(&summary)?,
        )?;
    }
    // The plots are drawn from the ground station's history: on its host only.
    if local("gcs") {
        crate::report::write_plots(out, &scenario)?;
    }
    let refused = summary["messages_refused"].as_u64().unwrap_or(0);
    if refused > 0 {
        eprintln!(
            "rop run: warning: the processes refused {refused} malformed samples (as if never \
             received; which and why: \"refused\" in {})",
            out.join("summary.json").display()
        );
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", short_summary(&summary, out));
    }
    Ok(())
}

/// The end of a run as a person reads it: outcome, the key figures, where the files are.
fn short_summary(s: &Value, out: &Path) -> String {
    let f = |k: &str, digits: usize| match s[k].as_f64() {
        Some(v) => format!("{v:.digits$}"),
        None => "-".into(),
    };
    let mut t = format!(
        "{} ({}): mission {}, {} segments flown, {} replans\n",
        s["scenario"].as_str().unwrap_or("?"),
        s["mode"].as_str().unwrap_or("?"),
        match s["mission_complete"].as_bool() {
            Some(true) => "complete",
            Some(false) => "NOT complete",
            None => "status with the ground station (another host)",
        },
        s["segments_flown"],
        s["replans"],
    );
    t += &format!(
        "  {} s simulated in {} s ({}x real time), CPU {} s\n",
        f("sim_s", 1),
        f("wall_s", 2),
        f("speedup", 0),
        s["cpu"]["processes"]
            .as_object()
            .map(|c| {
                let g = |k: &str| c.get(k).and_then(Value::as_f64).unwrap_or(0.0);
                format!("{:.2}", g("user_s") + g("system_s"))
            })
            .unwrap_or_else(|| "-".into()),
    );
    t += &format!(
        "  cross-track RMS {} m, max {} m; final miss {} m; obstacle margin {} m\n",
        f("rms_cross_track_m", 2),
        f("max_cross_track_m", 2),
        f("final_miss_m", 2),
        f("min_obstacle_margin_m", 1),
    );
    t += &format!(
        "  samples lost {}, refused {}; deadline misses {}; shared-memory leftovers {}\n",
        s["messages_lost"],
        s["messages_refused"],
        s["deadline_misses"],
        s["shared_memory_leftovers"],
    );
    t += &format!("  gcs hash {}\n", s["gcs_sha256"].as_str().unwrap_or("-"));
    if let Some(h) = s["record_sha256"].as_str() {
        t += &format!(
            "  recording {} ({} samples, hash {h})\n",
            out.join("run.mcap").display(),
            s["messages_recorded"],
        );
    }
    let files = if s["mission_complete"].is_null() {
        "summary.json (this host's figures), logs/"
    } else {
        "summary.json (all figures), history.csv, map.svg, tracking.svg, logs/"
    };
    t += &format!("  files in {}: {files}\n", out.display());
    t
}

/// Refuses a run id that a live run uses, or whose files a dead one left.
fn claim(run: &RunId) -> anyhow::Result<()> {
    let config = run.config()?;
    let live = rop_bus::health::live_node_names(&config).unwrap_or_default();
    if !live.is_empty() {
        bail!(
            "--run {run}: a run of that id is alive ({} processes, e.g. {:?})",
            live.len(),
            live[0]
        );
    }
    let left = rop_bus::health::leftovers(&config);
    if !left.is_empty() {
        bail!(
            "--run {run}: a run of that id left {} files in shared memory (e.g. {}); \
             `rop clean --run {run}` removes them",
            left.len(),
            left[0].display()
        );
    }
    Ok(())
}

/// The last error a process printed (its `rop: error: ...` line), for the launcher's own
/// message: the user sees why without opening the log.
fn last_error(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find_map(|l| {
            l.split_once("rop: error: ")
                .map(|(_, e)| e.trim().to_owned())
        })
        .filter(|e| !e.is_empty())
}

fn summarise(
    out: &Path,
    sc: &Scenario,
    mode: &str,
    wall_s: f64,
    leftovers: usize,
    cpu_of: &[(&str, rop_bus::cpu::CpuTime)],
    only: Option<&[&str]>,
) -> anyhow::Result<Value> {
    let local = |name: &str| only.is_none_or(|l| l.contains(&name));
    let cpu_total = cpu_of
        .iter()
        .fold(rop_bus::cpu::CpuTime::default(), |a, (_, c)| {
            rop_bus::cpu::CpuTime {
                user_s: a.user_s + c.user_s,
                system_s: a.system_s + c.system_s,
            }
        });
    let r: Vec<(&str, Value)> = ["sitl", "autopilot", "interp", "planner", "wdb", "gcs"]
        .iter()
        .map(|n| (*n, read_json(out, n)))
        .collect();
    let get = |n: &str| {
        r.iter()
            .find(|(k, _)| *k == n)
            .map(|(_, v)| v.clone())
            .unwrap_or(Value::Null)
    };
    let (sitl, planner, gcs, interp) = (get("sitl"), get("planner"), get("gcs"), get("interp"));
    // A split run's host has the reports of its own processes only.
    if let Some((n, _)) = r.iter().find(|(n, v)| local(n) && v.is_null()) {
        bail!("{n} did not write its report (see {}/logs)", out.display());
    }
    let sim_s = sitl["sim_s"].as_f64();
    let sum = |key: &str| {
        r.iter()
            .map(|(_, v)| v[key].as_u64().unwrap_or(0))
            .sum::<u64>()
    };
    let replans = planner["replans"].as_array().cloned().unwrap_or_default();
    let summary = json!({
        "scenario": sc.file.name,
        "mode": mode,
        "processes": crate::split::PROCESSES.iter().filter(|p| local(p)).collect::<Vec<_>>(),
        "sim_s": sim_s,
        "wall_s": wall_s,
        // The run's processes (each one's own usage, taken as it was reaped), each of
        // them, and the launcher itself.
        "cpu": {
            "processes": cpu_total,
            "by_process": cpu_of
                .iter()
                .map(|(n, c)| ((*n).to_owned(), json!(c)))
                .collect::<serde_json::Map<_, _>>(),
            "launcher": rop_bus::cpu::this_process(),
        },
        "speedup": sim_s.map(|s| s / wall_s.max(1e-9)),
        "end": sitl["end"],
        "mission_complete": gcs["complete"],
        "segments_flown": interp["final_segment"],
        "replans": replans.len(),
        "replan_wall_ms": replans.iter().map(|p| p["solve_wall_ms"].clone()).collect::<Vec<_>>(),
        "valid": gcs["valid"],
        "rms_cross_track_m": gcs["rms_cross_track_m"],
        "max_cross_track_m": gcs["max_cross_track_m"],
        "min_obstacle_margin_m": gcs["min_obstacle_margin_m"],
        "final_miss_m": gcs["final_miss_m"],
        "deadline_misses": sum("deadline_misses"),
        "messages_lost": sum("messages_lost"),
        "messages_refused": sum("messages_refused"),
        // Per process, per service: samples refused by their type's check, and the first.
        "refused": r
            .iter()
            .filter(|(_, v)| v["refused"].as_object().is_some_and(|o| !o.is_empty()))
            .map(|(k, v)| ((*k).to_owned(), v["refused"].clone()))
            .collect::<serde_json::Map<_, _>>(),
        "record_sha256": Value::Null,
        "messages_recorded": Value::Null,
        "gcs_sha256": gcs["history_sha256"],
        "gcs_messages_seen": gcs["messages_seen"],
        "shared_memory_leftovers": leftovers,
        "plant_rate_hz": sitl["plant_rate_hz"],
        "tick_hz": sitl["tick_hz"],
    });
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_vec_pretty(&summary)?,
    )?;
    Ok(summary)
}
