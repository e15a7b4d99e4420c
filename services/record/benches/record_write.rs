//! What the recorder spends per sample once a sample is copied out of shared memory:
//! encoding it, writing it into an MCAP chunk (uncompressed and zstd) and hashing it.
//! Samples are the flight demo's per-tick ones (clock tick, sensors, actuators, ExtMan0,
//! ExtMan1), 1000 of each kind per iteration, into a file in the temporary directory.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rop_contracts::msg::Header;
use rop_contracts::names::{ACTUATORS, CLOCK_TICK, EXTMAN0, EXTMAN1, SENSORS};
use rop_record::codec::{Codec, Encoding};
use rop_record::file::{Compression, RecordingWriter};
use rop_record::live::ServiceInfo;
use rop_record::recorder::hash_sample;
use sha2::{Digest, Sha256};

const PER_KIND: usize = 1000;

fn channels() -> Vec<(ServiceInfo, Codec)> {
    let kinds = [
        (CLOCK_TICK.name, CLOCK_TICK.qos, "rop.ClockTick.v1"),
        (SENSORS.name, SENSORS.qos, "rop.SensorState.v1"),
        (ACTUATORS.name, ACTUATORS.qos, "rop.ActuatorCmd.v1"),
        (EXTMAN0.name, EXTMAN0.qos, "rop.ExtMan0.v1"),
        (EXTMAN1.name, EXTMAN1.qos, "rop.ExtMan1.v1"),
    ];
    kinds
        .iter()
        .map(|(name, qos, ty)| {
            let codec = Codec::by_name(ty).expect("a rop type");
            let info = ServiceInfo {
                name: (*name).to_owned(),
                type_name: (*ty).to_owned(),
                size: codec.size,
                header_type: <Header as rop_contracts::msg::Message>::TYPE_NAME.to_owned(),
                qos: *qos,
                nodes: 2,
            };
            (info, codec)
        })
        .collect()
}

fn write_all(path: &std::path::Path, compression: Compression, hash: bool) {
    let chans = channels();
    let mut w = RecordingWriter::create(path, compression, Encoding::Cdr).expect("create");
    let ids: Vec<usize> = chans
        .iter()
        .map(|(info, codec)| w.add_channel(info, *codec).expect("channel"))
        .collect();
    let payloads: Vec<Vec<u8>> = chans
        .iter()
        .map(|(_, c)| (0..c.size).map(|i| (i * 7 + 3) as u8).collect())
        .collect();
    let mut h = Sha256::new();
    for tick in 0..PER_KIND as u64 {
        for (k, (info, _)) in chans.iter().enumerate() {
            let header = Header {
                seq: tick + 1,
                tick,
                time_ns: tick * 10_000_000,
                source: k as u64 + 1,
            };
            w.write(ids[k], &header, &payloads[k]).expect("write");
            if hash {
                hash_sample(&mut h, &info.name, &header, &payloads[k]);
            }
        }
    }
    black_box(h.finalize());
    w.finish().expect("finish");
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("rop-bench-write-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("bench.mcap");
    let mut g = c.benchmark_group("record_write");
    g.throughput(Throughput::Elements((PER_KIND * 5) as u64));
    g.bench_function("cdr_uncompressed_hashed", |b| {
        b.iter(|| write_all(&path, Compression::None, true))
    });
    g.bench_function("cdr_uncompressed_unhashed", |b| {
        b.iter(|| write_all(&path, Compression::None, false))
    });
    g.bench_function("cdr_zstd_hashed", |b| {
        b.iter(|| write_all(&path, Compression::Zstd, true))
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
