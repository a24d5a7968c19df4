//! Simulated scenes shared by the projective tests, and the end-to-end
//! transfer tests (noise-free exactness, projective invariance, accuracy
//! under noise). The references are independent of the estimators: the
//! simulated Euclidean cameras ([`crate::camera`]) give the true pixels.

use super::*;
use crate::camera::{Camera, Intrinsics, PixelNoise};
use crate::se3::skew;
use nalgebra::{Matrix3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;

/// Geometry of the random scenes.
pub(crate) struct SceneParams {
    pub focal: (f64, f64),
    pub principal: (f64, f64),
    pub distance: (f64, f64),
    pub baseline: (f64, f64),
    pub object_points: usize,
    pub gripper_points: usize,
}

impl SceneParams {
    /// Arbitrary intrinsics (fx, fy in 500-2000, any principal point).
    pub fn arbitrary() -> Self {
        SceneParams {
            focal: (500.0, 2000.0),
            principal: (-300.0, 800.0),
            distance: (0.8, 1.2),
            baseline: (0.15, 0.5),
            object_points: 12,
            gripper_points: 6,
        }
    }

    /// The accuracy study: f 800-1600, 512 px images (principal point at
    /// the centre), 0.9-1.1 m, baselines 20-40 cm, 20 object points.
    pub fn accuracy() -> Self {
        SceneParams {
            focal: (800.0, 1600.0),
            principal: (256.0, 256.0),
            distance: (0.9, 1.1),
            baseline: (0.2, 0.4),
            object_points: 20,
            gripper_points: 6,
        }
    }
}

/// A simulated stereo rig with its (noisy) observations.
pub(crate) struct SimRig {
    pub cams: [Camera; 2],
    pub object: StereoPoints,
    pub gripper: StereoPoints,
    /// Noise-free gripper pixels (the reference for the transfer).
    pub gripper_true: StereoPoints,
}

impl SimRig {
    /// The true F from the Euclidean cameras: `F = [e']x P' P^+`,
    /// `e' = P' C` (`C` the centre of camera 0), `|F| = 1`, sign fixed.
    pub fn true_f(&self) -> Matrix3<f64> {
        let p0 = self.cams[0].projection_matrix();
        let p1 = self.cams[1].projection_matrix();
        let c0 = self.cams[0].world_T_cam.translation.vector.push(1.0);
        let pinv = p0.transpose() * (p0 * p0.transpose()).try_inverse().unwrap();
        (skew(&(p1 * c0)) * p1 * pinv).normalize()
    }

    /// Noise-free observations of `n` random points on the plane z = 0.05.
    pub fn observe_plane(&self, rng: &mut impl Rng, n: usize) -> StereoPoints {
        let pts: Vec<Point3<f64>> =
            (0..n).map(|_| Point3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), 0.05)).collect();
        observe(&self.cams, &pts, &PixelNoise::none(), rng)
    }
}

pub(crate) struct Scene {
    pub object: Vec<Point3<f64>>,
    pub lab: SimRig,
    pub runtime: SimRig,
    /// A single runtime camera's (noisy) object pixels and true gripper
    /// pixels.
    pub single_object: Vec<Vector2<f64>>,
    pub single_gripper_true: Vec<Vector2<f64>>,
}

fn observe(cams: &[Camera; 2], pts: &[Point3<f64>], noise: &PixelNoise, rng: &mut impl Rng) -> StereoPoints {
    let mut out = StereoPoints::default();
    for p in pts {
        for (c, list) in [&mut out.left, &mut out.right].into_iter().enumerate() {
            let mut px = cams[c].project_world(p).expect("scene point in front of the camera");
            noise.apply(rng, &mut px);
            list.push(px);
        }
    }
    out
}

