//! Planning a grasp with an uncalibrated stereo rig and transferring it into
//! runtime cameras as an image set-point (paper section 4).
//!
//! Two sides, kept apart:
//!
//! * the **simulator** side ([`observe`]) turns the scene's truth into what
//!   cameras see: noisy pixels of the object points and of the gripper
//!   markers, over several frames;
//! * the **estimation** side ([`GraspPlan`], [`transfer`]) works from those
//!   pixels alone: no intrinsics, no poses. A plan is the lab rig's images of
//!   the object and of the gripper aligned with it, which is all the
//!   projective alignment needs (the gripper points' projective coordinates
//!   in an object-centred basis are implicit in them). The set-point follows
//!   from the runtime images of the object by the paper's four-step transfer.
//!
//! Several frames of the same static scene are averaged per point (the mean
//! of K noisy observations is the ML estimate of the noise-free pixel under
//! Gaussian noise, with sigma / sqrt(K)).

use crate::camera::{CameraError, PixelNoise};
use crate::projective::{
    ml_setpoint, transfer_by_resection, transfer_one_camera, transfer_stereo, BundleSettings, ProjectiveError,
    RuntimeFrames, StereoPoints, TransferSettings,
};
use crate::world::Sensor;

mod features;
mod photos;
mod planned;
pub use features::{match_lab, photograph, LabFeatures, LabMatching, LabPhotos};
use nalgebra::{Isometry3, Point3, Vector2};
pub use photos::{plan_from_photographs, tag_corners_in};
pub use planned::{plan_grasp, Approach, LabTruth, PlannedGrasp, RuntimeCameras, PLAN_FORMAT};
use rand::Rng;

/// Errors of grasp planning and transfer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraspError {
    /// Simulator side: a point cannot be projected (it is behind the
    /// camera).
    #[error("{what} point {index} in camera {camera}: {source}")]
    Projection {
        /// Which points: `"object"` or `"gripper"`.
        what: &'static str,
        /// Index of the point.
        index: usize,
        /// Name of the camera (`"lab left"`, `"runtime"`, ...).
        camera: &'static str,
        /// Why the projection failed.
        source: CameraError,
    },
    /// Simulator side: a point's noise-free pixel is outside the image.
    #[error("{what} point {index} at ({u:.1}, {v:.1}) px is outside camera {camera}'s image")]
    OutsideImage {
        /// Which points: `"object"` or `"gripper"`.
        what: &'static str,
        /// Index of the point.
        index: usize,
        /// Name of the camera (`"lab left"`, `"runtime"`, ...).
        camera: &'static str,
        /// Its pixel column, px.
        u: f64,
        /// Its pixel row, px.
        v: f64,
    },
    /// A frame count of 0 or more than [`MAX_FRAMES`].
    #[error("{frames} frames: need 1 to 10000")]
    Frames {
        /// The frame count given.
        frames: usize,
    },
    /// The runtime images do not hold as many object points as the plan.
    #[error("the plan saw {plan} object points, the runtime {runtime}")]
    ObjectMismatch {
        /// Object points in the plan.
        plan: usize,
        /// Object points in the runtime images.
        runtime: usize,
    },
    /// A projective estimator of the transfer failed.
    #[error("transfer: {0}")]
    Projective(#[from] ProjectiveError),
    /// The estimator does not handle these runtime cameras (resection with
    /// a stereo rig).
    #[error("estimator '{0}' is not available for this configuration")]
    Unsupported(&'static str),
    /// An approach with a zero axis, or a distance that is not finite and
    /// positive.
    #[error("{0}")]
    Approach(String),
    /// Planning from photographs: a tag not found, or photographs that
    /// cannot be read for tags.
    #[error("{0}")]
    Photograph(String),
    /// A transferred gripper point falls outside its runtime camera's image,
    /// so the set-point cannot be reached.
    #[error("transferred gripper point {index} at ({u:.1}, {v:.1}) px is outside the {camera} camera's image")]
    SetpointOutside {
        /// Index of the point (over the phase's markers).
        index: usize,
        /// Its pixel column, px.
        u: f64,
        /// Its pixel row, px.
        v: f64,
        /// The runtime camera and the phase, e.g. `"runtime left (grasp)"`.
        camera: String,
    },
    /// A plan file that cannot be read.
    #[error("{0}")]
    File(String),
    /// The lab rig's images give no projective reconstruction: too few
    /// points, every point on one plane with the markers, or two cameras
    /// sharing a centre. Refused when the grasp is planned, as the paper
    /// reconstructs the lab scene then.
    #[error("the lab rig cannot reconstruct the scene from its {points} point matches: {source}; {hint}")]
    Lab {
        /// Object points and marker points matched between the lab images.
        points: usize,
        /// Why the reconstruction failed.
        source: ProjectiveError,
        /// What to change.
        hint: &'static str,
    },
    /// One homography maps one lab image onto the other: the points lie on
    /// one plane, or the two lab cameras share a centre.
    #[error(
        "the lab rig's {points} point matches fit one homography within {rms_px:.2} px: no parallax fixes its \
         epipolar geometry (the points lie on one plane, or the two lab cameras share a centre); move a camera \
         or use a solid object"
    )]
    LabFlat {
        /// Matches between the lab images.
        points: usize,
        /// The homography's RMS transfer error, px.
        rms_px: f64,
    },
    /// The lab's own features: the photographs or their matches give no
    /// epipolar geometry.
    #[error("{0}")]
    Features(String),
}

