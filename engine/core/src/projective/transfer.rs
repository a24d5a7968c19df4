//! Stereo point transfer of the gripper's set-point (the paper's four-step
//! procedure, section "Stereo point transfer"):
//!
//! 1. for each gripper point `B_j`,
//! 2. reconstruct `B^x_j` in the lab rig `x`: `b^x ~ P^x B^x`, `b'^x ~ P'^x B^x`;
//! 3. map it to the runtime rig's frame: `B^y_j ~ H^xy B^x_j`, `H^xy` from the
//!    object points, `A^y_i ~ H^xy A^x_i` (eq. homography-xy);
//! 4. project it with the runtime cameras: `b^y ~ P^y B^y`, `b'^y ~ P'^y B^y`.
//!
//! With one runtime camera, rig `y` pairs lab camera 1 with the runtime
//! camera (the object points seen by both), as the paper suggests
//! ([`transfer_one_camera`]); or the runtime camera is resected directly
//! from the lab reconstruction ([`transfer_by_resection`]).

use super::homography::{homography_3d_linear, refine_homography_3d};
use super::resection::resect_camera;
use super::triangulate::{reconstruct_two_view, ReconstructionSettings};
use super::{ProjectiveCamera, ProjectiveError, Reconstruction, StereoPoints};
use nalgebra::{Matrix4, Vector2, Vector4};

/// Options of the transfer pipelines. Defaults: everything refined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransferSettings {
    /// F and triangulation refinement in both rigs.
    pub reconstruction: ReconstructionSettings,
    /// LM iterations of the `H^xy` refinement (0: linear DLT only).
    pub homography_iterations: usize,
    /// LM iterations of the resection refinement (0: linear DLT only).
    pub resection_iterations: usize,
}

impl Default for TransferSettings {
    /// Refined F (50), points (20), `H^xy` (50) and resection (30).
    fn default() -> Self {
        TransferSettings {
            reconstruction: ReconstructionSettings::default(),
            homography_iterations: 50,
            resection_iterations: 30,
        }
    }
}

impl TransferSettings {
    /// The linear pipeline: 8-point F, DLT triangulation, DLT `H^xy`, DLT
    /// resection.
    pub fn linear() -> Self {
        TransferSettings {
            reconstruction: ReconstructionSettings::linear(),
            homography_iterations: 0,
            resection_iterations: 0,
        }
    }

    /// Linear reconstructions, `H^xy` refined on the runtime images.
    pub fn homography_refined() -> Self {
        TransferSettings { homography_iterations: 50, ..TransferSettings::linear() }
    }
}

/// The result of a transfer, with its intermediate estimates.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoTransfer {
    /// The set-point `s*`: transferred gripper points in rig y's two images.
    pub setpoint: StereoPoints,
    /// `H^xy`, `|H| = 1`.
    pub h_xy: Matrix4<f64>,
    /// The lab reconstruction of the object points (rig x).
    pub lab: Reconstruction,
    /// The lab reconstruction of the gripper points, same frame.
    pub lab_gripper: Vec<Vector4<f64>>,
    /// The runtime reconstruction of the object points (rig y).
    pub runtime: Reconstruction,
}

