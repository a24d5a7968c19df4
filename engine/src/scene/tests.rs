//! The scene builder: each pair split the right way, state carried between
//! runs, grasping and releasing.

use super::*;
use crate::camera::{Camera, Intrinsics, PixelNoise};
use crate::sim::{MoveFrame, MoveSettings, StopReason};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use std::path::PathBuf;

fn robots() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../robots")
}

use crate::sim::tests::six_markers as cube;

fn camera_at(eye: Vector3<f64>, at: Vector3<f64>) -> CellCamera {
    let k = Intrinsics::new(1000.0, 1000.0, 320.0, 240.0, 640.0, 480.0).unwrap();
    CellCamera::exact(crate::world::Sensor::new(
        Camera::look_at(k, &eye.into(), &at.into(), &Vector3::z()).unwrap(),
        PixelNoise::none(),
    ))
}

fn ur5e() -> Arm {
    let mut arm = Arm::from_urdf(&robots().join("ur5e.urdf"), None, None).unwrap();
    arm.markers = Some(MarkerModel::exact(cube(0.04)));
    arm.tip_T_grip = Isometry3::translation(0.0, 0.0, 0.1);
    arm
}

#[test]
fn build_gives_the_world_the_truth_and_the_controller_what_it_is_told() {
    let mut arm = ur5e();
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    arm.markers = Some(arm.markers.as_ref().unwrap().displaced(2.0, &mut rng).unwrap());
    arm.world_T_base = Isometry3::translation(0.3, -0.2, 0.05);
    let wrong = Intrinsics { fx: 1100.0, ..camera_at(Vector3::x(), Vector3::zeros()).told() };
    let cam = camera_at(Vector3::new(1.5, 0.6, 0.8), Vector3::new(0.3, 0.0, 0.4)).with_nominal(wrong).unwrap();
    let table = Obstacle::new(
        "table",
        Isometry3::translation(0.8, 0.0, -0.1),
        crate::collision::ObstacleShape::Box { size: Vector3::new(0.4, 0.4, 0.05) },
    );
    let cams = [cam];
    let (world, nominal) = Scene {
        cameras: &cams,
        carrier: Carrier::Arm(&arm),
        obstacles: vec![table.clone()],
        free: vec![],
        layout: None,
    }
    .build()
    .unwrap();
    // World: true markers, true camera; controller: nominal markers, told intrinsics.
    let m = arm.markers.as_ref().unwrap();
    assert_eq!(world.markers().points(), m.truth.points());
    assert_eq!(nominal.markers.points(), m.nominal.points());
    assert!(m.largest_error() > 0.0);
    assert_eq!(world.sensors()[0].camera.intrinsics.fx, 1000.0);
    assert_eq!(nominal.intrinsics[0].fx, 1100.0);
    // The controller's obstacles are in the base frame.
    let setup = nominal.arm.unwrap();
    let base_T_table = setup.base_obstacles[0].world_T_obstacle;
    assert!((base_T_table.translation.vector - Vector3::new(0.5, 0.2, -0.15)).norm() < 1e-12);
    // The world's gripper is the arm's.
    let d = world.world_T_grip().translation.vector - arm.world_T_grip().unwrap().translation.vector;
    assert!(d.norm() < 1e-12);
    // No markers, no scene.
    let bare = Arm { markers: None, ..arm.clone() };
    let err = Scene { cameras: &cams, carrier: Carrier::Arm(&bare), obstacles: vec![], free: vec![], layout: None }
        .build()
        .unwrap_err();
    assert_eq!(err, SceneError::NoMarkers);
}

/// A servo of `arm` to a goal 5 cm and 0.2 rad from where its markers are,
/// seen by one camera looking at it: the run and the goal's origin.
fn servo_nearby(arm: &mut Arm, rng: &mut rand::rngs::StdRng) -> (crate::sim::ServoRun, Vector3<f64>) {
    let start = arm.world_T_grip().unwrap();
    let goal = Isometry3::from_parts(
        (start.translation.vector + Vector3::new(0.05, -0.04, 0.03)).into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2) * start.rotation,
    );
    let at = goal.translation.vector;
    let cams = [camera_at(at + Vector3::new(0.9, 0.5, 0.4), at)];
    let sp = Setpoint::from_goal(&cams[0].truth, &arm.markers.as_ref().unwrap().truth, goal).unwrap();
    let ctx = RunContext { rng, deadline: None, images: None };
    (arm.servo(&cams, vec![], &[sp], &ServoSettings::default(), ctx).unwrap(), at)
}

