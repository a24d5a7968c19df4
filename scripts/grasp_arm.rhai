// An arm reaches a grasp under eye-to-hand servoing (scripts/lib/grasp_arm.rhai).
// The arm comes from a URDF; swap it with
//   vgrasp run scripts/grasp_arm.rhai --robot robots/panda.urdf
// (or any URDF in robots/, or your own with --tip LINK [--home q1,q2,...]):
// tip and home come from the URDF's .vgrasp.json unless given.
// scripts/every_arm.rhai runs the same task on every arm in robots/.

import "lib/grasp_arm" as task;

task::reach(robot("robots/ur5e.urdf"));
