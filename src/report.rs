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
    runs: &'a [ServoRun],
}

/// `{"script", "ok", "seed", ["error",] "runs": [...]}` (ARCHITECTURE.md).
pub fn json(script: &str, seed: u64, outcome: &Outcome) -> String {
    let report = Report {
        script,
        ok: outcome.error.is_none(),
        seed,
        error: outcome.error.as_ref().map(|e| e.render(script)),
        runs: &outcome.runs,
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
        r.jacobian.as_str(),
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
    // F_g^0 (the body frame for the classic constant Jacobian).
    let mut out = String::from(
        "run,label,step,t_s,error_px,visible,world_x_m,world_y_m,world_z_m,world_qx,world_qy,world_qz,world_qw,vx,vy,vz,wx,wy,wz\n",
    );
    for (i, r) in runs.iter().enumerate() {
        for row in &r.trace {
            let (p, q, s) = (row.world_p_grip, row.world_q_grip, row.screw);
            let _ = writeln!(
                out,
                "{i},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
        }
    }
    out
}
