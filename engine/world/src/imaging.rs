//! Images in the loop: the world's cameras as an [`Imager`], the gripper's
//! markers as printed dots, or as the corners of printed AprilTags.
//!
//! ```text
//! expose, per camera and marker j (with the points' visibility):
//!     behind the camera, hidden (its line of sight blocked), or turned away
//!         -> no dot in this image
//!     else Dot { cam_T_dot: p_cam, normal cam_R_grip n_j; radius r_j }
//! read(window):
//!     background levels with the sensor's noise over the window
//!     each dot whose image reaches the window: rendered once per exposure
//!     (render::render_dot: true intrinsics, lens, blur, noise), laid over
//!     it (the brighter pixel of the two, for bright dots: one dot's margin
//!     does not cover its neighbour)
//! ```
//!
//! A tag (markers 4t .. 4t + 3 its corners) is printed where its true
//! corners are (its frame fitted to them, `tag::tag_frame`) and seen from
//! its front only; a corner hidden or behind the camera hides the whole
//! tag, as a hidden dot centre hides its dot.
//!
//! A dot is printed on the gripper facing camera 0 as the run begins
//! (`n_j`, fixed in the gripper frame for the run): what a person placing
//! the markers for that camera would do. A line of sight blocked at the
//! dot's centre hides the whole dot, as the points' visibility does; a link
//! cutting a dot in part is not modelled.

use crate::render::{self, Background, Dot, RenderError, SensorModel};
use crate::tag::{self as tags, Family, Tag, TagSpec};
use crate::{World, WorldError};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vgrasp_core::image::Patch;
use vgrasp_core::signals::{Imager, Visibility};

/// What is printed on the gripper, and the cameras' sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Imaging {
    /// The markers as dots or as tags' corners.
    pub printed: Printed,
    /// Grey levels, blur and noise (every camera alike).
    pub model: SensorModel,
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

/// The world's imaging state: the settings, the background's noise, the
/// dots' normals for the run, and one exposure per history slot and camera.
#[derive(Debug, Clone)]
pub(crate) struct State {
    settings: Imaging,
    background: Background,
    /// The tag family's codes (tags only).
    family: Option<Family>,
    /// `n_j` in the gripper frame.
    grip_n_dot: Vec<Vector3<f64>>,
    /// `exposures[slot][camera]`, as the points' history.
    exposures: Vec<Vec<Exposure>>,
}

/// One camera's image in one slot: its dots or tags, each rendered when
/// first read.
#[derive(Debug, Clone, Default)]
struct Exposure {
    items: Vec<Option<Item>>,
    /// The item's patch once rendered this exposure.
    patches: Vec<Option<Patch>>,
    /// Each item's image bound: centre and a radius that covers it, px.
    reach: Vec<(f64, f64, f64)>,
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
        Ok(State {
            settings,
            background,
            family,
            grip_n_dot: vec![Vector3::z(); markers],
            exposures: vec![vec![Exposure::default(); cameras]; slots],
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

    /// At a run's start: each dot faces camera 0 from where it is now.
    pub(crate) fn face_dots(&mut self) {
        let world_T_grip = self.world_T_grip();
        let (Some(state), Some(sensor)) = (self.imaging.as_mut(), self.sensors.first()) else { return };
        let eye = sensor.camera.world_T_cam.translation.vector;
        for (n, m) in state.grip_n_dot.iter_mut().zip(self.markers.points()) {
            let to_camera = eye - (world_T_grip * m).coords;
            *n = world_T_grip.rotation.inverse() * to_camera.normalize();
        }
    }

    /// Slot `slot`'s exposure of camera `c`, from the points just rendered
    /// there (their visibility says which dots or tags can be seen).
    pub(crate) fn expose_dots(&mut self, slot: usize, c: usize, world_T_grip: &Isometry3<f64>) {
        let Some(state) = self.imaging.as_mut() else { return };
        let sensor = &self.sensors[c];
        let cam_T_grip = sensor.camera.world_T_cam.inverse() * world_T_grip;
        let k = &sensor.camera.intrinsics;
        let seen = &self.history[slot][c].visibility;
        let in_view = |j: usize| matches!(seen[j], Visibility::Visible | Visibility::OutsideImage);
        let exposure = &mut state.exposures[slot][c];
        exposure.items.clear();
        exposure.patches.clear();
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
        exposure.patches.resize(exposure.items.len(), None);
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

    fn read<R: Rng + ?Sized>(&mut self, c: usize, window: &mut Patch, rng: &mut R) -> Result<(), WorldError> {
        let slot = self.delivered_slot(c);
        let sensor = self.sensors[c];
        let Some(state) = self.imaging.as_mut() else {
            return Err(WorldError::Start("this world renders no images (no dots or tags were given)".into()));
        };
        window.pixels.resize(window.width * window.height, 0);
        state.background.fill(&mut window.pixels, rng);
        let (x0, y0) = (window.x0 as f64, window.y0 as f64);
        let (x1, y1) = (x0 + window.width as f64, y0 + window.height as f64);
        let exposure = &mut state.exposures[slot][c];
        for j in 0..exposure.items.len() {
            let Some(item) = exposure.items[j] else { continue };
            let (u, v, reach) = exposure.reach[j];
            if !(u + reach >= x0 && u - reach <= x1 && v + reach >= y0 && v - reach <= y1) {
                continue;
            }
            if exposure.patches[j].is_none() {
                let k = &sensor.camera.intrinsics;
                let (lens, model) = (&sensor.distortion, &state.settings.model);
                let rendered = match (&item, &state.family) {
                    (Item::Dot(dot), _) => render::render_dot(dot, k, lens, model, rng),
                    (Item::Tag(tag), Some(family)) => tags::render_tag(tag, family, k, lens, model, rng),
                    (Item::Tag(_), None) => continue,
                };
                match rendered {
                    Ok(patch) => exposure.patches[j] = Some(patch),
                    // It reaches behind the camera: not in the image.
                    Err(RenderError::Camera(_)) => {
                        exposure.items[j] = None;
                        continue;
                    }
                    Err(e) => return Err(WorldError::Render(e)),
                }
            }
            if let Some(patch) = &exposure.patches[j] {
                render::paste_patch(window, patch, state.settings.model.foreground > state.settings.model.background);
            }
        }
        Ok(())
    }
}
