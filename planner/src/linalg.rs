//! Small dense and banded linear solvers (Gaussian elimination, band Cholesky) for the
//! searches' normal equations.

/// Gaussian elimination with partial pivoting on a small dense system.
pub(crate) fn solve_dense(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let piv =
            (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() < 1e-300 || !a[piv * n + col].is_finite() {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(piv * n + k, col * n + k);
            }
            b.swap(piv, col);
        }
        // the pivot row's last non-zero: the systems of multiple shooting are banded, and
        // skipping exact zeros (rows with nothing to eliminate, columns past the band)
        // changes no value
        let last = (col..n)
            .rev()
            .find(|&k| a[col * n + k] != 0.0)
            .unwrap_or(col);
        for r in col + 1..n {
            let arc = a[r * n + col];
            if arc == 0.0 {
                continue;
            }
            let f = arc / a[col * n + col];
            for k in col..=last {
                a[r * n + k] -= f * a[col * n + k];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r * n + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * n + r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Cholesky factorisation and solve of a symmetric positive definite band system in
/// place: `a` holds the lower band row by row, left-aligned: entry (i, j),
/// i − bw < j ≤ i, at `a[i·bw + j + bw − 1 − i]` (the diagonal last, the slots left of
/// column 0 zero); `b` becomes the solution. O(n·bw²): the normal equations of multiple
/// shooting are banded. `false` when a pivot is not positive (the caller damps more).
pub(crate) fn solve_spd_band(a: &mut [f64], b: &mut [f64], n: usize, bw: usize) -> bool {
    let at = |i: usize, j: usize| i * bw + j + bw - 1 - i;
    // Σ x_k y_k with four partial sums (the loop is the factorisation's whole cost)
    let dot = |x: &[f64], y: &[f64]| {
        let mut acc = [0.0; 4];
        let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
        let tail: f64 = xc
            .remainder()
            .iter()
            .zip(yc.remainder())
            .map(|(p, q)| p * q)
            .sum();
        for (p, q) in xc.zip(yc) {
            for k in 0..4 {
                acc[k] += p[k] * q[k];
            }
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
    };
    for i in 0..n {
        let j0 = (i + 1).saturating_sub(bw);
        for j in j0..=i {
            // columns k0..j of rows i and j (row j's band starts at or before row i's)
            let len = j - j0;
            let (ri, rj) = (at(i, j0), at(j, j0));
            let s = a[at(i, j)] - dot(&a[ri..ri + len], &a[rj..rj + len]);
            if j < i {
                a[at(i, j)] = s / a[at(j, j)];
            } else {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                a[at(i, i)] = s.sqrt();
            }
        }
    }
    // L y = b, then Lᵀ x = y
    for i in 0..n {
        let j0 = (i + 1).saturating_sub(bw);
        let r = at(i, j0);
        let s = dot(&a[r..r + i - j0], &b[j0..i]);
        b[i] = (b[i] - s) / a[at(i, i)];
    }
    for i in (0..n).rev() {
        b[i] /= a[at(i, i)];
        let xi = b[i];
        let j0 = (i + 1).saturating_sub(bw);
        let r = at(i, j0);
        for (bk, l) in b[j0..i].iter_mut().zip(&a[r..r + i - j0]) {
            *bk -= l * xi;
        }
    }
    b.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The band Cholesky solves what Gaussian elimination solves, on a banded SPD
    /// system shaped like the multiple-shooting normal equations.
    #[test]
    fn band_cholesky_matches_dense_elimination() {
        let (n, bw) = (23, 5);
        let mut dense = vec![0.0; n * n];
        // A = BᵀB + I with B banded (half bandwidth bw − 1 after the product)
        let bb = |i: usize, j: usize| {
            if j <= i && i - j < 3 {
                ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0
            } else {
                0.0
            }
        };
        for i in 0..n {
            for j in 0..n {
                let mut s = if i == j { 1.0 } else { 0.0 };
                for k in 0..n {
                    s += bb(k, i) * bb(k, j);
                }
                dense[i * n + j] = s;
            }
        }
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut band = vec![0.0; n * bw];
        for i in 0..n {
            for j in (i + 1).saturating_sub(bw)..=i {
                band[i * bw + j + bw - 1 - i] = dense[i * n + j];
            }
        }
        let mut x = rhs.clone();
        assert!(solve_spd_band(&mut band, &mut x, n, bw));
        let y = solve_dense(dense, rhs, n).expect("regular");
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }
}
