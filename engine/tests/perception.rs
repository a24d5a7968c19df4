//! Rendered then detected: the world's dots (`vgrasp_world::render`)
//! through the controller's detector (`vgrasp_controller::perceive`), on
//! the one pixel convention of `vgrasp_core::image`.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use vgrasp_engine::camera::{Distortion, Intrinsics};
use vgrasp_engine::controller::perceive::detect_dot;
use vgrasp_engine::world::render::{render_dot, Dot, SensorModel};

fn camera() -> Intrinsics {
    Intrinsics::new(900.0, 900.0, 320.0, 240.0, 640.0, 480.0).unwrap()
}

/// A disc facing the camera, anywhere in the image at any sub-pixel
/// offset, 3 to 10 px in radius, 240 grey levels over its background: its
/// detected centre is the image of its centre within 0.01 px, sharp or
/// blurred (no noise). (8-bit levels are the floor: at 180 levels of
/// contrast, or under 3 px, the worst of 400 reaches 0.012-0.016 px.)
#[test]
fn a_dot_rendered_then_detected_comes_back_within_a_hundredth_of_a_pixel() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let k = camera();
    let mut worst: f64 = 0.0;
    for blur in [0.0, 0.7] {
        for _ in 0..200 {
            let z = rng.random_range(0.8..1.6);
            let (x, y) = (rng.random_range(-0.3..0.3) * z, rng.random_range(-0.2..0.2) * z);
            let radius = rng.random_range(3.0..10.0) * z / k.fx;
            let dot = Dot { cam_T_dot: Isometry3::translation(x, y, z), radius };
            let model =
                SensorModel { blur_sigma_px: blur, background: 10.0, foreground: 250.0, ..SensorModel::ideal() };
            let patch = render_dot(&dot, &k, &Distortion::default(), &model, &mut rng).unwrap();
            let found = detect_dot(&patch, true).expect("a dot");
            let truth = k.project(&Point3::new(x, y, z)).unwrap();
            worst = worst.max((found.pixel - truth).norm());
        }
    }
    assert!(worst < 0.01, "worst round trip {worst} px");
}

/// A disc turned away from the camera: its image is an ellipse whose
/// centroid sits off the image of its centre (perspective), by a fraction
/// of a pixel that grows with the tilt, and is zero untilted.
#[test]
fn a_tilted_dot_is_biased_by_perspective_only() {
    let k = camera();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let bias = |tilt_deg: f64, rng: &mut rand::rngs::StdRng| {
        let rot = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt_deg.to_radians());
        let at = Translation3::new(0.15, 0.05, 0.6);
        let dot = Dot { cam_T_dot: Isometry3::from_parts(at, rot), radius: 0.006 };
        let patch = render_dot(&dot, &k, &Distortion::default(), &SensorModel::ideal(), rng).unwrap();
        (detect_dot(&patch, true).unwrap().pixel - k.project(&Point3::new(0.15, 0.05, 0.6)).unwrap()).norm()
    };
    let (flat, half, steep) = (bias(0.0, &mut rng), bias(45.0, &mut rng), bias(70.0, &mut rng));
    assert!(flat < 0.01, "{flat}");
    assert!(half > 0.01 && half < 0.5, "45 deg: {half}");
    assert!(steep > 0.01 && steep < 0.5, "70 deg: {steep}");
}

/// With the lens, the dot is drawn where the lens puts it: its centre
/// within 0.02 px of the distorted image of the disc's centre (the lens
/// bends the disc's image a little out of round).
#[test]
fn the_lens_moves_the_dot_where_it_moves_its_centre() {
    let k = camera();
    let lens = Distortion::new(-0.2, 0.05).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(2);
    for (x, y) in [(0.2, 0.1), (-0.25, 0.15), (0.05, -0.2)] {
        let dot = Dot { cam_T_dot: Isometry3::translation(x, y, 1.0), radius: 0.004 };
        let patch = render_dot(&dot, &k, &lens, &SensorModel::ideal(), &mut rng).unwrap();
        let found = detect_dot(&patch, true).unwrap().pixel;
        let truth = lens.project(&k, &Point3::new(x, y, 1.0)).unwrap();
        let pinhole = k.project(&Point3::new(x, y, 1.0)).unwrap();
        assert!((found - truth).norm() < 0.02, "{found} vs {truth}");
        assert!((pinhole - truth).norm() > 1.0, "the lens moved nothing");
    }
}

