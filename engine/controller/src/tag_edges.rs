//! A tracked AprilTag found again from its predicted corners: the black
//! square's four edges located along their normals, a line fitted to
//! each, the corners their intersections, and the tag's code read through
//! the homography of those corners to check it is the tag expected.
//!
//! ```text
//! cell c across an edge: the two sides beside it, |side| / 8 (36h11: 8
//!   cells across the black square)
//! edge k (corner k to k + 1, its outward normal n): at EDGE_SAMPLES
//!   points q along its middle six cells, the profile
//!   f(s) = I(q + s n), s in [-c, c] every STEP_PX (bilinear), runs from
//!   the border's black into the quiet zone's white; the edge is where f
//!   rises through the tag's mid level m: the rising crossing nearest the
//!   prediction, averaged with the crossings (either way) noise put
//!   beside it, then moved to the step that has the profile's area over
//!   the ramp (exact for a pixel's area mean of a sharp edge: `crossing`)
//!   (within one cell of the prediction no other edge rises outwards: the
//!   data's nearest rising edge is two cells in, the quiet zone's outer
//!   edge falls or is not there)
//! line k: total least squares through its points, one pass dropping
//!   those off it by 3 x the median distance
//! corner k = line (k - 1) x line k
//! m: first (min f + max f) / 2 of each profile, then the mean of the
//!   black and white cells' centres read through the fitted corners, and
//!   the edges located once more with it
//! check: H maps the unit square to the corners (Heckbert's closed form);
//!   each of the 64 cells' centre read through H against m: at most
//!   MAX_BIT_ERRORS of the 36 code bits and of the 28 border cells
//!   read wrong, and the decision margin (the code bits' mean distance
//!   from m on their side) at least MIN_MARGIN
//! ```
//!
//! Within a cell of its prediction a tag is found in two passes of some
//! 1,000 to 2,500 bilinear reads each (48 profiles, 64 cells), instead of
//! the decoder's threshold, segmentation, quad fit and decoding over a
//! window several times the tag's size. What is not found here (a prediction off by more than
//! a cell, a hidden edge, a code that does not read) is left to the
//! decoder.

use crate::tags::{TagDetection, MIN_MARGIN};
use nalgebra::{Matrix2, Vector2};
use vgrasp_core::image::Patch;

/// Cells across the black square.
const CELLS: f64 = 8.0;
/// Points located along each edge.
const EDGE_SAMPLES: usize = 12;
/// The profile's step, px.
const STEP_PX: f64 = 0.5;
/// The most profile samples each side of the prediction.
const MAX_HALF: usize = 24;
/// The least contrast a profile must show, grey levels.
const MIN_CONTRAST: f64 = 16.0;
/// The most cells of the code, and of the border, that may read wrong.
pub const MAX_BIT_ERRORS: usize = 2;
/// The least points a line keeps.
const MIN_POINTS: usize = 6;
/// The most a fitted line's points may stray from it, RMS px.
const MAX_LINE_RMS_PX: f64 = 0.5;

/// 36h11 tag `id`'s cells as a mask, bit `8 row + col` set where the
/// printed cell is white (the 8 x 8 square, its border black); `None`
/// past the family's last id.
pub fn code_mask(id: u16) -> Option<u64> {
    let family = kornia_apriltag::family::TagFamily::tag36_h11().ok()?;
    let code = *family.code_data.get(id as usize)?;
    let mut mask = 0u64;
    for i in 0..family.nbits {
        if code & (1usize << (family.nbits - 1 - i)) != 0 {
            mask |= 1u64 << (8 * family.bit_y[i] as u32 + family.bit_x[i] as u32);
        }
    }
    Some(mask)
}

