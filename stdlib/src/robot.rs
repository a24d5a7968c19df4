//! Arms in scripts: `robot(path[, #{...}])`, joints, kinematics, limits, and
//! `servo(arm, ...)`.
//!
//! ```rhai
//! let arm = robot("robots/ur5e.urdf");             // tip and home from robots/ur5e.vgrasp.json
//! arm.set_joints(arm.home());
//! let grip = markers([[0.04, 0.04, 0.04], [0.04, -0.04, -0.04], [-0.04, 0.04, -0.04], [-0.04, -0.04, 0.04]]);
//! arm.attach(grip);                                  // markers in the tip frame
//! let t = arm.fk(arm.joints);                        // 4x4, rows
//! assert(t.len() == 4 && arm.jacobian(arm.joints).len() == 6);
//! assert(arm.limits().velocity.len() == arm.dof);
//! ```
//!
//! A URDF may come with a sidecar `NAME.vgrasp.json` beside it,
//! `{"tip": "tool0", "home": [...]}`, so that swapping the robot
//! (`vgrasp run --robot PATH`) needs nothing else. Script options override
//! the sidecar, except under `--robot`, where the script's `tip` and `home`
//! belong to the robot it was written for and are ignored.

use crate::convert::{engine_error, error, float_array, numbers, options, Fallible};
use crate::geometry::Pose;
use crate::servo::ScriptMarkers;
use crate::Session;
use nalgebra::Isometry3;
use rhai::{Array, Dynamic, Engine, Map};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vgrasp_engine::collision::{Obstacle, ObstacleShape};
use vgrasp_engine::robot::KinematicError;
use vgrasp_engine::robot::RobotModel;

/// An arm in a script (type `Robot`): the controller's model (the URDF),
/// the world's true arm (the URDF with any kinematic error, and the joint
/// rate lag), its joint state, where it stands, and the markers on its tip.
#[derive(Debug, Clone)]
pub struct ScriptArm {
    /// The nominal model: what the controller is given.
    pub model: Arc<RobotModel>,
    /// The true kinematics the world moves (the nominal one unless
    /// `with_errors` changed it).
    pub truth: Arc<RobotModel>,
    /// First-order lag of the joint rates, s (0: none).
    pub lag_s: f64,
    pub path: PathBuf,
    pub q: Vec<f64>,
    pub home: Vec<f64>,
    pub world_T_base: Isometry3<f64>,
    pub markers: Option<ScriptMarkers>,
    pub tip_T_grip: Isometry3<f64>,
}

impl ScriptArm {
    /// The gripper's true pose in the world.
    pub fn world_T_grip(&self) -> Fallible<Isometry3<f64>> {
        Ok(self.world_T_base * self.truth.fk(&self.q).map_err(engine_error("robot"))? * self.tip_T_grip)
    }
}

/// `arm.with_errors(#{...})`: the world's arm differs from its URDF.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ArmErrors {
    /// Encoder zero offset of every revolute joint, degrees.
    joint_offset_deg: f64,
    /// Joint origin position error, mm.
    link_mm: f64,
    /// Joint origin orientation error, degrees.
    link_deg: f64,
    /// First-order joint-rate tracking lag (time constant), s.
    lag_s: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotOptions {
    /// The chain's tip link.
    tip: Option<String>,
    /// The home configuration (one value per actuated joint).
    home: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    tip: Option<String>,
    home: Option<Vec<f64>>,
}

fn sidecar(urdf: &Path) -> Fallible<Sidecar> {
    let path = urdf.with_extension("vgrasp.json");
    match std::fs::read_to_string(&path) {
        Err(_) => Ok(Sidecar::default()),
        Ok(text) => serde_json::from_str(&text).map_err(|e| error(format!("robot: {}: {e}", path.display()))),
    }
}

fn check_joints(model: &RobotModel, q: &[f64], what: &str) -> Fallible<()> {
    if q.len() != model.dof() {
        return Err(error(format!("{what}: {} has {} joints, got {} values", model.name, model.dof(), q.len())));
    }
    for (i, x) in q.iter().enumerate() {
        let (lo, hi) = (model.lower_limits()[i], model.upper_limits()[i]);
        if *x < lo || *x > hi {
            return Err(error(format!(
                "{what}: joint {} ({}) = {x} is outside its limits [{lo}, {hi}]",
                i,
                model.joint_names()[i]
            )));
        }
    }
    Ok(())
}

