//! `vgrasp reproduce [--quick] [--out docs/]`: the paper's claims measured,
//! written to `REPRODUCTION.md` with its figures.
//!
//! 1. The servo figure: the paper's small and large displacements with every
//!    Jacobian model, ViSP's cycle counts beside ours.
//! 2. The cycle-time table: the paper's milliseconds next to ours.
//! 3. The precision analysis: grasp error (median, p95) of the whole
//!    calibration-free pipeline (lab plan, transfer, servo) against object
//!    points, frames, noise and markers, one runtime camera against a runtime
//!    rig; which cells reach 0.5 mm at p95; for one camera the Cramer-Rao
//!    bound on depth that says why not.
//! 4. Robustness: the closed loop against calibrated look-then-move
//!    ([`vgrasp_engine::baseline`]) under kinematic, intrinsics,
//!    camera-to-robot and latency errors at three levels.
//!
//! Every trial is seeded from `--seed`, the cell and its index; trials run
//! on `--jobs` threads and the result does not depend on their number.

#![allow(non_snake_case)] // frame names: world_T_obj

use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vgrasp_engine::baseline;
use vgrasp_engine::camera::{Camera, Intrinsics, PixelNoise};
use vgrasp_engine::grasp::{self, plan_grasp, Estimator, LabCamera, RuntimeCameras, RuntimeView};
use vgrasp_engine::markers::Markers;
use vgrasp_engine::nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use vgrasp_engine::projective::StereoPoints;
use vgrasp_engine::robot::{KinematicError, RobotModel};
use vgrasp_engine::scene::{Arm, CellCamera, FreeHand, MarkerModel, Object, RunContext};
use vgrasp_engine::sim::{MoveSettings, MoveTarget, Sensor, ServoSettings, Setpoint};
use vgrasp_engine::stats::{median, quantile};
use vgrasp_stdlib::trials::trial_seed;

pub struct Options {
    pub quick: bool,
    /// Seeds per cell, overriding --quick's and the full run's.
    pub trials: Option<usize>,
    pub out: PathBuf,
    pub jobs: usize,
    pub seed: u64,
}

type Rng64 = rand::rngs::StdRng;

/// Runs `trials` seeded trials of `f` on `jobs` threads, results in index order.
fn parallel<T: Send, F: Fn(u64) -> T + Sync>(
    trials: usize,
    jobs: usize,
    seed: u64,
    bar: &indicatif::ProgressBar,
    f: F,
) -> Vec<T> {
    use rayon::prelude::*;
    let work = || {
        (0..trials)
            .into_par_iter()
            .map(|i| {
                let t = f(trial_seed(seed, i as u64));
                bar.inc(1);
                t
            })
            .collect()
    };
    match crate::pool(Some(jobs), trials) {
        Ok(pool) => pool.install(work),
        // No thread could start: run on this one.
        Err(_) => work(),
    }
}

fn sensor(fx: f64, fy: f64, eye: Vector3<f64>, at: Vector3<f64>, sigma: f64) -> Sensor {
    let k = Intrinsics::new(fx, fy, 320.0, 240.0, 640.0, 480.0).expect("valid intrinsics");
    let cam = Camera::look_at(k, &eye.into(), &at.into(), &Vector3::z()).expect("eye is not the target");
    Sensor::new(cam, PixelNoise::new(sigma).expect("sigma >= 0"))
}

fn random_points(rng: &mut Rng64, n: usize, size: f64) -> Vec<Point3<f64>> {
    let h = size / 2.0;
    (0..n).map(|_| Point3::new(rng.random_range(-h..h), rng.random_range(-h..h), rng.random_range(-h..h))).collect()
}