/// The grey level at frame position `(x, y)` (pixel centres at integer
/// positions), bilinear between the four pixels around it; `None` unless
/// all four are in `patch`.
fn bilinear(patch: &Patch, x: f64, y: f64) -> Option<f64> {
    let (fx, fy) = (x - patch.x0 as f64, y - patch.y0 as f64);
    if !(fx >= 0.0 && fy >= 0.0) {
        return None;
    }
    // Through i64: both are non-negative here, and a float to i64 is one
    // instruction where one to usize is several.
    let (c, r) = (fx as i64 as usize, fy as i64 as usize);
    if c + 1 >= patch.width || r + 1 >= patch.height {
        return None;
    }
    let (tx, ty) = (fx - c as f64, fy - r as f64);
    let i = r * patch.width + c;
    let p = &patch.pixels;
    let top = p[i] as f64 + (p[i + 1] as f64 - p[i] as f64) * tx;
    let bottom = p[i + patch.width] as f64 + (p[i + patch.width + 1] as f64 - p[i + patch.width] as f64) * tx;
    Some(top + (bottom - top) * ty)
}

/// Where the profile through `q` along `n` (`2 half + 1` samples
/// `STEP_PX` apart, centred on `q`) steps up through `mid` (`None`: the
/// profile's own mid level), px along `n` from `q`; `None` off the patch,
/// at too little contrast, or without a rising crossing.
///
/// ```text
/// x_c: the rising crossing of mid nearest q (linear between samples),
///      averaged with the crossings either way within two steps of it
///      (noise crossing back and forth on a shallow edge)
/// W:   the ramp's half width (out from x_c to within a tenth of the
///      contrast of either level) and a step, within the run either side
///      of x_c over which f keeps rising (falls of under a quarter of the
///      contrast allowed), at most half a cell (the next edges are a cell
///      away)
/// x_e = x_c + (2 W mid - integral of f over [x_c - W, x_c + W]) / (hi - lo)
/// ```
///
/// The last line is the step from `lo` to `hi` at `x_e` that has the
/// profile's area over the window, so a pixel's area mean (a sharp edge
/// covering part of one pixel), which the crossing alone misreads by up
/// to a tenth of a pixel, is read at its place; the contrast only scales
/// a correction of a fraction of a pixel.
fn crossing(patch: &Patch, q: Vector2<f64>, n: Vector2<f64>, half: usize, mid: Option<f64>) -> Option<f64> {
    let mut f = [0.0f64; 2 * MAX_HALF + 1];
    let f = &mut f[..2 * half + 1];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (m, v) in f.iter_mut().enumerate() {
        let s = (m as f64 - half as f64) * STEP_PX;
        *v = bilinear(patch, q.x + s * n.x, q.y + s * n.y)?;
        lo = lo.min(*v);
        hi = hi.max(*v);
    }
    let contrast = hi - lo;
    if !(contrast >= MIN_CONTRAST) {
        return None;
    }
    let mid = mid.unwrap_or((lo + hi) / 2.0);
    let f = &*f;
    // Positions in samples from the first.
    let at = |m: usize| m as f64 + (mid - f[m]) / (f[m + 1] - f[m]);
    let rises = |m: usize| f[m] < mid && f[m + 1] >= mid;
    let falls = |m: usize| f[m] >= mid && f[m + 1] < mid;
    let centre = half as f64;
    let nearest = (0..2 * half)
        .filter(|&m| rises(m))
        .min_by(|&a, &b| (at(a) - centre).abs().total_cmp(&(at(b) - centre).abs()))?;
    let (from, to) = (nearest.saturating_sub(2), (nearest + 2).min(2 * half - 1));
    let (mut sum, mut count) = (0.0, 0usize);
    for m in from..=to {
        if rises(m) || falls(m) {
            sum += at(m);
            count += 1;
        }
    }
    let x_c = sum / count as f64;
    // The rising run around the crossing.
    let tol = 0.25 * contrast;
    let mut left = nearest;
    while left > 0 && f[left - 1] <= f[left] + tol {
        left -= 1;
    }
    let mut right = nearest + 1;
    while right < 2 * half && f[right + 1] >= f[right] - tol {
        right += 1;
    }
    // The ramp: from the crossing out to where f is within a tenth of the
    // contrast of either level (no wider: the window's noise grows with
    // it), one step more; within the rising run and half a cell (about
    // `half` samples).
    let (mut low, mut high) = (nearest, nearest + 1);
    while low > left && f[low] > lo + 0.1 * contrast {
        low -= 1;
    }
    while high < right && f[high] < hi - 0.1 * contrast {
        high += 1;
    }
    let ramp = (x_c - low as f64).max(high as f64 - x_c) + 1.0;
    let w = ramp.min(x_c - left as f64).min(right as f64 - x_c).min(half as f64 / 2.0);
    if !(w >= 1.0) {
        return Some((x_c - centre) * STEP_PX);
    }
    let area = integral(f, x_c - w, x_c + w);
    Some((x_c + (2.0 * w * mid - area) / contrast - centre) * STEP_PX)
}