/// How the set-point is estimated (script names `"linear"`, `"h_refined"`,
/// `"resection"`, `"ml"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// 8-point F, DLT triangulation, DLT `H^xy`.
    Linear,
    /// Refined F and points, `H^xy` refined on the runtime images (default).
    HRefined,
    /// One runtime camera only: resect it from the lab reconstruction of the
    /// object points, then project the lab gripper points.
    Resection,
    /// Maximum likelihood: a projective bundle adjustment over every camera
    /// of both setups, the object and gripper points and all the image
    /// observations, started from the linear pipeline (the default).
    Ml,
}

impl Estimator {
    /// The estimator this name selects.
    pub fn get(self) -> &'static dyn SetpointEstimator {
        match self {
            Estimator::Linear => &LinearTransfer,
            Estimator::HRefined => &RefinedTransfer,
            Estimator::Resection => &ResectionTransfer,
            Estimator::Ml => &MaximumLikelihood,
        }
    }
}

/// A way to turn a plan and the runtime images of the object into the
/// set-point: the gripper points' pixels in each runtime camera.
///
/// Contract: `runtime` holds as many object points as `plan.object`, in the
/// same order ([`transfer`] checks it); the result has one pixel list per
/// runtime camera (left then right for a rig), each with every gripper point
/// of the plan in order. Pixels only: an estimator is given no intrinsics
/// and no pose.
pub trait SetpointEstimator: Sync {
    /// The script name (`"ml"`, `"h_refined"`, ...).
    fn name(&self) -> &'static str;
    /// The set-point in each runtime camera.
    fn setpoint(&self, plan: &GraspPlan, runtime: &RuntimeView) -> Result<Vec<Vec<Vector2<f64>>>, GraspError>;
}

/// 8-point F, DLT triangulation, DLT `H^xy` (paper section 4, linear).
#[derive(Debug, Clone, Copy)]
pub struct LinearTransfer;

/// Refined F and points, `H^xy` refined on the runtime images.
#[derive(Debug, Clone, Copy)]
pub struct RefinedTransfer;

/// One runtime camera: resected from the lab reconstruction of the object
/// points, then the lab gripper points projected.
#[derive(Debug, Clone, Copy)]
pub struct ResectionTransfer;

/// A projective bundle adjustment over every camera of both setups, the
/// object and gripper points and all the observations, started from the
/// linear pipeline.
#[derive(Debug, Clone, Copy)]
pub struct MaximumLikelihood;

impl SetpointEstimator for LinearTransfer {
    fn name(&self) -> &'static str {
        "linear"
    }
    fn setpoint(&self, plan: &GraspPlan, runtime: &RuntimeView) -> Result<Vec<Vec<Vector2<f64>>>, GraspError> {
        two_step(plan, runtime, &TransferSettings::linear())
    }
}

impl SetpointEstimator for RefinedTransfer {
    fn name(&self) -> &'static str {
        "h_refined"
    }
    fn setpoint(&self, plan: &GraspPlan, runtime: &RuntimeView) -> Result<Vec<Vec<Vector2<f64>>>, GraspError> {
        two_step(plan, runtime, &TransferSettings::default())
    }
}

