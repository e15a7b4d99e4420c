//! Medians and quantiles of measured series.

/// Median of the finite values (a figure a run did not report is NaN); NaN if there are
/// none (printed as JSON `null`).
pub fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// The `q` quantile (0..=1) of the finite values, interpolated linearly between the two
/// nearest order statistics (the median of an even count is the mean of the middle two);
/// NaN if there are none.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let at = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (at - lo as f64)
}
