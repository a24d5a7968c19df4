//! `vgrasp run --frames DIR`: what each camera sees at the start and the
//! end of every servo run, as PNG, to place a camera by looking.
//!
//! Each frame is the camera's true view at its true size: the obstacles'
//! and objects' edges (grey), the set-point (squares), and the markers where
//! they truly are (discs; the trace's delivered pixels are noisy, and a
//! marker outside the image is what placement needs to know). A line per
//! frame on stderr says how many markers and set-point pixels fall inside
//! the image: "00_pre-grasp_cam0_start.png: markers 6 of 6 in the image,
//! set-point 6 of 6".
//!
//! A run with images in the loop also saves, beside each, the grey levels
//! the world rendered for that camera (`..._cam0_start_image.png`): the
//! dots or tags, the obstacles and links in front of them, the noise. That
//! is what the tracker read, but for the noise (drawn apart).

// Frame names keep their capital T (`world_T_grip`).
#![allow(non_snake_case)]

use std::path::{Path, PathBuf};
use vgrasp_engine::collision::ObstacleShape;
use vgrasp_engine::nalgebra::{Isometry3, Point3, Vector2, Vector3};
use vgrasp_engine::sim::ServoRun;
use vgrasp_engine::world::Sensor;

const BACKGROUND: u8 = 24;
const EDGE: u8 = 90;
const SETPOINT: u8 = 150;
const MARKER: u8 = 255;

/// Writes the frames of every servo run into `dir`; returns the files.
pub fn write(dir: &Path, runs: &[ServoRun]) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir)?;
    let mut written = Vec::new();
    for (k, run) in runs.iter().enumerate() {
        let Some(view) = run.view.as_deref() else { continue };
        if run.images.is_empty() || run.trace.is_empty() {
            continue;
        }
        let label: String = run
            .label
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
            .collect();
        for (c, (sensor, image)) in view.cameras.iter().zip(&run.images).enumerate() {
            for (when, row) in [("start", 0), ("end", run.trace.len() - 1)] {
                let t = &run.trace[row];
                let world_T_grip = t.world_T_grip();
                let (w, h) = (image.width as usize, image.height as usize);
                let mut canvas = Canvas { pixels: vec![BACKGROUND; w * h], w, h };
                for o in &view.obstacles {
                    let size = match o.shape {
                        ObstacleShape::Box { size } => size,
                        ObstacleShape::Sphere { radius } => Vector3::repeat(2.0 * radius),
                        ObstacleShape::Cylinder { radius, length } => Vector3::new(2.0 * radius, 2.0 * radius, length),
                    };
                    canvas.box_edges(sensor, &o.world_T_obstacle, &size);
                }
                let objects = view.free.iter().map(|o| (o, o.world_T_obj));
                let held = view.held.iter().map(|h| (&h.object, world_T_grip * h.grip_T_obj));
                for (o, world_T_obj) in objects.chain(held) {
                    if let Ok((obj_T_box, size)) = o.solid() {
                        canvas.box_edges(sensor, &(world_T_obj * obj_T_box), &size);
                    }
                    for p in &o.points {
                        if let Some(px) = project(sensor, &(world_T_obj * p)) {
                            canvas.disc(&px, 1, EDGE);
                        }
                    }
                }
                let inside = |p: &Vector2<f64>| p.x >= 0.0 && p.y >= 0.0 && p.x < image.width && p.y < image.height;
                let mut setpoint_in = 0;
                for s in &image.setpoint {
                    let s = Vector2::new(s[0], s[1]);
                    setpoint_in += usize::from(inside(&s));
                    canvas.square(&s, 5, SETPOINT);
                }
                let mut markers_in = 0;
                for m in view.markers.points() {
                    if let Some(px) = project(sensor, &(world_T_grip * m)) {
                        markers_in += usize::from(inside(&px));
                        canvas.disc(&px, 4, MARKER);
                    }
                }
                let name = format!("{k:02}_{label}_cam{c}_{when}.png");
                let path = dir.join(&name);
                let png = crate::record::png_bytes(&canvas.pixels, w, h)?;
                vgrasp_stdlib::atomic::write(&path, &png)?;
                eprintln!(
                    "{name}: markers {markers_in} of {} in the image, set-point {setpoint_in} of {}",
                    view.markers.points().len(),
                    image.setpoint.len()
                );
                written.push(path);
                let rendered = run.views.iter().find(|v| v.camera == c);
                if let Some(frame) = rendered.map(|v| if row == 0 { &v.start } else { &v.end }) {
                    let name = format!("{k:02}_{label}_cam{c}_{when}_image.png");
                    let path = dir.join(&name);
                    let png = crate::record::png_bytes(&frame.pixels, frame.width, frame.height)?;
                    vgrasp_stdlib::atomic::write(&path, &png)?;
                    eprintln!("{name}: what the world rendered (occluders drawn, the noise drawn apart)");
                    written.push(path);
                }
            }
        }
    }
    if written.is_empty() {
        return Err("no servo run: no camera view to save".into());
    }
    Ok(written)
}

/// A point's pixel, if it is in front of the camera.
fn project(sensor: &Sensor, p_world: &Point3<f64>) -> Option<Vector2<f64>> {
    sensor.project_world(p_world).ok()
}

/// A grey image being drawn on (pixel centres at integer coordinates).
struct Canvas {
    pixels: Vec<u8>,
    w: usize,
    h: usize,
}

impl Canvas {
    fn put(&mut self, u: i64, v: i64, g: u8) {
        if (0..self.w as i64).contains(&u) && (0..self.h as i64).contains(&v) {
            self.pixels[v as usize * self.w + u as usize] = g;
        }
    }

    fn disc(&mut self, p: &Vector2<f64>, r: i64, g: u8) {
        let (u, v) = (p.x.round() as i64, p.y.round() as i64);
        for dv in -r..=r {
            for du in -r..=r {
                if du * du + dv * dv <= r * r {
                    self.put(u + du, v + dv, g);
                }
            }
        }
    }

    fn square(&mut self, p: &Vector2<f64>, r: i64, g: u8) {
        let (u, v) = (p.x.round() as i64, p.y.round() as i64);
        for d in -r..=r {
            for (du, dv) in [(d, -r), (d, r), (-r, d), (r, d)] {
                self.put(u + du, v + dv, g);
            }
        }
    }

    /// A segment, sampled every half pixel (both ends in front of the
    /// camera; a segment is skipped otherwise).
    fn segment(&mut self, a: &Vector2<f64>, b: &Vector2<f64>, g: u8) {
        let n = ((b - a).norm() * 2.0).ceil().min(1e5) as usize;
        for i in 0..=n {
            let p = a + (b - a) * (i as f64 / n.max(1) as f64);
            self.put(p.x.round() as i64, p.y.round() as i64, g);
        }
    }

    fn box_edges(&mut self, sensor: &Sensor, world_T_box: &Isometry3<f64>, size: &Vector3<f64>) {
        let h = size / 2.0;
        let corner = |i: usize| {
            let s = |bit: usize| if i & bit != 0 { 1.0 } else { -1.0 };
            project(sensor, &(world_T_box * Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)))
        };
        let corners: Vec<Option<Vector2<f64>>> = (0..8).map(corner).collect();
        for i in 0..8 {
            for bit in [1, 2, 4] {
                let j = i | bit;
                if j != i {
                    if let (Some(a), Some(b)) = (&corners[i], &corners[j]) {
                        self.segment(a, b, EDGE);
                    }
                }
            }
        }
    }
}
