//! The independent optimality check of `rop plan` (planner/reference/check.py: a seeded
//! random scenario family, a CasADi/IPOPT direct transcription and scikit-fmm fast
//! marching) run against the built `rop` binary, and a check that the checker fails a
//! deliberately worse answer. Python 3 with casadi, scikit-fmm and numpy is required
//! (`.ci/run` installs them): without them these tests fail, they do not skip.

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use wait_timeout::ChildExt;

fn reference_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("planner/reference")
}

/// Fails the test, with the reason, when python3 or a package the checker needs is missing.
fn require_python() {
    let out = Command::new("python3")
        .args(["-c", "import casadi, skfmm, numpy"])
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| {
            panic!("python3 is needed for the reference check and cannot be started: {e}")
        });
    assert!(
        out.status.success(),
        "the reference check needs python3 with casadi, scikit-fmm and numpy \
         (python3 -m pip install casadi scikit-fmm numpy, see .ci/run):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A scratch directory unique to this test process and test.
fn scratch(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "rop-planner-reference-{}-{test}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch directory");
    d
}

struct Outcome {
    success: bool,
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

/// Runs a Python script of planner/reference in its own process group; after `limit`
/// the whole group (the checker, its workers and their rop children) is killed and the
/// test fails.
fn run_python(args: &[&str], limit: Duration) -> Outcome {
    let mut child = Command::new("python3")
        .args(args)
        .current_dir(reference_dir())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start python3 {args:?}: {e}"));
    let mut out = child.stdout.take().expect("piped stdout");
    let mut err = child.stderr.take().expect("piped stderr");
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let status = match child.wait_timeout(limit).expect("wait for python3") {
        Some(s) => s,
        None => {
            let _ = Command::new("kill")
                .args(["-KILL", &format!("-{}", child.id())])
                .status();
            let _ = child.kill();
            let _ = child.wait();
            let stdout = out_reader.join().unwrap_or_default();
            panic!(
                "python3 {args:?} did not finish within {limit:?}; its output so far:\n{stdout}"
            );
        }
    };
    Outcome {
        success: status.success(),
        code: status.code(),
        stdout: out_reader.join().unwrap_or_default(),
        stderr: err_reader.join().unwrap_or_default(),
    }
}

fn last_line(s: &str) -> &str {
    s.lines().last().unwrap_or("")
}

/// The 50 cases of seed 1, every kind: rop's cost must be within 0.1 % of the best
/// direct transcription (and, static, of the fast-marching value on a 1-ft grid), with a
/// valid path. A moving-target case whose direct optimum loiters (longer than twice the
/// straight-line intercept: it circles over open ground, a singular arc that no regular
/// extremal follows) is counted apart; there are two such cases in this family, and no
/// more may appear.
#[test]
fn rop_plan_is_optimal_on_the_reference_family() {
    require_python();
    let dir = scratch("family");
    let d = dir.to_str().expect("utf8 path");
    let o = run_python(
        &[
            "check.py",
            "--rop",
            env!("CARGO_BIN_EXE_rop"),
            "--cases",
            "50",
            "--seed",
            "1",
            "--out",
            d,
            "--loiter-limit",
        ],
        Duration::from_secs(15 * 60),
    );
    assert!(
        o.success,
        "the reference check failed (exit {:?}):\n{}\n{}",
        o.code, o.stdout, o.stderr
    );
    let counts: Vec<usize> = last_line(&o.stdout)
        .split(", ")
        .filter_map(|part| part.split(' ').next()?.parse().ok())
        .collect();
    let [passed, failed, loiter] = counts[..] else {
        panic!("unexpected last line:\n{}", o.stdout);
    };
    assert_eq!(failed, 0, "{}", o.stdout);
    assert_eq!(passed + loiter, 50, "{}", o.stdout);
    assert!(
        loiter <= 2,
        "more loitering optima than the two known:\n{}",
        o.stdout
    );
    // the per-case table, for the log (shown with --nocapture)
    println!("{}", o.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The checker itself can fail: rop's costs made 10 % worse are reported as failures.
#[test]
fn the_checker_fails_a_worse_answer() {
    require_python();
    let dir = scratch("fake");
    let d = dir.to_str().expect("utf8 path");
    let o = run_python(
        &[
            "check.py",
            "--rop",
            env!("CARGO_BIN_EXE_rop"),
            "--cases",
            "3",
            "--seed",
            "1",
            "--out",
            d,
            "--fake-rop-cost-scale",
            "1.1",
        ],
        Duration::from_secs(5 * 60),
    );
    assert_eq!(
        o.code,
        Some(1),
        "a 10 % worse rop must fail the check:\n{}\n{}",
        o.stdout,
        o.stderr
    );
    assert_eq!(last_line(&o.stdout), "0 passed, 3 failed", "{}", o.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The checker's comparison and the family's determinism (planner/reference/test_check.py).
#[test]
fn the_checker_unit_tests_pass() {
    require_python();
    let o = run_python(
        &["-m", "unittest", "discover", "-s", ".", "-p", "test_*.py"],
        Duration::from_secs(5 * 60),
    );
    assert!(o.success, "{}\n{}", o.stdout, o.stderr);
}
