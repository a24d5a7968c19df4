//! The accuracy study of the set-point estimators: seeded, deterministic
//! Monte-Carlo trials over random scenes, reporting the set-point error in
//! pixels (median and 90th percentile over trials of each trial's mean error
//! over the gripper points and runtime images) for
//!
//! * `linear`: 8-point F, DLT triangulation, DLT `H^xy` (or DLT resection);
//! * `h_refined`: the same with `H^xy` refined on the runtime images;
//! * `ml`: the projective bundle adjustment over both rigs
//!   ([`super::bundle`]), started from `h_refined`;
//! * `floor`: the lab's own noise on the gripper alone (true cameras: the
//!   gripper triangulated in the lab rig, projected in the runtime cameras).
//!
//! Scene: `m` object points uniform in a 20 cm cube at the origin, 6 gripper
//! points 12 cm above it (`x, y` in +-5 cm, `z` in 11-13 cm); rigs look at
//! the scene from 0.9-1.1 m (elevation 20-60 deg, any azimuth), baselines
//! 20-40 cm, `fx, fy` in 800-1600 independently, principal point at the
//! centre of a 512 px image; Gaussian noise `sigma` on every pixel.
//!
//! Configurations:
//! * (a) [`StudyConfig::TwoRigs`]: independent lab and runtime rigs. The
//!   runtime F needs >= 8 object points: linear and H-refined are n/a for
//!   `m < 8`; the ML start then resects each runtime camera (>= 6 points),
//!   so `m = 5` is n/a for every estimator.
//! * (b) [`StudyConfig::SameRigMoved`]: the lab rig at runtime, the object
//!   (and the grasp) moved on the table: 10-30 deg about the vertical axis
//!   through its centre and up to 5 cm horizontally. The rig is known to be the same, so
//!   the runtime object points are triangulated with the lab's own projective
//!   cameras (no runtime F; `m >= 5` works) and `b^y = P^x H^xy B^x`. The ML
//!   ties the runtime cameras to the lab's, `P^x_c M` with one unknown 4x4
//!   `M` started at `H^xy` ([`super::refine_setpoint_same_rig`]), so it
//!   runs from `m = 5` too.
//! * (c) [`StudyConfig::OneCameraMoved`]: one runtime camera which is lab
//!   camera 1, object moved as in (b) (the paper's experiment). Linear and
//!   H-refined pair lab camera 1 with the runtime camera
//!   ([`super::transfer_one_camera`], F from the object points: `m >= 8`);
//!   the ML start resects the runtime camera (`m >= 6`).
//!
//! With `K` frames the lab observes the aligned scene `K` times and the
//! runtime camera(s) the object `K` times (fresh noise each): linear and
//! H-refined use the frame means, the ML takes every frame as residuals.
//!
//! Measured (release, 400 trials per cell, seed 1; `m = 20`, sigma 0.5 px;
//! per-trial median / pooled per-point median, px) against the prototype's
//! figures, which match the pooled statistic:
//!
//! | config | K  | linear      | H-refined   | ML          | floor       | prototype ML |
//! |--------|----|-------------|-------------|-------------|-------------|--------------|
//! | (a)    | 1  | 2.81 / 2.54 | 2.26 / 2.12 | 1.87 / 1.63 | 1.47 / 1.22 | 1.64 (floor 1.27) |
//! | (b)    | 1  | 1.79 / 1.73 | 1.13 / 1.06 | 1.05 / 0.96 | 0.72 / 0.63 | 0.80 |
//! | (c)    | 1  | 2.00 / 1.92 | 1.14 / 1.09 | 1.06 / 1.01 | 0.66 / 0.59 | 1.01 |
//! | (a)    | 10 | 0.87 / 0.81 | 0.71 / 0.65 | 0.62 / 0.54 | 0.48 / 0.40 | 0.51 |
//! | (b)    | 10 | 0.54 / 0.53 | 0.35 / 0.33 | 0.32 / 0.30 | 0.22 / 0.19 | 0.29 |
//! | (c)    | 10 | 0.64 / 0.64 | 0.36 / 0.35 | 0.35 / 0.32 | 0.21 / 0.19 | 0.29 |
//!
//! Each trial draws its scene from `StdRng::seed_from_u64` of a hash of
//! `(seed, cell, trial)`, so a cell's figures do not depend on which other
//! cells run.

