//! Tracking the gripper's dots through the images of an [`Imager`]: the
//! labelled pixels the law needs, from grey levels.
//!
//! ```text
//! first acquisition (and after losing the markers):
//!     the whole frame -> find_dots -> candidate blobs (at most 12)
//!     identity: for each basis (4 well-spread markers; several, so that a
//!     hidden marker leaves some basis whole) and every ordered choice of
//!     4 blobs for its markers
//!         skipped if a blob's ln(area / r^2) is more than 1.01 off the 4's
//!         median (coded sizes: most choices, before any pose)
//!         pose from the 4 (the nominal intrinsics and markers), kept if
//!             its RMS is under 3 px (with more than 4 markers: or a fifth
//!             of the 4 blobs' RMS spread, s4, if more: a model a few per
//!             cent off leaves that)
//!         the other markers projected, each to the nearest free blob
//!             within max(4 px + 3 rms, s4 / 4)
//!         a blob whose d_j (below) is more than 0.81 (50 % in radius) off
//!         the median of the matched: that marker unmatched (an
//!         occluder's blob, a dot half hidden)
//!         the pose refitted to every marker matched: E = sum |e|^2 its
//!             residuals
//!     score = E / sg^2  +  sum (d_j - mean d)^2 / sa^2
//!             (d_j = ln(area_j / (pi fx fy r_j^2 / z_j^2)): the dots' sizes;
//!             sg^2 = max(0.5^2, E_best / dof), E_best the least E among
//!             the fewest unmatched, dof = 2 x matched - 6: the geometry's
//!             noise is what the best fit leaves when the model is off)
//!     the fewest markers unmatched first, then the least score; ambiguous
//!     if another assignment with as few unmatched scores within 9 of it
//! tracking, each cycle and marker j:
//!     predicted = last + m_j        (the controller's expectation, Sensor::expect)
//!               = last + (last - previous)    (without one: constant velocity)
//!     window    = predicted +- (2 r_px + |m_j| / 2 + 3), or without an
//!                 expectation +- (2 r_px + |v| + 3) and 16 px wider the
//!                 cycle after an acquisition; 6 px wider each cycle it is lost
//!     detect_dot in it; lost if none, or if its size is not the one
//!         expected (within 50 % larger or 20 % smaller in radius than
//!         r_j / z_j times the seen dots' median scale: with dots of coded
//!         sizes, another dot; smaller, a dot cut by an occluder)
//!     two markers on one blob, or a pair nearer each other's predictions
//!         than their own (a swap): both lost this cycle
//!     a marker found again: within 3 px + 3 rms of the pose fitted to the
//!         steadily tracked ones, or not taken
//!     the pose fitted to the detections (warm): one off it by more than
//!         max(3 px, 4 x the median residual) is a wrong identity, dropped
//!         (the worst first, while more than 4 remain; 4 with one off by
//!         more than 3 px: all)
//!     a lost marker waits where that pose puts it, moved by the others'
//!     mean motion, until found again; with every marker lost, a
//!     whole-frame acquisition again
//! ```
//!
//! `sa = 0.1`. With the nominal intrinsics right, `sg = 0.5 px`; with them
//! 15 % off (and a lens the pinhole ignores), the best fit leaves some
//! 6 px RMS, the geometry then weighs less and the coded sizes tell two
//! neighbouring markers apart (test
//! `the_dots_identity_holds_with_the_intrinsics_15_percent_off`). A layout with a symmetry (the regular
//! tetrahedron of the paper's gripper: twelve rotations map it onto
//! itself) cannot be told apart from its images by geometry alone; dots of
//! different sizes break the tie, and alike dots on such a layout are
//! refused as ambiguous rather than servoed on.

use crate::perceive::{detect_dot_in, find_dots, DotDetection, DotScratch};
use nalgebra::{Isometry3, Point3, Vector2};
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
/// Ranks hypotheses by markers unmatched before score (any score is less).
const RANK: f64 = 1e6;
/// Another assignment within this much of the best: ambiguous.
const AMBIGUITY_GAP: f64 = 9.0;
/// A basis's four blobs fit their markers' pose within this RMS (px), or
/// (with more than four markers, which check it) this fraction of their
/// RMS spread if more, or are not those markers.
const BASIS_RMS_PX: f64 = 3.0;
const BASIS_RMS_OF_SPREAD: f64 = 0.2;
/// The identity search seeks the markers not in a basis within this
/// fraction of the basis blobs' RMS spread of where the basis's pose puts
/// them (or 4 px + 3 x its RMS, if more).
const REACH_OF_SPREAD: f64 = 0.25;
/// The widest tracking window's half-size, px.
const MAX_HALF: f64 = 64.0;
/// The least distance (px) from the pose fitted to a cycle's detections
/// that makes a detection a wrong identity.
const GEOMETRY_GATE_PX: f64 = 3.0;
/// How far (px) a marker may move in the cycle after its acquisition,
/// before its motion is known.
const FRESH_REACH: f64 = 16.0;
/// A detection whose apparent radius differs from the one expected by more
/// than this factor (as a log: 50 %) is not that marker: a gross check
/// (the default sizes step by 25 %, and tilt shrinks each dot a little
/// differently); the pose fit catches the rest.
const SIZE_GATE: f64 = 0.405;
/// A detection smaller than the one expected by more than this (as a log:
/// 20 % in radius, a third of its area) is not taken: a dot cut by a link
/// or an obstacle, whose centre has moved towards what is left of it.
const SHRINK_GATE: f64 = 0.223;
/// What the identity search's size check before a basis's pose allows
/// past the check after it (log area): the markers' depths, and a median
/// over four blobs instead of over every matched one.
const PREFILTER_SLACK: f64 = 0.2;

/// Errors building a tracker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// Not one radius per marker, or a bad radius.
    #[error("{0}")]
    Dots(String),
    /// The markers cannot give a pose (too few, collinear).
    #[error("markers: {0}")]
    Markers(String),
    /// Which cameras take images does not fit the cameras.
    #[error("{0}")]
    Cameras(String),
    /// More than one assignment of the dots found to the markers fits.
    #[error(
        "the dots' identity is ambiguous: another assignment of the dots to the markers fits as well \
         (alike dots on a symmetric layout: give the dots sizes of their own)"
    )]
    Ambiguous,
}

