//! Multi-process tests of recording, replay and introspection: real `rop` processes, each
//! test in its own iceoryx2 namespace, each child under a hard time bound, shared memory
//! checked clean at the end.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::common::{Run, rop, s, spawn, term};
use rop_contracts::msg::{self, ExtMan0, Header, Message, PlannedSegment, TypeVisitor, WorldEvent};
use rop_contracts::names::Qos;
use rop_record::analyze::analyze;
use rop_record::codec::decode_message;
use rop_record::live::ServiceInfo;
use rop_record::{Codec, Compression, Encoding, RecordingWriter, read_file};
use rop_testkit::selftest::pattern;

const LIMIT: Duration = Duration::from_secs(60);

fn tmp(run: &Run) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rop-{}", run.id));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

struct Bytes(u64);
impl TypeVisitor for Bytes {
    type Out = Vec<u8>;
    fn visit<T: Message>(self) -> Vec<u8> {
        bytemuck::bytes_of(&pattern::<T>(self.0)).to_vec()
    }
}

#[test]
fn a_real_time_recording_reads_back_with_its_channels_schemas_and_counts() {
    real_time_recording("rec-rt", None);
}

#[test]
fn a_json_recording_reads_back_the_same_way() {
    real_time_recording("rec-rt-json", Some("json"));
}

/// `rop record` in real time for `run` into `file`, its summary into `summary`.
fn record_args<'a>(run: &'a Run, file: &'a Path, summary: &'a Path) -> Vec<&'a str> {
    vec![
        "record",
        "--run",
        &run.id,
        "--out",
        s(file),
        "--summary",
        s(summary),
    ]
}

/// In real time the recorder listens to a service until its rate is known: a fast one
/// (3 kHz, far more per 50 ms period than its buffer of 64 holds) keeps waking it and loses
/// nothing; a slow one (100 Hz) is then only drained on the period (`woken_by` names the
/// fast one only).
#[test]
fn a_real_time_recording_keeps_every_sample_of_a_fast_service() {
    let run = Run::new("rec-rt-rates");
    let dir = tmp(&run);
    let file = dir.join("rates.mcap");
    let summary = dir.join("rates.json");
    let rec = spawn("record", &record_args(&run, &file, &summary));
    let publisher = |topic: &str, count: &str, hz: &str| {
        let t = format!("{topic}=ExtMan0");
        spawn(
            topic,
            &[
                "record-fixture",
                "publish",
                "--run",
                &run.id,
                "--topic",
                &t,
                "--count",
                count,
                "--rate-hz",
                hz,
                "--wait-subscribers",
                "1",
            ],
        )
    };
    let slow = publisher("rop/t/slow", "150", "100");
    let fast = publisher("rop/t/fast", "4500", "3000");
    fast.wait(LIMIT).ok("fast publisher");
    slow.wait(LIMIT).ok("slow publisher");
    term(rec.pid());
    rec.wait(LIMIT).ok("record");
    let sum: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&summary).expect("summary")).expect("json");
    assert_eq!(sum["lost"], 0, "{sum:#}");
    assert_eq!(sum["channels"]["rop/t/fast"]["messages"], 4500, "{sum:#}");
    assert_eq!(sum["channels"]["rop/t/slow"]["messages"], 150, "{sum:#}");
    assert_eq!(
        sum["woken_by"],
        serde_json::json!(["rop/t/fast"]),
        "{sum:#}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    run.assert_clean();
}

