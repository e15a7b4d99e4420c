//! Failure injection (engine loss, stuck surface, sensor dropout), sensor noise, bias and
//! GPS delay, closed-loop determinism and hedging of a command jump.

use nalgebra::Vector3;
use rop_sitl::autopilot::TrajectoryCommand;
use rop_sitl::closed_loop::ClosedLoop;
use rop_sitl::dynamics::{Model, State};
use rop_sitl::math::{quat_to_euler, wrap_pi};
use rop_sitl::params::AircraftParams;
use rop_sitl::plant::{Atmosphere, Plant, PlantInputs, SurfaceFailure};
use rop_sitl::sensors::Sensors;
use rop_sitl::trim::{Trim, TrimRequest, trim};
use rop_sitl::turbulence::TurbulenceParams;

const PIONEER: &str = include_str!("../../config/aircraft/pioneer_gt.toml");
const V0: f64 = 30.48;
const H0: f64 = 150.0;

fn params() -> AircraftParams {
    AircraftParams::from_toml_str(PIONEER).expect("pioneer file parses")
}

fn trimmed() -> (AircraftParams, Trim) {
    let p = params();
    let t = trim(&Model::new(p.clone()), &TrimRequest::level(V0, H0)).expect("trim");
    (p, t)
}

fn trim_inputs(t: &Trim) -> PlantInputs {
    PlantInputs {
        elevator_rad: t.elevator_rad,
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        throttle: t.throttle,
    }
}

#[test]
fn engine_loss_decays_thrust_and_the_aircraft_sinks() {
    let (p, t) = trimmed();
    let tau = p.propulsion.thrust_time_constant_s;
    let mut plant = Plant::from_trim(Model::new(p), &t, Atmosphere::default(), 1);
    plant.failures.engine_out = true;
    let n = (5.0 * tau / 0.001) as usize;
    for _ in 0..n {
        plant.step(0.001, &trim_inputs(&t));
    }
    // Five time constants: below 1 % of the trim thrust.
    assert!(
        plant.state().thrust_n < 0.01 * t.thrust_n,
        "{}",
        plant.state().thrust_n
    );
    for _ in 0..10_000 {
        plant.step(0.001, &trim_inputs(&t));
    }
    assert!(
        plant.state().altitude_m() < H0 - 5.0,
        "glides down: {}",
        plant.state().altitude_m()
    );
}

#[test]
fn stuck_elevator_ignores_its_commands() {
    let (p, t) = trimmed();
    let mut plant = Plant::from_trim(Model::new(p), &t, Atmosphere::default(), 1);
    let stuck = 2f64.to_radians();
    plant.failures.elevator = SurfaceFailure::StuckAt(stuck);
    let mut inputs = trim_inputs(&t);
    inputs.elevator_rad = -10f64.to_radians();
    for _ in 0..500 {
        plant.step(0.001, &inputs);
        assert_eq!(plant.effectors().elevator_rad, stuck);
    }
    // A healthy aileron still moves (rate-limited) toward its command.
    inputs.aileron_rad = 5f64.to_radians();
    plant.step(0.001, &inputs);
    assert!(plant.effectors().aileron_rad > 0.0);
}

#[test]
fn actuators_respect_position_and_rate_limits() {
    let (p, t) = trimmed();
    let rate = p.actuators.aileron.rate_limit_dps.to_radians();
    let limit = p.actuators.aileron.limit_deg.to_radians();
    let mut plant = Plant::from_trim(Model::new(p), &t, Atmosphere::default(), 1);
    let mut inputs = trim_inputs(&t);
    inputs.aileron_rad = 1.0; // far beyond the limit
    let mut prev = plant.effectors().aileron_rad;
    for _ in 0..400 {
        plant.step(0.001, &inputs);
        let a = plant.effectors().aileron_rad;
        assert!(
            a - prev <= rate * 0.001 + 1e-12,
            "rate {}",
            (a - prev) / 0.001
        );
        assert!(a <= limit + 1e-12);
        prev = a;
    }
    assert!((prev - limit).abs() < 1e-6, "reaches the limit: {prev}");
}