fn random_camera(rng: &mut impl Rng, p: &SceneParams, eye: Point3<f64>, look: Point3<f64>) -> Camera {
    let f = |rng: &mut dyn rand::RngCore| rng.random_range(p.focal.0..=p.focal.1);
    let c = |rng: &mut dyn rand::RngCore| rng.random_range(p.principal.0..=p.principal.1);
    let k = Intrinsics::new(f(rng), f(rng), c(rng), c(rng), 512.0, 512.0).unwrap();
    Camera::look_at(k, &eye, &look, &Vector3::z()).unwrap()
}

/// A random viewpoint direction above the scene (elevation 20-60 degrees).
fn random_direction(rng: &mut impl Rng) -> Vector3<f64> {
    let az = rng.random_range(0.0..2.0 * PI);
    let el = rng.random_range(20f64.to_radians()..60f64.to_radians());
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

fn random_rig(rng: &mut impl Rng, p: &SceneParams, look: Point3<f64>) -> [Camera; 2] {
    let d = random_direction(rng);
    let centre = look + d * rng.random_range(p.distance.0..=p.distance.1);
    let side = Vector3::z().cross(&d).normalize() * (0.5 * rng.random_range(p.baseline.0..=p.baseline.1));
    let jitter = |rng: &mut dyn rand::RngCore| look + Vector3::from_fn(|_, _| rng.random_range(-0.02..0.02));
    let (l0, l1) = (jitter(rng), jitter(rng));
    [random_camera(rng, p, centre - side, l0), random_camera(rng, p, centre + side, l1)]
}

/// A random scene: object points in a 20 cm cube at the origin, gripper
/// points 12 cm above its centre (`z` in 0.11-0.13 m, 10 cm square), a lab
/// rig, a runtime rig and a single runtime camera, each about 1 m away and
/// looking at the scene; `sigma` px of noise on every observation.
pub(crate) fn scene_with(rng: &mut impl Rng, sigma: f64, p: &SceneParams) -> Scene {
    let object: Vec<Point3<f64>> =
        (0..p.object_points).map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)))).collect();
    let gripper: Vec<Point3<f64>> = (0..p.gripper_points)
        .map(|_| {
            Point3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), rng.random_range(0.11..0.13))
        })
        .collect();
    let look = Point3::new(0.0, 0.0, 0.06);
    let noise = PixelNoise::new(sigma).unwrap();
    let none = PixelNoise::none();
    let rig = |rng: &mut _| {
        let cams = random_rig(rng, p, look);
        SimRig {
            object: observe(&cams, &object, &noise, rng),
            gripper: observe(&cams, &gripper, &noise, rng),
            gripper_true: observe(&cams, &gripper, &none, rng),
            cams,
        }
    };
    let lab = rig(rng);
    let runtime = rig(rng);
    let eye = look + random_direction(rng) * rng.random_range(p.distance.0..=p.distance.1);
    let single = random_camera(rng, p, eye, look);
    let project = |pts: &[Point3<f64>], noise: &PixelNoise, rng: &mut _| -> Vec<Vector2<f64>> {
        pts.iter()
            .map(|q| {
                let mut px = single.project_world(q).unwrap();
                noise.apply(rng, &mut px);
                px
            })
            .collect()
    };
    let single_object = project(&object, &noise, rng);
    let single_gripper_true = project(&gripper, &none, rng);
    Scene { object, lab, runtime, single_object, single_gripper_true }
}

pub(crate) fn scene(rng: &mut impl Rng, sigma: f64) -> Scene {
    scene_with(rng, sigma, &SceneParams::arbitrary())
}

fn max_error(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max)
}

fn median(v: Vec<f64>) -> f64 {
    crate::stats::median(&v)
}

