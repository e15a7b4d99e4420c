//! Tests of the wire form and the assembler: round trips, decoding of damaged and random
//! datagrams, the golden datagram, the assembler's limits and the encoder's errors.
#![allow(clippy::unwrap_used)]

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::*;

const QOS: WireQos = WireQos {
    history: 1,
    buffer: 2,
    publishers: 3,
    subscribers: 4,
    nodes: 5,
};

fn sample<'a>(service: &'a str, seq: u64, payload: &'a [u8]) -> Sample<'a> {
    Sample {
        service,
        type_name: "rop::msg::PlannedSegment",
        qos: QOS,
        header: SampleHeader {
            seq,
            tick: seq * 10,
            time_ns: seq * 1_000_000,
            source: 0xfeed_beef,
        },
        payload,
    }
}

fn encode(mtu: usize, s: &Sample<'_>) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let n = Encoder::new(mtu).unwrap().encode(s, &mut out).unwrap();
    assert_eq!(n, out.len());
    out
}

fn assert_same(a: &Assembled, s: &Sample<'_>) {
    assert_eq!(a.service, s.service);
    assert_eq!(a.type_name, s.type_name);
    assert_eq!(a.qos, s.qos);
    assert_eq!(a.header, s.header);
    assert!(
        a.payload == s.payload,
        "payload differs (len {} vs {})",
        a.payload.len(),
        s.payload.len()
    );
}

/// Pushes datagrams in the given order; returns the samples completed.
fn assemble(asm: &mut Assembler, datagrams: &[&Vec<u8>]) -> Vec<Assembled> {
    let mut done = Vec::new();
    for d in datagrams {
        let f = decode(d).unwrap();
        if let Some(a) = asm.push(&f, 0).unwrap() {
            done.push(a);
        }
    }
    done
}

fn nonzero(rng: &mut ChaCha8Rng, len: usize) -> Vec<u8> {
    (0..len).map(|_| rng.random_range(1..=255u8)).collect()
}

/// Recomputes the CRC of a datagram changed on purpose.
fn reseal(d: &mut [u8]) {
    d[12..16].fill(0);
    let crc = crc32fast::hash(d);
    d[12..16].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn round_trip_every_size_and_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut mostly_zero = nonzero(&mut rng, 32_824);
    mostly_zero[32_824 - 30 * 1024..].fill(0);
    let payloads = [
        vec![],
        vec![0],
        vec![9],
        nonzero(&mut rng, 152),
        vec![0; 152],
        nonzero(&mut rng, 1200),
        mostly_zero,
        nonzero(&mut rng, 32_824),
        nonzero(&mut rng, MAX_PAYLOAD),
    ];
    for mtu in [MIN_MTU, DEFAULT_MTU, 9000] {
        for (i, p) in payloads.iter().enumerate() {
            let s = sample("plan/segment", i as u64 + 1, p);
            let dgs = encode(mtu, &s);
            assert!(
                dgs.iter().all(|d| d.len() <= mtu),
                "a datagram exceeds mtu {mtu}"
            );
            let mut orders: Vec<Vec<&Vec<u8>>> =
                vec![dgs.iter().collect(), dgs.iter().rev().collect()];
            let mut shuffled: Vec<&Vec<u8>> = dgs.iter().collect();
            shuffled.shuffle(&mut rng);
            orders.push(shuffled);
            let mut dup: Vec<&Vec<u8>> = dgs.iter().chain(dgs.iter()).collect();
            dup.shuffle(&mut rng);
            orders.push(dup);
            for order in orders {
                let mut asm = Assembler::new(Limits::default());
                let done = assemble(&mut asm, &order);
                assert_eq!(done.len(), 1, "size {} mtu {mtu}: one sample", p.len());
                assert_same(&done[0], &s);
                assert_eq!(asm.pending(), 0);
                assert_eq!(asm.dropped(), 0);
                assert_eq!(asm.duplicates() as usize, order.len() - dgs.len());
            }
        }
    }
}

