//! The lab finds its own correspondences (paper section 4: "a large set of
//! point correspondences" gives the lab rig's epipolar geometry).
//!
//! Two sides, as in the rest of [`crate::grasp`]:
//!
//! * the **simulator** ([`photograph`]): the object carries a printed
//!   texture ([`crate::world::texture`]); each lab camera renders it;
//! * the **estimation** ([`match_lab`]), from the two frames alone:
//!   Shi-Tomasi corners, mutual-best ZNCC matches
//!   ([`crate::controller::features`]), then RANSAC on `F`
//!   ([`crate::projective::ransac`]) to find the wrong ones.
//!
//! The matches that agree with `F` join the object and gripper points in
//! the lab's reconstruction ([`super::GraspPlan::features`]).

use super::GraspError;
use crate::controller::features::{find_corners, match_corners, CornerSettings};
use crate::image::Frame;
use crate::projective::{ransac_fundamental, RansacSettings, StereoPoints};
use crate::scene::Object;
use crate::world::render::SensorModel;
use crate::world::texture::{render_texture, tiles_on_box, TextureSettings, Tile};
use crate::world::Sensor;
use nalgebra::Matrix3;
use rand::Rng;

/// How the lab photographs the object and matches what it sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabFeatures {
    /// The object's printed texture (simulator side).
    pub texture: TextureSettings,
    /// The lab cameras' blur and noise, grey levels (simulator side).
    pub sensor: SensorModel,
    /// The corner detector.
    pub corners: CornerSettings,
    /// Matches scoring below this ZNCC are dropped.
    pub min_zncc: f64,
    /// The correlation patch's half side, px (`2 r + 1` square).
    pub patch_radius: usize,
    /// The robust fit of `F`.
    pub ransac: RansacSettings,
}

impl Default for LabFeatures {
    /// The default texture, the default sensor (0.5 px blur, 1 grey level
    /// of read noise, shot noise), corners as [`CornerSettings::default`],
    /// ZNCC 0.8 over 17 x 17 patches, RANSAC at 1 px.
    fn default() -> Self {
        LabFeatures {
            texture: TextureSettings::default(),
            sensor: SensorModel::default(),
            corners: CornerSettings::default(),
            min_zncc: 0.8,
            patch_radius: 12,
            ransac: RansacSettings { threshold_px: 0.5, ..RansacSettings::default() },
        }
    }
}

/// What the lab cameras photographed, with the truth behind it (for tests
/// and studies only).
#[derive(Debug, Clone)]
pub struct LabPhotos {
    /// The left and right lab frames.
    pub frames: [Frame; 2],
    /// Truth: the printed tiles, in the world.
    pub tiles: Vec<Tile>,
}

/// Simulator side: the texture on `part`'s box, seen by both lab cameras.
pub fn photograph<R: Rng + ?Sized>(
    lab: [&Sensor; 2],
    part: &Object,
    settings: &LabFeatures,
    rng: &mut R,
) -> Result<LabPhotos, GraspError> {
    let (obj_T_box, size) = part.solid().map_err(|e| GraspError::Features(e.to_string()))?;
    let tiles = tiles_on_box(&(part.world_T_obj * obj_T_box), &size, &settings.texture, rng);
    let render = |s: &Sensor, rng: &mut R| {
        render_texture(s, &tiles, &settings.texture, &settings.sensor, rng)
            .map_err(|e| GraspError::Features(e.to_string()))
    };
    let left = render(lab[0], rng)?;
    let right = render(lab[1], rng)?;
    Ok(LabPhotos { frames: [left, right], tiles })
}

/// What the lab found in its two frames.
#[derive(Debug, Clone, PartialEq)]
pub struct LabMatching {
    /// Corners found in the left and the right frame.
    pub corners: [usize; 2],
    /// Every ZNCC match, left and right pixels.
    pub matches: StereoPoints,
    /// Each match's ZNCC score.
    pub zncc: Vec<f64>,
    /// Which matches agree with `f`.
    pub inliers: Vec<bool>,
    /// How many do.
    pub inlier_count: usize,
    /// The inliers' RMS Sampson distance to `f`, px.
    pub epipolar_rms_px: f64,
    /// The lab's `F` from the matches alone.
    pub f: Matrix3<f64>,
    /// The labelled object and gripper points' RMS Sampson distance to `f`,
    /// px (NaN until [`LabMatching::check_labelled`]).
    pub labelled_rms_px: f64,
}

