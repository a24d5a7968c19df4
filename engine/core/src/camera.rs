//! Pinhole cameras: intrinsics, poses, projection to pixels, the image
//! rectangle, and seeded Gaussian pixel noise.
//!
//! Projection (paper eqs. 4-5, skewless pinhole):
//!
//! ```text
//! u = fx x / z + cx,    v = fy y / z + cy       (x, y, z) in the camera frame
//! ```
//!
//! The paper writes `fx, fy, cx, cy` as `alpha_u, alpha_v, u_0, v_0`.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Points closer than this to the camera plane (metres along the optical
/// axis) do not project: they are reported as behind the camera.
pub const MIN_DEPTH: f64 = 1e-6;

/// Errors from camera construction and projection.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// An intrinsic parameter (or a distortion coefficient) out of range: a
    /// focal length or image size not finite and `> 0`, or a non-finite
    /// principal point or `k1, k2`.
    #[error("invalid intrinsics: {what} = {value} ({why})")]
    InvalidIntrinsics {
        /// The parameter's name (`"fx"`, `"cx"`, `"k1"`, ...).
        what: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        why: &'static str,
    },
    /// A point with camera-frame depth `z <= MIN_DEPTH` (or NaN) was projected.
    #[error("point at depth z = {z:.6} m is at or behind the camera plane")]
    BehindCamera {
        /// The point's depth along the optical axis, m.
        z: f64,
    },
    /// [`Camera::look_at`] with `eye == target` (or non-finite), or an `up`
    /// with no usable fallback.
    #[error("degenerate look-at: {why}")]
    DegenerateLookAt {
        /// What is degenerate.
        why: &'static str,
    },
    /// A pixel noise standard deviation that is negative or not finite.
    #[error("invalid pixel noise sigma {sigma} (must be finite and >= 0)")]
    InvalidNoise {
        /// The standard deviation given, px.
        sigma: f64,
    },
}

/// Pinhole intrinsics in pixels, plus the image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Horizontal focal length in pixels (`alpha_u`).
    pub fx: f64,
    /// Vertical focal length in pixels (`alpha_v`).
    pub fy: f64,
    /// Principal point, horizontal (`u_0`).
    pub cx: f64,
    /// Principal point, vertical (`v_0`).
    pub cy: f64,
    /// Image width in pixels; valid `u` are in `[0, width)`.
    pub width: f64,
    /// Image height in pixels; valid `v` are in `[0, height)`.
    pub height: f64,
}

impl Intrinsics {
    /// The paper's simulated camera: `au = 1500, av = 1000, u0 = v0 = 256`, 512x512.
    pub const PAPER: Intrinsics =
        Intrinsics { fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512.0, height: 512.0 };

    /// Validated constructor: focal lengths and image size positive and finite,
    /// principal point finite.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: f64, height: f64) -> Result<Self, CameraError> {
        let i = Intrinsics { fx, fy, cx, cy, width, height };
        i.validate()?;
        Ok(i)
    }

    /// Checks the invariants [`Intrinsics::new`] enforces.
    pub fn validate(&self) -> Result<(), CameraError> {
        for (what, value) in [("fx", self.fx), ("fy", self.fy), ("width", self.width), ("height", self.height)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::InvalidIntrinsics { what, value, why: "must be finite and > 0" });
            }
        }
        for (what, value) in [("cx", self.cx), ("cy", self.cy)] {
            if !value.is_finite() {
                return Err(CameraError::InvalidIntrinsics { what, value, why: "must be finite" });
            }
        }
        Ok(())
    }

    /// The calibration matrix `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a point given in this camera's frame to pixels (eqs. 4-5).
    /// Errors if `z <= MIN_DEPTH` (at or behind the camera plane).
    #[inline]
    pub fn project(&self, p_cam: &Point3<f64>) -> Result<Vector2<f64>, CameraError> {
        let z = p_cam.z;
        if !(z > MIN_DEPTH) {
            return Err(CameraError::BehindCamera { z });
        }
        Ok(Vector2::new(self.fx * p_cam.x / z + self.cx, self.fy * p_cam.y / z + self.cy))
    }

    /// Whether a pixel lies inside the image rectangle `[0, width) x [0, height)`.
    #[inline]
    pub fn contains(&self, px: &Vector2<f64>) -> bool {
        px.x >= 0.0 && px.x < self.width && px.y >= 0.0 && px.y < self.height
    }
}

/// A camera: intrinsics and its pose `world_T_cam` in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The pinhole intrinsics, px.
    pub intrinsics: Intrinsics,
    /// The camera frame in the world: maps camera-frame points to world ones
    /// (`z` the optical axis, `x` image right, `y` image down).
    pub world_T_cam: Isometry3<f64>,
}

impl Camera {
    /// A camera at the world origin, looking down the world `z` axis (the
    /// world frame *is* the camera frame), as in the paper's simulations.
    pub fn new(intrinsics: Intrinsics) -> Self {
        Camera { intrinsics, world_T_cam: Isometry3::identity() }
    }