/// Records three fixture services in real time (`--encoding`, default cdr) and reads them
/// back: names, schemas, encodings, counts, exact payloads.
fn real_time_recording(name: &str, encoding: Option<&str>) {
    let run = Run::new(name);
    let dir = tmp(&run);
    let file = dir.join("rt.mcap");
    let summary = dir.join("rt.json");
    let mut rargs = record_args(&run, &file, &summary);
    if let Some(e) = encoding {
        rargs.extend(["--encoding", e]);
    }
    let rec = spawn("record", &rargs);
    let topics = [
        ("rop/t/state", ExtMan0::TYPE_NAME),
        ("rop/t/world", WorldEvent::TYPE_NAME),
        ("rop/t/segment", PlannedSegment::TYPE_NAME),
    ];
    let targs: Vec<String> = topics.iter().map(|(n, t)| format!("{n}={t}")).collect();
    let mut args = vec!["record-fixture", "publish", "--run", &run.id];
    for t in &targs {
        args.extend(["--topic", t]);
    }
    args.extend([
        "--count",
        "40",
        "--rate-hz",
        "400",
        "--wait-subscribers",
        "1",
    ]);
    spawn("publish", &args).wait(LIMIT).ok("publish");
    term(rec.pid());
    rec.wait(LIMIT).ok("record");

    // The project's own reader: names, schemas, encodings, counts, exact payloads.
    let mut seen: Vec<(String, Header, Vec<u8>)> = Vec::new();
    let report = read_file(&file, |r, m| {
        let (h, raw) =
            decode_message(&r.channels[m.channel].message_encoding, m.data).expect("decodable");
        assert_eq!(m.log_time, h.time_ns);
        assert_eq!(u64::from(m.sequence), h.seq);
        seen.push((r.channels[m.channel].topic.clone(), h, raw));
    })
    .expect("read");
    assert!(report.complete, "{:?}", report.damage);
    assert_eq!(report.profile, "rop");
    for (name, ty) in topics {
        let c = &report.channels[report.channel_index(name).expect(name)];
        assert_eq!(c.type_name(), ty);
        if encoding == Some("json") {
            assert_eq!(c.schema, ty);
            assert_eq!(c.schema_encoding, "jsonschema");
            assert_eq!(c.message_encoding, "json");
            let schema: serde_json::Value = serde_json::from_slice(&c.schema_data).expect("schema");
            assert_eq!(schema["title"], ty);
        } else {
            assert_eq!(c.schema, rop_record::ros2::schema_name(ty));
            assert_eq!(c.schema_encoding, "ros2msg");
            assert_eq!(c.message_encoding, "cdr");
            let text = std::str::from_utf8(&c.schema_data).expect("text");
            assert!(text.starts_with(&format!("# {ty}")), "{text}");
            assert!(text.contains("\nrop/Header header\n"), "{text}");
        }
        let mine: Vec<_> = seen.iter().filter(|(n, _, _)| n == name).collect();
        assert_eq!(mine.len(), 40, "{name}");
        for (k, (_, h, raw)) in mine.iter().enumerate() {
            assert_eq!(h.seq, k as u64 + 1);
            assert_eq!(
                raw,
                &msg::visit_type(ty, Bytes(k as u64)).expect("type"),
                "{name} #{k}"
            );
        }
    }
    let sum: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&summary).expect("summary")).expect("json");
    assert_eq!(sum["messages"], 120);
    assert_eq!(sum["lost"], 0);
    assert_eq!(sum["channels"]["rop/t/segment"]["messages"], 40);

    // CSV export of one channel: a header and one row per sample.
    let csv = dir.join("state.csv");
    let out = rop()
        .args([
            "inspect",
            s(&file),
            "--csv",
            "rop/t/state",
            "--out",
            s(&csv),
        ])
        .output()
        .expect("inspect csv");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).expect("csv");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 41);
    assert!(
        lines[0].starts_with("log_time_ns,seq,tick,time_ns,source,"),
        "{}",
        lines[0]
    );
    assert!(lines[0].contains("pos_ned_m[2]"), "{}", lines[0]);
    let _ = std::fs::remove_dir_all(&dir);
    run.assert_clean();
}

