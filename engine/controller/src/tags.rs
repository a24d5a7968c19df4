//! Perception of AprilTags (family 36h11): each tag's id and the four
//! corners of its black square, sub-pixel, in this crate's pixel
//! convention.
//!
//! ```text
//! kornia_apriltag: adaptive threshold, connected components, quads fitted
//! to the gradient clusters, edges refined on the full image, the code
//! read and matched within 2 bits (36h11's minimum distance is 11)
//! corners: its quad's four come in image order, the code's rotation in
//! its homography H (tag frame [-1, 1]^2): vgrasp's corner i is the quad
//! corner nearest H (x_i, y_i), for its [top left, top right, bottom
//! right, bottom left] = (-1, -1), (1, -1), (1, 1), (-1, 1); then moved by
//! -1/2 px: AprilTag puts a pixel's centre at (i + 1/2, j + 1/2), vgrasp
//! (as OpenCV and ViSP) at (i, j)
//! a decision margin under MIN_MARGIN: noise read as a code, not a tag
//! ```
//!
//! `engine/tests/perception.rs` checks both against rendered tags: the
//! mean corner error over random poses is under 0.03 px on each axis (the
//! half-pixel shift would be 0.5), every corner lands on its own.

//!
//! Tracking tags from cycle to cycle is [`crate::tag_tracker`]'s.

use kornia_apriltag::family::TagFamilyKind;
use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig};
use kornia_image::{Image, ImageSize};
use nalgebra::Vector2;
use vgrasp_core::image::Frame;

/// The least decision margin of a tag (grey levels). Rendered tags of 4.5
/// px cells under 1.5 px blur and read noise 5 read at 64 or more, sharp
/// ones at about 150; noise at a frame's edge once read as tag 75 (2 bits
/// corrected) at 3.9.
pub const MIN_MARGIN: f64 = 20.0;

/// A detected tag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagDetection {
    /// Its id in family 36h11.
    pub id: u16,
    /// The black square's corners, frame pixels: top left, top right,
    /// bottom right, bottom left of the tag as printed.
    pub corners: [Vector2<f64>; 4],
    /// Bits corrected to read its code (0 to 2).
    pub hamming: u8,
    /// The decoder's decision margin: how far the code's bits stood from
    /// its threshold, grey levels (higher is surer).
    pub margin: f64,
}

impl TagDetection {
    /// The corners' mean, px.
    pub fn centre(&self) -> Vector2<f64> {
        self.corners.iter().sum::<Vector2<f64>>() / 4.0
    }
}

/// Errors of tag detection.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TagError {
    /// A frame too small to hold a tag, or too wide for the detector.
    #[error("tag detection on a {width} x {height} frame: {why}")]
    Frame {
        /// The frame's width, px.
        width: usize,
        /// Its height, px.
        height: usize,
        /// The detector's reason.
        why: String,
    },
}

/// The detector, built once for a frame size and reused (its buffers are
/// the decoder's: no allocation for the threshold and components once warm).
pub struct TagDetector {
    decoder: AprilTagDecoder,
    size: (usize, usize),
    image: Option<Image<u8, 1>>,
}

impl std::fmt::Debug for TagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TagDetector").field("size", &self.size).finish_non_exhaustive()
    }
}

/// vgrasp's corner order in the detector's tag frame (`[-1, 1]^2`, its
/// y the printed tag's).
const TAG_SQUARE: [(f32, f32); 4] = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];

/// The least side a frame needs for the detector, px: a tag's 10 cells
/// at the decoder's 2 px a cell.
pub const MIN_FRAME_PX: usize = 20;

impl TagDetector {
    /// A detector of 36h11 tags in frames `width x height`. Frames under
    /// 640 x 480 are searched at full resolution, larger ones at half
    /// (AprilTag's quad decimation; the corners are refined on the full
    /// image either way).
    pub fn new(width: usize, height: usize) -> Result<Self, TagError> {
        let bad = |why: String| TagError::Frame { width, height, why };
        if width < MIN_FRAME_PX || height < MIN_FRAME_PX {
            return Err(bad(format!("at least {MIN_FRAME_PX} px on a side")));
        }
        let mut config = DecodeTagsConfig::new(vec![TagFamilyKind::Tag36H11]).map_err(|e| bad(e.to_string()))?;
        if width * height < 640 * 480 {
            config.downscale_factor = 1;
        }
        // The classic AprilTag midpoint between each tile's extremes, not
        // kornia's 0.33: at 0.33 a blurred black border binarises thinner,
        // and the corners came out pulled towards the tag's centre by 0.34
        // px at 1.5 px blur (8 px cells; 0.017 px at 0.5, docs/detector.md).
        config.threshold_split = 0.5;
        let decoder = AprilTagDecoder::new(config, ImageSize { width, height }).map_err(|e| bad(e.to_string()))?;
        Ok(TagDetector { decoder, size: (width, height), image: None })
    }

    /// The frame size this detector was built for.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// Every 36h11 tag in `frame` (of this detector's size), in id order.
    pub fn detect(&mut self, frame: &Frame) -> Result<Vec<TagDetection>, TagError> {
        let (width, height) = self.size;
        let bad = |why: String| TagError::Frame { width: frame.width, height: frame.height, why };
        if (frame.width, frame.height) != self.size {
            return Err(bad(format!("the detector was built for {width} x {height}")));
        }
        if frame.pixels.len() != width * height {
            return Err(bad(format!("{} pixels for {width} x {height}", frame.pixels.len())));
        }
        let image = match &mut self.image {
            Some(image) => {
                image.as_slice_mut().copy_from_slice(&frame.pixels);
                image
            }
            slot => slot
                .insert(Image::new(ImageSize { width, height }, frame.pixels.clone()).map_err(|e| bad(e.to_string()))?),
        };
        self.decoder.clear();
        let found = self.decoder.decode(image).map_err(|e| bad(e.to_string()))?;
        let mut out: Vec<TagDetection> = found
            .iter()
            .filter_map(|d| {
                // The quad's corners come in image order; the decoded
                // rotation is in its homography (tag frame [-1, 1]^2): each
                // of vgrasp's corners is the quad corner nearest its image.
                let mut corners = [Vector2::zeros(); 4];
                let mut taken = [false; 4];
                for (corner, (x, y)) in corners.iter_mut().zip(TAG_SQUARE) {
                    let p = d.quad.homography_project(x, y);
                    let p = Vector2::new(p.x as f64, p.y as f64);
                    let (i, _) = d
                        .quad
                        .corners
                        .iter()
                        .map(|c| (Vector2::new(c.x as f64, c.y as f64) - p).norm_squared())
                        .enumerate()
                        .min_by(|a, b| a.1.total_cmp(&b.1))?;
                    taken[i] = true;
                    let c = d.quad.corners[i];
                    *corner = Vector2::new(c.x as f64 - 0.5, c.y as f64 - 0.5);
                }
                (taken.iter().all(|&t| t) && d.decision_margin as f64 >= MIN_MARGIN).then_some(TagDetection {
                    id: d.id,
                    corners,
                    hamming: d.hamming,
                    margin: d.decision_margin as f64,
                })
            })
            .collect();
        out.sort_by(|a, b| a.id.cmp(&b.id).then(b.margin.total_cmp(&a.margin)));
        Ok(out)
    }
}

/// Every 36h11 tag in `frame` (a detector built for its size once).
pub fn find_tags(frame: &Frame) -> Result<Vec<TagDetection>, TagError> {
    TagDetector::new(frame.width, frame.height)?.detect(frame)
}
