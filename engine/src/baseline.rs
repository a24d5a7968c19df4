//! The calibrated look-then-move baseline the paper's closed loop is
//! measured against (issue 12): a calibrated stereo rig triangulates the
//! object, the grasp is computed in the robot's base frame through the
//! *nominal* camera-to-base transform, and the arm moves there open-loop on
//! its *nominal* kinematics ([`crate::sim::move_arm`]).
//!
//! ```text
//! X_j      = triangulate(P_left, P_right, x_j, x'_j)     nominal calibration, DLT
//! world_T_obj = argmin sum_j |world_T_obj M_j - X_j|^2   rigid fit (Kabsch), M_j the object model
//! base_T_goal = base_T_world world_T_obj obj_T_grip      nominal base placement
//! ```
//!
//! Every calibration error (intrinsics, camera poses, base placement,
//! kinematics) goes straight into the grasp; only the image noise is
//! averaged down. The closed loop never uses any of them but the marker
//! model and the nominal intrinsics of the law.

use crate::camera::Camera;
use crate::projective::{linalg, triangulate_linear, ProjectiveCamera, StereoPoints};
use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};

/// Errors of the baseline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaselineError {
    /// The model and the observed points do not correspond one to one (or
    /// the left and right images have different counts).
    #[error("{model} model points for {seen} observed ones")]
    Mismatch {
        /// Points in the model.
        model: usize,
        /// Points observed (triangulated, or in the images).
        seen: usize,
    },
    /// Fewer than 3 points for the rigid fit.
    #[error("a rigid fit needs 3 points not on a line, got {0}")]
    TooFewPoints(usize),
    /// A point could not be triangulated, or lies at infinity.
    #[error("triangulation of point {index}: {why}")]
    Triangulation {
        /// Index of the point.
        index: usize,
        /// Why it failed.
        why: String,
    },
    /// The SVD of the rigid fit failed or the points are collinear.
    #[error("the rigid fit is degenerate (collinear points)")]
    Degenerate,
}

/// The rigid motion `a_T_b` that best maps `b` points onto `a` points in
/// least squares (Kabsch: the SVD of the centred cross-covariance, a
/// reflection refused by flipping the last singular direction).
pub fn rigid_fit(a: &[Point3<f64>], b: &[Point3<f64>]) -> Result<Isometry3<f64>, BaselineError> {
    if a.len() != b.len() {
        return Err(BaselineError::Mismatch { model: b.len(), seen: a.len() });
    }
    if a.len() < 3 {
        return Err(BaselineError::TooFewPoints(a.len()));
    }
    let n = a.len() as f64;
    let ca = a.iter().fold(nalgebra::Vector3::zeros(), |s, p| s + p.coords) / n;
    let cb = b.iter().fold(nalgebra::Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (pa, pb) in a.iter().zip(b) {
        h += (pb.coords - cb) * (pa.coords - ca).transpose();
    }
    let (u, s, v) = linalg::svd(&DMatrix::from_column_slice(3, 3, h.as_slice())).ok_or(BaselineError::Degenerate)?;
    if !(s[1] > 1e-12 * s[0].max(1e-300)) {
        return Err(BaselineError::Degenerate);
    }
    let (u, v) = (Matrix3::from_fn(|i, j| u[(i, j)]), Matrix3::from_fn(|i, j| v[(i, j)]));
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::from(ca - rot * cb), rot))
}

/// The object's pose in the world from a calibrated rig's images of its
/// points (`model`, object frame): DLT triangulation with the rig's
/// (nominal) cameras, then [`rigid_fit`].
pub fn locate_object(
    rig: [&Camera; 2],
    pixels: &StereoPoints,
    model: &[Point3<f64>],
) -> Result<Isometry3<f64>, BaselineError> {
    if pixels.len() != model.len() || pixels.left.len() != pixels.right.len() {
        return Err(BaselineError::Mismatch { model: model.len(), seen: pixels.len() });
    }
    let cams = [ProjectiveCamera(rig[0].projection_matrix()), ProjectiveCamera(rig[1].projection_matrix())];
    let mut world = Vec::with_capacity(model.len());
    for (index, (x, x_prime)) in pixels.left.iter().zip(&pixels.right).enumerate() {
        let m = triangulate_linear(&cams, x, x_prime)
            .map_err(|e| BaselineError::Triangulation { index, why: e.to_string() })?;
        if !(m[3].abs() > 1e-12) {
            return Err(BaselineError::Triangulation { index, why: "the point is at infinity".into() });
        }
        world.push(Point3::new(m[0] / m[3], m[1] / m[3], m[2] / m[3]));
    }
    rigid_fit(&world, model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};

    #[test]
    fn rigid_fit_recovers_a_motion_and_refuses_a_line() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let b: Vec<Point3<f64>> = (0..10)
            .map(|_| Point3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)))
            .collect();
        let a_T_b = Isometry3::new(Vector3::new(0.3, -1.0, 2.0), Vector3::new(2.5, -0.4, 1.1));
        let a: Vec<Point3<f64>> = b.iter().map(|p| a_T_b * p).collect();
        let fit = rigid_fit(&a, &b).unwrap();
        assert!((fit.to_homogeneous() - a_T_b.to_homogeneous()).amax() < 1e-12);
        let line: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        assert_eq!(rigid_fit(&line, &line), Err(BaselineError::Degenerate));
        assert!(matches!(rigid_fit(&a[..2], &b[..2]), Err(BaselineError::TooFewPoints(2))));
    }

    /// With the true calibration and no noise the object is found exactly;
    /// a camera pose error shifts it.
    #[test]
    fn locate_object_is_exact_with_the_true_calibration() {
        let k = Intrinsics::new(1000.0, 1000.0, 320.0, 240.0, 640.0, 480.0).unwrap();
        let at = Point3::new(0.6, 0.0, 0.1);
        let left = Camera::look_at(k, &Point3::new(1.4, 0.4, 0.9), &at, &Vector3::z()).unwrap();
        let right = Camera::look_at(k, &Point3::new(1.3, -0.4, 1.0), &at, &Vector3::z()).unwrap();
        let model: Vec<Point3<f64>> = (0..12)
            .map(|i| Point3::new(0.1 * (i as f64 * 0.7).sin(), 0.1 * (i as f64 * 1.3).cos(), 0.01 * i as f64))
            .collect();
        let world_T_obj = Isometry3::new(Vector3::new(0.6, 0.05, 0.1), Vector3::new(0.0, 0.0, 0.4));
        let see = |c: &Camera| model.iter().map(|m| c.project_world(&(world_T_obj * m)).unwrap()).collect::<Vec<_>>();
        let pixels = StereoPoints { left: see(&left), right: see(&right) };
        let found = locate_object([&left, &right], &pixels, &model).unwrap();
        assert!((found.to_homogeneous() - world_T_obj.to_homogeneous()).amax() < 1e-9);
        let off = Camera { world_T_cam: Isometry3::translation(0.005, 0.0, 0.0) * left.world_T_cam, ..left };
        let shifted = locate_object([&off, &right], &pixels, &model).unwrap();
        let moved = (shifted.translation.vector - world_T_obj.translation.vector).norm();
        assert!(moved > 1e-3, "a 5 mm camera error moved the object {moved} m");
    }
}
