//! Epipolar geometry from matches with wrong ones among them: the 7-point
//! minimal solver inside RANSAC (Fischler & Bolles 1981), scored by MSAC
//! (Torr & Zisserman 2000), then the normalised 8-point estimate and its
//! Sampson refinement ([`estimate_fundamental`]) on the consensus.
//!
//! ## The 7-point solver (Hartley & Zisserman, section 11.1.2)
//!
//! ```text
//! A vec(F) = 0,  A: 7 x 9, one row [x'x, x'y, x', y'x, y'y, y', x, y, 1] per match
//! null(A) = span(F1, F2)                  (the last two right singular vectors)
//! F = F2 + l (F1 - F2),  det F = 0        a cubic in l: 1 or 3 real roots
//! ```
//!
//! The cubic's coefficients come from `det` at `l = 0, 1, -1, 2` (a cubic is
//! fixed by four values); its real roots by Cardano or the trigonometric
//! form, each polished by Newton. Solved in Hartley-normalised coordinates,
//! `F = T'^T F_n T`.
//!
//! ## The consensus
//!
//! ```text
//! r_i   = Sampson distance of match i to F, px    (first-order distance to x'^T F x = 0)
//! cost  = sum_i min(r_i^2, t^2)                   MSAC: inliers by residual, outliers by t^2
//! N     = log(1 - p) / log(1 - w^7)               samples for confidence p at inlier ratio w
//! ```
//!
//! The best sample's inliers (`|r_i| < t`) are refitted by the 8-point and
//! Sampson refinement; the inliers are taken again from the refitted `F`,
//! until they no longer change (three rounds at most).

use super::fundamental::{estimate_fundamental, sampson_cost, sampson_distance as sampson};
use super::linalg::svd;
use super::normalise::{apply_2d, hartley_2d};
use super::{check_matches, finite2, ProjectiveError, StereoPoints};
use nalgebra::{DMatrix, Matrix3, Vector2};
use rand::Rng;

/// Options of [`ransac_fundamental`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacSettings {
    /// A match is an inlier when its Sampson distance is under this, px.
    pub threshold_px: f64,
    /// The probability `p` that some sample held only inliers (it sets the
    /// sample count).
    pub confidence: f64,
    /// Most 7-point samples drawn.
    pub max_samples: usize,
    /// LM iterations of the Sampson refinement on the consensus.
    pub refine_iterations: usize,
}

impl Default for RansacSettings {
    /// 1 px, 99.9 %, 5,000 samples, 50 refinement iterations.
    fn default() -> Self {
        RansacSettings { threshold_px: 1.0, confidence: 0.999, max_samples: 5000, refine_iterations: 50 }
    }
}

/// A fundamental matrix fitted to the matches that agree on it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFundamental {
    /// `F` in pixels, rank 2, `|F| = 1`: `x'^T F x = 0` for the inliers.
    pub f: Matrix3<f64>,
    /// Per match: does it agree with `F` (Sampson distance under the
    /// threshold)?
    pub inliers: Vec<bool>,
    /// How many do.
    pub inlier_count: usize,
    /// The inliers' RMS Sampson distance to `F`, px (the epipolar residual).
    pub rms_px: f64,
    /// 7-point samples drawn.
    pub samples: usize,
}

/// The fundamental matrices (1 or 3) through seven matches, in pixels,
/// `|F| = 1`, each of rank 2.
///
/// # Errors
/// Not seven matches, non-finite coordinates, or a degenerate sample (the
/// 7 x 9 system's null space is not two-dimensional, or no root).
pub fn fundamental_7point(left: &[Vector2<f64>], right: &[Vector2<f64>]) -> Result<Vec<Matrix3<f64>>, ProjectiveError> {
    const WHAT: &str = "7-point fundamental matrix";
    check_matches(WHAT, left, right, 7, finite2, finite2)?;
    if left.len() != 7 {
        return Err(ProjectiveError::Degenerate { what: WHAT, why: "the minimal solver takes exactly seven matches" });
    }
    let t_left = hartley_2d(left)?;
    let t_right = hartley_2d(right)?;
    let nl: Vec<Vector2<f64>> = left.iter().map(|x| apply_2d(&t_left, x)).collect();
    let nr: Vec<Vector2<f64>> = right.iter().map(|x| apply_2d(&t_right, x)).collect();
    let sample: [usize; 7] = std::array::from_fn(|i| i);
    Ok(solve_7point(&nl, &nr, &sample)
        .ok_or(ProjectiveError::Degenerate { what: WHAT, why: "the seven matches do not fix a pencil of F" })?
        .into_iter()
        .map(|f_n| (t_right.transpose() * f_n * t_left).normalize())
        .collect())
}

