//! A planned grasp as a task keeps it: the lab rig's images, the phases
//! (the grasp, and a pre-grasp when an approach was planned), the truth kept
//! aside for evaluation, and its file format.
//!
//! With an approach, the lab also saw the gripper at the pre-grasp pose
//! (backed off along its approach axis): the plan's gripper points are the
//! markers at the grasp, then the markers at the pre-grasp, and one transfer
//! carries both into the runtime images.

use super::features::{match_lab, photograph, LabFeatures, LabMatching};
use super::{observe, plan, transfer, GraspError, GraspPlan, LabCamera, RuntimeView, SetpointEstimator, MAX_FRAMES};
use crate::markers::Markers;
use crate::projective::StereoPoints;
use crate::scene::Object;
use crate::sim::Setpoint;
use crate::world::Sensor;
use nalgebra::{Isometry3, Point3, Unit, Vector2, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A planned grasp: the lab rig's images only, plus the truth kept aside for
/// evaluation (a run's `position_error_mm`; never given to the controller).
#[derive(Debug, Clone)]
pub struct PlannedGrasp {
    /// The lab rig's images: object points, then the markers per phase.
    pub plan: GraspPlan,
    /// Markers per phase.
    pub markers: usize,
    /// `grip_T_pregrasp`, when an approach was planned.
    pub approach: Option<Isometry3<f64>>,
    /// Truth for metrics: the object and the gripper at the grasp in the
    /// lab; `None` for a plan made from photographs, or read from a file
    /// without its evaluation (its runs then report no grasp error).
    pub truth: Option<LabTruth>,
    /// What the lab found in its photographs, when it matched its own
    /// features (not kept in a plan file).
    pub lab_matching: Option<LabMatching>,
}

/// A pre-grasp `distance` (m) back along `axis` (gripper frame).
#[derive(Debug, Clone, Copy)]
pub struct Approach {
    /// How far back the pre-grasp is, m (finite, > 0).
    pub distance: f64,
    /// The approach direction in the gripper frame (any non-zero length: it
    /// is normalised).
    pub axis: Vector3<f64>,
}

/// The runtime cameras a set-point is transferred into.
#[derive(Debug, Clone, Copy)]
pub enum RuntimeCameras<'a> {
    /// One camera, combined with one lab camera.
    One(&'a Sensor, LabCamera),
    /// A stereo rig.
    Two([&'a Sensor; 2]),
}

/// Simulator side, then estimation: the lab rig `lab` sees `part` and the
/// true `markers` at `world_T_grip` (and at the pre-grasp, with an
/// `approach`), over `frames` frames averaged. With `features`, the lab
/// also photographs the part's printed texture and matches its own
/// correspondences ([`match_lab`]); those that agree on `F` join the plan.
#[allow(clippy::too_many_arguments)]
pub fn plan_grasp<R: Rng + ?Sized>(
    lab: [&Sensor; 2],
    part: &Object,
    markers: &Markers,
    world_T_grip: &Isometry3<f64>,
    approach: Option<Approach>,
    frames: usize,
    features: Option<&LabFeatures>,
    rng: &mut R,
) -> Result<PlannedGrasp, GraspError> {
    let mut gripper_world: Vec<Point3<f64>> = markers.points().iter().map(|p| world_T_grip * p).collect();
    let approach = match approach {
        None => None,
        Some(Approach { distance: d, axis }) if d.is_finite() && d > 0.0 => {
            let axis = Unit::try_new(axis, 1e-9)
                .ok_or_else(|| GraspError::Approach("approach_axis must not be zero".into()))?;
            let grip_T_pre = Isometry3::translation(-d * axis.x, -d * axis.y, -d * axis.z);
            let world_T_pre = world_T_grip * grip_T_pre;
            gripper_world.extend(markers.points().iter().map(|p| world_T_pre * p));
            Some(grip_T_pre)
        }
        Some(a) => {
            return Err(GraspError::Approach(format!("approach must be a distance > 0 (m), got {}", a.distance)))
        }
    };
    let mut lab_matching = match features {
        Some(settings) => {
            let photos = photograph(lab, part, settings, rng)?;
            Some(match_lab(&photos.frames, settings, rng)?)
        }
        None => None,
    };
    let found = lab_matching.as_ref().map(LabMatching::inlier_matches).unwrap_or_default();
    let plan = plan(lab, &part.world_points(), &gripper_world, frames, found, rng)?;
    if let Some(m) = lab_matching.as_mut() {
        m.check_labelled(&plan)?;
    }
    Ok(PlannedGrasp {
        plan,
        markers: markers.len(),
        approach,
        truth: Some(LabTruth { world_T_obj: part.world_T_obj, world_T_grip: *world_T_grip }),
        lab_matching,
    })
}

/// Simulator truth kept with a plan, for metrics only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabTruth {
    /// The object's pose in the lab.
    pub world_T_obj: Isometry3<f64>,
    /// The gripper's pose at the grasp in the lab.
    pub world_T_grip: Isometry3<f64>,
}

impl PlannedGrasp {
    /// The phases the transferred gripper points hold: the grasp, then the
    /// pre-grasp if planned, each with its true goal for `part` where it is
    /// now (for metrics; `None` without the plan's truth).
    pub fn phases(&self, part: &Object) -> Vec<(&'static str, Option<Isometry3<f64>>)> {
        let at = self.truth.map(|t| super::true_goal(&t.world_T_obj, &t.world_T_grip, &part.world_T_obj));
        let mut out = vec![("grasp", at)];
        if let Some(grip_T_pre) = self.approach {
            out.push(("approach", at.map(|at| at * grip_T_pre)));
        }
        out
    }

    /// Every phase's set-point in `cameras` (one per camera, in order): the
    /// runtime cameras see `part` over `frames` frames (simulator side),
    /// then `estimator` transfers the plan. Errors if a transferred point
    /// falls outside its camera's image.
    pub fn setpoints<R: Rng + ?Sized>(
        &self,
        cameras: RuntimeCameras<'_>,
        part: &Object,
        frames: usize,
        estimator: &dyn SetpointEstimator,
        rng: &mut R,
    ) -> Result<Vec<(&'static str, Vec<Setpoint>)>, GraspError> {
        let world = part.world_points();
        let (view, named): (RuntimeView, Vec<(&Sensor, &str)>) = match cameras {
            RuntimeCameras::One(sensor, lab) => {
                let pixels = observe(sensor, "runtime", "object", &world, frames, rng)?;
                (RuntimeView::Single { pixels, lab, frames }, vec![(sensor, "runtime")])
            }
            RuntimeCameras::Two([l, r]) => {
                let left = observe(l, "runtime left", "object", &world, frames, rng)?;
                let right = observe(r, "runtime right", "object", &world, frames, rng)?;
                (
                    RuntimeView::Stereo { pixels: StereoPoints { left, right }, frames },
                    vec![(l, "runtime left"), (r, "runtime right")],
                )
            }
        };
        let pixels = transfer(&self.plan, &view, estimator)?;
        let phases = self.phases(part);
        let mut out: Vec<(&'static str, Vec<Setpoint>)> = phases.iter().map(|(p, _)| (*p, Vec::new())).collect();
        for ((sensor, name), px) in named.into_iter().zip(pixels) {
            for (k, ((phase, goal), chunk)) in phases.iter().zip(px.chunks(self.markers)).enumerate() {
                out[k].1.push(checked(sensor, chunk.to_vec(), *goal, &format!("{name} ({phase})"))?);
            }
        }
        Ok(out)
    }

    /// The plan file (JSON, [`PLAN_FORMAT`] version 1): the lab images, the
    /// phases, and the evaluation truth.
    pub fn to_json(&self) -> String {
        let file = PlanFile {
            format: PLAN_FORMAT.into(),
            version: 1,
            frames: self.plan.frames,
            markers: self.markers,
            approach: self.approach.map(|p| p.translation.vector.into()),
            lab: LabImages {
                object: to_pixels(&self.plan.object),
                gripper: to_pixels(&self.plan.gripper),
                features: (!self.plan.features.is_empty()).then(|| to_pixels(&self.plan.features)),
            },
            evaluation: self.truth.map(|t| Evaluation {
                world_T_obj_lab: (&t.world_T_obj).into(),
                world_T_grip_lab: (&t.world_T_grip).into(),
            }),
        };
        serde_json::to_string_pretty(&file).unwrap_or_default() + "\n"
    }

    /// A plan from its file, checked: format and version, point counts per
    /// phase, finite pixels, the frame count, proper poses.
    pub fn from_json(text: &str) -> Result<Self, GraspError> {
        let bad = GraspError::File;
        let f: PlanFile = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        if f.format != PLAN_FORMAT || f.version != 1 {
            return Err(bad(format!(
                "not a version-1 \"{PLAN_FORMAT}\" file (format \"{}\", version {})",
                f.format, f.version
            )));
        }
        let object = from_pixels(&f.lab.object, "lab.object")?;
        let gripper = from_pixels(&f.lab.gripper, "lab.gripper")?;
        let features = match &f.lab.features {
            Some(p) => from_pixels(p, "lab.features")?,
            None => StereoPoints::default(),
        };
        let phases = 1 + usize::from(f.approach.is_some());
        if f.markers < 3 || gripper.len() != f.markers * phases {
            return Err(bad(format!(
                "lab.gripper has {} points; {} markers over {phases} phase(s) need {}",
                gripper.len(),
                f.markers,
                f.markers * phases
            )));
        }
        if f.frames == 0 || f.frames > MAX_FRAMES {
            return Err(bad(format!("frames {} must be 1 to {}", f.frames, MAX_FRAMES)));
        }
        let approach = match f.approach {
            Some(t) if t.iter().all(|v| v.is_finite()) => Some(Isometry3::translation(t[0], t[1], t[2])),
            Some(_) => return Err(bad("approach is not finite".into())),
            None => None,
        };
        let truth = match &f.evaluation {
            Some(e) => Some(LabTruth {
                world_T_obj: e
                    .world_T_obj_lab
                    .pose()
                    .ok_or_else(|| bad("evaluation.world_T_obj_lab is not a pose".into()))?,
                world_T_grip: e
                    .world_T_grip_lab
                    .pose()
                    .ok_or_else(|| bad("evaluation.world_T_grip_lab is not a pose".into()))?,
            }),
            None => None,
        };
        Ok(PlannedGrasp {
            plan: GraspPlan { object, gripper, features, frames: f.frames },
            markers: f.markers,
            approach,
            truth,
            lab_matching: None,
        })
    }
}

/// A transferred set-point must lie in the image to be reachable.
fn checked(
    sensor: &Sensor,
    pixels: Vec<Vector2<f64>>,
    goal: Option<Isometry3<f64>>,
    name: &str,
) -> Result<Setpoint, GraspError> {
    let k = &sensor.camera.intrinsics;
    if let Some((index, p)) = pixels.iter().enumerate().find(|(_, p)| !k.contains(p)) {
        return Err(GraspError::SetpointOutside { index, u: p.x, v: p.y, camera: name.to_string() });
    }
    Ok(Setpoint { pixels, world_T_goal: goal })
}

/// The `format` field of a plan file.
pub const PLAN_FORMAT: &str = "vgrasp grasp plan";

/// A grasp plan on disk: what the runtime needs, the lab rig's images, and,
/// for simulated scenes only, the truth behind them (used for the runs'
/// error metrics, never by the controller).
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    format: String,
    version: u32,
    frames: usize,
    /// Markers per phase.
    markers: usize,
    /// The pre-grasp's offset in the gripper frame (m), when planned.
    approach: Option<[f64; 3]>,
    lab: LabImages,
    evaluation: Option<Evaluation>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LabImages {
    object: StereoPixels,
    gripper: StereoPixels,
    /// Matches the lab found itself (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    features: Option<StereoPixels>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StereoPixels {
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Evaluation {
    world_T_obj_lab: PoseJson,
    world_T_grip_lab: PoseJson,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseJson {
    position: [f64; 3],
    quaternion: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseJson {
    fn from(p: &Isometry3<f64>) -> Self {
        let (t, q) = (p.translation.vector, p.rotation.coords);
        PoseJson { position: [t.x, t.y, t.z], quaternion: [q.x, q.y, q.z, q.w] }
    }
}

impl PoseJson {
    fn pose(&self) -> Option<Isometry3<f64>> {
        let [x, y, z, w] = self.quaternion;
        let q = nalgebra::Quaternion::new(w, x, y, z);
        let n = q.norm();
        if !(n.is_finite() && (n - 1.0).abs() < 1e-6 && self.position.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(Isometry3::from_parts(self.position.into(), nalgebra::UnitQuaternion::from_quaternion(q)))
    }
}

fn to_pixels(p: &StereoPoints) -> StereoPixels {
    let px = |v: &[Vector2<f64>]| v.iter().map(|p| [p.x, p.y]).collect();
    StereoPixels { left: px(&p.left), right: px(&p.right) }
}

fn from_pixels(p: &StereoPixels, what: &str) -> Result<StereoPoints, GraspError> {
    if p.left.len() != p.right.len() {
        return Err(GraspError::File(format!("{what}: {} left and {} right points", p.left.len(), p.right.len())));
    }
    if p.left.iter().chain(&p.right).flatten().any(|v| !v.is_finite()) {
        return Err(GraspError::File(format!("{what}: a pixel is not finite")));
    }
    let px = |v: &[[f64; 2]]| v.iter().map(|[u, w]| Vector2::new(*u, *w)).collect();
    Ok(StereoPoints { left: px(&p.left), right: px(&p.right) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::Estimator;
    use rand::SeedableRng;

    fn sensor(fx: f64, eye: [f64; 3]) -> Sensor {
        crate::grasp::tests::sensor(fx, fx, 320.0, 240.0, eye, [0.6, 0.0, 0.1], 0.3)
    }

    fn scene() -> (Object, Markers, Isometry3<f64>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let points = (0..16)
            .map(|_| Point3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)))
            .collect();
        let part = Object { world_T_obj: Isometry3::translation(0.6, 0.0, 0.1), ..Object::new(points).unwrap() };
        let markers = crate::sim::tests::six_markers(0.04);
        (part, markers, Isometry3::translation(0.6, 0.0, 0.27))
    }

    #[test]
    fn a_plan_file_round_trips_exactly_and_rejects_what_it_cannot_hold() {
        let (lab_l, lab_r) = (sensor(1200.0, [1.4, 0.3, 0.9]), sensor(900.0, [1.3, -0.3, 1.0]));
        let (part, markers, at) = scene();
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let approach = Some(Approach { distance: 0.05, axis: Vector3::z() });
        let g = plan_grasp([&lab_l, &lab_r], &part, &markers, &at, approach, 2, None, &mut rng).unwrap();
        let back = PlannedGrasp::from_json(&g.to_json()).unwrap();
        assert_eq!(back.plan.object.left, g.plan.object.left);
        assert_eq!(back.plan.gripper.right, g.plan.gripper.right);
        assert_eq!(back.plan.gripper.len(), 2 * markers.len());
        assert_eq!((back.markers, back.plan.frames), (6, 2));
        assert!((back.truth.unwrap().world_T_grip.translation.vector - at.translation.vector).norm() < 1e-15);
        assert_eq!(back.approach.unwrap().translation.vector, Vector3::new(0.0, 0.0, -0.05));
        // Tampered files are refused with the reason.
        let text = g.to_json();
        let cut = text.replacen("\"markers\": 6", "\"markers\": 5", 1);
        assert!(PlannedGrasp::from_json(&cut).unwrap_err().to_string().contains("need 10"));
        let wrong = text.replacen("\"version\": 1", "\"version\": 2", 1);
        assert!(PlannedGrasp::from_json(&wrong).unwrap_err().to_string().contains("version 2"));
        assert!(PlannedGrasp::from_json("{").is_err());
    }

    /// A lab that cannot reconstruct the scene is refused when the grasp is
    /// planned, with the reason and what to change.
    #[test]
    fn a_lab_without_a_reconstruction_is_refused_at_planning() {
        let (lab_l, lab_r) = (sensor(1200.0, [1.4, 0.3, 0.9]), sensor(900.0, [1.3, -0.3, 1.0]));
        let (part, _, at) = scene();
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let plan = |l: &Sensor, r: &Sensor, part: &Object, markers: &Markers, rng: &mut rand::rngs::StdRng| {
            plan_grasp([l, r], part, markers, &at, None, 1, None, rng).map(|_| ()).unwrap_err().to_string()
        };
        // Three object points and four markers: seven matches, F needs 8.
        let few = Object { points: part.points[..3].to_vec(), ..part.clone() };
        let tetra = crate::sim::tests::six_markers(0.04);
        let four = Markers::new(tetra.points()[..4].to_vec()).unwrap();
        let e = plan(&lab_l, &lab_r, &few, &four, &mut rng);
        assert!(
            e.contains("from its 7 point matches")
                && e.contains("needs at least 8")
                && e.contains("more feature points"),
            "{e}"
        );
        // Two lab cameras at one centre (one turned and zoomed): the images
        // are related by a homography and fix no epipolar geometry.
        let mut same = sensor(1000.0, [1.4, 0.3, 0.9]);
        same.camera.world_T_cam.rotation =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05) * same.camera.world_T_cam.rotation;
        let e = plan(&lab_l, &same, &part, &tetra, &mut rng);
        assert!(e.contains("fit one homography") && e.contains("share a centre"), "{e}");
        // Every point on one plane, the markers too.
        let flat_points: Vec<Point3<f64>> = part.points.iter().map(|p| Point3::new(p.x, p.y, 0.0)).collect();
        let flat = Object { points: flat_points, ..part.clone() };
        let flat_markers = Markers::new(vec![
            Point3::new(0.03, 0.03, -0.17),
            Point3::new(-0.03, 0.03, -0.17),
            Point3::new(0.03, -0.03, -0.17),
            Point3::new(-0.02, -0.04, -0.17),
        ])
        .unwrap();
        let e = plan(&lab_l, &lab_r, &flat, &flat_markers, &mut rng);
        assert!(e.contains("fit one homography") && e.contains("one plane"), "{e}");
        // The scene as it is plans.
        plan_grasp([&lab_l, &lab_r], &part, &tetra, &at, None, 1, None, &mut rng).unwrap();
    }

    #[test]
    fn the_phases_transfer_to_noise_free_goals_within_a_pixel() {
        let (lab_l, lab_r) = (sensor(1200.0, [1.4, 0.3, 0.9]), sensor(900.0, [1.3, -0.3, 1.0]));
        let (part, markers, at) = scene();
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let approach = Some(Approach { distance: 0.05, axis: Vector3::z() });
        let g = plan_grasp([&lab_l, &lab_r], &part, &markers, &at, approach, 10, None, &mut rng).unwrap();
        let rt = sensor(1000.0, [0.2, 1.1, 0.8]);
        let moved = Object { world_T_obj: Isometry3::new(Vector3::new(0.55, 0.05, 0.1), Vector3::z() * 0.4), ..part };
        let phases =
            g.setpoints(RuntimeCameras::One(&rt, LabCamera::Left), &moved, 10, Estimator::Ml.get(), &mut rng).unwrap();
        assert_eq!(phases.iter().map(|p| p.0).collect::<Vec<_>>(), ["grasp", "approach"]);
        for (_, sps) in &phases {
            let sp = &sps[0];
            let goal = sp.world_T_goal.unwrap();
            for (px, m) in sp.pixels.iter().zip(markers.points()) {
                let truth = rt.project_world(&(goal * m)).unwrap();
                assert!((px - truth).norm() < 1.0, "{px} vs {truth}");
            }
        }
        // The pre-grasp goal is 5 cm back along the gripper's z.
        let (g0, g1) = (phases[0].1[0].world_T_goal.unwrap(), phases[1].1[0].world_T_goal.unwrap());
        assert!(((g0.inverse() * g1).translation.vector - Vector3::new(0.0, 0.0, -0.05)).norm() < 1e-12);
    }
}
