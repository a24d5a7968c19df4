// The paper's large displacement (Horaud, Dornaika, Espiau 1998, section 5,
// Figure 4 right): 30 deg in orientation and 70 cm in depth, the depth offset
// AWAY from the camera. A fixed camera with the paper's intrinsics watches
// four markers on alternate corners of a 10 cm cube (a regular tetrahedron)
// centred on the gripper origin; the goal is 1 m in front of the camera.
// Same scenario as ViSP's cross-check in docs/architecture.md (exact 103 cycles,
// constant 158 with the error growing to 1.86x first, mean 134).

let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
let h = 0.05;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);

// Orientation Rxyz(10, -20, 15) deg = Rx Ry Rz, as ViSP's vpRxyzVector.
let goal = pose([0.0, 0.0, 1.0], rxyz(deg(10), deg(-20), deg(15)));
// Rotate 30 deg about the camera-frame axis (1,1,1) through the gripper
// origin, then move 70 cm along the optical axis, away from the camera.
let start = goal.rotated([1, 1, 1], deg(30)).translated([0.0, 0.0, 0.7]);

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

// What we observe (and ViSP agrees): the exact Jacobian decays
// exponentially, 0.95 per cycle, to 0.5 px in about 103 cycles.
assert(exact.converged && exact.final_error_px < 0.5, "exact: " + exact.stop_reason);
assert(exact.steps >= 100 && exact.steps <= 106, "exact took " + exact.steps + " cycles");
// The constant Jacobian (J at the goal, a body screw) first moves the
// markers AWAY from the set-point (peak 1.86x the initial error, as ViSP),
// then converges, slower: 158 cycles (ViSP 158).
assert(constant.peak_error_px > 1.8 * constant.initial_error_px, "constant: no overshoot");
assert(constant.converged && constant.steps >= 156 && constant.steps <= 160, "constant took " + constant.steps);
// The mean Jacobian lies in between.
assert(mean.converged && mean.steps > exact.steps && mean.steps < constant.steps, "mean took " + mean.steps);
// The paper's constant Jacobian converges too, in 153 cycles here, slower
// than the exact one.
assert(paper.converged && paper.steps >= 151 && paper.steps <= 155, "paper_constant took " + paper.steps);
