//! Point features of a textured scene and their matches between two images
//! of it: the paper's "standard correlation-based point-feature extraction"
//! and "a large set of point correspondences" for the lab rig's epipolar
//! geometry (the matches go on to [`vgrasp_core::projective::ransac`]).
//!
//! ## Corners (Shi & Tomasi 1994)
//!
//! ```text
//! g      = (dI/du, dI/dv)                 central differences, grey levels per px
//! M(p)   = sum_{window(p)} g g^T          5 x 5 box
//! s(p)   = lambda_min(M(p))               the corner strength
//! corner: s a local maximum (7 x 7), s >= quality max s, s >= min_strength,
//!         at least min_distance px from a stronger corner
//! ```
//!
//! **Sub-pixel** (Förstner 1987, the `cornerSubPix` condition): at the corner
//! `q`, every gradient in its neighbourhood is orthogonal to `p - q`, so
//!
//! ```text
//! q = (sum_p w_p g_p g_p^T)^-1 sum_p w_p g_p g_p^T p     Gaussian weights w_p, radius 4 px
//! ```
//!
//! iterated from the pixel until it moves under 0.01 px. It holds at the
//! saddle of an X-junction and at an L-corner's apex (within 0.06 px on
//! rendered junctions: the gradients are sampled at pixel centres).
//!
//! ## Matches (zero-mean normalised cross-correlation)
//!
//! ```text
//! zncc(a, b) = sum (a - mean a)(b - mean b) / (|a - mean a| |b - mean b|)     (2r+1)^2 patches
//! ```
//!
//! A left and a right corner match when each is the other's best (mutual
//! best) and their score is at least `min_zncc`. Nothing geometric is used:
//! repeated texture makes wrong matches, which the robust fit of `F` finds.

use nalgebra::{Matrix2, Vector2};
use vgrasp_core::image::Frame;

/// Options of [`find_corners`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerSettings {
    /// Corners weaker than this fraction of the strongest are dropped.
    pub quality: f64,
    /// Corners weaker than this are dropped, grey levels^2 (the noise
    /// floor: a flat patch with 1 grey level of noise reaches about 10).
    pub min_strength: f64,
    /// Least distance between two corners, px (the stronger is kept).
    pub min_distance: f64,
    /// Most corners kept (the strongest).
    pub max_corners: usize,
}

impl Default for CornerSettings {
    /// 1 % of the strongest, 200 grey levels^2, 6 px, 500 corners.
    fn default() -> Self {
        CornerSettings { quality: 0.05, min_strength: 2000.0, min_distance: 6.0, max_corners: 500 }
    }
}

/// A corner found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Its sub-pixel position, px (the pixel convention of
    /// [`vgrasp_core::image`]).
    pub at: Vector2<f64>,
    /// Its Shi-Tomasi strength, `lambda_min`, grey levels^2.
    pub strength: f64,
}

/// Half the side of the window the structure tensor sums (5 x 5).
const TENSOR_RADIUS: usize = 2;
/// Half the side of the non-maximum suppression (7 x 7).
const NMS_RADIUS: usize = 3;
/// The sub-pixel refinement's radius, px.
const SUBPIXEL_RADIUS: i64 = 4;

/// The frame's gradients by central differences (zero on the border).
struct Gradients {
    width: usize,
    height: usize,
    gu: Vec<f64>,
    gv: Vec<f64>,
}

impl Gradients {
    fn of(frame: &Frame) -> Self {
        let (w, h) = (frame.width, frame.height);
        let mut gu = vec![0.0; w * h];
        let mut gv = vec![0.0; w * h];
        let at = |i: usize, j: usize| frame.pixels[j * w + i] as f64;
        for j in 1..h.saturating_sub(1) {
            for i in 1..w.saturating_sub(1) {
                gu[j * w + i] = 0.5 * (at(i + 1, j) - at(i - 1, j));
                gv[j * w + i] = 0.5 * (at(i, j + 1) - at(i, j - 1));
            }
        }
        Gradients { width: w, height: h, gu, gv }
    }
}

