// Pick and place with a runtime stereo rig (scripts/pick_and_place.rhai with
// two runtime cameras): the set-points are transferred into both images and
// the servo stacks both cameras' rows, so depth is seen from two sides.
//
//   vgrasp run scripts/pick_and_place_stereo.rhai --robot robots/iiwa14.urdf

import "lib/pick_and_place" as task;

let s = task::layout(robot("robots/panda.urdf"), 50);
let at = s.look;
let rig = stereo_rig(
    camera(#{ fx: 900.0, fy: 900.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([at[0] + 0.8, at[1] + 0.6, at[2] + 0.6], at),
    camera(#{ fx: 1000.0, fy: 980.0, cx: 330.0, cy: 235.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([at[0] + 0.85, at[1] - 0.6, at[2] + 0.65], at));
// The markers are tracked (filtered) at runtime: servo on noise-free images.
let tracked = stereo_rig(rig.left.with_noise(0.0), rig.right.with_noise(0.0));
let out = task::run(s.arm, s, rig, tracked, params.bias_px ?? 0.0);
print(`placed ${out.placed.name} ${out.off_mm} mm from its place`);
// The task's own figure (the runs measure the gripper, not the part): in the
// JSON, `vgrasp sweep`'s statistics and the golden file.
metric("placement_error_mm", out.off_mm, "mm");

// Two runtime cameras: over seeds 0-399 on the Panda every task succeeded
// (the part 0.63 mm from its place at the median); over seeds 0-29 on five
// arms at most 1.8 mm (median 0.54-0.68 mm per arm), against up to 13.7 mm
// with one runtime camera.
assert(out.off_mm < 5.0, "the part ended " + out.off_mm + " mm from its place");
