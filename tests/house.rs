//! Issue 17, the house for what comes next: the versioned run report, one
//! flag set for run / test / sweep, paths that resolve from anywhere, paired
//! random streams, and one arm per arm.

use crate::util::*;
use std::process::Command;

/// A move run has move fields and no servo fields, and nothing promised as
/// a number is null; servo runs keep the whole contract.
#[test]
fn the_report_is_versioned_and_moves_carry_no_image_fields() {
    let o = vgrasp(&["run", "scripts/pick_and_place.rhai", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    assert_eq!(v["schema"], 1);
    let text = stdout(&o);
    assert!(!text.contains("null"), "a null in the report: {}", &text[text.find("null").unwrap() - 80..][..120]);
    for run in v["runs"].as_array().unwrap() {
        let servo = run["kind"] == "servo";
        for key in ["jacobian", "final_error_px", "initial_error_px", "peak_error_px", "error_norm_px", "pose"] {
            assert_eq!(run.get(key).is_some(), servo, "{} {key}", run["label"]);
        }
        for key in ["label", "converged", "steps", "sim_time_s", "stop_reason", "final_pose", "joints", "trace"] {
            assert!(run.get(key).is_some(), "{} lacks {key}", run["label"]);
        }
        assert_eq!(run["trace"][0].get("error_px").is_some(), servo);
    }
    // The human lines print no NaN.
    let o = vgrasp(&["run", "scripts/pick_and_place.rhai"]);
    assert!(o.status.success() && !stdout(&o).contains("NaN"), "{}", stdout(&o));
    assert!(stdout(&o).contains("(no image)"));
}

/// `sweep --shard 1/2` and `2/2` of the pick and place (a script with
/// moves), merged, equal the unsharded sweep exactly; labels keep the
/// task's phase order.
#[test]
fn pick_and_place_sweeps_merge_exactly() {
    let dir = scratch("sweep_pp");
    let sweep = |extra: &[&str]| {
        let mut a = vec!["sweep", "scripts/pick_and_place.rhai", "--trials", "4", "--json", "--jobs", "2"];
        a.extend_from_slice(extra);
        let o = vgrasp(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        o
    };
    let whole = sweep(&[]);
    let mut files = Vec::new();
    for i in 1..=2 {
        let f = dir.join(format!("shard{i}.json"));
        std::fs::write(&f, &sweep(&["--shard", &format!("{i}/2")]).stdout).unwrap();
        files.push(f.display().to_string());
    }
    let merged = vgrasp(&["sweep", "merge", &files[0], &files[1], "--json"]);
    assert!(merged.status.success(), "{}", stderr(&merged));
    let (whole_v, merged_v) = (json(&whole), json(&merged));
    assert_eq!(merged_v["labels"], whole_v["labels"]);
    assert_eq!(merged_v["samples"], whole_v["samples"]);
    assert_eq!(merged_v["trials"], 4);
    // Keys in the order the script ran its phases, not sorted.
    let text = stdout(&whole);
    let labels = &text[text.find("\"labels\":").unwrap()..];
    let at = |label: &str| labels.find(&format!("\"{label}\":{{")).unwrap_or_else(|| panic!("{label}"));
    let order = ["pre-grasp", "grasp", "lift", "pre-place", "place", "retreat"];
    assert!(order.windows(2).all(|w| at(w[0]) < at(w[1])), "{text}");
    let lift = &whole_v["labels"]["lift"];
    assert!(lift.get("final_error_px").is_none() && lift["position_error_mm"]["median"].is_number(), "{lift}");
    // The table too, with no NaN.
    let table = stdout(&vgrasp(&["sweep", "merge", &files[0], &files[1]]));
    assert!(!table.contains("NaN") && table.find("pre-grasp") < table.find("retreat"), "{table}");
}

/// A script runs the same from its own folder; a missing file lists the
/// places tried.
#[test]
fn scripts_resolve_their_files_from_any_working_directory() {
    let bin = env!("CARGO_BIN_EXE_vgrasp");
    let root = env!("CARGO_MANIFEST_DIR");
    let from = |dir: &str, script: &str| {
        Command::new(bin).args(["run", script, "--json"]).current_dir(dir).output().expect("vgrasp runs")
    };
    let inside = from(&format!("{root}/scripts"), "pick_and_place.rhai");
    assert!(inside.status.success(), "{}", stderr(&inside));
    let dotted = from(root, "./scripts/../scripts/pick_and_place.rhai");
    assert!(dotted.status.success(), "{}", stderr(&dotted));
    assert_eq!(json(&inside)["runs"], json(&dotted)["runs"]);

    let dir = scratch("missing_file");
    let s = script(&dir, "lost.rhai", "let arm = robot(\"robots/nowhere.urdf\");");
    let o = vgrasp(&["run", &s]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("cannot find 'robots/nowhere.urdf'; tried") && err.contains("lost.rhai:1:"), "{err}");
    assert!(err.contains(&format!("{}/robots/nowhere.urdf", dir.display())), "{err}");
}

/// One flag set: run, test and sweep take --set, --robot, --timeout and the
/// rest; a bad value is refused alike.
#[test]
fn run_test_and_sweep_share_their_flags() {
    let o = vgrasp(&[
        "test",
        "scripts/pick_and_place.rhai",
        "--set",
        "bias_px=40",
        "--robot",
        "robots/ur5e.urdf",
        "--max-operations",
        "50000000",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = vgrasp(&[
        "sweep",
        "scripts/grasp_arm.rhai",
        "--trials",
        "2",
        "--set",
        "unused=1",
        "--robot",
        "robots/panda.urdf",
        "--timeout",
        "60",
        "--strict",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("panda"), "{}", stdout(&o));
    for cmd in [
        &["run", "scripts/grasp_arm.rhai"][..],
        &["test", "scripts/grasp_arm.rhai"],
        &["sweep", "scripts/grasp_arm.rhai"],
    ] {
        let mut a = cmd.to_vec();
        a.extend(["--timeout", "-1"]);
        let o = vgrasp(&a);
        assert_eq!(o.status.code(), Some(2), "{cmd:?}");
        assert!(stderr(&o).contains("--timeout -1 must be a positive number"), "{cmd:?}: {}", stderr(&o));
        let mut a = cmd.to_vec();
        a.extend(["--robot", "robots/none.urdf"]);
        assert!(stderr(&vgrasp(&a)).contains("--robot robots/none.urdf: no such file"), "{cmd:?}");
    }
}

/// Paired randomness: `with_errors(#{ joint_offset_deg: 0.0 })` draws the
/// arm's (zero) errors from its own stream, so the object points, the noise
/// and every run are unchanged by turning it on.
#[test]
fn an_error_model_switched_on_leaves_every_other_draw_unchanged() {
    let dir = scratch("paired");
    let s = script(
        &dir,
        "paired.rhai",
        r#"
let arm = robot("robots/ur5e.urdf");
if params.errors { arm = arm.with_errors(#{ joint_offset_deg: 0.0 }); }
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
let grip = if params.errors { grip.with_error(0.0) } else { grip };
arm.attach(grip, pose([0.0, 0.0, 0.10]));
let part = object(cube_points(12, 0.1));
print(part.points);
let goal = arm.gripper_pose.rotated([0, 0, 1], deg(15)).translated([0.08, -0.05, -0.05]);
let at = goal.translation;
let cam = camera(#{ fx: 1000.0, fy: 1000.0, width: 640, height: 480, noise_px: 0.4 })
    .look_at([at[0] + 0.9, at[1] + 0.6, at[2] + 0.5], at);
let target = setpoint(cam, grip, goal);
servo(arm, cam, target, #{ label: "first", until_px: 1.5 });
servo(arm, cam, setpoint(cam, grip, goal.translated([0.0, 0.03, 0.0])), #{ label: "second", until_px: 1.5 });
"#,
    );
    for seed in ["0", "5"] {
        let off = vgrasp(&["run", &s, "--json", "--seed", seed, "--set", "errors=false"]);
        let on = vgrasp(&["run", &s, "--json", "--seed", seed, "--set", "errors=true"]);
        assert!(off.status.success() && on.status.success(), "{}{}", stderr(&off), stderr(&on));
        assert_eq!(stderr(&off), stderr(&on), "the object points moved");
        assert_eq!(json(&off)["runs"], json(&on)["runs"], "seed {seed}: a run moved");
    }
    let a = vgrasp(&["run", &s, "--json", "--seed", "0", "--set", "errors=false"]);
    let b = vgrasp(&["run", &s, "--json", "--seed", "1", "--set", "errors=false"]);
    assert_ne!(stderr(&a), stderr(&b), "the seed reaches the object points");
    assert_ne!(json(&a)["runs"], json(&b)["runs"], "the seed reaches the noise");
}

/// One arm is one arm: a script function that servos the arm it is given
/// moves the caller's arm; a snapshot restores it; `duplicate` is another.
#[test]
fn an_arm_passed_to_a_function_is_the_same_arm() {
    let dir = scratch("handle");
    let s = script(
        &dir,
        "handle.rhai",
        r#"
fn reach(arm, cam, target) {
    servo(arm, cam, target, #{ label: "in a function" })
}
let arm = robot("robots/ur5e.urdf");
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
arm.attach(grip, pose([0.0, 0.0, 0.10]));
let home = arm.snapshot();
let twin = arm.duplicate();
let goal = arm.gripper_pose.rotated([0, 0, 1], deg(15)).translated([0.08, -0.05, -0.05]);
let at = goal.translation;
let cam = camera(#{ fx: 1000.0, fy: 1000.0, width: 640, height: 480 })
    .look_at([at[0] + 0.9, at[1] + 0.6, at[2] + 0.5], at);
let run = reach(arm, cam, setpoint(cam, grip, goal));
assert(run.converged, run.stop_reason);
// The caller's arm is where the run ended.
assert(arm.joints == run.joints, "the function servoed a copy");
assert(arm.gripper_pose.distance_to(goal) < 0.002, "arm at " + arm.gripper_pose);
let alias = arm;
assert(alias.same_arm(arm) && !twin.same_arm(arm));
// The twin did not move; a snapshot puts the arm back.
assert(twin.joints == home.joints);
arm.restore(home);
assert(arm.joints == home.joints && alias.joints == home.joints);
twin.restore(home);
"#,
    );
    let o = vgrasp(&["run", &s]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    // The last line restores a snapshot on the wrong arm, which is refused.
    assert!(
        stderr(&o).contains("this snapshot was taken of another arm") && stderr(&o).contains("handle.rhai:26:"),
        "{}",
        stderr(&o)
    );
}

/// A failing trial names itself and the flag that reruns it alone, with the
/// same streams; `trials` puts the script's streams, events and clock back.
#[test]
fn a_failing_trial_can_be_rerun_alone() {
    let dir = scratch("trial_rerun");
    let s = script(
        &dir,
        "t.rhai",
        r#"
let seen = [];
let t = trials(6, |seed| {
    let p = cube_points(1, 1.0)[0][0];
    print(`trial point ${p}`);
    if p > 0.3 { throw "too far: " + p; }
    let cam = camera(#{ fx: 1500.0, fy: 1000.0 });
    let h = 0.05;
    let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]);
    let goal = pose([0.0, 0.0, 1.0]);
    servo(free_gripper(grip, goal.translated([0.0, 0.0, 0.1])), cam, setpoint(cam, grip, goal))
});
"#,
    );
    // Find a seed whose set fails, then rerun its failing trial alone.
    let failing = (0..40u64)
        .map(|seed| (seed, vgrasp(&["run", &s, "--seed", &seed.to_string()])))
        .find(|(_, o)| !o.status.success())
        .expect("some seed draws a point past 0.3 in 6 trials");
    let (seed, o) = failing;
    let err = stderr(&o);
    let k: String = err.split("add --trial ").nth(1).expect(&err).chars().take_while(|c| c.is_ascii_digit()).collect();
    assert!(err.contains(&format!("t.rhai:6:18: trial {k} of 6 failed: too far: ")), "{err}");
    let line = err.lines().rfind(|l| l.starts_with("trial point")).unwrap().to_string();
    let alone = vgrasp(&["run", &s, "--seed", &seed.to_string(), "--trial", &k]);
    assert_eq!(alone.status.code(), Some(1));
    let again = stderr(&alone);
    assert_eq!(again.lines().filter(|l| l.starts_with("trial point")).collect::<Vec<_>>(), [line.as_str()], "{again}");
}

/// Shards hash the path relative to the suite's folder: `scripts`,
/// `./scripts/` and an absolute spelling split the same way.
#[test]
fn shards_do_not_depend_on_how_the_folder_is_spelled() {
    let names = |root: &str, shard: &str| -> Vec<String> {
        let o = vgrasp(&["test", root, "--shard", shard, "--json", "--timeout", "1e-9"]);
        let mut v: Vec<String> = json(&o)["scripts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["path"].as_str().unwrap().rsplit("scripts/").next().unwrap().to_string())
            .collect();
        v.sort();
        v
    };
    let absolute = format!("{}/scripts", env!("CARGO_MANIFEST_DIR"));
    for shard in ["1/3", "2/3"] {
        let plain = names("scripts", shard);
        assert_eq!(plain, names("./scripts/", shard), "{shard}");
        assert_eq!(plain, names(&absolute, shard), "{shard}");
    }
}

/// One scene builder: outside the engine nobody assembles a world or a
/// nominal model (the CLI, `reproduce`, `bench` and the script surface all go
/// through `vgrasp_engine::scene`). `Nominal`'s fields are private to the
/// engine, so that half is the compiler's; this checks the world's half.
#[test]
fn worlds_are_built_by_the_scene_builder_alone() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut offenders = Vec::new();
    for dir in ["src", "stdlib/src"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).unwrap();
                for needle in ["World::new(", "WorldArm::new(", "FreeGripper::new(", "Body::Arm(", "Body::Free("] {
                    if text.contains(needle) {
                        offenders.push(format!("{} builds a world ({needle})", path.display()));
                    }
                }
            }
        }
    }
    assert!(offenders.is_empty(), "{offenders:#?}");
}

/// A script outside the repository finds the bundled arms by name or by
/// their repository path, and arms of its own through `VGRASP_ROBOTS`, as
/// ROS finds packages; a name found nowhere says where it looked and what
/// to set. (Issue 35: "tried 9 places" for `robots/panda.urdf`.)
#[test]
fn a_script_anywhere_finds_the_bundled_arms_and_its_own() {
    let outside = std::env::temp_dir().join(format!("vgrasp-outside-{}", std::process::id()));
    let own = outside.join("my_robots");
    std::fs::create_dir_all(&own).unwrap();
    let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots");
    for ext in ["urdf", "vgrasp.json"] {
        std::fs::copy(robots.join(format!("ur5e.{ext}")), own.join(format!("cell_arm.{ext}"))).unwrap();
    }
    let source = "let a = robot(\"panda\");\nlet b = robot(\"robots/ur5e.urdf\");\nlet c = robot(\"cell_arm\");\n\
                  assert(a.dof == 7 && b.dof == 6 && c.dof == 6, \"dofs\");\n";
    let path = script(&outside, "anywhere.rhai", source);
    let run = |robots_var: Option<&std::path::Path>| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_vgrasp"));
        cmd.args(["run", &path]).current_dir(&outside).env_remove("VGRASP_ROBOTS");
        if let Some(dir) = robots_var {
            cmd.env("VGRASP_ROBOTS", dir);
        }
        cmd.output().unwrap()
    };
    let found = run(Some(&own));
    assert!(found.status.success(), "{}", stderr(&found));
    let lost = run(None);
    assert!(!lost.status.success());
    let err = stderr(&lost);
    assert!(err.contains("cannot find 'cell_arm'") && err.contains("VGRASP_ROBOTS"), "{err}");
    let _ = std::fs::remove_dir_all(&outside);
}

/// A mount error from a script: `with_errors(#{ mount_mm, mount_deg })`
/// moves the markers off their told mount on the arm it returns. An
/// open-loop turn about the tool's own axis then misses its true goal by
/// `|(R - I) t_off|`, at most `2 sin(10 deg) 5 mm = 1.74 mm` (1.42-1.72 mm
/// under seeds 0-3 and 7; the move stops within 0.1 mm), nothing without it,
/// and a bad size is refused naming it.
#[test]
fn a_mount_error_is_a_scripts_knob() {
    let dir = scratch("mount_error");
    let source = r#"
let arm = robot("ur5e");
arm.set_joints(arm.home());
let h = 0.04;
arm.attach(markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]]), pose([0.0, 0.0, 0.10]));
let off = arm.with_errors(#{ mount_mm: 5.0, mount_deg: 2.0 });
let turn = pose([0.0, 0.0, 0.0], rpy(0.0, 0.0, deg(20)));
let exact = arm.move_by(turn, #{ frame: "tool" });
let moved = off.move_by(turn, #{ frame: "tool" });
print("exact " + exact.position_error_mm + " mm, mount error " + moved.position_error_mm + " mm");
assert(exact.position_error_mm < 0.05, "exact: " + exact.position_error_mm);
assert(moved.position_error_mm > 0.01 && moved.position_error_mm < 1.74 + 0.15, "off: " + moved.position_error_mm);
"#;
    let path = script(&dir, "mount.rhai", source);
    let o = vgrasp(&["run", &path]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bad = script(&dir, "bad_mount.rhai", "let a = robot(\"ur5e\");\nlet b = a.with_errors(#{ mount_mm: -1.0 });\n");
    let o = vgrasp(&["run", &bad]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("mount_mm = -1: must be finite and >= 0"), "{}", stderr(&o));
}
