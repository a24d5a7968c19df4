//! `docs/scripting.md`: every primitive with its signatures (read from the
//! registered functions, [`crate::catalog`]) and a one-line description and
//! example (below). A test keeps the file current and fails on a registered
//! function without an entry here, or an entry for one that does not exist.

use crate::catalog::Catalog;
use std::fmt::Write;

/// `(section, name, what it does, example)`.
pub const FUNCTIONS: &[(&str, &str, &str, &str)] = &[
    ("Geometry", "pose", "a rigid pose from a translation (m) and a rotation", "let goal = pose([0.0, 0.0, 1.0], rpy(0.1, -0.2, 0.15));"),
    ("Geometry", "rpy", "fixed-axis roll, pitch, yaw (URDF: Rz Ry Rx), radians", "let r = rpy(PI(), 0.0, deg(30));"),
    ("Geometry", "rxyz", "moving-axis x-y-z angles (ViSP's Rxyz: Rx Ry Rz), radians", "let r = rxyz(deg(10), deg(-20), deg(15));"),
    ("Geometry", "axis_angle", "a rotation about an axis", "let r = axis_angle([1, 1, 1], deg(30));"),
    ("Geometry", "deg", "degrees to radians", "let a = deg(90);"),
    ("Geometry", "PI", "pi", "let half_turn = PI();"),
    ("Geometry", "*", "composition of poses or rotations", "let cam_T_grip = cam_T_world * world_T_grip;"),
    ("Geometry", "inverse", "the inverse pose or rotation", "let grip_T_cam = cam_T_grip.inverse();"),
    ("Geometry", "rotated", "rotated about a world axis through its own origin", "let start = goal.rotated([1, 1, 1], deg(30));"),
    ("Geometry", "translated", "moved along world axes", "let above = goal.translated([0.0, 0.0, 0.1]);"),
    ("Geometry", "apply", "a point mapped through the pose", "let p = world_T_obj.apply([0.1, 0.0, 0.0]);"),
    ("Geometry", "matrix", "the 4x4 homogeneous matrix, by rows", "let m = goal.matrix();"),
    ("Geometry", "distance_to", "distance between two poses' origins, m", "let d = placed.pose.distance_to(wanted);"),
    ("Geometry", "angle_to", "angle between two poses' orientations, rad", "let a = run.final_pose.angle_to(goal);"),
    ("Cameras", "camera", "a pinhole camera (fx, fy required; cx, cy, width, height, noise_px, k1, k2, latency_cycles)", "let cam = camera(#{ fx: 1500.0, fy: 1000.0, noise_px: 0.3 });"),
    ("Cameras", "camera_info", "a camera from a ROS camera_info YAML file (radial k1, k2 kept)", "let cam = camera_info(\"calib/side.yaml\");"),
    ("Cameras", "look_at", "placed at an eye point looking at a target (optional up vector)", "let cam = cam.look_at([1.0, 0.6, 0.8], [0.5, 0.0, 0.1]);"),
    ("Cameras", "placed", "a camera, robot base or object at a pose", "let part = part.placed(pose([0.55, 0.08, 0.1]));"),
    ("Cameras", "with_noise", "the same camera with another pixel noise, px", "let tracked = cam.with_noise(0.0);"),
    ("Cameras", "with_nominal", "the intrinsics the controller is told (keys fx, fy, cx, cy)", "let wrong = cam.with_nominal(#{ fx: 1725.0 });"),
    ("Cameras", "with_distortion", "radial lens distortion k1, k2 the controller does not model", "let lens = cam.with_distortion(-0.08, 0.0);"),
    ("Cameras", "with_latency", "images delivered this many cycles late", "let late = cam.with_latency(1);"),
    ("Cameras", "project", "pixels of world points through the true camera", "let px = cam.project(goal.translation);"),
    ("Cameras", "stereo_rig", "two cameras as a rig (lab or runtime)", "let lab = stereo_rig(left, right);"),
    ("Markers and set-points", "markers", "gripper markers in the gripper frame, m", "let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);"),
    ("Markers and set-points", "apriltags", "AprilTags of family 36h11 as markers, #{ id, size (m, the black square's side), at (its frame: x right, y down, z into the surface) } each; a tag's 4 corners are 4 markers; .tags lists the ids", "let grip = apriltags([#{ id: 0, size: 0.04 }, #{ id: 1, size: 0.04, at: pose([0.06, 0.0, 0.02], rpy(0, deg(40), 0)) }]);"),
    ("Markers and set-points", "with_error", "the world's markers displaced up to this many mm from the model", "let grip = grip.with_error(1.0);"),
    ("Markers and set-points", "free_gripper", "a free-flying gripper carrying markers at a pose", "let hand = free_gripper(grip, start);"),
    ("Markers and set-points", "setpoint", "the image set-point: of markers at a goal, or a grasp transferred into a runtime camera or rig", "let target = grasp.setpoint(cam, part, #{ frames: 10 });"),
    ("Markers and set-points", "setpoints", "every planned phase's set-point from one transfer: #{ grasp, approach }", "let sp = grasp.setpoints(cam, part); servo(arm, cam, sp.approach);"),
    ("Markers and set-points", "shifted", "a set-point moved by [du, dv] px (a deliberate bias)", "let biased = sp.grasp.shifted([30.0, 0.0]);"),
    ("Markers and set-points", "stereo_setpoint", "a rig's set-point from its two cameras' set-points", "let both = stereo_setpoint(left_sp, right_sp);"),
    ("Grasp planning", "object", "an object's feature points (options: name, width at the handle, handle pose; size [x, y, z] m of its box solid, mass kg: a free body that falls once released)", "let part = object(cube_points(24, 0.1), #{ name: \"part\", width: 0.04, size: [0.1, 0.04, 0.1], mass: 0.2 });"),
    ("Grasp planning", "cube_points", "n random points in a cube of this size, m (seeded)", "let pts = cube_points(20, 0.2);"),
    ("Grasp planning", "plan_grasp", "the lab rig's projective grasp plan (options: frames, approach in m, approach_axis, features: the lab matches its own correspondences on the part's printed texture, true or #{ grid, cells, size, blur_px, read_noise, gain, min_zncc, threshold_px }; `grasp.lab` then says what it found); or from the lab's two photographs, plan_grasp(left_image, right_image, object_tags, gripper_tags), each tag found by its id", "let grasp = plan_grasp(lab, part, grip, at_grasp, #{ frames: 10, approach: 0.1 });"),
    ("Grasp planning", "with_truth", "simulator side, metrics only: the plan told where the object and the gripper were when it was made (a plan from photographs, or a file without it, has none: its runs report no grasp error)", "let scored = grasp.with_truth(part, at_grasp);"),
    ("Grasp planning", "save", "a grasp plan written as JSON (relative to the script's folder)", "grasp.save(\"plans/part.json\");"),
    ("Grasp planning", "load_grasp", "a grasp plan read from JSON", "let grasp = load_grasp(\"plans/part.json\");"),
    ("Grasp planning", "as_obstacle", "an object's bounding box (with padding, m) as an obstacle", "let block = part.as_obstacle(\"part\", 0.01);"),
    ("Robots", "robot", "an arm from a URDF (options tip, home; else its .vgrasp.json sidecar)", "let arm = robot(\"robots/panda.urdf\");"),
    ("Robots", "snapshot", "the arm's state now (joints, what it holds, limits, markers), to restore later", "let saved = arm.snapshot();"),
    ("Robots", "restore", "puts the arm back in a state it had (a snapshot of this arm)", "arm.restore(saved);"),
    ("Robots", "duplicate", "a second, independent arm in the same state (copies of an arm share it)", "let twin = arm.duplicate();"),
    ("Robots", "same_arm", "whether two handles are the same arm", "assert(helper_arm.same_arm(arm));"),
    ("Robots", "with_errors", "a new arm: the world's arm off its URDF (joint_offset_deg, link_mm, link_deg, lag_s)", "let arm = arm.with_errors(#{ joint_offset_deg: 1.0, link_mm: 2.0 });"),
    ("Robots", "set_joints", "the joint positions, rad or m, inside the limits", "arm.set_joints(arm.home());"),
    ("Robots", "home", "the home configuration", "let q0 = arm.home();"),
    ("Robots", "fk", "the URDF's tip pose at joints q (4x4, by rows, base frame)", "let t = arm.fk(arm.joints);"),
    ("Robots", "jacobian", "the URDF's 6 x n tip Jacobian at q (base frame, [v; w])", "let j = arm.jacobian(arm.joints);"),
    ("Robots", "limits", "#{ lower, upper, velocity } per joint", "let v = arm.limits().velocity;"),
    ("Robots", "set_velocity_limits", "joint velocity limits, rad/s or m/s", "arm.set_velocity_limits(v.map(|x| x * 0.05));"),
    ("Robots", "set_position_limits", "joint position limits", "arm.set_position_limits(lower, upper);"),
    ("Robots", "attach", "markers on the tip (at a pose in the tip frame)", "arm.attach(grip, arm.tip_T_jaw * pose([0.0, -0.11, -0.08]));"),
    ("Robots", "tip_pose", "the true tip pose in the world (now or at q)", "let t = arm.tip_pose();"),
    ("Robots", "gripper_at", "the marker frame's pose that puts the jaws on an object's handle", "let at_grasp = arm.gripper_at(part);"),
    ("Robots", "set_gripper", "the parallel-jaw gripper (opening, jaw_depth, pad_width, angle_tolerance_deg, jaw_offset, jaw_rpy)", "arm.set_gripper(#{ opening: 0.085, jaw_offset: [0.0, 0.0, 0.15] });"),
    ("Robots", "obstacle_box", "a box obstacle: name, size [x, y, z] m, pose", "let table = obstacle_box(\"table\", [1.5, 1.5, 0.04], pose([0, 0, -0.05]));"),
    ("Robots", "obstacle_sphere", "a sphere obstacle: name, radius m, pose", "let ball = obstacle_sphere(\"ball\", 0.03, pose(mid));"),
    ("Robots", "obstacle_cylinder", "a cylinder obstacle (along z): name, radius, length m, pose", "let post = obstacle_cylinder(\"post\", 0.02, 0.5, pose(at));"),
    ("Gripper", "close_gripper", "closes the jaws: catches the object between them within tolerance; #{ grasped, object, closing_mm, lateral_mm, depth_mm, angle_deg, detail }", "let caught = arm.close_gripper(part); if !caught.grasped { print(caught.detail); }"),
    ("Gripper", "open_gripper", "releases the held object where it is and returns it (() if none); with #{ obstacles, into } a part with a mass falls among the obstacles and settles: #{ object, pose, at_rest, fell_mm, tilt_deg, settle_s, on, inside, ok, detail }", "let placed = arm.open_gripper();"),
    ("Cell", "table", "a table: a box [x, y, z] m whose top face is centred on the pose (optional name first)", "let table = table([1.0, 0.8, 0.04], pose([0.5, 0.0, 0.0]));"),
    ("Cell", "bin", "a bin: inner [x, y, height] m, wall thickness, its floor's top face at the pose; an obstacle list takes it whole; .region is its inside", "let the_bin = bin([0.2, 0.15, 0.08], 0.01, pose([0.5, 0.3, 0.0]));"),
    ("Cell", "contains", "whether a bin's (or a region's) inside holds an object's centre, a pose's origin or [x, y, z]", "let inside = bin([0.2, 0.15, 0.08], 0.01, pose([0.5, 0.3, 0.0])).contains([0.5, 0.3, 0.04]);"),
    ("Cell", "region", "a box region (name, full sides [x, y, z] m, centre pose) to release into: a fixture's top, a tray's cell", "let slot = region(\"slot\", [0.05, 0.05, 0.04], pose([0.4, -0.2, 0.02]));"),
    ("Cell", "margin", "how far a point lies inside a bin's side walls, m (negative outside)", "let m = bin([0.2, 0.15, 0.08], 0.01, pose([0.5, 0.3, 0.0])).margin([0.5, 0.3, 0.04]);"),
    ("Cell", "settle", "an object with a mass dropped among obstacles (bins, and objects at rest, as their solids) until at rest: a part set down at the start", "let resting = settle(object([[0, 0, 0]], #{ size: [0.04, 0.04, 0.04], mass: 0.1 }).placed(pose([0.5, 0.0, 0.05])), [table([1.0, 0.8, 0.04], pose([0.5, 0.0, 0.0]))]);"),
    ("Images", "load_image", "a PNG as a grey frame (a photograph, or a frame vgrasp rendered); .width, .height", "let img = load_image(\"tests/images/dots.png\");"),
    ("Images", "find_dots", "every dot in a frame, sub-pixel: [#{ u, v, area_px, contrast }] in reading order; #{ dark: true } for dark dots", "let dots = find_dots(load_image(\"tests/images/dots.png\"));"),
    ("Images", "find_tags", "every AprilTag 36h11 in a frame: [#{ id, corners: [[u, v]; 4], centre, hamming, margin }] in id order (corners: top left, top right, bottom right, bottom left as printed)", "let tags = find_tags(load_image(\"tests/images/tags.png\"));"),
    ("Images", "detect_markers", "a layout's markers in a frame: [u, v] per marker, () where not seen. Tags by their ids; dots (with the camera that took the frame, options dots: radii, dark) by the tracker's pose-hypothesis search, an ambiguous identity an error", "let px = detect_markers(load_image(\"tests/images/tags.png\"), apriltags([#{ id: 7, size: 0.07 }]));\nlet cam = camera(#{ fx: 900.0, fy: 900.0, width: 640, height: 480 }).look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]);\nlet h = 0.03;\nlet grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);\nlet dots = detect_markers(cam.photograph([[grip, pose([0, 0, 0], rpy(0.5, -0.2, 0.4))]]), grip, cam);"),
    ("Images", "photograph", "simulator side: what a camera sees of printed markers, [[markers, pose], ..]: tags as printed, points as dots facing it (options: dots (radii, m), blur_px, read_noise, gain, background, foreground)", "let img = camera(#{ fx: 900.0, fy: 900.0, width: 640, height: 480 }).look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]).photograph([[apriltags([#{ id: 3, size: 0.05 }]), pose([0.0, 0.0, 0.0], rpy(PI(), 0, 0))]]);"),
    ("Images", "save", "writes an image as an 8-bit grey PNG (a relative path goes to the script's folder)", "load_image(\"tests/images/dots.png\").save(\"/tmp/vgrasp_dots_copy.png\");"),
    ("Servo and moves", "servo", "servo a free gripper or an arm until its markers reach the set-point (a run; the body stays where it ends)", "let run = servo(arm, cam, target, #{ gain: 0.5, until_px: 0.5 });"),
    ("Servo and moves", "move_by", "an open-loop move by a pose delta (frame: base or tool), nominal kinematics, through the QP", "arm.move_by(pose([0.0, 0.0, 0.10]), #{ label: \"lift\" });"),
    ("Servo and moves", "move_joints", "an open-loop joint-space move, within the velocity limits", "arm.move_joints(arm.home(), #{ label: \"home\" });"),
    ("Trials", "trials", "run a closure over n seeded trials and keep its runs", "let t = trials(20, |seed| servo(free_gripper(grip.with_error(0.5), start), cam, target, #{ label: \"grasp\" }));"),
    ("Trials", "rate", "the share of trials a predicate holds for", "let ok = t.rate(|r| r.converged);"),
    ("Trials", "median", "the median of a run figure over the trials", "let m = t.median(\"position_error_mm\");"),
    ("Trials", "quantile", "a quantile (0..1) of a run figure", "let p90 = t.quantile(\"position_error_mm\", 0.9);"),
    ("Trials", "min", "the smallest value of a run figure", "let best = t.min(\"steps\");"),
    ("Trials", "max", "the largest value of a run figure", "let worst = t.max(\"position_error_mm\");"),
    ("Trials", "mean", "the mean of a run figure", "let avg = t.mean(\"steps\");"),
    ("Trials", "label", "only the runs with this label", "let grasps = t.label(\"grasp\");"),
    ("Trials", "expect_rate", "fails only if the trials show the rate below a target at a confidence (exact one-sided bounds); #{ rate, lower, upper, verdict, ... }", "let v = t.expect_rate(|r| r.converged, 0.9, #{ confidence: 0.95 });"),
    ("Trials", "expect_quantile", "fails if the trials show a quantile at or above a bound (order statistics); refuses when too few trials can bound it (p95 needs 59)", "let v = t.expect_quantile(\"steps\", 0.5, 500.0);"),
    ("Phases", "phase", "a named step with a status and attempts (options retries, on_fail: an earlier phase to rewind to, rewinds, max_sim_s, timeout_s); fails on a throw, a run that did not converge, a missed grasp", "let run = phase(\"reach\", #{ retries: 1 }, || servo(hand, cam, target));"),
    ("Metrics", "metric", "records a task's own figure (name, value[, unit]): in the JSON, the sweep statistics and the golden file", "metric(\"placement_error_mm\", run.position_error_mm, \"mm\");"),
    ("Assertions", "assert", "fails the script (with a message) unless true", "assert(run.converged, run.stop_reason);"),
    ("Assertions", "assert_near", "fails unless numbers (or arrays of numbers) are within a tolerance", "assert_near(run.final_pose.translation, goal.translation, 0.005, \"grasp\");"),
];

