//! Tracking AprilTags from cycle to cycle: windows where the tags are
//! expected, their edges refined there, the decoder on a whole frame only
//! now and then, and the layout of the tags checked by one pose fit
//! ([`TagTracker`]'s doc). Finding tags in one frame is [`crate::tags`]'s.

use crate::tag_edges::{code_mask, refine};
use crate::tags::{TagDetection, TagDetector};
use crate::track::{Tally, TrackError, TrackStats};
use nalgebra::{Isometry3, Point3, Vector2};
use rand::Rng;
use vgrasp_core::camera::Intrinsics;
use vgrasp_core::image::{Frame, Patch};
use vgrasp_core::pose::{PoseEstimator, PoseSettings};
use vgrasp_core::signals::{Imager, Observation, Visibility};

/// Tracking AprilTags through the images of an [`Imager`]: tag `t`'s
/// corners are markers `4t .. 4t + 3`, so identity is the tag's id and
/// there is no search.
///
/// ```text
/// every tag seen last cycle, its corners predicted where the controller
///   expects them (last + m_j, Sensor::expect), or without an expectation
///   at constant velocity (last + (last - previous)):
///   1. its edges (crate::tag_edges) in a window holding the predicted
///      square grown by 1.5 cells and 2 px: the corners where the fitted
///      edges meet, taken if its code reads there
///   2. else the decoder in a square window around the prediction, grown
///      by a quarter of the tag's extent, its motion and 8 px, its side
///      rounded up to 32 px and kept inside the frame; the tag sought
///      there by its id, and taken only with its white border (a cell
///      past its corners, and a pixel) inside the window: a tag the
///      window cuts decodes with its corners pixels off
/// a tag unseen while others are tracked: sought the same way (edges,
///   then decoder) where the pose fitted to the others' corners last cycle
///   puts it, moved by the controller's expectation (or the others' mean
///   motion); not found there, it stays unseen
/// otherwise (no tag seen, or a tracked tag in neither window), and every
///   WHOLE_FRAME_EVERY cycles while a tag is unseen: the whole frame,
///   every tag (the decoder)
/// ```
///
/// A steady cycle (every tag found by its edges) allocates nothing.
///
/// A tag not found this cycle leaves its four markers unseen (the law
/// drops their rows) until it is found again.
///
/// **Consistency.** An id is only as sure as its decoding (the detector
/// study read one tag in 36,000 as another), and a tag stuck on the wrong
/// face reads right but lies: so when two or more tags are found, one pose
/// is fitted to all their corners (warm from last cycle's fit, or the first tag's own pose). If
/// it misses a corner by more than the layout gate ([`TAG_GATE_PX`], or
/// [`TAG_GATE_OF_SPREAD`] of the corners' spread: a model a few per cent
/// off leaves that much, and no tag is wrong for it), the tag whose leaving
/// out fits the rest best is dropped, while three or more remain; two that
/// disagree cannot say which is wrong, and both are dropped as ambiguous
/// (counted in `ambiguous`), not servoed on.
#[derive(Debug)]
pub struct TagTracker {
    ids: Vec<u16>,
    cameras: Vec<TagCamera>,
    observations: Vec<Observation>,
    stats: TrackStats,
    residual_sum: f64,
    residual_count: usize,
    /// Each tag's pose from its own four corners (a warm start).
    tag_poses: Vec<PoseEstimator>,
    /// The pose from every corner found (the consistency check).
    all_poses: PoseEstimator,
    /// The cameras' nominal intrinsics.
    intrinsics: Vec<Intrinsics>,
    /// A consistency check's corners and which of them are in it.
    pixels: Vec<Vector2<f64>>,
    included: Vec<bool>,
    /// Each tag's code ([`crate::tag_edges::code_mask`]).
    masks: Vec<u64>,
    /// Tags found in their windows by their edges, and by the decoder.
    by_edges: usize,
    by_decoder: usize,
    /// Each tag's corners (gripper frame, nominal).
    corners: Vec<Point3<f64>>,
    /// A cycle's detections, and the consistency check's tags (tag index,
    /// detection index) and those left when one is left out: kept, so a
    /// steady cycle allocates nothing.
    found: Vec<TagDetection>,
    ours: Vec<(usize, usize)>,
    rest: Vec<(usize, usize)>,
}

