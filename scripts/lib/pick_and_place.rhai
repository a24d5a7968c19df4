// The pick-and-place task shared by scripts/pick_and_place.rhai (one runtime
// camera) and scripts/pick_and_place_stereo.rhai (a runtime rig).
//
// `layout(arm, frames)` builds the scene and the lab's plans; `run(arm, s,
// runtime, tracked, bias_px)` executes the task against a runtime camera or
// rig and returns the arm where it ended, the released part, where the part
// should have gone, and the grasp outcome.
//
// The layout is written relative to the arm's home jaw pose, so that any arm
// in robots/ (tip, home and gripper from its .vgrasp.json) runs it.

fn layout(arm, frames) {
    let j0 = arm.jaw_pose;             // the jaws at home (approach axis down)

    // Six markers on a bracket beside the hand: 11 cm out along the closing
    // axis, 8 cm above the jaws, clear of the part the jaws will hold.
    let h = 0.03;
    let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
    arm.attach(grip, arm.tip_T_jaw * pose([0.0, -0.11, -0.08]));

    // The part: 60 feature points over a 10 cm block, held across a 4 cm
    // handle at its centre. The fixture: 40 points over a 16 cm block.
    let part = object(cube_points(60, 0.10), #{ name: "part", width: 0.04 });
    let fixture = object(cube_points(40, 0.16), #{ name: "fixture" });

    // The lab: an uncalibrated rig, 0.5 px noise, `frames` frames averaged.
    let centre = j0.translated([0.05, 0.05, -0.17]).translation;
    let lab = stereo_rig(
        camera(#{ fx: 1100.0, fy: 1050.0, cx: 320.0, cy: 240.0, width: 640, height: 480, noise_px: 0.5 })
            .look_at([centre[0] + 1.15, centre[1] + 0.5, centre[2] + 0.75], centre),
        camera(#{ fx: 950.0, fy: 980.0, cx: 300.0, cy: 250.0, width: 640, height: 480, noise_px: 0.5 })
            .look_at([centre[0] + 1.1, centre[1] - 0.55, centre[2] + 0.8], centre));
    let part_lab = part.placed(j0.translated([0.05, -0.10, -0.22]));
    let fixture_lab = fixture.placed(j0.translated([0.05, 0.15, -0.28]));
    // Where the part goes: 13 cm above the fixture's centre (its z is down).
    let fixture_T_part = pose([0.0, 0.0, -0.13]);
    // The demonstration: the gripper at the grasp and at the place, each
    // also 10 cm back along its approach axis.
    let grasp = plan_grasp(lab, part_lab, grip, arm.gripper_at(part_lab), #{ frames: frames, approach: 0.10 });
    let at_place = arm.gripper_at(part_lab.placed(fixture_lab.pose * fixture_T_part));
    let place = plan_grasp(lab, fixture_lab, grip, at_place, #{ frames: frames, approach: 0.10 });

    // Runtime: both have moved and turned.
    #{
        arm: arm, frames: frames, grasp: grasp, place: place, fixture_T_part: fixture_T_part,
        part: part.placed(j0.rotated([0, 0, 1], deg(25)).translated([0.10, -0.08, -0.22])),
        fixture: fixture.placed(j0.rotated([0, 0, 1], deg(-15)).translated([0.02, 0.18, -0.28])),
        look: j0.translated([0.05, 0.05, -0.15]).translation,
    }
}

// One servo leg (`extra`: more servo options); a leg that does not
// converge ends the task.
fn leg(arm, runtime, sp, label, extra) {
    let run = servo(arm, runtime, sp, #{ label: label, gain: 0.5, until_px: 0.8, max_steps: 600 } + extra);
    if !run.converged {
        throw `${label}: ${run.stop_reason} ${run.stop_detail}`;
    }
    arm
}

fn run(arm, s, runtime, tracked, bias_px) {
    let opts = #{ frames: s.frames };
    // More servo options for every leg (`s.servo`, e.g. images in the loop).
    let extra = s.servo ?? #{};
    let pick = s.grasp.setpoints(runtime, s.part, opts);
    let drop = s.place.setpoints(runtime, s.fixture, opts);

    // The task's phases (`vgrasp check` lists them; the JSON reports each
    // with its status and attempts). A grasp set-point may be biased on
    // purpose: the grasp then misses, and the phase rewinds to the
    // pre-grasp (the state there restored), looks again (a fresh set-point
    // from new runtime frames) and retries, up to three times.
    phase("pre-grasp", || leg(arm, tracked, pick.approach, "pre-grasp", extra));
    let looks = 0;
    let caught = phase("grasp", #{ on_fail: "pre-grasp", rewinds: 3 }, || {
        let target = if looks > 0 {
            s.grasp.setpoints(runtime, s.part, opts).grasp
        } else if bias_px == 0.0 {
            pick.grasp
        } else {
            shift(pick.grasp, bias_px)
        };
        looks += 1;
        leg(arm, tracked, target, "grasp", extra);
        let c = arm.close_gripper(s.part);
        print(`${if looks > 1 { "retry" } else { "grasp" }}: ${c.grasped} (${c.detail})`);
        c
    });

    phase("lift", || arm.move_by(pose([0.0, 0.0, 0.10]), #{ label: "lift" }));
    phase("pre-place", || leg(arm, tracked, drop.approach, "pre-place", extra));
    phase("place", || leg(arm, tracked, drop.grasp, "place", extra));
    let placed = arm.open_gripper();
    phase("retreat", || arm.move_by(pose([0.0, 0.0, 0.10]), #{ label: "retreat" }));
    // Where the part should be: on the fixture as in the demonstration (the
    // truth, read only to score the task).
    let wanted = s.fixture.pose * s.fixture_T_part;
    #{ arm: arm, placed: placed, wanted: wanted, caught: caught, off_mm: placed.pose.distance_to(wanted) * 1000.0 }
}

// A set-point moved by `px` pixels along u (each camera of a rig).
fn shift(sp, px) {
    if type_of(sp) == "StereoSetpoint" {
        stereo_setpoint(sp.left.shifted([px, 0.0]), sp.right.shifted([px, 0.0]))
    } else {
        sp.shifted([px, 0.0])
    }
}
