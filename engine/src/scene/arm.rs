//! An arm of the cell: its URDF (what the controller is given), its true
//! kinematics, where it stands, its joint state, the markers and the
//! parallel-jaw gripper on its tip, and the object it holds; servo legs,
//! open-loop moves, grasping and releasing.
//!
//! A URDF may come with a sidecar `NAME.vgrasp.json` beside it,
//! `{"tip": "tool0", "home": [...], "gripper": {...}}`, so that swapping
//! the robot needs nothing else ([`Arm::from_urdf`]).

use super::{Carrier, Cell, CellCamera, MarkerModel, Object, RunContext, Scene, SceneError};
use crate::collision::{Attachment, ConvexShape, Obstacle};
use crate::gripper::{Catch, ParallelJaw};
use crate::markers::Markers;
use crate::robot::{RobotError, RobotModel};
use crate::sim::{self, ArmSetup, Body, MoveFrame, MoveSettings, MoveTarget, ServoRun, ServoSettings, Setpoint};
use crate::world::{Sensor, World, WorldArm};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use serde::Deserialize;
use std::path::Path;
use std::sync::Arc;

/// How far (m) the gripper's solids and a held object may press into a
/// surface before it is a collision: a part lifted from the table it rests
/// on starts touching it.
pub const TOUCH: f64 = 2e-3;

/// An arm in a cell.
#[derive(Debug, Clone)]
pub struct Arm {
    /// The nominal model: what the controller is given.
    pub model: Arc<RobotModel>,
    /// The true kinematics the world moves (the nominal one unless a
    /// scenario changed it).
    pub truth: Arc<RobotModel>,
    /// First-order lag of the joint rates, s (0: none).
    pub lag_s: f64,
    /// The joint positions now.
    pub q: Vec<f64>,
    /// The home joint positions (rad or m), within the limits.
    pub home: Vec<f64>,
    /// Where the robot's base stands in the world.
    pub world_T_base: Isometry3<f64>,
    /// The markers on the tip, nominal and true; `None`: none attached (a
    /// servo run then errors with [`SceneError::NoMarkers`]).
    pub markers: Option<MarkerModel>,
    /// The markers' frame on the tip: the truth.
    pub tip_T_grip: Isometry3<f64>,
    /// The markers' frame on the tip as the controller is told it (its
    /// hand-tool calibration), when it is not `tip_T_grip`: a mount error
    /// ([`Arm::with_mount_error`]).
    pub told_tip_T_grip: Option<Isometry3<f64>>,
    /// The parallel-jaw gripper on the tip (the sidecar's, else the default).
    pub gripper: ParallelJaw,
    /// The object between the closed jaws, if any.
    pub held: Option<Held>,
}

/// An object the gripper holds, rigidly, at `grip_T_obj`.
#[derive(Debug, Clone)]
pub struct Held {
    /// The object as it was when caught ([`Arm::held_object`] gives it where
    /// it is now).
    pub object: Object,
    /// The object's frame in the gripper (marker) frame, fixed while held.
    pub grip_T_obj: Isometry3<f64>,
}

/// The sidecar `NAME.vgrasp.json` of a URDF.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    tip: Option<String>,
    home: Option<Vec<f64>>,
    /// The parallel-jaw gripper on the tip ([`ParallelJaw`]).
    gripper: Option<ParallelJaw>,
}

/// What an open-loop move asks for.
#[derive(Debug, Clone)]
pub enum MoveRequest {
    /// The gripper moved by a delta, in the frame of [`MoveSettings::frame`].
    By(Isometry3<f64>),
    /// The joints driven to these positions.
    Joints(Vec<f64>),
}

/// What `close_gripper` found: which object it tried and how the jaws met it.
#[derive(Debug, Clone)]
pub struct Grasped {
    /// Index of the object tried (the caught one, else the nearest).
    pub index: usize,
    /// How the jaws met that object (whether it is now held, and how far
    /// off).
    pub catch: Catch,
}

impl Arm {
    /// An arm of `model` at `home` (checked against the joint limits), its
    /// base at the world origin, no markers, the default gripper; the world
    /// moves the nominal kinematics.
    pub fn new(model: Arc<RobotModel>, home: Vec<f64>) -> Result<Self, SceneError> {
        check_joints(&model, &home)?;
        Ok(Arm {
            truth: model.clone(),
            model,
            lag_s: 0.0,
            q: home.clone(),
            home,
            world_T_base: Isometry3::identity(),
            markers: None,
            tip_T_grip: Isometry3::identity(),
            told_tip_T_grip: None,
            gripper: ParallelJaw::default(),
            held: None,
        })
    }

