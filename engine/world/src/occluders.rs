//! Occluders in images: the cell's obstacles and the arm's links (the
//! shapes the lines of sight are cast against: the hand that carries the
//! markers left out, as there) drawn flat-shaded over the background, and
//! hiding the parts of the dots and tags that lie behind them.
//!
//! ```text
//! per exposure and camera, each shape:
//!     cam_T_shape, and its image bound: the box that holds it in its own
//!     frame, projected (through the lens: the outline sampled, grown by
//!     2 px and 5 %); the whole frame when that box reaches the camera
//!     plane
//! per pixel (u, v) of a window, inside some shape's bound:
//!     d    = unit ray through the pixel's centre (the inverse lens)
//!     t, n = the ray's first hit on those shapes (parry, solid), each
//!            shape cast only if the ray enters its box nearer than the
//!            nearest hit yet
//!     E    = occluder (AMBIENT + (1 - AMBIENT) |n . d|)          a headlight
//!     I    = round(clamp(E + N(0, read^2 + E / gain), 0, 255))
//! a dot's or tag's pixel is laid over it only where the ray meets the
//! item's plane nearer than t + 2 mm (the lines of sight's clearance)
//! ```
//!
//! One ray per pixel centre: an occluder's outline is neither anti-aliased
//! nor blurred (the dots' and tags' are), and a dot cut by a link is cut
//! along that outline, not hidden or shown whole.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use vgrasp_core::camera::{Distortion, Intrinsics};
use vgrasp_core::collision::{ConvexShape, LocalBox};
use vgrasp_core::image::Patch;

use crate::render::{undistort, FrameNoise, Grain, SensorModel};

/// An occluder's shade at grazing view, as a fraction of its level square
/// to the camera.
pub(crate) const AMBIENT: f64 = 0.3;

/// Where the shape of a [`Seen`] occluder comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Source {
    /// The world's obstacle of that index (fixed or carried).
    Obstacle(usize),
    /// The arm's link shape of that index (`CollisionModel::shapes`).
    Link(usize),
}

/// One occluder as one exposure saw it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Seen {
    pub source: Source,
    /// The shape's frame in the camera's.
    pub cam_T_shape: Isometry3<f64>,
    /// The camera's centre and axes in the shape's frame (each pixel's ray
    /// is taken there).
    pub centre_shape: Point3<f64>,
    pub shape_R_cam: Matrix3<f64>,
    /// The box that holds it, shape frame.
    pub local: LocalBox,
    /// Frame pixels it may cover: columns `c0..c1`, rows `r0..r1`.
    pub bound: [i64; 4],
}

impl Seen {
    /// `shape` at `cam_T_shape` as camera `k` (through `lens`) sees it:
    /// `None` when it cannot reach the frame.
    pub(crate) fn new(
        source: Source,
        shape: &ConvexShape,
        cam_T_shape: Isometry3<f64>,
        k: &Intrinsics,
        lens: &Distortion,
    ) -> Option<Self> {
        let local = shape.local_box();
        let bound = bound(&local.corners().map(|p| cam_T_shape * p), k, lens)?;
        let shape_T_cam = cam_T_shape.inverse();
        Some(Seen {
            source,
            cam_T_shape,
            centre_shape: shape_T_cam * Point3::origin(),
            shape_R_cam: shape_T_cam.rotation.to_rotation_matrix().into_inner(),
            local,
            bound,
        })
    }
}

