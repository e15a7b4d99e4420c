//! Criterion benchmarks: plant steps per second (target: one simulated hour at 1 kHz in
//! under 2 s of one core, i.e. ≥ 1.8 M steps/s) and autopilot updates per second.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use rop_sitl::autopilot::{ActuatorCommands, TrajectoryCommand};
use rop_sitl::dynamics::Model;
use rop_sitl::glue::{estimate_from_truth, new_autopilot};
use rop_sitl::params::AircraftParams;
use rop_sitl::plant::{Atmosphere, Plant, PlantInputs};
use rop_sitl::trim::{TrimRequest, trim};
use rop_sitl::turbulence::TurbulenceParams;

const PIONEER: &str = include_str!("../../config/aircraft/pioneer_gt.toml");

fn setup() -> (AircraftParams, Plant, PlantInputs) {
    let p = AircraftParams::from_toml_str(PIONEER).expect("parses");
    let m = Model::new(p.clone());
    let t = trim(&m, &TrimRequest::level(30.48, 150.0)).expect("trim");
    let atm = Atmosphere {
        mean_wind_ned_mps: Vector3::new(0.0, -5.0, 0.0),
        turbulence: TurbulenceParams::MODERATE,
    };
    let plant = Plant::from_trim(m, &t, atm, 1);
    let inputs = PlantInputs {
        elevator_rad: t.elevator_rad,
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        throttle: t.throttle,
    };
    (p, plant, inputs)
}

fn plant_steps(c: &mut Criterion) {
    let (_, mut plant, inputs) = setup();
    let mut g = c.benchmark_group("plant");
    g.throughput(Throughput::Elements(1000));
    g.bench_function("1000 steps at 1 kHz, moderate turbulence", |b| {
        b.iter(|| {
            for _ in 0..1000 {
                plant.step(black_box(0.001), black_box(&inputs));
            }
        })
    });
    let p = AircraftParams::from_toml_str(PIONEER).expect("parses");
    let m = Model::new(p);
    let t = trim(&m, &TrimRequest::level(30.48, 150.0)).expect("trim");
    let mut calm = Plant::from_trim(m, &t, Atmosphere::default(), 1);
    g.bench_function("1000 steps at 1 kHz, calm air", |b| {
        b.iter(|| {
            for _ in 0..1000 {
                calm.step(black_box(0.001), black_box(&inputs));
            }
        })
    });
    g.finish();
}

fn autopilot_updates(c: &mut Criterion) {
    let (p, plant, inputs) = setup();
    let mut ap = new_autopilot(&p);
    let est = estimate_from_truth(&plant);
    let surfaces = ActuatorCommands {
        elevator_rad: inputs.elevator_rad,
        aileron_rad: inputs.aileron_rad,
        rudder_rad: inputs.rudder_rad,
        throttle: inputs.throttle,
    };
    ap.initialise(&est, &surfaces);
    let cmd = TrajectoryCommand::hold(1.0, 160.0, 30.48);
    let mut g = c.benchmark_group("autopilot");
    g.throughput(Throughput::Elements(1));
    g.bench_function("update with networks on", |b| {
        b.iter(|| black_box(ap.update(black_box(0.01), black_box(&cmd), black_box(&est))))
    });
    g.finish();
}

criterion_group!(benches, plant_steps, autopilot_updates);
criterion_main!(benches);
