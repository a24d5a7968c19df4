//! What a camera sees of a printed dot: a flat disc rendered through the
//! camera's true intrinsics and lens, then through a sensor model in grey
//! levels. Only the dot's window is rendered (its bounding box through the
//! lens, grown by the blur), as ViSP's `vpImageSimulator` renders a target
//! through its homography; [`vgrasp_core::image`] holds the pixel
//! convention (pixel centres at integer coordinates).
//!
//! ## The model
//!
//! ```text
//! coverage(i, j) = area of pixel (i, j) inside the disc's image, in [0, 1]
//!   (exact where the pixel's four corners agree, else 8 x 8 samples; each
//!    sample's ray through the inverse lens meets the disc's plane)
//! E(i, j)  = background + (foreground - background) coverage      grey levels
//! E       <- E * G(blur_sigma_px)                                  defocus
//! I(i, j)  = round(clamp(E + N(0, read^2 + E / gain), 0, 255))     8 bits
//! ```
//!
//! `gain` is in electrons per grey level (shot noise: a pixel of mean `E`
//! grey levels holds `E gain` electrons, Poisson, here Gaussian); 0 turns
//! shot noise off.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use vgrasp_core::camera::{CameraError, Distortion, Intrinsics};
use vgrasp_core::image::Patch;

/// Samples per side of an edge pixel.
const SAMPLES: usize = 16;

/// The grey levels, blur and noise of a camera's sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// The scene behind the dots, grey level.
    pub background: f64,
    /// A dot's grey level (brighter or darker than the background).
    pub foreground: f64,
    /// Defocus blur, the Gaussian's sigma in pixels (0: none).
    pub blur_sigma_px: f64,
    /// Read noise, grey levels (sigma).
    pub read_noise: f64,
    /// Electrons per grey level for shot noise (0: none).
    pub gain: f64,
}

impl Default for SensorModel {
    /// A white dot on a dark background, a little defocus, a machine-vision
    /// camera's noise (about 1 grey level read noise, shot noise at 4 e- per
    /// level).
    fn default() -> Self {
        SensorModel { background: 40.0, foreground: 220.0, blur_sigma_px: 0.5, read_noise: 1.0, gain: 4.0 }
    }
}

impl SensorModel {
    /// A model without blur or noise (the round-trip tests' and the
    /// detector's floor).
    pub fn ideal() -> Self {
        SensorModel { blur_sigma_px: 0.0, read_noise: 0.0, gain: 0.0, ..Self::default() }
    }

    /// Errors for a grey level outside `[0, 255]`, equal levels, or a
    /// negative or non-finite blur or noise.
    pub fn validate(&self) -> Result<(), RenderError> {
        let levels = [("background", self.background), ("foreground", self.foreground)];
        for (what, v) in levels {
            if !(0.0..=255.0).contains(&v) {
                return Err(RenderError::Invalid { what, value: v, why: "a grey level in [0, 255]" });
            }
        }
        if (self.background - self.foreground).abs() < 1.0 {
            return Err(RenderError::Invalid {
                what: "foreground",
                value: self.foreground,
                why: "at least one grey level from the background",
            });
        }
        for (what, v) in [("blur_sigma_px", self.blur_sigma_px), ("read_noise", self.read_noise), ("gain", self.gain)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RenderError::Invalid { what, value: v, why: "finite and >= 0" });
            }
        }
        Ok(())
    }
}

/// Errors of rendering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// A sensor model or dot parameter out of range.
    #[error("invalid {what} = {value}: must be {why}")]
    Invalid {
        /// The parameter.
        what: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// Part of the dot is at or behind the camera plane.
    #[error(transparent)]
    Camera(#[from] CameraError),
}

/// A printed dot: a disc of `radius` (m) centred on the origin of its frame,
/// in the frame's `x y` plane (its normal the frame's `z`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dot {
    /// The disc's frame in the camera frame.
    pub cam_T_dot: Isometry3<f64>,
    /// Radius, m.
    pub radius: f64,
}

