//! 2D-3D pose estimation: `cam_T_grip` from the pixels of `n >= 4` gripper
//! markers whose coordinates `p_grip` are known (used every control cycle).
//!
//! ## Model
//!
//! With `cam_T_grip = (R, t)`, rows `r1, r2, r3` of `R`, and normalised image
//! coordinates `x_i = (u_i - cx)/fx`, `y_i = (v_i - cy)/fy`, full perspective
//! is
//!
//! ```text
//! x_i = (r1 . P_i + tx) / (r3 . P_i + tz),   y_i = (r2 . P_i + ty) / (r3 . P_i + tz).
//! ```
//!
//! ## Reference method (Horaud, Dornaika, Lamiroy, Christy, IJCV 1997)
//!
//! Write `eps_i = r3 . P_i / tz`, `I = r1 / tz`, `J = r2 / tz`,
//! `x0 = tx / tz`, `y0 = ty / tz`. Full perspective becomes exactly
//!
//! ```text
//! x_i (1 + eps_i) = I . P_i + x0,      y_i (1 + eps_i) = J . P_i + y0,
//! ```
//!
//! linear in `(I, x0)` and `(J, y0)` once the `eps_i` are fixed. With
//! `eps_i = 0` it is weak perspective; iterating
//! "solve the linear system, rebuild `R, t`, update `eps_i`" converges to the
//! full-perspective pose (the paper's weak-perspective-to-perspective loop,
//! POSIT in DeMenthon-Davis). With points centred on their centroid
//! (`sum P_i = 0`) the normal equations decouple:
//!
//! ```text
//! x0 = mean_i x_i (1 + eps_i),   I = S^{-1} sum_i P_i x_i (1 + eps_i),   S = sum_i P_i P_i^T
//! ```
//!
//! (same for `J, y0`). Then `tz = 2 / (|I| + |J|)`, `(r1, r2)` are the unit
//! `I, J` made orthogonal symmetrically, `r3 = r1 x r2`.
//!
//! The image is first expressed in a *virtual camera* rotated about the
//! optical centre so that the reference line of sight is its axis (an exact
//! transformation of a perspective image). On that axis `x0 = y0 = 0`, where
//! the paper's paraperspective and weak perspective coincide: the first
//! linear step is the paraperspective one even for off-axis markers. (Without
//! it the coplanar iteration fell on spurious fixed points in 10% of the
//! tested poses.)
//!
//! **Coplanar markers** make `S` rank 2. The model origin is then a marker
//! `P_0` (nearest the centroid) whose observed image gives `x0, y0`, and
//! `I . (P_i - P_0) = x_i (1 + eps_i) - x0`. Only the in-plane parts `I0, J0` of
//! `I, J` are determined, `I = I0 + lambda n`, `J = J0 + mu n` (`n` the plane
//! normal). `|I| = |J|` and `I . J = 0` give
//! `(lambda + i mu)^2 = |J0|^2 - |I0|^2 - 2 i I0 . J0`, two solutions of
//! opposite sign (Oberkampf, DeMenthon, Davis 1996). Both branches are
//! iterated (each step keeping, of its two candidates, the one continuing the
//! branch: closest optical axis) and the branch of smaller final reprojection
//! error (among those in front of the camera) wins.
//!
//! ## Robust (maximum-likelihood) path
//!
//! Initialisation: the reference method for non-coplanar markers; for
//! coplanar ones the plane-to-image homography `x ~ H [a; b; 1]` (normalised
//! DLT, null vector of `A^T A` by `SymmetricEigen`), decomposed as
//! `H = s [r1 r2 t]`. Then Levenberg-Marquardt on the pixel reprojection error
//!
//! ```text
//! min_T  sum_i || s_i - pi(K, T P_i) ||^2,     T <- exp(delta) T   (left perturbation),
//! (J^T J + lambda diag(J^T J)) delta = J^T r,  J_i = L(K, T P_i),
//! ```
//!
//! where `delta = [v; w]` is a twist in the camera frame and `L` is the point
//! interaction matrix of [`crate::servo::interaction_matrix`]
//! (`d pi / d delta`, since `d(T P) = v + w x (T P)`). Under i.i.d. Gaussian
//! pixel noise this is the maximum-likelihood pose. The normal equations are
//! accumulated point by point on fixed-size 6x6 matrices; with the
//! estimator's workspace no call (warm, cold, reference) allocates (tested). LM stops when the step is below `step_tolerance` or
//! the predicted (or achieved) decrease of the cost is below
//! `cost_tolerance * cost`. Coplanar cold starts run LM from the homography
//! and from both reference branches and keep the lowest error: under noise
//! the mirrored ("flipped") pose can be the global minimum.
//!
//! ## Outcomes
//!
//! `Err` for misuse (sizes, NaN, fewer than 4 or collinear markers, invalid
//! settings or intrinsics), for a start pose with a marker at or behind the
//! camera (`BehindCamera`), and for an LM that cannot produce a usable pose
//! (`NotConverged`). `Ok` with `converged == false` when the iteration cap
//! ran out first: the pose is the best found, the caller decides
//! ([`PoseEstimate::require_converged`] turns it into `NotConverged`).

use crate::camera::{CameraError, Intrinsics, PixelNoise, MIN_DEPTH};
use crate::se3;
use crate::servo::interaction_matrix;
use nalgebra::{
    Cholesky, Isometry3, Matrix2x6, Matrix3, Matrix6, Point3, Rotation3, SMatrix, SymmetricEigen, Translation3,
    UnitQuaternion, Vector2, Vector3, Vector6,
};
use rand::{Rng, SeedableRng};
use serde::Serialize;

/// A pose of the model frame `(R_m, t_m)` in the (virtual) camera.
type ModelPose = (Matrix3<f64>, Vector3<f64>);

/// `(sum L^T L, sum L^T r, sum |r|^2)` at one pose.
type NormalEquations = (Matrix6<f64>, Vector6<f64>, f64);

/// Fewest markers a pose is estimated from.
pub const MIN_POINTS: usize = 4;

/// Markers whose scatter has `lambda_2 <= COLLINEAR_RATIO * lambda_1`
/// (eigenvalues of `sum (P_i - c)(P_i - c)^T`, descending) are collinear.
const COLLINEAR_RATIO: f64 = 1e-10;

/// Markers with `lambda_3 <= COPLANAR_RATIO * lambda_1` (thickness below about
/// 1% of the extent) are initialised as coplanar.
const COPLANAR_RATIO: f64 = 1e-4;

/// Errors of pose estimation. Misuse (sizes, NaN, degenerate layouts) and
/// numerical failure (`BehindCamera`, `NotConverged`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// Fewer than [`MIN_POINTS`] markers (or visible markers).
    #[error("pose estimation needs at least {min} points, got {got}")]
    TooFewPoints {
        /// Markers given (or visible).
        got: usize,
        /// The minimum, [`MIN_POINTS`].
        min: usize,
    },
    /// Pixels or visibility flags not one per marker.
    #[error("size mismatch: {what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected (the number of markers).
        expected: usize,
    },
    /// A NaN or infinity in the markers, the pixels or the warm pose.
    #[error("non-finite value in {what} (entry {index})")]
    NotFinite {
        /// Which input.
        what: &'static str,
        /// Index of the first bad entry (0 for the warm pose).
        index: usize,
    },
    /// Markers that coincide, are collinear, or give a singular scatter matrix.
    #[error("degenerate marker layout: {why}")]
    Degenerate {
        /// Which degeneracy.
        why: &'static str,
    },
    /// A marker at depth `z <= MIN_DEPTH` (1e-6 m) where it must be projected (the LM
    /// start pose, a reprojection error or Jacobian).
    #[error("marker {index} is at depth z = {z:.6} m, at or behind the camera plane")]
    BehindCamera {
        /// Index of the marker (0 from [`reprojection_jacobian`], which sees one).
        index: usize,
        /// Its camera-frame depth, m.
        z: f64,
    },
    /// The linear initialisation or LM could not produce a usable pose (no
    /// decreasing step, non-finite error, degenerate linear solution), or
    /// [`PoseEstimate::require_converged`] on an estimate that hit the cap.
    #[error("pose did not converge: {why} ({iterations} iterations, rms {rms_px:.3} px)")]
    NotConverged {
        /// What went wrong.
        why: &'static str,
        /// Iterations run.
        iterations: usize,
        /// RMS reprojection error reached, pixels (NaN if undefined).
        rms_px: f64,
    },
    /// A [`PoseSettings`] value out of range (see [`PoseSettings::validate`]).
    #[error("invalid pose setting {what} = {value} ({why})")]
    InvalidSettings {
        /// The setting's name.
        what: &'static str,
        /// Its value (iteration caps as `f64`).
        value: f64,
        /// The rule it breaks.
        why: &'static str,
    },
    /// Invalid intrinsics.
    #[error(transparent)]
    Camera(#[from] CameraError),
}

