//! The cell as a task describes it, and the one place that turns it into a
//! world (the truth) and a controller's nominal model.
//!
//! Everything in a cell comes in pairs: what *is* (the world renders and
//! moves it) and what the controller is *told* (a scenario may make it wrong
//! on purpose). A [`CellCamera`] pairs a true [`Sensor`](crate::world::Sensor) with the intrinsics
//! the controller is given; a [`MarkerModel`] pairs the markers' true
//! geometry with their nominal one; an [`Arm`] pairs the true kinematics
//! with the URDF. [`Scene::build`] splits each pair: the truth into a
//! [`World`], the told half into a [`Nominal`]. Nothing else in vgrasp (the
//! scripting layer, `vgrasp reproduce`, `vgrasp bench`) assembles a world.
//!
//! ```text
//! Scene { cameras, carrier (arm | free gripper), obstacles, free objects }
//!   build -> World   { sensors = cameras.truth, body = carrier.truth,
//!                      markers.truth, obstacles (+ the held object, carried),
//!                      free objects as rigid bodies (physics) }
//!            Nominal { cameras.told, markers.nominal,
//!                      arm: URDF + the told mount tip_T_grip
//!                           + the told layout's obstacles in the base frame }
//! ```
//!
//! The objects a task grasps ([`Object`]), the arm's grasp / hold / release
//! bookkeeping ([`Arm::close_gripper`], [`Arm::open_gripper`]) and its moves
//! ([`Arm::move_to`]) live here too: they are the cell's state between runs.
//! So do what cells contain ([`table`], [`Bin`], [`Region`]) and a part's
//! fall to rest ([`settle`], [`Arm::release`]).

// Frame names keep their capital T (`world_T_grip`), as Drake keeps `X_WE`.
#![allow(non_snake_case)]

mod arm;
mod camera;
mod cell;
mod object;
mod view;

pub use arm::{Arm, Grasped, Held, MoveRequest, TOUCH};
pub use camera::{CameraSpec, CellCamera};
pub use cell::{settle, table, Bin, Region, Rest, SETTLE_S};
pub use object::Object;
pub use view::{ArmView, CellView};

use crate::camera::{CameraError, Intrinsics};
use crate::collision::Obstacle;
use crate::markers::{MarkerError, Markers};
use crate::robot::RobotError;
use crate::sim::{self, Body, FreeGripper, Nominal, ServoRun, ServoSettings, Setpoint, SimError, World};
use crate::world::physics::FreeSolid;
use crate::world::WorldError;
use nalgebra::Isometry3;
use rand::Rng;