#[test]
fn trailing_zeros_are_not_carried() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let full = nonzero(&mut rng, 32_824);
    let mut mostly_zero = full.clone();
    mostly_zero[32_824 - 30 * 1024..].fill(0);
    let used: usize = 32_824 - 30 * 1024; // 2104 bytes
    let room = DEFAULT_MTU - HEADER_LEN - "plan/segment".len() - "rop::msg::PlannedSegment".len();
    let full_n = encode(DEFAULT_MTU, &sample("plan/segment", 1, &full)).len();
    let zero_n = encode(DEFAULT_MTU, &sample("plan/segment", 1, &mostly_zero)).len();
    assert_eq!(full_n, 32_824usize.div_ceil(room));
    assert_eq!(zero_n, used.div_ceil(room));
    assert_eq!(zero_n, 2);
    let all_zero = encode(DEFAULT_MTU, &sample("plan/segment", 1, &[0; 32_824]));
    assert_eq!(all_zero.len(), 1);
    let f = decode(&all_zero[0]).unwrap();
    assert_eq!((f.payload_len, f.carried_len, f.data.len()), (32_824, 0, 0));
    assert_eq!(all_zero[0].len(), HEADER_LEN + 12 + 24);
}

#[test]
fn link_seq_counts_datagrams() {
    let mut e = Encoder::new(DEFAULT_MTU).unwrap();
    let mut out = Vec::new();
    let big = vec![1u8; 5000];
    e.encode(&sample("s", 1, &big), &mut out).unwrap();
    e.encode(&sample("s", 2, &[1]), &mut out).unwrap();
    let seqs: Vec<u64> = out.iter().map(|d| decode(d).unwrap().link_seq).collect();
    assert_eq!(seqs, (0..out.len() as u64).collect::<Vec<_>>());
    assert_eq!(e.next_link_seq(), out.len() as u64);
}

const GOLDEN: [u8; 98] = [
    0x52, 0x4f, 0x50, 0x42, 0x01, 0x00, 0x00, 0x00, 0x01, 0x00, 0x03, 0x01, 0xfc, 0x39, 0x2a,
    0xfa, //
    0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x07, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, //
    0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x09, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, //
    0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, 0x01, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00,
    0x00, //
    0x03, 0x00, 0x00, 0x00, 0x04, 0x00, 0x00, 0x00, 0x05, 0x00, 0x00, 0x00, 0x04, 0x00, 0x00,
    0x00, //
    0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x61, 0x2f, 0x62,
    0x54, //
    0xaa, 0xbb,
];

fn golden_sample(payload: &[u8]) -> Sample<'_> {
    Sample {
        service: "a/b",
        type_name: "T",
        qos: QOS,
        header: SampleHeader {
            seq: 7,
            tick: 8,
            time_ns: 9,
            source: 0x0102_0304_0506_0708,
        },
        payload,
    }
}

#[test]
fn golden_datagram() {
    let payload = [0xAA, 0xBB, 0, 0];
    let s = golden_sample(&payload);
    let mut e = Encoder::new(DEFAULT_MTU).unwrap();
    e.encode(&s, &mut Vec::new()).unwrap(); // link_seq 0
    let mut out = Vec::new();
    e.encode(&s, &mut out).unwrap();
    assert_eq!(out, vec![GOLDEN.to_vec()], "the wire form changed");
    let f = decode(&GOLDEN).unwrap();
    let want = Frame {
        link_seq: 1,
        service: "a/b",
        type_name: "T",
        qos: QOS,
        header: s.header,
        payload_len: 4,
        carried_len: 2,
        index: 0,
        count: 1,
        offset: 0,
        data: &[0xAA, 0xBB],
    };
    assert_eq!(f, want);
    let a = Assembler::new(Limits::default())
        .push(&f, 0)
        .unwrap()
        .unwrap();
    assert_same(&a, &s);
}

