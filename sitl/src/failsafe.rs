//! Failsafes aboard: what the autopilot flies when its inputs stop, judged on local time.
//!
//! A command's own time stamp says when it was made, not whether it still arrives: a
//! future-stamped command would never go stale. So every input is timed here by when this
//! side received it, on the caller's clock (the tick time of the autopilot's loop). The
//! modes, and what each flies:
//!
//! - `Normal`: the commanded trajectory, never below the terrain floor (`min_agl_m` above
//!   the terrain under the aircraft).
//! - `Hold` (no command for `command_timeout_s`): the heading and altitude of the moment
//!   the commands stopped, at the scenario's airspeed, floor applied.
//! - `Loiter` (held for `loiter_after_s`): a circle of `loiter_radius_m` about the point
//!   where the loiter began, `safe_agl_m` above the terrain.
//! - `Return` (loitered for `return_after_s`, or the datalink lost for
//!   `link_return_after_s`): straight to the home point at `safe_agl_m`, then a circle
//!   about it. Until then a lost datalink changes nothing: the uploaded mission is flown.
//! - `SensorLoss` (no sensor sample for `sensor_timeout_s`, once sensors were heard): the
//!   control loops cannot close, so the surfaces are set wings-level (aileron and rudder
//!   neutral) with the last elevator and throttle held.
//!
//! A fresh command ends `Hold`, `Loiter` and a `Return` caused by commands; a link that
//! comes back ends a `Return` caused by the link; sensors that come back end `SensorLoss`.
//! Each change is a [`Transition`] with its time and cause. Time is the caller's: the
//! library reads no clock, so in lockstep every transition falls on the same tick each run
//! (the first tick at or after the configured time).

use nalgebra::Vector3;
use serde::Deserialize;

use crate::autopilot::TrajectoryCommand;

/// Failsafe settings (a scenario's `[failsafe]` table; every field has a default).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FailsafeConfig {
    /// No new trajectory command for this long (s): hold heading and altitude.
    pub command_timeout_s: f64,
    /// Held this long without a command (s): loiter.
    pub loiter_after_s: f64,
    /// Loitered this long (s): return home.
    pub return_after_s: f64,
    /// No sensor sample for this long (s): wings level, pitch and throttle held.
    pub sensor_timeout_s: f64,
    /// Datalink lost this long (s): return home.
    pub link_return_after_s: f64,
    /// Every command flies at least this high above the terrain (m).
    pub min_agl_m: f64,
    /// Height above the terrain of the loiter and the return (m).
    pub safe_agl_m: f64,
    /// Radius of the loiter circles (m).
    pub loiter_radius_m: f64,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        Self {
            command_timeout_s: 1.0,
            loiter_after_s: 10.0,
            return_after_s: 60.0,
            sensor_timeout_s: 0.2,
            link_return_after_s: 120.0,
            min_agl_m: 30.0,
            safe_agl_m: 150.0,
            loiter_radius_m: 400.0,
        }
    }
}

/// A failsafe setting that cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("failsafe.{field} = {value}: {why}")]
pub struct FailsafeError {
    /// The setting.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What is wrong with it.
    pub why: &'static str,
}

impl FailsafeConfig {
    /// Every time and distance finite and positive, and the safe height above the floor.
    pub fn check(&self) -> Result<(), FailsafeError> {
        for (field, value) in [
            ("command_timeout_s", self.command_timeout_s),
            ("loiter_after_s", self.loiter_after_s),
            ("return_after_s", self.return_after_s),
            ("sensor_timeout_s", self.sensor_timeout_s),
            ("link_return_after_s", self.link_return_after_s),
            ("min_agl_m", self.min_agl_m),
            ("safe_agl_m", self.safe_agl_m),
            ("loiter_radius_m", self.loiter_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(FailsafeError {
                    field,
                    value,
                    why: "must be a positive number",
                });
            }
        }
        if self.safe_agl_m < self.min_agl_m {
            return Err(FailsafeError {
                field: "safe_agl_m",
                value: self.safe_agl_m,
                why: "must not be below min_agl_m",
            });
        }
        Ok(())
    }
}

