//! Eye-to-hand image-based servoing (paper section 3).
//!
//! A fixed camera watches `n` marker points `B_j` on the gripper. With
//! `(x_j, y_j, z_j)` the camera coordinates of `B_j`, the image velocity of
//! its projection is (paper eq. 6)
//!
//! ```text
//! [du_j/dt; dv_j/dt] = J_j T_g,     J_j = L_j Theta,
//!
//! L_j = diag(fx, fy) [ 1/z  0   -x/z^2  -xy/z^2     1+x^2/z^2  -y/z ]
//!                    [ 0   1/z  -y/z^2  -1-y^2/z^2  xy/z^2      x/z ]
//! ```
//!
//! where `T_g = [v; w]` is the gripper's velocity screw in `F_g^0` (reference
//! point the origin of `F_g^0`) and `Theta = Ad(cam_T_grip0)` (eq. 3) maps it to
//! the same motion's screw in the camera frame. The signs are those of a
//! *moving point seen by a fixed camera* (opposite to the eye-in-hand matrix).
//!
//! The control law (eq. 9) makes every image error decay like `exp(-g t)`:
//!
//! ```text
//! T_g = g (J^T W J)^{-1} J^T W (s* - s)
//! ```
//!
//! with `J` the model of the Jacobian chosen by [`JacobianMode`] and `W` a
//! diagonal weight per point. With several cameras the rows stack, each camera
//! with its own `Theta` (end of the paper's section 4.3).
//!
//! The law is evaluated through its normal equations, accumulated point by
//! point on fixed-size 6x6 matrices and solved by Cholesky: no allocation.
//! For camera `c`, `A_c = sum_j L_j^T w_j L_j` and `b_c = sum_j L_j^T w_j e_j`,
//! so `J^T W J = sum_c Theta_c^T A_c Theta_c` and `J^T W e = sum_c Theta_c^T b_c`.

use crate::camera::Intrinsics;
use crate::se3;
use nalgebra::{Cholesky, Isometry3, Matrix2x6, Matrix6, Point3, Vector2, Vector6};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Relative size of the smallest Cholesky pivot (squared) below which the
/// normal matrix is considered rank-deficient.
const RANK_TOLERANCE: f64 = 1e-12;

/// Errors of the servo law.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServoError {
    /// The normal matrix `J^T W J` (stacked, or one camera's for
    /// [`Stacking::Sum`]) is not positive definite or its relative Cholesky
    /// pivot is below tolerance: the visible markers do not fix all 6 dof.
    #[error("the image Jacobian has rank < 6 ({why}; smallest singular value {sigma_min:.3e}); use at least 3 non-collinear markers")]
    RankDeficient {
        /// Which test failed.
        why: &'static str,
        /// `sqrt` of the smallest eigenvalue of `J^T W J` (smallest singular
        /// value of `W^{1/2} J`).
        sigma_min: f64,
    },
    /// An input has the wrong number of entries, or a needed one (current
    /// marker estimate, goal interaction matrices) is missing (`got == 0`).
    #[error("size mismatch: {what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected (cameras or markers).
        expected: usize,
    },
    /// A marker at depth `z <= MIN_DEPTH` (1e-6 m), where `L_j` is undefined.
    #[error("marker {index} is at depth {z:.6} m, at or behind the camera: no interaction matrix")]
    BehindCamera {
        /// Index of the marker.
        index: usize,
        /// Its camera-frame depth, m.
        z: f64,
    },
    /// A NaN or infinity in the set-point or in the normal equations.
    #[error("non-finite value in {what}")]
    NotFinite {
        /// Which quantity.
        what: &'static str,
    },
    /// A weight of `W` that is negative or not finite.
    #[error("invalid weight {value} for point {index} (weights must be finite and >= 0)")]
    InvalidWeight {
        /// Index of the marker.
        index: usize,
        /// The offending weight.
        value: f64,
    },
}