    /// The arm of a URDF file: its tip link `tip` (else the sidecar's), its
    /// home `home` (else the sidecar's, else [`RobotModel::default_home`]),
    /// the sidecar's gripper. The model's warnings are in
    /// `arm.model.warnings()`.
    pub fn from_urdf(path: &Path, tip: Option<&str>, home: Option<Vec<f64>>) -> Result<Self, SceneError> {
        let car_path = path.with_extension("vgrasp.json");
        let car: Sidecar = match std::fs::read_to_string(&car_path) {
            Err(_) => Sidecar::default(),
            Ok(text) => {
                serde_json::from_str(&text).map_err(|e| SceneError::Sidecar(format!("{}: {e}", car_path.display())))?
            }
        };
        let tip = tip.map(str::to_string).or(car.tip).unwrap_or_default();
        let model = RobotModel::from_urdf_file(path, &tip).map_err(|e| match e {
            RobotError::UnknownLink { .. } if tip.is_empty() => SceneError::NoTip(e),
            e => SceneError::Robot(e),
        })?;
        let home = match home.or(car.home) {
            Some(h) => h,
            // Mid-limits moved off singularities.
            None => model.default_home()?,
        };
        let gripper = car.gripper.unwrap_or_default();
        gripper.validate().map_err(|e| SceneError::Sidecar(format!("{}: {e}", car_path.display())))?;
        Ok(Arm { gripper, ..Arm::new(Arc::new(model), home)? })
    }

    /// The tip's true pose in the world.
    pub fn world_T_tip(&self) -> Result<Isometry3<f64>, SceneError> {
        Ok(self.world_T_base * self.truth.fk(&self.q)?)
    }

    /// The gripper's (marker frame's) true pose in the world.
    pub fn world_T_grip(&self) -> Result<Isometry3<f64>, SceneError> {
        Ok(self.world_T_tip()? * self.tip_T_grip)
    }

    /// The markers' frame on the tip as the controller is told it.
    pub fn told_mount(&self) -> Isometry3<f64> {
        self.told_tip_T_grip.unwrap_or(self.tip_T_grip)
    }

