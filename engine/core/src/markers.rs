//! Marker points rigidly attached to the gripper, in the gripper frame.
//!
//! The same type serves both sides of the simulation: the world holds the
//! markers' *true* geometry, the controller its *nominal* model (the
//! hand-tool calibration of the paper's section 3.2). They differ when a
//! scenario displaces the world's markers ([`Markers::displaced`]).

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, UnitSphere};

/// Errors of marker sets.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MarkerError {
    /// Fewer than 3 markers.
    #[error("need at least {need} markers, got {got}")]
    TooFewMarkers {
        /// The least number of markers (3).
        need: usize,
        /// The number given.
        got: usize,
    },
    /// All markers coincide or lie on one line.
    #[error("markers are degenerate: {why}")]
    DegenerateMarkers {
        /// Which degeneracy.
        why: &'static str,
    },
    /// A marker with a NaN or infinite coordinate.
    #[error("marker {index} is not finite")]
    NotFinite {
        /// The first such marker's index.
        index: usize,
    },
    /// An AprilTag layout's tag that cannot be printed.
    #[error("tag {index}: {why}")]
    Tag {
        /// The tag's index in its layout.
        index: usize,
        /// What is wrong with it.
        why: &'static str,
    },
    /// A displacement for [`Markers::displaced`] that is negative or not finite.
    #[error("marker displacement must be finite and >= 0 mm, got {mm}")]
    InvalidDisplacement {
        /// The displacement given, mm.
        mm: f64,
    },
}

/// Marker points `B_j^g` in the gripper frame (at least 3, not collinear:
/// rank 6 of the image Jacobian needs them, paper section 3.2).
#[derive(Debug, Clone, PartialEq)]
pub struct Markers {
    p_grip: Vec<Point3<f64>>,
}

impl Markers {
    /// At least 3 finite, non-collinear points.
    pub fn new(p_grip: Vec<Point3<f64>>) -> Result<Self, MarkerError> {
        if p_grip.len() < 3 {
            return Err(MarkerError::TooFewMarkers { need: 3, got: p_grip.len() });
        }
        if let Some(index) = p_grip.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(MarkerError::NotFinite { index });
        }
        let c = p_grip.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / p_grip.len() as f64;
        let spread = p_grip.iter().map(|p| (p.coords - c).norm()).fold(0.0, f64::max);
        if !(spread > 1e-9) {
            return Err(MarkerError::DegenerateMarkers { why: "all markers coincide" });
        }
        // Collinear if every point lies on the line through the two farthest apart.
        let (a, b) = farthest_pair(&p_grip);
        let dir = (p_grip[b] - p_grip[a]).normalize();
        let off_line = p_grip.iter().map(|p| (p - p_grip[a]).cross(&dir).norm()).fold(0.0, f64::max);
        if off_line < 1e-6 * spread {
            return Err(MarkerError::DegenerateMarkers { why: "all markers are collinear" });
        }
        Ok(Markers { p_grip })
    }

    /// The points `B_j^g` in the gripper frame, m.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.p_grip
    }

    /// The number of markers.
    pub fn len(&self) -> usize {
        self.p_grip.len()
    }

    /// Whether there are no markers (never, once built by [`Markers::new`]).
    pub fn is_empty(&self) -> bool {
        self.p_grip.is_empty()
    }

    /// The same markers, each moved by exactly `mm` millimetres in an
    /// independent direction drawn uniformly on the sphere from `rng`: the
    /// true geometry of a marker set whose calibration is `mm` off.
    pub fn displaced<R: Rng + ?Sized>(&self, mm: f64, rng: &mut R) -> Result<Self, MarkerError> {
        if !(mm.is_finite() && mm >= 0.0) {
            return Err(MarkerError::InvalidDisplacement { mm });
        }
        let p_grip = self
            .p_grip
            .iter()
            .map(|p| {
                let d: [f64; 3] = UnitSphere.sample(rng);
                p + Vector3::from(d) * (mm * 1e-3)
            })
            .collect();
        Markers::new(p_grip)
    }
}

fn farthest_pair(p: &[Point3<f64>]) -> (usize, usize) {
    let mut best = (0, 1, -1.0);
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let d = (p[i] - p[j]).norm_squared();
            if d > best.2 {
                best = (i, j, d);
            }
        }
    }
    (best.0, best.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn degenerate_sets_are_refused() {
        assert!(matches!(Markers::new(vec![Point3::origin(); 2]), Err(MarkerError::TooFewMarkers { .. })));
        let line = (0..4).map(|i| Point3::new(i as f64 * 0.1, 0.0, 0.0)).collect();
        assert!(matches!(Markers::new(line), Err(MarkerError::DegenerateMarkers { .. })));
        let nan = vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(f64::NAN, 1.0, 0.0)];
        assert_eq!(Markers::new(nan), Err(MarkerError::NotFinite { index: 2 }));
    }

    #[test]
    fn displacement_has_the_given_length() {
        let m = Markers::new(vec![Point3::origin(), Point3::new(0.1, 0.0, 0.0), Point3::new(0.0, 0.1, 0.0)]).unwrap();
        let d = m.displaced(1.5, &mut rand::rngs::StdRng::seed_from_u64(4)).unwrap();
        for (a, b) in m.points().iter().zip(d.points()) {
            assert!(((a - b).norm() - 1.5e-3).abs() < 1e-15);
        }
        assert!(m.displaced(-1.0, &mut rand::rngs::StdRng::seed_from_u64(4)).is_err());
    }
}
