//! Cameras in scripts: `camera(#{...})`, `.look_at(eye, target)`, `.placed(pose)`,
//! and what the world and the controller each know of a camera.
//!
//! A script camera is the engine's [`CellCamera`]: the *true* camera (intrinsics, pose, lens distortion,
//! noise, latency: the world renders through it) together with the
//! *nominal* intrinsics the controller is given (by default the true ones).
//!
//! ```rhai
//! let cam = camera(#{ fx: 1500.0, fy: 1000.0, cx: 256.0, cy: 256.0, width: 512, height: 512 });
//! let side = camera(#{ fx: 900.0, fy: 900.0, k1: -0.1, latency_cycles: 1 }).look_at([1.2, -0.4, 0.9], [0.6, 0.0, 0.0]);
//! let wrong = cam.with_nominal(#{ fx: 1725.0, fy: 850.0 });   // the controller believes these
//! assert(wrong.nominal.fx == 1725.0 && wrong.fx == 1500.0);
//! ```

use crate::convert::{engine_error, finite, float_array, options, vec3, Fallible};
use crate::geometry::Pose;
use nalgebra::{Point3, Vector3};
use rhai::{Array, Dynamic, Engine, Map};
use serde::Deserialize;
use vgrasp_engine::camera::{Distortion, Intrinsics, PixelNoise};
use vgrasp_engine::scene::{CameraSpec, CellCamera};

/// `camera(#{...})` options. Defaults: a 512x512 image, the principal point
/// at its centre, no noise. `fx` and `fy` are required.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraOptions {
    /// Horizontal focal length, px.
    pub fx: f64,
    /// Vertical focal length, px.
    pub fy: f64,
    /// Principal point column, px. Default the image centre, `width / 2`.
    pub cx: Option<f64>,
    /// Principal point row, px. Default the image centre, `height / 2`.
    pub cy: Option<f64>,
    /// Image width, px. Default 512.
    pub width: Option<f64>,
    /// Image height, px. Default 512.
    pub height: Option<f64>,
    /// Gaussian noise on each image coordinate, pixels.
    pub noise_px: Option<f64>,
    /// Radial lens distortion (dimensionless, normalised coordinates), which
    /// the pinhole controller ignores. Default 0.
    pub k1: Option<f64>,
    /// The second radial coefficient (the `r^4` term), as `k1`. Default 0.
    pub k2: Option<f64>,
    /// Cycles between taking an image and delivering it. Default 0.
    #[serde(default, deserialize_with = "crate::convert::de_opt_count")]
    pub latency_cycles: Option<usize>,
}

/// Partial intrinsics, for the controller's nominal model: each key missing
/// keeps the value of `base`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsOverride {
    /// Horizontal focal length the controller is told, px.
    pub fx: Option<f64>,
    /// Vertical focal length the controller is told, px.
    pub fy: Option<f64>,
    /// Principal point column the controller is told, px.
    pub cx: Option<f64>,
    /// Principal point row the controller is told, px.
    pub cy: Option<f64>,
}

impl IntrinsicsOverride {
    /// `base` with each of `fx`, `fy`, `cx`, `cy` given here replaced; the image size is `base`'s.
    pub fn apply(&self, base: &Intrinsics) -> Intrinsics {
        Intrinsics {
            fx: self.fx.unwrap_or(base.fx),
            fy: self.fy.unwrap_or(base.fy),
            cx: self.cx.unwrap_or(base.cx),
            cy: self.cy.unwrap_or(base.cy),
            ..*base
        }
    }
}

/// The camera `camera(#{...})` builds from `o`: at the world origin looking down its `z` axis, the
/// controller told the true intrinsics. Errors on invalid intrinsics, noise, distortion or latency.
pub fn make_camera(o: &CameraOptions) -> Fallible<CellCamera> {
    let spec = CameraSpec {
        cx: o.cx,
        cy: o.cy,
        width: o.width.unwrap_or(512.0),
        height: o.height.unwrap_or(512.0),
        noise_px: o.noise_px.unwrap_or(0.0),
        k1: o.k1.unwrap_or(0.0),
        k2: o.k2.unwrap_or(0.0),
        latency_cycles: o.latency_cycles.unwrap_or(0),
        ..CameraSpec::new(o.fx, o.fy)
    };
    CellCamera::new(&spec).map_err(engine_error("camera"))
}

fn look_at(c: &CellCamera, eye: &Array, target: &Array, up: Vector3<f64>) -> Fallible<CellCamera> {
    let eye = Point3::from(vec3(eye, "look_at eye")?);
    let target = Point3::from(vec3(target, "look_at target")?);
    c.looking_at(&eye, &target, &up).map_err(engine_error("look_at"))
}

/// A camera from a ROS `camera_info` YAML file
/// ([`CellCamera::from_camera_info`]); warnings go to stderr.
pub fn from_camera_info(text: &str, path: &str) -> Fallible<CellCamera> {
    let (cam, warnings) =
        CellCamera::from_camera_info(text).map_err(|e| crate::convert::error(format!("camera_info: {path}: {e}")))?;
    for w in warnings {
        eprintln!("vgrasp: camera_info {path}: {w}");
    }
    Ok(cam)
}

