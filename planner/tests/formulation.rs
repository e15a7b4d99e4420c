//! The closed-form costates, Hamiltonian gradients, heading rates and terminal values of
//! both formulations, checked against finite differences of the Hamiltonian alone.

use rop_planner::formulation::{self, CostParams, Fields, Formulation};
use rop_planner::world::{Threat, Vortex, Wind};
use rop_planner::{Hill, Hills, Problem, Target, Terrain};

fn terrain() -> Hills {
    Hills {
        base_height_m: 2.0,
        hills: vec![
            Hill {
                north_m: 100.0,
                east_m: 10.0,
                height_m: 25.0,
                width_b_m2: 1600.0,
            },
            Hill {
                north_m: 140.0,
                east_m: -30.0,
                height_m: 12.0,
                width_b_m2: 900.0,
            },
        ],
    }
}

fn wind(on: bool) -> Wind {
    if !on {
        return Wind::calm();
    }
    Wind {
        north_mps: 2.0,
        east_mps: -1.5,
        gradient_per_s: [[0.004, -0.003], [0.002, -0.001]],
        vortices: vec![Vortex {
            north_m: 110.0,
            east_m: 0.0,
            core_radius_m: 60.0,
            peak_speed_mps: 3.0,
        }],
    }
}

fn threats() -> Vec<Threat> {
    vec![Threat {
        north_m: 120.0,
        east_m: 20.0,
        height_m: 15.0,
        width_b_m2: 1200.0,
        speed_mps: 6.0,
        heading_rad: 2.0,
    }]
}

struct Case<'a> {
    p: Problem<'a>,
}

impl Case<'_> {
    fn fields(&self, n: f64, e: f64, t: f64) -> Fields {
        self.p.fields(n, e, t)
    }
    fn h(&self, n: f64, e: f64, t: f64, psi: f64, lam: [f64; 2]) -> f64 {
        formulation::hamiltonian(
            self.p.formulation,
            &self.p.cost,
            &self.fields(n, e, t),
            psi,
            lam,
        )
    }
    /// H_ψ by central differences.
    fn h_psi(&self, n: f64, e: f64, t: f64, psi: f64, lam: [f64; 2]) -> f64 {
        let d = 1e-6;
        (self.h(n, e, t, psi + d, lam) - self.h(n, e, t, psi - d, lam)) / (2.0 * d)
    }
    /// ψ with H_ψ = 0 near `guess` (Newton on finite differences).
    fn solve_psi(&self, n: f64, e: f64, t: f64, lam: [f64; 2], guess: f64) -> f64 {
        let mut psi = guess;
        for _ in 0..30 {
            let d = 1e-5;
            let g = self.h_psi(n, e, t, psi, lam);
            let gp =
                (self.h_psi(n, e, t, psi + d, lam) - self.h_psi(n, e, t, psi - d, lam)) / (2.0 * d);
            let step = g / gp;
            psi -= step;
            if step.abs() < 1e-14 {
                break;
            }
        }
        psi
    }
}

