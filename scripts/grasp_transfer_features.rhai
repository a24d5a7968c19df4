// The lab finds its own correspondences (paper section 4: "a large set of
// point correspondences" gives the lab rig's epipolar geometry). The part
// carries a printed texture of random black-and-white cells; each lab
// camera photographs it; the lab finds corners, matches them by zero-mean
// normalised cross-correlation and keeps the matches that agree on one
// fundamental matrix (RANSAC). Those join the object and gripper points in
// the lab's projective reconstruction. Then the grasp is transferred and
// executed as in grasp_transfer.rhai.

// Correlation needs the two lab images to look alike: a short baseline (10
// cm at 0.9 m, 6 degrees). grasp_transfer.rhai's rig (90 cm apart) sees the
// texture turned by 25 degrees between its images, and correlation finds
// almost nothing there.
let lab = stereo_rig(
    camera(#{ fx: 1200.0, fy: 1150.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([1.25, 0.05, 0.80], [0.60, 0.00, 0.12]),
    camera(#{ fx: 1150.0, fy: 1120.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.5 })
        .look_at([1.23, -0.05, 0.83], [0.60, 0.00, 0.12]));

// A 20 cm block: its solid carries the texture (3 x 3 tiles of 5 x 5 cells
// a face); 20 labelled feature points inside it for the transfer.
let part = object(cube_points(20, 0.2), #{ size: [0.2, 0.2, 0.2] })
    .placed(pose([0.6, 0.0, 0.1], rpy(0, 0, deg(10))));
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);

// `--set features=false`: the same task on the labelled points alone.
let features = params.features ?? true;
let grasp = plan_grasp(lab, part, grip, part.pose * pose([0.0, 0.0, 0.16]), #{ frames: 10, features: features });
if features {
let found = grasp.lab;
print(`lab: ${found.corners[0]} and ${found.corners[1]} corners, ${found.matches} matches, ${found.inliers} agree on F (${found.epipolar_rms_px} px RMS)`);
// Over seeds 0-7 of the engine's test on this scene: 219-245 matches, of
// which 17-20 % are wrong (the random cells repeat), 179-201 kept, the
// inliers' Sampson distance 0.09-0.13 px RMS. These bounds fail on a broken
// detector or matcher, not on a seed.
assert(found.matches >= 100, `only ${found.matches} matches`);
assert(found.inliers >= 0.6 * found.matches, `only ${found.inliers} of ${found.matches} agree on F`);
assert(found.epipolar_rms_px < 0.3, `epipolar residual ${found.epipolar_rms_px} px`);
}

// Runtime: the object has moved and turned; one camera, about 1 m away.
let moved = part.placed(pose([0.55, 0.08, 0.1], rpy(0, 0, deg(35))));
let cam = camera(#{ fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512, noise_px: 0.5 })
    .look_at([0.05, 0.95, 0.75], [0.55, 0.08, 0.2]);
let target = grasp.setpoint(cam, moved, #{ frames: 10 });

let goal_guess = moved.pose * pose([0.0, 0.0, 0.16]);
let hand = free_gripper(grip, goal_guess.rotated([0, 1, 1], deg(25)).translated([0.12, -0.1, 0.12]));
let run = servo(hand, cam.with_noise(0.0), target, #{ label: "transfer", max_steps: 500 });
metric("grasp_error_mm", run.position_error_mm, "mm");
print(run);
print(`  position error ${run.position_error_mm} mm, rotation error ${run.rotation_error_deg} deg`);
assert(run.converged, run.stop_reason + " " + run.stop_detail);
// The short baseline is the price of correlation: the lab's depth is weak,
// so the grasp errs more than grasp_transfer.rhai's (median 2.5 mm). Over
// seeds 0-99 every run converged; the grasp error had a median of 7.1 mm,
// a p90 of 20.0 mm and a worst case of 29.9 mm (on the labelled points
// alone, --set features=false: 8.3, 19.9 and 29.2 mm). With the cameras 16
// cm apart correlation finds fewer right matches, and one plan in five is
// refused: the matches agreed on an F the labelled points do not fit. This
// bound catches a broken pipeline, not a noisy seed.
assert(run.position_error_mm < 50.0, "position error " + run.position_error_mm + " mm");