/// One lockstep run of the fixtures (source, answerer, recorder, master); returns the
/// summary JSON.
/// Records `ticks` lockstep ticks of the fixture; `extra`: more `rop record` arguments.
fn lockstep_recording(run: &Run, file: &Path, ticks: u64, extra: &[&str]) -> serde_json::Value {
    let summary = file.with_extension("json");
    let mut src = spawn(
        "source",
        &[
            "record-fixture",
            "ls-source",
            "--run",
            &run.id,
            "--slot",
            "0",
        ],
    );
    let mut echo = spawn(
        "echo",
        &["record-fixture", "ls-echo", "--run", &run.id, "--slot", "1"],
    );
    // Start the recorder once the others have their services: nothing is missed.
    src.wait_for_line("ready", LIMIT);
    echo.wait_for_line("ready", LIMIT);
    let mut args = vec![
        "record",
        "--run",
        &run.id,
        "--slot",
        "2",
        "--out",
        s(file),
        "--summary",
        s(&summary),
    ];
    args.extend_from_slice(extra);
    let rec = spawn("record", &args);
    let t = ticks.to_string();
    spawn(
        "master",
        &[
            "selftest",
            "lockstep-master",
            "--run",
            &run.id,
            "--participants",
            "3",
            "--ticks",
            &t,
        ],
    )
    .wait(LIMIT)
    .ok("master");
    for p in [src, echo, rec] {
        let name = p.name.clone();
        p.wait(LIMIT).ok(&name);
    }
    serde_json::from_slice(&std::fs::read(&summary).expect("summary")).expect("json")
}

#[test]
fn a_lockstep_recording_hashes_the_same_twice_and_replay_reproduces_the_output() {
    let ticks = 1500;
    let (ra, rb) = (Run::new("rec-ls-a"), Run::new("rec-ls-b"));
    let dir = tmp(&ra);
    let (fa, fb) = (dir.join("a.mcap"), dir.join("b.mcap"));
    let sa = lockstep_recording(&ra, &fa, ticks, &[]);
    // The second gives the core away after every sample and lags less: the same file.
    let sb = lockstep_recording(&rb, &fb, ticks, &["--yield-every", "1", "--lag-ticks", "6"]);
    ra.assert_clean();
    rb.assert_clean();
    for sm in [&sa, &sb] {
        assert_eq!(sm["mode"], "lockstep");
        assert_eq!(sm["lost"], 0, "{sm}");
        assert_eq!(sm["missed_before_subscribe"], 0, "{sm}");
        let c = &sm["channels"];
        assert_eq!(c["rop/selftest/rec/in"]["messages"], ticks);
        assert_eq!(c["rop/selftest/rec/out"]["messages"], ticks - 1);
        assert_eq!(c["rop/selftest/rec/events"]["messages"], ticks / 10);
        // Every tick plus the stop tick; the acknowledgements are not recorded.
        assert_eq!(c["rop/clock/tick"]["messages"], ticks + 1);
        assert!(c.get("rop/clock/ack").is_none());
    }
    assert_eq!(sa["sha256"], sb["sha256"], "two lockstep runs, one hash");
    let (a, _) = analyze(&fa).expect("analyze");
    assert_eq!(
        serde_json::Value::from(a.sha256.clone()),
        sa["sha256"],
        "file agrees"
    );

    // Replay the recorded input and events into a fresh answerer, recording again.
    let rr = Run::new("rec-replay");
    let fr = dir.join("r.mcap");
    let mut echo = spawn(
        "echo",
        &["record-fixture", "ls-echo", "--run", &rr.id, "--slot", "0"],
    );
    echo.wait_for_line("ready", LIMIT);
    let rec = spawn(
        "record",
        &["record", "--run", &rr.id, "--slot", "1", "--out", s(&fr)],
    );
    spawn(
        "replay",
        &[
            "replay",
            s(&fa),
            "--run",
            &rr.id,
            "--participants",
            "2",
            "--services",
            "rop/selftest/rec/in,rop/selftest/rec/events",
        ],
    )
    .wait(LIMIT)
    .ok("replay");
    echo.wait(LIMIT).ok("echo");
    rec.wait(LIMIT).ok("record");
    let out = rop()
        .args([
            "inspect",
            s(&fa),
            "--compare",
            s(&fr),
            "--channels",
            "rop/selftest/rec/in,rop/selftest/rec/events,rop/selftest/rec/out",
        ])
        .output()
        .expect("compare");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(text.matches("identical").count(), 3, "{text}");
    let _ = std::fs::remove_dir_all(&dir);
    rr.assert_clean();
}

