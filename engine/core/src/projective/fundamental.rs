//! Epipolar geometry of an uncalibrated pair (paper section "Projective
//! reconstruction with a camera pair", Luong & Faugeras 1996, Hartley 1994).
//!
//! * Normalised 8-point: `x'^T F x = 0` for every match, one row
//!   `[x'x, x'y, x', y'x, y'y, y', x, y, 1] . vec(F) = 0` each, solved in
//!   Hartley-normalised coordinates (`F = T'^T F_n T`), `|vec F_n| = 1`.
//! * Rank 2: `F <- F (I - v3 v3^T)`, `v3` the eigenvector of `F^T F` with the
//!   smallest eigenvalue: the closest rank-2 matrix in Frobenius norm (it
//!   removes `sigma3 u3 v3^T` from the SVD).
//! * Refinement: Levenberg-Marquardt on the Sampson distances (in pixels)
//!   `r_i = x'^T F x / sqrt((F x)_1^2 + (F x)_2^2 + (F^T x')_1^2 + (F^T x')_2^2)`
//!   over the minimal parametrisation `F_n = U diag(1, s, 0) V^T`
//!   (`U, V` rotations updated by `exp([w]x)`, 7 dof).
//! * Canonical pair: `P = [I | 0]`, `P' = [[e']x F | e']`, `F^T e' = 0`.

use super::linalg::{levenberg_marquardt, svd, unique_null_space};
use super::normalise::{apply_2d, hartley_2d};
use super::{check_matches, finite2, ProjectiveCamera, ProjectiveError};
use crate::se3::skew;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Rotation3, Vector2, Vector3};

/// A fundamental matrix with the normalisations it was estimated in.
#[derive(Debug, Clone, PartialEq)]
pub struct FundamentalEstimate {
    /// `F` in pixels, rank 2, `|F| = 1`: `x'^T F x = 0`.
    pub f: Matrix3<f64>,
    /// `F_n` in Hartley-normalised coordinates: `F = T_right^T F_n T_left`.
    pub f_normalised: Matrix3<f64>,
    /// Hartley normalisation `T` of the left image (pixels to normalised coordinates).
    pub t_left: Matrix3<f64>,
    /// Hartley normalisation `T'` of the right image.
    pub t_right: Matrix3<f64>,
    /// Sum of squared Sampson distances (px^2) of the linear estimate.
    pub sampson_linear: f64,
    /// The same after refinement (equal to `sampson_linear` if not refined).
    pub sampson_refined: f64,
}

/// Sum of squared Sampson distances `sum_i r_i^2` (pixels^2) of `F` on the
/// matches (first-order geometric distance to the epipolar constraint).
pub fn sampson_cost(f: &Matrix3<f64>, left: &[Vector2<f64>], right: &[Vector2<f64>]) -> f64 {
    sampson_residuals(f, left, right).map_or(f64::INFINITY, |r| r.norm_squared())
}

fn sampson_residuals(f: &Matrix3<f64>, left: &[Vector2<f64>], right: &[Vector2<f64>]) -> Option<DVector<f64>> {
    let mut r = DVector::zeros(left.len());
    for (i, (x, xp)) in left.iter().zip(right).enumerate() {
        r[i] = sampson_distance(f, x, xp)?;
    }
    Some(r)
}

/// One match's signed Sampson distance to `F`, px; `None` at the epipoles
/// (both epipolar lines degenerate).
pub(crate) fn sampson_distance(f: &Matrix3<f64>, x: &Vector2<f64>, xp: &Vector2<f64>) -> Option<f64> {
    let (x, xp) = (x.push(1.0), xp.push(1.0));
    let fx = f * x;
    let ftxp = f.transpose() * xp;
    let d = (fx.x * fx.x + fx.y * fx.y + ftxp.x * ftxp.x + ftxp.y * ftxp.y).sqrt();
    (d > 0.0).then(|| xp.dot(&fx) / d)
}

/// Normalised 8-point estimate with rank-2 enforcement, in pixels,
/// `|F| = 1`. See [`estimate_fundamental`] for the errors.
pub fn fundamental_8point(left: &[Vector2<f64>], right: &[Vector2<f64>]) -> Result<Matrix3<f64>, ProjectiveError> {
    estimate_fundamental(left, right, 0).map(|e| e.f)
}

