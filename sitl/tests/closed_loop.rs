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