/// File offsets of the chunk records of an MCAP file (opcode 0x06).
fn chunk_offsets(b: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut off = 8;
    while off + 9 <= b.len() {
        let len = u64::from_le_bytes(b[off + 1..off + 9].try_into().expect("8 bytes")) as usize;
        if b[off] == 0x06 {
            out.push(off);
        }
        off += 9 + len;
    }
    out
}

#[test]
fn a_damaged_recording_names_the_offset_and_inspect_reports_the_prefix() {
    let run = Run::new("rec-damage");
    let dir = tmp(&run);
    for enc in [Encoding::Cdr, Encoding::Json] {
        damaged(&run, &dir.join(format!("{enc:?}")), enc);
    }
    let _ = std::fs::remove_dir_all(&dir);
    run.assert_clean();
}

fn damaged(run: &Run, dir: &Path, encoding: Encoding) {
    std::fs::create_dir_all(dir).expect("dir");
    let file = dir.join("whole.mcap");
    let mut w = RecordingWriter::create(&file, Compression::Zstd, encoding).expect("create");
    let info = ServiceInfo {
        name: "rop/t/state".into(),
        type_name: ExtMan0::TYPE_NAME.into(),
        size: std::mem::size_of::<ExtMan0>(),
        header_type: Header::TYPE_NAME.into(),
        qos: Qos::stream(4),
        nodes: 1,
    };
    let ch = w
        .add_channel(&info, Codec::by_name("ExtMan0").expect("codec"))
        .expect("channel");
    for k in 0..2000u64 {
        let h = Header {
            seq: k + 1,
            tick: k,
            time_ns: k * 1_000_000,
            source: 1,
        };
        w.write(ch, &h, bytemuck::bytes_of(&pattern::<ExtMan0>(k)))
            .expect("write");
        if k % 200 == 199 {
            w.flush().expect("flush");
        }
    }
    w.finish().expect("finish");
    let bytes = std::fs::read(&file).expect("read");
    let ok = rop().args(["inspect", s(&file)]).output().expect("inspect");
    assert!(ok.status.success());
    assert!(String::from_utf8_lossy(&ok.stdout).contains("complete  yes"));

    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).expect("write");
    // One flipped byte inside the records of the fourth chunk.
    let mut flipped = bytes.clone();
    let mid = chunk_offsets(&bytes)[3] + 9 + 100;
    flipped[mid] ^= 0xff;
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, &flipped).expect("write");
    for (f, what) in [
        (&cut, "truncated at byte offset"),
        (&bad, "corrupted at byte offset"),
    ] {
        let out = rop().args(["inspect", s(f)]).output().expect("inspect");
        let (so, se) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(!out.status.success(), "damage must fail: {so}");
        assert!(se.contains(what), "{se}");
        assert!(so.contains("complete  no"), "{so}");
        // The prefix is reported: the channel and the messages of the chunks before.
        let line = so
            .lines()
            .find(|l| l.starts_with("rop/t/state"))
            .unwrap_or_else(|| panic!("channel listed: {so}"));
        let count: u64 = line
            .split_whitespace()
            .nth(2)
            .and_then(|c| c.parse().ok())
            .expect("count");
        assert!((200..2000).contains(&count), "{line}");
        let replay = rop()
            .args(["replay", s(f), "--run", &run.id])
            .output()
            .expect("replay");
        assert!(!replay.status.success());
        assert!(String::from_utf8_lossy(&replay.stderr).contains("byte offset"));
    }
}

