//! The seam between a run's images and the law: a tracker of the markers.

use crate::tag_tracker::TagTracker;
use crate::track::{TrackStats, Tracker};
use nalgebra::Vector2;
use rand::Rng;
use vgrasp_core::signals::{Imager, Observation};

/// A tracker of a run's markers in images: what turns each cycle's grey
/// levels into the labelled pixels the law runs on. The dots' [`Tracker`]
/// and the tags' [`TagTracker`] implement it; a third marker kind is a
/// third implementation, and the loop's cell (`vgrasp_engine::sim::Imaged`)
/// needs no change.
///
/// The contract, as the cell uses it:
///
/// * [`MarkerTrack::reset`] as a run begins: the next update reads whole
///   frames.
/// * [`MarkerTrack::update`] once per cycle, after the imager has exposed:
///   read what windows it needs, then hold one [`Observation`] per tracked
///   camera (one pixel per marker of the nominal model, in order, with a
///   visibility each, stamped with [`Imager::taken_s`]).
/// * [`MarkerTrack::expect`] after a command: the controller's expectation
///   of the next image (each marker's motion, px), used by the next update
///   only; a tracker without one predicts as it likes.
/// * No truth reaches it: images, their time and the controller's belief.
pub trait MarkerTrack {
    /// Forgets every track: the next update starts from whole frames.
    fn reset(&mut self);
    /// Reads this cycle's images from `imager` (already exposed) and
    /// updates every tracked camera's observation.
    fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error>;
    /// The controller's expectation of camera `c`'s next image: each
    /// marker's motion from the last one, px.
    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]);
    /// Camera `c`'s labelled pixels after the last update.
    fn observation(&self, c: usize) -> &Observation;
    /// The counts so far.
    fn stats(&self) -> TrackStats;
}

impl MarkerTrack for Tracker {
    fn reset(&mut self) {
        Tracker::reset(self)
    }

    fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error> {
        Tracker::update(self, imager, rng)
    }

    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        Tracker::expect(self, c, motion)
    }

    fn observation(&self, c: usize) -> &Observation {
        Tracker::observation(self, c)
    }

    fn stats(&self) -> TrackStats {
        Tracker::stats(self)
    }
}

impl MarkerTrack for TagTracker {
    fn reset(&mut self) {
        TagTracker::reset(self)
    }

    fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error> {
        TagTracker::update(self, imager, rng)
    }

    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        TagTracker::expect(self, c, motion)
    }

    fn observation(&self, c: usize) -> &Observation {
        TagTracker::observation(self, c)
    }

    fn stats(&self) -> TrackStats {
        TagTracker::stats(self)
    }
}
