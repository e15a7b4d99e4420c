//! Closed-loop acceptance of the adaptive autopilot on the plant.

use rop_sitl::autopilot::TrajectoryCommand;
use rop_sitl::closed_loop::ClosedLoop;
use rop_sitl::dynamics::Model;
use rop_sitl::math::{quat_to_euler, wrap_pi};
use rop_sitl::params::AircraftParams;
use rop_sitl::plant::Atmosphere;
use rop_sitl::trim::{TrimRequest, trim};

const PIONEER: &str = include_str!("../../config/aircraft/pioneer_gt.toml");
const V0: f64 = 30.48;
const H0: f64 = 150.0;

fn params() -> AircraftParams {
    AircraftParams::from_toml_str(PIONEER).expect("pioneer file parses")
}

fn start(p: &AircraftParams, plant_model: Model, atm: Atmosphere, seed: u64) -> ClosedLoop {
    let nominal = Model::new(p.clone());
    let t = trim(&nominal, &TrimRequest::level(V0, H0)).expect("trim");
    ClosedLoop::from_trim(p, plant_model, &t, atm, seed)
}

#[test]
fn heading_step_of_90_degrees() {
    let p = params();
    let mut cl = start(&p, Model::new(p.clone()), Atmosphere::default(), 1);
    let cmd = TrajectoryCommand::hold(90f64.to_radians(), H0, V0);
    let dt = cl.update_dt();
    let n = (40.0 / dt) as usize;
    let mut t_settle = None;
    let mut max_over: f64 = 0.0;
    let mut max_dh: f64 = 0.0;
    let mut max_dv: f64 = 0.0;
    let mut max_beta: f64 = 0.0;
    let mut max_bank: f64 = 0.0;
    for k in 0..n {
        cl.tick(&cmd);
        let t = (k + 1) as f64 * dt;
        let x = cl.plant.state();
        let ad = cl.plant.air_data();
        let vn = x.velocity_ned_mps();
        let chi = vn.y.atan2(vn.x);
        let err = wrap_pi(chi - 90f64.to_radians()).to_degrees();
        let e = quat_to_euler(&x.attitude);
        max_over = max_over.max(err);
        max_dh = max_dh.max((x.altitude_m() - H0).abs());
        max_dv = max_dv.max((ad.airspeed_mps - V0).abs());
        max_beta = max_beta.max(ad.beta_rad.to_degrees().abs());
        max_bank = max_bank.max(e[0].to_degrees().abs());
        if err.abs() > 2.0 {
            t_settle = None;
        } else if t_settle.is_none() {
            t_settle = Some(t);
        }
        if k % 100 == 0 {
            let s = cl.autopilot.status();
            println!(
                "t {t:5.1} chi {:7.2} bank {:6.2} theta {:6.2} h {:7.2} V {:6.2} beta {:5.2} hedge_o {:?} refs {:?} thr {:.3}",
                chi.to_degrees(),
                e[0].to_degrees(),
                e[1].to_degrees(),
                x.altitude_m(),
                ad.airspeed_mps,
                ad.beta_rad.to_degrees(),
                s.outer_hedge.map(|v| (v * 100.0).round() / 100.0),
                s.inner_ref.map(|v| (v.to_degrees() * 10.0).round() / 10.0),
                cl.commands.throttle
            );
        }
    }
    println!(
        "settle {t_settle:?} over {max_over:.2} dh {max_dh:.2} dv {max_dv:.2} beta {max_beta:.2} bank {max_bank:.2}"
    );
    let ts = t_settle.expect("settles");
    assert!(ts <= 13.0, "within 2 deg at {ts} s");
    assert!(max_over <= 5.0, "overshoot {max_over}");
    assert!(max_dh <= 5.0, "altitude change {max_dh}");
    assert!(max_dv <= 2.0, "speed change {max_dv}");
    assert!(max_beta <= 3.0, "sideslip {max_beta}");
    assert!(max_bank <= 32.0, "bank {max_bank}");
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// Alternating heading and altitude steps: a manoeuvre that works every axis.
fn manoeuvre(t: f64) -> TrajectoryCommand {
    let leg = (t / 15.0) as i64;
    let heading = match leg % 4 {
        0 => 60.0,
        1 => 0.0,
        2 => -60.0,
        _ => 0.0,
    };
    let alt = if leg % 2 == 0 { H0 + 15.0 } else { H0 - 10.0 };
    TrajectoryCommand::hold(f64::to_radians(heading), alt, V0)
}

#[test]
fn aileron_clamp_is_hedged_without_wind_up() {
    use rop_sitl::plant::SurfaceFailure;
    let p = params();
    let mut cl = start(&p, Model::new(p.clone()), Atmosphere::default(), 1);
    cl.plant.failures.aileron = SurfaceFailure::Clamped(3f64.to_radians());
    let dt = cl.update_dt();
    let mut max_hedge: f64 = 0.0;
    let mut max_outer_hedge: f64 = 0.0;
    let mut max_w: f64 = 0.0;
    // 40 s of heading steps with the clamp.
    let n = (40.0 / dt) as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        let heading = if t < 20.0 { 90.0 } else { 0.0 };
        cl.tick(&TrajectoryCommand::hold(f64::to_radians(heading), H0, V0));
        let s = cl.autopilot.status();
        max_hedge = max_hedge.max(s.inner_hedge[0].abs());
        max_outer_hedge = max_outer_hedge.max(s.outer_hedge[0].abs());
        max_w = max_w.max(s.weight_norms.iter().copied().fold(0.0, f64::max));
        assert!(cl.plant.state().is_finite());
    }
    // Release the clamp and command another 90° turn.
    cl.plant.failures.aileron = SurfaceFailure::Healthy;
    let mut max_bank: f64 = 0.0;
    let mut settle = None;
    let mut max_over: f64 = 0.0;
    for k in 0..n {
        let t = k as f64 * dt;
        cl.tick(&TrajectoryCommand::hold(f64::to_radians(90.0), H0, V0));
        let x = cl.plant.state();
        let e = quat_to_euler(&x.attitude);
        let vn = x.velocity_ned_mps();
        let err = wrap_pi(vn.y.atan2(vn.x) - 90f64.to_radians()).to_degrees();
        max_over = max_over.max(err);
        max_bank = max_bank.max(e[0].to_degrees().abs());
        let s = cl.autopilot.status();
        max_w = max_w.max(s.weight_norms.iter().copied().fold(0.0, f64::max));
        if err.abs() > 2.0 {
            settle = None;
        } else if settle.is_none() {
            settle = Some(t);
        }
    }
    println!(
        "clamp: max inner hedge {max_hedge:.3} outer hedge {max_outer_hedge:.4} max weight {max_w:.3}; after release settle {settle:?} bank {max_bank:.2} over {max_over:.2}"
    );
    assert!(max_hedge > 0.5, "inner hedge did not act: {max_hedge}");
    assert!(
        max_outer_hedge > 0.01,
        "outer hedge did not act: {max_outer_hedge}"
    );
    assert!(max_w < 20.0, "weights grew to {max_w}");
    let ts = settle.expect("settles after release");
    assert!(ts <= 13.0, "after release, within 2 deg at {ts} s");
    assert!(max_bank <= 33.0, "bank after release {max_bank}");
    assert!(max_over <= 5.0, "overshoot after release {max_over}");
}

