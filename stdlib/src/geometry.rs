//! Poses and rotations in scripts: `pose`, `rpy`, `rxyz`, `axis_angle`, `deg`.
//!
//! ```rhai
//! let goal = pose([0.0, 0.0, 1.0], rpy(deg(10), deg(-20), deg(15)));
//! let start = goal.rotated([1, 1, 1], deg(30)).translated([0, 0, 0.7]);
//! ```

use crate::convert::{error, finite, float_array, vec3, Fallible};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion};
use rhai::{Array, Dynamic, Engine};

/// A rigid pose `a_T_b` (script type `Pose`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose(pub Isometry3<f64>);

/// A rotation (script type `Rotation`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation(pub UnitQuaternion<f64>);

fn axis(a: &Array, what: &str) -> Fallible<Unit<nalgebra::Vector3<f64>>> {
    let v = vec3(a, what)?;
    Unit::try_new(v, 1e-12).ok_or_else(|| error(format!("{what}: the rotation axis is zero")))
}

/// Fixed-axis roll-pitch-yaw (URDF convention): `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rpy(roll: f64, pitch: f64, yaw: f64) -> Rotation {
    Rotation(UnitQuaternion::from_euler_angles(roll, pitch, yaw))
}

/// Moving-axis x-y-z angles (ViSP's `vpRxyzVector`): `R = Rx(x) Ry(y) Rz(z)`.
pub fn rxyz(x: f64, y: f64, z: f64) -> Rotation {
    let r = |axis, a| UnitQuaternion::from_axis_angle(&axis, a);
    Rotation(r(nalgebra::Vector3::x_axis(), x) * r(nalgebra::Vector3::y_axis(), y) * r(nalgebra::Vector3::z_axis(), z))
}

/// Registers the `Pose` and `Rotation` types with `pose`, `rpy`, `rxyz`, `axis_angle`, `deg` (deg to rad),
/// composition `*`, `inverse`, `rotated`, `translated`, `apply`, `distance_to` (m), `angle_to` (rad) and getters.
pub fn register(engine: &mut Engine) {
    engine
        .register_type_with_name::<Pose>("Pose")
        .register_type_with_name::<Rotation>("Rotation")
        .register_fn("deg", |x: Dynamic| -> Fallible<f64> { Ok(finite(&x, "deg")?.to_radians()) })
        .register_fn("rpy", |r: Dynamic, p: Dynamic, y: Dynamic| -> Fallible<Rotation> {
            Ok(rpy(finite(&r, "rpy roll")?, finite(&p, "rpy pitch")?, finite(&y, "rpy yaw")?))
        })
        .register_fn("rxyz", |x: Dynamic, y: Dynamic, z: Dynamic| -> Fallible<Rotation> {
            Ok(rxyz(finite(&x, "rxyz x")?, finite(&y, "rxyz y")?, finite(&z, "rxyz z")?))
        })
        .register_fn("axis_angle", |a: Array, angle: Dynamic| -> Fallible<Rotation> {
            Ok(Rotation(UnitQuaternion::from_axis_angle(&axis(&a, "axis_angle")?, finite(&angle, "axis_angle")?)))
        })
        .register_fn("pose", |xyz: Array| -> Fallible<Pose> {
            Ok(Pose(Isometry3::from_parts(Translation3::from(vec3(&xyz, "pose")?), UnitQuaternion::identity())))
        })
        .register_fn("pose", |xyz: Array, r: Rotation| -> Fallible<Pose> {
            Ok(Pose(Isometry3::from_parts(Translation3::from(vec3(&xyz, "pose")?), r.0)))
        })
        .register_fn("*", |a: Pose, b: Pose| Pose(a.0 * b.0))
        .register_fn("*", |a: Rotation, b: Rotation| Rotation(a.0 * b.0))
        .register_fn("inverse", |p: &mut Pose| Pose(p.0.inverse()))
        .register_fn("inverse", |r: &mut Rotation| Rotation(r.0.inverse()))
        // World-frame rotation about the pose's own origin.
        .register_fn("rotated", |p: &mut Pose, a: Array, angle: Dynamic| -> Fallible<Pose> {
            let q = UnitQuaternion::from_axis_angle(&axis(&a, "rotated")?, finite(&angle, "rotated")?);
            Ok(Pose(Isometry3::from_parts(p.0.translation, q * p.0.rotation)))
        })
        // World-frame translation.
        .register_fn("translated", |p: &mut Pose, v: Array| -> Fallible<Pose> {
            let mut out = p.0;
            out.translation.vector += vec3(&v, "translated")?;
            Ok(Pose(out))
        })
        .register_fn("apply", |p: &mut Pose, v: Array| -> Fallible<Array> {
            let q = p.0 * Point3::from(vec3(&v, "apply")?);
            Ok(float_array([q.x, q.y, q.z]))
        })
        .register_get("translation", |p: &mut Pose| {
            let t = p.0.translation.vector;
            float_array([t.x, t.y, t.z])
        })
        .register_get("rotation", |p: &mut Pose| Rotation(p.0.rotation))
        // Distance between the origins (m) and angle between the
        // orientations (rad) of two poses.
        .register_fn("distance_to", |p: &mut Pose, q: Pose| (p.0.translation.vector - q.0.translation.vector).norm())
        .register_fn("angle_to", |p: &mut Pose, q: Pose| p.0.rotation.angle_to(&q.0.rotation))
        .register_get("rpy", |r: &mut Rotation| {
            let (a, b, c) = r.0.euler_angles();
            float_array([a, b, c])
        })
        .register_get("angle", |r: &mut Rotation| r.0.angle())
        .register_fn("matrix", |p: &mut Pose| {
            let m = p.0.to_homogeneous();
            (0..4).map(|i| Dynamic::from_array(float_array((0..4).map(|j| m[(i, j)])))).collect::<Array>()
        })
        .register_fn("to_string", |p: &mut Pose| pose_string(&p.0))
        .register_fn("to_debug", |p: &mut Pose| pose_string(&p.0))
        .register_fn("to_string", |r: &mut Rotation| rotation_string(&r.0))
        .register_fn("to_debug", |r: &mut Rotation| rotation_string(&r.0));
}

fn rotation_string(q: &UnitQuaternion<f64>) -> String {
    let (r, p, y) = q.euler_angles();
    format!("rpy({:.4}, {:.4}, {:.4})", r, p, y)
}

fn pose_string(p: &Isometry3<f64>) -> String {
    let t = p.translation.vector;
    format!("pose([{:.4}, {:.4}, {:.4}], {})", t.x, t.y, t.z, rotation_string(&p.rotation))
}
