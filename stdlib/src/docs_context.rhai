// The scene every example of docs/scripting.md runs in (stdlib/src/docs.rs,
// test `every_example_runs`): a Panda with six markers 10 cm beyond its
// tip, a runtime camera watching it, a part between its jaws planned by an
// uncalibrated lab rig, and one converged servo run.

let arm = robot("robots/panda.urdf");
let helper_arm = arm;
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
arm.attach(grip, pose([0.0, 0.0, 0.1]));

// Poses: the markers now (start) and 6 cm, 11 deg away (goal).
let start = arm.gripper_pose;
let goal = start.rotated([0, 0, 1], 0.2).translated([0.04, -0.03, 0.03]);
let world_T_grip = start;
let at = goal.translation;
let mid = [at[0], at[1], at[2] + 0.4];

// The runtime camera, 1.1 m from the goal.
let cam = camera(#{ fx: 1000.0, fy: 1000.0, cx: 320.0, cy: 240.0, width: 640, height: 480 })
    .look_at([at[0] + 0.9, at[1] + 0.5, at[2] + 0.4], at);
let cam_T_world = cam.pose.inverse();
let cam_T_grip = cam_T_world * world_T_grip;
let target = setpoint(cam, grip, goal);
let hand = free_gripper(grip, start);
// A servo of a second arm (this one stays at home).
let run = servo(arm.duplicate(), cam, target);

// A part between the jaws, seen by an uncalibrated lab rig.
let part = object(cube_points(24, 0.10), #{ name: "part", width: 0.04 }).placed(arm.jaw_pose);
let world_T_obj = part.pose;
let placed = part;
let wanted = part.pose.translated([0.01, 0.0, 0.0]);
let c = part.pose.translation;
let left = camera(#{ fx: 1100.0, fy: 1050.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.3 })
    .look_at([c[0] + 1.15, c[1] + 0.5, c[2] + 0.75], c);
let right = camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.3 })
    .look_at([c[0] + 1.1, c[1] - 0.55, c[2] + 0.8], c);
let lab = stereo_rig(left, right);
let at_grasp = arm.gripper_at(part);
let grasp = plan_grasp(lab, part, grip, at_grasp, #{ frames: 10, approach: 0.1 });
grasp.save("plans/part.json");
let sp = grasp.setpoints(cam, part);
let left_sp = setpoint(left, grip, goal);
let right_sp = setpoint(right, grip, goal);
let targets = stereo_setpoint(left_sp, right_sp);

// The arm's limits, a table, a snapshot, a few trials.
let v = arm.limits().velocity;
let lower = arm.limits().lower;
let upper = arm.limits().upper;
let table = obstacle_box("table", [1.5, 1.5, 0.04], pose([0.0, 0.0, -0.05]));
let saved = arm.snapshot();
let t = trials(5, |seed| servo(free_gripper(grip, start), cam, target, #{ label: "grasp" }));
