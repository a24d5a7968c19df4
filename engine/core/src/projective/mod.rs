//! Calibration-free grasp transfer (paper section "Projective invariant
//! object/gripper alignment"): epipolar geometry, projective reconstruction
//! with an uncalibrated camera pair, the 4x4 homography `H^xy` between two
//! reconstructions, and stereo point transfer of the gripper's set-point.
//!
//! The pipeline, with `x` the lab (learning) rig and `y` the runtime rig:
//!
//! ```text
//! m ~ P^x M^x,  m' ~ P'^x M^x                 (eq. proj-rec-x)  reconstruction in rig x
//! A^y_i ~ H^xy A^x_i                          (eq. homography-xy) from >= 5 object points
//! B^y_j ~ H^xy B^x_j                          step 3 of the transfer procedure
//! b^y_j ~ P^y B^y_j,  b'^y_j ~ P'^y B^y_j     step 4: the set-point s* in rig y's images
//! ```
//!
//! The maximum-likelihood alternative ([`bundle`]): one projective bundle
//! adjustment over both rigs' cameras, the object and gripper points and all
//! frames, then `b^y ~ P^y B` with the refined runtime cameras; [`study`]
//! compares the estimators in seeded Monte-Carlo trials.
//!
//! Every DLT is conditioned first: image points by Hartley's isotropic
//! normalisation, homogeneous 3-D point sets by whitening ([`normalise`]).
//! Null vectors come from a Jacobi eigen-decomposition of `A^T A` (not from
//! nalgebra's SVD, see [`linalg`]).
//!
//! Conventions: image points are pixels `Vector2<f64>`; projective 3-D points
//! are homogeneous `Vector4<f64>` (any scale, any sign); a camera is a 3x4
//! matrix defined up to scale. Misuse (too few points, NaN, mismatched sizes)
//! and configurations that determine no unique answer are errors
//! ([`ProjectiveError`]); refinements report their costs before and after.

pub mod bundle;
pub mod fundamental;
pub mod homography;
pub mod linalg;
pub mod normalise;
pub mod ransac;
pub mod resection;
pub mod study;
pub mod transfer;
pub mod triangulate;

#[cfg(test)]
mod tests;

pub use bundle::{
    bundle_adjust, bundle_adjust_with_motion, mean_frames, mean_stereo, ml_setpoint, refine_setpoint,
    refine_setpoint_same_rig, reprojection_cost, setpoint_init, setpoint_observations, BundleAdjustment,
    BundleSettings, BundleStatus, MlSetpoint, Observation, RigMotion, RuntimeFrames, SameRigInit, SetpointInit,
};
pub use fundamental::{
    canonical_cameras, epipoles, estimate_fundamental, fundamental_8point, refine_fundamental_sampson, sampson_cost,
    FundamentalEstimate, SampsonRefinement,
};
pub use homography::{
    homography_2d, homography_3d_linear, refine_homography_3d, HomographyEstimate, HomographyRefinement,
};
pub use normalise::{hartley_2d, whitening_3d};
pub use ransac::{fundamental_7point, ransac_fundamental, RansacSettings, RobustFundamental};
pub use resection::{refine_camera, resect_camera, resect_camera_linear, CameraResection};
pub use study::{
    accuracy_study, run_study, EstimatorStats, StudyCell, StudyConfig, StudyReport, StudySpec, GRIPPER_POINTS,
};
pub use transfer::{
    transfer_by_resection, transfer_one_camera, transfer_points, transfer_stereo, StereoTransfer, TransferSettings,
};
pub use triangulate::{reconstruct_two_view, triangulate, triangulate_all, triangulate_linear, ReconstructionSettings};

use nalgebra::{Matrix3x4, Matrix4, Vector2, Vector4};

/// Relative size below which the third homogeneous coordinate of a
/// projection counts as zero (the point is on the camera's principal plane,
/// its image is at infinity).
pub const AT_INFINITY_TOL: f64 = 1e-12;

