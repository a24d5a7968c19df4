//! Projective grasp planning and transfer in scripts: `stereo_rig`, `object`,
//! `cube_points`, `plan_grasp`, `grasp.setpoint(...)`.
//!
//! ```rhai
//! let lab = stereo_rig(camera(#{ fx: 1200.0, fy: 1100.0 }).look_at([1.4, 0.3, 0.9], [0.6, 0.0, 0.1]),
//!                      camera(#{ fx: 900.0, fy: 950.0 }).look_at([1.3, -0.3, 1.0], [0.6, 0.0, 0.1]));
//! let part = object(cube_points(16, 0.2)).placed(pose([0.6, 0.0, 0.1]));
//! let h = 0.04;
//! let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h]]);
//! let grasp = plan_grasp(lab, part, grip, pose([0.6, 0.0, 0.26]));
//! let cam = camera(#{ fx: 1500.0, fy: 1000.0 }).look_at([0.2, 1.1, 0.8], [0.55, 0.05, 0.1]);
//! let moved = part.placed(pose([0.55, 0.08, 0.1], rpy(0, 0, 0.5)));
//! let target = grasp.setpoint(cam, moved, #{ lab_camera: "left" });
//! assert(target.pixels.len() == 6);
//! ```

use crate::camera::ScriptCamera;
use crate::convert::{de_opt_count, engine_error, error, float_array, options, points3, Fallible};
use crate::geometry::Pose;
use crate::servo::ScriptMarkers;
use crate::Session;
use nalgebra::{Isometry3, Point3};
use rand::Rng;
use rhai::{Array, Dynamic, Engine, Map};
use serde::Deserialize;
use vgrasp_engine::collision::Obstacle;
use vgrasp_engine::grasp::{self, Estimator, GraspPlan, LabCamera, RuntimeView};
use vgrasp_engine::projective::StereoPoints;
use vgrasp_engine::sim::{Sensor, Setpoint};

/// Two cameras (script type `Rig`).
#[derive(Debug, Clone, Copy)]
pub struct Rig {
    pub left: ScriptCamera,
    pub right: ScriptCamera,
}

impl Rig {
    pub fn sensors(&self) -> [Sensor; 2] {
        [self.left.sensor(), self.right.sensor()]
    }
}

/// An object: points in its own frame, and where it is (script type `Object`).
#[derive(Debug, Clone)]
pub struct Object {
    pub points: Vec<Point3<f64>>,
    pub world_T_obj: Isometry3<f64>,
}

impl Object {
    fn world_points(&self) -> Vec<Point3<f64>> {
        self.points.iter().map(|p| self.world_T_obj * p).collect()
    }
}

/// A planned grasp (script type `Grasp`): the lab rig's images only, plus
/// the truth kept aside for evaluation (the `position_error_mm` of a run).
#[derive(Debug, Clone)]
pub struct Grasp {
    pub plan: GraspPlan,
    truth_world_T_obj_lab: Isometry3<f64>,
    truth_world_T_grip_lab: Isometry3<f64>,
}

