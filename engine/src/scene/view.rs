//! What a run's cell was, for people to look at: the recording, the HTML
//! report and the camera-placement frames draw it. It is the truth (true
//! camera poses, true kinematics), read after the run; the controller is
//! never given it.

use super::{Arm, Carrier, CellCamera, Held, Object, Scene};
use crate::collision::Obstacle;
use crate::gripper::ParallelJaw;
use crate::markers::Markers;
use crate::robot::RobotModel;
use crate::world::Sensor;
use nalgebra::Isometry3;
use std::sync::Arc;

/// A run's cell as it stood when the run began.
///
/// Per cycle, the run's trace gives the rest: the gripper's pose
/// (`TraceRow::world_p_grip`), the joints (`ServoRun::trace_joints`) and each
/// camera's marker pixels (`ServoRun::images`).
#[derive(Debug, Clone)]
pub struct CellView {
    /// The cameras as they truly are (pose, intrinsics, distortion), in the
    /// order of the run's image traces.
    pub cameras: Vec<Sensor>,
    /// The arm, if the markers ride on one.
    pub arm: Option<ArmView>,
    /// The markers as they truly are, gripper (marker) frame.
    pub markers: Markers,
    /// The fixed obstacles, world frame.
    pub obstacles: Vec<Obstacle>,
    /// What the gripper held through the run.
    pub held: Option<Held>,
    /// The free objects where they rested at the start (the run's
    /// `free_objects` gives where they ended).
    pub free: Vec<Object>,
    /// Where the set-point truly puts the gripper, when it is known.
    pub world_T_goal: Option<Isometry3<f64>>,
}

/// The arm of a [`CellView`].
#[derive(Debug, Clone)]
pub struct ArmView {
    /// The true kinematics (what the world moved).
    pub model: Arc<RobotModel>,
    /// Where the base stands in the world.
    pub world_T_base: Isometry3<f64>,
    /// The marker (gripper) frame on the tip.
    pub tip_T_grip: Isometry3<f64>,
    /// The jaws on the tip.
    pub gripper: ParallelJaw,
}

impl ArmView {
    fn of(arm: &Arm) -> Self {
        ArmView {
            model: arm.truth.clone(),
            world_T_base: arm.world_T_base,
            tip_T_grip: arm.tip_T_grip,
            gripper: arm.gripper,
        }
    }
}

impl CellView {
    /// The view of `scene` before it runs towards `world_T_goal`.
    pub(super) fn of_scene(scene: &Scene<'_>, world_T_goal: Option<Isometry3<f64>>) -> Option<Self> {
        let (arm, markers, held) = match scene.carrier {
            Carrier::Free(hand) => (None, hand.markers.truth.clone(), None),
            Carrier::Arm(arm) => (Some(ArmView::of(arm)), arm.markers.as_ref()?.truth.clone(), arm.held.clone()),
        };
        Some(CellView {
            cameras: scene.cameras.iter().map(|c: &CellCamera| c.truth).collect(),
            arm,
            markers,
            obstacles: scene.obstacles.clone(),
            held,
            free: scene.free.clone(),
            world_T_goal,
        })
    }

    /// The view of an arm's open-loop move (no camera) among `obstacles`
    /// and `free`.
    pub(super) fn of_move(arm: &Arm, markers: Markers, obstacles: &[Obstacle], free: &[Object]) -> Self {
        CellView {
            cameras: Vec::new(),
            arm: Some(ArmView::of(arm)),
            markers,
            obstacles: obstacles.to_vec(),
            held: arm.held.clone(),
            free: free.to_vec(),
            world_T_goal: None,
        }
    }
}