fn load(session: &Session, path: &str, o: &RobotOptions) -> Fallible<ScriptArm> {
    let (path, o) = match &session.borrow().robot_override {
        Some(r) => {
            if o.tip.is_some() || o.home.is_some() {
                eprintln!("vgrasp: --robot {}: the script's tip/home options are ignored", r.path.display());
            }
            (r.path.clone(), RobotOptions { tip: r.tip.clone(), home: r.home.clone() })
        }
        None => (session.borrow().resolve_path(path), RobotOptions { tip: o.tip.clone(), home: o.home.clone() }),
    };
    let car = sidecar(&path)?;
    let tip = o.tip.or(car.tip).unwrap_or_default();
    let model = RobotModel::from_urdf_file(&path, &tip).map_err(|e| {
        if tip.is_empty() && matches!(e, vgrasp_engine::robot::RobotError::UnknownLink { .. }) {
            error(format!(
                "robot: no tip link given (pass #{{ tip: \"...\" }}, --tip LINK or a .vgrasp.json sidecar): {e}"
            ))
        } else {
            error(format!("robot: {e}"))
        }
    })?;
    if session.borrow().strict && !model.warnings().is_empty() {
        return Err(error(format!("robot: {} (--strict): {}", path.display(), model.warnings().join("; "))));
    }
    for w in model.warnings() {
        eprintln!("vgrasp: {}: {w}", path.display());
    }
    let home = match o.home.or(car.home) {
        Some(h) => h,
        // Mid-limits moved off singularities (RobotModel::default_home).
        None => model.default_home().map_err(engine_error("robot"))?,
    };
    check_joints(&model, &home, "robot home")?;
    let model = Arc::new(model);
    Ok(ScriptArm {
        q: home.clone(),
        home,
        truth: model.clone(),
        lag_s: 0.0,
        model,
        path,
        world_T_base: Isometry3::identity(),
        markers: None,
        tip_T_grip: Isometry3::identity(),
    })
}

fn joints_arg(arm: &ScriptArm, q: &Array, what: &str) -> Fallible<Vec<f64>> {
    let q = numbers(q, what)?;
    if q.len() != arm.model.dof() {
        return Err(error(format!(
            "{what}: {} has {} joints, got {} values",
            arm.model.name,
            arm.model.dof(),
            q.len()
        )));
    }
    Ok(q)
}

fn matrix_rows<R: nalgebra::Dim, C: nalgebra::Dim, S: nalgebra::RawStorage<f64, R, C>>(
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> Array {
    (0..m.nrows()).map(|i| Dynamic::from_array(float_array((0..m.ncols()).map(|j| m[(i, j)])))).collect()
}

fn positive(x: &Dynamic, what: &str) -> Fallible<f64> {
    let v = crate::convert::finite(x, what)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(error(format!("{what}: must be > 0, got {v}")))
    }
}