#[test]
fn echo_prints_json_lines_and_top_lists_the_services() {
    let run = Run::new("rec-echo");
    let mut p = spawn(
        "publish",
        &[
            "record-fixture",
            "publish",
            "--run",
            &run.id,
            "--topic",
            "rop/t/echo=ExtMan0",
            "--topic",
            "rop/t/world=WorldEvent",
            "--count",
            "300",
            "--rate-hz",
            "100",
            "--wait-subscribers",
            "1",
            // Both echo and top subscribe to rop/t/echo: publishing must wait for echo too,
            // or echo may join after the first sample (seen once in five suite runs).
            "--wait-for",
            "rop/t/echo=2",
        ],
    );
    let echo = spawn(
        "echo",
        &["echo", "rop/t/echo", "--run", &run.id, "--count", "5"],
    );
    // The publisher waits for a subscriber on every topic: give rop/t/world one via top.
    let top = rop()
        .args([
            "top",
            "--run",
            &run.id,
            "--once",
            "--json",
            "--interval-s",
            "1.0",
        ])
        .output()
        .expect("top");
    assert!(
        top.status.success(),
        "{}",
        String::from_utf8_lossy(&top.stderr)
    );
    let e = echo.wait(LIMIT).ok("echo");
    let lines: Vec<&str> = e.stdout.lines().collect();
    assert_eq!(lines.len(), 5, "{}", e.stdout);
    for (k, l) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
        assert_eq!(v["service"], "rop/t/echo");
        assert_eq!(v["header"]["seq"], k as u64 + 1);
        assert!(v["payload"]["pos_ned_m"].is_array(), "{l}");
    }
    let t: serde_json::Value =
        serde_json::from_slice(&top.stdout).expect("top prints one JSON document");
    let svc = t["services"].as_array().expect("services");
    let world = svc
        .iter()
        .find(|s| s["service"] == "rop/t/world")
        .unwrap_or_else(|| panic!("listed: {t}"));
    assert_eq!(world["type"], WorldEvent::TYPE_NAME);
    // One publisher exists. Once (CI, fresh clone, under load) iceoryx2's port count said 2
    // for a moment; not seen again in 42 runs: the bound, not the exact figure, is checked.
    assert!(
        world["publishers"]
            .as_u64()
            .is_some_and(|n| (1..=2).contains(&n)),
        "{t}"
    );
    assert!(world["samples"].as_u64().is_some_and(|n| n > 0), "{t}");
    assert!(svc.iter().any(|s| s["service"] == "rop/t/echo"), "{t}");
    assert!(
        t["nodes"]
            .as_array()
            .is_some_and(|n| n.iter().any(|x| x == "record-fixture-pub")),
        "{t}"
    );
    p.wait_for_line("publishing", LIMIT);
    term(p.pid());
    p.wait(LIMIT).ok("publish");
    run.assert_clean();
}

