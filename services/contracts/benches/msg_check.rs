//! What [`Message::check`] costs per received sample, next to what taking the sample
//! already costs: `take_before` copies every sample out of shared memory, so the copy of
//! the same value is the baseline the check is measured against. The per-tick types
//! (sensors, ExtMan0, ExtMan1) and the two large sporadic ones at their largest (a segment
//! of 512 points, a map of 128 × 128 nodes).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rop_contracts::msg::plan::MAX_TRAJ_POINTS;
use rop_contracts::msg::world::MAX_MAP_NODES;
use rop_contracts::msg::{
    AltitudeMap, CommandSource, ExtMan0, ExtMan1, Message, PlannedSegment, SensorState,
};

fn pair<T: Message>(c: &mut Criterion, name: &str, v: &T) {
    assert_eq!(v.check(), Ok(()), "{name}: the sample passes");
    let boxed = Box::new(*v);
    let mut g = c.benchmark_group("msg_check");
    g.bench_function(format!("{name}/copy"), |b| {
        b.iter(|| black_box(*black_box(&*boxed)))
    });
    g.bench_function(format!("{name}/check"), |b| {
        b.iter(|| black_box(black_box(&*boxed).check()))
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    pair(c, "SensorState", &SensorState::default());
    pair(c, "ExtMan0", &ExtMan0::default());
    let cmd = ExtMan1 {
        valid: 1,
        source: CommandSource::Planner as u32,
        ..Default::default()
    };
    pair(c, "ExtMan1", &cmd);
    let mut seg = PlannedSegment {
        valid: 1,
        n_points: MAX_TRAJ_POINTS as u32,
        ..Default::default()
    };
    for (i, p) in seg.points.iter_mut().enumerate() {
        p.t_s = i as f64 * 0.1;
    }
    pair(c, "PlannedSegment_512", &seg);
    let map = AltitudeMap {
        rows: 128,
        cols: (MAX_MAP_NODES / 128) as u32,
        ..Default::default()
    };
    pair(c, "AltitudeMap_128x128", &map);
}

criterion_group!(benches, bench);
criterion_main!(benches);
