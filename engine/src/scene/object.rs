//! Objects a task sees and grasps.

use super::SceneError;
use crate::collision::Obstacle;
use nalgebra::{Isometry3, Point3};

/// An object: feature points in its own frame, where it is, and how a
/// parallel-jaw gripper holds it: the handle frame (where the jaw frame
/// should meet it, `y` across the jaws) and its width there.
#[derive(Debug, Clone)]
pub struct Object {
    /// Its name in reports and as an obstacle.
    pub name: String,
    /// Feature points in the object frame.
    pub points: Vec<Point3<f64>>,
    /// Where it is: its true pose in the world.
    pub world_T_obj: Isometry3<f64>,
    /// The handle frame in the object frame.
    pub obj_T_handle: Isometry3<f64>,
    /// Width across the jaws at the handle, m (0: thin).
    pub width: f64,
}

impl Object {
    /// An object called "object" at the world origin, its handle at its
    /// origin, thin. Errors without points.
    pub fn new(points: Vec<Point3<f64>>) -> Result<Self, SceneError> {
        if points.is_empty() {
            return Err(SceneError::Object("no points".into()));
        }
        Ok(Object {
            name: "object".into(),
            points,
            world_T_obj: Isometry3::identity(),
            obj_T_handle: Isometry3::identity(),
            width: 0.0,
        })
    }

    /// The feature points in the world.
    pub fn world_points(&self) -> Vec<Point3<f64>> {
        self.points.iter().map(|p| self.world_T_obj * p).collect()
    }

    /// The handle frame in the world.
    pub fn world_T_handle(&self) -> Isometry3<f64> {
        self.world_T_obj * self.obj_T_handle
    }

    /// Its shape for lines of sight and contacts: the box around its points,
    /// grown by `padding` (m).
    pub fn obstacle(&self, name: impl Into<String>, padding: f64) -> Result<Obstacle, SceneError> {
        Obstacle::bounding_box(name.into(), &self.world_T_obj, &self.points, padding)
            .map_err(|e| SceneError::Object(e.to_string()))
    }
}
