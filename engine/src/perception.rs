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
    let (rms, bias, p95) = summarise(&errors);
    DetectorCell {
        blur_px,
        read_noise,
        radius_px,
        tilt_deg,
        trials,
        detected: errors.len(),
        rms_px: rms,
        bias_px: bias,
        p95_px: p95,
        equivalent_noise_px: rms / std::f64::consts::SQRT_2,
    }
}

/// One cell's figures for AprilTag corners ([`tag_study_cell`]).
#[derive(Debug, Clone, Serialize)]
pub struct TagCell {
    /// Defocus blur, px (sigma).
    pub blur_px: f64,
    /// Read noise, grey levels (sigma); shot noise on when > 0.
    pub read_noise: f64,
    /// One cell of the tag's code, px across (the black square is 8).
    pub cell_px: f64,
    /// The tag's tilt from facing the camera, degrees.
    pub tilt_deg: f64,
    /// Tags rendered.
    pub trials: usize,
    /// Tags detected with their own id.
    pub detected: usize,
    /// Tags detected with another id (never, at 36h11's distance 11).
    pub wrong_id: usize,
    /// RMS of the corners' 2-D error, px.
    pub rms_px: f64,
    /// The corners' mean error vector's length, px.
    pub bias_px: f64,
    /// The mean error along the line from the tag's centre out through
    /// the corner, px (negative: the corners pulled in, the tag seen
    /// smaller; random spins average this out of `bias_px`, not out of a
    /// depth).
    pub outward_px: f64,
    /// The 95th percentile of a corner error's length, px.
    pub p95_px: f64,
    /// The Gaussian `noise_px` that gives the same RMS.
    pub equivalent_noise_px: f64,
    /// Tags found again by their edges (`controller::tag_edges`, as the
    /// tracker finds them in their windows), each corner predicted up to
    /// [`TRACK_OFFSET_PX`] off at random.
    pub tracked: usize,
    /// Their corners' RMS error, px.
    pub tracked_rms_px: f64,
    /// Their corners' mean error vector's length, px.
    pub tracked_bias_px: f64,
    /// The 95th percentile of their corner errors' lengths, px.
    pub tracked_p95_px: f64,
}

/// How far off each corner is predicted for the tracked columns of the tag
/// study, px (uniform over a disc): a fast tag's constant-velocity miss.
pub const TRACK_OFFSET_PX: f64 = 1.5;

/// The tag grid: blur, read noise, cell size, tilt.
pub const TAG_BLUR_PX: [f64; 3] = [0.0, 0.7, 1.5];
/// See [`TAG_BLUR_PX`].
pub const TAG_READ_NOISE: [f64; 2] = [0.0, 5.0];
/// See [`TAG_BLUR_PX`] (4 px a cell: a 32 px tag).
pub const TAG_CELL_PX: [f64; 2] = [4.0, 8.0];
/// See [`TAG_BLUR_PX`].
pub const TAG_TILT_DEG: [f64; 3] = [0.0, 30.0, 60.0];

/// Every cell of the tag grid in order (blur slowest, tilt fastest).
pub fn tag_cells() -> Vec<(f64, f64, f64, f64)> {
    let mut out = Vec::new();
    for b in TAG_BLUR_PX {
        for n in TAG_READ_NOISE {
            for c in TAG_CELL_PX {
                for t in TAG_TILT_DEG {
                    out.push((b, n, c, t));
                }
            }
        }
    }
    out
}

/// RMS, bias (the mean's length) and p95 of 2-D errors (NaN for none).
fn summarise(errors: &[Vector2<f64>]) -> (f64, f64, f64) {
    if errors.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let n = errors.len().max(1) as f64;
    let mean = errors.iter().fold(Vector2::zeros(), |a, e| a + e) / n;
    let mut lengths: Vec<f64> = errors.iter().map(|e| e.norm()).collect();
    lengths.sort_by(f64::total_cmp);
    let rms = (lengths.iter().map(|l| l * l).sum::<f64>() / n).sqrt();
    (rms, mean.norm(), crate::stats::quantile(&lengths, 0.95))
}

