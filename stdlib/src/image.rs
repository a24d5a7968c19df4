//! Camera frames for scripts: `load_image` (a PNG: a photograph, or a
//! frame vgrasp rendered), `image.save(path)`, `find_dots(image)` and
//! `find_tags(image)`, the controller's detectors on a whole frame
//! (`docs/detector.md`), and `detect_markers(image, markers)`: a tag
//! layout's markers found by their tags' ids.
//!
//! ```rhai
//! let img = load_image("tests/images/dots.png");
//! let dots = find_dots(img);
//! assert(dots.len() == 8, "eight dots");
//! print(`first dot at (${dots[0].u}, ${dots[0].v}) px, ${dots[0].area_px} px^2`);
//! ```
//!
//! Pixel centres are at integer coordinates (`vgrasp_core::image`).

use crate::convert::{error, Fallible};
use crate::Session;
use rhai::{Array, Dynamic, Engine, Map};
use vgrasp_engine::controller::perceive::find_dots;
use vgrasp_engine::controller::tags::{find_tags, TagDetection};
use vgrasp_engine::image::Frame;
use vgrasp_engine::random::Purpose;
use vgrasp_engine::scene::{CellCamera, MarkerModel};
use vgrasp_engine::world::render::SensorModel;

/// A grey frame (script type `Image`).
#[derive(Debug, Clone)]
pub struct Image(pub Frame);

/// One detection as a map: `#{ u, v, area_px, contrast }`.
fn dot_map(d: &vgrasp_engine::controller::perceive::DotDetection) -> Dynamic {
    let mut m = Map::new();
    m.insert("u".into(), Dynamic::from_float(d.pixel.x));
    m.insert("v".into(), Dynamic::from_float(d.pixel.y));
    m.insert("area_px".into(), Dynamic::from_float(d.area_px));
    m.insert("contrast".into(), Dynamic::from_float(d.contrast));
    Dynamic::from_map(m)
}

/// One tag as a map: `#{ id, corners: [[u, v]; 4], centre: [u, v], hamming, margin }`.
fn tag_map(t: &TagDetection) -> Dynamic {
    let mut m = Map::new();
    let uv = |p: &vgrasp_engine::nalgebra::Vector2<f64>| Dynamic::from_array(crate::convert::float_array([p.x, p.y]));
    m.insert("id".into(), Dynamic::from_int(t.id as i64));
    m.insert("corners".into(), Dynamic::from_array(t.corners.iter().map(uv).collect()));
    m.insert("centre".into(), uv(&t.centre()));
    m.insert("hamming".into(), Dynamic::from_int(t.hamming as i64));
    m.insert("margin".into(), Dynamic::from_float(t.margin));
    Dynamic::from_map(m)
}

fn tags(img: &Image, what: &str) -> Fallible<Vec<TagDetection>> {
    find_tags(&img.0).map_err(|e| error(format!("{what}: {e}")))
}

/// A tag layout's markers in `img`: each marker's `[u, v]`, or `()` where
/// its tag was not found (the strongest detection of an id seen twice).
fn detect(img: &Image, markers: &MarkerModel) -> Fallible<Array> {
    if markers.tags.is_empty() {
        return Err(error(
            "detect_markers: these markers are points, not tags: give a layout from apriltags([...]), \
             or use find_dots(image) for dots",
        ));
    }
    let found = tags(img, "detect_markers")?;
    let mut out = Array::new();
    for t in &markers.tags {
        // Detections come in id order, the strongest first.
        match found.iter().find(|d| d.id == t.id) {
            Some(d) => {
                out.extend(d.corners.iter().map(|p| Dynamic::from_array(crate::convert::float_array([p.x, p.y]))))
            }
            None => out.extend((0..4).map(|_| Dynamic::UNIT)),
        }
    }
    Ok(out)
}

/// A camera sensor's grey levels, blur and noise as scripts spell them
/// (`photograph`'s options, and `servo`'s `images`); unset: the defaults.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SensorOptions {
    pub background: Option<f64>,
    pub foreground: Option<f64>,
    pub blur_px: Option<f64>,
    pub read_noise: Option<f64>,
    pub gain: Option<f64>,
}