fn model_error_rms(network: bool) -> f64 {
    let p = params();
    let mut wrong = p.clone();
    wrong.aero.pitch_de_per_rad *= 0.6;
    wrong.aero.roll_da_per_rad *= 0.6;
    wrong.aero.pitch_0 += 0.02;
    let mut cl = start(&p, Model::new(wrong), Atmosphere::default(), 1);
    cl.autopilot.set_network_enabled(network);
    let dt = cl.update_dt();
    let n = (120.0 / dt) as usize;
    let mut err = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 * dt;
        cl.tick(&manoeuvre(t));
        let s = cl.autopilot.status();
        err.push(s.inner_error[0].hypot(s.inner_error[1]));
        assert!(cl.plant.state().is_finite());
    }
    rms(&err)
}

#[test]
fn network_halves_attitude_error_under_model_error() {
    let off = model_error_rms(false);
    let on = model_error_rms(true);
    println!(
        "model error: RMS attitude error network off {:.4} deg, on {:.4} deg, ratio {:.3}",
        off.to_degrees(),
        on.to_degrees(),
        on / off
    );
    assert!(on <= 0.5 * off, "network on {on} vs off {off}");
}

#[test]
fn altitude_hold_in_crosswind_and_moderate_turbulence() {
    use nalgebra::Vector3;
    use rop_sitl::turbulence::TurbulenceParams;
    let p = params();
    let atm = Atmosphere {
        mean_wind_ned_mps: Vector3::new(0.0, -5.0, 0.0),
        turbulence: TurbulenceParams::MODERATE,
    };
    let mut cl = start(&p, Model::new(p.clone()), atm, 2024);
    let dt = cl.update_dt();
    let n = (300.0 / dt) as usize;
    let cmd = TrajectoryCommand::hold(0.0, H0, V0);
    let mut dh = Vec::with_capacity(n);
    let mut dv = Vec::with_capacity(n);
    let mut dv_mean_air = Vec::with_capacity(n);
    for _ in 0..n {
        cl.tick(&cmd);
        let x = cl.plant.state();
        dh.push(x.altitude_m() - H0);
        dv.push(cl.plant.air_data().airspeed_mps - V0);
        dv_mean_air.push((x.velocity_ned_mps() - atm.mean_wind_ned_mps).norm() - V0);
    }
    let max_h = dh.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    println!(
        "altitude hold: RMS dh {:.3} max {:.3}; RMS airspeed err {:.3}; RMS speed over mean air {:.3}",
        rms(&dh),
        max_h,
        rms(&dv),
        rms(&dv_mean_air)
    );
    assert!(rms(&dh) <= 3.0);
    assert!(max_h <= 8.0);
    assert!(rms(&dv) <= 1.5);
    // e-modification keeps the weights bounded through 300 s of turbulence.
    let w = cl.autopilot.status().weight_norms;
    println!("weights after 300 s: {w:?}");
    assert!(w.iter().all(|x| x.is_finite() && *x < 20.0), "{w:?}");
}

