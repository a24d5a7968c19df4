//! Printed AprilTags of family 36h11, rendered through a camera's true
//! intrinsics and lens: the second kind of physical marker beside the
//! dots of [`crate::render`].
//!
//! ```text
//! the tag's frame: origin at its centre, x along its columns, y down its
//! rows, z into the surface it is printed on (a camera with cam_R_tag = I
//! sees it as printed)
//! s = size, the black square's side; c = s / 8 one cell
//! cell (col, row) = floor(x / c + 4), floor(y / c + 4)
//!     0..8 x 0..8, on the border (0 or 7)      black
//!     0..8 x 0..8, inside: bit i of the code at (bit_x[i], bit_y[i]),
//!         the most significant first           white where set
//!     -1..9 x -1..9 otherwise                  white (the quiet zone)
//!     beyond                                   the background
//! corners (markers 4t .. 4t + 3 of tag t): the black square's, in the
//! order (-s/2, -s/2), (s/2, -s/2), (s/2, s/2), (-s/2, s/2): top left,
//! top right, bottom right, bottom left as printed
//! ```
//!
//! A pixel is the mean of its area. Through a pinhole, a pixel whose
//! corners all show one shade and that holds no corner of the cells'
//! lattice takes that cell's level (no edge can cross it). Any other
//! takes its cells' levels weighed by their areas under it: the pixel's
//! square is a quadrilateral on the tag's plane (a homography keeps lines
//! straight), cut along the cell lines it crosses (`quad_mean`; the
//! plane's areas stand for the image's, within 0.002 of the contrast
//! against 256 x 256 rays). Through a lens, edges bow: a pixel whose
//! corners and its neighbours' corners all show one shade takes it; any
//! other takes the areas under the quad of its corners' rays through the
//! inverse lens met with the plane (within a pixel the lens bows the
//! quad's sides by far under the areas' error); one whose corner misses
//! the plane is sampled 16 x 16 (one whose own corners agree first 4 x 4:
//! if those agree too, it is taken as whole), each sample's ray through
//! the inverse lens met with the tag's plane. Then blur, read and shot
//! noise and 8-bit rounding as for dots. The codes and bit positions are
//! the family's, as `kornia_apriltag` holds them.

use crate::render::{blur_with, frame_of, quantise, undistort, FrameNoise, RenderError, SensorModel, Shade};
use kornia_apriltag::family::TagFamily;
use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};
use rand::Rng;
use vgrasp_core::camera::{CameraError, Distortion, Intrinsics};
use vgrasp_core::image::Patch;

/// Samples per side of a pixel that straddles cells.
const SAMPLES: usize = 16;
/// The widest tag window rendered, px.
const MAX_WINDOW_PX: f64 = 2048.0;
/// Cells across the black square (36h11: 6 x 6 data bits in a 1-cell border).
const CELLS: usize = 8;

/// The 36h11 family's codes, unpacked: `cells[id][row][col]` is white
/// where true, for the 8 x 8 black-bordered square.
#[derive(Debug, Clone)]
pub struct Family {
    codes: Vec<[[bool; CELLS]; CELLS]>,
}

impl Family {
    /// Tag family 36h11 (587 ids).
    pub fn tag36h11() -> Self {
        let fam = TagFamily::tag36_h11().expect("the 36h11 family is built in");
        debug_assert_eq!(fam.width_at_border, CELLS);
        let codes = fam
            .code_data
            .iter()
            .map(|&code| {
                let mut cells = [[false; CELLS]; CELLS];
                for i in 0..fam.nbits {
                    if code & (1usize << (fam.nbits - 1 - i)) != 0 {
                        cells[fam.bit_y[i] as usize][fam.bit_x[i] as usize] = true;
                    }
                }
                cells
            })
            .collect();
        Family { codes }
    }

    /// The number of ids.
    pub fn len(&self) -> usize {
        self.codes.len()
    }

    /// Whether the family has no ids (never).
    pub fn is_empty(&self) -> bool {
        self.codes.is_empty()
    }

    /// Tag `id`'s cells, or `None` past the family's last id.
    pub fn cells(&self, id: u16) -> Option<&[[bool; CELLS]; CELLS]> {
        self.codes.get(id as usize)
    }
}

/// A tag of family 36h11 on a body: its id (0 to 586) and its black
/// square's side, m. Where it sits is its four corners' business (markers
/// `4t .. 4t + 3` of tag `t`, in the module doc's order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagSpec {
    /// Its id (0 to 586).
    pub id: u16,
    /// Its black square's side, m.
    pub size: f64,
}

/// A printed tag: id `id` of the family, its black square `size` m across,
/// its frame (module doc) in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tag {
    /// The tag's frame in the camera frame.
    pub cam_T_tag: Isometry3<f64>,
    /// The black square's side, m.
    pub size: f64,
    /// The tag's id in its family.
    pub id: u16,
}

/// The black square's corners in the tag's frame, in the corner order of
/// the module doc.
pub fn tag_corners(size: f64) -> [Point3<f64>; 4] {
    let h = size / 2.0;
    [Point3::new(-h, -h, 0.0), Point3::new(h, -h, 0.0), Point3::new(h, h, 0.0), Point3::new(-h, h, 0.0)]
}

/// What a point of the tag's plane shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ink {
    Black,
    White,
    Surround,
}

