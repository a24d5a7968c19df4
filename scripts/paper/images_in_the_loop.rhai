// The paper's large displacement (as large_displacement.rhai) with images
// in the loop: the four markers are printed dots, the camera renders what
// it sees (true intrinsics, a little defocus, read and shot noise, 8-bit
// levels), and the controller finds, identifies and tracks the dots in the
// grey levels before it servos on them. Nothing hands it labelled points.
//
// The markers are a regular tetrahedron: twelve rotations map it onto
// itself, so alike dots could not be told apart from an image (the tracker
// refuses them as ambiguous). `images: true` prints them in four sizes,
// 4 to 7.8 mm, each a quarter bigger than the last.

let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
let h = 0.05;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);
let goal = pose([0.0, 0.0, 1.0], rxyz(deg(10), deg(-20), deg(15)));
let start = goal.rotated([1, 1, 1], deg(30)).translated([0.0, 0.0, 0.7]);
let target = setpoint(cam, grip, goal);

let opts = #{ gain: 0.5, rate_hz: 10.0, until_px: 0.5, max_steps: 400, images: true };
let exact = servo(free_gripper(grip, start), cam, target, opts + #{ jacobian: "exact", label: "exact" });
let constant = servo(free_gripper(grip, start), cam, target, opts + #{ jacobian: "constant", label: "constant" });
for run in [exact, constant] {
    let t = run.tracking;
    print(run);
    print(`  tracking: ${t.detected} dots found, ${t.lost} lost, ${t.mean_residual_px} px from prediction (${t.expected} cycles where the controller expected them)`);
}

// With labelled points the exact Jacobian takes 103 cycles (ViSP too). On
// images the detector's noise (0.025 px from the controller's expectation
// to the detection) leaves it within a few cycles: 102 to 103 over seeds
// 0-19.
assert(exact.converged, "exact: " + exact.stop_reason + " " + exact.stop_detail);
assert(exact.steps >= 98 && exact.steps <= 108, "exact took " + exact.steps + " cycles");
// The constant Jacobian still first drives the markers away: its error
// peaks at 1.86 times the initial one (1.857-1.858 over seeds 0-19), as
// with points, and it converges in 156-158 cycles (158 with points).
assert(constant.peak_error_px > 1.8 * constant.initial_error_px, "constant: no overshoot");
assert(constant.converged && constant.steps >= 150 && constant.steps <= 166, "constant took " + constant.steps);
// Identity came once, from the first whole frame, and held.
for run in [exact, constant] {
    let t = run.tracking;
    assert(t.acquisitions == 1 && t.ambiguous == 0, run.label + ": " + t);
    assert(t.mean_residual_px < 0.5, run.label + ": residual " + t.mean_residual_px);
}
