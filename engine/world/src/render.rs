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
//!
//! A dot's `E` is its [`Shade`]. The noise `N` is drawn by its inverse
//! distribution function from 16 random bits a pixel ([`Grain`]); in a
//! frame, those bits are a function of the pixel and of the exposure's key
//! ([`FrameNoise`]), so every window of one exposure holds the same
//! pixels ([`Background::fill_keyed`] for the background's level,
//! [`Shade::lay_levels`] for a dot over it), and a patch rendered on its
//! own draws them from a generator in turn ([`render_dot`], [`quantise`]).

use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};
use rand::Rng;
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
/// px): [`shade_dot`]'s expected levels with the sensor's noise on every
/// pixel ([`quantise`]). Noise draws from `rng`.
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
    let shade = shade_dot(dot, k, lens, model)?;
    let pixels = quantise(&shade.grey, model, rng);
    Ok(Patch { x0: shade.x0, y0: shade.y0, width: shade.width, height: shade.height, pixels })
}

/// A dot's (or a tag's) expected grey levels over its window, before
/// noise (the module's `E` after the blur): what [`render_dot`] quantises,
/// and what the world lays over each window it reads (its noise drawn once
/// an exposure, [`Shade::draw_noise`], then laid, [`Shade::lay_levels`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Shade {
    /// The frame column of the window's first column.
    pub x0: i64,
    /// The frame row of its first row.
    pub y0: i64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Expected levels, `height` rows of `width`.
    pub grey: Vec<f64>,
    /// Each row's columns `[first, end)` holding the dot: outside them the
    /// level is the background's (to 1e-9 grey levels: the blur's
    /// rounding).
    pub spans: Vec<(usize, usize)>,
}

/// The buffers [`shade_dot_into`] works in (the blur's), kept by a caller
/// that renders every cycle.
#[derive(Debug, Clone, Default)]
pub struct ShadeScratch {
    blur: Vec<f64>,
    kernel: Vec<f64>,
    /// Each row's runs in the blur (`blur_shade`).
    runs: Vec<[usize; 4]>,
    corners: Vec<bool>,
}

/// [`render_dot`]'s expected levels, without noise.
///
/// # Errors
/// As [`render_dot`].
pub fn shade_dot(dot: &Dot, k: &Intrinsics, lens: &Distortion, model: &SensorModel) -> Result<Shade, RenderError> {
    let mut shade = Shade::default();
    shade_dot_into(dot, k, lens, model, &mut shade, &mut ShadeScratch::default())?;
    Ok(shade)
}