use super::bundle::{
    refine_setpoint, refine_setpoint_same_rig, setpoint_init, BundleSettings, RuntimeFrames, SameRigInit, SetpointInit,
};
use super::transfer::{transfer_one_camera, transfer_points, transfer_stereo, TransferSettings};
use super::triangulate::{reconstruct_two_view, triangulate_all, ReconstructionSettings};
use super::{ProjectiveCamera, ProjectiveError, Reconstruction, StereoPoints};
use crate::camera::{Camera, Intrinsics, PixelNoise};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::f64::consts::PI;

/// The three scenarios of the study (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum StudyConfig {
    /// (a) two independent rigs.
    TwoRigs,
    /// (b) the lab rig at runtime, object moved.
    SameRigMoved,
    /// (c) one runtime camera (lab camera 1), object moved.
    OneCameraMoved,
}

/// Error statistics of one estimator in one cell (px). `median_px` and
/// `p90_px` are `None` ("n/a") when no trial could run; `note` says why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatorStats {
    /// Median over trials of each trial's mean set-point error, px.
    pub median_px: Option<f64>,
    /// 90th percentile over trials of the same, px.
    pub p90_px: Option<f64>,
    /// One-sided 95 % upper confidence bounds on the median and on the 90th
    /// percentile (order statistics, [`crate::stats::quantile_bounds`]), px.
    pub median_upper_px: Option<f64>,
    /// See [`Self::median_upper_px`].
    pub p90_upper_px: Option<f64>,
    /// Median over all transferred points of all trials (pooled), px.
    pub median_point_px: Option<f64>,
    /// Trials that produced a set-point.
    pub trials: usize,
    /// Trials where the estimator returned an error (degenerate draw).
    pub failures: usize,
    /// Why the estimator cannot run in this cell (too few object points), if so.
    pub note: Option<&'static str>,
}

/// One configuration of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyCell {
    /// The scenario.
    pub config: StudyConfig,
    /// Object points `m`.
    pub object_points: usize,
    /// Gaussian pixel noise `sigma`, px.
    pub sigma_px: f64,
    /// Learning frames `K` (and as many runtime frames).
    pub frames: usize,
    /// `linear`: 8-point F, DLT triangulation, DLT `H^xy` (or DLT resection).
    pub linear: EstimatorStats,
    /// `h_refined`: the linear pipeline with `H^xy` refined on the runtime images.
    pub h_refined: EstimatorStats,
    /// `ml`: the projective bundle adjustment over both rigs.
    pub ml: EstimatorStats,
    /// `floor`: the lab's own noise on the gripper alone (true cameras).
    pub floor: EstimatorStats,
}

/// The whole study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyReport {
    /// Trials per cell.
    pub trials: usize,
    /// Base seed of the study.
    pub seed: u64,
    /// Gripper points per scene ([`GRIPPER_POINTS`]).
    pub gripper_points: usize,
    /// One cell per grid point, ordered by config, `m`, `sigma`, `K`.
    pub cells: Vec<StudyCell>,
}

/// The grid of a study. [`StudySpec::full`] is the published grid.
#[derive(Debug, Clone, PartialEq)]
pub struct StudySpec {
    /// The scenarios to run.
    pub configs: Vec<StudyConfig>,
    /// The object point counts `m`.
    pub object_points: Vec<usize>,
    /// The pixel noise levels `sigma`, px.
    pub sigmas: Vec<f64>,
    /// The frame counts `K`.
    pub frames: Vec<usize>,
    /// Trials per cell.
    pub trials: usize,
    /// Base seed of the per-trial RNGs.
    pub seed: u64,
}

