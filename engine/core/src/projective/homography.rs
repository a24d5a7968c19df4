//! The 4x4 projective homography between two reconstructions of the same
//! points (paper eq. homography-xy, `A^y_i ~ H^xy A^x_i`, 15 dof).
//!
//! * Linear: both sets whitened (`s_i = T_x A^x_i`, `d_i = T_y A^y_i`, unit
//!   norm); `d ~ H_n s` gives the six bilinear equations
//!   `d_a (H_n s)_b - d_b (H_n s)_a = 0` (`a < b`, rank 3) per point, so five
//!   points in general position give 15 independent equations and the exact
//!   `H_n` (null vector of the 6m x 16 system, `|H_n| = 1`); more points give
//!   the least-squares solution. `H = T_y^-1 H_n T_x`.
//!   All six equations (not three chosen ones) keep the algebraic cost
//!   invariant under rotations of either whitened set, so with equivariant
//!   whitening the linear `H` does not depend on the frames of the inputs
//!   (given frame-invariant point scales, e.g. [`super::ProjectiveCamera::depth_scaled`]).
//!   Each point's homogeneous scale weights its equations.
//! * Refinement: Levenberg-Marquardt over the 15 tangent parameters of
//!   `H_n` minimising the reprojection error in the target rig's images,
//!   `sum_i sum_c |pi(P^y_c H A^x_i) - a^y_ci|^2`, target cameras fixed.

use super::linalg::{levenberg_marquardt, svd, tangent_basis, unique_null_space};
use super::normalise::{apply_3d, whitening_3d};
use super::{check_matches, finite2, finite4, ProjectiveCamera, ProjectiveError, StereoPoints};
use nalgebra::{DMatrix, DVector, Matrix4, Vector4};

/// Condition numbers (of the DLT system on the complement of its null vector)
/// above which the linear estimate is rejected.
pub const HOMOGRAPHY_CONDITION_LIMIT: f64 = 1e4;

/// A linear 4x4 homography estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct HomographyEstimate {
    /// `H`, `|H| = 1`, mapping source to target coordinates.
    pub h: Matrix4<f64>,
    /// `sqrt(lambda_max / lambda_2)` of the normalised system `A^T A`.
    pub condition: f64,
    /// `|A h|` of the normalised system (0 for exact data).
    pub algebraic_residual: f64,
}

/// The outcome of [`refine_homography_3d`]: costs in pixels^2.
#[derive(Debug, Clone, PartialEq)]
pub struct HomographyRefinement {
    /// The refined `H` (source to target frame), `|H| = 1`.
    pub h: Matrix4<f64>,
    /// Reprojection cost `sum_i sum_c |pi(P^y_c H A^x_i) - a^y_ci|^2` of the input `H`.
    pub initial_cost: f64,
    /// The same for the refined `H`.
    pub final_cost: f64,
    /// Accepted LM steps.
    pub iterations: usize,
}

