//! Images in the loop: the world's cameras as an [`Imager`], the gripper's
//! markers as printed dots.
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
//! A dot is printed on the gripper facing camera 0 as the run begins
//! (`n_j`, fixed in the gripper frame for the run): what a person placing
//! the markers for that camera would do. A line of sight blocked at the
//! dot's centre hides the whole dot, as the points' visibility does; a link
//! cutting a dot in part is not modelled.

use crate::render::{self, Background, Dot, RenderError, SensorModel};
use crate::{World, WorldError};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vgrasp_core::image::Patch;
use vgrasp_core::signals::{Imager, Visibility};

/// The markers as printed dots and the cameras' sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Imaging {
    /// Each marker's dot radius, m, in the markers' order.
    pub radii: Vec<f64>,
    /// Grey levels, blur and noise (every camera alike).
    pub model: SensorModel,
}

/// The world's imaging state: the settings, the background's noise, the
/// dots' normals for the run, and one exposure per history slot and camera.
#[derive(Debug, Clone)]
pub(crate) struct State {
    settings: Imaging,
    background: Background,
    /// `n_j` in the gripper frame.
    grip_n_dot: Vec<Vector3<f64>>,
    /// `exposures[slot][camera]`, as the points' history.
    exposures: Vec<Vec<Exposure>>,
}

/// One camera's image in one slot: its dots, each rendered when first read.
#[derive(Debug, Clone, Default)]
struct Exposure {
    dots: Vec<Option<Dot>>,
    /// The dot's patch once rendered this exposure.
    patches: Vec<Option<Patch>>,
    /// Each dot's image bound: centre and a radius that covers it, px.
    reach: Vec<(f64, f64, f64)>,
}

impl State {
    pub(crate) fn new(settings: Imaging, markers: usize, slots: usize, cameras: usize) -> Result<Self, WorldError> {
        settings.model.validate().map_err(WorldError::Render)?;
        if settings.radii.len() != markers {
            return Err(WorldError::Start(format!(
                "{} dot radii for {markers} markers: give one per marker",
                settings.radii.len()
            )));
        }
        if let Some(r) = settings.radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
            return Err(WorldError::Render(RenderError::Invalid {
                what: "dot radius",
                value: *r,
                why: "finite and > 0",
            }));
        }
        let background = Background::new(&settings.model);
        Ok(State {
            settings,
            background,
            grip_n_dot: vec![Vector3::z(); markers],
            exposures: vec![vec![Exposure::default(); cameras]; slots],
        })
    }
}

impl World {
    /// The markers as printed dots seen through `imaging`'s sensor: the
    /// world then also implements [`Imager`]. Errors for a radius per
    /// marker missing, a non-positive radius or a bad sensor model.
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
    /// there (their visibility says which dots can be seen).
    pub(crate) fn expose_dots(&mut self, slot: usize, c: usize, world_T_grip: &Isometry3<f64>) {
        let Some(state) = self.imaging.as_mut() else { return };
        let sensor = &self.sensors[c];
        let cam_T_grip = sensor.camera.world_T_cam.inverse() * world_T_grip;
        let k = &sensor.camera.intrinsics;
        let seen = &self.history[slot][c].visibility;
        let exposure = &mut state.exposures[slot][c];
        let n = self.markers.len();
        exposure.dots.clear();
        exposure.patches.clear();
        exposure.reach.clear();
        exposure.patches.resize(n, None);
        for (j, m) in self.markers.points().iter().enumerate() {
            let p_cam = cam_T_grip * m;
            let normal = cam_T_grip.rotation * state.grip_n_dot[j];
            let radius = state.settings.radii[j];
            // Printed on a surface: seen from its front only.
            let facing = normal.dot(&-p_cam.coords) > 0.0;
            let shown = matches!(seen[j], Visibility::Visible | Visibility::OutsideImage) && facing;
            let dot = shown.then(|| Dot {
                cam_T_dot: Isometry3::from_parts(
                    Translation3::from(p_cam.coords),
                    UnitQuaternion::rotation_between(&Vector3::z(), &normal)
                        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)),
                ),
                radius,
            });
            // A disc's image lies within f r / (z - r) of its centre's
            // (and the lens moves it little at these sizes: doubled).
            let reach = match dot {
                Some(_) if p_cam.z > radius => {
                    let centre = (k.fx * p_cam.x / p_cam.z + k.cx, k.fy * p_cam.y / p_cam.z + k.cy);
                    let r_px = k.fx.max(k.fy) * radius / (p_cam.z - radius);
                    (centre.0, centre.1, 2.0 * r_px + 3.0 * state.settings.model.blur_sigma_px + 4.0)
                }
                _ => (f64::NAN, f64::NAN, 0.0),
            };
            exposure.dots.push(dot);
            exposure.reach.push(reach);
        }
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
            return Err(WorldError::Start("this world renders no images (no dots were given)".into()));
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
            return Err(WorldError::Start("this world renders no images (no dots were given)".into()));
        };
        window.pixels.resize(window.width * window.height, 0);
        state.background.fill(&mut window.pixels, rng);
        let (x0, y0) = (window.x0 as f64, window.y0 as f64);
        let (x1, y1) = (x0 + window.width as f64, y0 + window.height as f64);
        let exposure = &mut state.exposures[slot][c];
        for j in 0..exposure.dots.len() {
            let Some(dot) = exposure.dots[j] else { continue };
            let (u, v, reach) = exposure.reach[j];
            if !(u + reach >= x0 && u - reach <= x1 && v + reach >= y0 && v - reach <= y1) {
                continue;
            }
            if exposure.patches[j].is_none() {
                let k = &sensor.camera.intrinsics;
                match render::render_dot(&dot, k, &sensor.distortion, &state.settings.model, rng) {
                    Ok(patch) => exposure.patches[j] = Some(patch),
                    // Its rim reaches behind the camera: not in the image.
                    Err(RenderError::Camera(_)) => {
                        exposure.dots[j] = None;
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