/// A datagram of a few fragments (index 1 of 3), to damage.
fn middle_fragment() -> Vec<u8> {
    let payload: Vec<u8> = (0..2500u32).map(|i| (i % 251 + 1) as u8).collect();
    let dgs = encode(DEFAULT_MTU, &sample("nav/state", 3, &payload));
    assert_eq!(dgs.len(), 3);
    dgs[1].clone()
}

#[test]
fn every_truncation_is_an_error_naming_a_field() {
    for d in [GOLDEN.to_vec(), middle_fragment()] {
        for len in 0..d.len() {
            match decode(&d[..len]) {
                Err(WireError::Truncated {
                    field,
                    offset,
                    need,
                    have,
                }) => {
                    assert!(!field.is_empty());
                    assert!(have < need, "len {len}: {field} at {offset}");
                    assert_eq!(offset + have, len);
                }
                other => panic!("len {len}: {other:?}"),
            }
        }
        let mut longer = d.clone();
        longer.push(0);
        assert_eq!(
            decode(&longer),
            Err(WireError::TrailingBytes {
                offset: d.len(),
                extra: 1
            })
        );
    }
    let e = decode(&GOLDEN[..56]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "datagram truncated: field `qos.history` at offset 56 needs 4 bytes, 0 left"
    );
}

#[test]
fn every_byte_flip_is_an_error() {
    for d in [GOLDEN.to_vec(), middle_fragment()] {
        for i in 0..d.len() {
            for x in [0x01, 0x80, 0xff] {
                let mut bad = d.clone();
                bad[i] ^= x;
                let e = decode(&bad).unwrap_err();
                let ok = match i {
                    0..4 => matches!(e, WireError::BadMagic { .. }),
                    4 => matches!(e, WireError::Version { .. }),
                    _ => !matches!(e, WireError::BadMagic { .. } | WireError::Version { .. }),
                };
                assert!(ok, "byte {i} ^ {x:#x}: {e}");
            }
        }
    }
}

#[test]
fn field_checks_behind_a_valid_checksum() {
    let d = middle_fragment();
    let cases: [(usize, &[u8], &str); 9] = [
        (5, &[1], "flags"),
        (6, &[3, 0], "index"),
        (8, &[0, 0], "count"),
        (76, &[0, 0, 0x20, 0], "payload_len"), // 2 MiB
        (80, &[0, 0x10, 0, 0], "carried_len"), // 4096 > payload_len
        (84, &[0xff, 0xff, 0, 0], "data_len"), // offset + data overruns carried_len
        (92, &[0xff], "service"),              // bad UTF-8
        (92 + 9, &[0xc3], "type_name"),
        (8, &[2, 0], "data_len"), // index 1 of 2 is last and must end at carried_len
    ];
    for (at, bytes, field) in cases {
        let mut bad = d.clone();
        bad[at..at + bytes.len()].copy_from_slice(bytes);
        reseal(&mut bad);
        match decode(&bad) {
            Err(WireError::Invalid { field: f, .. }) => assert_eq!(f, field, "at {at}"),
            other => panic!("at {at}: {other:?}"),
        }
    }
    // fragment 0 must start at 0
    let payload = vec![1u8; 2500];
    let mut first = encode(DEFAULT_MTU, &sample("nav/state", 3, &payload))[0].clone();
    first[84] = 1;
    reseal(&mut first);
    assert!(matches!(
        decode(&first),
        Err(WireError::Invalid {
            field: "offset",
            ..
        })
    ));
    // a fragment carrying no data of a sample carrying some
    let mut empty = GOLDEN.to_vec();
    empty.truncate(96);
    empty[88] = 0;
    reseal(&mut empty);
    assert!(matches!(
        decode(&empty),
        Err(WireError::Invalid {
            field: "data_len",
            ..
        })
    ));
    // an overrun message names the field and the offset
    let mut over = d.clone();
    over[84..88].copy_from_slice(&2000u32.to_le_bytes());
    reseal(&mut over);
    let e = decode(&over).unwrap_err();
    assert!(e.to_string().contains("`data_len` at offset 88"), "{e}");
}

