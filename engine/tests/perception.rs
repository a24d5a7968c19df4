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

/// A tag's frame in the camera frame: at `(x, y, z)`, turned `spin` about
/// its normal and tilted `tilt` about a random axis in its plane.
fn tag_pose<R: Rng>(rng: &mut R, x: f64, y: f64, z: f64, spin: f64, tilt: f64) -> Isometry3<f64> {
    let axis = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt = UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(axis.cos(), axis.sin(), 0.0)),
        tilt,
    );
    Isometry3::from_parts(Translation3::new(x, y, z), tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spin))
}

/// A 4 cm tag of a random id at 0.5-1 m, anywhere in the view, spun and
/// tilted up to 40 degrees ([`tag_pose`]), rendered with `model` into a
/// frame of the camera's size.
fn random_tag<R: Rng>(
    rng: &mut R,
    family: &vgrasp_engine::world::tag::Family,
    model: &SensorModel,
) -> (vgrasp_engine::world::tag::Tag, vgrasp_engine::image::Frame) {
    use vgrasp_engine::world::tag::{render_tag, Tag};
    let z = rng.random_range(0.5..1.0);
    let (x, y) = (rng.random_range(-0.2..0.2) * z, rng.random_range(-0.15..0.15) * z);
    let spin = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt = rng.random_range(0.0..0.7);
    let id = rng.random_range(0..587u16);
    let tag = Tag { cam_T_tag: tag_pose(rng, x, y, z, spin, tilt), size: 0.04, id };
    let patch = render_tag(&tag, family, &camera(), &Distortion::default(), model, rng).unwrap();
    let mut frame = vgrasp_engine::image::Frame::filled(640, 480, model.background as u8);
    frame.paste(&patch);
    (tag, frame)
}

/// Tags rendered at random places, spins, tilts up to 40 degrees and
/// sub-pixel offsets, detected by the controller: each comes back with
/// its id, every corner where its own corner is (within 0.5 px: the
/// order, whatever the tag's spin in the image), and the mean corner
/// error under 0.03 px on each axis (the pixel convention: AprilTag's is
/// half a pixel off vgrasp's). The RMS is AprilTag's (0.05-0.15 px).
#[test]
fn a_tag_rendered_then_detected_keeps_its_id_corner_order_and_pixel_convention() {
    use vgrasp_engine::controller::tags::TagDetector;
    use vgrasp_engine::world::tag::{corner_pixels, Family};
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let k = camera();
    let family = Family::tag36h11();
    let model = SensorModel { blur_sigma_px: 0.5, ..SensorModel::ideal() };
    let mut detector = TagDetector::new(640, 480).unwrap();
    let (mut mean, mut sq, mut n) = (nalgebra::Vector2::zeros(), 0.0, 0);
    for trial in 0..60 {
        let (tag, frame) = random_tag(&mut rng, &family, &model);
        let id = tag.id;
        let found = detector.detect(&frame).unwrap();
        assert_eq!(found.len(), 1, "trial {trial}: {} tags", found.len());
        assert_eq!(found[0].id, id, "trial {trial}");
        let truth = corner_pixels(&tag, &k, &Distortion::default()).unwrap();
        for (c, (d, t)) in found[0].corners.iter().zip(&truth).enumerate() {
            let e = d - t;
            assert!(e.norm() < 0.5, "trial {trial} corner {c}: detected {d:?}, truth {t:?}");
            mean += e;
            sq += e.norm_squared();
            n += 1;
        }
    }
    let (mean, rms) = (mean / n as f64, (sq / n as f64).sqrt());
    assert!(mean.x.abs() < 0.03 && mean.y.abs() < 0.03, "mean corner error {mean:?} px");
    assert!(rms < 0.2, "corner RMS {rms} px");
}

