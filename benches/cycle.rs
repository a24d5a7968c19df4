//! One control cycle of the eye-to-hand law (eq. 9) for 8 markers: the
//! interaction matrices at the current points, the weighted normal
//! equations, the Cholesky solve and the screw.
//!
//! Reference figures (issue 2): ViSP 3.5 `vpServo::computeControlLaw` about
//! 13 us for 8 points (SVD pseudo-inverse); the paper's Jacobian + screw 3 ms
//! on a Sparc10. Target: 1.5 us or less.

#![allow(non_snake_case)] // frame names: cam_T_grip0

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use std::hint::black_box;
use vgrasp_engine::camera::Intrinsics;
use vgrasp_engine::servo::{control_screw, CameraCycle, CameraTask, JacobianMode};

fn cube_markers() -> Vec<Point3<f64>> {
    let h = 0.05;
    let mut m = Vec::new();
    for &x in &[-h, h] {
        for &y in &[-h, h] {
            for &z in &[-h, h] {
                m.push(Point3::new(x, y, z));
            }
        }
    }
    m
}

fn control_cycle(c: &mut Criterion) {
    let k = Intrinsics::PAPER;
    let markers = cube_markers();
    let cam_T_grip0 = Isometry3::new(Vector3::new(0.02, -0.01, 1.7), Vector3::new(0.3, 0.2, -0.1));
    let cam_T_goal = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.1, -0.2, 0.2));
    let p_cam: Vec<Point3<f64>> = markers.iter().map(|m| cam_T_grip0 * m).collect();
    let s: Vec<Vector2<f64>> = p_cam.iter().map(|p| k.project(p).unwrap()).collect();
    let goal_p: Vec<Point3<f64>> = markers.iter().map(|m| cam_T_goal * m).collect();
    let s_star: Vec<Vector2<f64>> = goal_p.iter().map(|p| k.project(p).unwrap()).collect();
    let task = CameraTask::new(k, s_star, None, &cam_T_grip0, Some(&goal_p)).unwrap();
    let mut group = c.benchmark_group("control_cycle_8_points");
    for mode in [JacobianMode::Exact, JacobianMode::Constant, JacobianMode::Mean] {
        let tasks = [task.clone()];
        group.bench_function(mode.as_str(), |b| {
            b.iter(|| {
                control_screw(&tasks, &[CameraCycle::all(black_box(&s), black_box(Some(&p_cam)))], mode, 0.5).unwrap()
            })
        });
    }
    group.finish();
}

/// The controller's whole cycle with the pose estimated from the image:
/// warm-started pose (8 markers), current marker depths, the law of eq. 9.
fn estimated_cycle(c: &mut Criterion) {
    use vgrasp_engine::pose::{PoseEstimator, PoseSettings};
    let k = Intrinsics::PAPER;
    let markers = cube_markers();
    let cam_T_grip = Isometry3::new(Vector3::new(0.02, -0.01, 1.5), Vector3::new(0.3, 0.2, -0.1));
    let cam_T_goal = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.1, -0.2, 0.2));
    let s: Vec<Vector2<f64>> = markers.iter().map(|m| k.project(&(cam_T_grip * m)).unwrap()).collect();
    let s_star: Vec<Vector2<f64>> = markers.iter().map(|m| k.project(&(cam_T_goal * m)).unwrap()).collect();
    let previous = Isometry3::new(Vector3::new(0.021, -0.012, 1.49), Vector3::new(0.301, 0.199, -0.1));
    let task = CameraTask::new(k, s_star, None, &previous, None).unwrap();
    let tasks = [task];
    let mut est = PoseEstimator::new(&markers, PoseSettings::default()).unwrap();
    let mut p_cam = vec![Point3::origin(); markers.len()];
    c.bench_function("estimated_cycle_8_points", |b| {
        b.iter(|| {
            let e = est.estimate(&k, black_box(&s), Some(&previous)).unwrap();
            for (p, m) in p_cam.iter_mut().zip(&markers) {
                *p = e.cam_T_grip * m;
            }
            control_screw(&tasks, &[CameraCycle::all(&s, Some(&p_cam))], JacobianMode::Exact, 0.5).unwrap()
        })
    });
}

criterion_group!(benches, control_cycle, estimated_cycle);
criterion_main!(benches);