impl StudySpec {
    /// All configurations, `m` in {5, 8, 12, 16, 20}, sigma in {0.25, 0.5,
    /// 1.0} px, `K` in {1, 10}.
    pub fn full(trials: usize, seed: u64) -> Self {
        StudySpec {
            configs: vec![StudyConfig::TwoRigs, StudyConfig::SameRigMoved, StudyConfig::OneCameraMoved],
            object_points: vec![5, 8, 12, 16, 20],
            sigmas: vec![0.25, 0.5, 1.0],
            frames: vec![1, 10],
            trials,
            seed,
        }
    }

    /// The quick mode for tests: the target cells only (`m = 20`, sigma
    /// 0.5, `K` in {1, 10}) and `m = 5`, few trials.
    pub fn quick(trials: usize, seed: u64) -> Self {
        StudySpec { object_points: vec![5, 20], sigmas: vec![0.5], ..StudySpec::full(trials, seed) }
    }
}

/// Number of gripper points of the study scenes.
pub const GRIPPER_POINTS: usize = 6;

/// The full study ([`StudySpec::full`]); `progress(done, total)` after every
/// trial.
pub fn accuracy_study(trials: usize, seed: u64, progress: &mut dyn FnMut(usize, usize)) -> StudyReport {
    run_study(&StudySpec::full(trials, seed), progress)
}

/// Runs the study over `spec`'s grid; `progress(done, total)` after every
/// trial (`total` = cells x trials).
pub fn run_study(spec: &StudySpec, progress: &mut dyn FnMut(usize, usize)) -> StudyReport {
    let mut grid = Vec::new();
    for &config in &spec.configs {
        for &m in &spec.object_points {
            for &sigma in &spec.sigmas {
                for &k in &spec.frames {
                    grid.push((config, m, sigma, k));
                }
            }
        }
    }
    let total = grid.len() * spec.trials;
    let mut done = 0;
    let mut cells = Vec::new();
    for &(config, m, sigma, k) in &grid {
        let mut errors: [Vec<f64>; 4] = Default::default();
        let mut pooled: [Vec<f64>; 4] = Default::default();
        let mut failures = [0usize; 4];
        for trial in 0..spec.trials {
            let key = cell_key(spec.seed, config, m, sigma, k, trial);
            let mut rng = StdRng::seed_from_u64(key);
            let out = run_trial(&mut rng, config, m, sigma, k);
            for (i, e) in out.into_iter().enumerate() {
                match e {
                    Outcome::Error(v, points) => {
                        errors[i].push(v);
                        pooled[i].extend(points);
                    }
                    Outcome::Failed => failures[i] += 1,
                    Outcome::NotApplicable => {}
                }
            }
            done += 1;
            progress(done, total);
        }
        let notes = not_applicable(config, m);
        let [lin, href, ml, floor] = errors;
        let [p0, p1, p2, p3] = pooled;
        let [f0, f1, f2, f3] = failures;
        cells.push(StudyCell {
            config,
            object_points: m,
            sigma_px: sigma,
            frames: k,
            linear: stats(lin, p0, f0, notes[0]),
            h_refined: stats(href, p1, f1, notes[1]),
            ml: stats(ml, p2, f2, notes[2]),
            floor: stats(floor, p3, f3, None),
        });
    }
    StudyReport { trials: spec.trials, seed: spec.seed, gripper_points: GRIPPER_POINTS, cells }
}

/// Why an estimator cannot run (`[linear, h_refined, ml]`), `None` if it can.
fn not_applicable(config: StudyConfig, m: usize) -> [Option<&'static str>; 3] {
    const F: &str = "the runtime F needs >= 8 object points";
    const BA: &str = "each runtime camera needs >= 6 object points (resection / BA)";
    match config {
        StudyConfig::TwoRigs => [(m < 8).then_some(F), (m < 8).then_some(F), (m < 6).then_some(BA)],
        StudyConfig::SameRigMoved => [None, None, None],
        StudyConfig::OneCameraMoved => [(m < 8).then_some(F), (m < 8).then_some(F), (m < 6).then_some(BA)],
    }
}