#[test]
fn a_servo_leaves_the_arm_where_the_run_ended_and_a_move_goes_by_its_delta() {
    let mut arm = ur5e();
    let (run, at) = servo_nearby(&mut arm, &mut rand::rngs::StdRng::seed_from_u64(0));
    assert!(run.converged, "{:?}", run.stop_reason);
    assert_eq!(run.joints.as_deref(), Some(arm.q.as_slice()));
    assert!((arm.world_T_grip().unwrap().translation.vector - at).norm() < 1e-3);
    // A move by 3 cm up in the base frame, on exact kinematics.
    let before = arm.world_T_grip().unwrap();
    let (target, world_T_goal) =
        arm.move_goal(&MoveRequest::By(Isometry3::translation(0.0, 0.0, 0.03)), MoveFrame::Base).unwrap();
    let run = arm.move_to(target, Some(world_T_goal), vec![], &MoveSettings::default(), None).unwrap();
    assert_eq!(run.stop_reason, StopReason::Converged);
    let moved = arm.world_T_grip().unwrap().translation.vector - before.translation.vector;
    assert!((moved - Vector3::new(0.0, 0.0, 0.03)).norm() < 1e-3, "{moved}");
    // Joint goals are counted.
    let err = arm.move_goal(&MoveRequest::Joints(vec![0.0; 3]), MoveFrame::Base).unwrap_err();
    assert!(matches!(err, SceneError::JointCount { dof: 6, got: 3, .. }));
}

#[test]
fn the_gripper_catches_the_object_between_its_jaws_carries_it_and_lets_it_go() {
    let mut arm = ur5e();
    let world_T_jaw = arm.world_T_tip().unwrap() * arm.tip_T_jaw();
    let pts = vec![Point3::new(-0.02, -0.02, -0.02), Point3::new(0.02, 0.02, 0.02)];
    let near =
        Object { name: "near".into(), world_T_obj: world_T_jaw, width: 0.04, ..Object::new(pts.clone()).unwrap() };
    let far =
        Object { name: "far".into(), world_T_obj: Isometry3::translation(2.0, 0.0, 0.0), ..Object::new(pts).unwrap() };
    assert_eq!(arm.close_gripper(&[]).unwrap_err(), SceneError::NoObject);
    let got = arm.close_gripper(&[far.clone(), near.clone()]).unwrap();
    assert_eq!(got.index, 1, "{}", got.catch.detail);
    assert!(got.catch.grasped);
    assert!(matches!(arm.close_gripper(&[near]), Err(SceneError::AlreadyHolding(n)) if n == "near"));
    // It rides with the gripper: moved 2 cm, the object moved 2 cm.
    let before = arm.held_object().unwrap().unwrap().world_T_obj.translation.vector;
    let (target, goal) =
        arm.move_goal(&MoveRequest::By(Isometry3::translation(0.02, 0.0, 0.0)), MoveFrame::Base).unwrap();
    arm.move_to(target, Some(goal), vec![], &MoveSettings::default(), None).unwrap();
    let after = arm.held_object().unwrap().unwrap().world_T_obj.translation.vector;
    assert!((after - before - Vector3::new(0.02, 0.0, 0.0)).norm() < 1e-3, "{}", after - before);
    let released = arm.open_gripper().unwrap().unwrap();
    assert_eq!(released.name, "near");
    assert!(arm.held.is_none() && arm.open_gripper().unwrap().is_none());
    // Nothing between the jaws: nothing held, the nearest reported.
    let missed = arm.close_gripper(&[far]).unwrap();
    assert!(!missed.catch.grasped && arm.held.is_none());
}

#[test]
fn a_free_hand_servos_to_its_goal_and_stays_there() {
    let goal = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.1, -0.2, 0.15));
    let mut hand = FreeHand {
        markers: MarkerModel::exact(cube(0.05)),
        world_T_grip: goal * Isometry3::translation(0.0, 0.0, 0.2),
    };
    let mut cam = CellCamera::new(&CameraSpec::new(1500.0, 1000.0)).unwrap();
    cam = cam.placed(Isometry3::identity());
    let sp = Setpoint::from_goal(&cam.truth, &hand.markers.truth, goal).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let run = hand
        .servo(
            &[cam],
            vec![],
            &[sp],
            &ServoSettings::default(),
            RunContext { rng: &mut rng, deadline: None, images: None },
        )
        .unwrap();
    assert!(run.converged);
    assert!((hand.world_T_grip.translation.vector - goal.translation.vector).norm() < 1e-3);
}

