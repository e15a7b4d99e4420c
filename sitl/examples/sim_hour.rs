//! Flies one simulated hour of the plant at 1 kHz in moderate turbulence (open loop, trim
//! inputs) and prints the final state: run under `time` to measure plant throughput as CPU
//! time, independent of other load on the machine.

use nalgebra::Vector3;
use rop_sitl::dynamics::Model;
use rop_sitl::params::AircraftParams;
use rop_sitl::plant::{Atmosphere, Plant, PlantInputs};
use rop_sitl::trim::{TrimRequest, trim};
use rop_sitl::turbulence::TurbulenceParams;

const PIONEER: &str = include_str!("../../config/aircraft/pioneer_gt.toml");

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let p = AircraftParams::from_toml_str(PIONEER)?;
    let m = Model::new(p);
    let t = trim(&m, &TrimRequest::level(30.48, 1000.0))?;
    let atm = Atmosphere {
        mean_wind_ned_mps: Vector3::new(0.0, -5.0, 0.0),
        turbulence: TurbulenceParams::MODERATE,
    };
    let mut plant = Plant::from_trim(m, &t, atm, 1);
    let inputs = PlantInputs {
        elevator_rad: t.elevator_rad,
        aileron_rad: 0.0,
        rudder_rad: 0.0,
        throttle: t.throttle,
    };
    // Optional first argument: number of steps (default one hour at 1 kHz).
    let steps = std::env::args()
        .nth(1)
        .and_then(|a| a.parse::<u64>().ok())
        .unwrap_or(3_600_000);
    for _ in 0..steps {
        plant.step(0.001, &inputs);
    }
    let x = plant.state();
    println!(
        "{steps} steps, t = {:.1} s, final position {:?}, finite {}",
        plant.time_s(),
        x.position_ned_m.as_slice(),
        x.is_finite()
    );
    Ok(())
}