/// The integral of `f`'s linear interpolation from `a` to `b` (positions
/// in samples, within `0 ..= f.len() - 1`), in sample units.
fn integral(f: &[f64], a: f64, b: f64) -> f64 {
    let lin = |u: f64, m: usize| f[m] + (u - m as f64) * (f[m + 1] - f[m]);
    let mut sum = 0.0;
    let first = (a.floor() as usize).min(f.len() - 2);
    let last = (b.ceil() as usize).clamp(first + 1, f.len() - 1);
    for m in first..last {
        let (p, q) = (a.max(m as f64), b.min(m as f64 + 1.0));
        if q > p {
            sum += (q - p) * (lin(p, m) + lin(q, m)) / 2.0;
        }
    }
    sum
}

/// A line through `points`: a point on it and its unit direction (total
/// least squares: the centroid and the scatter's principal axis), and the
/// points' RMS distance from it.
fn fit_line(points: &[Vector2<f64>]) -> Option<(Vector2<f64>, Vector2<f64>, f64)> {
    if points.len() < 2 {
        return None;
    }
    let centre = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
    let scatter = points.iter().map(|p| (p - centre) * (p - centre).transpose()).sum::<Matrix2<f64>>();
    let eig = scatter.symmetric_eigen();
    let (major, minor) = if eig.eigenvalues[0] >= eig.eigenvalues[1] { (0, 1) } else { (1, 0) };
    let direction = eig.eigenvectors.column(major).into_owned();
    let rms = (eig.eigenvalues[minor].max(0.0) / points.len() as f64).sqrt();
    direction.iter().all(|x| x.is_finite()).then_some((centre, direction, rms))
}

/// Where two lines (point, direction) meet; `None` if they are within a
/// degree of parallel.
fn intersect(a: (Vector2<f64>, Vector2<f64>), b: (Vector2<f64>, Vector2<f64>)) -> Option<Vector2<f64>> {
    let cross = a.1.perp(&b.1);
    if !(cross.abs() > 0.017) {
        return None;
    }
    let t = (b.0 - a.0).perp(&b.1) / cross;
    Some(a.0 + a.1 * t)
}

/// The homography taking the unit square's corners (0, 0), (1, 0), (1, 1),
/// (0, 1) to `quad`'s, in Heckbert's closed form (Fundamentals of Texture
/// Mapping, 1989, sec. 2.2.3), as a map of `(u, v)`; `None` for a
/// degenerate quad.
fn square_to_quad(quad: &[Vector2<f64>; 4]) -> Option<impl Fn(f64, f64) -> Vector2<f64>> {
    let [p0, p1, p2, p3] = *quad;
    let sigma = p0 - p1 + p2 - p3;
    let (d1, d2) = (p1 - p2, p3 - p2);
    let den = d1.perp(&d2);
    if !(den.abs() > 1e-9) {
        return None;
    }
    let g = sigma.perp(&d2) / den;
    let h = d1.perp(&sigma) / den;
    let a = p1 - p0 + p1 * g;
    let b = p3 - p0 + p3 * h;
    Some(move |u: f64, v: f64| (a * u + b * v + p0) / (g * u + h * v + 1.0))
}

/// What [`refine`] found of a tag besides its corners.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reading {
    bit_errors: usize,
    border_errors: usize,
    margin: f64,
    /// The mean of the cells read black, and of those read white.
    black: f64,
    white: f64,
}