/// While a tag is unseen and others are tracked, the whole frame is read
/// every this many cycles (it is sought in a window where the others' pose
/// puts it in between).
pub const WHOLE_FRAME_EVERY: usize = 10;

/// The distance of a corner from the pose fitted to all the tags found
/// together past which they are not one rigid layout, px, or
/// [`TAG_GATE_OF_SPREAD`] of the corners' RMS spread if more (their
/// corners' errors are 0.05-0.9 px RMS over the detector study, and a
/// corner under an occluder's rim came out 2 px off in a test; a tag in
/// another's place is off by its spacing).
pub const TAG_GATE_PX: f64 = 3.0;

/// The layout gate's part that grows with the tags' image: the nominal
/// intrinsics a few per cent off leave each corner off the fit in
/// proportion to the pattern's size, and that is no wrong tag.
pub const TAG_GATE_OF_SPREAD: f64 = 0.15;

/// The layout gate for the corners `pixels[j]` where `included[j]`:
/// `max(TAG_GATE_PX, TAG_GATE_OF_SPREAD x their RMS spread)`, px.
fn layout_gate(pixels: &[Vector2<f64>], included: &[bool]) -> f64 {
    let (mut sum, mut count) = (Vector2::zeros(), 0usize);
    for (p, _) in pixels.iter().zip(included).filter(|(_, &inc)| inc) {
        sum += p;
        count += 1;
    }
    if count == 0 {
        return TAG_GATE_PX;
    }
    let centroid = sum / count as f64;
    let spread2 =
        pixels.iter().zip(included).filter(|(_, &inc)| inc).map(|(p, _)| (p - centroid).norm_squared()).sum::<f64>();
    TAG_GATE_PX.max(TAG_GATE_OF_SPREAD * (spread2 / count as f64).sqrt())
}

#[derive(Debug)]
struct TagCamera {
    detector: TagDetector,
    frame: Patch,
    /// The windows' detectors, by side (made on first use).
    window_detectors: Vec<(usize, TagDetector)>,
    /// A window's pixels, reused.
    window: Patch,
    /// Each tag seen last cycle.
    seen: Vec<bool>,
    /// Each tag seen at some cycle of this run.
    ever: Vec<bool>,
    /// Each tag seen the cycle before last too.
    seen_before: Vec<bool>,
    /// Each marker's pixel the cycle before last.
    previous: Vec<Vector2<f64>>,
    /// Any tag found since the run began.
    acquired: bool,
    /// The gripper's pose fitted to the tags found last cycle, while some
    /// tag was not (where the missing ones are sought).
    pose: Option<Isometry3<f64>>,
    /// Cycles since the whole frame was last read.
    since_whole: usize,
    /// The controller's expectation of the next image: each corner's
    /// motion, px ([`TagTracker::expect`]), while `expects`.
    motion: Vec<Vector2<f64>>,
    expects: bool,
    /// The pose fitted to every corner found last cycle (the next fit's
    /// warm start).
    fitted: Option<Isometry3<f64>>,
    /// Each corner's distance from this cycle's pose fit, px (NaN: not
    /// found), and its counts over the run.
    fit_px: Vec<f64>,
    tallies: Vec<Tally>,
}

impl TagCamera {
    /// How far marker `j` of tag `t` (seen last cycle) is predicted to
    /// move: the controller's expectation, else its motion last cycle
    /// (none the cycle it was first seen). `obs`: this camera's last
    /// observation.
    fn step(&self, obs: &Observation, t: usize, j: usize) -> Vector2<f64> {
        match (self.expects, self.seen_before[t]) {
            (true, _) => self.motion[j],
            (false, true) => obs.pixels[j] - self.previous[j],
            (false, false) => Vector2::zeros(),
        }
    }
}

