//! Perception: a dot's sub-pixel centre from the grey levels of a window
//! around where it is expected.
//!
//! ```text
//! b  = median of the window's border            (the background)
//! f  = the window's extreme on the dot's side   (its level)
//! w(i, j) = clamp((I(i, j) - b) / (f - b), 0, 1) over the blob and the
//!           pixels next to it (the blob: pixels past b + (f - b) / 4,
//!           4-connected to the one nearest the window's centre; its rim
//!           the pixels 8-adjacent to it; all else weighs 0)
//! centre = sum w (i, j) / sum w
//! ```
//!
//! Only the blob and its rim weigh: the rest of the window is background,
//! and where that background is not flat (a link or an obstacle behind or
//! beside the dot, drawn at its own grey level) its pixels would pull the
//! centre towards it. A rim of one pixel holds what a blur of half a pixel
//! spreads past the blob's quarter-contrast edge; a wider blur loses a
//! little area, evenly round the dot.
//!
//! With clean edges the weights are the pixels' coverage, so the centre is
//! the centroid of the dot's image: for a disc facing the camera, the
//! image of its centre (the round trip of [`vgrasp_core::image`]'s
//! convention is exact to 0.01 px). A tilted disc's image is an ellipse
//! whose centroid is not quite the image of the disc's centre (perspective);
//! `docs/detector.md` measures that bias and the noise.

use nalgebra::Vector2;
use vgrasp_core::image::{Frame, Patch};

/// A detected dot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DotDetection {
    /// Its centre, frame pixels.
    pub pixel: Vector2<f64>,
    /// Its area, px^2 (the sum of the weights).
    pub area_px: f64,
    /// Its level minus the background's, grey levels (signed).
    pub contrast: f64,
}

/// The least contrast, grey levels, that is a dot and not noise.
pub const MIN_CONTRAST: f64 = 12.0;

/// Pixels a whole-frame blob's window reaches past it (2 more are added:
/// the window's border must be background).
const GROW: usize = 3;

/// The dot in `window` nearest its centre, if there is one: its weighted
/// centroid (module doc), another dot's blob in the window left out.
/// `None` when the window's extreme stands less than [`MIN_CONTRAST`] from
/// its border, or the blob touches the border (the dot is cut by the
/// window: not measured).
pub fn detect_dot(window: &Patch, bright: bool) -> Option<DotDetection> {
    detect_dot_in(window, bright, &mut DotScratch::default())
}

/// The buffers of [`detect_dot_in`], kept by a caller that detects every
/// cycle (no allocation once they are as large as its windows).
#[derive(Debug, Clone, Default)]
pub struct DotScratch {
    /// Each pixel's part in the blob (none, the blob, its rim).
    seen: Vec<u8>,
    /// The flood's pixels to visit, (column, row).
    stack: Vec<(usize, usize)>,
    /// The blob's pixels and its rim's, (column, row).
    blob: Vec<(usize, usize)>,
    rim: Vec<(usize, usize)>,
}