/// Pixel positions to points of the tag's plane: the inverse lens, then
/// the plane's homography inverted, `(x, y, 1) ~ [r1 r2 t]^-1 ray`; for a
/// pinhole both in one matrix, `[r1 r2 t]^-1 K^-1`.
struct PlaneMap {
    k: Intrinsics,
    lens: Distortion,
    ray_to_plane: Matrix3<f64>,
    /// `ray_to_plane K^-1`, pixels straight to the plane (no lens).
    pixel_to_plane: Option<Matrix3<f64>>,
    cell: f64,
}

impl PlaneMap {
    fn new(k: &Intrinsics, lens: &Distortion, ray_to_plane: Matrix3<f64>, cell: f64) -> Self {
        let pixel_to_plane = k.matrix().try_inverse().filter(|_| lens.is_none()).map(|k_inv| ray_to_plane * k_inv);
        PlaneMap { k: *k, lens: *lens, ray_to_plane, pixel_to_plane, cell }
    }

    /// Pixel position `(u, v)` on the tag's plane in cell units, `x / c +
    /// CELLS / 2` and `y / c + CELLS / 2` (cell `(i, j)` is the unit square
    /// at `(i, j)`), through the inverse lens if there is one; `None` where
    /// the ray misses the plane's front.
    fn in_cells(&self, u: f64, v: f64) -> Option<Vector2<f64>> {
        let q = match &self.pixel_to_plane {
            Some(m) => m * Vector3::new(u, v, 1.0),
            None => {
                let (xd, yd) = ((u - self.k.cx) / self.k.fx, (v - self.k.cy) / self.k.fy);
                let (x, y) = undistort(&self.lens, xd, yd);
                self.ray_to_plane * Vector3::new(x, y, 1.0)
            }
        };
        let half = CELLS as f64 / 2.0;
        (q.z > 0.0).then(|| Vector2::new(q.x / (q.z * self.cell) + half, q.y / (q.z * self.cell) + half))
    }

    /// The cell `(col, row)` under pixel position `(u, v)` ([`cell_of`]).
    fn cell_at(&self, u: f64, v: f64) -> Option<(i64, i64)> {
        self.in_cells(u, v).and_then(cell_of)
    }
}

/// The cell `(col, row)` under plane position `p` (cell units), as signed
/// indices; `None` more than 16 cells before the tag's first (or NaN):
/// the surround alike, as is every index past the quiet zone.
fn cell_of(p: Vector2<f64>) -> Option<(i64, i64)> {
    (p.x >= -16.0 && p.y >= -16.0).then(|| (floor_near(p.x.min(16.0)), floor_near(p.y.min(16.0))))
}

fn shade(cells: &[[bool; CELLS]; CELLS], at: Option<(i64, i64)>) -> Ink {
    let Some((c, r)) = at else { return Ink::Surround };
    let n = CELLS as i64;
    if (0..n).contains(&c) && (0..n).contains(&r) {
        if cells[r as usize][c as usize] {
            Ink::White
        } else {
            Ink::Black
        }
    } else if (-1..=n).contains(&c) && (-1..=n).contains(&r) {
        Ink::White
    } else {
        Ink::Surround
    }
}

/// [`quad_mean`] of the pixel whose top-left corner is `(u0, v0)` (its
/// corners through the inverse lens, if any; `None` where a corner's ray
/// misses the plane).
#[cfg(test)]
fn pixel_mean(
    map: &PlaneMap,
    cells: &[[bool; CELLS]; CELLS],
    level: impl Fn(Ink) -> f64,
    u0: f64,
    v0: f64,
) -> Option<f64> {
    let mut quad = [Vector2::zeros(); 4];
    for (q, (du, dv)) in quad.iter_mut().zip([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]) {
        *q = map.in_cells(u0 + du, v0 + dv)?;
    }
    quad_mean(&quad, cells, level)
}

/// The mean level of a pixel whose corners fall at `quad` on the tag's
/// plane (cell units, in order round the pixel), from the areas of the
/// cells under it; `None` for a degenerate quad.
///
/// ```text
/// the pixel's square on the plane: the quadrilateral of its corners'
///   images (a homography keeps lines straight), in cell units
/// cut along each column line x = i it crosses (i in -1..=9) into column
///   pieces, each cut along the row lines y = j it crosses into cells'
///   pieces: a_ij = area(piece ij) (the shoelace formula)
/// mean = sum a_ij level_ij / A,  A = area(quad), and a piece beyond the
///   quiet zone (column or row -2 or 9) the surround
/// ```
///
/// Areas are the plane's: across one pixel the homography's scale changes
/// only by its projective term, so a pixel's mean is the image area's to
/// well under a grey level (the test compares 64 x 64 samples). Cutting
/// the quad once per line it crosses, rather than clipping it to each
/// cell it touches, is the same sum (a test holds them to 1e-9).
fn quad_mean(quad: &[Vector2<f64>; 4], cells: &[[bool; CELLS]; CELLS], level: impl Fn(Ink) -> f64) -> Option<f64> {
    let mut piece = Piece::default();
    quad.iter().try_for_each(|q| piece.push(*q))?;
    let quad = piece;
    let whole = quad.area();
    if !(whole > 0.0) {
        return None;
    }
    let mut sum = 0.0;
    let mut failed = false;
    quad.cut(0, |column, piece| {
        if !(-1..=CELLS as i64).contains(&column) {
            sum += piece.area() * level(Ink::Surround);
        } else {
            failed |= piece.cut(1, |row, cell| sum += cell.area() * level(shade(cells, Some((column, row))))).is_none();
        }
    })?;
    (!failed).then_some(sum / whole)
}

