//! Cameras in scripts: `camera(#{...})`, `.look_at(eye, target)`, `.placed(pose)`,
//! and what the world and the controller each know of a camera.
//!
//! A script camera is the *true* camera (intrinsics, pose, lens distortion,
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
use vgrasp_engine::camera::{Camera, Distortion, Intrinsics, PixelNoise};
use vgrasp_engine::world::{Sensor, MAX_LATENCY};

/// A simulated camera (script type `Camera`): the world's truth (intrinsics,
/// pose, distortion, noise, latency) and the controller's nominal intrinsics.
#[derive(Debug, Clone, Copy)]
pub struct ScriptCamera {
    pub camera: Camera,
    pub noise: PixelNoise,
    pub distortion: Distortion,
    pub latency_cycles: usize,
    /// What the controller is told; `None`: the truth.
    pub nominal: Option<Intrinsics>,
}

impl ScriptCamera {
    /// The world's camera.
    pub fn sensor(&self) -> Sensor {
        Sensor {
            camera: self.camera,
            distortion: self.distortion,
            noise: self.noise,
            latency_cycles: self.latency_cycles,
        }
    }

    /// The controller's intrinsics.
    pub fn nominal(&self) -> Intrinsics {
        self.nominal.unwrap_or(self.camera.intrinsics)
    }
}

/// `camera(#{...})` options. Defaults: a 512x512 image, the principal point
/// at its centre, no noise. `fx` and `fy` are required.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraOptions {
    pub fx: f64,
    pub fy: f64,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
    pub width: Option<f64>,
    pub height: Option<f64>,
    /// Gaussian noise on each image coordinate, pixels.
    pub noise_px: Option<f64>,
    /// Radial lens distortion (dimensionless, normalised coordinates), which
    /// the pinhole controller ignores. Default 0.
    pub k1: Option<f64>,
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
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
}

