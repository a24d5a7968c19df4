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
//!   pinhole: the image is a conic C (f = p^T C p < 0 inside); along the
//!     gradient through the pixel's centre the rim is at distance t (a
//!     quadratic's root), and the pixel's area inside is that of the line
//!     at t, less the sliver between it and the arc, kappa L^3 / 24 (kappa
//!     the rim's curvature, L the chord); within 2 grey levels of 32 x 32
//!     samples per pixel
//!   through a lens, or a disc under 4 px across: exact where the pixel's
//!     four corners agree, else 16 x 16 samples, each sample's ray through
//!     the inverse lens met with the disc's plane
//! E(i, j)  = background + (foreground - background) coverage      grey levels
//! E       <- E * G(blur_sigma_px)                                  defocus
//! I(i, j)  = round(clamp(E + N(0, read^2 + E / gain), 0, 255))     8 bits
//! ```
//!
//! `gain` is in electrons per grey level (shot noise: a pixel of mean `E`
//! grey levels holds `E gain` electrons, Poisson, here Gaussian); 0 turns
//! shot noise off.

use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use vgrasp_core::camera::{CameraError, Distortion, Intrinsics};
use vgrasp_core::image::{Frame, Patch};

/// The widest dot window rendered, px: a dot nearly on the camera would
/// ask for a window the size of a city.
const MAX_WINDOW_PX: f64 = 2048.0;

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
    /// An occluder's grey level (an obstacle's or arm link's surface
    /// square to the camera; shaded darker as it turns away).
    pub occluder: f64,
}