/// Steps 3-4 given both reconstructions: `H^xy` from `lab.points <->
/// runtime.points` (the object points; linear, then `homography_iterations`
/// of refinement on `runtime_object`, the object's pixels in rig y), then
/// `b^y ~ P^y H^xy B^x` for the `lab_gripper` points (lab frame). Returns
/// the set-point and `H^xy`.
///
/// Both point sets are rescaled to unit projective depth in their rig's
/// first camera ([`ProjectiveCamera::depth_scaled`]) before the DLT, so the
/// result does not depend on either reconstruction's projective frame.
///
/// Errors as [`homography_3d_linear`] / [`refine_homography_3d`], and
/// [`ProjectiveError::AtInfinity`] if a point is on a principal plane (has
/// no finite image in a camera).
pub fn transfer_points(
    lab: &Reconstruction,
    lab_gripper: &[Vector4<f64>],
    runtime: &Reconstruction,
    runtime_object: &StereoPoints,
    homography_iterations: usize,
) -> Result<(StereoPoints, Matrix4<f64>), ProjectiveError> {
    let src = depth_scaled_points("point transfer (lab)", &lab.cameras[0], &lab.points)?;
    let dst = depth_scaled_points("point transfer (runtime)", &runtime.cameras[0], &runtime.points)?;
    let mut h = homography_3d_linear(&src, &dst)?.h;
    if homography_iterations > 0 {
        let r = refine_homography_3d(&h, &src, &runtime.cameras, runtime_object, homography_iterations)?;
        h = r.h;
    }
    let mut setpoint = StereoPoints::default();
    for (index, b) in lab_gripper.iter().enumerate() {
        let by = h * b;
        for (camera, out) in [&mut setpoint.left, &mut setpoint.right].into_iter().enumerate() {
            let px = runtime.cameras[camera].project(&by).ok_or(ProjectiveError::AtInfinity {
                what: "point transfer",
                index,
                camera,
            })?;
            out.push(px);
        }
    }
    Ok((setpoint, h))
}

fn depth_scaled_points(
    what: &'static str,
    camera: &ProjectiveCamera,
    points: &[Vector4<f64>],
) -> Result<Vec<Vector4<f64>>, ProjectiveError> {
    points
        .iter()
        .enumerate()
        .map(|(index, p)| camera.depth_scaled(p).ok_or(ProjectiveError::AtInfinity { what, index, camera: 0 }))
        .collect()
}

/// Lab reconstruction from the object and gripper matches together (F uses
/// all of them); returns it split into object and gripper points.
fn lab_reconstruction(
    lab_object: &StereoPoints,
    lab_gripper: &StereoPoints,
    settings: &ReconstructionSettings,
) -> Result<(Reconstruction, Vec<Vector4<f64>>), ProjectiveError> {
    let all = StereoPoints {
        left: [lab_object.left.as_slice(), lab_gripper.left.as_slice()].concat(),
        right: [lab_object.right.as_slice(), lab_gripper.right.as_slice()].concat(),
    };
    if lab_object.left.len() != lab_object.right.len() || lab_gripper.left.len() != lab_gripper.right.len() {
        return Err(ProjectiveError::LengthMismatch {
            what: "lab reconstruction",
            first: lab_object.left.len() + lab_gripper.left.len(),
            second: lab_object.right.len() + lab_gripper.right.len(),
        });
    }
    let (mut rec, _) = reconstruct_two_view(&all, settings)?;
    let gripper = rec.points.split_off(lab_object.left.len());
    Ok((rec, gripper))
}

