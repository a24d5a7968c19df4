//! The arm side of the controller: the gripper screw becomes joint rates
//! through the robot's **nominal** kinematics (its URDF) and the joint-rate
//! QP, read at the joint encoders.
//!
//! The screw `T_g` arrives in `F_g^0` (or the current gripper frame). It goes
//! to the base frame through the robot's own forward kinematics at the start
//! of the run, `base_T_grip0 = FK(q0) tip_T_grip` (or the current
//! `FK(q) tip_T_grip` for a body screw), never through a camera-to-base
//! transform, which the controller does not have:
//!
//! ```text
//! [v_b; w_b] = Ad(base_T_grip0) T_g             (reference point: base origin)
//! V_tip      = [v_b + w_b x p_tip; w_b]          (reference point: tip origin)
//! qd         = resolve(J(q), V_tip)              (engine::resolve, under limits)
//! ```
//!
//! With dampers, the controller's own distance queries (nominal model,
//! obstacles in its base frame: the cell layout) give the extra QP rows.

use nalgebra::{Isometry3, Matrix3xX, Vector3, Vector6};
use std::sync::Arc;
use vgrasp_core::collision::{
    check_collisions, velocity_dampers, Attachment, CollisionData, CollisionModel, DamperSettings, Obstacle,
};
use vgrasp_core::resolve::{LinearRows, ResolveSettings, ResolveStatus, Resolver};
use vgrasp_core::robot::{forward_kinematics, tip_jacobian, KinematicsData, RobotModel};
use vgrasp_core::se3;
use vgrasp_core::signals::{ScrewFrame, Stop, StopReason};

use super::ServoSettings;

/// Direction-preserving scales below this count toward `stuck`.
const STUCK_SCALE: f64 = 0.01;

/// A run that stops with the tip Jacobian's smallest singular value below
/// this (m/rad for the linear rows) says the arm is at a singularity.
const SINGULAR_NOTE: f64 = 0.01;

/// What the controller is given about an arm.
#[derive(Debug, Clone)]
pub struct ArmSetup {
    /// The nominal model (the URDF).
    pub model: Arc<RobotModel>,
    /// The markers' frame on the tip (hand-tool calibration).
    pub tip_T_grip: Isometry3<f64>,
    /// The cell layout: obstacles in the robot's base frame, for dampers.
    pub base_obstacles: Vec<Obstacle>,
    /// Solids on the tip beyond the URDF's links (the gripper's fingers and
    /// palm, a held object), kept clear of the obstacles by the dampers
    /// like the links.
    pub hand: Vec<Attachment>,
}

struct Dampers {
    settings: DamperSettings,
    model: CollisionModel,
    data: CollisionData,
    obstacles: Vec<Obstacle>,
    rows: LinearRows,
    jac: Matrix3xX<f64>,
}

/// The controller's arm workspace, built once per run.
pub(super) struct ArmResolver {
    model: Arc<RobotModel>,
    data: KinematicsData,
    resolver: Resolver,
    tip_T_grip: Isometry3<f64>,
    base_T_grip0: Isometry3<f64>,
    qd: Vec<f64>,
    /// `q + qd dt`, the encoders the last rates lead to (scratch).
    q_next: Vec<f64>,
    dampers: Option<Dampers>,
    bound_cycles: usize,
    low_scale_cycles: usize,
    stuck_cycles: usize,
}

impl std::fmt::Debug for ArmResolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmResolver").field("robot", &self.model.name).finish()
    }
}

