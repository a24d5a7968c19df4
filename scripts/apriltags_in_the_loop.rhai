// The paper's large displacement with AprilTags in the loop: the gripper
// carries two tags of family 36h11 (their eight corners are the markers),
// the camera renders what it sees (true intrinsics, a little defocus, read
// and shot noise, 8-bit levels), and each cycle the controller finds the
// tags (in the whole frame, then each again by its edges in a window
// around where it is predicted, its code read to check it). A tag's id
// says which four markers its corners are: no identity search, nothing to
// confuse.

let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
// Two 6 cm tags facing the camera (a tag's frame: x right, y down, z into
// the surface), one set 3 cm back and turned 30 degrees: eight corners off
// one plane, as the exact Jacobian's pose estimate wants.
let grip = apriltags([
    #{ id: 4, size: 0.06, at: pose([-0.045, 0.0, 0.0]) },
    #{ id: 9, size: 0.06, at: pose([0.045, 0.0, 0.03], rpy(0, deg(30), 0)) },
]);
let goal = pose([0.0, 0.0, 1.0], rxyz(deg(10), deg(-20), deg(15)));
let start = goal.rotated([1, 1, 1], deg(30)).translated([0.0, 0.0, 0.7]);
let target = setpoint(cam, grip, goal);

let opts = #{ gain: 0.5, rate_hz: 10.0, until_px: 0.5, max_steps: 400, jacobian: "exact" };
let points = servo(free_gripper(grip, start), cam, target, opts + #{ label: "points" });
let tags = servo(free_gripper(grip, start), cam, target, opts + #{ label: "tags", images: true });
print(points);
print(tags);
let t = tags.tracking;
print(`  tracking: ${t.detected} corners found, ${t.lost} tags lost, ${t.expected} cycles where the controller expected them, ${t.mean_residual_px} px from prediction`);

assert(points.converged, "points: " + points.stop_reason + " " + points.stop_detail);
assert(tags.converged, "tags: " + tags.stop_reason + " " + tags.stop_detail);
// The corners' detection error (about 0.05 px RMS here, docs/detector.md)
// barely moves the exponential decay: within a few cycles of the points'
// count (101-108 over seeds 0-19, the points 103).
assert(tags.steps >= points.steps - 6 && tags.steps <= points.steps + 6, `tags took ${tags.steps} cycles, points ${points.steps}`);
// The run stops at 0.5 px (until_px), a few mm short of the goal either
// way; the tags end within 2 mm of where the points do.
assert(tags.position_error_mm < points.position_error_mm + 2.0, `tags: ${tags.position_error_mm} mm from the goal, points ${points.position_error_mm}`);
assert(t.acquisitions == 1 && t.lost == 0, `tags: ${t}`);
// Each corner's quality figure: its mean distance from the pose fitted to
// all eight corners each cycle (about 0.04 px; a corner off its place on
// the gripper, or a biased detection, shows here).
for q in t.markers[0] {
    assert(q.mean_fit_px < 0.3, `a corner ${q.mean_fit_px} px off the fit: ${q}`);
}