    /// The same arm with its markers truly mounted `mm` millimetres and
    /// `deg` degrees off what the controller is told (the told mount stays;
    /// the true one moves by a translation of length `mm` along a uniform
    /// random direction and a rotation of `deg` about a uniform random
    /// axis, drawn from `rng`). Errors unless both are finite and >= 0.
    pub fn with_mount_error<R: Rng + ?Sized>(&self, mm: f64, deg: f64, rng: &mut R) -> Result<Self, SceneError> {
        for (name, value) in [("mount_mm", mm), ("mount_deg", deg)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SceneError::InvalidError { name, value });
            }
        }
        let mut unit = || loop {
            let v = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            if (1e-3..=1.0).contains(&v.norm()) {
                break Unit::new_normalize(v);
            }
        };
        let (along, about) = (unit(), unit());
        let off = Isometry3::from_parts(
            Translation3::from(along.into_inner() * mm * 1e-3),
            UnitQuaternion::from_axis_angle(&about, deg.to_radians()),
        );
        let told = self.told_mount();
        Ok(Arm { told_tip_T_grip: Some(told), tip_T_grip: told * off, ..self.clone() })
    }

    /// The jaw frame on the tip.
    pub fn tip_T_jaw(&self) -> Isometry3<f64> {
        self.gripper.tip_T_jaw()
    }

    /// The held object where it is now (it moves with the gripper).
    pub fn held_object(&self) -> Result<Option<Object>, SceneError> {
        match &self.held {
            None => Ok(None),
            Some(h) => Ok(Some(Object { world_T_obj: self.world_T_grip()? * h.grip_T_obj, ..h.object.clone() })),
        }
    }

    /// Sets the joints, checked against the count and the limits.
    pub fn set_joints(&mut self, q: Vec<f64>) -> Result<(), SceneError> {
        check_joints(&self.model, &q)?;
        self.q = q;
        Ok(())
    }

    /// What the controller is given: the URDF, the markers' frame, the
    /// cell layout (`obstacles` in the base frame) and the solids on the tip
    /// ([`Self::hand_solids`]).
    pub fn setup(&self, obstacles: &[Obstacle]) -> Result<ArmSetup, SceneError> {
        let base_T_world = self.world_T_base.inverse();
        let base_obstacles = obstacles
            .iter()
            .map(|o| Obstacle { world_T_obstacle: base_T_world * o.world_T_obstacle, ..o.clone() })
            .collect();
        Ok(ArmSetup {
            model: self.model.clone(),
            tip_T_grip: self.told_mount(),
            base_obstacles,
            hand: self.hand_solids()?,
        })
    }

    /// The world of this arm (true kinematics, lag, joints, base) with the
    /// true `markers` on it, carrying its held object, among `obstacles`.
    pub(super) fn world(
        &self,
        sensors: Vec<Sensor>,
        markers: Markers,
        obstacles: Vec<Obstacle>,
    ) -> Result<World, SceneError> {
        let true_arm = WorldArm::new(self.truth.clone(), &self.q, self.world_T_base, self.tip_T_grip, self.lag_s)?
            .with_hand(self.hand_solids()?);
        let mut world = World::new(sensors, Body::Arm(Box::new(true_arm)), markers, obstacles)?;
        if let Some(obj) = self.held_object()? {
            let shape = obj.obstacle(obj.name.clone(), 0.0)?;
            let grip_T_shape = self.world_T_grip()?.inverse() * shape.world_T_obstacle;
            world.carry(shape, grip_T_shape);
        }
        Ok(world)
    }

    /// What the world checks on the tip beyond the URDF's links: the
    /// gripper's fingers and palm (closed on the held object's width, else
    /// open) and the held object's solid, each allowed to touch a surface
    /// by [`TOUCH`] (a part resting on the table it is lifted from).
    pub fn hand_solids(&self) -> Result<Vec<Attachment>, SceneError> {
        let gap = self.held.as_ref().map_or(self.gripper.opening, |h| h.object.width.min(self.gripper.opening));
        let solid = |name: String, tip_T_box: Isometry3<f64>, size: &nalgebra::Vector3<f64>| {
            Ok::<_, SceneError>(Attachment {
                shape: ConvexShape::cuboid(&name, size).map_err(|e| SceneError::Object(e.to_string()))?,
                name,
                link_T_shape: tip_T_box,
                tolerance: TOUCH,
            })
        };
        let mut out = Vec::new();
        for s in self.gripper.solids(gap) {
            out.push(solid(s.name.to_string(), s.tip_T_box, &s.size)?);
        }
        if let Some(h) = &self.held {
            let (obj_T_box, size) = h.object.solid()?;
            out.push(solid(format!("held '{}'", h.object.name), self.tip_T_grip * h.grip_T_obj * obj_T_box, &size)?);
        }
        Ok(out)
    }

    /// Servos the arm in `cameras` towards `setpoints` (one per camera); the
    /// arm (and what it holds) stays where the run ended.
    pub fn servo<R: rand::Rng + ?Sized>(
        &mut self,
        cameras: &[CellCamera],
        cell: impl Into<Cell>,
        setpoints: &[Setpoint],
        settings: &ServoSettings,
        ctx: RunContext<'_, R>,
    ) -> Result<ServoRun, SceneError> {
        let Cell { obstacles, free, layout } = cell.into();
        let (_, run) =
            Scene { cameras, carrier: Carrier::Arm(self), obstacles, free, layout }.servo(setpoints, settings, ctx)?;
        if let Some(q) = &run.joints {
            self.q = q.clone();
        }
        Ok(run)
    }

    /// What a move request means: the controller's target (on the nominal
    /// kinematics) and where it truly takes the gripper (the delta applied
    /// to the true pose, or the true kinematics at the goal joints), for the
    /// run's metrics.
    pub fn move_goal(
        &self,
        request: &MoveRequest,
        frame: MoveFrame,
    ) -> Result<(MoveTarget, Isometry3<f64>), SceneError> {
        Ok(match request {
            MoveRequest::By(delta) => {
                let nominal_T_grip = self.model.fk(&self.q)? * self.told_mount();
                let true_T_grip = self.truth.fk(&self.q)? * self.tip_T_grip;
                (
                    MoveTarget::Pose(frame.apply(&nominal_T_grip, delta)),
                    self.world_T_base * frame.apply(&true_T_grip, delta),
                )
            }
            MoveRequest::Joints(q_goal) => {
                check_count(&self.model, q_goal)?;
                let goal = self.world_T_base * self.truth.fk(q_goal)? * self.tip_T_grip;
                (MoveTarget::Joints(q_goal.clone()), goal)
            }
        })
    }

    /// An open-loop move to `target` on the nominal kinematics
    /// ([`sim::move_arm`]), `world_T_goal` (truth, metrics only) where it
    /// was meant to take the gripper; the arm (and what it holds) stays
    /// where the move ended. A move reads no image: it needs no markers and
    /// no camera.
    pub fn move_to(
        &mut self,
        target: MoveTarget,
        world_T_goal: Option<Isometry3<f64>>,
        cell: impl Into<Cell>,
        settings: &MoveSettings,
        deadline: Option<std::time::Instant>,
    ) -> Result<ServoRun, SceneError> {
        let Cell { obstacles, free, layout } = cell.into();
        let setup = self.setup(layout.as_deref().unwrap_or(&obstacles))?;
        // Without markers the world gets a stand-in set it never renders (it
        // has no camera).
        let markers = match &self.markers {
            Some(m) => m.truth.clone(),
            None => Markers::new(vec![
                Point3::new(0.01, 0.0, 0.0),
                Point3::new(0.0, 0.01, 0.0),
                Point3::new(0.0, 0.0, 0.01),
                Point3::origin(),
            ])?,
        };
        let view = super::CellView::of_move(self, markers.clone(), &obstacles, &free);
        let mut world = self
            .world(Vec::new(), markers, obstacles)?
            .with_free_objects(&super::free_solids(&free, self.held.as_ref())?)?;
        let mut run = sim::move_arm(&mut world, &setup, target, settings, world_T_goal, deadline)?;
        super::report_free(&world, &free, &mut run);
        run.view = Some(Arc::new(view));
        if let Some(q) = &run.joints {
            self.q = q.clone();
        }
        Ok(run)
    }

    /// Closes the jaws on the first of `objects` that lies between them
    /// within the gripper's tolerances (else reports on the nearest): the
    /// caught object is held from then on, rigidly.
    pub fn close_gripper(&mut self, objects: &[Object]) -> Result<Grasped, SceneError> {
        if let Some(h) = &self.held {
            return Err(SceneError::AlreadyHolding(h.object.name.clone()));
        }
        if objects.is_empty() {
            return Err(SceneError::NoObject);
        }
        let world_T_jaw = self.world_T_tip()? * self.tip_T_jaw();
        let catches: Vec<Catch> =
            objects.iter().map(|o| self.gripper.catch(&world_T_jaw, &o.world_T_handle(), o.width)).collect();
        let distance =
            |i: usize| (objects[i].world_T_handle().translation.vector - world_T_jaw.translation.vector).norm();
        let index = (0..objects.len())
            .min_by(|&a, &b| (!catches[a].grasped).cmp(&!catches[b].grasped).then(distance(a).total_cmp(&distance(b))))
            .unwrap_or(0);
        let (object, catch) = (&objects[index], &catches[index]);
        if catch.grasped {
            let world_T_obj = world_T_jaw * catch.jaw_T_handle * object.obj_T_handle.inverse();
            self.held = Some(Held { object: object.clone(), grip_T_obj: self.world_T_grip()?.inverse() * world_T_obj });
        }
        Ok(Grasped { index, catch: catch.clone() })
    }

    /// Opens the jaws: the held object, released where it is, if any.
    pub fn open_gripper(&mut self) -> Result<Option<Object>, SceneError> {
        let object = self.held_object()?;
        self.held = None;
        Ok(object)
    }

    /// Opens the jaws over the cell's `obstacles`: the held object, if any,
    /// falls from where it was let go and settles ([`super::settle`]; one
    /// without a mass stays there).
    pub fn release(&mut self, obstacles: &[Obstacle]) -> Result<Option<super::Rest>, SceneError> {
        match self.open_gripper()? {
            None => Ok(None),
            Some(object) => super::settle(&object, obstacles).map(Some),
        }
    }

    /// The marker frame's pose that puts the jaw frame on `object`'s handle.
    pub fn gripper_at(&self, object: &Object) -> Isometry3<f64> {
        object.world_T_handle() * self.tip_T_jaw().inverse() * self.tip_T_grip
    }
}

fn check_count(model: &RobotModel, q: &[f64]) -> Result<(), SceneError> {
    if q.len() != model.dof() {
        return Err(SceneError::JointCount { robot: model.name.clone(), dof: model.dof(), got: q.len() });
    }
    Ok(())
}

/// `q` has one value per joint, each within its limits.
pub(super) fn check_joints(model: &RobotModel, q: &[f64]) -> Result<(), SceneError> {
    check_count(model, q)?;
    for (i, x) in q.iter().enumerate() {
        let (lo, hi) = (model.lower_limits()[i], model.upper_limits()[i]);
        if *x < lo || *x > hi {
            return Err(SceneError::JointLimit {
                joint: i,
                name: model.joint_names()[i].clone(),
                value: *x,
                lower: lo,
                upper: hi,
            });
        }
    }
    Ok(())
}