/// RANSAC over 7-point samples, MSAC-scored, then the 8-point estimate and
/// Sampson refinement on the consensus (the module's doc). Samples draw
/// from `rng`.
///
/// # Errors
/// Fewer than 8 matches, unequal lengths, non-finite coordinates, a
/// threshold or confidence out of range, or fewer than 8 matches agreeing
/// on any `F` ([`ProjectiveError::Degenerate`]).
pub fn ransac_fundamental<R: Rng + ?Sized>(
    left: &[Vector2<f64>],
    right: &[Vector2<f64>],
    settings: &RansacSettings,
    rng: &mut R,
) -> Result<RobustFundamental, ProjectiveError> {
    const WHAT: &str = "RANSAC fundamental matrix";
    check_matches(WHAT, left, right, 8, finite2, finite2)?;
    if !(settings.threshold_px.is_finite() && settings.threshold_px > 0.0) {
        return Err(ProjectiveError::Degenerate { what: WHAT, why: "the inlier threshold must be finite and > 0 px" });
    }
    if !(settings.confidence > 0.0 && settings.confidence < 1.0) {
        return Err(ProjectiveError::Degenerate { what: WHAT, why: "the confidence must be in (0, 1)" });
    }
    let n = left.len();
    let t_left = hartley_2d(left)?;
    let t_right = hartley_2d(right)?;
    let nl: Vec<Vector2<f64>> = left.iter().map(|x| apply_2d(&t_left, x)).collect();
    let nr: Vec<Vector2<f64>> = right.iter().map(|x| apply_2d(&t_right, x)).collect();
    let t2 = settings.threshold_px * settings.threshold_px;

    let mut best: Option<(f64, usize, Matrix3<f64>)> = None;
    let mut needed = settings.max_samples;
    let mut samples = 0;
    while samples < needed.min(settings.max_samples) {
        samples += 1;
        let pick = rand::seq::index::sample(rng, n, 7);
        let sample: [usize; 7] = std::array::from_fn(|i| pick.index(i));
        let Some(candidates) = solve_7point(&nl, &nr, &sample) else { continue };
        for f_n in candidates {
            let f = (t_right.transpose() * f_n * t_left).normalize();
            let (cost, count) = msac(&f, left, right, t2);
            if best.as_ref().is_none_or(|(c, _, _)| cost < *c) {
                best = Some((cost, count, f));
                let w = count as f64 / n as f64;
                needed = samples_needed(w, settings.confidence).min(settings.max_samples);
            }
        }
    }
    let Some((_, count, mut f)) = best else {
        return Err(ProjectiveError::Degenerate { what: WHAT, why: "no sample of seven matches fixed an F" });
    };
    if count < 8 {
        return Err(ProjectiveError::Degenerate { what: WHAT, why: "fewer than 8 matches agree on any F" });
    }
    let all = StereoPoints { left: left.to_vec(), right: right.to_vec() };
    let mut inliers = inliers_of(&f, left, right, settings.threshold_px);
    for _ in 0..3 {
        let kept = all.select(&inliers);
        if kept.len() < 8 {
            break;
        }
        let Ok(refit) = estimate_fundamental(&kept.left, &kept.right, settings.refine_iterations) else { break };
        let again = inliers_of(&refit.f, left, right, settings.threshold_px);
        if again.iter().filter(|&&b| b).count() < 8 {
            break;
        }
        f = refit.f;
        let same = again == inliers;
        inliers = again;
        if same {
            break;
        }
    }
    let kept = all.select(&inliers);
    let inlier_count = kept.len();
    let rms_px = (sampson_cost(&f, &kept.left, &kept.right) / inlier_count as f64).sqrt();
    Ok(RobustFundamental { f, inliers, inlier_count, rms_px, samples })
}