/// `floor(x)` for `x` in -16 ..= 16 (by truncation past an offset: x86-64's
/// baseline has no rounding instruction, and `f64::floor` is a call).
fn floor_near(x: f64) -> i64 {
    const OFFSET: f64 = 16.0;
    (x + OFFSET) as i64 - OFFSET as i64
}

/// A convex polygon on the tag's plane (cell units): a pixel's square, or
/// a piece of it cut along cell lines.
#[derive(Debug, Clone, Copy, Default)]
struct Piece {
    vertices: [Vector2<f64>; Piece::MOST],
    n: usize,
}

impl Piece {
    /// Vertices held: a quad cut twice along each axis keeps 8.
    const MOST: usize = 10;

    fn push(&mut self, p: Vector2<f64>) -> Option<()> {
        *self.vertices.get_mut(self.n)? = p;
        self.n += 1;
        Some(())
    }

    /// Its area (the shoelace formula, unsigned).
    fn area(&self) -> f64 {
        let v = &self.vertices[..self.n];
        (0..self.n).map(|k| v[k].perp(&v[(k + 1) % self.n])).sum::<f64>().abs() / 2.0
    }

    /// Cuts it along the lines `p[axis] = i` it crosses, `i` in `-1..=9`
    /// (the quiet zone's cell lines), and hands each piece to `each` with
    /// its cell index along `axis` (`floor`, -2 and 9 standing for all
    /// beyond); `None` if a piece would outgrow [`Piece::MOST`].
    fn cut(&self, axis: usize, mut each: impl FnMut(i64, &Piece)) -> Option<()> {
        let (lo, hi) = self.vertices[..self.n]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[axis]), hi.max(p[axis])));
        let edge = CELLS as f64 + 1.0;
        let first = floor_near(lo.clamp(-2.0, edge));
        let last = -floor_near(-hi.clamp(0.0, edge + 1.0)) - 1;
        if last <= first {
            each(first, self);
            return Some(());
        }
        // What is left to cut, and the piece cut off it, in turn.
        let mut rest = [*self, Piece::default()];
        let mut below = Piece::default();
        let mut index = first;
        for (k, line) in ((first + 1)..=last).enumerate() {
            let [a, b] = &mut rest;
            let (from, to) = if k % 2 == 0 { (&*a, b) } else { (&*b, a) };
            from.split(axis, line as f64, &mut below, to)?;
            each(index, &below);
            index = line;
        }
        each(index, &rest[(last - first) as usize % 2]);
        Some(())
    }

    /// Its parts below `p[axis] = at` into `below` and at or above it into
    /// `above` (Sutherland and Hodgman's clip, both sides in one pass).
    fn split(&self, axis: usize, at: f64, below: &mut Piece, above: &mut Piece) -> Option<()> {
        (below.n, above.n) = (0, 0);
        for k in 0..self.n {
            let (a, b) = (self.vertices[k], self.vertices[(k + 1) % self.n]);
            let (sa, sb) = (a[axis] - at, b[axis] - at);
            if sa < 0.0 {
                below.push(a)?;
            } else {
                above.push(a)?;
            }
            if (sa < 0.0) != (sb < 0.0) {
                let x = a + (b - a) * (sa / (sa - sb));
                below.push(x)?;
                above.push(x)?;
            }
        }
        Some(())
    }
}

/// Renders `tag` through `k` and `lens` with `model` (black the darker of
/// its two levels, white the brighter, the surround its background) into a
/// patch holding the quiet zone's image grown by 3 blur sigmas and 2 px:
/// [`shade_tag`]'s levels with the sensor's noise ([`quantise`]), drawn
/// from `rng`.
///
/// # Errors
/// [`RenderError::Camera`] if a corner of the quiet zone is at or behind
/// the camera plane; [`RenderError::Invalid`] for a bad model or size, an
/// id past the family's last, or a tag seen from behind.
pub fn render_tag<R: Rng + ?Sized>(
    tag: &Tag,
    family: &Family,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    rng: &mut R,
) -> Result<Patch, RenderError> {
    let shade = shade_tag(tag, family, k, lens, model)?;
    let pixels = quantise(&shade.grey, model, rng);
    Ok(Patch { x0: shade.x0, y0: shade.y0, width: shade.width, height: shade.height, pixels })
}

/// [`render_tag`]'s expected levels, before noise.
///
/// # Errors
/// As [`render_tag`].
pub fn shade_tag(
    tag: &Tag,
    family: &Family,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
) -> Result<Shade, RenderError> {
    let mut shade = Shade::default();
    shade_tag_into(tag, family, k, lens, model, &mut shade, &mut TagScratch::default())?;
    Ok(shade)
}

/// The buffers of [`shade_tag_into`], kept between exposures.
#[derive(Debug, Clone, Default)]
pub struct TagScratch {
    grid: Vec<Ink>,
    on_plane: Vec<Vector2<f64>>,
    mixed: Vec<bool>,
    lattice: Vec<Vector2<f64>>,
    blur: Vec<f64>,
    kernel: Vec<f64>,
}

