//! # vgrasp-core
//!
//! The models and algorithms both sides of vgrasp's simulation share: the
//! world (crate `vgrasp-world`, the truth) and the controller (crate
//! `vgrasp-controller`, what a real one is given) each depend on this crate
//! and never on each other; `vgrasp-engine` holds the loop between them.
//!
//! ## Notation, used everywhere (code, docs and the script surface)
//!
//! * A pose is an [`nalgebra::Isometry3<f64>`] named `a_T_b`: it maps
//!   coordinates expressed in frame `b` to coordinates in frame `a`
//!   (`p_a = a_T_b * p_b`). So `cam_T_grip` is the gripper's pose seen from the
//!   camera, `world_T_cam` the camera's pose in the world.
//! * Points carry their frame as a suffix: `p_cam`, `p_grip`, `p_world`.
//! * A screw (twist) is a 6-vector `[v; w]`, **linear part first**.
//! * Camera frames: `z` along the optical axis (forward), `x` to the right of
//!   the image (growing `u`), `y` down (growing `v`).
//! * `F_g^0` is the gripper frame at the start of a servo run, `F_c^0` the
//!   (fixed) camera frame, as in the paper's section 3.1.
//!
//! Modules are named after the concept they hold: [`camera`], [`se3`],
//! [`projective`] (F, triangulation, 4x4 homographies, calibration-free
//! point transfer), [`pose`] (2D-3D pose estimation per control cycle),
//! [`servo`] (the image Jacobian and control law), [`gripper`] (a
//! parallel-jaw gripper and whether it catches an object), [`robot`] (URDF chains,
//! forward kinematics, Jacobian, limits), [`resolve`] (screw to joint rates
//! under limits, a QP), [`collision`] (link shapes vs obstacles, closest
//! pair, velocity dampers; parry), [`lm`] (the one Levenberg-Marquardt
//! driver of pose, projective refinements and bundle adjustment),
//! [`markers`], [`random`] (named random streams per purpose), [`stats`]
//! (medians and quantiles), [`signals`] (what passes between world and
//! controller).

// Frame names keep their capital T (`cam_T_grip`), as Drake keeps `X_WE`.
#![allow(non_snake_case)]
#![warn(missing_docs)]

pub mod camera;
pub mod collision;
pub mod gripper;
pub mod image;
pub mod lm;
pub mod markers;
pub mod pose;
pub mod projective;
pub mod random;
pub mod resolve;
pub mod robot;
pub mod se3;
pub mod servo;
pub mod signals;
pub mod stats;
#[cfg(test)]
mod testing;

pub use nalgebra;