impl SetpointEstimator for ResectionTransfer {
    fn name(&self) -> &'static str {
        "resection"
    }
    fn setpoint(&self, plan: &GraspPlan, runtime: &RuntimeView) -> Result<Vec<Vec<Vector2<f64>>>, GraspError> {
        let RuntimeView::Single { pixels, lab, .. } = runtime else {
            return Err(GraspError::Unsupported("resection (one runtime camera only)"));
        };
        let (object, gripper) = paired_with(plan, *lab);
        Ok(vec![transfer_by_resection(&object, &gripper, pixels, &TransferSettings::default())?])
    }
}

impl SetpointEstimator for MaximumLikelihood {
    fn name(&self) -> &'static str {
        "ml"
    }
    fn setpoint(&self, plan: &GraspPlan, runtime: &RuntimeView) -> Result<Vec<Vec<Vector2<f64>>>, GraspError> {
        let settings = TransferSettings::default();
        // K frames averaged are, for the bundle adjustment, K observations
        // of their mean (the same minimum): replicate to keep the weights.
        let lab_object = vec![plan.object.clone(); plan.frames];
        let lab_gripper = vec![plan.gripper.clone(); plan.frames];
        let bundle = BundleSettings::default();
        let ml = match runtime {
            RuntimeView::Stereo { pixels, frames } => {
                let f = vec![pixels.clone(); (*frames).max(1)];
                ml_setpoint(&lab_object, &lab_gripper, RuntimeFrames::Stereo(&f), &settings, &bundle)?
            }
            RuntimeView::Single { pixels, frames, .. } => {
                let f = vec![pixels.clone(); (*frames).max(1)];
                ml_setpoint(&lab_object, &lab_gripper, RuntimeFrames::OneCamera(&f), &settings, &bundle)?
            }
        };
        Ok(ml.setpoint)
    }
}

/// The lab images with the chosen lab camera first (the one a single
/// runtime camera is paired with).
fn paired_with(plan: &GraspPlan, lab: LabCamera) -> (StereoPoints, StereoPoints) {
    let swap = |s: &StereoPoints| StereoPoints { left: s.right.clone(), right: s.left.clone() };
    match lab {
        LabCamera::Left => (plan.object.clone(), plan.gripper.clone()),
        LabCamera::Right => (swap(&plan.object), swap(&plan.gripper)),
    }
}

/// The paper's four-step transfer (reconstruct, align by `H^xy`, project)
/// into a runtime rig or one runtime camera.
fn two_step(
    plan: &GraspPlan,
    runtime: &RuntimeView,
    settings: &TransferSettings,
) -> Result<Vec<Vec<Vector2<f64>>>, GraspError> {
    match runtime {
        RuntimeView::Stereo { pixels, .. } => {
            let t = transfer_stereo(&plan.object, &plan.gripper, pixels, settings)?;
            Ok(vec![t.setpoint.left, t.setpoint.right])
        }
        RuntimeView::Single { pixels, lab, .. } => {
            let (object, gripper) = paired_with(plan, *lab);
            let t = transfer_one_camera(&object, &gripper, pixels, settings)?;
            Ok(vec![t.setpoint.right])
        }
    }
}

/// Most frames one observation averages (a runaway guard).
pub const MAX_FRAMES: usize = 10_000;

/// A lab whose two images one homography maps onto each other within this
/// (RMS, px) has no parallax to fix its epipolar geometry.
pub const MIN_PARALLAX_PX: f64 = 1.0;

/// Simulator side: what `sensor` sees of `points_world` over `frames`
/// frames, averaged per point. Errors if a point is behind the camera or
/// outside the image (the noise-free projection decides).
pub fn observe<R: Rng + ?Sized>(
    sensor: &Sensor,
    camera_name: &'static str,
    what: &'static str,
    points_world: &[Point3<f64>],
    frames: usize,
    rng: &mut R,
) -> Result<Vec<Vector2<f64>>, GraspError> {
    if frames == 0 || frames > MAX_FRAMES {
        return Err(GraspError::Frames { frames });
    }
    let k = &sensor.camera.intrinsics;
    let mut out = Vec::with_capacity(points_world.len());
    for (index, p) in points_world.iter().enumerate() {
        let px = sensor.project_world(p).map_err(|source| GraspError::Projection {
            what,
            index,
            camera: camera_name,
            source,
        })?;
        if !k.contains(&px) {
            return Err(GraspError::OutsideImage { what, index, camera: camera_name, u: px.x, v: px.y });
        }
        out.push(px);
    }
    average_noise(&sensor.noise, &mut out, frames, rng);
    Ok(out)
}