/// [`shade_dot`] into `shade`, reusing its buffers and `scratch`'s (no
/// allocation once they are as large as the dot's window).
///
/// # Errors
/// As [`render_dot`]; `shade` is then left as it was, or emptied.
pub fn shade_dot_into(
    dot: &Dot,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    shade: &mut Shade,
    scratch: &mut ShadeScratch,
) -> Result<(), RenderError> {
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
    (shade.x0, shade.y0, shade.width, shade.height) = (x0, y0, w, h);
    let grey = &mut shade.grey;
    grey.clear();
    grey.resize(w * h, model.background);
    // Through a pinhole the disc's image is a conic: each pixel's coverage
    // from its signed distance to it (module doc). Through a lens, or for a
    // disc under 4 px across (its rim too curved for a straight edge in a
    // pixel), the ray samples.
    match conic.filter(|_| (hi - lo).min() >= 4.0) {
        Some(conic) => {
            // f = p^T C p and its gradient 2 C p (the top two rows), C's
            // rows dotted with p = (u, v, 1): each row's part in v once.
            let (fuu, fvv, fuv) = (2.0 * conic[(0, 0)], 2.0 * conic[(1, 1)], 2.0 * conic[(0, 1)]);
            // Pixels whose centre is over 2 px from the conic's box are
            // over 2 px from it: not covered (the margin's background).
            let near = |a: f64, b: f64, origin: i64, n: usize| {
                let first = ((a - 2.0).ceil() as i64 - origin).clamp(0, n as i64) as usize;
                let end = ((b + 2.0).floor() as i64 - origin + 1).clamp(0, n as i64) as usize;
                first..end.max(first)
            };
            let (rows, cols) = (near(lo.y, hi.y, y0, h), near(lo.x, hi.x, x0, w));
            for r in rows {
                let v = (y0 + r as i64) as f64;
                let row = |i: usize| conic[(i, 1)] * v + conic[(i, 2)];
                let (bx, by, bz) = (row(0), row(1), row(2));
                for c in cols.clone() {
                    let u = (x0 + c as i64) as f64;
                    let (cx, cy, cz) = (conic[(0, 0)] * u + bx, conic[(1, 0)] * u + by, conic[(2, 0)] * u + bz);
                    let (f, gu, gv) = (u * cx + v * cy + cz, 2.0 * cx, 2.0 * cy);
                    let g2 = gu * gu + gv * gv;
                    // Well inside or outside (over a pixel and a half from
                    // the rim, to first order): nothing to integrate.
                    if g2 > 0.0 && f * f > 2.25 * g2 {
                        if f < 0.0 {
                            grey[r * w + c] += contrast;
                        }
                    } else if g2 > 0.0 {
                        let g = g2.sqrt();
                        let per_g = 1.0 / g;
                        // The rim's curvature, for the arc's bulge inside the
                        // tangent line: kappa = (f_uu f_v^2 - 2 f_uv f_u f_v
                        // + f_vv f_u^2) / |grad f|^3.
                        let kappa = (fuu * gv * gv - 2.0 * fuv * gu * gv + fvv * gu * gu) * (per_g * per_g * per_g);
                        // Where the rim crosses the normal through the
                        // centre: f(p + t n) = a t^2 + g t + f = 0, the root
                        // nearest 0 (-f / g where the line misses it).
                        let (nu, nv) = (gu * per_g, gv * per_g);
                        let a = conic[(0, 0)] * nu * nu + 2.0 * conic[(0, 1)] * nu * nv + conic[(1, 1)] * nv * nv;
                        let disc = g2 - 4.0 * a * f;
                        let t = if disc >= 0.0 { -2.0 * f / (g + disc.sqrt()) } else { -f * per_g };
                        grey[r * w + c] += contrast * pixel_inside(t, nu, nv, kappa);
                    }
                }
            }
        }
        None => {
            let disc = DiscHit::new(dot, k, lens);
            // Corners on the pixel grid's corners (i - 1/2, j - 1/2).
            let corners = &mut scratch.corners;
            corners.clear();
            for r in 0..=h {
                for c in 0..=w {
                    corners.push(disc.inside((x0 + c as i64) as f64 - 0.5, (y0 + r as i64) as f64 - 0.5));
                }
            }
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
        gaussian(model.blur_sigma_px, &mut scratch.kernel);
        blur_shade(grey, w, h, model.background, model.background + contrast, scratch);
    }
    shade.mark_spans(model.background);
    Ok(())
}

impl Shade {
    /// Finds each row's span (`spans`) from `grey`: the columns whose
    /// level is not `background`.
    pub fn mark_spans(&mut self, background: f64) {
        self.spans.clear();
        for row in self.grey.chunks_exact(self.width.max(1)) {
            let differs = |g: &f64| (g - background).abs() > 1e-9;
            let span = match row.iter().position(differs) {
                Some(first) => (first, row.len() - row.iter().rev().position(differs).unwrap_or(0)),
                None => (0, 0),
            };
            self.spans.push(span);
        }
    }

    /// Each pixel's level with the frame's noise (`grain`, `noise`: the
    /// uniform of that pixel) into `levels`, row-major as `grey`; pixels
    /// outside the spans are left at 0 (they are not laid).
    pub fn draw_noise(&self, grain: &Grain, noise: &FrameNoise, levels: &mut Vec<u8>) {
        levels.clear();
        levels.resize(self.grey.len(), 0);
        if self.width == 0 {
            return;
        }
        let rows = self.grey.chunks_exact(self.width).zip(levels.chunks_exact_mut(self.width));
        for (r, ((grey, out), &(first, end))) in rows.zip(&self.spans).enumerate() {
            let v = self.y0 + r as i64;
            // The row's noise, a 64-bit word for four pixels.
            let mut word = (i64::MIN, 0);
            for c in first..end {
                let u = self.x0 + c as i64;
                if word.0 != u >> 2 {
                    word = (u >> 2, noise.word(u >> 2, v));
                }
                out[c] = grain.level(grey[c], (word.1 >> (16 * (u & 3))) as u16);
            }
        }
    }

    /// Lays the shade's noisy `levels` ([`Shade::draw_noise`]) over
    /// `window` (both frame-placed): each pixel of the window in one of the
    /// shade's spans (where its level is not the background's) takes the
    /// shade's level where brighter than the window's (darker, for dark
    /// dots), and where `visible(u, v, i)` (frame pixel, its index in the
    /// window) says nothing stands in front. With one uniform a pixel, the
    /// noisy level rises with the expected one, so the brighter of two is
    /// the one whose expected level is brighter: a neighbouring dot's pixel
    /// stays, and the background's noise is not drawn twice.
    pub fn lay_levels(
        &self,
        levels: &[u8],
        window: &mut Patch,
        bright: bool,
        mut visible: impl FnMut(i64, i64, usize) -> bool,
    ) {
        let (c0, c1) = (self.x0.max(window.x0), (self.x0 + self.width as i64).min(window.x0 + window.width as i64));
        let (r0, r1) = (self.y0.max(window.y0), (self.y0 + self.height as i64).min(window.y0 + window.height as i64));
        for v in r0..r1 {
            let r = (v - self.y0) as usize;
            let (first, end) = self.spans[r];
            let (a, b) = (c0.max(self.x0 + first as i64), c1.min(self.x0 + end as i64));
            if a >= b {
                continue;
            }
            let from = &levels[r * self.width + (a - self.x0) as usize..][..(b - a) as usize];
            let row = (v - window.y0) as usize * window.width + (a - window.x0) as usize;
            let into = &mut window.pixels[row..row + (b - a) as usize];
            for ((u, p), &g) in (a..b).zip(into.iter_mut()).zip(from) {
                if visible(u, v, row + (u - a) as usize) {
                    *p = if bright { (*p).max(g) } else { (*p).min(g) };
                }
            }
        }
    }
}

/// The uniforms of one exposure of one camera's frame: 16 bits for each
/// pixel, a function of the pixel and of the exposure's key alone, so that
/// every window read from the frame, and the whole frame saved, hold the
/// same noise at the same pixel. Pixels `4q .. 4q + 3` of row `v` share
/// the 64-bit word SplitMix64 gives at state `key + n gamma`, `n = (v, q)`
/// (Steele, Lea and Flood 2014: `gamma` the golden ratio's odd integer,
/// then Stafford's "mix 13" finaliser).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameNoise {
    key: u64,
}

