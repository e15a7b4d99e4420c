//! What the wire form costs per sample: encode, decode and assemble of a 152-byte sample,
//! of a 32_824-byte sample with every byte used (31 datagrams at the default MTU), and of
//! the same size with only the first 2104 bytes used (2 datagrams: trailing zeros are not
//! sent).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rop_bridge::{Assembler, DEFAULT_MTU, Encoder, Limits, Sample, SampleHeader, WireQos, decode};

fn payload(len: usize, used: usize) -> Vec<u8> {
    (0..len)
        .map(|i| if i < used { (i % 251 + 1) as u8 } else { 0 })
        .collect()
}

fn case(c: &mut Criterion, name: &str, payload: &[u8]) {
    let s = Sample {
        service: "plan/segment",
        type_name: "rop::msg::PlannedSegment",
        qos: WireQos {
            history: 1,
            buffer: 4,
            publishers: 1,
            subscribers: 8,
            nodes: 16,
        },
        header: SampleHeader {
            seq: 1,
            tick: 2,
            time_ns: 3,
            source: 4,
        },
        payload,
    };
    let mut enc = Encoder::new(DEFAULT_MTU).expect("mtu");
    let mut datagrams = Vec::new();
    enc.encode(&s, &mut datagrams).expect("encode");
    let mut g = c.benchmark_group(format!("wire/{name}"));
    g.throughput(Throughput::Bytes(payload.len() as u64));
    g.bench_function("encode", |b| {
        b.iter(|| {
            let mut out = Vec::with_capacity(datagrams.len());
            black_box(enc.encode(black_box(&s), &mut out).expect("encode"));
            out
        })
    });
    g.bench_function("decode", |b| {
        b.iter(|| {
            for d in &datagrams {
                black_box(decode(black_box(d)).expect("decode"));
            }
        })
    });
    g.bench_function("decode+assemble", |b| {
        b.iter(|| {
            let mut asm = Assembler::new(Limits::default());
            let mut done = None;
            for d in &datagrams {
                let f = decode(black_box(d)).expect("decode");
                done = asm.push(&f, 0).expect("push").or(done);
            }
            assert_eq!(done.map(|a| a.payload.len()), Some(payload.len()));
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    case(c, "152", &payload(152, 152));
    case(c, "32824_full", &payload(32_824, 32_824));
    case(c, "32824_mostly_zero", &payload(32_824, 32_824 - 30 * 1024));
}

criterion_group!(benches, bench);
criterion_main!(benches);