/// Replaces each pixel by the mean of `frames` noisy observations of it.
fn average_noise<R: Rng + ?Sized>(noise: &PixelNoise, pixels: &mut [Vector2<f64>], frames: usize, rng: &mut R) {
    if noise.sigma() == 0.0 {
        return;
    }
    for px in pixels.iter_mut() {
        let mut sum = Vector2::zeros();
        for _ in 0..frames {
            let mut x = *px;
            noise.apply(rng, &mut x);
            sum += x;
        }
        *px = sum / frames as f64;
    }
}

/// A planned grasp: the lab rig's images (averaged over the learning frames)
/// of the object points and of the gripper markers aligned with the object.
/// Purely projective: no camera parameter, no pose.
#[derive(Debug, Clone)]
pub struct GraspPlan {
    /// The lab rig's images of the object points, px.
    pub object: StereoPoints,
    /// The lab rig's images of the gripper markers aligned with the object
    /// (with an approach: the grasp's, then the pre-grasp's), px.
    pub gripper: StereoPoints,
    /// Matches the lab found between its images ([`match_lab`], the ones
    /// that agree on `F`), px; empty when it found none. They fix the lab's
    /// epipolar geometry with the object and gripper points: the transfer
    /// reconstructs them beside the gripper points and drops them from the
    /// set-point.
    pub features: StereoPoints,
    /// Learning frames averaged.
    pub frames: usize,
}

/// Simulator side: the lab rig observes the object points and the markers at
/// the grasp pose; `features` are matches the lab found itself (empty for
/// none). Refused when the lab's matches give no projective reconstruction.
pub fn plan<R: Rng + ?Sized>(
    lab: [&Sensor; 2],
    object_world: &[Point3<f64>],
    gripper_world: &[Point3<f64>],
    frames: usize,
    features: StereoPoints,
    rng: &mut R,
) -> Result<GraspPlan, GraspError> {
    let object = StereoPoints {
        left: observe(lab[0], "lab left", "object", object_world, frames, rng)?,
        right: observe(lab[1], "lab right", "object", object_world, frames, rng)?,
    };
    let gripper = StereoPoints {
        left: observe(lab[0], "lab left", "gripper", gripper_world, frames, rng)?,
        right: observe(lab[1], "lab right", "gripper", gripper_world, frames, rng)?,
    };
    GraspPlan::checked(object, gripper, features, frames)
}

impl GraspPlan {
    /// A plan from the lab's images of the object points, the gripper's
    /// markers and its own matches, checked as the transfer will use it:
    /// refused when the lab's reconstruction cannot be made (too few
    /// points, a plane, two cameras sharing a centre) or is flat.
    pub fn checked(
        object: StereoPoints,
        gripper: StereoPoints,
        features: StereoPoints,
        frames: usize,
    ) -> Result<GraspPlan, GraspError> {
        // The lab's reconstruction, as the transfer will make it: F from every
        // match, then the points (a lab that cannot give one is refused here,
        // not at the first set-point).
        let all = StereoPoints {
            left: [object.left.as_slice(), gripper.left.as_slice(), features.left.as_slice()].concat(),
            right: [object.right.as_slice(), gripper.right.as_slice(), features.right.as_slice()].concat(),
        };
        if let Err(source) = vgrasp_core::projective::reconstruct_two_view(&all, &Default::default()) {
            let hint = match source {
            ProjectiveError::TooFewPoints { .. } => "give the object more feature points",
            ProjectiveError::NotUnique { .. } => {
                "the points lie on one plane, or the two lab cameras share a centre: move a camera or use a solid object"
            }
            _ => "check the lab cameras and the points they see",
        };
            return Err(GraspError::Lab { points: all.left.len(), source, hint });
        }
        // With noise the DLT no longer sees a plane or a shared centre: one
        // homography mapping one lab image onto the other says it.
        let (_, rms_px) = vgrasp_core::projective::homography_2d(&all.left, &all.right)?;
        if rms_px < MIN_PARALLAX_PX {
            return Err(GraspError::LabFlat { points: all.left.len(), rms_px });
        }
        Ok(GraspPlan { object, gripper, features, frames })
    }
}

/// Which lab camera a single runtime camera is paired with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabCamera {
    /// The lab rig's left camera.
    Left,
    /// The lab rig's right camera.
    Right,
}