/// The whole transfer between two stereo rigs: lab observations of object
/// and gripper points (both images), runtime observations of the object
/// points (both images) -> the gripper set-point in both runtime images.
///
/// # Example
///
/// The paper's section 4 without noise: a lab rig sees 12 object points
/// and 4 gripper points in their grasp; at runtime another rig, with other
/// intrinsics and other poses, sees the object alone, moved. No camera's
/// calibration is used, and the transferred set-point is where the gripper
/// would be seen in the runtime images, to 1e-6 px.
///
/// ```
/// use nalgebra::{Isometry3, Point3, Vector3};
/// use vgrasp_core::camera::{Camera, Intrinsics};
/// use vgrasp_core::projective::transfer::{transfer_stereo, TransferSettings};
/// use vgrasp_core::projective::StereoPoints;
/// let object: Vec<Point3<f64>> = (0..12)
///     .map(|i| { let t = i as f64; Point3::new(0.08 * (1.3 * t).sin(), 0.08 * (0.7 * t).cos(), 0.06 * (2.1 * t).sin()) })
///     .collect();
/// let grip = [Point3::new(0.04, 0.0, 0.12), Point3::new(-0.04, 0.0, 0.12), Point3::new(0.0, 0.05, 0.13), Point3::new(0.0, -0.05, 0.14)];
/// let rig = |fx: f64, eyes: [[f64; 3]; 2]| {
///     let k = Intrinsics::new(fx, 0.95 * fx, 320.0, 240.0, 640.0, 480.0).unwrap();
///     eyes.map(|e| Camera::look_at(k, &Point3::from(e), &Point3::origin(), &Vector3::z()).unwrap())
/// };
/// let images = |cams: &[Camera; 2], points: &[Point3<f64>]| StereoPoints {
///     left: points.iter().map(|p| cams[0].project_world(p).unwrap()).collect(),
///     right: points.iter().map(|p| cams[1].project_world(p).unwrap()).collect(),
/// };
/// let lab = rig(900.0, [[1.0, 0.3, 0.5], [0.9, -0.4, 0.6]]);
/// let runtime = rig(1400.0, [[0.2, 1.1, 0.7], [-0.6, 0.9, 0.5]]);
/// let moved = Isometry3::new(Vector3::new(0.03, -0.02, 0.01), Vector3::new(0.0, 0.0, 0.4));
/// let moved_object: Vec<_> = object.iter().map(|p| moved * p).collect();
/// let moved_grip: Vec<_> = grip.iter().map(|p| moved * p).collect();
/// let t = transfer_stereo(&images(&lab, &object), &images(&lab, &grip), &images(&runtime, &moved_object),
///                         &TransferSettings::default()).unwrap();
/// let truth = images(&runtime, &moved_grip);
/// for (got, want) in t.setpoint.left.iter().zip(&truth.left).chain(t.setpoint.right.iter().zip(&truth.right)) {
///     assert!((got - want).norm() < 1e-6, "{got} vs {want}");
/// }
/// ```
pub fn transfer_stereo(
    lab_object: &StereoPoints,
    lab_gripper: &StereoPoints,
    runtime_object: &StereoPoints,
    settings: &TransferSettings,
) -> Result<StereoTransfer, ProjectiveError> {
    let (lab, lab_gripper) = lab_reconstruction(lab_object, lab_gripper, &settings.reconstruction)?;
    let (runtime, _) = reconstruct_two_view(runtime_object, &settings.reconstruction)?;
    let (setpoint, h_xy) =
        transfer_points(&lab, &lab_gripper, &runtime, runtime_object, settings.homography_iterations)?;
    Ok(StereoTransfer { setpoint, h_xy, lab, lab_gripper, runtime })
}

/// One runtime camera, paired with lab camera 1 as rig y (the paper's
/// "combine the runtime camera with any one of the two other cameras"):
/// rig y's images are `lab_object.left` and `runtime_object`. The set-point
/// in the runtime camera is `setpoint.right`; `setpoint.left` re-predicts
/// the gripper in lab camera 1.
pub fn transfer_one_camera(
    lab_object: &StereoPoints,
    lab_gripper: &StereoPoints,
    runtime_object: &[Vector2<f64>],
    settings: &TransferSettings,
) -> Result<StereoTransfer, ProjectiveError> {
    let rig_y = StereoPoints { left: lab_object.left.clone(), right: runtime_object.to_vec() };
    transfer_stereo(lab_object, lab_gripper, &rig_y, settings)
}

/// The direct route for one runtime camera: resect it from the lab
/// reconstruction of the object points (`a^rt_i ~ P^rt A^x_i`, >= 6 points,
/// linear then refined), then project the lab gripper points,
/// `b^rt_j ~ P^rt B^x_j`.
pub fn transfer_by_resection(
    lab_object: &StereoPoints,
    lab_gripper: &StereoPoints,
    runtime_object: &[Vector2<f64>],
    settings: &TransferSettings,
) -> Result<Vec<Vector2<f64>>, ProjectiveError> {
    let (lab, gripper) = lab_reconstruction(lab_object, lab_gripper, &settings.reconstruction)?;
    let src = depth_scaled_points("resection transfer", &lab.cameras[0], &lab.points)?;
    let cam = resect_camera(&src, runtime_object, settings.resection_iterations)?.camera;
    gripper
        .iter()
        .enumerate()
        .map(|(index, b)| {
            cam.project(b).ok_or(ProjectiveError::AtInfinity { what: "resection transfer", index, camera: 0 })
        })
        .collect()
}