/// Six dots in a whole noisy frame, written as PNG and read back: every dot
/// found, each within 0.1 px of the image of its centre (default sensor:
/// blur 0.5 px, read noise 1 grey level, shot noise), nothing else found.
#[test]
fn a_frame_of_dots_survives_png_and_every_dot_is_found() {
    use vgrasp_engine::controller::perceive::find_dots;
    use vgrasp_engine::image::Frame;
    use vgrasp_engine::world::render::render_frame;
    let k = camera();
    let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let centres: Vec<Point3<f64>> = (0..6)
        .map(|j| Point3::new(-0.12 + 0.05 * j as f64, 0.03 * (j % 3) as f64 - 0.03, 1.0 + 0.05 * j as f64))
        .collect();
    let dots: Vec<Dot> = centres
        .iter()
        .map(|c| Dot { cam_T_dot: Isometry3::from_parts(Translation3::from(c.coords), facing), radius: 0.005 })
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let frame = render_frame(&dots, &k, &Distortion::default(), &SensorModel::default(), &mut rng).unwrap();
    let path = std::env::temp_dir().join(format!("vgrasp-dots-{}.png", std::process::id()));
    frame.write_png(&path).unwrap();
    let back = Frame::read_png(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(back, frame);
    let found = find_dots(&back, true);
    assert_eq!(found.len(), 6, "{found:?}");
    for c in &centres {
        let truth = k.project(c).unwrap();
        let nearest = found.iter().map(|d| (d.pixel - truth).norm()).fold(f64::INFINITY, f64::min);
        assert!(nearest < 0.1, "dot at {truth}: nearest detection {nearest} px away");
    }
}

/// The committed test image (`tests/images/dots.png`, made by this test's
/// recipe with seed 11): its dots are where `dots.json` says, within 0.1 px.
#[test]
fn the_committed_dot_image_reads_as_written() {
    use vgrasp_engine::controller::perceive::find_dots;
    use vgrasp_engine::image::Frame;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/images");
    let frame = Frame::read_png(&root.join("dots.png")).unwrap();
    let truth: Vec<[f64; 2]> = serde_json::from_str(&std::fs::read_to_string(root.join("dots.json")).unwrap()).unwrap();
    let found = find_dots(&frame, true);
    assert_eq!(found.len(), truth.len());
    for t in &truth {
        let nearest = found
            .iter()
            .map(|d| ((d.pixel.x - t[0]).powi(2) + (d.pixel.y - t[1]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(nearest < 0.1, "{t:?}: {nearest}");
    }
}

/// Writes `tests/images/dots.png` and `dots.json` (run with `--ignored`
/// after a change to the renderer; the test above reads them): eight 5 mm
/// dots, some tilted, in a 320 x 240 image, the default sensor, seed 11.
#[test]
#[ignore]
fn write_the_committed_dot_image() {
    use vgrasp_engine::world::render::render_frame;
    let k = Intrinsics::new(450.0, 450.0, 160.0, 120.0, 320.0, 240.0).unwrap();
    let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let mut dots = Vec::new();
    let mut truth = Vec::new();
    for j in 0..8 {
        let c = Point3::new(-0.25 + 0.07 * j as f64, 0.1 * ((j % 3) as f64 - 1.0), 0.9 + 0.04 * j as f64);
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.1 * j as f64);
        dots.push(Dot { cam_T_dot: Isometry3::from_parts(Translation3::from(c.coords), tilt * facing), radius: 0.005 });
        let p = k.project(&c).unwrap();
        truth.push([p.x, p.y]);
    }
    let frame = render_frame(&dots, &k, &Distortion::default(), &SensorModel::default(), &mut rng).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/images");
    std::fs::create_dir_all(&root).unwrap();
    frame.write_png(&root.join("dots.png")).unwrap();
    std::fs::write(root.join("dots.json"), serde_json::to_string_pretty(&truth).unwrap()).unwrap();
}