/// `N = log(1 - p) / log(1 - w^7)`, at least 1.
fn samples_needed(w: f64, confidence: f64) -> usize {
    let all_in = w.powi(7);
    if all_in >= 1.0 {
        return 1;
    }
    if all_in <= 0.0 {
        return usize::MAX;
    }
    let n = (1.0 - confidence).ln() / (1.0 - all_in).ln();
    if n.is_finite() {
        n.ceil().max(1.0) as usize
    } else {
        usize::MAX
    }
}

/// The MSAC cost and the inlier count of `F`.
fn msac(f: &Matrix3<f64>, left: &[Vector2<f64>], right: &[Vector2<f64>], t2: f64) -> (f64, usize) {
    let (mut cost, mut count) = (0.0, 0);
    for (x, xp) in left.iter().zip(right) {
        let r2 = sampson(f, x, xp).map_or(f64::INFINITY, |r| r * r);
        if r2 < t2 {
            cost += r2;
            count += 1;
        } else {
            cost += t2;
        }
    }
    (cost, count)
}

fn inliers_of(f: &Matrix3<f64>, left: &[Vector2<f64>], right: &[Vector2<f64>], t: f64) -> Vec<bool> {
    left.iter().zip(right).map(|(x, xp)| sampson(f, x, xp).is_some_and(|r| r.abs() < t)).collect()
}

/// The 7-point solutions in normalised coordinates for the matches
/// `sample` of `left <-> right`; `None` for a degenerate sample.
fn solve_7point(left: &[Vector2<f64>], right: &[Vector2<f64>], sample: &[usize; 7]) -> Option<Vec<Matrix3<f64>>> {
    let mut a = DMatrix::zeros(7, 9);
    for (row, &i) in sample.iter().enumerate() {
        let (x, xp) = (left[i], right[i]);
        let v = [xp.x * x.x, xp.x * x.y, xp.x, xp.y * x.x, xp.y * x.y, xp.y, x.x, x.y, 1.0];
        for (j, value) in v.into_iter().enumerate() {
            a[(row, j)] = value;
        }
    }
    let (_, sigma, v) = svd(&a)?;
    // A rank under 7 (a sample on a line, repeated points, ...) leaves a
    // null space above two dimensions: no pencil.
    if !(sigma[6] > 1e-9 * sigma[0]) {
        return None;
    }
    let f1 = Matrix3::from_fn(|r, c| v[(3 * r + c, 7)]);
    let f2 = Matrix3::from_fn(|r, c| v[(3 * r + c, 8)]);
    let d = f1 - f2;
    let det = |l: f64| (f2 + d * l).determinant();
    // det(F2 + l D) = a l^3 + b l^2 + c l + e from four values.
    let (p0, p1, pm1, p2) = (det(0.0), det(1.0), det(-1.0), det(2.0));
    let e = p0;
    let b = 0.5 * (p1 + pm1) - e;
    let odd = 0.5 * (p1 - pm1); // a + c
    let a3 = (p2 - 4.0 * b - e - 2.0 * odd) / 6.0;
    let c = odd - a3;
    let scale = a3.abs().max(b.abs()).max(c.abs()).max(e.abs());
    if !(scale > 0.0) || !scale.is_finite() {
        return None;
    }
    let mut out: Vec<Matrix3<f64>> = real_cubic_roots(a3 / scale, b / scale, c / scale, e / scale)
        .into_iter()
        .map(|l| (f2 + d * l).normalize())
        .collect();
    // A vanishing cubic term puts a root at infinity: F = D itself.
    if a3.abs() < 1e-10 * scale {
        out.push(d.normalize());
    }
    (!out.is_empty()).then_some(out)
}