#[test]
fn camera_info_reads_ros_files_and_names_what_is_wrong() {
    let text = "image_width: 640\nimage_height: 480\ncamera_matrix:\n  data: [800, 0, 320, 0, 810, 240, 0, 0, 1]\n\
                distortion_model: plumb_bob\ndistortion_coefficients:\n  data: [-0.1, 0.02, 0.001, 0, 0]\n";
    let (cam, warnings) = CellCamera::from_camera_info(text).unwrap();
    let k = cam.told();
    assert_eq!((k.fx, k.fy, k.cx, k.cy, k.width, k.height), (800.0, 810.0, 320.0, 240.0, 640.0, 480.0));
    assert_eq!((cam.truth.distortion.k1, cam.truth.distortion.k2), (-0.1, 0.02));
    assert_eq!(warnings.len(), 1);
    let skew = text.replace("[800, 0, 320", "[800, 3, 320");
    assert!(CellCamera::from_camera_info(&skew).unwrap_err().to_string().contains("no skew"));
    assert!(CellCamera::from_camera_info("image_width: 640").unwrap_err().to_string().contains("image_height"));
    let spec = CameraSpec { latency_cycles: 1000, ..CameraSpec::new(500.0, 500.0) };
    assert!(matches!(CellCamera::new(&spec), Err(SceneError::Latency { cycles: 1000, .. })));
}

/// A table whose top is `below` m under the jaw frame's pads' tips (the
/// approach axis of the home pose points down).
fn table_under_the_jaws(arm: &Arm, below: f64) -> Obstacle {
    let world_T_jaw = arm.world_T_tip().unwrap() * arm.tip_T_jaw();
    let tips = world_T_jaw * Point3::new(0.0, 0.0, arm.gripper.jaw_depth / 2.0);
    assert!((world_T_jaw.rotation * Vector3::z()).z < -0.99, "the jaws look down at home");
    Obstacle::new(
        "table",
        Isometry3::translation(tips.x, tips.y, tips.z - below - 0.01),
        crate::collision::ObstacleShape::Box { size: Vector3::new(0.2, 0.2, 0.02) },
    )
}

fn move_by(arm: &mut Arm, by: Vector3<f64>, obstacles: Vec<Obstacle>) -> Result<crate::sim::ServoRun, SceneError> {
    let (target, goal) = arm.move_goal(&MoveRequest::By(Isometry3::from(by)), MoveFrame::Base)?;
    arm.move_to(target, Some(goal), obstacles, &MoveSettings::default(), None)
}

#[test]
fn jaws_driven_into_the_table_stop_as_a_collision_naming_the_finger_and_the_table() {
    let mut arm = ur5e();
    // 2 cm above the table, driven 5 cm down: the fingers (15 cm beyond the
    // flange, no URDF link there) meet it first.
    let table = table_under_the_jaws(&arm, 0.02);
    let run = move_by(&mut arm, Vector3::new(0.0, 0.0, -0.05), vec![table]).unwrap();
    assert_eq!(run.stop_reason, StopReason::Collision);
    let detail = run.stop_detail.unwrap();
    assert!(detail.contains("finger hit obstacle 'table'"), "{detail}");
    // Stopped near first contact: the jaws went about 2 cm down, not 5.
    let moved = run.final_pose.position[2] - run.trace[0].world_p_grip[2];
    assert!((-0.03..-0.015).contains(&moved), "{moved}");
    // A start already in contact is refused, naming both.
    let mut arm = ur5e();
    let table = table_under_the_jaws(&arm, -0.01);
    let err = move_by(&mut arm, Vector3::new(0.0, 0.0, 0.05), vec![table]).unwrap_err();
    assert!(
        err.to_string().contains("at the start") && err.to_string().contains("finger hit obstacle 'table'"),
        "{err}"
    );
}