/// [`detect_dot`] with the caller's buffers.
pub fn detect_dot_in(window: &Patch, bright: bool, scratch: &mut DotScratch) -> Option<DotDetection> {
    let (w, h) = (window.width, window.height);
    if w < 3 || h < 3 || window.pixels.len() != w * h {
        return None;
    }
    let DotScratch { seen, stack, blob, rim } = scratch;
    // The border's median, from its histogram (its element n / 2 sorted).
    let mut hist = [0u32; 256];
    for c in 0..w {
        hist[window.pixels[c] as usize] += 1;
        hist[window.pixels[(h - 1) * w + c] as usize] += 1;
    }
    for r in 1..h - 1 {
        hist[window.pixels[r * w] as usize] += 1;
        hist[window.pixels[r * w + w - 1] as usize] += 1;
    }
    let half = (2 * w + 2 * (h - 2)) as u32 / 2;
    let mut below = 0;
    let b = hist
        .iter()
        .position(|&n| {
            below += n;
            below > half
        })
        .unwrap_or(255) as f64;
    let f_any = if bright {
        window.pixels.iter().fold(0u8, |m, &g| m.max(g))
    } else {
        window.pixels.iter().fold(255u8, |m, &g| m.min(g))
    } as f64;
    if (f_any - b).abs() < MIN_CONTRAST {
        return None;
    }
    // Pixels past a quarter contrast, (g - b) / (f_any - b) > 1/4: a
    // level past `b + (f_any - b) / 4` (exact in these small integers). The
    // blob is the one nearest the window's centre (a neighbour's dot in the
    // window is left out).
    // As a whole level: past it for a bright dot, short of it for a dark.
    let quarter = b + (f_any - b) / 4.0;
    let threshold = if bright { quarter.floor() } else { quarter.ceil() }.clamp(0.0, 255.0) as u8;
    let past = |g: u8| if bright { g > threshold } else { g < threshold };
    let row_has_past = |row: &[u8]| {
        if bright {
            row.iter().fold(0u8, |m, &g| m.max(g)) > threshold
        } else {
            row.iter().fold(255u8, |m, &g| m.min(g)) < threshold
        }
    };
    // The seed: the past pixel nearest the centre, the first in reading
    // order among equals (distances doubled, so exact in integers). Rows
    // from the middle out: once a row is farther than the nearest found,
    // so are the rest.
    let mut seed: Option<(usize, usize)> = None;
    let mut nearest = usize::MAX;
    let (mid_lo, mid_hi) = ((h - 1) / 2, h / 2);
    for step in 0..=mid_lo {
        let dr = (2 * (mid_lo - step)).abs_diff(h - 1).pow(2);
        if dr > nearest {
            break;
        }
        let down = mid_hi + step;
        for r in [mid_lo - step, down].into_iter().take(if down == mid_lo - step { 1 } else { 2 }) {
            let row = &window.pixels[r * w..(r + 1) * w];
            if !row_has_past(row) {
                continue;
            }
            for (c, &g) in row.iter().enumerate() {
                if past(g) {
                    let d = dr + (2 * c).abs_diff(w - 1).pow(2);
                    if d < nearest || (d == nearest && seed.is_some_and(|s| (r, c) < (s.1, s.0))) {
                        (nearest, seed) = (d, Some((c, r)));
                    }
                }
            }
        }
    }
    let (seed_c, seed_r) = seed?;
    // Each pixel's part: 0 none yet, BLOB, or RIM (8-adjacent to the blob,
    // not past: the pixels next to it).
    const BLOB: u8 = 1;
    const RIM: u8 = 2;
    seen.clear();
    seen.resize(w * h, 0);
    stack.clear();
    blob.clear();
    rim.clear();
    stack.push((seed_c, seed_r));
    seen[seed_r * w + seed_c] = BLOB;
    // The blob's extreme level (as a level: an integer max, no float chain).
    let mut extreme = window.pixels[seed_r * w + seed_c];
    while let Some((c, r)) = stack.pop() {
        if c == 0 || r == 0 || c == w - 1 || r == h - 1 {
            return None;
        }
        let k = r * w + c;
        blob.push((c, r));
        let g = window.pixels[k];
        extreme = if bright { extreme.max(g) } else { extreme.min(g) };
        for (n, at) in [(k - 1, (c - 1, r)), (k + 1, (c + 1, r)), (k - w, (c, r - 1)), (k + w, (c, r + 1))] {
            if seen[n] == 0 {
                if past(window.pixels[n]) {
                    seen[n] = BLOB;
                    stack.push(at);
                } else {
                    seen[n] = RIM;
                    rim.push(at);
                }
            }
        }
        // The diagonal neighbours: rim, or another blob's pixels (past,
        // not 4-connected: they weigh nothing), or this blob's, reached
        // another way.
        for (n, at) in [
            (k - w - 1, (c - 1, r - 1)),
            (k - w + 1, (c + 1, r - 1)),
            (k + w - 1, (c - 1, r + 1)),
            (k + w + 1, (c + 1, r + 1)),
        ] {
            if seen[n] == 0 && !past(window.pixels[n]) {
                seen[n] = RIM;
                rim.push(at);
            }
        }
    }
    let f = extreme as f64;
    if (f - b).abs() < MIN_CONTRAST {
        return None;
    }
    // Each level's weight; those on b's far side weigh 0, those past f 1.
    let mut weights = [0.0; 256];
    let (low, high) = (b.min(f) as usize, b.max(f) as usize);
    let per_level = 1.0 / (f - b);
    for (g, weight) in weights.iter_mut().enumerate().take(high + 1).skip(low) {
        *weight = ((g as f64 - b) * per_level).clamp(0.0, 1.0);
    }
    if bright {
        weights[high + 1..].fill(1.0);
    } else {
        weights[..low].fill(1.0);
    }
    // The blob's own pixels and its rim; another blob's pixels, and the
    // background past the rim, weigh nothing.
    let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
    for &(c, r) in blob.iter().chain(rim.iter()) {
        let weight = weights[window.pixels[r * w + c] as usize];
        let (u, v) = window.centre(c, r);
        sw += weight;
        su += weight * u;
        sv += weight * v;
    }
    (sw > 0.0).then(|| DotDetection { pixel: Vector2::new(su / sw, sv / sw), area_px: sw, contrast: f - b })
}