/// Noise-free, arbitrary intrinsics and poses: every route transfers the
/// gripper to its true pixels (< 1e-6 px).
#[test]
fn noise_free_transfer_is_exact() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(100);
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let s = scene(&mut rng, 0.0);
        for settings in [TransferSettings::linear(), TransferSettings::default()] {
            let t = transfer_stereo(&s.lab.object, &s.lab.gripper, &s.runtime.object, &settings).unwrap();
            let e = max_error(&t.setpoint.left, &s.runtime.gripper_true.left)
                .max(max_error(&t.setpoint.right, &s.runtime.gripper_true.right));
            worst = worst.max(e);
            assert!(e < 1e-6, "two rigs: {e} px");

            let one = transfer_one_camera(&s.lab.object, &s.lab.gripper, &s.single_object, &settings).unwrap();
            let e = max_error(&one.setpoint.right, &s.single_gripper_true);
            assert!(e < 1e-6, "one camera: {e} px");
            // Rig y's left camera is lab camera 1: it re-predicts the lab image.
            assert!(max_error(&one.setpoint.left, &s.lab.gripper_true.left) < 1e-6);

            let direct = transfer_by_resection(&s.lab.object, &s.lab.gripper, &s.single_object, &settings).unwrap();
            let e = max_error(&direct, &s.single_gripper_true);
            assert!(e < 1e-6, "resection: {e} px");
        }
    }
    eprintln!("noise-free worst transfer error {worst:.2e} px");
}

/// The set-point does not depend on the lab reconstruction's projective
/// frame: mapping it by a random 4x4 G (cameras P G^-1, points G X) leaves
/// the transferred pixels unchanged, under noise, linear and refined.
#[test]
fn transfer_is_invariant_to_the_lab_frame() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(101);
    for trial in 0..10 {
        let s = scene_with(&mut rng, 0.5, &SceneParams::accuracy());
        let t = transfer_stereo(&s.lab.object, &s.lab.gripper, &s.runtime.object, &TransferSettings::linear()).unwrap();
        let g = Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0)) + Matrix4::identity();
        let moved = t.lab.transformed(&g).unwrap();
        // Images are unchanged by the change of frame.
        for (i, x) in t.lab.points.iter().enumerate() {
            let a = t.lab.cameras[0].project(x).unwrap();
            let b = moved.cameras[0].project(&moved.points[i]).unwrap();
            assert!((a - b).norm() < 1e-9 * a.norm());
        }
        // Arbitrary homogeneous scales too.
        let moved_gripper: Vec<_> = t.lab_gripper.iter().enumerate().map(|(j, b)| g * b * (0.5 + j as f64)).collect();
        for iterations in [0, 50] {
            let (a, _) = transfer_points(&t.lab, &t.lab_gripper, &t.runtime, &s.runtime.object, iterations).unwrap();
            let (b, _) = transfer_points(&moved, &moved_gripper, &t.runtime, &s.runtime.object, iterations).unwrap();
            for (pa, pb) in a.left.iter().chain(&a.right).zip(b.left.iter().chain(&b.right)) {
                let rel = (pa - pb).norm() / pa.norm();
                assert!(rel < 1e-9, "trial {trial}, {iterations} iterations: relative change {rel:.2e}");
            }
        }
    }
}

