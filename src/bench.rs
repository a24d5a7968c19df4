//! `vgrasp bench [--json] [--only PATTERN]`: a quick in-process measurement of each stage of
//! the loop, as medians (microseconds) over batches of at least 2 ms. The
//! criterion benches (`cargo bench`) are the careful measurement; this one
//! takes about a minute and needs no build of the benches.
//!
//! Stages: pose (warm, n = 4, 8, 20), the law (exact, 8 points), FK +
//! Jacobian (UR5e, Panda), joint rates (Panda, unbound and with bounds
//! active), the ML set-point (one runtime camera), the full cycle (observe,
//! assess, pose, law, joint rates, world step; 8 markers, UR5e and Panda,
//! unbound and bound) and a script-driven 500-cycle run against the same run
//! native (`script_overhead_ratio`), and what `--record` adds to
//! `scripts/pick_and_place.rhai` (`recording_overhead_ratio`).

#![allow(non_snake_case)] // frame names: cam_T_grip

use rand::SeedableRng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vgrasp_engine::camera::{Camera, Intrinsics, PixelNoise};
use vgrasp_engine::collision::{Obstacle, ObstacleShape};
use vgrasp_engine::controller::marker_track::MarkerTrack;
use vgrasp_engine::markers::Markers;
use vgrasp_engine::nalgebra::{Isometry3, Point3, UnitQuaternion, Vector2, Vector3, Vector6};
use vgrasp_engine::pose::{PoseEstimator, PoseSettings};
use vgrasp_engine::resolve::{ResolveSettings, Resolver};
use vgrasp_engine::robot::{forward_kinematics, tip_jacobian, KinematicsData, RobotModel};
use vgrasp_engine::scene::{settle, table, Arm, Carrier, Cell, CellCamera, MarkerModel, Object, Scene};
use vgrasp_engine::servo::{control_screw, CameraCycle, CameraTask, JacobianMode};
use vgrasp_engine::sim::{self, Nominal, Sensor, ServoSettings, Setpoint, World};

#[derive(Serialize)]
struct Report {
    stages: BTreeMap<String, f64>,
    script_overhead_ratio: f64,
    /// `(run + record) / run - 1` on `scripts/pick_and_place.rhai`.
    recording_overhead_ratio: f64,
}

/// The median time of one call of `f`, microseconds.
fn time<F: FnMut()>(mut f: F) -> f64 {
    for _ in 0..5 {
        f();
    }
    let mut batch = 1usize;
    loop {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        if t.elapsed() >= Duration::from_millis(2) || batch >= 1 << 24 {
            break;
        }
        batch *= 2;
    }
    let mut samples: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..batch {
                f();
            }
            t.elapsed().as_secs_f64() * 1e6 / batch as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

fn robots() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("robots")
}

fn cube(n: usize, h: f64) -> Vec<Point3<f64>> {
    // Deterministic, well spread: a lattice on a cube's surface and inside.
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.618_033_988_7;
            Point3::new(h * (2.0 * (t.fract()) - 1.0), h * ((i as f64 * 1.3).sin()), h * ((i as f64 * 0.7).cos()))
        })
        .collect()
}

fn pose_stage(n: usize) -> Result<f64, String> {
    let k = Intrinsics::PAPER;
    let markers = cube(n, 0.05);
    let cam_T_grip = Isometry3::new(Vector3::new(0.02, -0.01, 1.0), Vector3::new(0.3, 0.2, -0.1));
    let s: Vec<Vector2<f64>> =
        markers.iter().map(|m| k.project(&(cam_T_grip * m))).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    let warm = Isometry3::new(Vector3::new(0.021, -0.012, 0.99), Vector3::new(0.301, 0.199, -0.1));
    let mut est = PoseEstimator::new(&markers, PoseSettings::default()).map_err(|e| e.to_string())?;
    Ok(time(|| {
        let _ = black_box(est.estimate(&k, black_box(&s), Some(&warm)));
    }))
}