/// How the markers are laid out (decides the initialisation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Layout {
    /// Markers spanning 3D: reference-method initialisation.
    NonCoplanar,
    /// Markers within about 1% of the extent of a plane (smallest scatter
    /// eigenvalue `<= 1e-4` of the largest): homography or two-branch reference
    /// initialisation.
    Coplanar,
}

/// Solver settings. Defaults in [`PoseSettings::default`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseSettings {
    /// LM iterations (normal-equation solves) after a cold start. Default 50.
    pub max_iterations: usize,
    /// LM iterations from a warm start. Default 20 (3-6 are typical; weakly
    /// conditioned coplanar layouts converge linearly and need more).
    pub warm_max_iterations: usize,
    /// LM stops when a step has `|w| <= step_tolerance` (rad) and
    /// `|v| <= step_tolerance * |t|` (m). Default 1e-10.
    pub step_tolerance: f64,
    /// LM also stops when the step's predicted (or an accepted step's actual)
    /// decrease of the cost is below `cost_tolerance * cost` (noisy data: the
    /// minimum is reached to far below the noise). Default 1e-9.
    pub cost_tolerance: f64,
    /// Initial LM damping `lambda`, relative to `diag(J^T J)`. Default 1e-4.
    pub initial_damping: f64,
    /// Fixed-point iterations of the reference method. Default 200.
    pub reference_max_iterations: usize,
    /// The reference method stops when `max_i |eps_i^k - eps_i^{k-1}|` is
    /// below this. Default 1e-13.
    pub reference_tolerance: f64,
}

impl Default for PoseSettings {
    fn default() -> Self {
        PoseSettings {
            max_iterations: 50,
            warm_max_iterations: 20,
            step_tolerance: 1e-10,
            cost_tolerance: 1e-9,
            initial_damping: 1e-4,
            reference_max_iterations: 200,
            reference_tolerance: 1e-13,
        }
    }
}

impl PoseSettings {
    /// Iteration caps >= 1, tolerances and damping finite and > 0.
    pub fn validate(&self) -> Result<(), PoseError> {
        for (what, value) in [
            ("max_iterations", self.max_iterations as f64),
            ("warm_max_iterations", self.warm_max_iterations as f64),
            ("reference_max_iterations", self.reference_max_iterations as f64),
        ] {
            if value < 1.0 {
                return Err(PoseError::InvalidSettings { what, value, why: "must be >= 1" });
            }
        }
        for (what, value) in [
            ("step_tolerance", self.step_tolerance),
            ("cost_tolerance", self.cost_tolerance),
            ("initial_damping", self.initial_damping),
            ("reference_tolerance", self.reference_tolerance),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PoseError::InvalidSettings { what, value, why: "must be finite and > 0" });
            }
        }
        Ok(())
    }
}

/// The result of one estimation.
///
/// `converged == false` means the iteration cap ran out before the stopping
/// test (the pose is the best found, never worse than the start); a servo
/// loop should count it as a miss like `Err(PoseError::NotConverged)`, see
/// [`PoseEstimate::require_converged`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    /// The estimated pose: maps gripper-frame coordinates into the camera frame.
    pub cam_T_grip: Isometry3<f64>,
    /// `sqrt(sum_i |s_i - pi(P_i)|^2 / n)`: RMS reprojection distance, pixels.
    pub rms_px: f64,
    /// LM iterations (or fixed-point iterations for the reference method).
    pub iterations: usize,
    /// Whether the stopping test was met before the iteration cap.
    pub converged: bool,
}

impl PoseEstimate {
    /// `Ok(self)` if converged, else `Err(PoseError::NotConverged)`.
    pub fn require_converged(self) -> Result<Self, PoseError> {
        if self.converged {
            Ok(self)
        } else {
            Err(PoseError::NotConverged {
                why: "iteration cap reached",
                iterations: self.iterations,
                rms_px: self.rms_px,
            })
        }
    }
}

/// Model and workspace for one marker set: built once (validates the
/// markers, precomputes the reference method's `S^{-1}`), then called every
/// cycle with [`PoseEstimator::estimate`].
#[derive(Debug, Clone)]
pub struct PoseEstimator {
    settings: PoseSettings,
    layout: Layout,
    p_grip: Vec<Point3<f64>>,
    /// Model-frame origin `c` in the gripper frame: the marker centroid
    /// (non-coplanar) or the reference marker `P_0` (coplanar).
    centroid: Vector3<f64>,
    /// Coplanar layouts: index of the reference marker `P_0` (the one nearest
    /// the centroid), whose observed image gives `x0, y0`.
    reference: Option<usize>,
    /// `grip_R_model`: columns are the scatter's eigenvectors, descending,
    /// right-handed (third = plane normal when coplanar).
    grip_R_model: Matrix3<f64>,
    /// `q_i = grip_R_model^T (P_i - c)`: markers in the model frame.
    q: Vec<Vector3<f64>>,
    /// `S^{-1}` (non-coplanar) or the in-plane 2x2 inverse in its top-left.
    s_inv: Matrix3<f64>,
    /// Scratch: the virtual camera of [`PoseEstimator::normalise`], image
    /// coordinates normalised in it, and `eps_i` for two branches.
    virt_R_cam: Matrix3<f64>,
    xy: Vec<Vector2<f64>>,
    eps: [Vec<f64>; 2],
    /// The coplanar reference method's two final branches (model frame).
    branches: [Option<ModelPose>; 2],
    /// Scratch of [`PoseEstimator::estimate_visible`]: the visible markers
    /// and their pixels, compacted.
    visible_p: Vec<Point3<f64>>,
    visible_px: Vec<Vector2<f64>>,
}

