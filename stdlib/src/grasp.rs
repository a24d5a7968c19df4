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
use vgrasp_engine::random::Purpose;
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

/// An object (script type `Object`): feature points in its own frame, where
/// it is, and how a parallel-jaw gripper holds it: the handle frame (where
/// the jaw frame should meet it, `y` across the jaws) and its width there.
#[derive(Debug, Clone)]
pub struct Object {
    pub name: String,
    pub points: Vec<Point3<f64>>,
    pub world_T_obj: Isometry3<f64>,
    pub obj_T_handle: Isometry3<f64>,
    /// Width across the jaws at the handle, m (0: thin).
    pub width: f64,
}

impl Object {
    pub fn world_points(&self) -> Vec<Point3<f64>> {
        self.points.iter().map(|p| self.world_T_obj * p).collect()
    }

    pub fn world_T_handle(&self) -> Isometry3<f64> {
        self.world_T_obj * self.obj_T_handle
    }

    /// Its shape for lines of sight: the box around its points.
    pub fn obstacle(&self) -> Fallible<Obstacle> {
        Obstacle::bounding_box(self.name.clone(), &self.world_T_obj, &self.points, 0.0).map_err(engine_error("object"))
    }
}

/// A grasp plan on disk (`grasp.save(path)`, `load_grasp(path)`): what the
/// runtime needs, the lab rig's images, and, for simulated scenes only, the
/// truth behind them (used for the runs' error metrics, never by the
/// controller).
#[derive(Debug, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    format: String,
    version: u32,
    frames: usize,
    /// Markers per phase.
    markers: usize,
    /// The pre-grasp's offset in the gripper frame (m), when planned.
    approach: Option<[f64; 3]>,
    lab: LabImages,
    evaluation: Option<Evaluation>,
}

const PLAN_FORMAT: &str = "vgrasp grasp plan";

#[derive(Debug, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LabImages {
    object: StereoPixels,
    gripper: StereoPixels,
}

#[derive(Debug, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StereoPixels {
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
}

#[derive(Debug, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Evaluation {
    world_T_obj_lab: PoseJson,
    world_T_grip_lab: PoseJson,
}

#[derive(Debug, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseJson {
    position: [f64; 3],
    quaternion: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseJson {
    fn from(p: &Isometry3<f64>) -> Self {
        let (t, q) = (p.translation.vector, p.rotation.coords);
        PoseJson { position: [t.x, t.y, t.z], quaternion: [q.x, q.y, q.z, q.w] }
    }
}