/// The markers `p_grip` (nominal, gripper frame), printed as dots of
/// `radii`, identified in one `frame` of a camera of intrinsics `k`: each
/// marker's pixel, or `None` where it was not found. The tracker's
/// whole-frame acquisition (the module doc's pose-hypothesis search), run
/// once on a still frame.
///
/// # Errors
/// [`TrackError::Dots`] or [`TrackError::Markers`] for a bad layout; an
/// [`TrackError::Ambiguous`] identity (alike dots on a symmetric layout:
/// another assignment scores within the gap of the best), and a frame not
/// of the camera's size.
pub fn identify_dots(
    frame: &Frame,
    p_grip: &[Point3<f64>],
    radii: &[f64],
    bright: bool,
    k: &Intrinsics,
) -> Result<Vec<Option<Vector2<f64>>>, TrackError> {
    if (frame.width, frame.height) != (k.width as usize, k.height as usize) {
        return Err(TrackError::Markers(format!(
            "a {} x {} frame for a {} x {} camera",
            frame.width, frame.height, k.width, k.height
        )));
    }
    let mut tracker = Tracker::new(p_grip, radii, bright, std::slice::from_ref(k))?;
    let mut stills = vgrasp_core::signals::Stills { frames: vec![frame.clone()], outside: 0 };
    // A still frame draws no noise: any generator does.
    let mut unused = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
    let Ok(()) = tracker.update(&mut stills, &mut unused);
    if tracker.stats().ambiguous > 0 {
        return Err(TrackError::Ambiguous);
    }
    let obs = tracker.observation(0);
    Ok((0..p_grip.len()).map(|j| obs.visibility[j].is_visible().then_some(obs.pixels[j])).collect())
}

/// What the tracker counted over a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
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
    /// Tracking cycles (summed over cameras) whose windows the
    /// controller's expectation placed; the others' were predicted at
    /// constant velocity.
    pub expected: usize,
    /// Each marker's quality figure, `markers[camera][marker]` (the
    /// tracker's cameras, in order).
    pub markers: Vec<Vec<MarkerQuality>>,
}

/// One marker's quality figure in one camera over a run: how often it was
/// found and lost, and how far its detections lay from the pose fitted to
/// each cycle's detections of all the markers (its agreement with the
/// layout and the others: a detector's bias, a dot cut by an occluder, a
/// marker displaced on the gripper show here first). Per cycle, the same
/// distance is [`Tracker::fit_px`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MarkerQuality {
    /// Cycles it was found.
    pub detected: usize,
    /// Times it was lost after being found.
    pub lost: usize,
    /// Cycles its detection was in a pose fit (4 or more markers found).
    pub fitted: usize,
    /// The mean distance from its detection to the fitted pose's image of
    /// it, px (NaN if never fitted).
    pub mean_fit_px: f64,
    /// The largest such distance, px (0 if never fitted).
    pub worst_fit_px: f64,
}

/// A marker's counts towards its [`MarkerQuality`].
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Tally {
    detected: usize,
    lost: usize,
    fitted: usize,
    fit_sum: f64,
    worst: f64,
}

impl Tally {
    /// A detection this cycle, `fit_px` from the cycle's pose (NaN: none).
    pub(crate) fn found(&mut self, fit_px: f64) {
        self.detected += 1;
        if fit_px.is_finite() {
            self.fitted += 1;
            self.fit_sum += fit_px;
            self.worst = self.worst.max(fit_px);
        }
    }

    /// Lost this cycle, after being found.
    pub(crate) fn lost(&mut self) {
        self.lost += 1;
    }