/// Linear (conditioned DLT) estimate of `H` with `dst_i ~ H src_i`. Each
/// point's homogeneous scale (after whitening) weights its equations; pass
/// reconstruction points at unit projective depth
/// ([`super::ProjectiveCamera::depth_scaled`]) for a frame-invariant result.
///
/// # Errors
/// Fewer than 5 points, unequal lengths, non-finite/zero points; a set whose
/// points are all coplanar ([`ProjectiveError::Degenerate`]); with exactly 5
/// points, 4 of them coplanar in either set
/// ([`ProjectiveError::NotInGeneralPosition`], naming the four); a null
/// space of dimension > 1 ([`ProjectiveError::NotUnique`]); condition above
/// [`HOMOGRAPHY_CONDITION_LIMIT`] ([`ProjectiveError::IllConditioned`]); a
/// singular solution ([`ProjectiveError::Degenerate`]).
pub fn homography_3d_linear(src: &[Vector4<f64>], dst: &[Vector4<f64>]) -> Result<HomographyEstimate, ProjectiveError> {
    const WHAT: &str = "4x4 homography";
    check_matches(WHAT, src, dst, 5, finite4, finite4)?;
    let t_src = whitening_3d(src)?;
    let t_dst = whitening_3d(dst)?;
    let s: Vec<_> = src.iter().map(|p| apply_3d(&t_src, p)).collect();
    let d: Vec<_> = dst.iter().map(|p| apply_3d(&t_dst, p)).collect();
    if src.len() == 5 {
        for (set, pts) in [("source", &s), ("target", &d)] {
            if let Some(points) = coplanar_quadruple(pts) {
                return Err(ProjectiveError::NotInGeneralPosition { what: WHAT, set, points });
            }
        }
    }
    let mut a = DMatrix::zeros(6 * src.len(), 16);
    let mut row = 0;
    for (si, di) in s.iter().zip(&d) {
        for i in 0..4 {
            for j in (i + 1)..4 {
                // d_i (H s)_j - d_j (H s)_i; H_kl is unknown 4k + l.
                for l in 0..4 {
                    a[(row, 4 * j + l)] += di[i] * si[l];
                    a[(row, 4 * i + l)] -= di[j] * si[l];
                }
                row += 1;
            }
        }
    }
    let ns =
        unique_null_space(&a, WHAT, "the points do not span P^3 in general position (too many on a plane or line)")?;
    let condition = ns.condition();
    if !(condition <= HOMOGRAPHY_CONDITION_LIMIT) {
        return Err(ProjectiveError::IllConditioned { what: WHAT, condition, limit: HOMOGRAPHY_CONDITION_LIMIT });
    }
    let h_n = Matrix4::from_row_slice(ns.vector.as_slice());
    let singular =
        svd(&DMatrix::from_column_slice(4, 4, h_n.as_slice())).is_none_or(|(_, s, _)| !(s[3] > 1e-10 * s[0]));
    if singular {
        return Err(ProjectiveError::Degenerate {
            what: WHAT,
            why: "the least-squares H is singular (the point sets are not projectively equivalent)",
        });
    }
    let h = (t_dst.try_inverse().expect("whitening is invertible") * h_n * t_src).normalize();
    Ok(HomographyEstimate { h, condition, algebraic_residual: (&a * &ns.vector).norm() })
}

/// First 4-subset of 5 (whitened) points whose unit vectors have `|det| < 1e-9`.
fn coplanar_quadruple(pts: &[Vector4<f64>]) -> Option<[usize; 4]> {
    for skip in (0..5).rev() {
        let idx: Vec<usize> = (0..5).filter(|&i| i != skip).collect();
        let m = Matrix4::from_columns(&[
            pts[idx[0]].normalize(),
            pts[idx[1]].normalize(),
            pts[idx[2]].normalize(),
            pts[idx[3]].normalize(),
        ]);
        if !(m.determinant().abs() > 1e-9) {
            return Some([idx[0], idx[1], idx[2], idx[3]]);
        }
    }
    None
}