/// The real roots of `a x^3 + b x^2 + c x + d` (a quadratic or a line when
/// the leading terms vanish), each polished by two Newton steps.
fn real_cubic_roots(a: f64, b: f64, c: f64, d: f64) -> Vec<f64> {
    let lead = a.abs().max(b.abs()).max(c.abs()).max(d.abs());
    let mut roots = Vec::with_capacity(3);
    if a.abs() < 1e-10 * lead {
        if b.abs() < 1e-10 * lead {
            if c.abs() > 0.0 {
                roots.push(-d / c);
            }
        } else {
            let disc = c * c - 4.0 * b * d;
            if disc >= 0.0 {
                // The stable pair: q = -(c + sign(c) sqrt(disc)) / 2.
                let q = -0.5 * (c + c.signum() * disc.sqrt());
                if q != 0.0 {
                    roots.push(q / b);
                    roots.push(d / q);
                } else {
                    roots.push(0.0);
                }
            }
        }
    } else {
        let (bb, cc, dd) = (b / a, c / a, d / a);
        // x = t - bb/3: t^3 + p t + q = 0.
        let p = cc - bb * bb / 3.0;
        let q = 2.0 * bb * bb * bb / 27.0 - bb * cc / 3.0 + dd;
        let shift = -bb / 3.0;
        let disc = 0.25 * q * q + p * p * p / 27.0;
        if disc > 0.0 {
            let s = disc.sqrt();
            roots.push((-0.5 * q + s).cbrt() + (-0.5 * q - s).cbrt() + shift);
        } else if p == 0.0 {
            roots.push(shift);
        } else {
            let m = 2.0 * (-p / 3.0).sqrt();
            let theta = ((3.0 * q / (p * m)).clamp(-1.0, 1.0)).acos() / 3.0;
            for k in 0..3 {
                roots.push(m * (theta - 2.0 * std::f64::consts::PI * k as f64 / 3.0).cos() + shift);
            }
        }
    }
    for x in roots.iter_mut() {
        for _ in 0..2 {
            let f = ((a * *x + b) * *x + c) * *x + d;
            let df = (3.0 * a * *x + 2.0 * b) * *x + c;
            if df != 0.0 {
                let step = f / df;
                if step.is_finite() {
                    *x -= step;
                }
            }
        }
    }
    roots.retain(|x| x.is_finite());
    roots
}

