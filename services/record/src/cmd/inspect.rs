//! `rop inspect FILE`: summary of a recording (channels, counts, time span, gaps, hash) and
//! export of one channel to CSV.
//!
//! A truncated or corrupted file is reported up to the damage on stdout; the command then
//! fails with the damage and its byte offset.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde_json::Value;

use crate::analyze::analyze;
use crate::codec::decode_message;
use crate::{Codec, read_file};

/// Arguments of `rop inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Print the analysis as JSON.
    #[arg(long)]
    pub json: bool,
    /// Export this channel (service name) to CSV.
    #[arg(long, requires = "out")]
    pub csv: Option<String>,
    /// CSV output file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Compare channels with another recording, sample for sample (exit 1 if any differ).
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// Channels to compare (comma separated; default: every channel of both files).
    #[arg(long, value_delimiter = ',', requires = "compare")]
    pub channels: Vec<String>,
}

/// Runs `rop inspect`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let (Some(ch), Some(out)) = (&args.csv, &args.out) {
        return export_csv(&args.file, ch, out);
    }
    let (a, _) = analyze(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    if let Some(other) = &args.compare {
        return compare(&args, &a, other);
    }
    let mut o = std::io::stdout().lock();
    if args.json {
        writeln!(o, "{}", serde_json::to_string(&a)?)?;
    } else {
        let span = |ns: Option<u64>| {
            ns.map_or_else(|| "-".to_owned(), |t| format!("{:.6}", t as f64 * 1e-9))
        };
        writeln!(
            o,
            "file      {} ({} bytes)",
            args.file.display(),
            a.file_bytes
        )?;
        writeln!(o, "complete  {}", if a.complete { "yes" } else { "no" })?;
        if a.cut_chunk_messages > 0 {
            writeln!(
                o,
                "messages  {} ({} of them from the chunk the file ends inside, before the cut)",
                a.messages, a.cut_chunk_messages
            )?;
        } else {
            writeln!(o, "messages  {}", a.messages)?;
        }
        writeln!(o, "time      {} .. {} s", span(a.start_ns), span(a.end_ns))?;
        writeln!(o, "sha256    {} (recomputed)", a.sha256)?;
        if let Some(s) = &a.recorder_summary {
            let sha = s.get("sha256").and_then(Value::as_str).unwrap_or("-");
            writeln!(
                o,
                "recorder  sha256 {sha} ({}), lost {}, missed before subscribe {}",
                if sha == a.sha256 {
                    "matches"
                } else {
                    "DIFFERS"
                },
                s.get("lost").unwrap_or(&Value::Null),
                s.get("missed_before_subscribe").unwrap_or(&Value::Null)
            )?;
        } else {
            writeln!(
                o,
                "recorder  no summary record (recording did not finish cleanly)"
            )?;
        }
        writeln!(
            o,
            "{:<32} {:<24} {:>9} {:>14} {:>14} {:>6} {:>9}",
            "CHANNEL", "TYPE", "COUNT", "FIRST_S", "LAST_S", "GAPS", "MALFORMED"
        )?;
        for (name, c) in &a.channels {
            writeln!(
                o,
                "{:<32} {:<24} {:>9} {:>14} {:>14} {:>6} {:>9}",
                name,
                c.type_name,
                c.messages,
                span(c.first_ns),
                span(c.last_ns),
                c.seq_gaps,
                c.malformed
            )?;
        }
        for (name, c) in &a.channels {
            if let Some(m) = &c.first_malformed {
                writeln!(o, "malformed {name}: {m}")?;
            }
        }
    }
    o.flush()?;
    if let Some(d) = &a.damage {
        bail!("{}: {d}", args.file.display());
    }
    Ok(())
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&p, x, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(&format!("{prefix}[{i}]"), x, out);
            }
        }
        Value::Null => out.push((prefix.to_owned(), "NaN".to_owned())),
        Value::String(s) => out.push((prefix.to_owned(), s.replace([',', '\n'], " "))),
        x => out.push((prefix.to_owned(), x.to_string())),
    }
}

