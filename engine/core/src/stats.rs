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

/// `ln C(n, k)`, exact enough for every `n` vgrasp counts (sums of logs).
fn ln_choose(n: u64, k: u64) -> f64 {
    if k > n {
        return f64::NEG_INFINITY;
    }
    let k = k.min(n - k);
    (0..k).map(|i| ((n - i) as f64).ln() - ((i + 1) as f64).ln()).sum()
}

/// `P(X <= i)` for `i = 0..=upto` and `X ~ Binomial(n, p)`: the terms
/// `C(n, i) p^i (1 - p)^(n - i)` summed in log space, in one pass.
fn binomial_cdf_table(upto: u64, n: u64, p: f64) -> Vec<f64> {
    let upto = upto.min(n);
    if p <= 0.0 || p >= 1.0 {
        // All the mass at 0 (p = 0) or at n (p = 1).
        return (0..=upto).map(|i| if p <= 0.0 || i == n { 1.0 } else { 0.0 }).collect();
    }
    let (lp, lq) = (p.ln(), (-p).ln_1p());
    let (mut ln_c, mut total) = (0.0, 0.0); // ln C(n, 0)
    (0..=upto)
        .map(|i| {
            if i > 0 {
                ln_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
            }
            total += (ln_c + i as f64 * lp + (n - i) as f64 * lq).exp();
            if i == n {
                1.0
            } else {
                total.min(1.0)
            }
        })
        .collect()
}

/// `P(X <= k)` for `X ~ Binomial(n, p)`, summed in log space.
pub fn binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    if k >= n {
        return 1.0;
    }
    binomial_cdf_table(k, n, p)[k as usize]
}

/// The `p` in `[0, 1]` where the decreasing function `f` crosses `target`.
fn bisect(f: impl Fn(f64) -> f64, target: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// A success rate with its confidence bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateBounds {
    /// Successes counted.
    pub successes: u64,
    /// Trials counted.
    pub trials: u64,
    /// `successes / trials`.
    pub rate: f64,
    /// One-sided lower bound: the true rate is at least this, at the
    /// confidence asked (Clopper-Pearson, exact).
    pub lower: f64,
    /// One-sided upper bound: the true rate is at most this.
    pub upper: f64,
    /// The confidence of each one-sided bound (`0.95`: 95 %).
    pub confidence: f64,
}

