//! Camera frames for scripts: `load_image` (a PNG: a photograph, or a
//! frame vgrasp rendered), `image.save(path)`, and `find_dots(image)`, the
//! controller's dot detector on a whole frame (`docs/detector.md`).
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
use vgrasp_engine::image::Frame;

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
        .register_fn("to_string", |i: &mut Image| format!("image {} x {} px", i.0.width, i.0.height))
        .register_fn("to_debug", |i: &mut Image| format!("image {} x {} px", i.0.width, i.0.height));
    let s = session.clone();
    engine.register_fn("save", move |i: &mut Image, path: &str| -> Fallible<()> {
        let file = s.borrow().output_path(path);
        i.0.write_png(&file).map_err(|e| error(format!("save: {e}")))
    });
}