/// [`shade_tag`] into `out`, in the buffers of `scratch` and `out`
/// (no allocation once they have grown to the tag's size).
///
/// # Errors
/// As [`render_tag`]; `out` is then unspecified.
pub fn shade_tag_into(
    tag: &Tag,
    family: &Family,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    out: &mut Shade,
    scratch: &mut TagScratch,
) -> Result<(), RenderError> {
    model.validate()?;
    if !(tag.size.is_finite() && tag.size > 0.0) {
        return Err(RenderError::Invalid { what: "tag size", value: tag.size, why: "finite and > 0" });
    }
    let cells = family.cells(tag.id).ok_or(RenderError::Invalid {
        what: "tag id",
        value: tag.id as f64,
        why: "an id of family 36h11 (0..=586)",
    })?;
    let normal = tag.cam_T_tag.rotation * Vector3::z();
    if !(normal.dot(&tag.cam_T_tag.translation.vector) > 0.0) {
        return Err(RenderError::Invalid {
            what: "tag normal along the line of sight",
            value: normal.dot(&tag.cam_T_tag.translation.vector),
            why: "> 0 (a tag is printed on a surface: seen from its front only)",
        });
    }
    // The quiet zone's outline, through the lens (its edges bow a little
    // under distortion: 8 points a side).
    let zone = tag.size * (CELLS as f64 + 2.0) / CELLS as f64;
    let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
    for side in 0..4 {
        for step in 0..8 {
            let t = step as f64 / 8.0 - 0.5;
            let (x, y) = match side {
                0 => (t, -0.5),
                1 => (0.5, t),
                2 => (-t, 0.5),
                _ => (-0.5, -t),
            };
            let px = lens.project(k, &(tag.cam_T_tag * Point3::new(x * zone, y * zone, 0.0)))?;
            lo = lo.inf(&px);
            hi = hi.sup(&px);
        }
    }
    let margin = (3.0 * model.blur_sigma_px).ceil() + 2.0;
    let across = (hi - lo).max() + 2.0 * margin;
    if !(across <= MAX_WINDOW_PX) {
        return Err(RenderError::Invalid { what: "tag's image across (px)", value: across, why: "at most 2048 px" });
    }
    let (x0, y0) = ((lo.x - margin).floor() as i64, (lo.y - margin).floor() as i64);
    let (x1, y1) = ((hi.x + margin).ceil() as i64, (hi.y + margin).ceil() as i64);
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);

    let rot = tag.cam_T_tag.rotation.to_rotation_matrix();
    let plane = Matrix3::from_columns(&[
        rot.matrix().column(0).into_owned(),
        rot.matrix().column(1).into_owned(),
        tag.cam_T_tag.translation.vector,
    ]);
    let ray_to_plane = plane.try_inverse().ok_or(RenderError::Invalid {
        what: "tag seen edge-on",
        value: 0.0,
        why: "a plane that does not contain the camera centre",
    })?;
    let map = PlaneMap::new(k, lens, ray_to_plane, tag.size / CELLS as f64);

    let (dark, bright) = (model.background.min(model.foreground), model.background.max(model.foreground));
    let level = |s: Ink| match s {
        Ink::Black => dark,
        Ink::White => bright,
        Ink::Surround => model.background,
    };
    // What each corner of the pixel grid (i - 1/2, j - 1/2) shows, and
    // where it falls on the plane (cell units; NaN off the plane's front):
    // through a pinhole stepped along each row (the homogeneous point moves
    // by the map's first column a pixel), through a lens each corner's ray
    // through the inverse lens.
    let TagScratch { grid, on_plane, mixed, lattice, blur: blur_tmp, kernel } = scratch;
    grid.clear();
    on_plane.clear();
    match map.pixel_to_plane {
        Some(m) => {
            let half = CELLS as f64 / 2.0;
            let step = m.column(0).into_owned();
            for r in 0..=h {
                let mut q = m * Vector3::new(x0 as f64 - 0.5, (y0 + r as i64) as f64 - 0.5, 1.0);
                for _ in 0..=w {
                    let p = if q.z > 0.0 {
                        let scale = 1.0 / (q.z * map.cell);
                        Vector2::new(q.x * scale + half, q.y * scale + half)
                    } else {
                        Vector2::repeat(f64::NAN)
                    };
                    grid.push(shade(cells, cell_of(p)));
                    on_plane.push(p);
                    q += step;
                }
            }
        }
        None => {
            for r in 0..=h {
                let v = (y0 + r as i64) as f64 - 0.5;
                for c in 0..=w {
                    let p = map.in_cells((x0 + c as i64) as f64 - 0.5, v).unwrap_or(Vector2::repeat(f64::NAN));
                    grid.push(shade(cells, cell_of(p)));
                    on_plane.push(p);
                }
            }
        }
    }
    // Cells under two pixels across can fall between corners: sample all.
    let cell_px = tag.size / CELLS as f64 * k.fx.min(k.fy) / tag.cam_T_tag.translation.vector.norm();
    let small = cell_px < 2.0;
    // Which pixels may show more than one shade. Through a pinhole the
    // cells' edges are straight: one crossing a pixel either parts its
    // corners, or ends inside it at a corner of the cells' lattice. So a
    // pixel is mixed where its own corners differ or a lattice point
    // (columns and rows -1 ..= 9) falls in it (or within 1e-6 px of it).
    // Through a lens the edges bow, and a pixel is mixed where any two
    // neighbouring grid corners differ among its own and its neighbours'
    // (columns c - 1 ..= c + 2, rows r - 1 ..= r + 2).
    mixed.clear();
    mixed.resize(w * h, small);
    // The lattice's points in the image, through a pinhole (`None` if one
    // is behind the camera: then the lens rule below).
    lattice.clear();
    let cell = tag.size / CELLS as f64;
    let pinhole = lens.is_none()
        && (0..11).all(|j| {
            (0..11).all(|i| {
                let at = Point3::new((i as f64 - 5.0) * cell, (j as f64 - 5.0) * cell, 0.0);
                k.project(&(tag.cam_T_tag * at)).map(|p| lattice.push(p)).is_ok()
            })
        });
    let mut mark = |cols: std::ops::RangeInclusive<i64>, rows: std::ops::RangeInclusive<i64>| {
        for r in rows.filter(|r| (0..h as i64).contains(r)) {
            for c in cols.clone().filter(|c| (0..w as i64).contains(c)) {
                mixed[r as usize * w + c as usize] = true;
            }
        }
    };
    if small {
        // Every pixel is mixed already.
    } else if pinhole {
        for r in 0..h {
            for c in 0..w {
                let own = grid[r * (w + 1) + c];
                let corners = [(c + 1, r), (c, r + 1), (c + 1, r + 1)];
                if corners.iter().any(|&(cc, rr)| grid[rr * (w + 1) + cc] != own) {
                    mark(c as i64..=c as i64, r as i64..=r as i64);
                }
            }
        }
        // Pixel (c, r) holds the positions within 1/2 of (x0 + c, y0 + r).
        const SLACK: f64 = 1e-6;
        let span = |p: f64, origin: i64| {
            ((p + 0.5 - SLACK).floor() as i64 - origin)..=((p + 0.5 + SLACK).floor() as i64 - origin)
        };
        for p in lattice.iter() {
            mark(span(p.x, x0), span(p.y, y0));
        }
    } else {
        for r in 0..=h {
            for c in 0..=w {
                let here = grid[r * (w + 1) + c];
                let (ci, ri) = (c as i64, r as i64);
                if c < w && grid[r * (w + 1) + c + 1] != here {
                    mark(ci - 1..=ci + 1, ri - 2..=ri + 1);
                }
                if r < h && grid[(r + 1) * (w + 1) + c] != here {
                    mark(ci - 2..=ci + 1, ri - 1..=ri + 1);
                }
            }
        }
    }
    let grey = &mut out.grey;
    grey.clear();
    grey.resize(w * h, model.background);
    for r in 0..h {
        for c in 0..w {
            let own = grid[r * (w + 1) + c];
            if !mixed[r * w + c] {
                grey[r * w + c] = level(own);
                continue;
            }
            let (u0, v0) = ((x0 + c as i64) as f64 - 0.5, (y0 + r as i64) as f64 - 0.5);
            let mean_of = |n: usize| {
                let step = 1.0 / n as f64;
                let mut sum = 0.0;
                for sv in 0..n {
                    for su in 0..n {
                        let (u, v) = (u0 + (su as f64 + 0.5) * step, v0 + (sv as f64 + 0.5) * step);
                        sum += level(shade(cells, map.cell_at(u, v)));
                    }
                }
                sum / (n * n) as f64
            };
            // Its own corners alike, only a neighbour's differ: most such
            // pixels lie wholly in one cell, which 4 x 4 samples show.
            let own_alike =
                || [(c + 1, r), (c, r + 1), (c + 1, r + 1)].iter().all(|&(cc, rr)| grid[rr * (w + 1) + cc] == own);
            let at = |cc: usize, rr: usize| on_plane[rr * (w + 1) + cc];
            let exact = quad_mean(&[at(c, r), at(c + 1, r), at(c + 1, r + 1), at(c, r + 1)], cells, level);
            grey[r * w + c] = if let Some(mean) = exact {
                mean
            } else if !small && own_alike() && mean_of(4) == level(own) {
                level(own)
            } else {
                mean_of(SAMPLES)
            };
        }
    }
    if model.blur_sigma_px > 0.0 {
        blur_with(grey, w, h, model.blur_sigma_px, model.background, blur_tmp, kernel);
    }
    (out.x0, out.y0, out.width, out.height) = (x0, y0, w, h);
    out.mark_spans(model.background);
    Ok(())
}

