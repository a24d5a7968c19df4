// Bin picking, calibration-free, in a cell that holds its objects.
//
// A part (a 12 x 6 x 12 cm block, 0.2 kg) rests on a table; a bin (20 x 15
// cm inside, 8 cm walls) stands on the table beside it. An uncalibrated lab
// rig watched a demonstration: the gripper at the grasp on the part and over
// the bin, each also 10 cm back along the approach. At runtime the part and
// the bin have moved; one runtime camera sees them. The arm servos to the
// pre-grasp and the grasp, closes, lifts, servos over the bin and lets go:
// the part falls (rapier3d) and settles. Every leg is checked against the
// table and the bin (the links, the fingers and the carried part: a contact
// stops the run as `collision`).
//
//   vgrasp run scripts/bin_picking.rhai --json
//   vgrasp run scripts/bin_picking.rhai --robot robots/ur5e.urdf
//   vgrasp sweep scripts/bin_picking.rhai --trials 30     the in-bin rate
//   vgrasp run scripts/bin_picking.rhai --set n=24 --set width=0.04
//       a thinner part with fewer feature points: the plan, and the grasp, worse

let arm = robot("robots/panda.urdf");
let j0 = arm.jaw_pose;                 // the jaws at home (approach axis down)
let h = 0.03;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
arm.attach(grip, arm.tip_T_jaw * pose([0.0, -0.11, -0.08]));

// The cell: the table's top 27 cm below the home jaws, in front of the arm;
// the bin's floor on it. Objects' frames have z down, as the jaws'.
let top_z = j0.translation[2] - 0.27;
let table = table([0.5, 0.7, 0.04], pose([j0.translation[0] + 0.10, 0.0, top_z]));
let on_table = |dx, dy, yaw| j0.rotated([0, 0, 1], deg(yaw)).translated([dx, dy, top_z - j0.translation[2]]);

// The part: a 12 x 6 x 12 cm block (0.2 kg), 80 feature points over it,
// held across its 6 cm at its centre. (A thinner part transfers worse: at 4
// cm deep with 24 points the grasp missed on 5 of 6 seeds.)
let S = params.size ?? 0.12;
let W = params.width ?? 0.06;
let N = params.n ?? 80;
let pts = cube_points(N, S).map(|p| [p[0], p[1] * W / S, p[2]]);
let part = object(pts, #{ name: "part", width: W, size: [S, W, S], mass: 0.2 });
// The bin's features: 40 points over its rim and walls, in a frame at the
// floor's centre.
let bin_pts = cube_points(40, 0.16).map(|p| [p[0] * 1.25, p[1] * 0.94, p[2] * 0.5 - 0.04]);
let bin_features = object(bin_pts, #{ name: "bin" });
// The bin's own frame has z up: its floor's top face, 1 cm above the table.
let bin_at = |dx, dy, yaw| bin([0.20, 0.15, 0.08], 0.01,
    pose([j0.translation[0] + dx, j0.translation[1] + dy, top_z + 0.01]).rotated([0, 0, 1], deg(yaw)));

// The lab's demonstration (the part set down on the table, at rest).
let cell_lab = [table, bin_at.call(0.05, 0.17, 0)];
let part_lab = settle(part.placed(on_table.call(0.05, -0.10, 0).translated([0.0, 0.0, S / 2.0 + 0.002])), cell_lab);
let bin_lab = bin_features.placed(on_table.call(0.05, 0.17, 0).translated([0.0, 0.0, 0.01]));
let centre = j0.translated([0.05, 0.05, -0.17]).translation;
let lab = stereo_rig(
    camera(#{ fx: 1100.0, fy: 1050.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([centre[0] + 1.15, centre[1] + 0.5, centre[2] + 0.75], centre),
    camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([centre[0] + 1.1, centre[1] - 0.55, centre[2] + 0.8], centre));
// Over the bin: the plate's bottom 3 cm above the floor (its centre 8 cm).
let bin_T_part = pose([0.0, 0.0, -0.08]);
let grasp = plan_grasp(lab, part_lab, grip, arm.gripper_at(part_lab), #{ frames: 50, approach: 0.10 });
let over = arm.gripper_at(part_lab.placed(bin_lab.pose * bin_T_part));
let drop = plan_grasp(lab, bin_lab, grip, over, #{ frames: 50, approach: 0.10 });

// Runtime: the part and the bin have moved and turned.
let the_bin = bin_at.call(0.02, 0.19, -12);
let cell = [table, the_bin];
let part_now = settle(part.placed(on_table.call(0.10, -0.08, 25).translated([0.0, 0.0, S / 2.0 + 0.002])), cell);
let bin_now = bin_features.placed(on_table.call(0.02, 0.19, -12).translated([0.0, 0.0, 0.01]));
let look = j0.translated([0.05, 0.05, -0.15]).translation;
let cam = camera(#{ fx: 900.0, fy: 900.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
    .look_at([look[0] + 0.8, look[1] + 0.6, look[2] + 0.6], look);
let tracked = cam.with_noise(0.0);
let pick = grasp.setpoints(cam, part_now, #{ frames: 50 });
let place = drop.setpoints(cam, bin_now, #{ frames: 50 });

fn leg(arm, cam, sp, label, cell) {
    let run = servo(arm, cam, sp, #{ label: label, gain: 0.5, until_px: 0.8, max_steps: 600, obstacles: cell });
    if !run.converged {
        throw `${label}: ${run.stop_reason} ${run.stop_detail}`;
    }
    arm
}

phase("pre-grasp", || leg(arm, tracked, pick.approach, "pre-grasp", cell));
// A missed grasp rewinds to the pre-grasp and looks again (a fresh
// set-point from new runtime frames), up to twice.
let looks = 0;
phase("grasp", #{ on_fail: "pre-grasp", rewinds: 2 }, || {
    let target = if looks == 0 { pick.grasp } else { grasp.setpoints(cam, part_now, #{ frames: 50 }).grasp };
    looks += 1;
    leg(arm, tracked, target, "grasp", cell);
    arm.close_gripper(part_now)
});
phase("lift", || arm.move_by(pose([0.0, 0.0, 0.10]), #{ label: "lift", obstacles: cell }));
phase("over the bin", || leg(arm, tracked, place.approach, "over the bin", cell));
phase("lower", || leg(arm, tracked, place.grasp, "lower", cell));
// The release fails as a phase if the part comes to rest outside the bin.
let released = phase("release", || arm.open_gripper(#{ obstacles: cell, into: the_bin }));
print(`release: ${released.detail}`);
phase("retreat", || arm.move_by(pose([0.0, 0.0, 0.10]), #{ label: "retreat", obstacles: cell }));

// Where it should have come to rest: released from the demonstrated pose
// over the bin where the bin is now (the truth, read only to score).
let wanted = settle(part_now.placed(bin_now.pose * bin_T_part), cell);
let off_mm = released.pose.distance_to(wanted.pose) * 1000.0;
metric("in_bin", if released.inside { 1.0 } else { 0.0 });
metric("rest_error_mm", off_mm, "mm");
metric("tilt_deg", released.tilt_deg, "deg");
print(`the part came to rest ${off_mm} mm from where the demonstration would put it`);

// Over seeds 0-29: the part came to rest inside the bin on every seed (its
// rest 0.3-11.7 mm from the demonstration's, median 3.4 mm; tilt under 0.5
// deg). The bin's walls stand 4 cm or more from the part's sides, so the
// rest error has room to spare:
assert(off_mm < 30.0, "the part came to rest " + off_mm + " mm from where it should");
