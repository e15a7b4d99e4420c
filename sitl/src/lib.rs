//! rop-sitl: the software-in-the-loop fixed-wing plant and the neural-network adaptive autopilot.

pub mod actuator;
pub mod atmosphere;
pub mod autopilot;
pub mod closed_loop;
pub mod dynamics;
pub mod math;
pub mod openloop;
pub mod params;
pub mod plant;
pub mod sensors;
pub mod trim;
pub mod turbulence;