/// The frame of a tag whose corners (module doc's order) are `corners`:
/// their centroid, `x` along the top and bottom edges, `z = x` cross the
/// left and right edges' direction, `y = z x x`; `None` when the corners
/// are degenerate (coincide, or on a line).
pub fn tag_frame(corners: &[Point3<f64>; 4]) -> Option<Isometry3<f64>> {
    let centre = corners.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 4.0;
    let x = (corners[1] - corners[0]) + (corners[2] - corners[3]);
    let down = (corners[3] - corners[0]) + (corners[2] - corners[1]);
    let z = x.cross(&down).try_normalize(1e-12)?;
    let x = x.try_normalize(1e-12)?;
    let y = z.cross(&x);
    let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Some(Isometry3::from_parts(
        nalgebra::Translation3::from(centre),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// A whole frame of `k`'s size: the background with the sensor's noise,
/// then each of `tags` laid over it ([`shade_tag`], [`frame_of`]: the
/// brighter pixel of the two, so a tag's margin does not cover another's
/// white). Tags behind the camera or seen from behind are left out. The
/// frame's noise key is drawn from `rng`.
pub fn render_tag_frame<R: Rng + ?Sized>(
    tags: &[Tag],
    family: &Family,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    rng: &mut R,
) -> Result<vgrasp_core::image::Frame, RenderError> {
    let shades = tag_shades(tags, family, k, lens, model)?;
    frame_of(&shades, k, model, FrameNoise::draw(rng))
}

/// The shades of those of `tags` in front of the camera and facing it.
///
/// # Errors
/// As [`shade_tag`], but for a tag reaching behind the camera (left out).
pub fn tag_shades(
    tags: &[Tag],
    family: &Family,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
) -> Result<Vec<Shade>, RenderError> {
    let mut shades = Vec::with_capacity(tags.len());
    for tag in tags {
        let facing = (tag.cam_T_tag.rotation * Vector3::z()).dot(&tag.cam_T_tag.translation.vector) > 0.0;
        if !facing {
            continue;
        }
        match shade_tag(tag, family, k, lens, model) {
            Ok(shade) => shades.push(shade),
            Err(RenderError::Camera(_)) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(shades)
}

/// Where `tag`'s corners fall in the image (the corner order of the module
/// doc): the truth a detector is measured against.
pub fn corner_pixels(tag: &Tag, k: &Intrinsics, lens: &Distortion) -> Result<[Vector2<f64>; 4], CameraError> {
    let mut out = [Vector2::zeros(); 4];
    for (o, p) in out.iter_mut().zip(tag_corners(tag.size)) {
        *o = lens.project(k, &(tag.cam_T_tag * p))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::SeedableRng;

    /// The area of convex `quad` within the unit square at `(x0, y0)`: the
    /// quad clipped by the square's four sides in turn (the oracle of the
    /// cut pieces).
    fn clipped_area(quad: &[Vector2<f64>; 4], x0: f64, y0: f64) -> f64 {
        let mut poly = vec![quad[0], quad[1], quad[2], quad[3]];
        for (axis, sign, bound) in [(0, 1.0, x0), (0, -1.0, x0 + 1.0), (1, 1.0, y0), (1, -1.0, y0 + 1.0)] {
            let side = |p: &Vector2<f64>| sign * (p[axis] - bound);
            let mut next = Vec::new();
            for k in 0..poly.len() {
                let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
                let (sa, sb) = (side(&a), side(&b));
                if sa >= 0.0 {
                    next.push(a);
                }
                if (sa >= 0.0) != (sb >= 0.0) {
                    next.push(a + (b - a) * (sa / (sa - sb)));
                }
            }
            if next.len() < 3 {
                return 0.0;
            }
            poly = next;
        }
        let n = poly.len();
        (0..n).map(|k| poly[k].perp(&poly[(k + 1) % n])).sum::<f64>().abs() / 2.0
    }

    /// Black 0, white 1, the surround between.
    fn unit_level(s: Ink) -> f64 {
        match s {
            Ink::Black => 0.0,
            Ink::White => 1.0,
            Ink::Surround => 0.5,
        }
    }

    /// A plane map for a tag at `cam_T_tag` of side `size` (as
    /// [`shade_tag_into`] makes it).
    fn plane_map(cam_T_tag: &Isometry3<f64>, k: &Intrinsics, lens: &Distortion, size: f64) -> PlaneMap {
        let rot = cam_T_tag.rotation.to_rotation_matrix();
        let plane = Matrix3::from_columns(&[
            rot.matrix().column(0).into_owned(),
            rot.matrix().column(1).into_owned(),
            cam_T_tag.translation.vector,
        ]);
        PlaneMap::new(k, lens, plane.try_inverse().unwrap(), size / CELLS as f64)
    }

    /// Up to `want` pixels of a tag at `cam_T_tag` of side `size` seen
    /// through `lens` (the test camera), within a tag's side of its centre,
    /// that straddle an edge (8 x 8 rays disagree): the largest difference
    /// between [`pixel_mean`] (unit levels) and the mean of 256 x 256 rays
    /// over each, and how many were compared.
    fn worst_against_rays(
        (cam_T_tag, size, lens): (&Isometry3<f64>, f64, &Distortion),
        cells: &[[bool; CELLS]; CELLS],
        want: usize,
        rng: &mut impl Rng,
    ) -> (f64, usize) {
        let k = camera();
        let map = &plane_map(cam_T_tag, &k, lens, size);
        let centre = lens.project(&k, &Point3::from(cam_T_tag.translation.vector)).unwrap();
        let reach = size * 800.0 / cam_T_tag.translation.z;
        let level = unit_level;
        let ray_mean = |u0: f64, v0: f64, n: usize| {
            (0..n * n)
                .map(|s| {
                    let (u, v) = (u0 + ((s % n) as f64 + 0.5) / n as f64, v0 + ((s / n) as f64 + 0.5) / n as f64);
                    level(shade(cells, map.cell_at(u, v)))
                })
                .collect::<Vec<f64>>()
        };
        let (mut worst, mut found) = (0.0f64, 0);
        for _ in 0..4000 {
            if found == want {
                break;
            }
            let u0 = (centre.x + rng.random_range(-reach..reach)).floor() - 0.5;
            let v0 = (centre.y + rng.random_range(-reach..reach)).floor() - 0.5;
            let coarse = ray_mean(u0, v0, 8);
            if coarse.iter().all(|&l| l == coarse[0]) {
                continue;
            }
            found += 1;
            let sampled = ray_mean(u0, v0, 256).iter().sum::<f64>() / (256 * 256) as f64;
            let exact = pixel_mean(map, cells, level, u0, v0).unwrap();
            worst = worst.max((exact - sampled).abs());
        }
        (worst, found)
    }

    /// A pixel's mean from its quad cut along the cell lines is the same
    /// as from the quad clipped to each cell in turn, for quads anywhere
    /// over the tag and its quiet zone, of a tenth of a cell to three
    /// cells, sheared and in perspective.
    #[test]
    fn cutting_along_cell_lines_is_clipping_to_each_cell() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let family = Family::tag36h11();
        for trial in 0..2000 {
            let cells = family.cells(rng.random_range(0..587)).unwrap();
            let centre = Vector2::new(rng.random_range(-3.0..11.0), rng.random_range(-3.0..11.0));
            let size: f64 = rng.random_range(0.1..3.0);
            let mut quad = [Vector2::zeros(); 4];
            for (k, q) in quad.iter_mut().enumerate() {
                let a = std::f64::consts::FRAC_PI_2 * k as f64 + rng.random_range(-0.3..0.3);
                *q = centre + Vector2::new(a.cos(), a.sin()) * size * rng.random_range(0.6..1.0);
            }
            let level = |s: Ink| match s {
                Ink::Black => 10.0,
                Ink::White => 250.0,
                Ink::Surround => 90.0,
            };
            let mut piece = Piece::default();
            quad.iter().for_each(|q| piece.push(*q).unwrap());
            let whole = piece.area();
            let mut sum = 0.0;
            piece
                .cut(0, |i, column| {
                    column.cut(1, |j, cell| sum += cell.area() * level(shade(cells, Some((i, j))))).unwrap();
                })
                .unwrap();
            let (mut oracle, mut covered) = (0.0, 0.0);
            for j in -1..=8 {
                for i in -1..=8 {
                    let a = clipped_area(&quad, i as f64, j as f64);
                    oracle += a * level(shade(cells, Some((i, j))));
                    covered += a;
                }
            }
            oracle += (whole - covered) * level(Ink::Surround);
            assert!((sum - oracle).abs() < 1e-9 * whole.max(1.0) * 250.0, "trial {trial}: {sum} vs {oracle}");
        }
    }

    fn camera() -> Intrinsics {
        Intrinsics::new(800.0, 800.0, 320.0, 240.0, 640.0, 480.0).unwrap()
    }

    /// Seen face on with 10 px cells, each cell's centre pixel has its
    /// cell's level: the code read back from the image is the code printed.
    #[test]
    fn the_printed_code_reads_back_from_the_image() {
        let family = Family::tag36h11();
        assert_eq!(family.len(), 587);
        let tag = Tag { cam_T_tag: Isometry3::translation(0.0, 0.0, 1.0), size: 0.1, id: 42 };
        let m = SensorModel::ideal();
        let patch =
            render_tag(&tag, &family, &camera(), &Distortion::default(), &m, &mut rand::rngs::StdRng::seed_from_u64(0))
                .unwrap();
        let cells = family.cells(42).unwrap();
        for row in -1..9i64 {
            for col in -1..9i64 {
                let (u, v) = (320.0 + (col as f64 - 3.5) * 10.0, 240.0 + (row as f64 - 3.5) * 10.0);
                let g = patch.at(u.round() as i64, v.round() as i64).unwrap() as f64;
                let white = !(0..8).contains(&row) || !(0..8).contains(&col) || cells[row as usize][col as usize];
                assert_eq!(g, if white { m.foreground } else { m.background }, "cell ({col}, {row})");
            }
        }
        // The border is black all round, and ids differ.
        assert!((0..8).all(|i| !cells[0][i] && !cells[7][i] && !cells[i][0] && !cells[i][7]));
        assert_ne!(family.cells(0), family.cells(1));
        assert!(family.cells(587).is_none());
    }

    /// A pixel's level is its area's mean: the grey mass of a face-on tag
    /// is the white area's, in px^2.
    #[test]
    fn grey_mass_is_the_white_area() {
        let family = Family::tag36h11();
        let cam_T_tag = Isometry3::from_parts(
            Translation3::new(0.0123, -0.0071, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
        );
        let tag = Tag { cam_T_tag, size: 0.08, id: 7 };
        let m = SensorModel::ideal();
        let patch =
            render_tag(&tag, &family, &camera(), &Distortion::default(), &m, &mut rand::rngs::StdRng::seed_from_u64(0))
                .unwrap();
        let mass: f64 = patch.pixels.iter().map(|&g| (g as f64 - m.background) / (m.foreground - m.background)).sum();
        let white_cells = 100 - 64 + family.cells(7).unwrap().iter().flatten().filter(|&&b| b).count();
        let cell_px = 0.01 * 800.0;
        let expected = white_cells as f64 * cell_px * cell_px;
        // 8-bit rounding: at most half a level of 180 per pixel, unbiased.
        assert!((mass - expected).abs() < 0.002 * expected, "mass {mass} vs {expected}");
    }

    /// The pixels [`shade_tag`] takes as one shade without computing their
    /// areas (no pair of neighbouring grid corners differing around them)
    /// are exactly those whose area mean is that shade: every pixel of
    /// unblurred tags, spun and tilted up to 60 degrees (the cells' corners
    /// narrow wedges), with cells of 2 to 9 px, against [`pixel_mean`] of
    /// each.
    #[test]
    fn the_pixels_taken_as_uniform_are_uniform() {
        let family = Family::tag36h11();
        let k = camera();
        let model = SensorModel { blur_sigma_px: 0.0, ..SensorModel::ideal() };
        let (dark, bright) = (model.background.min(model.foreground), model.background.max(model.foreground));
        let level = |s: Ink| match s {
            Ink::Black => dark,
            Ink::White => bright,
            Ink::Surround => model.background,
        };
        let mut rng = rand::rngs::StdRng::seed_from_u64(21);
        let mut shortcut = 0;
        for trial in 0..8 {
            let id = rng.random_range(0..587u16);
            let cam_T_tag = Isometry3::from_parts(
                Translation3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    0.5 + 0.1 * trial as f64,
                ),
                UnitQuaternion::from_euler_angles(
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.6..0.6),
                    rng.random_range(0.0..6.3),
                ),
            );
            let size = [0.025, 0.04, 0.06][trial % 3];
            let tag = Tag { cam_T_tag, size, id };
            let shade = shade_tag(&tag, &family, &k, &Distortion::default(), &model).unwrap();
            let map = plane_map(&cam_T_tag, &k, &Distortion::default(), size);
            let cells = family.cells(id).unwrap();
            for r in 0..shade.height {
                for c in 0..shade.width {
                    let (u0, v0) = ((shade.x0 + c as i64) as f64 - 0.5, (shade.y0 + r as i64) as f64 - 0.5);
                    let exact = pixel_mean(&map, cells, level, u0, v0).unwrap();
                    let got = shade.grey[r * shade.width + c];
                    assert!((got - exact).abs() < 1e-9, "trial {trial} pixel ({c}, {r}): {got} vs {exact}");
                    shortcut += [dark, bright, model.background].contains(&got) as usize;
                }
            }
        }
        assert!(shortcut > 10_000, "{shortcut} pixels of one shade");
    }

    /// Through a strong barrel lens (k1 = -0.35, k2 = 0.12, the tag near
    /// the image's corner where the lens bends most), a pixel's mean from
    /// the areas under its corners' quad is the mean of 256 x 256 rays
    /// each through the inverse lens: within 0.002 of the contrast, as
    /// through a pinhole.
    #[test]
    fn through_a_lens_a_pixels_mean_from_areas_is_the_sampled_mean() {
        let family = Family::tag36h11();
        let cells = family.cells(23).unwrap();
        let lens = Distortion::new(-0.35, 0.12).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(13);
        let (mut worst, mut edge_pixels) = (0.0f64, 0);
        for trial in 0..6 {
            let cam_T_tag = Isometry3::from_parts(
                Translation3::new(0.15 + 0.02 * trial as f64, 0.1, 0.5),
                UnitQuaternion::from_euler_angles(0.2 * trial as f64, -0.3, 0.5 * trial as f64),
            );
            let (w, n) = worst_against_rays((&cam_T_tag, 0.04, &lens), cells, 25, &mut rng);
            worst = worst.max(w);
            edge_pixels += n;
        }
        assert!(edge_pixels >= 120, "{edge_pixels} pixels across an edge");
        assert!(worst < 0.002, "worst {worst}");
    }

    /// A pixel's mean from its cells' areas on the plane is the mean of 256
    /// x 256 rays over its area in the image, at tilts up to 60 degrees and
    /// cells of 1.5 to 12 px: within 0.002 of the contrast (the plane's
    /// areas standing for the image's; the rays' own error along an edge
    /// is up to 1/512).
    #[test]
    fn a_pixels_mean_from_areas_is_the_sampled_mean() {
        let family = Family::tag36h11();
        let cells = family.cells(11).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        let (mut worst, mut edge_pixels) = (0.0f64, 0);
        for trial in 0..12 {
            let tilt = 1.05 * trial as f64 / 11.0;
            let cam_T_tag = Isometry3::from_parts(
                Translation3::new(0.01, -0.02, 0.4 + 0.1 * trial as f64),
                UnitQuaternion::from_euler_angles(tilt, 0.3 * tilt, 0.4 * trial as f64),
            );
            let size = [0.02, 0.05, 0.12][trial % 3];
            let (w, n) = worst_against_rays((&cam_T_tag, size, &Distortion::default()), cells, 40, &mut rng);
            worst = worst.max(w);
            edge_pixels += n;
        }
        assert!(edge_pixels >= 400, "{edge_pixels} pixels across an edge");
        assert!(worst < 0.002, "worst {worst}");
    }

    #[test]
    fn a_tags_frame_comes_back_from_its_corners() {
        let cam_T_tag =
            Isometry3::from_parts(Translation3::new(0.1, -0.2, 0.9), UnitQuaternion::from_euler_angles(0.3, -0.5, 2.0));
        let corners = tag_corners(0.06).map(|p| cam_T_tag * p);
        let back = tag_frame(&corners).unwrap();
        assert!((back.to_homogeneous() - cam_T_tag.to_homogeneous()).abs().max() < 1e-12);
        assert!(tag_frame(&[Point3::origin(); 4]).is_none());
    }

    #[test]
    fn bad_tags_are_refused() {
        let (family, k, lens, m) = (Family::tag36h11(), camera(), Distortion::default(), SensorModel::ideal());
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let front = Isometry3::translation(0.0, 0.0, 1.0);
        let back = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        assert!(render_tag(&Tag { cam_T_tag: front, size: 0.05, id: 587 }, &family, &k, &lens, &m, &mut rng).is_err());
        assert!(render_tag(&Tag { cam_T_tag: front, size: f64::NAN, id: 0 }, &family, &k, &lens, &m, &mut rng).is_err());
        assert!(render_tag(&Tag { cam_T_tag: back, size: 0.05, id: 0 }, &family, &k, &lens, &m, &mut rng).is_err());
        let behind = Isometry3::translation(0.0, 0.0, 0.01);
        assert!(matches!(
            render_tag(&Tag { cam_T_tag: behind, size: 0.05, id: 0 }, &family, &k, &lens, &m, &mut rng),
            Err(RenderError::Camera(_)) | Err(RenderError::Invalid { .. })
        ));
    }
}