/// Exact (Clopper-Pearson) one-sided bounds on a binomial rate from `k`
/// successes in `n` trials: `lower` solves `P(X >= k | p) = 1 - c` and
/// `upper` solves `P(X <= k | p) = 1 - c`; with no failure `lower =
/// (1 - c)^(1/n)` (30 of 30 at 95 %: the failure rate is below 9.5 %).
/// Each bound holds with probability at least `c`; the pair is the
/// two-sided interval at `2c - 1`.
pub fn rate_bounds(k: u64, n: u64, confidence: f64) -> Option<RateBounds> {
    if n == 0 || k > n || !(confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    let alpha = 1.0 - confidence;
    let lower = if k == 0 { 0.0 } else { 1.0 - bisect(|q| binomial_cdf(n - k, n, q), alpha) };
    let upper = if k == n { 1.0 } else { bisect(|p| binomial_cdf(k, n, p), alpha) };
    Some(RateBounds { successes: k, trials: n, rate: k as f64 / n as f64, lower, upper, confidence })
}

/// The Wilson score interval for a rate, two-sided at the normal quantile
/// `z` (1.96 for 95 %): `(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`.
pub fn wilson_interval(k: u64, n: u64, z: f64) -> Option<(f64, f64)> {
    if n == 0 || k > n {
        return None;
    }
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let centre = p + z * z / (2.0 * nf);
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt();
    let d = 1.0 + z * z / nf;
    Some((((centre - half) / d).max(0.0), ((centre + half) / d).min(1.0)))
}

/// Trials needed before a rate of `target` can be shown at `confidence`
/// with no failure at all: the least `n` with `target^n <= 1 - c` (59 for
/// 95 % at 95 %).
pub fn trials_to_show_rate(target: f64, confidence: f64) -> Option<u64> {
    if !(target > 0.0 && target < 1.0 && confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    Some(((1.0 - confidence).ln() / target.ln()).ceil().max(1.0) as u64)
}

/// Distribution-free bounds on the `q` quantile from the sorted sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantileBounds {
    /// The type-7 point estimate ([`sorted_quantile`]).
    pub estimate: f64,
    /// The quantile is at least this, at the confidence (an order
    /// statistic `x_(l)`), or `None` when `n` is too small.
    pub lower: Option<f64>,
    /// The quantile is at most this (an order statistic `x_(u)`), or
    /// `None` when `n` is too small ([`samples_to_bound_quantile`]).
    pub upper: Option<f64>,
}

/// One-sided order-statistic bounds on the `q` quantile `xi` of a
/// continuous distribution from `n` sorted samples: with `B ~ Binomial(n,
/// q)`, `P(x_(u) >= xi) = P(B <= u - 1)` and `P(x_(l) <= xi) = P(B >= l)`
/// (1-based order statistics). `upper` is the smallest `x_(u)` with
/// `P(B <= u - 1) >= c`, `lower` the largest `x_(l)` with `P(B >= l) >= c`.
pub fn quantile_bounds(sorted: &[f64], q: f64, confidence: f64) -> Option<QuantileBounds> {
    let n = sorted.len() as u64;
    if n == 0 || !(0.0..=1.0).contains(&q) || !(confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    // cdf[i] = P(B <= i), in one pass rather than one sum per candidate.
    let cdf = binomial_cdf_table(n, n, q);
    let upper = (1..=n).find(|&u| cdf[(u - 1) as usize] >= confidence).map(|u| sorted[(u - 1) as usize]);
    // P(B >= l) = 1 - P(B <= l - 1), decreasing in l.
    let lower = (1..=n).rev().find(|&l| 1.0 - cdf[(l - 1) as usize] >= confidence).map(|l| sorted[(l - 1) as usize]);
    Some(QuantileBounds { estimate: sorted_quantile(sorted, q), lower, upper })
}

/// The fewest samples whose maximum bounds the `q` quantile from above at
/// `confidence`: the least `n` with `1 - q^n >= c` (59 for p95 at 95 %).
pub fn samples_to_bound_quantile(q: f64, confidence: f64) -> Option<u64> {
    trials_to_show_rate(q, confidence)
}

/// The upper-tail probability of the standard normal, `P(Z >= z)`.
fn normal_sf(z: f64) -> f64 {
    0.5 * erfc(z / std::f64::consts::SQRT_2)
}

/// `erfc` by the continued-fraction-free rational approximation of W. J.
/// Cody's form as given in Numerical Recipes (`erfcc`, fractional error
/// below 1.2e-7 everywhere).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// A one-sided two-sample test: whether `after` tends to be larger than
/// `before`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftTest {
    /// `P(after > before) + P(after = before) / 2` over all pairs: 0.5 when
    /// the two do not differ (the common-language effect size).
    pub effect: f64,
    /// The one-sided p-value of "after is stochastically larger".
    pub p_value: f64,
}

/// The Mann-Whitney U test, one-sided (`after` larger), with the normal
/// approximation, tie correction and continuity correction: `U` counts
/// the pairs with `after > before` (ties a half), `E[U] = n m / 2`,
/// `Var U = n m / 12 ((n + m + 1) - sum(t^3 - t) / ((n + m)(n + m - 1)))`.
/// NaNs are dropped; `None` with fewer than two samples on a side.
pub fn mann_whitney_greater(before: &[f64], after: &[f64]) -> Option<ShiftTest> {
    let b: Vec<f64> = before.iter().copied().filter(|x| !x.is_nan()).collect();
    let a: Vec<f64> = after.iter().copied().filter(|x| !x.is_nan()).collect();
    let (n, m) = (a.len() as f64, b.len() as f64);
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    // Ranks of the pooled sample (mid-ranks for ties).
    let mut pooled: Vec<(f64, bool)> = a.iter().map(|&x| (x, true)).chain(b.iter().map(|&x| (x, false))).collect();
    pooled.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (mut rank_sum_a, mut ties, mut i) = (0.0, 0.0, 0usize);
    while i < pooled.len() {
        let mut j = i;
        while j + 1 < pooled.len() && pooled[j + 1].0 == pooled[i].0 {
            j += 1;
        }
        let mid = (i + j) as f64 / 2.0 + 1.0;
        let t = (j - i + 1) as f64;
        ties += t * t * t - t;
        rank_sum_a += mid * pooled[i..=j].iter().filter(|p| p.1).count() as f64;
        i = j + 1;
    }
    let u = rank_sum_a - n * (n + 1.0) / 2.0;
    let total = n + m;
    let var = n * m / 12.0 * ((total + 1.0) - ties / (total * (total - 1.0)));
    let p_value = if var <= 0.0 { 1.0 } else { normal_sf((u - n * m / 2.0 - 0.5) / var.sqrt()) };
    Some(ShiftTest { effect: u / (n * m), p_value: p_value.clamp(0.0, 1.0) })
}

/// Fisher's exact test, one-sided: the p-value of "the rate fell" from
/// `k0` of `n0` (before) to `k1` of `n1` (after): the hypergeometric
/// probability of `k1` or fewer successes after, given the margins.
pub fn fisher_rate_fell(k0: u64, n0: u64, k1: u64, n1: u64) -> Option<f64> {
    if k0 > n0 || k1 > n1 || n0 == 0 || n1 == 0 {
        return None;
    }
    let (total, successes) = (n0 + n1, k0 + k1);
    let ln_denominator = ln_choose(total, n1);
    let lo = successes.saturating_sub(n0);
    let p: f64 = (lo..=k1.min(successes))
        .map(|x| (ln_choose(successes, x) + ln_choose(total - successes, n1 - x) - ln_denominator).exp())
        .sum();
    Some(p.min(1.0))
}

/// What a sequential test says after the data so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SprtDecision {
    /// Neither boundary crossed: more trials.
    Continue,
    /// The data favour `H0` (no change) at the test's error rates.
    NoChange,
    /// The data favour `H1` (the bad event's rate went up).
    Worse,
}