/// Which model `J^` of the image Jacobian the law uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JacobianMode {
    /// `L_j` at the current marker positions, every cycle (the paper's
    /// on-line updated Jacobian).
    Exact,
    /// The Jacobian at the goal, computed once (the classic approach): `L_j`
    /// at the goal's marker positions and `Theta = Ad(cam_T_goal)`, so the
    /// screw it gives is a body screw of the gripper (the simulator's
    /// `ScrewFrame::Current`), as ViSP's eye-to-hand law with the desired
    /// interaction matrix and `cVe` frozen at the goal.
    Constant,
    /// The paper's own constant Jacobian (section 5): `L_j` at the goal's
    /// marker positions, computed once, with the exact `Theta` of the initial
    /// pose `F_g^0`; the screw is the paper's `T_g` in `F_g^0`.
    PaperConstant,
    /// `J = ((L_j(current) + L_j(goal)) / 2) Theta` with the exact `Theta` of
    /// `F_g^0`: the average of the current and the goal interaction matrices
    /// (as ViSP's `MEAN`, which averages the interaction matrices only), and
    /// the screw in `F_g^0`.
    Mean,
}

impl JacobianMode {
    /// The mode's snake_case name, as in the serde form (`"exact"`,
    /// `"constant"`, `"paper_constant"`, `"mean"`).
    pub fn as_str(&self) -> &'static str {
        match self {
            JacobianMode::Exact => "exact",
            JacobianMode::Constant => "constant",
            JacobianMode::PaperConstant => "paper_constant",
            JacobianMode::Mean => "mean",
        }
    }

    /// Whether the mode needs the current markers' camera coordinates.
    pub fn needs_current(&self) -> bool {
        !matches!(self, JacobianMode::Constant | JacobianMode::PaperConstant)
    }

    /// Whether the mode needs the interaction matrices at the goal.
    pub fn needs_goal(&self) -> bool {
        !matches!(self, JacobianMode::Exact)
    }

    /// The frame of the screw the law gives: the body frame for the classic
    /// constant Jacobian (its `Theta` is taken at the goal), `F_g^0` for the
    /// others.
    pub fn screw_frame(&self) -> crate::signals::ScrewFrame {
        match self {
            JacobianMode::Constant => crate::signals::ScrewFrame::Current,
            _ => crate::signals::ScrewFrame::Initial,
        }
    }
}

impl fmt::Display for JacobianMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The point interaction matrix `L_j` in pixels for a moving point seen by a
/// fixed camera (the matrix under the paper's eq. 6), at camera coordinates
/// `p_cam`. Errors for points at or behind the camera plane.
#[inline]
pub fn interaction_matrix(k: &Intrinsics, p_cam: &Point3<f64>) -> Result<Matrix2x6<f64>, f64> {
    let z = p_cam.z;
    if !(z > crate::camera::MIN_DEPTH) {
        return Err(z);
    }
    let (x, y) = (p_cam.x / z, p_cam.y / z); // normalised coordinates
    let iz = 1.0 / z;
    let (fx, fy) = (k.fx, k.fy);
    Ok(Matrix2x6::new(
        fx * iz,
        0.0,
        -fx * x * iz,
        -fx * x * y,
        fx * (1.0 + x * x),
        -fx * y,
        0.0,
        fy * iz,
        -fy * y * iz,
        -fy * (1.0 + y * y),
        fy * x * y,
        fy * x,
    ))
}

/// `Theta^{gc} = Ad(cam_T_grip0)` (paper eq. 3): maps the gripper screw in
/// `F_g^0` to the camera screw, `T_c = Theta T_g` (eq. 2).
pub fn theta(cam_T_grip0: &Isometry3<f64>) -> Matrix6<f64> {
    se3::adjoint(cam_T_grip0)
}