/// Shi-Tomasi corners of `frame`, strongest first, refined to sub-pixel
/// (the module's doc). A frame smaller than the windows has none.
pub fn find_corners(frame: &Frame, settings: &CornerSettings) -> Vec<Corner> {
    let (w, h) = (frame.width, frame.height);
    let margin = TENSOR_RADIUS + NMS_RADIUS + 1;
    if w <= 2 * margin || h <= 2 * margin || frame.pixels.len() != w * h {
        return Vec::new();
    }
    let g = Gradients::of(frame);
    // The tensor's three entries, box-summed along rows then columns.
    let mut tensor = [vec![0.0; w * h], vec![0.0; w * h], vec![0.0; w * h]];
    for (k, t) in tensor.iter_mut().enumerate() {
        for (p, v) in t.iter_mut().enumerate() {
            let (a, b) = (g.gu[p], g.gv[p]);
            *v = match k {
                0 => a * a,
                1 => a * b,
                _ => b * b,
            };
        }
        box_sum(t, w, h, TENSOR_RADIUS);
    }
    let mut strength = vec![0.0; w * h];
    let mut strongest: f64 = 0.0;
    for (p, s) in strength.iter_mut().enumerate() {
        let (a, b, c) = (tensor[0][p], tensor[1][p], tensor[2][p]);
        *s = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
        strongest = strongest.max(*s);
    }
    let floor = settings.min_strength.max(settings.quality * strongest);
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for j in margin..h - margin {
        for i in margin..w - margin {
            let s = strength[j * w + i];
            if s < floor {
                continue;
            }
            let mut peak = true;
            'window: for dj in -(NMS_RADIUS as i64)..=NMS_RADIUS as i64 {
                for di in -(NMS_RADIUS as i64)..=NMS_RADIUS as i64 {
                    let q = (j as i64 + dj) as usize * w + (i as i64 + di) as usize;
                    // Ties go to the first in raster order.
                    if strength[q] > s || (strength[q] == s && q < j * w + i) {
                        peak = false;
                        break 'window;
                    }
                }
            }
            if peak {
                candidates.push((s, i, j));
            }
        }
    }
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.2, a.1).cmp(&(b.2, b.1))));
    let min_d2 = settings.min_distance * settings.min_distance;
    let mut out: Vec<Corner> = Vec::new();
    for (s, i, j) in candidates {
        if out.len() >= settings.max_corners {
            break;
        }
        let Some(at) = subpixel(&g, i, j) else { continue };
        if out.iter().all(|c| (c.at - at).norm_squared() >= min_d2) {
            out.push(Corner { at, strength: s });
        }
    }
    out
}

/// `t <- sum over the (2r+1)^2 box` (zero beyond the frame).
fn box_sum(t: &mut [f64], w: usize, h: usize, r: usize) {
    let mut tmp = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            let (a, b) = (i.saturating_sub(r), (i + r).min(w - 1));
            tmp[j * w + i] = t[j * w + a..=j * w + b].iter().sum();
        }
    }
    for j in 0..h {
        let (a, b) = (j.saturating_sub(r), (j + r).min(h - 1));
        for i in 0..w {
            t[j * w + i] = (a..=b).map(|jj| tmp[jj * w + i]).sum();
        }
    }
}

