//! Waypoint guidance: the flyable turn–straight–turn leg to a waypoint and its command.

/// A waypoint-guidance leg: the shortest turn–straight–turn (Dubins CSC) path of radius `r`
/// from an entry state to the waypoint, arriving with the heading the next segment starts
/// with, so that every hand-over is flyable.
#[derive(Clone, Copy, Debug)]
pub struct Leg {
    /// Parts: arc, straight, arc.
    arcs: [Arc; 2],
    /// Straight part from `s0` to `s1`.
    s0: (f64, f64),
    s1: (f64, f64),
    /// Part being flown: 0 first arc, 1 straight, 2 last arc, 3 done.
    phase: usize,
    /// The waypoint.
    b: (f64, f64),
    /// Heading at the waypoint, rad.
    final_heading: f64,
    /// Turn radius, m.
    radius: f64,
}

/// One turn of a leg.
#[derive(Clone, Copy, Debug)]
struct Arc {
    c: (f64, f64),
    /// +1 right (heading increasing), −1 left.
    dir: f64,
    /// Angle from the centre to the arc's start, rad (atan2(e, n)).
    a0: f64,
    /// Turn angle, rad (≥ 0).
    sweep: f64,
}

/// What a leg commands at a point.
#[derive(Clone, Copy, Debug)]
pub struct LegCommand {
    /// Point on the leg, (n, e).
    pub pos: (f64, f64),
    /// Unit direction of flight.
    pub dir: (f64, f64),
    /// Heading rate, rad/s (at the speed given).
    pub heading_rate: f64,
}

fn rn(psi: f64) -> (f64, f64) {
    (-psi.sin(), psi.cos())
}

impl Leg {
    /// The shortest CSC path from (`entry`, `heading`) to (`b`, `final_heading`).
    pub fn new(entry: (f64, f64), heading: f64, b: (f64, f64), final_heading: f64, r: f64) -> Self {
        use std::f64::consts::TAU;
        let mut best: Option<(f64, Leg)> = None;
        for (d0, d1) in [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)] {
            let n0 = rn(heading);
            let n1 = rn(final_heading);
            let c0 = (entry.0 + d0 * r * n0.0, entry.1 + d0 * r * n0.1);
            let c1 = (b.0 + d1 * r * n1.0, b.1 + d1 * r * n1.1);
            let v = (c1.0 - c0.0, c1.1 - c0.1);
            let dist = v.0.hypot(v.1);
            let phi = v.1.atan2(v.0);
            let psi_s = if d0 == d1 {
                phi
            } else {
                if dist < 2.0 * r {
                    continue;
                }
                // Inner tangent: the perpendicular part of c1 − c0 is ∓2r.
                phi + d0 * (2.0 * r / dist).asin()
            };
            let ns = rn(psi_s);
            let s0 = (c0.0 - d0 * r * ns.0, c0.1 - d0 * r * ns.1);
            let s1 = (c1.0 - d1 * r * ns.0, c1.1 - d1 * r * ns.1);
            let sweep0 = (d0 * (psi_s - heading)).rem_euclid(TAU);
            let sweep1 = (d1 * (final_heading - psi_s)).rem_euclid(TAU);
            let straight = (s1.0 - s0.0).hypot(s1.1 - s0.1);
            let len = r * (sweep0 + sweep1) + straight;
            let leg = Leg {
                arcs: [
                    Arc {
                        c: c0,
                        dir: d0,
                        a0: (entry.1 - c0.1).atan2(entry.0 - c0.0),
                        sweep: sweep0,
                    },
                    Arc {
                        c: c1,
                        dir: d1,
                        a0: (s1.1 - c1.1).atan2(s1.0 - c1.0),
                        sweep: sweep1,
                    },
                ],
                s0,
                s1,
                phase: 0,
                b,
                final_heading,
                radius: r,
            };
            if best.as_ref().is_none_or(|(l, _)| len < *l) {
                best = Some((len, leg));
            }
        }
        // RSR always exists, so `best` is set; the fallback is a plain line.
        best.map(|(_, l)| l).unwrap_or(Leg {
            arcs: [Arc {
                c: entry,
                dir: 1.0,
                a0: 0.0,
                sweep: 0.0,
            }; 2],
            s0: entry,
            s1: b,
            phase: 1,
            b,
            final_heading,
            radius: r,
        })
    }

    fn arc_progress(a: &Arc, n: f64, e: f64) -> f64 {
        let ang = (e - a.c.1).atan2(n - a.c.0);
        let p = (a.dir * (ang - a.a0)).rem_euclid(std::f64::consts::TAU);
        // A little before the start counts as the start.
        if p > std::f64::consts::TAU - 0.3 {
            0.0
        } else {
            p
        }
    }

    /// Advances the part being flown for a vehicle at (n, e); true when the leg is done.
    pub fn update(&mut self, n: f64, e: f64) -> bool {
        loop {
            let done_part = match self.phase {
                0 | 2 => {
                    let a = &self.arcs[self.phase / 2];
                    a.sweep < 1e-3 || Self::arc_progress(a, n, e) >= a.sweep
                }
                1 => {
                    let (dn, de) = (self.s1.0 - self.s0.0, self.s1.1 - self.s0.1);
                    let l = dn.hypot(de);
                    l < 1e-6 || ((n - self.s0.0) * dn + (e - self.s0.1) * de) / l >= l
                }
                _ => return true,
            };
            if !done_part {
                return false;
            }
            self.phase += 1;
        }
    }

    /// The command for a vehicle at (n, e) flying at `v`.
    pub fn command(&self, n: f64, e: f64, v: f64) -> LegCommand {
        match self.phase {
            0 | 2 => {
                let a = &self.arcs[self.phase / 2];
                let ang = (e - a.c.1).atan2(n - a.c.0);
                let r = self.radius;
                LegCommand {
                    pos: (a.c.0 + r * ang.cos(), a.c.1 + r * ang.sin()),
                    dir: (-a.dir * ang.sin(), a.dir * ang.cos()),
                    heading_rate: a.dir * v / r,
                }
            }
            1 => {
                let (dn, de) = (self.s1.0 - self.s0.0, self.s1.1 - self.s0.1);
                let l = dn.hypot(de).max(1e-9);
                let u = (dn / l, de / l);
                let s = ((n - self.s0.0) * u.0 + (e - self.s0.1) * u.1).clamp(0.0, l);
                LegCommand {
                    pos: (self.s0.0 + s * u.0, self.s0.1 + s * u.1),
                    dir: u,
                    heading_rate: 0.0,
                }
            }
            _ => {
                let (s, c) = self.final_heading.sin_cos();
                LegCommand {
                    pos: self.b,
                    dir: (c, s),
                    heading_rate: 0.0,
                }
            }
        }
    }

    /// Heading at the waypoint, rad.
    pub fn final_heading(&self) -> f64 {
        self.final_heading
    }

    /// The waypoint the leg ends at, (n, e).
    pub fn waypoint(&self) -> (f64, f64) {
        self.b
    }

    /// Whether every part has been flown.
    pub fn done(&self) -> bool {
        self.phase >= 3
    }
}

/// Waypoint guidance settings.
pub struct Guidance {
    /// Turn radius of the legs, m.
    pub turn_radius_m: f64,
}

impl Guidance {
    /// The radius for an airspeed at a nominal bank of 20° (the autopilot's limit is higher).
    pub fn for_speed(v: f64) -> Self {
        Self {
            turn_radius_m: v * v / (9.80665 * 20f64.to_radians().tan()),
        }
    }
}