impl Default for SensorModel {
    /// A white dot on a dark background, a little defocus, a machine-vision
    /// camera's noise (about 1 grey level read noise, shot noise at 4 e- per
    /// level), grey occluders (80: under the level a bright dot's blob
    /// starts at on this background, 85).
    fn default() -> Self {
        SensorModel {
            background: 40.0,
            foreground: 220.0,
            blur_sigma_px: 0.5,
            read_noise: 1.0,
            gain: 4.0,
            occluder: 80.0,
        }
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
        let levels = [("background", self.background), ("foreground", self.foreground), ("occluder", self.occluder)];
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
    // The rim's nearest point to the camera plane must be in front of it.
    let (axes, centre) = (dot.cam_T_dot.rotation.to_rotation_matrix(), dot.cam_T_dot.translation.vector);
    let z_min = centre.z - dot.radius * axes[(2, 0)].hypot(axes[(2, 1)]);
    if !(z_min > vgrasp_core::camera::MIN_DEPTH) {
        return Err(CameraError::BehindCamera { z: z_min }.into());
    }
    // The window: the rim's image, grown. Through a pinhole, the conic's
    // tangents u = const and v = const (its dual, C* = C^-1: l^T C* l = 0
    // for l = (1, 0, -u)); through a lens, 64 points of the rim.
    let conic = image_conic(dot, k).filter(|_| lens.is_none());
    let extent = conic.and_then(|c| {
        let d = c.try_inverse()?;
        let span = |a: f64, b: f64, c: f64| {
            let root = (b * b - a * c).sqrt();
            ((b - root) / c, (b + root) / c)
        };
        let (u0, u1) = span(d[(0, 0)], d[(0, 2)], d[(2, 2)]);
        let (v0, v1) = span(d[(1, 1)], d[(1, 2)], d[(2, 2)]);
        let (lo, hi) = (Vector2::new(u0.min(u1), v0.min(v1)), Vector2::new(u0.max(u1), v0.max(v1)));
        (lo.iter().chain(hi.iter()).all(|x| x.is_finite())).then_some((lo, hi))
    });
    let (lo, hi) = match extent {
        Some(e) => e,
        None => {
            let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
            for k_rim in 0..64 {
                let a = k_rim as f64 * std::f64::consts::TAU / 64.0;
                let p = dot.cam_T_dot * Point3::new(dot.radius * a.cos(), dot.radius * a.sin(), 0.0);
                let px = lens.project(k, &p)?;
                lo = lo.inf(&px);
                hi = hi.sup(&px);
            }
            (lo, hi)
        }
    };
    let margin = (3.0 * model.blur_sigma_px).ceil() + 2.0;
    let across = (hi - lo).max() + 2.0 * margin;
    if !(across <= MAX_WINDOW_PX) {
        return Err(RenderError::Invalid { what: "dot's image across (px)", value: across, why: "at most 2048 px" });
    }
    let (x0, y0) = ((lo.x - margin).floor() as i64, (lo.y - margin).floor() as i64);
    let (x1, y1) = ((hi.x + margin).ceil() as i64, (hi.y + margin).ceil() as i64);
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let contrast = model.foreground - model.background;
    let mut grey = vec![model.background; w * h];
    // Through a pinhole the disc's image is a conic: each pixel's coverage
    // from its signed distance to it (module doc). Through a lens, or for a
    // disc under 4 px across (its rim too curved for a straight edge in a
    // pixel), the ray samples.
    match conic.filter(|_| (hi - lo).min() >= 4.0) {
        Some(conic) => {
            for r in 0..h {
                for c in 0..w {
                    let p = Vector3::new((x0 + c as i64) as f64, (y0 + r as i64) as f64, 1.0);
                    let cp = conic * p;
                    let (f, gu, gv) = (p.dot(&cp), 2.0 * cp.x, 2.0 * cp.y);
                    let g = (gu * gu + gv * gv).sqrt();
                    // Well inside or outside (over a pixel from the rim):
                    // nothing to integrate.
                    if g > 0.0 && f.abs() > 1.5 * g {
                        if f < 0.0 {
                            grey[r * w + c] += contrast;
                        }
                    } else if g > 0.0 {
                        // The rim's curvature, for the arc's bulge inside the
                        // tangent line: kappa = (f_uu f_v^2 - 2 f_uv f_u f_v
                        // + f_vv f_u^2) / |grad f|^3.
                        let (fuu, fvv, fuv) = (2.0 * conic[(0, 0)], 2.0 * conic[(1, 1)], 2.0 * conic[(0, 1)]);
                        let kappa = (fuu * gv * gv - 2.0 * fuv * gu * gv + fvv * gu * gu) / (g * g * g);
                        // Where the rim crosses the normal through the
                        // centre: f(p + t n) = a t^2 + g t + f = 0, the root
                        // nearest 0 (-f / g where the line misses it).
                        let (nu, nv) = (gu / g, gv / g);
                        let a = conic[(0, 0)] * nu * nu + 2.0 * conic[(0, 1)] * nu * nv + conic[(1, 1)] * nv * nv;
                        let disc = g * g - 4.0 * a * f;
                        let t = if disc >= 0.0 { -2.0 * f / (g + disc.sqrt()) } else { -f / g };
                        grey[r * w + c] += contrast * pixel_inside(t, nu, nv, kappa);
                    }
                }
            }
        }
        None => {
            let disc = DiscHit::new(dot, k, lens);
            // Corners on the pixel grid's corners (i - 1/2, j - 1/2).
            let corner = |c: usize, r: usize| disc.inside((x0 + c as i64) as f64 - 0.5, (y0 + r as i64) as f64 - 0.5);
            let corners: Vec<bool> =
                (0..=h).flat_map(|r| (0..=w).map(move |c| (c, r))).map(|(c, r)| corner(c, r)).collect();
            // A disc under two pixels across could fall between corners: sample all.
            let small = (hi - lo).min() < 2.0;
            for r in 0..h {
                for c in 0..w {
                    // The corners of this pixel and its neighbours: an arc
                    // can bulge into a pixel between its own corners.
                    let (ca, cb) = (c.saturating_sub(1), (c + 2).min(w));
                    let (ra, rb) = (r.saturating_sub(1), (r + 2).min(h));
                    let block = (ra..=rb).flat_map(|rr| (ca..=cb).map(move |cc| (cc, rr)));
                    let n = block.clone().filter(|&(cc, rr)| corners[rr * (w + 1) + cc]).count();
                    let all = block.count();
                    let coverage = if !small && n == all {
                        1.0
                    } else if !small && n == 0 {
                        0.0
                    } else {
                        let (u0, v0) = ((x0 + c as i64) as f64 - 0.5, (y0 + r as i64) as f64 - 0.5);
                        let step = 1.0 / SAMPLES as f64;
                        let mut hits = 0;
                        for sv in 0..SAMPLES {
                            for su in 0..SAMPLES {
                                let (u, v) = (u0 + (su as f64 + 0.5) * step, v0 + (sv as f64 + 0.5) * step);
                                hits += usize::from(disc.inside(u, v));
                            }
                        }
                        hits as f64 / (SAMPLES * SAMPLES) as f64
                    };
                    grey[r * w + c] = model.background + contrast * coverage;
                }
            }
        }
    }
    if model.blur_sigma_px > 0.0 {
        blur(&mut grey, w, h, model.blur_sigma_px, model.background);
    }
    Ok(Patch { x0, y0, width: w, height: h, pixels: quantise(&grey, model, rng) })
}

/// The sensor's read and shot noise on expected grey levels `grey`, then
/// 8-bit rounding: `round(clamp(e + sigma z))`, `sigma^2 = read^2 + e / gain`.
/// (A table of 2^16 normal quantiles, as the background has for its one
/// level, 16 bits a pixel, gained 5 % of a tracking cycle, within the
/// machine's noise: not worth a second noise stream.)
pub(crate) fn quantise<R: Rng + ?Sized>(grey: &[f64], model: &SensorModel, rng: &mut R) -> Vec<u8> {
    grey.iter().map(|&e| noisy_level(e, model, rng)).collect()
}

/// One pixel of [`quantise`]: expected level `e` with the sensor's noise,
/// rounded to 8 bits.
pub(crate) fn noisy_level<R: Rng + ?Sized>(e: f64, model: &SensorModel, rng: &mut R) -> u8 {
    let var = model.read_noise * model.read_noise + if model.gain > 0.0 { e / model.gain } else { 0.0 };
    let noisy = if var > 0.0 {
        let z: f64 = StandardNormal.sample(rng);
        e + var.sqrt() * z
    } else {
        e
    };
    to_level(noisy)
}

/// `round(clamp(x, 0, 255))` as an 8-bit level, without `f64::round` (a
/// call into libm without SSE 4.1: a twentieth of a tracking cycle): the
/// clamped value truncated, plus one if its fraction (exact) is half or
/// more. (Truncating `x + 1/2` would not do: `0.5 - 2^-54 + 0.5` rounds
/// to 1.)
#[inline]
pub(crate) fn to_level(x: f64) -> u8 {
    let y = x.clamp(0.0, 255.0);
    let whole = y as u8;
    whole + u8::from(y - whole as f64 >= 0.5)
}

/// The disc's image through the pinhole `k` as a conic in pixels,
/// `C = H^-T diag(1, 1, -r^2) H^-1` with `H = K [r1 r2 t]` the plane's
/// homography: `p^T C p < 0` inside, for `p = (u, v, 1)`. `None` when the
/// disc is seen edge-on (`H` singular).
fn image_conic(dot: &Dot, k: &Intrinsics) -> Option<Matrix3<f64>> {
    let rot = dot.cam_T_dot.rotation.to_rotation_matrix();
    let t = dot.cam_T_dot.translation.vector;
    let plane = Matrix3::from_columns(&[rot.matrix().column(0).into_owned(), rot.matrix().column(1).into_owned(), t]);
    let h_inv = (k.matrix() * plane).try_inverse()?;
    let q = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -dot.radius * dot.radius));
    Some(h_inv.transpose() * q * h_inv)
}

