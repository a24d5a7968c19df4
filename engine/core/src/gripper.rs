//! A parallel-jaw gripper, and whether closing it catches an object: the
//! world's physics of a grasp (the controller never runs it).
//!
//! Frames. The **jaw frame** `J` sits between the open fingertip pads, at
//! half their depth: `z` the approach axis (out of the hand, towards the
//! object), `y` the closing axis, `x` along the pads. An object's **handle**
//! `H` is the frame the jaw frame should meet at the grasp, `y` across its
//! `width`.
//!
//! ```text
//! d = J_T_H translation, a = angle(J, H) modulo the jaws' half-turn about z
//! caught  if  width <= opening
//!         and |d_y| <= (opening - width) / 2     fits between the open jaws
//!         and |d_x| <= pad_width / 2             on the pads
//!         and |d_z| <= jaw_depth / 2             deep enough, not beyond
//!         and a <= angle_tolerance
//! held:   the jaws centre the handle on the closing axis (d_y -> 0)
//! ```
//!
//! ## Its solids, for contacts
//!
//! Two fingers and a palm, boxes in the jaw frame ([`ParallelJaw::solids`]),
//! with the jaws open by `gap` (the opening, or the held object's width):
//!
//! ```text
//! finger:  pad_width x finger_thickness x finger_length,
//!          centre (0, +-(gap + finger_thickness) / 2, (jaw_depth - finger_length) / 2)
//!          (the pads' tips at z = jaw_depth / 2)
//! palm:    palm_width x (opening + 2 finger_thickness) x L, from the fingers'
//!          root back to the tip frame's origin (L = its depth there; none
//!          when the tip frame is not behind the fingers)
//! ```

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

/// Errors of a gripper model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GripperError {
    /// A size or the angle tolerance not finite and `> 0`, or a non-finite
    /// jaw offset or angle.
    #[error("gripper {name} = {value}: {why}")]
    Invalid {
        /// The field's name.
        name: &'static str,
        /// Its (first bad) value.
        value: f64,
        /// The rule it breaks.
        why: &'static str,
    },
}

/// A parallel-jaw gripper. Script option maps and robot sidecars
/// (`"gripper": {...}`) deserialise into it; lengths in metres.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParallelJaw {
    /// Distance between the open jaws. Default 0.08.
    pub opening: f64,
    /// Length of the pads along the approach axis. Default 0.02.
    pub jaw_depth: f64,
    /// Width of the pads across the closing axis. Default 0.02.
    pub pad_width: f64,
    /// Largest angle between the jaw frame and the handle, degrees.
    /// Default 10.
    pub angle_tolerance_deg: f64,
    /// The jaw frame in the arm's tip frame: origin (m) ...
    pub jaw_offset: [f64; 3],
    /// ... and roll, pitch, yaw (radians). Default: the tip frame itself.
    pub jaw_rpy: [f64; 3],
    /// Thickness of each finger across the closing axis. Default 0.01.
    pub finger_thickness: f64,
    /// Length of each finger along the approach axis, from the pads' tips
    /// back. Default 0.05.
    pub finger_length: f64,
    /// Width of the palm along the pads. Default 0.05.
    pub palm_width: f64,
}

/// One solid of a gripper ([`ParallelJaw::solids`]): a box.
#[derive(Debug, Clone, PartialEq)]
pub struct JawSolid {
    /// "left finger", "right finger" or "palm".
    pub name: &'static str,
    /// The box's centre frame in the arm's tip frame.
    pub tip_T_box: Isometry3<f64>,
    /// Full side lengths, m.
    pub size: Vector3<f64>,
}

impl Default for ParallelJaw {
    fn default() -> Self {
        ParallelJaw {
            opening: 0.08,
            jaw_depth: 0.02,
            pad_width: 0.02,
            angle_tolerance_deg: 10.0,
            jaw_offset: [0.0; 3],
            jaw_rpy: [0.0; 3],
            finger_thickness: 0.01,
            finger_length: 0.05,
            palm_width: 0.05,
        }
    }
}

/// What closing the jaws did.
#[derive(Debug, Clone, PartialEq)]
pub struct Catch {
    /// Whether every check of the module doc passed: the object is held.
    pub grasped: bool,
    /// Handle offsets from the jaw centre (mm): along the closing axis,
    /// along the pads (lateral), along the approach axis (depth).
    pub closing_mm: f64,
    /// Signed offset along the pads (jaw `x`), mm.
    pub lateral_mm: f64,
    /// Signed offset along the approach axis (jaw `z`, positive beyond the
    /// jaw centre), mm.
    pub depth_mm: f64,
    /// Angle between the jaw frame and the handle (degrees).
    pub angle_deg: f64,
    /// Why it failed, or how far off it held ("held 1.2 mm off centre").
    pub detail: String,
    /// When grasped: the object's frame in the jaw frame, once centred.
    pub jaw_T_handle: Isometry3<f64>,
}

