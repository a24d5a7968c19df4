//! Order statistics of samples: the one place vgrasp computes medians and
//! quantiles (scripts' `trials`, `vgrasp sweep`, `vgrasp reproduce`, the
//! pose and transfer studies).

/// The `q` quantile (`0..=1`, clamped) of `xs` by linear interpolation
/// between order statistics (Hyndman and Fan's type 7, the default of R and
/// NumPy): with the `n` finite-or-infinite samples sorted as `x_(0) <= ... <=
/// x_(n-1)` and `h = q (n - 1)`,
///
/// `Q(q) = x_(floor h) + (h - floor h) (x_(ceil h) - x_(floor h))`.
///
/// NaNs are dropped; NaN if nothing is left.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    sorted_quantile(&v, q)
}

/// [`quantile`] of samples already sorted ascending, without NaN.
pub fn sorted_quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The median: [`quantile`] at 0.5 (the mean of the two middle samples
/// when `n` is even).
pub fn median(xs: &[f64]) -> f64 {
    quantile(xs, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_the_type_7_definition() {
        let xs = [4.0, 1.0, 3.0, 2.0, f64::NAN];
        assert_eq!(quantile(&xs, 0.0), 1.0);
        assert_eq!(quantile(&xs, 1.0), 4.0);
        assert_eq!(quantile(&xs, 0.5), 2.5);
        // R: quantile(c(1, 2, 3, 4), 0.9) = 3.7
        assert!((quantile(&xs, 0.9) - 3.7).abs() < 1e-12);
        assert_eq!(median(&[5.0, 1.0, 3.0]), 3.0);
        assert!(quantile(&[], 0.5).is_nan());
        assert!(median(&[f64::NAN]).is_nan());
        // NumPy: np.percentile(range(11), 95) = 9.5
        let ten: Vec<f64> = (0..=10).map(f64::from).collect();
        assert!((quantile(&ten, 0.95) - 9.5).abs() < 1e-12);
    }
}