impl PoseJson {
    fn pose(&self) -> Option<Isometry3<f64>> {
        let [x, y, z, w] = self.quaternion;
        let q = nalgebra::Quaternion::new(w, x, y, z);
        let n = q.norm();
        if !(n.is_finite() && (n - 1.0).abs() < 1e-6 && self.position.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(Isometry3::from_parts(self.position.into(), nalgebra::UnitQuaternion::from_quaternion(q)))
    }
}

fn to_pixels(p: &StereoPoints) -> StereoPixels {
    let px = |v: &[nalgebra::Vector2<f64>]| v.iter().map(|p| [p.x, p.y]).collect();
    StereoPixels { left: px(&p.left), right: px(&p.right) }
}

fn from_pixels(p: &StereoPixels, what: &str) -> Result<StereoPoints, String> {
    if p.left.len() != p.right.len() {
        return Err(format!("{what}: {} left and {} right points", p.left.len(), p.right.len()));
    }
    if p.left.iter().chain(&p.right).flatten().any(|v| !v.is_finite()) {
        return Err(format!("{what}: a pixel is not finite"));
    }
    let px = |v: &[[f64; 2]]| v.iter().map(|[u, w]| nalgebra::Vector2::new(*u, *w)).collect();
    Ok(StereoPoints { left: px(&p.left), right: px(&p.right) })
}

fn save_plan(g: &Grasp) -> String {
    let file = PlanFile {
        format: PLAN_FORMAT.into(),
        version: 1,
        frames: g.plan.frames,
        markers: g.markers,
        approach: g.approach.map(|p| p.translation.vector.into()),
        lab: LabImages { object: to_pixels(&g.plan.object), gripper: to_pixels(&g.plan.gripper) },
        evaluation: Some(Evaluation {
            world_T_obj_lab: (&g.truth_world_T_obj_lab).into(),
            world_T_grip_lab: (&g.truth_world_T_grip_lab).into(),
        }),
    };
    serde_json::to_string_pretty(&file).unwrap_or_default() + "\n"
}

fn load_plan(text: &str) -> Result<Grasp, String> {
    let f: PlanFile = serde_json::from_str(text).map_err(|e| e.to_string())?;
    if f.format != PLAN_FORMAT || f.version != 1 {
        return Err(format!("not a version-1 \"{PLAN_FORMAT}\" file (format \"{}\", version {})", f.format, f.version));
    }
    let object = from_pixels(&f.lab.object, "lab.object")?;
    let gripper = from_pixels(&f.lab.gripper, "lab.gripper")?;
    let phases = 1 + usize::from(f.approach.is_some());
    if f.markers < 3 || gripper.len() != f.markers * phases {
        return Err(format!(
            "lab.gripper has {} points; {} markers over {phases} phase(s) need {}",
            gripper.len(),
            f.markers,
            f.markers * phases
        ));
    }
    if f.frames == 0 || f.frames > grasp::MAX_FRAMES {
        return Err(format!("frames {} must be 1 to {}", f.frames, grasp::MAX_FRAMES));
    }
    let approach = match f.approach {
        Some(t) if t.iter().all(|v| v.is_finite()) => Some(Isometry3::translation(t[0], t[1], t[2])),
        Some(_) => return Err("approach is not finite".into()),
        None => None,
    };
    let (obj, grip) = match &f.evaluation {
        Some(e) => (
            e.world_T_obj_lab.pose().ok_or("evaluation.world_T_obj_lab is not a pose")?,
            e.world_T_grip_lab.pose().ok_or("evaluation.world_T_grip_lab is not a pose")?,
        ),
        None => (Isometry3::identity(), Isometry3::identity()),
    };
    Ok(Grasp {
        plan: GraspPlan { object, gripper, frames: f.frames },
        markers: f.markers,
        approach,
        truth_world_T_obj_lab: obj,
        truth_world_T_grip_lab: grip,
    })
}

/// `object(points, #{ name, width, handle })`.
fn object_with(points: &Array, m: &Map) -> Fallible<Object> {
    let points = points3(points, "object")?;
    if points.is_empty() {
        return Err(error("object: no points"));
    }
    let mut o = Object {
        name: "object".into(),
        points,
        world_T_obj: Isometry3::identity(),
        obj_T_handle: Isometry3::identity(),
        width: 0.0,
    };
    for (key, value) in m {
        match key.as_str() {
            "name" => {
                o.name = value
                    .clone()
                    .into_string()
                    .map_err(|t| error(format!("object: `name`: expected a string, got {t}")))?
            }
            "width" => {
                o.width = crate::convert::finite(value, "object: `width`")?;
                if o.width < 0.0 {
                    return Err(error(format!("object: `width` must be >= 0, got {}", o.width)));
                }
            }
            "handle" => {
                o.obj_T_handle = value
                    .clone()
                    .try_cast::<Pose>()
                    .ok_or_else(|| error(format!("object: `handle`: expected a pose, got {}", value.type_name())))?
                    .0
            }
            other => return Err(crate::convert::unknown_key("object", other, &["name", "width", "handle"])),
        }
    }
    Ok(o)
}

fn object_string(o: &Object) -> String {
    let t = o.world_T_obj.translation.vector;
    format!(
        "object '{}' ({} points, {:.1} mm wide at the handle) at ({:.4}, {:.4}, {:.4}) m",
        o.name,
        o.points.len(),
        o.width * 1e3,
        t.x,
        t.y,
        t.z
    )
}

/// A planned grasp (script type `Grasp`): the lab rig's images only, plus
/// the truth kept aside for evaluation (the `position_error_mm` of a run).
///
/// With an approach, the lab also saw the gripper at the pre-grasp pose
/// (backed off along its approach axis): the plan's gripper points are the
/// markers at the grasp, then the markers at the pre-grasp, and one transfer
/// carries both into the runtime images.
#[derive(Debug, Clone)]
pub struct Grasp {
    pub plan: GraspPlan,
    /// Markers per phase.
    markers: usize,
    /// `grip_T_pregrasp`, when an approach was planned.
    approach: Option<Isometry3<f64>>,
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
    /// Also plan a pre-grasp this far back (m) along the approach axis.
    approach: Option<f64>,
    /// The approach axis in the gripper (marker) frame; default `[0, 0, 1]`.
    approach_axis: Option<[f64; 3]>,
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
    let mut gripper_world: Vec<Point3<f64>> = grip.truth.points().iter().map(|p| grasp_pose.0 * p).collect();
    let approach = match o.approach {
        None => None,
        Some(d) if d.is_finite() && d > 0.0 => {
            let axis = nalgebra::Vector3::from(o.approach_axis.unwrap_or([0.0, 0.0, 1.0]));
            let axis = nalgebra::Unit::try_new(axis, 1e-9)
                .ok_or_else(|| error("plan_grasp: approach_axis must not be zero"))?;
            let grip_T_pre = Isometry3::translation(-d * axis.x, -d * axis.y, -d * axis.z);
            let world_T_pre = grasp_pose.0 * grip_T_pre;
            gripper_world.extend(grip.truth.points().iter().map(|p| world_T_pre * p));
            Some(grip_T_pre)
        }
        Some(d) => return Err(error(format!("plan_grasp: approach must be a distance > 0 (m), got {d}"))),
    };
    let mut rng = session.borrow_mut().streams.next(Purpose::LabNoise);
    let plan =
        grasp::plan([&sensors[0], &sensors[1]], &part.world_points(), &gripper_world, o.frames.unwrap_or(1), &mut rng)
            .map_err(engine_error("plan_grasp"))?;
    Ok(Grasp {
        plan,
        markers: grip.truth.len(),
        approach,
        truth_world_T_obj_lab: part.world_T_obj,
        truth_world_T_grip_lab: grasp_pose.0,
    })
}

fn estimator(o: &SetpointOptions) -> Fallible<Estimator> {
    Ok(o.estimator.unwrap_or(Estimator::Ml))
}

fn goal(g: &Grasp, part: &Object) -> Isometry3<f64> {
    grasp::true_goal(&g.truth_world_T_obj_lab, &g.truth_world_T_grip_lab, &part.world_T_obj)
}

/// The phases a plan's transferred gripper points hold: the grasp, then the
/// pre-grasp if planned, each with its true goal (for metrics).
fn phases(g: &Grasp, part: &Object) -> Vec<(&'static str, Isometry3<f64>)> {
    let at = goal(g, part);
    let mut out = vec![("grasp", at)];
    if let Some(grip_T_pre) = g.approach {
        out.push(("approach", at * grip_T_pre));
    }
    out
}

/// Splits one camera's transferred pixels into the phases' set-points.
fn split(
    g: &Grasp,
    cam: &ScriptCamera,
    part: &Object,
    pixels: Vec<nalgebra::Vector2<f64>>,
    name: &str,
) -> Fallible<Vec<(&'static str, Setpoint)>> {
    phases(g, part)
        .into_iter()
        .zip(pixels.chunks(g.markers))
        .map(|((phase, goal), px)| Ok((phase, checked(cam, px.to_vec(), goal, &format!("{name} ({phase})"))?)))
        .collect()
}

fn setpoint_single(
    session: &Session,
    g: &Grasp,
    cam: &ScriptCamera,
    part: &Object,
    o: &SetpointOptions,
) -> Fallible<Vec<(&'static str, Setpoint)>> {
    let lab = o.lab_camera.unwrap_or(LabCamera::Left);
    let sensor = cam.sensor();
    let mut rng = session.borrow_mut().streams.next(Purpose::SetpointNoise);
    let pixels = grasp::observe(&sensor, "runtime", "object", &part.world_points(), o.frames.unwrap_or(1), &mut rng)
        .map_err(engine_error("setpoint"))?;
    let sp =
        grasp::transfer(&g.plan, &RuntimeView::Single { pixels, lab, frames: o.frames.unwrap_or(1) }, estimator(o)?)
            .map_err(engine_error("setpoint"))?;
    split(g, cam, part, sp.into_iter().next().unwrap_or_default(), "runtime")
}

fn setpoint_rig(
    session: &Session,
    g: &Grasp,
    rig: &Rig,
    part: &Object,
    o: &SetpointOptions,
) -> Fallible<Vec<(&'static str, StereoSetpoint)>> {
    if o.lab_camera.is_some() {
        return Err(error("setpoint: lab_camera applies to one runtime camera, not to a rig"));
    }
    let [l, r] = rig.sensors();
    let world = part.world_points();
    let frames = o.frames.unwrap_or(1);
    let view = {
        let mut rng = session.borrow_mut().streams.next(Purpose::SetpointNoise);
        StereoPoints {
            left: grasp::observe(&l, "runtime left", "object", &world, frames, &mut rng)
                .map_err(engine_error("setpoint"))?,
            right: grasp::observe(&r, "runtime right", "object", &world, frames, &mut rng)
                .map_err(engine_error("setpoint"))?,
        }
    };
    let mut sp = grasp::transfer(&g.plan, &RuntimeView::Stereo { pixels: view, frames }, estimator(o)?)
        .map_err(engine_error("setpoint"))?;
    let right = split(g, &rig.right, part, sp.pop().unwrap_or_default(), "runtime right")?;
    let left = split(g, &rig.left, part, sp.pop().unwrap_or_default(), "runtime left")?;
    Ok(left.into_iter().zip(right).map(|((phase, left), (_, right))| (phase, StereoSetpoint { left, right })).collect())
}

/// The grasp phase alone (`grasp.setpoint(...)`).
fn first<T>(phases: Vec<(&'static str, T)>) -> Fallible<T> {
    phases.into_iter().next().map(|(_, s)| s).ok_or_else(|| error("setpoint: the plan has no gripper points"))
}

/// Every phase, by name (`grasp.setpoints(...)`): `#{ grasp, approach }`.
fn by_phase<T: Clone + Send + Sync + 'static>(phases: Vec<(&'static str, T)>) -> Map {
    phases.into_iter().map(|(phase, s)| (phase.into(), Dynamic::from(s))).collect()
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
        .register_fn("object", |a: Array| object_with(&a, &Map::new()))
        .register_fn("object", |a: Array, m: Map| object_with(&a, &m))
        .register_fn("placed", |o: &mut Object, p: Pose| Object { world_T_obj: p.0, ..o.clone() })
        .register_get("pose", |o: &mut Object| Pose(o.world_T_obj))
        .register_get("name", |o: &mut Object| o.name.clone())
        .register_get("width", |o: &mut Object| o.width)
        .register_get("handle", |o: &mut Object| Pose(o.world_T_handle()))
        .register_fn("to_string", |o: &mut Object| object_string(o))
        .register_fn("to_debug", |o: &mut Object| object_string(o))
        .register_get("points", |o: &mut Object| {
            o.world_points().iter().map(|p| Dynamic::from_array(float_array([p.x, p.y, p.z]))).collect::<Array>()
        })
        .register_get("frames", |g: &mut Grasp| g.plan.frames as i64)
        .register_fn("as_obstacle", |o: &mut Object, name: &str, padding: Dynamic| -> Fallible<Obstacle> {
            let pad = crate::convert::finite(&padding, "as_obstacle")?;
            Obstacle::bounding_box(name, &o.world_T_obj, &o.points, pad).map_err(engine_error("as_obstacle"))
        })
        .register_fn("stereo_setpoint", |left: Setpoint, right: Setpoint| StereoSetpoint { left, right })
        .register_get("left", |s: &mut StereoSetpoint| s.left.clone())
        .register_get("right", |s: &mut StereoSetpoint| s.right.clone());

    let s = session.clone();
    engine.register_fn("save", move |g: &mut Grasp, path: &str| -> Fallible<()> {
        let file = s.borrow().output_path(path);
        crate::atomic::write(&file, save_plan(g).as_bytes())
            .map_err(|e| error(format!("save: cannot write {}: {e}", file.display())))
    });
    let s = session.clone();
    engine.register_fn("load_grasp", move |path: &str| -> Fallible<Grasp> {
        let file = s.borrow().find_input(path, "load_grasp").map_err(error)?;
        let text = std::fs::read_to_string(&file)
            .map_err(|e| error(format!("load_grasp: cannot read {}: {e}", file.display())))?;
        load_plan(&text).map_err(|e| error(format!("load_grasp: {}: {e}", file.display())))
    });
    let s = session.clone();
    engine.register_fn("cube_points", move |n: i64, size: Dynamic| -> Fallible<Array> {
        let size = crate::convert::finite(&size, "cube_points")?;
        if !(1..=100_000).contains(&n) || size <= 0.0 {
            return Err(error(format!("cube_points: need 1..100000 points and a positive size, got {n} and {size}")));
        }
        let mut rng = s.borrow_mut().streams.next(Purpose::ObjectPoints);
        let h = size / 2.0;
        Ok((0..n)
            .map(|_| {
                let mut c = || rng.random_range(-h..h);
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
        first(setpoint_single(&s, g, &c, &part, &SetpointOptions::default())?)
    });
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, c: ScriptCamera, part: Object, m: Map| -> Fallible<Setpoint> {
        first(setpoint_single(&s, g, &c, &part, &options(&m, "setpoint")?)?)
    });
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, r: Rig, part: Object| {
        first(setpoint_rig(&s, g, &r, &part, &SetpointOptions::default())?)
    });
    let s = session.clone();
    engine.register_fn("setpoint", move |g: &mut Grasp, r: Rig, part: Object, m: Map| -> Fallible<StereoSetpoint> {
        first(setpoint_rig(&s, g, &r, &part, &options(&m, "setpoint")?)?)
    });
    let s = session.clone();
    engine.register_fn("setpoints", move |g: &mut Grasp, c: ScriptCamera, part: Object| -> Fallible<Map> {
        Ok(by_phase(setpoint_single(&s, g, &c, &part, &SetpointOptions::default())?))
    });
    let s = session.clone();
    engine.register_fn("setpoints", move |g: &mut Grasp, c: ScriptCamera, part: Object, m: Map| -> Fallible<Map> {
        Ok(by_phase(setpoint_single(&s, g, &c, &part, &options(&m, "setpoints")?)?))
    });
    let s = session.clone();
    engine.register_fn("setpoints", move |g: &mut Grasp, r: Rig, part: Object| -> Fallible<Map> {
        Ok(by_phase(setpoint_rig(&s, g, &r, &part, &SetpointOptions::default())?))
    });
    let s = session.clone();
    engine.register_fn("setpoints", move |g: &mut Grasp, r: Rig, part: Object, m: Map| -> Fallible<Map> {
        Ok(by_phase(setpoint_rig(&s, g, &r, &part, &options(&m, "setpoints")?)?))
    });
}