/// The labelled points must fit the matches' `F` within this (RMS, px), or
/// the matches agreed on a wrong one.
pub const MAX_LABELLED_RMS_PX: f64 = 3.0;

impl LabMatching {
    /// Checks the matches' `F` against the plan's labelled object and
    /// gripper points (an independent set): a consensus of wrong matches
    /// (repeated texture agreeing on a wrong `F`) leaves them far from
    /// their epipolar lines. Records their RMS distance.
    ///
    /// # Errors
    /// [`GraspError::Features`] above `MAX_LABELLED_RMS_PX` (3 px).
    pub fn check_labelled(&mut self, plan: &super::GraspPlan) -> Result<(), GraspError> {
        let left = [plan.object.left.as_slice(), plan.gripper.left.as_slice()].concat();
        let right = [plan.object.right.as_slice(), plan.gripper.right.as_slice()].concat();
        self.labelled_rms_px = (crate::projective::sampson_cost(&self.f, &left, &right) / left.len() as f64).sqrt();
        if !(self.labelled_rms_px <= MAX_LABELLED_RMS_PX) {
            return Err(GraspError::Features(format!(
                "the lab's {} matches agree on an epipolar geometry that its {} labelled points miss by {:.1} px RMS \
                 (more than {MAX_LABELLED_RMS_PX} px): the matches are wrong together (repeated texture, or views too \
                 far apart for correlation); bring the lab cameras closer together",
                self.inlier_count,
                left.len(),
                self.labelled_rms_px
            )));
        }
        Ok(())
    }

    /// The matches that agree with `F`.
    pub fn inlier_matches(&self) -> StereoPoints {
        self.matches.select(&self.inliers)
    }
}