fn export_csv(file: &Path, channel: &str, out: &Path) -> anyhow::Result<()> {
    let mut rows: Vec<Vec<(String, String)>> = Vec::new();
    let mut codec: Option<Codec> = None;
    let mut err: Option<anyhow::Error> = None;
    let report = read_file(file, |r, m| {
        if err.is_some() || r.channels[m.channel].topic != channel {
            return;
        }
        let c = match codec {
            Some(c) => c,
            None => match Codec::by_name(r.channels[m.channel].type_name()) {
                Some(c) => *codec.insert(c),
                None => {
                    err = Some(anyhow::anyhow!("channel {channel} has an unknown type"));
                    return;
                }
            },
        };
        let res = decode_message(&r.channels[m.channel].message_encoding, m.data)
            .map_err(anyhow::Error::from)
            .and_then(|(h, raw)| Ok((h, c.payload_value(&raw)?)));
        match res {
            Ok((h, p)) => {
                let mut row = vec![
                    ("log_time_ns".to_owned(), m.log_time.to_string()),
                    ("seq".to_owned(), h.seq.to_string()),
                    ("tick".to_owned(), h.tick.to_string()),
                    ("time_ns".to_owned(), h.time_ns.to_string()),
                    ("source".to_owned(), h.source.to_string()),
                ];
                flatten("", &p, &mut row);
                rows.push(row);
            }
            Err(e) => err = Some(e.context(format!("message at offset {}", m.offset))),
        }
    })
    .with_context(|| format!("reading {}", file.display()))?;
    if let Some(e) = err {
        return Err(e);
    }
    if report.channel_index(channel).is_none() {
        let names: Vec<&str> = report.channels.iter().map(|c| c.topic.as_str()).collect();
        bail!(
            "no channel {channel:?} in {}; channels: {names:?}",
            file.display()
        );
    }
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?,
    );
    if let Some(first) = rows.first() {
        let head: Vec<&str> = first.iter().map(|(k, _)| k.as_str()).collect();
        writeln!(w, "{}", head.join(","))?;
    }
    for r in &rows {
        let vals: Vec<&str> = r.iter().map(|(_, v)| v.as_str()).collect();
        writeln!(w, "{}", vals.join(","))?;
    }
    w.flush()?;
    eprintln!(
        "wrote {} rows of {channel} to {}",
        rows.len(),
        out.display()
    );
    if let Some(d) = report.damage {
        bail!(
            "{}: {d} (the CSV holds the rows before the damage)",
            file.display()
        );
    }
    Ok(())
}

fn compare(args: &Args, a: &crate::analyze::Analysis, other: &Path) -> anyhow::Result<()> {
    let (b, _) = analyze(other).with_context(|| format!("reading {}", other.display()))?;
    for (f, x) in [(args.file.as_path(), a), (other, &b)] {
        if let Some(d) = &x.damage {
            bail!("{}: {d}", f.display());
        }
    }
    let names: Vec<String> = if args.channels.is_empty() {
        let mut n: Vec<String> = a
            .channels
            .keys()
            .chain(b.channels.keys())
            .cloned()
            .collect();
        n.sort();
        n.dedup();
        n
    } else {
        args.channels.clone()
    };
    let mut o = std::io::stdout().lock();
    let mut differ = Vec::new();
    for n in &names {
        let (x, y) = (a.channels.get(n), b.channels.get(n));
        let same = matches!((x, y), (Some(x), Some(y)) if x.sha256 == y.sha256 && x.messages == y.messages);
        let count = |c: Option<&crate::analyze::ChannelStats>| {
            c.map_or_else(|| "-".to_owned(), |c| c.messages.to_string())
        };
        writeln!(
            o,
            "{:<32} {:>9} {:>9} {}",
            n,
            count(x),
            count(y),
            if same { "identical" } else { "DIFFERENT" }
        )?;
        if !same {
            differ.push(n.clone());
        }
    }
    o.flush()?;
    if !differ.is_empty() {
        bail!(
            "{} and {} differ on {differ:?}",
            args.file.display(),
            other.display()
        );
    }
    Ok(())
}