impl ArmResolver {
    /// Builds the workspace and takes `F_g^0` from the nominal FK at the
    /// encoders' `q0`.
    pub(super) fn new(setup: &ArmSetup, settings: &ServoSettings, q0: &[f64]) -> Result<Self, String> {
        let model = setup.model.clone();
        let d = ResolveSettings::default();
        let resolve = ResolveSettings {
            damping: settings.damping.unwrap_or(d.damping),
            margin: settings.margin.unwrap_or(d.margin),
            mode: settings.resolve.unwrap_or(d.mode),
        };
        let resolver = Resolver::new(model.dof(), resolve).map_err(|e| e.to_string())?;
        let mut data = KinematicsData::new(&model);
        forward_kinematics(&model, &mut data, q0).map_err(|e| e.to_string())?;
        let dampers = match settings.dampers {
            Some(s) if !setup.base_obstacles.is_empty() => {
                s.validate_for(settings.dt()).map_err(|e| format!("dampers: {e}"))?;
                let cm = CollisionModel::with_hand(&model, &setup.hand).map_err(|e| e.to_string())?;
                let data = CollisionData::new(&cm, setup.base_obstacles.len());
                let capacity = cm.shapes().len() * setup.base_obstacles.len();
                Some(Dampers {
                    settings: s,
                    model: cm,
                    data,
                    obstacles: setup.base_obstacles.clone(),
                    rows: LinearRows::new(capacity, model.dof()),
                    jac: Matrix3xX::zeros(model.dof()),
                })
            }
            _ => None,
        };
        Ok(ArmResolver {
            base_T_grip0: data.base_T_tip * setup.tip_T_grip,
            qd: vec![0.0; model.dof()],
            q_next: vec![0.0; model.dof()],
            tip_T_grip: setup.tip_T_grip,
            resolver,
            data,
            dampers,
            bound_cycles: 0,
            low_scale_cycles: 0,
            stuck_cycles: settings.stuck_cycles,
            model,
        })
    }

    pub(super) fn bound_cycles(&self) -> usize {
        self.bound_cycles
    }

    /// The joint rates for screw `V` in `frame` at the encoders' `q` (module
    /// doc). No allocation.
    pub(super) fn rates(&mut self, V: &Vector6<f64>, frame: ScrewFrame, q: &[f64], dt: f64) -> Result<&[f64], Stop> {
        let fail = |e: String| Stop::new(StopReason::JointRatesFailed, e);
        forward_kinematics(&self.model, &mut self.data, q).map_err(|e| fail(e.to_string()))?;
        tip_jacobian(&self.model, &mut self.data).map_err(|e| fail(e.to_string()))?;
        let base_T_ref = match frame {
            ScrewFrame::Initial => self.base_T_grip0,
            ScrewFrame::Current => self.data.base_T_tip * self.tip_T_grip,
        };
        let base_V = se3::adjoint(&base_T_ref) * V;
        let w: Vector3<f64> = base_V.fixed_rows::<3>(3).into_owned();
        let p_tip = self.data.base_T_tip.translation.vector;
        let v_tip = base_V.fixed_rows::<3>(0) + w.cross(&p_tip);
        let twist = Vector6::new(v_tip.x, v_tip.y, v_tip.z, w.x, w.y, w.z);
        let m = &self.model;
        let (lo, hi, v) = (m.lower_limits(), m.upper_limits(), m.velocity_limits());
        let status = match self.dampers.as_mut() {
            Some(d) => {
                check_collisions(&d.model, &self.data, &Isometry3::identity(), &d.obstacles, &mut d.data)
                    .map_err(|e| fail(e.to_string()))?;
                d.rows.active = velocity_dampers(
                    m,
                    &self.data,
                    &Isometry3::identity(),
                    &d.data,
                    &d.settings,
                    &mut d.jac,
                    &mut d.rows.a,
                    &mut d.rows.b,
                )
                .map_err(|e| fail(e.to_string()))?;
                self.resolver.solve_with_rows(&self.data.jacobian, &twist, q, lo, hi, v, dt, &d.rows, &mut self.qd)
            }
            None => self.resolver.solve(&self.data.jacobian, &twist, q, lo, hi, v, dt, &mut self.qd),
        }
        .map_err(|e| fail(format!("{e}{}", self.limits_detail(q))))?;
        // A direction-mode cycle resolved without the QP (the whole screw,
        // nothing binding) is not a bound cycle.
        if !matches!(status, ResolveStatus::Unconstrained | ResolveStatus::Scaled { iterations: 0, .. }) {
            self.bound_cycles += 1;
        }
        match status {
            ResolveStatus::Scaled { alpha, .. } if alpha < STUCK_SCALE => self.low_scale_cycles += 1,
            _ => self.low_scale_cycles = 0,
        }
        if self.stuck_cycles > 0 && self.low_scale_cycles >= self.stuck_cycles {
            return Err(Stop::new(
                StopReason::Stuck,
                format!(
                    "the direction-preserving scale stayed below {STUCK_SCALE} for {} cycles{}",
                    self.low_scale_cycles,
                    self.limits_detail(q)
                ),
            ));
        }
        Ok(&self.qd)
    }

