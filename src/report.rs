//! Output formats: the run JSON of the CLI contract, one-line summaries, and
//! the per-cycle trace CSV.

use serde::Serialize;
use std::fmt::Write;
use vgrasp_engine::sim::ServoRun;
use vgrasp_stdlib::Outcome;

#[derive(Serialize)]
struct Report<'a> {
    script: &'a str,
    ok: bool,
    seed: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    runs: Vec<RunJson<'a>>,
    events: &'a [vgrasp_stdlib::Event],
}

/// A run with its per-cycle trace.
#[derive(Serialize)]
struct RunJson<'a> {
    #[serde(flatten)]
    run: &'a ServoRun,
    trace: Vec<TraceJson<'a>>,
}

/// One cycle: time, error, markers seen, the gripper's true pose (world
/// frame), the commanded screw and, for arms, the joints.
#[derive(Serialize)]
struct TraceJson<'a> {
    t_s: f64,
    error_px: f64,
    visible: usize,
    position: [f64; 3],
    quaternion: [f64; 4],
    screw: [f64; 6],
    #[serde(skip_serializing_if = "Option::is_none")]
    joints: Option<&'a [f64]>,
}

fn run_json(run: &ServoRun) -> RunJson<'_> {
    let trace = run
        .trace
        .iter()
        .enumerate()
        .map(|(i, row)| TraceJson {
            t_s: row.t_s,
            error_px: row.error_px,
            visible: row.visible,
            position: row.world_p_grip,
            quaternion: row.world_q_grip,
            screw: row.screw,
            joints: run.trace_joints(i),
        })
        .collect();
    RunJson { run, trace }
}

/// `{"script", "ok", "seed", ["error",] "runs": [...], "events": [...]}`
/// (ARCHITECTURE.md).
pub fn json(script: &str, seed: u64, outcome: &Outcome) -> String {
    let report = Report {
        script,
        ok: outcome.error.is_none(),
        seed,
        error: outcome.error.as_ref().map(|e| e.render(script)),
        runs: outcome.runs.iter().map(run_json).collect(),
        events: &outcome.events,
    };
    serde_json::to_string(&report).expect("reports serialise")
}

fn mm(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.2}"))
}

pub fn line(r: &ServoRun) -> String {
    format!(
        "{:<12} {:<9} {:<18} steps {:>4}  {:>6.1} s  error {:>8.3} px  position {} mm  rotation {} deg",
        r.label,
        r.jacobian.map_or("move", |j| j.as_str()),
        r.stop_reason.as_str(),
        r.steps,
        r.sim_time_s,
        r.final_error_px,
        mm(r.position_error_mm),
        mm(r.rotation_error_deg),
    )
}

pub fn trace_csv(runs: &[ServoRun]) -> String {
    // Gripper pose in the world frame (origin, quaternion x y z w); screw in
    // F_g^0 (the body frame for the classic constant Jacobian and moves);
    // joints q0.. (rad or m) for arms, empty for a free gripper.
    let dof = runs.iter().filter_map(|r| r.joints.as_ref().map(|q| q.len())).max().unwrap_or(0);
    let mut out = String::from(
        "run,label,kind,step,t_s,error_px,visible,world_x_m,world_y_m,world_z_m,world_qx,world_qy,world_qz,world_qw,grip0_vx,grip0_vy,grip0_vz,grip0_wx,grip0_wy,grip0_wz",
    );
    for j in 0..dof {
        let _ = write!(out, ",q{j}");
    }
    out.push('\n');
    for (i, r) in runs.iter().enumerate() {
        let kind = if r.jacobian.is_some() { "servo" } else { "move" };
        for (k, row) in r.trace.iter().enumerate() {
            let (p, q, s) = (row.world_p_grip, row.world_q_grip, row.screw);
            let _ = writeln!(
                out,
                "{i},{},{kind},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                r.label,
                row.step,
                row.t_s,
                row.error_px,
                row.visible,
                p[0],
                p[1],
                p[2],
                q[0],
                q[1],
                q[2],
                q[3],
                s[0],
                s[1],
                s[2],
                s[3],
                s[4],
                s[5]
            );
            out.pop();
            let q = r.trace_joints(k).unwrap_or(&[]);
            for j in 0..dof {
                match q.get(j) {
                    Some(x) => write!(out, ",{x}"),
                    None => write!(out, ","),
                }
                .ok();
            }
            out.push('\n');
        }
    }
    out
}
