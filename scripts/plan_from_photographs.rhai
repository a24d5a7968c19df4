// Planning from photographs (issue 18): the lab's two cameras photograph
// the object and the gripper held at the grasp, both carrying AprilTags
// (family 36h11); the plan is made from the two images alone. A tag's id
// says which four labelled points its corners are, so no correspondence
// search is needed. Then the grasp is transferred into a runtime camera
// and executed as in grasp_transfer.rhai.
//
// Here the simulator takes the photographs (`photograph`); with your own,
// load them instead: plan_grasp(load_image("left.png"), load_image("right.png"), part_tags, grip).

// The lab: two uncalibrated cameras 90 cm apart (their parameters only
// render the photographs).
let lab = stereo_rig(
    camera(#{ fx: 1200.0, fy: 1150.0, cx: 320.0, cy: 240.0, width: 640, height: 480 })
        .look_at([1.25, 0.45, 0.80], [0.60, 0.00, 0.12]),
    camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480 })
        .look_at([1.20, -0.45, 0.85], [0.60, 0.00, 0.12]));

// A 20 cm block with four 7 cm tags: two on its top face (near the lab's
// side, clear of the gripper's tags in the photographs), two on the face
// towards the lab (a tag's frame: x right, y down, z into the surface).
let up = rpy(PI(), 0, 0);
let towards_x = rpy(0, deg(-90), 0);
let part_tags = apriltags([
    #{ id: 10, size: 0.07, at: pose([0.05, -0.05, 0.1], up) },
    #{ id: 12, size: 0.07, at: pose([0.05, 0.05, 0.1], up * rpy(0, 0, deg(20))) },
    #{ id: 11, size: 0.07, at: pose([0.1, -0.05, 0.0], towards_x) },
    #{ id: 13, size: 0.07, at: pose([0.1, 0.05, 0.0], towards_x * rpy(0, 0, deg(-20))) },
]);
let part = object(part_tags.points, #{ size: [0.2, 0.2, 0.2] })
    .placed(pose([0.6, 0.0, 0.1], rpy(0, 0, deg(10))));

// The gripper's markers: two 6 cm tags, one facing up, one turned 35 deg
// towards the lab (eight corners, not on one plane).
let grip = apriltags([
    #{ id: 0, size: 0.06, at: pose([-0.04, -0.045, 0.0], up) },
    #{ id: 1, size: 0.06, at: pose([-0.04, 0.045, 0.02], up * rpy(0, deg(-35), 0)) },
]);
let at_grasp = part.pose * pose([0.0, 0.0, 0.16]);

// The photographs: what each lab camera sees of both (default sensor:
// 0.5 px blur, read and shot noise, 8 bits).
let scene = [[part_tags, part.pose], [grip, at_grasp]];
let left = lab.left.photograph(scene);
let right = lab.right.photograph(scene);
let seen = find_tags(left).map(|t| t.id);
print(`left photograph: tags ${seen}`);
// Every tag of both layouts. (Noise once made a phantom, in 1 of 1,000
// seeds: a "tag 75", 2 bits corrected, decision margin 4 where the real
// ones read about 160, at the frame's edge. The detector now drops
// margins under 20; the plan takes tags by their ids in any case.)
for id in [0, 1, 10, 11, 12, 13] {
    assert(seen.contains(id), `the left photograph does not show tag ${id}: ${seen}`);
}

// The plan sees only the two images. It carries no truth; the simulator
// tells it where things were, for the run's grasp error alone.
let grasp = plan_grasp(left, right, part_tags, grip).with_truth(part, at_grasp);

// Runtime: the object has moved and turned; one camera about 1 m away
// sees its tags' corners over 10 frames (0.5 px).
let moved = part.placed(pose([0.55, 0.08, 0.1], rpy(0, 0, deg(35))));
let cam = camera(#{ fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512, noise_px: 0.5 })
    .look_at([0.05, 0.95, 0.75], [0.55, 0.08, 0.2]);
let target = grasp.setpoint(cam, moved, #{ frames: 10 });

let goal_guess = moved.pose * pose([0.0, 0.0, 0.16]);  // only to place the start
let start = goal_guess.rotated([0, 1, 1], deg(25)).translated([0.12, -0.1, 0.12]);
let run = servo(free_gripper(grip, start), cam.with_noise(0.0), target, #{ label: "photographs", max_steps: 500 });
print(run);
assert(run.converged, run.stop_reason + " " + run.stop_detail);
// Over CLI seeds 10000-10999 (a sweep): every run converged in 134-207
// cycles; the grasp error's median was 7.8 mm, p90 19.2, p99 28.9, the
// worst 38.2 (seeds 0-11 alone had given a median of 3.3: a lucky dozen).
// Most of it is the runtime camera's 0.5 px over 10 frames, not the
// photographs: with 1 frame the median of 20 seeds is 21 mm. The bound
// catches a broken pipeline, not a noisy seed.
assert(run.position_error_mm < 60.0, `grasp error ${run.position_error_mm} mm`);

// What holds over seeds: photographs, plan, transfer and servo again in 20
// trials, each with its own sensor and pixel noise.
fn photo_trial(lab, scene, part, part_tags, grip, at_grasp, moved, cam, start) {
    let grasp = plan_grasp(lab.left.photograph(scene), lab.right.photograph(scene), part_tags, grip)
        .with_truth(part, at_grasp);
    let target = grasp.setpoint(cam, moved, #{ frames: 10 });
    servo(free_gripper(grip, start), cam.with_noise(0.0), target, #{ label: "photographs", max_steps: 500 })
}
let t = trials(20, |seed| photo_trial(lab, scene, part, part_tags, grip, at_grasp, moved, cam, start));
print(t);
// Over CLI seeds 0, 1, 2, 3, 7, 23 and 41 every trial converged; the median
// grasp error was 6.7-11.3 mm and the 90th percentile 17.3-19.3 mm: the
// single run's law (a trial is that run under its own seed; rerun alone at
// seed 0's 20 trial seeds, the single run gives their median, 11.6 mm). As in
// grasp_transfer.rhai, the checks are what 20 trials can show at 95 %
// confidence: each fails only when the trials show the claim false.
t.expect_rate(|r| r.converged, 0.8);
t.expect_quantile("position_error_mm", 0.5, 20.0);