/// Wald's sequential probability ratio test for a Bernoulli rate: `H0`
/// the bad event (a failure, a figure above the baseline's median) has
/// probability `p0`, `H1` it has `p1 > p0`. After `n` trials with `k` bad,
///
/// ```text
/// L = k ln(p1 / p0) + (n - k) ln((1 - p1) / (1 - p0))
/// L >= ln((1 - beta) / alpha)  ->  Worse       (false alarm <= alpha, about)
/// L <= ln(beta / (1 - alpha))  ->  NoChange    (miss <= beta, about)
/// ```
///
/// (Wald 1945; the bounds hold up to the overshoot of the last batch, which
/// makes the test slightly conservative when it is looked at every few
/// trials.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BernoulliSprt {
    /// Probability of the bad event under `H0`.
    pub p0: f64,
    /// ... under `H1`.
    pub p1: f64,
    /// Largest false-alarm rate (deciding `Worse` under `H0`).
    pub alpha: f64,
    /// Largest miss rate (deciding `NoChange` under `H1`).
    pub beta: f64,
}

impl BernoulliSprt {
    /// A test, or `None` unless `0 < p0 < p1 < 1` and `alpha`, `beta` are
    /// in `(0, 0.5)`.
    pub fn new(p0: f64, p1: f64, alpha: f64, beta: f64) -> Option<Self> {
        let ok = 0.0 < p0 && p0 < p1 && p1 < 1.0 && (0.0..0.5).contains(&alpha) && alpha > 0.0;
        (ok && beta > 0.0 && beta < 0.5).then_some(BernoulliSprt { p0, p1, alpha, beta })
    }

    /// The log-likelihood ratio of `k` bad events in `n` trials.
    pub fn log_ratio(&self, k: u64, n: u64) -> f64 {
        let (k, bad_free) = (k as f64, n.saturating_sub(k) as f64);
        k * (self.p1 / self.p0).ln() + bad_free * ((1.0 - self.p1) / (1.0 - self.p0)).ln()
    }

    /// The decision after `k` bad events in `n` trials.
    pub fn decide(&self, k: u64, n: u64) -> SprtDecision {
        let l = self.log_ratio(k, n);
        if l >= ((1.0 - self.beta) / self.alpha).ln() {
            SprtDecision::Worse
        } else if l <= (self.beta / (1.0 - self.alpha)).ln() {
            SprtDecision::NoChange
        } else {
            SprtDecision::Continue
        }
    }
}