/// Every dot in a whole frame (first acquisition, or a photograph), in
/// reading order (by row, then column, of the centres rounded).
///
/// ```text
/// b = median of every 7th pixel, s = 1.4826 MAD of the same  (robust noise)
/// e = the frame's extreme level on the dots' side
/// blobs: 4-connected pixels past b +- max(MIN_CONTRAST, 6 s, |e - b| / 3)
/// each blob's box grown by 3 + 2 px: detect_dot on that window
/// ```
///
/// A blob under 2 px, or one whose window cuts it, is not a dot. The
/// third of the way to the extreme keeps out what is lit but is not a dot
/// (links and obstacles, drawn nearer the background's level than the
/// dots': a dot in front of one stays a blob of its own).
pub fn find_dots(frame: &Frame, bright: bool) -> Vec<DotDetection> {
    let (w, h) = (frame.width, frame.height);
    if w < 3 || h < 3 || frame.pixels.len() != w * h {
        return Vec::new();
    }
    // Median and MAD of the sample, from its histogram.
    let mut hist = [0usize; 256];
    let mut n = 0;
    for &g in frame.pixels.iter().step_by(7) {
        hist[g as usize] += 1;
        n += 1;
    }
    let median_of = |hist: &[usize]| {
        let mut acc = 0;
        hist.iter().position(|&c| {
            acc += c;
            2 * acc > n
        })
    };
    let b = median_of(&hist).unwrap_or(0) as f64;
    let mut dev = [0usize; 256];
    for (g, &c) in hist.iter().enumerate() {
        dev[(g as f64 - b).abs() as usize] += c;
    }
    let s = 1.4826 * median_of(&dev).unwrap_or(0) as f64;
    let extreme = if bright { frame.pixels.iter().max() } else { frame.pixels.iter().min() };
    let third = extreme.map_or(0.0, |&e| (e as f64 - b).abs() / 3.0);
    let step = MIN_CONTRAST.max(6.0 * s).max(third);
    // `g > b + step` (bright) or `g < b - step` (dark) on whole grey levels:
    // `g > t` is `g > floor(t)` and `g < t` is `g < ceil(t)`, so the scan
    // compares integers (the float test, exactly; a test checks all 256).
    let above = (b + step).floor().clamp(-1.0, 256.0) as i16;
    let below = (b - step).ceil().clamp(-1.0, 256.0) as i16;
    let past = |g: u8| if bright { g as i16 > above } else { (g as i16) < below };
    let mut seen = vec![false; w * h];
    let mut found = Vec::new();
    let mut stack = Vec::new();
    // Most of a frame is background: a run of SCAN pixels none of which is
    // past the step is passed over in one vectorised test.
    const SCAN: usize = 32;
    for (base, run) in (0..).step_by(SCAN).zip(frame.pixels.chunks(SCAN)) {
        if !run.iter().fold(false, |any, &g| any | past(g)) {
            continue;
        }
        for (i, &g) in run.iter().enumerate() {
            let start = base + i;
            if !past(g) || seen[start] {
                continue;
            }
            seen[start] = true;
            stack.push(start);
            let (mut c0, mut c1, mut r0, mut r1, mut n) = (w, 0, h, 0, 0usize);
            while let Some(k) = stack.pop() {
                let (c, r) = (k % w, k / w);
                (c0, c1, r0, r1) = (c0.min(c), c1.max(c), r0.min(r), r1.max(r));
                n += 1;
                let mut push = |m: usize| {
                    if !seen[m] && past(frame.pixels[m]) {
                        seen[m] = true;
                        stack.push(m);
                    }
                };
                if c > 0 {
                    push(k - 1);
                }
                if c + 1 < w {
                    push(k + 1);
                }
                if r > 0 {
                    push(k - w);
                }
                if r + 1 < h {
                    push(k + w);
                }
            }
            if n < 2 {
                continue;
            }
            let grow = (GROW + 2) as i64;
            let (x0, y0) = (c0 as i64 - grow, r0 as i64 - grow);
            let (ww, hh) = (c1 - c0 + 1 + 2 * (GROW + 2), r1 - r0 + 1 + 2 * (GROW + 2));
            let outside = b.round().clamp(0.0, 255.0) as u8;
            if let Some(d) = detect_dot(&frame.window(x0, y0, ww, hh, outside), bright) {
                found.push(d);
            }
        }
    }
    found.sort_by(|a, b| {
        (a.pixel.y.round(), a.pixel.x.round())
            .partial_cmp(&(b.pixel.y.round(), b.pixel.x.round()))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scan's integer threshold is the float test it replaces, for
    /// every grey level and thresholds on, between and off the levels.
    #[test]
    fn the_integer_step_test_is_the_float_one() {
        for t in [-3.0f64, -0.5, 0.0, 0.25, 17.0, 17.5, 99.999, 254.5, 255.0, 300.0] {
            let (above, below) = (t.floor().clamp(-1.0, 256.0) as i16, t.ceil().clamp(-1.0, 256.0) as i16);
            for g in 0..=255u8 {
                assert_eq!(g as i16 > above, f64::from(g) > t, "bright, g {g}, t {t}");
                assert_eq!((g as i16) < below, f64::from(g) < t, "dark, g {g}, t {t}");
            }
        }
    }

    /// A synthetic square blob of known coverage: the centroid is its
    /// centre, whatever the background.
    #[test]
    fn a_square_blob_is_found_at_its_centre() {
        let mut p = Patch::filled(100, 50, 15, 15, 30);
        for r in 5..9 {
            for c in 6..10 {
                p.pixels[r * 15 + c] = 230;
            }
        }
        // A half-covered column on the right: the centre moves by 1/2 * 1/4.5 ...
        let d = detect_dot(&p, true).unwrap();
        assert!((d.pixel.x - 107.5).abs() < 1e-9 && (d.pixel.y - 56.5).abs() < 1e-9, "{:?}", d.pixel);
        assert!((d.area_px - 16.0).abs() < 1e-9 && (d.contrast - 200.0).abs() < 1e-9);
        // Dark dots too.
        let mut q = Patch::filled(0, 0, 15, 15, 200);
        q.pixels[7 * 15 + 7] = 20;
        let d = detect_dot(&q, false).unwrap();
        assert!((d.pixel.x - 7.0).abs() < 1e-9 && (d.pixel.y - 7.0).abs() < 1e-9);
    }

    /// Of two alike dots as near the window's centre, the first in reading
    /// order is measured: above before below, left before right; and a
    /// nearer one wins wherever it is.
    #[test]
    fn the_dot_nearest_the_centre_is_measured() {
        let square = |p: &mut Patch, c0: usize, r0: usize| {
            for r in r0..r0 + 3 {
                for c in c0..c0 + 3 {
                    p.pixels[r * p.width + c] = 230;
                }
            }
        };
        for (w, h) in [(21, 21), (22, 20)] {
            let (mc, mr) = ((w - 1) as f64 / 2.0, (h - 1) as f64 / 2.0);
            // Above and below the centre, 6 rows off (centres at mr -+ 6).
            let mut p = Patch::filled(0, 0, w, h, 30);
            let (c0, up, down) = ((w - 3) / 2, (mr - 6.0 - 1.0).round() as usize, (mr + 6.0 - 1.0).round() as usize);
            square(&mut p, c0, up);
            square(&mut p, c0, down);
            let d = detect_dot(&p, true).unwrap();
            assert!(d.pixel.y < mr, "{w} x {h}: {:?}", d.pixel);
            // Left and right.
            let mut p = Patch::filled(0, 0, w, h, 30);
            let r0 = (h - 3) / 2;
            square(&mut p, (mc - 7.0).round() as usize, r0);
            square(&mut p, (mc + 5.0).round() as usize, r0);
            let d = detect_dot(&p, true).unwrap();
            assert!(d.pixel.x < mc, "{w} x {h}: {:?}", d.pixel);
            // A nearer one below and right beats a farther one above.
            let mut p = Patch::filled(0, 0, w, h, 30);
            square(&mut p, 2, 2);
            square(&mut p, c0 + 1, r0 + 1);
            let d = detect_dot(&p, true).unwrap();
            assert!(d.pixel.x > mc && d.pixel.y > mr, "{w} x {h}: {:?}", d.pixel);
        }
    }

    #[test]
    fn no_dot_no_detection() {
        let flat = Patch::filled(0, 0, 12, 12, 90);
        assert_eq!(detect_dot(&flat, true), None);
        // A blob cut by the window's edge is not measured.
        let mut cut = Patch::filled(0, 0, 12, 12, 30);
        for r in 3..6 {
            for c in 0..3 {
                cut.pixels[r * 12 + c] = 230;
            }
        }
        assert_eq!(detect_dot(&cut, true), None);
    }
}