/// What the autopilot is flying.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Mode {
    /// The commanded trajectory (terrain floor applied).
    Normal,
    /// Commands stopped: heading and altitude held.
    Hold,
    /// Circling where the loiter began.
    Loiter,
    /// Flying home, then circling it.
    Return,
    /// No sensors: wings level, pitch and throttle held.
    SensorLoss,
}

impl Mode {
    /// Lower-case name (reports, logs).
    pub fn name(self) -> &'static str {
        match self {
            Self::Normal => "normal",
            Self::Hold => "hold",
            Self::Loiter => "loiter",
            Self::Return => "return",
            Self::SensorLoss => "sensor_loss",
        }
    }
}

/// Why the mode changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    /// No command for `command_timeout_s`.
    CommandTimeout,
    /// Held for `loiter_after_s`.
    HoldTimeout,
    /// Loitered for `return_after_s`.
    LoiterTimeout,
    /// The datalink was lost for `link_return_after_s`.
    LinkLost,
    /// No sensor sample for `sensor_timeout_s`.
    SensorTimeout,
    /// A command arrived again.
    CommandBack,
    /// The datalink came back.
    LinkBack,
    /// Sensor samples arrived again.
    SensorsBack,
}

impl Cause {
    /// Lower-case name (reports, logs).
    pub fn name(self) -> &'static str {
        match self {
            Self::CommandTimeout => "command_timeout",
            Self::HoldTimeout => "hold_timeout",
            Self::LoiterTimeout => "loiter_timeout",
            Self::LinkLost => "link_lost",
            Self::SensorTimeout => "sensor_timeout",
            Self::CommandBack => "command_back",
            Self::LinkBack => "link_back",
            Self::SensorsBack => "sensors_back",
        }
    }
}

/// One change of mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// When (the caller's time, s).
    pub at_s: f64,
    /// From.
    pub from: Mode,
    /// To.
    pub to: Mode,
    /// Why.
    pub cause: Cause,
}

/// The aircraft as the failsafe needs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aircraft {
    /// North and east position, m.
    pub north_m: f64,
    /// East position, m.
    pub east_m: f64,
    /// Heading, rad.
    pub heading_rad: f64,
    /// Altitude (MSL), m.
    pub alt_m: f64,
}

/// The failsafe state machine (see the module docs).
#[derive(Clone, Debug)]
pub struct Failsafe {
    cfg: FailsafeConfig,
    home: [f64; 2],
    airspeed_mps: f64,
    mode: Mode,
    /// Mode to go back to when sensors return (the command-driven mode).
    beneath: Mode,
    entered_s: f64,
    last_command_s: f64,
    last_sensors_s: Option<f64>,
    link_lost_s: Option<f64>,
    return_for_link: bool,
    held: Option<Aircraft>,
    circle_center: [f64; 2],
    transitions: Vec<Transition>,
    transition_count: u64,
}

/// Time differences within this are equal (ticks are sums of a float step: 1.2 - 1.0 is
/// 0.19999999999999996).
const EPS_S: f64 = 1e-9;

/// Whether `timeout` has passed from `since` to `now`.
fn due(now: f64, since: f64, timeout: f64) -> bool {
    now - since >= timeout - EPS_S
}

/// Transitions kept in full (all are counted).
pub const MAX_KEPT_TRANSITIONS: usize = 256;

