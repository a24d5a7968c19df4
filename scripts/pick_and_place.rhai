// Pick and place, calibration-free (paper sections 4 and 6) on an arm.
//
// An uncalibrated lab rig watches a demonstration: the gripper shown at the
// grasp on a part, and at the place on a fixture, each also backed off 10 cm
// along the approach axis (the pre-grasp). At runtime the part and the
// fixture have moved; one runtime camera (other intrinsics, other pose, never
// calibrated against the robot) sees them, and the plan transfers into its
// image as set-points. The arm servos to each, closes its parallel-jaw
// gripper, lifts open-loop, servos to the place and lets go
// (scripts/lib/pick_and_place.rhai).
//
//   vgrasp run scripts/pick_and_place.rhai --json                       Panda
//   vgrasp run scripts/pick_and_place.rhai --robot robots/ur5e.urdf     UR5e
//   vgrasp run scripts/pick_and_place.rhai --set bias_px=30             a biased
//       grasp set-point: the grasp misses, the phase rewinds to the pre-grasp and looks again

import "lib/pick_and_place" as task;

// The arm with its markers, the scene, and the lab's plans (50 frames).
let s = task::layout(robot("robots/panda.urdf"), 50);
let cam = camera(#{ fx: 900.0, fy: 900.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
    .look_at([s.look[0] + 0.8, s.look[1] + 0.6, s.look[2] + 0.6], s.look);
// The markers are tracked (filtered) at runtime: servo on noise-free images.
let out = task::run(s.arm, s, cam, cam.with_noise(0.0), params.bias_px ?? 0.0);
print(`placed ${out.placed.name} ${out.off_mm} mm from its place`);
// The task's own figure (the runs measure the gripper, not the part): in the
// JSON, `vgrasp sweep`'s statistics and the golden file.
metric("placement_error_mm", out.off_mm, "mm");

// One runtime camera: depth along its optical axis is the weak direction.
// Over seeds 0-399 on the Panda every task succeeded (the part at most 16.4
// mm from its place, median 3.8 mm, p90 9.2 mm); over seeds 0-29 on the
// UR5e, the iiwa, the Gen3 and the xArm too (median 2.4-4.5 mm per arm, at
// most 13.7 mm). The place tolerance:
assert(out.off_mm < 25.0, "the part ended " + out.off_mm + " mm from its place");