fn law_stage() -> Result<f64, String> {
    let k = Intrinsics::PAPER;
    let markers = cube(8, 0.05);
    let cam_T_grip0 = Isometry3::new(Vector3::new(0.02, -0.01, 1.7), Vector3::new(0.3, 0.2, -0.1));
    let cam_T_goal = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.1, -0.2, 0.2));
    let p_cam: Vec<Point3<f64>> = markers.iter().map(|m| cam_T_grip0 * m).collect();
    let project = |ps: &[Point3<f64>]| ps.iter().map(|p| k.project(p)).collect::<Result<Vec<_>, _>>();
    let s = project(&p_cam).map_err(|e| e.to_string())?;
    let s_star = project(&markers.iter().map(|m| cam_T_goal * m).collect::<Vec<_>>()).map_err(|e| e.to_string())?;
    let task = CameraTask::new(k, s_star, None, &cam_T_grip0, None).map_err(|e| e.to_string())?;
    let tasks = [task];
    Ok(time(|| {
        let _ = black_box(control_screw(
            &tasks,
            &[CameraCycle::all(black_box(&s), Some(&p_cam))],
            JacobianMode::Exact,
            0.5,
        ));
    }))
}

fn load(file: &str, tip: &str) -> Result<RobotModel, String> {
    RobotModel::from_urdf_file(robots().join(file), tip).map_err(|e| e.to_string())
}

fn home(file: &str) -> Result<Vec<f64>, String> {
    let text = std::fs::read_to_string(robots().join(file).with_extension("vgrasp.json")).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    v["home"].as_array().ok_or("no home")?.iter().map(|x| x.as_f64().ok_or_else(|| "bad home".to_string())).collect()
}

fn kinematics_stage(file: &str, tip: &str) -> Result<f64, String> {
    let arm = load(file, tip)?;
    let q = home(file)?;
    let mut data = KinematicsData::new(&arm);
    Ok(time(|| {
        let _ = forward_kinematics(&arm, &mut data, black_box(&q));
        let _ = tip_jacobian(&arm, &mut data);
    }))
}

fn rates_stage(bound: bool) -> Result<f64, String> {
    let mut arm = load("panda.urdf", "panda_hand_tcp")?;
    let q = home("panda.urdf")?;
    if bound {
        arm.set_velocity_limits(&[0.01; 7]).map_err(|e| e.to_string())?;
    }
    let j = arm.jacobian(&q).map_err(|e| e.to_string())?;
    let mut r = Resolver::new(7, ResolveSettings::default()).map_err(|e| e.to_string())?;
    let twist = Vector6::new(0.02, -0.01, 0.015, 0.03, -0.02, 0.01);
    let mut qd = vec![0.0; 7];
    let (lo, hi, v) = (arm.lower_limits().to_vec(), arm.upper_limits().to_vec(), arm.velocity_limits().to_vec());
    Ok(time(|| {
        let _ = black_box(r.solve(&j, black_box(&twist), &q, &lo, &hi, &v, 0.1, &mut qd));
    }))
}

fn ml_stage() -> Result<f64, String> {
    use vgrasp_engine::grasp::{self, Estimator, LabCamera, RuntimeView};
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let sensor = |fx: f64, eye: [f64; 3], sigma: f64| -> Result<Sensor, String> {
        let k = Intrinsics::new(fx, fx, 320.0, 240.0, 640.0, 480.0).map_err(|e| e.to_string())?;
        let cam =
            Camera::look_at(k, &eye.into(), &Point3::new(0.6, 0.0, 0.1), &Vector3::z()).map_err(|e| e.to_string())?;
        Ok(Sensor::new(cam, PixelNoise::new(sigma).map_err(|e| e.to_string())?))
    };
    let lab = [sensor(1200.0, [1.4, 0.3, 0.9], 0.5)?, sensor(950.0, [1.3, -0.3, 1.0], 0.5)?];
    let world_T_obj = Isometry3::translation(0.6, 0.0, 0.1);
    let object: Vec<Point3<f64>> = cube(20, 0.1).iter().map(|p| world_T_obj * p).collect();
    let gripper: Vec<Point3<f64>> =
        cube(6, 0.04).iter().map(|p| world_T_obj * Isometry3::translation(0.0, 0.0, 0.16) * p).collect();
    let plan = grasp::plan([&lab[0], &lab[1]], &object, &gripper, 10, Default::default(), &mut rng)
        .map_err(|e| e.to_string())?;
    let rt = sensor(1000.0, [0.2, 1.1, 0.8], 0.5)?;
    let moved: Vec<Point3<f64>> = cube(20, 0.1)
        .iter()
        .map(|p| {
            Isometry3::from_parts(
                Vector3::new(0.55, 0.08, 0.1).into(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5),
            ) * p
        })
        .collect();
    let pixels = grasp::observe(&rt, "runtime", "object", &moved, 10, &mut rng).map_err(|e| e.to_string())?;
    let view = RuntimeView::Single { pixels, lab: LabCamera::Left, frames: 10 };
    Ok(time(|| {
        let _ = black_box(grasp::transfer(&plan, &view, Estimator::Ml.get()));
    }))
}