/// One example per script type's properties.
pub const PROPERTIES: &[(&str, &str)] = &[
    ("Camera", "print(`${cam.fx} ${cam.pose} ${cam.nominal.fx}`);"),
    ("Rig", "let left = lab.left;"),
    ("Markers", "print(grip.len); let truth = grip.true_points;"),
    ("Gripper", "let where = hand.pose;"),
    ("Setpoint", "let px = target.pixels;"),
    ("StereoSetpoint", "let l = targets.left;"),
    ("Object", "print(`${part.name} at ${part.pose}, handle ${part.handle}`);"),
    ("Grasp", "print(grasp.frames);"),
    ("Robot", "print(`${arm.dof} joints at ${arm.joints}, holding ${arm.held}`);"),
    ("ArmSnapshot", "print(saved.joints);"),
    ("Obstacle", "print(table.name);"),
    ("Run", "print(`${run.steps} steps, ${run.position_error_mm} mm; first joints ${run.trace[0].joints}`);"),
    ("Trials", "print(t.len);"),
    ("Pose", "let xyz = goal.translation;"),
    ("Rotation", "print(goal.rotation.rpy);"),
];

/// Functions every type has, not listed per primitive.
const SKIPPED: &[&str] = &["to_string", "to_debug"];

/// Registered names without an entry, and entries with no registered name.
pub fn coverage(catalog: &Catalog) -> (Vec<String>, Vec<String>) {
    let mut missing: Vec<String> = catalog
        .functions
        .iter()
        .map(|s| s.name.clone())
        .filter(|n| !SKIPPED.contains(&n.as_str()) && !FUNCTIONS.iter().any(|(_, f, ..)| f == n))
        .collect();
    missing.dedup();
    let stale = FUNCTIONS
        .iter()
        .map(|(_, f, ..)| f.to_string())
        .filter(|f| !catalog.functions.iter().any(|s| &s.name == f))
        .chain(PROPERTIES.iter().map(|(t, _)| t.to_string()).filter(|t| !catalog.properties.contains_key(t)))
        .collect();
    (missing, stale)
}