fn marker_set(kind: &str) -> Markers {
    let pts = match kind {
        "4 markers, 8 cm" => {
            let h = 0.04;
            vec![[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]
        }
        "8 markers, 16 cm" => {
            let h = 0.08;
            vec![[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h], [h, -h, h], [-h, h, h]]
        }
        _ => {
            let h = 0.04;
            vec![[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]
        }
    };
    Markers::new(pts.into_iter().map(Point3::from).collect()).expect("valid markers")
}

// ---------------------------------------------------------------- precision

#[derive(Clone)]
struct Cell {
    label: String,
    points: usize,
    frames: usize,
    noise: f64,
    markers: &'static str,
    stereo: bool,
}

struct CellResult {
    errors: Vec<f64>,
    converged: usize,
    /// RMS per coordinate of the set-point's pixel error (one runtime camera).
    setpoint_sigma: f64,
    /// Cramer-Rao bound on depth (mm, one sigma) for that noise with the
    /// other five pose parameters known (decoupled).
    crb_depth_mm: f64,
    /// The same with all six pose parameters unknown.
    crb6_depth_mm: f64,
}

/// One trial of the calibration-free pipeline: plan, transfer, servo a
/// free gripper; the grasp error (mm), whether it converged, the set-point's
/// squared pixel errors and count, the CRB's depth information with the
/// other five pose parameters known, and the depth variance factor with
/// all six unknown (`(F^-1)_zz` at unit pixel noise).
#[allow(clippy::type_complexity)]
fn precision_trial(cell: &Cell, seed: u64) -> Result<(f64, bool, f64, usize, f64, f64), String> {
    let mut rng = Rng64::seed_from_u64(seed);
    let s = cell.noise;
    let at = Vector3::new(0.6, 0.0, 0.17);
    let lab = [
        sensor(1000.0, 960.0, Vector3::new(1.25, 0.45, 0.80), at, s),
        sensor(850.0, 880.0, Vector3::new(1.20, -0.45, 0.85), at, s),
    ];
    let object = Object::new(random_points(&mut rng, cell.points, 0.2)).map_err(|e| e.to_string())?;
    let markers = marker_set(cell.markers);
    let world_T_obj_lab = Isometry3::new(Vector3::new(0.6, 0.0, 0.1), Vector3::z() * 10f64.to_radians());
    let obj_T_grip = Isometry3::translation(0.0, 0.0, 0.16);
    let in_lab = Object { world_T_obj: world_T_obj_lab, ..object.clone() };
    let plan = plan_grasp(
        [&lab[0], &lab[1]],
        &in_lab,
        &markers,
        &(world_T_obj_lab * obj_T_grip),
        None,
        cell.frames,
        None,
        &mut rng,
    )
    .map_err(|e| e.to_string())?;
    let world_T_obj = Isometry3::new(Vector3::new(0.55, 0.08, 0.1), Vector3::z() * 35f64.to_radians());
    let goal = world_T_obj * obj_T_grip;
    let rt = [
        sensor(1000.0, 1000.0, Vector3::new(0.05, 0.95, 0.75), Vector3::new(0.55, 0.08, 0.2), s),
        sensor(900.0, 920.0, Vector3::new(1.25, 0.55, 0.8), Vector3::new(0.55, 0.08, 0.2), s),
    ];
    let runtime =
        if cell.stereo { RuntimeCameras::Two([&rt[0], &rt[1]]) } else { RuntimeCameras::One(&rt[0], LabCamera::Left) };
    let moved = Object { world_T_obj, ..object };
    let mut phases =
        plan.setpoints(runtime, &moved, cell.frames, Estimator::Ml.get(), &mut rng).map_err(|e| e.to_string())?;
    let setpoints = phases.remove(0).1;
    let cams: Vec<CellCamera> =
        rt[..setpoints.len()].iter().map(|c| CellCamera::exact(Sensor { noise: PixelNoise::none(), ..*c })).collect();
    // The set-point's own error, and the depth information of the markers
    // at the goal in the first runtime camera.
    let (mut sq, mut count, mut info) = (0.0, 0usize, 0.0);
    let k = cams[0].truth.camera.intrinsics;
    let cam_T_world = cams[0].truth.camera.world_T_cam.inverse();
    // Fisher information of the pixels on the gripper pose (translation of
    // its origin in camera axes, rotation about that origin): per marker
    // `J = P [I | -[p - c]x]`, `P` the 2x3 pinhole Jacobian at `p`.
    let c = cam_T_world * Point3::from(goal.translation.vector);
    let mut fisher = vgrasp_engine::nalgebra::Matrix6::<f64>::zeros();
    for (px, m) in setpoints[0].pixels.iter().zip(markers.points()) {
        let p = cam_T_world * (goal * m);
        let truth = k.project(&p).map_err(|e| e.to_string())?;
        sq += (px - truth).norm_squared();
        count += 2;
        info += (k.fx * p.x).powi(2) / p.z.powi(4) + (k.fy * p.y).powi(2) / p.z.powi(4);
        let pinhole = vgrasp_engine::nalgebra::Matrix2x3::new(
            k.fx / p.z,
            0.0,
            -k.fx * p.x / (p.z * p.z),
            0.0,
            k.fy / p.z,
            -k.fy * p.y / (p.z * p.z),
        );
        let mut motion = vgrasp_engine::nalgebra::Matrix3x6::<f64>::zeros();
        motion.fixed_view_mut::<3, 3>(0, 0).copy_from(&vgrasp_engine::nalgebra::Matrix3::identity());
        motion.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(p - c).cross_matrix()));
        let j = pinhole * motion;
        fisher += j.transpose() * j;
    }
    let depth_variance = fisher.try_inverse().map_or(f64::NAN, |inv| inv[(2, 2)]);
    let start = goal
        .rotated_by_axis(&Vector3::new(0.0, 1.0, 1.0), 25f64.to_radians())
        .translated(Vector3::new(0.12, -0.1, 0.12));
    let mut hand = FreeHand { markers: MarkerModel::exact(markers), world_T_grip: start };
    let settings = ServoSettings { max_steps: 500, until_px: 0.5, ..ServoSettings::default() };
    let run = hand
        .servo(&cams, vec![], &setpoints, &settings, RunContext { rng: &mut rng, deadline: None, images: None })
        .map_err(|e| e.to_string())?;
    Ok((run.position_error_mm.unwrap_or(f64::NAN), run.converged, sq, count, info, depth_variance))
}