impl PoseEstimator {
    /// Validates `p_grip` (at least 4 finite, non-collinear points) and the
    /// settings, classifies the layout, and allocates the workspace.
    pub fn new(p_grip: &[Point3<f64>], settings: PoseSettings) -> Result<Self, PoseError> {
        settings.validate()?;
        let n = p_grip.len();
        if n < MIN_POINTS {
            return Err(PoseError::TooFewPoints { got: n, min: MIN_POINTS });
        }
        if let Some(index) = p_grip.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(PoseError::NotFinite { what: "p_grip", index });
        }
        let centroid = p_grip.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n as f64;
        let scatter = p_grip.iter().fold(Matrix3::zeros(), |a, p| {
            let d = p.coords - centroid;
            a + d * d.transpose()
        });
        let eig = SymmetricEigen::new(scatter);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let l = order.map(|i| eig.eigenvalues[i]);
        if !(l[0] > 1e-18) {
            return Err(PoseError::Degenerate { why: "all markers coincide" });
        }
        if l[1] <= COLLINEAR_RATIO * l[0] {
            return Err(PoseError::Degenerate { why: "all markers are collinear" });
        }
        let mut grip_R_model = Matrix3::from_columns(&order.map(|i| eig.eigenvectors.column(i)));
        if grip_R_model.determinant() < 0.0 {
            grip_R_model.column_mut(2).neg_mut();
        }
        let layout = if l[2] <= COPLANAR_RATIO * l[0] { Layout::Coplanar } else { Layout::NonCoplanar };
        let reference = match layout {
            Layout::NonCoplanar => None,
            Layout::Coplanar => (0..n).min_by(|&a, &b| {
                (p_grip[a].coords - centroid).norm_squared().total_cmp(&(p_grip[b].coords - centroid).norm_squared())
            }),
        };
        let centroid = reference.map_or(centroid, |r| p_grip[r].coords);
        let q: Vec<Vector3<f64>> = p_grip.iter().map(|p| grip_R_model.transpose() * (p.coords - centroid)).collect();
        let s = q.iter().fold(Matrix3::zeros(), |a, qi| a + qi * qi.transpose());
        let s_inv = match layout {
            Layout::NonCoplanar => s.try_inverse(),
            Layout::Coplanar => s.fixed_view::<2, 2>(0, 0).into_owned().try_inverse().map(|m2| {
                let mut m = Matrix3::zeros();
                m.fixed_view_mut::<2, 2>(0, 0).copy_from(&m2);
                m
            }),
        }
        .ok_or(PoseError::Degenerate { why: "marker scatter matrix is singular" })?;
        Ok(PoseEstimator {
            settings,
            layout,
            p_grip: p_grip.to_vec(),
            centroid,
            reference,
            grip_R_model,
            q,
            s_inv,
            virt_R_cam: Matrix3::identity(),
            xy: vec![Vector2::zeros(); n],
            eps: [vec![0.0; n], vec![0.0; n]],
            branches: [None; 2],
            visible_p: Vec::with_capacity(n),
            visible_px: Vec::with_capacity(n),
        })
    }

    /// Number of markers.
    pub fn len(&self) -> usize {
        self.p_grip.len()
    }

    /// Whether there are no markers (never true for a built estimator).
    pub fn is_empty(&self) -> bool {
        self.p_grip.is_empty()
    }

    /// The layout the markers were classified as (decides the initialisation).
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The marker coordinates `p_grip` in the gripper frame, m, as given.
    pub fn p_grip(&self) -> &[Point3<f64>] {
        &self.p_grip
    }

    /// The solver settings.
    pub fn settings(&self) -> &PoseSettings {
        &self.settings
    }

    /// The maximum-likelihood pose (see the module doc): LM on the pixel
    /// reprojection error, started from `warm` if given (the last cycle's
    /// pose; at most `warm_max_iterations`, no allocation) or else from the
    /// linear initialisation ([`PoseEstimator::initial_pose`]).
    ///
    /// Errors: size mismatch, non-finite pixels / intrinsics / warm pose,
    /// a marker at or behind the camera at the start pose
    /// (`BehindCamera`), or an LM that cannot make progress (`NotConverged`).
    ///
    /// # Example
    ///
    /// The paper's four markers (a regular tetrahedron on a 10 cm cube) 1 m
    /// in front of its camera, imaged without noise: a cold estimate gives
    /// back the pose to 1e-9 m and a reprojection error of zero.
    ///
    /// ```
    /// use nalgebra::{Isometry3, Point3, Vector3};
    /// use vgrasp_core::camera::Intrinsics;
    /// use vgrasp_core::pose::{PoseEstimator, PoseSettings};
    /// let h = 0.05;
    /// let markers = [Point3::new(h, h, h), Point3::new(h, -h, -h), Point3::new(-h, h, -h), Point3::new(-h, -h, h)];
    /// let cam_T_grip = Isometry3::new(Vector3::new(0.02, -0.03, 1.0), Vector3::new(0.2, -0.1, 0.3));
    /// let k = Intrinsics::PAPER;
    /// let pixels: Vec<_> = markers.iter().map(|m| k.project(&(cam_T_grip * m)).unwrap()).collect();
    /// let mut estimator = PoseEstimator::new(&markers, PoseSettings::default()).unwrap();
    /// let e = estimator.estimate(&k, &pixels, None).unwrap();
    /// assert!(e.converged && e.rms_px < 1e-6);
    /// assert!((e.cam_T_grip.translation.vector - cam_T_grip.translation.vector).norm() < 1e-9);
    /// assert!(e.cam_T_grip.rotation.angle_to(&cam_T_grip.rotation) < 1e-9);
    /// ```
    pub fn estimate(
        &mut self,
        k: &Intrinsics,
        pixels: &[Vector2<f64>],
        warm: Option<&Isometry3<f64>>,
    ) -> Result<PoseEstimate, PoseError> {
        self.check_inputs(k, pixels)?;
        let (start, cap) = match warm {
            Some(w) => {
                let finite = w.translation.vector.iter().all(|c| c.is_finite())
                    && w.rotation.coords.iter().all(|c| c.is_finite());
                if !finite {
                    return Err(PoseError::NotFinite { what: "warm pose", index: 0 });
                }
                (*w, self.settings.warm_max_iterations)
            }
            None if self.layout == Layout::Coplanar => return self.cold_coplanar(k, pixels),
            None => (self.initial_pose_unchecked(k, pixels)?, self.settings.max_iterations),
        };
        refine(k, &self.p_grip, pixels, start, cap, &self.settings)
    }

    /// The pose from the visible markers only (`visible[j]`, one flag per
    /// marker), warm-started from `warm` (the last cycle's pose): LM on the
    /// reprojection error of the visible markers, no allocation. With every
    /// marker visible it is [`PoseEstimator::estimate`].
    ///
    /// Errors as [`PoseEstimator::estimate`], and `TooFewPoints` with fewer
    /// than [`MIN_POINTS`] visible.
    pub fn estimate_visible(
        &mut self,
        k: &Intrinsics,
        pixels: &[Vector2<f64>],
        visible: &[bool],
        warm: &Isometry3<f64>,
    ) -> Result<PoseEstimate, PoseError> {
        if visible.len() != self.p_grip.len() {
            return Err(PoseError::SizeMismatch {
                what: "visibility flags",
                got: visible.len(),
                expected: self.p_grip.len(),
            });
        }
        if visible.iter().all(|v| *v) {
            return self.estimate(k, pixels, Some(warm));
        }
        k.validate()?;
        if pixels.len() != self.p_grip.len() {
            return Err(PoseError::SizeMismatch { what: "pixels", got: pixels.len(), expected: self.p_grip.len() });
        }
        if let Some(index) =
            (0..pixels.len()).find(|&j| visible[j] && !(pixels[j].x.is_finite() && pixels[j].y.is_finite()))
        {
            return Err(PoseError::NotFinite { what: "pixels", index });
        }
        self.visible_p.clear();
        self.visible_px.clear();
        for ((p, px), _) in self.p_grip.iter().zip(pixels).zip(visible).filter(|(_, v)| **v) {
            self.visible_p.push(*p);
            self.visible_px.push(*px);
        }
        if self.visible_p.len() < MIN_POINTS {
            return Err(PoseError::TooFewPoints { got: self.visible_p.len(), min: MIN_POINTS });
        }
        refine(k, &self.visible_p, &self.visible_px, *warm, self.settings.warm_max_iterations, &self.settings)
    }

    /// Cold start for coplanar markers, which have two local minima (the
    /// planar "flip" ambiguity): LM from the homography pose and from both
    /// branches of the reference method; the lowest reprojection error wins.
    fn cold_coplanar(&mut self, k: &Intrinsics, pixels: &[Vector2<f64>]) -> Result<PoseEstimate, PoseError> {
        self.normalise(k, pixels);
        let mut starts: [Option<Isometry3<f64>>; 3] = [None; 3];
        let homography = self.homography_pose();
        starts[0] = homography.as_ref().ok().map(|m| self.to_grip(m));
        if self.posit_coplanar(k).is_ok() {
            for b in 0..2 {
                starts[b + 1] = self.branches[b].map(|m| self.to_grip(&m));
            }
        }
        let mut best: Option<Result<PoseEstimate, PoseError>> = None;
        for start in starts.iter().flatten() {
            let r = refine(k, &self.p_grip, pixels, *start, self.settings.max_iterations, &self.settings);
            best = match (best, r) {
                (None, r) => Some(r),
                (Some(Err(_)), r) => Some(r),
                (Some(Ok(b)), Ok(e)) if e.rms_px < b.rms_px => Some(Ok(e)),
                (b, _) => b,
            };
        }
        match best {
            Some(r) => r,
            None => Err(homography.err().unwrap_or(PoseError::NotConverged {
                why: "no coplanar initialisation",
                iterations: 0,
                rms_px: f64::NAN,
            })),
        }
    }

    /// The linear initialisation of the cold path: the reference method for
    /// non-coplanar markers, the homography decomposition for coplanar ones
    /// ([`PoseEstimator::estimate`] also tries both reference branches then).
    pub fn initial_pose(&mut self, k: &Intrinsics, pixels: &[Vector2<f64>]) -> Result<Isometry3<f64>, PoseError> {
        self.check_inputs(k, pixels)?;
        self.initial_pose_unchecked(k, pixels)
    }

    /// The reference method alone (Horaud-Dornaika-Lamiroy-Christy / POSIT,
    /// with the two-branch coplanar variant), iterated from weak perspective
    /// to full perspective. `iterations` counts fixed-point steps; `converged`
    /// says the `eps_i` stabilised within `reference_tolerance`.
    pub fn reference(&mut self, k: &Intrinsics, pixels: &[Vector2<f64>]) -> Result<PoseEstimate, PoseError> {
        self.check_inputs(k, pixels)?;
        self.normalise(k, pixels);
        let (model, iterations, converged) = match self.layout {
            Layout::NonCoplanar => self.posit_noncoplanar()?,
            Layout::Coplanar => self.posit_coplanar(k)?,
        };
        let cam_T_grip = self.to_grip(&model);
        let rms_px = reprojection_rms(k, &cam_T_grip, &self.p_grip, pixels)?;
        Ok(PoseEstimate { cam_T_grip, rms_px, iterations, converged })
    }

    fn check_inputs(&self, k: &Intrinsics, pixels: &[Vector2<f64>]) -> Result<(), PoseError> {
        k.validate()?;
        if pixels.len() != self.p_grip.len() {
            return Err(PoseError::SizeMismatch { what: "pixels", got: pixels.len(), expected: self.p_grip.len() });
        }
        if let Some(index) = pixels.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(PoseError::NotFinite { what: "pixels", index });
        }
        Ok(())
    }

    fn initial_pose_unchecked(&mut self, k: &Intrinsics, pixels: &[Vector2<f64>]) -> Result<Isometry3<f64>, PoseError> {
        self.normalise(k, pixels);
        let model = match self.layout {
            Layout::NonCoplanar => self.posit_noncoplanar()?.0,
            Layout::Coplanar => self.homography_pose()?,
        };
        Ok(self.to_grip(&model))
    }

    /// Normalised coordinates in the *virtual camera* `virt_R_cam`: the
    /// camera rotated about its centre so that the reference line of sight
    /// (the reference marker's ray if coplanar, else the mean ray) is the
    /// optical axis. A pure rotation maps perspective images exactly, and on
    /// the axis (`x0 = y0 = 0`) paraperspective and weak perspective
    /// coincide, so the linear step starts from the better approximation even
    /// for markers far off the optical axis.
    fn normalise(&mut self, k: &Intrinsics, pixels: &[Vector2<f64>]) {
        let ray = |s: &Vector2<f64>| Vector3::new((s.x - k.cx) / k.fx, (s.y - k.cy) / k.fy, 1.0);
        let axis = match self.reference {
            Some(r) => ray(&pixels[r]),
            None => pixels.iter().fold(Vector3::zeros(), |a, s| a + ray(s).normalize()),
        };
        self.virt_R_cam = UnitQuaternion::rotation_between(&axis, &Vector3::z())
            .unwrap_or_else(UnitQuaternion::identity)
            .to_rotation_matrix()
            .into_inner();
        for (xy, s) in self.xy.iter_mut().zip(pixels) {
            let v = self.virt_R_cam * ray(s);
            *xy = Vector2::new(v.x / v.z, v.y / v.z);
        }
    }

    /// `cam_T_grip` from the pose `(R_m, t_m)` of the model frame in the
    /// virtual camera: `R = virt_R_cam^T R_m grip_R_model^T`,
    /// `t = virt_R_cam^T t_m - R c`.
    fn to_grip(&self, model: &ModelPose) -> Isometry3<f64> {
        let cam_R_virt = self.virt_R_cam.transpose();
        let r = cam_R_virt * model.0 * self.grip_R_model.transpose();
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let t = cam_R_virt * model.1 - rot * self.centroid;
        Isometry3::from_parts(Translation3::from(t), rot)
    }

    /// Right-hand sides `sum_i q_i (x_i (1 + eps_i) - x0)` (same for `y`) and
    /// `x0, y0` for branch `b`: with the centroid as origin, `x0, y0` are the
    /// means of `x_i (1 + eps_i)` (the sum of `q_i` is 0); with a reference
    /// marker (coplanar), its observed image.
    fn posit_sums(&self, b: usize) -> (Vector3<f64>, Vector3<f64>, f64, f64) {
        let (x0, y0) = match self.reference {
            Some(r) => (self.xy[r].x, self.xy[r].y),
            None => {
                let n = self.q.len() as f64;
                let (sx, sy) = self
                    .xy
                    .iter()
                    .zip(&self.eps[b])
                    .fold((0.0, 0.0), |(a, c), (xy, e)| (a + xy.x * (1.0 + e), c + xy.y * (1.0 + e)));
                (sx / n, sy / n)
            }
        };
        let (mut sx, mut sy) = (Vector3::zeros(), Vector3::zeros());
        for ((q, xy), e) in self.q.iter().zip(&self.xy).zip(&self.eps[b]) {
            sx += q * (xy.x * (1.0 + e) - x0);
            sy += q * (xy.y * (1.0 + e) - y0);
        }
        (sx, sy, x0, y0)
    }

    /// Updates `eps_i = r3 . q_i / tz` of branch `b`; returns the largest change.
    fn update_eps(&mut self, b: usize, model: &ModelPose) -> f64 {
        let r3 = model.0.row(2).transpose();
        let tz = model.1.z;
        let mut change = 0.0f64;
        for (q, e) in self.q.iter().zip(self.eps[b].iter_mut()) {
            let new = r3.dot(q) / tz;
            change = change.max((new - *e).abs());
            *e = new;
        }
        change
    }

    fn posit_noncoplanar(&mut self) -> Result<(ModelPose, usize, bool), PoseError> {
        self.eps[0].iter_mut().for_each(|e| *e = 0.0);
        let mut model = None;
        for it in 1..=self.settings.reference_max_iterations {
            let (sx, sy, x0, y0) = self.posit_sums(0);
            let m = pose_from_ij(&(self.s_inv * sx), &(self.s_inv * sy), x0, y0).ok_or(PoseError::NotConverged {
                why: "reference method: degenerate I, J",
                iterations: it,
                rms_px: f64::NAN,
            })?;
            let change = self.update_eps(0, &m);
            model = Some(m);
            if change < self.settings.reference_tolerance {
                return Ok((m, it, true));
            }
        }
        Ok((model.expect("at least one iteration"), self.settings.reference_max_iterations, false))
    }

    /// The two candidate poses of the coplanar case for branch `b`'s `eps`.
    fn coplanar_candidates(&self, b: usize) -> [Option<ModelPose>; 2] {
        let (sx, sy, x0, y0) = self.posit_sums(b);
        let i0 = self.s_inv * sx; // z component 0
        let j0 = self.s_inv * sy;
        // (lambda + i mu)^2 = |J0|^2 - |I0|^2 - 2 i I0.J0
        let (re, im) = (j0.norm_squared() - i0.norm_squared(), -2.0 * i0.dot(&j0));
        let rho = (re * re + im * im).sqrt().sqrt();
        let half = 0.5 * im.atan2(re);
        let (lambda, mu) = (rho * half.cos(), rho * half.sin());
        [1.0, -1.0].map(|sign| {
            let i = i0 + Vector3::z() * (sign * lambda);
            let j = j0 + Vector3::z() * (sign * mu);
            pose_from_ij(&i, &j, x0, y0)
        })
    }

    /// Reprojection cost (pixels^2) of a model-frame pose; infinite if a
    /// point is at or behind the camera.
    fn model_cost(&self, k: &Intrinsics, m: &ModelPose) -> f64 {
        let mut cost = 0.0;
        for (q, xy) in self.q.iter().zip(&self.xy) {
            let p = m.0 * q + m.1;
            if !(p.z > MIN_DEPTH) {
                return f64::INFINITY;
            }
            let du = k.fx * (xy.x - p.x / p.z);
            let dv = k.fy * (xy.y - p.y / p.z);
            cost += du * du + dv * dv;
        }
        cost
    }

    fn posit_coplanar(&mut self, k: &Intrinsics) -> Result<(ModelPose, usize, bool), PoseError> {
        self.eps[0].iter_mut().for_each(|e| *e = 0.0);
        // Fork at weak perspective: one branch per sign.
        let first = self.coplanar_candidates(0);
        self.eps[1].iter_mut().for_each(|e| *e = 0.0);
        let mut best: [Option<ModelPose>; 2] = first;
        let mut done = [false; 2];
        let mut iterations = 1;
        for b in 0..2 {
            if let Some(m) = best[b] {
                done[b] = self.update_eps(b, &m) < self.settings.reference_tolerance;
            }
        }
        while iterations < self.settings.reference_max_iterations && !(done[0] && done[1]) {
            iterations += 1;
            for b in 0..2 {
                if done[b] || best[b].is_none() {
                    done[b] = true;
                    continue;
                }
                // Follow the branch: keep the candidate whose optical axis
                // (row r3 of R_m, in model coordinates) is closest to the
                // previous one; costs decide only between branches.
                let prev = best[b].expect("checked").0.row(2).into_owned();
                let cands = self.coplanar_candidates(b);
                let pick =
                    cands.iter().flatten().map(|m| (-m.0.row(2).dot(&prev), *m)).min_by(|a, c| a.0.total_cmp(&c.0));
                match pick {
                    Some((_, m)) => {
                        best[b] = Some(m);
                        done[b] = self.update_eps(b, &m) < self.settings.reference_tolerance;
                    }
                    None => {
                        best[b] = None;
                        done[b] = true;
                    }
                }
            }
        }
        let converged = done[0] && done[1];
        self.branches = best;
        best.iter()
            .flatten()
            .map(|m| (self.model_cost(k, m), *m))
            .filter(|(c, _)| c.is_finite())
            .min_by(|a, c| a.0.total_cmp(&c.0))
            .map(|(_, m)| (m, iterations, converged))
            .ok_or(PoseError::NotConverged {
                why: "reference method: no coplanar branch in front of the camera",
                iterations,
                rms_px: f64::NAN,
            })
    }

    /// Coplanar initialisation: normalised DLT for `x ~ H [a; b; 1]` (`a, b`
    /// in-plane model coordinates, `x` normalised image coordinates), then
    /// `H = s [r1 r2 t]` with `s = (|h1| + |h2|)/2` and the sign that puts the
    /// centroid in front (`tz > 0`).
    fn homography_pose(&self) -> Result<ModelPose, PoseError> {
        let n = self.q.len() as f64;
        let mi = self.xy.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
        let mp = self.q.iter().fold(Vector2::zeros(), |a, q| a + q.xy()) / n;
        let rp = (self.q.iter().map(|q| (q.xy() - mp).norm_squared()).sum::<f64>() / n).sqrt();
        let ri = (self.xy.iter().map(|p| (p - mi).norm_squared()).sum::<f64>() / n).sqrt();
        if !(rp > 0.0 && ri > 0.0) {
            return Err(PoseError::NotConverged {
                why: "homography: image points coincide",
                iterations: 0,
                rms_px: f64::NAN,
            });
        }
        let (sp, si) = (std::f64::consts::SQRT_2 / rp, std::f64::consts::SQRT_2 / ri);
        let mut m = SMatrix::<f64, 9, 9>::zeros();
        for (q, xy) in self.q.iter().zip(&self.xy) {
            let x = Vector3::new(sp * (q.x - mp.x), sp * (q.y - mp.y), 1.0);
            let (u, v) = (si * (xy.x - mi.x), si * (xy.y - mi.y));
            let mut r1 = SMatrix::<f64, 9, 1>::zeros();
            let mut r2 = SMatrix::<f64, 9, 1>::zeros();
            r1.fixed_rows_mut::<3>(0).copy_from(&x);
            r1.fixed_rows_mut::<3>(6).copy_from(&(x * -u));
            r2.fixed_rows_mut::<3>(3).copy_from(&x);
            r2.fixed_rows_mut::<3>(6).copy_from(&(x * -v));
            m += r1 * r1.transpose() + r2 * r2.transpose();
        }
        let eig = SymmetricEigen::new(m);
        let imin = eig.eigenvalues.imin();
        let h = eig.eigenvectors.column(imin);
        let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        let tp = Matrix3::new(sp, 0.0, -sp * mp.x, 0.0, sp, -sp * mp.y, 0.0, 0.0, 1.0);
        let ti_inv = Matrix3::new(1.0 / si, 0.0, mi.x, 0.0, 1.0 / si, mi.y, 0.0, 0.0, 1.0);
        let hm = ti_inv * hn * tp;
        let (h1, h2, h3) = (hm.column(0).into_owned(), hm.column(1).into_owned(), hm.column(2).into_owned());
        let scale = 0.5 * (h1.norm() + h2.norm());
        let s = if h3.z < 0.0 { -1.0 / scale } else { 1.0 / scale };
        let (r1, r2) = orthonormal_pair(&(h1 * s), &(h2 * s)).ok_or(PoseError::NotConverged {
            why: "homography: degenerate columns",
            iterations: 0,
            rms_px: f64::NAN,
        })?;
        let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
        let t = h3 * s;
        if !(t.iter().all(|c| c.is_finite()) && t.z > 0.0) {
            return Err(PoseError::NotConverged {
                why: "homography: no pose in front of the camera",
                iterations: 0,
                rms_px: f64::NAN,
            });
        }
        Ok((r, t))
    }
}