/// A tracked tag found again by its edges (`controller::tag_edges`), its
/// corners predicted up to 1.5 px off each (a fast tag's constant-velocity
/// error), against the decoder on the same frames: spins, tilts up to 40
/// degrees, 4 cm tags at 0.5-1 m (4.5-9 px cells), three sensors. Each
/// sensor: at least 95 % found by the edges (the rest go to the decoder in
/// the tracker); the mean corner error under 0.03 px on each axis; the RMS
/// at most the decoder's plus a quarter (measured at seed 11, 80/80 found
/// under each: edges 0.014, 0.054 and 0.106 px against the decoder's
/// 0.083, 0.083 and 0.123). The same tags under another id's code are
/// never taken.
#[test]
fn a_tracked_tag_is_found_again_by_its_edges_as_well_as_the_decoder_finds_it() {
    use vgrasp_engine::controller::tag_edges::{code_mask, refine};
    use vgrasp_engine::controller::tags::TagDetector;
    use vgrasp_engine::world::tag::{corner_pixels, Family};
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let k = camera();
    let family = Family::tag36h11();
    let sensors = [
        SensorModel { blur_sigma_px: 0.5, ..SensorModel::ideal() },
        SensorModel::default(),
        SensorModel { blur_sigma_px: 1.2, read_noise: 4.0, ..SensorModel::default() },
    ];
    let mut detector = TagDetector::new(640, 480).unwrap();
    for model in &sensors {
        let (mut mean, mut sq, mut n, mut found) = (nalgebra::Vector2::zeros(), 0.0, 0, 0);
        let mut decoder_sq = 0.0;
        let mut decoder_n = 0;
        let trials = 80;
        for trial in 0..trials {
            let (tag, frame) = random_tag(&mut rng, &family, model);
            let id = tag.id;
            let truth = corner_pixels(&tag, &k, &Distortion::default()).unwrap();
            let predicted = truth.map(|t| {
                let (r, a) = (rng.random_range(0.0..1.5), rng.random_range(0.0..std::f64::consts::TAU));
                t + nalgebra::Vector2::new(a.cos(), a.sin()) * r
            });
            let window = frame.window(0, 0, 640, 480, model.background as u8);
            let other = (id + 1 + rng.random_range(0..586u16)) % 587;
            assert!(
                refine(&window, &predicted, other, code_mask(other).unwrap()).is_none(),
                "trial {trial}: tag {id} taken for tag {other}"
            );
            if let Some(d) = refine(&window, &predicted, id, code_mask(id).unwrap()) {
                found += 1;
                for (d, t) in d.corners.iter().zip(&truth) {
                    let e = d - t;
                    assert!(e.norm() < 0.5, "trial {trial}: corner {d:?}, truth {t:?}");
                    mean += e;
                    sq += e.norm_squared();
                    n += 1;
                }
            }
            for d in detector.detect(&frame).unwrap() {
                for (d, t) in d.corners.iter().zip(&truth) {
                    decoder_sq += (d - t).norm_squared();
                    decoder_n += 1;
                }
            }
        }
        let (mean, rms) = (mean / n as f64, (sq / n as f64).sqrt());
        let decoder_rms = (decoder_sq / decoder_n as f64).sqrt();
        eprintln!(
            "{model:?}: {found}/{trials} by edges, mean {mean:?}, RMS {rms:.4} px; decoder RMS {decoder_rms:.4} px"
        );
        assert!(found as f64 >= 0.95 * trials as f64, "{found}/{trials} found by the edges");
        assert!(mean.x.abs() < 0.03 && mean.y.abs() < 0.03, "mean corner error {mean:?} px");
        assert!(rms <= 1.25 * decoder_rms, "corner RMS {rms} px, the decoder's {decoder_rms}");
    }
}

