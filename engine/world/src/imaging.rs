//! Images in the loop: the world's cameras as an [`Imager`], the gripper's
//! markers as printed dots, or as the corners of printed AprilTags.
//!
//! ```text
//! expose, per camera and marker j (with the points' visibility):
//!     behind the camera, or turned away -> no dot in this image
//!     else Dot { cam_T_dot: p_cam, normal cam_R_grip n_j; radius r_j }
//!     and each obstacle and arm link that may reach the frame (occluders)
//! read(window):
//!     background levels with the sensor's noise over the window
//!     the occluders reaching it, flat-shaded (occluders: one ray a pixel)
//!     each dot whose image reaches the window: its expected levels
//!     rendered once per exposure (render::shade_dot: true intrinsics,
//!     lens, blur), laid over it with the sensor's noise drawn there, where
//!     no occluder stands in front (the brighter pixel of the two, for
//!     bright dots: a neighbouring dot's stays); a tag rendered once per
//!     exposure with its noise (render_tag), laid over it alike
//! ```
//!
//! A tag (markers 4t .. 4t + 3 its corners) is printed where its true
//! corners are (its frame fitted to them, `tag::tag_frame`) and seen from
//! its front only; a corner behind the camera hides the whole tag.
//!
//! A dot is printed on the gripper facing camera 0 as the first run begins
//! (`n_j`, fixed in the gripper frame from then on: [`Imaging::facing`]
//! carries it to later runs): what a person placing the markers for that
//! camera would do. An occluder hides what it covers
//! in the image, pixel by pixel: a link cutting a dot leaves the rest of
//! it to be seen (the points' visibility, a line of sight to the dot's
//! centre, calls it hidden or not as a whole).

use crate::occluders::{self, Seen, Source};
use crate::render::{self, Background, Dot, FrameNoise, Grain, RenderError, SensorModel, Shade, ShadeScratch};
use crate::tag::{self as tags, Family, Tag, TagSpec};
use crate::{Body, World, WorldError, SIGHT_CLEARANCE};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vgrasp_core::collision::ConvexShape;
use vgrasp_core::image::{Frame, Patch};
use vgrasp_core::signals::{Imager, Visibility};

/// What is printed on the gripper, and the cameras' sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Imaging {
    /// The markers as dots or as tags' corners.
    pub printed: Printed,
    /// Grey levels, blur and noise (every camera alike).
    pub model: SensorModel,
    /// Dots: each one's normal in the gripper frame as printed (`None`:
    /// printed facing camera 0 from where the gripper is as the run
    /// begins; [`World::dot_facing`] then says how).
    pub facing: Option<Vec<Vector3<f64>>>,
}

/// The physical markers.
#[derive(Debug, Clone, PartialEq)]
pub enum Printed {
    /// One dot per marker: its radius, m, in the markers' order.
    Dots(Vec<f64>),
    /// AprilTags of family 36h11: tag `t`'s corners are markers `4t .. 4t + 3`.
    Tags(Vec<TagSpec>),
}

/// One printed thing in one exposure: a dot, or a tag.
#[derive(Debug, Clone, Copy)]
enum Item {
    Dot(Dot),
    Tag(Tag),
}

impl Item {
    /// The plane it is printed on, `n . p = offset` in the camera frame.
    fn plane(&self) -> (Vector3<f64>, f64) {
        let cam_T = match self {
            Item::Dot(d) => &d.cam_T_dot,
            Item::Tag(t) => &t.cam_T_tag,
        };
        let n = cam_T.rotation * Vector3::z();
        (n, n.dot(&cam_T.translation.vector))
    }
}

/// The world's imaging state: the settings, the background's noise, the
/// dots' normals for the run, and one exposure per history slot and camera.
#[derive(Debug, Clone)]
pub(crate) struct State {
    settings: Imaging,
    background: Background,
    /// The noise drawn on what is laid over the background.
    grain: Grain,
    /// The dots' rendering buffers.
    shading: ShadeScratch,
    /// The tags' shading buffers.
    tag_shading: tags::TagScratch,
    /// The tag family's codes (tags only).
    family: Option<Family>,
    /// `n_j` in the gripper frame, once printed.
    grip_n_dot: Vec<Vector3<f64>>,
    printed: bool,
    /// `exposures[slot][camera]`, as the points' history.
    exposures: Vec<Vec<Exposure>>,
    /// The obstacles' shapes, in the world's order (refreshed each
    /// exposure: a carried one may have been added; `None` for one with a
    /// bad dimension, which the lines of sight refuse).
    obstacle_shapes: Vec<Option<ConvexShape>>,
    /// The occluders' nearest hit per pixel of the window being read.
    occlusion: occluders::Scratch,
}