/// Accuracy under 0.5 px noise (20 object points, 6 gripper points, two
/// independent rigs): median over 100 seeded trials of the per-trial mean
/// set-point error (and, printed, the median over all transferred points).
/// A Python prototype of the same estimators measured linear 2.25 px and
/// H-refined 1.85 px (its scene generator differs in details); measured
/// here: linear 2.86, H-refined 2.27, all refined 2.25, one camera 2.20,
/// resection 2.47 px, against a floor of 1.53 px (true cameras, only the
/// lab's noise on the gripper). The bounds are loose.
#[test]
fn transfer_accuracy_under_noise() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(102);
    let names = ["linear", "H-refined", "all refined", "one camera", "resection"];
    let mut per_trial: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut per_point: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut floor = Vec::new();
    let errors =
        |a: &[Vector2<f64>], b: &[Vector2<f64>]| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| (x - y).norm()).collect() };
    for _ in 0..100 {
        let s = scene_with(&mut rng, 0.5, &SceneParams::accuracy());
        let truth = &s.runtime.gripper_true;
        // The floor set by the lab's own noise on the gripper: triangulate
        // with the true lab cameras, project with the true runtime cameras.
        let euclid = |c: &[Camera; 2]| c.map(|c| ProjectiveCamera(c.projection_matrix()));
        let (lab_true, rt_true) = (euclid(&s.lab.cams), euclid(&s.runtime.cams));
        let g = triangulate_all(&lab_true, &s.lab.gripper, 20).unwrap();
        let e: Vec<f64> = g
            .iter()
            .enumerate()
            .flat_map(|(j, x)| {
                [
                    (rt_true[0].project(x).unwrap() - truth.left[j]).norm(),
                    (rt_true[1].project(x).unwrap() - truth.right[j]).norm(),
                ]
            })
            .collect();
        floor.push(e.iter().sum::<f64>() / e.len() as f64);
        let stereo = |settings: &TransferSettings| {
            transfer_stereo(&s.lab.object, &s.lab.gripper, &s.runtime.object, settings).map(|t| {
                let mut e = errors(&t.setpoint.left, &truth.left);
                e.extend(errors(&t.setpoint.right, &truth.right));
                e
            })
        };
        let results = [
            stereo(&TransferSettings::linear()),
            stereo(&TransferSettings::homography_refined()),
            stereo(&TransferSettings::default()),
            transfer_one_camera(&s.lab.object, &s.lab.gripper, &s.single_object, &TransferSettings::default())
                .map(|t| errors(&t.setpoint.right, &s.single_gripper_true)),
            transfer_by_resection(&s.lab.object, &s.lab.gripper, &s.single_object, &TransferSettings::default())
                .map(|p| errors(&p, &s.single_gripper_true)),
        ];
        for (k, r) in results.into_iter().enumerate() {
            let e = r.expect("no failure on the accuracy scenes");
            per_trial[k].push(e.iter().sum::<f64>() / e.len() as f64);
            per_point[k].extend(e);
        }
    }
    let medians: Vec<f64> = per_trial.iter().map(|e| median(e.clone())).collect();
    for (k, name) in names.iter().enumerate() {
        eprintln!(
            "median set-point error, {name}: {:.3} px per trial, {:.3} px over all points",
            medians[k],
            median(per_point[k].clone())
        );
    }
    let floor = median(floor);
    eprintln!("floor (true cameras, lab noise on the gripper only): {floor:.3} px");
    assert!(medians[0] < 5.0, "linear {}", medians[0]);
    assert!(medians[1] < 4.0, "H-refined {}", medians[1]);
    assert!(medians[1] < medians[0], "refining H should help");
    assert!(medians[2] < 4.0 && medians[3] < 4.0 && medians[4] < 4.0);
}

/// Misuse of the pipelines is an error, not a panic.
#[test]
fn transfer_error_cases() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(103);
    let s = scene(&mut rng, 0.0);
    let settings = TransferSettings::default();
    let few = StereoPoints { left: s.runtime.object.left[..7].to_vec(), right: s.runtime.object.right[..7].to_vec() };
    assert!(matches!(
        transfer_stereo(&s.lab.object, &s.lab.gripper, &few, &settings),
        Err(ProjectiveError::TooFewPoints { needed: 8, got: 7, .. })
    ));
    let mut uneven = s.lab.gripper.clone();
    uneven.right.pop();
    assert!(matches!(
        transfer_stereo(&s.lab.object, &uneven, &s.runtime.object, &settings),
        Err(ProjectiveError::LengthMismatch { .. })
    ));
    assert!(matches!(
        transfer_by_resection(&s.lab.object, &s.lab.gripper, &s.single_object[..5], &settings),
        Err(ProjectiveError::LengthMismatch { .. })
    ));
    let mut nan = s.single_object.clone();
    nan[1].x = f64::NAN;
    assert!(matches!(
        transfer_one_camera(&s.lab.object, &s.lab.gripper, &nan, &settings),
        Err(ProjectiveError::NonFinite { index: 1, .. })
    ));
}
