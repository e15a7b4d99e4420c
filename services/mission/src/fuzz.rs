//! Fuzzing of every text parser of a scenario (proptest, in the normal test command): the
//! closed-loop scenario and its aircraft file, a planning problem, a DEM grid and the
//! ground station's command lines, each from a valid input mutated at random (bytes
//! replaced, inserted, deleted, spans repeated, the text cut) and from random text. Each
//! case must return, `Ok` or an error that names what is wrong; none may panic.
//! `PROPTEST_CASES=1000000 cargo test --release -p rop-mission fuzz` runs a longer search.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::Config;

use crate::scenario::{FLIGHT_DEMO, PIONEER_GT, Scenario};

/// Cases per parser unless `PROPTEST_CASES` says otherwise.
const CASES: u32 = 10_000;

fn config() -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CASES);
    Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    }
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    Replace(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Repeat(usize, usize),
    Cut(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    // Bytes that matter to the formats: digits, signs, separators, quotes, brackets,
    // newlines, letters of `inf`/`nan`, and any byte at all.
    let byte = prop_oneof![
        prop::sample::select(b"0123456789-+.eE =\"'[]{},#\n\tinfaINFNA_".to_vec()),
        any::<u8>(),
    ];
    prop_oneof![
        4 => (any::<usize>(), byte.clone()).prop_map(|(i, b)| Edit::Replace(i, b)),
        3 => (any::<usize>(), byte).prop_map(|(i, b)| Edit::Insert(i, b)),
        3 => any::<usize>().prop_map(Edit::Delete),
        1 => (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Repeat(i, n)),
        1 => any::<usize>().prop_map(Edit::Cut),
    ]
}

fn mutate(base: &str, edits: &[Edit]) -> String {
    let mut b = base.as_bytes().to_vec();
    for e in edits {
        let n = b.len().max(1);
        match *e {
            Edit::Replace(i, x) if !b.is_empty() => b[i % n] = x,
            Edit::Insert(i, x) => b.insert(i % (b.len() + 1), x),
            Edit::Delete(i) if !b.is_empty() => {
                b.remove(i % n);
            }
            Edit::Repeat(i, len) if !b.is_empty() => {
                let i = i % n;
                let span = b[i..(i + len).min(b.len())].to_vec();
                b.splice(i..i, span);
            }
            Edit::Cut(i) => b.truncate(i % (b.len() + 1)),
            _ => {}
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec(edit(), 1..8)
}

/// A small valid DEM grid (ESRI ASCII), as the real one is written.
fn small_dem() -> String {
    let mut s = String::from(
        "ncols 12\nnrows 10\nxllcorner -84.41\nyllcorner 36.44\ncellsize 0.000833\nNODATA_value -9999\n",
    );
    for r in 0..10 {
        for c in 0..12 {
            s.push_str(&format!("{} ", 400 + 3 * r + 2 * c));
        }
        s.push('\n');
    }
    s
}

const PLAN: &str = include_str!("../../../config/scenarios/plans/moving_threat.toml");

proptest! {
    #![proptest_config(config())]

    #[test]
    fn a_mutated_scenario_is_loaded_or_refused_without_a_panic(e in edits()) {
        let text = mutate(FLIGHT_DEMO, &e);
        if let Err(err) = Scenario::from_text(Path::new("fuzz.toml"), &text, Some(PIONEER_GT)) {
            prop_assert!(err.to_string().contains("fuzz.toml"), "{err}");
        }
    }

    #[test]
    fn a_mutated_aircraft_file_is_loaded_or_refused_without_a_panic(e in edits()) {
        let text = mutate(PIONEER_GT, &e);
        let _ = Scenario::from_text(Path::new("fuzz.toml"), FLIGHT_DEMO, Some(&text));
    }

    #[test]
    fn a_mutated_planning_problem_is_resolved_or_refused_without_a_panic(e in edits()) {
        let text = mutate(PLAN, &e);
        if let Ok(s) = crate::plan::Scenario::parse(&text) {
            let _ = crate::plan::resolve(s, None);
        }
    }

    #[test]
    fn a_mutated_dem_is_loaded_or_refused_without_a_panic(e in edits()) {
        let text = mutate(&small_dem(), &e);
        let opts = rop_planner::grid::GridOptions::default();
        if let Err(err) = crate::dem::terrain(Path::new("fuzz.asc"), &text, 36.44, -84.41, &opts) {
            prop_assert!(err.to_string().contains("fuzz.asc"), "{err}");
        }
    }

    #[test]
    fn a_command_line_is_parsed_or_refused_without_a_panic(
        base in prop::sample::select(vec![
            "replan 2", "trajUpload", "trajGo", "popup 7 1200 -300 40 8000", "remove 7",
            "move 7 100 200", "status", "shutdown", "help",
        ]),
        e in edits(),
        noise in "\\PC{0,40}",
    ) {
        let _ = crate::parse_command(&mutate(base, &e));
        let _ = crate::parse_command(&noise);
    }
}

#[test]
fn the_mutator_changes_its_input() {
    let out = mutate(
        "abcdef",
        &[Edit::Delete(0), Edit::Insert(100, b'x'), Edit::Cut(3)],
    );
    assert_eq!(out, "bcd");
    assert_eq!(mutate("ab", &[Edit::Repeat(0, 2)]), "abab");
}