/// The runtime images of the object points (averaged over `frames`).
#[derive(Debug, Clone)]
pub enum RuntimeView {
    /// A runtime stereo rig: the set-point comes out in both images.
    Stereo {
        /// The rig's images of the object points, px.
        pixels: StereoPoints,
        /// Frames averaged.
        frames: usize,
    },
    /// One runtime camera, combined with one lab camera (the ML estimator
    /// uses both lab cameras).
    Single {
        /// The camera's image of the object points, px.
        pixels: Vec<Vector2<f64>>,
        /// The lab camera it is paired with.
        lab: LabCamera,
        /// Frames averaged.
        frames: usize,
    },
}

/// Estimation side: the set-point, one pixel list per runtime camera, by
/// `estimator` ([`Estimator::get`] for the built-in ones).
///
/// A plan's [`GraspPlan::features`] reach the estimator as more gripper
/// points (reconstructed in the lab, so they weigh on its `F` and, for the
/// ML estimator, on its cameras); their transferred pixels are dropped.
pub fn transfer(
    plan: &GraspPlan,
    runtime: &RuntimeView,
    estimator: &dyn SetpointEstimator,
) -> Result<Vec<Vec<Vector2<f64>>>, GraspError> {
    let m = plan.object.len();
    let seen = match runtime {
        RuntimeView::Stereo { pixels, .. } => pixels.len(),
        RuntimeView::Single { pixels, .. } => pixels.len(),
    };
    if seen != m {
        return Err(GraspError::ObjectMismatch { plan: m, runtime: seen });
    }
    if plan.features.is_empty() {
        return estimator.setpoint(plan, runtime);
    }
    let n = plan.gripper.len();
    let extended = GraspPlan {
        object: plan.object.clone(),
        gripper: StereoPoints {
            left: [plan.gripper.left.as_slice(), plan.features.left.as_slice()].concat(),
            right: [plan.gripper.right.as_slice(), plan.features.right.as_slice()].concat(),
        },
        features: StereoPoints::default(),
        frames: plan.frames,
    };
    let mut px = estimator.setpoint(&extended, runtime)?;
    px.iter_mut().for_each(|p| p.truncate(n));
    Ok(px)
}