/// The image bound of a box of camera-frame `corners` (module doc): `None`
/// when it cannot reach the frame (behind the camera, or its bound
/// outside).
fn bound(corners: &[Point3<f64>; 8], k: &Intrinsics, lens: &Distortion) -> Option<[i64; 4]> {
    let (w, h) = (k.width as i64, k.height as i64);
    if corners.iter().all(|p| p.z <= 0.0) {
        return None;
    }
    // The box reaches the camera plane: anywhere in the frame.
    if corners.iter().any(|p| p.z <= 1e-6) {
        return Some([0, w, 0, h]);
    }
    // The corners on the normalised plane: the box's image lies in their
    // hull (a pinhole maps the box's segments to segments).
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in corners {
        let (x, y) = (p.x / p.z, p.y / p.z);
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let to_px = |x: f64, y: f64| (k.fx * x + k.cx, k.fy * y + k.cy);
    let (mut u0, mut u1, mut v0, mut v1);
    if lens.is_none() {
        ((u0, v0), (u1, v1)) = (to_px(x0, y0), to_px(x1, y1));
        (u0, u1, v0, v1) = (u0 - 1.0, u1 + 1.0, v0 - 1.0, v1 + 1.0);
    } else {
        // Far outside the frame the radial polynomial may fold back: there,
        // anywhere.
        let frame = [(0.0, 0.0), (k.width, 0.0), (0.0, k.height), (k.width, k.height)]
            .iter()
            .map(|(u, v)| ((u - k.cx) / k.fx).hypot((v - k.cy) / k.fy))
            .fold(0.0, f64::max);
        if x0.abs().max(x1.abs()).hypot(y0.abs().max(y1.abs())) > 1.5 * frame {
            return Some([0, w, 0, h]);
        }
        (u0, u1, v0, v1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        const N: usize = 8;
        for i in 0..=N {
            let a = i as f64 / N as f64;
            let (x, y) = (x0 + a * (x1 - x0), y0 + a * (y1 - y0));
            for (px, py) in [(x, y0), (x, y1), (x0, y), (x1, y)] {
                let r2 = px * px + py * py;
                let f = 1.0 + r2 * (lens.k1 + lens.k2 * r2);
                let (u, v) = to_px(f * px, f * py);
                (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
            }
        }
        let (gu, gv) = (2.0 + 0.05 * (u1 - u0), 2.0 + 0.05 * (v1 - v0));
        (u0, u1, v0, v1) = (u0 - gu, u1 + gu, v0 - gv, v1 + gv);
    }
    if !(u0.is_finite() && u1.is_finite() && v0.is_finite() && v1.is_finite()) {
        return Some([0, w, 0, h]);
    }
    let clip = |x: f64, hi: i64| (x.clamp(-1.0, hi as f64 + 1.0)) as i64;
    let b = [
        clip(u0.floor(), w).max(0),
        (clip(u1.ceil(), w) + 1).min(w),
        clip(v0.floor(), h).max(0),
        (clip(v1.ceil(), h) + 1).min(h),
    ];
    (b[0] < b[1] && b[2] < b[3]).then_some(b)
}

/// The unit ray through frame pixel `(u, v)`'s centre, camera frame.
#[inline]
pub(crate) fn pixel_ray(k: &Intrinsics, lens: &Distortion, u: f64, v: f64) -> Vector3<f64> {
    let (x, y) = undistort(lens, (u - k.cx) / k.fx, (v - k.cy) / k.fy);
    Vector3::new(x, y, 1.0).normalize()
}

/// The buffers of [`draw`], kept by the world (no allocation once they are
/// as large as its windows).
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    /// Each pixel's nearest hit, m (infinite where none).
    pub depth: Vec<f32>,
    /// The seen occluders whose bound reaches the window.
    reaching: Vec<usize>,
}

/// Draws the occluders `seen` that reach `window` over it (module doc):
/// `scratch.depth` (resized to the window) gets each pixel's nearest hit,
/// infinite where none. `shape(source)` gives a seen occluder's geometry
/// (`None`: gone since, not drawn); each pixel's noise is the frame's.
/// Returns whether any pixel was drawn.
#[allow(clippy::too_many_arguments)]
pub(crate) fn draw<'s>(
    window: &mut Patch,
    seen: &[Seen],
    shape: impl Fn(Source) -> Option<&'s ConvexShape>,
    k: &Intrinsics,
    lens: &Distortion,
    model: &SensorModel,
    scratch: &mut Scratch,
    noise: &FrameNoise,
) -> bool {
    let (x0, y0) = (window.x0, window.y0);
    let (x1, y1) = (x0 + window.width as i64, y0 + window.height as i64);
    let overlap = |b: &[i64; 4]| [b[0].max(x0), b[1].min(x1), b[2].max(y0), b[3].min(y1)];
    let Scratch { depth, reaching } = scratch;
    reaching.clear();
    // The rows and columns any reaching occluder may cover.
    let mut span = [i64::MAX, i64::MIN, i64::MAX, i64::MIN];
    for (i, s) in seen.iter().enumerate() {
        let o = overlap(&s.bound);
        if o[0] < o[1] && o[2] < o[3] {
            reaching.push(i);
            span = [span[0].min(o[0]), span[1].max(o[1]), span[2].min(o[2]), span[3].max(o[3])];
        }
    }
    if reaching.is_empty() {
        return false;
    }
    depth.clear();
    depth.resize(window.pixels.len(), f32::INFINITY);
    let grain = Grain::new(model);
    let mut drawn = false;
    for v in span[2]..span[3] {
        for u in span[0]..span[1] {
            let mut nearest: Option<(f64, Vector3<f64>)> = None;
            let mut ray = None;
            for s in reaching.iter().map(|&i| &seen[i]) {
                let b = &s.bound;
                if !(u >= b[0] && u < b[1] && v >= b[2] && v < b[3]) {
                    continue;
                }
                let Some(geometry) = shape(s.source) else { continue };
                let d = *ray.get_or_insert_with(|| pixel_ray(k, lens, u as f64, v as f64));
                let max = nearest.map_or(f64::MAX, |(t, _)| t);
                // In the shape's frame; its box first (most rays in the
                // bound miss the shape), but for shapes as cheap to cast.
                let (o, d_shape) = (s.centre_shape, s.shape_R_cam * d);
                let cheap = matches!(geometry, ConvexShape::Ball(_) | ConvexShape::Cuboid(_));
                if !cheap && s.local.entry(&o, &d_shape, max).is_none() {
                    continue;
                }
                if let Some((t, n)) = geometry.first_local_hit(&o, &d_shape, max) {
                    if nearest.is_none_or(|(near, _)| t < near) {
                        nearest = Some((t, s.cam_T_shape.rotation * n));
                    }
                }
            }
            let (Some((t, n)), Some(d)) = (nearest, ray) else { continue };
            let e = model.occluder * (AMBIENT + (1.0 - AMBIENT) * n.dot(&d).abs());
            let i = (v - y0) as usize * window.width + (u - x0) as usize;
            window.pixels[i] = grain.level(e, noise.bits(u, v));
            depth[i] = t as f32;
            drawn = true;
        }
    }
    drawn
}

/// Whether frame pixel `(u, v)` of an item on the plane `n . p = offset`
/// (camera frame) is seen past the occluders drawn by [`draw`] (their hits
/// in `depth`, by window index `i`): where none was hit, or where the ray
/// meets the plane nearer than the occluder's hit plus `clearance`.
pub(crate) fn in_front<'a>(
    depth: &'a [f32],
    (n, offset): (Vector3<f64>, f64),
    clearance: f64,
    k: &'a Intrinsics,
    lens: &'a Distortion,
) -> impl Fn(i64, i64, usize) -> bool + 'a {
    move |u, v, i| {
        let hit = depth[i];
        if !hit.is_finite() {
            return true;
        }
        let d = pixel_ray(k, lens, u as f64, v as f64);
        let along = n.dot(&d);
        // Seen edge on, or the plane behind the camera along this ray: the
        // item's pixel is the occluder's.
        let t = if along.abs() > 1e-12 { offset / along } else { f64::INFINITY };
        t > 0.0 && t < hit as f64 + clearance
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::to_level;
    use crate::{Body, FreeGripper, Imaging, Printed, Sensor, World};
    use rand::SeedableRng;
    use vgrasp_core::camera::{Camera, PixelNoise};
    use vgrasp_core::collision::{Obstacle, ObstacleShape};
    use vgrasp_core::markers::Markers;
    use vgrasp_core::signals::Imager;

    fn k() -> Intrinsics {
        Intrinsics::new(600.0, 600.0, 160.0, 120.0, 320.0, 240.0).unwrap()
    }

    /// A camera at the origin looking down z, four 6 mm dots on a gripper
    /// 0.5 m away (marker 0 on the optical axis), and `obstacles`; the
    /// whole frame as the world draws it, without noise or blur.
    fn frame(obstacles: Vec<Obstacle>, lens: Distortion) -> Patch {
        let mut sensor = Sensor::new(Camera::new(k()), PixelNoise::none());
        sensor.distortion = lens;
        let markers = Markers::new(vec![
            Point3::origin(),
            Point3::new(0.04, 0.0, 0.0),
            Point3::new(0.0, 0.04, 0.0),
            Point3::new(-0.03, -0.03, 0.0),
        ])
        .unwrap();
        let grip = FreeGripper::new(Isometry3::translation(0.0, 0.0, 0.5));
        let imaging = Imaging { printed: Printed::Dots(vec![0.006; 4]), model: SensorModel::ideal(), facing: None };
        let mut world =
            World::new(vec![sensor], Body::Free(grip), markers, obstacles).unwrap().with_imaging(imaging).unwrap();
        world.begin(0.1);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        world.expose(&mut rng).unwrap();
        let mut window = Patch { x0: 0, y0: 0, width: 320, height: 240, pixels: Vec::new() };
        world.read(0, &mut window, &mut rng).unwrap();
        window
    }

    /// The ray `t d` (`d` unit) and the ball `|p - c| = r`: the first hit's
    /// distance and the discriminant (negative: a miss).
    fn ball_hit(d: &Vector3<f64>, c: &Vector3<f64>, r: f64) -> (f64, f64) {
        let b = d.dot(c);
        let disc = b * b - c.norm_squared() + r * r;
        (b - disc.max(0.0).sqrt(), disc)
    }

    #[test]
    fn a_ball_is_drawn_exactly_where_its_cone_is_and_hides_what_it_covers() {
        // A 2 cm ball 0.3 m out, over the edge of marker 0's dot (on the
        // axis, 0.5 m): every pixel whose ray meets the ball (by the
        // quadratic, away from its rim) is the ball's headlight shade; every
        // other pixel is what the frame without the ball shows, so the part
        // of the dot the ball leaves is drawn and the rest is not.
        let model = SensorModel::ideal();
        let c = Vector3::new(0.012, 0.0, 0.3);
        let r = 0.01;
        let ball = Obstacle::new("ball", Isometry3::translation(c.x, c.y, c.z), ObstacleShape::Sphere { radius: r });
        for lens in [Distortion::default(), Distortion::new(-0.25, 0.05).unwrap()] {
            let clear = frame(vec![], lens);
            let seen = frame(vec![ball.clone()], lens);
            let (mut on_ball, mut off, mut dot_left, mut dot_hidden) = (0, 0, 0, 0);
            for v in 0..240 {
                for u in 0..320 {
                    let i = v * 320 + u;
                    let d = pixel_ray(&k(), &lens, u as f64, v as f64);
                    let (t, disc) = ball_hit(&d, &c, r);
                    // Within a hundredth of a pixel's worth of the rim: either.
                    let rim = 1e-2 * r * c.norm() / 600.0;
                    if disc > rim {
                        let n = (d * t - c) / r;
                        let shade = to_level(model.occluder * (AMBIENT + (1.0 - AMBIENT) * n.dot(&d).abs()));
                        assert_eq!(seen.pixels[i], shade, "({u}, {v}) on the ball");
                        on_ball += 1;
                        dot_hidden += usize::from(clear.pixels[i] > 100);
                    } else if disc < -rim {
                        assert_eq!(seen.pixels[i], clear.pixels[i], "({u}, {v}) off the ball");
                        off += 1;
                        dot_left += usize::from(clear.pixels[i] > 100);
                    }
                }
            }
            // The ball's image (about 41 px across) is there, and it cuts
            // marker 0's dot (7 px across) in two.
            assert!(on_ball > 1000 && off > 60_000, "{on_ball} on, {off} off");
            assert!(dot_left > 5 && dot_hidden > 5, "dot: {dot_left} pixels left, {dot_hidden} hidden");
        }
    }

    #[test]
    fn an_occluder_behind_a_dot_leaves_it_whole_and_a_box_edge_cuts_it_straight() {
        // A wall 2 cm behind the gripper's plane, its face square to the
        // optical axis: the dots lie in front and are drawn over it as
        // without it, wherever brighter than its shade. Then a box in front,
        // its left side on marker 1's column: the dot's pixels left of it
        // are kept, right of it are the box's face.
        let model = SensorModel::ideal();
        let face = |u: usize, v: usize| {
            let d = pixel_ray(&k(), &Distortion::default(), u as f64, v as f64);
            to_level(model.occluder * (AMBIENT + (1.0 - AMBIENT) * d.z))
        };
        let wall = Obstacle::new(
            "wall",
            Isometry3::translation(0.0, 0.0, 0.53),
            ObstacleShape::Box { size: Vector3::new(1.0, 1.0, 0.02) },
        );
        let clear = frame(vec![], Distortion::default());
        let seen = frame(vec![wall], Distortion::default());
        for (i, (a, b)) in clear.pixels.iter().zip(&seen.pixels).enumerate() {
            assert_eq!(*b, (*a).max(face(i % 320, i / 320)), "pixel {i}");
        }
        assert!(clear.pixels.iter().filter(|p| **p > 100).count() > 100);
        // Marker 1 images at u = 160 + 600 0.04 / 0.5 = 208. The box's left
        // side, x = 0.024 for z in [0.295, 0.305], takes the rays of u in
        // [207.2, 208.8]; its front face those right of them.
        let post = Obstacle::new(
            "post",
            Isometry3::translation(0.024 + 0.05, 0.0, 0.3),
            ObstacleShape::Box { size: Vector3::new(0.1, 0.2, 0.01) },
        );
        let cut = frame(vec![post], Distortion::default());
        let (mut kept, mut covered) = (0, 0);
        for v in 110..130 {
            for u in 195..222 {
                let i = v * 320 + u;
                if u < 208 {
                    assert_eq!(cut.pixels[i], clear.pixels[i], "({u}, {v}) left of the side");
                    kept += usize::from(clear.pixels[i] > 100);
                } else if u > 208 {
                    assert_eq!(cut.pixels[i], face(u, v), "({u}, {v}) on the face");
                    covered += usize::from(clear.pixels[i] > 100);
                }
            }
        }
        assert!(kept > 5 && covered > 5, "{kept} kept, {covered} covered");
    }
}
