//! A textured object as a lab camera sees it: printed tiles of random
//! black-and-white cells on the faces of its box, rendered through the
//! camera's true intrinsics and lens, then through the sensor model of
//! [`crate::render`]. The cells' corners are what the lab's corner detector
//! and matcher (`vgrasp_controller::features`) find: the paper's "large
//! set of point correspondences".
//!
//! ## The model
//!
//! ```text
//! tile:   a square of side 2h in its frame's x y plane, cut into n x n cells,
//!         each bright or dark (one random bit each)
//! E(i, j) = mean over 4 x 4 samples per pixel of the cell the sample's ray
//!           (through the inverse lens) meets, else the surround
//! E      <- E * G(blur), I = round(clamp(E + N(0, read^2 + E / gain), 0, 255))
//! ```
//!
//! Each face of the box holds a `grid x grid` lattice of tiles, each
//! jittered in its cell. Random cells make each corner's neighbourhood its
//! own, as printed random texture does, but not always: two corners whose
//! nearby cells agree look alike, and correlation matches them wrongly. A
//! face is drawn when its outer side faces the camera (a box alone hides
//! nothing else); nothing else in the scene is drawn.

use crate::render::{blur, undistort, RenderError, SensorModel};
use crate::Sensor;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vgrasp_core::image::Frame;

/// Most cells per tile side.
pub const MAX_CELLS: usize = 8;

/// The printed texture's layout and grey levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextureSettings {
    /// Tiles per face side (`grid x grid` per face).
    pub grid: usize,
    /// Cells per tile side (`cells x cells` per tile).
    pub cells: usize,
    /// A tile's half side as a fraction of its place on the face.
    pub size: f64,
    /// The cells' dark and bright grey levels, and the surround's.
    pub dark: f64,
    /// See `dark`.
    pub bright: f64,
    /// See `dark`.
    pub surround: f64,
}

impl Default for TextureSettings {
    /// 3 x 3 tiles per face of 5 x 5 cells, each tile 0.4 of its place;
    /// 40 and 220 on 130.
    fn default() -> Self {
        TextureSettings { grid: 3, cells: 5, size: 0.4, dark: 40.0, bright: 220.0, surround: 130.0 }
    }
}

impl TextureSettings {
    /// Errors for a grid of 0 or over 32, cells of 0 or over
    /// [`MAX_CELLS`], a size outside (0, 0.5], or a grey level outside
    /// [0, 255].
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |what, value: f64, why| Err(RenderError::Invalid { what, value, why });
        if !(1..=32).contains(&self.grid) {
            return bad("grid", self.grid as f64, "1 to 32 tiles per face side");
        }
        if !(1..=MAX_CELLS).contains(&self.cells) {
            return bad("cells", self.cells as f64, "1 to 8 cells per tile side");
        }
        if !(self.size > 0.0 && self.size <= 0.5) {
            return bad("size", self.size, "in (0, 0.5] of a tile's place");
        }
        for (what, v) in [("dark", self.dark), ("bright", self.bright), ("surround", self.surround)] {
            if !(0.0..=255.0).contains(&v) {
                return bad(what, v, "a grey level in [0, 255]");
            }
        }
        Ok(())
    }
}

/// One printed tile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tile {
    /// Its frame in the world: its centre at the origin, the face's outward
    /// normal along `z`.
    pub world_T_tile: Isometry3<f64>,
    /// Half its side, m.
    pub half: f64,
    /// Cells per side.
    pub cells: usize,
    /// Cell `(a, b)` (column `a` along `x`, row `b` along `y`) is bright
    /// when bit `b * cells + a` is set.
    pub bits: u64,
}

impl Tile {
    /// The corners of its cells in the world, `(cells + 1)^2` of them (the
    /// points a corner detector can find; some are on a straight edge).
    pub fn corners(&self) -> Vec<Point3<f64>> {
        let n = self.cells;
        let step = 2.0 * self.half / n as f64;
        (0..=n)
            .flat_map(|b| (0..=n).map(move |a| (a, b)))
            .map(|(a, b)| {
                self.world_T_tile * Point3::new(-self.half + a as f64 * step, -self.half + b as f64 * step, 0.0)
            })
            .collect()
    }

    /// The grey level at `(x, y)` of its plane, if on it.
    fn level(&self, x: f64, y: f64, t: &TextureSettings) -> Option<f64> {
        if x.abs() >= self.half || y.abs() >= self.half {
            return None;
        }
        let n = self.cells as f64;
        let a = (((x + self.half) / (2.0 * self.half)) * n).floor().min(n - 1.0) as usize;
        let b = (((y + self.half) / (2.0 * self.half)) * n).floor().min(n - 1.0) as usize;
        Some(if self.bits >> (b * self.cells + a) & 1 == 1 { t.bright } else { t.dark })
    }
}