/// One camera's image in one slot: its dots or tags, each rendered when
/// first read.
#[derive(Debug, Clone, Default)]
struct Exposure {
    items: Vec<Option<Item>>,
    /// The noise of this exposure's frame.
    noise: FrameNoise,
    /// Whether the item's shade was rendered this exposure.
    rendered: Vec<bool>,
    /// Each item's expected levels (buffers kept from one exposure to the
    /// next).
    shades: Vec<Shade>,
    /// Each item's levels with the frame's noise, drawn once it is
    /// rendered (the noise is the frame's: the same in every window).
    levels: Vec<Vec<u8>>,
    /// Each item's image bound: centre and a radius that covers it, px.
    reach: Vec<(f64, f64, f64)>,
    /// The obstacles and arm links that may reach the frame.
    occluders: Vec<Seen>,
}

impl State {
    pub(crate) fn new(settings: Imaging, markers: usize, slots: usize, cameras: usize) -> Result<Self, WorldError> {
        settings.model.validate().map_err(WorldError::Render)?;
        let family = match &settings.printed {
            Printed::Dots(radii) => {
                if radii.len() != markers {
                    return Err(WorldError::Start(format!(
                        "{} dot radii for {markers} markers: give one per marker",
                        radii.len()
                    )));
                }
                if let Some(r) = radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
                    return Err(WorldError::Render(RenderError::Invalid {
                        what: "dot radius",
                        value: *r,
                        why: "finite and > 0",
                    }));
                }
                None
            }
            Printed::Tags(t) => {
                if 4 * t.len() != markers {
                    return Err(WorldError::Start(format!(
                        "{} tags for {markers} markers: a tag's 4 corners are 4 markers",
                        t.len()
                    )));
                }
                if let Some(bad) = t.iter().find(|t| !(t.size.is_finite() && t.size > 0.0)) {
                    return Err(WorldError::Render(RenderError::Invalid {
                        what: "tag size",
                        value: bad.size,
                        why: "finite and > 0",
                    }));
                }
                Some(Family::tag36h11())
            }
        };
        let background = Background::new(&settings.model);
        let grip_n_dot = match &settings.facing {
            None => vec![Vector3::z(); markers],
            Some(n) if n.len() != markers => {
                return Err(WorldError::Start(format!("{} dot normals for {markers} markers", n.len())))
            }
            // Unit vectors as given (a later run prints bit for bit the dots
            // an earlier one did).
            Some(n) => match n
                .iter()
                .map(|v| match v.norm() {
                    norm if !norm.is_finite() => None,
                    norm if (norm - 1.0).abs() < 1e-12 => Some(*v),
                    _ => v.try_normalize(1e-12),
                })
                .collect::<Option<Vec<_>>>()
            {
                Some(unit) => unit,
                None => return Err(WorldError::Start("a dot normal is zero or not finite".into())),
            },
        };
        Ok(State {
            printed: settings.facing.is_some(),
            grain: Grain::new(&settings.model),
            shading: ShadeScratch::default(),
            tag_shading: tags::TagScratch::default(),
            settings,
            background,
            family,
            grip_n_dot,
            exposures: vec![vec![Exposure::default(); cameras]; slots],
            obstacle_shapes: Vec::new(),
            occlusion: occluders::Scratch::default(),
        })
    }
}

impl World {
    /// The markers as printed dots or tags seen through `imaging`'s sensor:
    /// the world then also implements [`Imager`]. Errors for a radius per
    /// marker missing, a non-positive radius or tag size, a tag count that
    /// is not a quarter of the markers, or a bad sensor model.
    pub fn with_imaging(mut self, imaging: Imaging) -> Result<Self, WorldError> {
        let slots = self.history.len();
        self.imaging = Some(State::new(imaging, self.markers.len(), slots, self.sensors.len())?);
        Ok(self)
    }

    /// The dots' settings, when the world renders images.
    pub fn imaging(&self) -> Option<&Imaging> {
        self.imaging.as_ref().map(|s| &s.settings)
    }

    /// The dots' normals in the gripper frame, as printed (dots only, once
    /// a run has begun or they were given): what [`Imaging::facing`] takes
    /// to print the same dots in a later run's world.
    pub fn dot_facing(&self) -> Option<&[Vector3<f64>]> {
        let state = self.imaging.as_ref()?;
        (state.printed && matches!(state.settings.printed, Printed::Dots(_))).then_some(state.grip_n_dot.as_slice())
    }

