// scripts/pick_and_place.rhai with images in the loop: the six markers on
// the bracket are printed dots (4 to 12 mm, each a quarter bigger than the
// last: their cube layout has a half-turn symmetry that alike dots could
// not break), the runtime camera renders them with its noise, and every
// servo leg runs on what the controller finds, identifies and tracks in the
// grey levels, the arm's links and the held part hiding the dots they
// stand in front of.
//
//   vgrasp run scripts/pick_and_place_images.rhai                          Panda
//   vgrasp run scripts/pick_and_place_images.rhai --robot robots/ur5e.urdf UR5e
//   vgrasp run scripts/pick_and_place_images.rhai --set images=false       points
//
// The camera stands a little further round and lower than
// pick_and_place.rhai's (0.7, 0.7, 0.5 m from the scene's centre instead of
// 0.8, 0.6, 0.6). From that one, at the UR5e's place pose, markers 0 and 1
// lie on one line of sight, so their dots merge into one blob and the place
// leg cannot see every marker (labelled points pass through each other;
// dots do not).
//
// Over seeds 0-29, with images and with points (--set images=false), the
// same camera: every task succeeds on the Panda (the part placed within
// median 3.28 mm, p90 6.7 mm with images; 3.29 and 6.7 with points) and on
// the UR5e (median 2.71 mm, p90 6.1 mm; 2.73 and 6.1 with points). The
// links and the held part are drawn in the images (`vgrasp run --frames`
// saves what the camera rendered), and the dots are printed once, facing
// the camera at the first leg.

import "lib/pick_and_place" as task;

let s = task::layout(robot("robots/panda.urdf"), 50);
// `--set images=false`: the same task, camera and seeds on labelled points.
s.servo = #{ images: params.images ?? true };
let cam = camera(#{ fx: 900.0, fy: 900.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
    .look_at([s.look[0] + 0.7, s.look[1] + 0.7, s.look[2] + 0.5], s.look);
// The set-points come from the runtime camera's points (the part's feature
// points, 0.5 px noise); the servo legs see the dots' rendered images.
let out = task::run(s.arm, s, cam, cam.with_noise(0.0), params.bias_px ?? 0.0);
print(`placed ${out.placed.name} ${out.off_mm} mm from its place`);
metric("placement_error_mm", out.off_mm, "mm");
assert(out.off_mm < 25.0, "the part ended " + out.off_mm + " mm from its place");