/// Refines `H` (source -> target frame) on the target rig's images:
/// `min sum_i sum_c |pi(P_c H src_i) - target_c[i]|^2`, the cameras fixed,
/// LM over the 15 tangent parameters of the normalised `H_n`.
///
/// Errors on size mismatches, fewer than 5 points, non-finite input, or a
/// point of the initial estimate at infinity in a target camera.
pub fn refine_homography_3d(
    h: &Matrix4<f64>,
    src: &[Vector4<f64>],
    target_cameras: &[ProjectiveCamera; 2],
    target: &StereoPoints,
    max_iterations: usize,
) -> Result<HomographyRefinement, ProjectiveError> {
    const WHAT: &str = "homography refinement";
    check_matches(WHAT, src, &target.left, 5, finite4, finite2)?;
    check_matches(WHAT, src, &target.right, 5, finite4, finite2)?;
    let mapped: Vec<_> = src.iter().map(|p| h * p).collect();
    let t_src = whitening_3d(src)?;
    let t_dst = whitening_3d(&mapped)?;
    let t_dst_inv = t_dst.try_inverse().expect("whitening is invertible");
    let t_src_inv = t_src.try_inverse().expect("whitening is invertible");
    let s: Vec<_> = src.iter().map(|p| apply_3d(&t_src, p)).collect();
    let q = [target_cameras[0].0 * t_dst_inv, target_cameras[1].0 * t_dst_inv];
    let q = [ProjectiveCamera(q[0]), ProjectiveCamera(q[1])];
    let h_n = (t_dst * h * t_src_inv).normalize();
    let to_matrix = |v: &DVector<f64>| Matrix4::from_row_slice(v.as_slice());
    let residuals = |v: &DVector<f64>| {
        let hn = to_matrix(v);
        let mut r = DVector::zeros(4 * s.len());
        for (i, si) in s.iter().enumerate() {
            let y = hn * si;
            for (c, obs) in [&target.left, &target.right].into_iter().enumerate() {
                let e = q[c].project(&y)? - obs[i];
                r[4 * i + 2 * c] = e.x;
                r[4 * i + 2 * c + 1] = e.y;
            }
        }
        Some(r)
    };
    let retract = |v: &DVector<f64>, d: &DVector<f64>| (v + tangent_basis(v) * d).normalize();
    let start = DVector::from_row_slice(h_n.transpose().as_slice());
    let out = levenberg_marquardt(start, 15, &residuals, &retract, max_iterations).ok_or_else(|| {
        let index = s.iter().position(|p| q.iter().any(|c| c.project(&(h_n * p)).is_none())).unwrap_or(0);
        ProjectiveError::AtInfinity { what: WHAT, index, camera: 0 }
    })?;
    Ok(HomographyRefinement {
        h: (t_dst_inv * to_matrix(&out.state) * t_src).normalize(),
        initial_cost: out.initial_cost,
        final_cost: out.final_cost,
        iterations: out.iterations,
    })
}