/// The true pose of the gripper at the grasp, for evaluation only: the lab's
/// object-to-gripper alignment carried onto the object's runtime pose.
pub fn true_goal(
    world_T_obj_lab: &Isometry3<f64>,
    world_T_grip_lab: &Isometry3<f64>,
    world_T_obj_runtime: &Isometry3<f64>,
) -> Isometry3<f64> {
    world_T_obj_runtime * world_T_obj_lab.inverse() * world_T_grip_lab
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics};
    use nalgebra::{UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};

    /// A 640x480 camera at `eye` looking at `at` (also the plan file's tests').
    pub(super) fn sensor(fx: f64, fy: f64, cx: f64, cy: f64, eye: [f64; 3], at: [f64; 3], sigma: f64) -> Sensor {
        let k = Intrinsics::new(fx, fy, cx, cy, 640.0, 480.0).unwrap();
        let camera = Camera::look_at(k, &eye.into(), &at.into(), &Vector3::z()).unwrap();
        Sensor::new(camera, PixelNoise::new(sigma).unwrap())
    }

    struct Scene {
        object: Vec<Point3<f64>>,
        markers: Vec<Point3<f64>>,
        world_T_obj_lab: Isometry3<f64>,
        world_T_grip_lab: Isometry3<f64>,
        world_T_obj_rt: Isometry3<f64>,
    }

    fn scene(rng: &mut rand::rngs::StdRng) -> Scene {
        let object = (0..16)
            .map(|_| Point3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)))
            .collect();
        let h = 0.04;
        let markers = vec![
            Point3::new(h, h, h),
            Point3::new(h, -h, -h),
            Point3::new(-h, h, -h),
            Point3::new(-h, -h, h),
            Point3::new(h, h, -h),
            Point3::new(-h, -h, -h),
        ];
        let world_T_obj_lab = Isometry3::new(Vector3::new(0.6, 0.0, 0.1), Vector3::new(0.0, 0.0, 0.3));
        let world_T_grip_lab = world_T_obj_lab * Isometry3::translation(0.0, 0.0, 0.16);
        let world_T_obj_rt = Isometry3::from_parts(
            Vector3::new(0.55, 0.08, 0.1).into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.6),
        );
        Scene { object, markers, world_T_obj_lab, world_T_grip_lab, world_T_obj_rt }
    }

    fn world(pose: &Isometry3<f64>, pts: &[Point3<f64>]) -> Vec<Point3<f64>> {
        pts.iter().map(|p| pose * p).collect()
    }

    /// Noise-free, the transferred set-point is the true image of the
    /// markers at the true grasp, whatever the runtime camera's intrinsics.
    #[test]
    fn noise_free_transfer_is_exact() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let s = scene(&mut rng);
        let lab = [
            sensor(1200.0, 1100.0, 320.0, 240.0, [1.5, 0.3, 0.9], [0.6, 0.0, 0.1], 0.0),
            sensor(900.0, 950.0, 300.0, 250.0, [1.4, -0.3, 1.0], [0.6, 0.0, 0.1], 0.0),
        ];
        let plan = plan(
            [&lab[0], &lab[1]],
            &world(&s.world_T_obj_lab, &s.object),
            &world(&s.world_T_grip_lab, &s.markers),
            1,
            StereoPoints::default(),
            &mut rng,
        )
        .unwrap();
        let goal = true_goal(&s.world_T_obj_lab, &s.world_T_grip_lab, &s.world_T_obj_rt);
        let rt = sensor(1500.0, 1000.0, 256.0, 230.0, [0.1, 1.1, 0.8], [0.55, 0.05, 0.1], 0.0);
        let rt2 = sensor(800.0, 820.0, 330.0, 220.0, [0.0, 0.8, 1.0], [0.55, 0.05, 0.1], 0.0);
        let object_rt = world(&s.world_T_obj_rt, &s.object);
        let truth = |sensor: &Sensor| -> Vec<Vector2<f64>> {
            world(&goal, &s.markers).iter().map(|p| sensor.camera.project_world(p).unwrap()).collect()
        };
        let single = observe(&rt, "runtime", "object", &object_rt, 1, &mut rng).unwrap();
        for (est, lab_cam) in [
            (Estimator::HRefined, LabCamera::Left),
            (Estimator::Linear, LabCamera::Right),
            (Estimator::Resection, LabCamera::Left),
            (Estimator::Ml, LabCamera::Left),
        ] {
            let sp =
                transfer(&plan, &RuntimeView::Single { pixels: single.clone(), lab: lab_cam, frames: 1 }, est.get())
                    .unwrap();
            for (a, b) in sp[0].iter().zip(&truth(&rt)) {
                assert!((a - b).norm() < 1e-6, "{est:?}: {a} vs {b}");
            }
        }
        let stereo = StereoPoints {
            left: single.clone(),
            right: observe(&rt2, "runtime right", "object", &object_rt, 1, &mut rng).unwrap(),
        };
        for est in [Estimator::HRefined, Estimator::Ml] {
            let sp = transfer(&plan, &RuntimeView::Stereo { pixels: stereo.clone(), frames: 1 }, est.get()).unwrap();
            for (c, sensor) in [&rt, &rt2].iter().enumerate() {
                for (a, b) in sp[c].iter().zip(&truth(sensor)) {
                    assert!((a - b).norm() < 1e-6, "{est:?} camera {c}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn frames_average_the_noise_and_errors_are_clear() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let s = sensor(1000.0, 1000.0, 320.0, 240.0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1.0);
        let p = [Point3::new(0.0, 0.0, 0.0)];
        let exact = s.camera.project_world(&p[0]).unwrap();
        let mut spread = |frames| {
            let mut sum = 0.0;
            for _ in 0..400 {
                sum += (observe(&s, "c", "object", &p, frames, &mut rng).unwrap()[0] - exact).norm_squared();
            }
            (sum / 800.0).sqrt()
        };
        let (one, ten) = (spread(1), spread(10));
        assert!((one - 1.0).abs() < 0.1 && (ten - 1.0 / 10f64.sqrt()).abs() < 0.05, "{one} {ten}");
        let behind = observe(&s, "c", "object", &[Point3::new(2.0, 0.0, 0.0)], 1, &mut rng);
        assert!(matches!(behind, Err(GraspError::Projection { .. })));
        let outside = observe(&s, "c", "object", &[Point3::new(0.0, 5.0, 0.0)], 1, &mut rng);
        assert!(matches!(outside, Err(GraspError::OutsideImage { .. })));
        assert!(matches!(observe(&s, "c", "object", &p, 0, &mut rng), Err(GraspError::Frames { .. })));
        assert!(matches!(observe(&s, "c", "object", &p, 1 << 40, &mut rng), Err(GraspError::Frames { .. })));
    }
}