/// One cell of the tag study: `trials` tags of random ids at random depths
/// (0.8-1.5 m, the tag's size set for the cell's `cell_px` at that depth),
/// places, spins and tilt axes, each rendered into a 200 x 200 image
/// (fx = fy = 900) with the default sensor's levels, detected, and its
/// corners compared with their pinhole images; then found again by its
/// edges from corners predicted off the truth (their offsets drawn from a
/// generator of their own, so the detector's figures do not depend on
/// them).
pub fn tag_study_cell(
    (blur_px, read_noise, cell_px, tilt_deg): (f64, f64, f64, f64),
    trials: usize,
    seed: u64,
) -> TagCell {
    use crate::controller::tag_edges::{code_mask, refine};
    use crate::controller::tags::TagDetector;
    use crate::world::tag::{corner_pixels, render_tag, Family, Tag};
    let k = Intrinsics::new(900.0, 900.0, 100.0, 100.0, 200.0, 200.0).expect("valid intrinsics");
    let model = SensorModel {
        blur_sigma_px: blur_px,
        read_noise,
        gain: if read_noise > 0.0 { 4.0 } else { 0.0 },
        ..SensorModel::default()
    };
    let family = Family::tag36h11();
    let mut detector = TagDetector::new(200, 200).expect("a 200 px frame holds a tag");
    let background = crate::world::render::Background::new(&model);
    let mut frame = crate::image::Frame::filled(200, 200, 0);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let (mut errors, mut detected, mut wrong_id) = (Vec::with_capacity(4 * trials), 0, 0);
    let mut outward = 0.0;
    let mut offsets = rand::rngs::StdRng::seed_from_u64(seed ^ 0x7261_636b);
    let (mut tracked_errors, mut tracked) = (Vec::with_capacity(4 * trials), 0);
    for _ in 0..trials {
        let z = rng.random_range(0.8..1.5);
        let (u, v) = (rng.random_range(90.0..110.0), rng.random_range(90.0..110.0));
        let centre = Vector3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let axis = Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0));
        let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(0.0..std::f64::consts::TAU));
        let rot = UnitQuaternion::from_axis_angle(&axis, tilt_deg.to_radians()) * spin;
        let id = rng.random_range(0..family.len() as u16);
        let tag = Tag {
            cam_T_tag: Isometry3::from_parts(Translation3::from(centre), rot),
            size: 8.0 * cell_px * z / k.fx,
            id,
        };
        let Ok(patch) = render_tag(&tag, &family, &k, &Distortion::default(), &model, &mut rng) else { continue };
        background.fill(&mut frame.pixels, &mut rng);
        frame.paste(&patch);
        let truth = corner_pixels(&tag, &k, &Distortion::default()).expect("in front");
        let predicted = truth.map(|t| {
            let (r, a) =
                (TRACK_OFFSET_PX * offsets.random::<f64>().sqrt(), offsets.random_range(0.0..std::f64::consts::TAU));
            t + Vector2::new(a.cos(), a.sin()) * r
        });
        let patch =
            crate::image::Patch { x0: 0, y0: 0, width: 200, height: 200, pixels: std::mem::take(&mut frame.pixels) };
        if let Some(d) = code_mask(id).and_then(|mask| refine(&patch, &predicted, id, mask)) {
            tracked += 1;
            tracked_errors.extend(d.corners.iter().zip(&truth).map(|(d, t)| d - t));
        }
        frame.pixels = patch.pixels;
        let Ok(found) = detector.detect(&frame) else { continue };
        for d in &found {
            if d.id != id {
                wrong_id += 1;
                continue;
            }
            detected += 1;
            let centre = truth.iter().sum::<Vector2<f64>>() / 4.0;
            for (d, t) in d.corners.iter().zip(&truth) {
                errors.push(d - t);
                outward += (d - t).dot(&(t - centre).normalize());
            }
            break;
        }
    }
    let (rms, bias, p95) = summarise(&errors);
    let (tracked_rms, tracked_bias, tracked_p95) = summarise(&tracked_errors);
    TagCell {
        blur_px,
        read_noise,
        cell_px,
        tilt_deg,
        trials,
        detected,
        wrong_id,
        rms_px: rms,
        bias_px: bias,
        outward_px: if errors.is_empty() { f64::NAN } else { outward / errors.len() as f64 },
        p95_px: p95,
        equivalent_noise_px: rms / std::f64::consts::SQRT_2,
        tracked,
        tracked_rms_px: tracked_rms,
        tracked_bias_px: tracked_bias,
        tracked_p95_px: tracked_p95,
    }
}