impl FrameNoise {
    /// A fresh exposure's noise, its key drawn from `rng`.
    pub fn draw<R: Rng + ?Sized>(rng: &mut R) -> Self {
        FrameNoise { key: rng.next_u64() }
    }

    /// The 64 bits of pixels `4q .. 4q + 3` of row `v`.
    #[inline]
    pub fn word(&self, q: i64, v: i64) -> u64 {
        let n = ((v as u32 as u64) << 32) | q as u32 as u64;
        let mut z = self.key.wrapping_add(n.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Pixel `(u, v)`'s 16 bits.
    #[inline]
    pub fn bits(&self, u: i64, v: i64) -> u16 {
        (self.word(u >> 2, v) >> (16 * (u & 3))) as u16
    }
}

/// The sensor's read and shot noise on expected grey levels `grey`, then
/// 8-bit rounding ([`Grain::level`]), 16 random bits a pixel.
pub fn quantise<R: Rng + ?Sized>(grey: &[f64], model: &SensorModel, rng: &mut R) -> Vec<u8> {
    let (grain, mut bits) = (Grain::new(model), Bits::default());
    if !grain.is_noisy() {
        // Nothing drawn without noise.
        return grey.iter().map(|&e| to_level(e)).collect();
    }
    grey.iter().map(|&e| grain.level(e, bits.next(rng))).collect()
}

/// The sensor's noise law, `round(clamp(e + sigma(e) z))` with
/// `sigma(e)^2 = read^2 + e / gain`: `z` a standard normal drawn by its
/// inverse distribution function, tabulated at the 2^16 uniforms `(i +
/// 1/2) / 2^16` (16 random bits a pixel, the background table's
/// resolution: the law's tails past 4.3 sigma are not drawn).
#[derive(Debug, Clone, Copy)]
pub struct Grain {
    read2: f64,
    /// `1 / gain`, 0 without shot noise.
    per_level: f64,
    quantile: &'static [i16; 1 << 16],
}

impl Grain {
    /// The noise of `model` (validated by the caller).
    pub fn new(model: &SensorModel) -> Self {
        let per_level = if model.gain > 0.0 { 1.0 / model.gain } else { 0.0 };
        Grain { read2: model.read_noise * model.read_noise, per_level, quantile: quantiles() }
    }

    /// Whether the sensor has any noise.
    pub fn is_noisy(&self) -> bool {
        self.read2 > 0.0 || self.per_level > 0.0
    }

    /// Expected level `e` with the noise of the uniform `bits / 2^16` (its
    /// 16 low bits), rounded to 8 bits.
    #[inline]
    pub fn level(&self, e: f64, bits: u16) -> u8 {
        let var = self.read2 + e * self.per_level;
        if var > 0.0 {
            to_level(e + var.sqrt() * (self.quantile[bits as usize] as f64 * QUANTILE_STEP))
        } else {
            to_level(e)
        }
    }
}

/// Sixteen-bit uniforms, four from each 64-bit word of a generator.
#[derive(Debug, Clone, Copy, Default)]
pub struct Bits {
    word: u64,
    left: u32,
}

impl Bits {
    /// The next 16 bits.
    #[inline]
    pub fn next<R: Rng + ?Sized>(&mut self, rng: &mut R) -> u16 {
        if self.left == 0 {
            self.word = rng.next_u64();
            self.left = 4;
        }
        let b = self.word as u16;
        self.word >>= 16;
        self.left -= 1;
        b
    }
}

/// The quantiles' fixed point: `z = q / 2^12` (the tails' 4.3 fit in 16 bits).
const QUANTILE_STEP: f64 = 1.0 / 4096.0;

/// The standard normal's quantiles at `(i + 1/2) / 2^16`, computed once.
fn quantiles() -> &'static [i16; 1 << 16] {
    static TABLE: std::sync::OnceLock<Box<[i16; 1 << 16]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let table: Vec<i16> = (0..1usize << 16)
            .map(|i| (normal_quantile((i as f64 + 0.5) / 65536.0) / QUANTILE_STEP).round() as i16)
            .collect();
        table.into_boxed_slice().try_into().expect("2^16 quantiles")
    })
}