/// A world of `file`'s arm at home, eight markers 10 cm beyond the tip, a
/// camera 1.1 m from a goal 8 cm and 14 deg away, the controller told the
/// truth; velocity limits cut to 0.01 rad/s when `bound`.
fn arm_scene(file: &str, tip: &str, bound: bool, cell: Cell) -> Result<(World, Nominal, Setpoint), String> {
    let mut model = load(file, tip)?;
    if bound {
        model.set_velocity_limits(&vec![0.01; model.dof()]).map_err(|e| e.to_string())?;
    }
    let model = Arc::new(model);
    let q = home(file)?;
    let mount = Isometry3::translation(0.0, 0.0, 0.1);
    let h = 0.04;
    let markers = Markers::new(
        [(1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1), (1, 1, -1), (-1, -1, -1), (1, -1, 1), (-1, 1, 1)]
            .iter()
            .map(|&(a, b, c)| Point3::new(h * a as f64, h * b as f64, h * c as f64))
            .collect(),
    )
    .map_err(|e| e.to_string())?;
    let arm = Arm {
        markers: Some(MarkerModel::exact(markers.clone())),
        tip_T_grip: mount,
        ..Arm::new(model, q).map_err(|e| e.to_string())?
    };
    let start = arm.world_T_grip().map_err(|e| e.to_string())?;
    let goal = Isometry3::from_parts(
        (start.translation.vector + Vector3::new(0.08, -0.06, 0.05)).into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.25) * start.rotation,
    );
    let at = goal.translation.vector;
    let k = Intrinsics::new(1000.0, 1000.0, 320.0, 240.0, 640.0, 480.0).map_err(|e| e.to_string())?;
    let cam = Camera::look_at(k, &(at + Vector3::new(0.9, 0.5, 0.4)).into(), &at.into(), &Vector3::z())
        .map_err(|e| e.to_string())?;
    let cameras = [CellCamera::exact(Sensor::new(cam, PixelNoise::none()))];
    let sp = Setpoint::from_goal(&cameras[0].truth, &markers, goal).map_err(|e| e.to_string())?;
    let Cell { obstacles, free, layout } = cell;
    let (world, nominal) = Scene { cameras: &cameras, carrier: Carrier::Arm(&arm), obstacles, free, layout }
        .build()
        .map_err(|e| e.to_string())?;
    Ok((world, nominal, sp))
}

/// Per-cycle time of a 500-cycle servo run in the simulator.
fn cycle_stage(file: &str, tip: &str, bound: bool) -> Result<f64, String> {
    cycle_stage_in(file, tip, bound, &Cell::default())
}

/// A side table 1 m behind the arm (clear of it), and on it, with `part`,
/// a 0.2 kg part at rest: the cycle's cost with the physics idle.
fn side_table(part: bool) -> Result<Cell, String> {
    let top = Isometry3::translation(-1.0, 0.0, 0.2);
    let table = table("side table", Vector3::new(0.4, 0.4, 0.04), &top).map_err(|e| e.to_string())?;
    let mut free = Vec::new();
    if part {
        let p = Object {
            name: "part".into(),
            world_T_obj: Isometry3::translation(-1.0, 0.0, 0.231),
            size: Some(Vector3::new(0.06, 0.06, 0.06)),
            mass: Some(0.2),
            ..Object::new(vec![Point3::origin()]).map_err(|e| e.to_string())?
        };
        free.push(settle(&p, std::slice::from_ref(&table)).map_err(|e| e.to_string())?.object);
    }
    Ok(Cell { obstacles: vec![table], free, layout: None })
}

/// Settling a released part: a 0.2 kg, 6 cm box let go 5 cm above a table
/// (rapier, from building its world to rest).
fn settle_stage() -> Result<f64, String> {
    let top = Isometry3::translation(0.5, 0.0, 0.0);
    let table = table("table", Vector3::new(1.0, 1.0, 0.04), &top).map_err(|e| e.to_string())?;
    let part = Object {
        name: "part".into(),
        world_T_obj: Isometry3::translation(0.5, 0.0, 0.03 + 0.05),
        size: Some(Vector3::new(0.06, 0.06, 0.06)),
        mass: Some(0.2),
        ..Object::new(vec![Point3::origin()]).map_err(|e| e.to_string())?
    };
    let obstacles = [table];
    let rest = settle(&part, &obstacles).map_err(|e| e.to_string())?;
    if !rest.at_rest {
        return Err("the bench's part did not come to rest".into());
    }
    Ok(time(|| {
        black_box(settle(black_box(&part), &obstacles).map(|r| r.t_s).unwrap_or(f64::NAN));
    }))
}