/// Renders `dot` through `k` and `lens` with `model`, into a patch holding
/// its window (bounding box through the lens grown by 3 blur sigmas and 2
/// px). Noise draws from `rng`.
///
/// # Errors
/// [`RenderError::Camera`] if a point of the disc's rim is at or behind
/// the camera plane; [`RenderError::Invalid`] for a bad model or radius.
pub fn render_dot<R: Rng + ?Sized>(
    dot: &Dot,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    rng: &mut R,
) -> Result<Patch, RenderError> {
    model.validate()?;
    if !(dot.radius.is_finite() && dot.radius > 0.0) {
        return Err(RenderError::Invalid { what: "radius", value: dot.radius, why: "finite and > 0" });
    }
    // The window: the rim's image, grown.
    let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
    for k_rim in 0..64 {
        let a = k_rim as f64 * std::f64::consts::TAU / 64.0;
        let p = dot.cam_T_dot * Point3::new(dot.radius * a.cos(), dot.radius * a.sin(), 0.0);
        let px = lens.project(k, &p)?;
        lo = lo.inf(&px);
        hi = hi.sup(&px);
    }
    let margin = (3.0 * model.blur_sigma_px).ceil() + 2.0;
    let (x0, y0) = ((lo.x - margin).floor() as i64, (lo.y - margin).floor() as i64);
    let (x1, y1) = ((hi.x + margin).ceil() as i64, (hi.y + margin).ceil() as i64);
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let disc = DiscHit::new(dot, k, lens);

    // Coverage: corners on the pixel grid's corners (i - 1/2, j - 1/2).
    let corner = |c: usize, r: usize| disc.inside((x0 + c as i64) as f64 - 0.5, (y0 + r as i64) as f64 - 0.5);
    let corners: Vec<bool> = (0..=h).flat_map(|r| (0..=w).map(move |c| (c, r))).map(|(c, r)| corner(c, r)).collect();
    // A disc under two pixels across could fall between corners: sample all.
    let small = (hi - lo).min() < 2.0;
    let mut grey = vec![0.0f64; w * h];
    let contrast = model.foreground - model.background;
    for r in 0..h {
        for c in 0..w {
            let at = |dc: usize, dr: usize| corners[(r + dr) * (w + 1) + c + dc];
            let n = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)].iter().filter(|b| **b).count();
            let coverage = if !small && n == 4 {
                1.0
            } else if !small && n == 0 {
                0.0
            } else {
                let (u0, v0) = ((x0 + c as i64) as f64 - 0.5, (y0 + r as i64) as f64 - 0.5);
                let step = 1.0 / SAMPLES as f64;
                let mut hits = 0;
                for sv in 0..SAMPLES {
                    for su in 0..SAMPLES {
                        hits += usize::from(disc.inside(u0 + (su as f64 + 0.5) * step, v0 + (sv as f64 + 0.5) * step));
                    }
                }
                hits as f64 / (SAMPLES * SAMPLES) as f64
            };
            grey[r * w + c] = model.background + contrast * coverage;
        }
    }
    if model.blur_sigma_px > 0.0 {
        blur(&mut grey, w, h, model.blur_sigma_px, model.background);
    }
    let pixels = grey
        .iter()
        .map(|&e| {
            let var = model.read_noise * model.read_noise + if model.gain > 0.0 { e / model.gain } else { 0.0 };
            let noisy = if var > 0.0 {
                let z: f64 = StandardNormal.sample(rng);
                e + var.sqrt() * z
            } else {
                e
            };
            noisy.round().clamp(0.0, 255.0) as u8
        })
        .collect();
    Ok(Patch { x0, y0, width: w, height: h, pixels })
}

/// Whether the ray through a pixel position meets the disc: the inverse
/// lens, then the ray's intersection with the disc's plane.
struct DiscHit {
    k: Intrinsics,
    lens: Distortion,
    centre: Vector3<f64>,
    normal: Vector3<f64>,
    radius2: f64,
    /// `normal . centre`: the plane's offset.
    offset: f64,
}

impl DiscHit {
    fn new(dot: &Dot, k: &Intrinsics, lens: &Distortion) -> Self {
        let centre = dot.cam_T_dot.translation.vector;
        let normal = dot.cam_T_dot.rotation * Vector3::z();
        DiscHit { k: *k, lens: *lens, centre, normal, radius2: dot.radius * dot.radius, offset: normal.dot(&centre) }
    }

    fn inside(&self, u: f64, v: f64) -> bool {
        let (xd, yd) = ((u - self.k.cx) / self.k.fx, (v - self.k.cy) / self.k.fy);
        let (x, y) = undistort(&self.lens, xd, yd);
        let ray = Vector3::new(x, y, 1.0);
        let along = self.normal.dot(&ray);
        if along.abs() < 1e-12 {
            return false;
        }
        let t = self.offset / along;
        t > 0.0 && (ray * t - self.centre).norm_squared() <= self.radius2
    }
}

/// The normalised pinhole coordinates whose distorted image is `(xd, yd)`
/// (fixed-point iteration; exact for the pinhole).
pub fn undistort(lens: &Distortion, xd: f64, yd: f64) -> (f64, f64) {
    if lens.is_none() {
        return (xd, yd);
    }
    let (mut x, mut y) = (xd, yd);
    for _ in 0..20 {
        let r2 = x * x + y * y;
        let f = 1.0 + r2 * (lens.k1 + lens.k2 * r2);
        let (nx, ny) = (xd / f, yd / f);
        let done = (nx - x).abs() + (ny - y).abs() < 1e-15;
        (x, y) = (nx, ny);
        if done {
            break;
        }
    }
    (x, y)
}