#[test]
fn a_held_part_swept_through_a_wall_stops_naming_the_part_and_the_wall() {
    let mut arm = ur5e();
    let world_T_jaw = arm.world_T_tip().unwrap() * arm.tip_T_jaw();
    let part = Object {
        name: "part".into(),
        world_T_obj: world_T_jaw,
        width: 0.04,
        size: Some(Vector3::new(0.04, 0.04, 0.04)),
        ..Object::new(vec![Point3::origin()]).unwrap()
    };
    assert!(arm.close_gripper(&[part]).unwrap().catch.grasped);
    // A wall 4.5 cm along the pads, reaching no higher than the part: the
    // part (2 cm either side) meets it before the fingers (1.1 cm) or the
    // palm (above the wall).
    let wall = Obstacle::new(
        "wall",
        world_T_jaw * Isometry3::translation(0.05, 0.0, 0.05),
        crate::collision::ObstacleShape::Box { size: Vector3::new(0.01, 0.5, 0.14) },
    );
    let along = world_T_jaw.rotation * Vector3::x() * 0.06;
    let run = move_by(&mut arm, along, vec![wall.clone()]).unwrap();
    assert_eq!(run.stop_reason, StopReason::Collision);
    let detail = run.stop_detail.unwrap();
    assert!(detail.contains("held 'part' hit obstacle 'wall'"), "{detail}");
    // Released, the part no longer rides along: the same sweep stops on a
    // finger.
    let mut arm = ur5e();
    let run = move_by(&mut arm, along, vec![wall]).unwrap();
    assert!(run.stop_detail.unwrap_or_default().contains("finger hit obstacle 'wall'"));
}

#[test]
fn a_link_sweeping_a_resting_part_moves_it_and_the_run_reports_the_contact() {
    use crate::robot::{forward_kinematics, KinematicsData};
    let mut arm = ur5e();
    // Where the forearm's middle is once the base has turned 20 degrees: a
    // 20 cm tall part rests there on a post (its top 10 cm below the
    // forearm's axis, clear of the link); the move turns the base 40 degrees.
    let mut q = arm.q.clone();
    q[0] += 20f64.to_radians();
    let mut kin = KinematicsData::new(&arm.model);
    forward_kinematics(&arm.model, &mut kin, &q).unwrap();
    let links = arm.model.links();
    let (elbow, wrist) = (
        links.iter().position(|l| l == "forearm_link").unwrap(),
        links.iter().position(|l| l == "wrist_1_link").unwrap(),
    );
    let mid = (kin.base_T_link[elbow].translation.vector + kin.base_T_link[wrist].translation.vector) / 2.0;
    let post_top = mid.z - 0.10;
    let post = Obstacle::new(
        "post",
        Isometry3::translation(mid.x, mid.y, post_top / 2.0),
        crate::collision::ObstacleShape::Box { size: Vector3::new(0.03, 0.03, post_top) },
    );
    let part = Object {
        name: "part".into(),
        world_T_obj: Isometry3::translation(mid.x, mid.y, post_top + 0.10),
        size: Some(Vector3::new(0.06, 0.06, 0.20)),
        mass: Some(0.1),
        ..Object::new(vec![Point3::origin()]).unwrap()
    };
    let mut goal = arm.q.clone();
    goal[0] += 40f64.to_radians();
    let cell = Cell { obstacles: vec![post], free: vec![part.clone()], layout: None };
    let run = arm.move_to(crate::sim::MoveTarget::Joints(goal), None, cell, &MoveSettings::default(), None).unwrap();
    assert!(run.stop_reason != StopReason::Collision, "{:?}", run.stop_detail);
    assert!(run.contacts.iter().any(|c| c.object == "part"), "{:?}", run.contacts);
    let moved = (run.free_objects[0].world_T_obj.translation.vector - part.world_T_obj.translation.vector).norm();
    assert!(moved > 0.02, "the part moved {moved} m");
}