pub fn register(engine: &mut Engine, session: &Session) {
    engine
        .register_type_with_name::<Obstacle>("Obstacle")
        .register_fn("obstacle_box", |name: &str, size: Array, p: Pose| -> Fallible<Obstacle> {
            let v = crate::convert::vec3(&size, "obstacle_box size")?;
            if v.iter().any(|x| *x <= 0.0) {
                return Err(error(format!("obstacle_box '{name}': sizes must be > 0, got {v:?}")));
            }
            Ok(Obstacle::new(name, p.0, ObstacleShape::Box { size: v }))
        })
        .register_fn("obstacle_sphere", |name: &str, r: Dynamic, p: Pose| -> Fallible<Obstacle> {
            Ok(Obstacle::new(name, p.0, ObstacleShape::Sphere { radius: positive(&r, "obstacle_sphere radius")? }))
        })
        .register_fn("obstacle_cylinder", |name: &str, r: Dynamic, len: Dynamic, p: Pose| -> Fallible<Obstacle> {
            Ok(Obstacle::new(
                name,
                p.0,
                ObstacleShape::Cylinder {
                    radius: positive(&r, "obstacle_cylinder radius")?,
                    length: positive(&len, "obstacle_cylinder length")?,
                },
            ))
        })
        .register_get("name", |o: &mut Obstacle| o.name.clone())
        .register_get("pose", |o: &mut Obstacle| Pose(o.world_T_obstacle));

    let s = session.clone();
    engine.register_fn("with_errors", move |a: &mut ScriptArm, m: Map| -> Fallible<ScriptArm> {
        let e: ArmErrors = options(&m, "with_errors")?;
        if !(e.lag_s.is_finite() && e.lag_s >= 0.0) {
            return Err(error(format!("with_errors: lag_s {} must be finite and >= 0", e.lag_s)));
        }
        let k = KinematicError { joint_offset_deg: e.joint_offset_deg, link_mm: e.link_mm, link_deg: e.link_deg };
        let truth = a.model.with_kinematic_error(&k, &mut s.borrow_mut().rng).map_err(engine_error("with_errors"))?;
        Ok(ScriptArm { truth: Arc::new(truth), lag_s: e.lag_s, ..a.clone() })
    });
    let s = session.clone();
    engine
        .register_type_with_name::<ScriptArm>("Robot")
        .register_fn("robot", move |path: &str| -> Fallible<ScriptArm> { load(&s, path, &RobotOptions::default()) });
    let s = session.clone();
    engine.register_fn("robot", move |path: &str, m: Map| -> Fallible<ScriptArm> {
        load(&s, path, &options(&m, "robot")?)
    });
    engine
        .register_get("name", |a: &mut ScriptArm| a.model.name.clone())
        .register_get("dof", |a: &mut ScriptArm| a.model.dof() as i64)
        .register_get("tip", |a: &mut ScriptArm| a.model.tip_link().to_string())
        .register_get("joints", |a: &mut ScriptArm| float_array(a.q.iter().copied()))
        .register_fn("home", |a: &mut ScriptArm| float_array(a.home.iter().copied()))
        .register_fn("set_joints", |a: &mut ScriptArm, q: Array| -> Fallible<()> {
            let q = joints_arg(a, &q, "set_joints")?;
            check_joints(&a.model, &q, "set_joints")?;
            a.q = q;
            Ok(())
        })
        .register_fn("fk", |a: &mut ScriptArm, q: Array| -> Fallible<Array> {
            let q = joints_arg(a, &q, "fk")?;
            Ok(matrix_rows(&a.model.fk(&q).map_err(engine_error("fk"))?.to_homogeneous()))
        })
        .register_fn("jacobian", |a: &mut ScriptArm, q: Array| -> Fallible<Array> {
            let q = joints_arg(a, &q, "jacobian")?;
            Ok(matrix_rows(&a.model.jacobian(&q).map_err(engine_error("jacobian"))?))
        })
        .register_fn("limits", |a: &mut ScriptArm| {
            let mut m = Map::new();
            m.insert("lower".into(), Dynamic::from_array(float_array(a.model.lower_limits().iter().copied())));
            m.insert("upper".into(), Dynamic::from_array(float_array(a.model.upper_limits().iter().copied())));
            m.insert("velocity".into(), Dynamic::from_array(float_array(a.model.velocity_limits().iter().copied())));
            m
        })
        .register_fn("set_velocity_limits", |a: &mut ScriptArm, v: Array| -> Fallible<()> {
            let v = numbers(&v, "set_velocity_limits")?;
            Arc::make_mut(&mut a.model).set_velocity_limits(&v).map_err(engine_error("set_velocity_limits"))?;
            Arc::make_mut(&mut a.truth).set_velocity_limits(&v).map_err(engine_error("set_velocity_limits"))
        })
        .register_fn("set_position_limits", |a: &mut ScriptArm, lo: Array, hi: Array| -> Fallible<()> {
            let (lo, hi) = (numbers(&lo, "set_position_limits")?, numbers(&hi, "set_position_limits")?);
            Arc::make_mut(&mut a.model).set_position_limits(&lo, &hi).map_err(engine_error("set_position_limits"))?;
            Arc::make_mut(&mut a.truth).set_position_limits(&lo, &hi).map_err(engine_error("set_position_limits"))
        })
        .register_fn("placed", |a: &mut ScriptArm, p: Pose| ScriptArm { world_T_base: p.0, ..a.clone() })
        .register_get("base", |a: &mut ScriptArm| Pose(a.world_T_base))
        .register_fn("attach", |a: &mut ScriptArm, m: ScriptMarkers| {
            a.markers = Some(m);
            a.tip_T_grip = Isometry3::identity();
        })
        .register_fn("attach", |a: &mut ScriptArm, m: ScriptMarkers, tip_T_grip: Pose| {
            a.markers = Some(m);
            a.tip_T_grip = tip_T_grip.0;
        })
        .register_fn("tip_pose", |a: &mut ScriptArm| -> Fallible<Pose> {
            Ok(Pose(a.world_T_base * a.truth.fk(&a.q).map_err(engine_error("tip_pose"))?))
        })
        .register_fn("tip_pose", |a: &mut ScriptArm, q: Array| -> Fallible<Pose> {
            let q = joints_arg(a, &q, "tip_pose")?;
            Ok(Pose(a.world_T_base * a.truth.fk(&q).map_err(engine_error("tip_pose"))?))
        })
        .register_get("gripper_pose", |a: &mut ScriptArm| -> Fallible<Pose> { Ok(Pose(a.world_T_grip()?)) })
        .register_get("markers", |a: &mut ScriptArm| -> Fallible<ScriptMarkers> {
            a.markers.clone().ok_or_else(|| error("the arm has no markers: call arm.attach(markers) first"))
        })
        .register_fn("to_string", |a: &mut ScriptArm| {
            format!("robot({}, {} dof, tip {})", a.model.name, a.model.dof(), a.model.tip_link())
        })
        .register_fn("to_debug", |a: &mut ScriptArm| {
            format!("robot({}, {} dof, tip {})", a.model.name, a.model.dof(), a.model.tip_link())
        });
}