/// The perception stages' camera (640 x 480, fx = 900) and its six dots,
/// 5 mm, facing it about 1 m away.
fn six_dots() -> Result<(Intrinsics, Vec<vgrasp_engine::world::render::Dot>), String> {
    let k = Intrinsics::new(900.0, 900.0, 320.0, 240.0, 640.0, 480.0).map_err(|e| e.to_string())?;
    let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let dots = (0..6)
        .map(|j| {
            let at = vgrasp_engine::nalgebra::Translation3::new(-0.1 + 0.04 * j as f64, 0.02 * (j % 2) as f64, 1.0);
            vgrasp_engine::world::render::Dot { cam_T_dot: Isometry3::from_parts(at, facing), radius: 0.005 }
        })
        .collect();
    Ok((k, dots))
}

/// Six dots (5 mm at about 1 m: 4.5 px in radius) rendered with the
/// default sensor model (blur, read and shot noise) and detected, one
/// camera's cycle of perception (issue 18; not yet in the loop).
fn dots_stage() -> Result<f64, String> {
    use vgrasp_engine::camera::Distortion;
    use vgrasp_engine::controller::perceive::detect_dot;
    use vgrasp_engine::world::render::{render_dot, SensorModel};
    let (k, dots) = six_dots()?;
    let model = SensorModel::default();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    Ok(time(|| {
        for d in &dots {
            if let Ok(p) = render_dot(d, &k, &Distortion::default(), &model, &mut rng) {
                black_box(detect_dot(&p, true));
            }
        }
    }))
}

/// A full 640 x 480 frame with the six dots of [`dots_stage`], rendered
/// (noise on every pixel) and searched whole (first acquisition), split
/// into the two halves: `(render, find)`.
fn full_frame_stage(find: bool) -> Result<f64, String> {
    use vgrasp_engine::camera::Distortion;
    use vgrasp_engine::controller::perceive::find_dots;
    use vgrasp_engine::world::render::{render_frame, SensorModel};
    let (k, dots) = six_dots()?;
    let model = SensorModel::default();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let frame = render_frame(&dots, &k, &Distortion::default(), &model, &mut rng).map_err(|e| e.to_string())?;
    if find_dots(&frame, true).len() != 6 {
        return Err("the bench's frame does not hold six dots".into());
    }
    Ok(if find {
        time(|| {
            black_box(find_dots(black_box(&frame), true));
        })
    } else {
        time(|| {
            black_box(render_frame(&dots, &k, &Distortion::default(), &model, &mut rng).map(|f| f.pixels.len()).ok());
        })
    })
}

/// AprilTags: six 4 cm tags of family 36h11 (4.5 px cells), spun and
/// tilted, rendered once into a 640x480 frame with the default sensor;
/// timed: the controller's detector (built once) finding all six.
fn tags_stage() -> Result<f64, String> {
    use vgrasp_engine::camera::Distortion;
    use vgrasp_engine::controller::tags::TagDetector;
    use vgrasp_engine::nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use vgrasp_engine::world::render::SensorModel;
    use vgrasp_engine::world::tag::{render_tag_frame, Family, Tag};
    let k = Intrinsics::new(900.0, 900.0, 320.0, 240.0, 640.0, 480.0).map_err(|e| e.to_string())?;
    let tags: Vec<Tag> = (0..6)
        .map(|j| Tag {
            cam_T_tag: Isometry3::from_parts(
                Translation3::new(-0.2 + 0.08 * j as f64, 0.06 * ((j % 3) as f64 - 1.0), 1.0),
                UnitQuaternion::from_euler_angles(0.1 * j as f64, -0.05 * j as f64, 0.5 * j as f64),
            ),
            size: 0.04,
            id: 3 * j as u16,
        })
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let frame =
        render_tag_frame(&tags, &Family::tag36h11(), &k, &Distortion::default(), &SensorModel::default(), &mut rng)
            .map_err(|e| e.to_string())?;
    let mut detector = TagDetector::new(640, 480).map_err(|e| e.to_string())?;
    if detector.detect(&frame).map_err(|e| e.to_string())?.len() != 6 {
        return Err("the bench's frame does not hold six tags".into());
    }
    Ok(time(|| {
        black_box(detector.detect(black_box(&frame)).map(|d| d.len()).ok());
    }))
}

