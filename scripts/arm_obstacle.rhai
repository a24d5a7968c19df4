// An obstacle in the way: parry3d checks every arm link, and the gripper's
// fingers and palm (from the sidecar), against the scene's obstacles after
// every cycle, and a contact stops the run, naming both. (The same grasp as grasp_arm.rhai; swap the arm with
// --robot.)

let arm = robot("robots/ur5e.urdf");
arm.set_joints(arm.home());
let h = 0.04;
// Six markers: when the ball hides one from the camera, the loop goes on
// with the other five (four is the least it can work with).
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
// The marker cube rides 10 cm beyond the tool flange, clear of the wrist
// links, which would otherwise hide some markers from the camera.
arm.attach(grip, pose([0.0, 0.0, 0.10]));
let start = arm.gripper_pose;
let goal = start.rotated([0, 0, 1], deg(20)).translated([0.10, -0.08, -0.06]);
let at = goal.translation;
let cam = camera(#{ fx: 1000.0, fy: 1000.0, cx: 320.0, cy: 240.0, width: 640, height: 480 })
    .look_at([at[0] + 0.9, at[1] + 0.6, at[2] + 0.5], at);
let target = setpoint(cam, grip, goal);

// A 6 cm ball on the jaws' way (90% along their straight path; the servo
// covers most of it in the first cycles), and a table well below.
let grip_T_jaw = pose([0.0, 0.0, 0.10]).inverse() * arm.tip_T_jaw;
let s = arm.jaw_pose.translation;
let e = (goal * grip_T_jaw).translation;
let f = 0.9;
let mid = [s[0] + f * (e[0] - s[0]), s[1] + f * (e[1] - s[1]), s[2] + f * (e[2] - s[2])];
let ball = obstacle_sphere("ball", 0.03, pose(mid));
let table = obstacle_box("table", [1.5, 1.5, 0.04], pose([0.0, 0.0, -0.05]));

// A servo leaves the arm where it ends: each run starts from the same
// snapshot.
let at_start = arm.snapshot();
let blocked = servo(arm, cam, target, #{ label: "blocked", obstacles: [ball, table] });
print(blocked);
print("  " + blocked.stop_detail);
assert(blocked.stop_reason == "collision", "expected a collision, got " + blocked.stop_reason);
assert(blocked.stop_detail.contains("'ball'"), blocked.stop_detail);

// Without the ball the same servo reaches the grasp, clear of the table.
arm.restore(at_start);
let clear = servo(arm, cam, target, #{ label: "clear", obstacles: [table] });
print(clear);
assert(clear.converged && clear.limit_violations == 0, clear.stop_reason + " " + clear.stop_detail);

// With velocity dampers in the QP (Faverjon-Tournassoud: within 10 cm a
// link may approach an obstacle no faster than 5 cm/s, scaled down to zero at
// 2 cm), the arm never touches the ball. But the ball sits on the straight
// image-space path, and a damper is not a planner: the servo comes to rest
// in front of the ball (reported as stalled), short of the grasp.
arm.restore(at_start);
let held = servo(arm, cam, target, #{
    label: "dampers", obstacles: [ball, table], max_steps: 1500, stall_cycles: 50,
    dampers: #{ influence: 0.10, security: 0.02, gain: 0.05 } });
print(held);
assert(held.stop_reason == "stalled", "dampers: " + held.stop_reason + " " + held.stop_detail);
assert(held.limit_violations == 0, "dampers: joint limits violated");
