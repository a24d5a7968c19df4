//! Triangulation with projective cameras and two-view reconstruction
//! (eq. proj-rec-x: `m ~ P M`, `m' ~ P' M`).
//!
//! * Linear (homogeneous DLT): each image gives `u p3^T - p1^T` and
//!   `v p3^T - p2^T` (rows of `P`), each row scaled to unit norm; `M` is the
//!   null vector of the 4x4 system, `|M| = 1`.
//! * Refinement: Gauss-Newton / LM on the 4 reprojection residuals
//!   `pi(P M) - m`, `pi(P' M) - m'` (pixels) over the 3-dimensional tangent
//!   space of the unit sphere at `M`: minimises the image distance, which is
//!   what the optimal two-view method minimises too.
//!
//! Cheirality (in front / behind) cannot be decided projectively; what is
//! reported is what makes the point undefined or unusable: image points at
//! the epipoles (the point lies on the baseline, its position along it is
//! free) and points on a camera's principal plane (their image is at
//! infinity).

use super::fundamental::{canonical_cameras, estimate_fundamental, FundamentalEstimate};
use super::linalg::{levenberg_marquardt, tangent_basis, unique_null_space};
use super::{check_matches, finite2, ProjectiveCamera, ProjectiveError, Reconstruction, StereoPoints};
use nalgebra::{DMatrix, DVector, Matrix3x4, Vector2, Vector4};

/// Options of [`reconstruct_two_view`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconstructionSettings {
    /// LM iterations of the Sampson refinement of `F` (0: linear 8-point only).
    pub fundamental_iterations: usize,
    /// LM iterations of each point's reprojection refinement (0: linear DLT).
    pub point_iterations: usize,
}

impl Default for ReconstructionSettings {
    /// 50 and 20 iterations.
    fn default() -> Self {
        ReconstructionSettings { fundamental_iterations: 50, point_iterations: 20 }
    }
}

impl ReconstructionSettings {
    /// Linear estimates only (8-point F, DLT triangulation).
    pub fn linear() -> Self {
        ReconstructionSettings { fundamental_iterations: 0, point_iterations: 0 }
    }
}

/// Linear triangulation of one point seen at `x` in camera 0 and `x_prime`
/// in camera 1. Returns unit-norm homogeneous coordinates.
///
/// # Errors
/// Non-finite input; [`ProjectiveError::NotUnique`] when the 4x4 system has
/// a 2-dimensional null space (both image points at the epipoles: the point
/// is on the baseline); [`ProjectiveError::AtInfinity`] when the solution lies
/// on the principal plane of a camera.
pub fn triangulate_linear(
    cameras: &[ProjectiveCamera; 2],
    x: &Vector2<f64>,
    x_prime: &Vector2<f64>,
) -> Result<Vector4<f64>, ProjectiveError> {
    const WHAT: &str = "triangulation";
    if !finite2(x) || !finite2(x_prime) || !cameras.iter().all(|c| c.0.iter().all(|v| v.is_finite())) {
        return Err(ProjectiveError::NonFinite { what: WHAT, index: 0 });
    }
    let mut a = DMatrix::zeros(4, 4);
    for (c, (cam, m)) in cameras.iter().zip([x, x_prime]).enumerate() {
        let p = &cam.0;
        for k in 0..2 {
            let row = p.row(2) * m[k] - p.row(k);
            let n = row.norm();
            if !(n > 0.0) {
                return Err(ProjectiveError::Degenerate {
                    what: WHAT,
                    why: "a camera matrix has a zero row combination",
                });
            }
            for j in 0..4 {
                a[(2 * c + k, j)] = row[j] / n;
            }
        }
    }
    let ns = unique_null_space(&a, WHAT, "both image points are at the epipoles: the point lies on the baseline")?;
    let m = Vector4::from_column_slice(ns.vector.as_slice());
    check_finite_images(WHAT, cameras, &m, 0)?;
    Ok(m)
}

fn check_finite_images(
    what: &'static str,
    cameras: &[ProjectiveCamera; 2],
    m: &Vector4<f64>,
    index: usize,
) -> Result<(), ProjectiveError> {
    for (camera, cam) in cameras.iter().enumerate() {
        if cam.project(m).is_none() {
            return Err(ProjectiveError::AtInfinity { what, index, camera });
        }
    }
    Ok(())
}

/// Triangulation: linear, then `iterations` LM steps minimising the image
/// distance `|pi(P M) - x|^2 + |pi(P' M) - x'|^2` (0: linear only).
/// Errors as [`triangulate_linear`].
pub fn triangulate(
    cameras: &[ProjectiveCamera; 2],
    x: &Vector2<f64>,
    x_prime: &Vector2<f64>,
    iterations: usize,
) -> Result<Vector4<f64>, ProjectiveError> {
    let m = triangulate_linear(cameras, x, x_prime)?;
    if iterations == 0 {
        return Ok(m);
    }
    let residuals = |s: &Vector4<f64>| {
        let a = cameras[0].project(s)? - x;
        let b = cameras[1].project(s)? - x_prime;
        Some(DVector::from_vec(vec![a.x, a.y, b.x, b.y]))
    };
    let retract = |s: &Vector4<f64>, d: &DVector<f64>| {
        let basis = tangent_basis(&DVector::from_column_slice(s.as_slice()));
        (s + (basis * d).fixed_rows::<4>(0)).normalize()
    };
    let out = levenberg_marquardt(m, 3, &residuals, &retract, iterations).ok_or(ProjectiveError::AtInfinity {
        what: "triangulation",
        index: 0,
        camera: 0,
    })?;
    Ok(out.state)
}