/// The Förstner point near pixel `(i, j)` (the module's doc); `None` when
/// the system is singular or the point leaves the window.
fn subpixel(g: &Gradients, i: usize, j: usize) -> Option<Vector2<f64>> {
    let start = Vector2::new(i as f64, j as f64);
    let mut q = start;
    let sigma2 = (0.5 * SUBPIXEL_RADIUS as f64).powi(2);
    for _ in 0..10 {
        let (ci, cj) = (q.x.round() as i64, q.y.round() as i64);
        let mut a = Matrix2::zeros();
        let mut b = Vector2::zeros();
        for dj in -SUBPIXEL_RADIUS..=SUBPIXEL_RADIUS {
            for di in -SUBPIXEL_RADIUS..=SUBPIXEL_RADIUS {
                let (pi, pj) = (ci + di, cj + dj);
                if pi < 0 || pj < 0 || pi as usize >= g.width || pj as usize >= g.height {
                    return None;
                }
                let p = Vector2::new(pi as f64, pj as f64);
                let wgt = (-(p - q).norm_squared() / (2.0 * sigma2)).exp();
                let k = pj as usize * g.width + pi as usize;
                let gg = Vector2::new(g.gu[k], g.gv[k]);
                let m = gg * gg.transpose() * wgt;
                a += m;
                b += m * p;
            }
        }
        let next = a.try_inverse()? * b;
        if !next.iter().all(|v| v.is_finite()) || (next - start).norm() > SUBPIXEL_RADIUS as f64 {
            return None;
        }
        let moved = (next - q).norm();
        q = next;
        if moved < 0.01 {
            break;
        }
    }
    Some(q)
}

/// A corner's `(2r + 1)^2` patch, zero-mean and unit-norm (`None` near
/// the border, or on a flat patch).
fn descriptor(frame: &Frame, at: &Vector2<f64>, radius: usize) -> Option<Vec<f64>> {
    let r = radius as i64;
    let (ci, cj) = (at.x.round() as i64, at.y.round() as i64);
    if ci - r < 0 || cj - r < 0 || ci + r >= frame.width as i64 || cj + r >= frame.height as i64 {
        return None;
    }
    let mut d: Vec<f64> = Vec::with_capacity((2 * radius + 1).pow(2));
    for j in cj - r..=cj + r {
        for i in ci - r..=ci + r {
            d.push(frame.pixels[j as usize * frame.width + i as usize] as f64);
        }
    }
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    d.iter_mut().for_each(|v| *v -= mean);
    let norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(norm > 1e-9) {
        return None;
    }
    d.iter_mut().for_each(|v| *v /= norm);
    Some(d)
}

/// A match between corner `left` of the first image and `right` of the
/// second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerMatch {
    /// Index into the left corners.
    pub left: usize,
    /// Index into the right corners.
    pub right: usize,
    /// Their ZNCC score, in `[-1, 1]`.
    pub zncc: f64,
}