#[test]
fn tracks_a_300_m_circle() {
    use nalgebra::Vector3;
    let p = params();
    let mut cl = start(&p, Model::new(p.clone()), Atmosphere::default(), 1);
    let r = 300.0;
    let w = V0 / r;
    let dt = cl.update_dt();
    let n = (2.0 * std::f64::consts::TAU / w / dt) as usize;
    let mut cross = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 * dt;
        let s = w * t;
        let cmd = TrajectoryCommand {
            position_ned_m: Some(Vector3::new(r * s.sin(), r - r * s.cos(), -H0)),
            velocity_ned_mps: Some(Vector3::new(V0 * s.cos(), V0 * s.sin(), 0.0)),
            acceleration_ned_mps2: Vector3::new(-V0 * w * s.sin(), V0 * w * s.cos(), 0.0),
            heading_rad: wrap_pi(s),
            heading_rate_rps: w,
            altitude_m: H0,
            altitude_rate_mps: 0.0,
            airspeed_mps: V0,
        };
        cl.tick(&cmd);
        let x = cl.plant.state();
        let d = (x.position_ned_m.x.powi(2) + (x.position_ned_m.y - r).powi(2)).sqrt() - r;
        cross.push(d);
    }
    let max = cross.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    println!(
        "circle: RMS cross-track {:.3} m, max {:.3} m",
        rms(&cross),
        max
    );
    assert!(rms(&cross) <= 5.0);
    assert!(max <= 10.0);
}