/// Estimation side: corners, ZNCC matches, RANSAC on `F` (the module's
/// doc), from the two frames alone. RANSAC samples draw from `rng`.
///
/// # Errors
/// [`GraspError::Features`] when too few matches are found or none of `F`
/// holds eight of them.
pub fn match_lab<R: Rng + ?Sized>(
    frames: &[Frame; 2],
    settings: &LabFeatures,
    rng: &mut R,
) -> Result<LabMatching, GraspError> {
    let left = find_corners(&frames[0], &settings.corners);
    let right = find_corners(&frames[1], &settings.corners);
    let found = match_corners(&frames[0], &left, &frames[1], &right, settings.min_zncc, settings.patch_radius);
    let matches = StereoPoints {
        left: found.iter().map(|m| left[m.left].at).collect(),
        right: found.iter().map(|m| right[m.right].at).collect(),
    };
    let fit = ransac_fundamental(&matches.left, &matches.right, &settings.ransac, rng).map_err(|e| {
        GraspError::Features(format!(
            "the lab found {} and {} corners and {} matches between its images, and no epipolar geometry in them \
             ({e}); give the object more texture or bring the lab cameras closer together",
            left.len(),
            right.len(),
            found.len()
        ))
    })?;
    Ok(LabMatching {
        corners: [left.len(), right.len()],
        zncc: found.iter().map(|m| m.zncc).collect(),
        matches,
        inliers: fit.inliers,
        inlier_count: fit.inlier_count,
        epipolar_rms_px: fit.rms_px,
        f: fit.f,
        labelled_rms_px: f64::NAN,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics, PixelNoise};
    use nalgebra::{Isometry3, Point3, Vector2, Vector3};
    use rand::SeedableRng;

    fn lab() -> [Sensor; 2] {
        let at = Point3::new(0.6, 0.0, 0.12);
        let cam = |fx, fy, cx, cy, eye: [f64; 3]| {
            let k = Intrinsics::new(fx, fy, cx, cy, 640.0, 480.0).unwrap();
            Sensor::new(Camera::look_at(k, &eye.into(), &at, &Vector3::z()).unwrap(), PixelNoise::new(0.5).unwrap())
        };
        [cam(1200.0, 1150.0, 320.0, 240.0, [1.25, 0.05, 0.8]), cam(1150.0, 1120.0, 300.0, 250.0, [1.23, -0.05, 0.83])]
    }

    fn part() -> Object {
        let mut o = Object::new(vec![Point3::origin()]).unwrap();
        o.size = Some(Vector3::repeat(0.2));
        o.world_T_obj = Isometry3::new(Vector3::new(0.6, 0.0, 0.1), Vector3::new(0.0, 0.0, 0.17));
        o
    }

    /// Which printed corner each match's two ends are the images of
    /// (within 1.5 px), by the truth.
    fn truth_ids(lab: &[Sensor; 2], photos: &LabPhotos, m: &LabMatching) -> Vec<(Option<usize>, Option<usize>)> {
        let corners: Vec<Point3<f64>> = photos.tiles.iter().flat_map(|j| j.corners()).collect();
        let nearest = |s: &Sensor, px: &Vector2<f64>| {
            corners
                .iter()
                .enumerate()
                .filter_map(|(i, p)| s.project_world(p).ok().map(|q| (i, (q - px).norm())))
                .filter(|(_, d)| *d < 1.5)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(i, _)| i)
        };
        m.matches.left.iter().zip(&m.matches.right).map(|(l, r)| (nearest(&lab[0], l), nearest(&lab[1], r))).collect()
    }

    fn right(ids: &(Option<usize>, Option<usize>)) -> bool {
        ids.0.is_some() && ids.0 == ids.1
    }

    /// The lab's matches on its rendered photographs hold 10 % or more
    /// wrong ones (the random cells repeat); RANSAC drops them, keeping the
    /// right ones, and the set-point from its plan is within 10 % of the
    /// plan whose wrong matches the truth removed.
    ///
    /// Measured over these 8 seeds: 219-245 matches, 17-20 % wrong; RANSAC
    /// keeps 179-201 of them, 1-7 wrong (matches that happen to lie within
    /// 0.5 px of their epipolar line), and drops 0-1 right ones. The
    /// set-point's mean error: median 1.08 px from the RANSAC plan and from
    /// the outlier-free one, 1.30 px from the labelled points alone (no
    /// features); seed by seed the RANSAC plan is 2-27 % off the
    /// outlier-free one.
    #[test]
    fn ransac_recovers_the_lab_from_its_own_wrong_matches() {
        use super::super::{plan, transfer, Estimator, LabCamera, RuntimeView};
        let lab = lab();
        let part = part();
        let mut rng = rand::rngs::StdRng::seed_from_u64(40);
        let object: Vec<Point3<f64>> = (0..20)
            .map(|_| part.world_T_obj * Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1))))
            .collect();
        let h = 0.04;
        let markers = [[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h]];
        let world_T_grip = part.world_T_obj * Isometry3::translation(0.0, 0.0, 0.16);
        let gripper: Vec<Point3<f64>> = markers.iter().map(|m| world_T_grip * Point3::from(*m)).collect();
        let k = Intrinsics::new(1000.0, 1000.0, 256.0, 256.0, 512.0, 512.0).unwrap();
        let rt = Sensor::new(
            Camera::look_at(k, &Point3::new(0.05, 0.95, 0.75), &Point3::new(0.6, 0.0, 0.2), &Vector3::z()).unwrap(),
            PixelNoise::new(0.5).unwrap(),
        );
        let truth: Vec<Vector2<f64>> = gripper.iter().map(|p| rt.project_world(p).unwrap()).collect();
        let (mut with_ransac, mut with_truth, mut wrong_rates) = (vec![], vec![], vec![]);
        for seed in 0..8 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let settings = LabFeatures::default();
            let photos = photograph([&lab[0], &lab[1]], &part, &settings, &mut rng).unwrap();
            let m = match_lab(&photos.frames, &settings, &mut rng).unwrap();
            let ids = truth_ids(&lab, &photos, &m);
            let wrong = ids.iter().filter(|x| !right(x)).count();
            wrong_rates.push(wrong as f64 / ids.len() as f64);
            let dropped_right = ids.iter().zip(&m.inliers).filter(|(x, &k)| !k && right(x)).count();
            assert!(dropped_right <= 3, "seed {seed}: RANSAC dropped {dropped_right} right matches");
            let kept_wrong = ids.iter().zip(&m.inliers).filter(|(x, &k)| k && !right(x)).count();
            assert!(kept_wrong * 10 <= m.inlier_count, "seed {seed}: {kept_wrong} wrong of {}", m.inlier_count);
            let keep = |v: &[Vector2<f64>]| v.iter().zip(&ids).filter(|(_, x)| right(x)).map(|(p, _)| *p).collect();
            let clean = StereoPoints { left: keep(&m.matches.left), right: keep(&m.matches.right) };
            let runtime_px: Vec<Vector2<f64>> = {
                let mut r = rng.clone();
                super::super::observe(&rt, "runtime", "object", &object, 10, &mut r).unwrap()
            };
            let view = RuntimeView::Single { pixels: runtime_px, lab: LabCamera::Left, frames: 10 };
            let error = |features: StereoPoints| {
                // The same labelled observations for every plan.
                let mut r = rand::rngs::StdRng::seed_from_u64(100 + seed);
                let p = plan([&lab[0], &lab[1]], &object, &gripper, 10, features, &mut r).unwrap();
                let sp = transfer(&p, &view, Estimator::Ml.get()).unwrap();
                assert_eq!(sp[0].len(), 4);
                sp[0].iter().zip(&truth).map(|(a, b)| (a - b).norm()).sum::<f64>() / 4.0
            };
            with_ransac.push(error(m.inlier_matches()));
            with_truth.push(error(clean));
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            0.5 * (v[3] + v[4])
        };
        let (r, t, w) = (median(&mut with_ransac), median(&mut with_truth), median(&mut wrong_rates));
        assert!(w >= 0.10, "median wrong-match rate {w}");
        assert!((r - t).abs() <= 0.1 * t, "set-point error: RANSAC {r} px, outlier-free {t} px");
    }

    /// A plan with features keeps them in its file; a lab whose views are
    /// too far apart for correlation (90 cm apart, the texture turned by 25
    /// degrees between its images) is refused at planning time, saying so,
    /// and so are a wrong F and photographs with nothing in them.
    #[test]
    fn features_round_trip_and_a_wide_lab_is_refused() {
        use super::super::{plan_grasp, PlannedGrasp};
        use crate::markers::Markers;
        let h = 0.04;
        let markers = Markers::new(vec![
            Point3::new(h, h, h),
            Point3::new(h, -h, -h),
            Point3::new(-h, h, -h),
            Point3::new(-h, -h, h),
        ])
        .unwrap();
        let mut part = part();
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        part.points = (0..20).map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)))).collect();
        let at = part.world_T_obj * Isometry3::translation(0.0, 0.0, 0.16);
        let lab = lab();
        let settings = LabFeatures::default();
        let g = plan_grasp([&lab[0], &lab[1]], &part, &markers, &at, None, 10, Some(&settings), &mut rng).unwrap();
        let m = g.lab_matching.as_ref().unwrap();
        assert!(m.labelled_rms_px < 1.0, "{}", m.labelled_rms_px);
        assert_eq!(g.plan.features.len(), m.inlier_count);
        let back = PlannedGrasp::from_json(&g.to_json()).unwrap();
        assert_eq!(back.plan.features, g.plan.features);
        let wide = {
            let at = Point3::new(0.6, 0.0, 0.12);
            let cam = |fx, fy, cx, cy, eye: [f64; 3]| {
                let k = Intrinsics::new(fx, fy, cx, cy, 640.0, 480.0).unwrap();
                Sensor::new(Camera::look_at(k, &eye.into(), &at, &Vector3::z()).unwrap(), PixelNoise::new(0.5).unwrap())
            };
            [cam(1200.0, 1150.0, 320.0, 240.0, [1.25, 0.45, 0.8]), cam(950.0, 980.0, 300.0, 250.0, [1.2, -0.45, 0.85])]
        };
        let refused = plan_grasp([&wide[0], &wide[1]], &part, &markers, &at, None, 10, Some(&settings), &mut rng);
        match refused {
            Err(GraspError::Features(why)) => {
                // (Too few matches for a fundamental matrix: none, or a
                // chance one or two among some 400 corners a side.)
                assert!(why.contains("matches between its images") && why.contains("closer together"), "{why}")
            }
            other => panic!("a wide lab planned: {:?}", other.map(|g| g.lab_matching)),
        }
        // Matches that agreed on a wrong F (here: the F with its epipoles
        // swapped, F^T) leave the labelled points off their lines.
        let mut wrong = m.clone();
        wrong.f = m.f.transpose();
        match wrong.check_labelled(&g.plan) {
            Err(GraspError::Features(why)) => assert!(why.contains("labelled points miss by"), "{why}"),
            other => panic!("a wrong F passed: {other:?} ({} px)", wrong.labelled_rms_px),
        }
        // Photographs without texture hold no corner: no F.
        let blank = Frame::filled(640, 480, 130);
        match match_lab(&[blank.clone(), blank], &settings, &mut rng) {
            Err(GraspError::Features(why)) => {
                assert!(why.contains("0 and 0 corners and 0 matches") && why.contains("no epipolar geometry"), "{why}")
            }
            other => panic!("blank photographs matched: {other:?}"),
        }
        // Without features the same lab plans.
        assert!(plan_grasp([&wide[0], &wide[1]], &part, &markers, &at, None, 10, None, &mut rng).is_ok());
    }
}
