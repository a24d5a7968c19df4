//! Cells that record and replay what the cameras delivered.
//!
//! A [`Recorder`] wraps a cell and keeps every image its cameras delivered,
//! cycle by cycle; a [`Replay`] wraps a cell and delivers recorded images
//! instead of the cell's own, while the cell's plant executes the commands
//! (and its truth scores the run). Replaying a run's own recording into a
//! fresh copy of its cell reproduces the run exactly: the controller sees
//! only what a [`Sensor`] delivers.

use super::Cell;
use crate::signals::{Command, Observation, Plant, Sensor, Stop};
use nalgebra::{Isometry3, Vector2};
use rand::Rng;

/// A cell whose delivered images are recorded: `frames[k][c]` is camera
/// `c`'s image of cycle `k`.
#[derive(Debug)]
pub struct Recorder<'a, C> {
    /// The wrapped cell, whose images are delivered unchanged.
    pub cell: &'a mut C,
    /// The recording so far: `frames[k][c]`.
    pub frames: Vec<Vec<Observation>>,
}

impl<'a, C: Cell> Recorder<'a, C> {
    /// Wraps `cell`, with an empty recording.
    pub fn new(cell: &'a mut C) -> Self {
        Recorder { cell, frames: Vec::new() }
    }
}

impl<C: Cell> Sensor for Recorder<'_, C> {
    type Error = <C as Sensor>::Error;

    fn cameras(&self) -> usize {
        self.cell.cameras()
    }

    fn acquire<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), Self::Error> {
        self.cell.acquire(rng)?;
        self.frames.push((0..self.cell.cameras()).map(|c| self.cell.image(c).clone()).collect());
        Ok(())
    }

    fn image(&self, c: usize) -> &Observation {
        self.cell.image(c)
    }

    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        self.cell.expect(c, motion)
    }
}

/// A cell whose cameras deliver recorded images (`frames[k][c]`, camera
/// `c` at cycle `k`), the cell's own plant executing the commands. Past the
/// recording's end the last frame repeats.
#[derive(Debug)]
pub struct Replay<'a, C> {
    /// The wrapped cell: its plant executes the commands and its truth scores
    /// the run.
    pub cell: &'a mut C,
    frames: &'a [Vec<Observation>],
    next: usize,
}

impl<'a, C: Cell> Replay<'a, C> {
    /// Errors (as a message) when the recording is empty or its frames do
    /// not have one image per camera of `cell`.
    pub fn new(cell: &'a mut C, frames: &'a [Vec<Observation>]) -> Result<Self, String> {
        let cams = cell.cameras();
        if frames.is_empty() || frames.iter().any(|f| f.len() != cams) {
            return Err(format!("a replay needs frames of {cams} images each, and at least one"));
        }
        Ok(Replay { cell, frames, next: 0 })
    }

    fn current(&self) -> &[Observation] {
        &self.frames[self.next.saturating_sub(1).min(self.frames.len() - 1)]
    }
}

impl<C: Cell> Sensor for Replay<'_, C> {
    type Error = <C as Sensor>::Error;

    fn cameras(&self) -> usize {
        self.cell.cameras()
    }

    /// Advances to the next recorded frame; the cell still takes its own
    /// image, so that its truth (what hid a marker, the oracle pose) follows
    /// the cycle.
    fn acquire<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), Self::Error> {
        self.cell.acquire(rng)?;
        self.next += 1;
        Ok(())
    }

    fn image(&self, c: usize) -> &Observation {
        &self.current()[c]
    }

    /// Passed to the cell, which still takes its own images.
    fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        self.cell.expect(c, motion)
    }
}

macro_rules! plant_and_truth_of_the_cell {
    ($wrapper:ident) => {
        impl<C: Cell> Plant for $wrapper<'_, C> {
            type Error = <C as Plant>::Error;

            fn begin(&mut self, dt: f64) {
                self.cell.begin(dt)
            }

            fn encoders(&self) -> Option<&[f64]> {
                self.cell.encoders()
            }

            fn execute(&mut self, command: Command<'_>, dt: f64) -> Result<Result<(), Stop>, Self::Error> {
                self.cell.execute(command, dt)
            }
        }

        impl<C: Cell> Cell for $wrapper<'_, C> {
            fn world_T_grip(&self) -> Isometry3<f64> {
                self.cell.world_T_grip()
            }

            fn world_T_cam(&self, c: usize) -> Isometry3<f64> {
                self.cell.world_T_cam(c)
            }

            fn delivered_cam_T_grip(&self, c: usize) -> Isometry3<f64> {
                self.cell.delivered_cam_T_grip(c)
            }

            fn visibility_name(&self, c: usize, j: usize) -> String {
                self.cell.visibility_name(c, j)
            }

            fn limit_violations(&self) -> Option<usize> {
                self.cell.limit_violations()
            }
        }
    };
}

plant_and_truth_of_the_cell!(Recorder);
plant_and_truth_of_the_cell!(Replay);