/// The servo task of one camera: what the law needs that does not change
/// during a run.
#[derive(Debug, Clone)]
pub struct CameraTask {
    /// The controller's (nominal) intrinsics: may differ from the truth.
    pub intrinsics: Intrinsics,
    /// The set-point `s*`, one pixel per marker.
    pub setpoint: Vec<Vector2<f64>>,
    /// `W`: one non-negative weight per marker (both rows of the point).
    pub weights: Vec<f64>,
    /// `Theta = Ad(cam_T_grip0)`, from the initial pose estimate.
    pub theta: Matrix6<f64>,
    /// `L_j` at the goal (the markers' camera coordinates at the set-point),
    /// needed by the `constant` and `mean` modes.
    pub goal_l: Option<Vec<Matrix2x6<f64>>>,
}

impl CameraTask {
    /// Builds the task for one camera. `cam_T_grip0` is the (estimated)
    /// initial gripper pose; `goal_p_cam` the (estimated) markers' camera
    /// coordinates at the goal, if the mode needs them.
    pub fn new(
        intrinsics: Intrinsics,
        setpoint: Vec<Vector2<f64>>,
        weights: Option<Vec<f64>>,
        cam_T_grip0: &Isometry3<f64>,
        goal_p_cam: Option<&[Point3<f64>]>,
    ) -> Result<Self, ServoError> {
        let n = setpoint.len();
        if setpoint.iter().any(|s| !s.iter().all(|c| c.is_finite())) {
            return Err(ServoError::NotFinite { what: "set-point" });
        }
        let weights = weights.unwrap_or_else(|| vec![1.0; n]);
        if weights.len() != n {
            return Err(ServoError::SizeMismatch { what: "weights", got: weights.len(), expected: n });
        }
        if let Some((index, &value)) = weights.iter().enumerate().find(|(_, w)| !(w.is_finite() && **w >= 0.0)) {
            return Err(ServoError::InvalidWeight { index, value });
        }
        let goal_l = match goal_p_cam {
            Some(p) => {
                if p.len() != n {
                    return Err(ServoError::SizeMismatch { what: "goal points", got: p.len(), expected: n });
                }
                let l = p
                    .iter()
                    .enumerate()
                    .map(|(index, q)| {
                        interaction_matrix(&intrinsics, q).map_err(|z| ServoError::BehindCamera { index, z })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                Some(l)
            }
            None => None,
        };
        Ok(CameraTask { intrinsics, setpoint, weights, theta: theta(cam_T_grip0), goal_l })
    }

    /// Number of markers.
    pub fn len(&self) -> usize {
        self.setpoint.len()
    }

    /// Whether the task has no markers.
    pub fn is_empty(&self) -> bool {
        self.setpoint.is_empty()
    }

    /// `||s* - s||` in pixels for observed points `s`.
    pub fn error_norm(&self, s: &[Vector2<f64>]) -> f64 {
        self.setpoint.iter().zip(s).map(|(a, b)| (a - b).norm_squared()).sum::<f64>().sqrt()
    }
}

/// One camera's data for a cycle: observed pixels, which markers were seen,
/// and, for modes that need them, the current (estimated) camera coordinates
/// of the markers.
#[derive(Debug, Clone, Copy)]
pub struct CameraCycle<'a> {
    /// The observed pixels `s`, one per marker (same order as the set-point).
    pub observed: &'a [Vector2<f64>],
    /// The markers' current (estimated) camera coordinates, m; needed by the
    /// `exact` and `mean` modes (see [`JacobianMode::needs_current`]).
    pub current_p_cam: Option<&'a [Point3<f64>]>,
    /// `visible[j] == false` drops marker `j`'s two rows this cycle (its
    /// weight is taken as 0). Empty: every marker is visible.
    pub visible: &'a [bool],
}

impl<'a> CameraCycle<'a> {
    /// Every marker visible.
    pub fn all(observed: &'a [Vector2<f64>], current_p_cam: Option<&'a [Point3<f64>]>) -> Self {
        CameraCycle { observed, current_p_cam, visible: &[] }
    }