/// The image homography `x' ~ H x` that best fits the matches
/// `left[i] <-> right[i]` (normalised DLT, Hartley & Zisserman alg. 4.2),
/// and the RMS of its transfer error `|x' - H x|` over the matches, px.
///
/// A plane homography explains two views exactly when every point lies on
/// one plane or the two cameras share a centre; then the epipolar geometry
/// is not fixed by the points. Comparing this residual with the image noise
/// tells the two apart from a scene with parallax.
///
/// # Errors
/// Fewer than 4 matches, unequal lengths, non-finite coordinates, or a
/// failed SVD.
pub fn homography_2d(
    left: &[nalgebra::Vector2<f64>],
    right: &[nalgebra::Vector2<f64>],
) -> Result<(nalgebra::Matrix3<f64>, f64), ProjectiveError> {
    use super::normalise::hartley_2d;
    const WHAT: &str = "image homography";
    check_matches(WHAT, left, right, 4, finite2, finite2)?;
    let (t, tp) = (hartley_2d(left)?, hartley_2d(right)?);
    let n = left.len();
    let mut a = DMatrix::zeros(2 * n, 9);
    for (i, (x, xp)) in left.iter().zip(right).enumerate() {
        let x = t * nalgebra::Vector3::new(x.x, x.y, 1.0);
        let xp = tp * nalgebra::Vector3::new(xp.x, xp.y, 1.0);
        let (u, v, w) = (xp.x / xp.z, xp.y / xp.z, 1.0);
        for k in 0..3 {
            // Rows of [x']_x H x = 0 (two independent of three).
            a[(2 * i, 3 + k)] = -w * x[k];
            a[(2 * i, 6 + k)] = v * x[k];
            a[(2 * i + 1, k)] = w * x[k];
            a[(2 * i + 1, 6 + k)] = -u * x[k];
        }
    }
    let (_, _, v) =
        svd(&a).ok_or(ProjectiveError::Degenerate { what: WHAT, why: "the SVD of the DLT system did not converge" })?;
    let h_n = nalgebra::Matrix3::from_fn(|r, c| v[(3 * r + c, 8)]);
    let h =
        tp.try_inverse().ok_or(ProjectiveError::Degenerate { what: WHAT, why: "singular normalisation" })? * h_n * t;
    let mut sum = 0.0;
    for (x, xp) in left.iter().zip(right) {
        let y = h * nalgebra::Vector3::new(x.x, x.y, 1.0);
        let e = nalgebra::Vector2::new(y.x / y.z, y.y / y.z) - xp;
        sum += if e.iter().all(|c| c.is_finite()) { e.norm_squared() } else { f64::INFINITY };
    }
    Ok((h, (sum / n as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;
    use rand::{Rng, SeedableRng};

    /// Points mapped by a known H come back with it (up to scale) and no
    /// residual; a second view with parallax fits no homography.
    #[test]
    fn the_image_homography_is_recovered_and_parallax_is_not_one() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let h = nalgebra::Matrix3::new(1.1, 0.05, 12.0, -0.03, 0.95, -7.0, 1e-4, -2e-4, 1.0);
        let left: Vec<Vector2<f64>> =
            (0..20).map(|_| Vector2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0))).collect();
        let right: Vec<Vector2<f64>> = left
            .iter()
            .map(|x| {
                let y = h * nalgebra::Vector3::new(x.x, x.y, 1.0);
                Vector2::new(y.x / y.z, y.y / y.z)
            })
            .collect();
        let (got, rms) = homography_2d(&left, &right).unwrap();
        let got = got / got[(2, 2)];
        assert!(rms < 1e-9 && (got - h).norm() < 1e-9, "{rms} {got}");
        // Two views of points in depth, 10 cm apart in x: parallax.
        let cam = |x0: f64, p: &nalgebra::Point3<f64>| {
            Vector2::new(800.0 * (p.x - x0) / p.z + 320.0, 800.0 * p.y / p.z + 240.0)
        };
        let points: Vec<nalgebra::Point3<f64>> = (0..20)
            .map(|_| {
                nalgebra::Point3::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(0.8..1.4),
                )
            })
            .collect();
        let (l, r): (Vec<_>, Vec<_>) = points.iter().map(|p| (cam(0.0, p), cam(0.1, p))).unzip();
        assert!(homography_2d(&l, &r).unwrap().1 > 5.0);
        assert!(homography_2d(&l[..3], &r[..3]).is_err());
    }

    fn random_h(rng: &mut impl Rng) -> Matrix4<f64> {
        Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0)) + Matrix4::identity() * 1.5
    }

    fn random_points(rng: &mut impl Rng, m: usize) -> Vec<Vector4<f64>> {
        (0..m)
            .map(|_| {
                Vector4::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(0.9..1.1), 1.0)
            })
            .collect()
    }

    fn same_up_to_scale(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
        let (a, b) = (a.normalize(), b.normalize());
        (a - b).norm().min((a + b).norm())
    }

    #[test]
    fn exact_with_five_points_and_least_squares_with_more() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(30);
        for m in [5, 6, 20] {
            for _ in 0..10 {
                let h0 = random_h(&mut rng);
                let src = random_points(&mut rng, m);
                // Arbitrary per-point homogeneous scales (and signs).
                let dst: Vec<_> = src.iter().map(|p| h0 * p * rng.random_range(-3.0..3.0)).collect();
                let est = homography_3d_linear(&src, &dst).unwrap();
                let e = same_up_to_scale(&est.h, &h0);
                assert!(e < 1e-9, "m = {m}: |H - H0| = {e}, condition {}", est.condition);
                assert!(est.algebraic_residual < 1e-10);
            }
        }
    }

    /// Refinement on the target images: lowers the reprojection cost under
    /// noise, keeps an exact H exact, and rejects mismatched inputs.
    #[test]
    fn refinement_lowers_the_reprojection_cost() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(32);
        let cams = [
            ProjectiveCamera(nalgebra::Matrix3x4::new(
                1000.0, 0.0, 256.0, 0.0, 0.0, 1100.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            )),
            ProjectiveCamera(nalgebra::Matrix3x4::new(
                900.0, 30.0, 300.0, -200.0, -20.0, 950.0, 250.0, 10.0, 0.1, 0.0, 1.0, 0.05,
            )),
        ];
        for sigma in [0.0, 0.5] {
            let h0 = random_h(&mut rng);
            let dst = random_points(&mut rng, 20);
            let h0_inv = h0.try_inverse().unwrap();
            let src: Vec<_> = dst.iter().map(|p| h0_inv * p).collect();
            let mut pixels = StereoPoints::default();
            for p in &dst {
                let noise = |rng: &mut rand::rngs::StdRng| {
                    Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * sigma
                };
                pixels.left.push(cams[0].project(p).unwrap() + noise(&mut rng));
                pixels.right.push(cams[1].project(p).unwrap() + noise(&mut rng));
            }
            // A perturbed start (as from noisy reconstructions).
            let start = h0 + Matrix4::from_fn(|_, _| rng.random_range(-1e-3..1e-3));
            let r = refine_homography_3d(&start, &src, &cams, &pixels, 50).unwrap();
            assert!(r.final_cost < r.initial_cost);
            if sigma == 0.0 {
                assert!(r.final_cost < 1e-16, "{}", r.final_cost);
                assert!(same_up_to_scale(&r.h, &h0) < 1e-9);
            }
        }
        let src = random_points(&mut rng, 6);
        let short = StereoPoints { left: vec![Vector2::zeros(); 5], right: vec![Vector2::zeros(); 5] };
        assert!(matches!(
            refine_homography_3d(&Matrix4::identity(), &src, &cams, &short, 10),
            Err(ProjectiveError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn error_cases() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(31);
        let src = random_points(&mut rng, 5);
        let h0 = random_h(&mut rng);
        let dst: Vec<_> = src.iter().map(|p| h0 * p).collect();
        assert!(matches!(
            homography_3d_linear(&src[..4], &dst[..4]),
            Err(ProjectiveError::TooFewPoints { needed: 5, got: 4, .. })
        ));
        // Four of the five basis points on the plane z = 1.
        let mut flat = src.clone();
        for p in flat.iter_mut().take(4) {
            p.z = 1.0;
        }
        let dst_flat: Vec<_> = flat.iter().map(|p| h0 * p).collect();
        match homography_3d_linear(&flat, &dst_flat) {
            Err(ProjectiveError::NotInGeneralPosition { points, set, .. }) => {
                assert_eq!(points, [0, 1, 2, 3]);
                assert_eq!(set, "source");
            }
            other => panic!("expected NotInGeneralPosition, got {other:?}"),
        }
        // All points coplanar.
        let mut planar = random_points(&mut rng, 8);
        planar.iter_mut().for_each(|p| p.z = 1.0);
        let dst_planar: Vec<_> = planar.iter().map(|p| h0 * p).collect();
        assert!(matches!(homography_3d_linear(&planar, &dst_planar), Err(ProjectiveError::Degenerate { .. })));
        // Six points, five of them within eps of one plane: 5 coplanar
        // points and one more leave H + mu d6 pi^T free (pi the plane), so
        // the system is rank deficient at eps = 0 and ill-conditioned near it.
        let near = |eps: f64, rng: &mut rand::rngs::StdRng| {
            let mut pts = random_points(rng, 6);
            for p in pts.iter_mut().take(5) {
                p.z = 1.0 + eps * rng.random_range(-1.0..1.0);
            }
            let dst: Vec<_> = pts.iter().map(|p| h0 * p).collect();
            homography_3d_linear(&pts, &dst)
        };
        // Measured: eps 1e-2 -> condition ~2, 1e-4 -> 6e3, 1e-6 -> 9e4, 1e-8 -> null.
        assert!(near(1e-2, &mut rng).is_ok());
        assert!(
            matches!(near(1e-6, &mut rng), Err(ProjectiveError::IllConditioned { condition, .. }) if condition > 1e4)
        );
        assert!(matches!(near(0.0, &mut rng), Err(ProjectiveError::NotUnique { null_dimension: 2, .. })));
        let mut nan = dst.clone();
        nan[2].x = f64::NAN;
        assert!(matches!(homography_3d_linear(&src, &nan), Err(ProjectiveError::NonFinite { index: 2, .. })));
    }
}