    /// At the first run's start, unless given: each dot faces camera 0
    /// from where it is now.
    pub(crate) fn face_dots(&mut self) {
        let world_T_grip = self.world_T_grip();
        let (Some(state), Some(sensor)) = (self.imaging.as_mut(), self.sensors.first()) else { return };
        if state.printed {
            return;
        }
        state.printed = true;
        let eye = sensor.camera.world_T_cam.translation.vector;
        for (n, m) in state.grip_n_dot.iter_mut().zip(self.markers.points()) {
            let to_camera = eye - (world_T_grip * m).coords;
            *n = world_T_grip.rotation.inverse() * to_camera.normalize();
        }
    }

    /// Slot `slot`'s exposure of camera `c`, from the points just rendered
    /// there (their visibility says which dots or tags can be seen); its
    /// noise key drawn from `rng`.
    pub(crate) fn expose_dots<R: Rng + ?Sized>(
        &mut self,
        slot: usize,
        c: usize,
        world_T_grip: &Isometry3<f64>,
        rng: &mut R,
    ) {
        let Some(state) = self.imaging.as_mut() else { return };
        let noise = FrameNoise::draw(rng);
        let sensor = &self.sensors[c];
        let cam_T_world = sensor.camera.world_T_cam.inverse();
        let cam_T_grip = cam_T_world * world_T_grip;
        let k = &sensor.camera.intrinsics;
        // Hidden markers are drawn too: what hides them is drawn over them.
        let seen = &self.history[slot][c].visibility;
        let in_view = |j: usize| !matches!(seen[j], Visibility::BehindCamera);
        let exposure = &mut state.exposures[slot][c];
        exposure.occluders.clear();
        state.obstacle_shapes.clear();
        for (i, o) in self.obstacles.iter().enumerate() {
            let convex = o.convex().ok();
            if let Some((shape, world_T_shape)) = &convex {
                let cam_T_shape = cam_T_world * world_T_shape;
                exposure.occluders.extend(Seen::new(Source::Obstacle(i), shape, cam_T_shape, k, &sensor.distortion));
            }
            state.obstacle_shapes.push(convex.map(|(shape, _)| shape));
        }
        if let Body::Arm(arm) = &self.body {
            if let Some((model, world_T_shapes, hand)) = arm.sight_model() {
                for (s, (ls, world_T_shape)) in model.shapes().iter().zip(world_T_shapes).enumerate() {
                    if ls.chain_link >= hand {
                        continue;
                    }
                    let cam_T_shape = cam_T_world * world_T_shape;
                    exposure.occluders.extend(Seen::new(
                        Source::Link(s),
                        &ls.shape,
                        cam_T_shape,
                        k,
                        &sensor.distortion,
                    ));
                }
            }
        }
        exposure.noise = noise;
        exposure.items.clear();
        exposure.rendered.clear();
        exposure.reach.clear();
        let project = |p: &Vector3<f64>| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
        let margin = 3.0 * state.settings.model.blur_sigma_px + 4.0;
        match &state.settings.printed {
            Printed::Dots(radii) => {
                for (j, m) in self.markers.points().iter().enumerate() {
                    let p_cam = cam_T_grip * m;
                    let normal = cam_T_grip.rotation * state.grip_n_dot[j];
                    let radius = radii[j];
                    // Printed on a surface: seen from its front only.
                    let facing = normal.dot(&-p_cam.coords) > 0.0;
                    let dot = (in_view(j) && facing).then(|| Dot {
                        cam_T_dot: Isometry3::from_parts(
                            Translation3::from(p_cam.coords),
                            UnitQuaternion::rotation_between(&Vector3::z(), &normal).unwrap_or_else(|| {
                                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                            }),
                        ),
                        radius,
                    });
                    // A disc's image lies within f r / (z - r) of its centre's
                    // (and the lens moves it little at these sizes: doubled).
                    let reach = match dot {
                        Some(_) if p_cam.z > radius => {
                            let (u, v) = project(&p_cam.coords);
                            let r_px = k.fx.max(k.fy) * radius / (p_cam.z - radius);
                            (u, v, 2.0 * r_px + margin)
                        }
                        _ => (f64::NAN, f64::NAN, 0.0),
                    };
                    exposure.items.push(dot.map(Item::Dot));
                    exposure.reach.push(reach);
                }
            }
            Printed::Tags(specs) => {
                for (t, (spec, corners)) in specs.iter().zip(self.markers.points().chunks(4)).enumerate() {
                    let p_cam = [0, 1, 2, 3].map(|i| cam_T_grip * corners[i]);
                    let shown = (0..4).all(|i| in_view(4 * t + i));
                    let tag = tags::tag_frame(&p_cam)
                        .map(|cam_T_tag| Tag { cam_T_tag, size: spec.size, id: spec.id })
                        .filter(|tag| {
                            let n = tag.cam_T_tag.rotation * Vector3::z();
                            shown && n.dot(&tag.cam_T_tag.translation.vector) > 0.0
                        });
                    // The quiet zone's image: within 1.5 x the corners'
                    // farthest from their mean (the lens doubled, as for dots).
                    let reach = match tag {
                        Some(_) if p_cam.iter().all(|p| p.z > 0.0) => {
                            let px = p_cam.map(|p| project(&p.coords));
                            let (u, v) =
                                (px.iter().map(|p| p.0).sum::<f64>() / 4.0, px.iter().map(|p| p.1).sum::<f64>() / 4.0);
                            let r = px.iter().map(|p| (p.0 - u).hypot(p.1 - v)).fold(0.0, f64::max);
                            (u, v, 2.0 * 1.25 * r + margin)
                        }
                        _ => (f64::NAN, f64::NAN, 0.0),
                    };
                    exposure.items.push(tag.map(Item::Tag));
                    exposure.reach.push(reach);
                }
            }
        }
        let n = exposure.items.len();
        exposure.rendered.resize(n, false);
        exposure.shades.resize_with(n, Shade::default);
        exposure.levels.resize_with(n, Vec::new);
    }
}