/// A prediction too far off is refused, never taken for a tag in another
/// place: corners predicted up to 2.5 cells off (each its own way, or all
/// one way: the whole tag shifted, shrunk or grown by the data's edges a
/// cell or two in), the edges either find the tag where it is (within 0.5
/// px) or nothing. Within half a cell nearly all are found (measured at
/// seed 12: 53 of 53; past 1.5 cells, none).
#[test]
fn a_tag_predicted_too_far_off_is_refused_not_misplaced() {
    use vgrasp_engine::controller::tag_edges::{code_mask, refine};
    use vgrasp_engine::world::tag::{corner_pixels, render_tag, Family, Tag};
    let mut rng = rand::rngs::StdRng::seed_from_u64(12);
    let k = camera();
    let family = Family::tag36h11();
    let model = SensorModel::default();
    let (mut near, mut near_found, mut far_found) = (0, 0, 0);
    for trial in 0..300 {
        let z = rng.random_range(0.5..0.9);
        let spin = rng.random_range(0.0..std::f64::consts::TAU);
        let tilt = rng.random_range(0.0..0.7);
        let id = rng.random_range(0..587u16);
        let tag = Tag { cam_T_tag: tag_pose(&mut rng, 0.0, 0.0, z, spin, tilt), size: 0.04, id };
        let patch = render_tag(&tag, &family, &k, &Distortion::default(), &model, &mut rng).unwrap();
        let mut frame = vgrasp_engine::image::Frame::filled(640, 480, model.background as u8);
        frame.paste(&patch);
        let truth = corner_pixels(&tag, &k, &Distortion::default()).unwrap();
        let cell = (truth[1] - truth[0]).norm().min((truth[3] - truth[0]).norm()) / 8.0;
        let off_cells = rng.random_range(0.0..2.5);
        let centre = truth.iter().sum::<nalgebra::Vector2<f64>>() / 4.0;
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let shift = nalgebra::Vector2::new(a.cos(), a.sin()) * off_cells * cell;
        let predicted = match trial % 3 {
            // Each corner its own way.
            0 => truth.map(|t| {
                let b = rng.random_range(0.0..std::f64::consts::TAU);
                t + nalgebra::Vector2::new(b.cos(), b.sin()) * off_cells * cell
            }),
            // The whole tag shifted.
            1 => truth.map(|t| t + shift),
            // Shrunk or grown about its centre by off_cells cells a side.
            _ => {
                let scale = 1.0 + if rng.random_bool(0.5) { 1.0 } else { -1.0 } * 2.0 * off_cells / 8.0;
                truth.map(|t| centre + (t - centre) * scale)
            }
        };
        let window = frame.window(0, 0, 640, 480, model.background as u8);
        let found = refine(&window, &predicted, id, code_mask(id).unwrap());
        if let Some(d) = found {
            for (d, t) in d.corners.iter().zip(&truth) {
                assert!((d - t).norm() < 0.5, "trial {trial}, {off_cells:.2} cells off: corner {d:?}, truth {t:?}");
            }
        }
        if off_cells < 0.5 {
            near += 1;
            near_found += usize::from(found.is_some());
        } else if off_cells > 1.5 {
            far_found += usize::from(found.is_some());
        }
    }
    eprintln!("within half a cell: {near_found}/{near} found; past 1.5 cells: {far_found} found");
    assert!(near_found as f64 >= 0.95 * near as f64, "{near_found}/{near} found within half a cell");
}

/// The tags of `tests/images/tags.png`: ids and frames (seen by the
/// 320 x 240 camera of [`write_the_committed_tag_image`]). None is square
/// to the pixel grid: a tag seen face on with its edges on pixel
/// boundaries has its corners off by up to 0.2 px (kornia-apriltag's
/// quads are then fitted to the binarised edge; `docs/detector.md`).
fn committed_tags() -> Vec<vgrasp_engine::world::tag::Tag> {
    use vgrasp_engine::world::tag::Tag;
    let mut rng = rand::rngs::StdRng::seed_from_u64(12);
    [(0u16, -0.14, -0.07), (7, 0.0, -0.08), (42, 0.14, -0.06), (101, -0.08, 0.08), (586, 0.1, 0.08)]
        .iter()
        .enumerate()
        .map(|(j, &(id, x, y))| Tag {
            cam_T_tag: tag_pose(&mut rng, x, y, 0.9 + 0.03 * j as f64, 0.2 + 0.4 * j as f64, 0.05 + 0.1 * j as f64),
            size: 0.07,
            id,
        })
        .collect()
}

