//! Objects a task sees and grasps.

use super::SceneError;
use crate::collision::{Obstacle, ObstacleShape};
use crate::world::physics::FreeSolid;
use nalgebra::{Isometry3, Point3, Vector3};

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
    /// Its solid: a box of these full sides centred on the object frame
    /// (`None`: the box around its points).
    pub size: Option<Vector3<f64>>,
    /// Its mass, kg: an object with a mass is a free rigid body, which falls
    /// and settles once released (`None`: it stays where it is released).
    pub mass: Option<f64>,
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
            size: None,
            mass: None,
        })
    }

    /// Its solid: the box's centre frame in the object frame and its full
    /// sides (the given `size`, else the box around its points).
    pub fn solid(&self) -> Result<(Isometry3<f64>, Vector3<f64>), SceneError> {
        if let Some(size) = self.size {
            return Ok((Isometry3::identity(), size));
        }
        let b = Obstacle::bounding_box(self.name.clone(), &Isometry3::identity(), &self.points, 0.0)
            .map_err(|e| SceneError::Object(e.to_string()))?;
        match b.shape {
            ObstacleShape::Box { size } => Ok((b.world_T_obstacle, size)),
            _ => unreachable!("a bounding box is a box"),
        }
    }

    /// The feature points in the world.
    pub fn world_points(&self) -> Vec<Point3<f64>> {
        self.points.iter().map(|p| self.world_T_obj * p).collect()
    }

    /// The handle frame in the world.
    pub fn world_T_handle(&self) -> Isometry3<f64> {
        self.world_T_obj * self.obj_T_handle
    }

    /// Its solid's centre in the world.
    pub fn centre(&self) -> Result<Point3<f64>, SceneError> {
        let (obj_T_box, _) = self.solid()?;
        Ok(Point3::from((self.world_T_obj * obj_T_box).translation.vector))
    }

    /// It as a free rigid body where it is; errors without a mass.
    pub fn free_solid(&self) -> Result<FreeSolid, SceneError> {
        let mass = self
            .mass
            .ok_or_else(|| SceneError::Object(format!("'{}' is given as a free object but has no mass", self.name)))?;
        let (obj_T_box, size) = self.solid()?;
        Ok(FreeSolid { name: self.name.clone(), world_T_obj: self.world_T_obj, obj_T_box, size, mass })
    }

    /// Its shape for lines of sight and contacts: its solid ([`Self::solid`]),
    /// grown by `padding` (m).
    pub fn obstacle(&self, name: impl Into<String>, padding: f64) -> Result<Obstacle, SceneError> {
        let name = name.into();
        if !(padding.is_finite() && padding >= 0.0) {
            return Err(SceneError::Object(format!("'{name}': padding {padding} must be finite and >= 0")));
        }
        let (obj_T_box, size) = self.solid()?;
        let size = size.add_scalar(2.0 * padding);
        Ok(Obstacle::new(name, self.world_T_obj * obj_T_box, ObstacleShape::Box { size }))
    }
}