#[test]
fn random_input_never_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..100_000 {
        let len = rng.random_range(0..2000);
        let mut d: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        assert!(decode(&d).is_err());
        if len >= 5 {
            d[..4].copy_from_slice(&MAGIC);
            d[4] = VERSION;
            let _ = decode(&d);
        }
    }
    // valid datagrams with random mutations, some resealed so the field checks are reached;
    // whatever decodes goes into an assembler.
    let payload: Vec<u8> = (0..5000u32).map(|i| (i % 7) as u8).collect();
    let dgs = encode(MIN_MTU, &sample("x", 1, &payload));
    let mut asm = Assembler::new(Limits {
        max_partial: 8,
        timeout_ns: 10,
    });
    let (mut decoded, mut checksum) = (0, 0);
    for round in 0..100_000u64 {
        let mut d = dgs[rng.random_range(0..dgs.len())].clone();
        for _ in 0..rng.random_range(1..4) {
            match rng.random_range(0..4) {
                0 if !d.is_empty() => {
                    let i = rng.random_range(0..d.len());
                    d[i] = rng.random();
                }
                1 if d.len() >= HEADER_LEN => {
                    // the length and placement fields
                    let i = rng.random_range(HEADER_LEN - 36..HEADER_LEN);
                    d[i] = rng.random();
                }
                2 => d.truncate(rng.random_range(0..=d.len())),
                3 => d.push(rng.random()),
                _ => {}
            }
        }
        if rng.random_bool(0.7) && d.len() >= 16 {
            reseal(&mut d);
        }
        match decode(&d) {
            Ok(f) => {
                decoded += 1;
                let _ = asm.push(&f, round);
            }
            Err(WireError::Checksum { .. }) => checksum += 1,
            Err(_) => {}
        }
        asm.expire(round);
    }
    assert!(
        decoded > 1000 && checksum > 1000,
        "decoded {decoded}, checksum {checksum}"
    );
}

#[test]
fn interleaved_samples_complete() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let payloads: Vec<Vec<u8>> = (0..6).map(|i| nonzero(&mut rng, 3000 + 700 * i)).collect();
    let services = ["a", "b", "a", "b", "c", "a"];
    let samples: Vec<Sample<'_>> = (0..6)
        .map(|i| {
            let mut s = sample(services[i], 1 + i as u64 / 2, &payloads[i]);
            s.header.source = i as u64 % 2;
            s
        })
        .collect();
    let mut e = Encoder::new(DEFAULT_MTU).unwrap();
    let mut all = Vec::new();
    for s in &samples {
        e.encode(s, &mut all).unwrap();
    }
    let mut order: Vec<&Vec<u8>> = all.iter().collect();
    order.shuffle(&mut rng);
    let mut asm = Assembler::new(Limits::default());
    let done = assemble(&mut asm, &order);
    assert_eq!(done.len(), 6);
    for s in &samples {
        let a = done
            .iter()
            .find(|a| a.service == s.service && a.header == s.header)
            .unwrap();
        assert_same(a, s);
    }
    assert_eq!((asm.pending(), asm.dropped()), (0, 0));
}