/// Errors of building or running a scene.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// The arm carries no markers, so no camera can see it.
    #[error("the arm has no markers attached")]
    NoMarkers,
    /// Images in the loop cannot be set up (dots, markers).
    #[error("images: {0}")]
    Images(String),
    /// `close_gripper` while an object is held.
    #[error("the gripper already holds '{0}'")]
    AlreadyHolding(String),
    /// `close_gripper` with no object.
    #[error("no object given")]
    NoObject,
    /// A name that is no obstacle of the cell.
    #[error("no obstacle named '{name}' in the cell (its obstacles: {})", known.join(", "))]
    UnknownObstacle {
        /// The name given.
        name: String,
        /// The cell's obstacles.
        known: Vec<String>,
    },
    /// An error model's size that is not finite and >= 0.
    #[error("{name} = {value}: must be finite and >= 0")]
    InvalidError {
        /// The error's name (`mount_mm`, `mount_deg`).
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// An object without points, or whose bounding box cannot be built.
    #[error("{0}")]
    Object(String),
    /// A URDF that cannot be loaded, or a kinematics failure.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// A URDF without a tip link given (and no sidecar naming one).
    #[error("no tip link given: {0}")]
    NoTip(RobotError),
    /// A sidecar `NAME.vgrasp.json` that cannot be read.
    #[error("{0}")]
    Sidecar(String),
    /// Joint positions (home, `set_joints`, a move's goal) not one per joint.
    #[error("{robot} has {dof} joints, got {got} values")]
    JointCount {
        /// The robot's name.
        robot: String,
        /// Its actuated joints.
        dof: usize,
        /// Values given.
        got: usize,
    },
    /// A joint position outside the nominal model's limits.
    #[error("joint {joint} ({name}) = {value} is outside its limits [{lower}, {upper}]")]
    JointLimit {
        /// Index of the joint.
        joint: usize,
        /// Its URDF name.
        name: String,
        /// The position given, rad or m.
        value: f64,
        /// Its lower limit, rad or m.
        lower: f64,
        /// Its upper limit, rad or m.
        upper: f64,
    },
    /// An invalid marker set, or a bad displacement of it.
    #[error(transparent)]
    Markers(#[from] MarkerError),
    /// Invalid intrinsics, noise, distortion or look-at.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// A ROS `camera_info` text that cannot be read (the message says why).
    #[error("{0}")]
    CameraInfo(String),
    /// A camera's `latency_cycles` is more than [`crate::world::MAX_LATENCY`].
    #[error("latency_cycles {cycles} is more than {max}")]
    Latency {
        /// The latency given, cycles.
        cycles: usize,
        /// [`crate::world::MAX_LATENCY`].
        max: usize,
    },
    /// The world could not be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The servo run or move failed as misuse, or passed its deadline.
    #[error(transparent)]
    Sim(#[from] SimError),
}

impl SceneError {
    /// Whether the run passed its wall-clock deadline.
    pub fn is_timeout(&self) -> bool {
        matches!(self, SceneError::Sim(SimError::Timeout))
    }
}

/// The markers on the gripper: the controller's nominal model and the
/// world's true geometry (the same unless a scenario displaced them).
#[derive(Debug, Clone)]
pub struct MarkerModel {
    /// What the controller is told (the hand-tool calibration), gripper frame.
    pub nominal: Markers,
    /// What the world renders, gripper frame.
    pub truth: Markers,
    /// When the markers are AprilTags' corners: the tags, tag `t`'s corners
    /// markers `4t .. 4t + 3` ([`crate::world::tag`]'s corner order).
    /// Empty for points (and dots).
    pub tags: Vec<TagSpec>,
}

pub use crate::world::tag::TagSpec;

impl MarkerModel {
    /// Markers the controller knows exactly.
    pub fn exact(markers: Markers) -> Self {
        MarkerModel { truth: markers.clone(), nominal: markers, tags: Vec::new() }
    }

    /// AprilTags at `grip_T_tag` each (its frame: [`crate::world::tag`]),
    /// their corners the markers, known exactly. Errors for no tag, an id
    /// past 586 or used twice, a size not finite and > 0, or corners that
    /// give no pose (one tag is four coplanar markers: enough).
    pub fn apriltags(tags: &[(TagSpec, Isometry3<f64>)]) -> Result<Self, MarkerError> {
        if tags.is_empty() {
            return Err(MarkerError::TooFewMarkers { need: 3, got: 0 });
        }
        for (index, (t, at)) in tags.iter().enumerate() {
            let bad = |why| Err(MarkerError::Tag { index, why });
            if t.id > 586 {
                return bad("its id is past 586 (family 36h11 has 587)");
            }
            if !(t.size.is_finite() && t.size > 0.0) {
                return bad("its size (the black square's side, m) must be finite and > 0");
            }
            if !at.to_homogeneous().iter().all(|v| v.is_finite()) {
                return bad("its pose is not finite");
            }
            if tags[..index].iter().any(|(u, _)| u.id == t.id) {
                return bad("two tags with one id: each tag's id must be its own");
            }
        }
        let corners = tags
            .iter()
            .flat_map(|(t, grip_T_tag)| crate::world::tag::tag_corners(t.size).map(|p| grip_T_tag * p))
            .collect();
        let mut model = MarkerModel::exact(Markers::new(corners)?);
        model.tags = tags.iter().map(|(t, _)| *t).collect();
        Ok(model)
    }

    /// The nominal markers, with the world's displaced by up to `mm` each
    /// ([`Markers::displaced`]); a tag's four corners move together (a
    /// tag stuck on a little off).
    pub fn displaced<R: Rng + ?Sized>(&self, mm: f64, rng: &mut R) -> Result<Self, MarkerError> {
        let truth = if self.tags.is_empty() {
            self.nominal.displaced(mm, rng)?
        } else {
            if !(mm.is_finite() && mm >= 0.0) {
                return Err(MarkerError::InvalidDisplacement { mm });
            }
            use rand_distr::{Distribution, UnitSphere};
            let shift: Vec<nalgebra::Vector3<f64>> = (0..self.tags.len())
                .map(|_| {
                    nalgebra::Vector3::from(<UnitSphere as Distribution<[f64; 3]>>::sample(&UnitSphere, rng))
                        * (mm * 1e-3)
                })
                .collect();
            Markers::new(self.nominal.points().iter().enumerate().map(|(j, p)| p + shift[j / 4]).collect())?
        };
        Ok(MarkerModel { nominal: self.nominal.clone(), truth, tags: self.tags.clone() })
    }

    /// Simulator side: the true tags as printed, in a camera's frame when
    /// the markers' frame is `cam_T_grip` (each tag's frame fitted to its
    /// true corners; empty for points).
    pub fn printed_tags(&self, cam_T_grip: &Isometry3<f64>) -> Vec<crate::world::tag::Tag> {
        self.tags
            .iter()
            .zip(self.truth.points().chunks(4))
            .filter_map(|(t, c)| {
                let corners = [c[0], c[1], c[2], c[3]].map(|p| cam_T_grip * p);
                let cam_T_tag = crate::world::tag::tag_frame(&corners)?;
                Some(crate::world::tag::Tag { cam_T_tag, size: t.size, id: t.id })
            })
            .collect()
    }

    /// The largest distance between a true marker and its nominal one (m).
    pub fn largest_error(&self) -> f64 {
        self.nominal.points().iter().zip(self.truth.points()).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max)
    }
}

/// A free-flying gripper (no arm): its markers and where it is.
#[derive(Debug, Clone)]
pub struct FreeHand {
    /// Its markers, nominal and true.
    pub markers: MarkerModel,
    /// The gripper's true pose in the world (updated by a servo run).
    pub world_T_grip: Isometry3<f64>,
}

/// What carries the markers in a scene.
#[derive(Debug, Clone, Copy)]
pub enum Carrier<'a> {
    /// A free-flying gripper.
    Free(&'a FreeHand),
    /// An arm with the markers on its tip.
    Arm(&'a Arm),
}

/// A cell to run: cameras, what carries the markers, and the obstacles.
#[derive(Debug, Clone)]
pub struct Scene<'a> {
    /// The cameras, in the order of the controller's set-points.
    pub cameras: &'a [CellCamera],
    /// What carries the markers.
    pub carrier: Carrier<'a>,
    /// The fixed obstacles, in the world frame.
    pub obstacles: Vec<Obstacle>,
    /// Objects with a mass resting in the cell: free bodies the arm's links
    /// push (the run reports each contact and where they ended).
    pub free: Vec<Object>,
    /// The layout the controller is told (the obstacles, world frame), when
    /// it is not `obstacles`: a misplaced obstacle ([`Cell::misplaced`]).
    pub layout: Option<Vec<Obstacle>>,
}

/// What a run moves among: the fixed obstacles and the free objects
/// resting in the cell, and the layout the controller is told of them. A
/// list of obstacles is a cell without free objects, told the truth.
#[derive(Debug, Clone, Default)]
pub struct Cell {
    /// The fixed obstacles, world frame: the truth.
    pub obstacles: Vec<Obstacle>,
    /// The free objects (each needs a mass).
    pub free: Vec<Object>,
    /// The obstacles as the controller is told them (its velocity dampers
    /// keep clear of these); `None`: told the truth.
    pub layout: Option<Vec<Obstacle>>,
}

impl From<Vec<Obstacle>> for Cell {
    fn from(obstacles: Vec<Obstacle>) -> Self {
        Cell { obstacles, free: Vec::new(), layout: None }
    }
}

impl Cell {
    /// The same cell with the controller told obstacle `name` at
    /// `world_T_obstacle * offset` instead of where it is (an error model
    /// of the cell layout: a fixture measured wrong). Errors with
    /// [`SceneError::UnknownObstacle`] if no obstacle has that name.
    pub fn misplaced(mut self, name: &str, offset: Isometry3<f64>) -> Result<Self, SceneError> {
        let mut layout = self.layout.take().unwrap_or_else(|| self.obstacles.clone());
        let Some(o) = layout.iter_mut().find(|o| o.name == name) else {
            return Err(SceneError::UnknownObstacle {
                name: name.to_string(),
                known: self.obstacles.iter().map(|o| o.name.clone()).collect(),
            });
        };
        o.world_T_obstacle *= offset;
        self.layout = Some(layout);
        Ok(self)
    }
}

/// The free objects as rigid bodies; none may be the one `held`.
fn free_solids(free: &[Object], held: Option<&Held>) -> Result<Vec<FreeSolid>, SceneError> {
    if let Some(h) = held.filter(|h| free.iter().any(|o| o.name == h.object.name)) {
        return Err(SceneError::Object(format!(
            "'{}' is held by the gripper; it cannot also rest in the cell",
            h.object.name
        )));
    }
    free.iter().map(Object::free_solid).collect()
}

/// The run's contacts and where the free objects ended, from its world.
pub(crate) fn report_free(world: &World, free: &[Object], run: &mut ServoRun) {
    run.contacts = world.contacts().to_vec();
    run.free_objects = world
        .free_objects()
        .into_iter()
        .zip(free)
        .map(|((_, pose), o)| Object { world_T_obj: pose, ..o.clone() })
        .collect();
}

impl Scene<'_> {
    /// The world (truth) and what the controller is told ([`Nominal`]).
    ///
    /// An arm's held object rides with the gripper as a carried obstacle (it
    /// hides markers and collides); the controller's obstacles are the
    /// scene's, in the arm's base frame.
    ///
    /// # Example
    ///
    /// A free gripper whose markers sit up to 1 mm off their model, watched
    /// by a camera whose focal length the controller is told 10 % wrong:
    /// the world gets the truth, the nominal model what is told.
    ///
    /// ```
    /// use vgrasp_engine::camera::{Camera, Intrinsics, PixelNoise};
    /// use vgrasp_engine::markers::Markers;
    /// use vgrasp_engine::nalgebra::{Isometry3, Point3};
    /// use vgrasp_engine::scene::{Carrier, CellCamera, FreeHand, MarkerModel, Scene};
    /// use vgrasp_engine::world::Sensor;
    /// use rand::SeedableRng;
    /// let h = 0.05;
    /// let model = Markers::new(vec![Point3::new(h, h, h), Point3::new(h, -h, -h), Point3::new(-h, h, -h), Point3::new(-h, -h, h)]).unwrap();
    /// let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    /// let markers = MarkerModel::exact(model).displaced(1.0, &mut rng).unwrap();
    /// let hand = FreeHand { markers, world_T_grip: Isometry3::translation(0.0, 0.0, 1.0) };
    /// let camera = CellCamera::exact(Sensor::new(Camera::new(Intrinsics::PAPER), PixelNoise::none()))
    ///     .with_nominal(Intrinsics { fx: 1650.0, ..Intrinsics::PAPER }).unwrap();
    /// let cameras = [camera];
    /// let scene = Scene { cameras: &cameras, carrier: Carrier::Free(&hand), obstacles: vec![], free: vec![], layout: None };
    /// let (world, nominal) = scene.build().unwrap();
    /// assert_eq!((world.sensors()[0].camera.intrinsics.fx, nominal.intrinsics()[0].fx), (1500.0, 1650.0));
    /// let off = world.markers().points().iter().zip(nominal.markers().points()).map(|(t, n)| (t - n).norm());
    /// let worst = off.fold(0.0, f64::max);
    /// assert!(worst > 0.0 && worst <= 1e-3 + 1e-12, "{worst} m");
    /// assert!(nominal.arm().is_none());
    /// ```
    pub fn build(self) -> Result<(World, Nominal), SceneError> {
        let sensors = self.cameras.iter().map(|c| c.truth).collect();
        let intrinsics: Vec<Intrinsics> = self.cameras.iter().map(CellCamera::told).collect();
        match self.carrier {
            Carrier::Free(hand) => {
                let world = World::new(
                    sensors,
                    Body::Free(FreeGripper::new(hand.world_T_grip)),
                    hand.markers.truth.clone(),
                    self.obstacles,
                )?
                .with_free_objects(&free_solids(&self.free, None)?)?;
                Ok((world, Nominal { markers: hand.markers.nominal.clone(), intrinsics, arm: None }))
            }
            Carrier::Arm(arm) => {
                let markers = arm.markers.as_ref().ok_or(SceneError::NoMarkers)?;
                let setup = arm.setup(self.layout.as_deref().unwrap_or(&self.obstacles))?;
                let world = arm
                    .world(sensors, markers.truth.clone(), self.obstacles)?
                    .with_free_objects(&free_solids(&self.free, arm.held.as_ref())?)?;
                Ok((world, Nominal { markers: markers.nominal.clone(), intrinsics, arm: Some(setup) }))
            }
        }
    }
}

