//! Images in the loop: the world renders each camera's image of the dots
//! ([`crate::world::Imaging`]), the controller's [`Tracker`] reads them and
//! delivers the labelled pixels the law runs on. Points stay the default;
//! this cell is the second [`Sensor`](crate::signals::Sensor).

use super::Cell;
use crate::controller::track::{TrackError, TrackStats, Tracker};
use crate::signals::{Command, Imager, Observation, Plant, Sensor, Stop, Visibility};
use crate::world::render::SensorModel;
use crate::world::{Imaging, World, WorldError};
use nalgebra::Isometry3;
use rand::Rng;

/// A servo run with images in the loop: the dots' radii (m, one per marker;
/// the controller is told the same, as it is told the marker layout) and
/// the cameras' sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageRun {
    /// Each marker's dot radius, m.
    pub radii: Vec<f64>,
    /// Grey levels, blur and noise of every camera.
    pub model: SensorModel,
}

impl ImageRun {
    /// The world's dots for this run.
    pub fn imaging(&self) -> Imaging {
        Imaging { radii: self.radii.clone(), model: self.model }
    }

    /// Whether the dots are brighter than the background.
    pub fn bright(&self) -> bool {
        self.model.foreground > self.model.background
    }
}

/// The world seen through images: its plant and truth as they are, its
/// observations from the tracker.
pub struct Imaged<'w> {
    world: &'w mut World,
    tracker: Tracker,
}

impl<'w> Imaged<'w> {
    /// `world` (which renders dots) seen by `tracker`.
    pub fn new(world: &'w mut World, tracker: Tracker) -> Self {
        Imaged { world, tracker }
    }

    /// What the tracker counted.
    pub fn stats(&self) -> TrackStats {
        self.tracker.stats()
    }
}

/// A tracker for `run`'s dots, told the nominal markers and intrinsics.
pub fn tracker(run: &ImageRun, nominal: &super::Nominal) -> Result<Tracker, TrackError> {
    Tracker::new(nominal.markers.points(), &run.radii, run.bright(), &nominal.intrinsics)
}

impl Sensor for Imaged<'_> {
    type Error = WorldError;

    fn cameras(&self) -> usize {
        Imager::cameras(&*self.world)
    }

    fn acquire<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), WorldError> {
        self.world.expose(rng)?;
        self.tracker.update(&mut *self.world, rng)
    }

    fn image(&self, c: usize) -> &Observation {
        self.tracker.observation(c)
    }
}

impl Plant for Imaged<'_> {
    type Error = WorldError;

    fn begin(&mut self, dt: f64) {
        Plant::begin(&mut *self.world, dt);
        // A run starts from whole frames.
        self.tracker.reset();
    }

    fn encoders(&self) -> Option<&[f64]> {
        Plant::encoders(&*self.world)
    }

    fn execute(&mut self, command: Command<'_>, dt: f64) -> Result<Result<(), Stop>, WorldError> {
        Plant::execute(&mut *self.world, command, dt)
    }
}

impl Cell for Imaged<'_> {
    fn world_T_grip(&self) -> Isometry3<f64> {
        Cell::world_T_grip(&*self.world)
    }

    fn world_T_cam(&self, c: usize) -> Isometry3<f64> {
        Cell::world_T_cam(&*self.world, c)
    }

    fn delivered_cam_T_grip(&self, c: usize) -> Isometry3<f64> {
        Cell::delivered_cam_T_grip(&*self.world, c)
    }

    fn visibility_name(&self, c: usize, j: usize) -> String {
        let seen_by_points = self.world.delivered(c).visibility[j] == Visibility::Visible;
        if seen_by_points && !self.tracker.observation(c).visibility[j].is_visible() {
            "not found in the image (lost by the tracker, or its identity ambiguous)".into()
        } else {
            self.world.visibility_name(c, j)
        }
    }

    fn limit_violations(&self) -> Option<usize> {
        Cell::limit_violations(&*self.world)
    }
}