    /// Places the camera at `eye` looking at `target`, with the image's "up"
    /// (`-y` of the camera) as close as possible to `up` (world coordinates).
    ///
    /// If the viewing direction is parallel to `up`, the world `x` axis is
    /// used as "up" instead (a camera looking straight down is common), and
    /// if that is parallel too, the world `y` axis. Errors if `eye == target`.
    pub fn look_at(
        intrinsics: Intrinsics,
        eye: &Point3<f64>,
        target: &Point3<f64>,
        up: &Vector3<f64>,
    ) -> Result<Self, CameraError> {
        let d = target - eye;
        if !(d.norm() > 1e-12) || !d.iter().all(|c| c.is_finite()) {
            return Err(CameraError::DegenerateLookAt { why: "eye and target coincide (or are not finite)" });
        }
        let z = d.normalize();
        let candidates = [*up, Vector3::x(), Vector3::y()];
        let x = candidates
            .iter()
            .map(|u| z.cross(u))
            .find(|x| x.norm() > 1e-9 * z.norm())
            .ok_or(CameraError::DegenerateLookAt { why: "up vector is zero or parallel to the view" })?
            .normalize();
        let y = z.cross(&x);
        let world_R_cam = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Ok(Camera {
            intrinsics,
            world_T_cam: Isometry3::from_parts(
                Translation3::from(eye.coords),
                UnitQuaternion::from_rotation_matrix(&world_R_cam),
            ),
        })
    }

    /// Projects a world point to pixels.
    pub fn project_world(&self, p_world: &Point3<f64>) -> Result<Vector2<f64>, CameraError> {
        self.intrinsics.project(&self.world_T_cam.inverse_transform_point(p_world))
    }

    /// The 3x4 projection matrix `P = K [R | t]` with `(R, t) = cam_T_world`.
    pub fn projection_matrix(&self) -> nalgebra::Matrix3x4<f64> {
        let cam_T_world = self.world_T_cam.inverse().to_homogeneous();
        self.intrinsics.matrix() * cam_T_world.fixed_view::<3, 4>(0, 0)
    }
}

/// Radial lens distortion (Brown's model, two terms) of a real lens: the
/// world renders through it, the pinhole controller ignores it.
///
/// ```text
/// (x, y) = (X / Z, Y / Z),   r^2 = x^2 + y^2
/// (x_d, y_d) = (1 + k1 r^2 + k2 r^4) (x, y)
/// u = fx x_d + cx,   v = fy y_d + cy
/// ```
///
/// `k1, k2` are dimensionless (normalised image coordinates); a typical
/// industrial lens has `|k1| < 0.3`. Both zero (the default) is the pinhole.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    /// The `r^2` coefficient, dimensionless.
    pub k1: f64,
    /// The `r^4` coefficient, dimensionless.
    pub k2: f64,
}

impl Distortion {
    /// Validated: both coefficients finite.
    pub fn new(k1: f64, k2: f64) -> Result<Self, CameraError> {
        for (what, value) in [("k1", k1), ("k2", k2)] {
            if !value.is_finite() {
                return Err(CameraError::InvalidIntrinsics { what, value, why: "must be finite" });
            }
        }
        Ok(Distortion { k1, k2 })
    }

    /// Whether `k1 = k2 = 0`: the pinhole, no distortion.
    pub fn is_none(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0
    }

    /// Projects a camera-frame point through `k` and this distortion.
    #[inline]
    pub fn project(&self, k: &Intrinsics, p_cam: &Point3<f64>) -> Result<Vector2<f64>, CameraError> {
        let z = p_cam.z;
        if !(z > MIN_DEPTH) {
            return Err(CameraError::BehindCamera { z });
        }
        let (x, y) = (p_cam.x / z, p_cam.y / z);
        let r2 = x * x + y * y;
        let f = 1.0 + r2 * (self.k1 + self.k2 * r2);
        Ok(Vector2::new(k.fx * f * x + k.cx, k.fy * f * y + k.cy))
    }
}

/// Independent zero-mean Gaussian noise on each pixel coordinate.
#[derive(Debug, Clone, Copy)]
pub struct PixelNoise {
    normal: Option<Normal<f64>>,
}