#[test]
fn capacity_drops_the_oldest() {
    let payload = vec![5u8; 3000];
    let firsts: Vec<Vec<Vec<u8>>> = (1..=4)
        .map(|seq| encode(DEFAULT_MTU, &sample("s", seq, &payload)))
        .collect();
    let mut asm = Assembler::new(Limits {
        max_partial: 3,
        timeout_ns: u64::MAX,
    });
    for (i, dgs) in firsts.iter().enumerate() {
        assert!(
            asm.push(&decode(&dgs[0]).unwrap(), i as u64)
                .unwrap()
                .is_none()
        );
    }
    assert_eq!((asm.pending(), asm.dropped()), (3, 1));
    // seq 1 was dropped: its remaining fragments start it anew, evicting seq 2
    for d in &firsts[0][1..] {
        assert!(asm.push(&decode(d).unwrap(), 10).unwrap().is_none());
    }
    assert_eq!((asm.pending(), asm.dropped()), (3, 2));
    // seq 3 and 4 complete
    for dgs in &firsts[2..] {
        let mut got = None;
        for d in &dgs[1..] {
            got = asm.push(&decode(d).unwrap(), 11).unwrap();
        }
        assert_eq!(got.unwrap().payload, payload);
    }
    assert_eq!((asm.pending(), asm.dropped()), (1, 2));

    let mut none = Assembler::new(Limits {
        max_partial: 0,
        timeout_ns: 1,
    });
    assert!(
        none.push(&decode(&firsts[0][0]).unwrap(), 0)
            .unwrap()
            .is_none()
    );
    assert_eq!((none.pending(), none.dropped()), (0, 1));
    let one = encode(DEFAULT_MTU, &sample("s", 9, &[1, 2]));
    assert!(none.push(&decode(&one[0]).unwrap(), 0).unwrap().is_some());
}

#[test]
fn expire_drops_by_timeout() {
    let payload = vec![5u8; 3000];
    let a = encode(DEFAULT_MTU, &sample("s", 1, &payload));
    let b = encode(DEFAULT_MTU, &sample("s", 2, &payload));
    let mut asm = Assembler::new(Limits {
        max_partial: 64,
        timeout_ns: 100,
    });
    asm.push(&decode(&a[0]).unwrap(), 1000).unwrap();
    asm.push(&decode(&b[0]).unwrap(), 1050).unwrap();
    assert_eq!(asm.expire(1100), 0);
    assert_eq!(asm.expire(1101), 1);
    assert_eq!((asm.pending(), asm.dropped()), (1, 1));
    assert_eq!(asm.expire(1151), 1);
    assert_eq!((asm.pending(), asm.dropped()), (0, 2));
    assert_eq!(asm.expire(5000), 0);
}

#[test]
fn late_duplicates_are_ignored_and_restarts_are_not() {
    let payload = vec![5u8; 3000];
    let dgs = encode(DEFAULT_MTU, &sample("s", 1, &payload));
    let refs: Vec<&Vec<u8>> = dgs.iter().collect();
    let mut asm = Assembler::new(Limits {
        max_partial: 4,
        timeout_ns: 100,
    });
    assert_eq!(assemble(&mut asm, &refs).len(), 1);
    assert_eq!(assemble(&mut asm, &refs).len(), 0);
    assert_eq!((asm.pending(), asm.dropped(), asm.duplicates()), (0, 0, 3));
    // after the timeout the same fragments are a new sample
    asm.expire(1000);
    assert!(asm.push(&decode(&dgs[0]).unwrap(), 1000).unwrap().is_none());
    assert_eq!(asm.pending(), 1);
    // a restarted publisher: same key, other header
    let mut s = sample("s", 1, &[7]);
    s.header.time_ns += 1;
    let one = encode(DEFAULT_MTU, &s);
    let mut asm = Assembler::new(Limits::default());
    assert_eq!(assemble(&mut asm, &refs).len(), 1);
    assert_eq!(assemble(&mut asm, &[&one[0]]).len(), 1);
}

