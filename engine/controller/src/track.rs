//! Tracking the gripper's dots through the images of an [`Imager`]: the
//! labelled pixels the law needs, from grey levels.
//!
//! ```text
//! first acquisition (and after losing the markers):
//!     the whole frame -> find_dots -> candidate blobs (at most 12)
//!     identity: for every ordered choice of 4 blobs for the basis markers
//!         pose from the 4 (the nominal intrinsics and markers)
//!         the other markers projected, each to the nearest free blob
//!         score = sum |e|^2 / sg^2  +  sum (d_j - mean d)^2 / sa^2  +  25 per marker unmatched
//!                 (d_j = ln(area_j / (pi fx fy r_j^2 / z_j^2)): the dots' sizes)
//!     the best, unless another assignment scores within 9 of it: ambiguous
//! tracking, each cycle and marker j:
//!     predicted = last + (last - previous)              (constant velocity)
//!     window    = predicted +- (2 r_px + |v| + 3), wider each cycle it is lost
//!     detect_dot in it; lost if none
//!     two markers on one blob, or a pair nearer each other's predictions
//!         than their own (a swap): both lost this cycle
//!     a lost marker follows the others' mean motion until found again
//! ```
//!
//! `sg = 0.5 px`, `sa = 0.1`. A layout with a symmetry (the regular
//! tetrahedron of the paper's gripper: twelve rotations map it onto
//! itself) cannot be told apart from its images by geometry alone; dots of
//! different sizes break the tie, and alike dots on such a layout are
//! refused as ambiguous rather than servoed on.

use crate::perceive::{detect_dot, find_dots, DotDetection};
use nalgebra::{Point3, Vector2};
use rand::Rng;
use serde::Serialize;
use vgrasp_core::camera::Intrinsics;
use vgrasp_core::image::{Frame, Patch};
use vgrasp_core::pose::{PoseEstimator, PoseSettings};
use vgrasp_core::signals::{Imager, Observation, Visibility};

/// Candidate blobs kept for a first acquisition (the most contrasted).
const MAX_BLOBS: usize = 12;
/// Geometric and size scales of the identity score (px, log area).
const SIGMA_PX: f64 = 0.5;
const SIGMA_LOG_AREA: f64 = 0.1;
/// A marker the hypothesis leaves without a blob costs this much.
const UNMATCHED: f64 = 25.0;
/// Another assignment within this much of the best: ambiguous.
const AMBIGUITY_GAP: f64 = 9.0;
/// The widest tracking window's half-size, px.
const MAX_HALF: f64 = 64.0;

/// Errors building a tracker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// Not one radius per marker, or a bad radius.
    #[error("{0}")]
    Dots(String),
    /// The markers cannot give a pose (too few, collinear).
    #[error("markers: {0}")]
    Markers(String),
}

/// What the tracker counted over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TrackStats {
    /// Marker detections (markers found, summed over cycles and cameras).
    pub detected: usize,
    /// Times a tracked marker was lost.
    pub lost: usize,
    /// Times a lost marker was found again by its window.
    pub reacquired: usize,
    /// Whole-frame acquisitions that gave an identity.
    pub acquisitions: usize,
    /// Acquisitions refused as ambiguous, and pairs dropped as swapped or
    /// on one blob.
    pub ambiguous: usize,
    /// Mean distance from a detection to its prediction, px.
    pub mean_residual_px: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Track {
    pixel: Vector2<f64>,
    velocity: Vector2<f64>,
    r_px: f64,
    seen: bool,
    lost_for: usize,
}

#[derive(Debug, Clone)]
struct CameraTrack {
    k: Intrinsics,
    tracks: Vec<Track>,
    acquired: bool,
}

/// The tracker: the nominal markers and dots, one track per marker and
/// camera, the delivered observations, and its counts.
#[derive(Debug, Clone)]
pub struct Tracker {
    p_grip: Vec<Point3<f64>>,
    radii: Vec<f64>,
    bright: bool,
    basis: [usize; 4],
    basis_pose: PoseEstimator,
    cameras: Vec<CameraTrack>,
    observations: Vec<Observation>,
    stats: TrackStats,
    residual_sum: f64,
    /// Scratch of a tracking cycle (no allocation once warm).
    window: Patch,
    detections: Vec<Option<DotDetection>>,
    predicted: Vec<Vector2<f64>>,
}

