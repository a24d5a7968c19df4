// Calibration-free grasping (paper sections 4 and 6): an uncalibrated lab
// rig plans the grasp projectively; a different runtime camera, with other
// intrinsics and pose, executes it with the free gripper. Nothing metric
// passes from the lab to the runtime: the set-point comes from the lab
// images and the runtime images of the object alone.

// The lab: two uncalibrated cameras (their parameters are only used to
// render their images), 0.5 px noise, K = 10 learning frames.
let lab = stereo_rig(
    camera(#{ fx: 1200.0, fy: 1150.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([1.25, 0.45, 0.80], [0.60, 0.00, 0.12]),
    camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([1.20, -0.45, 0.85], [0.60, 0.00, 0.12]));

// The object: 20 feature points in a 20 cm cube; the gripper's 4 markers (a
// tetrahedron). Few markers matter: a noisy set-point is not exactly the image
// of any rigid marker pose, and the servo can only cancel the part of the
// error that a gripper motion explains (6 of the 2n coordinates).
let part = object(cube_points(20, 0.2)).placed(pose([0.6, 0.0, 0.1], rpy(0, 0, deg(10))));
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);

// The grasp: the gripper 16 cm above the object's centre, aligned with it.
let grasp = plan_grasp(lab, part, grip, part.pose * pose([0.0, 0.0, 0.16]), #{ frames: 10 });

// Runtime: the object has moved and turned; one camera, other intrinsics
// and pose, about 1 m away. It sees the object over 10 frames (0.5 px).
let moved = part.placed(pose([0.55, 0.08, 0.1], rpy(0, 0, deg(35))));
let cam = camera(#{ fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512, noise_px: 0.5 })
    .look_at([0.05, 0.95, 0.75], [0.55, 0.08, 0.2]);
// The set-point is the maximum-likelihood one (the default estimator): a
// projective bundle adjustment over both lab cameras, the runtime camera,
// the object and gripper points and every observation.
let target = grasp.setpoint(cam, moved, #{ frames: 10, estimator: "ml" });

// Servo the free gripper from 20 cm away, turned 25 deg. The markers are
// tracked noise-free here (a tracker filters them); the set-point carries
// the lab's and the runtime's noise.
let goal_guess = moved.pose * pose([0.0, 0.0, 0.16]);  // only to place the start
let hand = free_gripper(grip, goal_guess.rotated([0, 1, 1], deg(25)).translated([0.12, -0.1, 0.12]));
let run = servo(hand, cam.with_noise(0.0), target, #{ label: "transfer", max_steps: 500 });
print(run);
print(`  position error ${run.position_error_mm} mm, rotation error ${run.rotation_error_deg} deg`);
// A transferred set-point carries the lab's and the runtime's noise, so no
// marker pose reproduces it exactly: the run settles within until_px of the
// set-point's own residual (the best pose fitted to it), reported as
// setpoint_residual_px.
assert(run.converged, run.stop_reason + " " + run.stop_detail);
assert(run.final_error_px <= run.setpoint_residual_px + 0.5, "did not settle on the set-point");
// With one runtime camera the depth is the weak direction: 0.1 px of
// set-point error is about 1 mm along the optical axis for 8 cm of markers
// at 1 m. Over seeds 0-29 every run converges (126-199 cycles), the grasp
// error has a median of 2.5 mm and a worst case of 10.7 mm. The bound below
// catches a broken pipeline, not a noisy seed; the distribution is a job for
// statistics over trials.
assert(run.position_error_mm < 25.0, "position error " + run.position_error_mm + " mm");

// What holds over seeds: the whole pipeline (lab images, transfer, servo)
// again in 50 trials, each with its own noise.
fn transfer_trial(lab, part, grip, moved, cam, start) {
    let grasp = plan_grasp(lab, part, grip, part.pose * pose([0.0, 0.0, 0.16]), #{ frames: 10 });
    let target = grasp.setpoint(cam, moved, #{ frames: 10 });
    servo(free_gripper(grip, start), cam.with_noise(0.0), target, #{ label: "transfer", max_steps: 500 })
}
let start = goal_guess.rotated([0, 1, 1], deg(25)).translated([0.12, -0.1, 0.12]);
let t = trials(50, |seed| transfer_trial(lab, part, grip, moved, cam, start));
print(t);
print(`  grasp error over 50 trials: median ${t.median("position_error_mm")} mm, p90 ${t.quantile("position_error_mm", 0.9)} mm, max ${t.max("position_error_mm")} mm`);
// Over CLI seeds 0-25 (each also draws other object points): every trial
// converged in each set of 50, the median grasp error was 1.6-4.6 mm and
// the 90th percentile 5.4-10.4 mm; over seeds 0-199 one set (seed 120) has
// its p90 at 16.3 mm, so no bound on one set's p90 holds for every seed.
// What the 50 trials can show at 95 % confidence is asserted instead: each
// check fails only when the trials show the claim false (the rate's exact
// upper bound below 90 %, the quantile's order-statistic lower bound at or
// above its threshold), which a healthy pipeline does at well under 5 % of
// seeds, and a broken one at once.
t.expect_rate(|r| r.converged, 0.9);
t.expect_quantile("position_error_mm", 0.5, 8.0);
t.expect_quantile("position_error_mm", 0.9, 16.0);