/// The standard normal's quantile `z` with `Phi(z) = p`, `0 < p < 1`:
/// Acklam's rational approximations (relative error under 1.2e-9; a
/// central one for `0.02425 <= p <= 0.97575`, one in `sqrt(-2 ln p)` for
/// each tail).
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] =
        [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    const LOW: f64 = 0.02425;
    let tail = |p: f64| {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        tail(p)
    } else if p > 1.0 - LOW {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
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

/// The area of the unit pixel inside a curve crossing its centre's normal
/// at `s` (outward normal `n`) with curvature `kappa` (px^-1, > 0 for a
/// convex inside): the half-plane `n . x <= s`'s area less the sliver
/// between the tangent line and the arc, `int kappa x^2 / 2 dx` over the
/// chord, `kappa L^3 / 24` (`L` the chord's length, the density of `n . x`
/// at `s`). The half-plane's area is the distribution function of `n . x`
/// for `x` uniform on the pixel, a trapezoid's integral:
///
/// ```text
/// a >= b the sorted |nx|, |ny|;  e = (a + b) / 2,  m = (a - b) / 2
/// s <= -e: 0   -e..-m: (s + e)^2 / (2ab)   -m..m: 1/2 + s / a
/// m..e: 1 - (e - s)^2 / (2ab)   s >= e: 1
/// ```
fn pixel_inside(s: f64, nx: f64, ny: f64, kappa: f64) -> f64 {
    let (a, b) = if nx.abs() >= ny.abs() { (nx.abs(), ny.abs()) } else { (ny.abs(), nx.abs()) };
    let (e, m) = ((a + b) / 2.0, (a - b) / 2.0);
    // The trapezoid's cases, and the chord in each.
    let (below, chord) = if s <= -e {
        (0.0, 0.0)
    } else if s >= e {
        (1.0, 0.0)
    } else if b < 1e-9 || (-m..=m).contains(&s) {
        let per = 1.0 / a;
        ((0.5 + s * per).clamp(0.0, 1.0), per)
    } else {
        let per = 1.0 / (a * b);
        let cut = e - s.abs();
        let corner = 0.5 * cut * cut * per;
        (if s < -m { corner } else { 1.0 - corner }, cut * per)
    };
    (below - kappa * chord * chord * chord / 24.0).clamp(0.0, 1.0)
}

/// A whole frame of `k`'s size: the background with the sensor's noise
/// everywhere, each of `dots` laid over it ([`frame_of`]). Dots reaching
/// behind the camera are left out. The frame's noise key is drawn from
/// `rng`.
pub fn render_frame<R: Rng + ?Sized>(
    dots: &[Dot],
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    rng: &mut R,
) -> Result<Frame, RenderError> {
    let mut shades = Vec::with_capacity(dots.len());
    for dot in dots {
        match shade_dot(dot, k, lens, model) {
            Ok(shade) => shades.push(shade),
            Err(RenderError::Camera(_)) => {}
            Err(e) => return Err(e),
        }
    }
    frame_of(&shades, k, model, FrameNoise::draw(rng))
}

/// A whole frame of `k`'s size: the background with `noise`, each of
/// `shades` laid over it ([`Shade::lay_levels`]: for bright dots the brighter
/// level where they overlap, the darker for dark ones).
///
/// # Errors
/// [`RenderError::Invalid`] for a bad model.
pub fn frame_of(
    shades: &[Shade],
    k: &Intrinsics,
    model: &SensorModel,
    noise: FrameNoise,
) -> Result<Frame, RenderError> {
    model.validate()?;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut window = Patch { x0: 0, y0: 0, width: w, height: h, pixels: vec![0; w * h] };
    Background::new(model).fill_keyed(&mut window, &noise);
    let (grain, bright) = (Grain::new(model), model.foreground > model.background);
    let mut levels = Vec::new();
    for shade in shades {
        shade.draw_noise(&grain, &noise, &mut levels);
        shade.lay_levels(&levels, &mut window, bright, |_, _, _| true);
    }
    Ok(Frame { width: w, height: h, pixels: window.pixels })
}

/// The background's grey levels with the sensor's noise: `round(clamp(e +
/// sigma z))` for the background level `e`, `sigma^2 = read^2 + e / gain`,
/// drawn by the inverse CDF of the 256 levels, tabulated once at 2^16
/// points: a pixel is 16 random bits (drawn 256 pixels at a time) and a
/// look-up. (Each level's probability is kept to 2^-16: levels rarer than
/// that, beyond about 4.3 sigma, are not drawn.) The background is most of
/// every window and frame rendered, and one uniform and a search of the
/// CDF a pixel was a third of a tracking cycle.
#[derive(Debug, Clone)]
pub struct Background {
    /// `level[i]`: the level of the uniform `(i + 1/2) / 2^16`.
    level: Box<[u8; 1 << 16]>,
}

impl Background {
    /// The background of `model` (validated by the caller).
    pub fn new(model: &SensorModel) -> Self {
        let e = model.background;
        let sigma = (model.read_noise * model.read_noise + if model.gain > 0.0 { e / model.gain } else { 0.0 }).sqrt();
        let cdf = level_cdf(e, sigma);
        // The uniforms rise, so the level only climbs: one walk up the CDF.
        let mut g = 0;
        let level: Vec<u8> = (0..1usize << 16)
            .map(|i| {
                let u = (i as f64 + 0.5) / 65536.0;
                while g < 255 && cdf[g] <= u {
                    g += 1;
                }
                g as u8
            })
            .collect();
        Background { level: level.into_boxed_slice().try_into().expect("2^16 levels") }
    }

    /// Fills `window` with background levels, each pixel's from its bits
    /// in `noise`.
    pub fn fill_keyed(&self, window: &mut Patch, noise: &FrameNoise) {
        let (w, x0) = (window.width, window.x0);
        window.pixels.resize(w * window.height, 0);
        if w == 0 {
            return;
        }
        let level = &self.level;
        for (r, row) in window.pixels.chunks_exact_mut(w).enumerate() {
            let v = window.y0 + r as i64;
            // The part of the first word in the row, then whole words.
            let lead = ((4 - x0.rem_euclid(4)) % 4).min(w as i64) as usize;
            let (head, rest) = row.split_at_mut(lead);
            let word = noise.word(x0 >> 2, v);
            for (k, p) in head.iter_mut().enumerate() {
                *p = level[(word >> (16 * (x0.rem_euclid(4) as usize + k))) as u16 as usize];
            }
            let q0 = (x0 + lead as i64) >> 2;
            let mut quads = rest.chunks_exact_mut(4);
            for (q, quad) in (q0..).zip(&mut quads) {
                let word = noise.word(q, v);
                quad[0] = level[word as u16 as usize];
                quad[1] = level[(word >> 16) as u16 as usize];
                quad[2] = level[(word >> 32) as u16 as usize];
                quad[3] = level[(word >> 48) as u16 as usize];
            }
            let tail = quads.into_remainder();
            if !tail.is_empty() {
                let q = q0 + ((w - lead) / 4) as i64;
                let word = noise.word(q, v);
                for (k, p) in tail.iter_mut().enumerate() {
                    *p = level[(word >> (16 * k)) as u16 as usize];
                }
            }
        }
    }

    /// Fills `pixels` with background levels, their bits drawn from `rng`
    /// in turn (a patch rendered on its own).
    pub fn fill<R: Rng + ?Sized>(&self, pixels: &mut [u8], rng: &mut R) {
        let mut bits = [0u16; 256];
        for chunk in pixels.chunks_mut(bits.len()) {
            let bits = &mut bits[..chunk.len()];
            rng.fill(bits);
            for (p, &b) in chunk.iter_mut().zip(bits.iter()) {
                *p = self.level[b as usize];
            }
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

/// The standard normal distribution function, `erfc(-x / sqrt 2) / 2`,
/// with `erfc` by its Chebyshev fit (Numerical Recipes' `erfcc`: relative
/// error under 1.2e-7 everywhere, the tails included, where the quantiles
/// need it).
fn normal_cdf(x: f64) -> f64 {
    let y = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * y);
    let poly = -1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    // erfc(y) for y >= 0; Phi(x) = erfc(-x / sqrt 2) / 2.
    let erfc = t * (-y * y + poly).exp();
    if x >= 0.0 {
        1.0 - 0.5 * erfc
    } else {
        0.5 * erfc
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
    blur_with(grey, w, h, sigma, outside, &mut Vec::new(), &mut Vec::new());
}

/// [`blur`] in the caller's buffers.
pub(crate) fn blur_with(
    grey: &mut [f64],
    w: usize,
    h: usize,
    sigma: f64,
    outside: f64,
    tmp: &mut Vec<f64>,
    kernel: &mut Vec<f64>,
) {
    gaussian(sigma, kernel);
    tmp.clear();
    tmp.resize(w * h, 0.0);
    // Along rows (neighbours 1 apart, w of them), then along columns (w
    // apart, h of them).
    blur_pass(grey, tmp, w, h, kernel, true, outside);
    blur_pass(tmp, grey, w, h, kernel, false, outside);
}

/// The blur's kernel for `sigma` into `kernel`: `exp(-d^2 / 2 sigma^2)`
/// for `|d| <= ceil(3 sigma)`, normalised.
fn gaussian(sigma: f64, kernel: &mut Vec<f64>) {
    let radius = (3.0 * sigma).ceil() as i64;
    kernel.clear();
    kernel.extend((-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp()));
    let sum: f64 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
}

/// [`blur`] of a dot's coverage (`scratch.kernel` the kernel, the
/// neighbours past the edge `outside`), where most pixels hold one of two
/// levels: the background `outside` round the dot, `full` inside it.
/// Where all of a pixel's taps hold one of them, it keeps that level
/// exactly; elsewhere it is [`blur`]'s sum, tap by tap. Each row's span
/// of other levels and its run of `full` are found first (the runs of the
/// row pass's output follow from them), so only the rim's band, the
/// kernel's width either side, is summed.
fn blur_shade(grey: &mut [f64], w: usize, h: usize, outside: f64, full: f64, scratch: &mut ShadeScratch) {
    let ShadeScratch { blur: tmp, kernel, runs, .. } = scratch;
    match kernel.len() {
        3 => blur_shade_in::<3>(grey, w, h, kernel, outside, full, tmp, runs),
        5 => blur_shade_in::<5>(grey, w, h, kernel, outside, full, tmp, runs),
        7 => blur_shade_in::<7>(grey, w, h, kernel, outside, full, tmp, runs),
        _ => blur_shade_in::<0>(grey, w, h, kernel, outside, full, tmp, runs),
    }
}

/// [`blur_shade`]'s passes. `runs[r]`: row `r`'s span `[runs[0],
/// runs[1])` off the background, and its run `[runs[2], runs[3])` of
/// `full`, of the row pass's output. Each pixel's sum is the same
/// operations in the same order as [`blur`]'s (the runs are a few pixels
/// long: a pixel at a time). `K` the kernel's length when it is one the
/// compiler unrolls (0: any).
#[allow(clippy::too_many_arguments)]
fn blur_shade_in<const K: usize>(
    grey: &mut [f64],
    w: usize,
    h: usize,
    kernel: &[f64],
    outside: f64,
    full: f64,
    tmp: &mut Vec<f64>,
    runs: &mut Vec<[usize; 4]>,
) {
    let kernel = if K > 0 { &kernel[..K] } else { kernel };
    let (taps, r) = (kernel.len(), kernel.len() / 2);
    tmp.clear();
    tmp.resize(w * h, outside);
    runs.clear();
    if w == 0 {
        return;
    }
    for (s_row, d_row) in grey.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        let Some(s0) = s_row.iter().position(|&g| g != outside) else {
            runs.push([0, 0, 0, 0]);
            continue;
        };
        let s1 = w - s_row.iter().rev().position(|&g| g != outside).unwrap_or(0);
        let (p0, p1) = match s_row[s0..s1].iter().position(|&g| g == full) {
            Some(p) => {
                let p0 = s0 + p;
                (p0, p0 + s_row[p0..s1].iter().position(|&g| g != full).unwrap_or(s1 - p0))
            }
            None => (0, 0),
        };
        // The output's span and full run: the kernel's reach widens the
        // one and narrows the other.
        let (a, b) = (s0.saturating_sub(r), (s1 + r).min(w));
        let (fa, fb) = if p1 >= p0 + taps { (p0 + r, p1 - r) } else { (a, a) };
        runs.push([a, b, fa, fb]);
        for c in (a..fa).chain(fb..b) {
            d_row[c] = if c >= r && c + r < w {
                let mut acc = 0.0;
                for (g, v) in kernel.iter().zip(&s_row[c - r..c - r + taps]) {
                    acc += g * v;
                }
                acc
            } else {
                let mut acc = 0.0;
                for (k, g) in kernel.iter().enumerate() {
                    let n = (c + k).wrapping_sub(r);
                    acc += g * if n < w { s_row[n] } else { outside };
                }
                acc
            };
        }
        d_row[fa..fb].fill(full);
    }
    for (row, d_row) in grey.chunks_exact_mut(w).enumerate() {
        // The rows the taps reach: the union of their spans, where all are
        // full (none, if a tap is past the window's edge).
        let (lo, hi) = (row.saturating_sub(r), (row + r + 1).min(h));
        let (mut a, mut b) = (w, 0);
        let (mut fa, mut fb) = if hi - lo == taps { (0, w) } else { (0, 0) };
        for run in &runs[lo..hi] {
            if run[0] < run[1] {
                (a, b) = (a.min(run[0]), b.max(run[1]));
            }
            (fa, fb) = (fa.max(run[2]), fb.min(run[3]));
        }
        d_row.fill(outside);
        if a >= b {
            continue;
        }
        let (fa, fb) = if fa < fb { (fa.clamp(a, b), fb.clamp(a, b)) } else { (a, a) };
        let inside = row >= r && row + r < h;
        let block = if inside { &tmp[(row - r) * w..(row - r + taps) * w] } else { &tmp[..0] };
        for c in (a..fa).chain(fb..b) {
            let mut acc = 0.0;
            if inside {
                for (k, g) in kernel.iter().enumerate() {
                    acc += g * block[k * w + c];
                }
            } else {
                for (k, g) in kernel.iter().enumerate() {
                    let n = (row + k).wrapping_sub(r);
                    acc += g * if n < h { tmp[n * w + c] } else { outside };
                }
            }
            d_row[c] = acc;
        }
        d_row[fa..fb].fill(full);
    }
}

/// One direction of [`blur`]: `dst = src * kernel` along rows or columns.
/// Each output pixel is `sum_k g_k v_k`, taps in order from 0.0,
/// neighbours past the edge `outside`. Kernels of 3, 5 and 7 taps (blur
/// sigmas up to 1 px) get a pass of their own length, which the compiler
/// unrolls.
fn blur_pass(src: &[f64], dst: &mut [f64], w: usize, h: usize, kernel: &[f64], rows: bool, outside: f64) {
    match kernel.len() {
        3 => blur_pass_in::<3>(src, dst, w, h, kernel, rows, outside),
        5 => blur_pass_in::<5>(src, dst, w, h, kernel, rows, outside),
        7 => blur_pass_in::<7>(src, dst, w, h, kernel, rows, outside),
        _ => blur_pass_in::<0>(src, dst, w, h, kernel, rows, outside),
    }
}

/// [`blur_pass`]'s sums. `K` the kernel's length when it is one the
/// compiler unrolls (0: any).
fn blur_pass_in<const K: usize>(
    src: &[f64],
    dst: &mut [f64],
    w: usize,
    h: usize,
    kernel: &[f64],
    rows: bool,
    outside: f64,
) {
    let kernel = if K > 0 { &kernel[..K] } else { kernel };
    let r = kernel.len() / 2;
    if w == 0 {
        return;
    }
    let taps = kernel.len();
    if rows {
        for (s_row, d_row) in src.chunks_exact(w).zip(dst.chunks_exact_mut(w)) {
            for (c, d) in d_row.iter_mut().enumerate() {
                let mut acc = 0.0;
                if c >= r && c + r < w {
                    for (g, v) in kernel.iter().zip(&s_row[c - r..c - r + taps]) {
                        acc += g * v;
                    }
                } else {
                    for (k, g) in kernel.iter().enumerate() {
                        let n = (c + k).wrapping_sub(r);
                        acc += g * if n < w { s_row[n] } else { outside };
                    }
                }
                *d = acc;
            }
        }
    } else {
        for (row, d_row) in dst.chunks_exact_mut(w).enumerate() {
            if row >= r && row + r < h {
                let block = &src[(row - r) * w..(row - r + taps) * w];
                for (c, d) in d_row.iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for (k, g) in kernel.iter().enumerate() {
                        acc += g * block[k * w + c];
                    }
                    *d = acc;
                }
            } else {
                for (c, d) in d_row.iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for (k, g) in kernel.iter().enumerate() {
                        let n = (row + k).wrapping_sub(r);
                        acc += g * if n < h { src[n * w + c] } else { outside };
                    }
                    *d = acc;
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

    /// A dot's blur, summed only along its rim, is the whole window's blur
    /// to rounding (1e-9 grey levels), through a pinhole and a lens, sharp
    /// and wide kernels, and it leaves the background and the dot's
    /// inside at their levels exactly.
    #[test]
    fn the_rim_blur_is_the_whole_blur() {
        let almost = Distortion::new(1e-12, 0.0).unwrap();
        for (tilt, r, sigma) in [(0.0, 0.004, 0.5), (0.7, 0.006, 0.3), (1.0, 0.009, 1.0), (0.3, 0.005, 1.7)] {
            for lens in [Distortion::default(), almost] {
                let rot = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt);
                let dot = Dot {
                    cam_T_dot: Isometry3::from_parts(nalgebra::Translation3::new(0.02, 0.01, 0.8), rot),
                    radius: r,
                };
                let blurred = SensorModel { blur_sigma_px: sigma, ..SensorModel::ideal() };
                let rim = shade_dot(&dot, &camera(), &lens, &blurred).unwrap();
                let sharp = shade_dot(&dot, &camera(), &lens, &SensorModel::ideal()).unwrap();
                // The sharp dot (a narrower window: no blur's margin) in the
                // blurred one's window, then blurred whole.
                let mut whole = vec![blurred.background; rim.width * rim.height];
                let (dc, dr) = ((sharp.x0 - rim.x0) as usize, (sharp.y0 - rim.y0) as usize);
                for (r, row) in sharp.grey.chunks_exact(sharp.width).enumerate() {
                    whole[(r + dr) * rim.width + dc..][..sharp.width].copy_from_slice(row);
                }
                blur(&mut whole, rim.width, rim.height, sigma, blurred.background);
                let worst = rim.grey.iter().zip(&whole).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(worst < 1e-9, "tilt {tilt} sigma {sigma}: {worst}");
                let full = blurred.foreground;
                let kept = rim.grey.iter().zip(&whole).all(|(&a, &b)| {
                    let near = |level: f64| (b - level).abs() < 1e-12;
                    (!near(blurred.background) || a == blurred.background) && (!near(full) || a == full)
                });
                assert!(kept, "tilt {tilt} sigma {sigma}: a flat pixel moved");
            }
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

    /// The noise's quantiles invert the normal distribution function (to
    /// their fixed point's half step, and the fit's 1.2e-7 relative in the
    /// tails), and the 2^16 draws have the unit normal's mean and variance
    /// (the tails past 4.3 sigma, not drawn, take 0.03 % of the variance).
    #[test]
    fn the_quantiles_are_the_normal_laws() {
        let z_of = |q: i16| q as f64 * QUANTILE_STEP;
        let table = quantiles();
        for (i, &q) in table.iter().enumerate().step_by(97) {
            let (p, z) = ((i as f64 + 0.5) / 65536.0, z_of(q));
            let back = normal_cdf(z);
            let density = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
            let bound = density * 0.5 * QUANTILE_STEP * 1.01 + 1e-6 * p.min(1.0 - p);
            assert!((back - p).abs() <= bound, "p {p}: Phi({z}) = {back}");
        }
        assert!(table.windows(2).all(|w| w[0] <= w[1]));
        let n = table.len() as f64;
        let mean = table.iter().map(|&q| z_of(q)).sum::<f64>() / n;
        let var = table.iter().map(|&q| z_of(q).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 1e-9 && (var - 1.0).abs() < 1e-3, "mean {mean}, variance {var}");
    }

    /// The background's table and the quantile path give a pixel the same
    /// level for the same bits (so a dot laid over the background with the
    /// pixel's one uniform keeps the brighter expected level's noise), but
    /// at a level's edge, where the quantiles' fixed point (1/4096) parts
    /// them: one level apart, at under 0.1 % of the uniforms (measured: 44
    /// of 65,536 for the worse of the two models here).
    #[test]
    fn the_background_and_the_quantiles_agree_bit_for_bit() {
        for model in [SensorModel::default(), SensorModel { read_noise: 4.0, gain: 0.5, ..SensorModel::default() }] {
            let (table, grain) = (Background::new(&model), Grain::new(&model));
            let gap = |b: u16| (table.level[b as usize] as i32 - grain.level(model.background, b) as i32).abs();
            let apart = (0..=u16::MAX).filter(|&b| gap(b) > 0).count();
            assert!(apart <= 65, "{apart} of 65536 uniforms give another level");
            assert!((0..=u16::MAX).all(|b| gap(b) <= 1), "two levels apart");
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
    #[allow(clippy::approx_constant)] // just short of a quarter turn, not one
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
            assert!((pixel_inside(s, nx, ny, 0.0) - sampled).abs() < 3e-3, "s {s} angle {angle}");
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