#[cfg(test)]
mod tests {
    use super::super::tests::{scene, Scene};
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};

    /// `F` up to scale and sign.
    fn same_f(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let (a, b) = (a.normalize(), b.normalize());
        (a - b).norm().min((a + b).norm())
    }

    #[test]
    fn cubic_roots_match_their_factors() {
        // (x - 1)(x + 2)(x - 0.5): three real roots.
        let mut r = real_cubic_roots(1.0, 0.5, -2.5, 1.0);
        r.sort_by(f64::total_cmp);
        for (got, want) in r.iter().zip([-2.0, 0.5, 1.0]) {
            assert!((got - want).abs() < 1e-12, "{r:?}");
        }
        // (x - 3)(x^2 + 1): one.
        let r = real_cubic_roots(2.0, -6.0, 2.0, -6.0);
        assert!(r.len() == 1 && (r[0] - 3.0).abs() < 1e-12, "{r:?}");
        // A quadratic in disguise: 2 (x - 1)(x - 4).
        let mut r = real_cubic_roots(0.0, 2.0, -10.0, 8.0);
        r.sort_by(f64::total_cmp);
        assert!(r.len() == 2 && (r[0] - 1.0).abs() < 1e-12 && (r[1] - 4.0).abs() < 1e-12, "{r:?}");
    }

    /// Seven noise-free matches: one of the solutions is the true F, and
    /// every solution has rank 2 and holds all seven matches.
    #[test]
    fn seven_points_give_the_true_f_among_their_solutions() {
        let mut rng = StdRng::seed_from_u64(71);
        for _ in 0..20 {
            let Scene { lab, .. } = scene(&mut rng, 0.0);
            let (l, r) = (&lab.object.left[..7], &lab.object.right[..7]);
            let fs = fundamental_7point(l, r).unwrap();
            assert!(!fs.is_empty() && fs.len() <= 3);
            let closest = fs.iter().map(|f| same_f(f, &lab.true_f())).fold(f64::INFINITY, f64::min);
            assert!(closest < 1e-7, "{closest}");
            for f in &fs {
                let s = f.singular_values();
                assert!(s[2] < 1e-9 * s[0], "rank: {s}");
                for (x, xp) in l.iter().zip(r) {
                    assert!(sampson(f, x, xp).unwrap().abs() < 1e-7);
                }
            }
        }
        let scene = scene(&mut rng, 0.0);
        assert!(matches!(
            fundamental_7point(&scene.lab.object.left[..6], &scene.lab.object.right[..6]),
            Err(ProjectiveError::TooFewPoints { .. })
        ));
        // Seven points on one line in both images fix no pencil.
        let line: Vec<Vector2<f64>> = (0..7).map(|i| Vector2::new(10.0 * i as f64, 5.0 * i as f64)).collect();
        assert!(fundamental_7point(&line, &line).is_err());
    }

    /// 60 noisy matches (0.3 px) and 40 wrong ones anywhere in the image:
    /// RANSAC keeps the right ones, and its F holds the right matches as
    /// well as the true F does.
    #[test]
    fn ransac_recovers_f_among_40_percent_wrong_matches() {
        let mut rng = StdRng::seed_from_u64(72);
        let mut wrong_kept = 0;
        for trial in 0..10 {
            let mut p = super::super::tests::SceneParams::accuracy();
            p.object_points = 60;
            let Scene { lab, .. } = super::super::tests::scene_with(&mut rng, 0.3, &p);
            let truth = lab.true_f();
            let (mut left, mut right) = (lab.object.left.clone(), lab.object.right.clone());
            for _ in 0..40 {
                left.push(Vector2::new(rng.random_range(0.0..512.0), rng.random_range(0.0..512.0)));
                right.push(Vector2::new(rng.random_range(0.0..512.0), rng.random_range(0.0..512.0)));
            }
            let fit = ransac_fundamental(&left, &right, &RansacSettings::default(), &mut rng).unwrap();
            let right_found = fit.inliers[..60].iter().filter(|&&b| b).count();
            wrong_kept += fit.inliers[60..].iter().filter(|&&b| b).count();
            // 1 px is 3.3 sigma of a 0.3 px match's Sampson distance: a miss
            // is rare.
            assert!(right_found >= 57, "trial {trial}: {right_found} of 60 right matches kept");
            assert!(fit.rms_px < 0.5, "{}", fit.rms_px);
            // The true F's own inliers agree with the fit's F.
            let on_truth = inliers_of(&truth, &left[..60], &right[..60], 1.0).iter().filter(|&&b| b).count();
            let on_fit = inliers_of(&fit.f, &left[..60], &right[..60], 1.0).iter().filter(|&&b| b).count();
            assert!(on_fit + 2 >= on_truth, "{on_fit} vs {on_truth}");
        }
        // A wrong match lands within 1 px of its epipolar line by chance
        // (about 2 px of a 500 px image: 0.4 %, 1.6 of 400 on average).
        assert!(wrong_kept <= 8, "{wrong_kept} wrong matches kept over 10 trials");
    }

    #[test]
    fn ransac_refuses_what_it_cannot_fit() {
        let mut rng = StdRng::seed_from_u64(73);
        let noise: Vec<Vector2<f64>> =
            (0..8).map(|_| Vector2::new(rng.random_range(0.0..500.0), rng.random_range(0.0..500.0))).collect();
        assert!(matches!(
            ransac_fundamental(&noise[..7], &noise[..7], &RansacSettings::default(), &mut rng),
            Err(ProjectiveError::TooFewPoints { .. })
        ));
        let bad = RansacSettings { threshold_px: f64::NAN, ..Default::default() };
        assert!(ransac_fundamental(&noise, &noise, &bad, &mut rng).is_err());
        let mut nan = noise.clone();
        nan[3].x = f64::NAN;
        assert!(matches!(
            ransac_fundamental(&nan, &noise, &RansacSettings::default(), &mut rng),
            Err(ProjectiveError::NonFinite { index: 3, .. })
        ));
    }
}
