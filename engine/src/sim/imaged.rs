//! Images in the loop: the world renders each camera's image of the dots
//! or tags ([`crate::world::Imaging`]), the controller's tracker
//! ([`Tracker`] for dots, [`TagTracker`] for tags) reads them and delivers
//! the labelled pixels the law runs on. Points stay the default; this cell
//! is the second [`Sensor`](crate::signals::Sensor).

use super::Cell;
use crate::camera::Intrinsics;
use crate::controller::marker_track::MarkerTrack;
use crate::controller::tag_tracker::TagTracker;
use crate::controller::track::{TrackError, TrackStats, Tracker};
use crate::image::Frame;
use crate::signals::{Command, Imager, Observation, Plant, Sensor, Stop, Visibility};
use crate::world::render::SensorModel;
use crate::world::{Imaging, Printed, World, WorldError};
use nalgebra::{Isometry3, Vector2};
use rand::Rng;

/// A servo run with images in the loop: what is printed on the gripper
/// (dots of given radii, or tags; the controller is told the same, as it
/// is told the marker layout) and the cameras' sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageRun {
    /// The markers as dots, or as tags' corners.
    pub printed: Printed,
    /// Grey levels, blur and noise of every camera.
    pub model: SensorModel,
    /// Which cameras deliver images, in the world's camera order (`None`:
    /// every one); the others deliver the world's labelled points.
    pub cameras: Option<Vec<bool>>,
    /// Keep each imaged camera's whole frame at the first and last cycle
    /// ([`ServoRun::views`](super::ServoRun::views); `vgrasp run --frames`).
    pub keep_views: bool,
    /// The dots as printed by an earlier run ([`ServoRun::dot_facing`](super::ServoRun::dot_facing));
    /// `None`: printed facing camera 0 as this run begins.
    pub facing: Option<Vec<nalgebra::Vector3<f64>>>,
}

/// What one camera saw at a run's first and last cycle, as the world
/// rendered it (occluders and all). The frames' noise is drawn from a
/// stream of their own: keeping them changes nothing in the run.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraView {
    /// The world's camera index.
    pub camera: usize,
    /// The first cycle's frame.
    pub start: Frame,
    /// The last cycle's frame.
    pub end: Frame,
}

impl ImageRun {
    /// The world's printed markers for this run.
    pub fn imaging(&self) -> Imaging {
        Imaging { printed: self.printed.clone(), model: self.model, facing: self.facing.clone() }
    }

    /// Whether the dots are brighter than the background.
    pub fn bright(&self) -> bool {
        self.model.foreground > self.model.background
    }
}

/// The two built-in trackers of a run's markers, as [`tracker`] picks one
/// for what is printed. [`Imaged`] takes any [`MarkerTrack`]; this one
/// dispatches to the kind it holds.
#[derive(Debug)]
pub enum MarkerTracker {
    /// Dots: windows, identity by a pose-hypothesis search.
    Dots(Box<Tracker>),
    /// Tags: whole frames, identity by the tags' ids.
    Tags(Box<TagTracker>),
}

impl MarkerTrack for MarkerTracker {
    fn reset(&mut self) {
        match self {
            MarkerTracker::Dots(t) => t.reset(),
            MarkerTracker::Tags(t) => t.reset(),
        }
    }

    fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error> {
        match self {
            MarkerTracker::Dots(t) => t.update(imager, rng),
            MarkerTracker::Tags(t) => t.update(imager, rng),
        }
    }

    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        match self {
            MarkerTracker::Dots(t) => t.expect(c, motion),
            MarkerTracker::Tags(t) => t.expect(c, motion),
        }
    }

    fn observation(&self, c: usize) -> &Observation {
        match self {
            MarkerTracker::Dots(t) => t.observation(c),
            MarkerTracker::Tags(t) => t.observation(c),
        }
    }

    fn stats(&self) -> TrackStats {
        match self {
            MarkerTracker::Dots(t) => t.stats(),
            MarkerTracker::Tags(t) => t.stats(),
        }
    }
}

/// The world seen through images: its plant and truth as they are, its
/// observations from the tracker (for the cameras that take images; the
/// others' from the world's labelled points).
pub struct Imaged<'w, T: MarkerTrack = MarkerTracker> {
    world: &'w mut World,
    tracker: T,
    /// The tracker's cameras: its camera `i` is the world's `imaged[i]`.
    imaged: Vec<usize>,
    /// Each world camera's index among the tracker's, if it takes images.
    slot: Vec<Option<usize>>,
    keep_views: bool,
    /// The imaged cameras' frames at the run's first cycle, once taken.
    first: Vec<Frame>,
}

impl<'w, T: MarkerTrack> Imaged<'w, T> {
    /// `world` (which renders dots or tags) seen by `tracker` (made by
    /// [`tracker`] for `run`, or any [`MarkerTrack`] whose cameras are the
    /// ones `run` images, in order).
    pub fn new(world: &'w mut World, tracker: T, run: &ImageRun) -> Self {
        let n = Imager::cameras(&*world);
        let imaged: Vec<usize> = (0..n).filter(|&c| run.cameras.as_ref().is_none_or(|m| m[c])).collect();
        let slot = (0..n).map(|c| imaged.iter().position(|&i| i == c)).collect();
        Imaged { world, tracker, imaged, slot, keep_views: run.keep_views, first: Vec::new() }
    }

