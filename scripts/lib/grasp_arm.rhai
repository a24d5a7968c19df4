// The grasp task of scripts/grasp_arm.rhai and scripts/every_arm.rhai, for
// any arm: `reach(arm)` servoes it to a grasp 10 cm, 8 cm and 6 cm from its
// home tool pose, turned 20 deg about the vertical, under eye-to-hand
// servoing, then again with velocity limits cut to 5 % of the arm's (plain
// and direction-preserving resolution), asserting each run.
//
// The camera is fixed in the world (the robot's base frame here, but the
// controller is never told): it sees markers on the tool, the set-point is
// the markers at the grasp pose, and the velocity screw is resolved into joint
// rates by a QP under the arm's joint limits.

fn reach(arm) {
    arm.set_joints(arm.home());
    let h = 0.04;
    let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
    // The marker cube rides 10 cm beyond the tool flange, clear of the wrist
    // links, which would otherwise hide some markers from the camera.
    arm.attach(grip, pose([0.0, 0.0, 0.10]));

    // The grasp, relative to the home tool pose, so it suits every arm in
    // robots/.
    let start = arm.gripper_pose;
    let goal = start.rotated([0, 0, 1], deg(20)).translated([0.10, -0.08, -0.06]);

    let at = goal.translation;
    let cam = camera(#{ fx: 1000.0, fy: 1000.0, cx: 320.0, cy: 240.0, width: 640, height: 480 })
        .look_at([at[0] + 0.9, at[1] + 0.6, at[2] + 0.5], at);
    let target = setpoint(cam, grip, goal);

    // A servo leaves the arm (the caller's: an arm is a handle) where it
    // ends: keep the start for the next runs.
    let start_arm = arm.snapshot();
    let run = servo(arm, cam, target, #{ label: arm.name, gain: 0.5, rate_hz: 10.0, until_px: 0.5, max_steps: 600 });
    print(run);
    print(`  limit violations ${run.limit_violations}, QP cycles ${run.bound_cycles}, position error ${run.position_error_mm} mm`);
    assert(run.converged && run.final_error_px < 0.5, arm.name + ": " + run.stop_reason + " " + run.stop_detail);
    assert(run.limit_violations == 0, arm.name + ": joint limits violated");

    // The same grasp with velocity limits cut to 5 % of the arm's: the QP
    // binds, the run still converges, slower.
    arm.restore(start_arm);
    let v = arm.limits().velocity;
    arm.set_velocity_limits(v.map(|x| x * 0.05));
    let slow_start = arm.snapshot();
    let slow = servo(arm, cam, target, #{ label: arm.name + " slow", max_steps: 3000 });
    print(slow);
    assert(slow.converged, arm.name + " slow: " + slow.stop_reason + " " + slow.stop_detail);
    assert(slow.bound_cycles > 0 && slow.steps > run.steps, arm.name + ": velocity limits did not bind");
    assert(slow.limit_violations == 0, arm.name + ": joint limits violated (slow)");

    // Direction-preserving resolution under the same limits.
    arm.restore(slow_start);
    let straight = servo(arm, cam, target, #{ label: arm.name + " direction", resolve: "direction", max_steps: 3000 });
    print(straight);
    assert(straight.converged && straight.limit_violations == 0, arm.name + " direction: " + straight.stop_reason);
    // Leave the arm as it was given, its limits included.
    arm.restore(start_arm);
    [run, slow, straight]
}