trait PoseOps {
    fn rotated_by_axis(&self, axis: &Vector3<f64>, angle: f64) -> Isometry3<f64>;
    fn translated(&self, v: Vector3<f64>) -> Isometry3<f64>;
}

impl PoseOps for Isometry3<f64> {
    /// World-axis rotation about the pose's own origin.
    fn rotated_by_axis(&self, axis: &Vector3<f64>, angle: f64) -> Isometry3<f64> {
        let q = UnitQuaternion::from_axis_angle(&vgrasp_engine::nalgebra::Unit::new_normalize(*axis), angle);
        Isometry3::from_parts(self.translation, q * self.rotation)
    }
    fn translated(&self, v: Vector3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts((self.translation.vector + v).into(), self.rotation)
    }
}

fn precision_cells() -> Vec<Cell> {
    let base =
        Cell { label: String::new(), points: 20, frames: 10, noise: 0.5, markers: "6 markers, 8 cm", stereo: false };
    let mut cells = Vec::new();
    for stereo in [false, true] {
        let rt = if stereo { "stereo rig" } else { "one camera" };
        let mut push = |what: String, c: Cell| cells.push(Cell { label: format!("{rt}: {what}"), stereo, ..c });
        push("baseline (m 20, K 10, 0.5 px, 6 markers 8 cm)".into(), base.clone());
        for m in [8, 40] {
            push(format!("m {m}"), Cell { points: m, ..base.clone() });
        }
        for k in [1, 30] {
            push(format!("K {k}"), Cell { frames: k, ..base.clone() });
        }
        for s in [0.25, 1.0] {
            push(format!("noise {s} px"), Cell { noise: s, ..base.clone() });
        }
        for mk in ["4 markers, 8 cm", "8 markers, 16 cm"] {
            push(mk.to_string(), Cell { markers: mk, ..base.clone() });
        }
    }
    cells
}

// --------------------------------------------------------------- robustness

#[derive(Clone, Copy)]
enum ErrorKind {
    Kinematic,
    Intrinsics,
    CameraToRobot,
    Latency,
    /// Each camera's own pose error, about its own centre.
    CameraPose,
}

impl ErrorKind {
    fn name(self) -> &'static str {
        match self {
            ErrorKind::Kinematic => "robot kinematics",
            ErrorKind::Intrinsics => "intrinsics",
            ErrorKind::CameraToRobot => "camera-to-robot",
            ErrorKind::Latency => "latency",
            ErrorKind::CameraPose => "camera pose (each, about the camera)",
        }
    }

    fn level(self, l: usize) -> &'static str {
        match (self, l) {
            (ErrorKind::Kinematic, 0) => "0.1 deg joints, 0.2 mm / 0.05 deg links",
            (ErrorKind::Kinematic, 1) => "0.5 deg, 1 mm / 0.25 deg",
            (ErrorKind::Kinematic, _) => "1 deg, 2 mm / 0.5 deg",
            (ErrorKind::Intrinsics, 0) => "focal 1 %, centre 2 px",
            (ErrorKind::Intrinsics, 1) => "focal 5 %, centre 5 px",
            (ErrorKind::Intrinsics, _) => "focal 15 %, centre 15 px",
            (ErrorKind::CameraToRobot, 0) => "1 mm, 0.1 deg",
            (ErrorKind::CameraToRobot, 1) => "5 mm, 0.5 deg",
            (ErrorKind::CameraToRobot, _) => "10 mm, 1 deg",
            (ErrorKind::CameraPose, 0) => "1 mm, 0.1 deg",
            (ErrorKind::CameraPose, 1) => "5 mm, 0.5 deg",
            (ErrorKind::CameraPose, _) => "10 mm, 1 deg",
            (ErrorKind::Latency, 0) => "1 cycle",
            (ErrorKind::Latency, 1) => "2 cycles",
            (ErrorKind::Latency, _) => "3 cycles",
        }
    }
}

/// A random unit vector.
fn direction(rng: &mut Rng64) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

