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
