//! Camera resection: a 3x4 projective camera from >= 6 matches between
//! (projective) 3-D points and pixels, `x_i ~ P X_i` (11 dof).
//!
//! * Linear: in normalised coordinates (`x_n = T x`, Hartley; `X_n = U X`,
//!   whitening), each match gives `[X_n^T, 0, -u X_n^T]` and
//!   `[0, X_n^T, -v X_n^T]` against `vec(P_n)` (row-major); `P = T^-1 P_n U`.
//! * Refinement: LM over the 11 tangent parameters of `P_n` minimising
//!   `sum_i |pi(P X_i) - x_i|^2` (pixels).

use super::linalg::{levenberg_marquardt, tangent_basis, unique_null_space};
use super::normalise::{apply_2d, apply_3d, hartley_2d, whitening_3d};
use super::{check_matches, finite2, finite4, ProjectiveCamera, ProjectiveError};
use nalgebra::{DMatrix, DVector, Matrix3x4, Vector2, Vector4};

/// A resected camera with its reprojection costs (pixels^2).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraResection {
    /// The camera `P`, `|P| = 1`.
    pub camera: ProjectiveCamera,
    /// `sum_i |pi(P X_i) - x_i|^2` of the starting camera (the linear DLT in
    /// [`resect_camera`], the given one in [`refine_camera`]).
    pub linear_cost: f64,
    /// The same after refinement (equal to `linear_cost` without LM).
    pub refined_cost: f64,
}

/// Linear (normalised DLT) resection, `|P| = 1`. Point scales weight the
/// equations (as in [`super::homography_3d_linear`]).
///
/// # Errors
/// Fewer than 6 matches, unequal lengths, non-finite input; coplanar 3-D
/// points ([`ProjectiveError::Degenerate`] from the whitening: a plane only
/// fixes a 3x3 homography, the fourth column of `P` is free); a null space
/// of dimension > 1 ([`ProjectiveError::NotUnique`]); condition above 1e7.
pub fn resect_camera_linear(
    points: &[Vector4<f64>],
    pixels: &[Vector2<f64>],
) -> Result<ProjectiveCamera, ProjectiveError> {
    const WHAT: &str = "camera resection";
    check_matches(WHAT, points, pixels, 6, finite4, finite2)?;
    let t = hartley_2d(pixels)?;
    let u = whitening_3d(points)?;
    let mut a = DMatrix::zeros(2 * points.len(), 12);
    for (i, (p, x)) in points.iter().zip(pixels).enumerate() {
        let (p, x) = (apply_3d(&u, p), apply_2d(&t, x));
        for j in 0..4 {
            a[(2 * i, j)] = p[j];
            a[(2 * i, 8 + j)] = -x.x * p[j];
            a[(2 * i + 1, 4 + j)] = p[j];
            a[(2 * i + 1, 8 + j)] = -x.y * p[j];
        }
    }
    let ns = unique_null_space(
        &a,
        WHAT,
        "the 3-D points do not constrain P (coplanar, or on a twisted cubic with the centre)",
    )?;
    let condition = ns.condition();
    if !(condition <= 1e7) {
        return Err(ProjectiveError::IllConditioned { what: WHAT, condition, limit: 1e7 });
    }
    let p_n = Matrix3x4::from_row_slice(ns.vector.as_slice());
    Ok(ProjectiveCamera((t.try_inverse().expect("similarity") * p_n * u).normalize()))
}

/// Reprojection cost `sum_i |pi(P X_i) - x_i|^2`, `None` if a point is on
/// the principal plane.
fn reprojection(p: &ProjectiveCamera, points: &[Vector4<f64>], pixels: &[Vector2<f64>]) -> Option<DVector<f64>> {
    let mut r = DVector::zeros(2 * points.len());
    for (i, (x, m)) in points.iter().zip(pixels).enumerate() {
        let e = p.project(x)? - m;
        r[2 * i] = e.x;
        r[2 * i + 1] = e.y;
    }
    Some(r)
}

/// LM refinement of a camera on its reprojection error (11 dof, normalised
/// coordinates). Returns the camera and the costs before and after.
pub fn refine_camera(
    camera: &ProjectiveCamera,
    points: &[Vector4<f64>],
    pixels: &[Vector2<f64>],
    max_iterations: usize,
) -> Result<CameraResection, ProjectiveError> {
    const WHAT: &str = "camera refinement";
    check_matches(WHAT, points, pixels, 6, finite4, finite2)?;
    let t = hartley_2d(pixels)?;
    let u = whitening_3d(points)?;
    let (t_inv, u_inv) = (t.try_inverse().expect("similarity"), u.try_inverse().expect("whitening"));
    let p_n = (t * camera.0 * u_inv).normalize();
    let to_camera = |v: &DVector<f64>| ProjectiveCamera(t_inv * Matrix3x4::from_row_slice(v.as_slice()) * u);
    let residuals = |v: &DVector<f64>| reprojection(&to_camera(v), points, pixels);
    let retract = |v: &DVector<f64>, d: &DVector<f64>| (v + tangent_basis(v) * d).normalize();
    let start = DVector::from_row_slice(p_n.transpose().as_slice());
    let out = levenberg_marquardt(start, 11, &residuals, &retract, max_iterations)
        .ok_or(ProjectiveError::AtInfinity { what: WHAT, index: 0, camera: 0 })?;
    Ok(CameraResection {
        camera: ProjectiveCamera(to_camera(&out.state).0.normalize()),
        linear_cost: out.initial_cost,
        refined_cost: out.final_cost,
    })
}

/// Resection: linear DLT, then `max_iterations` of LM (0: linear only).
pub fn resect_camera(
    points: &[Vector4<f64>],
    pixels: &[Vector2<f64>],
    max_iterations: usize,
) -> Result<CameraResection, ProjectiveError> {
    let p = resect_camera_linear(points, pixels)?;
    if max_iterations == 0 {
        let cost = reprojection(&p, points, pixels).map_or(f64::INFINITY, |r| r.norm_squared());
        return Ok(CameraResection { camera: p, linear_cost: cost, refined_cost: cost });
    }
    refine_camera(&p, points, pixels, max_iterations)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn resection_recovers_the_camera_and_reports_coplanar_points() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(40);
        for _ in 0..10 {
            let p0 = Matrix3x4::from_fn(|_, _| rng.random_range(-1.0..1.0)) * 800.0;
            // Arbitrary projective frame: points with random scales.
            let pts: Vec<Vector4<f64>> = (0..8).map(|_| Vector4::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
            let px: Vec<_> = pts.iter().map(|x| ProjectiveCamera(p0).project(x).unwrap()).collect();
            let r = resect_camera(&pts, &px, 10).unwrap();
            let (a, b) = (r.camera.0.normalize(), p0.normalize());
            assert!((a - b).norm().min((a + b).norm()) < 1e-9);
            assert!(r.refined_cost < 1e-12);
        }
        let pts: Vec<Vector4<f64>> =
            (0..8).map(|_| Vector4::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.0, 1.0)).collect();
        let p0 = Matrix3x4::new(800.0, 0.0, 256.0, 0.0, 0.0, 800.0, 256.0, 0.0, 0.0, 0.0, 1.0, 2.0);
        let px: Vec<_> = pts.iter().map(|x| ProjectiveCamera(p0).project(x).unwrap()).collect();
        assert!(matches!(resect_camera_linear(&pts, &px), Err(ProjectiveError::Degenerate { .. })));
        assert!(matches!(
            resect_camera_linear(&pts[..5], &px[..5]),
            Err(ProjectiveError::TooFewPoints { needed: 6, got: 5, .. })
        ));
    }
}