impl Failsafe {
    /// A failsafe that starts at `start_s` in `Normal`, as if a command had just arrived
    /// (the first command has `command_timeout_s` to come), returning to `home` (north,
    /// east, m) and flying failsafe modes at `airspeed_mps`.
    pub fn new(
        cfg: FailsafeConfig,
        home: [f64; 2],
        airspeed_mps: f64,
        start_s: f64,
    ) -> Result<Self, FailsafeError> {
        cfg.check()?;
        Ok(Self {
            cfg,
            home,
            airspeed_mps,
            mode: Mode::Normal,
            beneath: Mode::Normal,
            entered_s: start_s,
            last_command_s: start_s,
            last_sensors_s: None,
            link_lost_s: None,
            return_for_link: false,
            held: None,
            circle_center: home,
            transitions: Vec::new(),
            transition_count: 0,
        })
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The settings.
    pub fn config(&self) -> &FailsafeConfig {
        &self.cfg
    }

    /// The transitions so far (the first [`MAX_KEPT_TRANSITIONS`]).
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// How many transitions happened.
    pub fn transition_count(&self) -> u64 {
        self.transition_count
    }

    /// A trajectory command was received at `now_s`.
    pub fn command_received(&mut self, now_s: f64) {
        self.last_command_s = now_s;
    }

    /// A sensor sample was received at `now_s`.
    pub fn sensors_received(&mut self, now_s: f64) {
        self.last_sensors_s = Some(now_s);
    }

    /// The datalink's state at `now_s` (`up`: the peer is heard).
    pub fn link(&mut self, now_s: f64, up: bool) {
        match (up, self.link_lost_s) {
            (false, None) => self.link_lost_s = Some(now_s),
            (true, Some(_)) => self.link_lost_s = None,
            _ => {}
        }
    }

    fn go(&mut self, now_s: f64, to: Mode, cause: Cause) {
        let from = self.mode;
        if from == to {
            return;
        }
        self.mode = to;
        self.entered_s = now_s;
        self.transition_count += 1;
        if self.transitions.len() < MAX_KEPT_TRANSITIONS {
            self.transitions.push(Transition {
                at_s: now_s,
                from,
                to,
                cause,
            });
        }
    }

    /// Evaluates the timeouts at `now_s` with the aircraft where `at` says; returns the
    /// transitions this call made (at most two: the sensors' and the commands').
    pub fn update(&mut self, now_s: f64, at: &Aircraft) -> &[Transition] {
        let before = self.transitions.len();
        let c = self.cfg;
        // Sensors first: without them nothing else can be flown.
        let sensors_lost = self
            .last_sensors_s
            .is_some_and(|t| due(now_s, t, c.sensor_timeout_s));
        if self.mode == Mode::SensorLoss {
            if !sensors_lost {
                let back = self.beneath;
                self.go(now_s, back, Cause::SensorsBack);
                if back == Mode::Hold || back == Mode::Loiter || back == Mode::Return {
                    self.enter_command_mode(back, at);
                }
            } else {
                return &self.transitions[before..];
            }
        } else if sensors_lost {
            self.beneath = self.mode;
            self.go(now_s, Mode::SensorLoss, Cause::SensorTimeout);
            return &self.transitions[before..];
        }
        let fresh = !due(now_s, self.last_command_s, c.command_timeout_s);
        let link_too_long = self
            .link_lost_s
            .is_some_and(|t| due(now_s, t, c.link_return_after_s));
        let next = match self.mode {
            Mode::Return if self.return_for_link && self.link_lost_s.is_none() => {
                Some((Mode::Normal, Cause::LinkBack))
            }
            Mode::Return if self.return_for_link => None,
            Mode::Hold | Mode::Loiter | Mode::Return if fresh && !link_too_long => {
                Some((Mode::Normal, Cause::CommandBack))
            }
            _ if link_too_long => Some((Mode::Return, Cause::LinkLost)),
            Mode::Normal if !fresh => Some((Mode::Hold, Cause::CommandTimeout)),
            Mode::Hold if due(now_s, self.entered_s, c.loiter_after_s) => {
                Some((Mode::Loiter, Cause::HoldTimeout))
            }
            Mode::Loiter if due(now_s, self.entered_s, c.return_after_s) => {
                Some((Mode::Return, Cause::LoiterTimeout))
            }
            _ => None,
        };
        if let Some((to, cause)) = next {
            self.return_for_link = cause == Cause::LinkLost;
            self.go(now_s, to, cause);
            self.enter_command_mode(to, at);
        }
        self.beneath = self.mode;
        &self.transitions[before..]
    }

    fn enter_command_mode(&mut self, to: Mode, at: &Aircraft) {
        match to {
            Mode::Hold => self.held = Some(*at),
            Mode::Loiter => self.circle_center = [at.north_m, at.east_m],
            _ => {}
        }
    }

    /// What to fly now: `commanded` in `Normal` (the latest command), the failsafe's own
    /// command otherwise, with the terrain floor applied (`terrain_m`: the terrain height
    /// under the aircraft, or the highest near it). `None` in `SensorLoss`: the caller
    /// holds the surfaces (aileron and rudder neutral, elevator and throttle as last set).
    pub fn command(
        &self,
        commanded: Option<TrajectoryCommand>,
        at: &Aircraft,
        terrain_m: f64,
    ) -> Option<TrajectoryCommand> {
        let floor = terrain_m + self.cfg.min_agl_m;
        let safe = terrain_m + self.cfg.safe_agl_m;
        let mut cmd = match self.mode {
            Mode::SensorLoss => return None,
            Mode::Normal => commanded.unwrap_or_else(|| {
                TrajectoryCommand::hold(at.heading_rad, at.alt_m, self.airspeed_mps)
            }),
            Mode::Hold => {
                let h = self.held.unwrap_or(*at);
                TrajectoryCommand::hold(h.heading_rad, h.alt_m, self.airspeed_mps)
            }
            Mode::Loiter => self.circle(self.circle_center, at, safe),
            Mode::Return => {
                let (dn, de) = (self.home[0] - at.north_m, self.home[1] - at.east_m);
                if dn.hypot(de) <= self.cfg.loiter_radius_m {
                    self.circle(self.home, at, safe)
                } else {
                    let mut c = TrajectoryCommand::hold(de.atan2(dn), safe, self.airspeed_mps);
                    c.altitude_m = c.altitude_m.max(at.alt_m.min(safe + 100.0));
                    c
                }
            }
        };
        if cmd.altitude_m < floor || !cmd.altitude_m.is_finite() {
            cmd.altitude_m = floor;
            cmd.altitude_rate_mps = cmd.altitude_rate_mps.max(0.0);
            if let Some(p) = cmd.position_ned_m.as_mut() {
                p.z = -floor;
            }
        }
        Some(cmd)
    }

    /// A clockwise circle of `loiter_radius_m` about `center` at `alt_m`: the heading is
    /// the circle's tangent, turned toward the circle by the radial error.
    fn circle(&self, center: [f64; 2], at: &Aircraft, alt_m: f64) -> TrajectoryCommand {
        let r = self.cfg.loiter_radius_m;
        let (dn, de) = (at.north_m - center[0], at.east_m - center[1]);
        let dist = dn.hypot(de);
        let bearing = de.atan2(dn);
        let correction = (1.5 * (dist - r) / r).clamp(-1.2, 1.2);
        let heading = bearing + std::f64::consts::FRAC_PI_2 + correction;
        let mut c = TrajectoryCommand::hold(heading, alt_m, self.airspeed_mps);
        c.heading_rate_rps = self.airspeed_mps / r;
        c.acceleration_ned_mps2 = Vector3::zeros();
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    fn at(n: f64, e: f64) -> Aircraft {
        Aircraft {
            north_m: n,
            east_m: e,
            heading_rad: 0.3,
            alt_m: 500.0,
        }
    }

    /// Runs ticks of DT from `from_tick` until `until_tick`, feeding sensors every tick and
    /// a command on the ticks `commands` accepts; returns (tick, transition) pairs.
    fn fly(
        fs: &mut Failsafe,
        from_tick: u64,
        until_tick: u64,
        commands: impl Fn(u64) -> bool,
        sensors: impl Fn(u64) -> bool,
    ) -> Vec<(u64, Transition)> {
        let mut out = Vec::new();
        for k in from_tick..until_tick {
            let now = k as f64 * DT;
            if commands(k) {
                fs.command_received(now);
            }
            if sensors(k) {
                fs.sensors_received(now);
            }
            for t in fs.update(now, &at(0.0, 0.0)).to_vec() {
                out.push((k, t));
            }
        }
        out
    }

    #[test]
    fn stale_commands_hold_then_loiter_then_return_each_on_the_tick_it_is_due() {
        let cfg = FailsafeConfig {
            command_timeout_s: 1.0,
            loiter_after_s: 5.0,
            return_after_s: 20.0,
            ..Default::default()
        };
        let mut fs = Failsafe::new(cfg, [2_000.0, 0.0], 30.0, 0.0).expect("config");
        // Commands until t = 3 s (tick 300 the last), then none.
        let got = fly(&mut fs, 0, 4_000, |k| k <= 300, |_| true);
        let ticks: Vec<(u64, Mode, Cause)> = got.iter().map(|(k, t)| (*k, t.to, t.cause)).collect();
        // Tick 400: 1 s after the last command. Then 5 s of hold, 20 s of loiter.
        assert_eq!(
            ticks,
            vec![
                (400, Mode::Hold, Cause::CommandTimeout),
                (900, Mode::Loiter, Cause::HoldTimeout),
                (2_900, Mode::Return, Cause::LoiterTimeout),
            ]
        );
        // A command ends the return.
        let back = fly(&mut fs, 4_000, 4_001, |_| true, |_| true);
        assert_eq!(back[0].1.to, Mode::Normal);
        assert_eq!(back[0].1.cause, Cause::CommandBack);
        assert_eq!(fs.transition_count(), 4);
    }

    #[test]
    fn a_future_stamped_command_is_timed_by_its_arrival() {
        // The failsafe never sees a command's own stamp: a command that arrived once goes
        // stale on time whatever it says about itself.
        let mut fs = Failsafe::new(FailsafeConfig::default(), [0.0, 0.0], 30.0, 0.0).unwrap();
        let got = fly(&mut fs, 0, 200, |k| k == 10, |_| true);
        assert_eq!(got.len(), 1);
        assert_eq!((got[0].0, got[0].1.to), (110, Mode::Hold));
    }

    #[test]
    fn sensor_loss_holds_the_surfaces_and_ends_when_sensors_return() {
        let cfg = FailsafeConfig {
            sensor_timeout_s: 0.2,
            ..Default::default()
        };
        let mut fs = Failsafe::new(cfg, [0.0, 0.0], 30.0, 0.0).unwrap();
        // Sensors until tick 100, none from 101 to 299, back at 300.
        let got = fly(&mut fs, 0, 400, |_| true, |k| !(101..300).contains(&k));
        let seen: Vec<(u64, Mode, Cause)> = got.iter().map(|(k, t)| (*k, t.to, t.cause)).collect();
        assert_eq!(
            seen,
            vec![
                (120, Mode::SensorLoss, Cause::SensorTimeout),
                (300, Mode::Normal, Cause::SensorsBack),
            ]
        );
        fs.sensors_received(4.0);
        fs.update(4.0, &at(0.0, 0.0));
        assert!(fs.command(None, &at(0.0, 0.0), 0.0).is_some());
        let mut lost = fs.clone();
        lost.update(5.0, &at(0.0, 0.0));
        assert_eq!(lost.mode(), Mode::SensorLoss);
        assert!(
            lost.command(None, &at(0.0, 0.0), 0.0).is_none(),
            "surfaces held"
        );
    }

    #[test]
    fn a_lost_link_flies_the_mission_then_returns_and_a_link_back_resumes_it() {
        let cfg = FailsafeConfig {
            link_return_after_s: 30.0,
            ..Default::default()
        };
        let mut fs = Failsafe::new(cfg, [5_000.0, 0.0], 30.0, 0.0).unwrap();
        let mut seen = Vec::new();
        for k in 0..6_000u64 {
            let now = k as f64 * DT;
            fs.command_received(now); // the uploaded mission goes on
            fs.sensors_received(now);
            fs.link(now, !(1_000..5_000).contains(&k));
            for t in fs.update(now, &at(0.0, 0.0)).to_vec() {
                seen.push((k, t.to, t.cause));
            }
        }
        assert_eq!(
            seen,
            vec![
                (4_000, Mode::Return, Cause::LinkLost),
                (5_000, Mode::Normal, Cause::LinkBack),
            ]
        );
    }

    #[test]
    fn the_terrain_floor_lifts_every_command_and_the_failsafe_modes_fly_safe_heights() {
        let cfg = FailsafeConfig {
            min_agl_m: 40.0,
            safe_agl_m: 150.0,
            loiter_radius_m: 300.0,
            ..Default::default()
        };
        let mut fs = Failsafe::new(cfg, [10_000.0, 0.0], 30.0, 0.0).unwrap();
        let low = TrajectoryCommand::hold(0.0, 420.0, 30.0);
        let c = fs.command(Some(low), &at(0.0, 0.0), 400.0).expect("normal");
        assert_eq!(c.altitude_m, 440.0, "raised to 40 m above 400 m terrain");
        let high = TrajectoryCommand::hold(0.0, 900.0, 30.0);
        assert_eq!(
            fs.command(Some(high), &at(0.0, 0.0), 400.0)
                .unwrap()
                .altitude_m,
            900.0
        );
        // Loiter: a clockwise tangent on the circle, 150 m above the terrain at least.
        fs.update(2.0, &at(0.0, 0.0));
        assert_eq!(fs.mode(), Mode::Hold);
        fs.update(12.0, &at(100.0, 0.0));
        assert_eq!(fs.mode(), Mode::Loiter);
        // The loiter began at (100, 0): on its circle due north of it, fly due east.
        let on_circle = at(400.0, 0.0);
        let c = fs.command(None, &on_circle, 450.0).unwrap();
        assert!(
            (c.heading_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "{}",
            c.heading_rad
        );
        assert!((c.heading_rate_rps - 30.0 / 300.0).abs() < 1e-12);
        assert_eq!(c.altitude_m, 600.0, "150 m above 450 m terrain");
        // Outside the circle, the heading turns in toward it.
        let outside = fs.command(None, &at(700.0, 0.0), 450.0).unwrap();
        assert!(outside.heading_rad > c.heading_rad);
        // Return: toward home (due north), at least 150 m above the terrain.
        fs.update(80.0, &at(100.0, 0.0));
        assert_eq!(fs.mode(), Mode::Return);
        let c = fs.command(None, &at(0.0, 0.0), 300.0).unwrap();
        assert!(
            c.heading_rad.abs() < 1e-9,
            "home is due north: {}",
            c.heading_rad
        );
        assert!(c.altitude_m >= 450.0);
    }

    #[test]
    fn settings_that_cannot_be_flown_are_named() {
        let bad = FailsafeConfig {
            loiter_after_s: -1.0,
            ..Default::default()
        };
        let e = Failsafe::new(bad, [0.0, 0.0], 30.0, 0.0).expect_err("negative");
        assert_eq!(
            e.to_string(),
            "failsafe.loiter_after_s = -1: must be a positive number"
        );
        let bad = FailsafeConfig {
            safe_agl_m: 10.0,
            min_agl_m: 30.0,
            ..Default::default()
        };
        let e = bad.check().expect_err("safe below floor");
        assert_eq!(e.field, "safe_agl_m");
    }
}