/// Writes `tests/images/tags.png` and `tags.json` (run with `--ignored`
/// after a change to the renderer; the test below reads them): five 7 cm
/// tags of family 36h11 at different spins and tilts in a 320 x 240
/// image, the default sensor, seed 13. `tags.json`: each tag's id and the
/// pinhole images of its corners (vgrasp's order and pixel convention).
#[test]
#[ignore]
fn write_the_committed_tag_image() {
    use vgrasp_engine::world::tag::{corner_pixels, render_tag, Family};
    let k = Intrinsics::new(450.0, 450.0, 160.0, 120.0, 320.0, 240.0).unwrap();
    let family = Family::tag36h11();
    let model = SensorModel::default();
    let mut rng = rand::rngs::StdRng::seed_from_u64(13);
    let mut frame = vgrasp_engine::image::Frame::filled(320, 240, 0);
    vgrasp_engine::world::render::Background::new(&model).fill(&mut frame.pixels, &mut rng);
    let mut truth = Vec::new();
    for tag in committed_tags() {
        let patch = render_tag(&tag, &family, &k, &Distortion::default(), &model, &mut rng).unwrap();
        frame.paste(&patch);
        let corners = corner_pixels(&tag, &k, &Distortion::default()).unwrap();
        truth.push(
            serde_json::json!({ "id": tag.id, "corners": corners.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>() }),
        );
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/images");
    frame.write_png(&root.join("tags.png")).unwrap();
    std::fs::write(root.join("tags.json"), serde_json::to_string_pretty(&truth).unwrap()).unwrap();
}

/// The committed tag image reads back: every tag, its own id, each corner
/// within 0.3 px of where `tags.json` says (AprilTag's corners: 0.1 px RMS
/// at this blur, `docs/detector.md`), and nothing else.
#[test]
fn the_committed_tag_image_reads_as_written() {
    use vgrasp_engine::controller::tags::find_tags;
    use vgrasp_engine::image::Frame;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/images");
    let frame = Frame::read_png(&root.join("tags.png")).unwrap();
    let truth: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(root.join("tags.json")).unwrap()).unwrap();
    let found = find_tags(&frame).unwrap();
    assert_eq!(found.len(), truth.len(), "{found:?}");
    for t in &truth {
        let id = t["id"].as_u64().unwrap() as u16;
        let d = found.iter().find(|d| d.id == id).unwrap_or_else(|| panic!("tag {id} not found"));
        for (c, p) in d.corners.iter().zip(t["corners"].as_array().unwrap()) {
            let (u, v) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            assert!((c.x - u).hypot(c.y - v) < 0.3, "tag {id}: corner {c:?} vs ({u}, {v})");
        }
    }
}

/// A still frame of six coded dots (4 mm, each a quarter bigger than the
/// last) on the scripts' cube-corner layout, the gripper turned and 1 m
/// off: `identify_dots` names every marker, at the image of its centre
/// within 0.3 px (the default sensor's noise and blur). Alike dots on the
/// same layout (its half-turn maps it onto itself) are refused as
/// ambiguous, and a frame of another size than the camera's is refused.
#[test]
#[allow(non_snake_case)] // cam_T_grip
fn dots_in_a_still_frame_are_identified_or_refused_as_ambiguous() {
    use vgrasp_engine::controller::track::{identify_dots, TrackError};
    use vgrasp_engine::world::render::render_frame;
    let k = camera();
    let h = 0.03;
    let p_grip = [
        Point3::new(h, h, h),
        Point3::new(h, -h, -h),
        Point3::new(-h, h, -h),
        Point3::new(-h, -h, h),
        Point3::new(h, h, -h),
        Point3::new(-h, -h, -h),
    ];
    let cam_T_grip =
        Isometry3::from_parts(Translation3::new(0.02, -0.01, 1.0), UnitQuaternion::from_euler_angles(0.5, -0.2, 0.4));
    let frame_of = |radii: &[f64], seed: u64| {
        // Each disc faces the camera, centred on its marker.
        let dots: Vec<Dot> = p_grip
            .iter()
            .zip(radii)
            .map(|(p, &radius)| Dot {
                cam_T_dot: Isometry3::from_parts((cam_T_grip * p).coords.into(), UnitQuaternion::identity()),
                radius,
            })
            .collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        render_frame(&dots, &k, &Distortion::default(), &SensorModel::default(), &mut rng).unwrap()
    };
    let coded: Vec<f64> = (0..6).map(|j| 0.004 * 1.25f64.powi(j)).collect();
    for seed in 0..5 {
        let found = identify_dots(&frame_of(&coded, seed), &p_grip, &coded, true, &k).unwrap();
        for (j, p) in p_grip.iter().enumerate() {
            let truth = k.project(&(cam_T_grip * p)).unwrap();
            let off = (found[j].expect("every dot is in view") - truth).norm();
            assert!(off < 0.3, "seed {seed}, marker {j}: {off} px off");
        }
    }
    let alike = vec![0.006; 6];
    assert!(matches!(identify_dots(&frame_of(&alike, 0), &p_grip, &alike, true, &k), Err(TrackError::Ambiguous)));
    let small = vgrasp_engine::image::Frame::filled(320, 240, 40);
    let e = identify_dots(&small, &p_grip, &coded, true, &k).unwrap_err();
    assert!(e.to_string().contains("320 x 240 frame for a 640 x 480 camera"), "{e}");
}