/// The full estimate: normalised 8-point, rank 2, then `max_iterations` of
/// Sampson refinement (0 for none).
///
/// # Errors
/// * fewer than 8 matches, unequal lengths, non-finite coordinates;
/// * [`ProjectiveError::NotUnique`] when the 8-point null space has dimension
///   above 1. This happens noise-free when all 3-D points are coplanar (or the
///   cameras share a centre): the images are then related by a homography
///   `x' ~ H x`, and every `F = [v]x H` satisfies `x'^T F x = x'.(v x x') = 0`,
///   a 3-dimensional family; F is not determined by the points.
pub fn estimate_fundamental(
    left: &[Vector2<f64>],
    right: &[Vector2<f64>],
    max_iterations: usize,
) -> Result<FundamentalEstimate, ProjectiveError> {
    const WHAT: &str = "fundamental matrix";
    check_matches(WHAT, left, right, 8, finite2, finite2)?;
    let t_left = hartley_2d(left)?;
    let t_right = hartley_2d(right)?;
    let mut a = DMatrix::zeros(left.len(), 9);
    for (i, (x, xp)) in left.iter().zip(right).enumerate() {
        let (x, xp) = (apply_2d(&t_left, x), apply_2d(&t_right, xp));
        let row = [xp.x * x.x, xp.x * x.y, xp.x, xp.y * x.x, xp.y * x.y, xp.y, x.x, x.y, 1.0];
        for (j, v) in row.into_iter().enumerate() {
            a[(i, j)] = v;
        }
    }
    let ns = unique_null_space(
        &a,
        WHAT,
        "the matches fit a plane homography (coplanar 3-D points or a pure rotation): F = [v]x H for any v",
    )?;
    let f_lin = Matrix3::from_row_slice(ns.vector.as_slice());
    let f_n = enforce_rank2(&f_lin).normalize();
    let denorm = |f_n: &Matrix3<f64>| (t_right.transpose() * f_n * t_left).normalize();
    let f_pix = denorm(&f_n);
    let sampson_linear = sampson_cost(&f_pix, left, right);
    let mut estimate = FundamentalEstimate {
        f: f_pix,
        f_normalised: f_n,
        t_left,
        t_right,
        sampson_linear,
        sampson_refined: sampson_linear,
    };
    if max_iterations > 0 {
        let (f_n, cost) = refine(&f_n, &t_left, &t_right, left, right, max_iterations)?;
        if cost < sampson_linear {
            estimate.f_normalised = f_n;
            estimate.f = denorm(&f_n);
            estimate.sampson_refined = cost;
        }
    }
    Ok(estimate)
}

/// The outcome of [`refine_fundamental_sampson`]: costs in pixels^2.
#[derive(Debug, Clone, PartialEq)]
pub struct SampsonRefinement {
    /// The refined pixel `F`, rank 2, `|F| = 1`.
    pub f: Matrix3<f64>,
    /// Sum of squared Sampson distances (px^2) of the input `F` made rank 2.
    pub initial_cost: f64,
    /// The same for the refined `F`.
    pub final_cost: f64,
}

/// Sampson refinement of a pixel `F` (rank 2 is enforced first).
pub fn refine_fundamental_sampson(
    f: &Matrix3<f64>,
    left: &[Vector2<f64>],
    right: &[Vector2<f64>],
    max_iterations: usize,
) -> Result<SampsonRefinement, ProjectiveError> {
    check_matches("Sampson refinement", left, right, 8, finite2, finite2)?;
    let t_left = hartley_2d(left)?;
    let t_right = hartley_2d(right)?;
    let (tl_inv, tr_inv) = (t_left.try_inverse().expect("similarity"), t_right.try_inverse().expect("similarity"));
    let f_n = enforce_rank2(&(tr_inv.transpose() * f * tl_inv)).normalize();
    let initial_cost = sampson_cost(&(t_right.transpose() * f_n * t_left), left, right);
    let (f_n, final_cost) = refine(&f_n, &t_left, &t_right, left, right, max_iterations)?;
    Ok(SampsonRefinement { f: (t_right.transpose() * f_n * t_left).normalize(), initial_cost, final_cost })
}

/// `F (I - v3 v3^T)`: the closest rank-2 matrix.
/// The nearest rank-2 matrix in the Frobenius norm: `U diag(s1, s2, 0) V^T`.
fn enforce_rank2(f: &Matrix3<f64>) -> Matrix3<f64> {
    match svd3(f) {
        Some((u, s, v)) => u * Matrix3::from_diagonal(&Vector3::new(s[0], s[1], 0.0)) * v.transpose(),
        None => *f,
    }
}

