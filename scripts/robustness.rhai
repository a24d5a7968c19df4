// The paper's claim, on an arm: eye-to-hand servoing on an image set-point
// does not need an exact model. The large displacement of the paper (30 deg
// in orientation, 70 cm in depth, the start farther from the camera than the
// goal) on a UR5e whose world differs from everything its controller is
// told:
//   robot    joint zero offsets of 1 deg, joint origins 2 mm and 0.5 deg off;
//   camera   focal lengths 15% off (fx too long, fy too short), a lens with
//            radial distortion the pinhole controller ignores, 0.3 px of
//            noise per cycle, the image of the previous cycle (latency 1);
//   markers  each 1 mm away from where the controller's model puts it.
// The exact Jacobian settles on the set-point anyway; the grasp error in mm
// is what is left.

let arm = robot("robots/ur5e.urdf").with_errors(#{ joint_offset_deg: 1.0, link_mm: 2.0, link_deg: 0.5 });
arm.set_joints(arm.home());
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]).with_error(1.0);
arm.attach(grip, pose([0.0, 0.0, 0.10]));

// The optical axis runs diagonally across the cell; the goal is 1 m from the
// camera on that axis, the start 70 cm farther along it and turned 30 deg.
let start = arm.gripper_pose;
let s = start.translation;
let d = [0.7071, 0.7071, 0.0];
let at = [s[0] - 0.7 * d[0], s[1] - 0.7 * d[1], s[2]];
let goal = pose(at, start.rotation).rotated([1, 1, 1], deg(-30));
let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512,
                    k1: -0.08, k2: 0.01, noise_px: 0.3, latency_cycles: 1 })
    .look_at([at[0] - d[0], at[1] - d[1], at[2]], at);
let target = setpoint(cam, grip, goal);             // through the true lens, noise-free
let told = cam.with_nominal(#{ fx: 1500.0 * 1.15, fy: 1000.0 * 0.85 });
print(told);
print(grip);

// Image noise of 0.3 px on 12 coordinates leaves ||s* - s|| at about
// 0.3 sqrt(12) = 1.0 px on average however well the gripper sits, so the
// run stops at 1.5 px.
// A servo leaves the arm where it ends: the second run starts again from
// a snapshot of the start.
let at_start = arm.snapshot();
let run = servo(arm, told, target, #{ label: "robust", gain: 0.5, until_px: 1.5, max_steps: 800 });
print(run);
print(`  grasp error ${run.position_error_mm} mm, ${run.rotation_error_deg} deg; limit violations ${run.limit_violations}`);
assert(run.converged, run.stop_reason + " " + run.stop_detail);
assert(run.limit_violations == 0, "joint limits violated");
// Over seeds 0-29 (each draws its own kinematic and marker errors and
// noise): every run converges, in 79-126 cycles, and the grasp error is
// 0.4-5.5 mm, median 1.8 mm. It is what a 1.5 px stop leaves along the
// optical axis (8 cm of markers at 1 m see depth poorly), not the model
// errors: the loop closes on the image. The bound is a gross-failure guard.
assert(run.position_error_mm < 10.0, "grasp error " + run.position_error_mm + " mm");

// Latency is the error the gain must respect: a delay of L cycles feeds the
// law an error g L dt cycles stale. At gain 0.5/s and 10 Hz one cycle
// (g L dt = 0.05) changes nothing visible. At gain 2/s with 3 cycles of
// latency (g L dt = 0.6) the loop still converges here, faster (33-52
// cycles over seeds 0-29), but it overshoots: the image error first grows
// to 2.8-4.3 times its initial value, the markers swinging far across the
// image, and a larger start or a narrower image would lose them (with
// --robot robots/panda.urdf the markers leave the image at cycle 9 and the
// run stops as features_lost).
arm.restore(at_start);
let fast = servo(arm, told.with_latency(3), target, #{ label: "latency 3, gain 2", gain: 2.0, until_px: 1.5, max_steps: 800 });
print(fast);
print(`  peak/initial ${fast.peak_error_px / fast.initial_error_px}`);