/// Where a servo run reads its noise and when it must give up.
pub struct RunContext<'r, R: Rng + ?Sized> {
    /// The source of the image noise.
    pub rng: &'r mut R,
    /// Wall-clock deadline ([`sim::servo_until`]).
    pub deadline: Option<std::time::Instant>,
    /// Images in the loop (`None`: the world hands over points).
    pub images: Option<&'r sim::ImageRun>,
}

impl Scene<'_> {
    /// Builds the scene and servos it towards `setpoints` (one per camera):
    /// the world where the run ended, for the carrier to take its state
    /// from, and the run.
    pub(super) fn servo<R: Rng + ?Sized>(
        self,
        setpoints: &[Setpoint],
        settings: &ServoSettings,
        ctx: RunContext<'_, R>,
    ) -> Result<(World, ServoRun), SceneError> {
        let free = self.free.clone();
        let view = CellView::of_scene(&self, setpoints.first().and_then(|s| s.world_T_goal));
        let (mut world, nominal) = self.build()?;
        let mut run = match ctx.images {
            None => sim::servo_until(&mut world, &nominal, setpoints, settings, ctx.rng, ctx.deadline)?,
            Some(images) => {
                world = world.with_imaging(images.imaging())?;
                let tracker = sim::tracker(images, &nominal).map_err(|e| SceneError::Images(e.to_string()))?;
                let mut cell = sim::Imaged::new(&mut world, tracker, images);
                let mut run = sim::servo_cell(&mut cell, &nominal, setpoints, settings, ctx.rng, ctx.deadline)?;
                run.tracking = Some(cell.stats());
                run.views = cell.views()?;
                drop(cell);
                run.dot_facing = world.dot_facing().map(|n| n.to_vec());
                run
            }
        };
        report_free(&world, &free, &mut run);
        run.view = view.map(std::sync::Arc::new);
        Ok((world, run))
    }
}

impl FreeHand {
    /// Servos this gripper in `cameras` towards `setpoints` (one per
    /// camera); the gripper stays where the run ended.
    pub fn servo<R: Rng + ?Sized>(
        &mut self,
        cameras: &[CellCamera],
        cell: impl Into<Cell>,
        setpoints: &[Setpoint],
        settings: &ServoSettings,
        ctx: RunContext<'_, R>,
    ) -> Result<ServoRun, SceneError> {
        let Cell { obstacles, free, layout } = cell.into();
        let scene = Scene { cameras, carrier: Carrier::Free(self), obstacles, free, layout };
        let (world, run) = scene.servo(setpoints, settings, ctx)?;
        self.world_T_grip = world.world_T_grip();
        Ok(run)
    }
}

#[cfg(test)]
mod tests;