/// Triangulates every match (`left[i] <-> right[i]`); errors carry the index.
pub fn triangulate_all(
    cameras: &[ProjectiveCamera; 2],
    points: &StereoPoints,
    iterations: usize,
) -> Result<Vec<Vector4<f64>>, ProjectiveError> {
    check_matches("triangulation", &points.left, &points.right, 0, finite2, finite2)?;
    points
        .left
        .iter()
        .zip(&points.right)
        .enumerate()
        .map(|(i, (x, xp))| {
            triangulate(cameras, x, xp, iterations).map_err(|e| match e {
                ProjectiveError::AtInfinity { what, camera, .. } => {
                    ProjectiveError::AtInfinity { what, index: i, camera }
                }
                ProjectiveError::NonFinite { what, .. } => ProjectiveError::NonFinite { what, index: i },
                other => other,
            })
        })
        .collect()
}

/// Projective reconstruction from one image pair: `F` (normalised 8-point,
/// optionally Sampson-refined) from all matches, the canonical pair, and the
/// triangulated points.
///
/// The canonical pair is built from `F_n` in Hartley-normalised coordinates
/// and de-normalised, `P_i = T_i^-1 P_i^n`, which keeps the projective frame
/// well scaled; it is still a canonical pair of the pixel `F` up to a 4x4
/// change of frame (the frame is arbitrary anyway).
pub fn reconstruct_two_view(
    points: &StereoPoints,
    settings: &ReconstructionSettings,
) -> Result<(Reconstruction, FundamentalEstimate), ProjectiveError> {
    let est = estimate_fundamental(&points.left, &points.right, settings.fundamental_iterations)?;
    let [p0, p1] = canonical_cameras(&est.f_normalised)?;
    let denorm =
        |t: &nalgebra::Matrix3<f64>, p: &Matrix3x4<f64>| ProjectiveCamera(t.try_inverse().expect("similarity") * p);
    let cameras = [denorm(&est.t_left, &p0.0), denorm(&est.t_right, &p1.0)];
    let pts = triangulate_all(&cameras, points, settings.point_iterations)?;
    Ok((Reconstruction { cameras, points: pts }, est))
}

#[cfg(test)]
mod tests {
    use super::super::tests::{scene, Scene};
    use super::*;
    use rand::SeedableRng;

    fn pm(c: &crate::camera::Camera) -> ProjectiveCamera {
        ProjectiveCamera(c.projection_matrix())
    }

    /// Project then reconstruct: exact noise-free, with the true Euclidean
    /// cameras and with the canonical (projective) ones.
    #[test]
    fn triangulation_round_trip_is_exact() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(20);
        for _ in 0..5 {
            let Scene { object, lab, .. } = scene(&mut rng, 0.0);
            let cams = [pm(&lab.cams[0]), pm(&lab.cams[1])];
            for (i, p) in object.iter().enumerate() {
                let m = triangulate(&cams, &lab.object.left[i], &lab.object.right[i], 5).unwrap();
                let e = (m.xyz() / m.w - p.coords).norm();
                assert!(e < 1e-10, "Euclidean round trip {e} m");
            }
            let (rec, _) = reconstruct_two_view(&lab.object, &ReconstructionSettings::linear()).unwrap();
            for (i, m) in rec.points.iter().enumerate() {
                let a = rec.cameras[0].project(m).unwrap() - lab.object.left[i];
                let b = rec.cameras[1].project(m).unwrap() - lab.object.right[i];
                assert!(a.norm() < 1e-7 && b.norm() < 1e-7, "{a} {b}");
            }
        }
    }

    /// Under noise the refinement does not increase the image distance.
    #[test]
    fn refinement_lowers_reprojection_error() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(21);
        let Scene { lab, .. } = scene(&mut rng, 1.0);
        let (rec, _) = reconstruct_two_view(&lab.object, &ReconstructionSettings::default()).unwrap();
        let cost = |m: &Vector4<f64>, i: usize| {
            (rec.cameras[0].project(m).unwrap() - lab.object.left[i]).norm_squared()
                + (rec.cameras[1].project(m).unwrap() - lab.object.right[i]).norm_squared()
        };
        for i in 0..lab.object.left.len() {
            let lin = triangulate_linear(&rec.cameras, &lab.object.left[i], &lab.object.right[i]).unwrap();
            let refd = triangulate(&rec.cameras, &lab.object.left[i], &lab.object.right[i], 20).unwrap();
            assert!(cost(&refd, i) <= cost(&lin, i) + 1e-12);
        }
    }

    #[test]
    fn degenerate_points_are_reported() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(22);
        let Scene { lab, .. } = scene(&mut rng, 0.0);
        let cams = [pm(&lab.cams[0]), pm(&lab.cams[1])];
        // A point on the baseline images at the two epipoles.
        let c0 = lab.cams[0].world_T_cam.translation.vector;
        let c1 = lab.cams[1].world_T_cam.translation.vector;
        let on_baseline = (c0 * -0.5 + c1 * 1.5).push(1.0);
        let e = cams[0].project(&on_baseline).unwrap();
        let ep = cams[1].project(&on_baseline).unwrap();
        assert!(matches!(
            triangulate_linear(&cams, &e, &ep),
            Err(ProjectiveError::NotUnique { null_dimension: 2, .. })
        ));
        // A point on camera 0's principal plane has no finite image there.
        let r = lab.cams[0].world_T_cam.rotation;
        let on_plane = (c0 + r * nalgebra::Vector3::new(0.3, 0.1, 0.0)).push(1.0);
        assert!(cams[0].project(&on_plane).is_none());
        assert!(matches!(
            triangulate_linear(&cams, &Vector2::new(f64::NAN, 0.0), &ep),
            Err(ProjectiveError::NonFinite { .. })
        ));
    }
}