/// Separable Gaussian blur of a `w x h` window, `outside` beyond its edge.
fn blur(grey: &mut [f64], w: usize, h: usize, sigma: f64, outside: f64) {
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / sum).collect();
    let mut tmp = vec![0.0; w * h];
    for r in 0..h {
        for c in 0..w {
            tmp[r * w + c] = kernel
                .iter()
                .enumerate()
                .map(|(k, g)| {
                    let cc = c as i64 + k as i64 - radius;
                    g * if (0..w as i64).contains(&cc) { grey[r * w + cc as usize] } else { outside }
                })
                .sum();
        }
    }
    for r in 0..h {
        for c in 0..w {
            grey[r * w + c] = kernel
                .iter()
                .enumerate()
                .map(|(k, g)| {
                    let rr = r as i64 + k as i64 - radius;
                    g * if (0..h as i64).contains(&rr) { tmp[rr as usize * w + c] } else { outside }
                })
                .sum();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn camera() -> Intrinsics {
        Intrinsics::new(800.0, 800.0, 320.0, 240.0, 640.0, 480.0).unwrap()
    }

    /// The rendered grey mass is the disc's area: pi r^2 px^2 of full
    /// contrast, for a fronto-parallel disc (its image is a circle of
    /// radius f r / z).
    #[test]
    fn coverage_sums_to_the_disc_area() {
        let dot = Dot { cam_T_dot: Isometry3::translation(0.0123, -0.0071, 1.0), radius: 0.006 };
        let m = SensorModel::ideal();
        let p =
            render_dot(&dot, &camera(), &Distortion::default(), &m, &mut rand::rngs::StdRng::seed_from_u64(0)).unwrap();
        let mass: f64 = p.pixels.iter().map(|&g| (g as f64 - m.background) / (m.foreground - m.background)).sum();
        let r_px = 800.0 * 0.006;
        let area = std::f64::consts::PI * r_px * r_px;
        assert!((mass - area).abs() / area < 0.01, "{mass} vs {area}");
    }

    /// Blur keeps the grey mass; noise is seeded.
    #[test]
    fn blur_keeps_mass_and_noise_is_seeded() {
        let dot = Dot { cam_T_dot: Isometry3::translation(0.0, 0.0, 1.0), radius: 0.005 };
        let sharp = SensorModel::ideal();
        let blurred = SensorModel { blur_sigma_px: 1.0, ..sharp };
        let mass = |m: &SensorModel| {
            let p = render_dot(&dot, &camera(), &Distortion::default(), m, &mut rand::rngs::StdRng::seed_from_u64(0))
                .unwrap();
            p.pixels.iter().map(|&g| g as f64 - m.background).sum::<f64>()
        };
        assert!((mass(&sharp) - mass(&blurred)).abs() / mass(&sharp) < 0.01);
        let noisy = SensorModel::default();
        let draw = |seed| {
            render_dot(&dot, &camera(), &Distortion::default(), &noisy, &mut rand::rngs::StdRng::seed_from_u64(seed))
                .unwrap()
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
    }

    #[test]
    fn the_inverse_lens_inverts_the_lens() {
        let lens = Distortion::new(-0.25, 0.08).unwrap();
        for (x, y) in [(0.1, -0.2), (0.35, 0.25), (-0.4, 0.01)] {
            let px = lens.project(&camera(), &Point3::new(x, y, 1.0)).unwrap();
            let k = camera();
            let (ux, uy) = undistort(&lens, (px.x - k.cx) / k.fx, (px.y - k.cy) / k.fy);
            assert!((ux - x).abs() < 1e-12 && (uy - y).abs() < 1e-12, "({ux}, {uy}) vs ({x}, {y})");
        }
    }

    #[test]
    fn bad_input_is_refused() {
        let dot = Dot { cam_T_dot: Isometry3::translation(0.0, 0.0, 1.0), radius: 0.005 };
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let bad = SensorModel { blur_sigma_px: f64::NAN, ..SensorModel::default() };
        assert!(render_dot(&dot, &camera(), &Distortion::default(), &bad, &mut rng).is_err());
        let same = SensorModel { foreground: 40.0, ..SensorModel::default() };
        assert!(render_dot(&dot, &camera(), &Distortion::default(), &same, &mut rng).is_err());
        let behind = Dot { cam_T_dot: Isometry3::translation(0.0, 0.0, -1.0), ..dot };
        let e = render_dot(&behind, &camera(), &Distortion::default(), &SensorModel::default(), &mut rng);
        assert!(matches!(e, Err(RenderError::Camera(_))), "{e:?}");
        let zero = Dot { radius: 0.0, ..dot };
        assert!(render_dot(&zero, &camera(), &Distortion::default(), &SensorModel::default(), &mut rng).is_err());
    }
}