impl World {
    /// Camera `c`'s whole frame of its delivered exposure: the image the
    /// tracker read its windows from this cycle, pixel for pixel (the noise
    /// is the exposure's, whichever window reads a pixel).
    pub fn view(&mut self, c: usize) -> Result<Frame, WorldError> {
        let (width, height) = Imager::size(self, c);
        let mut window = Patch { x0: 0, y0: 0, width, height, pixels: Vec::new() };
        self.read_window(c, &mut window)?;
        Ok(Frame { width, height, pixels: window.pixels })
    }

    /// Camera `c`'s delivered exposure over `window` (module doc).
    fn read_window(&mut self, c: usize, window: &mut Patch) -> Result<(), WorldError> {
        let slot = self.delivered_slot(c);
        let sensor = self.sensors[c];
        let Some(state) = self.imaging.as_mut() else {
            return Err(WorldError::Start("this world renders no images (no dots or tags were given)".into()));
        };
        let exposure = &mut state.exposures[slot][c];
        let noise = exposure.noise;
        state.background.fill_keyed(window, &noise);
        let (k, lens, model) = (&sensor.camera.intrinsics, &sensor.distortion, &state.settings.model);
        let links = match &self.body {
            Body::Arm(arm) => arm.sight_model().map(|(model, _, _)| model.shapes()),
            Body::Free(_) => None,
        };
        let obstacle_shapes = &state.obstacle_shapes;
        let shape = |source: Source| match source {
            Source::Obstacle(i) => obstacle_shapes.get(i).and_then(Option::as_ref),
            Source::Link(s) => links.and_then(|l| l.get(s)).map(|ls| &ls.shape),
        };
        let occluded =
            occluders::draw(window, &exposure.occluders, shape, k, lens, model, &mut state.occlusion, &noise);
        let bright = model.foreground > model.background;
        let (x0, y0) = (window.x0 as f64, window.y0 as f64);
        let (x1, y1) = (x0 + window.width as f64, y0 + window.height as f64);
        for j in 0..exposure.items.len() {
            let Some(item) = exposure.items[j] else { continue };
            let (u, v, reach) = exposure.reach[j];
            if !(u + reach >= x0 && u - reach <= x1 && v + reach >= y0 && v - reach <= y1) {
                continue;
            }
            if !exposure.rendered[j] {
                let shade = &mut exposure.shades[j];
                let rendered = match (&item, &state.family) {
                    (Item::Dot(dot), _) => render::shade_dot_into(dot, k, lens, model, shade, &mut state.shading),
                    (Item::Tag(tag), Some(family)) => {
                        tags::shade_tag_into(tag, family, k, lens, model, shade, &mut state.tag_shading)
                    }
                    (Item::Tag(_), None) => continue,
                };
                match rendered {
                    Ok(()) => {
                        exposure.shades[j].draw_noise(&state.grain, &noise, &mut exposure.levels[j]);
                        exposure.rendered[j] = true;
                    }
                    // It reaches behind the camera: not in the image.
                    Err(RenderError::Camera(_)) => {
                        exposure.items[j] = None;
                        continue;
                    }
                    Err(e) => return Err(WorldError::Render(e)),
                }
            }
            let depth = &state.occlusion.depth;
            let seen = occluders::in_front(depth, item.plane(), SIGHT_CLEARANCE, k, lens);
            let visible = |u: i64, v: i64, i: usize| !occluded || seen(u, v, i);
            exposure.shades[j].lay_levels(&exposure.levels[j], window, bright, visible);
        }
        Ok(())
    }
}