#[test]
fn mismatches_drop_the_partial() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let payload = nonzero(&mut rng, 3000);
    let s = sample("s", 1, &payload);
    let dgs = encode(DEFAULT_MTU, &s);
    assert_eq!(dgs.len(), 3);
    let first = decode(&dgs[0]).unwrap();
    let second = decode(&dgs[1]).unwrap();
    let other_type = Frame {
        type_name: "Other",
        ..second
    };
    let other_qos = Frame {
        qos: WireQos { history: 9, ..QOS },
        ..second
    };
    let other_tick = Frame {
        header: SampleHeader {
            tick: 1,
            ..second.header
        },
        ..second
    };
    let other_len = Frame {
        payload_len: 3001,
        ..second
    };
    let other_carried = Frame {
        carried_len: 2999,
        ..second
    };
    let other_count = Frame { count: 4, ..second };
    let overlap = Frame {
        offset: second.offset - 1,
        ..second
    };
    let same_index_elsewhere = Frame {
        data: &first.data[..10],
        ..first
    };
    let mut changed = first.data.to_vec();
    changed[5] ^= 1;
    let changed_data = Frame {
        data: &changed,
        ..first
    };
    let cases = [
        (other_type, "type_name"),
        (other_qos, "qos"),
        (other_tick, "header"),
        (other_len, "payload_len"),
        (other_carried, "carried_len"),
        (other_count, "count"),
        (overlap, "offset"),
        (same_index_elsewhere, "index"),
        (changed_data, "data"),
    ];
    let mut asm = Assembler::new(Limits::default());
    for (i, (bad, field)) in cases.iter().enumerate() {
        assert!(asm.push(&first, 0).unwrap().is_none());
        assert_eq!(asm.pending(), 1);
        assert_eq!(
            asm.push(bad, 0),
            Err(WireError::Mismatch { field }),
            "{field}"
        );
        assert_eq!((asm.pending(), asm.dropped()), (0, i as u64 + 1));
    }
    // after a mismatch the sample still assembles from good fragments
    let refs: Vec<&Vec<u8>> = dgs.iter().collect();
    let done = assemble(&mut asm, &refs);
    assert_eq!(done.len(), 1);
    assert_same(&done[0], &s);
}

#[test]
fn placement_contradicting_index_order_is_refused() {
    // Fragments as a hand-made sender might cut them: the rule is tiling in index order.
    let payload = vec![3u8; 300];
    let g = |index: u16, count: u16, offset: u32, len: usize| Frame {
        link_seq: 0,
        service: "s",
        type_name: "T",
        qos: QOS,
        header: SampleHeader::default(),
        payload_len: 300,
        carried_len: 300,
        index,
        count,
        offset,
        data: &payload[offset as usize..offset as usize + len],
    };
    // uneven pieces that tile in order are fine
    let mut asm = Assembler::new(Limits::default());
    assert_eq!(asm.push(&g(2, 3, 100, 200), 0), Ok(None));
    assert_eq!(asm.push(&g(0, 3, 0, 50), 0), Ok(None));
    assert_eq!(
        asm.push(&g(1, 3, 50, 50), 0).unwrap().unwrap().payload,
        payload
    );
    // index 2 placed before index 1
    let mut asm = Assembler::new(Limits::default());
    asm.push(&g(0, 4, 0, 50), 0).unwrap();
    asm.push(&g(3, 4, 250, 50), 0).unwrap();
    asm.push(&g(1, 4, 150, 100), 0).unwrap();
    assert_eq!(
        asm.push(&g(2, 4, 50, 100), 0),
        Err(WireError::Mismatch { field: "index" })
    );
    assert_eq!((asm.pending(), asm.dropped()), (0, 1));
    // overlap
    let mut asm = Assembler::new(Limits::default());
    asm.push(&g(0, 3, 0, 50), 0).unwrap();
    asm.push(&g(1, 3, 200, 50), 0).unwrap();
    assert_eq!(
        asm.push(&g(2, 3, 50, 250), 0),
        Err(WireError::Mismatch { field: "offset" })
    );
    // all indices arrived but a gap is left
    let mut asm = Assembler::new(Limits::default());
    asm.push(&g(0, 3, 0, 50), 0).unwrap();
    asm.push(&g(1, 3, 100, 50), 0).unwrap();
    assert_eq!(
        asm.push(&g(2, 3, 200, 100), 0),
        Err(WireError::Mismatch { field: "offset" })
    );
    // a hand-made frame breaking the per-fragment rules is refused and changes nothing
    let mut asm = Assembler::new(Limits::default());
    let overrun = Frame {
        carried_len: 40,
        ..g(0, 3, 0, 50)
    };
    assert!(matches!(
        asm.push(&overrun, 0),
        Err(WireError::Invalid {
            field: "data_len",
            ..
        })
    ));
    assert_eq!((asm.pending(), asm.dropped()), (0, 0));
}