/// The lab finding its own correspondences in two rendered 640x480
/// photographs of a textured 20 cm block (corners, ZNCC matches, RANSAC on
/// F; the rendering is set up once, not timed).
fn lab_features_stage() -> Result<f64, String> {
    use vgrasp_engine::grasp::{match_lab, photograph, LabFeatures};
    let at = Point3::new(0.6, 0.0, 0.12);
    let sensor = |fx: f64, eye: [f64; 3]| -> Result<Sensor, String> {
        let k = Intrinsics::new(fx, fx, 320.0, 240.0, 640.0, 480.0).map_err(|e| e.to_string())?;
        let cam = Camera::look_at(k, &eye.into(), &at, &Vector3::z()).map_err(|e| e.to_string())?;
        Ok(Sensor::new(cam, PixelNoise::none()))
    };
    let lab = [sensor(1200.0, [1.25, 0.05, 0.8])?, sensor(1150.0, [1.23, -0.05, 0.83])?];
    let mut part = Object::new(vec![Point3::origin()]).map_err(|e| e.to_string())?;
    part.size = Some(Vector3::repeat(0.2));
    part.world_T_obj = Isometry3::new(Vector3::new(0.6, 0.0, 0.1), Vector3::new(0.0, 0.0, 0.17));
    let settings = LabFeatures::default();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let photos = photograph([&lab[0], &lab[1]], &part, &settings, &mut rng).map_err(|e| e.to_string())?;
    let mut failed = false;
    let us = time(|| failed |= black_box(match_lab(&photos.frames, &settings, &mut rng)).is_err());
    if failed {
        return Err("the lab found no epipolar geometry in the bench's photographs".into());
    }
    Ok(us)
}