fn stats(mut e: Vec<f64>, mut points: Vec<f64>, failures: usize, note: Option<&'static str>) -> EstimatorStats {
    e.sort_by(f64::total_cmp);
    points.sort_by(f64::total_cmp);
    let q = |e: &[f64], p: f64| (!e.is_empty()).then(|| crate::stats::sorted_quantile(e, p));
    let upper = |p: f64| crate::stats::quantile_bounds(&e, p, 0.95).and_then(|b| b.upper);
    EstimatorStats {
        median_px: q(&e, 0.5),
        p90_px: q(&e, 0.9),
        median_upper_px: upper(0.5),
        p90_upper_px: upper(0.9),
        median_point_px: q(&points, 0.5),
        trials: e.len(),
        failures,
        note,
    }
}

fn cell_key(seed: u64, config: StudyConfig, m: usize, sigma: f64, k: usize, trial: usize) -> u64 {
    // SplitMix64-style mixing of the cell's coordinates.
    let mut h = seed ^ 0x9e37_79b9_7f4a_7c15;
    for v in [config as u64, m as u64, sigma.to_bits(), k as u64, trial as u64] {
        h = (h ^ v).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h ^= h >> 31;
        h = h.wrapping_mul(0x94d0_49bb_1331_11eb);
        h ^= h >> 29;
    }
    h
}

/// A set-point per runtime camera, `[camera][gripper point]`.
type Setpoints = Vec<Vec<Vector2<f64>>>;

/// The ML start of a trial.
enum Start {
    Free(SetpointInit),
    SameRig(SameRigInit),
}

enum Outcome {
    /// Per-trial mean error and the per-point errors.
    Error(f64, Vec<f64>),
    Failed,
    NotApplicable,
}

impl Outcome {
    fn from(r: Result<Vec<f64>, ProjectiveError>, applicable: bool) -> Outcome {
        match (applicable, r) {
            (false, _) => Outcome::NotApplicable,
            (true, Ok(e)) => Outcome::Error(e.iter().sum::<f64>() / e.len() as f64, e),
            (true, Err(_)) => Outcome::Failed,
        }
    }
}

/// A study scene: true points and cameras (world = object frame at the
/// grasp; runtime cameras already include the object's motion).
pub(crate) struct StudyScene {
    pub object: Vec<Point3<f64>>,
    pub gripper: Vec<Point3<f64>>,
    pub lab: [Camera; 2],
    pub runtime: Vec<Camera>,
}

fn random_intrinsics(rng: &mut StdRng) -> Intrinsics {
    Intrinsics::new(rng.random_range(800.0..=1600.0), rng.random_range(800.0..=1600.0), 256.0, 256.0, 512.0, 512.0)
        .expect("valid intrinsics")
}

fn random_rig(rng: &mut StdRng, look: Point3<f64>) -> [Camera; 2] {
    let az = rng.random_range(0.0..2.0 * PI);
    let el = rng.random_range(20f64.to_radians()..60f64.to_radians());
    let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let centre = look + d * rng.random_range(0.9..=1.1);
    let side = Vector3::z().cross(&d).normalize() * (0.5 * rng.random_range(0.2..=0.4));
    let mut cam = |eye: Point3<f64>| {
        let target = look + Vector3::from_fn(|_, _| rng.random_range(-0.02..0.02));
        Camera::look_at(random_intrinsics(rng), &eye, &target, &Vector3::z()).expect("eye away from the scene")
    };
    [cam(centre - side), cam(centre + side)]
}

/// The object's motion between learning and runtime, a table-top move:
/// 10-30 deg (either sign) about the vertical axis through the object's
/// centre, then up to 5 cm along `x` and `y`.
fn random_motion(rng: &mut StdRng) -> Isometry3<f64> {
    let sign = if rng.random::<f64>() < 0.5 { -1.0 } else { 1.0 };
    let angle = sign * rng.random_range(10f64.to_radians()..=30f64.to_radians());
    let t = Vector3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), 0.0);
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle))
}