/// The area of the unit pixel centred on the origin where `n . x <= s`
/// (`n = (nx, ny)` a unit vector): the distribution function of `n . x`
/// for `x` uniform on the pixel, a trapezoid's integral,
///
/// ```text
/// a >= b the sorted |nx|, |ny|;  e = (a + b) / 2,  m = (a - b) / 2
/// s <= -e: 0   -e..-m: (s + e)^2 / (2ab)   -m..m: 1/2 + s / a
/// m..e: 1 - (e - s)^2 / (2ab)   s >= e: 1
/// ```
fn square_below(s: f64, nx: f64, ny: f64) -> f64 {
    let (a, b) = if nx.abs() >= ny.abs() { (nx.abs(), ny.abs()) } else { (ny.abs(), nx.abs()) };
    let (e, m) = ((a + b) / 2.0, (a - b) / 2.0);
    if s <= -e {
        0.0
    } else if s >= e {
        1.0
    } else if b < 1e-9 || (-m..=m).contains(&s) {
        (0.5 + s / a).clamp(0.0, 1.0)
    } else if s < -m {
        (s + e) * (s + e) / (2.0 * a * b)
    } else {
        1.0 - (e - s) * (e - s) / (2.0 * a * b)
    }
}

/// The area of the unit pixel inside a curve crossing its centre's normal
/// at `s` (outward normal `n`) with curvature `kappa` (px^-1, > 0 for a
/// convex inside): the half-plane `n . x <= s`'s area less the sliver
/// between the tangent line and the arc, `int kappa x^2 / 2 dx` over the
/// chord, `kappa L^3 / 24` (`L` the chord's length, the density of `n . x`
/// at `s`).
fn pixel_inside(s: f64, nx: f64, ny: f64, kappa: f64) -> f64 {
    let (a, b) = if nx.abs() >= ny.abs() { (nx.abs(), ny.abs()) } else { (ny.abs(), nx.abs()) };
    let (e, m) = ((a + b) / 2.0, (a - b) / 2.0);
    let chord = if s <= -e || s >= e {
        0.0
    } else if b < 1e-9 || (-m..=m).contains(&s) {
        1.0 / a
    } else {
        (e - s.abs()) / (a * b)
    };
    (square_below(s, nx, ny) - kappa * chord * chord * chord / 24.0).clamp(0.0, 1.0)
}