/// Images in the loop, one camera at 640x480 and six dots (4 to 12 mm) on
/// a 6 cm cube a metre away: a tracking cycle (the world renders the
/// tracker's windows, the tracker detects and checks; the gripper moving
/// 1 mm a cycle), or a whole-frame acquisition (the frame rendered, every
/// dot found, the identity searched).
///
/// With `tags`: two 5 cm AprilTags instead (eight corners), each found
/// again in its window (by its edges).
/// With `wall`: a wall 10 cm behind the cube fills the view, so every
/// pixel read is also an occluder's (a ray cast on a box, shaded, its
/// noise drawn): the occluders' worst case.
/// With `stills`: the controller's side alone, as with a real camera. The
/// world renders the 40 frames of one period of the motion before the
/// clock starts, and the tracker reads its windows from them (a crop of a
/// frame, as from a camera's buffer).
fn tracking_stage(acquire: bool, tags: bool, wall: bool, stills: bool) -> Result<f64, String> {
    use vgrasp_engine::signals::{Command, Imager, ScrewFrame};
    use vgrasp_engine::sim::ImageRun;
    use vgrasp_engine::world::render::SensorModel;
    let k = Intrinsics::new(900.0, 900.0, 320.0, 240.0, 640.0, 480.0).map_err(|e| e.to_string())?;
    let h = 0.03;
    let markers = Markers::new(vec![
        Point3::new(h, h, h),
        Point3::new(h, -h, -h),
        Point3::new(-h, h, -h),
        Point3::new(-h, -h, h),
        Point3::new(h, h, -h),
        Point3::new(-h, -h, -h),
    ])
    .map_err(|e| e.to_string())?;
    let (markers, printed) = if tags {
        use vgrasp_engine::scene::TagSpec;
        let layout = [
            (TagSpec { id: 4, size: 0.05 }, Isometry3::translation(-0.035, 0.0, 0.0)),
            (
                TagSpec { id: 9, size: 0.05 },
                Isometry3::from_parts(
                    Vector3::new(0.035, 0.0, 0.02).into(),
                    UnitQuaternion::from_euler_angles(0.0, 0.5, 0.0),
                ),
            ),
        ];
        let model = MarkerModel::apriltags(&layout).map_err(|e| e.to_string())?;
        (model.clone(), vgrasp_engine::world::Printed::Tags(model.tags))
    } else {
        let radii = (0..6).map(|j| 0.004 * 1.25f64.powi(j)).collect();
        (MarkerModel::exact(markers), vgrasp_engine::world::Printed::Dots(radii))
    };
    let n = markers.nominal.len();
    let images = ImageRun { printed, model: SensorModel::default(), cameras: None, keep_views: false, facing: None };
    let start =
        Isometry3::from_parts(Vector3::new(0.02, -0.01, 1.0).into(), UnitQuaternion::from_euler_angles(0.5, -0.2, 0.4));
    let cameras = [CellCamera::exact(Sensor::new(Camera::new(k), PixelNoise::none()))];
    let hand = vgrasp_engine::scene::FreeHand { markers, world_T_grip: start };
    let obstacles = if wall {
        let at = Isometry3::translation(0.0, 0.0, 1.11);
        vec![Obstacle::new("wall", at, ObstacleShape::Box { size: Vector3::new(3.0, 3.0, 0.02) })]
    } else {
        vec![]
    };
    let scene = Scene { cameras: &cameras, carrier: Carrier::Free(&hand), obstacles, free: vec![], layout: None };
    let (world, nominal) = scene.build().map_err(|e| e.to_string())?;
    let mut world = world.with_imaging(images.imaging()).map_err(|e| e.to_string())?;
    let mut tracker = sim::tracker(&images, &nominal).map_err(|e| e.to_string())?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    world.begin(0.1);
    world.expose(&mut rng).map_err(|e| e.to_string())?;
    tracker.update(&mut world, &mut rng).map_err(|e| e.to_string())?;
    if tracker.observation(0).visible_count() != n {
        return Err("the bench's first frame does not give every marker identified".into());
    }
    // 1 cm/s and 0.05 rad/s, back and forth every 20 cycles.
    let mut cycle = 0usize;
    let mut failed = false;
    if stills {
        // One period: 20 cycles forth, 20 back, each frame as the world
        // renders it after the cycle's motion.
        let mut frames = Vec::with_capacity(40);
        for k in 0..40 {
            let sign = if k < 20 { 1.0 } else { -1.0 };
            let screw = Vector6::new(0.01, 0.0, 0.0, 0.0, 0.05, 0.0) * sign;
            let moved = world.apply(Command::Screw { screw, frame: ScrewFrame::Initial }, 0.1);
            failed |= !matches!(moved, Ok(Ok(())));
            failed |= world.expose(&mut rng).is_err();
            frames.push(world.view(0).map_err(|e| e.to_string())?);
        }
        let mut stills = vgrasp_engine::signals::Stills { frames: vec![frames[39].clone()], outside: 40 };
        let us = time(|| {
            // The next frame in, the last one back: no copy.
            std::mem::swap(&mut stills.frames[0], &mut frames[cycle % 40]);
            failed |= tracker.update(&mut stills, &mut rng).is_err();
            std::mem::swap(&mut stills.frames[0], &mut frames[cycle % 40]);
            cycle += 1;
            failed |= tracker.observation(0).visible_count() != n;
        });
        if failed {
            return Err("the bench's markers were lost".into());
        }
        return Ok(us);
    }
    let us = time(|| {
        let sign = if (cycle / 20).is_multiple_of(2) { 1.0 } else { -1.0 };
        cycle += 1;
        let screw = Vector6::new(0.01, 0.0, 0.0, 0.0, 0.05, 0.0) * sign;
        let moved = world.apply(Command::Screw { screw, frame: ScrewFrame::Initial }, 0.1);
        failed |= !matches!(moved, Ok(Ok(())));
        if acquire {
            tracker.reset();
        }
        failed |= world.expose(&mut rng).is_err() || tracker.update(&mut world, &mut rng).is_err();
        failed |= tracker.observation(0).visible_count() != n;
    });
    if failed {
        return Err("the bench's markers were lost".into());
    }
    Ok(us)
}

fn cycle_stage_in(file: &str, tip: &str, bound: bool, cell: &Cell) -> Result<f64, String> {
    let settings = ServoSettings { until_px: 1e-9, max_steps: 500, settle_cycles: 100_000, ..ServoSettings::default() };
    let mut per_cycle = Vec::new();
    for _ in 0..7 {
        let (mut world, nominal, sp) = arm_scene(file, tip, bound, cell.clone())?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let t = Instant::now();
        let run = sim::servo(&mut world, &nominal, std::slice::from_ref(&sp), &settings, &mut rng)
            .map_err(|e| e.to_string())?;
        per_cycle.push(t.elapsed().as_secs_f64() * 1e6 / (run.steps + 1) as f64);
    }
    per_cycle.sort_by(f64::total_cmp);
    Ok(per_cycle[per_cycle.len() / 2])
}