/// Camera seeing the scene after the object moved by `d`: `world_T_cam' =
/// d^-1 world_T_cam` (points stay in the object frame).
fn after_motion(cam: &Camera, d: &Isometry3<f64>) -> Camera {
    Camera { intrinsics: cam.intrinsics, world_T_cam: d.inverse() * cam.world_T_cam }
}

pub(crate) fn study_scene(rng: &mut StdRng, config: StudyConfig, m: usize) -> StudyScene {
    let object: Vec<Point3<f64>> =
        (0..m).map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)))).collect();
    let gripper: Vec<Point3<f64>> = (0..GRIPPER_POINTS)
        .map(|_| {
            Point3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), rng.random_range(0.11..0.13))
        })
        .collect();
    let look = Point3::new(0.0, 0.0, 0.06);
    let lab = random_rig(rng, look);
    let runtime = match config {
        StudyConfig::TwoRigs => random_rig(rng, look).to_vec(),
        StudyConfig::SameRigMoved => {
            let d = random_motion(rng);
            lab.iter().map(|c| after_motion(c, &d)).collect()
        }
        StudyConfig::OneCameraMoved => vec![after_motion(&lab[0], &random_motion(rng))],
    };
    StudyScene { object, gripper, lab, runtime }
}

fn observe(cam: &Camera, pts: &[Point3<f64>], noise: &PixelNoise, rng: &mut StdRng) -> Vec<Vector2<f64>> {
    pts.iter()
        .map(|p| {
            let mut px = cam.project_world(p).expect("scene point in front of the camera");
            noise.apply(rng, &mut px);
            px
        })
        .collect()
}

/// `K` noisy frames: lab object, lab gripper (stereo), runtime object per
/// runtime camera (`[camera][frame][point]`).
pub(crate) struct StudyFrames {
    pub lab_object: Vec<StereoPoints>,
    pub lab_gripper: Vec<StereoPoints>,
    pub runtime: Vec<Vec<Vec<Vector2<f64>>>>,
}

pub(crate) fn study_frames(s: &StudyScene, k: usize, noise: &PixelNoise, rng: &mut StdRng) -> StudyFrames {
    let mut f = StudyFrames { lab_object: vec![], lab_gripper: vec![], runtime: vec![Vec::new(); s.runtime.len()] };
    for _ in 0..k {
        f.lab_object.push(StereoPoints {
            left: observe(&s.lab[0], &s.object, noise, rng),
            right: observe(&s.lab[1], &s.object, noise, rng),
        });
        f.lab_gripper.push(StereoPoints {
            left: observe(&s.lab[0], &s.gripper, noise, rng),
            right: observe(&s.lab[1], &s.gripper, noise, rng),
        });
        for (c, cam) in s.runtime.iter().enumerate() {
            f.runtime[c].push(observe(cam, &s.object, noise, rng));
        }
    }
    f
}

/// Per-point errors `|b_est - b_true|` over all runtime images.
fn point_errors(estimate: &[Vec<Vector2<f64>>], truth: &[Vec<Vector2<f64>>]) -> Vec<f64> {
    estimate.iter().zip(truth).flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).norm())).collect()
}

fn means(frames: &[Vec<Vector2<f64>>]) -> Vec<Vector2<f64>> {
    super::bundle::mean_frames(frames).expect("frames of equal length")
}