/// The tiles on the six faces of the box `world_T_box` (centre frame) of
/// full sides `size`, laid out as [`TextureSettings`] says; jitter and
/// cells draw from `rng`.
pub fn tiles_on_box<R: Rng + ?Sized>(
    world_T_box: &Isometry3<f64>,
    size: &Vector3<f64>,
    settings: &TextureSettings,
    rng: &mut R,
) -> Vec<Tile> {
    let n = settings.grid;
    let mut out = Vec::with_capacity(6 * n * n);
    for axis in 0..3 {
        for sign in [1.0, -1.0] {
            // The face's in-plane axes (u, v) and outward normal.
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let (su, sv) = (size[u], size[v]);
            let cell = (su / n as f64).min(sv / n as f64);
            let half = settings.size * cell;
            let mut normal = Vector3::zeros();
            normal[axis] = sign;
            let mut eu = Vector3::zeros();
            eu[u] = 1.0;
            let ev = normal.cross(&eu);
            let face = UnitQuaternion::from_basis_unchecked(&[eu, ev, normal]);
            for a in 0..n {
                for b in 0..n {
                    // The place's centre, jittered by up to a tenth of it.
                    let x = (a as f64 + 0.5 + rng.random_range(-0.1..0.1)) * su / n as f64 - 0.5 * su;
                    let y = (b as f64 + 0.5 + rng.random_range(-0.1..0.1)) * sv / n as f64 - 0.5 * sv;
                    let at = normal * (0.5 * size[axis]) + eu * x + ev * y;
                    let box_T_tile = Isometry3::from_parts(Translation3::from(at), face);
                    let cells = settings.cells;
                    let bits = rng.random::<u64>() & (u64::MAX >> (64 - cells * cells));
                    out.push(Tile { world_T_tile: world_T_box * box_T_tile, half, cells, bits });
                }
            }
        }
    }
    out
}

/// Samples per pixel side.
const SAMPLES: usize = 4;