/// On the real flight demo: `rop run` records the demo; replaying the
/// planner's and interpolator's inputs (vehicle state, world events, ground-station
/// commands, and the altitude maps wdb answered with) into fresh `rop planner` and
/// `rop interp` processes, with `rop replay` as the lockstep master, reproduces the recorded
/// `rop/vehicle/extman1` stream (and the planned segments and map requests) bit for bit.
#[test]
fn replaying_the_demo_into_a_fresh_planner_and_interp_reproduces_extman1() {
    let run = Run::new("rec-demo");
    let dir = tmp(&run);
    let rec = dir.join("rec");
    let _ = std::fs::remove_dir_all(&rec);
    let demo = spawn("rop run", &["run", "--quiet", "--json", "--out", s(&rec)])
        .wait(Duration::from_secs(120))
        .ok("rop run");
    let summary: serde_json::Value = serde_json::from_str(&demo.stdout).expect("summary");
    assert_eq!(summary["mission_complete"], true, "{summary:#}");
    let r = &summary["recording"]["summary"];
    assert_eq!(r["lost"], 0, "{r:#}");
    assert_eq!(r["missed_before_subscribe"], 0, "{r:#}");
    assert_eq!(summary["record_sha256"], r["sha256"]);
    let original = rec.join("run.mcap");
    let replayed = dir.join("replay.mcap");
    let pout = dir.join("procs");
    let planner = spawn(
        "planner",
        &[
            "planner",
            "--run",
            &run.id,
            "--slot",
            "0",
            "--out",
            s(&pout),
        ],
    );
    let interp = spawn(
        "interp",
        &["interp", "--run", &run.id, "--slot", "1", "--out", s(&pout)],
    );
    let recorder = spawn(
        "record",
        &[
            "record",
            "--run",
            &run.id,
            "--slot",
            "2",
            "--await-slots",
            "2",
            "--out",
            s(&replayed),
        ],
    );
    spawn(
        "replay",
        &[
            "replay",
            s(&original),
            "--run",
            &run.id,
            "--participants",
            "3",
            "--services",
            "rop/vehicle/extman0,rop/world/events,rop/gcs/commands,rop/world/map",
        ],
    )
    .wait(Duration::from_secs(120))
    .ok("replay");
    for p in [planner, interp, recorder] {
        let name = p.name.clone();
        p.wait(LIMIT).ok(&name);
    }
    run.assert_clean();
    let cmp = rop()
        .args(["inspect", s(&original), "--compare", s(&replayed)])
        .args([
            "--channels",
            "rop/vehicle/extman1,rop/plan/segment,rop/world/map_request,rop/vehicle/extman0",
        ])
        .output()
        .expect("inspect");
    let out = String::from_utf8_lossy(&cmp.stdout);
    assert!(
        cmp.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&cmp.stderr)
    );
    assert!(out.contains("rop/vehicle/extman1"), "{out}");
    let a = analyze(&original).expect("original").0;
    assert!(a.channels["rop/vehicle/extman1"].messages > 20_000, "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes `n` pattern samples of type `T` on a new channel of `w`; returns, per sample, the
/// message as serde sees it with its header under `header`.
struct WriteSamples<'a> {
    w: &'a mut RecordingWriter,
    n: u64,
}
impl TypeVisitor for WriteSamples<'_> {
    type Out = (String, Vec<serde_json::Value>);
    fn visit<T: Message>(self) -> Self::Out {
        let short = rop_record::ros2::short_name(T::TYPE_NAME);
        let info = ServiceInfo {
            name: format!("rop/t/{short}"),
            type_name: T::TYPE_NAME.into(),
            size: std::mem::size_of::<T>(),
            header_type: Header::TYPE_NAME.into(),
            qos: Qos::stream(4),
            nodes: 1,
        };
        let ch = self
            .w
            .add_channel(&info, Codec::by_name(T::TYPE_NAME).expect("codec"))
            .expect("channel");
        let mut want = Vec::new();
        for k in 0..self.n {
            let v = pattern::<T>(k);
            let h = Header {
                seq: (k + 1) | (k << 40),
                tick: k * 7,
                time_ns: 1_000_000 * k + 3,
                source: u64::MAX - k,
            };
            self.w.write(ch, &h, bytemuck::bytes_of(&v)).expect("write");
            let mut j = serde_json::to_value(v).expect("json");
            j.as_object_mut()
                .expect("struct")
                .insert("header".into(), serde_json::to_value(h).expect("json"));
            want.push(j);
        }
        (info.name, want)
    }
}

