//! Why a controller cannot start: misuse, not outcomes (an outcome is a
//! [`vgrasp_core::signals::Stop`]).

use vgrasp_core::pose::PoseError;
use vgrasp_core::servo::ServoError;

/// Errors that stop a controller from starting (misuse, not outcomes).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// A setting is not finite and positive, or `max_steps` is not between 1
    /// and [`MAX_STEPS`](crate::MAX_STEPS).
    #[error("invalid setting {name} = {value}: {why}")]
    InvalidSetting {
        /// The setting's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What the value must be.
        why: &'static str,
    },
    /// No camera, more than [`MAX_CAMERAS`](crate::MAX_CAMERAS), or not one first image per camera.
    #[error("{cameras} cameras: need 1 to {max}, each with a set-point and a first image")]
    Cameras {
        /// Cameras in the setup.
        cameras: usize,
        /// [`MAX_CAMERAS`](crate::MAX_CAMERAS).
        max: usize,
    },
    /// A camera's set-point does not have one pixel per marker of the model.
    #[error("set-point has {got} points but the gripper has {expected} markers")]
    SetpointSize {
        /// Pixels in the set-point.
        got: usize,
        /// Markers in the nominal model.
        expected: usize,
    },
    /// The pose estimator could not be built on the nominal marker model.
    #[error("pose estimation: {0}")]
    Pose(PoseError),
    /// The initial gripper pose (`D^gc`) could not be estimated from a camera's
    /// first image.
    #[error("the initial gripper pose could not be estimated from the image of camera {camera}: {source}")]
    InitialPose {
        /// Index of the camera.
        camera: usize,
        /// Why the estimate failed.
        source: PoseError,
    },
    /// A Jacobian mode needs the goal pose, and the pose fitted to a camera's
    /// set-point failed or did not converge.
    #[error("the goal pose could not be estimated from the set-point of camera {camera}: {source}")]
    GoalPose {
        /// Index of the camera.
        camera: usize,
        /// Why the fit failed.
        source: PoseError,
    },
    /// With `pose: oracle`, a pose the run needs (the initial one, or the goal
    /// of a constant/mean Jacobian) is neither estimated nor given by the
    /// oracle.
    #[error("{what} needs the goal pose behind the set-point (pose: oracle), and this set-point has none")]
    NoGoalPose {
        /// What needed the pose.
        what: &'static str,
    },
    /// A camera's servo task could not be built at the start.
    #[error("at the start: {0}")]
    Servo(#[from] ServoError),
    /// The arm side cannot start: a bad arm setup, an arm without joint
    /// encoders (or the reverse), a move without an arm, or a joint goal of the
    /// wrong size or outside the limits. The message says which.
    #[error("{0}")]
    Arm(String),
    /// A first image does not have one pixel and one visibility flag per marker
    /// of the model.
    #[error("observation of camera {camera} has {got} markers, the model {expected}")]
    ObservationSize {
        /// Index of the camera.
        camera: usize,
        /// Pixels in the observation.
        got: usize,
        /// Markers in the nominal model.
        expected: usize,
    },
}
