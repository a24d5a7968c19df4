// The grasp of scripts/grasp_arm.rhai on every arm in robots/, one after the
// other: swapping the robot is swapping a URDF (tip, home and gripper from
// each .vgrasp.json). Each arm's three runs assert convergence below 0.5 px
// with no joint-limit violation (scripts/lib/grasp_arm.rhai); the cameras are
// noise-free, so the result does not depend on the seed.

import "lib/grasp_arm" as task;

let arms = ["ur5e", "ur10e", "panda", "iiwa14", "gen3", "xarm7"];
let steps = [];
for name in arms {
    let runs = task::reach(robot(`robots/${name}.urdf`));
    steps.push(runs[0].steps);
}
print(`cycles to the grasp: ${arms} ${steps}`);
// With an exact Jacobian and no bound active, the resolved rates realise the
// commanded screw, so the markers' image trajectory is the same on every arm
// (up to how each arm's joint motion integrates over one cycle, well under
// a pixel): every arm takes the same number of cycles.
let first = steps[0];
assert(steps.all(|n| n == first), `cycles differ between arms: ${steps}`);