/// The text of `docs/scripting.md`.
pub fn markdown(catalog: &Catalog) -> String {
    let mut out = String::from(
        "# Script primitives\n\n\
         Generated by `vgrasp defs --markdown` from the functions the engine registers (a test keeps it\n\
         current). Types are script types: `float`, `int`, `array`, `map`, `any`, and vgrasp's own\n\
         (`Camera`, `Robot`, ...). A method `x.f(a)` is the function `f(x, a)`. For editors,\n\
         `vgrasp defs > vgrasp.d.rhai` writes Rhai definitions. Every example below runs as a test,\n\
         in the scene of `stdlib/src/docs_context.rhai` (which defines `arm`, `cam`, `grip`, `part`,\n\
         `grasp`, `goal`, `target`, `run`, ...).\n",
    );
    let mut section = "";
    for (sec, name, what, example) in FUNCTIONS {
        if *sec != section {
            section = sec;
            let _ = write!(out, "\n## {sec}\n");
        }
        let mut what = what.to_string();
        if let Some(first) = what.get(..1) {
            what.replace_range(..1, &first.to_uppercase());
        }
        let _ = write!(out, "\n### `{name}`\n\n{what}.\n\n```rhai\n{example}\n```\n\n");
        for sig in catalog.overloads(name) {
            let _ = writeln!(out, "- `{}`", sig.render());
        }
    }
    out.push_str("\n## Properties\n");
    for (owner, example) in PROPERTIES {
        let props = catalog.properties.get(*owner).cloned().unwrap_or_default();
        let list: Vec<String> = props.iter().map(|(n, t)| format!("`{n}`: {t}")).collect();
        let _ = write!(out, "\n### {owner}\n\n{}\n\n```rhai\n{example}\n```\n", list.join(", "));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn catalog() -> Catalog {
        let session = crate::new_session(0);
        Catalog::new(&crate::engine(&session, crate::Limits::default()))
    }

    #[test]
    fn every_primitive_is_documented() {
        let (missing, stale) = coverage(&catalog());
        assert!(missing.is_empty(), "registered but not in docs::FUNCTIONS: {missing:?}");
        assert!(stale.is_empty(), "documented but not registered: {stale:?}");
    }

    /// Every example of `docs/scripting.md` runs, each on its own after the
    /// scene of `docs_context.rhai`, in a scratch folder holding the files
    /// the examples read (`calib/side.yaml`; `plans/part.json` is written
    /// by the context).
    #[test]
    fn every_example_runs() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let dir = root.join("target/docs-examples");
        std::fs::create_dir_all(dir.join("calib")).unwrap();
        std::fs::write(
            dir.join("calib/side.yaml"),
            "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
             data: [900, 0, 320, 0, 900, 240, 0, 0, 1]\ndistortion_model: plumb_bob\n\
             distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.05, 0.01, 0, 0, 0]\n",
        )
        .unwrap();
        let context = include_str!("docs_context.rhai");
        let config = crate::RunConfig { quiet: true, search_dir: Some(dir.clone()), ..Default::default() };
        let bare = crate::run(context, &config);
        assert!(bare.error.is_none(), "the context fails: {}", bare.error.unwrap().render("docs_context.rhai"));
        let examples = FUNCTIONS.iter().map(|(_, name, _, ex)| (*name, *ex)).chain(PROPERTIES.iter().copied());
        let mut failures = Vec::new();
        for (name, example) in examples {
            let outcome = crate::run(&format!("{context}\n{example}\n"), &config);
            if let Some(e) = outcome.error {
                failures.push(format!("{name}: `{example}`: {}", e.render("example")));
            }
        }
        assert!(failures.is_empty(), "{} examples fail:\n{}", failures.len(), failures.join("\n"));
    }

    #[test]
    fn docs_scripting_md_is_current() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/scripting.md");
        let now = markdown(&catalog());
        let file = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(file == now, "docs/scripting.md is stale: run `cargo run -- defs --markdown > docs/scripting.md`");
    }
}