#[test]
fn encoder_errors() {
    for mtu in [0, MIN_MTU - 1, MAX_MTU + 1, usize::MAX] {
        assert_eq!(Encoder::new(mtu).unwrap_err(), WireError::Mtu { mtu });
    }
    assert!(Encoder::new(MIN_MTU).is_ok() && Encoder::new(MAX_MTU).is_ok());
    let mut e = Encoder::new(DEFAULT_MTU).unwrap();
    let mut out = Vec::new();
    let long = "x".repeat(MAX_NAME + 1);
    let max = "x".repeat(MAX_NAME);
    let p = [1u8; 4];
    let mut s = sample("", 1, &p);
    assert_eq!(
        e.encode(&s, &mut out),
        Err(WireError::NameTooLong {
            field: "service",
            len: 0
        })
    );
    s.service = &long;
    assert_eq!(
        e.encode(&s, &mut out),
        Err(WireError::NameTooLong {
            field: "service",
            len: 256
        })
    );
    s.service = &max;
    s.type_name = "";
    assert_eq!(
        e.encode(&s, &mut out),
        Err(WireError::NameTooLong {
            field: "type_name",
            len: 0
        })
    );
    s.type_name = &long;
    assert_eq!(
        e.encode(&s, &mut out),
        Err(WireError::NameTooLong {
            field: "type_name",
            len: 256
        })
    );
    s.type_name = &max;
    assert_eq!(e.encode(&s, &mut out), Ok(1)); // 92 + 510 + 4 ≤ 1200
    let big = vec![1u8; MAX_PAYLOAD + 1];
    s.payload = &big;
    assert_eq!(
        e.encode(&s, &mut out),
        Err(WireError::PayloadTooLarge {
            len: MAX_PAYLOAD + 1
        })
    );
    // names fill the smallest mtu
    let mut small = Encoder::new(MIN_MTU).unwrap();
    s.payload = &p;
    assert_eq!(
        small.encode(&s, &mut out),
        Err(WireError::Mtu { mtu: MIN_MTU })
    );
    // 1 MiB at 1 byte per datagram
    let mut tight = Encoder::new(HEADER_LEN + 255 + 255 + 1).unwrap();
    let mb = vec![1u8; MAX_PAYLOAD];
    s.payload = &mb;
    assert_eq!(
        tight.encode(&s, &mut out),
        Err(WireError::TooManyFragments {
            needed: MAX_PAYLOAD
        })
    );
    assert_eq!(out.len(), 1, "errors append nothing");
    assert_eq!(e.next_link_seq(), 1);
    assert_eq!(
        WireError::NameTooLong {
            field: "service",
            len: 0
        }
        .to_string(),
        "field `service` is 0 bytes long: it must be 1..=255 bytes"
    );
}

#[test]
fn carried_len_is_the_last_nonzero_byte_plus_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for len in (0..200).chain([4095, 4096, 4097]) {
        for _ in 0..8 {
            let mut p = vec![0u8; len];
            let last = if len > 0 && rng.random_bool(0.9) {
                let at = rng.random_range(0..len);
                p[at] = rng.random_range(1..=255);
                for b in &mut p[..at] {
                    *b = rng.random();
                }
                at + 1
            } else {
                0
            };
            let dgs = encode(MAX_MTU, &sample("s", 1, &p));
            let f = decode(&dgs[0]).unwrap();
            assert_eq!(
                (f.payload_len as usize, f.carried_len as usize),
                (len, last)
            );
        }
    }
}