impl Imager for World {
    type Error = WorldError;

    fn cameras(&self) -> usize {
        self.sensors.len()
    }

    fn size(&self, c: usize) -> (usize, usize) {
        let k = &self.sensors[c].camera.intrinsics;
        (k.width as usize, k.height as usize)
    }

    fn expose<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), WorldError> {
        if self.imaging.is_none() {
            return Err(WorldError::Start("this world renders no images (no dots or tags were given)".into()));
        }
        self.observe(rng)
    }

    fn taken_s(&self, c: usize) -> f64 {
        self.delivered(c).t_s
    }

    /// The window of the delivered exposure ([`World::view`] holds the
    /// same pixels): its noise is the exposure's, so `rng` is not drawn.
    fn read<R: Rng + ?Sized>(&mut self, c: usize, window: &mut Patch, _rng: &mut R) -> Result<(), WorldError> {
        self.read_window(c, window)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FreeGripper, Sensor};
    use rand::SeedableRng;
    use vgrasp_core::camera::{Camera, Intrinsics, PixelNoise};
    use vgrasp_core::collision::{Obstacle, ObstacleShape};
    use vgrasp_core::markers::Markers;

    /// Every window of one exposure holds the pixels of the one frame
    /// ([`World::view`]), whatever its offset (off the frame's edge too), in
    /// whatever order windows are read, dots, an occluder and the noise
    /// alike; the next exposure's noise is another.
    #[test]
    fn every_window_is_a_part_of_the_one_frame() {
        let k = Intrinsics::new(600.0, 600.0, 160.0, 120.0, 320.0, 240.0).unwrap();
        let sensor = Sensor::new(Camera::new(k), PixelNoise::none());
        let markers = Markers::new(vec![
            nalgebra::Point3::origin(),
            nalgebra::Point3::new(0.04, 0.0, 0.0),
            nalgebra::Point3::new(0.0, 0.04, 0.0),
            nalgebra::Point3::new(-0.03, -0.03, 0.0),
        ])
        .unwrap();
        let ball =
            Obstacle::new("ball", Isometry3::translation(0.02, 0.0, 0.4), ObstacleShape::Sphere { radius: 0.01 });
        let grip = FreeGripper::new(Isometry3::translation(0.0, 0.0, 0.5));
        let imaging = Imaging { printed: Printed::Dots(vec![0.006; 4]), model: SensorModel::default(), facing: None };
        let mut world =
            World::new(vec![sensor], Body::Free(grip), markers, vec![ball]).unwrap().with_imaging(imaging).unwrap();
        world.begin(0.1);
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        world.expose(&mut rng).unwrap();
        let windows = [(150, 110, 31, 27), (-7, -5, 20, 16), (170, 100, 40, 41), (300, 225, 30, 30), (161, 121, 9, 9)];
        let read = |world: &mut World, (x0, y0, w, h): (i64, i64, usize, usize)| {
            let mut window = Patch { x0, y0, width: w, height: h, pixels: Vec::new() };
            world.read(0, &mut window, &mut rand::rngs::StdRng::seed_from_u64(99)).unwrap();
            window
        };
        let first: Vec<Patch> = windows.iter().map(|&w| read(&mut world, w)).collect();
        let frame = world.view(0).unwrap();
        let again: Vec<Patch> = windows.iter().rev().map(|&w| read(&mut world, w)).collect();
        for (window, other) in first.iter().zip(again.iter().rev()) {
            assert_eq!(window, other, "read again, in another order");
            let outside = Frame { width: 320, height: 240, pixels: frame.pixels.clone() };
            for r in 0..window.height {
                for c in 0..window.width {
                    let (u, v) = (window.x0 + c as i64, window.y0 + r as i64);
                    if (0..320).contains(&u) && (0..240).contains(&v) {
                        let at = outside.pixels[v as usize * 320 + u as usize];
                        assert_eq!(window.pixels[r * window.width + c], at, "pixel ({u}, {v})");
                    }
                }
            }
        }
        // Something is drawn: the dot on the axis, the ball beside it.
        assert!(frame.pixels[120 * 320 + 160] > 150 && frame.pixels[120 * 320 + 190] < 100);
        world.begin(0.1);
        world.expose(&mut rng).unwrap();
        assert_ne!(world.view(0).unwrap(), frame, "a new exposure, new noise");
    }
}
