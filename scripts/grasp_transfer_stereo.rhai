// The grasp of grasp_transfer.rhai, servoed with both cameras of a runtime
// stereo rig (the paper's two-camera law at the end of its transfer section):
// each camera's rows stack, each with its own Theta from its own pose
// estimate; the set-point is transferred into both runtime images.

let lab = stereo_rig(
    camera(#{ fx: 1200.0, fy: 1150.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([1.25, 0.45, 0.80], [0.60, 0.00, 0.12]),
    camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([1.20, -0.45, 0.85], [0.60, 0.00, 0.12]));
let part = object(cube_points(20, 0.2)).placed(pose([0.6, 0.0, 0.1], rpy(0, 0, deg(10))));
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);
// 30 learning and runtime frames (grasp_transfer.rhai uses 10): with two
// runtime images the servo must satisfy both set-points at once, and a gripper
// pose can cancel only 6 of their 16 coordinates, so the rest of the set-point
// noise stays in the images. At 0.5 px noise and 10 frames the ML set-point is
// about 0.3 px off per point, which leaves 0.5-1.2 px per image; 30 frames
// bring it below 0.5 px (9 seeds in 10).
let grasp = plan_grasp(lab, part, grip, part.pose * pose([0.0, 0.0, 0.16]), #{ frames: 30 });

// Runtime: another rig, other intrinsics, about 1 m from the moved object.
let moved = part.placed(pose([0.55, 0.08, 0.1], rpy(0, 0, deg(35))));
let runtime = stereo_rig(
    camera(#{ fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512, noise_px: 0.5 })
        .look_at([0.05, 0.95, 0.75], [0.55, 0.08, 0.2]),
    camera(#{ fx: 1100.0, fy: 1080.0, cx: 270.0, cy: 250.0, width: 512, height: 512, noise_px: 0.5 })
        .look_at([0.95, 0.85, 0.80], [0.55, 0.08, 0.2]));
let targets = grasp.setpoint(runtime, moved, #{ frames: 30, estimator: "ml" });

// Markers tracked noise-free during the servo (see grasp_transfer.rhai).
let quiet = stereo_rig(runtime.left.with_noise(0.0), runtime.right.with_noise(0.0));
let start = (moved.pose * pose([0.0, 0.0, 0.16])).rotated([0, 1, 1], deg(25)).translated([0.12, -0.1, 0.12]);
// until_px 0.8: one gripper pose must satisfy both noisy set-points at once,
// and what it leaves in each image (0.2-0.7 px over seeds 0-29) is more than
// each set-point's own residual says. The run then ends at the
// least-squares fixed point: settled, with no motion explaining more than
// until_px of what is left.
let run = servo(free_gripper(grip, start), quiet, targets, #{ label: "stereo transfer", max_steps: 500, until_px: 0.8 });
print(run);
print(`  per camera ${run.camera_final_error_px} px, position error ${run.position_error_mm} mm`);
// One seed proves little: what holds is stated over trials below.
// Two runtime cameras pin the depth down (one camera: a grasp error of
// 2-5 mm median, see grasp_transfer.rhai).

// What holds over seeds: the whole pipeline again in 30 trials.
fn stereo_trial(lab, part, grip, moved, runtime, quiet, start) {
    let grasp = plan_grasp(lab, part, grip, part.pose * pose([0.0, 0.0, 0.16]), #{ frames: 30 });
    let targets = grasp.setpoint(runtime, moved, #{ frames: 30 });
    servo(free_gripper(grip, start), quiet, targets, #{ label: "stereo transfer", max_steps: 500, until_px: 0.8 })
}
let t = trials(30, |seed| stereo_trial(lab, part, grip, moved, runtime, quiet, start));
print(t);
print(`  grasp error over 30 trials: median ${t.median("position_error_mm")} mm, p90 ${t.quantile("position_error_mm", 0.9)} mm`);
// Over CLI seeds 0-11: all 30 trials converged each time, the median grasp
// error was 0.30-0.41 mm and the 90th percentile 0.47-0.62 mm. Asserted
// with margin, for any seed:
assert(t.rate(|r| r.converged) >= 0.9, "fewer than 90% of the trials converged");
assert(t.median("position_error_mm") < 0.8, "median grasp error " + t.median("position_error_mm") + " mm");
assert(t.quantile("position_error_mm", 0.9) < 1.5, "90th percentile " + t.quantile("position_error_mm", 0.9) + " mm");