#[cfg(test)]
mod tests {
    /// Wald's SPRT on simulated Bernoulli trials: under H0 it decides
    /// "worse" at most about alpha of the time, under H1 it finds it at
    /// least about 1 - beta of the time, and on average it stops well
    /// before a fixed-size test of the same errors would.
    #[test]
    fn sprt_keeps_its_error_rates_and_stops_early() {
        use rand::{Rng, SeedableRng};
        let t = BernoulliSprt::new(0.1, 0.25, 0.05, 0.2).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let run = |p: f64, rng: &mut rand::rngs::StdRng| {
            let (mut k, mut n) = (0u64, 0u64);
            loop {
                // Looked at every 5 trials, as a sweep's batches do.
                for _ in 0..5 {
                    k += u64::from(rng.random::<f64>() < p);
                    n += 1;
                }
                match t.decide(k, n) {
                    SprtDecision::Continue if n < 2000 => {}
                    d => return (d, n),
                }
            }
        };
        let sims = 2000;
        let (mut alarms, mut n0) = (0, 0);
        for _ in 0..sims {
            let (d, n) = run(0.1, &mut rng);
            alarms += usize::from(d == SprtDecision::Worse);
            n0 += n;
        }
        let (mut found, mut n1) = (0, 0);
        for _ in 0..sims {
            let (d, n) = run(0.25, &mut rng);
            found += usize::from(d == SprtDecision::Worse);
            n1 += n;
        }
        let (fa, power) = (alarms as f64 / sims as f64, found as f64 / sims as f64);
        // Wald: alpha' <= alpha / (1 - beta) = 0.0625, 1 - beta' >= 0.8 less
        // the sampling error of 2000 simulations (about 0.01).
        assert!(fa <= 0.07, "false alarms {fa}");
        assert!(power >= 0.78, "power {power}");
        // The fixed-size exact test with the same errors: the fewest n whose
        // one-sided binomial test of 0.1 at 5 % has 80 % power at 0.25
        // (40 trials, reject at 8 or more bad); the SPRT, looked at every 5
        // trials, stops sooner on average either way (about 25 and 31).
        let fixed = (5..200u64)
            .find(|&n| {
                // The least critical count c with P(B >= c | 0.1) <= 5 %.
                let c = (1..=n).find(|&c| 1.0 - binomial_cdf(c - 1, n, 0.1) <= 0.05);
                c.is_some_and(|c| 1.0 - binomial_cdf(c - 1, n, 0.25) >= 0.8)
            })
            .unwrap();
        assert_eq!(fixed, 40);
        let (asn0, asn1) = (n0 as f64 / sims as f64, n1 as f64 / sims as f64);
        assert!(asn0 < fixed as f64 && asn1 < fixed as f64, "average trials {asn0} {asn1}");
        assert!(BernoulliSprt::new(0.3, 0.2, 0.05, 0.2).is_none());
    }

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

    #[test]
    fn binomial_cdf_matches_closed_forms() {
        // P(X <= 0) = (1 - p)^n; P(X <= n - 1) = 1 - p^n.
        assert!((binomial_cdf(0, 10, 0.3) - 0.7f64.powi(10)).abs() < 1e-14);
        assert!((binomial_cdf(9, 10, 0.3) - (1.0 - 0.3f64.powi(10))).abs() < 1e-14);
        // R: pbinom(3, 10, 0.5) = 0.171875
        assert!((binomial_cdf(3, 10, 0.5) - 0.171875).abs() < 1e-12);
        // A large n stays finite: scipy binom.cdf(480, 1000, 0.5) = 0.108724
        assert!((binomial_cdf(480, 1000, 0.5) - 0.108724).abs() < 1e-5);
    }