impl ParallelJaw {
    /// Rejects non-finite or non-positive sizes.
    pub fn validate(&self) -> Result<(), GripperError> {
        let positive = [
            ("opening", self.opening),
            ("jaw_depth", self.jaw_depth),
            ("pad_width", self.pad_width),
            ("angle_tolerance_deg", self.angle_tolerance_deg),
            ("finger_thickness", self.finger_thickness),
            ("finger_length", self.finger_length),
            ("palm_width", self.palm_width),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(GripperError::Invalid { name, value, why: "must be finite and > 0" });
            }
        }
        for (name, v) in [("jaw_offset", self.jaw_offset), ("jaw_rpy", self.jaw_rpy)] {
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return Err(GripperError::Invalid { name, value: *x, why: "must be finite" });
            }
        }
        Ok(())
    }

    /// `tip_T_jaw`.
    pub fn tip_T_jaw(&self) -> Isometry3<f64> {
        let [x, y, z] = self.jaw_offset;
        let [r, p, w] = self.jaw_rpy;
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, p, w))
    }

    /// The fingers and the palm with the jaws `gap` apart (module doc), in
    /// the tip frame: what is checked for contacts with the cell.
    pub fn solids(&self, gap: f64) -> Vec<JawSolid> {
        let tip_T_jaw = self.tip_T_jaw();
        let (t, len) = (self.finger_thickness, self.finger_length);
        let z_finger = (self.jaw_depth - len) / 2.0;
        let finger = |name, side: f64| JawSolid {
            name,
            tip_T_box: tip_T_jaw * Translation3::new(0.0, side * (gap + t) / 2.0, z_finger),
            size: Vector3::new(self.pad_width, t, len),
        };
        let mut out = vec![finger("left finger", 1.0), finger("right finger", -1.0)];
        // The palm: from the fingers' root back to the tip frame's origin.
        let root = self.jaw_depth / 2.0 - len;
        let tip_in_jaw = tip_T_jaw.inverse().translation.vector.z;
        let palm = root - tip_in_jaw;
        if palm > 1e-3 {
            out.push(JawSolid {
                name: "palm",
                tip_T_box: tip_T_jaw * Translation3::new(0.0, 0.0, root - palm / 2.0),
                size: Vector3::new(self.palm_width, self.opening + 2.0 * t, palm),
            });
        }
        out
    }

    /// Closes the jaws at `world_T_jaw` on a handle at `world_T_handle`
    /// `width` wide (module doc).
    pub fn catch(&self, world_T_jaw: &Isometry3<f64>, world_T_handle: &Isometry3<f64>, width: f64) -> Catch {
        let jaw_T_handle = world_T_jaw.inverse() * world_T_handle;
        let d = jaw_T_handle.translation.vector;
        // The jaws are symmetric under a half-turn about the approach axis.
        let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        let rot = jaw_T_handle.rotation;
        let angle = rot.angle().min((flip * rot).angle()).to_degrees();
        let (closing, lateral, depth) = (d.y * 1e3, d.x * 1e3, d.z * 1e3);
        let free_mm = (self.opening - width) / 2.0 * 1e3;
        let checks = [
            (
                width <= self.opening,
                format!("the object is {:.1} mm wide; the jaws open {:.1} mm", width * 1e3, self.opening * 1e3),
            ),
            (
                closing.abs() <= free_mm,
                format!(
                    "object {:.1} mm off the jaw centre along the closing axis; tolerance {free_mm:.1} mm",
                    closing.abs()
                ),
            ),
            (
                lateral.abs() <= self.pad_width / 2.0 * 1e3,
                format!(
                    "object {:.1} mm off the jaw centre along the pads; tolerance {:.1} mm",
                    lateral.abs(),
                    self.pad_width / 2.0 * 1e3
                ),
            ),
            (
                depth.abs() <= self.jaw_depth / 2.0 * 1e3,
                format!(
                    "object {:.1} mm {} the jaw centre along the approach axis; tolerance {:.1} mm",
                    depth.abs(),
                    if depth > 0.0 { "beyond" } else { "short of" },
                    self.jaw_depth / 2.0 * 1e3
                ),
            ),
            (
                angle <= self.angle_tolerance_deg,
                format!("object turned {angle:.1} deg from the jaws; tolerance {:.1} deg", self.angle_tolerance_deg),
            ),
        ];
        let failed: Vec<String> = checks.iter().filter(|(ok, _)| !ok).map(|(_, why)| why.clone()).collect();
        let grasped = failed.is_empty();
        let detail = if grasped {
            format!(
                "held {:.1} mm off the pad centre, {:.1} mm deep off centre, turned {angle:.1} deg",
                lateral.abs(),
                depth.abs()
            )
        } else {
            failed.join("; ")
        };
        let centred = Isometry3::from_parts(Translation3::new(d.x, 0.0, d.z), rot);
        Catch {
            grasped,
            closing_mm: closing,
            lateral_mm: lateral,
            depth_mm: depth,
            angle_deg: angle,
            detail,
            jaw_T_handle: centred,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64, z: f64, yaw_deg: f64) -> Isometry3<f64> {
        Isometry3::new(Vector3::new(x, y, z), Vector3::z() * yaw_deg.to_radians())
    }

    #[test]
    fn catches_within_each_tolerance_and_names_the_one_it_misses() {
        let g = ParallelJaw::default();
        let jaw = Isometry3::new(Vector3::new(0.3, 0.1, 0.2), Vector3::new(3.0, 0.2, 0.1));
        // Offsets just inside each tolerance (40 mm wide: 20 mm free per side).
        let ok = g.catch(&jaw, &(jaw * at(0.0095, -0.0195, 0.0095, 9.0)), 0.04);
        assert!(ok.grasped, "{}", ok.detail);
        assert!((ok.closing_mm + 19.5).abs() < 1e-9 && (ok.lateral_mm - 9.5).abs() < 1e-9);
        // Centred on the closing axis once held.
        assert!(ok.jaw_T_handle.translation.vector.y.abs() < 1e-12);
        let cases = [
            (at(0.0, 0.0205, 0.0, 0.0), "closing axis; tolerance 20.0 mm"),
            (at(0.0105, 0.0, 0.0, 0.0), "along the pads; tolerance 10.0 mm"),
            (at(0.0, 0.0, 0.012, 0.0), "12.0 mm beyond the jaw centre"),
            (at(0.0, 0.0, -0.012, 0.0), "12.0 mm short of the jaw centre"),
            (at(0.0, 0.0, 0.0, 12.0), "turned 12.0 deg"),
        ];
        for (offset, why) in cases {
            let c = g.catch(&jaw, &(jaw * offset), 0.04);
            assert!(!c.grasped && c.detail.contains(why), "{why}: {}", c.detail);
        }
        let wide = g.catch(&jaw, &jaw, 0.09);
        assert!(!wide.grasped && wide.detail.contains("90.0 mm wide"), "{}", wide.detail);
        // The half-turn about the approach axis is the same grasp.
        assert!(g.catch(&jaw, &(jaw * at(0.0, 0.0, 0.0, 178.0)), 0.04).grasped);
    }

    #[test]
    fn solids_straddle_the_gap_and_reach_back_to_the_tip() {
        let g = ParallelJaw { jaw_offset: [0.0, 0.0, 0.15], ..ParallelJaw::default() };
        let s = g.solids(0.04);
        assert_eq!(s.iter().map(|s| s.name).collect::<Vec<_>>(), ["left finger", "right finger", "palm"]);
        let tip_T_jaw = g.tip_T_jaw();
        // Inner faces 20 mm either side of the jaw centre; pads' tips at
        // half the jaw depth beyond it.
        for (solid, side) in s[..2].iter().zip([1.0, -1.0]) {
            let c = tip_T_jaw.inverse() * solid.tip_T_box;
            let inner = c.translation.vector.y - side * solid.size.y / 2.0;
            assert!((inner - side * 0.02).abs() < 1e-12, "{inner}");
            assert!((c.translation.vector.z + solid.size.z / 2.0 - g.jaw_depth / 2.0).abs() < 1e-12);
        }
        // The palm ends at the tip frame's origin and meets the fingers' root.
        let palm = &s[2];
        assert!((palm.tip_T_box.translation.vector.z - palm.size.z / 2.0).abs() < 1e-12);
        let root = tip_T_jaw * nalgebra::Point3::new(0.0, 0.0, g.jaw_depth / 2.0 - g.finger_length);
        assert!((palm.tip_T_box.translation.vector.z + palm.size.z / 2.0 - root.z).abs() < 1e-12);
        // A jaw frame at the tip (the Panda's TCP): fingers only.
        assert_eq!(ParallelJaw::default().solids(0.08).len(), 2);
    }

    #[test]
    fn invalid_sizes_are_refused() {
        let g = ParallelJaw { opening: -0.01, ..ParallelJaw::default() };
        assert!(g.validate().unwrap_err().to_string().contains("opening"));
        let g = ParallelJaw { jaw_offset: [0.0, f64::NAN, 0.0], ..ParallelJaw::default() };
        assert!(g.validate().is_err());
        assert!(ParallelJaw::default().validate().is_ok());
    }
}
