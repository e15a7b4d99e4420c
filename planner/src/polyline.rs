//! The cost of flying a given polyline at the problem's airspeed, for comparing
//! extremals with other paths (the global stage's corridor, a reference's path).

use crate::formulation::Formulation;
use crate::shoot::Problem;

/// Cost, time and threat exposure of flying any polyline at the problem's airspeed in
/// calm air (for comparing extremals with other paths). Each leg is split into pieces
/// of at most `step_m`; time advances by piece length / V in the simplified formulation
/// and by the length along the terrain surface / V in the local tangent plane.
/// Returns (cost, time s, ∫ f_T dt in m·s).
#[must_use]
pub fn polyline_cost(problem: &Problem, points: &[(f64, f64)], step_m: f64) -> (f64, f64, f64) {
    let v = problem.cost.airspeed_mps;
    let step = if step_m > 0.0 { step_m } else { 1.0 };
    let mut t = 0.0;
    let mut cost = 0.0;
    let mut exposure = 0.0;
    for w in points.windows(2) {
        let ((n0, e0), (n1, e1)) = (w[0], w[1]);
        let l = (n1 - n0).hypot(e1 - e0);
        let k = (l / step).ceil().max(1.0) as usize;
        for i in 0..k {
            // midpoint rule on each piece
            let s0 = i as f64 / k as f64;
            let s1 = (i + 1) as f64 / k as f64;
            let sm = 0.5 * (s0 + s1);
            let (n, e) = (n0 + sm * (n1 - n0), e0 + sm * (e1 - e0));
            let mut ds = l / k as f64;
            if problem.formulation == Formulation::LocalTangentPlane {
                let (na, ea) = (n0 + s0 * (n1 - n0), e0 + s0 * (e1 - e0));
                let (nb, eb) = (n0 + s1 * (n1 - n0), e0 + s1 * (e1 - e0));
                let dz = problem.terrain.sample(nb, eb).f - problem.terrain.sample(na, ea).f;
                ds = (ds * ds + dz * dz).sqrt();
            }
            let dt = ds / v;
            let fl = problem.fields(n, e, t + 0.5 * dt);
            cost += problem.cost.a4(fl.g) * dt;
            exposure += (fl.g - fl.terrain.f) * dt;
            t += dt;
        }
    }
    (cost, t, exposure)
}