/// The same 500-cycle UR5e run from a script and natively (URDF load and
/// scene set-up included on both sides): the script's time over the native.
fn script_overhead() -> Result<f64, String> {
    let urdf = robots().join("ur5e.urdf");
    let source = format!(
        r#"
let arm = robot("{}");
let h = 0.04;
let grip = markers([[h, h, h], [h, -h, -h], [-h, h, -h], [-h, -h, h], [h, h, -h], [-h, -h, -h], [h, -h, h], [-h, h, h]]);
arm.attach(grip, pose([0.0, 0.0, 0.1]));
let start = arm.gripper_pose;
let goal = start.rotated([0, 0, 1], 0.25).translated([0.08, -0.06, 0.05]);
let at = goal.translation;
let cam = camera(#{{ fx: 1000.0, fy: 1000.0, cx: 320.0, cy: 240.0, width: 640, height: 480 }})
    .look_at([at[0] + 0.9, at[1] + 0.5, at[2] + 0.4], at);
let run = servo(arm, cam, setpoint(cam, grip, goal), #{{ until_px: 1e-9, max_steps: 500, settle_cycles: 100000 }});
"#,
        urdf.display()
    );
    let config = vgrasp_stdlib::RunConfig { quiet: true, ..Default::default() };
    let settings = ServoSettings { until_px: 1e-9, max_steps: 500, settle_cycles: 100_000, ..ServoSettings::default() };
    let (mut script, mut native) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        let t = Instant::now();
        let outcome = vgrasp_stdlib::run(&source, &config);
        if let Some(e) = outcome.error {
            return Err(e.message);
        }
        script.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let (mut world, nominal, sp) = arm_scene("ur5e.urdf", "tool0", false, Cell::default())?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        black_box(sim::servo(&mut world, &nominal, &[sp], &settings, &mut rng).map_err(|e| e.to_string())?);
        native.push(t.elapsed().as_secs_f64());
    }
    script.sort_by(f64::total_cmp);
    native.sort_by(f64::total_cmp);
    Ok(script[3] / native[3])
}

/// What `--record` adds to `scripts/pick_and_place.rhai` (points in the
/// loop): over 15 runs, the median time of writing a run's recording over
/// the median time of the run.
fn recording_overhead() -> Result<f64, String> {
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts");
    let source = std::fs::read_to_string(scripts.join("pick_and_place.rhai")).map_err(|e| e.to_string())?;
    let config = vgrasp_stdlib::RunConfig { quiet: true, search_dir: Some(scripts), ..Default::default() };
    let file = std::env::temp_dir().join(format!("vgrasp-bench-{}.mcap", std::process::id()));
    let (mut plain, mut recorded) = (Vec::new(), Vec::new());
    for _ in 0..15 {
        let t = Instant::now();
        let outcome = vgrasp_stdlib::run(&source, &config);
        if let Some(e) = outcome.error {
            return Err(e.message);
        }
        plain.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        crate::record::write(&file, &outcome).map_err(|e| e.to_string())?;
        recorded.push(t.elapsed().as_secs_f64());
    }
    let _ = std::fs::remove_file(&file);
    plain.sort_by(f64::total_cmp);
    recorded.sort_by(f64::total_cmp);
    Ok(recorded[7] / plain[7])
}

type Stage = (&'static str, Box<dyn Fn() -> Result<f64, String>>);
/// A ratio's name, how it is measured, and where the report keeps it.
type Ratio<'a> = (&'static str, fn() -> Result<f64, String>, &'a mut f64);

/// Every stage's median, microseconds.
pub fn stages() -> Result<BTreeMap<String, f64>, String> {
    stage_list()
        .into_iter()
        .map(|(name, f)| f().map(|us| (name.to_string(), us)).map_err(|e| format!("{name}: {e}")))
        .collect()
}

fn stage_list() -> Vec<Stage> {
    let stages: Vec<Stage> = vec![
        ("pose_n4", Box::new(|| pose_stage(4))),
        ("pose_n8", Box::new(|| pose_stage(8))),
        ("pose_n20", Box::new(|| pose_stage(20))),
        ("law_exact_n8", Box::new(law_stage)),
        ("fk_jacobian_ur5e_6dof", Box::new(|| kinematics_stage("ur5e.urdf", "tool0"))),
        ("fk_jacobian_panda_7dof", Box::new(|| kinematics_stage("panda.urdf", "panda_hand_tcp"))),
        ("joint_rates_panda_unbound", Box::new(|| rates_stage(false))),
        ("joint_rates_panda_bound", Box::new(|| rates_stage(true))),
        ("ml_setpoint_one_camera", Box::new(ml_stage)),
        ("full_cycle_ur5e_unbound", Box::new(|| cycle_stage("ur5e.urdf", "tool0", false))),
        ("full_cycle_ur5e_bound", Box::new(|| cycle_stage("ur5e.urdf", "tool0", true))),
        ("full_cycle_panda_unbound", Box::new(|| cycle_stage("panda.urdf", "panda_hand_tcp", false))),
        ("full_cycle_panda_bound", Box::new(|| cycle_stage("panda.urdf", "panda_hand_tcp", true))),
        ("full_cycle_ur5e_side_table", Box::new(|| cycle_stage_in("ur5e.urdf", "tool0", false, &side_table(false)?))),
        (
            "full_cycle_ur5e_side_table_resting_part",
            Box::new(|| cycle_stage_in("ur5e.urdf", "tool0", false, &side_table(true)?)),
        ),
        ("settle_release_5cm", Box::new(settle_stage)),
        ("render_detect_6_dots", Box::new(dots_stage)),
        ("full_frame_render_640x480", Box::new(|| full_frame_stage(false))),
        ("full_frame_find_6_dots", Box::new(|| full_frame_stage(true))),
        ("full_frame_find_6_tags_640x480", Box::new(tags_stage)),
        ("track_cycle_6_dots_640x480", Box::new(|| tracking_stage(false, false, false, false))),
        ("track_only_6_dots_640x480", Box::new(|| tracking_stage(false, false, false, true))),
        ("acquire_6_dots_640x480", Box::new(|| tracking_stage(true, false, false, false))),
        ("track_cycle_6_dots_wall_640x480", Box::new(|| tracking_stage(false, false, true, false))),
        ("track_cycle_2_tags_640x480", Box::new(|| tracking_stage(false, true, false, false))),
        ("track_only_2_tags_640x480", Box::new(|| tracking_stage(false, true, false, true))),
        ("lab_features_match_640x480", Box::new(lab_features_stage)),
    ];
    stages
}

/// Runs the stages whose names contain `only` (all without it), then the
/// two ratios, each when its name matches.
pub fn run(json: bool, only: Option<&str>) -> u8 {
    let wanted = |name: &str| only.is_none_or(|o| name.contains(o));
    let stages: Vec<Stage> = stage_list().into_iter().filter(|(name, _)| wanted(name)).collect();
    let bar = indicatif::ProgressBar::new(stages.len() as u64 + 1);
    let mut report =
        Report { stages: BTreeMap::new(), script_overhead_ratio: f64::NAN, recording_overhead_ratio: f64::NAN };
    for (name, f) in &stages {
        bar.set_message(*name);
        match f() {
            Ok(us) => {
                report.stages.insert(name.to_string(), us);
            }
            Err(e) => {
                bar.finish_and_clear();
                eprintln!("vgrasp bench: {name}: {e}");
                return 1;
            }
        }
        bar.inc(1);
    }
    let ratios: [Ratio; 2] = [
        ("script_overhead_ratio", script_overhead, &mut report.script_overhead_ratio),
        ("recording_overhead_ratio", recording_overhead, &mut report.recording_overhead_ratio),
    ];
    for (name, f, slot) in ratios {
        if !wanted(name) {
            continue;
        }
        match f() {
            Ok(r) => *slot = r,
            Err(e) => {
                bar.finish_and_clear();
                eprintln!("vgrasp bench: {name}: {e}");
                return 1;
            }
        }
    }
    bar.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        for (name, us) in &report.stages {
            println!("{name:<28} {us:>10.2} us");
        }
        for (name, r) in [
            ("script_overhead_ratio", report.script_overhead_ratio),
            ("recording_overhead_ratio", report.recording_overhead_ratio),
        ] {
            if wanted(name) {
                println!("{name:<28} {r:>10.3}");
            }
        }
    }
    0
}
