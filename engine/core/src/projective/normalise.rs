//! Conditioning of DLT systems (Hartley, "In defense of the eight-point
//! algorithm", PAMI 1997).
//!
//! * Image points: the similarity `T = [[s, 0, -s cx], [0, s, -s cy], [0, 0, 1]]`
//!   moving the centroid `c` to the origin with mean distance `sqrt(2)`.
//! * Homogeneous 3-D points (projective reconstructions have no meaningful
//!   Euclidean centroid): whitening of the 4 x m set `X`, `T = M^{-1/2}` with
//!   `M = X X^T / m` the second-moment matrix, so `T X` has moment `I`. The
//!   homogeneous scale of each point is kept as given: it weights the point.
//!   The whitening is equivariant: for `X -> G X`, `M -> G M G^T` and the
//!   whitened set changes only by a rotation, which (with a rotation-invariant
//!   DLT cost) makes the 4x4 DLT independent of the input frames.
//!   Reconstructions use the frame-invariant scale `(P X)_3 = 1`
//!   ([`super::ProjectiveCamera::depth_scaled`]).

use super::linalg::symmetric_eigen;
use super::{finite2, finite4, ProjectiveError};
use nalgebra::{DMatrix, Matrix3, Matrix4, Vector2, Vector4};

/// Hartley's isotropic normalisation of image points: returns `T` with
/// `T [x; 1]` centred at the origin and mean distance `sqrt(2)`.
///
/// Errors on no points, non-finite coordinates, or all points coincident.
pub fn hartley_2d(points: &[Vector2<f64>]) -> Result<Matrix3<f64>, ProjectiveError> {
    const WHAT: &str = "Hartley normalisation";
    if points.is_empty() {
        return Err(ProjectiveError::TooFewPoints { what: WHAT, needed: 1, got: 0 });
    }
    if let Some(index) = points.iter().position(|p| !finite2(p)) {
        return Err(ProjectiveError::NonFinite { what: WHAT, index });
    }
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector2<f64>>() / n;
    let mean_dist = points.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    if !(mean_dist > 1e-12 * (1.0 + c.norm())) {
        return Err(ProjectiveError::Degenerate { what: WHAT, why: "all image points coincide" });
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Ok(Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0))
}

/// Applies a 2-D normalisation `T` to a pixel.
#[inline]
pub(crate) fn apply_2d(t: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(t[(0, 0)] * p.x + t[(0, 2)], t[(1, 1)] * p.y + t[(1, 2)])
}

/// Whitening of a homogeneous 3-D point set (see the module docs): returns
/// `T = M^{-1/2}`, `M = (1/m) sum X_i X_i^T / (tr M / 4)`, so that the points
/// `T X_i` have second-moment matrix `I` up to scale. Point scales are used as
/// given.
///
/// Errors on fewer than 4 points, non-finite or zero points, or when the set
/// spans less than P^3 (all points coplanar, `lambda_min(M) / lambda_max(M) <
/// 1e-14`).
pub fn whitening_3d(points: &[Vector4<f64>]) -> Result<Matrix4<f64>, ProjectiveError> {
    const WHAT: &str = "3-D whitening";
    if points.len() < 4 {
        return Err(ProjectiveError::TooFewPoints { what: WHAT, needed: 4, got: points.len() });
    }
    if let Some(index) = points.iter().position(|p| !finite4(p)) {
        return Err(ProjectiveError::NonFinite { what: WHAT, index });
    }
    let mut big_m = Matrix4::zeros();
    for x in points {
        big_m += x * x.transpose();
    }
    let big_m = big_m * (4.0 / big_m.trace());
    let (l, v) = eigen4(&big_m);
    if !(l[0] > 1e-14 * l[3]) {
        return Err(ProjectiveError::Degenerate {
            what: WHAT,
            why: "the points are coplanar (their moment matrix is singular)",
        });
    }
    let d = Matrix4::from_diagonal(&l.map(|x| 1.0 / x.sqrt()));
    Ok(v * d * v.transpose())
}

/// Applies a 3-D normalisation, keeping the point's scale (its weight):
/// rescaling whitened points to unit norm was measured to give a slightly
/// worse linear transfer (2.92 against 2.86 px median in the accuracy test).
#[inline]
pub(crate) fn apply_3d(t: &Matrix4<f64>, p: &Vector4<f64>) -> Vector4<f64> {
    t * p
}

fn eigen4(m: &Matrix4<f64>) -> (Vector4<f64>, Matrix4<f64>) {
    let (l, v) = symmetric_eigen(&DMatrix::from_column_slice(4, 4, m.as_slice()));
    (Vector4::from_column_slice(l.as_slice()), Matrix4::from_column_slice(v.as_slice()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn hartley_centres_and_scales() {
        let pts = [Vector2::new(100.0, 200.0), Vector2::new(400.0, 250.0), Vector2::new(300.0, 500.0)];
        let t = hartley_2d(&pts).unwrap();
        let q: Vec<_> = pts.iter().map(|p| apply_2d(&t, p)).collect();
        let c = q.iter().sum::<Vector2<f64>>() / 3.0;
        let d = q.iter().map(|p| p.norm()).sum::<f64>() / 3.0;
        assert!(c.norm() < 1e-14 && (d - 2f64.sqrt()).abs() < 1e-14);
        assert!(matches!(hartley_2d(&[Vector2::new(1.0, 1.0); 3]), Err(ProjectiveError::Degenerate { .. })));
        assert!(matches!(hartley_2d(&[Vector2::new(f64::NAN, 1.0)]), Err(ProjectiveError::NonFinite { index: 0, .. })));
    }

    /// Whitened points have moment proportional to I, and the result is
    /// equivariant: mapping the set by G gives whitened points equal up to a
    /// rotation, i.e. the same Gram matrix.
    #[test]
    fn whitening_is_white_and_equivariant() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let pts: Vec<Vector4<f64>> = (0..12)
            .map(|_| Vector4::from_fn(|_, _| rng.random_range(-1.0..1.0)) + Vector4::new(0.0, 0.0, 3.0, 1.0))
            .collect();
        let t = whitening_3d(&pts).unwrap();
        let w: Vec<_> = pts.iter().map(|p| t * p).collect();
        let moment = w.iter().map(|x| x * x.transpose()).sum::<Matrix4<f64>>();
        let moment = moment / moment[(0, 0)];
        assert!((moment - Matrix4::identity()).norm() < 1e-12, "{moment}");
        let g = Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0)) + Matrix4::identity() * 2.0;
        let pts2: Vec<_> = pts.iter().map(|p| g * p).collect();
        let t2 = whitening_3d(&pts2).unwrap();
        let w2: Vec<_> = pts2.iter().map(|p| t2 * p).collect();
        // Equal up to the global scale of T (M is trace-normalised).
        let k = w[0].norm_squared() / w2[0].norm_squared();
        for i in 0..12 {
            for j in 0..12 {
                let (a, b) = (w[i].dot(&w[j]), k * w2[i].dot(&w2[j]));
                assert!((a - b).abs() < 1e-10, "gram {i},{j}: {a} vs {b}");
            }
        }
        let planar: Vec<_> = pts.iter().map(|p| Vector4::new(p.x, p.y, 0.0, p.w)).collect();
        assert!(matches!(whitening_3d(&planar), Err(ProjectiveError::Degenerate { .. })));
    }
}