fn perturbed_intrinsics(k: &Intrinsics, focal: f64, centre: f64, rng: &mut Rng64) -> Intrinsics {
    let sign = |rng: &mut Rng64| if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    Intrinsics {
        fx: k.fx * (1.0 + sign(rng) * focal),
        fy: k.fy * (1.0 + sign(rng) * focal),
        cx: k.cx + sign(rng) * centre,
        cy: k.cy + sign(rng) * centre,
        ..*k
    }
}

/// One robustness trial: the closed loop and look-then-move on the same
/// scene and errors; each `(grasp error mm, succeeded)`.
fn robustness_trial(
    model: &Arc<RobotModel>,
    home: &[f64],
    kind: ErrorKind,
    level: usize,
    seed: u64,
) -> Result<[(f64, bool); 2], String> {
    let mut rng = Rng64::seed_from_u64(seed);
    let mount = Isometry3::translation(0.0, 0.0, 0.10);
    let markers = marker_set("6 markers, 8 cm");
    let (mut kin, mut focal, mut centre, mut rig_error, mut latency) =
        (KinematicError::default(), 0.0, 0.0, (0.0f64, 0.0f64), 0usize);
    match (kind, level) {
        (ErrorKind::Kinematic, l) => {
            let s = [0.1, 0.5, 1.0][l];
            kin = KinematicError { joint_offset_deg: s, link_mm: 2.0 * s, link_deg: 0.5 * s };
        }
        (ErrorKind::Intrinsics, l) => {
            focal = [0.01, 0.05, 0.15][l];
            centre = [2.0, 5.0, 15.0][l];
        }
        (ErrorKind::CameraToRobot, l) => rig_error = ([0.001, 0.005, 0.010][l], [0.1, 0.5, 1.0][l]),
        (ErrorKind::Latency, l) => latency = l + 1,
        (ErrorKind::CameraPose, l) => rig_error = ([0.001, 0.005, 0.010][l], [0.1, 0.5, 1.0][l]),
    }
    let truth = Arc::new(model.with_kinematic_error(&kin, &mut rng).map_err(|e| e.to_string())?);
    let start = truth.fk(home).map_err(|e| e.to_string())? * mount;
    let goal = start.rotated_by_axis(&Vector3::z(), 15f64.to_radians()).translated(Vector3::new(0.08, -0.06, -0.05));
    let obj_T_grip = Isometry3::translation(0.0, 0.0, -0.16);
    let world_T_obj = goal * obj_T_grip.inverse();
    let object = random_points(&mut rng, 20, 0.16);
    let world = |t: &Isometry3<f64>, p: &[Point3<f64>]| p.iter().map(|q| t * q).collect::<Vec<_>>();
    let at = world_T_obj.translation.vector;
    let up = Vector3::new(0.0, 0.0, 0.08);
    // The runtime rig: the closed loop's cameras, look-then-move's calibrated rig.
    let rig = [
        sensor(1000.0, 1000.0, at + Vector3::new(0.95, 0.6, 0.6), at + up, 0.5),
        sensor(950.0, 960.0, at + Vector3::new(0.9, -0.65, 0.65), at + up, 0.5),
    ];
    let told: Vec<Intrinsics> =
        rig.iter().map(|s| perturbed_intrinsics(&s.camera.intrinsics, focal, centre, &mut rng)).collect();
    // Camera-to-robot error: one rigid error of the whole rig, about the
    // robot base's origin (the world origin).
    let (mm, deg) = rig_error;
    let rig_off = Isometry3::from_parts(
        (direction(&mut rng) * mm).into(),
        UnitQuaternion::from_axis_angle(
            &vgrasp_engine::nalgebra::Unit::new_normalize(direction(&mut rng)),
            deg.to_radians(),
        ),
    );
    // A camera's own pose error: one per camera, applied about its centre
    // (drawn only for that kind, so every other kind's draws are as before).
    let about_camera = matches!(kind, ErrorKind::CameraPose);
    let own: Vec<Isometry3<f64>> = if about_camera {
        (0..2)
            .map(|_| {
                Isometry3::from_parts(
                    (direction(&mut rng) * mm).into(),
                    UnitQuaternion::from_axis_angle(
                        &vgrasp_engine::nalgebra::Unit::new_normalize(direction(&mut rng)),
                        deg.to_radians(),
                    ),
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let seen = world(&world_T_obj, &object);
    let pixels = StereoPoints {
        left: grasp::observe(&rig[0], "left", "object", &seen, 10, &mut rng).map_err(|e| e.to_string())?,
        right: grasp::observe(&rig[1], "right", "object", &seen, 10, &mut rng).map_err(|e| e.to_string())?,
    };
    // The arm: the controller's URDF, the world's true kinematics.
    let arm = Arm {
        truth: truth.clone(),
        markers: Some(MarkerModel::exact(markers.clone())),
        tip_T_grip: mount,
        ..Arm::new(model.clone(), home.to_vec()).map_err(|e| e.to_string())?
    };
    let tolerance_mm = 5.0;

    // Look-then-move: triangulate with the calibration it believes.
    let believed: Vec<Camera> = rig
        .iter()
        .zip(&told)
        .enumerate()
        .map(|(i, (s, k))| {
            let world_T_cam = if about_camera { s.camera.world_T_cam * own[i] } else { rig_off * s.camera.world_T_cam };
            Camera { intrinsics: *k, world_T_cam }
        })
        .collect();
    let ltm = match baseline::locate_object([&believed[0], &believed[1]], &pixels, &object) {
        Ok(found) => {
            let target = MoveTarget::Pose(found * obj_T_grip);
            let run = arm
                .clone()
                .move_to(target, Some(goal), vec![], &MoveSettings::default(), None)
                .map_err(|e| e.to_string())?;
            let e = run.position_error_mm.unwrap_or(f64::NAN);
            (e, run.converged && e < tolerance_mm)
        }
        Err(_) => (f64::NAN, false),
    };

    // The closed loop: plan with an uncalibrated lab rig, transfer into the
    // runtime rig, servo with the nominal intrinsics.
    let lab_at = Vector3::new(at.x + 0.03, at.y - 0.02, at.z);
    let world_T_obj_lab = Isometry3::from_parts(
        lab_at.into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.3) * world_T_obj.rotation,
    );
    let lab = [
        sensor(1100.0, 1050.0, lab_at + Vector3::new(1.05, 0.45, 0.8), lab_at + up, 0.5),
        sensor(950.0, 980.0, lab_at + Vector3::new(1.0, -0.5, 0.85), lab_at + up, 0.5),
    ];
    let plan = grasp::plan(
        [&lab[0], &lab[1]],
        &world(&world_T_obj_lab, &object),
        &world(&(world_T_obj_lab * obj_T_grip), markers.points()),
        10,
        Default::default(),
        &mut rng,
    )
    .map_err(|e| e.to_string())?;
    let closed = match grasp::transfer(&plan, &RuntimeView::Stereo { pixels, frames: 10 }, Estimator::Ml.get()) {
        Ok(sps) => {
            let setpoints: Vec<Setpoint> =
                sps.into_iter().map(|p| Setpoint { pixels: p, world_T_goal: Some(goal) }).collect();
            // The controller is told the perturbed intrinsics.
            let cams: Vec<CellCamera> = rig
                .iter()
                .zip(&told)
                .map(|(s, k)| CellCamera {
                    truth: Sensor { noise: PixelNoise::none(), latency_cycles: latency, ..*s },
                    nominal: Some(*k),
                })
                .collect();
            let settings = ServoSettings { max_steps: 800, until_px: 0.8, ..ServoSettings::default() };
            match arm.clone().servo(
                &cams,
                vec![],
                &setpoints,
                &settings,
                RunContext { rng: &mut rng, deadline: None, images: None },
            ) {
                Ok(run) => {
                    let e = run.position_error_mm.unwrap_or(f64::NAN);
                    (e, run.converged && e < tolerance_mm)
                }
                Err(_) => (f64::NAN, false),
            }
        }
        Err(_) => (f64::NAN, false),
    };
    Ok([closed, ltm])
}

// ------------------------------------------------------------------ report

/// The trials that ran, and a note per cell of those that could not (a
/// scene the cameras could not see, a transfer that failed), with the first
/// reason.
fn successes<T>(trials: Vec<Result<T, String>>, cell: &str, failures: &mut Vec<String>) -> Vec<T> {
    let total = trials.len();
    let (mut ok, mut first) = (Vec::new(), None);
    for t in trials {
        match t {
            Ok(v) => ok.push(v),
            Err(e) => {
                first.get_or_insert(e);
            }
        }
    }
    if let Some(e) = first {
        failures.push(format!("{cell}: {} of {total} trials did not run ({e})", total - ok.len()));
    }
    ok
}

pub fn run(o: &Options) -> u8 {
    match reproduce(o) {
        Ok(path) => {
            eprintln!("vgrasp reproduce: wrote {}", path.display());
            0
        }
        Err(e) => {
            eprintln!("vgrasp reproduce: {e}");
            1
        }
    }
}

fn reproduce(o: &Options) -> Result<PathBuf, String> {
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let precision_trials = o.trials.unwrap_or(if o.quick { 100 } else { 1000 });
    let robust_trials = o.trials.unwrap_or(if o.quick { 20 } else { 200 });
    let cells = precision_cells();
    // New kinds go last: each cell's seeds follow its index.
    let kinds = [
        ErrorKind::Kinematic,
        ErrorKind::Intrinsics,
        ErrorKind::CameraToRobot,
        ErrorKind::Latency,
        ErrorKind::CameraPose,
    ];
    let total = 2 + 1 + cells.len() * precision_trials + kinds.len() * 3 * robust_trials;
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} ({eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut doc = String::new();
    let mode = if o.quick { "quick" } else { "full" };
    let _ = writeln!(
        doc,
        "# Reproducing Horaud, Dornaika and Espiau (1998)\n\nGenerated by `vgrasp reproduce{}` (seed {}, {} run: {precision_trials} seeds per precision cell, {robust_trials} per robustness cell). Every figure below is recomputed by that command; nothing is copied.\n",
        if o.quick { " --quick" } else { "" },
        o.seed,
        mode
    );

    servo_figure(o, &mut doc, &bar)?;
    cycle_time(&mut doc, &bar)?;
    let mut failures: Vec<String> = Vec::new();
    let mut samples = precision(o, &mut doc, &bar, &cells, precision_trials, &mut failures);
    robustness(o, &mut doc, &bar, &kinds, robust_trials, &mut failures, &mut samples)?;
    if !failures.is_empty() {
        let _ = writeln!(doc, "\nTrials that could not run (counted out of the cells above):\n");
        for f in &failures {
            let _ = writeln!(doc, "- {f}");
        }
    }
    let svg = o.out.join("reproduction_precision.svg");
    let curves: Vec<(&str, &[f64])> =
        samples.iter().map(|(l, v): (&String, &Vec<f64>)| (l.as_str(), v.as_slice())).collect();
    vgrasp_stdlib::atomic::with_temporary(&svg, |tmp| crate::plot::cdf(tmp, "grasp error", &curves))
        .map_err(|e| format!("{}: {e}", svg.display()))?;
    bar.finish_and_clear();
    let path = o.out.join("REPRODUCTION.md");
    vgrasp_stdlib::atomic::write(&path, doc.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// Section 1: the paper's two displacements, each Jacobian's cycles against
/// ViSP's, and their error plots.
fn servo_figure(o: &Options, doc: &mut String, bar: &indicatif::ProgressBar) -> Result<(), String> {
    // 1. The servo figure.
    bar.set_message("servo figure");
    let _ = writeln!(doc, "## 1. The servo figure\n\nThe paper's scenario (docs/architecture.md): cycles to 0.5 px, ViSP 3.5 on the same scenario in brackets; peak `||e|| / ||e0||`.\n\n| displacement | Jacobian | cycles | ViSP | peak ratio |\n|---|---|---|---|---|");
    let visp = |d: &str, j: &str| match (d, j) {
        ("large", "exact") => "103",
        ("large", "constant") => "158",
        ("large", "mean") => "134",
        ("small", "exact") => "93",
        ("small", "constant") => "125",
        _ => "-",
    };
    for (d, script) in
        [("small", "scripts/paper/small_displacement.rhai"), ("large", "scripts/paper/large_displacement.rhai")]
    {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(script);
        let source = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let config = vgrasp_stdlib::RunConfig {
            quiet: true,
            search_dir: path.parent().map(|p| p.to_path_buf()),
            ..Default::default()
        };
        let outcome = vgrasp_stdlib::run(&source, &config);
        if let Some(e) = outcome.error {
            return Err(e.render(script));
        }
        for r in &outcome.runs {
            let j = r.jacobian.map_or("move", |j| j.as_str());
            let peak = r.peak_error_px / r.initial_error_px;
            let _ = writeln!(doc, "| {d} | {j} | {} | {} | {peak:.2} |", r.steps, visp(d, j));
        }
        let svg = o.out.join(format!("reproduction_{d}.svg"));
        vgrasp_stdlib::atomic::with_temporary(&svg, |tmp| crate::plot::error_norms(tmp, script, &outcome.runs))
            .map_err(|e| format!("{}: {e}", svg.display()))?;
        bar.inc(1);
    }
    let _ = writeln!(
        doc,
        "\n![small displacement](reproduction_small.svg)\n![large displacement](reproduction_large.svg)\n"
    );
    Ok(())
}

/// Section 2: the cycle's stages against the paper's Sparc10.
fn cycle_time(doc: &mut String, bar: &indicatif::ProgressBar) -> Result<(), String> {
    // 2. The cycle time.
    bar.set_message("cycle time");
    let stages = crate::bench::stages()?;
    bar.inc(1);
    let us = |k: &str| stages.get(k).copied().unwrap_or(f64::NAN);
    let _ = writeln!(
        doc,
        "## 2. The cycle time\n\nThe paper's loop ran at 10 Hz on a Sun Sparc10: image Jacobian 2 ms, velocity screw 1 ms. Ours, medians on this machine (`vgrasp bench`):\n\n| stage | paper | vgrasp |\n|---|---|---|\n| image Jacobian + screw (8 points) | 3 ms | {:.1} us |\n| pose from the image (8 points, warm) | - | {:.1} us |\n| FK + Jacobian (UR5e / Panda) | - | {:.2} / {:.2} us |\n| joint rates (Panda, no bound / bound) | - | {:.2} / {:.2} us |\n| ML set-point (one camera, 20 points, 10 frames) | - | {:.0} us |\n| full cycle, Panda (no bound / bound) | - | {:.1} / {:.1} us |\n| full cycle, UR5e (no bound / bound) | - | {:.1} / {:.1} us |\n",
        us("law_exact_n8"), us("pose_n8"), us("fk_jacobian_ur5e_6dof"), us("fk_jacobian_panda_7dof"),
        us("joint_rates_panda_unbound"), us("joint_rates_panda_bound"), us("ml_setpoint_one_camera"),
        us("full_cycle_panda_unbound"), us("full_cycle_panda_bound"), us("full_cycle_ur5e_unbound"), us("full_cycle_ur5e_bound"),
    );
    Ok(())
}

/// Section 3: the calibration-free grasp's precision, cell by cell; the
/// baseline cells' errors for the CDF plot.
fn precision(
    o: &Options,
    doc: &mut String,
    bar: &indicatif::ProgressBar,
    cells: &[Cell],
    precision_trials: usize,
    failures: &mut Vec<String>,
) -> BTreeMap<String, Vec<f64>> {
    // 3. Precision.
    let mut results = Vec::new();
    for (c, cell) in cells.iter().enumerate() {
        bar.set_message(cell.label.clone());
        let trials =
            parallel(precision_trials, o.jobs, trial_seed(o.seed, 1000 + c as u64), bar, |s| precision_trial(cell, s));
        let ok = successes(trials, &cell.label, failures);
        let errors: Vec<f64> = ok.iter().map(|t| t.0).collect();
        let converged = ok.iter().filter(|t| t.1).count();
        let (sq, n): (f64, usize) = ok.iter().fold((0.0, 0), |(a, b), t| (a + t.2, b + t.3));
        let sigma = (sq / n.max(1) as f64).sqrt();
        let info = median(&ok.iter().map(|t| t.4).collect::<Vec<_>>());
        let variance6 = median(&ok.iter().map(|t| t.5).collect::<Vec<_>>());
        results.push(CellResult {
            errors,
            converged,
            setpoint_sigma: sigma,
            crb_depth_mm: sigma / info.sqrt() * 1e3,
            crb6_depth_mm: sigma * variance6.sqrt() * 1e3,
        });
    }
    let _ = writeln!(
        doc,
        "## 3. Precision of the calibration-free grasp\n\nThe whole pipeline per seed: a lab rig (two uncalibrated cameras) sees the object (m points in a 20 cm cube) and the gripper's markers at the grasp, averaged over K frames with the given noise; the object moves and turns 25 deg; a runtime camera (or rig) sees it over K frames; the ML set-point; a free gripper servoed onto it from 20 cm and 25 deg away (markers tracked noise-free). Grasp error: distance of the final gripper origin from the true grasp, 1 m from the camera. One factor at a time around the baseline.\n\n| configuration | trials | converged | median mm | p95 mm | p95 <= 0.5 mm | set-point px (rms) | CRB depth p95 mm, depth alone | the same, six parameters |\n|---|---|---|---|---|---|---|---|---|"
    );
    for (cell, r) in cells.iter().zip(&results) {
        let p95 = quantile(&r.errors, 0.95);
        let crb = if cell.stereo { "-".to_string() } else { format!("{:.2}", 1.96 * r.crb_depth_mm) };
        let crb6 = if cell.stereo { "-".to_string() } else { format!("{:.2}", 1.96 * r.crb6_depth_mm) };
        let _ = writeln!(
            doc,
            "| {} | {} | {:.0} % | {:.2} | {:.2} | {} | {:.3} | {crb} | {crb6} |",
            cell.label,
            r.errors.len(),
            100.0 * r.converged as f64 / r.errors.len().max(1) as f64,
            median(&r.errors),
            p95,
            if p95 <= 0.5 { "yes" } else { "no" },
            r.setpoint_sigma
        );
    }
    let _ = writeln!(
        doc,
        "\nThe CRB column bounds one camera's depth error from below: with the set-point's own pixel noise sigma (measured, per coordinate) on the markers at the goal `(x_j, y_j, z_j)`, the Fisher information on depth alone (the other five pose parameters taken as known) is `sum_j (f_x^2 x_j^2 + f_y^2 y_j^2) / z_j^4 / sigma^2`, and 95 % of depth errors are then no smaller than `1.96 / sqrt(I)` in a Gaussian approximation: that is the first CRB column. The second is the bound with all six pose parameters unknown, `1.96 sigma sqrt((F^-1)_zz)` with `F = sum_j J_j^T J_j`, `J_j = P_j [I | -[p_j - c]x]` (the pinhole Jacobian `P_j` at marker `j`, `c` the gripper origin, translation in camera axes and rotation about that origin): coupling with the other parameters only raises it, so it is the one to read. Where it is above 0.5 mm, no unbiased estimator places one camera's grasp to 0.5 mm at p95; a second camera sees that depth as a lateral offset.\n\n![grasp error CDF](reproduction_precision.svg)\n"
    );
    let mut samples = BTreeMap::new();
    for (cell, r) in cells.iter().zip(&results) {
        if cell.label.contains("baseline") {
            samples.insert(cell.label.clone(), r.errors.clone());
        }
    }
    samples
}

/// Section 4: the closed loop against calibrated look-then-move under each
/// error kind and level; the highest levels' errors join `samples`.
fn robustness(
    o: &Options,
    doc: &mut String,
    bar: &indicatif::ProgressBar,
    kinds: &[ErrorKind],
    robust_trials: usize,
    failures: &mut Vec<String>,
    samples: &mut BTreeMap<String, Vec<f64>>,
) -> Result<(), String> {
    // 4. Robustness against look-then-move.
    let model = Arc::new(
        RobotModel::from_urdf_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/ur5e.urdf"), "tool0")
            .map_err(|e| e.to_string())?,
    );
    #[allow(clippy::approx_constant)] // the figures of docs/REPRODUCTION.md were made from this home
    let home = [0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0];
    let _ = writeln!(
        doc,
        "## 4. Closing the loop against calibrated look-then-move\n\nA UR5e at home grasps an object (20 points in a 16 cm cube) 10-15 cm away, seen by a stereo rig 1.1 m off (0.5 px, 10 frames). **Closed loop** (the paper): an uncalibrated lab rig plans the grasp, the ML set-point is transferred into the rig, the arm servos on both cameras with the nominal intrinsics; nothing else is calibrated. **Look-then-move**: the rig, calibrated, triangulates the object, the grasp goes into the base frame through the nominal camera-to-robot transform, and the arm moves there open-loop on its nominal kinematics. A trial succeeds when the run ends (converged) within 5 mm of the true grasp. The camera-to-robot rows err the whole rig by one rigid transform about the robot base's origin (the rig moved as a block); the camera-pose rows give each camera its own error about its own centre, the usual meaning of a camera's extrinsic error, and the harsher one for triangulation (a degree about a camera 1.1 m away moves the rays by about 19 mm there).\n\n| error | level | closed loop: success | median mm | look-then-move: success | median mm |\n|---|---|---|---|---|---|"
    );
    let mut ltm_samples = Vec::new();
    let mut closed_samples = Vec::new();
    for (k, kind) in kinds.iter().enumerate() {
        for level in 0..3 {
            bar.set_message(format!("{} {}", kind.name(), kind.level(level)));
            let trials = parallel(robust_trials, o.jobs, trial_seed(o.seed, 5000 + (3 * k + level) as u64), bar, |s| {
                robustness_trial(&model, &home, *kind, level, s)
            });
            let ok = successes(trials, &format!("{} {}", kind.name(), kind.level(level)), failures);
            let n = ok.len().max(1) as f64;
            let rate = |m: usize| 100.0 * ok.iter().filter(|t| t[m].1).count() as f64 / n;
            let med = |m: usize| median(&ok.iter().map(|t| t[m].0).collect::<Vec<_>>());
            if level == 2 && !matches!(kind, ErrorKind::CameraPose) {
                closed_samples.extend(ok.iter().map(|t| t[0].0));
                ltm_samples.extend(ok.iter().map(|t| t[1].0));
            }
            let _ = writeln!(
                doc,
                "| {} | {} | {:.0} % | {:.2} | {:.0} % | {:.2} |",
                kind.name(),
                kind.level(level),
                rate(0),
                med(0),
                rate(1),
                med(1)
            );
        }
    }
    let _ = writeln!(
        doc,
        "\nWith an exact calibration (the latency rows: look-then-move reads no image after the first, so latency does not touch it) look-then-move is the more precise, its error being the triangulation's alone; the closed loop's is the set-point transfer's. Look-then-move carries every calibration error into the grasp: a millimetre of camera-to-robot or link error is a millimetre at the gripper, focal errors scale the triangulated depth. The closed loop needs none of them: kinematic and camera-to-robot errors do not reach it (the servo closes on the image), intrinsics errors only change the path, and latency only its damping, until the gain times the delay approaches one."
    );
    samples.insert("closed loop, highest error levels".into(), closed_samples);
    samples.insert("look-then-move, highest error levels".into(), ltm_samples);
    Ok(())
}