    pub(crate) fn quality(&self) -> MarkerQuality {
        MarkerQuality {
            detected: self.detected,
            lost: self.lost,
            fitted: self.fitted,
            mean_fit_px: if self.fitted > 0 { self.fit_sum / self.fitted as f64 } else { f64::NAN },
            worst_fit_px: self.worst,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Track {
    pixel: Vector2<f64>,
    velocity: Vector2<f64>,
    r_px: f64,
    seen: bool,
    lost_for: usize,
    /// Just acquired: its motion not known yet.
    fresh: bool,
}

#[derive(Debug, Clone)]
struct CameraTrack {
    k: Intrinsics,
    tracks: Vec<Track>,
    acquired: bool,
    /// The markers' pose fitted to the last cycle's detections.
    cam_T_grip: Option<Isometry3<f64>>,
    /// The controller's expectation of the next image: each marker's
    /// motion, px ([`Tracker::expect`]), while `expects`.
    motion: Vec<Vector2<f64>>,
    expects: bool,
    /// Each marker's distance from this cycle's pose fit, px (NaN: not
    /// found, or no fit), and its counts over the run.
    fit_px: Vec<f64>,
    tallies: Vec<Tally>,
}

/// The tracker: the nominal markers and dots, one track per marker and
/// camera, the delivered observations, and its counts.
#[derive(Debug, Clone)]
pub struct Tracker {
    p_grip: Vec<Point3<f64>>,
    radii: Vec<f64>,
    bright: bool,
    /// The identity search's bases: four well-spread markers each, with
    /// their pose estimator (several, so that a hidden marker leaves some
    /// basis whole).
    bases: Vec<([usize; 4], PoseEstimator)>,
    /// All the markers: the fit that checks each cycle's identities.
    full_pose: PoseEstimator,
    cameras: Vec<CameraTrack>,
    observations: Vec<Observation>,
    stats: TrackStats,
    residual_sum: f64,
    /// Scratch of a tracking cycle (no allocation once warm).
    window: Patch,
    detections: Vec<Option<DotDetection>>,
    predicted: Vec<Vector2<f64>>,
    found: Vec<bool>,
    pixels: Vec<Vector2<f64>>,
    scratch: DotScratch,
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
        let bases: Vec<([usize; 4], PoseEstimator)> = spread_bases(p_grip)
            .into_iter()
            .filter_map(|b| {
                let points: Vec<Point3<f64>> = b.iter().map(|&i| p_grip[i]).collect();
                PoseEstimator::new(&points, PoseSettings::default()).ok().map(|e| (b, e))
            })
            .collect();
        if bases.is_empty() {
            return Err(TrackError::Markers(format!("{} markers: need at least 4, not all on one line", p_grip.len())));
        }
        let full_pose =
            PoseEstimator::new(p_grip, PoseSettings::default()).map_err(|e| TrackError::Markers(e.to_string()))?;
        let n = p_grip.len();
        Ok(Tracker {
            full_pose,
            p_grip: p_grip.to_vec(),
            radii: radii.to_vec(),
            bright,
            bases,
            cameras: cameras
                .iter()
                .map(|k| CameraTrack {
                    k: *k,
                    tracks: vec![Track::default(); n],
                    acquired: false,
                    cam_T_grip: None,
                    motion: vec![Vector2::zeros(); n],
                    expects: false,
                    fit_px: vec![f64::NAN; n],
                    tallies: vec![Tally::default(); n],
                })
                .collect(),
            observations: vec![Observation::new(n); cameras.len()],
            stats: TrackStats::default(),
            residual_sum: 0.0,
            window: Patch::default(),
            detections: vec![None; n],
            predicted: vec![Vector2::zeros(); n],
            found: vec![false; n],
            pixels: vec![Vector2::zeros(); n],
            scratch: DotScratch::default(),
        })
    }

    /// Forgets every track: the next update acquires from whole frames.
    pub fn reset(&mut self) {
        for cam in &mut self.cameras {
            cam.acquired = false;
            cam.expects = false;
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> TrackStats {
        let mut s = self.stats.clone();
        s.mean_residual_px = if s.detected > 0 { self.residual_sum / s.detected as f64 } else { f64::NAN };
        s.markers = self.cameras.iter().map(|cam| cam.tallies.iter().map(Tally::quality).collect()).collect();
        s
    }

    /// Camera `c`'s per-marker quality this cycle: each marker's distance
    /// from the pose fitted to the cycle's detections, px (NaN where it was
    /// not found, or fewer than four were).
    pub fn fit_px(&self, c: usize) -> &[f64] {
        &self.cameras[c].fit_px
    }

    /// The controller's expectation of camera `c`'s next image: each
    /// marker's motion from the last one, px (one per marker; another
    /// length, or a camera not tracked, is ignored). The next
    /// [`Tracker::update`] centres the windows there and forgets it.
    pub fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        if let Some(cam) = self.cameras.get_mut(c) {
            if motion.len() == cam.motion.len() && motion.iter().all(|m| m.iter().all(|x| x.is_finite())) {
                cam.motion.copy_from_slice(motion);
                cam.expects = true;
            }
        }
    }

    /// Camera `c`'s labelled pixels after the last [`Tracker::update`].
    pub fn observation(&self, c: usize) -> &Observation {
        &self.observations[c]
    }

    /// Reads this cycle's images from `imager` (already exposed) and
    /// updates every camera's observation.
    pub fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error> {
        for c in 0..self.cameras.len().min(imager.cameras()) {
            // An expectation is of the next image: not of the last one
            // delivered again (a camera with latency, as it starts).
            if imager.taken_s(c) == self.observations[c].t_s {
                self.cameras[c].expects = false;
            }
            if self.cameras[c].acquired {
                self.follow(imager, c, rng)?;
            }
            if !self.cameras[c].acquired {
                self.acquire(imager, c, rng)?;
            }
            self.cameras[c].expects = false;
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
            Identity::Found(assignment, cam_T_grip) => {
                let cam = &mut self.cameras[c];
                cam.cam_T_grip = Some(cam_T_grip);
                for (t, a) in cam.tracks.iter_mut().zip(&assignment) {
                    *t = match a {
                        Some(b) => Track {
                            pixel: blobs[*b].pixel,
                            velocity: Vector2::zeros(),
                            r_px: (blobs[*b].area_px / std::f64::consts::PI).sqrt(),
                            seen: true,
                            lost_for: 0,
                            fresh: true,
                        },
                        // Its size not measured yet (0: no size gate).
                        None => Track { seen: false, lost_for: 1, ..Track::default() },
                    };
                }
                cam.acquired = assignment.iter().flatten().count() >= vgrasp_core::pose::MIN_POINTS;
                cam.fit_px.iter_mut().for_each(|f| *f = f64::NAN);
                if cam.acquired {
                    self.stats.acquisitions += 1;
                    self.stats.detected += assignment.iter().flatten().count();
                    for (tally, a) in cam.tallies.iter_mut().zip(&assignment) {
                        if a.is_some() {
                            tally.found(f64::NAN);
                        }
                    }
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
        // Each hypothesis: markers unmatched, the refit's squared residuals
        // (px^2), the sizes' spread, its assignment and pose.
        let mut scored: Vec<(usize, f64, f64, Vec<Option<usize>>, Isometry3<f64>)> = Vec::new();
        let mut px = [Vector2::zeros(); 4];
        let mut used = vec![false; m];
        let (mut refit_px, mut refit_on) = (vec![Vector2::zeros(); n], vec![false; n]);
        for basis in 0..self.bases.len() {
            for a in 0..m {
                for b in (0..m).filter(|&b| b != a) {
                    for cc in (0..m).filter(|&x| x != a && x != b) {
                        for d in (0..m).filter(|&x| x != a && x != b && x != cc) {
                            let pick = [a, b, cc, d];
                            for (p, &i) in px.iter_mut().zip(&pick) {
                                *p = blobs[i].pixel;
                            }
                            let (slots, estimator) = &mut self.bases[basis];
                            // The four blobs' sizes against their markers'
                            // radii, before any pose: one far off the others
                            // would leave this basis unmatched below (the
                            // markers' depths differ little).
                            let sizes = pick.map(|i| blobs[i].area_px.ln());
                            let logs: [f64; 4] = std::array::from_fn(|q| sizes[q] - 2.0 * self.radii[slots[q]].ln());
                            let mut sorted = logs;
                            sorted.sort_by(f64::total_cmp);
                            let mid = 0.5 * (sorted[1] + sorted[2]);
                            if logs.iter().any(|l| (l - mid).abs() > 2.0 * SIZE_GATE + PREFILTER_SLACK) {
                                continue;
                            }
                            let Ok(est) = estimator.estimate(&k, &px, None) else { continue };
                            // Four points leave two degrees of freedom: a
                            // model a few per cent off (the nominal
                            // intrinsics) leaves a residual in proportion to
                            // the blobs' spread. With more markers the others
                            // check the basis; with four, nothing does, and
                            // the residual must be small.
                            let centroid = px.iter().sum::<Vector2<f64>>() / 4.0;
                            let spread = (px.iter().map(|p| (p - centroid).norm_squared()).sum::<f64>() / 4.0).sqrt();
                            let relative =
                                if n > vgrasp_core::pose::MIN_POINTS { BASIS_RMS_OF_SPREAD * spread } else { 0.0 };
                            if !(est.rms_px < BASIS_RMS_PX.max(relative)) {
                                continue;
                            }
                            used.iter_mut().for_each(|u| *u = false);
                            let mut assignment = vec![None; n];
                            for (slot, &i) in slots.iter().zip(&pick) {
                                assignment[*slot] = Some(i);
                                used[i] = true;
                            }
                            // The others are sought within a gate that grows
                            // with the four blobs' spread: a model a few per
                            // cent off (the nominal intrinsics) misplaces
                            // them in proportion.
                            let gate = (4.0 + 3.0 * est.rms_px).max(REACH_OF_SPREAD * spread);
                            let mut unmatched = 0usize;
                            // (marker, its log size).
                            let mut matched = Vec::with_capacity(n);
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
                                        let r = self.radii[j] / p_cam.z;
                                        let predicted_area = std::f64::consts::PI * k.fx * k.fy * r * r;
                                        let log = (blobs[i].area_px / predicted_area).ln();
                                        matched.push((j, log));
                                    }
                                    None => unmatched += 1,
                                }
                            }
                            if behind {
                                continue;
                            }
                            // A blob far off the others' size is not that
                            // marker (an occluder's blob, half a dot): the
                            // marker counts as unmatched.
                            let mut sizes: Vec<f64> = matched.iter().map(|x| x.1).collect();
                            sizes.sort_by(f64::total_cmp);
                            let median = sizes[sizes.len() / 2];
                            let mut logs = Vec::with_capacity(matched.len());
                            for &(j, log) in &matched {
                                if (log - median).abs() > 2.0 * SIZE_GATE {
                                    assignment[j] = None;
                                    unmatched += 1;
                                } else {
                                    logs.push(log);
                                }
                            }
                            if logs.len() < 4 {
                                continue;
                            }
                            // The pose refitted to every marker matched: its
                            // residuals, not the four's pose's, score the
                            // geometry (a model error spreads over them all,
                            // as it does in tracking).
                            refit_px.iter_mut().for_each(|p| *p = Vector2::zeros());
                            refit_on.iter_mut().for_each(|f| *f = false);
                            for j in 0..n {
                                if let Some(i) = assignment[j] {
                                    refit_px[j] = blobs[i].pixel;
                                    refit_on[j] = true;
                                }
                            }
                            let Ok(all) = self.full_pose.estimate_visible(&k, &refit_px, &refit_on, &est.cam_T_grip)
                            else {
                                continue;
                            };
                            let mut geo = 0.0;
                            for j in (0..n).filter(|&j| refit_on[j]) {
                                match k.project(&(all.cam_T_grip * self.p_grip[j])) {
                                    Ok(p) => geo += (p - refit_px[j]).norm_squared(),
                                    Err(_) => geo = f64::INFINITY,
                                }
                            }
                            let mean = logs.iter().sum::<f64>() / logs.len() as f64;
                            let sizes: f64 = logs.iter().map(|d| (d - mean) * (d - mean)).sum();
                            scored.push((unmatched, geo, sizes, assignment, all.cam_T_grip));
                        }
                    }
                }
            }
            // Every marker matched: any other assignment matching every
            // marker has this basis matched too, so it is among these; the
            // later bases could add only worse ranked ones.
            if scored.iter().any(|h| h.0 == 0) {
                break;
            }
        }
        // The geometry's noise: SIGMA_PX, or what the best fit leaves per
        // degree of freedom if more (a model a few per cent off leaves
        // pixels, and then the sizes must tell the assignments apart).
        let fewest = scored.iter().map(|h| h.0).min().unwrap_or(0);
        let best_fit = scored
            .iter()
            .filter(|h| h.0 == fewest)
            .map(|h| {
                // Four or more matched (so at least 2).
                let dof = (2 * (n - h.0)).saturating_sub(6);
                if dof > 0 {
                    h.1 / dof as f64
                } else {
                    0.0
                }
            })
            .fold(f64::INFINITY, f64::min);
        let sigma2 = (SIGMA_PX * SIGMA_PX).max(if best_fit.is_finite() { best_fit } else { 0.0 });
        // Ranked by markers unmatched first.
        let rank = |h: &(usize, f64, f64, Vec<Option<usize>>, Isometry3<f64>)| {
            h.0 as f64 * RANK + h.1 / sigma2 + h.2 / (SIGMA_LOG_AREA * SIGMA_LOG_AREA)
        };
        let mut ranked: Vec<(f64, &Vec<Option<usize>>, &Isometry3<f64>)> =
            scored.iter().map(|h| (rank(h), &h.3, &h.4)).collect();
        ranked.sort_by(|x, y| x.0.total_cmp(&y.0));
        let Some((best, assignment, pose)) = ranked.first() else { return Identity::None };
        let rival = ranked.iter().skip(1).find(|(_, a, _)| a != assignment);
        match rival {
            Some((s, _, _)) if *s < best + AMBIGUITY_GAP => Identity::Ambiguous,
            _ => Identity::Found((*assignment).clone(), **pose),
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
        // The dots' apparent size: each printed radius over its depth (the
        // fitted pose), times a scale common to all (focal length, tilt)
        // from the seen ones.
        let pose = self.cameras[c].cam_T_grip;
        let depth = |j: usize| pose.map(|p| (p * self.p_grip[j]).z).filter(|z| *z > 0.0);
        let mut scales = [0.0f64; 64];
        let mut m = 0;
        for (j, t) in self.cameras[c].tracks.iter().enumerate().filter(|(_, t)| t.seen && t.r_px > 0.0) {
            if let (Some(z), true) = (depth(j), m < scales.len()) {
                scales[m] = t.r_px * z / self.radii[j];
                m += 1;
            }
        }
        scales[..m].sort_by(f64::total_cmp);
        let scale = (m > 0).then(|| scales[m / 2]);
        let mut predicted = std::mem::take(&mut self.predicted);
        let expects = self.cameras[c].expects;
        self.stats.expected += usize::from(expects);
        for j in 0..n {
            let t = self.cameras[c].tracks[j];
            let expected_r = match (scale, depth(j)) {
                (Some(s), Some(z)) => s * self.radii[j] / z,
                _ => t.r_px,
            };
            // The controller's expected motion, else constant velocity (a
            // marker just acquired: its motion not known, a wider reach).
            let (v, reach) = match expects {
                true => (self.cameras[c].motion[j], 0.5 * self.cameras[c].motion[j].norm()),
                false => {
                    let v = if t.seen { t.velocity } else { drift };
                    (v, v.norm() + if t.fresh { FRESH_REACH } else { 0.0 })
                }
            };
            predicted[j] = t.pixel + v;
            let half = (2.0 * t.r_px.max(3.0) + reach + 3.0 + 6.0 * t.lost_for as f64).min(MAX_HALF).ceil() as i64;
            let mut window = std::mem::take(&mut self.window);
            window.x0 = predicted[j].x.round() as i64 - half;
            window.y0 = predicted[j].y.round() as i64 - half;
            window.width = (2 * half + 1) as usize;
            window.height = window.width;
            imager.read(c, &mut window, rng)?;
            // A blob of another size is another dot (coded sizes), or
            // something else: not this marker.
            let fits = |d: &DotDetection| {
                let r = (d.area_px / std::f64::consts::PI).sqrt();
                expected_r <= 0.0 || (-SHRINK_GATE..=SIZE_GATE).contains(&(r / expected_r).ln())
            };
            self.detections[j] = if t.seen && !t.fresh {
                detect_dot_in(&window, self.bright, &mut self.scratch).filter(|d| {
                    let ok = fits(d);
                    self.stats.ambiguous += usize::from(!ok);
                    ok
                })
            } else {
                // Lost, or just acquired: its window is wide and may hold
                // its neighbours; of every dot in it, the one of its size
                // nearest where it should be.
                let whole =
                    Frame { width: window.width, height: window.height, pixels: std::mem::take(&mut window.pixels) };
                let offset = Vector2::new(window.x0 as f64, window.y0 as f64);
                let (w, h) = (whole.width as f64, whole.height as f64);
                // A dot cut by the window's edge looks smaller than it is.
                let inside = |d: &DotDetection| {
                    let r = (d.area_px / std::f64::consts::PI).sqrt() + 2.0;
                    d.pixel.x > r && d.pixel.y > r && d.pixel.x < w - 1.0 - r && d.pixel.y < h - 1.0 - r
                };
                let found = find_dots(&whole, self.bright)
                    .into_iter()
                    .filter(inside)
                    .map(|d| DotDetection { pixel: d.pixel + offset, ..d })
                    .filter(fits)
                    .min_by(|a, b| (a.pixel - predicted[j]).norm().total_cmp(&(b.pixel - predicted[j]).norm()));
                window.pixels = whole.pixels;
                found
            };
            self.window = window;
        }
        // One blob for two markers, or a crossed pair: neither is trusted.
        for i in 0..n {
            for j in i + 1..n {
                let (Some(a), Some(b)) = (self.detections[i], self.detections[j]) else { continue };
                let r = self.cameras[c].tracks[i].r_px.max(self.cameras[c].tracks[j].r_px).max(1.0);
                let same = (a.pixel - b.pixel).norm() < r;
                // Crossing is judged on steady tracks only (a lost one's
                // prediction is rough: the pose fit judges it).
                let steady = |t: &Track| t.seen && !t.fresh;
                let both = steady(&self.cameras[c].tracks[i]) && steady(&self.cameras[c].tracks[j]);
                let own = (a.pixel - predicted[i]).norm() + (b.pixel - predicted[j]).norm();
                let crossed = (a.pixel - predicted[j]).norm() + (b.pixel - predicted[i]).norm();
                if same || (both && crossed < own) {
                    self.detections[i] = None;
                    self.detections[j] = None;
                    self.stats.ambiguous += 1;
                }
            }
        }
        self.check_geometry(c);
        let cam = &mut self.cameras[c];
        for j in 0..n {
            let t = &mut cam.tracks[j];
            match self.detections[j] {
                Some(d) => {
                    self.residual_sum += (d.pixel - predicted[j]).norm();
                    self.stats.detected += 1;
                    cam.tallies[j].found(cam.fit_px[j]);
                    // Found again: it moves as the others do, its own
                    // motion not known yet.
                    let (velocity, fresh) = if t.seen { (d.pixel - t.pixel, false) } else { (drift, true) };
                    self.stats.reacquired += usize::from(!t.seen);
                    t.velocity = velocity;
                    t.pixel = d.pixel;
                    t.r_px = (d.area_px / std::f64::consts::PI).sqrt();
                    t.seen = true;
                    t.lost_for = 0;
                    t.fresh = fresh;
                }
                None => {
                    if t.seen {
                        self.stats.lost += 1;
                        cam.tallies[j].lost();
                    }
                    // Where the pose fitted to the others puts it, else
                    // where it was predicted.
                    let fitted = cam.cam_T_grip.and_then(|pose| cam.k.project(&(pose * self.p_grip[j])).ok());
                    t.pixel = fitted.unwrap_or(predicted[j]);
                    t.seen = false;
                    t.lost_for += 1;
                }
            }
        }
        // None left to carry the others: start over from whole frames.
        if cam.tracks.iter().all(|t| !t.seen) {
            cam.acquired = false;
        }
        self.predicted = predicted;
        Ok(())
    }
}

impl Tracker {
    /// The markers' pose fitted to camera `c`'s detections (warm from the
    /// last cycle's). A marker found again must lie within `3 px + 3 rms`
    /// of the pose of those tracked steadily. Then over all: a detection
    /// off the fit by more than
    /// `max(3 px, 4 x the median residual)` is a wrong identity (a blob
    /// taken for another marker) and is dropped, the worst first, while
    /// more than four remain to tell which; four that do not fit are all
    /// dropped.
    fn check_geometry(&mut self, c: usize) {
        self.cameras[c].fit_px.iter_mut().for_each(|f| *f = f64::NAN);
        let Some(warm) = self.cameras[c].cam_T_grip else { return };
        let k = self.cameras[c].k;
        // Markers found again (or just acquired) must agree with the pose
        // of those tracked steadily: a least-squares fit over all would
        // spread a wrong one's error over the rest.
        for (j, d) in self.detections.iter().enumerate() {
            let t = &self.cameras[c].tracks[j];
            self.found[j] = d.is_some() && t.seen && !t.fresh;
            self.pixels[j] = d.map_or(Vector2::zeros(), |d| d.pixel);
        }
        // Most cycles every detection is steady: nothing to check, no fit.
        let found_again = self.detections.iter().zip(&self.found).any(|(d, steady)| d.is_some() && !steady);
        if found_again && self.found.iter().filter(|f| **f).count() >= vgrasp_core::pose::MIN_POINTS {
            if let Ok(est) = self.full_pose.estimate_visible(&k, &self.pixels, &self.found, &warm) {
                let gate = GEOMETRY_GATE_PX + 3.0 * est.rms_px;
                for j in 0..self.p_grip.len() {
                    let Some(d) = self.detections[j].filter(|_| !self.found[j]) else { continue };
                    let off =
                        k.project(&(est.cam_T_grip * self.p_grip[j])).map_or(f64::INFINITY, |px| (px - d.pixel).norm());
                    if !(off <= gate) {
                        self.detections[j] = None;
                        self.stats.ambiguous += 1;
                    }
                }
            }
        }
        loop {
            for (j, d) in self.detections.iter().enumerate() {
                self.found[j] = d.is_some();
                self.pixels[j] = d.map_or(Vector2::zeros(), |d| d.pixel);
            }
            let count = self.found.iter().filter(|f| **f).count();
            if count < vgrasp_core::pose::MIN_POINTS {
                return;
            }
            let Ok(est) = self.full_pose.estimate_visible(&k, &self.pixels, &self.found, &warm) else { return };
            let mut worst = (0usize, 0.0f64);
            let mut residuals = [0.0f64; 64];
            let mut m = 0;
            for j in (0..self.p_grip.len()).filter(|&j| self.found[j]) {
                let Ok(px) = k.project(&(est.cam_T_grip * self.p_grip[j])) else { return };
                let r = (px - self.pixels[j]).norm();
                if m < residuals.len() {
                    residuals[m] = r;
                    m += 1;
                }
                if r > worst.1 {
                    worst = (j, r);
                }
            }
            residuals[..m].sort_by(f64::total_cmp);
            // Four leave two degrees of freedom: their residuals share one
            // outlier's error, so no median can judge them; 3 px flat.
            let gate = if count > vgrasp_core::pose::MIN_POINTS {
                GEOMETRY_GATE_PX.max(4.0 * residuals[m / 2])
            } else {
                GEOMETRY_GATE_PX
            };
            if worst.1 > gate {
                if count > vgrasp_core::pose::MIN_POINTS {
                    self.detections[worst.0] = None;
                    self.stats.ambiguous += 1;
                    continue;
                }
                // Four that do not fit one pose, and no way to tell which
                // is wrong: none is servoed on.
                self.detections.iter_mut().for_each(|d| *d = None);
                self.stats.ambiguous += 1;
                return;
            }
            let cam = &mut self.cameras[c];
            cam.cam_T_grip = Some(est.cam_T_grip);
            for (j, fit) in cam.fit_px.iter_mut().enumerate() {
                if self.found[j] {
                    *fit = k
                        .project(&(est.cam_T_grip * self.p_grip[j]))
                        .map_or(f64::NAN, |px| (px - self.pixels[j]).norm());
                }
            }
            return;
        }
    }
}

enum Identity {
    Found(Vec<Option<usize>>, Isometry3<f64>),
    Ambiguous,
    None,
}

/// The identity search's bases: every four markers spanning at least a
/// quarter of the most volume any four span (or, all coplanar, of the
/// most area), the widest first, at most 15. Empty with fewer than four.
fn spread_bases(p: &[Point3<f64>]) -> Vec<[usize; 4]> {
    let n = p.len();
    let mut all = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                for d in c + 1..n {
                    let (u, v, w) = (p[b] - p[a], p[c] - p[a], p[d] - p[a]);
                    let volume = u.cross(&v).dot(&w).abs();
                    let area = u.cross(&v).norm() + u.cross(&w).norm() + v.cross(&w).norm();
                    all.push((volume, area, [a, b, c, d]));
                }
            }
        }
    }
    let max_volume = all.iter().map(|x| x.0).fold(0.0, f64::max);
    let max_area = all.iter().map(|x| x.1).fold(0.0, f64::max);
    // Coplanar markers (no volume to speak of): by area.
    let flat = max_volume <= 1e-6 * max_area.powf(1.5);
    let size = |x: &(f64, f64, [usize; 4])| if flat { x.1 } else { x.0 };
    let best = if flat { max_area } else { max_volume };
    all.retain(|x| size(x) >= 0.25 * best && best > 0.0);
    all.sort_by(|x, y| size(y).total_cmp(&size(x)));
    all.into_iter().take(15).map(|x| x.2).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, UnitQuaternion, Vector3};