    /// The joint rates of the last [`ArmResolver::rates`].
    pub(super) fn joint_rates(&self) -> &[f64] {
        &self.qd
    }

    /// The gripper's motion over the next `dt` under the last rates, in its
    /// own frame, by the nominal FK: `grip_T_next = FK(q)^-1 FK(q + qd dt)`
    /// (each with `tip_T_grip`; the base cancels). Call it after
    /// [`ArmResolver::rates`] at the same `q` (whose FK it reuses). `None`
    /// if the FK fails. No allocation.
    pub(super) fn motion(&mut self, q: &[f64], dt: f64) -> Option<Isometry3<f64>> {
        let base_T_tip = self.data.base_T_tip;
        for ((next, q), qd) in self.q_next.iter_mut().zip(q).zip(&self.qd) {
            *next = q + qd * dt;
        }
        forward_kinematics(&self.model, &mut self.data, &self.q_next).ok()?;
        // The tip's motion conjugated into the markers' frame.
        Some(self.tip_T_grip.inverse() * base_T_tip.inverse() * self.data.base_T_tip * self.tip_T_grip)
    }

    /// "; joint 3 (wrist_1_joint) at its upper limit 3.1416" for each joint
    /// within its margin (plus 1e-6) of a position limit, and a note if the
    /// arm is at a singularity; empty if neither.
    pub(super) fn limits_detail(&self, q: &[f64]) -> String {
        let m = &self.model;
        let margin = self.resolver.settings().margin + 1e-6;
        let mut out = String::new();
        for (i, x) in q.iter().enumerate() {
            let (lo, hi) = (m.lower_limits()[i], m.upper_limits()[i]);
            let side = if *x <= lo + margin {
                Some(("lower", lo))
            } else if *x >= hi - margin {
                Some(("upper", hi))
            } else {
                None
            };
            if let Some((side, limit)) = side {
                out.push_str(&format!("; joint {i} ({}) at its {side} limit {limit:.4}", m.joint_names()[i]));
            }
        }
        if m.dof() < 6 {
            out.push_str(&format!(
                "; the arm has {} joints: it cannot make every velocity screw (that takes 6), \
                 so it reaches only the grasps its joints allow",
                m.dof()
            ));
            return out;
        }
        // Only when a run stops: the eigen-decomposition allocates.
        if let Ok(sigma) = m.manipulability(q) {
            if sigma < SINGULAR_NOTE {
                out.push_str(&format!(
                    "; the arm is at a singularity (smallest singular value of its Jacobian {sigma:.2e}): \
                     no joint motion makes part of the screw; start elsewhere (home) or move the grasp"
                ));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;
    use std::path::Path;

    fn resolver(q0: &[f64]) -> ArmResolver {
        let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/ur5e.urdf");
        let model = Arc::new(RobotModel::from_urdf_file(urdf, "tool0").unwrap());
        let setup = ArmSetup { model, tip_T_grip: Isometry3::identity(), base_obstacles: Vec::new(), hand: Vec::new() };
        ArmResolver::new(&setup, &ServoSettings::default(), q0).unwrap()
    }

    /// A stopped run names the joints at their limits and says when the arm
    /// is singular (the UR5e stretched out at q = 0), and nothing otherwise.
    #[test]
    fn the_stop_detail_names_limits_and_singularities() {
        let home = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0];
        let arm = resolver(&home);
        assert_eq!(arm.limits_detail(&home), "");
        let stretched = [0.0; 6];
        let detail = arm.limits_detail(&stretched);
        assert!(detail.starts_with("; the arm is at a singularity (smallest singular value"), "{detail}");
        let mut at_limit = home;
        at_limit[5] = arm.model.upper_limits()[5];
        assert_eq!(arm.limits_detail(&at_limit), "; joint 5 (wrist_3_joint) at its upper limit 6.2832");
    }
}
