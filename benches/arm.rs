//! Arm kinematics and joint-rate resolution, per control cycle.
//!
//! Reference figures (issue 5): Pinocchio (through Python) FK + frame
//! Jacobian 1.1 us for the UR5, 1.9 us for the Panda; clarabel on a 6x7
//! box-constrained least squares about 45 us, a Cholesky solve of the same
//! unconstrained problem 0.5 us. Targets: FK + J at or below Pinocchio's,
//! resolution under 1 us with no bound active.

#![allow(non_snake_case)]

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector6;
use std::hint::black_box;
use vgrasp_engine::resolve::{LinearRows, ResolveSettings, Resolver};
use vgrasp_engine::robot::{forward_kinematics, tip_jacobian, KinematicsData, RobotModel};

fn arms() -> Vec<(&'static str, RobotModel, Vec<f64>)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots");
    vec![
        (
            "ur5e_6dof",
            RobotModel::from_urdf_file(dir.join("ur5e.urdf"), "tool0").unwrap(),
            vec![0.1, -1.4, 1.5, -1.7, -1.5, 0.2],
        ),
        (
            "panda_7dof",
            RobotModel::from_urdf_file(dir.join("panda.urdf"), "panda_hand_tcp").unwrap(),
            vec![0.1, -0.7, 0.1, -2.3, 0.1, 1.6, 0.8],
        ),
    ]
}

fn kinematics(c: &mut Criterion) {
    let mut g = c.benchmark_group("fk_and_jacobian");
    for (name, arm, q) in arms() {
        let mut data = KinematicsData::new(&arm);
        g.bench_function(name, |b| {
            b.iter(|| {
                forward_kinematics(&arm, &mut data, black_box(&q)).unwrap();
                tip_jacobian(&arm, &mut data).unwrap();
                black_box(&data.jacobian);
            })
        });
    }
    g.finish();
}

fn resolution(c: &mut Criterion) {
    let mut g = c.benchmark_group("joint_rates");
    for (name, mut arm, q) in arms() {
        let mut data = KinematicsData::new(&arm);
        forward_kinematics(&arm, &mut data, &q).unwrap();
        tip_jacobian(&arm, &mut data).unwrap();
        let j = data.jacobian.clone();
        let n = arm.dof();
        let mut qd = vec![0.0; n];
        let twist = Vector6::new(0.02, -0.01, 0.015, 0.03, -0.02, 0.01);
        let mut r = Resolver::new(n, ResolveSettings::default()).unwrap();
        g.bench_function(format!("{name}_no_bound"), |b| {
            b.iter(|| {
                let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
                r.solve(&j, black_box(&twist), &q, lo, hi, v, 0.1, &mut qd).unwrap()
            })
        });
        // Velocity limits tight enough that some bind: the QP runs.
        arm.set_velocity_limits(&vec![0.01; n]).unwrap();
        let mut r = Resolver::new(n, ResolveSettings::default()).unwrap();
        g.bench_function(format!("{name}_bound_active"), |b| {
            b.iter(|| {
                let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
                r.solve(&j, black_box(&twist), &q, lo, hi, v, 0.1, &mut qd).unwrap()
            })
        });
        // The same problem through clarabel (one extra, slack row forces the
        // general path): the anchor of the active-set speed-up.
        let mut rows = LinearRows::new(1, n);
        rows.b[0] = 1.0;
        rows.active = 1;
        let mut r = Resolver::new(n, ResolveSettings::default()).unwrap();
        g.bench_function(format!("{name}_bound_active_clarabel"), |b| {
            b.iter(|| {
                let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
                r.solve_with_rows(&j, black_box(&twist), &q, lo, hi, v, 0.1, &rows, &mut qd).unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, kinematics, resolution);
criterion_main!(benches);
