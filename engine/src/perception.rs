//! How well the controller's dot detector ([`crate::controller::perceive`])
//! finds the world's rendered dots ([`crate::world::render`]): the study
//! behind `docs/detector.md` (`vgrasp study detector`).
//!
//! Each cell of the grid (defocus blur, read noise, apparent radius, tilt)
//! renders `trials` dots at random depths (0.8-1.5 m), random places in a
//! 640 x 480 image (fx = fy = 900) and a random tilt axis, detects each and
//! compares it with the pinhole image of the disc's centre. Shot noise (4 e-
//! per grey level) comes with read noise; a white dot (220) on a dark
//! background (40).

use crate::camera::{Distortion, Intrinsics};
use crate::controller::perceive::detect_dot;
use crate::world::render::{render_dot, Dot, SensorModel};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use serde::Serialize;

/// One cell's figures.
#[derive(Debug, Clone, Serialize)]
pub struct DetectorCell {
    /// Defocus blur, px (sigma).
    pub blur_px: f64,
    /// Read noise, grey levels (sigma); shot noise on when > 0.
    pub read_noise: f64,
    /// The dot's apparent radius, px.
    pub radius_px: f64,
    /// The disc's tilt from facing the camera, degrees.
    pub tilt_deg: f64,
    /// Dots rendered.
    pub trials: usize,
    /// Dots detected.
    pub detected: usize,
    /// RMS of the 2-D error, px.
    pub rms_px: f64,
    /// The mean error vector's length, px.
    pub bias_px: f64,
    /// The 95th percentile of the error's length, px.
    pub p95_px: f64,
    /// The Gaussian `noise_px` that gives the same RMS (per coordinate,
    /// `rms / sqrt 2`).
    pub equivalent_noise_px: f64,
}

/// The grid: blur, read noise, radius, tilt.
pub const BLUR_PX: [f64; 3] = [0.0, 0.7, 1.5];
/// See [`BLUR_PX`].
pub const READ_NOISE: [f64; 3] = [0.0, 2.0, 5.0];
/// See [`BLUR_PX`].
pub const RADIUS_PX: [f64; 3] = [2.0, 4.0, 8.0];
/// See [`BLUR_PX`].
pub const TILT_DEG: [f64; 3] = [0.0, 30.0, 60.0];

/// Every cell of the grid in order (blur slowest, tilt fastest), `trials`
/// dots each, cell `i` drawn from seed `seed + i`.
pub fn cells() -> Vec<(f64, f64, f64, f64)> {
    let mut out = Vec::new();
    for b in BLUR_PX {
        for n in READ_NOISE {
            for r in RADIUS_PX {
                for t in TILT_DEG {
                    out.push((b, n, r, t));
                }
            }
        }
    }
    out
}

/// One cell of the study.
pub fn study_cell(
    (blur_px, read_noise, radius_px, tilt_deg): (f64, f64, f64, f64),
    trials: usize,
    seed: u64,
) -> DetectorCell {
    let k = Intrinsics::new(900.0, 900.0, 320.0, 240.0, 640.0, 480.0).expect("valid intrinsics");
    let model = SensorModel {
        blur_sigma_px: blur_px,
        read_noise,
        gain: if read_noise > 0.0 { 4.0 } else { 0.0 },
        ..SensorModel::default()
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut errors: Vec<Vector2<f64>> = Vec::with_capacity(trials);
    for _ in 0..trials {
        let z = rng.random_range(0.8..1.5);
        let (u, v) = (rng.random_range(60.0..580.0), rng.random_range(60.0..420.0));
        let centre = Point3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let axis = Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0));
        // Facing the camera (its normal towards it), then tilted.
        let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let rot = UnitQuaternion::from_axis_angle(&axis, tilt_deg.to_radians()) * facing;
        let dot = Dot {
            cam_T_dot: Isometry3::from_parts(Translation3::from(centre.coords), rot),
            radius: radius_px * z / k.fx,
        };
        let Ok(patch) = render_dot(&dot, &k, &Distortion::default(), &model, &mut rng) else { continue };
        let bright = model.foreground > model.background;
        if let Some(d) = detect_dot(&patch, bright) {
            let truth = k.project(&centre).expect("in front");
            errors.push(d.pixel - truth);
        }
    }
    let n = errors.len().max(1) as f64;
    let mean = errors.iter().fold(Vector2::zeros(), |a, e| a + e) / n;
    let mut lengths: Vec<f64> = errors.iter().map(|e| e.norm()).collect();
    lengths.sort_by(f64::total_cmp);
    let rms = (lengths.iter().map(|l| l * l).sum::<f64>() / n).sqrt();
    DetectorCell {
        blur_px,
        read_noise,
        radius_px,
        tilt_deg,
        trials,
        detected: errors.len(),
        rms_px: rms,
        bias_px: mean.norm(),
        p95_px: crate::stats::quantile(&lengths, 0.95),
        equivalent_noise_px: rms / std::f64::consts::SQRT_2,
    }
}