/// Mutual-best ZNCC matches scoring at least `min_zncc` between the
/// corners of two frames (the module's doc), over `(2 radius + 1)^2`
/// patches, in the left corners' order. Corners closer than `radius` to
/// the border are not matched.
pub fn match_corners(
    left_frame: &Frame,
    left: &[Corner],
    right_frame: &Frame,
    right: &[Corner],
    min_zncc: f64,
    radius: usize,
) -> Vec<CornerMatch> {
    let dl: Vec<Option<Vec<f64>>> = left.iter().map(|c| descriptor(left_frame, &c.at, radius)).collect();
    let dr: Vec<Option<Vec<f64>>> = right.iter().map(|c| descriptor(right_frame, &c.at, radius)).collect();
    let score = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    // Best right for each left, and best left for each right.
    let mut best_right: Vec<Option<(usize, f64)>> = vec![None; left.len()];
    let mut best_left: Vec<Option<(usize, f64)>> = vec![None; right.len()];
    for (l, a) in dl.iter().enumerate() {
        let Some(a) = a else { continue };
        for (r, b) in dr.iter().enumerate() {
            let Some(b) = b else { continue };
            let s = score(a, b);
            if best_right[l].is_none_or(|(_, t)| s > t) {
                best_right[l] = Some((r, s));
            }
            if best_left[r].is_none_or(|(_, t)| s > t) {
                best_left[r] = Some((l, s));
            }
        }
    }
    best_right
        .iter()
        .enumerate()
        .filter_map(|(l, b)| {
            let (r, s) = (*b)?;
            (s >= min_zncc && best_left[r].is_some_and(|(back, _)| back == l)).then_some(CornerMatch {
                left: l,
                right: r,
                zncc: s,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame with an anti-aliased X-junction (a 2 x 2 checker, `half` px
    /// each way) at a sub-pixel `(cu, cv)`, rotated by `angle`, on grey 128.
    fn junction(cu: f64, cv: f64, angle: f64, half: f64) -> Frame {
        let (w, h) = (80, 60);
        let mut f = Frame::filled(w, h, 128);
        let (c, s) = (angle.cos(), angle.sin());
        for j in 0..h {
            for i in 0..w {
                let mut sum = 0.0;
                let n = 8;
                for sj in 0..n {
                    for si in 0..n {
                        let u = i as f64 - 0.5 + (si as f64 + 0.5) / n as f64 - cu;
                        let v = j as f64 - 0.5 + (sj as f64 + 0.5) / n as f64 - cv;
                        let (x, y) = (c * u + s * v, -s * u + c * v);
                        if x.abs() < half && y.abs() < half {
                            sum += if x * y > 0.0 { 220.0 } else { 40.0 };
                        } else {
                            sum += 128.0;
                        }
                    }
                }
                f.pixels[j * w + i] = (sum / (n * n) as f64).round() as u8;
            }
        }
        f
    }

    /// A junction's saddle is found within 0.08 px, wherever it sits in
    /// its pixel and however it is turned (0.0002-0.053 px over these four:
    /// central differences sample the gradient at pixel centres); its outer
    /// corners are corners too.
    #[test]
    fn an_x_junction_is_found_at_its_saddle() {
        for (k, (du, dv)) in [(0.0, 0.0), (0.3, -0.2), (-0.45, 0.4), (0.25, 0.25)].into_iter().enumerate() {
            let angle = 0.3 * k as f64;
            let (cu, cv) = (40.0 + du, 30.0 + dv);
            let f = junction(cu, cv, angle, 9.0);
            let corners = find_corners(&f, &CornerSettings::default());
            let near = corners.iter().map(|c| (c.at - Vector2::new(cu, cv)).norm()).fold(f64::INFINITY, f64::min);
            assert!(near < 0.08, "offset ({du}, {dv}), angle {angle}: nearest corner {near} px away");
            // The saddle is the strongest: two edges cross there.
            assert!((corners[0].at - Vector2::new(cu, cv)).norm() < 0.5);
            assert!(corners.len() >= 5, "{} corners", corners.len());
        }
        assert!(find_corners(&Frame::filled(80, 60, 128), &CornerSettings::default()).is_empty());
        assert!(find_corners(&Frame::filled(5, 5, 0), &CornerSettings::default()).is_empty());
    }

    /// The same junctions in a second image, shifted: each matches its
    /// own; a differently turned one scores lower than its twin.
    #[test]
    fn zncc_matches_each_corner_to_its_twin() {
        let a = junction(40.0, 30.0, 0.0, 9.0);
        let b = junction(37.6, 32.3, 0.0, 9.0);
        let ca = find_corners(&a, &CornerSettings::default());
        let cb = find_corners(&b, &CornerSettings::default());
        let m = match_corners(&a, &ca, &b, &cb, 0.8, 5);
        assert!(m.len() >= 5, "{m:?}");
        for x in &m {
            let shift = cb[x.right].at - ca[x.left].at;
            assert!((shift - Vector2::new(-2.4, 2.3)).norm() < 0.1, "{shift}");
            assert!(x.zncc > 0.95);
        }
        let turned = junction(40.0, 30.0, 0.6, 9.0);
        let ct = find_corners(&turned, &CornerSettings::default());
        let twin = match_corners(&a, &ca[..1], &b, &cb[..1], -1.0, 5)[0].zncc;
        let other = match_corners(&a, &ca[..1], &turned, &ct[..1], -1.0, 5)[0].zncc;
        assert!(other < twin - 0.2, "turned {other} vs twin {twin}");
    }
}