/// A whole frame of `k`'s size: the background with the sensor's noise
/// everywhere, each of `dots` rendered ([`render_dot`]) and pasted over
/// it, later dots over earlier ones. Dots behind the camera are left out.
pub fn render_frame<R: Rng + ?Sized>(
    dots: &[Dot],
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    rng: &mut R,
) -> Result<Frame, RenderError> {
    model.validate()?;
    let (w, h) = (k.width as usize, k.height as usize);
    // The background's grey level is round(clamp(e + sigma z)): a
    // distribution over 256 levels, drawn by its inverse CDF from one
    // uniform each (the same law as a Gaussian per pixel, five times
    // cheaper).
    let mut pixels = vec![0; w * h];
    Background::new(model).fill(&mut pixels, rng);
    let mut frame = Frame { width: w, height: h, pixels };
    for dot in dots {
        match render_dot(dot, k, lens, model, rng) {
            Ok(patch) => frame.paste(&patch),
            Err(RenderError::Camera(_)) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(frame)
}

/// The background's grey levels with the sensor's noise: `round(clamp(e +
/// sigma z))` for the background level `e`, `sigma^2 = read^2 + e / gain`,
/// drawn by the inverse CDF of the 256 levels, tabulated once at 2^16
/// points: a pixel is 16 random bits and a look-up, four pixels a 64-bit
/// draw. (Each level's probability is kept to 2^-16: levels rarer than
/// that, beyond about 4.3 sigma, are not drawn.) The background is most of
/// every window and frame rendered, and one uniform and a search of the
/// CDF a pixel was a third of a tracking cycle.
#[derive(Debug, Clone)]
pub struct Background {
    /// `level[i]`: the level of the uniform `(i + 1/2) / 2^16`.
    level: Box<[u8]>,
}

impl Background {
    /// The background of `model` (validated by the caller).
    pub fn new(model: &SensorModel) -> Self {
        let e = model.background;
        let sigma = (model.read_noise * model.read_noise + if model.gain > 0.0 { e / model.gain } else { 0.0 }).sqrt();
        let cdf = level_cdf(e, sigma);
        // The uniforms rise, so the level only climbs: one walk up the CDF.
        let mut g = 0;
        let level = (0..1usize << 16)
            .map(|i| {
                let u = (i as f64 + 0.5) / 65536.0;
                while g < 255 && cdf[g] <= u {
                    g += 1;
                }
                g as u8
            })
            .collect();
        Background { level }
    }

    /// Fills `pixels` with background levels.
    pub fn fill<R: Rng + ?Sized>(&self, pixels: &mut [u8], rng: &mut R) {
        let mut quads = pixels.chunks_exact_mut(4);
        for quad in &mut quads {
            let bits = rng.next_u64();
            for (k, p) in quad.iter_mut().enumerate() {
                *p = self.level[(bits >> (16 * k)) as usize & 0xffff];
            }
        }
        let rest = quads.into_remainder();
        if !rest.is_empty() {
            let bits = rng.next_u64();
            for (k, p) in rest.iter_mut().enumerate() {
                *p = self.level[(bits >> (16 * k)) as usize & 0xffff];
            }
        }
    }
}

/// Lays the part of `from` that lies in `into` (both frame-placed) over
/// it: each pixel the brighter of the two for bright dots, the darker for
/// dark ones, so a dot's window (its background margin) does not cover a
/// neighbouring dot.
pub fn paste_patch(into: &mut Patch, from: &Patch, bright: bool) {
    let (c0, c1) = (from.x0.max(into.x0), (from.x0 + from.width as i64).min(into.x0 + into.width as i64));
    let (r0, r1) = (from.y0.max(into.y0), (from.y0 + from.height as i64).min(into.y0 + into.height as i64));
    if c0 >= c1 || r0 >= r1 {
        return;
    }
    let n = (c1 - c0) as usize;
    for r in r0..r1 {
        let src = (r - from.y0) as usize * from.width + (c0 - from.x0) as usize;
        let dst = (r - into.y0) as usize * into.width + (c0 - into.x0) as usize;
        for (a, b) in into.pixels[dst..dst + n].iter_mut().zip(&from.pixels[src..src + n]) {
            *a = if bright { (*a).max(*b) } else { (*a).min(*b) };
        }
    }
}

/// `cdf[g] = P(level <= g)` for `level = round(clamp(e + sigma z, 0, 255))`,
/// `z` standard normal (a step at `e` for `sigma = 0`).
fn level_cdf(e: f64, sigma: f64) -> [f64; 256] {
    let mut cdf = [0.0; 256];
    for (g, c) in cdf.iter_mut().enumerate() {
        // Level g takes e + sigma z in [g - 1/2, g + 1/2); 255 takes the rest.
        *c = if g == 255 {
            1.0
        } else if sigma > 0.0 {
            normal_cdf((g as f64 + 0.5 - e) / sigma)
        } else if (g as f64 + 0.5) > e {
            1.0
        } else {
            0.0
        };
    }
    cdf
}

/// The standard normal distribution function (Abramowitz and Stegun
/// 7.1.26 for erf, error under 1.5e-7).
fn normal_cdf(x: f64) -> f64 {
    let t = x.abs() / std::f64::consts::SQRT_2;
    let k = 1.0 / (1.0 + 0.327_591_1 * t);
    let poly =
        k * (0.254_829_592 + k * (-0.284_496_736 + k * (1.421_413_741 + k * (-1.453_152_027 + k * 1.061_405_429))));
    let erf = 1.0 - poly * (-t * t).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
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
pub(crate) fn blur(grey: &mut [f64], w: usize, h: usize, sigma: f64, outside: f64) {
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / sum).collect();
    let mut tmp = vec![0.0; w * h];
    // Along rows (neighbours 1 apart, w of them), then along columns (w
    // apart, h of them).
    blur_pass(grey, &mut tmp, w, h, &kernel, radius, true, outside);
    blur_pass(&tmp, grey, w, h, &kernel, radius, false, outside);
}

/// One direction of [`blur`]: `dst = src * kernel` along rows or columns.
#[allow(clippy::too_many_arguments)]
fn blur_pass(src: &[f64], dst: &mut [f64], w: usize, h: usize, kernel: &[f64], radius: i64, rows: bool, outside: f64) {
    // Each output pixel is `sum_k g_k v_k`, taps in order from 0.0 (as
    // `Iterator::sum`), neighbours past the edge `outside`. The interior
    // is summed a whole run at a time, tap by tap (the compiler vectorises
    // the runs); each pixel's sum is the same operations in the same order.
    let r = radius.max(0) as usize;
    if rows {
        for (s_row, d_row) in src.chunks_exact(w).zip(dst.chunks_exact_mut(w)) {
            if w > 2 * r {
                let inner = &mut d_row[r..w - r];
                inner.fill(0.0);
                for (k, g) in kernel.iter().enumerate() {
                    for (d, v) in inner.iter_mut().zip(&s_row[k..k + w - 2 * r]) {
                        *d += g * v;
                    }
                }
            }
            for c in (0..w).filter(|&c| c < r || c + r >= w) {
                d_row[c] = kernel
                    .iter()
                    .enumerate()
                    .map(|(k, g)| {
                        let n = c as i64 + k as i64 - radius;
                        g * if (0..w as i64).contains(&n) { s_row[n as usize] } else { outside }
                    })
                    .sum();
            }
        }
    } else {
        for (row, d_row) in dst.chunks_exact_mut(w).enumerate() {
            d_row.fill(0.0);
            for (k, g) in kernel.iter().enumerate() {
                let n = row as i64 + k as i64 - radius;
                if (0..h as i64).contains(&n) {
                    let s_row = &src[n as usize * w..(n as usize + 1) * w];
                    for (d, v) in d_row.iter_mut().zip(s_row) {
                        *d += g * v;
                    }
                } else {
                    let gv = g * outside;
                    d_row.iter_mut().for_each(|d| *d += gv);
                }
            }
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

    /// The conic's coverage against each pixel's area sampled 32 x 32 by
    /// rays, for discs facing the camera and tilted; and the sampled path
    /// (a lens of k1 = 1e-12) against the same.
    #[test]
    fn the_conic_and_the_samples_draw_the_same_dot() {
        let rng = &mut rand::rngs::StdRng::seed_from_u64(0);
        let almost = Distortion::new(1e-12, 0.0).unwrap();
        let k = camera();
        for (tilt, r) in [(0.0, 0.004), (0.6, 0.005), (1.1, 0.008)] {
            let rot = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt);
            let dot =
                Dot { cam_T_dot: Isometry3::from_parts(nalgebra::Translation3::new(0.03, -0.02, 0.9), rot), radius: r };
            let m = SensorModel::ideal();
            let hit = DiscHit::new(&dot, &k, &Distortion::default());
            for lens in [Distortion::default(), almost] {
                let p = render_dot(&dot, &k, &lens, &m, rng).unwrap();
                let mut worst = 0.0f64;
                for row in 0..p.height {
                    for col in 0..p.width {
                        let (u, v) = p.centre(col, row);
                        let n = 32;
                        let mut hits = 0;
                        for i in 0..n {
                            for j in 0..n {
                                let (du, dv) = ((i as f64 + 0.5) / n as f64 - 0.5, (j as f64 + 0.5) / n as f64 - 0.5);
                                hits += usize::from(hit.inside(u + du, v + dv));
                            }
                        }
                        let want = m.background + (m.foreground - m.background) * hits as f64 / (n * n) as f64;
                        worst = worst.max((p.pixels[row * p.width + col] as f64 - want).abs());
                    }
                }
                // The samples place an edge along their rows to 1/32 px:
                // a little more than the conic's error.
                let bound = if lens.is_none() { 2.0 } else { 3.0 };
                assert!(worst <= bound, "tilt {tilt}, lens {lens:?}: {worst:.1} grey levels off");
            }
        }
    }

    /// A frame's background has the sensor's mean and spread (read and
    /// shot noise, rounded), and a noiseless one is flat.
    #[test]
    fn the_background_noise_has_the_sensor_law() {
        let rng = &mut rand::rngs::StdRng::seed_from_u64(9);
        let m = SensorModel::default();
        let f = render_frame(&[], &camera(), &Distortion::default(), &m, rng).unwrap();
        let n = f.pixels.len() as f64;
        let mean = f.pixels.iter().map(|&g| g as f64).sum::<f64>() / n;
        let var = f.pixels.iter().map(|&g| (g as f64 - mean).powi(2)).sum::<f64>() / n;
        // sigma^2 = read^2 + e / gain = 1 + 10; rounding adds 1/12.
        assert!((mean - 40.0).abs() < 0.02, "{mean}");
        assert!((var - (11.0 + 1.0 / 12.0)).abs() < 0.15, "{var}");
        let flat = render_frame(&[], &camera(), &Distortion::default(), &SensorModel::ideal(), rng).unwrap();
        assert!(flat.pixels.iter().all(|&g| g == 40));
    }

    /// The blur's runs give, bit for bit, what a tap-by-tap sum per pixel
    /// gives (neighbours past the edge `outside`), on patches narrower
    /// than the kernel too.
    #[test]
    fn the_blur_is_the_per_pixel_sum() {
        let rng = &mut rand::rngs::StdRng::seed_from_u64(8);
        for (w, h, sigma) in [(17, 13, 0.7f64), (5, 40, 1.5), (3, 3, 2.0), (64, 9, 0.4)] {
            let grey: Vec<f64> = (0..w * h).map(|_| rng.random_range(0.0..255.0)).collect();
            let outside = 40.0;
            let radius = (3.0 * sigma).ceil() as i64;
            let kernel: Vec<f64> =
                (-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp()).collect();
            let sum: f64 = kernel.iter().sum();
            let kernel: Vec<f64> = kernel.iter().map(|k| k / sum).collect();
            let pass = |src: &[f64], rows: bool| -> Vec<f64> {
                let mut out = vec![0.0; w * h];
                for r in 0..h as i64 {
                    for c in 0..w as i64 {
                        let mut acc = 0.0;
                        for (k, g) in kernel.iter().enumerate() {
                            let (rr, cc) = if rows { (r, c + k as i64 - radius) } else { (r + k as i64 - radius, c) };
                            let inside = (0..h as i64).contains(&rr) && (0..w as i64).contains(&cc);
                            acc += g * if inside { src[(rr * w as i64 + cc) as usize] } else { outside };
                        }
                        out[(r * w as i64 + c) as usize] = acc;
                    }
                }
                out
            };
            let reference = pass(&pass(&grey, true), false);
            let mut blurred = grey.clone();
            blur(&mut blurred, w, h, sigma, outside);
            assert!(
                blurred.iter().zip(&reference).all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w} x {h}, sigma {sigma}"
            );
        }
    }

    /// `to_level` is `round(x)` clamped to 0..=255: at every half-level
    /// (and either side of it) and on random values past both ends.
    #[test]
    fn to_level_rounds_and_clamps() {
        let reference = |x: f64| x.round().clamp(0.0, 255.0) as u8;
        let mut xs: Vec<f64> = (-3..=260)
            .flat_map(|k| {
                let h = k as f64 + 0.5;
                [h, h.next_down(), h.next_up(), k as f64]
            })
            .collect();
        let rng = &mut rand::rngs::StdRng::seed_from_u64(3);
        xs.extend((0..100_000).map(|_| rng.random_range(-20.0..280.0)));
        for x in xs {
            assert_eq!(to_level(x), reference(x), "{x}");
        }
        assert_eq!(to_level(f64::NAN), 0);
    }

    /// The table draws each level with its probability under the sensor's
    /// law (the normal CDF's steps) to the table's resolution, 2^-16.
    #[test]
    fn the_background_table_keeps_each_levels_probability() {
        for model in [SensorModel::default(), SensorModel { read_noise: 4.0, gain: 0.5, ..SensorModel::default() }] {
            let e = model.background;
            let sigma = (model.read_noise.powi(2) + e / model.gain).sqrt();
            let table = Background::new(&model);
            let mut counts = [0usize; 256];
            table.level.iter().for_each(|&g| counts[g as usize] += 1);
            for g in 0..256 {
                let below = |x: f64| if x <= 0.0 { 0.0 } else { normal_cdf((x - 0.5 - e) / sigma) };
                let p = if g == 255 { 1.0 - below(255.0) } else { below(g as f64 + 1.0) - below(g as f64) };
                let drawn = counts[g] as f64 / 65536.0;
                assert!((drawn - p).abs() <= 1.0 / 65536.0 + 1e-9, "level {g}: {drawn} vs {p}");
            }
        }
    }

    /// The window from the conic's tangents is the one 64 rim points give
    /// (the lens path), to the pixel.
    #[test]
    fn the_conic_window_is_the_rim_window() {
        let rng = &mut rand::rngs::StdRng::seed_from_u64(0);
        let almost = Distortion::new(1e-12, 0.0).unwrap();
        for tilt in [0.0, 0.5, 1.2] {
            let rot = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt);
            let dot = Dot {
                cam_T_dot: Isometry3::from_parts(nalgebra::Translation3::new(-0.1, 0.07, 1.1), rot),
                radius: 0.01,
            };
            let a = render_dot(&dot, &camera(), &Distortion::default(), &SensorModel::ideal(), rng).unwrap();
            let b = render_dot(&dot, &camera(), &almost, &SensorModel::ideal(), rng).unwrap();
            assert_eq!((a.x0, a.y0, a.width, a.height), (b.x0, b.y0, b.width, b.height), "tilt {tilt}");
        }
    }

    /// The pixel's area below a line, against 400 x 400 samples.
    #[test]
    fn square_coverage_is_the_sampled_area() {
        for (s, angle) in [(0.0, 0.3), (0.2, 0.3), (-0.45, 1.0), (0.6, 0.7), (0.1, 0.0), (-0.3, 1.5707963)] {
            let (nx, ny) = (f64::cos(angle), f64::sin(angle));
            let n = 400;
            let mut hits = 0;
            for i in 0..n {
                for j in 0..n {
                    let (x, y) = ((i as f64 + 0.5) / n as f64 - 0.5, (j as f64 + 0.5) / n as f64 - 0.5);
                    hits += usize::from(nx * x + ny * y <= s);
                }
            }
            let sampled = hits as f64 / (n * n) as f64;
            assert!((square_below(s, nx, ny) - sampled).abs() < 3e-3, "s {s} angle {angle}");
        }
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
        let huge = Dot { cam_T_dot: Isometry3::translation(0.0, 0.0, 0.01), radius: 0.5 };
        let e = render_dot(&huge, &camera(), &Distortion::default(), &SensorModel::default(), &mut rng);
        assert!(matches!(e, Err(RenderError::Invalid { .. })), "{e:?}");
        let zero = Dot { radius: 0.0, ..dot };
        assert!(render_dot(&zero, &camera(), &Distortion::default(), &SensorModel::default(), &mut rng).is_err());
    }
}
