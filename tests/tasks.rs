//! Grasp tasks end to end (issue 9): phases, gripper events, state that
//! carries, script conveniences and diagnostics.

use crate::util::*;

fn labels(v: &serde_json::Value) -> Vec<String> {
    v["runs"].as_array().unwrap().iter().map(|r| r["label"].as_str().unwrap().to_string()).collect()
}

/// The pick-and-place task on the three arms: every phase labelled, one
/// successful grasp and a release, the part placed within the script's
/// tolerance (its assertion), joints and traces in the JSON.
#[test]
fn pick_and_place_runs_on_every_arm() {
    for (robot, dof) in [
        (None, 7),
        (Some("robots/ur5e.urdf"), 6),
        (Some("robots/iiwa14.urdf"), 7),
        (Some("robots/ur10e.urdf"), 6),
        (Some("robots/gen3.urdf"), 7),
        (Some("robots/xarm7.urdf"), 7),
    ] {
        let mut args = vec!["run", "scripts/pick_and_place.rhai", "--json", "--seed", "3"];
        if let Some(r) = robot {
            args.extend(["--robot", r]);
        }
        let o = vgrasp(&args);
        assert!(o.status.success(), "{robot:?}: {}", stderr(&o));
        let v = json(&o);
        assert_eq!(labels(&v), ["pre-grasp", "grasp", "lift", "pre-place", "place", "retreat"], "{robot:?}");
        let events = v["events"].as_array().unwrap();
        assert_eq!(events.len(), 2, "{events:?}");
        assert_eq!((events[0]["kind"].as_str(), events[0]["ok"].as_bool()), (Some("grasp"), Some(true)));
        assert_eq!((events[1]["kind"].as_str(), events[1]["object"].as_str()), (Some("release"), Some("part")));
        assert!(events[1]["t_s"].as_f64().unwrap() > events[0]["t_s"].as_f64().unwrap());
        for run in v["runs"].as_array().unwrap() {
            assert_eq!(run["converged"], true);
            assert_eq!(run["limit_violations"], 0);
            let trace = run["trace"].as_array().unwrap();
            assert_eq!(trace.len(), run["steps"].as_u64().unwrap() as usize + 1);
            assert_eq!(trace[0]["joints"].as_array().unwrap().len(), dof);
            assert!(run["final_pose"]["quaternion"].as_array().unwrap().len() == 4);
        }
        let runs = v["runs"].as_array().unwrap();
        // State carries: each run starts where the previous one ended.
        for pair in runs.windows(2) {
            let end = pair[0]["joints"].as_array().unwrap();
            let start = pair[1]["trace"][0]["joints"].as_array().unwrap();
            assert_eq!(end, start, "{robot:?}: {} -> {}", pair[0]["label"], pair[1]["label"]);
        }
        assert_eq!(runs[2]["kind"], "move");
        assert!(runs[2]["jacobian"].is_null() && runs[2]["final_error_px"].is_null());
    }
}