/// One trial: per-point set-point errors `[linear, h_refined, ml, floor]`.
fn run_trial(rng: &mut StdRng, config: StudyConfig, m: usize, sigma: f64, k: usize) -> [Outcome; 4] {
    let scene = study_scene(rng, config, m);
    let noise = PixelNoise::new(sigma).expect("sigma >= 0");
    let f = study_frames(&scene, k, &noise, rng);
    let none = PixelNoise::none();
    let truth: Vec<Vec<Vector2<f64>>> = scene.runtime.iter().map(|c| observe(c, &scene.gripper, &none, rng)).collect();
    let lab_object = super::bundle::mean_stereo(&f.lab_object).expect("frames");
    let lab_gripper = super::bundle::mean_stereo(&f.lab_gripper).expect("frames");
    let runtime: Vec<Vec<Vector2<f64>>> = f.runtime.iter().map(|fr| means(fr)).collect();
    let applicable = not_applicable(config, m).map(|n| n.is_none());

    let floor = {
        let cams = scene.lab.map(|c| ProjectiveCamera(c.projection_matrix()));
        triangulate_all(&cams, &lab_gripper, 20).and_then(|g| {
            let est: Option<Vec<Vec<Vector2<f64>>>> = scene
                .runtime
                .iter()
                .map(|c| g.iter().map(|b| ProjectiveCamera(c.projection_matrix()).project(b)).collect())
                .collect();
            est.map(|e| point_errors(&e, &truth)).ok_or(ProjectiveError::AtInfinity {
                what: "floor",
                index: 0,
                camera: 0,
            })
        })
    };

    // Linear and H-refined set-points, and the ML start (from H-refined).
    let mut ml_start: Option<Start> = None;
    let mut linear_href = [
        Err(ProjectiveError::Degenerate { what: "study", why: "not run" }),
        Err(ProjectiveError::Degenerate { what: "study", why: "not run" }),
    ];
    for (slot, settings) in [TransferSettings::linear(), TransferSettings::homography_refined()].iter().enumerate() {
        if !applicable[slot] {
            continue;
        }
        let r: Result<(Setpoints, Option<Start>), ProjectiveError> = match config {
            StudyConfig::TwoRigs => {
                let ro = StereoPoints { left: runtime[0].clone(), right: runtime[1].clone() };
                transfer_stereo(&lab_object, &lab_gripper, &ro, settings).map(|t| {
                    let init = SetpointInit {
                        lab_cameras: t.lab.cameras,
                        runtime_cameras: t.runtime.cameras.iter().map(|c| ProjectiveCamera(c.0 * t.h_xy)).collect(),
                        object: t.lab.points.clone(),
                        gripper: t.lab_gripper.clone(),
                    };
                    (vec![t.setpoint.left, t.setpoint.right], Some(Start::Free(init)))
                })
            }
            StudyConfig::SameRigMoved => same_rig_transfer(&lab_object, &lab_gripper, &runtime, settings)
                .map(|(sp, init)| (sp, Some(Start::SameRig(init)))),
            StudyConfig::OneCameraMoved => transfer_one_camera(&lab_object, &lab_gripper, &runtime[0], settings)
                .map(|t| (vec![t.setpoint.right], None)),
        };
        linear_href[slot] = r.map(|(sp, init)| {
            if slot == 1 {
                ml_start = init;
            }
            point_errors(&sp, &truth)
        });
    }
    let ml = if applicable[2] {
        let start = match (ml_start, config) {
            (Some(s), _) => Ok(s),
            (None, StudyConfig::OneCameraMoved) => setpoint_init(
                &f.lab_object,
                &f.lab_gripper,
                RuntimeFrames::OneCamera(&f.runtime[0]),
                &TransferSettings::homography_refined(),
            )
            .map(Start::Free),
            (None, _) => {
                let frames: Vec<StereoPoints> = (0..k)
                    .map(|i| StereoPoints { left: f.runtime[0][i].clone(), right: f.runtime[1][i].clone() })
                    .collect();
                setpoint_init(
                    &f.lab_object,
                    &f.lab_gripper,
                    RuntimeFrames::Stereo(&frames),
                    &TransferSettings::homography_refined(),
                )
                .map(Start::Free)
            }
        };
        let settings = BundleSettings::default();
        start
            .and_then(|s| match s {
                Start::Free(s) => refine_setpoint(&s, &f.lab_object, &f.lab_gripper, &f.runtime, &settings),
                Start::SameRig(s) => {
                    let frames: Vec<StereoPoints> = (0..k)
                        .map(|i| StereoPoints { left: f.runtime[0][i].clone(), right: f.runtime[1][i].clone() })
                        .collect();
                    refine_setpoint_same_rig(&s, &f.lab_object, &f.lab_gripper, &frames, &settings)
                }
            })
            .map(|ml| point_errors(&ml.setpoint, &truth))
    } else {
        Err(ProjectiveError::Degenerate { what: "study", why: "not applicable" })
    };
    let [lin, href] = linear_href;
    [
        Outcome::from(lin, applicable[0]),
        Outcome::from(href, applicable[1]),
        Outcome::from(ml, applicable[2]),
        Outcome::from(floor, true),
    ]
}