/// Tag `id` (code `mask`, [`code_mask`]) in `patch`, its corners
/// predicted at `predicted` (frame pixels, [`TagDetection`]'s order):
/// the module doc's edges, corners and check. `None` when an edge is not
/// found within a cell of its prediction, or the code does not read as
/// the tag's.
pub fn refine(patch: &Patch, predicted: &[Vector2<f64>; 4], id: u16, mask: u64) -> Option<TagDetection> {
    let corners = locate(patch, predicted, None)?;
    let first = read_cells(patch, &corners, mask)?;
    // The edges again, through the mid level of the cells' centres.
    let corners = locate(patch, &corners, Some((first.black + first.white) / 2.0))?;
    let reading = read_cells(patch, &corners, mask)?;
    let passes =
        reading.bit_errors <= MAX_BIT_ERRORS && reading.border_errors <= MAX_BIT_ERRORS && reading.margin >= MIN_MARGIN;
    passes.then_some(TagDetection { id, corners, hamming: reading.bit_errors as u8, margin: reading.margin })
}

/// The four edges located from `around` (the module doc), with the mid
/// level `mid` (`None`: each profile's own): the corners where they meet.
fn locate(patch: &Patch, around: &[Vector2<f64>; 4], mid: Option<f64>) -> Option<[Vector2<f64>; 4]> {
    let centre = around.iter().sum::<Vector2<f64>>() / 4.0;
    let mut lines = [(Vector2::zeros(), Vector2::zeros()); 4];
    let mut points = [Vector2::zeros(); EDGE_SAMPLES];
    for (k, line) in lines.iter_mut().enumerate() {
        let (a, b) = (around[k], around[(k + 1) % 4]);
        let along = b - a;
        let length = along.norm();
        // A cell across this edge: the sides either side of it, over 8 (a
        // tilted tag's cells are narrower one way than the other).
        let side = |j: usize| (around[(j + 1) % 4] - around[j]).norm();
        let cell = (side((k + 1) % 4) + side((k + 3) % 4)) / (2.0 * CELLS);
        if !(cell >= 1.0 && length >= CELLS) {
            return None;
        }
        let d = along / length;
        let mut n = Vector2::new(d.y, -d.x);
        if n.dot(&((a + b) / 2.0 - centre)) < 0.0 {
            n = -n;
        }
        let half = ((cell / STEP_PX).floor() as usize).clamp(2, MAX_HALF);
        let mut found = 0;
        for i in 0..EDGE_SAMPLES {
            // The middle six cells: t from 1/8 to 7/8.
            let t = (1.0 + 6.0 * (i as f64 + 0.5) / EDGE_SAMPLES as f64) / CELLS;
            let q = a + along * t;
            if let Some(s) = crossing(patch, q, n, half, mid) {
                points[found] = q + n * s;
                found += 1;
            }
        }
        let (mut fit, mut kept) = (fit_line(&points[..found])?, found);
        // One pass dropping the points off the line.
        let mut off = [0.0f64; EDGE_SAMPLES];
        for (o, p) in off.iter_mut().zip(&points[..found]) {
            *o = (p - fit.0).perp(&fit.1).abs();
        }
        let mut sorted = off;
        sorted[..found].sort_by(f64::total_cmp);
        let cut = (3.0 * sorted[found / 2]).max(0.1);
        if off[..found].iter().any(|&o| o > cut) {
            kept = 0;
            for j in 0..found {
                if off[j] <= cut {
                    points[kept] = points[j];
                    kept += 1;
                }
            }
            fit = fit_line(&points[..kept])?;
        }
        if kept < MIN_POINTS || !(fit.2 <= MAX_LINE_RMS_PX) {
            return None;
        }
        *line = (fit.0, fit.1);
    }
    let mut corners = [Vector2::zeros(); 4];
    for (k, corner) in corners.iter_mut().enumerate() {
        *corner = intersect(lines[(k + 3) % 4], lines[k])?;
        // A corner more than a cell and a half (of the narrower side
        // meeting there) from where it was looked for is not this tag's.
        let side = |j: usize| (around[(j + 1) % 4] - around[j]).norm();
        let cell = side(k).min(side((k + 3) % 4)) / CELLS;
        if !((*corner - around[k]).norm() <= 1.5 * cell) {
            return None;
        }
    }
    Some(corners)
}