/// `got` (numbers as strings, from tests/tools/mcap_check.py --dump) is `want` exactly.
fn same_value(want: &serde_json::Value, got: &serde_json::Value, path: &str) {
    use serde_json::Value;
    match (want, got) {
        (Value::Object(a), Value::Object(b)) => {
            let mut ka: Vec<_> = a.keys().collect();
            let mut kb: Vec<_> = b.keys().collect();
            ka.sort();
            kb.sort();
            assert_eq!(ka, kb, "{path}: fields");
            for (k, x) in a {
                same_value(x, &b[k], &format!("{path}.{k}"));
            }
        }
        (Value::Array(a), Value::Array(b)) => {
            assert_eq!(a.len(), b.len(), "{path}: length");
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                same_value(x, y, &format!("{path}[{i}]"));
            }
        }
        (Value::Number(n), Value::String(s)) if n.is_f64() => {
            let g: f64 = s.parse().unwrap_or_else(|_| panic!("{path}: {s:?}"));
            assert_eq!(
                g.to_bits(),
                n.as_f64().expect("f64").to_bits(),
                "{path}: {s}"
            );
        }
        // serde writes NaN as null; the decoder gives nan (any NaN: Python keeps no payload).
        (Value::Null, Value::String(s)) => assert_eq!(s, "nan", "{path}"),
        (Value::Number(n), Value::String(s)) => assert_eq!(&n.to_string(), s, "{path}"),
        (a, b) => panic!("{path}: expected {a}, decoded {b}"),
    }
}

