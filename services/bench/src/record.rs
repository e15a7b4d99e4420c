//! `rop bench record`: what recording costs a lockstep run, measured side by side.
//!
//! Runs the same scenario (default: the built-in flight demonstration) as `rop run` child
//! processes, once without recording (`--no-record`, the baseline), once recording (the
//! default) and once per extra `--variant`, in every round, the order rotating from round to
//! round so a drifting machine load is spread over all of them. It reports per variant the
//! median, lowest and highest wall time (the launcher's, process start to last exit), the
//! split into start-up (until every participant joined) and ticking, the CPU time of every
//! process of the run, and per round the ratio to the baseline run of the same round.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, bail};
use serde_json::{Value, json};

use crate::stats::{median, quantile};
use rop_bus::cpu::CpuTime;

/// One measured `rop run`.
#[derive(Clone, Debug)]
struct Sample {
    wall_s: f64,
    joined_s: f64,
    ticking_s: f64,
    cpu_s: f64,
    recorder_cpu_s: Option<f64>,
    messages: Option<u64>,
}

/// A variant: a name and the `rop run` arguments that make it.
#[derive(Clone, Debug)]
pub struct Variant {
    name: String,
    /// Another `rop` binary to run (another build, compared side by side); default: this one.
    bin: Option<PathBuf>,
    args: Vec<String>,
}

/// Parses `NAME=ARGS` (ARGS: `rop run` arguments separated by spaces).
pub fn parse_variant(s: &str) -> Result<Variant, String> {
    let (name, args) = s.split_once('=').ok_or_else(|| {
        format!("variant {s:?}: expected NAME=ARGS, e.g. nocomp=--record-arg=--compression=none")
    })?;
    let name = name.trim();
    if name.is_empty() || name.contains(char::is_whitespace) {
        return Err(format!("variant {s:?}: the name must be one word"));
    }
    if matches!(name, "no-record" | "record") {
        return Err(format!(
            "variant {s:?}: `no-record` and `record` are always measured; pick another name"
        ));
    }
    let mut args: Vec<String> = args.split_whitespace().map(str::to_owned).collect();
    let bin = match args.first().and_then(|a| a.strip_prefix("--bin=")) {
        Some(b) => {
            let b = PathBuf::from(b);
            if !b.is_file() {
                return Err(format!("variant {s:?}: {} is not a file", b.display()));
            }
            args.remove(0);
            Some(b)
        }
        None => None,
    };
    if let Some(bad) = args.iter().find(|a| {
        matches!(
            a.split('=').next(),
            Some("--out" | "--quiet" | "--realtime" | "--interactive")
        )
    }) {
        return Err(format!(
            "variant {s:?}: {bad} is set by the bench (lockstep, quiet, its own output directory)"
        ));
    }
    Ok(Variant {
        name: name.to_owned(),
        bin,
        args,
    })
}

fn read(dir: &Path, name: &str) -> anyhow::Result<Value> {
    let p = dir.join(name);
    let b = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_slice(&b).with_context(|| format!("parsing {}", p.display()))
}

fn measure_once(
    exe: &Path,
    scenario: Option<&Path>,
    dir: &Path,
    args: &[String],
) -> anyhow::Result<Sample> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let log = dir.with_extension("log");
    let mut c = Command::new(exe);
    c.arg("run");
    if let Some(s) = scenario {
        c.arg(s);
    }
    c.arg("--quiet").arg("--out").arg(dir).args(args);
    let f = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    c.stdin(Stdio::null()).stdout(Stdio::null()).stderr(f);
    let st = c.status().context("starting rop run")?;
    if !st.success() {
        bail!(
            "rop run {} failed with {st} (see {})",
            args.join(" "),
            log.display()
        );
    }
    let s = read(dir, "summary.json")?;
    let sitl = read(dir, "sitl.json")?;
    let num = |v: &Value, k: &str, what: &str| {
        v[k].as_f64()
            .with_context(|| format!("{what} has no number {k:?}"))
    };
    let wall_s = num(&s, "wall_s", "summary.json")?;
    // Start-up and CPU figures are newer than some builds `--bin` may run: NaN if absent.
    let joined_s = sitl["joined_s"].as_f64().unwrap_or(f64::NAN);
    let cpu_s = CpuTime::total_in(&s["cpu"]["processes"]).unwrap_or(f64::NAN);
    let rec = &s["recording"]["summary"];
    let recorder_cpu_s = CpuTime::total_in(&rec["cpu"]);
    Ok(Sample {
        wall_s,
        joined_s,
        ticking_s: num(&sitl, "wall_s", "sitl.json")? - joined_s,
        cpu_s,
        recorder_cpu_s,
        messages: rec["messages"].as_u64(),
    })
}