/// Errors of the projective estimators. `what` names the estimator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProjectiveError {
    /// Fewer points (matches, cameras, frames) than the estimator needs, e.g. 8 for `F`,
    /// 5 for `H^xy`, 6 for a resection.
    #[error("{what}: needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// The estimator.
        what: &'static str,
        /// The minimum count.
        needed: usize,
        /// The count given.
        got: usize,
    },
    /// Two lists that must correspond one to one have different lengths.
    #[error("{what}: {first} points against {second} (the sets must correspond one to one)")]
    LengthMismatch {
        /// The estimator.
        what: &'static str,
        /// Length of the first list.
        first: usize,
        /// Length of the second list.
        second: usize,
    },
    /// A NaN or infinite coordinate (or an all-zero homogeneous point).
    #[error("{what}: point {index} has a non-finite coordinate")]
    NonFinite {
        /// The estimator.
        what: &'static str,
        /// Index of the offending point (or camera, observation).
        index: usize,
    },
    /// The DLT system `A h = 0` has a numerical null space of dimension > 1
    /// (relative tolerance [`linalg::NULL_TOL`]): the data do not fix the answer.
    #[error("{what} is not unique: the DLT null space has dimension {null_dimension} ({why})")]
    NotUnique {
        /// The estimator.
        what: &'static str,
        /// Numerical dimension of the null space.
        null_dimension: usize,
        /// The configuration that causes it.
        why: &'static str,
    },
    /// With exactly 5 points for `H^xy`, four of them are coplanar in one set.
    #[error("{what}: points {points:?} of the {set} set are coplanar (five basis points must be in general position)")]
    NotInGeneralPosition {
        /// The estimator.
        what: &'static str,
        /// `"source"` or `"target"`.
        set: &'static str,
        /// Indices of the four coplanar points.
        points: [usize; 4],
    },
    /// The condition number of a (normalised) system is above the estimator's limit.
    #[error("{what}: ill-conditioned system, condition number {condition:.3e} > {limit:.1e}")]
    IllConditioned {
        /// The estimator.
        what: &'static str,
        /// The condition number found (infinite if the system is not positive definite).
        condition: f64,
        /// The limit it exceeds.
        limit: f64,
    },
    /// The input admits no valid answer (coincident or coplanar points, `F` of rank < 2,
    /// a singular `H`, an SVD that did not converge, ...).
    #[error("{what} is degenerate: {why}")]
    Degenerate {
        /// The estimator.
        what: &'static str,
        /// The degeneracy.
        why: &'static str,
    },
    /// A point is on a camera's principal plane, `|(P M)_3| <= AT_INFINITY_TOL |P| |M|`:
    /// its image is at infinity.
    #[error("{what}: point {index} lies on the principal plane of camera {camera} (its image is at infinity)")]
    AtInfinity {
        /// The estimator.
        what: &'static str,
        /// Index of the point.
        index: usize,
        /// Index of the camera (0 left, 1 right of a pair; in the bundle, its index in the camera list).
        camera: usize,
    },
}

/// An uncalibrated (projective) camera: `m ~ P M`, `P` 3x4 up to scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectiveCamera(pub Matrix3x4<f64>);

impl ProjectiveCamera {
    /// Projects a homogeneous point to pixels, `(p1.M / p3.M, p2.M / p3.M)`.
    /// `None` when `|p3.M| <= AT_INFINITY_TOL |P| |M|` (the point is on the
    /// principal plane; its image is at infinity) or the input is not finite.
    #[inline]
    pub fn project(&self, point: &Vector4<f64>) -> Option<Vector2<f64>> {
        let h = self.0 * point;
        let scale = self.0.norm() * point.norm();
        if !(h.z.abs() > AT_INFINITY_TOL * scale) || !h.iter().all(|c| c.is_finite()) {
            return None;
        }
        Some(Vector2::new(h.x / h.z, h.y / h.z))
    }