    fn sees(&self, j: usize) -> bool {
        self.visible.get(j).copied().unwrap_or(true)
    }
}

/// How several cameras' rows combine into one screw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stacking {
    /// Stacked weighted least squares over every camera's rows:
    /// `T_g = g (sum_c J_c^T W_c J_c)^{-1} sum_c J_c^T W_c e_c`.
    #[default]
    LeastSquares,
    /// The paper's printed two-camera law (end of section 4.3):
    /// `T_g = g (J^+ J'^+) [e; e'] = g sum_c J_c^+ e_c`, each camera's
    /// pseudo-inverse on its own (each must have rank 6). With two cameras
    /// that agree it moves twice as fast as either alone.
    Sum,
}

/// The control law of eq. 9 over one or more cameras (rows stacked):
/// `T_g = g (J^T W J)^{-1} J^T W (s* - s)`, returned in `F_g^0`, `[v; w]`.
///
/// Allocation-free. Errors if a needed input is missing or mis-sized, a point
/// is behind the camera, or `J` has rank < 6.
///
/// # Example
///
/// The paper's markers 1 m in front of the camera, the gripper frame
/// aligned with it (so `F_g^0` has the camera's axes), observed 1 mm to the
/// right (+x) of their set-point: the exact law commands, to first order,
/// `v = -g (1 mm, 0, 0)` and no rotation; at the set-point it commands
/// nothing.
///
/// ```
/// use nalgebra::{Isometry3, Point3};
/// use vgrasp_core::camera::Intrinsics;
/// use vgrasp_core::servo::{control_screw, CameraCycle, CameraTask, JacobianMode};
/// let h = 0.05;
/// let markers = [Point3::new(h, h, h), Point3::new(h, -h, -h), Point3::new(-h, h, -h), Point3::new(-h, -h, h)];
/// let k = Intrinsics::PAPER;
/// let goal = Isometry3::translation(0.0, 0.0, 1.0);
/// let now = Isometry3::translation(0.001, 0.0, 1.0);
/// let setpoint: Vec<_> = markers.iter().map(|m| k.project(&(goal * m)).unwrap()).collect();
/// let observed: Vec<_> = markers.iter().map(|m| k.project(&(now * m)).unwrap()).collect();
/// let p_cam: Vec<_> = markers.iter().map(|m| now * m).collect();
/// let task = CameraTask::new(k, setpoint.clone(), None, &now, None).unwrap();
/// let cycle = CameraCycle { observed: &observed, current_p_cam: Some(&p_cam), visible: &[] };
/// let g = 0.5;
/// let screw = control_screw(std::slice::from_ref(&task), &[cycle], JacobianMode::Exact, g).unwrap();
/// assert!((screw[0] + g * 0.001).abs() < 2e-6, "{screw}"); // second order: g (1 mm)^2 / 1 m
/// assert!(screw.rows(1, 5).norm() < 2e-6, "{screw}");
/// let still = CameraCycle { observed: &setpoint, current_p_cam: Some(&p_cam), visible: &[] };
/// let zero = control_screw(&[task], &[still], JacobianMode::Exact, g).unwrap();
/// assert!(zero.norm() < 1e-15);
/// ```
pub fn control_screw(
    tasks: &[CameraTask],
    cycles: &[CameraCycle<'_>],
    mode: JacobianMode,
    gain: f64,
) -> Result<Vector6<f64>, ServoError> {
    control_screw_with(tasks, cycles, mode, gain, Stacking::LeastSquares)
}

/// [`control_screw`] with the cameras combined by `stacking`.
pub fn control_screw_with(
    tasks: &[CameraTask],
    cycles: &[CameraCycle<'_>],
    mode: JacobianMode,
    gain: f64,
    stacking: Stacking,
) -> Result<Vector6<f64>, ServoError> {
    control_law(tasks, cycles, mode, gain, stacking).map(|(screw, _)| screw)
}

/// [`control_screw_with`], and the part of the error a gripper motion can
/// explain, `||J J^+ e||_W = sqrt(x . J^T W e)` with `x = (J^T W J)^{-1} J^T W e`
/// (pixels; per camera and summed in quadrature for [`Stacking::Sum`]).
/// What is left, `e - J J^+ e`, no motion of the gripper can cancel: the
/// least-squares fixed point of a set-point no rigid pose reproduces
/// exactly (a noisy transfer, two cameras that disagree).
pub fn control_law(
    tasks: &[CameraTask],
    cycles: &[CameraCycle<'_>],
    mode: JacobianMode,
    gain: f64,
    stacking: Stacking,
) -> Result<(Vector6<f64>, f64), ServoError> {
    if cycles.len() != tasks.len() {
        return Err(ServoError::SizeMismatch { what: "camera cycles", got: cycles.len(), expected: tasks.len() });
    }
    let mut jtwj = Matrix6::<f64>::zeros();
    let mut jtwe = Vector6::<f64>::zeros();
    let mut sum = Vector6::<f64>::zeros();
    let mut explained2 = 0.0;
    for (task, cycle) in tasks.iter().zip(cycles) {
        let (a, b) = camera_normal_equations(task, cycle, mode)?;
        match stacking {
            Stacking::LeastSquares => {
                jtwj += a;
                jtwe += b;
            }
            Stacking::Sum => {
                let x = solve_normal_equations(a, b)?;
                explained2 += x.dot(&b);
                sum += x;
            }
        }
    }
    match stacking {
        Stacking::LeastSquares => {
            let x = solve_normal_equations(jtwj, jtwe)?;
            Ok((x * gain, x.dot(&jtwe).max(0.0).sqrt()))
        }
        Stacking::Sum => Ok((sum * gain, explained2.max(0.0).sqrt())),
    }
}

/// One camera's `(J^T W J, J^T W e)` with `J = L Theta`, over its visible
/// markers (no allocation).
fn camera_normal_equations(
    task: &CameraTask,
    cycle: &CameraCycle<'_>,
    mode: JacobianMode,
) -> Result<(Matrix6<f64>, Vector6<f64>), ServoError> {
    let n = task.len();
    if cycle.observed.len() != n {
        return Err(ServoError::SizeMismatch { what: "observed points", got: cycle.observed.len(), expected: n });
    }
    if !cycle.visible.is_empty() && cycle.visible.len() != n {
        return Err(ServoError::SizeMismatch { what: "visibility flags", got: cycle.visible.len(), expected: n });
    }
    let current = if mode.needs_current() {
        let p = cycle.current_p_cam.ok_or(ServoError::SizeMismatch {
            what: "current marker estimate",
            got: 0,
            expected: n,
        })?;
        if p.len() != n {
            return Err(ServoError::SizeMismatch { what: "current marker estimate", got: p.len(), expected: n });
        }
        Some(p)
    } else {
        None
    };
    let goal = match (mode, &task.goal_l) {
        (JacobianMode::Exact, _) => None,
        (_, Some(g)) => Some(g.as_slice()),
        (_, None) => return Err(ServoError::SizeMismatch { what: "goal interaction matrices", got: 0, expected: n }),
    };
    let current_l = |j: usize, p: &[Point3<f64>]| {
        interaction_matrix(&task.intrinsics, &p[j]).map_err(|z| ServoError::BehindCamera { index: j, z })
    };
    let mut a = Matrix6::<f64>::zeros();
    let mut b = Vector6::<f64>::zeros();
    for j in (0..n).filter(|&j| cycle.sees(j)) {
        let l = match (current, goal) {
            (Some(p), None) => current_l(j, p)?,
            (None, Some(g)) => g[j],
            (Some(p), Some(g)) => (current_l(j, p)? + g[j]) * 0.5,
            (None, None) => unreachable!("every mode needs the current or the goal matrices"),
        };
        let w = task.weights[j];
        let e = task.setpoint[j] - cycle.observed[j];
        let lt = l.transpose();
        a += lt * l * w;
        b += lt * e * w;
    }
    let tt = task.theta.transpose();
    Ok((tt * a * task.theta, tt * b))
}

/// Solves `(J^T W J) x = J^T W e` by Cholesky; rank < 6 (a relative pivot
/// below `RANK_TOLERANCE`) is an error carrying `J`'s smallest singular
/// value.
fn solve_normal_equations(jtwj: Matrix6<f64>, jtwe: Vector6<f64>) -> Result<Vector6<f64>, ServoError> {
    if !(jtwj.iter().all(|x| x.is_finite()) && jtwe.iter().all(|x| x.is_finite())) {
        return Err(ServoError::NotFinite { what: "normal equations" });
    }
    let sigma_min = |m: &Matrix6<f64>| m.symmetric_eigenvalues().min().max(0.0).sqrt();
    let Some(chol) = Cholesky::new(jtwj) else {
        return Err(ServoError::RankDeficient { why: "J^T W J is not positive definite", sigma_min: sigma_min(&jtwj) });
    };
    let l = chol.l_dirty();
    let (mut dmin, mut dmax) = (f64::INFINITY, 0.0f64);
    for i in 0..6 {
        let d = l[(i, i)] * l[(i, i)];
        dmin = dmin.min(d);
        dmax = dmax.max(d);
    }
    if !(dmin > RANK_TOLERANCE * dmax) {
        return Err(ServoError::RankDeficient { why: "J^T W J is numerically singular", sigma_min: sigma_min(&jtwj) });
    }
    Ok(chol.solve(&jtwe))
}

/// The stacked Jacobian `J = [L_1 Theta; ...; L_n Theta]` (2n x 6), for
/// analysis and tests. Allocates; the control loop uses [`control_screw`].
pub fn stacked_jacobian(
    k: &Intrinsics,
    cam_T_grip0: &Isometry3<f64>,
    p_cam: &[Point3<f64>],
) -> Result<nalgebra::DMatrix<f64>, ServoError> {
    let th = theta(cam_T_grip0);
    let mut j = nalgebra::DMatrix::zeros(2 * p_cam.len(), 6);
    for (i, p) in p_cam.iter().enumerate() {
        let l = interaction_matrix(k, p).map_err(|z| ServoError::BehindCamera { index: i, z })?;
        j.fixed_view_mut::<2, 6>(2 * i, 0).copy_from(&(l * th));
    }
    Ok(j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Vector3};

    fn paper_markers() -> Vec<Point3<f64>> {
        let h = 0.05;
        vec![Point3::new(h, h, h), Point3::new(h, -h, -h), Point3::new(-h, h, -h), Point3::new(-h, -h, h)]
    }

    fn cam_T_grip0() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.05, -0.03, 1.2), Vector3::new(0.2, -0.35, 0.25))
    }

    fn project(k: &Intrinsics, p: &Point3<f64>) -> Vector2<f64> {
        k.project(p).unwrap()
    }

    /// J_j T_g equals the finite-difference derivative of the projection when
    /// the gripper moves by exp(T_g dt) in F_g^0.
    #[test]
    fn jacobian_matches_finite_differences_of_projection() {
        let k = Intrinsics::PAPER;
        let c_T_g0 = cam_T_grip0();
        let markers = paper_markers();
        let p_cam: Vec<_> = markers.iter().map(|m| c_T_g0 * m).collect();
        let j = stacked_jacobian(&k, &c_T_g0, &p_cam).unwrap();
        for axis in 0..6 {
            let mut t_g = Vector6::zeros();
            t_g[axis] = 1.0;
            let h = 1e-6;
            let mut fd = DVector::zeros(8);
            for (i, m) in markers.iter().enumerate() {
                let plus = c_T_g0 * se3::exp(&(t_g * h)) * m;
                let minus = c_T_g0 * se3::exp(&(t_g * -h)) * m;
                let d = (project(&k, &plus) - project(&k, &minus)) / (2.0 * h);
                fd[2 * i] = d.x;
                fd[2 * i + 1] = d.y;
            }
            let analytic = j.column(axis).into_owned();
            let rel = (&analytic - &fd).norm() / fd.norm();
            assert!(rel < 1e-7, "axis {axis}: {rel}");
        }
    }

    /// Theta maps the gripper screw to the camera screw: the motion
    /// exp(T_g) in F_g^0 is exp(Theta T_g) in the camera frame.
    #[test]
    fn theta_is_the_screw_transform() {
        let c_T_g0 = cam_T_grip0();
        let t_g = Vector6::new(0.01, -0.02, 0.03, 0.02, 0.01, -0.03);
        let t_c = theta(&c_T_g0) * t_g;
        let a = se3::exp(&t_c);
        let b = c_T_g0 * se3::exp(&t_g) * c_T_g0.inverse();
        assert!((a.to_homogeneous() - b.to_homogeneous()).norm() < 1e-13);
    }

    /// The accumulated normal equations equal the weighted pseudo-inverse
    /// computed densely by SVD.
    #[test]
    fn control_screw_equals_dense_weighted_least_squares() {
        let k = Intrinsics::PAPER;
        let c_T_g0 = cam_T_grip0();
        let markers = paper_markers();
        let p_cam: Vec<_> = markers.iter().map(|m| c_T_g0 * m).collect();
        let s: Vec<_> = p_cam.iter().map(|p| project(&k, p)).collect();
        let s_star: Vec<_> =
            s.iter().enumerate().map(|(i, p)| p + Vector2::new(3.0 * i as f64, -2.0 + i as f64)).collect();
        let weights = vec![1.0, 2.0, 0.5, 1.5];
        let task = CameraTask::new(k, s_star.clone(), Some(weights.clone()), &c_T_g0, None).unwrap();
        let gain = 0.7;
        let screw = control_screw(&[task], &[CameraCycle::all(&s, Some(&p_cam))], JacobianMode::Exact, gain).unwrap();
        let j = stacked_jacobian(&k, &c_T_g0, &p_cam).unwrap();
        let w = DMatrix::from_diagonal(&DVector::from_iterator(8, weights.iter().flat_map(|w| [*w, *w])));
        let e = DVector::from_iterator(8, s_star.iter().zip(&s).flat_map(|(a, b)| [a.x - b.x, a.y - b.y]));
        let sw = w.map(f64::sqrt);
        // Independent route: dense least squares on W^1/2 J by Householder QR
        // (nalgebra 0.34's SVD returns a wrong pseudo-inverse for this J,
        // pinv(A) A != I, so it is not used as the reference).
        let jw = &sw * &j;
        let qr = jw.qr();
        let rhs = qr.q().transpose() * (&sw * e);
        let dense = qr.r().solve_upper_triangular(&rhs).unwrap() * gain;
        let rel = (Vector6::from_column_slice(dense.as_slice()) - screw).norm() / dense.norm();
        assert!(rel < 1e-9, "relative difference {rel}");
    }

    /// A marker flagged invisible drops its rows: the same screw as a zero
    /// weight on it. The paper's summed law over two cameras is the sum of
    /// each camera's own least-squares screw (twice one camera's for two
    /// identical cameras); with one camera both stackings agree.
    #[test]
    fn visibility_drops_rows_and_sum_adds_camera_screws() {
        let k = Intrinsics::PAPER;
        let c_T_g0 = cam_T_grip0();
        let markers: Vec<_> = paper_markers().into_iter().chain([Point3::new(0.05, 0.05, -0.05)]).collect();
        let p_cam: Vec<_> = markers.iter().map(|m| c_T_g0 * m).collect();
        let s: Vec<_> = p_cam.iter().map(|p| project(&k, p)).collect();
        let s_star: Vec<_> = s.iter().enumerate().map(|(i, p)| p + Vector2::new(2.0 - i as f64, 1.0)).collect();
        let task = CameraTask::new(k, s_star.clone(), None, &c_T_g0, None).unwrap();
        let zero = CameraTask::new(k, s_star, Some(vec![1.0, 1.0, 0.0, 1.0, 1.0]), &c_T_g0, None).unwrap();
        let visible = [true, true, false, true, true];
        let hidden = CameraCycle { observed: &s, current_p_cam: Some(&p_cam), visible: &visible };
        let a = control_screw(std::slice::from_ref(&task), &[hidden], JacobianMode::Exact, 0.5).unwrap();
        let b = control_screw(&[zero], &[CameraCycle::all(&s, Some(&p_cam))], JacobianMode::Exact, 0.5).unwrap();
        assert!((a - b).norm() < 1e-12 * b.norm());
        let all = CameraCycle::all(&s, Some(&p_cam));
        let one = control_screw(std::slice::from_ref(&task), &[all], JacobianMode::Exact, 0.5).unwrap();
        let one_sum =
            control_screw_with(std::slice::from_ref(&task), &[all], JacobianMode::Exact, 0.5, Stacking::Sum).unwrap();
        assert!((one - one_sum).norm() < 1e-12 * one.norm());
        let two = [task.clone(), task];
        let sum = control_screw_with(&two, &[all, all], JacobianMode::Exact, 0.5, Stacking::Sum).unwrap();
        let stacked = control_screw(&two, &[all, all], JacobianMode::Exact, 0.5).unwrap();
        assert!((sum - one * 2.0).norm() < 1e-12 * one.norm() && (stacked - one).norm() < 1e-12 * one.norm());
    }

    #[test]
    fn collinear_markers_are_rank_deficient() {
        let k = Intrinsics::PAPER;
        let c_T_g0 = cam_T_grip0();
        let markers = [Point3::new(-0.05, 0.0, 0.0), Point3::new(0.0, 0.0, 0.0), Point3::new(0.05, 0.0, 0.0)];
        let p_cam: Vec<_> = markers.iter().map(|m| c_T_g0 * m).collect();
        let s: Vec<_> = p_cam.iter().map(|p| project(&k, p)).collect();
        let task = CameraTask::new(k, s.clone(), None, &c_T_g0, None).unwrap();
        let r = control_screw(&[task], &[CameraCycle::all(&s, Some(&p_cam))], JacobianMode::Exact, 0.5);
        assert!(matches!(r, Err(ServoError::RankDeficient { .. })), "{r:?}");
    }

    #[test]
    fn bad_inputs_error() {
        let k = Intrinsics::PAPER;
        let s = vec![Vector2::new(1.0, 2.0); 4];
        let bad = CameraTask::new(k, s.clone(), Some(vec![1.0; 3]), &Isometry3::identity(), None);
        assert!(matches!(bad, Err(ServoError::SizeMismatch { .. })));
        let bad = CameraTask::new(k, s, Some(vec![1.0, f64::NAN, 1.0, 1.0]), &Isometry3::identity(), None);
        assert!(matches!(bad, Err(ServoError::InvalidWeight { index: 1, .. })));
        assert!(interaction_matrix(&k, &Point3::new(0.0, 0.0, -0.1)).is_err());
    }

    #[test]
    fn control_cycle_does_not_allocate() {
        let k = Intrinsics::PAPER;
        let c_T_g0 = cam_T_grip0();
        let p_cam: Vec<_> = paper_markers().iter().map(|m| c_T_g0 * m).collect();
        let s: Vec<_> = p_cam.iter().map(|p| project(&k, p)).collect();
        let goal: Vec<_> = p_cam.iter().map(|p| p + Vector3::new(0.01, 0.0, -0.1)).collect();
        let s_star: Vec<_> = goal.iter().map(|p| project(&k, p)).collect();
        let tasks = [CameraTask::new(k, s_star, None, &c_T_g0, Some(&goal)).unwrap()];
        let cycles = [CameraCycle::all(&s, Some(&p_cam))];
        let before = crate::testing::allocations();
        for mode in [JacobianMode::Exact, JacobianMode::Constant, JacobianMode::PaperConstant, JacobianMode::Mean] {
            control_screw(&tasks, &cycles, mode, 0.5).unwrap();
        }
        assert_eq!(crate::testing::allocations(), before);
    }
}