impl TagTracker {
    /// A tracker of the tags `ids`, tag `t`'s corners the markers `4t .. 4t
    /// + 3` at `corners[4t .. 4t + 4]` (gripper frame, nominal), in cameras
    /// of nominal intrinsics `intrinsics` (their image sizes the frames').
    pub fn new(ids: &[u16], corners: &[Point3<f64>], intrinsics: &[Intrinsics]) -> Result<Self, TrackError> {
        if ids.is_empty() {
            return Err(TrackError::Markers("no tags to track".into()));
        }
        if let Some((i, id)) = ids.iter().enumerate().find(|(i, id)| ids[..*i].contains(id)) {
            return Err(TrackError::Markers(format!("tag {i} repeats id {id}: each tag's id must be its own")));
        }
        if corners.len() != 4 * ids.len() {
            return Err(TrackError::Markers(format!("{} corners for {} tags: 4 a tag", corners.len(), ids.len())));
        }
        let pose = |points: &[Point3<f64>]| {
            PoseEstimator::new(points, PoseSettings::default()).map_err(|e| TrackError::Markers(e.to_string()))
        };
        let masks = ids
            .iter()
            .map(|&id| {
                code_mask(id)
                    .ok_or_else(|| TrackError::Markers(format!("tag id {id} is not of family 36h11 (0..=586)")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let tag_poses = corners.chunks_exact(4).map(pose).collect::<Result<Vec<_>, _>>()?;
        let all_poses = pose(corners)?;
        let cameras = intrinsics
            .iter()
            .map(|k| (k.width as usize, k.height as usize))
            .map(|(w, h)| {
                let detector = TagDetector::new(w, h).map_err(|e| TrackError::Markers(e.to_string()))?;
                Ok(TagCamera {
                    detector,
                    frame: Patch::filled(0, 0, w, h, 0),
                    window_detectors: Vec::new(),
                    window: Patch::filled(0, 0, 0, 0, 0),
                    seen: vec![false; ids.len()],
                    ever: vec![false; ids.len()],
                    seen_before: vec![false; ids.len()],
                    previous: vec![Vector2::zeros(); 4 * ids.len()],
                    acquired: false,
                    pose: None,
                    since_whole: 0,
                    motion: vec![Vector2::zeros(); 4 * ids.len()],
                    expects: false,
                    fitted: None,
                    fit_px: vec![f64::NAN; 4 * ids.len()],
                    tallies: vec![Tally::default(); 4 * ids.len()],
                })
            })
            .collect::<Result<Vec<_>, TrackError>>()?;
        Ok(TagTracker {
            observations: vec![Observation::new(4 * ids.len()); cameras.len()],
            ids: ids.to_vec(),
            cameras,
            stats: TrackStats::default(),
            residual_sum: 0.0,
            residual_count: 0,
            tag_poses,
            all_poses,
            intrinsics: intrinsics.to_vec(),
            pixels: vec![Vector2::zeros(); corners.len()],
            included: vec![false; corners.len()],
            masks,
            by_edges: 0,
            by_decoder: 0,
            corners: corners.to_vec(),
            found: Vec::with_capacity(ids.len()),
            ours: Vec::with_capacity(ids.len()),
            rest: Vec::with_capacity(ids.len()),
        })
    }

    /// Drops from `found` (camera `c`'s detections) the tags that do not fit
    /// one pose with the rest (the type's doc).
    fn keep_consistent(&mut self, c: usize, found: &mut Vec<TagDetection>) {
        // Each of our tags found: (tag index, its detection's index).
        let mut ours = std::mem::take(&mut self.ours);
        let mut rest = std::mem::take(&mut self.rest);
        ours.clear();
        ours.extend(
            self.ids.iter().enumerate().filter_map(|(t, id)| found.iter().position(|d| d.id == *id).map(|i| (t, i))),
        );
        let k = self.intrinsics[c];
        while ours.len() >= 2 {
            // Most cycles the tags fit last cycle's pose: warm from it.
            let warm = self.cameras[c].fitted;
            if warm.and_then(|w| self.fit_worst(k, found, &ours, Some(w))).is_some_and(|worst| worst <= 1.0)
                || self.fit_worst(k, found, &ours, None).is_some_and(|worst| worst <= 1.0)
            {
                break;
            }
            if ours.len() == 2 {
                self.stats.ambiguous += 1;
                ours.clear();
                break;
            }
            // The tag whose leaving out fits the others best.
            let mut worst: Option<(usize, f64)> = None;
            for drop in 0..ours.len() {
                rest.clear();
                rest.extend((0..ours.len()).filter(|&i| i != drop).map(|i| ours[i]));
                let off = self.fit_worst(k, found, &rest, None).unwrap_or(f64::INFINITY);
                if worst.is_none_or(|(_, best)| off.total_cmp(&best).is_lt()) {
                    worst = Some((drop, off));
                }
            }
            match worst {
                Some((drop, _)) => {
                    ours.remove(drop);
                }
                None => break,
            }
        }
        let ids = &self.ids;
        found.retain(|d| ours.iter().any(|&(t, _)| ids[t] == d.id) || !ids.contains(&d.id));
        (self.ours, self.rest) = (ours, rest);
    }

    /// The largest distance of a corner of tags `tags` (tag index,
    /// detection index) from one pose fitted to them all, warm from
    /// `warm`, else from the first's own pose, over the layout's gate
    /// ([`layout_gate`]): over 1, they are not one rigid layout.
    fn fit_worst(
        &mut self,
        k: Intrinsics,
        found: &[TagDetection],
        tags: &[(usize, usize)],
        warm: Option<Isometry3<f64>>,
    ) -> Option<f64> {
        let (t0, i0) = tags[0];
        let warm = match warm {
            Some(w) => w,
            None => self.tag_poses[t0].estimate(&k, &found[i0].corners, None).ok()?.cam_T_grip,
        };
        self.included.iter_mut().for_each(|f| *f = false);
        for &(t, i) in tags {
            for (j, corner) in (4 * t..4 * t + 4).zip(&found[i].corners) {
                self.pixels[j] = *corner;
                self.included[j] = true;
            }
        }
        let est = self.all_poses.estimate_visible(&k, &self.pixels, &self.included, &warm).ok()?;
        let mut worst = 0.0f64;
        for (j, p) in self.corners.iter().enumerate().filter(|(j, _)| self.included[*j]) {
            let off = k.project(&(est.cam_T_grip * p)).map_or(f64::INFINITY, |px| (px - self.pixels[j]).norm());
            worst = worst.max(off);
        }
        Some(worst / layout_gate(&self.pixels, &self.included))
    }

    /// Forgets what was seen: the next update starts the run afresh.
    pub fn reset(&mut self) {
        for cam in &mut self.cameras {
            cam.seen.iter_mut().for_each(|s| *s = false);
            cam.ever.iter_mut().for_each(|s| *s = false);
            cam.seen_before.iter_mut().for_each(|s| *s = false);
            cam.acquired = false;
            cam.pose = None;
            cam.since_whole = 0;
            cam.expects = false;
            cam.fitted = None;
        }
    }

    /// The counts so far (`mean_residual_px`: the mean distance of a
    /// corner from its prediction, the controller's expectation or at
    /// constant velocity `last + (last - previous)`, over corners seen the
    /// cycle before and predicted so, as the dots' tracker measures it).
    pub fn stats(&self) -> TrackStats {
        let mut s = self.stats.clone();
        s.markers = self.cameras.iter().map(|cam| cam.tallies.iter().map(Tally::quality).collect()).collect();
        s.mean_residual_px =
            if self.residual_count > 0 { self.residual_sum / self.residual_count as f64 } else { f64::NAN };
        s
    }

    /// How the tags tracked in their windows were found so far: by their
    /// edges from the prediction ([`crate::tag_edges`]), and by the
    /// decoder (the edges not found, or the code not read).
    pub fn window_finds(&self) -> (usize, usize) {
        (self.by_edges, self.by_decoder)
    }

    /// The controller's expectation of camera `c`'s next image: each
    /// corner's motion from the last one, px (one per marker; another
    /// length, or a camera not tracked, is ignored). The next
    /// [`TagTracker::update`] predicts the corners there and forgets it.
    pub fn expect(&mut self, c: usize, motion: &[Vector2<f64>]) {
        if let Some(cam) = self.cameras.get_mut(c) {
            if motion.len() == cam.motion.len() && motion.iter().all(|m| m.iter().all(|x| x.is_finite())) {
                cam.motion.copy_from_slice(motion);
                cam.expects = true;
            }
        }
    }

    /// Camera `c`'s labelled pixels after the last [`TagTracker::update`].
    pub fn observation(&self, c: usize) -> &Observation {
        &self.observations[c]
    }

    /// Reads this cycle's whole frames from `imager` (already exposed) and
    /// updates every camera's observation.
    pub fn update<I: Imager, R: Rng + ?Sized>(&mut self, imager: &mut I, rng: &mut R) -> Result<(), I::Error> {
        for c in 0..self.cameras.len().min(imager.cameras()) {
            // An expectation is of the next image: not of the last one
            // delivered again (a camera with latency, as it starts).
            if imager.taken_s(c) == self.observations[c].t_s {
                self.cameras[c].expects = false;
            }
            let cam = &self.cameras[c];
            let all_seen = cam.seen.iter().all(|&s| s);
            let tracking = cam.seen.iter().any(|&s| s) && (all_seen || cam.since_whole + 1 < WHOLE_FRAME_EVERY);
            self.stats.expected += usize::from(cam.acquired && tracking && cam.expects);
            let windowed = match cam.acquired && tracking {
                true => self.in_windows(imager, c, rng)?,
                false => false,
            };
            let cam = &mut self.cameras[c];
            cam.since_whole += 1;
            let mut found = match windowed {
                true => std::mem::take(&mut self.found),
                false => {
                    cam.since_whole = 0;
                    imager.read(c, &mut cam.frame, rng)?;
                    let frame = Frame {
                        width: cam.frame.width,
                        height: cam.frame.height,
                        pixels: std::mem::take(&mut cam.frame.pixels),
                    };
                    // A frame the detector cannot take (its size is the
                    // camera's, so never): no tag this cycle.
                    let found = cam.detector.detect(&frame).unwrap_or_default();
                    cam.frame.pixels = frame.pixels;
                    found
                }
            };
            self.keep_consistent(c, &mut found);
            let cam = &mut self.cameras[c];
            let obs = &mut self.observations[c];
            obs.t_s = imager.taken_s(c);
            let first = !cam.acquired;
            for (t, id) in self.ids.iter().enumerate() {
                let markers = 4 * t..4 * t + 4;
                match found.iter().find(|d| d.id == *id) {
                    Some(d) => {
                        for (j, corner) in markers.zip(&d.corners) {
                            if cam.seen[t] && (cam.expects || cam.seen_before[t]) {
                                let predicted = obs.pixels[j] + cam.step(obs, t, j);
                                self.residual_sum += (corner - predicted).norm();
                                self.residual_count += 1;
                            }
                            cam.previous[j] = obs.pixels[j];
                            obs.pixels[j] = *corner;
                            obs.visibility[j] = Visibility::Visible;
                        }
                        self.stats.detected += 4;
                        if !cam.seen[t] && cam.ever[t] {
                            self.stats.reacquired += 1;
                        }
                        cam.seen_before[t] = cam.seen[t];
                        cam.seen[t] = true;
                        cam.ever[t] = true;
                    }
                    None => {
                        for j in markers {
                            obs.visibility[j] = Visibility::Hidden;
                            if cam.seen[t] {
                                cam.tallies[j].lost();
                            }
                        }
                        if cam.seen[t] {
                            self.stats.lost += 1;
                        }
                        cam.seen_before[t] = cam.seen[t];
                        cam.seen[t] = false;
                    }
                }
            }
            if first && cam.seen.iter().any(|&s| s) {
                cam.acquired = true;
                self.stats.acquisitions += 1;
            }
            cam.expects = false;
            self.found = found;
            self.fit_found(c);
            let cam = &mut self.cameras[c];
            for (j, tally) in cam.tallies.iter_mut().enumerate() {
                if cam.seen[j / 4] {
                    tally.found(cam.fit_px[j]);
                }
            }
        }
        Ok(())
    }

    /// One pose fitted to camera `c`'s corners found this cycle (warm from
    /// last cycle's, else the first tag's own pose): each corner's
    /// distance from it ([`TagTracker::fit_px`]), and, while some tag is
    /// unseen, where [`TagTracker::in_windows`] seeks it.
    fn fit_found(&mut self, c: usize) {
        let cam = &self.cameras[c];
        let k = self.intrinsics[c];
        let obs = &self.observations[c];
        let fitted = cam.seen.iter().position(|&s| s).and_then(|t0| {
            for (j, inc) in self.included.iter_mut().enumerate() {
                *inc = cam.seen[j / 4];
            }
            let mut fit = |warm: &Isometry3<f64>| {
                self.all_poses
                    .estimate_visible(&k, &obs.pixels, &self.included, warm)
                    .ok()
                    .filter(|e| e.rms_px <= layout_gate(&obs.pixels, &self.included))
                    .map(|e| e.cam_T_grip)
            };
            // Warm from last cycle's fit; after a jump (a fit that misses
            // the corners), from the first tag's own pose.
            cam.fitted.and_then(|last| fit(&last)).or_else(|| {
                let own = self.tag_poses[t0].estimate(&k, &obs.pixels[4 * t0..4 * t0 + 4], None).ok()?;
                fit(&own.cam_T_grip)
            })
        });
        let cam = &mut self.cameras[c];
        for (j, fit) in cam.fit_px.iter_mut().enumerate() {
            *fit = match fitted {
                Some(pose) if cam.seen[j / 4] => {
                    k.project(&(pose * self.corners[j])).map_or(f64::NAN, |px| (px - obs.pixels[j]).norm())
                }
                _ => f64::NAN,
            };
        }
        cam.fitted = fitted;
        cam.pose = fitted.filter(|_| !cam.seen.iter().all(|&s| s));
    }

    /// Camera `c`'s per-corner quality this cycle: each corner's distance
    /// from the pose fitted to every corner found, px (NaN where its tag
    /// was not found).
    pub fn fit_px(&self, c: usize) -> &[f64] {
        &self.cameras[c].fit_px
    }

    /// Each tag of camera `c` sought in a window around its predicted
    /// corners (the type's doc), into `self.found`; `false` when one is not
    /// found there, or its window would not fit in the frame: then the
    /// whole frame is read.
    fn in_windows<I: Imager, R: Rng + ?Sized>(
        &mut self,
        imager: &mut I,
        c: usize,
        rng: &mut R,
    ) -> Result<bool, I::Error> {
        let obs = &self.observations[c];
        let cam = &mut self.cameras[c];
        let (w, h) = cam.detector.size();
        let found = &mut self.found;
        found.clear();
        // The tracked corners' mean motion last cycle (carries the unseen).
        let (mut drift, mut moving) = (Vector2::zeros(), 0usize);
        for j in 0..obs.pixels.len() {
            if cam.seen[j / 4] && cam.seen_before[j / 4] {
                drift += obs.pixels[j] - cam.previous[j];
                moving += 1;
            }
        }
        let drift = if moving > 0 { drift / moving as f64 } else { drift };
        let k = self.intrinsics[c];
        for (t, &id) in self.ids.iter().enumerate() {
            let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
            let mut motion = 0.0f64;
            let mut predicted = [Vector2::zeros(); 4];
            let tracked = cam.seen[t];
            for (p, j) in predicted.iter_mut().zip(4 * t..4 * t + 4) {
                // Unseen: moved as expected, or as the others moved.
                let moved = if cam.expects { cam.motion[j] } else { drift };
                let (from, step) = match (tracked, &cam.pose) {
                    (true, _) => (obs.pixels[j], cam.step(obs, t, j)),
                    // Where the others' pose puts it.
                    (false, Some(pose)) => match k.project(&(pose * self.corners[j])) {
                        Ok(px) => (px, moved),
                        Err(_) => (Vector2::repeat(f64::NAN), moved),
                    },
                    (false, None) => (Vector2::repeat(f64::NAN), moved),
                };
                *p = from + step;
                lo = lo.inf(p);
                hi = hi.sup(p);
                motion = motion.max(step.norm());
            }
            if !tracked && !predicted.iter().all(|p| p.iter().all(|x| x.is_finite())) {
                continue;
            }
            // First its edges, in a window just holding their profiles.
            let cell = (0..4).map(|k| (predicted[(k + 1) % 4] - predicted[k]).norm()).fold(0.0, f64::max) / 8.0;
            let grow = 1.5 * cell + 2.0;
            let (x0, y0) = ((lo.x - grow).floor().max(0.0), (lo.y - grow).floor().max(0.0));
            let (x1, y1) = ((hi.x + grow).ceil().min(w as f64 - 1.0), (hi.y + grow).ceil().min(h as f64 - 1.0));
            if !(x1 > x0 && y1 > y0) {
                if tracked {
                    return Ok(false);
                }
                continue;
            }
            let window = &mut cam.window;
            (window.x0, window.y0) = (x0 as i64, y0 as i64);
            (window.width, window.height) = ((x1 - x0) as usize + 1, (y1 - y0) as usize + 1);
            imager.read(c, window, rng)?;
            if let Some(d) = refine(window, &predicted, id, self.masks[t]) {
                self.by_edges += 1;
                found.push(d);
                continue;
            }
            // Then the decoder, in a wider window.
            // Below, a tracked tag not found is lost: the whole frame is
            // read. An unseen one not found stays unseen.
            let extent = (hi - lo).max();
            let side = extent + 2.0 * (0.25 * extent + motion + 8.0);
            if !side.is_finite() {
                if tracked {
                    return Ok(false);
                }
                continue;
            }
            let side = (side / 32.0).ceil() as usize * 32;
            if side > w || side > h {
                if tracked {
                    return Ok(false);
                }
                continue;
            }
            let centre = (lo + hi) / 2.0;
            let place = |mid: f64, span: usize| (mid.round() as i64 - side as i64 / 2).clamp(0, (span - side) as i64);
            let window = &mut cam.window;
            (window.x0, window.y0, window.width, window.height) = (place(centre.x, w), place(centre.y, h), side, side);
            imager.read(c, window, rng)?;
            let at = match cam.window_detectors.iter().position(|(s, _)| *s == side) {
                Some(i) => i,
                None => match TagDetector::new(side, side) {
                    Ok(d) => {
                        cam.window_detectors.push((side, d));
                        cam.window_detectors.len() - 1
                    }
                    Err(_) => return Ok(false),
                },
            };
            let frame = Frame { width: side, height: side, pixels: std::mem::take(&mut window.pixels) };
            let detections = cam.window_detectors[at].1.detect(&frame).unwrap_or_default();
            window.pixels = frame.pixels;
            // A tag cut by the window's edge decodes with its corners off
            // (by pixels): its white border must lie inside the window.
            let whole_in_window = |d: &TagDetection| {
                let cell = (0..4).map(|k| (d.corners[(k + 1) % 4] - d.corners[k]).norm()).fold(0.0, f64::max) / 8.0;
                let reach = side as f64 - 1.0 - (cell + 1.0);
                d.corners.iter().all(|p| p.x >= cell + 1.0 && p.y >= cell + 1.0 && p.x <= reach && p.y <= reach)
            };
            let Some(mut d) = detections.into_iter().find(|d| d.id == id).filter(whole_in_window) else {
                if tracked {
                    return Ok(false);
                }
                continue;
            };
            let offset = Vector2::new(window.x0 as f64, window.y0 as f64);
            d.corners.iter_mut().for_each(|p| *p += offset);
            self.by_decoder += 1;
            found.push(d);
        }
        Ok(true)
    }
}