/// The closest orthonormal pair to `(a, b)`, symmetric in both: with
/// `x = a/|a| + b/|b|`, `y = a/|a| - b/|b|` (orthogonal), the pair is
/// `(x^ + y^)/sqrt 2, (x^ - y^)/sqrt 2`.
fn orthonormal_pair(a: &Vector3<f64>, b: &Vector3<f64>) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let (na, nb) = (a.norm(), b.norm());
    if !(na > 0.0 && nb > 0.0 && na.is_finite() && nb.is_finite()) {
        return None;
    }
    let (a, b) = (a / na, b / nb);
    let (x, y) = (a + b, a - b);
    let (nx, ny) = (x.norm(), y.norm());
    if !(nx > 1e-12 && ny > 1e-12) {
        return None;
    }
    let (x, y) = (x / nx, y / ny);
    let s = std::f64::consts::FRAC_1_SQRT_2;
    Some(((x + y) * s, (x - y) * s))
}

/// The model-frame pose from the reference method's `I, J, x0, y0`:
/// `tz = 2/(|I| + |J|)`, rows `r1, r2` the orthonormalised `I, J`,
/// `r3 = r1 x r2`, `t = (x0 tz, y0 tz, tz)`.
fn pose_from_ij(i: &Vector3<f64>, j: &Vector3<f64>, x0: f64, y0: f64) -> Option<ModelPose> {
    let tz = 2.0 / (i.norm() + j.norm());
    let (r1, r2) = orthonormal_pair(i, j)?;
    let r = Matrix3::from_rows(&[r1.transpose(), r2.transpose(), r1.cross(&r2).transpose()]);
    let t = Vector3::new(x0 * tz, y0 * tz, tz);
    t.iter().all(|c| c.is_finite()).then_some((r, t))
}