impl PixelNoise {
    /// Noise of standard deviation `sigma` pixels (0 for none).
    pub fn new(sigma: f64) -> Result<Self, CameraError> {
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(CameraError::InvalidNoise { sigma });
        }
        let normal = if sigma > 0.0 { Some(Normal::new(0.0, sigma).expect("sigma checked")) } else { None };
        Ok(PixelNoise { normal })
    }

    /// No noise.
    pub fn none() -> Self {
        PixelNoise { normal: None }
    }

    /// The standard deviation in pixels.
    pub fn sigma(&self) -> f64 {
        self.normal.map_or(0.0, |n| n.std_dev())
    }

    /// Adds a noise sample to `px`, drawing from `rng` (draws nothing when
    /// sigma is 0, so noise-free runs do not consume the random stream).
    #[inline]
    pub fn apply<R: Rng + ?Sized>(&self, rng: &mut R, px: &mut Vector2<f64>) {
        if let Some(n) = &self.normal {
            px.x += n.sample(rng);
            px.y += n.sample(rng);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distortion_is_radial_and_vanishes_at_the_centre() {
        let k = Intrinsics::PAPER;
        let d = Distortion::new(-0.2, 0.05).unwrap();
        let on_axis = Point3::new(0.0, 0.0, 2.0);
        assert_eq!(d.project(&k, &on_axis).unwrap(), k.project(&on_axis).unwrap());
        // (x, y) = (0.1, 0.2): r^2 = 0.05, factor 1 - 0.2 * 0.05 + 0.05 * 0.0025.
        let p = Point3::new(0.1, 0.2, 1.0);
        let f = 1.0 - 0.2 * 0.05 + 0.05 * 0.05 * 0.05;
        let px = d.project(&k, &p).unwrap();
        assert!((px.x - (1500.0 * 0.1 * f + 256.0)).abs() < 1e-12 && (px.y - (1000.0 * 0.2 * f + 256.0)).abs() < 1e-12);
        assert_eq!(Distortion::default().project(&k, &p).unwrap(), k.project(&p).unwrap());
        assert!(Distortion::new(f64::NAN, 0.0).is_err());
    }
    use rand::SeedableRng;

    #[test]
    fn projection_matches_the_pinhole_formula_and_matrix() {
        let cam = Camera::look_at(
            Intrinsics::new(1200.0, 1100.0, 320.0, 240.0, 640.0, 480.0).unwrap(),
            &Point3::new(1.2, 0.5, 0.8),
            &Point3::new(0.6, 0.0, 0.0),
            &Vector3::z(),
        )
        .unwrap();
        let p = Point3::new(0.55, 0.05, 0.1);
        let px = cam.project_world(&p).unwrap();
        let h = cam.projection_matrix() * p.to_homogeneous();
        assert!((Vector2::new(h.x / h.z, h.y / h.z) - px).norm() < 1e-9);
        // The target projects to the principal point.
        let c = cam.project_world(&Point3::new(0.6, 0.0, 0.0)).unwrap();
        assert!((c - Vector2::new(320.0, 240.0)).norm() < 1e-9);
    }

    #[test]
    fn look_at_keeps_world_up_at_the_top_of_the_image() {
        let cam =
            Camera::look_at(Intrinsics::PAPER, &Point3::new(-2.0, 0.0, 0.0), &Point3::origin(), &Vector3::z()).unwrap();
        let above = cam.project_world(&Point3::new(0.0, 0.0, 0.1)).unwrap();
        let left = cam.project_world(&Point3::new(0.0, 0.1, 0.0)).unwrap();
        assert!(above.y < 256.0, "world up should be image up: {above}");
        assert!(left.x < 256.0, "world +y is to the left when looking along +x: {left}");
        // Straight down still works (falls back to another up vector).
        let down = Camera::look_at(Intrinsics::PAPER, &Point3::new(0.0, 0.0, 2.0), &Point3::origin(), &Vector3::z());
        assert!(down.is_ok());
        let same = Camera::look_at(Intrinsics::PAPER, &Point3::origin(), &Point3::origin(), &Vector3::z());
        assert!(matches!(same, Err(CameraError::DegenerateLookAt { .. })));
    }

    #[test]
    fn behind_and_outside() {
        let k = Intrinsics::PAPER;
        assert!(matches!(k.project(&Point3::new(0.0, 0.0, -1.0)), Err(CameraError::BehindCamera { .. })));
        assert!(matches!(k.project(&Point3::new(0.0, 0.0, 0.0)), Err(CameraError::BehindCamera { .. })));
        assert!(k.project(&Point3::new(0.0, 0.0, f64::NAN)).is_err());
        assert!(k.contains(&Vector2::new(0.0, 511.9)));
        assert!(!k.contains(&Vector2::new(512.0, 10.0)));
        assert!(!k.contains(&Vector2::new(f64::NAN, 10.0)));
        assert!(Intrinsics::new(0.0, 1.0, 0.0, 0.0, 1.0, 1.0).is_err());
        assert!(Intrinsics::new(1.0, 1.0, f64::INFINITY, 0.0, 1.0, 1.0).is_err());
    }

    #[test]
    fn noise_is_seeded_and_has_the_requested_spread() {
        let noise = PixelNoise::new(0.5).unwrap();
        let draw = |seed| {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            (0..4000)
                .map(|_| {
                    let mut p = Vector2::zeros();
                    noise.apply(&mut rng, &mut p);
                    p
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(7), draw(7));
        let s = draw(7);
        let var = s.iter().map(|p| p.norm_squared()).sum::<f64>() / (2.0 * s.len() as f64);
        assert!((var.sqrt() - 0.5).abs() < 0.02, "sigma {}", var.sqrt());
        assert!(PixelNoise::new(-1.0).is_err());
    }
}
