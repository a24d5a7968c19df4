// The tutorial's pick (docs/tutorial.md builds this file step by step).
//
// A Panda picks a part calibration-free: an uncalibrated lab rig watched a
// demonstration (the gripper at the grasp on the part, and 10 cm back along
// the approach); at runtime the part has moved and one runtime camera,
// never calibrated against the robot, sees it. The plan transfers into that
// camera's image as set-points; the arm servos to the pre-grasp and the
// grasp, closes its jaws and lifts. Phases, two metrics, and a verdict over
// trials.
//
//   vgrasp run scripts/tutorial_pick.rhai
//   vgrasp run scripts/tutorial_pick.rhai --json --plot-image planes.svg
//   vgrasp test scripts/tutorial_pick.rhai --seed 3
//   vgrasp run scripts/tutorial_pick.rhai --set bias_px=40      a missed grasp, a rewind, a second look

// 1. The arm, and its jaws at home.
let arm = robot("robots/panda.urdf");          // tip, home, gripper: robots/panda.vgrasp.json
let j0 = arm.jaw_pose;                         // the jaw frame: z the approach axis (down at home), y the closing axis

// 2. Markers on the hand: six, on a bracket 11 cm out along the closing
// axis and 8 cm back from the jaws, clear of the part the jaws will hold.
let h = 0.03;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
arm.attach(grip, arm.tip_T_jaw * pose([0.0, -0.11, -0.08]));

// 3. The part: 60 feature points over a 10 cm block, held across a 4 cm
// handle at its centre. Objects' frames have z down, as the jaws'.
let part = object(cube_points(60, 0.10), #{ name: "part", width: 0.04 });

// 4. Where the part is now, and the runtime camera that sees it (other
// intrinsics and pose than the lab's; never calibrated against the robot).
let part_now = part.placed(j0.rotated([0, 0, 1], deg(25)).translated([0.10, -0.08, -0.22]));
let look = j0.translated([0.05, 0.05, -0.15]).translation;
let cam = camera(#{ fx: 900.0, fy: 900.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
    .look_at([look[0] + 0.8, look[1] + 0.6, look[2] + 0.6], look);

// 5. The lab: two uncalibrated cameras (their parameters only render their
// images), 0.5 px noise. It sees the part, and the gripper shown where the
// jaws hold the handle (`gripper_at`) and 10 cm back along the approach.
let centre = j0.translated([0.05, 0.05, -0.17]).translation;
let lab = stereo_rig(
    camera(#{ fx: 1100.0, fy: 1050.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([centre[0] + 1.15, centre[1] + 0.5, centre[2] + 0.75], centre),
    camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([centre[0] + 1.1, centre[1] - 0.55, centre[2] + 0.8], centre));
let part_lab = part.placed(j0.translated([0.05, -0.10, -0.22]));
let plan = plan_grasp(lab, part_lab, grip, arm.gripper_at(part_lab), #{ frames: 50, approach: 0.10 });
// The plan transfers into the runtime camera's image: #{ grasp, approach }.
let sp = plan.setpoints(cam, part_now, #{ frames: 50 });
// The markers are tracked (filtered) during a servo: run it on noise-free
// images; the set-points carry the lab's and the runtime's noise.
let tracked = cam.with_noise(0.0);

// 6. One servo leg; a leg that does not converge ends its phase.
fn leg(arm, cam, target, label) {
    let run = servo(arm, cam, target, #{ label: label, until_px: 0.8, max_steps: 600 });
    if !run.converged {
        throw `${label}: ${run.stop_reason} ${run.stop_detail}`;
    }
    run
}

// 7. The task in phases. A missed grasp rewinds to the pre-grasp (the arm
// put back where that phase started), looks again (fresh set-points from new
// runtime frames) and retries, up to three times.
let start = arm.snapshot();
phase("pre-grasp", || leg(arm, tracked, sp.approach, "pre-grasp"));
let looks = 0;
let caught = phase("grasp", #{ on_fail: "pre-grasp", rewinds: 3 }, || {
    // `--set bias_px=40` shifts the first look's set-point 40 px along u:
    // the jaws miss, and the phase rewinds and looks again.
    let target = if looks == 0 {
        sp.grasp.shifted([params.bias_px ?? 0.0, 0.0])
    } else {
        plan.setpoints(cam, part_now, #{ frames: 50 }).grasp
    };
    looks += 1;
    leg(arm, tracked, target, "grasp");
    arm.close_gripper(part_now)
});
print(`grasp after ${looks} look(s): ${caught.detail}`);
let before = arm.held.pose.translation[2];
phase("lift", || arm.move_by(pose([0.0, 0.0, 0.10]), #{ label: "lift" }));
let lifted_mm = (arm.held.pose.translation[2] - before) * 1000.0;

// 8. The task's own figures: in the JSON's `metrics`, `vgrasp sweep`'s
// statistics and a golden file.
let c = caught;
let offset_mm = (c.closing_mm * c.closing_mm + c.lateral_mm * c.lateral_mm + c.depth_mm * c.depth_mm).sqrt();
metric("grasp_offset_mm", offset_mm, "mm");
metric("lift_mm", lifted_mm, "mm");
print(`the handle was ${offset_mm} mm from the jaw centre; the part rose ${lifted_mm} mm`);
assert(caught.grasped, caught.detail);
// The jaws catch a handle up to 20 mm off centre on the closing axis and
// 10 mm along the pads and the approach: a caught part is within 25 mm.
assert(offset_mm < 25.0, `the handle was ${offset_mm} mm from the jaw centre`);
// The lift is open-loop, on the URDF the world also has here: 10 cm.
assert_near(lifted_mm, 100.0, 5.0, "the part did not rise with the hand");

// 9. A verdict over trials: the pipeline again (lab images, plan, transfer,
// both legs) under 20 seeds of its own, each from the same start.
fn pick_trial(arm, start, lab, part_lab, part_now, grip, cam, tracked) {
    arm.restore(start);
    let plan = plan_grasp(lab, part_lab, grip, arm.gripper_at(part_lab), #{ frames: 50, approach: 0.10 });
    let sp = plan.setpoints(cam, part_now, #{ frames: 50 });
    let approach = servo(arm, tracked, sp.approach, #{ label: "pre-grasp", until_px: 0.8, max_steps: 600 });
    let grasp = servo(arm, tracked, sp.grasp, #{ label: "grasp", until_px: 0.8, max_steps: 600 });
    [approach, grasp]
}
let t = trials(20, |seed| pick_trial(arm, start, lab, part_lab, part_now, grip, cam, tracked));
print(t);
// Over CLI seeds 0-299 every set of 20 converged 20 of 20; a set's median
// grasp error was 1.25-5.43 mm (2.75 mm typical) and its p90 3.1-13.8 mm.
// (The single run above: the handle 0.2-11.0 mm from the jaw centre, median
// 2.6 mm; a second look was needed on 2 of the 300 seeds.) The verdicts
// below fail only when the 20 trials show the claim false at 95 %
// confidence (the rate's exact upper bound below 80 %, the median's
// order-statistic lower bound at or above 10 mm): a margin of about 2x
// over the worst set seen. A p90 claim needs at least 29 trials.
t.expect_rate(|r| r.converged, 0.8);
t.expect_quantile("position_error_mm", 0.5, 10.0);
