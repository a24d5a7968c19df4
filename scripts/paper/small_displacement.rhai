// The paper's small displacement (Horaud, Dornaika, Espiau 1998, section 5,
// Figure 4 left): 15 deg in orientation and 35 cm in depth, the depth offset
// AWAY from the camera. A fixed camera with the paper's intrinsics watches
// four markers on alternate corners of a 10 cm cube (a regular tetrahedron)
// centred on the gripper origin; the goal is 1 m in front of the camera.
// Same scenario as ViSP's cross-check in docs/architecture.md (exact 93 cycles,
// constant 125).

// max - min of the per-cycle ratio ||e_k+1|| / ||e_k||.
fn ratio_spread(e) {
    let lo = 1e9;
    let hi = 0.0;
    for i in 1..e.len() {
        let r = e[i] / e[i - 1];
        if r < lo { lo = r; }
        if r > hi { hi = r; }
    }
    hi - lo
}

let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
let h = 0.05;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);

// Orientation Rxyz(10, -20, 15) deg = Rx Ry Rz, as ViSP's vpRxyzVector.
let goal = pose([0.0, 0.0, 1.0], rxyz(deg(10), deg(-20), deg(15)));
// Rotate 15 deg about the camera-frame axis (1,1,1) through the gripper
// origin, then move 35 cm along the optical axis, away from the camera.
let start = goal.rotated([1, 1, 1], deg(15)).translated([0.0, 0.0, 0.35]);

let target = setpoint(cam, grip, goal);

// pose: "estimated" (the default): the controller computes the markers' pose
// from their image points every cycle, as the paper does; nothing is read
// from the simulator's truth.
// A servo leaves the gripper where it ends: each run starts a fresh one.
let opts = #{ gain: 0.5, rate_hz: 10.0, until_px: 0.5, max_steps: 400, pose: "estimated" };
let exact = servo(free_gripper(grip, start), cam, target, opts + #{ jacobian: "exact", label: "exact" });
let constant = servo(free_gripper(grip, start), cam, target, opts + #{ jacobian: "constant", label: "constant" });
let mean = servo(free_gripper(grip, start), cam, target, opts + #{ jacobian: "mean", label: "mean" });
// The paper's own constant Jacobian: L at the set-point, Theta at the start,
// the screw in the initial gripper frame.
let paper = servo(free_gripper(grip, start), cam, target, opts + #{ jacobian: "paper_constant", label: "paper_constant" });

print(exact);
print(constant);
print(mean);
print(paper);

// What we observe (ViSP agrees: exact 93 cycles, constant 125): the exact
// Jacobian decays exponentially, 0.95 per cycle, to 0.5 px in 93 cycles.
assert(exact.converged && exact.final_error_px < 0.5, "exact: " + exact.stop_reason);
assert(exact.steps >= 90 && exact.steps <= 96, "exact took " + exact.steps + " cycles");
// The constant Jacobian still converges, slower, and its per-cycle decay
// ratio wanders (not exponential) where the exact one stays at 0.95.
assert(constant.converged && constant.steps >= 123 && constant.steps <= 127, "constant took " + constant.steps);
assert(ratio_spread(exact.error_norm_px) < 0.01, "exact is not exponential");
assert(ratio_spread(constant.error_norm_px) > 0.03, "constant looks exponential");
assert(mean.converged && mean.steps > exact.steps && mean.steps < constant.steps, "mean took " + mean.steps);
// The paper's constant Jacobian converges too, in 123 cycles here, slower
// than the exact one.
assert(paper.converged && paper.steps >= 121 && paper.steps <= 125, "paper_constant took " + paper.steps);