/// The told halves of the mount and the layout. A mount error: the world's
/// markers ride `5 mm` and `2 deg` off what the controller is told, exactly;
/// the controller's setup holds the told mount. An open-loop turn of 20 deg
/// about the gripper's own z (on exact kinematics) then misses its true goal
/// by the closed form `|(R_delta - I) t_off|` (the told frame turns, the
/// true one swings round it), and misses nothing without the error; a servo
/// on the image, which the true markers make, still converges onto its
/// goal.
#[test]
fn a_mount_error_moves_the_open_loop_and_not_the_servo() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let exact = ur5e();
    let arm = exact.with_mount_error(5.0, 2.0, &mut rng).unwrap();
    let off = arm.told_mount().inverse() * arm.tip_T_grip;
    assert_eq!(arm.told_mount(), exact.tip_T_grip);
    assert!((off.translation.vector.norm() - 5e-3).abs() < 1e-12);
    assert!((off.rotation.angle().to_degrees() - 2.0).abs() < 1e-9);
    let cams = [camera_at(Vector3::new(1.5, 0.6, 0.8), Vector3::new(0.3, 0.0, 0.4))];
    let scene = Scene { cameras: &cams, carrier: Carrier::Arm(&arm), obstacles: vec![], free: vec![], layout: None };
    let (_, nominal) = scene.build().unwrap();
    assert_eq!(nominal.arm.unwrap().tip_T_grip, exact.tip_T_grip);
    for bad in [f64::NAN, -1.0] {
        assert!(matches!(exact.with_mount_error(bad, 0.0, &mut rng), Err(SceneError::InvalidError { .. })));
    }

    let turn = Isometry3::rotation(Vector3::z() * 20f64.to_radians());
    let missed = |arm: &mut Arm| {
        let (target, goal) = arm.move_goal(&MoveRequest::By(turn), MoveFrame::Tool).unwrap();
        let run = arm.move_to(target, Some(goal), vec![], &MoveSettings::default(), None).unwrap();
        assert!(run.converged, "{:?}", run.stop_detail);
        run.position_error_mm.unwrap()
    };
    let predicted =
        ((turn.rotation.to_rotation_matrix().matrix() - nalgebra::Matrix3::identity()) * off.translation.vector).norm()
            * 1e3;
    assert!(missed(&mut exact.clone()) < 0.05);
    let mut moved = arm.clone();
    let miss = missed(&mut moved);
    assert!(predicted > 0.5 && (miss - predicted).abs() < 0.2, "missed {miss} mm, predicted {predicted} mm");

    let (run, _) = servo_nearby(&mut arm.clone(), &mut rng);
    assert!(run.converged, "{:?}", run.stop_detail);
    assert!(run.position_error_mm.unwrap() < 1.0, "{:?} mm", run.position_error_mm);
}

/// A misplaced obstacle: the ball of `scripts/arm_obstacle.rhai` on the
/// jaws' way, with velocity dampers. Told where it is, the dampers hold the
/// arm off it (the servo stalls in front of it, touching nothing); told it
/// is 2 m to the side, they let the arm run into the true ball, and the
/// world stops the run naming it. An unknown name is refused.
#[test]
fn a_misplaced_obstacle_is_kept_clear_of_where_the_controller_is_told() {
    let arm = ur5e();
    let start = arm.world_T_grip().unwrap();
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 20f64.to_radians());
    let goal = Isometry3::from_parts(
        (start.translation.vector + Vector3::new(0.10, -0.08, -0.06)).into(),
        rz * start.rotation,
    );
    let at = goal.translation.vector;
    let cams = [camera_at(at + Vector3::new(0.9, 0.6, 0.5), at)];
    let sp = Setpoint::from_goal(&cams[0].truth, &arm.markers.as_ref().unwrap().truth, goal).unwrap();
    let grip_T_jaw = arm.tip_T_grip.inverse() * arm.tip_T_jaw();
    let s = (start * grip_T_jaw).translation.vector;
    let e = (goal * grip_T_jaw).translation.vector;
    let ball = Obstacle::new(
        "ball",
        Isometry3::translation(s.x + 0.9 * (e.x - s.x), s.y + 0.9 * (e.y - s.y), s.z + 0.9 * (e.z - s.z)),
        crate::collision::ObstacleShape::Sphere { radius: 0.03 },
    );
    let settings = ServoSettings {
        max_steps: 1500,
        stall_cycles: 50,
        dampers: Some(crate::collision::DamperSettings::default()),
        ..Default::default()
    };
    let run = |layout: Cell| {
        let mut arm = arm.clone();
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let ctx = RunContext { rng: &mut rng, deadline: None, images: None };
        arm.servo(&cams, layout, std::slice::from_ref(&sp), &settings, ctx).unwrap()
    };
    let told_truth = run(Cell::from(vec![ball.clone()]));
    assert_eq!(told_truth.stop_reason, StopReason::Stalled, "{:?}", told_truth.stop_detail);
    let away = Isometry3::translation(0.0, 2.0, 0.0);
    let misplaced = run(Cell::from(vec![ball.clone()]).misplaced("ball", away).unwrap());
    assert_eq!(misplaced.stop_reason, StopReason::Collision, "{:?}", misplaced.stop_detail);
    assert!(misplaced.stop_detail.as_deref().unwrap_or("").contains("'ball'"), "{:?}", misplaced.stop_detail);
    let err = Cell::from(vec![ball]).misplaced("bal", away).unwrap_err();
    assert_eq!(err.to_string(), "no obstacle named 'bal' in the cell (its obstacles: ball)");
}