/// A deliberately biased grasp set-point misses with the offset in the
/// event; the script backs off to the pre-grasp and the retry succeeds.
#[test]
fn a_biased_grasp_misses_and_the_retry_succeeds() {
    let o = vgrasp(&["run", "scripts/pick_and_place.rhai", "--json", "--set", "bias_px=40"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    assert_eq!(labels(&v)[..4], ["pre-grasp", "grasp", "pre-grasp", "grasp"]);
    let events = v["events"].as_array().unwrap();
    assert_eq!(events[0]["ok"], false);
    let detail = events[0]["detail"].as_str().unwrap();
    assert!(detail.contains("mm off the jaw centre") && detail.contains("tolerance"), "{detail}");
    assert_eq!(events[1]["ok"], true);
    assert!(stderr(&o).contains("retry: true"));
}

#[test]
fn parameters_from_the_command_line() {
    let dir = scratch("params");
    let s = script(&dir, "p.rhai", "assert(params.gain == 0.25 && params.n == 3 && params.name == \"ur\" && params.on);\nassert((params.missing ?? 7) == 7);");
    let o = vgrasp(&["run", &s, "--set", "gain=0.25", "--set", "n=3", "--set", "name=ur", "--set", "on=true"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = vgrasp(&["run", &s, "--set", "1x=2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not a parameter name"), "{}", stderr(&o));
}

/// Diagnostics name the nearest names and the key, never "Syntax error"
/// for what is not one.
#[test]
fn diagnostics_suggest_and_name_keys() {
    let dir = scratch("diagnostics");
    let cases = [
        (
            "let c = camera(#{ fx: 1.0, fy: 1.0 });\nlet t = setpont(c);",
            "2:9: unknown function `setpont`; did you mean `setpoint`?",
        ),
        ("let c = camera(#{ fx: 1000.0, fy: 1000.0, focl: 2 });", "unknown field `focl`"),
        ("let c = camera(#{ fx: \"big\", fy: 1000.0 });", "camera options: `fx`: expected a number, got a string"),
        (
            "let c = camera(#{ fx: 1000.0, fy: 1000.0 });\nlet x = c.fxx;",
            "a Camera has no property `fxx`; did you mean `fx`?",
        ),
        (
            "let c = camera(#{ fx: 1000.0, fy: 1000.0 });\nc.look_at(1, 2);",
            "`look_at` does not take (Camera, int, int); it takes: look_at(Camera, array, array) -> Camera",
        ),
        ("assert_near(1.0, 1.5, 0.1, \"close\");", "assertion failed: close: 1 is not within 0.1 of 1.5"),
        ("let xs = [1, 1];\nlet same = xs.all(|x| x == xs[0]);", "argument #1 of function 'all': a closure reads"),
    ];
    for (i, (src, want)) in cases.iter().enumerate() {
        let s = script(&dir, &format!("d{i}.rhai"), src);
        let o = vgrasp(&["run", &s]);
        let err = stderr(&o);
        assert!(err.contains(want), "case {i}: {err}");
        assert!(!err.contains("Syntax error"), "case {i}: {err}");
    }
    let typo = script(
        &dir,
        "typo.rhai",
        "let c = camera(#{ fx: 1000.0, fy: 1000.0 });\nlet r = servo(c);\nlet m = markrs([]);\n",
    );
    let o = vgrasp(&["check", &typo]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("typo.rhai:3:9: unknown function `markrs`; did you mean `markers`?"), "{err}");
    assert!(!err.contains("servo"), "servo exists: {err}");
}

/// Imports and data files resolve from the script's folder, whatever the
/// working directory; camera_info YAML; a plan saved and loaded gives the
/// same set-point.
#[test]
fn files_resolve_from_the_script_folder() {
    let dir = scratch("files");
    std::fs::create_dir_all(dir.join("lib")).unwrap();
    script(&dir.join("lib"), "helpers.rhai", "fn twice(x) { 2 * x }");
    std::fs::write(
        dir.join("cam.yaml"),
        "image_width: 640\nimage_height: 480\ncamera_name: side\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [900.5, 0, 321.0, 0, 901.0, 239.5, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.05, 0.01, 0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let src = r#"
import "lib/helpers" as h;
assert(h::twice(2) == 4);
let cam = camera_info("cam.yaml");
assert(cam.fx == 900.5 && cam.cy == 239.5 && cam.width == 640.0);
let lab = stereo_rig(camera(#{ fx: 1200.0, fy: 1100.0 }).look_at([1.4, 0.3, 0.9], [0.6, 0.0, 0.1]),
                     camera(#{ fx: 900.0, fy: 950.0 }).look_at([1.3, -0.3, 1.0], [0.6, 0.0, 0.1]));
let part = object(cube_points(16, 0.2)).placed(pose([0.6, 0.0, 0.1]));
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
let plan = plan_grasp(lab, part, grip, pose([0.6, 0.0, 0.26]), #{ approach: 0.1 });
plan.save("out/plan.json");
let again = load_grasp("out/plan.json");
let rt = camera(#{ fx: 1500.0, fy: 1000.0 }).look_at([0.2, 1.1, 0.8], [0.55, 0.05, 0.1]);
let a = plan.setpoints(rt, part, #{ estimator: "linear" });
let b = again.setpoints(rt, part, #{ estimator: "linear" });
for k in ["grasp", "approach"] {
    for i in 0..6 {
        assert_near(a[k].pixels[i], b[k].pixels[i], 1e-9, k);
    }
}
"#;
    let s = script(&dir, "task.rhai", src);
    // Run from another working directory.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vgrasp"))
        .args(["run", &s])
        .current_dir(std::env::temp_dir())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("out/plan.json").is_file());
    // An error inside an imported module names the module's file.
    script(&dir.join("lib"), "fails.rhai", "fn explode() {\n    throw \"on purpose\";\n}");
    let s = script(&dir, "uses.rhai", "import \"lib/fails\" as f;\nf::explode();");
    let o = vgrasp(&["run", &s]);
    let want = format!("{}:2:5: on purpose", dir.join("lib/fails.rhai").display());
    assert!(stderr(&o).contains(&want), "{}", stderr(&o));
    // A damaged plan is refused with the reason.
    let text = std::fs::read_to_string(dir.join("out/plan.json")).unwrap().replace("\"version\": 1", "\"version\": 9");
    std::fs::write(dir.join("bad.json"), text).unwrap();
    let bad = script(&dir, "bad.rhai", "load_grasp(\"bad.json\");");
    let o = vgrasp(&["run", &bad]);
    assert!(stderr(&o).contains("not a version-1"), "{}", stderr(&o));
}

/// `vgrasp bench --json` prints every stage; `vgrasp reproduce` writes the
/// document with its four sections and figures (two seeds per cell here).
#[test]
fn bench_and_reproduce_write_their_reports() {
    let o = vgrasp(&["bench", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    for stage in [
        "pose_n4",
        "pose_n8",
        "pose_n20",
        "law_exact_n8",
        "fk_jacobian_ur5e_6dof",
        "fk_jacobian_panda_7dof",
        "joint_rates_panda_unbound",
        "joint_rates_panda_bound",
        "ml_setpoint_one_camera",
        "full_cycle_ur5e_unbound",
        "full_cycle_panda_bound",
    ] {
        assert!(v["stages"][stage].as_f64().is_some_and(|us| us > 0.0), "{stage}: {v}");
    }
    assert!(v["script_overhead_ratio"].as_f64().is_some_and(|r| r > 0.5));
    // `--only` runs the stages it names and no ratio it does not.
    let o = vgrasp(&["bench", "--json", "--only", "pose_n"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    let names: Vec<&String> = v["stages"].as_object().unwrap().keys().collect();
    assert_eq!(names, ["pose_n20", "pose_n4", "pose_n8"], "{v}");
    assert!(v["script_overhead_ratio"].is_null() && v["recording_overhead_ratio"].is_null(), "{v}");
    let dir = scratch("reproduce");
    let o = vgrasp(&["reproduce", "--trials", "2", "--out", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc = std::fs::read_to_string(dir.join("REPRODUCTION.md")).unwrap();
    for section in ["## 1. The servo figure", "## 2. The cycle time", "## 3. Precision", "## 4. Closing the loop"] {
        assert!(doc.contains(section), "{section} missing");
    }
    assert!(doc.contains("| large | exact | 103 | 103 |"), "the paper's counts moved");
    assert!(doc.contains("look-then-move: success"));
    for svg in ["reproduction_small.svg", "reproduction_large.svg", "reproduction_precision.svg"] {
        assert!(dir.join(svg).is_file(), "{svg}");
    }
}

/// Issue 21: a part released over the bin lands inside it; one released
/// over the bin's wall falls outside (or tips), and the script sees it in the
/// release's outcome and the JSON's event.
#[test]
fn a_release_over_the_bins_edge_ends_outside_and_the_event_says_so() {
    let dir = scratch("release_edge");
    let src = r#"
        let arm = robot("robots/panda.urdf");
        let j0 = arm.jaw_pose;
        let top = j0.translation[2] - 0.20;
        let table = table([1.0, 1.0, 0.04], pose([j0.translation[0] + 0.2, 0.0, top]));
        let part = object([[0.0, 0.0, 0.0]], #{ name: "part", width: 0.04, size: [0.04, 0.04, 0.06], mass: 0.1 });
        let at = |dx| bin([0.16, 0.16, 0.06], 0.01, pose([j0.translation[0] + dx, j0.translation[1], top + 0.01]));
        let release = |the_bin| {
            arm.close_gripper(part.placed(j0));
            arm.open_gripper(#{ obstacles: [table, the_bin], into: the_bin })
        };
        let inside = release.call(at.call(0.0));
        print(inside.detail);
        assert(inside.inside && inside.at_rest, inside.detail);
        // The +x wall (8.5 cm off the bin's centre) 1.2 cm on the jaws' -x side:
        // the part's centre is over the wall's outer half.
        let edge = release.call(at.call(-0.097));
        print(edge.detail);
        assert(!edge.inside || edge.tilt_deg > 30.0, edge.detail);
        metric("edge_inside", if edge.inside { 1.0 } else { 0.0 });
    "#;
    let s = script(&dir, "edge.rhai", src);
    let o = vgrasp(&["run", &s, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    let events: Vec<_> = v["events"].as_array().unwrap().iter().filter(|e| e["kind"] == "release").collect();
    assert_eq!(events.len(), 2, "{events:?}");
    assert_eq!(events[0]["ok"], true);
    assert!(events[0]["detail"].as_str().unwrap().contains("inside 'bin'"), "{}", events[0]["detail"]);
    assert_eq!(events[1]["ok"], false, "{}", events[1]["detail"]);
    assert!(events[1]["detail"].as_str().unwrap().contains("outside 'bin'"), "{}", events[1]["detail"]);
}

/// Issue 21's bin picking: the phases in order, the grasp and a release
/// inside the bin as events, the task's metrics, and the same bytes for the
/// same seed (rapier's enhanced determinism).
#[test]
fn bin_picking_lands_the_part_in_the_bin_and_repeats_bit_for_bit() {
    let a = vgrasp(&["run", "scripts/bin_picking.rhai", "--json", "--seed", "5"]);
    assert!(a.status.success(), "{}", stderr(&a));
    let v = json(&a);
    let phases: Vec<&str> = v["phases"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(phases, ["pre-grasp", "grasp", "lift", "over the bin", "lower", "release", "retreat"]);
    let events = v["events"].as_array().unwrap();
    let release = events.iter().find(|e| e["kind"] == "release").expect("a release event");
    assert_eq!(release["ok"], true, "{}", release["detail"]);
    let detail = release["detail"].as_str().unwrap();
    assert!(detail.contains("on 'bin floor'") && detail.contains("inside 'bin'"), "{detail}");
    let metric = |name: &str| {
        v["metrics"].as_array().unwrap().iter().find(|m| m["name"] == name).unwrap()["value"].as_f64().unwrap()
    };
    assert_eq!(metric("in_bin"), 1.0);
    assert!(metric("rest_error_mm") < 25.0 && metric("tilt_deg") < 5.0);
    let b = vgrasp(&["run", "scripts/bin_picking.rhai", "--json", "--seed", "5"]);
    assert_eq!(a.stdout, b.stdout);
}

/// A part released onto one already at rest in the bin lands on it: an
/// object in an obstacle list stands as its solid.
#[test]
fn a_released_part_lands_on_a_part_already_in_the_bin() {
    let dir = scratch("release_stack");
    let src = r#"
        let arm = robot("robots/panda.urdf");
        let j0 = arm.jaw_pose;
        let top = j0.translation[2] - 0.20;
        let table = table([1.0, 1.0, 0.04], pose([j0.translation[0] + 0.2, 0.0, top]));
        let the_bin = bin([0.16, 0.16, 0.10], 0.01, pose([j0.translation[0], j0.translation[1], top + 0.01]));
        let part = object([[0.0, 0.0, 0.0]], #{ name: "part", width: 0.04, size: [0.04, 0.04, 0.04], mass: 0.1 });
        arm.close_gripper(part.placed(j0));
        let first = arm.open_gripper(#{ obstacles: [table, the_bin], into: the_bin });
        arm.close_gripper(object([[0.0, 0.0, 0.0]], #{ name: "second", width: 0.04, size: [0.04, 0.04, 0.04], mass: 0.1 }).placed(j0));
        let second = arm.open_gripper(#{ obstacles: [table, the_bin, first.object], into: the_bin });
        print(second.detail);
        let dz = second.pose.translation[2] - first.pose.translation[2];
        assert(second.inside && second.on.contains("part"), second.detail);
        assert(dz > 0.039 && dz < 0.041, `stacked ${dz} m above the first`);
    "#;
    let s = script(&dir, "stack.rhai", src);
    let o = vgrasp(&["run", &s]);
    assert!(o.status.success(), "{}", stderr(&o));
}
