//! Grey images as the world delivers them and the controller reads them:
//! whole frames and the patches a cycle needs.
//!
//! ## The pixel convention
//!
//! Pixel `(i, j)` (column `i`, row `j`) covers the square
//! `[i - 1/2, i + 1/2) x [j - 1/2, j + 1/2)` of the image plane: **its
//! centre is at the integer coordinates `(u, v) = (i, j)`**, the convention
//! of [`crate::camera::Intrinsics::project`], OpenCV and ViSP. (AprilTag's
//! detector puts pixel centres at `+1/2`; a tag corner read from it is
//! shifted by `-1/2` px to this convention.) A patch is a window of a frame
//! at an integer offset, so the same coordinates hold inside it.

/// A rectangular window of an 8-bit grey frame: `width x height` pixels
/// whose top-left pixel is the frame's pixel `(x0, y0)`, row-major.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Patch {
    /// The frame column of the patch's first column.
    pub x0: i64,
    /// The frame row of the patch's first row.
    pub y0: i64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Grey levels, `height` rows of `width`.
    pub pixels: Vec<u8>,
}

impl Patch {
    /// A patch of `width x height` at `(x0, y0)`, every pixel `grey`.
    pub fn filled(x0: i64, y0: i64, width: usize, height: usize, grey: u8) -> Self {
        Patch { x0, y0, width, height, pixels: vec![grey; width * height] }
    }

    /// The grey level at frame pixel `(i, j)`, if the patch holds it.
    pub fn at(&self, i: i64, j: i64) -> Option<u8> {
        let (c, r) = (i - self.x0, j - self.y0);
        if c < 0 || r < 0 || c as usize >= self.width || r as usize >= self.height {
            return None;
        }
        Some(self.pixels[r as usize * self.width + c as usize])
    }

    /// The frame pixel centre of patch pixel `(c, r)`.
    pub fn centre(&self, c: usize, r: usize) -> (f64, f64) {
        ((self.x0 + c as i64) as f64, (self.y0 + r as i64) as f64)
    }
}

/// A whole `width x height` 8-bit grey frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Grey levels, row-major.
    pub pixels: Vec<u8>,
}

impl Frame {
    /// A frame of one grey level.
    pub fn filled(width: usize, height: usize, grey: u8) -> Self {
        Frame { width, height, pixels: vec![grey; width * height] }
    }

    /// Copies `patch` into the frame, clipped to it.
    pub fn paste(&mut self, patch: &Patch) {
        for r in 0..patch.height {
            let j = patch.y0 + r as i64;
            if j < 0 || j as usize >= self.height {
                continue;
            }
            for c in 0..patch.width {
                let i = patch.x0 + c as i64;
                if i >= 0 && (i as usize) < self.width {
                    self.pixels[j as usize * self.width + i as usize] = patch.pixels[r * patch.width + c];
                }
            }
        }
    }

    /// The window `[x0, x0 + width) x [y0, y0 + height)` as a patch; pixels
    /// outside the frame read as `outside`.
    pub fn window(&self, x0: i64, y0: i64, width: usize, height: usize, outside: u8) -> Patch {
        let mut p = Patch::filled(x0, y0, width, height, outside);
        for r in 0..height {
            let j = y0 + r as i64;
            if j < 0 || j as usize >= self.height {
                continue;
            }
            for c in 0..width {
                let i = x0 + c as i64;
                if i >= 0 && (i as usize) < self.width {
                    p.pixels[r * width + c] = self.pixels[j as usize * self.width + i as usize];
                }
            }
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_patch_pasted_then_windowed_comes_back() {
        let mut f = Frame::filled(20, 10, 7);
        let mut p = Patch::filled(-2, 3, 5, 4, 0);
        for (k, g) in p.pixels.iter_mut().enumerate() {
            *g = k as u8;
        }
        f.paste(&p);
        let w = f.window(-2, 3, 5, 4, 99);
        // Columns -2 and -1 are outside the frame.
        for r in 0..4 {
            for c in 0..5 {
                let want = if c < 2 { 99 } else { (r * 5 + c) as u8 };
                assert_eq!(w.pixels[r * 5 + c], want);
            }
        }
        assert_eq!(w.at(0, 3), Some(2));
        assert_eq!(w.at(3, 3), None);
        assert_eq!(p.centre(2, 1), (0.0, 4.0));
    }
}