/// `F = U diag(s) V^T` (faer's SVD), singular values descending; `None` for
/// a non-finite `F`.
fn svd3(f: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    let (u, s, v) = svd(&DMatrix::from_column_slice(3, 3, f.as_slice()))?;
    Some((
        Matrix3::from_column_slice(u.as_slice()),
        Vector3::from_column_slice(s.as_slice()),
        Matrix3::from_column_slice(v.as_slice()),
    ))
}

/// The state of the minimal parametrisation `F = U diag(1, s, 0) V^T`.
#[derive(Clone)]
struct Rank2 {
    u: Matrix3<f64>,
    v: Matrix3<f64>,
    s: f64,
}

impl Rank2 {
    /// From a rank-2 `F`, by its SVD (the third columns made right-handed:
    /// the third singular value is zero, so they are free).
    fn new(f: &Matrix3<f64>) -> Option<Rank2> {
        let (u, s, v) = svd3(f)?;
        let (s1, s2) = (s[0], s[1]);
        if !(s2 > 1e-300 && s1 > 0.0) {
            return None;
        }
        let (v1, v2) = (v.column(0).into_owned(), v.column(1).into_owned());
        let (u1, u2) = (u.column(0).into_owned(), u.column(1).into_owned());
        let u3 = u1.cross(&u2);
        let v3 = v1.cross(&v2);
        Some(Rank2 { u: Matrix3::from_columns(&[u1, u2, u3]), v: Matrix3::from_columns(&[v1, v2, v3]), s: s2 / s1 })
    }

    fn matrix(&self) -> Matrix3<f64> {
        self.u * Matrix3::from_diagonal(&Vector3::new(1.0, self.s, 0.0)) * self.v.transpose()
    }

    fn retract(&self, d: &DVector<f64>) -> Rank2 {
        let ru = Rotation3::new(Vector3::new(d[0], d[1], d[2])).into_inner();
        let rv = Rotation3::new(Vector3::new(d[3], d[4], d[5])).into_inner();
        Rank2 { u: self.u * ru, v: self.v * rv, s: self.s + d[6] }
    }
}

fn refine(
    f_n: &Matrix3<f64>,
    t_left: &Matrix3<f64>,
    t_right: &Matrix3<f64>,
    left: &[Vector2<f64>],
    right: &[Vector2<f64>],
    max_iterations: usize,
) -> Result<(Matrix3<f64>, f64), ProjectiveError> {
    let degenerate = ProjectiveError::Degenerate { what: "Sampson refinement", why: "F has rank < 2" };
    let start = Rank2::new(f_n).ok_or(degenerate.clone())?;
    let residuals = |s: &Rank2| sampson_residuals(&(t_right.transpose() * s.matrix() * t_left), left, right);
    let out = levenberg_marquardt(start, 7, &residuals, &|s, d| s.retract(d), max_iterations).ok_or(degenerate)?;
    Ok((out.state.matrix().normalize(), out.final_cost))
}

/// The epipoles `(e, e')`: `F e = 0`, `F^T e' = 0`, unit norm (right and left
/// null vectors of `F`).
pub fn epipoles(f: &Matrix3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    match svd3(f) {
        Some((u, _, v)) => (v.column(2).into_owned(), u.column(2).into_owned()),
        None => (Vector3::repeat(f64::NAN), Vector3::repeat(f64::NAN)),
    }
}

/// The canonical camera pair of `F` (Hartley 1994): `P = [I | 0]`,
/// `P' = [[e']x F | e']` with `F^T e' = 0`. Its fundamental matrix is `F`.
///
/// Errors if `F` is not finite or has rank < 2 (`sigma2 / sigma1 < 1e-10`).
pub fn canonical_cameras(f: &Matrix3<f64>) -> Result<[ProjectiveCamera; 2], ProjectiveError> {
    if !f.iter().all(|c| c.is_finite()) {
        return Err(ProjectiveError::NonFinite { what: "canonical cameras", index: 0 });
    }
    let rank2 = svd3(f).is_some_and(|(_, s, _)| s[1] > 1e-10 * s[0]);
    if !rank2 {
        return Err(ProjectiveError::Degenerate { what: "canonical cameras", why: "F has rank < 2" });
    }
    let (_, ep) = epipoles(f);
    let m = skew(&ep) * f;
    let p0 = Matrix3x4::identity();
    let mut p1 = Matrix3x4::zeros();
    p1.fixed_view_mut::<3, 3>(0, 0).copy_from(&m);
    p1.set_column(3, &ep);
    Ok([ProjectiveCamera(p0), ProjectiveCamera(p1)])
}