/// `d pi(K, exp(delta) cam_T_grip p_grip) / d delta` at `delta = 0`, the 2x6
/// Jacobian of a marker's pixel w.r.t. a left (camera-frame) twist
/// `[v; w]`: the interaction matrix `L` at `p_cam = cam_T_grip p_grip`.
pub fn reprojection_jacobian(
    k: &Intrinsics,
    cam_T_grip: &Isometry3<f64>,
    p_grip: &Point3<f64>,
) -> Result<Matrix2x6<f64>, PoseError> {
    interaction_matrix(k, &(cam_T_grip * p_grip)).map_err(|z| PoseError::BehindCamera { index: 0, z })
}

/// RMS reprojection distance `sqrt(sum_i |s_i - pi(K, T P_i)|^2 / n)` in pixels.
pub fn reprojection_rms(
    k: &Intrinsics,
    cam_T_grip: &Isometry3<f64>,
    p_grip: &[Point3<f64>],
    pixels: &[Vector2<f64>],
) -> Result<f64, PoseError> {
    if pixels.len() != p_grip.len() {
        return Err(PoseError::SizeMismatch { what: "pixels", got: pixels.len(), expected: p_grip.len() });
    }
    let mut cost = 0.0;
    for (index, (p, s)) in p_grip.iter().zip(pixels).enumerate() {
        let pc = cam_T_grip * p;
        let px = k.project(&pc).map_err(|_| PoseError::BehindCamera { index, z: pc.z })?;
        cost += (s - px).norm_squared();
    }
    Ok((cost / p_grip.len().max(1) as f64).sqrt())
}

/// One pass over the markers at `cam_T_grip`: the normal equations
/// `A = sum L_i^T L_i`, `g = sum L_i^T r_i` (`r_i = s_i - pi(T P_i)`) and the
/// cost `sum |r_i|^2`. `Err((index, z))` for the first marker at or behind
/// the camera plane.
#[inline]
fn linearise(
    k: &Intrinsics,
    cam_T_grip: &Isometry3<f64>,
    p_grip: &[Point3<f64>],
    pixels: &[Vector2<f64>],
) -> Result<NormalEquations, (usize, f64)> {
    let r = cam_T_grip.rotation.to_rotation_matrix().into_inner();
    let t = cam_T_grip.translation.vector;
    let mut a = Matrix6::zeros();
    let mut g = Vector6::zeros();
    let mut cost = 0.0;
    for (index, (p, s)) in p_grip.iter().zip(pixels).enumerate() {
        let pc = Point3::from(r * p.coords + t);
        let l = interaction_matrix(k, &pc).map_err(|z| (index, z))?;
        let iz = 1.0 / pc.z;
        let res = Vector2::new(s.x - (k.fx * pc.x * iz + k.cx), s.y - (k.fy * pc.y * iz + k.cy));
        let lt = l.transpose();
        a += lt * l;
        g += lt * res;
        cost += res.norm_squared();
    }
    Ok((a, g, cost))
}

/// The pose as a problem of the shared driver ([`crate::lm`]): the state is
/// `cam_T_grip`, a step `delta` (6) moves it to `exp(delta) cam_T_grip`.
/// One pass over the markers gives the cost and the normal equations
/// together, so the cost of an accepted trial is also its linearisation.
struct PoseProblem<'a> {
    k: &'a Intrinsics,
    p_grip: &'a [Point3<f64>],
    pixels: &'a [Vector2<f64>],
    settings: &'a PoseSettings,
    /// The normal equations at the current state, and at the last state
    /// whose cost was asked.
    current: (Matrix6<f64>, Vector6<f64>),
    last: (Matrix6<f64>, Vector6<f64>),
}

