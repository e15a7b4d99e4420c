//! Single-hidden-layer neural network with e-modification adaptation (fixed sizes, no heap).
//!
//! `x̄ = [b_v; x_in]` (length `NX`, bias first), `z = Vᵀx̄`, `σ(z) = [b_w; sigmoid(a·z_j)]`
//! (length `NS` = hidden + 1, bias first; column 0 of `V` is unused), `ν_ad = Wᵀσ`.
//! Update (Euler, one controller step):
//! `Ẇ = −[(σ − σ'Vᵀx̄)rᵀ + κ‖e‖W]Γ_W`, `V̇ = −Γ_V[x̄ rᵀWᵀσ' + κ‖e‖V]`.
//! A norm cap on each matrix is a last-resort guard; e-modification keeps the weights
//! bounded well inside it in every test.

use nalgebra::{SMatrix, SVector};

/// Hidden-layer size (with the bias) of the autopilot's two networks.
pub(super) const NS: usize = 9;

/// Learning rates and damping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkGains {
    /// Γ_W, output-layer learning rate.
    pub gamma_w: f64,
    /// Γ_V, hidden-layer learning rate.
    pub gamma_v: f64,
    /// κ, e-modification gain.
    pub kappa: f64,
    /// Sigmoid activation potential a.
    pub activation: f64,
    /// Frobenius-norm cap on each weight matrix.
    pub max_weight_norm: f64,
}

/// The network.
#[derive(Debug, Clone, PartialEq)]
pub struct Network<const NX: usize, const NS: usize, const NO: usize> {
    /// Hidden-layer weights (NX × NS).
    pub v: SMatrix<f64, NX, NS>,
    /// Output-layer weights (NS × NO).
    pub w: SMatrix<f64, NS, NO>,
    gains: NetworkGains,
    sigma: SVector<f64, NS>,
    sigma_prime: SVector<f64, NS>,
    z: SVector<f64, NS>,
    xbar: SVector<f64, NX>,
}

impl<const NX: usize, const NS: usize, const NO: usize> Network<NX, NS, NO> {
    /// A network with zero output weights and a fixed, deterministic spread of hidden
    /// weights (so the neurons differ from the start).
    pub fn new(gains: NetworkGains) -> Self {
        let v = SMatrix::<f64, NX, NS>::from_fn(|i, j| {
            if j == 0 {
                0.0
            } else {
                0.5 * (1.3 * i as f64 + 2.1 * j as f64 + 0.7).sin()
            }
        });
        Self {
            v,
            w: SMatrix::zeros(),
            gains,
            sigma: SVector::zeros(),
            sigma_prime: SVector::zeros(),
            z: SVector::zeros(),
            xbar: SVector::zeros(),
        }
    }

    /// Evaluates `ν_ad` for inputs `x_in` (length NX − 1, already scaled to O(1)).
    pub fn forward(&mut self, x_in: &[f64]) -> SVector<f64, NO> {
        self.xbar[0] = 1.0;
        for i in 1..NX {
            let v = x_in.get(i - 1).copied().unwrap_or(0.0);
            self.xbar[i] = if v.is_finite() {
                v.clamp(-10.0, 10.0)
            } else {
                0.0
            };
        }
        self.z = self.v.transpose() * self.xbar;
        let a = self.gains.activation;
        self.sigma[0] = 1.0;
        self.sigma_prime[0] = 0.0;
        for j in 1..NS {
            let s = 1.0 / (1.0 + (-a * self.z[j]).exp());
            self.sigma[j] = s;
            self.sigma_prime[j] = a * s * (1.0 - s);
        }
        self.w.transpose() * self.sigma
    }

    /// One adaptation step after [`Network::forward`] with training signal `r` and
    /// tracking-error norm `e_norm`.
    pub fn adapt(&mut self, dt: f64, r: &SVector<f64, NO>, e_norm: f64) {
        if !(dt.is_finite() && dt > 0.0 && r.iter().all(|x| x.is_finite()) && e_norm.is_finite()) {
            return;
        }
        let g = self.gains;
        // σ − σ'·z (σ' diagonal).
        let s_hat =
            SVector::<f64, NS>::from_fn(|j, _| self.sigma[j] - self.sigma_prime[j] * self.z[j]);
        let w_dot = -(s_hat * r.transpose() + self.w * (g.kappa * e_norm)) * g.gamma_w;
        // x̄ rᵀ Wᵀ σ': (NX×1)(1×NO)(NO×NS) then scale columns by σ'.
        let rw = self.w * r; // NS: (rᵀWᵀ)ᵀ
        let mut v_dot = SMatrix::<f64, NX, NS>::zeros();
        for j in 0..NS {
            let c = rw[j] * self.sigma_prime[j];
            for i in 0..NX {
                v_dot[(i, j)] = -g.gamma_v * (self.xbar[i] * c + g.kappa * e_norm * self.v[(i, j)]);
            }
        }
        self.w += w_dot * dt;
        self.v += v_dot * dt;
        let nw = self.w.norm();
        if nw > g.max_weight_norm {
            self.w *= g.max_weight_norm / nw;
        }
        let nv = self.v.norm();
        if nv > g.max_weight_norm {
            self.v *= g.max_weight_norm / nv;
        }
    }

    /// Frobenius norms of (W, V).
    pub fn weight_norms(&self) -> (f64, f64) {
        (self.w.norm(), self.v.norm())
    }
}
