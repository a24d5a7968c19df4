//! A camera of the cell: the true one the world renders through, and the
//! intrinsics the controller is told; built from a [`CameraSpec`] or a ROS
//! `camera_info` file.

use super::SceneError;
use crate::camera::{Camera, Distortion, Intrinsics, PixelNoise};
use crate::world::{Sensor, MAX_LATENCY};
use nalgebra::{Isometry3, Point3, Vector3};

/// A camera of the cell: the world's true [`Sensor`] (intrinsics, pose, lens
/// distortion, noise, latency) and the intrinsics the controller is told
/// (`None`: the truth).
#[derive(Debug, Clone, Copy)]
pub struct CellCamera {
    /// The world's true camera.
    pub truth: Sensor,
    /// The intrinsics the controller is told; `None`: the true ones.
    pub nominal: Option<Intrinsics>,
}

/// What makes a camera: intrinsics, image size, noise, lens and latency.
/// Defaults ([`CameraSpec::new`]): a 512x512 image, the principal point at
/// its centre, no noise, no distortion, no latency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraSpec {
    /// Horizontal focal length, px.
    pub fx: f64,
    /// Vertical focal length, px.
    pub fy: f64,
    /// Principal point column, px; `None`: the image centre.
    pub cx: Option<f64>,
    /// Principal point row, px; `None`: the image centre.
    pub cy: Option<f64>,
    /// Image width, px.
    pub width: f64,
    /// Image height, px.
    pub height: f64,
    /// Gaussian noise on each image coordinate, pixels.
    pub noise_px: f64,
    /// Radial lens distortion (normalised coordinates), which the pinhole
    /// controller ignores.
    pub k1: f64,
    /// The second radial coefficient (the `r^4` term), as `k1`.
    pub k2: f64,
    /// Cycles between taking an image and delivering it.
    pub latency_cycles: usize,
}

impl CameraSpec {
    /// Focal lengths `fx`, `fy` (px) and every default.
    pub fn new(fx: f64, fy: f64) -> Self {
        CameraSpec {
            fx,
            fy,
            cx: None,
            cy: None,
            width: 512.0,
            height: 512.0,
            noise_px: 0.0,
            k1: 0.0,
            k2: 0.0,
            latency_cycles: 0,
        }
    }
}

impl CellCamera {
    /// A camera at the world origin looking down its `z` axis, the
    /// controller told the truth. Errors on invalid intrinsics, noise,
    /// distortion or a latency over [`MAX_LATENCY`].
    pub fn new(spec: &CameraSpec) -> Result<Self, SceneError> {
        let cx = spec.cx.unwrap_or(spec.width / 2.0);
        let cy = spec.cy.unwrap_or(spec.height / 2.0);
        let k = Intrinsics::new(spec.fx, spec.fy, cx, cy, spec.width, spec.height)?;
        let mut truth = Sensor::new(Camera::new(k), PixelNoise::new(spec.noise_px)?);
        truth.distortion = Distortion::new(spec.k1, spec.k2)?;
        truth.latency_cycles = checked_latency(spec.latency_cycles)?;
        Ok(CellCamera { truth, nominal: None })
    }

    /// The camera the controller is told the truth about.
    pub fn exact(truth: Sensor) -> Self {
        CellCamera { truth, nominal: None }
    }

    /// The intrinsics the controller is given.
    pub fn told(&self) -> Intrinsics {
        self.nominal.unwrap_or(self.truth.camera.intrinsics)
    }

    /// The true camera.
    pub fn camera(&self) -> &Camera {
        &self.truth.camera
    }

    /// This camera placed at `world_T_cam`.
    pub fn placed(&self, world_T_cam: Isometry3<f64>) -> Self {
        let mut c = *self;
        c.truth.camera.world_T_cam = world_T_cam;
        c
    }