#[test]
fn sensor_noise_bias_delay_and_dropout() {
    let (mut p, t) = trimmed();
    p.sensors.gyro_bias_rps = [0.01, -0.02, 0.005];
    p.sensors.baro_bias_m = 3.0;
    p.sensors.gps_delay_s = 0.2;
    let sp = p.sensors.clone();
    let mut plant = Plant::from_trim(Model::new(p), &t, Atmosphere::default(), 1);
    let mut sensors = Sensors::new(sp.clone(), 9);
    let inputs = trim_inputs(&t);
    let mut gyro = Vec::new();
    let mut baro = Vec::new();
    let mut fixes = 0;
    let mut truth_hist: Vec<(f64, State)> = Vec::new();
    for k in 0..20_000 {
        plant.step(0.001, &inputs);
        truth_hist.push((plant.time_s(), *plant.state()));
        if k % 10 == 0 {
            let m = sensors.measure(&plant);
            let imu = m.imu.expect("imu");
            gyro.push(imu.gyro_rps.x - plant.state().rates_body_rps.x);
            baro.push(m.air_data.expect("air data").altitude_m - plant.state().altitude_m());
            if let Some(fix) = m.gps {
                fixes += 1;
                // The fix describes the state gps_delay_s ago.
                assert!(
                    (m.time_s - fix.valid_at_s - sp.gps_delay_s).abs() < 0.011,
                    "delay {}",
                    m.time_s - fix.valid_at_s
                );
                let then = truth_hist
                    .iter()
                    .find(|(ts, _)| (*ts - fix.valid_at_s).abs() < 1e-9)
                    .map(|(_, s)| s.position_ned_m)
                    .expect("truth at fix time");
                assert!((fix.position_ned_m - then).norm() < 6.0 * sp.gps_position_noise_m);
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let sd = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    };
    assert!(
        (mean(&gyro) - 0.01).abs() < 0.0005,
        "gyro bias {}",
        mean(&gyro)
    );
    assert!((sd(&gyro) - sp.gyro_noise_rps).abs() < 0.1 * sp.gyro_noise_rps);
    assert!(
        (mean(&baro) - 3.0).abs() < 0.05,
        "baro bias {}",
        mean(&baro)
    );
    assert!((sd(&baro) - sp.baro_noise_m).abs() < 0.1 * sp.baro_noise_m);
    // 20 s at 10 Hz.
    assert!((195..=201).contains(&fixes), "fixes {fixes}");
    sensors.dropouts.gps = true;
    sensors.dropouts.air_data = true;
    for _ in 0..50 {
        plant.step(0.001, &inputs);
        let m = sensors.measure(&plant);
        assert!(m.gps.is_none() && m.air_data.is_none());
        assert!(m.imu.is_some());
    }
}

fn turbulent_closed_loop(seed: u64) -> Vec<State> {
    let (p, t) = trimmed();
    let atm = Atmosphere {
        mean_wind_ned_mps: Vector3::new(3.0, -4.0, 0.0),
        turbulence: TurbulenceParams::LIGHT,
    };
    let mut cl = ClosedLoop::from_trim(&p, Model::new(p.clone()), &t, atm, seed);
    let mut out = Vec::new();
    for k in 0..3000 {
        let hdg = if k < 1000 { 0.0 } else { 1.2 };
        cl.tick(&TrajectoryCommand::hold(hdg, H0 + 10.0, V0));
        out.push(*cl.plant.state());
    }
    out
}

#[test]
fn closed_loop_same_seed_is_bit_identical() {
    let a = turbulent_closed_loop(5);
    let b = turbulent_closed_loop(5);
    assert!(a == b);
    assert!(a != turbulent_closed_loop(6));
}

#[test]
fn heading_jump_of_170_degrees_is_hedged_not_chased_into_saturation() {
    let (p, t) = trimmed();
    let mut cl = ClosedLoop::from_trim(&p, Model::new(p.clone()), &t, Atmosphere::default(), 1);
    let lim = p.actuators.aileron.limit_deg.to_radians();
    let bank_lim = p.autopilot.bank_limit_deg;
    let dt = cl.update_dt();
    let n = (40.0 / dt) as usize;
    let target = 170f64.to_radians();
    let mut saturated = 0usize;
    let mut max_bank: f64 = 0.0;
    let mut max_lead: f64 = 0.0;
    let mut final_err = f64::INFINITY;
    for _ in 0..n {
        cl.tick(&TrajectoryCommand::hold(target, H0, V0));
        let s = *cl.autopilot.status();
        if cl.commands.aileron_rad.abs() >= lim - 1e-9 {
            saturated += 1;
        }
        let e = quat_to_euler(&cl.plant.state().attitude);
        max_bank = max_bank.max(e[0].to_degrees().abs());
        let v = cl.plant.state().velocity_ned_mps();
        max_lead = max_lead.max(wrap_pi(s.outer_ref[0] - v.y.atan2(v.x)).abs());
        final_err = wrap_pi(v.y.atan2(v.x) - target).abs();
    }
    println!(
        "170 deg jump: saturated {saturated} of {n} updates, max bank {max_bank:.2}, reference lead {:.3} deg, final err {:.3} deg",
        max_lead.to_degrees(),
        final_err.to_degrees()
    );
    // The hedged course reference never runs ahead of the aircraft (an unhedged one would
    // jump by 170 deg) ...
    assert!(
        max_lead.to_degrees() < 5.0,
        "reference leads by {}",
        max_lead.to_degrees()
    );
    // ... so the aileron is not held against its stop and the bank stays at its limit.
    assert!(
        (saturated as f64) < 0.02 * n as f64,
        "aileron saturated {saturated} of {n}"
    );
    assert!(max_bank <= bank_lim + 2.0, "bank {max_bank}");
    assert!(
        final_err.to_degrees() < 1.0,
        "settles: {}",
        final_err.to_degrees()
    );
}

#[test]
fn heading_step_flown_on_noisy_sensors() {
    let (p, t) = trimmed();
    let mut cl = ClosedLoop::from_trim(&p, Model::new(p.clone()), &t, Atmosphere::default(), 1);
    cl.sensors = Some(Sensors::new(p.sensors.clone(), 77));
    let dt = cl.update_dt();
    let target = 90f64.to_radians();
    let mut max_dh: f64 = 0.0;
    let mut max_beta: f64 = 0.0;
    let mut settle = None;
    for k in 0..(40.0 / dt) as usize {
        cl.tick(&TrajectoryCommand::hold(target, H0, V0));
        let x = cl.plant.state();
        let v = x.velocity_ned_mps();
        let err = wrap_pi(v.y.atan2(v.x) - target).to_degrees();
        max_dh = max_dh.max((x.altitude_m() - H0).abs());
        max_beta = max_beta.max(cl.plant.air_data().beta_rad.to_degrees().abs());
        if err.abs() > 2.0 {
            settle = None;
        } else if settle.is_none() {
            settle = Some(k as f64 * dt);
        }
    }
    println!("on sensors: settle {settle:?} max dh {max_dh:.2} max beta {max_beta:.2}");
    let ts = settle.expect("settles on sensors");
    assert!(ts <= 13.0, "{ts}");
    assert!(max_dh <= 5.0, "{max_dh}");
    assert!(max_beta <= 3.0, "{max_beta}");
}

#[test]
fn non_finite_inputs_hold_the_last_output() {
    use rop_sitl::glue::{estimate_from_truth, new_autopilot, trim_commands};
    let (p, t) = trimmed();
    let mut plant = Plant::from_trim(Model::new(p.clone()), &t, Atmosphere::default(), 1);
    let mut ap = new_autopilot(&p);
    let est = estimate_from_truth(&plant);
    ap.initialise(&est, &trim_commands(&t));
    let good = ap.update(0.01, &TrajectoryCommand::hold(0.3, H0, V0), &est);
    let bad_cmd = TrajectoryCommand::hold(f64::NAN, H0, V0);
    assert_eq!(ap.update(0.01, &bad_cmd, &est), good);
    let mut bad_est = est;
    bad_est.airspeed_mps = f64::INFINITY;
    assert_eq!(
        ap.update(0.01, &TrajectoryCommand::hold(0.3, H0, V0), &bad_est),
        good
    );
    assert_eq!(
        ap.update(f64::NAN, &TrajectoryCommand::hold(0.3, H0, V0), &est),
        good
    );
    // The plant holds its surfaces on non-finite commands and ignores a bad step.
    let before = *plant.effectors();
    let nan = PlantInputs {
        elevator_rad: f64::NAN,
        aileron_rad: f64::NAN,
        rudder_rad: f64::NAN,
        throttle: f64::NAN,
    };
    plant.step(0.001, &nan);
    assert_eq!(plant.effectors().elevator_rad, before.elevator_rad);
    assert!(plant.state().is_finite());
    let x = *plant.state();
    plant.step(f64::NAN, &trim_inputs(&t));
    plant.step(-1.0, &trim_inputs(&t));
    assert_eq!(*plant.state(), x);
}

#[test]
fn surface_commands_arrive_after_the_transport_delay() {
    let (mut p, t) = trimmed();
    p.actuators.delay_s = 0.05;
    p.validate().expect("valid");
    let mut plant = Plant::from_trim(Model::new(p), &t, Atmosphere::default(), 1);
    let mut inputs = trim_inputs(&t);
    inputs.aileron_rad = 0.1;
    let mut first_move = None;
    for k in 0..200 {
        plant.step(0.001, &inputs);
        if first_move.is_none() && plant.effectors().aileron_rad.abs() > 1e-12 {
            first_move = Some(k as f64 * 0.001);
        }
    }
    let t_move = first_move.expect("aileron moves");
    assert!((t_move - 0.05).abs() < 0.0015, "moved at {t_move}");
}