    /// Discs drawn by 4x4 supersampling, no noise: an imager that is not
    /// the world's renderer.
    struct Discs {
        size: (usize, usize),
        /// Centre and radius, px; `None`: not in this image.
        dots: Vec<Option<(Vector2<f64>, f64)>>,
        t_s: f64,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("never")]
    struct Never;

    impl Imager for Discs {
        type Error = Never;
        fn cameras(&self) -> usize {
            1
        }
        fn size(&self, _: usize) -> (usize, usize) {
            self.size
        }
        fn expose<R: Rng + ?Sized>(&mut self, _: &mut R) -> Result<(), Never> {
            self.t_s += 0.1;
            Ok(())
        }
        fn taken_s(&self, _: usize) -> f64 {
            self.t_s
        }
        fn read<R: Rng + ?Sized>(&mut self, _: usize, w: &mut Patch, _: &mut R) -> Result<(), Never> {
            w.pixels.clear();
            for r in 0..w.height {
                for c in 0..w.width {
                    let (u, v) = w.centre(c, r);
                    let mut cover: f64 = 0.0;
                    for (centre, radius) in self.dots.iter().flatten() {
                        for s in 0..16 {
                            let du = (s % 4) as f64 / 4.0 - 0.375;
                            let dv = (s / 4) as f64 / 4.0 - 0.375;
                            if (Vector2::new(u + du, v + dv) - centre).norm() <= *radius {
                                cover += 1.0 / 16.0;
                            }
                        }
                    }
                    w.pixels.push((40.0 + 180.0 * cover.min(1.0)).round() as u8);
                }
            }
            Ok(())
        }
    }