#[cfg(test)]
mod tests {
    use super::super::tests::{scene, Scene};
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_free_f_satisfies_the_epipolar_constraint_and_has_rank_2() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(10);
        for _ in 0..10 {
            let Scene { lab, .. } = scene(&mut rng, 0.0);
            let (l, r) = (&lab.object.left, &lab.object.right);
            let f = fundamental_8point(l, r).unwrap();
            for (x, xp) in l.iter().zip(r) {
                // Scale-free: |x'^T F x| relative to |x'| |F x|.
                let fx = f * x.push(1.0);
                let e = xp.push(1.0).dot(&fx) / (xp.push(1.0).norm() * fx.norm());
                assert!(e.abs() < 1e-10, "epipolar residual {e}");
            }
            let (_, sv, _) = svd3(&f).unwrap();
            assert!(sv[2] < 1e-14 * sv[0], "rank 2: {sv}");
            // Against the true F of the simulated cameras (an independent
            // reference: F = [e']x P' P^+ from the Euclidean cameras).
            let f_true = lab.true_f();
            let d = (f - f_true).norm().min((f + f_true).norm());
            assert!(d < 1e-8, "F differs from the truth by {d}");
            // The canonical pair reproduces F.
            let [p, pp] = canonical_cameras(&f).unwrap();
            assert_eq!(p.0, Matrix3x4::identity());
            let (_, ep) = epipoles(&f);
            assert!((f.transpose() * ep).norm() < 1e-12);
            let f_back = (skew(&pp.0.column(3).into_owned()) * pp.0.fixed_view::<3, 3>(0, 0)).normalize();
            let d = (f_back - f).norm().min((f_back + f).norm());
            assert!(d < 1e-10, "{d}");
        }
    }

    #[test]
    fn refinement_lowers_the_sampson_cost_under_noise() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for _ in 0..5 {
            let Scene { lab, .. } = scene(&mut rng, 0.5);
            let (l, r) = (&lab.object.left, &lab.object.right);
            let est = estimate_fundamental(l, r, 30).unwrap();
            assert!(est.sampson_refined < est.sampson_linear, "{est:?}");
            assert!((sampson_cost(&est.f, l, r) - est.sampson_refined).abs() < 1e-9 * est.sampson_refined);
            let (_, sv, _) = svd3(&est.f).unwrap();
            assert!(sv[2] < 1e-14 * sv[0], "refined F keeps rank 2: {sv}");
            let f8 = fundamental_8point(l, r).unwrap();
            let refined = refine_fundamental_sampson(&f8, l, r, 30).unwrap();
            assert!(refined.final_cost < refined.initial_cost);
        }
    }

    #[test]
    fn error_cases() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        let Scene { lab, .. } = scene(&mut rng, 0.0);
        let (l, r) = (&lab.object.left, &lab.object.right);
        assert!(matches!(
            fundamental_8point(&l[..7], &r[..7]),
            Err(ProjectiveError::TooFewPoints { needed: 8, got: 7, .. })
        ));
        assert!(matches!(fundamental_8point(&l[..9], &r[..8]), Err(ProjectiveError::LengthMismatch { .. })));
        let mut bad = l.clone();
        bad[3].y = f64::NAN;
        assert!(matches!(fundamental_8point(&bad, r), Err(ProjectiveError::NonFinite { index: 3, .. })));
        // Coplanar 3-D points: the 8-point null space is 3-dimensional.
        let planar = lab.observe_plane(&mut rng, 12);
        match fundamental_8point(&planar.left, &planar.right) {
            Err(ProjectiveError::NotUnique { null_dimension, .. }) => assert_eq!(null_dimension, 3),
            other => panic!("expected NotUnique, got {other:?}"),
        }
        assert!(matches!(
            canonical_cameras(&Matrix3::from_diagonal(&Vector3::new(1.0, 0.0, 0.0))),
            Err(ProjectiveError::Degenerate { .. })
        ));
    }
}
