//! Shared helpers of the multi-process tests: the real `rop` binary, a unique run namespace
//! per test, hard time bounds on every child, and the leftover check.
#![allow(dead_code)]

pub mod commands;
pub mod link;

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hasher};
use std::io::Read;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use rop_bus::bus::RunId;
use rop_bus::health;
use wait_timeout::ChildExt;

/// The `rop` binary built by cargo for this test run.
pub fn rop() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rop"));
    c.stdin(Stdio::null());
    c
}

/// The test-fixture binary (`rop-fixture`: `selftest` and `record-fixture` subcommands).
///
/// It belongs to the rop-testkit package, so that building the product does not build it;
/// cargo puts it next to `rop`. `cargo test --workspace` builds both.
pub fn fixture() -> Command {
    let exe = std::path::Path::new(env!("CARGO_BIN_EXE_rop"))
        .with_file_name(format!("rop-fixture{}", std::env::consts::EXE_SUFFIX));
    assert!(
        exe.is_file(),
        "the test fixture {} is not built: run the tests with `cargo test --workspace` \
         (or build it with `cargo build -p rop-testkit` in the same profile)",
        exe.display()
    );
    let mut c = Command::new(exe);
    c.stdin(Stdio::null());
    c
}

/// The binary that runs `args`: the fixtures' own for their subcommands, else `rop`.
pub fn binary_for(args: &[&str]) -> Command {
    match args.first() {
        Some(&"selftest") | Some(&"record-fixture") => fixture(),
        _ => rop(),
    }
}

/// A path as the `&str` an argument list takes.
pub fn s(p: &std::path::Path) -> &str {
    p.to_str().expect("utf8 path")
}

/// A fresh, empty directory `rop-NAME-PID` under the system's temporary directory.
/// A JSON file a process wrote (a bridge's `--report`, a summary), read whole.
pub fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("report")).expect("json")
}

pub fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rop-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// Waits (at most 60 s) until `topic` of the run has at least `n` subscribers (a node may
/// have opened a service before its subscriber port exists).
pub fn wait_subscribers<T: rop_contracts::msg::Message>(
    run: &Run,
    topic: &rop_contracts::names::Topic<T>,
    n: usize,
) {
    let bus = rop_bus::bus::Bus::new(&RunId::new(&run.id).expect("id"), "waiter").expect("bus");
    let service = bus.service(topic).expect("service");
    let clock = rop_bus::clock::Monotonic::start();
    while service.ports().1 < n {
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "{} never had {n} subscribers",
            topic.name
        );
        rop_bus::clock::sleep(Duration::from_millis(20));
    }
}

/// A unique, isolated run namespace for one test.
pub struct Run {
    pub id: String,
}

impl Run {
    pub fn new(test: &str) -> Self {
        let mut h = RandomState::new().build_hasher();
        h.write_u32(std::process::id());
        let id = format!("t{}-{:08x}", test, h.finish() as u32);
        assert!(id.len() <= RunId::MAX_LEN, "test run id too long: {id}");
        Self { id }
    }

    pub fn config(&self) -> rop_bus::iceoryx2::config::Config {
        RunId::new(&self.id)
            .expect("valid run id")
            .config()
            .expect("config")
    }

    /// Removes the run's domain and asserts that nothing of the run is left anywhere.
    pub fn assert_clean(&self) {
        let config = self.config();
        health::remove_run_domain(&config).expect("no process of the run may be alive");
        let left = health::leftovers(&config);
        assert!(
            left.is_empty(),
            "run {} left files behind: {left:?}",
            self.id
        );
    }
}

/// A test that fails leaves nothing of its run either: its children are stopped first
/// (they are declared after the run, so dropped before it), then the run's last file goes.
impl Drop for Run {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            return;
        }
        if let Ok(config) = RunId::new(&self.id).and_then(|r| r.config()) {
            let _ = health::remove_run_domain(&config);
        }
    }
}

/// A child with captured output.
pub struct Proc {
    pub name: String,
    pub child: Child,
}

pub struct Done {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

pub fn spawn(name: &str, args: &[&str]) -> Proc {
    let child = binary_for(args)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
    Proc {
        name: name.to_owned(),
        child,
    }
}

impl Proc {
    /// Waits at most `limit`; a child still running then is killed and the test fails.
    pub fn wait(mut self, limit: Duration) -> Done {
        let status = match self.child.wait_timeout(limit).expect("wait") {
            Some(s) => s,
            None => {
                let _ = self.child.kill();
                let _ = self.child.wait();
                let mut err = String::new();
                if let Some(mut e) = self.child.stderr.take() {
                    let _ = e.read_to_string(&mut err);
                }
                panic!(
                    "{} did not finish within {limit:?}; stderr:\n{err}",
                    self.name
                );
            }
        };
        let mut stdout = String::new();
        let mut stderr = String::new();
        if let Some(mut o) = self.child.stdout.take() {
            let _ = o.read_to_string(&mut stdout);
        }
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut stderr);
        }
        Done {
            status,
            stdout,
            stderr,
        }
    }

    /// Waits until the child prints a stdout line starting with `prefix` (the line is
    /// consumed); fails the test after `limit`.
    pub fn wait_for_line(&mut self, prefix: &str, limit: Duration) -> String {
        use std::io::BufRead;
        let out = self.child.stdout.take().expect("stdout is piped");
        let (tx, rx) = std::sync::mpsc::channel();
        let want = prefix.to_owned();
        std::thread::spawn(move || {
            let mut r = std::io::BufReader::new(out);
            let mut line = String::new();
            while r.read_line(&mut line).unwrap_or(0) > 0 {
                if line.starts_with(&want) {
                    let _ = tx.send(line.clone());
                    // Keep draining so the child never blocks on a full pipe.
                    let mut sink = String::new();
                    let _ = r.read_to_string(&mut sink);
                    return;
                }
                line.clear();
            }
        });
        rx.recv_timeout(limit)
            .unwrap_or_else(|_| panic!("{} did not print {prefix:?} within {limit:?}", self.name))
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

/// A test that fails (panics) before it waited for a child must not leave the child
/// running (a bridge or a recorder runs until told to stop): SIGTERM, up to 5 s for an
/// orderly exit, then SIGKILL.
impl Drop for Proc {
    fn drop(&mut self) {
        if !matches!(self.child.try_wait(), Ok(None)) {
            return;
        }
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        if !matches!(self.child.wait_timeout(Duration::from_secs(5)), Ok(Some(_))) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Done {
    pub fn ok(self, name: &str) -> Self {
        assert!(
            self.status.success(),
            "{name} failed ({}); stderr:\n{}",
            self.status,
            self.stderr
        );
        self
    }
}

/// The flight demo's scenario text, with its aircraft file named by absolute path (so a
/// test can write a variant anywhere).
pub fn demo_text() -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("config/scenarios/missions/flight_demo.toml"))
        .expect("the flight demo scenario");
    let aircraft = root.join("config/aircraft/pioneer_gt.toml");
    text.replace(
        "\"../../aircraft/pioneer_gt.toml\"",
        &format!("{:?}", aircraft.to_str().expect("utf8 path")),
    )
}

/// Sends SIGTERM to `pid` (an orderly stop: the process writes its report and leaves).
pub fn term(pid: u32) {
    signal(pid, "-15");
}

/// Sends signal `sig` (`-9`, `-INT`, ...) to `pid`.
pub fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("kill");
    assert!(ok.success(), "kill {sig} {pid}");
}