    fn tetrahedron() -> Vec<Point3<f64>> {
        let h = 0.05;
        vec![Point3::new(h, h, h), Point3::new(h, -h, -h), Point3::new(-h, h, -h), Point3::new(-h, -h, h)]
    }

    const RADII: [f64; 4] = [0.005, 0.0065, 0.004, 0.0075];

    fn k() -> Intrinsics {
        Intrinsics::new(800.0, 800.0, 160.0, 120.0, 320.0, 240.0).unwrap()
    }

    /// The dots of the markers at `cam_T_grip` (facing the camera).
    fn dots_at(cam_T_grip: &Isometry3<f64>) -> Vec<Option<(Vector2<f64>, f64)>> {
        tetrahedron()
            .iter()
            .zip(RADII)
            .map(|(p, r)| {
                let p = cam_T_grip * p;
                Some((k().project(&p).unwrap(), 800.0 * r / p.z))
            })
            .collect()
    }

    fn pose(t: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Vector3::new(0.02 * t, -0.01 * t, 1.0).into(),
            UnitQuaternion::from_euler_angles(0.3, -0.2 + 0.02 * t, 0.4),
        )
    }

    fn step(tracker: &mut Tracker, imager: &mut Discs, cycle: usize) {
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        imager.dots = dots_at(&pose(cycle as f64));
        imager.expose(&mut rng).unwrap();
        tracker.update(imager, &mut rng).unwrap();
    }

    fn assert_on_truth(tracker: &Tracker, cycle: usize, except: &[usize]) {
        let truth = dots_at(&pose(cycle as f64));
        let obs = tracker.observation(0);
        for (j, d) in truth.iter().enumerate() {
            if except.contains(&j) {
                assert!(!obs.visibility[j].is_visible(), "cycle {cycle}: marker {j} should be lost");
                continue;
            }
            assert!(
                obs.visibility[j].is_visible(),
                "cycle {cycle}: marker {j} lost: {:?} truth {truth:?} stats {:?}",
                obs,
                tracker.stats()
            );
            let e = (obs.pixels[j] - d.unwrap().0).norm();
            assert!(e < 0.05, "cycle {cycle}: marker {j} {e} px off");
        }
    }

    #[test]
    fn acquires_with_identity_and_tracks_through_a_one_cycle_dropout() {
        let mut imager = Discs { size: (320, 240), dots: vec![], t_s: 0.0 };
        let mut tracker = Tracker::new(&tetrahedron(), &RADII, true, &[k()]).unwrap();
        for cycle in 0..10 {
            let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
            imager.dots = dots_at(&pose(cycle as f64));
            if cycle == 5 {
                // Marker 2 drops out for one cycle.
                imager.dots[2] = None;
            }
            imager.expose(&mut rng).unwrap();
            tracker.update(&mut imager, &mut rng).unwrap();
            assert_on_truth(&tracker, cycle, if cycle == 5 { &[2] } else { &[] });
        }
        let s = tracker.stats();
        assert_eq!((s.acquisitions, s.lost, s.reacquired, s.ambiguous), (1, 1, 1, 0), "{s:?}");
        assert_eq!(s.detected, 10 * 4 - 1);
    }

    /// A jump the controller expects is followed; at constant velocity it
    /// is lost. The dots stand still for three cycles, then jump by about
    /// 36 px (the motion of two cycles of `pose` at once): three times the
    /// window a still dot is sought in. Told each dot's motion, the
    /// tracker finds every dot on its truth in its window; not told (or
    /// told with the wrong length, or for a camera it does not have: both
    /// ignored), it loses them all and must read the whole frame. Nor is
    /// an expectation used for an image delivered again.
    #[test]
    fn a_jump_the_controller_expects_is_followed_and_lost_without() {
        let jump = |told: Option<usize>| {
            let mut imager = Discs { size: (320, 240), dots: vec![], t_s: 0.0 };
            let mut tracker = Tracker::new(&tetrahedron(), &RADII, true, &[k()]).unwrap();
            let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
            for _ in 0..3 {
                imager.dots = dots_at(&pose(0.0));
                imager.expose(&mut rng).unwrap();
                tracker.update(&mut imager, &mut rng).unwrap();
                assert_on_truth(&tracker, 0, &[]);
            }
            let (from, to) = (dots_at(&pose(0.0)), dots_at(&pose(2.0)));
            let motion: Vec<Vector2<f64>> = from.iter().zip(&to).map(|(a, b)| b.unwrap().0 - a.unwrap().0).collect();
            assert!(motion.iter().all(|m| m.norm() > 30.0), "{motion:?}");
            if let Some(n) = told {
                tracker.expect(0, &motion[..n]);
                tracker.expect(5, &motion);
            }
            imager.dots = to;
            imager.expose(&mut rng).unwrap();
            tracker.update(&mut imager, &mut rng).unwrap();
            tracker
        };
        // The image delivered again (taken at the same time): the
        // expectation is not of it.
        let mut imager = Discs { size: (320, 240), dots: dots_at(&pose(0.0)), t_s: 0.0 };
        let mut tracker = Tracker::new(&tetrahedron(), &RADII, true, &[k()]).unwrap();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        for exposed in [true, false] {
            if exposed {
                imager.expose(&mut rng).unwrap();
            }
            tracker.expect(0, &[Vector2::new(30.0, 0.0); 4]);
            tracker.update(&mut imager, &mut rng).unwrap();
            assert_on_truth(&tracker, 0, &[]);
        }
        assert_eq!(tracker.stats().expected, 0);
        let followed = jump(Some(4));
        assert_on_truth(&followed, 2, &[]);
        let s = followed.stats();
        assert_eq!((s.expected, s.lost, s.acquisitions), (1, 0, 1), "{s:?}");
        assert!(s.mean_residual_px < 0.05, "{s:?}");
        // Not told: every window misses, and the whole frame finds them again.
        for lost in [jump(None), jump(Some(3))] {
            let s = lost.stats();
            assert_eq!((s.expected, s.lost, s.acquisitions), (0, 4, 2), "{s:?}");
        }
    }

    /// Six corners of a cube, dots a quarter bigger each (the scripts' bracket).
    fn cube() -> (Vec<Point3<f64>>, Vec<f64>) {
        let h = 0.03;
        let p = vec![
            Point3::new(h, h, h),
            Point3::new(h, -h, -h),
            Point3::new(-h, h, -h),
            Point3::new(-h, -h, h),
            Point3::new(h, h, -h),
            Point3::new(-h, -h, -h),
        ];
        (p, (0..6).map(|j| 0.004 * 1.25f64.powi(j)).collect())
    }

    /// `markers` at `pose(cycle)`, dots `j` and `k` traded (centres only).
    fn cube_dots(cycle: usize, trade: Option<(usize, usize)>) -> Vec<Option<(Vector2<f64>, f64)>> {
        let (p, radii) = cube();
        // A third of the tetrahedron tests' motion: 5 px a cycle, a third of
        // the nearest dots' spacing.
        let at = pose(cycle as f64 / 3.0);
        let mut dots: Vec<Option<(Vector2<f64>, f64)>> = p
            .iter()
            .zip(&radii)
            .map(|(p, r)| {
                let p = at * UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0) * p;
                Some((k().project(&p).unwrap(), 800.0 * r / p.z))
            })
            .collect();
        if let Some((a, b)) = trade {
            let (da, db) = (dots[a].unwrap(), dots[b].unwrap());
            dots[a] = Some((db.0, da.1));
            dots[b] = Some((da.0, db.1));
        }
        dots
    }

    #[test]
    fn a_swapped_pair_is_detected_not_servoed_on() {
        // Markers 0 and 2 (4 and 6.25 mm) trade places within a cycle: each
        // window now holds a dot of the wrong size, and neither is taken.
        let (p, radii) = cube();
        let mut imager = Discs { size: (320, 240), dots: vec![], t_s: 0.0 };
        let mut tracker = Tracker::new(&p, &radii, true, &[k()]).unwrap();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        for cycle in 0..6 {
            imager.dots = cube_dots(cycle, (cycle == 4).then_some((0, 2)));
            imager.expose(&mut rng).unwrap();
            tracker.update(&mut imager, &mut rng).unwrap();
            let visible: Vec<bool> = tracker.observation(0).visibility.iter().map(|v| v.is_visible()).collect();
            let want = if cycle == 4 { [false, true, false, true, true, true] } else { [true; 6] };
            assert_eq!(visible, want, "cycle {cycle}");
        }
        let s = tracker.stats();
        assert!(s.ambiguous >= 2 && s.reacquired == 2, "{s:?}");
    }

    #[test]
    fn a_dot_off_the_pose_is_not_taken_for_a_lost_marker() {
        // Marker 3 hidden for two cycles, and a dot of its size (a
        // reflection, a stray mark) 6 px from where it should be: its wide
        // window finds it, but the pose fitted to all six leaves it off.
        let (p, radii) = cube();
        let mut imager = Discs { size: (320, 240), dots: vec![], t_s: 0.0 };
        let mut tracker = Tracker::new(&p, &radii, true, &[k()]).unwrap();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        for cycle in 0..7 {
            let mut dots = cube_dots(cycle, None);
            if cycle == 3 || cycle == 4 {
                let (centre, r) = dots[3].unwrap();
                dots[3] = None;
                if cycle == 4 {
                    dots.push(Some((centre + Vector2::new(6.0, 0.0), r)));
                }
            }
            imager.dots = dots;
            imager.expose(&mut rng).unwrap();
            tracker.update(&mut imager, &mut rng).unwrap();
            let obs = tracker.observation(0);
            let truth = cube_dots(cycle, None)[3].unwrap().0;
            match cycle {
                3 | 4 => assert!(!obs.visibility[3].is_visible(), "cycle {cycle}: {:?}", obs.pixels[3]),
                _ => assert!(obs.visibility[3].is_visible() && (obs.pixels[3] - truth).norm() < 0.05, "cycle {cycle}"),
            }
        }
        assert!(tracker.stats().ambiguous >= 1, "{:?}", tracker.stats());
    }

    #[test]
    fn four_dots_that_fit_no_pose_are_all_refused() {
        // With four markers a dot off its rigid place (14 px, inside its
        // window) cannot be told from the others: none is servoed on, and
        // the next cycle starts over from the whole frame. (The fit
        // absorbs a 10 px one below the 3 px gate: four markers check
        // little.)
        let mut imager = Discs { size: (320, 240), dots: vec![], t_s: 0.0 };
        let mut tracker = Tracker::new(&tetrahedron(), &RADII, true, &[k()]).unwrap();
        for cycle in 0..4 {
            step(&mut tracker, &mut imager, cycle);
            assert_eq!(tracker.observation(0).visible_count(), 4, "cycle {cycle}");
        }
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        let mut dots = dots_at(&pose(4.0));
        let (centre, r) = dots[1].unwrap();
        dots[1] = Some((centre + Vector2::new(14.0, 0.0), r));
        imager.dots = dots;
        imager.expose(&mut rng).unwrap();
        tracker.update(&mut imager, &mut rng).unwrap();
        assert_eq!(tracker.observation(0).visible_count(), 0);
        assert!(tracker.stats().ambiguous >= 1, "{:?}", tracker.stats());
        step(&mut tracker, &mut imager, 5);
        assert_on_truth(&tracker, 5, &[]);
        assert_eq!(tracker.stats().acquisitions, 2);
    }

    #[test]
    fn alike_dots_on_a_symmetric_layout_give_no_identity() {
        let mut imager = Discs { size: (320, 240), dots: vec![], t_s: 0.0 };
        let mut tracker = Tracker::new(&tetrahedron(), &[0.005; 4], true, &[k()]).unwrap();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        imager.dots = dots_at(&pose(0.0)).into_iter().map(|d| d.map(|(c, _)| (c, 4.0))).collect();
        imager.expose(&mut rng).unwrap();
        tracker.update(&mut imager, &mut rng).unwrap();
        assert_eq!(tracker.observation(0).visible_count(), 0);
        assert_eq!(tracker.stats().ambiguous, 1);
    }

    #[test]
    fn bad_dots_are_refused() {
        assert!(Tracker::new(&tetrahedron(), &[0.005; 3], true, &[k()]).is_err());
        assert!(Tracker::new(&tetrahedron(), &[0.005, 0.005, f64::NAN, 0.005], true, &[k()]).is_err());
        assert!(Tracker::new(&tetrahedron()[..3], &[0.005; 3], true, &[k()]).is_err());
    }
}