fn check(form: Formulation, k: f64, windy: bool, threat: bool) {
    let ter = terrain();
    let w = wind(windy);
    let th = if threat { threats() } else { Vec::new() };
    let case = Case {
        p: Problem {
            formulation: form,
            terrain: &ter,
            threats: &th,
            wind: &w,
            cost: CostParams {
                k,
                airspeed_mps: 30.0,
                penalty_per_m: 1.0 / 0.3048,
            },
            start_north_m: 0.0,
            start_east_m: 0.0,
            target: Target::fixed(300.0, 0.0),
            clearance_m: 0.0,
            integration: rop_planner::IntegrationParams::default(),
        },
    };
    let cp = case.p.cost;
    let points = [
        (80.0, 5.0, 0.3, 0.4),
        (105.0, 20.0, 1.0, -0.6),
        (130.0, -20.0, 2.0, 1.1),
        (95.0, -5.0, 0.5, 2.8),
    ];
    for (n, e, t, psi) in points {
        let fl = case.fields(n, e, t);
        let h_val = -0.05 * cp.a4(fl.g) * f64::from(u8::from(threat));
        let (lam, _) = formulation::costates(form, &cp, &fl, psi, h_val);
        let tag = format!("{form:?} K={k} wind={windy} threat={threat} at ({n},{e},{t},{psi})");
        // costates: H takes the given value and H_ψ = 0
        let h_at = case.h(n, e, t, psi, lam);
        assert!(
            (h_at - h_val).abs() < 1e-9 * (1.0 + h_val.abs()),
            "{tag}: H = {h_at}, wanted {h_val}"
        );
        let hp = case.h_psi(n, e, t, psi, lam);
        assert!(hp.abs() < 1e-7, "{tag}: H_psi = {hp}");
        // H_x, H_y closed form vs finite differences at fixed ψ, λ
        let d = 1e-4;
        let hx = formulation::hamiltonian_gradient(form, &cp, &fl, psi, lam);
        let fdx = (case.h(n + d, e, t, psi, lam) - case.h(n - d, e, t, psi, lam)) / (2.0 * d);
        let fdy = (case.h(n, e + d, t, psi, lam) - case.h(n, e - d, t, psi, lam)) / (2.0 * d);
        assert!(
            (hx[0] - fdx).abs() < 1e-6 * (1.0 + fdx.abs()),
            "{tag}: H_x {} vs FD {fdx}",
            hx[0]
        );
        assert!(
            (hx[1] - fdy).abs() < 1e-6 * (1.0 + fdy.abs()),
            "{tag}: H_y {} vs FD {fdy}",
            hx[1]
        );
        // rates: Ḣ = ∂H/∂t, H_ψψ and the heading rate
        let r = formulation::rates(form, &cp, &fl, psi, h_val, lam);
        let dt = 1e-5;
        let fdt = (case.h(n, e, t + dt, psi, lam) - case.h(n, e, t - dt, psi, lam)) / (2.0 * dt);
        assert!(
            (r.h_dot - fdt).abs() < 1e-6 * (1.0 + fdt.abs()),
            "{tag}: Hdot {} vs FD {fdt}",
            r.h_dot
        );
        let dp = 1e-4;
        let hpp = (case.h(n, e, t, psi + dp, lam) - 2.0 * h_at + case.h(n, e, t, psi - dp, lam))
            / (dp * dp);
        assert!(
            (r.h_psi_psi - hpp).abs() < 1e-5 * (1.0 + hpp.abs()),
            "{tag}: Hpp {} vs FD {hpp}",
            r.h_psi_psi
        );
        assert!(
            r.weierstrass >= 0.0
                && (r.weierstrass - 2.0 * r.h_psi_psi).abs() < 1e-9 * (1.0 + hpp.abs())
        );
        // heading rate: move the state and the costates along their equations by ±Δt
        // and find the heading that keeps H_ψ = 0.
        let step = 1e-4;
        let psi_at = |s: f64| {
            let (n1, e1, t1) = (n + r.north_dot * s, e + r.east_dot * s, t + s);
            let lam1 = [lam[0] - hx[0] * s, lam[1] - hx[1] * s];
            case.solve_psi(n1, e1, t1, lam1, psi)
        };
        let psidot_fd = (psi_at(step) - psi_at(-step)) / (2.0 * step);
        assert!(
            (r.psi_dot - psidot_fd).abs() < 1e-5 * (1.0 + psidot_fd.abs()),
            "{tag}: psi_dot {} vs FD {psidot_fd}",
            r.psi_dot
        );
        if form == Formulation::LocalTangentPlane {
            // the report's printed T/S form (eq. 2.36-2.54) agrees as well
            let rep = formulation::ltp_psi_dot_report(&cp, &fl, psi, h_val);
            assert!(
                (rep - psidot_fd).abs() < 1e-5 * (1.0 + psidot_fd.abs()),
                "{tag}: report T/S psi_dot {rep} vs FD {psidot_fd}"
            );
            assert!(
                (rep - r.psi_dot).abs() < 1e-9 * (1.0 + rep.abs()),
                "{tag}: T/S {rep} vs implicit {}",
                r.psi_dot
            );
        }
    }
}

#[test]
fn simplified_closed_forms_match_finite_differences() {
    for k in [0.0, 0.4, 1.0] {
        for windy in [false, true] {
            for threat in [false, true] {
                check(Formulation::Simplified, k, windy, threat);
            }
        }
    }
}

#[test]
fn ltp_closed_forms_match_finite_differences() {
    for k in [0.0, 0.4, 1.0] {
        for windy in [false, true] {
            for threat in [false, true] {
                check(Formulation::LocalTangentPlane, k, windy, threat);
            }
        }
    }
}

/// H_f of eq. 2.21 / 2.67 satisfies H_f = V_Tg (λ_x cos ψ_Tg + λ_y sin ψ_Tg) (eq. 2.12)
/// with the costates it implies.
#[test]
fn final_hamiltonian_is_consistent_with_transversality() {
    let ter = terrain();
    for form in [Formulation::Simplified, Formulation::LocalTangentPlane] {
        for windy in [false, true] {
            let w = wind(windy);
            let cp = CostParams {
                k: 0.6,
                airspeed_mps: 30.0,
                penalty_per_m: 1.0,
            };
            let ts = ter.sample(90.0, 10.0);
            let fl = Fields {
                terrain: ts,
                g: ts.f,
                gx: ts.fx,
                gy: ts.fy,
                gt: 0.0,
                wind: w.sample(90.0, 10.0),
            };
            for (psi, vt, ht) in [(0.3, 8.0, 1.0), (-0.8, 12.0, -2.5), (2.0, 5.0, 0.2)] {
                let hf = formulation::final_hamiltonian(form, &cp, &fl, psi, vt, ht);
                let (lam, _) = formulation::costates(form, &cp, &fl, psi, hf);
                let rhs = vt * (lam[0] * ht.cos() + lam[1] * ht.sin());
                assert!(
                    (hf - rhs).abs() < 1e-12 * (1.0 + hf.abs()),
                    "{form:?}: H_f {hf} vs {rhs}"
                );
            }
        }
    }
}