/// The frame `sensor` sees of `tiles` (the module's doc): its true
/// intrinsics and lens, `model`'s blur and noise (its grey levels unused:
/// the texture has its own), noise drawn from `rng`.
///
/// # Errors
/// An invalid model or texture.
pub fn render_texture<R: Rng + ?Sized>(
    sensor: &Sensor,
    tiles: &[Tile],
    texture: &TextureSettings,
    model: &SensorModel,
    rng: &mut R,
) -> Result<Frame, RenderError> {
    model.validate()?;
    texture.validate()?;
    let k = &sensor.camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut e = vec![texture.surround; w * h];
    let cam_T_world = sensor.camera.world_T_cam.inverse();
    for j in tiles {
        let cam_T_j = cam_T_world * j.world_T_tile;
        let centre = cam_T_j.translation.vector;
        let normal = cam_T_j.rotation * Vector3::z();
        // Its outer side faces the camera (at the origin), all of it in front.
        if normal.dot(&centre) >= 0.0 {
            continue;
        }
        let a = j.half;
        let outline = [(a, a), (a, -a), (-a, a), (-a, -a)].map(|(x, y)| j.world_T_tile * Point3::new(x, y, 0.0));
        let Ok(corners) = outline.iter().map(|p| sensor.project_world(p)).collect::<Result<Vec<_>, _>>() else {
            continue;
        };
        let lo = |f: fn(&nalgebra::Vector2<f64>) -> f64| corners.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = |f: fn(&nalgebra::Vector2<f64>) -> f64| corners.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let (u0, u1) = (lo(|p| p.x).floor() - 1.0, hi(|p| p.x).ceil() + 1.0);
        let (v0, v1) = (lo(|p| p.y).floor() - 1.0, hi(|p| p.y).ceil() + 1.0);
        if u1 < 0.0 || v1 < 0.0 || u0 >= w as f64 || v0 >= h as f64 {
            continue;
        }
        let (i0, i1) = (u0.max(0.0) as usize, (u1 as usize).min(w - 1));
        let (r0, r1) = (v0.max(0.0) as usize, (v1 as usize).min(h - 1));
        let j_T_cam = cam_T_j.inverse();
        let offset = normal.dot(&centre);
        for r in r0..=r1 {
            for i in i0..=i1 {
                let (mut inside, mut sum) = (0usize, 0.0);
                for sj in 0..SAMPLES {
                    for si in 0..SAMPLES {
                        let uu = i as f64 - 0.5 + (si as f64 + 0.5) / SAMPLES as f64;
                        let vv = r as f64 - 0.5 + (sj as f64 + 0.5) / SAMPLES as f64;
                        let (x, y) = undistort(&sensor.distortion, (uu - k.cx) / k.fx, (vv - k.cy) / k.fy);
                        let ray = Vector3::new(x, y, 1.0);
                        let along = normal.dot(&ray);
                        if along.abs() < 1e-12 {
                            continue;
                        }
                        let t = offset / along;
                        if t <= 0.0 {
                            continue;
                        }
                        let p = j_T_cam * Point3::from(ray * t);
                        if let Some(level) = j.level(p.x, p.y, texture) {
                            inside += 1;
                            sum += level;
                        }
                    }
                }
                if inside > 0 {
                    let n = (SAMPLES * SAMPLES) as f64;
                    let px = &mut e[r * w + i];
                    *px = *px * (1.0 - inside as f64 / n) + sum / n;
                }
            }
        }
    }
    if model.blur_sigma_px > 0.0 {
        blur(&mut e, w, h, model.blur_sigma_px, texture.surround);
    }
    Ok(Frame { width: w, height: h, pixels: crate::render::quantise(&e, model, rng) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use vgrasp_core::camera::{Camera, Distortion, Intrinsics, PixelNoise};

    fn sensor(eye: [f64; 3]) -> Sensor {
        let k = Intrinsics::new(900.0, 900.0, 320.0, 240.0, 640.0, 480.0).unwrap();
        let camera = Camera::look_at(k, &eye.into(), &Point3::origin(), &Vector3::z()).unwrap();
        Sensor { camera, distortion: Distortion::default(), noise: PixelNoise::none(), latency_cycles: 0 }
    }

    /// The box's faces carry `grid^2` tiles each, on the faces; a drawn
    /// tile's cells show their bits where they project; only faces turned
    /// towards the camera are drawn.
    #[test]
    fn tiles_lie_on_the_faces_and_only_the_near_faces_are_drawn() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let size = Vector3::new(0.2, 0.16, 0.12);
        let t = TextureSettings::default();
        let tiles = tiles_on_box(&Isometry3::identity(), &size, &t, &mut rng);
        assert_eq!(tiles.len(), 6 * t.grid * t.grid);
        for j in &tiles {
            let c = j.world_T_tile.translation.vector;
            let on_face = (0..3).any(|a| (c[a].abs() - 0.5 * size[a]).abs() < 1e-12);
            assert!(on_face && (0..3).all(|a| c[a].abs() <= 0.5 * size[a] + 1e-12), "{c}");
            assert_eq!(j.corners().len(), (t.cells + 1).pow(2));
        }
        let s = sensor([0.9, 0.0, 0.0]);
        let f = render_texture(&s, &tiles, &t, &SensorModel::ideal(), &mut rng).unwrap();
        let mut checked = 0;
        for j in tiles.iter().filter(|j| (j.world_T_tile.rotation * Vector3::z()).x > 0.5) {
            let n = j.cells;
            let step = 2.0 * j.half / n as f64;
            for b in 0..n {
                for a in 0..n {
                    // The cell's centre: its own level.
                    let (x, y) = (-j.half + (a as f64 + 0.5) * step, -j.half + (b as f64 + 0.5) * step);
                    let q = s.project_world(&(j.world_T_tile * Point3::new(x, y, 0.0))).unwrap();
                    let grey = f.pixels[q.y.round() as usize * 640 + q.x.round() as usize];
                    let bright = j.bits >> (b * n + a) & 1 == 1;
                    assert_eq!(grey, if bright { 220 } else { 40 }, "cell ({a}, {b})");
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 9 * 25);
        // The far face (x = -0.1) would be drawn inside the near face's
        // image: leaving it out changes nothing.
        let near_only: Vec<Tile> =
            tiles.iter().filter(|j| (j.world_T_tile.rotation * Vector3::z()).x > -0.5).copied().collect();
        let without_far = render_texture(&s, &near_only, &t, &SensorModel::ideal(), &mut rng).unwrap();
        assert_eq!(f, without_far);
        let bad = TextureSettings { grid: 0, ..t };
        assert!(render_texture(&s, &tiles, &bad, &SensorModel::ideal(), &mut rng).is_err());
    }
}
