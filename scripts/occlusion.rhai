// Occlusion: a small ball between the camera and the gripper hides one of
// six markers for part of the run. While it is hidden its two rows drop from
// the law and from the pose estimate; the loop goes on with the other five
// (at least four must stay in sight, else the run stops as features_lost,
// naming the markers and the cycle), and converges once the marker is back.

let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
let h = 0.05;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
let goal = pose([0.0, 0.0, 1.0], rxyz(deg(10), deg(-20), deg(15)));
let start = goal.rotated([1, 1, 1], deg(15)).translated([0.0, 0.0, 0.35]);   // the paper's small displacement
let target = setpoint(cam, grip, goal);

// Under the exact law each marker's image runs straight from where it starts
// to its set-point. A 1 cm ball on the line of sight through the middle of
// the longest such path, 50 cm from the camera (which sits at the origin),
// hides that marker about halfway through.
let j = 0;
let longest = 0.0;
for k in 0..grip.len {
    let a = cam.project(start.apply(grip.points[k]));
    let b = target.pixels[k];
    let d = (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]);
    if d > longest { longest = d; j = k; }
}
let s0 = cam.project(start.apply(grip.points[j]));
let s1 = target.pixels[j];
let u = (s0[0] + s1[0]) / 2.0;
let v = (s0[1] + s1[1]) / 2.0;
let z = 0.5;
let ball = obstacle_sphere("ball", 0.005, pose([z * (u - 256.0) / 1500.0, z * (v - 256.0) / 1000.0, z]));

let clear = servo(free_gripper(grip, start), cam, target, #{ label: "clear" });
let hidden = servo(free_gripper(grip, start), cam, target, #{ label: "occluded", obstacles: [ball] });
print(clear);
print(hidden);
let seen = hidden.visible;
let first = seen.index_of(5);
print(`  marker ${j} (image path ${sqrt(longest)} px) hidden in ${hidden.occluded_cycles} cycles, from cycle ${first}; fewest markers seen ${hidden.min_visible}`);

assert(clear.converged && clear.occluded_cycles == 0, "clear: " + clear.stop_reason);
assert(hidden.converged, "occluded: " + hidden.stop_reason + " " + hidden.stop_detail);
// The ball hides exactly one marker, mid-run, and lets it go again.
assert(hidden.min_visible == 5 && hidden.occluded_cycles > 0, "the ball hid nothing");
assert(first > 0 && seen[seen.len() - 1] == 6, "not a mid-run occlusion: " + seen);
// Five markers still give the exact Jacobian rank 6: the run takes about as
// long as the clear one (noise-free, so this holds for every seed).
assert(hidden.steps <= clear.steps + 5, `occluded ${hidden.steps} cycles against ${clear.steps}`);