impl crate::lm::Problem for PoseProblem<'_> {
    type State = Isometry3<f64>;
    type Step = Vector6<f64>;

    fn cost(&mut self, pose: &Isometry3<f64>) -> Option<f64> {
        let (a, g, c) = linearise(self.k, pose, self.p_grip, self.pixels).ok()?;
        self.last = (a, g);
        Some(c)
    }

    fn linearise(&mut self, _pose: &Isometry3<f64>) -> bool {
        self.current = self.last;
        true
    }

    fn solve(&mut self, lambda: f64) -> Option<Vector6<f64>> {
        let (a, g) = &self.current;
        let mut damped = *a;
        let floor = 1e-15 * a.trace();
        for i in 0..6 {
            damped[(i, i)] += lambda * (a[(i, i)] + floor);
        }
        Cholesky::new(damped).map(|c| c.solve(g))
    }

    fn apply(&self, pose: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
        se3::exp(delta) * pose
    }

    /// `2 delta^T g - delta^T A delta`: below `cost_tolerance * cost` the
    /// minimum is reached, and a step whose effect is under the cost's
    /// rounding is not tried.
    fn predicted_decrease(&self, delta: &Vector6<f64>) -> Option<f64> {
        let (a, g) = &self.current;
        Some(2.0 * delta.dot(g) - (delta.transpose() * a * delta)[0])
    }

    fn negligible(&self, pose: &Isometry3<f64>, delta: &Vector6<f64>) -> bool {
        let scale = pose.translation.vector.norm().max(1e-3);
        let tol = self.settings.step_tolerance;
        delta.fixed_rows::<3>(3).norm() <= tol && delta.fixed_rows::<3>(0).norm() <= tol * scale
    }
}

/// Levenberg-Marquardt from `start` (see the module doc) on the shared
/// driver: damping `diag(A) + 1e-15 tr(A)`, `lambda` from
/// `initial_damping`, `/10` on success, `*10` on failure. Allocation-free.
fn refine(
    k: &Intrinsics,
    p_grip: &[Point3<f64>],
    pixels: &[Vector2<f64>],
    start: Isometry3<f64>,
    max_iterations: usize,
    settings: &PoseSettings,
) -> Result<PoseEstimate, PoseError> {
    let n = p_grip.len() as f64;
    let zero = (Matrix6::zeros(), Vector6::zeros());
    let mut problem = PoseProblem { k, p_grip, pixels, settings, current: zero, last: zero };
    let schedule = crate::lm::Schedule {
        initial_lambda: settings.initial_damping,
        up: 10.0,
        down: 0.1,
        min_lambda: 1e-15,
        max_lambda: 1e16,
        max_iterations,
        tolerance: settings.cost_tolerance,
        cost_floor: 0.0,
    };
    let Some(out) = crate::lm::minimise(&mut problem, start, &schedule) else {
        // The cost is undefined at the start: say which marker is behind.
        return Err(match linearise(k, &start, p_grip, pixels) {
            Err((index, z)) => PoseError::BehindCamera { index, z },
            Ok(_) => PoseError::NotConverged { why: "undefined start", iterations: 0, rms_px: f64::NAN },
        });
    };
    let rms_px = (out.final_cost / n).sqrt();
    let iterations = out.iterations;
    if out.status == crate::lm::Status::Stuck {
        return Err(PoseError::NotConverged {
            why: "LM damping overflow: no step decreases the cost",
            iterations,
            rms_px,
        });
    }
    if !rms_px.is_finite() {
        return Err(PoseError::NotConverged { why: "non-finite reprojection error", iterations, rms_px });
    }
    let mut pose = out.state;
    pose.rotation.renormalize();
    Ok(PoseEstimate { cam_T_grip: pose, rms_px, iterations, converged: out.status == crate::lm::Status::Converged })
}

/// Convenience one-shot [`PoseEstimator::estimate`] with default settings
/// (allocates the workspace: not for the control loop).
pub fn estimate_pose(
    k: &Intrinsics,
    p_grip: &[Point3<f64>],
    pixels: &[Vector2<f64>],
    warm: Option<&Isometry3<f64>>,
) -> Result<PoseEstimate, PoseError> {
    PoseEstimator::new(p_grip, PoseSettings::default())?.estimate(k, pixels, warm)
}

/// Medians of an [`accuracy_study`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseStudy {
    /// Number of random poses tried.
    pub trials: usize,
    /// Trials where the ML path returned an error or did not converge.
    pub failures: usize,
    /// ML (LM, cold start): median `|t_est - t_true|` in mm.
    pub median_position_mm: f64,
    /// A distribution-free 95 % interval on that median: the order
    /// statistics that bound it from below and from above at 97.5 % each
    /// ([`crate::stats::quantile_bounds`]), mm.
    pub median_position_interval_mm: Option<[f64; 2]>,
    /// ML: median rotation angle of `R_est R_true^T` in degrees.
    pub median_rotation_deg: f64,
    /// Its 95 % interval (as for the position), degrees.
    pub median_rotation_interval_deg: Option<[f64; 2]>,
    /// ML: median RMS reprojection error, pixels.
    pub median_rms_px: f64,
    /// Reference method alone: median position error, mm.
    pub reference_median_position_mm: f64,
    /// Reference method alone: median rotation error, degrees.
    pub reference_median_rotation_deg: f64,
    /// ML: root-mean-square position error, mm.
    pub rms_position_mm: f64,
    /// The Cramer-Rao bound on that RMS for an unbiased estimator,
    /// `sqrt(mean tr(A (J^T J / sigma^2)^-1 A^T))` with `J` the 2n x 6
    /// reprojection Jacobian at the true pose and `A = [I, -[t]x]` mapping a
    /// camera-side twist to the gripper origin's displacement. An efficient
    /// (ML) estimator sits on it.
    pub crb_rms_position_mm: f64,
}

/// The accuracy study matching ViSP's cross-check: `fx = fy = 1000`,
/// `cx = cy = 256` (512x512), 8 markers on the corners of a 10 cm cube
/// centred on the gripper origin, gripper origin at 1 m depth (lateral offset
/// uniform in +-5 cm), uniformly random orientation, 0.5 px Gaussian pixel
/// noise ([`PixelNoise`]); cold-start estimates. Seeded, deterministic.
pub fn accuracy_study(trials: usize, seed: u64) -> PoseStudy {
    let k = Intrinsics::new(1000.0, 1000.0, 256.0, 256.0, 512.0, 512.0).expect("valid");
    let h = 0.05;
    let p_grip: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            let s = |b: usize| if i & b != 0 { h } else { -h };
            Point3::new(s(1), s(2), s(4))
        })
        .collect();
    let noise = PixelNoise::new(0.5).expect("valid sigma");
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut est = PoseEstimator::new(&p_grip, PoseSettings::default()).expect("valid layout");
    let mut pixels = vec![Vector2::zeros(); 8];
    let (mut pos, mut rot, mut rms, mut rpos, mut rrot) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut failures = 0;
    let mut crb_trace = 0.0;
    for _ in 0..trials {
        let truth = Isometry3::from_parts(
            Translation3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), 1.0),
            random_rotation(&mut rng),
        );
        for (px, p) in pixels.iter_mut().zip(&p_grip) {
            *px = k.project(&(truth * p)).expect("in front");
            noise.apply(&mut rng, px);
        }
        // Cramer-Rao bound at the truth.
        let mut fisher = Matrix6::<f64>::zeros();
        for p in &p_grip {
            let j = reprojection_jacobian(&k, &truth, p).expect("in front");
            fisher += j.transpose() * j / (noise.sigma() * noise.sigma());
        }
        if let Some(cov) = fisher.try_inverse() {
            let mut a = nalgebra::Matrix3x6::<f64>::zeros();
            a.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
            a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-crate::se3::skew(&truth.translation.vector)));
            crb_trace += (a * cov * a.transpose()).trace();
        }
        let err = |e: &Isometry3<f64>| {
            (
                (e.translation.vector - truth.translation.vector).norm() * 1e3,
                e.rotation.angle_to(&truth.rotation).to_degrees(),
            )
        };
        match est.estimate(&k, &pixels, None) {
            Ok(e) if e.converged => {
                let (p, r) = err(&e.cam_T_grip);
                pos.push(p);
                rot.push(r);
                rms.push(e.rms_px);
            }
            _ => failures += 1,
        }
        if let Ok(e) = est.reference(&k, &pixels) {
            let (p, r) = err(&e.cam_T_grip);
            rpos.push(p);
            rrot.push(r);
        }
    }
    let rms_position_mm = (pos.iter().map(|p| p * p).sum::<f64>() / pos.len().max(1) as f64).sqrt();
    PoseStudy {
        rms_position_mm,
        crb_rms_position_mm: (crb_trace / trials.max(1) as f64).sqrt() * 1e3,
        trials,
        failures,
        median_position_mm: crate::stats::median(&pos),
        median_position_interval_mm: median_interval(&pos),
        median_rotation_deg: crate::stats::median(&rot),
        median_rotation_interval_deg: median_interval(&rot),
        median_rms_px: crate::stats::median(&rms),
        reference_median_position_mm: crate::stats::median(&rpos),
        reference_median_rotation_deg: crate::stats::median(&rrot),
    }
}