/// The CDR claim checked by an independent decoder: a file with samples of every rop type
/// (random bytes) decoded field by field by mcap-ros2-support (tests/tools/mcap_check.py
/// --dump, from the ros2msg schema text) gives every field and the header of every sample.
/// Skipped when Python lacks mcap-ros2-support, unless ROP_REQUIRE_MCAP_PY is set (.ci/run
/// installs it and sets it).
#[test]
fn every_type_decodes_field_by_field_with_the_ros2_reference_decoder() {
    let have = std::process::Command::new("python3")
        .args(["-c", "import mcap, mcap_ros2"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        assert!(
            std::env::var_os("ROP_REQUIRE_MCAP_PY").is_none(),
            "python3 with mcap and mcap-ros2-support is required (ROP_REQUIRE_MCAP_PY)"
        );
        eprintln!("skipped: python3 has no mcap-ros2-support (pip install mcap-ros2-support)");
        return;
    }
    let run = Run::new("rec-ros2");
    let dir = tmp(&run);
    let file = dir.join("types.mcap");
    let mut w = RecordingWriter::create(&file, Compression::Zstd, Encoding::Cdr).expect("create");
    let mut want = std::collections::BTreeMap::new();
    for (name, _) in msg::ALL_TYPES {
        if *name == Header::TYPE_NAME {
            continue;
        }
        let (topic, samples) =
            msg::visit_type(name, WriteSamples { w: &mut w, n: 6 }).expect("type");
        want.insert(topic, samples);
    }
    w.finish().expect("finish");
    let dump = dir.join("dump.jsonl");
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/mcap_check.py");
    let out = std::process::Command::new("python3")
        .arg(&tool)
        .arg(&file)
        .arg("--dump")
        .arg(&dump)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let mut seen = std::collections::BTreeMap::<String, usize>::new();
    for line in std::fs::read_to_string(&dump).expect("dump").lines() {
        let d: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        let topic = d["topic"].as_str().expect("topic").to_owned();
        let k = seen.entry(topic.clone()).or_default();
        same_value(&want[&topic][*k], &d["message"], &format!("{topic}#{k}"));
        *k += 1;
    }
    assert_eq!(seen.len(), want.len());
    assert!(seen.values().all(|n| *n == 6), "{seen:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The flight demo cut to its first `duration_s` (the replan, the upload, the pop-up at
/// 60 s), written to `path`: for tests of mechanics, not of the whole flight.
fn short_demo(path: &Path, duration_s: f64) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let demo = root.join("config/scenarios/missions/flight_demo.toml");
    let text = std::fs::read_to_string(&demo).expect("the flight demo");
    let mut t: toml::Table = toml::from_str(&text).expect("the flight demo's TOML");
    let aircraft = root.join("config/aircraft/pioneer_gt.toml");
    t["vehicle"]["aircraft"] = toml::Value::String(s(&aircraft).to_owned());
    t["run"]["duration_s"] = toml::Value::Float(duration_s);
    std::fs::write(path, toml::to_string(&t).expect("TOML")).expect("writing the scenario");
    path.to_owned()
}

/// `rop bench record` runs a short demo without recording, recording and with each variant in
/// every round, and reports each against the round's baseline (figures are not asserted:
/// tests never assert durations; what is checked is that every run happened and is read).
#[test]
fn bench_record_runs_every_variant_in_every_round() {
    let run = Run::new("rec-bench");
    let dir = tmp(&run);
    let _ = std::fs::remove_dir_all(&dir);
    let short = short_demo(&dir.with_extension("toml"), 70.0);
    let exe = env!("CARGO_BIN_EXE_rop");
    let zstd = format!("zstd=--bin={exe} --record-arg=--compression=zstd");
    let done = spawn(
        "rop bench record",
        &[
            "bench",
            "record",
            s(&short),
            "--rounds",
            "2",
            "--json",
            "--out",
            s(&dir),
            "--variant",
            &zstd,
        ],
    )
    .wait(Duration::from_secs(240))
    .ok("rop bench record");
    let r: serde_json::Value = serde_json::from_str(&done.stdout).expect("bench JSON");
    let v = r["variants"].as_array().expect("variants");
    let names: Vec<&str> = v.iter().filter_map(|x| x["name"].as_str()).collect();
    assert_eq!(names, ["no-record", "record", "zstd"], "{r:#}");
    for x in v {
        assert_eq!(
            x["wall_s"]["rounds"].as_array().map(Vec::len),
            Some(2),
            "{x:#}"
        );
        let ratios = x["ratio_to_no_record"]["rounds"]
            .as_array()
            .expect("ratios");
        assert_eq!(ratios.len(), 2);
        assert!(
            ratios.iter().all(|q| q.as_f64().is_some_and(|q| q > 0.0)),
            "{x:#}"
        );
        assert!(x["cpu_s_median"].as_f64().is_some_and(|c| c > 0.0), "{x:#}");
        let q = &x["ratio_to_no_record"];
        let (q1, m, q3) = (q["q1"].as_f64(), q["median"].as_f64(), q["q3"].as_f64());
        assert!(
            matches!((q1, m, q3), (Some(a), Some(b), Some(c)) if a <= b && b <= c),
            "quartiles around the median: {x:#}"
        );
    }
    assert!(
        v[0]["ratio_to_no_record"]["rounds"]
            .as_array()
            .expect("ratios")
            .iter()
            .all(|q| q.as_f64() == Some(1.0))
    );
    assert!(v[0]["recorder_cpu_s_median"].is_null());
    // Both recording variants recorded the same messages; uncompressed by default in
    // lockstep, zstd on request (the files say so by their size).
    assert!(
        v[1]["messages_recorded"]
            .as_u64()
            .is_some_and(|n| n > 20_000),
        "{r:#}"
    );
    assert_eq!(v[1]["messages_recorded"], v[2]["messages_recorded"]);
    assert!(
        v[1]["recorder_cpu_s_median"]
            .as_f64()
            .is_some_and(|c| c > 0.0)
    );
    let size = |name: &str| std::fs::metadata(dir.join(name).join("run.mcap")).map(|m| m.len());
    let (plain, packed) = (size("record").expect("record"), size("zstd").expect("zstd"));
    assert!(
        packed * 2 < plain,
        "zstd {packed} B vs uncompressed {plain} B"
    );
    assert!(!dir.join("no-record").join("run.mcap").exists());
    // A bad variant is refused before anything runs.
    let bad = spawn(
        "rop bench record",
        &["bench", "record", "--variant", "record=--wait poll"],
    )
    .wait(Duration::from_secs(20));
    assert!(!bad.status.success());
    assert!(bad.stderr.contains("always measured"), "{}", bad.stderr);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&short);
}