/// Registers the `Camera` type with `camera`, `camera_info` (its file found by `SessionState::find_input`),
/// `look_at`, `placed`, `project`, the `with_*` variants and the getters (`pose`, `fx`, `nominal`, ...).
pub fn register(engine: &mut Engine, session: &crate::Session) {
    let s = session.clone();
    engine.register_fn("camera_info", move |path: &str| -> Fallible<CellCamera> {
        let file = s.borrow().find_input(path, "camera_info").map_err(crate::convert::error)?;
        let text = std::fs::read_to_string(&file)
            .map_err(|e| crate::convert::error(format!("camera_info: cannot read {}: {e}", file.display())))?;
        from_camera_info(&text, &file.display().to_string())
    });
    engine
        .register_type_with_name::<CellCamera>("Camera")
        .register_fn("camera", |m: Map| -> Fallible<CellCamera> { make_camera(&options(&m, "camera")?) })
        .register_fn("look_at", |c: &mut CellCamera, eye: Array, target: Array| look_at(c, &eye, &target, Vector3::z()))
        .register_fn("look_at", |c: &mut CellCamera, eye: Array, target: Array, up: Array| -> Fallible<CellCamera> {
            let up = vec3(&up, "look_at up")?;
            look_at(c, &eye, &target, up)
        })
        .register_fn("placed", |c: &mut CellCamera, p: Pose| c.placed(p.0))
        .register_fn("with_noise", |c: &mut CellCamera, sigma: Dynamic| -> Fallible<CellCamera> {
            let s = finite(&sigma, "with_noise")?;
            let mut c = *c;
            c.truth.noise = PixelNoise::new(s).map_err(engine_error("with_noise"))?;
            Ok(c)
        })
        .register_fn("project", |c: &mut CellCamera, p: Array| -> Fallible<Array> {
            let px = c.camera().project_world(&Point3::from(vec3(&p, "project")?)).map_err(engine_error("project"))?;
            Ok(float_array([px.x, px.y]))
        })
        .register_fn("with_nominal", |c: &mut CellCamera, m: Map| -> Fallible<CellCamera> {
            let o: IntrinsicsOverride = options(&m, "with_nominal")?;
            c.with_nominal(o.apply(&c.told())).map_err(engine_error("with_nominal"))
        })
        .register_fn("with_distortion", |c: &mut CellCamera, k1: Dynamic, k2: Dynamic| -> Fallible<CellCamera> {
            let (k1, k2) = (finite(&k1, "with_distortion k1")?, finite(&k2, "with_distortion k2")?);
            let mut c = *c;
            c.truth.distortion = Distortion::new(k1, k2).map_err(engine_error("with_distortion"))?;
            Ok(c)
        })
        .register_fn("with_latency", |c: &mut CellCamera, cycles: i64| -> Fallible<CellCamera> {
            let cycles =
                usize::try_from(cycles).map_err(|_| crate::convert::error("with_latency: cycles must be >= 0"))?;
            c.with_latency(cycles).map_err(engine_error("with_latency"))
        })
        .register_get("nominal", |c: &mut CellCamera| {
            let k = c.told();
            let mut m = Map::new();
            for (key, v) in [("fx", k.fx), ("fy", k.fy), ("cx", k.cx), ("cy", k.cy)] {
                m.insert(key.into(), Dynamic::from_float(v));
            }
            m
        })
        .register_get("latency_cycles", |c: &mut CellCamera| c.truth.latency_cycles as i64)
        .register_get("pose", |c: &mut CellCamera| Pose(c.truth.camera.world_T_cam))
        .register_get("fx", |c: &mut CellCamera| c.truth.camera.intrinsics.fx)
        .register_get("fy", |c: &mut CellCamera| c.truth.camera.intrinsics.fy)
        .register_get("cx", |c: &mut CellCamera| c.truth.camera.intrinsics.cx)
        .register_get("cy", |c: &mut CellCamera| c.truth.camera.intrinsics.cy)
        .register_get("width", |c: &mut CellCamera| c.truth.camera.intrinsics.width)
        .register_get("height", |c: &mut CellCamera| c.truth.camera.intrinsics.height)
        .register_get("noise_px", |c: &mut CellCamera| c.truth.noise.sigma())
        .register_fn("to_string", |c: &mut CellCamera| camera_string(c))
        .register_fn("to_debug", |c: &mut CellCamera| camera_string(c));
}

fn camera_string(c: &CellCamera) -> String {
    let k = &c.truth.camera.intrinsics;
    let mut out = format!("camera(fx {}, fy {}, cx {}, cy {}, {}x{}", k.fx, k.fy, k.cx, k.cy, k.width, k.height);
    if c.truth.noise.sigma() > 0.0 {
        out += &format!(", noise {} px", c.truth.noise.sigma());
    }
    if !c.truth.distortion.is_none() {
        out += &format!(", k1 {} k2 {}", c.truth.distortion.k1, c.truth.distortion.k2);
    }
    if c.truth.latency_cycles > 0 {
        out += &format!(", latency {} cycles", c.truth.latency_cycles);
    }
    if let Some(n) = c.nominal {
        out += &format!("; nominal fx {}, fy {}, cx {}, cy {}", n.fx, n.fy, n.cx, n.cy);
    }
    out + ")"
}