/// A two-sided 95 % order-statistic interval on the median of `x`.
fn median_interval(x: &[f64]) -> Option<[f64; 2]> {
    let mut sorted = x.to_vec();
    sorted.sort_by(f64::total_cmp);
    let b = crate::stats::quantile_bounds(&sorted, 0.5, 0.975)?;
    Some([b.lower?, b.upper?])
}

/// A uniformly distributed rotation (Shoemake's method).
fn random_rotation<R: Rng + ?Sized>(rng: &mut R) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;

    fn k1000() -> Intrinsics {
        Intrinsics::new(1000.0, 1000.0, 256.0, 256.0, 512.0, 512.0).unwrap()
    }

    /// Eight non-coplanar markers spread over about 10 cm, off-centre.
    fn noncoplanar() -> Vec<Point3<f64>> {
        vec![
            Point3::new(0.05, 0.01, 0.00),
            Point3::new(-0.04, 0.03, 0.02),
            Point3::new(0.01, -0.05, 0.04),
            Point3::new(-0.02, -0.03, -0.03),
            Point3::new(0.03, 0.05, -0.02),
            Point3::new(0.00, 0.00, 0.05),
            Point3::new(-0.05, -0.01, 0.01),
            Point3::new(0.02, -0.02, -0.05),
        ]
    }

    /// Six coplanar markers on a tilted plane not through the gripper origin.
    fn coplanar() -> Vec<Point3<f64>> {
        let grip_T_plane = Isometry3::new(Vector3::new(0.01, -0.02, 0.03), Vector3::new(0.3, -0.2, 0.1));
        [(0.05, 0.0), (-0.04, 0.03), (0.01, -0.05), (-0.03, -0.04), (0.04, 0.05), (0.0, 0.01)]
            .iter()
            .map(|&(a, b)| grip_T_plane * Point3::new(a, b, 0.0))
            .collect()
    }

    fn pixels(k: &Intrinsics, cam_T_grip: &Isometry3<f64>, p: &[Point3<f64>]) -> Vec<Vector2<f64>> {
        p.iter().map(|q| k.project(&(cam_T_grip * q)).unwrap()).collect()
    }

    /// A random pose: depth 0.5-2 m, lateral +-0.15 m; orientation uniform for
    /// non-coplanar layouts, within 60 deg of facing the camera for coplanar
    /// ones (so the plane is never seen edge-on).
    fn random_pose(rng: &mut StdRng, layout: Layout, p: &[Point3<f64>]) -> Isometry3<f64> {
        let rot = match layout {
            Layout::NonCoplanar => random_rotation(rng),
            Layout::Coplanar => {
                // plane normal in the gripper frame, turned to face the camera
                let e = PoseEstimator::new(p, PoseSettings::default()).unwrap();
                let n = e.grip_R_model.column(2).into_owned();
                let face = UnitQuaternion::rotation_between(&n, &Vector3::z()).unwrap_or_else(UnitQuaternion::identity);
                let axis = Vector3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, 0.0);
                let tilt =
                    UnitQuaternion::from_scaled_axis(axis.normalize() * rng.random_range(0.0..60f64.to_radians()));
                let spin = UnitQuaternion::from_scaled_axis(Vector3::z() * rng.random_range(-3.1..3.1));
                tilt * spin * face
            }
        };
        let z = rng.random_range(0.5..2.0);
        Isometry3::from_parts(Translation3::new(rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15), z), rot)
    }

    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
    }

    fn perturb(rng: &mut StdRng, pose: &Isometry3<f64>, metres: f64, radians: f64) -> Isometry3<f64> {
        let mut d = Vector6::zeros();
        for i in 0..3 {
            d[i] = rng.random_range(-metres..metres);
            d[i + 3] = rng.random_range(-radians..radians);
        }
        se3::exp(&d) * pose
    }

    fn exactness(layout: Layout, p: Vec<Point3<f64>>, seed: u64) {
        let k = k1000();
        let mut est = PoseEstimator::new(&p, PoseSettings::default()).unwrap();
        assert_eq!(est.layout(), layout);
        let mut rng = StdRng::seed_from_u64(seed);
        for trial in 0..200 {
            let truth = random_pose(&mut rng, layout, &p);
            let s = pixels(&k, &truth, &p);
            let cold = est.estimate(&k, &s, None).unwrap();
            let (dt, dr) = pose_error(&cold.cam_T_grip, &truth);
            assert!(cold.converged, "{layout:?} trial {trial}: {cold:?}");
            assert!(dt < 1e-9 && dr < 1e-9, "{layout:?} cold trial {trial}: {dt:e} m, {dr:e} rad");
            assert!(cold.rms_px < 1e-6);
            let start = perturb(&mut rng, &truth, 0.02, 5f64.to_radians());
            let warm = est.estimate(&k, &s, Some(&start)).unwrap();
            let (dt, dr) = pose_error(&warm.cam_T_grip, &truth);
            assert!(warm.converged, "{layout:?} warm trial {trial}: {warm:?}");
            assert!(dt < 1e-9 && dr < 1e-9, "{layout:?} warm trial {trial}: {dt:e} m, {dr:e} rad");
            assert!(warm.iterations <= PoseSettings::default().warm_max_iterations);
        }
    }

    #[test]
    fn noise_free_exact_noncoplanar_cold_and_warm() {
        exactness(Layout::NonCoplanar, noncoplanar(), 1);
    }

    #[test]
    fn noise_free_exact_coplanar_cold_and_warm() {
        exactness(Layout::Coplanar, coplanar(), 2);
    }

    #[test]
    fn reference_method_alone_is_exact_noise_free() {
        let k = k1000();
        for (layout, p, seed) in [(Layout::NonCoplanar, noncoplanar(), 3), (Layout::Coplanar, coplanar(), 4)] {
            let mut est = PoseEstimator::new(&p, PoseSettings::default()).unwrap();
            let mut rng = StdRng::seed_from_u64(seed);
            for trial in 0..200 {
                let truth = random_pose(&mut rng, layout, &p);
                let s = pixels(&k, &truth, &p);
                let r = est.reference(&k, &s).unwrap();
                let (dt, dr) = pose_error(&r.cam_T_grip, &truth);
                assert!(r.converged, "{layout:?} trial {trial}: {r:?}");
                assert!(dt < 1e-9 && dr < 1e-9, "{layout:?} trial {trial}: {dt:e} m, {dr:e} rad, {r:?}");
            }
        }
    }

    /// Weak perspective alone (one iteration) is measurably wrong: the
    /// perspective corrections are what make the reference method exact.
    #[test]
    fn one_reference_iteration_is_only_weak_perspective() {
        let k = k1000();
        let p = noncoplanar();
        let settings = PoseSettings { reference_max_iterations: 1, ..PoseSettings::default() };
        let mut est = PoseEstimator::new(&p, settings).unwrap();
        let truth = Isometry3::new(Vector3::new(0.1, -0.05, 0.5), Vector3::new(0.4, 0.3, -0.2));
        let r = est.reference(&k, &pixels(&k, &truth, &p)).unwrap();
        assert!(!r.converged);
        assert!(pose_error(&r.cam_T_grip, &truth).0 > 1e-4);
    }

    /// Under noise the warm start (the servo loop's case) converges within
    /// its few iterations to the same minimum as the cold start, except for
    /// the rare planar flips where the cold start finds a lower minimum.
    #[test]
    fn warm_start_under_noise_reaches_the_cold_minimum() {
        let k = k1000();
        let noise = PixelNoise::new(0.5).unwrap();
        for (layout, p) in [(Layout::NonCoplanar, noncoplanar()), (Layout::Coplanar, coplanar())] {
            let mut est = PoseEstimator::new(&p, PoseSettings::default()).unwrap();
            let mut rng = StdRng::seed_from_u64(21);
            let (mut flips, mut iterations) = (0, Vec::new());
            for trial in 0..200 {
                let truth = random_pose(&mut rng, layout, &p);
                let mut s = pixels(&k, &truth, &p);
                s.iter_mut().for_each(|px| noise.apply(&mut rng, px));
                let cold = est.estimate(&k, &s, None).unwrap().require_converged().unwrap();
                let last = perturb(&mut rng, &truth, 0.002, 0.2f64.to_radians());
                let warm = est.estimate(&k, &s, Some(&last)).unwrap();
                if pose_error(&cold.cam_T_grip, &truth).1 > 10f64.to_radians() {
                    // Planar "flip": noise made the mirrored pose the global
                    // minimum. The cold start must have found the lower error;
                    // the warm start stays near the truth or slides slowly
                    // along the flat valley (then reports no convergence).
                    assert_eq!(layout, Layout::Coplanar, "trial {trial}");
                    assert!(cold.rms_px <= warm.rms_px + 1e-9, "trial {trial}");
                    flips += 1;
                    continue;
                }
                assert!(warm.converged, "{layout:?} trial {trial}: {warm:?}");
                let (dt, dr) = pose_error(&warm.cam_T_grip, &cold.cam_T_grip);
                // Same minimum, to within what cost_tolerance resolves.
                assert!(dt < 1e-5 && dr < 1e-4, "{layout:?} trial {trial}: {dt:e} m {dr:e} rad");
                assert!((warm.rms_px - cold.rms_px).abs() < 1e-6 * cold.rms_px);
                iterations.push(warm.iterations);
            }
            // 6 markers over 10 cm on a plane at 0.5-2 m, 0.5 px: the ML
            // pose is the mirrored one in about 1 trial in 10 (22 here).
            assert!(flips <= 30, "{layout:?}: {flips} flips in 200");
            eprintln!("{layout:?}: flips {flips}, median warm iterations {}", {
                iterations.sort();
                iterations[iterations.len() / 2]
            });
        }
    }

    #[test]
    fn accuracy_under_noise_reaches_the_cramer_rao_bound() {
        let s = accuracy_study(300, 11);
        eprintln!("{s:?}");
        assert_eq!(s.failures, 0, "{s:?}");
        // Efficient: the ML pose's RMS position error sits on the Cramer-Rao
        // bound computed independently from the Fisher information.
        let ratio = s.rms_position_mm / s.crb_rms_position_mm;
        assert!((0.9..1.1).contains(&ratio), "RMS / CRB = {ratio}: {s:?}");
        // ViSP's refined pose: 1.47 mm / 0.28 deg (a different trial set). Loose bounds.
        assert!(s.median_position_mm < 2.0, "{s:?}");
        assert!(s.median_rotation_deg < 0.4, "{s:?}");
        // RMS residual of an ML fit to 0.5 px noise: about 0.5 sqrt((2n - 6)/(2n)) px / sqrt(2) per axis... near 0.5 px per point.
        assert!(s.median_rms_px > 0.3 && s.median_rms_px < 0.8, "{s:?}");
        // ML is not worse than the (non-ML) reference method.
        assert!(s.median_position_mm <= s.reference_median_position_mm * 1.05, "{s:?}");
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let k = Intrinsics::PAPER;
        let cam_T_grip = Isometry3::new(Vector3::new(0.05, -0.08, 0.9), Vector3::new(0.3, -0.5, 0.2));
        for p in noncoplanar() {
            let j = reprojection_jacobian(&k, &cam_T_grip, &p).unwrap();
            for axis in 0..6 {
                let mut d = Vector6::zeros();
                let h = 1e-6;
                d[axis] = h;
                let plus = k.project(&(se3::exp(&d) * cam_T_grip * p)).unwrap();
                let minus = k.project(&(se3::exp(&-d) * cam_T_grip * p)).unwrap();
                let fd = (plus - minus) / (2.0 * h);
                let col = j.column(axis).into_owned();
                assert!((col - fd).norm() <= 1e-6 * (1.0 + fd.norm()), "axis {axis}: {col} vs {fd}");
            }
        }
        assert!(matches!(
            reprojection_jacobian(&k, &Isometry3::translation(0.0, 0.0, -1.0), &Point3::origin()),
            Err(PoseError::BehindCamera { .. })
        ));
    }

    #[test]
    fn misuse_and_degenerate_inputs_are_errors() {
        let k = k1000();
        let p = noncoplanar();
        let s = pixels(&k, &Isometry3::translation(0.0, 0.0, 1.0), &p);
        // three points
        assert!(matches!(
            PoseEstimator::new(&p[..3], PoseSettings::default()),
            Err(PoseError::TooFewPoints { got: 3, min: 4 })
        ));
        assert!(matches!(estimate_pose(&k, &p[..3], &s[..3], None), Err(PoseError::TooFewPoints { .. })));
        // collinear markers
        let line: Vec<_> = (0..5).map(|i| Point3::new(0.02 * i as f64, 0.01 * i as f64, -0.01 * i as f64)).collect();
        assert!(matches!(PoseEstimator::new(&line, PoseSettings::default()), Err(PoseError::Degenerate { .. })));
        // NaN in markers and in pixels
        let mut bad = p.clone();
        bad[2].y = f64::NAN;
        assert!(matches!(
            PoseEstimator::new(&bad, PoseSettings::default()),
            Err(PoseError::NotFinite { what: "p_grip", index: 2 })
        ));
        let mut est = PoseEstimator::new(&p, PoseSettings::default()).unwrap();
        let mut bad_s = s.clone();
        bad_s[5].x = f64::NAN;
        assert!(matches!(est.estimate(&k, &bad_s, None), Err(PoseError::NotFinite { what: "pixels", index: 5 })));
        assert!(matches!(est.reference(&k, &bad_s), Err(PoseError::NotFinite { .. })));
        // size mismatch
        assert!(matches!(est.estimate(&k, &s[..7], None), Err(PoseError::SizeMismatch { got: 7, expected: 8, .. })));
        // NaN warm start, bad intrinsics, bad settings
        let nan_pose = Isometry3::translation(f64::NAN, 0.0, 1.0);
        assert!(matches!(est.estimate(&k, &s, Some(&nan_pose)), Err(PoseError::NotFinite { .. })));
        let bad_k = Intrinsics { fx: -1.0, ..k };
        assert!(matches!(est.estimate(&bad_k, &s, None), Err(PoseError::Camera(_))));
        let bad_settings = PoseSettings { step_tolerance: 0.0, ..PoseSettings::default() };
        assert!(matches!(PoseEstimator::new(&p, bad_settings), Err(PoseError::InvalidSettings { .. })));
    }

    /// A start pose with the markers behind the camera cannot be linearised:
    /// `BehindCamera`, naming the marker.
    #[test]
    fn pose_behind_the_camera_is_an_error() {
        let k = k1000();
        let p = noncoplanar();
        let truth = Isometry3::translation(0.0, 0.0, 1.0);
        let s = pixels(&k, &truth, &p);
        let mut est = PoseEstimator::new(&p, PoseSettings::default()).unwrap();
        let behind = Isometry3::translation(0.0, 0.0, -1.0);
        match est.estimate(&k, &s, Some(&behind)) {
            Err(PoseError::BehindCamera { index, z }) => {
                assert_eq!(index, 0);
                assert!(z < 0.0);
            }
            other => panic!("expected BehindCamera, got {other:?}"),
        }
        // Straddling the camera plane: one marker behind.
        let straddle = Isometry3::translation(0.0, 0.0, 0.01);
        assert!(matches!(est.estimate(&k, &s, Some(&straddle)), Err(PoseError::BehindCamera { .. })));
        assert!(matches!(reprojection_rms(&k, &behind, &p, &s), Err(PoseError::BehindCamera { index: 0, .. })));
    }

    /// Every call of the estimator, warm or cold, either layout, runs on the
    /// workspace and fixed-size matrices: no heap allocation.
    #[test]
    fn estimate_does_not_allocate() {
        let k = k1000();
        for p in [noncoplanar(), coplanar()] {
            let truth = Isometry3::new(Vector3::new(0.02, -0.01, 0.9), Vector3::new(0.2, -0.3, 0.1));
            let s = pixels(&k, &truth, &p);
            let warm = se3::exp(&Vector6::new(1e-3, 0.0, -1e-3, 2e-3, 1e-3, 0.0)) * truth;
            let mut est = PoseEstimator::new(&p, PoseSettings::default()).unwrap();
            let before = crate::testing::allocations();
            let a = est.estimate(&k, &s, Some(&warm)).unwrap();
            let b = est.estimate(&k, &s, None).unwrap();
            let c = est.reference(&k, &s).unwrap();
            let after = crate::testing::allocations();
            assert!(a.converged && b.converged && c.converged);
            assert_eq!(after - before, 0, "{:?}", est.layout());
        }
        // The counter does count.
        let before = crate::testing::allocations();
        let v = std::hint::black_box(vec![1u8; 16]);
        assert!(crate::testing::allocations() > before && v.len() == 16);
    }

    /// Few iterations from far away: reported, not silently accepted.
    #[test]
    fn iteration_cap_is_reported() {
        let k = k1000();
        let p = noncoplanar();
        let truth = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.1, 0.0));
        let s = pixels(&k, &truth, &p);
        let settings = PoseSettings { warm_max_iterations: 1, ..PoseSettings::default() };
        let mut est = PoseEstimator::new(&p, settings).unwrap();
        let far = Isometry3::new(Vector3::new(0.05, 0.0, 1.2), Vector3::new(0.0, 0.3, 0.0));
        let e = est.estimate(&k, &s, Some(&far)).unwrap();
        assert!(!e.converged);
        assert_eq!(e.iterations, 1);
        assert!(matches!(e.require_converged(), Err(PoseError::NotConverged { iterations: 1, .. })));
    }
}