/// Runs the bench; prints a table or one JSON object.
pub fn run(
    scenario: Option<PathBuf>,
    rounds: usize,
    extra: Vec<Variant>,
    out: Option<PathBuf>,
    json_out: bool,
) -> anyhow::Result<()> {
    if rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    if let Some(s) = &scenario {
        rop_mission::Scenario::load(s)?; // a bad scenario fails here, not in a child
    }
    let mut variants = vec![
        Variant {
            name: "no-record".into(),
            bin: None,
            args: vec!["--no-record".into()],
        },
        Variant {
            name: "record".into(),
            bin: None,
            args: Vec::new(),
        },
    ];
    for v in extra {
        if variants.iter().any(|w| w.name == v.name) {
            bail!("variant {:?} is given twice", v.name);
        }
        variants.push(v);
    }
    let exe = std::env::current_exe().context("locating the rop binary")?;
    let (base, temporary) = match out {
        Some(d) => (d, false),
        None => (
            std::env::temp_dir().join(format!("rop-bench-record-{}", std::process::id())),
            true,
        ),
    };
    std::fs::create_dir_all(&base).with_context(|| format!("creating {}", base.display()))?;
    let n = variants.len();
    let mut samples: Vec<Vec<Sample>> = vec![Vec::new(); n];
    let result = (|| -> anyhow::Result<()> {
        for r in 0..rounds {
            for i in 0..n {
                let v = (r + i) % n;
                let dir = base.join(&variants[v].name);
                let bin = variants[v].bin.as_deref().unwrap_or(&exe);
                let s = measure_once(bin, scenario.as_deref(), &dir, &variants[v].args)?;
                eprintln!(
                    "rop bench record: round {}/{rounds} {:<12} wall {:.3} s (start-up {:.3}, ticking {:.3}), cpu {:.2} s",
                    r + 1,
                    variants[v].name,
                    s.wall_s,
                    s.joined_s,
                    s.ticking_s,
                    s.cpu_s
                );
                samples[v].push(s);
            }
        }
        Ok(())
    })();
    match (&result, temporary) {
        // A failed run's log is what the error points to: keep it.
        (Err(_), true) => eprintln!(
            "rop bench record: the runs' outputs are kept in {}",
            base.display()
        ),
        (Ok(()), true) => {
            let _ = std::fs::remove_dir_all(&base);
        }
        (_, false) => {}
    }
    result?;

    let col = |v: usize, f: fn(&Sample) -> f64| samples[v].iter().map(f).collect::<Vec<f64>>();
    let mut out_variants = Vec::new();
    for (v, var) in variants.iter().enumerate() {
        let walls = col(v, |s| s.wall_s);
        let ratios: Vec<f64> = (0..rounds)
            .map(|r| samples[v][r].wall_s / samples[0][r].wall_s)
            .collect();
        let rec_cpu: Vec<f64> = samples[v].iter().filter_map(|s| s.recorder_cpu_s).collect();
        out_variants.push(json!({
            "name": var.name,
            "bin": var.bin.as_ref().map(|b| b.display().to_string()),
            "args": var.args,
            "wall_s": { "median": median(&walls), "min": walls.iter().copied().fold(f64::INFINITY, f64::min),
                        "max": walls.iter().copied().fold(0.0, f64::max), "rounds": walls },
            "startup_s_median": median(&col(v, |s| s.joined_s)),
            "ticking_s_median": median(&col(v, |s| s.ticking_s)),
            "cpu_s_median": median(&col(v, |s| s.cpu_s)),
            "recorder_cpu_s_median": if rec_cpu.is_empty() { Value::Null } else { json!(median(&rec_cpu)) },
            "messages_recorded": samples[v].first().and_then(|s| s.messages),
            "ratio_to_no_record": { "median": median(&ratios),
                                    "q1": quantile(&ratios, 0.25),
                                    "q3": quantile(&ratios, 0.75),
                                    "min": ratios.iter().copied().fold(f64::INFINITY, f64::min),
                                    "max": ratios.iter().copied().fold(0.0, f64::max),
                                    "rounds": ratios },
        }));
    }
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_owned));
    let report = json!({
        "bench": "record",
        "scenario": scenario.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "built-in flight demo".into()),
        "rounds": rounds,
        "load_average_1min_at_end": load,
        "variants": out_variants,
    });
    if json_out {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{:<12} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>11} {:>15}",
            "variant",
            "wall_med",
            "wall_min",
            "wall_max",
            "startup",
            "ticking",
            "cpu",
            "ratio_med",
            "ratio_q1..q3"
        );
        for v in report["variants"].as_array().into_iter().flatten() {
            println!(
                "{:<12} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.2} {:>11.3} {:>15}",
                v["name"].as_str().unwrap_or(""),
                v["wall_s"]["median"].as_f64().unwrap_or(f64::NAN),
                v["wall_s"]["min"].as_f64().unwrap_or(f64::NAN),
                v["wall_s"]["max"].as_f64().unwrap_or(f64::NAN),
                v["startup_s_median"].as_f64().unwrap_or(f64::NAN),
                v["ticking_s_median"].as_f64().unwrap_or(f64::NAN),
                v["cpu_s_median"].as_f64().unwrap_or(f64::NAN),
                v["ratio_to_no_record"]["median"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                format!(
                    "{:.3}..{:.3}",
                    v["ratio_to_no_record"]["q1"].as_f64().unwrap_or(f64::NAN),
                    v["ratio_to_no_record"]["q3"].as_f64().unwrap_or(f64::NAN)
                ),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_are_parsed_and_bad_ones_refused() {
        let v = parse_variant("nocomp=--record-arg=--compression=none --wait poll").unwrap();
        assert_eq!(v.name, "nocomp");
        assert_eq!(
            v.args,
            ["--record-arg=--compression=none", "--wait", "poll"]
        );
        assert!(parse_variant("nocomp").unwrap_err().contains("NAME=ARGS"));
        assert!(
            parse_variant("record=--wait poll")
                .unwrap_err()
                .contains("always measured")
        );
        assert!(
            parse_variant("x=--out /tmp/x")
                .unwrap_err()
                .contains("set by the bench")
        );
        assert!(
            parse_variant(" =--wait poll")
                .unwrap_err()
                .contains("one word")
        );
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[f64::NAN, 1.0, 3.0]), 2.0);
        // Quartiles interpolate between order statistics.
        let v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(quantile(&v, 0.25), 2.0);
        assert_eq!(quantile(&v, 0.75), 4.0);
        assert_eq!(quantile(&[1.0, 2.0], 0.25), 1.25);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 5.0);
        assert!(quantile(&[f64::NAN], 0.5).is_nan());
    }
}