/// The 64 cells of the black square read through `corners` against the
/// code `mask` (module doc); `None` if a cell's centre is off the patch.
fn read_cells(patch: &Patch, corners: &[Vector2<f64>; 4], mask: u64) -> Option<Reading> {
    let map = square_to_quad(corners)?;
    let mut levels = [0.0f64; 64];
    let (mut black, mut white, mut n_black, mut n_white) = (0.0, 0.0, 0usize, 0usize);
    for (cell, level) in levels.iter_mut().enumerate() {
        let (col, row) = ((cell % 8) as f64, (cell / 8) as f64);
        let p = map((col + 0.5) / CELLS, (row + 0.5) / CELLS);
        *level = bilinear(patch, p.x, p.y)?;
        if mask & (1 << cell) != 0 {
            white += *level;
            n_white += 1;
        } else {
            black += *level;
            n_black += 1;
        }
    }
    if n_white == 0 || n_black == 0 {
        return None;
    }
    let (black, white) = (black / n_black as f64, white / n_white as f64);
    let mid = (black + white) / 2.0;
    let (mut bit_errors, mut border_errors, mut margin) = (0, 0, 0.0);
    for (cell, level) in levels.iter().enumerate() {
        let is_white = mask & (1 << cell) != 0;
        let border = matches!(cell % 8, 0 | 7) || matches!(cell / 8, 0 | 7);
        if (*level >= mid) != is_white {
            if border {
                border_errors += 1;
            } else {
                bit_errors += 1;
            }
        }
        if !border {
            margin += if is_white { level - mid } else { mid - level };
        }
    }
    Some(Reading { bit_errors, border_errors, margin: margin / 36.0, black, white })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_square_maps_to_its_quad() {
        let quad =
            [Vector2::new(10.0, 12.0), Vector2::new(51.0, 9.0), Vector2::new(57.0, 49.0), Vector2::new(8.0, 44.0)];
        let map = square_to_quad(&quad).unwrap();
        for (p, (u, v)) in quad.iter().zip([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]) {
            assert!((map(u, v) - p).norm() < 1e-9, "{:?} vs {p:?}", map(u, v));
        }
        // The square's centre goes to where the quad's diagonals meet (a
        // homography keeps lines and their meeting points).
        let meet = intersect((quad[0], quad[2] - quad[0]), (quad[1], quad[3] - quad[1])).unwrap();
        assert!((map(0.5, 0.5) - meet).norm() < 1e-9);
        // Lines stay lines: the midpoint of an edge of the square maps
        // onto the quad's edge.
        let m = map(0.3, 0.0);
        assert!((m - quad[0]).perp(&(quad[1] - quad[0])).abs() < 1e-9);
    }

    #[test]
    fn a_sharp_step_crosses_where_it_is() {
        // A vertical edge at x = 20.3 through a patch, pixels the mean of
        // their area: the crossing along x from several starts.
        let (w, h) = (40usize, 20usize);
        let edge = 20.3;
        let mut patch = Patch::filled(0, 0, w, h, 0);
        for r in 0..h {
            for c in 0..w {
                let bright = ((c as f64 + 0.5) - edge).clamp(0.0, 1.0);
                patch.pixels[r * w + c] = (40.0 + 180.0 * bright).round() as u8;
            }
        }
        for start in [17.5, 19.0, 20.0, 21.2, 22.9] {
            let s = crossing(&patch, Vector2::new(start, 10.0), Vector2::new(1.0, 0.0), 8, None).unwrap();
            assert!((start + s - edge).abs() < 0.02, "from {start}: {}", start + s);
        }
        // A falling edge is not found rising.
        assert!(crossing(&patch, Vector2::new(20.0, 10.0), Vector2::new(-1.0, 0.0), 8, None).is_none());
    }

    #[test]
    fn the_masks_are_the_family_codes() {
        // Every code sets its border black and differs from every other
        // code (in place) by at least the family's minimum distance, 11.
        let border = (0..64).filter(|c| matches!(c % 8, 0 | 7) || matches!(c / 8, 0 | 7)).fold(0u64, |m, c| m | 1 << c);
        let masks: Vec<u64> = (0..587).map(|id| code_mask(id).unwrap()).collect();
        assert!(code_mask(587).is_none());
        for (i, a) in masks.iter().enumerate() {
            assert_eq!(a & border, 0);
            for b in &masks[..i] {
                assert!((a ^ b).count_ones() >= 11);
            }
        }
    }
}