impl SensorOptions {
    /// The sensor model, validated (its errors in the scripts' names).
    pub fn model(&self, what: &str) -> Fallible<SensorModel> {
        let d = SensorModel::default();
        let model = SensorModel {
            background: self.background.unwrap_or(d.background),
            foreground: self.foreground.unwrap_or(d.foreground),
            blur_sigma_px: self.blur_px.unwrap_or(d.blur_sigma_px),
            read_noise: self.read_noise.unwrap_or(d.read_noise),
            gain: self.gain.unwrap_or(d.gain),
        };
        model
            .validate()
            .map_err(|e| error(format!("{what}: {}", e.to_string().replace("blur_sigma_px", "blur_px"))))?;
        Ok(model)
    }
}

/// Simulator side: what `cam` sees of the tags of each `[markers, pose]`
/// in `items` (the markers' frame at `pose` in the world), rendered
/// through its true intrinsics and lens with the sensor of `options`.
fn photograph(session: &Session, cam: &CellCamera, items: Array, options: &Map) -> Fallible<Image> {
    let model = crate::convert::options::<SensorOptions>(options, "photograph")?.model("photograph")?;
    let cam_T_world = cam.truth.camera.world_T_cam.inverse();
    let mut tags = Vec::new();
    for (i, item) in items.into_iter().enumerate() {
        let bad = || error(format!("photograph: item [{i}] must be [markers, pose] (markers from apriltags([...]))"));
        let pair = item.try_cast::<Array>().filter(|a| a.len() == 2).ok_or_else(bad)?;
        let markers = pair[0].clone().try_cast::<MarkerModel>().ok_or_else(bad)?;
        let at = pair[1].clone().try_cast::<crate::geometry::Pose>().ok_or_else(bad)?;
        if markers.tags.is_empty() {
            return Err(error(format!(
                "photograph: item [{i}]'s markers are points, not tags: only AprilTags are printed (apriltags([...]))"
            )));
        }
        tags.extend(markers.printed_tags(&(cam_T_world * at.0)));
    }
    let family = vgrasp_engine::world::tag::Family::tag36h11();
    let mut rng = session.borrow_mut().streams.next(Purpose::LabNoise);
    let k = &cam.truth.camera.intrinsics;
    vgrasp_engine::world::tag::render_tag_frame(&tags, &family, k, &cam.truth.distortion, &model, &mut rng)
        .map(Image)
        .map_err(|e| error(format!("photograph: {e}")))
}

fn find(img: &Image, bright: bool) -> Array {
    find_dots(&img.0, bright).iter().map(dot_map).collect()
}

pub fn register(engine: &mut Engine, session: &Session) {
    let s = session.clone();
    engine
        .register_type_with_name::<Image>("Image")
        .register_fn("load_image", move |path: &str| -> Fallible<Image> {
            let file = s.borrow().find_input(path, "load_image").map_err(error)?;
            Frame::read_png(&file).map(Image).map_err(|e| error(format!("load_image: {e}")))
        })
        .register_get("width", |i: &mut Image| i.0.width as i64)
        .register_get("height", |i: &mut Image| i.0.height as i64)
        .register_fn("find_dots", |i: Image| find(&i, true))
        .register_fn("find_dots", |i: Image, options: Map| -> Fallible<Array> {
            let mut bright = true;
            for (k, v) in &options {
                match k.as_str() {
                    "dark" => {
                        bright =
                            !v.as_bool().map_err(|t| error(format!("find_dots: `dark` must be a bool, got {t}")))?
                    }
                    other => return Err(error(format!("find_dots: unknown option `{other}` (known: dark)"))),
                }
            }
            Ok(find(&i, bright))
        })
        .register_fn("find_tags", |i: Image| -> Fallible<Array> {
            Ok(tags(&i, "find_tags")?.iter().map(tag_map).collect())
        })
        .register_fn("detect_markers", |i: Image, m: MarkerModel| detect(&i, &m))
        .register_fn("to_string", |i: &mut Image| format!("image {} x {} px", i.0.width, i.0.height))
        .register_fn("to_debug", |i: &mut Image| format!("image {} x {} px", i.0.width, i.0.height));
    let s = session.clone();
    engine.register_fn("photograph", move |c: CellCamera, items: Array| photograph(&s, &c, items, &Map::new()));
    let s = session.clone();
    engine.register_fn("photograph", move |c: CellCamera, items: Array, m: Map| photograph(&s, &c, items, &m));
    let s = session.clone();
    engine.register_fn("save", move |i: &mut Image, path: &str| -> Fallible<()> {
        let file = s.borrow().output_path(path);
        i.0.write_png(&file).map_err(|e| error(format!("save: {e}")))
    });
}