impl IntrinsicsOverride {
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

pub fn make_camera(o: &CameraOptions) -> Fallible<ScriptCamera> {
    let width = o.width.unwrap_or(512.0);
    let height = o.height.unwrap_or(512.0);
    let k = Intrinsics::new(o.fx, o.fy, o.cx.unwrap_or(width / 2.0), o.cy.unwrap_or(height / 2.0), width, height)
        .map_err(engine_error("camera"))?;
    let noise = PixelNoise::new(o.noise_px.unwrap_or(0.0)).map_err(engine_error("camera"))?;
    let distortion = Distortion::new(o.k1.unwrap_or(0.0), o.k2.unwrap_or(0.0)).map_err(engine_error("camera"))?;
    let latency_cycles = latency(o.latency_cycles.unwrap_or(0))?;
    Ok(ScriptCamera { camera: Camera::new(k), noise, distortion, latency_cycles, nominal: None })
}

fn latency(cycles: usize) -> Fallible<usize> {
    if cycles > MAX_LATENCY {
        return Err(crate::convert::error(format!("camera: latency_cycles {cycles} is more than {MAX_LATENCY}")));
    }
    Ok(cycles)
}

fn look_at(c: &ScriptCamera, eye: &Array, target: &Array, up: Vector3<f64>) -> Fallible<ScriptCamera> {
    let cam = Camera::look_at(
        c.camera.intrinsics,
        &Point3::from(vec3(eye, "look_at eye")?),
        &Point3::from(vec3(target, "look_at target")?),
        &up,
    )
    .map_err(engine_error("look_at"))?;
    Ok(ScriptCamera { camera: cam, ..*c })
}

/// A camera from a ROS `camera_info` YAML file (`image_width`,
/// `image_height`, `camera_matrix.data` = `[fx, 0, cx, 0, fy, cy, 0, 0, 1]`,
/// and for `plumb_bob` / `rational_polynomial` distortion
/// `distortion_coefficients.data` = `[k1, k2, p1, p2, k3, ...]`). vgrasp's
/// lens model is radial `k1, k2`: the other coefficients are ignored with a
/// warning when they are not zero.
pub fn from_camera_info(text: &str, path: &str) -> Fallible<ScriptCamera> {
    let bad = |why: String| crate::convert::error(format!("camera_info: {path}: {why}"));
    let docs = yaml_rust2::YamlLoader::load_from_str(text).map_err(|e| bad(format!("not YAML: {e}")))?;
    let doc = docs.first().ok_or_else(|| bad("the file is empty".into()))?;
    let number = |y: &yaml_rust2::Yaml, what: &str| -> Fallible<f64> {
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
    let k: Vec<f64> = k.iter().map(|y| number(y, "camera_matrix.data")).collect::<Fallible<_>>()?;
    if k[1].abs() > 1e-9 * k[0].abs() || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(bad("`camera_matrix` must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew)".into()));
    }
    let d: Vec<f64> = match doc["distortion_coefficients"]["data"].as_vec() {
        None => Vec::new(),
        Some(v) => v.iter().map(|y| number(y, "distortion_coefficients.data")).collect::<Fallible<_>>()?,
    };
    let model = doc["distortion_model"].as_str().unwrap_or("plumb_bob");
    if !d.is_empty() && !matches!(model, "plumb_bob" | "rational_polynomial") {
        return Err(bad(format!("distortion model `{model}`: vgrasp reads plumb_bob and rational_polynomial")));
    }
    if d.iter().skip(2).any(|x| *x != 0.0) {
        eprintln!("vgrasp: camera_info {path}: only the radial k1, k2 of the lens are modelled; the other distortion coefficients are ignored");
    }
    make_camera(&CameraOptions {
        fx: k[0],
        fy: k[4],
        cx: Some(k[2]),
        cy: Some(k[5]),
        width: Some(width),
        height: Some(height),
        noise_px: None,
        k1: d.first().copied(),
        k2: d.get(1).copied(),
        latency_cycles: None,
    })
}

pub fn register(engine: &mut Engine, session: &crate::Session) {
    let s = session.clone();
    engine.register_fn("camera_info", move |path: &str| -> Fallible<ScriptCamera> {
        let file = s.borrow().find_input(path, "camera_info").map_err(crate::convert::error)?;
        let text = std::fs::read_to_string(&file)
            .map_err(|e| crate::convert::error(format!("camera_info: cannot read {}: {e}", file.display())))?;
        from_camera_info(&text, &file.display().to_string())
    });
    engine
        .register_type_with_name::<ScriptCamera>("Camera")
        .register_fn("camera", |m: Map| -> Fallible<ScriptCamera> { make_camera(&options(&m, "camera")?) })
        .register_fn("look_at", |c: &mut ScriptCamera, eye: Array, target: Array| {
            look_at(c, &eye, &target, Vector3::z())
        })
        .register_fn(
            "look_at",
            |c: &mut ScriptCamera, eye: Array, target: Array, up: Array| -> Fallible<ScriptCamera> {
                let up = vec3(&up, "look_at up")?;
                look_at(c, &eye, &target, up)
            },
        )
        .register_fn("placed", |c: &mut ScriptCamera, p: Pose| ScriptCamera {
            camera: Camera { world_T_cam: p.0, ..c.camera },
            ..*c
        })
        .register_fn("with_noise", |c: &mut ScriptCamera, sigma: Dynamic| -> Fallible<ScriptCamera> {
            let s = finite(&sigma, "with_noise")?;
            Ok(ScriptCamera { noise: PixelNoise::new(s).map_err(engine_error("with_noise"))?, ..*c })
        })
        .register_fn("project", |c: &mut ScriptCamera, p: Array| -> Fallible<Array> {
            let px = c.camera.project_world(&Point3::from(vec3(&p, "project")?)).map_err(engine_error("project"))?;
            Ok(float_array([px.x, px.y]))
        })
        .register_fn("with_nominal", |c: &mut ScriptCamera, m: Map| -> Fallible<ScriptCamera> {
            let o: IntrinsicsOverride = options(&m, "with_nominal")?;
            let k = o.apply(&c.nominal());
            k.validate().map_err(engine_error("with_nominal"))?;
            Ok(ScriptCamera { nominal: Some(k), ..*c })
        })
        .register_fn("with_distortion", |c: &mut ScriptCamera, k1: Dynamic, k2: Dynamic| -> Fallible<ScriptCamera> {
            let (k1, k2) = (finite(&k1, "with_distortion k1")?, finite(&k2, "with_distortion k2")?);
            Ok(ScriptCamera { distortion: Distortion::new(k1, k2).map_err(engine_error("with_distortion"))?, ..*c })
        })
        .register_fn("with_latency", |c: &mut ScriptCamera, cycles: i64| -> Fallible<ScriptCamera> {
            let cycles =
                usize::try_from(cycles).map_err(|_| crate::convert::error("with_latency: cycles must be >= 0"))?;
            Ok(ScriptCamera { latency_cycles: latency(cycles)?, ..*c })
        })
        .register_get("nominal", |c: &mut ScriptCamera| {
            let k = c.nominal();
            let mut m = Map::new();
            for (key, v) in [("fx", k.fx), ("fy", k.fy), ("cx", k.cx), ("cy", k.cy)] {
                m.insert(key.into(), Dynamic::from_float(v));
            }
            m
        })
        .register_get("latency_cycles", |c: &mut ScriptCamera| c.latency_cycles as i64)
        .register_get("pose", |c: &mut ScriptCamera| Pose(c.camera.world_T_cam))
        .register_get("fx", |c: &mut ScriptCamera| c.camera.intrinsics.fx)
        .register_get("fy", |c: &mut ScriptCamera| c.camera.intrinsics.fy)
        .register_get("cx", |c: &mut ScriptCamera| c.camera.intrinsics.cx)
        .register_get("cy", |c: &mut ScriptCamera| c.camera.intrinsics.cy)
        .register_get("width", |c: &mut ScriptCamera| c.camera.intrinsics.width)
        .register_get("height", |c: &mut ScriptCamera| c.camera.intrinsics.height)
        .register_get("noise_px", |c: &mut ScriptCamera| c.noise.sigma())
        .register_fn("to_string", |c: &mut ScriptCamera| camera_string(c))
        .register_fn("to_debug", |c: &mut ScriptCamera| camera_string(c));
}

fn camera_string(c: &ScriptCamera) -> String {
    let k = &c.camera.intrinsics;
    let mut out = format!("camera(fx {}, fy {}, cx {}, cy {}, {}x{}", k.fx, k.fy, k.cx, k.cy, k.width, k.height);
    if c.noise.sigma() > 0.0 {
        out += &format!(", noise {} px", c.noise.sigma());
    }
    if !c.distortion.is_none() {
        out += &format!(", k1 {} k2 {}", c.distortion.k1, c.distortion.k2);
    }
    if c.latency_cycles > 0 {
        out += &format!(", latency {} cycles", c.latency_cycles);
    }
    if let Some(n) = c.nominal {
        out += &format!("; nominal fx {}, fy {}, cx {}, cy {}", n.fx, n.fy, n.cx, n.cy);
    }
    out + ")"
}