#[test]
fn recovers_from_an_infeasible_sharp_turn() {
    use nalgebra::Vector3;
    let p = params();
    let mut cl = start(&p, Model::new(p.clone()), Atmosphere::default(), 1);
    let dt = cl.update_dt();
    let t_corner = 20.0;
    let turn = 90f64.to_radians();
    let corner = Vector3::new(V0 * t_corner, 0.0, -H0);
    let dir2 = Vector3::new(turn.cos(), turn.sin(), 0.0);
    let n = ((t_corner + 60.0) / dt) as usize;
    let mut back_at = None;
    let mut max_bank: f64 = 0.0;
    let mut max_dv: f64 = 0.0;
    for k in 0..n {
        let t = k as f64 * dt;
        let (pos, vel, hdg) = if t < t_corner {
            (
                Vector3::new(V0 * t, 0.0, -H0),
                Vector3::new(V0, 0.0, 0.0),
                0.0,
            )
        } else {
            (corner + dir2 * V0 * (t - t_corner), dir2 * V0, turn)
        };
        let cmd = TrajectoryCommand {
            position_ned_m: Some(pos),
            velocity_ned_mps: Some(vel),
            acceleration_ned_mps2: Vector3::zeros(),
            heading_rad: hdg,
            heading_rate_rps: 0.0,
            altitude_m: H0,
            altitude_rate_mps: 0.0,
            airspeed_mps: V0,
        };
        cl.tick(&cmd);
        let x = cl.plant.state();
        assert!(x.is_finite());
        let e = quat_to_euler(&x.attitude);
        max_bank = max_bank.max(e[0].to_degrees().abs());
        max_dv = max_dv.max((cl.plant.air_data().airspeed_mps - V0).abs());
        if t >= t_corner {
            let d = x.position_ned_m - corner;
            let cross = -turn.sin() * d.x + turn.cos() * d.y;
            if cross.abs() > 10.0 {
                back_at = None;
            } else if back_at.is_none() {
                back_at = Some(t - t_corner);
            }
        }
    }
    println!(
        "sharp turn: back within 10 m after {back_at:?} s, max bank {max_bank:.2}, max dV {max_dv:.2}"
    );
    let tb = back_at.expect("back on the path");
    assert!(tb <= 20.0, "back within 10 m only after {tb} s");
    assert!(max_bank <= 35.0);
    assert!(max_dv <= 5.0);
}

/// A weaving path like the report's hill-avoiding trajectories: y = A·sin(2πx/λ), flown at
/// constant speed along its arc length (minimum radius 243 m, 21° of bank).
#[test]
fn tracks_a_weaving_hill_avoiding_path() {
    use nalgebra::Vector3;
    let p = params();
    let (amp, lambda) = (150.0, 1200.0);
    let k = std::f64::consts::TAU / lambda;
    // Dense polyline with arc length, heading and curvature.
    let n_pts = 6001;
    let mut pts = Vec::with_capacity(n_pts);
    let mut s_acc = 0.0;
    for i in 0..n_pts {
        let x = i as f64;
        let y = amp * (k * x).sin();
        let dy = amp * k * (k * x).cos();
        let ddy = -amp * k * k * (k * x).sin();
        if i > 0 {
            s_acc += (1.0 + dy * dy).sqrt();
        }
        let heading = dy.atan2(1.0);
        let curvature = ddy / (1.0 + dy * dy).powf(1.5);
        pts.push((s_acc, Vector3::new(x, y, -H0), heading, curvature));
    }
    // Start on the path, at its heading.
    let nominal = Model::new(p.clone());
    let mut req = TrimRequest::level(V0, H0);
    req.heading_rad = pts[0].2;
    let t = trim(&nominal, &req).expect("trim");
    let mut cl = ClosedLoop::from_trim(&p, Model::new(p.clone()), &t, Atmosphere::default(), 1);
    let dt = cl.update_dt();
    let duration = 150.0;
    let mut idx = 0usize;
    let mut near = 0usize;
    let mut cross = Vec::new();
    for step in 0..(duration / dt) as usize {
        let s = V0 * step as f64 * dt;
        while idx + 1 < pts.len() && pts[idx + 1].0 <= s {
            idx += 1;
        }
        let (_, pos, hdg, curv) = pts[idx];
        let cmd = TrajectoryCommand {
            position_ned_m: Some(pos),
            velocity_ned_mps: Some(Vector3::new(V0 * hdg.cos(), V0 * hdg.sin(), 0.0)),
            acceleration_ned_mps2: Vector3::zeros(),
            heading_rad: hdg,
            heading_rate_rps: V0 * curv,
            altitude_m: H0,
            altitude_rate_mps: 0.0,
            airspeed_mps: V0,
        };
        cl.tick(&cmd);
        // Distance to the path: nearest polyline point in a window around the last one.
        let x = cl.plant.state().position_ned_m;
        let lo = near.saturating_sub(50);
        let hi = (near + 50).min(pts.len() - 1);
        let (best, d) = (lo..=hi)
            .map(|i| (i, ((pts[i].1 - x).xy()).norm()))
            .fold((near, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        near = best;
        cross.push(d);
    }
    let max = cross.iter().fold(0.0_f64, |m, v| m.max(*v));
    println!(
        "weave: RMS cross-track {:.3} m, max {:.3} m",
        rms(&cross),
        max
    );
    assert!(rms(&cross) <= 5.0);
    assert!(max <= 10.0);
}
