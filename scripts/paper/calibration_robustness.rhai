// Calibration robustness (the paper's discussion, after Espiau 1993): the
// controller's intrinsics only shape the trajectory, not the final precision.
// The true camera has the paper's intrinsics; the controller believes focal
// lengths off by -20%, -10%, +10%, +20%, and a principal point 20 px off.
// Its pose estimates (and so its Jacobian) are biased accordingly, yet the
// image error is still driven below 0.5 px, because the set-point is in the
// image and J J^+ stays positive definite.

let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
let h = 0.05;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h],
                    [h, h, -h], [-h, -h, -h]]);
let goal = pose([0.0, 0.0, 1.0], rxyz(deg(10), deg(-20), deg(15)));
let start = goal.rotated([1, 1, 1], deg(30)).translated([0.0, 0.0, 0.7]);
let target = setpoint(cam, grip, goal);
// Each case servos a fresh gripper from the same start (a servo moves it).

let cases = [
    #{ label: "true", k: #{} },
    #{ label: "focal -20%", k: #{ fx: 1200.0, fy: 800.0 } },
    #{ label: "focal -10%", k: #{ fx: 1350.0, fy: 900.0 } },
    #{ label: "focal +10%", k: #{ fx: 1650.0, fy: 1100.0 } },
    #{ label: "focal +20%", k: #{ fx: 1800.0, fy: 1200.0 } },
    #{ label: "centre +20 px", k: #{ cx: 276.0, cy: 276.0 } },
];

let steps = [];
for c in cases {
    // The world renders through the true camera; the controller is given
    // the nominal intrinsics.
    let run = servo(free_gripper(grip, start), cam.with_nominal(c.k), target, #{ jacobian: "exact", label: c.label, max_steps: 400 });
    print(run);
    assert(run.converged && run.final_error_px < 0.5, c.label + ": " + run.stop_reason);
    steps.push(run.steps);
}
// The trajectory (here: the cycle count) changes with the error, the
// precision does not.
assert(steps[1] != steps[0] || steps[4] != steps[0], "wrong intrinsics changed nothing?");