/// A set-point in both cameras of a rig (script type `StereoSetpoint`).
#[derive(Debug, Clone)]
pub struct StereoSetpoint {
    pub left: Setpoint,
    pub right: Setpoint,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanOptions {
    /// Learning frames (lab images averaged), default 1.
    #[serde(default, deserialize_with = "de_opt_count")]
    frames: Option<usize>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SetpointOptions {
    /// Runtime frames averaged, default 1.
    #[serde(default, deserialize_with = "de_opt_count")]
    frames: Option<usize>,
    /// "ml" (default: bundle adjustment over both setups), "h_refined",
    /// "linear", or "resection" (one camera only).
    estimator: Option<Estimator>,
    /// One runtime camera: which lab camera it is combined with,
    /// "left" (default) or "right".
    lab_camera: Option<LabCamera>,
}

fn plan_grasp(
    session: &Session,
    lab: &Rig,
    part: &Object,
    grip: &ScriptMarkers,
    grasp_pose: &Pose,
    o: &PlanOptions,
) -> Fallible<Grasp> {
    let sensors = lab.sensors();
    let gripper_world: Vec<Point3<f64>> = grip.truth.points().iter().map(|p| grasp_pose.0 * p).collect();
    let plan = {
        let mut state = session.borrow_mut();
        grasp::plan(
            [&sensors[0], &sensors[1]],
            &part.world_points(),
            &gripper_world,
            o.frames.unwrap_or(1),
            &mut state.rng,
        )
        .map_err(engine_error("plan_grasp"))?
    };
    Ok(Grasp { plan, truth_world_T_obj_lab: part.world_T_obj, truth_world_T_grip_lab: grasp_pose.0 })
}

fn estimator(o: &SetpointOptions) -> Fallible<Estimator> {
    Ok(o.estimator.unwrap_or(Estimator::Ml))
}

fn goal(g: &Grasp, part: &Object) -> Isometry3<f64> {
    grasp::true_goal(&g.truth_world_T_obj_lab, &g.truth_world_T_grip_lab, &part.world_T_obj)
}

fn setpoint_single(
    session: &Session,
    g: &Grasp,
    cam: &ScriptCamera,
    part: &Object,
    o: &SetpointOptions,
) -> Fallible<Setpoint> {
    let lab = o.lab_camera.unwrap_or(LabCamera::Left);
    let sensor = cam.sensor();
    let pixels = {
        let mut state = session.borrow_mut();
        grasp::observe(&sensor, "runtime", "object", &part.world_points(), o.frames.unwrap_or(1), &mut state.rng)
            .map_err(engine_error("setpoint"))?
    };
    let sp =
        grasp::transfer(&g.plan, &RuntimeView::Single { pixels, lab, frames: o.frames.unwrap_or(1) }, estimator(o)?)
            .map_err(engine_error("setpoint"))?;
    checked(cam, sp.into_iter().next().unwrap_or_default(), goal(g, part), "runtime")
}

fn setpoint_rig(
    session: &Session,
    g: &Grasp,
    rig: &Rig,
    part: &Object,
    o: &SetpointOptions,
) -> Fallible<StereoSetpoint> {
    if o.lab_camera.is_some() {
        return Err(error("setpoint: lab_camera applies to one runtime camera, not to a rig"));
    }
    let [l, r] = rig.sensors();
    let world = part.world_points();
    let frames = o.frames.unwrap_or(1);
    let view = {
        let mut state = session.borrow_mut();
        StereoPoints {
            left: grasp::observe(&l, "runtime left", "object", &world, frames, &mut state.rng)
                .map_err(engine_error("setpoint"))?,
            right: grasp::observe(&r, "runtime right", "object", &world, frames, &mut state.rng)
                .map_err(engine_error("setpoint"))?,
        }
    };
    let mut sp = grasp::transfer(&g.plan, &RuntimeView::Stereo { pixels: view, frames }, estimator(o)?)
        .map_err(engine_error("setpoint"))?;
    let right = sp.pop().unwrap_or_default();
    let left = sp.pop().unwrap_or_default();
    let goal = goal(g, part);
    Ok(StereoSetpoint {
        left: checked(&rig.left, left, goal, "runtime left")?,
        right: checked(&rig.right, right, goal, "runtime right")?,
    })
}

/// A transferred set-point must lie in the image to be reachable.
fn checked(
    cam: &ScriptCamera,
    pixels: Vec<nalgebra::Vector2<f64>>,
    goal: Isometry3<f64>,
    name: &str,
) -> Fallible<Setpoint> {
    let k = &cam.camera.intrinsics;
    if let Some((i, p)) = pixels.iter().enumerate().find(|(_, p)| !k.contains(p)) {
        return Err(error(format!(
            "setpoint: transferred gripper point {i} at ({:.1}, {:.1}) px is outside the {name} camera's image",
            p.x, p.y
        )));
    }
    Ok(Setpoint { pixels, world_T_goal: Some(goal) })
}

pub fn register(engine: &mut Engine, session: &Session) {
    engine
        .register_type_with_name::<Rig>("Rig")
        .register_type_with_name::<Object>("Object")
        .register_type_with_name::<Grasp>("Grasp")
        .register_type_with_name::<StereoSetpoint>("StereoSetpoint")
        .register_fn("stereo_rig", |l: ScriptCamera, r: ScriptCamera| Rig { left: l, right: r })
        .register_get("left", |r: &mut Rig| r.left)
        .register_get("right", |r: &mut Rig| r.right)
        .register_fn("object", |a: Array| -> Fallible<Object> {
            let points = points3(&a, "object")?;
            if points.is_empty() {
                return Err(error("object: no points"));
            }
            Ok(Object { points, world_T_obj: Isometry3::identity() })
        })
        .register_fn("placed", |o: &mut Object, p: Pose| Object { points: o.points.clone(), world_T_obj: p.0 })
        .register_get("pose", |o: &mut Object| Pose(o.world_T_obj))
        .register_get("points", |o: &mut Object| {
            o.world_points().iter().map(|p| Dynamic::from_array(float_array([p.x, p.y, p.z]))).collect::<Array>()
        })
        .register_get("frames", |g: &mut Grasp| g.plan.frames as i64)
        .register_fn("as_obstacle", |o: &mut Object, name: &str, padding: Dynamic| -> Fallible<Obstacle> {
            let pad = crate::convert::finite(&padding, "as_obstacle")?;
            Obstacle::bounding_box(name, &o.world_T_obj, &o.points, pad).map_err(engine_error("as_obstacle"))
        })
        .register_get("left", |s: &mut StereoSetpoint| s.left.clone())
        .register_get("right", |s: &mut StereoSetpoint| s.right.clone());

    let s = session.clone();
    engine.register_fn("cube_points", move |n: i64, size: Dynamic| -> Fallible<Array> {
        let size = crate::convert::finite(&size, "cube_points")?;
        if !(1..=100_000).contains(&n) || size <= 0.0 {
            return Err(error(format!("cube_points: need 1..100000 points and a positive size, got {n} and {size}")));
        }
        let mut state = s.borrow_mut();
        let h = size / 2.0;
        Ok((0..n)
            .map(|_| {
                let mut c = || state.rng.random_range(-h..h);
                Dynamic::from_array(float_array([c(), c(), c()]))
            })
            .collect())
    });
    let s = session.clone();
    engine.register_fn("plan_grasp", move |lab: Rig, part: Object, grip: ScriptMarkers, at: Pose| {
        plan_grasp(&s, &lab, &part, &grip, &at, &PlanOptions::default())
    });
    let s = session.clone();
    engine.register_fn(
        "plan_grasp",
        move |lab: Rig, part: Object, grip: ScriptMarkers, at: Pose, m: Map| -> Fallible<Grasp> {
            plan_grasp(&s, &lab, &part, &grip, &at, &options(&m, "plan_grasp")?)
        },
    );
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, c: ScriptCamera, part: Object| {
        setpoint_single(&s, g, &c, &part, &SetpointOptions::default())
    });
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, c: ScriptCamera, part: Object, m: Map| -> Fallible<Setpoint> {
        setpoint_single(&s, g, &c, &part, &options(&m, "setpoint")?)
    });
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, r: Rig, part: Object| {
        setpoint_rig(&s, g, &r, &part, &SetpointOptions::default())
    });
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, r: Rig, part: Object, m: Map| -> Fallible<StereoSetpoint> {
        setpoint_rig(&s, g, &r, &part, &options(&m, "setpoint")?)
    });
}