/// Config (b): the runtime object points triangulated with the lab's own
/// projective cameras (same rig), `H^xy` between the two reconstructions,
/// `b^y_c = P^x_c H^xy B^x`. Returns the set-point and the ML start
/// (the rig motion `M = H^xy`).
fn same_rig_transfer(
    lab_object: &StereoPoints,
    lab_gripper: &StereoPoints,
    runtime: &[Vec<Vector2<f64>>],
    settings: &TransferSettings,
) -> Result<(Setpoints, SameRigInit), ProjectiveError> {
    let m = lab_object.left.len();
    let all = StereoPoints {
        left: [lab_object.left.clone(), lab_gripper.left.clone()].concat(),
        right: [lab_object.right.clone(), lab_gripper.right.clone()].concat(),
    };
    let rs: ReconstructionSettings = settings.reconstruction;
    let (mut lab, _) = reconstruct_two_view(&all, &rs)?;
    let gripper = lab.points.split_off(m);
    let ro = StereoPoints { left: runtime[0].clone(), right: runtime[1].clone() };
    let rt_points = triangulate_all(&lab.cameras, &ro, rs.point_iterations)?;
    let rt = Reconstruction { cameras: lab.cameras, points: rt_points };
    let (sp, h) = transfer_points(&lab, &gripper, &rt, &ro, settings.homography_iterations)?;
    let init = SameRigInit { lab_cameras: lab.cameras, motion: h, object: lab.points, gripper };
    Ok((vec![sp.left, sp.right], init))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quick study runs, is deterministic, reports n/a where a method
    /// cannot run, and orders the estimators as expected at m = 20.
    #[test]
    fn quick_study_is_deterministic_and_sane() {
        let spec = StudySpec::quick(12, 7);
        let mut calls = 0;
        let a = run_study(&spec, &mut |done, total| {
            calls += 1;
            assert!(done <= total);
        });
        assert_eq!(calls, 3 * 2 * 2 * 12);
        let b = run_study(&spec, &mut |_, _| {});
        assert_eq!(a, b);
        for c in &a.cells {
            let ml = c.ml.median_px;
            if c.object_points == 5 {
                let same_rig = c.config == StudyConfig::SameRigMoved;
                assert_eq!(ml.is_some(), same_rig);
                assert_eq!(c.linear.median_px.is_some(), same_rig);
                continue;
            }
            let (lin, ml) = (c.linear.median_px.unwrap(), ml.unwrap());
            assert!(ml < lin, "{:?} K = {}: ML {ml} vs linear {lin}", c.config, c.frames);
            assert!(c.ml.failures == 0 && c.linear.failures == 0);
        }
        let json = serde_json_like(&a);
        assert!(json.contains("median_px"));
    }

    fn serde_json_like(r: &StudyReport) -> String {
        // serde_json is not an engine dependency; check Serialize through
        // a Debug rendering of the fields the CLI will print.
        let _: &dyn erased::Check = r;
        format!("{r:?}")
    }

    mod erased {
        pub trait Check {}
        impl<T: serde::Serialize> Check for T {}
    }
}