    /// Each imaged camera's whole frame now: the one its windows were
    /// read from.
    fn frames(&mut self) -> Result<Vec<Frame>, WorldError> {
        self.imaged.iter().map(|&c| self.world.view(c)).collect()
    }

    /// After a run with [`ImageRun::keep_views`]: what each imaged camera
    /// saw at its first cycle and sees now, at its last (empty without).
    pub fn views(&mut self) -> Result<Vec<CameraView>, WorldError> {
        if !self.keep_views || self.first.is_empty() {
            return Ok(Vec::new());
        }
        let end = self.frames()?;
        let start = std::mem::take(&mut self.first);
        Ok(self
            .imaged
            .iter()
            .zip(start.into_iter().zip(end))
            .map(|(&camera, (start, end))| CameraView { camera, start, end })
            .collect())
    }

    /// What the tracker counted.
    pub fn stats(&self) -> TrackStats {
        self.tracker.stats()
    }

    /// The tracker.
    pub fn tracker(&self) -> &T {
        &self.tracker
    }
}

/// A tracker for `run`'s markers, told the nominal markers and intrinsics
/// (tags: their ids; the image sizes from the intrinsics).
pub fn tracker(run: &ImageRun, nominal: &super::Nominal) -> Result<MarkerTracker, TrackError> {
    let intrinsics: Vec<Intrinsics> = match &run.cameras {
        None => nominal.intrinsics.clone(),
        Some(mask) if mask.len() != nominal.intrinsics.len() => {
            return Err(TrackError::Cameras(format!(
                "{} camera flags for {} cameras: one per camera, in order",
                mask.len(),
                nominal.intrinsics.len()
            )))
        }
        Some(mask) if !mask.iter().any(|&m| m) => {
            return Err(TrackError::Cameras("no camera takes images: leave `images` out for points".into()))
        }
        Some(mask) => nominal.intrinsics.iter().zip(mask).filter(|(_, &m)| m).map(|(k, _)| *k).collect(),
    };
    match &run.printed {
        Printed::Dots(radii) => Tracker::new(nominal.markers.points(), radii, run.bright(), &intrinsics)
            .map(|t| MarkerTracker::Dots(Box::new(t))),
        Printed::Tags(tags) => {
            if 4 * tags.len() != nominal.markers.len() {
                return Err(TrackError::Markers(format!(
                    "{} tags for {} markers: a tag's 4 corners are 4 markers",
                    tags.len(),
                    nominal.markers.len()
                )));
            }
            let ids: Vec<u16> = tags.iter().map(|t| t.id).collect();
            TagTracker::new(&ids, nominal.markers.points(), &intrinsics).map(|t| MarkerTracker::Tags(Box::new(t)))
        }
    }
}

impl<T: MarkerTrack> Sensor for Imaged<'_, T> {
    type Error = WorldError;

    fn cameras(&self) -> usize {
        Imager::cameras(&*self.world)
    }

    fn acquire<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), WorldError> {
        // Exposing also takes the labelled points the other cameras deliver.
        self.world.expose(rng)?;
        self.tracker.update(&mut Subset { world: &mut *self.world, cameras: &self.imaged }, rng)?;
        if self.keep_views && self.first.is_empty() {
            self.first = self.frames()?;
        }
        Ok(())
    }

    fn image(&self, c: usize) -> &Observation {
        match self.slot[c] {
            Some(i) => self.tracker.observation(i),
            None => Sensor::image(&*self.world, c),
        }
    }

    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        if let Some(i) = self.slot[c] {
            self.tracker.expect(i, motion);
        }
    }
}

impl<T: MarkerTrack> Plant for Imaged<'_, T> {
    type Error = WorldError;

    fn begin(&mut self, dt: f64) {
        Plant::begin(&mut *self.world, dt);
        // A run starts from whole frames.
        self.tracker.reset();
        self.first.clear();
    }

    fn encoders(&self) -> Option<&[f64]> {
        Plant::encoders(&*self.world)
    }

    fn execute(&mut self, command: Command<'_>, dt: f64) -> Result<Result<(), Stop>, WorldError> {
        Plant::execute(&mut *self.world, command, dt)
    }
}

impl<T: MarkerTrack> Cell for Imaged<'_, T> {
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

/// The world's cameras `cameras` as an [`Imager`] of their own: its
/// camera `i` is the world's `cameras[i]`.
struct Subset<'a> {
    world: &'a mut World,
    cameras: &'a [usize],
}

impl Imager for Subset<'_> {
    type Error = WorldError;

    fn cameras(&self) -> usize {
        self.cameras.len()
    }

    fn size(&self, i: usize) -> (usize, usize) {
        Imager::size(&*self.world, self.cameras[i])
    }

    fn expose<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), WorldError> {
        Imager::expose(&mut *self.world, rng)
    }

    fn taken_s(&self, i: usize) -> f64 {
        Imager::taken_s(&*self.world, self.cameras[i])
    }

    fn read<R: Rng + ?Sized>(
        &mut self,
        i: usize,
        window: &mut crate::image::Patch,
        rng: &mut R,
    ) -> Result<(), WorldError> {
        Imager::read(&mut *self.world, self.cameras[i], window, rng)
    }
}