    #[test]
    fn rate_bounds_match_exact_tables() {
        // 30 of 30 at 95 %: the failure rate is below 1 - 0.05^(1/30) = 9.50 %.
        let b = rate_bounds(30, 30, 0.95).unwrap();
        assert!((1.0 - b.lower - 0.0950).abs() < 1e-4, "{b:?}");
        assert_eq!(b.upper, 1.0);
        // scipy beta.ppf(0.05, 7, 14) = 0.17731 and beta.ppf(0.95, 8, 13) =
        // 0.55803: the one-sided 95 % Clopper-Pearson bounds of 7 of 20.
        let b = rate_bounds(7, 20, 0.95).unwrap();
        assert!((b.lower - 0.17731).abs() < 1e-4 && (b.upper - 0.55803).abs() < 1e-4, "{b:?}");
        // 0 of n: upper = 1 - 0.05^(1/n).
        let b = rate_bounds(0, 59, 0.95).unwrap();
        assert!((b.upper - (1.0 - 0.05f64.powf(1.0 / 59.0))).abs() < 1e-9 && b.lower == 0.0);
        assert!(rate_bounds(3, 2, 0.95).is_none() && rate_bounds(0, 0, 0.95).is_none());
        // Wilson, 7 of 20 at z = 1.96: (0.1812, 0.5671).
        let (lo, hi) = wilson_interval(7, 20, 1.96).unwrap();
        assert!((lo - 0.1812).abs() < 1e-4 && (hi - 0.5671).abs() < 1e-4, "{lo} {hi}");
        assert_eq!(trials_to_show_rate(0.95, 0.95), Some(59));
        assert_eq!(trials_to_show_rate(0.99, 0.95), Some(299));
    }

    #[test]
    fn quantile_bounds_hold_at_their_confidence() {
        // p95 from 30 samples cannot be bounded above at 95 %; from 59 the
        // maximum does it.
        let thirty: Vec<f64> = (0..30).map(f64::from).collect();
        assert!(quantile_bounds(&thirty, 0.95, 0.95).unwrap().upper.is_none());
        let sixty: Vec<f64> = (0..59).map(f64::from).collect();
        assert_eq!(quantile_bounds(&sixty, 0.95, 0.95).unwrap().upper, Some(58.0));
        assert_eq!(samples_to_bound_quantile(0.95, 0.95), Some(59));
        // The median of 100: the upper bound is x_(59) (scipy binom: P(B <= 58) >= 0.95 first at 58).
        let hundred: Vec<f64> = (1..=100).map(f64::from).collect();
        let b = quantile_bounds(&hundred, 0.5, 0.95).unwrap();
        assert_eq!(b.upper, Some(59.0));
        assert_eq!(b.lower, Some(42.0));
        // Coverage by simulation: uniform samples, true p90 = 0.9.
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (mut above, mut below, rounds) = (0, 0, 2000);
        for _ in 0..rounds {
            let mut v: Vec<f64> = (0..80).map(|_| rng.random::<f64>()).collect();
            v.sort_by(f64::total_cmp);
            let b = quantile_bounds(&v, 0.9, 0.95).unwrap();
            above += usize::from(b.upper.unwrap() >= 0.9);
            below += usize::from(b.lower.unwrap() <= 0.9);
        }
        // Each holds in at least 95 % of rounds (order statistics are
        // conservative; 2000 rounds leave about 0.5 % of noise).
        assert!(above as f64 / rounds as f64 > 0.94 && below as f64 / rounds as f64 > 0.94, "{above} {below}");
    }

    #[test]
    fn two_sample_tests_match_r_and_keep_their_false_alarm_rate() {
        // scipy mannwhitneyu([2.1, 3.4, 4.4, 5.0, 6.2], [1.0, 1.5, 2.0, 2.2, 3.0],
        //   alternative='greater', method='asymptotic'): U = 23, p = 0.018357
        let t = mann_whitney_greater(&[1.0, 1.5, 2.0, 2.2, 3.0], &[2.1, 3.4, 4.4, 5.0, 6.2]).unwrap();
        assert!((t.p_value - 0.018357).abs() < 1e-5, "{t:?}");
        assert!((t.effect - 23.0 / 25.0).abs() < 1e-12);
        // scipy fisher_exact([[18, 2], [11, 9]], alternative='greater')
        // (before 18 of 20, after 11 of 20): p = 0.015475
        let p = fisher_rate_fell(18, 20, 11, 20).unwrap();
        assert!((p - 0.015475).abs() < 1e-5, "{p}");
        assert!(fisher_rate_fell(20, 20, 20, 20).unwrap() > 0.99);
        // Same distribution: flagged at 5 % in about 5 % of comparisons.
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let rounds = 1000;
        let flagged = (0..rounds)
            .filter(|_| {
                let a: Vec<f64> = (0..30).map(|_| rng.random::<f64>().powi(2)).collect();
                let b: Vec<f64> = (0..30).map(|_| rng.random::<f64>().powi(2)).collect();
                mann_whitney_greater(&a, &b).unwrap().p_value < 0.05
            })
            .count();
        assert!((25..=80).contains(&flagged), "{flagged} of {rounds}");
    }
}