    /// `M` rescaled to unit projective depth, `(P M)_3 = 1`. The scale is
    /// independent of the projective frame (`(P G^-1)(G M) = P M`), which
    /// makes it the per-point weight of the frame-invariant DLTs. `None` if
    /// the point is on the principal plane.
    #[inline]
    pub fn depth_scaled(&self, point: &Vector4<f64>) -> Option<Vector4<f64>> {
        let z = self.0.row(2).transpose().dot(point);
        let scale = self.0.norm() * point.norm();
        (z.abs() > AT_INFINITY_TOL * scale && z.is_finite()).then(|| point / z)
    }

    /// The same camera after the change of projective frame `M -> H M`:
    /// `P H^-1` (so that `(P H^-1)(H M) = P M`). `None` if `H` is singular.
    pub fn transformed(&self, h: &Matrix4<f64>) -> Option<ProjectiveCamera> {
        h.try_inverse().map(|hi| ProjectiveCamera(self.0 * hi))
    }
}

/// Image observations of the same points in the two images of a rig
/// (`left[i] <-> right[i]`), in pixels.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StereoPoints {
    /// Pixels `m_i` in the left image.
    pub left: Vec<Vector2<f64>>,
    /// Pixels `m'_i` in the right image.
    pub right: Vec<Vector2<f64>>,
}

impl StereoPoints {
    /// Number of matches (the shorter side if the lengths differ).
    pub fn len(&self) -> usize {
        self.left.len().min(self.right.len())
    }

    /// Whether there are no matches.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The matches whose `keep` flag is set, in order (`keep` one flag per
    /// match).
    pub fn select(&self, keep: &[bool]) -> StereoPoints {
        let pick = |v: &[Vector2<f64>]| v.iter().zip(keep).filter(|(_, &k)| k).map(|(p, _)| *p).collect();
        StereoPoints { left: pick(&self.left), right: pick(&self.right) }
    }
}

/// A projective reconstruction: a camera pair and points in the pair's
/// projective frame (eq. proj-rec-x), known up to a 4x4 homography.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    /// The pair `(P, P')` (left, right), e.g. the canonical `P = [I | 0]`, `P' = [[e']x F | e']`.
    pub cameras: [ProjectiveCamera; 2],
    /// Homogeneous points `M` in the pair's projective frame.
    pub points: Vec<Vector4<f64>>,
}

impl Reconstruction {
    /// The same reconstruction in another projective frame: cameras
    /// `P -> P H^-1`, points `M -> H M`. Image projections are unchanged.
    /// `None` if `H` is singular.
    pub fn transformed(&self, h: &Matrix4<f64>) -> Option<Reconstruction> {
        Some(Reconstruction {
            cameras: [self.cameras[0].transformed(h)?, self.cameras[1].transformed(h)?],
            points: self.points.iter().map(|p| h * p).collect(),
        })
    }
}

/// Checks two point lists for equal length, a minimum count and finiteness.
pub(crate) fn check_matches<A, B>(
    what: &'static str,
    first: &[A],
    second: &[B],
    needed: usize,
    finite_a: impl Fn(&A) -> bool,
    finite_b: impl Fn(&B) -> bool,
) -> Result<(), ProjectiveError> {
    if first.len() != second.len() {
        return Err(ProjectiveError::LengthMismatch { what, first: first.len(), second: second.len() });
    }
    if first.len() < needed {
        return Err(ProjectiveError::TooFewPoints { what, needed, got: first.len() });
    }
    for (index, (a, b)) in first.iter().zip(second).enumerate() {
        if !finite_a(a) || !finite_b(b) {
            return Err(ProjectiveError::NonFinite { what, index });
        }
    }
    Ok(())
}

pub(crate) fn finite2(p: &Vector2<f64>) -> bool {
    p.iter().all(|c| c.is_finite())
}

pub(crate) fn finite4(p: &Vector4<f64>) -> bool {
    p.iter().all(|c| c.is_finite()) && p.norm() > 0.0
}
