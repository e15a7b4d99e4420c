//! The fixtures' command line: the subcommands the multi-process tests start, and a clear
//! refusal of anything else. (This test is also what makes `cargo test --workspace` build
//! `rop-fixture` for the root package's tests.)

use std::process::{Command, Stdio};

fn fixture(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rop-fixture"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("rop-fixture starts")
}

#[test]
fn the_fixture_lists_the_subcommands_the_tests_start() {
    let out = fixture(&["--help"]);
    assert!(out.status.success(), "{out:?}");
    let help = String::from_utf8_lossy(&out.stdout);
    for sub in ["selftest", "record-fixture"] {
        assert!(help.contains(sub), "`{sub}` missing from:\n{help}");
    }
}

#[test]
fn an_unknown_subcommand_is_refused_by_name() {
    let out = fixture(&["no-such-fixture"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-fixture"), "{err}");
}

#[test]
fn a_fixture_with_a_bad_option_is_refused_by_name() {
    let out = fixture(&["selftest", "--no-such-option"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--no-such-option"), "{err}");
}