    /// This camera at `eye`, looking at `target`, `up` giving the image's
    /// upward direction ([`Camera::look_at`]).
    pub fn looking_at(&self, eye: &Point3<f64>, target: &Point3<f64>, up: &Vector3<f64>) -> Result<Self, SceneError> {
        let mut c = *self;
        c.truth.camera = Camera::look_at(self.truth.camera.intrinsics, eye, target, up)?;
        Ok(c)
    }

    /// This camera with `cycles` of latency.
    pub fn with_latency(&self, cycles: usize) -> Result<Self, SceneError> {
        let mut c = *self;
        c.truth.latency_cycles = checked_latency(cycles)?;
        Ok(c)
    }

    /// This camera with the controller told `told` (validated).
    pub fn with_nominal(&self, told: Intrinsics) -> Result<Self, SceneError> {
        told.validate()?;
        Ok(CellCamera { nominal: Some(told), ..*self })
    }

    /// A camera from a ROS `camera_info` YAML text (`image_width`,
    /// `image_height`, `camera_matrix.data` = `[fx, 0, cx, 0, fy, cy, 0, 0,
    /// 1]`, and for `plumb_bob` / `rational_polynomial` distortion
    /// `distortion_coefficients.data` = `[k1, k2, p1, p2, k3, ...]`).
    /// vgrasp's lens model is radial `k1, k2`: the returned warnings name
    /// the other coefficients when they are not zero.
    pub fn from_camera_info(text: &str) -> Result<(Self, Vec<String>), SceneError> {
        let bad = |why: String| SceneError::CameraInfo(why);
        let docs = yaml_rust2::YamlLoader::load_from_str(text).map_err(|e| bad(format!("not YAML: {e}")))?;
        let doc = docs.first().ok_or_else(|| bad("the file is empty".into()))?;
        let number = |y: &yaml_rust2::Yaml, what: &str| -> Result<f64, SceneError> {
            y.as_f64().or_else(|| y.as_i64().map(|i| i as f64)).ok_or_else(|| bad(format!("`{what}` must be a number")))
        };
        let width = number(&doc["image_width"], "image_width")?;
        let height = number(&doc["image_height"], "image_height")?;
        let k = doc["camera_matrix"]["data"]
            .as_vec()
            .ok_or_else(|| bad("`camera_matrix.data` (9 numbers) is missing".into()))?;
        if k.len() != 9 {
            return Err(bad(format!("`camera_matrix.data` has {} numbers, expected 9", k.len())));
        }
        let k: Vec<f64> = k.iter().map(|y| number(y, "camera_matrix.data")).collect::<Result<_, _>>()?;
        if k[1].abs() > 1e-9 * k[0].abs() || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(bad("`camera_matrix` must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew)".into()));
        }
        let d: Vec<f64> = match doc["distortion_coefficients"]["data"].as_vec() {
            None => Vec::new(),
            Some(v) => v.iter().map(|y| number(y, "distortion_coefficients.data")).collect::<Result<_, _>>()?,
        };
        let model = doc["distortion_model"].as_str().unwrap_or("plumb_bob");
        if !d.is_empty() && !matches!(model, "plumb_bob" | "rational_polynomial") {
            return Err(bad(format!("distortion model `{model}`: vgrasp reads plumb_bob and rational_polynomial")));
        }
        let mut warnings = Vec::new();
        if d.iter().skip(2).any(|x| *x != 0.0) {
            warnings.push(
                "only the radial k1, k2 of the lens are modelled; the other distortion coefficients are ignored"
                    .to_string(),
            );
        }
        let spec = CameraSpec {
            cx: Some(k[2]),
            cy: Some(k[5]),
            width,
            height,
            k1: d.first().copied().unwrap_or(0.0),
            k2: d.get(1).copied().unwrap_or(0.0),
            ..CameraSpec::new(k[0], k[4])
        };
        Ok((CellCamera::new(&spec)?, warnings))
    }
}

fn checked_latency(cycles: usize) -> Result<usize, SceneError> {
    if cycles > MAX_LATENCY {
        return Err(SceneError::Latency { cycles, max: MAX_LATENCY });
    }
    Ok(cycles)
}