impl Tracker {
    /// A tracker of dots of `radii` (m, one per marker of `p_grip`, the
    /// nominal model), bright on a dark background or not, seen by cameras
    /// of nominal intrinsics `cameras`.
    pub fn new(
        p_grip: &[Point3<f64>],
        radii: &[f64],
        bright: bool,
        cameras: &[Intrinsics],
    ) -> Result<Self, TrackError> {
        if radii.len() != p_grip.len() {
            return Err(TrackError::Dots(format!("{} dot radii for {} markers", radii.len(), p_grip.len())));
        }
        if let Some(r) = radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
            return Err(TrackError::Dots(format!("dot radius {r} m: must be finite and > 0")));
        }
        let basis = spread_basis(p_grip).ok_or_else(|| TrackError::Markers("fewer than 4 markers".into()))?;
        let basis_points: Vec<Point3<f64>> = basis.iter().map(|&i| p_grip[i]).collect();
        let basis_pose = PoseEstimator::new(&basis_points, PoseSettings::default())
            .map_err(|e| TrackError::Markers(e.to_string()))?;
        let n = p_grip.len();
        Ok(Tracker {
            p_grip: p_grip.to_vec(),
            radii: radii.to_vec(),
            bright,
            basis,
            basis_pose,
            cameras: cameras
                .iter()
                .map(|k| CameraTrack { k: *k, tracks: vec![Track::default(); n], acquired: false })
                .collect(),
            observations: vec![Observation::new(n); cameras.len()],
            stats: TrackStats::default(),
            residual_sum: 0.0,
            window: Patch::default(),
            detections: vec![None; n],
            predicted: vec![Vector2::zeros(); n],
        })
    }

    /// Forgets every track: the next update acquires from whole frames.
    pub fn reset(&mut self) {
        for cam in &mut self.cameras {
            cam.acquired = false;
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> TrackStats {
        let mut s = self.stats;
        s.mean_residual_px = if s.detected > 0 { self.residual_sum / s.detected as f64 } else { f64::NAN };
        s
    }

    /// Camera `c`'s labelled pixels after the last [`Tracker::update`].
    pub fn observation(&self, c: usize) -> &Observation {
        &self.observations[c]
    }

    /// Reads this cycle's images from `imager` (already exposed) and
    /// updates every camera's observation.
    pub fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error> {
        for c in 0..self.cameras.len().min(imager.cameras()) {
            if self.cameras[c].acquired {
                self.follow(imager, c, rng)?;
            }
            if !self.cameras[c].acquired {
                self.acquire(imager, c, rng)?;
            }
            let obs = &mut self.observations[c];
            obs.t_s = imager.taken_s(c);
            for (j, t) in self.cameras[c].tracks.iter().enumerate() {
                obs.pixels[j] = t.pixel;
                obs.visibility[j] =
                    if self.cameras[c].acquired && t.seen { Visibility::Visible } else { Visibility::Hidden };
            }
        }
        Ok(())
    }

    /// A whole-frame acquisition of camera `c` (module doc).
    fn acquire<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, c: usize, rng: &mut R) -> Result<(), I::Error> {
        let (w, h) = imager.size(c);
        let mut frame = std::mem::take(&mut self.window);
        frame.x0 = 0;
        frame.y0 = 0;
        frame.width = w;
        frame.height = h;
        imager.read(c, &mut frame, rng)?;
        let whole = Frame { width: w, height: h, pixels: std::mem::take(&mut frame.pixels) };
        let mut blobs = find_dots(&whole, self.bright);
        frame.pixels = whole.pixels;
        self.window = frame;
        blobs.sort_by(|a, b| b.contrast.abs().total_cmp(&a.contrast.abs()));
        blobs.truncate(MAX_BLOBS);
        match self.identify(c, &blobs) {
            Identity::Found(assignment) => {
                let cam = &mut self.cameras[c];
                for (t, a) in cam.tracks.iter_mut().zip(&assignment) {
                    *t = match a {
                        Some(b) => Track {
                            pixel: blobs[*b].pixel,
                            velocity: Vector2::zeros(),
                            r_px: (blobs[*b].area_px / std::f64::consts::PI).sqrt(),
                            seen: true,
                            lost_for: 0,
                        },
                        None => Track { seen: false, lost_for: 1, r_px: 3.0, ..Track::default() },
                    };
                }
                cam.acquired = assignment.iter().flatten().count() >= vgrasp_core::pose::MIN_POINTS;
                if cam.acquired {
                    self.stats.acquisitions += 1;
                    self.stats.detected += assignment.iter().flatten().count();
                }
            }
            Identity::Ambiguous => self.stats.ambiguous += 1,
            Identity::None => {}
        }
        Ok(())
    }

    /// The markers' identity among `blobs` in camera `c` (module doc).
    fn identify(&mut self, c: usize, blobs: &[DotDetection]) -> Identity {
        let (n, m) = (self.p_grip.len(), blobs.len());
        if m < 4 {
            return Identity::None;
        }
        let k = self.cameras[c].k;
        let mut scored: Vec<(f64, Vec<Option<usize>>)> = Vec::new();
        let mut px = [Vector2::zeros(); 4];
        let mut used = vec![false; m];
        for a in 0..m {
            for b in (0..m).filter(|&b| b != a) {
                for cc in (0..m).filter(|&x| x != a && x != b) {
                    for d in (0..m).filter(|&x| x != a && x != b && x != cc) {
                        let pick = [a, b, cc, d];
                        for (p, &i) in px.iter_mut().zip(&pick) {
                            *p = blobs[i].pixel;
                        }
                        let Ok(est) = self.basis_pose.estimate(&k, &px, None) else { continue };
                        if !(est.rms_px < 3.0) {
                            continue;
                        }
                        used.iter_mut().for_each(|u| *u = false);
                        let mut assignment = vec![None; n];
                        for (slot, &i) in self.basis.iter().zip(&pick) {
                            assignment[*slot] = Some(i);
                            used[i] = true;
                        }
                        let gate = 4.0 + 3.0 * est.rms_px;
                        let (mut geo, mut logs, mut unmatched) = (0.0, Vec::with_capacity(n), 0usize);
                        let mut behind = false;
                        for j in 0..n {
                            let p_cam = est.cam_T_grip * self.p_grip[j];
                            let Ok(pred) = k.project(&p_cam) else {
                                behind = true;
                                break;
                            };
                            if assignment[j].is_none() {
                                let nearest = (0..m)
                                    .filter(|&i| !used[i])
                                    .map(|i| (i, (blobs[i].pixel - pred).norm()))
                                    .min_by(|x, y| x.1.total_cmp(&y.1))
                                    .filter(|(_, dist)| *dist < gate);
                                if let Some((i, _)) = nearest {
                                    assignment[j] = Some(i);
                                    used[i] = true;
                                }
                            }
                            match assignment[j] {
                                Some(i) => {
                                    geo += (blobs[i].pixel - pred).norm_squared();
                                    let r = self.radii[j] / p_cam.z;
                                    let predicted_area = std::f64::consts::PI * k.fx * k.fy * r * r;
                                    logs.push((blobs[i].area_px / predicted_area).ln());
                                }
                                None => unmatched += 1,
                            }
                        }
                        if behind {
                            continue;
                        }
                        let mean = logs.iter().sum::<f64>() / logs.len() as f64;
                        let spread: f64 = logs.iter().map(|d| (d - mean) * (d - mean)).sum();
                        let score = geo / (SIGMA_PX * SIGMA_PX)
                            + spread / (SIGMA_LOG_AREA * SIGMA_LOG_AREA)
                            + UNMATCHED * unmatched as f64;
                        scored.push((score, assignment));
                    }
                }
            }
        }
        scored.sort_by(|x, y| x.0.total_cmp(&y.0));
        let Some((best, assignment)) = scored.first() else { return Identity::None };
        let rival = scored.iter().skip(1).find(|(_, a)| a != assignment);
        match rival {
            Some((s, _)) if *s < best + AMBIGUITY_GAP => Identity::Ambiguous,
            _ => Identity::Found(assignment.clone()),
        }
    }

    /// One tracking cycle of camera `c` (module doc).
    fn follow<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, c: usize, rng: &mut R) -> Result<(), I::Error> {
        let n = self.p_grip.len();
        // The seen markers' mean motion carries the lost ones.
        let cam = &self.cameras[c];
        let (sum, count) =
            cam.tracks.iter().filter(|t| t.seen).fold((Vector2::zeros(), 0usize), |(s, k), t| (s + t.velocity, k + 1));
        let drift = if count == 0 { Vector2::zeros() } else { sum / count as f64 };
        let mut predicted = std::mem::take(&mut self.predicted);
        for j in 0..n {
            let t = self.cameras[c].tracks[j];
            let v = if t.seen { t.velocity } else { drift };
            predicted[j] = t.pixel + v;
            let half = (2.0 * t.r_px + v.norm() + 3.0 + 6.0 * t.lost_for as f64).min(MAX_HALF).ceil() as i64;
            let mut window = std::mem::take(&mut self.window);
            window.x0 = predicted[j].x.round() as i64 - half;
            window.y0 = predicted[j].y.round() as i64 - half;
            window.width = (2 * half + 1) as usize;
            window.height = window.width;
            imager.read(c, &mut window, rng)?;
            self.detections[j] = detect_dot(&window, self.bright);
            self.window = window;
        }
        // One blob for two markers, or a crossed pair: neither is trusted.
        for i in 0..n {
            for j in i + 1..n {
                let (Some(a), Some(b)) = (self.detections[i], self.detections[j]) else { continue };
                let r = self.cameras[c].tracks[i].r_px.max(self.cameras[c].tracks[j].r_px).max(1.0);
                let same = (a.pixel - b.pixel).norm() < r;
                let own = (a.pixel - predicted[i]).norm() + (b.pixel - predicted[j]).norm();
                let crossed = (a.pixel - predicted[j]).norm() + (b.pixel - predicted[i]).norm();
                if same || crossed < own {
                    self.detections[i] = None;
                    self.detections[j] = None;
                    self.stats.ambiguous += 1;
                }
            }
        }
        let cam = &mut self.cameras[c];
        for j in 0..n {
            let t = &mut cam.tracks[j];
            match self.detections[j] {
                Some(d) => {
                    self.residual_sum += (d.pixel - predicted[j]).norm();
                    self.stats.detected += 1;
                    if !t.seen {
                        self.stats.reacquired += 1;
                    }
                    t.velocity = if t.seen { d.pixel - t.pixel } else { Vector2::zeros() };
                    t.pixel = d.pixel;
                    t.r_px = (d.area_px / std::f64::consts::PI).sqrt();
                    t.seen = true;
                    t.lost_for = 0;
                }
                None => {
                    if t.seen {
                        self.stats.lost += 1;
                    }
                    t.pixel = predicted[j];
                    t.seen = false;
                    t.lost_for += 1;
                }
            }
        }
        // Too few left to keep an identity: start over from whole frames.
        if cam.tracks.iter().filter(|t| t.seen).count() < vgrasp_core::pose::MIN_POINTS {
            cam.acquired = false;
        }
        self.predicted = predicted;
        Ok(())
    }
}

enum Identity {
    Found(Vec<Option<usize>>),
    Ambiguous,
    None,
}

/// Four markers spanning the most volume (or, coplanar, area): the basis
/// of the identity search. `None` with fewer than four markers.
fn spread_basis(p: &[Point3<f64>]) -> Option<[usize; 4]> {
    let n = p.len();
    if n < 4 {
        return None;
    }
    let mut best = (f64::NEG_INFINITY, [0, 1, 2, 3]);
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                for d in c + 1..n {
                    let (u, v, w) = (p[b] - p[a], p[c] - p[a], p[d] - p[a]);
                    let volume = u.cross(&v).dot(&w).abs();
                    let area = u.cross(&v).norm() + u.cross(&w).norm() + v.cross(&w).norm();
                    // Volume first; among flat choices, area.
                    let size = volume + 1e-9 * area;
                    if size > best.0 {
                        best = (size, [a, b, c, d]);
                    }
                }
            }
        }
    }
    Some(best.1)
}
