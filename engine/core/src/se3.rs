//! Rigid-motion helpers on SE(3): skew matrices, the twist adjoint, and the
//! exponential and logarithm maps. Twists are `[v; w]`, linear part first.

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// The skew-symmetric matrix `S(a)` with `S(a) b = a x b` (the paper's `S`).
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// The adjoint of `a_T_b`, mapping a twist expressed in frame `b` (reference
/// point the origin of `b`) to the same twist expressed in frame `a`
/// (reference point the origin of `a`):
///
/// ```text
/// Ad(a_T_b) = [ R   [t]x R ]
///             [ 0     R    ]      with a_T_b = (R, t), twists [v; w].
/// ```
///
/// With `a_T_b = cam_T_grip0` this is the paper's `Theta^{gc}` (eq. 3).
pub fn adjoint(a_T_b: &Isometry3<f64>) -> Matrix6<f64> {
    let r = a_T_b.rotation.to_rotation_matrix().into_inner();
    let tr = skew(&a_T_b.translation.vector) * r;
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&tr);
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad
}

/// The exponential map `exp([xi]^)` of a twist `xi = [v; w]` (a finite rigid
/// motion: the screw `xi` held constant for unit time).
///
/// With `theta = |w|`: `R = exp([w]x)` and `t = V v`,
/// `V = I + (1 - cos theta)/theta^2 [w]x + (theta - sin theta)/theta^3 [w]x^2`.
pub fn exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    let v = xi.fixed_rows::<3>(0).into_owned();
    let w = xi.fixed_rows::<3>(3).into_owned();
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let wx = skew(&w);
    // Series expansions below 1e-4 rad keep full precision near zero.
    let (b, c) = if theta < 1e-4 {
        (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
    } else {
        ((1.0 - theta.cos()) / theta2, (theta - theta.sin()) / (theta2 * theta))
    };
    let v_mat = Matrix3::identity() + wx * b + wx * wx * c;
    Isometry3::from_parts(Translation3::from(v_mat * v), UnitQuaternion::from_scaled_axis(w))
}

/// The logarithm map, inverse of [`exp`]: the twist `xi` with
/// `exp(xi) = a_T_b`. Rotation angle in `[0, pi]`.
pub fn log(a_T_b: &Isometry3<f64>) -> Vector6<f64> {
    let w = a_T_b.rotation.scaled_axis();
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let wx = skew(&w);
    // V^{-1} = I - [w]x/2 + (1/theta^2)(1 - theta sin(theta) / (2(1 - cos theta))) [w]x^2
    let d = if theta < 1e-4 {
        1.0 / 12.0 + theta2 / 720.0
    } else {
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / theta2
    };
    let v_inv = Matrix3::identity() - wx * 0.5 + wx * wx * d;
    let v = v_inv * a_T_b.translation.vector;
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// Rotation angle between two orientations, in radians, in `[0, pi]`.
pub fn rotation_angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn twist(v: [f64; 6]) -> Vector6<f64> {
        Vector6::from_column_slice(&v)
    }

    #[test]
    fn exp_log_round_trip() {
        for xi in [
            twist([0.1, -0.2, 0.3, 0.4, -0.5, 0.6]),
            twist([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            twist([0.1, 0.2, 0.3, 1e-7, 0.0, -2e-7]),
            twist([0.0, 0.5, 0.0, 0.0, 3.0, 0.0]),
        ] {
            let back = log(&exp(&xi));
            assert!((back - xi).norm() < 1e-12, "{xi} -> {back}");
        }
    }

    /// exp(xi) moves a point along the flow of p' = v + w x p: integrate that
    /// ODE finely with RK4 and compare.
    #[test]
    fn exp_matches_integrated_flow() {
        let xi = twist([0.3, -0.1, 0.2, 0.7, 0.2, -0.4]);
        let (v, w) = (xi.fixed_rows::<3>(0).into_owned(), xi.fixed_rows::<3>(3).into_owned());
        let f = |p: &Vector3<f64>| v + w.cross(p);
        let mut p = Vector3::new(0.2, 0.5, -1.0);
        let p0 = Point3::from(p);
        let n = 2000;
        let h = 1.0 / n as f64;
        for _ in 0..n {
            let k1 = f(&p);
            let k2 = f(&(p + k1 * (h / 2.0)));
            let k3 = f(&(p + k2 * (h / 2.0)));
            let k4 = f(&(p + k3 * h));
            p += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        let q = exp(&xi) * p0;
        assert!((q.coords - p).norm() < 1e-12);
    }

    /// Ad(a_T_b) maps twists: a point's velocity is the same physical vector
    /// whichever frame computes it.
    #[test]
    fn adjoint_maps_point_velocities() {
        let a_T_b = Isometry3::new(Vector3::new(0.3, -0.2, 1.0), Vector3::new(0.4, 0.1, -0.3));
        let xi_b = twist([0.1, 0.2, -0.3, 0.5, -0.4, 0.2]);
        let xi_a = adjoint(&a_T_b) * xi_b;
        let p_b = Point3::new(0.05, -0.1, 0.2);
        let vel_b = xi_b.fixed_rows::<3>(0) + xi_b.fixed_rows::<3>(3).cross(&p_b.coords);
        let p_a = a_T_b * p_b;
        let vel_a = xi_a.fixed_rows::<3>(0) + xi_a.fixed_rows::<3>(3).cross(&p_a.coords);
        assert!((a_T_b.rotation * vel_b - vel_a).norm() < 1e-14);
        // And the conjugation identity exp(Ad xi) = T exp(xi) T^-1.
        let lhs = exp(&xi_a);
        let rhs = a_T_b * exp(&xi_b) * a_T_b.inverse();
        assert!((lhs.to_homogeneous() - rhs.to_homogeneous()).norm() < 1e-12);
    }
}
