//! Projective bundle adjustment and the maximum-likelihood set-point.
//!
//! Unknowns: `n_c` cameras `P_c` (3x4, up to scale) and `n_p` points `X_j`
//! (homogeneous 4-vectors) in one projective frame; data: pixels `m_cjk`
//! (camera `c`, point `j`, frame `k`). With i.i.d. Gaussian pixel noise the
//! maximum-likelihood estimate minimises the reprojection error
//!
//! ```text
//! E = sum_(c,j,k) |pi(P_c X_j) - m_cjk|^2,    pi(h) = (h_1 / h_3, h_2 / h_3)     (px^2)
//! ```
//!
//! All `K` frames of a pair `(c, j)` share `pi(P_c X_j)`, so
//! `E = sum_(c,j) n_cj |pi(P_c X_j) - mbar_cj|^2 + sum |m_cjk - mbar_cj|^2`
//! (`mbar` the frame mean): the solver works on one weighted residual per
//! pair; the constant scatter is added back to the reported costs.
//!
//! **Local parametrisation.** Each camera is a unit 12-vector
//! `p = vec_row(P)` updated in its tangent space, `p <- (p + B_p d_p) / |.|`,
//! `B_p` 12x11 ([`tangent_basis`]); each point a unit 4-vector,
//! `X <- (X + B_X d_X) / |.|`, `B_X` 4x3. Analytic Jacobians at `d = 0`, with
//! `h = P X`:
//!
//! ```text
//! J_h       = [[1/h3, 0, -h1/h3^2], [0, 1/h3, -h2/h3^2]]          d pi / d h  (2x3)
//! d pi/d d_p = J_h R,  R_k. = sum_l X_l (B_p)_(4k+l, .)            (2x11, R 3x11)
//! d pi/d d_X = J_h P B_X                                          (2x3)
//! ```
//!
//! **Gauge.** The cost is invariant under `X -> G X`, `P -> P G^-1` (15
//! dof). No camera is held fixed: the gauge is left free and fixed by the
//! Levenberg-Marquardt damping, `A_ii <- A_ii + lambda (A_ii + eps)` with
//! `lambda >= 1e-9`, which makes every damped normal matrix positive definite;
//! along gauge directions a step changes neither the cost nor the set-point.
//!
//! **Sparsity.** With `U_c = sum J_c^T J_c` (11x11), `V_j = sum J_j^T J_j`
//! (3x3), `W_cj = J_c^T J_j`, gradients `g_c`, `g_j` (weighted), each LM step
//! eliminates the points (Schur complement):
//!
//! ```text
//! S = diag(U_c*) - sum_j W_.j V_j*^-1 W_.j^T          (11 n_c square, dense, Cholesky)
//! S d_c = -g_c + sum_j W_.j V_j*^-1 g_j
//! d_j = -V_j*^-1 (g_j + sum_c W_cj^T d_c)
//! ```
//!
//! Internally pixels are normalised by one isotropic similarity (Hartley, all
//! observations pooled) and points by a 4x4 whitening; both are undone on
//! output, costs are in pixels.

use super::linalg::tangent_basis;
use super::normalise::{hartley_2d, whitening_3d};
use super::resection::resect_camera;
use super::transfer::{transfer_stereo, TransferSettings};
use super::triangulate::reconstruct_two_view;
use super::{finite2, finite4, ProjectiveCamera, ProjectiveError, StereoPoints};
use crate::lm;
use nalgebra::{
    Cholesky, DMatrix, DVector, Matrix2x3, Matrix3, Matrix3x4, Matrix4, SMatrix, SVector, Vector2, Vector3, Vector4,
};

type Mat12x11 = SMatrix<f64, 12, 11>;
type Vec11 = SVector<f64, 11>;
type Vec12 = SVector<f64, 12>;
type Vec16 = SVector<f64, 16>;
type Mat2x11 = SMatrix<f64, 2, 11>;
type Mat11x3 = SMatrix<f64, 11, 3>;
type Mat15x3 = SMatrix<f64, 15, 3>;

/// One image observation: point `point` seen by camera `camera` at `pixel`.
/// Several observations of the same `(camera, point)` pair are several
/// frames (separate residuals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Index of the camera (the moved cameras of a [`RigMotion`] follow the free ones).
    pub camera: usize,
    /// Index of the point.
    pub point: usize,
    /// The observed pixel `m_cjk`.
    pub pixel: Vector2<f64>,
}

/// Options of [`bundle_adjust`]. Defaults: 100 iterations, `lambda_0 = 1e-3`,
/// stop when an accepted step lowers the cost by less than `1e-12` of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundleSettings {
    /// Cap on accepted LM steps.
    pub max_iterations: usize,
    /// Initial damping `lambda_0` (floored at `1e-9`).
    pub initial_lambda: f64,
    /// Stop when an accepted step lowers `E` by less than this fraction of it.
    pub relative_tolerance: f64,
}

impl Default for BundleSettings {
    fn default() -> Self {
        BundleSettings { max_iterations: 100, initial_lambda: 1e-3, relative_tolerance: 1e-12 }
    }
}

/// How a bundle adjustment stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum BundleStatus {
    /// The relative decrease fell below the tolerance, or no damped step
    /// lowers the cost any more (a minimum to round-off).
    Converged,
    /// `max_iterations` accepted steps were taken.
    MaxIterations,
}

/// The result of [`bundle_adjust`]: cameras (`|P| = 1`) and points (`|X| = 1`)
/// in the input's projective frame up to the gauge, costs `E` in px^2.
#[derive(Debug, Clone, PartialEq)]
pub struct BundleAdjustment {
    /// The refined free cameras, in input order.
    pub cameras: Vec<ProjectiveCamera>,
    /// The refined rig motion `M` (`|M| = 1`) of [`bundle_adjust_with_motion`].
    pub motion: Option<Matrix4<f64>>,
    /// The refined points, in input order.
    pub points: Vec<Vector4<f64>>,
    /// `E` at the input cameras and points, px^2.
    pub initial_cost: f64,
    /// `E` at the result, px^2 (frame scatter included).
    pub final_cost: f64,
    /// Accepted LM steps.
    pub iterations: usize,
    /// Why the adjustment stopped.
    pub status: BundleStatus,
}

/// `E = sum |pi(P_c X_j) - m|^2` (px^2) over `observations`; `None` if a
/// point is on a camera's principal plane or an index is out of range.
pub fn reprojection_cost(
    cameras: &[ProjectiveCamera],
    points: &[Vector4<f64>],
    observations: &[Observation],
) -> Option<f64> {
    let mut e = 0.0;
    for o in observations {
        let px = cameras.get(o.camera)?.project(points.get(o.point)?)?;
        e += (px - o.pixel).norm_squared();
    }
    Some(e)
}

/// One `(camera, point)` pair: frame count, mean pixel (normalised units).
struct Pair {
    /// The free camera (the base camera if `moved`).
    camera: usize,
    /// Seen through the rig motion, `P_camera M`.
    moved: bool,
    point: usize,
    weight: f64,
    mean: Vector2<f64>,
}

const WHAT: &str = "bundle adjustment";

/// A rig seen again after an unknown common motion (the same rig at
/// runtime, the object moved): extra cameras `P_(moved[i]) M`, observation
/// camera index `cameras.len() + i`, with one shared 4x4 `M` (15 dof, a
/// unit 16-vector updated in its tangent space like the cameras). With
/// `h = P M X`: `dh/dd_P = R(M X)`, `dh/dd_M = P Z`,
/// `Z_rq = sum_s X_s (B_M)_(4r+s, q)` (4x15), `dh/dd_X = P M B_X`.
#[derive(Debug, Clone, PartialEq)]
pub struct RigMotion {
    /// The initial common motion `M` (4x4, up to scale).
    pub motion: Matrix4<f64>,
    /// Base camera of each moved camera.
    pub moved: Vec<usize>,
}

/// Projective bundle adjustment (module docs): LM with analytic Jacobians
/// and the Schur complement on the points. Observation `camera` indices
/// refer to `cameras`.
///
/// # Errors
/// No cameras or points; a non-finite camera, point or pixel
/// ([`ProjectiveError::NonFinite`], `index` the camera, point or
/// observation); an observation naming a missing camera or point
/// ([`ProjectiveError::Degenerate`]); a point seen by fewer than 2 distinct
/// cameras or a camera seeing fewer than 6 distinct points
/// ([`ProjectiveError::TooFewPoints`]); an initial point on a camera's
/// principal plane ([`ProjectiveError::AtInfinity`]); a reduced system that is
/// not positive definite at any damping ([`ProjectiveError::IllConditioned`]).
pub fn bundle_adjust(
    cameras: &[ProjectiveCamera],
    points: &[Vector4<f64>],
    observations: &[Observation],
    settings: &BundleSettings,
) -> Result<BundleAdjustment, ProjectiveError> {
    bundle_adjust_with_motion(cameras, None, points, observations, settings)
}

/// [`bundle_adjust`] with an optional [`RigMotion`]: camera indices
/// `cameras.len() + i` are `P_(moved[i]) M`, `M` refined with the rest
/// (returned in [`BundleAdjustment::motion`]; `cameras` of the result holds
/// the free cameras only). The moved cameras together need >= 8 distinct
/// point views (15 dof), the free ones >= 6 each.
pub fn bundle_adjust_with_motion(
    cameras: &[ProjectiveCamera],
    motion: Option<&RigMotion>,
    points: &[Vector4<f64>],
    observations: &[Observation],
    settings: &BundleSettings,
) -> Result<BundleAdjustment, ProjectiveError> {
    validate(cameras, motion, points, observations)?;
    let moved: &[usize] = motion.map_or(&[], |m| &m.moved);
    let effective: Vec<ProjectiveCamera> = (0..cameras.len() + moved.len())
        .map(|c| match c.checked_sub(cameras.len()) {
            None => cameras[c],
            Some(i) => ProjectiveCamera(cameras[moved[i]].0 * motion.map_or(Matrix4::identity(), |m| m.motion)),
        })
        .collect();
    let views = Views::group(observations, effective.len(), points.len());
    views.check(cameras.len(), motion.is_some())?;
    let initial_cost = reprojection_cost(&effective, points, observations)
        .ok_or_else(|| at_infinity(&effective, points, observations))?;
    let frame = Normalisation::new(&effective, points, observations)?;
    let (state, pairs) = frame.normalised(cameras, motion, points.len(), &views);
    let mut problem = BundleProblem::new(cameras.len(), points.len(), motion.is_some(), pairs);
    let schedule = lm::Schedule {
        initial_lambda: settings.initial_lambda.max(1e-9),
        up: 8.0,
        down: 1.0 / 3.0,
        min_lambda: 1e-9,
        max_lambda: 1e16,
        max_iterations: settings.max_iterations,
        tolerance: settings.relative_tolerance,
        cost_floor: 1e-30,
    };
    let out =
        lm::minimise(&mut problem, state, &schedule).ok_or_else(|| at_infinity(&effective, points, observations))?;
    let status = match out.status {
        lm::Status::MaxIterations => BundleStatus::MaxIterations,
        lm::Status::Stuck | lm::Status::Failed if out.iterations == 0 => {
            return Err(ProjectiveError::IllConditioned { what: WHAT, condition: f64::INFINITY, limit: 1e16 })
        }
        // No damped step lowers the cost any more: a minimum to round-off.
        _ => BundleStatus::Converged,
    };
    let scatter = views.scatter(observations);
    Ok(frame.denormalise(out.state, initial_cost, out.final_cost, scatter, out.iterations, status))
}

/// Refuses inputs the adjustment cannot use (see [`bundle_adjust`]'s errors).
fn validate(
    cameras: &[ProjectiveCamera],
    motion: Option<&RigMotion>,
    points: &[Vector4<f64>],
    observations: &[Observation],
) -> Result<(), ProjectiveError> {
    let nc = cameras.len();
    if nc == 0 {
        return Err(ProjectiveError::TooFewPoints { what: "bundle adjustment (cameras)", needed: 1, got: 0 });
    }
    if let Some(index) = cameras.iter().position(|c| !(c.0.iter().all(|v| v.is_finite()) && c.0.norm() > 0.0)) {
        return Err(ProjectiveError::NonFinite { what: "bundle adjustment (camera)", index });
    }
    if let Some(m) = motion {
        if !(m.motion.iter().all(|v| v.is_finite()) && m.motion.norm() > 0.0) {
            return Err(ProjectiveError::NonFinite { what: "bundle adjustment (rig motion)", index: 0 });
        }
        if m.moved.iter().any(|&b| b >= nc) {
            return Err(ProjectiveError::Degenerate { what: WHAT, why: "a moved camera names a missing base camera" });
        }
    }
    let ne = nc + motion.map_or(0, |m| m.moved.len());
    if let Some(index) = points.iter().position(|p| !finite4(p)) {
        return Err(ProjectiveError::NonFinite { what: "bundle adjustment (point)", index });
    }
    if let Some(index) = observations.iter().position(|o| !finite2(&o.pixel)) {
        return Err(ProjectiveError::NonFinite { what: "bundle adjustment (observation)", index });
    }
    if observations.iter().any(|o| o.camera >= ne || o.point >= points.len()) {
        return Err(ProjectiveError::Degenerate {
            what: WHAT,
            why: "an observation names a camera or point that does not exist",
        });
    }
    Ok(())
}

/// The frames of each `(camera, point)` pair: count and pixel sum, indexed
/// `point * cameras + camera` over the effective cameras.
struct Views {
    cameras: usize,
    points: usize,
    counts: Vec<usize>,
    sums: Vec<Vector2<f64>>,
}

impl Views {
    fn group(observations: &[Observation], cameras: usize, points: usize) -> Self {
        let mut counts = vec![0usize; cameras * points];
        let mut sums = vec![Vector2::zeros(); cameras * points];
        for o in observations {
            counts[o.point * cameras + o.camera] += 1;
            sums[o.point * cameras + o.camera] += o.pixel;
        }
        Views { cameras, points, counts, sums }
    }

    /// Every point seen by 2 distinct cameras, every free camera seeing 6
    /// distinct points, the moved rig 8 point views in all.
    fn check(&self, free: usize, with_motion: bool) -> Result<(), ProjectiveError> {
        let ne = self.cameras;
        let mut views = vec![0usize; self.points];
        let mut seen = vec![0usize; ne];
        for j in 0..self.points {
            for c in 0..ne {
                if self.counts[j * ne + c] > 0 {
                    views[j] += 1;
                    seen[c] += 1;
                }
            }
        }
        if let Some(&got) = views.iter().find(|&&v| v < 2) {
            return Err(ProjectiveError::TooFewPoints {
                what: "bundle adjustment (distinct cameras seeing a point)",
                needed: 2,
                got,
            });
        }
        if let Some(&got) = seen[..free].iter().find(|&&s| s < 6) {
            return Err(ProjectiveError::TooFewPoints {
                what: "bundle adjustment (distinct points seen by a camera)",
                needed: 6,
                got,
            });
        }
        let moved_views: usize = seen[free..].iter().sum();
        if with_motion && moved_views < 8 {
            return Err(ProjectiveError::TooFewPoints {
                what: "bundle adjustment (point views of the moved rig)",
                needed: 8,
                got: moved_views,
            });
        }
        Ok(())
    }

    fn mean(&self, point: usize, camera: usize) -> Vector2<f64> {
        let i = point * self.cameras + camera;
        self.sums[i] / self.counts[i] as f64
    }

    /// `sum |m - mbar|^2` over the frames: the part of the cost no
    /// parameter can remove (the pairs carry the means).
    fn scatter(&self, observations: &[Observation]) -> f64 {
        observations.iter().map(|o| (o.pixel - self.mean(o.point, o.camera)).norm_squared()).sum()
    }
}

/// The adjustment's coordinates: pixels `m_n = T m` (one similarity),
/// points `X_n = U X`, cameras `P_n = T P U^-1`, motion `M_n = U M U^-1`.
struct Normalisation {
    t: Matrix3<f64>,
    t_inv: Matrix3<f64>,
    u: Matrix4<f64>,
    u_inv: Matrix4<f64>,
    /// The points depth-scaled for the whitening (input frame).
    scaled: Vec<Vector4<f64>>,
}

impl Normalisation {
    fn new(
        effective: &[ProjectiveCamera],
        points: &[Vector4<f64>],
        observations: &[Observation],
    ) -> Result<Self, ProjectiveError> {
        let pixels: Vec<Vector2<f64>> = observations.iter().map(|o| o.pixel).collect();
        let t = hartley_2d(&pixels)?;
        let t_inv = t.try_inverse().expect("similarity");
        // Frame-invariant scales for the whitening: unit depth in the first
        // camera that sees each point.
        let mut first_cam = vec![usize::MAX; points.len()];
        for o in observations {
            if first_cam[o.point] == usize::MAX {
                first_cam[o.point] = o.camera;
            }
        }
        let scaled: Vec<Vector4<f64>> = points
            .iter()
            .enumerate()
            .map(|(j, x)| effective[first_cam[j]].depth_scaled(x).unwrap_or_else(|| x.normalize()))
            .collect();
        let u = whitening_3d(&scaled)?;
        let u_inv = u.try_inverse().expect("whitening is invertible");
        Ok(Normalisation { t, t_inv, u, u_inv, scaled })
    }

    /// The normalised start and the `(camera, point)` pairs (point-major).
    fn normalised(
        &self,
        cameras: &[ProjectiveCamera],
        motion: Option<&RigMotion>,
        points: usize,
        views: &Views,
    ) -> (BundleState, Vec<Pair>) {
        let (t, u, u_inv) = (&self.t, &self.u, &self.u_inv);
        let cams = cameras
            .iter()
            .map(|c| {
                let p = t * c.0 * u_inv;
                Vec12::from_row_slice(p.transpose().as_slice()).normalize()
            })
            .collect();
        let mot = motion.map(|m| Vec16::from_row_slice((u * m.motion * u_inv).transpose().as_slice()).normalize());
        let pts = self.scaled.iter().map(|x| (u * x).normalize()).collect();
        let nc = cameras.len();
        let moved: &[usize] = motion.map_or(&[], |m| &m.moved);
        let mut pairs = Vec::new();
        for j in 0..points {
            for c in 0..views.cameras {
                let n = views.counts[j * views.cameras + c];
                if n > 0 {
                    let (camera, moved_cam) = if c < nc { (c, false) } else { (moved[c - nc], true) };
                    let mean = apply2(t, &views.mean(j, c));
                    pairs.push(Pair { camera, moved: moved_cam, point: j, weight: n as f64, mean });
                }
            }
        }
        (BundleState { cams, mot, pts }, pairs)
    }

    /// Back to the input frame: `P = T^-1 P_n U`, `X = U^-1 X_n`,
    /// `M = U^-1 M_n U`; the cost in px^2 with the frames' scatter added.
    fn denormalise(
        &self,
        state: BundleState,
        initial_cost: f64,
        cost: f64,
        scatter: f64,
        iterations: usize,
        status: BundleStatus,
    ) -> BundleAdjustment {
        let (t_inv, u, u_inv) = (&self.t_inv, &self.u, &self.u_inv);
        let scale = self.t[(0, 0)];
        BundleAdjustment {
            cameras: state.cams.iter().map(|p| ProjectiveCamera((t_inv * to_matrix(p) * u).normalize())).collect(),
            motion: state.mot.map(|m| (u_inv * to_matrix4(&m) * u).normalize()),
            points: state.pts.iter().map(|x| (u_inv * x).normalize()).collect(),
            initial_cost,
            final_cost: cost / (scale * scale) + scatter,
            iterations,
            status,
        }
    }
}

/// The unknowns, normalised: unit 12-vectors (cameras, row-major), an
/// optional unit 16-vector (the motion), unit 4-vectors (points).
#[derive(Clone)]
struct BundleState {
    cams: Vec<Vec12>,
    mot: Option<Vec16>,
    pts: Vec<Vector4<f64>>,
}

/// A step in the tangent spaces at the last linearisation: 11 per camera
/// then 15 for the motion (`dc`), 3 per point (`dp`).
struct BundleStep {
    dc: DVector<f64>,
    dp: Vec<Vector3<f64>>,
}

/// The adjustment as a problem of the shared driver ([`crate::lm`]): the
/// normal equations by blocks, `U` (cameras and motion), `V_j` (3x3 per
/// point), `W` (per pair), and the damped step by the Schur complement on
/// the points.
struct BundleProblem {
    nc: usize,
    np: usize,
    /// Camera-side unknowns: 11 per free camera, then 15 for the motion.
    dim: usize,
    pairs: Vec<Pair>,
    /// Pair ranges per point (`pairs` is point-major).
    starts: Vec<usize>,
    // The linearisation: tangent bases at the current state and the blocks.
    cam_basis: Vec<Mat12x11>,
    mot_basis: Option<SMatrix<f64, 16, 15>>,
    pt_basis: Vec<SMatrix<f64, 4, 3>>,
    u_full: DMatrix<f64>,
    g_c: DVector<f64>,
    v_blocks: Vec<Matrix3<f64>>,
    g_p: Vec<Vector3<f64>>,
    /// W per pair: the camera block (11x3) and, if moved, the motion block (15x3).
    w_cam: Vec<Mat11x3>,
    w_mot: Vec<Mat15x3>,
    eps: f64,
    // Scratch of the damped solve.
    v_inv: Vec<Matrix3<f64>>,
    s: DMatrix<f64>,
    rhs: DVector<f64>,
}

impl BundleProblem {
    fn new(nc: usize, np: usize, with_motion: bool, pairs: Vec<Pair>) -> Self {
        let dim = 11 * nc + if with_motion { 15 } else { 0 };
        let mut starts = vec![0usize; np + 1];
        for p in &pairs {
            starts[p.point + 1] += 1;
        }
        for j in 0..np {
            starts[j + 1] += starts[j];
        }
        let n_pairs = pairs.len();
        BundleProblem {
            nc,
            np,
            dim,
            pairs,
            starts,
            cam_basis: Vec::with_capacity(nc),
            mot_basis: None,
            pt_basis: Vec::with_capacity(np),
            u_full: DMatrix::zeros(dim, dim),
            g_c: DVector::zeros(dim),
            v_blocks: vec![Matrix3::zeros(); np],
            g_p: vec![Vector3::zeros(); np],
            w_cam: vec![Mat11x3::zeros(); n_pairs],
            w_mot: vec![Mat15x3::zeros(); n_pairs],
            eps: 0.0,
            v_inv: vec![Matrix3::zeros(); np],
            s: DMatrix::zeros(dim, dim),
            rhs: DVector::zeros(dim),
        }
    }

    fn motion_offset(&self) -> usize {
        11 * self.nc
    }

    /// The damped reduced camera system `S dc = rhs` (Schur complement on
    /// the points); `false` if a damped `V_j` is singular.
    fn reduce(&mut self, lambda: f64) -> bool {
        let (dim, mo, eps) = (self.dim, self.motion_offset(), self.eps);
        self.s.copy_from(&self.u_full);
        for i in 0..dim {
            self.s[(i, i)] += lambda * (self.u_full[(i, i)] + eps);
        }
        self.rhs.copy_from(&self.g_c);
        self.rhs.neg_mut();
        for j in 0..self.np {
            let mut v = self.v_blocks[j];
            for i in 0..3 {
                v[(i, i)] += lambda * (v[(i, i)] + eps);
            }
            let Some(vi) = v.try_inverse() else { return false };
            self.v_inv[j] = vi;
            let vg = vi * self.g_p[j];
            for a in self.starts[j]..self.starts[j + 1] {
                let pa = &self.pairs[a];
                let oa = 11 * pa.camera;
                let wav = self.w_cam[a] * vi;
                let mut ra = self.rhs.fixed_rows_mut::<11>(oa);
                ra += self.w_cam[a] * vg;
                let wbv = pa.moved.then(|| self.w_mot[a] * vi);
                if pa.moved {
                    let mut rm = self.rhs.fixed_rows_mut::<15>(mo);
                    rm += self.w_mot[a] * vg;
                }
                for b in self.starts[j]..self.starts[j + 1] {
                    let pb = &self.pairs[b];
                    let ob = 11 * pb.camera;
                    let mut blk = self.s.fixed_view_mut::<11, 11>(oa, ob);
                    blk -= wav * self.w_cam[b].transpose();
                    if pb.moved {
                        let mut blk = self.s.fixed_view_mut::<11, 15>(oa, mo);
                        blk -= wav * self.w_mot[b].transpose();
                    }
                    if let Some(wbv) = &wbv {
                        let mut blk = self.s.fixed_view_mut::<15, 11>(mo, ob);
                        blk -= wbv * self.w_cam[b].transpose();
                        if pb.moved {
                            let mut blk = self.s.fixed_view_mut::<15, 15>(mo, mo);
                            blk -= wbv * self.w_mot[b].transpose();
                        }
                    }
                }
            }
        }
        true
    }
}

impl lm::Problem for BundleProblem {
    type State = BundleState;
    type Step = BundleStep;

    fn cost(&mut self, state: &BundleState) -> Option<f64> {
        pair_cost(state, &self.pairs)
    }

    /// `U`, `V_j`, `W` and the gradients at `state`, pair by pair, with the
    /// analytic Jacobians of the module docs.
    fn linearise(&mut self, state: &BundleState) -> bool {
        let mo = self.motion_offset();
        self.cam_basis = state.cams.iter().map(basis12).collect();
        self.mot_basis = state.mot.as_ref().map(basis16);
        self.pt_basis = state.pts.iter().map(basis4).collect();
        let mot_m = state.mot.as_ref().map(to_matrix4);
        self.u_full.fill(0.0);
        self.g_c.fill(0.0);
        self.v_blocks.iter_mut().for_each(|b| b.fill(0.0));
        self.g_p.iter_mut().for_each(|b| b.fill(0.0));
        for (a, pair) in self.pairs.iter().enumerate() {
            let (c, j) = (pair.camera, pair.point);
            let p = to_matrix(&state.cams[c]);
            let x = &state.pts[j];
            let w = pair.weight;
            let oc = 11 * c;
            let (ja, jp, r): (Mat2x11, Matrix2x3<f64>, Vector2<f64>) = match (pair.moved, mot_m, &self.mot_basis) {
                (true, Some(mm), Some(mb)) => {
                    let y = mm * x;
                    let (jh, r) = projection_jacobian(&(p * y), &pair.mean);
                    let jb: SMatrix<f64, 2, 15> = jh * (p * motion_rows(mb, x));
                    let ja = jh * camera_rows(&self.cam_basis[c], &y);
                    let jp = jh * (p * mm * self.pt_basis[j]);
                    let mut um = self.u_full.fixed_view_mut::<15, 15>(mo, mo);
                    um += jb.transpose() * jb * w;
                    let cross: SMatrix<f64, 11, 15> = ja.transpose() * jb * w;
                    let mut uc = self.u_full.fixed_view_mut::<11, 15>(oc, mo);
                    uc += cross;
                    let mut ucm = self.u_full.fixed_view_mut::<15, 11>(mo, oc);
                    ucm += cross.transpose();
                    let mut gm = self.g_c.fixed_rows_mut::<15>(mo);
                    gm += jb.transpose() * r * w;
                    self.w_mot[a] = jb.transpose() * jp * w;
                    (ja, jp, r)
                }
                (true, _, _) => return false,
                (false, _, _) => {
                    let (jh, r) = projection_jacobian(&(p * x), &pair.mean);
                    (jh * camera_rows(&self.cam_basis[c], x), jh * (p * self.pt_basis[j]), r)
                }
            };
            let mut ucc = self.u_full.fixed_view_mut::<11, 11>(oc, oc);
            ucc += ja.transpose() * ja * w;
            let mut gc = self.g_c.fixed_rows_mut::<11>(oc);
            gc += ja.transpose() * r * w;
            self.v_blocks[j] += jp.transpose() * jp * w;
            self.g_p[j] += jp.transpose() * r * w;
            self.w_cam[a] = ja.transpose() * jp * w;
        }
        self.eps = 1e-12 * (self.u_full.trace() + self.v_blocks.iter().map(|b| b.trace()).sum::<f64>())
            / (self.dim + 3 * self.np) as f64;
        true
    }

    /// The camera step from the reduced system, then each point's by back
    /// substitution: `dp_j = -V_j^-1 (g_j + sum_a W_a^T dc)`.
    fn solve(&mut self, lambda: f64) -> Option<BundleStep> {
        if !self.reduce(lambda) {
            return None;
        }
        let dc = Cholesky::new(self.s.clone())?.solve(&self.rhs);
        let mo = self.motion_offset();
        let dp = (0..self.np)
            .map(|j| {
                let mut b = self.g_p[j];
                for a in self.starts[j]..self.starts[j + 1] {
                    let pa = &self.pairs[a];
                    b += self.w_cam[a].transpose() * dc.fixed_rows::<11>(11 * pa.camera);
                    if pa.moved {
                        b += self.w_mot[a].transpose() * dc.fixed_rows::<15>(mo);
                    }
                }
                -(self.v_inv[j] * b)
            })
            .collect();
        Some(BundleStep { dc, dp })
    }

    fn apply(&self, state: &BundleState, step: &BundleStep) -> BundleState {
        let cams = (0..self.nc)
            .map(|c| {
                let d: Vec11 = step.dc.fixed_rows::<11>(11 * c).into_owned();
                (state.cams[c] + self.cam_basis[c] * d).normalize()
            })
            .collect();
        let mot = match (&state.mot, &self.mot_basis) {
            (Some(m), Some(b)) => {
                let d: SVector<f64, 15> = step.dc.fixed_rows::<15>(self.motion_offset()).into_owned();
                Some((m + b * d).normalize())
            }
            _ => None,
        };
        let pts = (0..self.np).map(|j| (state.pts[j] + self.pt_basis[j] * step.dp[j]).normalize()).collect();
        BundleState { cams, mot, pts }
    }
}

fn at_infinity(cameras: &[ProjectiveCamera], points: &[Vector4<f64>], observations: &[Observation]) -> ProjectiveError {
    let o = observations.iter().find(|o| cameras[o.camera].project(&points[o.point]).is_none());
    let (index, camera) = o.map_or((0, 0), |o| (o.point, o.camera));
    ProjectiveError::AtInfinity { what: WHAT, index, camera }
}

#[inline]
fn apply2(t: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(t[(0, 0)] * p.x + t[(0, 2)], t[(1, 1)] * p.y + t[(1, 2)])
}

#[inline]
fn to_matrix(p: &Vec12) -> Matrix3x4<f64> {
    Matrix3x4::from_row_slice(p.as_slice())
}

fn basis12(p: &Vec12) -> Mat12x11 {
    let b = tangent_basis(&DVector::from_column_slice(p.as_slice()));
    Mat12x11::from_column_slice(b.as_slice())
}

fn basis4(x: &Vector4<f64>) -> SMatrix<f64, 4, 3> {
    let b = tangent_basis(&DVector::from_column_slice(x.as_slice()));
    SMatrix::<f64, 4, 3>::from_column_slice(b.as_slice())
}

/// `R = d(P X) / d d_p` (3x11): `R_kq = sum_l X_l (B_p)_(4k+l, q)`.
#[inline]
fn camera_rows(b: &Mat12x11, x: &Vector4<f64>) -> SMatrix<f64, 3, 11> {
    let mut r = SMatrix::<f64, 3, 11>::zeros();
    for k in 0..3 {
        for q in 0..11 {
            r[(k, q)] =
                x[0] * b[(4 * k, q)] + x[1] * b[(4 * k + 1, q)] + x[2] * b[(4 * k + 2, q)] + x[3] * b[(4 * k + 3, q)];
        }
    }
    r
}

/// `J_h = d pi / d h` and the residual `pi(h) - m` (module docs).
#[inline]
fn projection_jacobian(h: &Vector3<f64>, m: &Vector2<f64>) -> (Matrix2x3<f64>, Vector2<f64>) {
    let iz = 1.0 / h.z;
    let (u, v) = (h.x * iz, h.y * iz);
    (Matrix2x3::new(iz, 0.0, -u * iz, 0.0, iz, -v * iz), Vector2::new(u - m.x, v - m.y))
}

/// Weighted pair cost `sum n |pi(P X) - mbar|^2` (normalised units; `P M X`
/// for moved pairs); `None` if a point is (numerically) on a principal plane.
fn pair_cost(state: &BundleState, pairs: &[Pair]) -> Option<f64> {
    let m = state.mot.as_ref().map(to_matrix4);
    let mut e = 0.0;
    for pair in pairs {
        let p = to_matrix(&state.cams[pair.camera]);
        let x = if pair.moved { m? * state.pts[pair.point] } else { state.pts[pair.point] };
        let h = p * x;
        if !(h.z.abs() > super::AT_INFINITY_TOL * x.norm()) {
            return None;
        }
        let r = Vector2::new(h.x / h.z, h.y / h.z) - pair.mean;
        e += pair.weight * r.norm_squared();
    }
    e.is_finite().then_some(e)
}

#[inline]
fn to_matrix4(m: &Vec16) -> Matrix4<f64> {
    Matrix4::from_row_slice(m.as_slice())
}

fn basis16(m: &Vec16) -> SMatrix<f64, 16, 15> {
    let b = tangent_basis(&DVector::from_column_slice(m.as_slice()));
    SMatrix::<f64, 16, 15>::from_column_slice(b.as_slice())
}

/// `Z = d(M X) / d d_M` (4x15): `Z_rq = sum_s X_s (B_M)_(4r+s, q)`.
#[inline]
fn motion_rows(b: &SMatrix<f64, 16, 15>, x: &Vector4<f64>) -> SMatrix<f64, 4, 15> {
    let mut z = SMatrix::<f64, 4, 15>::zeros();
    for r in 0..4 {
        for q in 0..15 {
            z[(r, q)] =
                x[0] * b[(4 * r, q)] + x[1] * b[(4 * r + 1, q)] + x[2] * b[(4 * r + 2, q)] + x[3] * b[(4 * r + 3, q)];
        }
    }
    z
}

/// Analytic Jacobians of one residual `pi(P X) - m` with respect to the
/// tangent parameters of the unit camera vector `p` (2x11) and the unit point
/// `X` (2x3), as used by [`bundle_adjust`] (exposed for the
/// finite-difference test).
#[cfg(test)]
pub(crate) fn residual_jacobians(p: &Matrix3x4<f64>, x: &Vector4<f64>) -> (Mat2x11, Matrix2x3<f64>) {
    let pv = Vec12::from_row_slice(p.transpose().as_slice()).normalize();
    let pm = to_matrix(&pv);
    let xn = x.normalize();
    let (bp, bx) = (basis12(&pv), basis4(&xn));
    let (jh, _) = projection_jacobian(&(pm * xn), &Vector2::zeros());
    (jh * camera_rows(&bp, &xn), jh * (pm * bx))
}

/// The retractions matching [`residual_jacobians`]: `(p + B_p d) / |.|` and
/// `(X + B_X d) / |.|` at the unit-normalised inputs.
#[cfg(test)]
pub(crate) fn retract_pair(
    p: &Matrix3x4<f64>,
    x: &Vector4<f64>,
    dp: &Vec11,
    dx: &Vector3<f64>,
) -> (Matrix3x4<f64>, Vector4<f64>) {
    let pv = Vec12::from_row_slice(p.transpose().as_slice()).normalize();
    let xn = x.normalize();
    (to_matrix(&(pv + basis12(&pv) * dp).normalize()), (xn + basis4(&xn) * dx).normalize())
}

/// Analytic Jacobians of `pi(P M X)` w.r.t. the tangent parameters of the
/// unit `M` (2x15) (exposed for the finite-difference test), and the
/// matching retraction `(M + B_M d) / |.|`.
#[cfg(test)]
pub(crate) fn motion_jacobian(p: &Matrix3x4<f64>, m: &Matrix4<f64>, x: &Vector4<f64>) -> SMatrix<f64, 2, 15> {
    let mv = Vec16::from_row_slice(m.transpose().as_slice()).normalize();
    let (bm, mm) = (basis16(&mv), to_matrix4(&mv));
    let (jh, _) = projection_jacobian(&(p * mm * x), &Vector2::zeros());
    jh * (p * motion_rows(&bm, x))
}

#[cfg(test)]
pub(crate) fn retract_motion(m: &Matrix4<f64>, d: &SVector<f64, 15>) -> Matrix4<f64> {
    let mv = Vec16::from_row_slice(m.transpose().as_slice()).normalize();
    to_matrix4(&(mv + basis16(&mv) * d).normalize())
}

/// Runtime observations of the object points, `K` frames.
#[derive(Debug, Clone, Copy)]
pub enum RuntimeFrames<'a> {
    /// A runtime stereo rig: `frames[k]` both images of frame `k`.
    Stereo(&'a [StereoPoints]),
    /// One runtime camera: `frames[k][i]` the pixel of object point `i`.
    OneCamera(&'a [Vec<Vector2<f64>>]),
}

/// The starting point of [`refine_setpoint`], all in the lab's projective
/// frame: lab cameras, runtime cameras (e.g. `P^y H^xy`), object and gripper
/// points.
#[derive(Debug, Clone, PartialEq)]
pub struct SetpointInit {
    /// The lab pair `(P^x, P'^x)`.
    pub lab_cameras: [ProjectiveCamera; 2],
    /// The runtime cameras in the lab frame (two for a stereo rig, one for one camera).
    pub runtime_cameras: Vec<ProjectiveCamera>,
    /// Object points `A_i` (homogeneous, lab frame).
    pub object: Vec<Vector4<f64>>,
    /// Gripper points `B_j` (homogeneous, lab frame).
    pub gripper: Vec<Vector4<f64>>,
}

impl SetpointInit {
    /// `b_cj = pi(P^rt_c B_j)`: the set-point of this estimate, one list per
    /// runtime camera. `None` if a gripper point is at infinity in one.
    pub fn setpoint(&self) -> Option<Vec<Vec<Vector2<f64>>>> {
        self.runtime_cameras.iter().map(|c| self.gripper.iter().map(|b| c.project(b)).collect()).collect()
    }
}

/// The maximum-likelihood set-point and the adjustment it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct MlSetpoint {
    /// `setpoint[c][j] = pi(P^rt_c B_j)`, refined runtime camera `c`
    /// (`[left, right]` for a stereo rig, one list for one camera).
    pub setpoint: Vec<Vec<Vector2<f64>>>,
    /// The set-point of the initial (linear pipeline) estimate.
    pub initial_setpoint: Vec<Vec<Vector2<f64>>>,
    /// Cameras `[lab 0, lab 1, runtime...]`, points `[object..., gripper...]`.
    pub adjustment: BundleAdjustment,
}

/// Builds the observation list of the set-point problem: cameras
/// `0, 1` = lab, `2..` = runtime; points `0..m` object, `m..m+g` gripper.
/// Lab frames see object and gripper points, runtime frames the object
/// points only. `runtime[c][k]` is frame `k` of runtime camera `c`.
pub fn setpoint_observations(
    lab_object: &[StereoPoints],
    lab_gripper: &[StereoPoints],
    runtime: &[Vec<Vec<Vector2<f64>>>],
) -> Result<Vec<Observation>, ProjectiveError> {
    let m = lab_object.first().map_or(0, |f| f.left.len());
    let mut obs = Vec::new();
    let mut push = |camera: usize, offset: usize, pixels: &[Vector2<f64>], expected: usize| {
        if pixels.len() != expected {
            return Err(ProjectiveError::LengthMismatch {
                what: "set-point observations",
                first: expected,
                second: pixels.len(),
            });
        }
        obs.extend(pixels.iter().enumerate().map(|(i, &pixel)| Observation { camera, point: offset + i, pixel }));
        Ok(())
    };
    let g = lab_gripper.first().map_or(0, |f| f.left.len());
    for f in lab_object {
        push(0, 0, &f.left, m)?;
        push(1, 0, &f.right, m)?;
    }
    for f in lab_gripper {
        push(0, m, &f.left, g)?;
        push(1, m, &f.right, g)?;
    }
    for (c, frames) in runtime.iter().enumerate() {
        for f in frames {
            push(2 + c, 0, f, m)?;
        }
    }
    Ok(obs)
}

/// The ML set-point from a given start: [`bundle_adjust`] over both rigs
/// (observations by [`setpoint_observations`]), then
/// `b_cj = pi(P^rt_c B_j)` with the refined runtime cameras and gripper points.
pub fn refine_setpoint(
    init: &SetpointInit,
    lab_object: &[StereoPoints],
    lab_gripper: &[StereoPoints],
    runtime: &[Vec<Vec<Vector2<f64>>>],
    settings: &BundleSettings,
) -> Result<MlSetpoint, ProjectiveError> {
    if runtime.len() != init.runtime_cameras.len() {
        return Err(ProjectiveError::LengthMismatch {
            what: "set-point refinement (runtime cameras)",
            first: init.runtime_cameras.len(),
            second: runtime.len(),
        });
    }
    let obs = setpoint_observations(lab_object, lab_gripper, runtime)?;
    let mut cameras = init.lab_cameras.to_vec();
    cameras.extend(&init.runtime_cameras);
    let mut points = init.object.clone();
    points.extend(&init.gripper);
    let initial_setpoint =
        init.setpoint().ok_or(ProjectiveError::AtInfinity { what: "set-point (initial)", index: 0, camera: 2 })?;
    let adjustment = bundle_adjust(&cameras, &points, &obs, settings)?;
    let m = init.object.len();
    let mut setpoint = Vec::new();
    for (c, cam) in adjustment.cameras[2..].iter().enumerate() {
        let list: Option<Vec<_>> = adjustment.points[m..].iter().map(|b| cam.project(b)).collect();
        setpoint.push(list.ok_or(ProjectiveError::AtInfinity { what: "ML set-point", index: 0, camera: 2 + c })?);
    }
    Ok(MlSetpoint { setpoint, initial_setpoint, adjustment })
}

/// The start of [`refine_setpoint_same_rig`]: the lab rig's cameras, the
/// object's motion as a 4x4 `M` in the lab frame (e.g. `H^xy` between the
/// lab reconstruction and the runtime points triangulated with the same
/// cameras), object and gripper points.
#[derive(Debug, Clone, PartialEq)]
pub struct SameRigInit {
    /// The lab pair `(P_0, P_1)`, also the runtime rig.
    pub lab_cameras: [ProjectiveCamera; 2],
    /// The object's motion `M` (4x4, lab frame): runtime camera `c` is `P_c M`.
    pub motion: Matrix4<f64>,
    /// Object points `A_i` (homogeneous, lab frame).
    pub object: Vec<Vector4<f64>>,
    /// Gripper points `B_j` (homogeneous, lab frame).
    pub gripper: Vec<Vector4<f64>>,
}

impl SameRigInit {
    /// `b_cj = pi(P_c M B_j)` for both cameras of the rig.
    pub fn setpoint(&self) -> Option<Vec<Vec<Vector2<f64>>>> {
        self.lab_cameras.iter().map(|c| self.gripper.iter().map(|b| c.project(&(self.motion * b))).collect()).collect()
    }
}

/// The ML set-point when the runtime rig is the lab rig and the object
/// moved: runtime camera `c` is `P_c M` with one unknown 4x4 `M`
/// ([`bundle_adjust_with_motion`]: 2 x 11 + 15 camera-side unknowns, so
/// 5 object points suffice), then `b_cj = pi(P_c M B_j)`.
/// `runtime_object[k]` is runtime frame `k` (both images).
pub fn refine_setpoint_same_rig(
    init: &SameRigInit,
    lab_object: &[StereoPoints],
    lab_gripper: &[StereoPoints],
    runtime_object: &[StereoPoints],
    settings: &BundleSettings,
) -> Result<MlSetpoint, ProjectiveError> {
    let runtime = vec![
        runtime_object.iter().map(|f| f.left.clone()).collect::<Vec<_>>(),
        runtime_object.iter().map(|f| f.right.clone()).collect(),
    ];
    let obs = setpoint_observations(lab_object, lab_gripper, &runtime)?;
    let mut points = init.object.clone();
    points.extend(&init.gripper);
    let initial_setpoint =
        init.setpoint().ok_or(ProjectiveError::AtInfinity { what: "set-point (initial)", index: 0, camera: 2 })?;
    let motion = RigMotion { motion: init.motion, moved: vec![0, 1] };
    let adjustment = bundle_adjust_with_motion(&init.lab_cameras, Some(&motion), &points, &obs, settings)?;
    let m = adjustment.motion.expect("adjusted with a motion");
    let mut setpoint = Vec::new();
    for (c, cam) in adjustment.cameras.iter().enumerate() {
        let list: Option<Vec<_>> =
            adjustment.points[init.object.len()..].iter().map(|b| cam.project(&(m * b))).collect();
        setpoint.push(list.ok_or(ProjectiveError::AtInfinity { what: "ML set-point", index: 0, camera: 2 + c })?);
    }
    Ok(MlSetpoint { setpoint, initial_setpoint, adjustment })
}

/// Mean over frames, point by point (`frames` non-empty, equal lengths).
pub fn mean_frames(frames: &[Vec<Vector2<f64>>]) -> Result<Vec<Vector2<f64>>, ProjectiveError> {
    let first =
        frames.first().ok_or(ProjectiveError::TooFewPoints { what: "frame mean (frames)", needed: 1, got: 0 })?;
    let mut mean = vec![Vector2::zeros(); first.len()];
    for f in frames {
        if f.len() != first.len() {
            return Err(ProjectiveError::LengthMismatch { what: "frame mean", first: first.len(), second: f.len() });
        }
        for (acc, p) in mean.iter_mut().zip(f) {
            *acc += p;
        }
    }
    let k = frames.len() as f64;
    Ok(mean.into_iter().map(|p| p / k).collect())
}

/// Mean of stereo frames, image by image.
pub fn mean_stereo(frames: &[StereoPoints]) -> Result<StereoPoints, ProjectiveError> {
    let left: Vec<_> = frames.iter().map(|f| f.left.clone()).collect();
    let right: Vec<_> = frames.iter().map(|f| f.right.clone()).collect();
    Ok(StereoPoints { left: mean_frames(&left)?, right: mean_frames(&right)? })
}

/// The linear-pipeline start of the ML set-point, from frame means: the lab
/// reconstruction (F from object + gripper points); a runtime stereo rig
/// with >= 8 object points is reconstructed and mapped into the lab frame,
/// `P^y_c H^xy` (`H^xy` linear then refined, `init`); otherwise (one runtime
/// camera, or 6-7 object points) each runtime camera is resected from the
/// lab's object points (>= 6).
pub fn setpoint_init(
    lab_object: &[StereoPoints],
    lab_gripper: &[StereoPoints],
    runtime: RuntimeFrames<'_>,
    init: &TransferSettings,
) -> Result<SetpointInit, ProjectiveError> {
    let lo = mean_stereo(lab_object)?;
    let lg = mean_stereo(lab_gripper)?;
    let m = lo.left.len();
    if let RuntimeFrames::Stereo(frames) = runtime {
        if m >= 8 {
            let ro = mean_stereo(frames)?;
            let t = transfer_stereo(&lo, &lg, &ro, init)?;
            let runtime_cameras = t.runtime.cameras.iter().map(|c| ProjectiveCamera(c.0 * t.h_xy)).collect();
            return Ok(SetpointInit {
                lab_cameras: t.lab.cameras,
                runtime_cameras,
                object: t.lab.points,
                gripper: t.lab_gripper,
            });
        }
    }
    let all = StereoPoints {
        left: [lo.left.clone(), lg.left.clone()].concat(),
        right: [lo.right.clone(), lg.right.clone()].concat(),
    };
    let (mut rec, _) = reconstruct_two_view(&all, &init.reconstruction)?;
    let gripper = rec.points.split_off(m);
    let scaled: Vec<Vector4<f64>> =
        rec.points.iter().map(|p| rec.cameras[0].depth_scaled(p).unwrap_or_else(|| p.normalize())).collect();
    let images: Vec<Vec<Vector2<f64>>> = match runtime {
        RuntimeFrames::Stereo(frames) => {
            let ro = mean_stereo(frames)?;
            vec![ro.left, ro.right]
        }
        RuntimeFrames::OneCamera(frames) => vec![mean_frames(frames)?],
    };
    let runtime_cameras = images
        .iter()
        .map(|px| resect_camera(&scaled, px, init.resection_iterations).map(|r| r.camera))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SetpointInit { lab_cameras: rec.cameras, runtime_cameras, object: rec.points, gripper })
}

/// The ML set-point end to end: [`setpoint_init`] (linear pipeline on frame
/// means, `init` settings) then [`refine_setpoint`] on all frames.
pub fn ml_setpoint(
    lab_object: &[StereoPoints],
    lab_gripper: &[StereoPoints],
    runtime: RuntimeFrames<'_>,
    init: &TransferSettings,
    settings: &BundleSettings,
) -> Result<MlSetpoint, ProjectiveError> {
    let start = setpoint_init(lab_object, lab_gripper, runtime, init)?;
    let per_camera: Vec<Vec<Vec<Vector2<f64>>>> = match runtime {
        RuntimeFrames::Stereo(frames) => {
            vec![frames.iter().map(|f| f.left.clone()).collect(), frames.iter().map(|f| f.right.clone()).collect()]
        }
        RuntimeFrames::OneCamera(frames) => vec![frames.to_vec()],
    };
    refine_setpoint(&start, lab_object, lab_gripper, &per_camera, settings)
}

#[cfg(test)]
mod tests {
    use super::super::tests::{scene_with, Scene, SceneParams};
    use super::*;
    use crate::camera::PixelNoise;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// K noisy frames of a test scene: lab object, lab gripper, runtime rig
    /// object, single camera object.
    struct Frames {
        lab_object: Vec<StereoPoints>,
        lab_gripper: Vec<StereoPoints>,
        runtime: Vec<StereoPoints>,
        single: Vec<Vec<Vector2<f64>>>,
    }

    fn frames(s: &Scene, k: usize, sigma: f64, rng: &mut StdRng) -> Frames {
        let noise = PixelNoise::new(sigma).unwrap();
        let noisy = |px: &[Vector2<f64>], rng: &mut StdRng| -> Vec<Vector2<f64>> {
            px.iter()
                .map(|p| {
                    let mut q = *p;
                    noise.apply(rng, &mut q);
                    q
                })
                .collect()
        };
        let project = |cam: &crate::camera::Camera| -> Vec<Vector2<f64>> {
            s.object.iter().map(|p| cam.project_world(p).unwrap()).collect()
        };
        let (lab0, lab1) = (project(&s.lab.cams[0]), project(&s.lab.cams[1]));
        let (rt0, rt1) = (project(&s.runtime.cams[0]), project(&s.runtime.cams[1]));
        // The single camera's true object pixels: its noisy ones are all the
        // scene keeps, so frames add noise on top of those (sigma = 0 scenes).
        let single_true = s.single_object.clone();
        let mut f = Frames { lab_object: vec![], lab_gripper: vec![], runtime: vec![], single: vec![] };
        for _ in 0..k {
            f.lab_object.push(StereoPoints { left: noisy(&lab0, rng), right: noisy(&lab1, rng) });
            f.lab_gripper.push(StereoPoints {
                left: noisy(&s.lab.gripper_true.left, rng),
                right: noisy(&s.lab.gripper_true.right, rng),
            });
            f.runtime.push(StereoPoints { left: noisy(&rt0, rng), right: noisy(&rt1, rng) });
            f.single.push(noisy(&single_true, rng));
        }
        f
    }

    fn max_error(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max)
    }

    fn mean_error(a: &[Vec<Vector2<f64>>], b: &[&[Vector2<f64>]]) -> f64 {
        let e: Vec<f64> =
            a.iter().zip(b).flat_map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| (p - q).norm())).collect();
        e.iter().sum::<f64>() / e.len() as f64
    }

    fn per_camera(frames: &[StereoPoints]) -> Vec<Vec<Vec<Vector2<f64>>>> {
        vec![frames.iter().map(|f| f.left.clone()).collect(), frames.iter().map(|f| f.right.clone()).collect()]
    }

    /// The analytic Jacobians of `pi(P X)` in the tangent parameters agree
    /// with central differences of the retraction.
    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let mut rng = StdRng::seed_from_u64(200);
        for _ in 0..20 {
            let p: Matrix3x4<f64> = Matrix3x4::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let mut x: Vector4<f64> = Vector4::from_fn(|_, _| rng.random_range(-1.0..1.0));
            x[3] += 2.0 * x[3].signum();
            if (p * x).z.abs() < 0.3 {
                continue;
            }
            let (jc, jx) = residual_jacobians(&p, &x);
            let proj = |p: &Matrix3x4<f64>, x: &Vector4<f64>| ProjectiveCamera(*p).project(x).unwrap();
            let step = 1e-6;
            for q in 0..11 {
                let mut d = Vec11::zeros();
                d[q] = step;
                let (pp, _) = retract_pair(&p, &x, &d, &Vector3::zeros());
                d[q] = -step;
                let (pm, _) = retract_pair(&p, &x, &d, &Vector3::zeros());
                let fd = (proj(&pp, &x) - proj(&pm, &x)) / (2.0 * step);
                let err = (fd - jc.column(q)).norm();
                assert!(err < 1e-7 * (1.0 + fd.norm()), "camera column {q}: {err:.2e}");
            }
            for q in 0..3 {
                let mut d = Vector3::zeros();
                d[q] = step;
                let (_, xp) = retract_pair(&p, &x, &Vec11::zeros(), &d);
                d[q] = -step;
                let (_, xm) = retract_pair(&p, &x, &Vec11::zeros(), &d);
                let fd = (proj(&p, &xp) - proj(&p, &xm)) / (2.0 * step);
                let err = (fd - jx.column(q)).norm();
                assert!(err < 1e-7 * (1.0 + fd.norm()), "point column {q}: {err:.2e}");
            }
        }
    }

    #[test]
    fn motion_jacobian_matches_finite_differences() {
        let mut rng = StdRng::seed_from_u64(206);
        for _ in 0..20 {
            let p: Matrix3x4<f64> = Matrix3x4::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let m: Matrix4<f64> = Matrix4::from_fn(|_, _| rng.random_range(-0.5..0.5)) + Matrix4::identity();
            let x: Vector4<f64> = Vector4::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 1.0, 1.0);
            if (p * m.normalize() * x).z.abs() < 0.2 {
                continue;
            }
            let j = motion_jacobian(&p, &m, &x);
            let proj = |m: &Matrix4<f64>| ProjectiveCamera(p).project(&(m * x)).unwrap();
            for q in 0..15 {
                let mut d = SVector::<f64, 15>::zeros();
                d[q] = 1e-6;
                let plus = proj(&retract_motion(&m, &d));
                d[q] = -1e-6;
                let minus = proj(&retract_motion(&m, &d));
                let fd = (plus - minus) / 2e-6;
                let err = (fd - j.column(q)).norm();
                assert!(err < 1e-6 * (1.0 + fd.norm()), "motion column {q}: {err:.2e}");
            }
        }
    }

    /// Same rig at runtime, object moved: the runtime cameras are the lab
    /// cameras times one 4x4 M. Noise-free the tied BA is exact from a
    /// perturbed start, with 20 and with 5 object points.
    #[test]
    fn same_rig_bundle_is_exact_noise_free() {
        let mut rng = StdRng::seed_from_u64(207);
        for m in [20, 5] {
            let params = SceneParams { object_points: m, ..SceneParams::accuracy() };
            let s = scene_with(&mut rng, 0.0, &params);
            let f = frames(&s, 1, 0.0, &mut rng);
            // The "runtime rig" is the lab rig after a motion D of the object:
            // cameras P_c D; simulate with the lab's Euclidean cameras.
            let d = nalgebra::Isometry3::new(Vector3::new(0.03, -0.02, 0.0), Vector3::new(0.0, 0.0, 0.35));
            let moved: Vec<_> = s
                .lab
                .cams
                .iter()
                .map(|c| crate::camera::Camera { intrinsics: c.intrinsics, world_T_cam: d.inverse() * c.world_T_cam })
                .collect();
            let project = |cam: &crate::camera::Camera, pts: &[nalgebra::Point3<f64>]| -> Vec<Vector2<f64>> {
                pts.iter().map(|p| cam.project_world(p).unwrap()).collect()
            };
            let runtime =
                vec![StereoPoints { left: project(&moved[0], &s.object), right: project(&moved[1], &s.object) }];
            // Truth: the gripper pixels after the motion, from the lab's true
            // gripper pixels re-triangulated with the true cameras.
            let truth_cams = s.lab.cams.map(|c| ProjectiveCamera(c.projection_matrix()));
            let g = super::super::triangulate_all(&truth_cams, &s.lab.gripper_true, 0).unwrap();
            let dm = d.to_homogeneous();
            let truth: Vec<Vec<Vector2<f64>>> = moved
                .iter()
                .map(|c| g.iter().map(|b| ProjectiveCamera(c.projection_matrix()).project(b).unwrap()).collect())
                .collect();
            // Start: lab reconstruction, M from the true motion in that frame,
            // perturbed.
            let all = StereoPoints {
                left: [f.lab_object[0].left.clone(), f.lab_gripper[0].left.clone()].concat(),
                right: [f.lab_object[0].right.clone(), f.lab_gripper[0].right.clone()].concat(),
            };
            let (mut rec, _) =
                super::super::reconstruct_two_view(&all, &super::super::ReconstructionSettings::linear()).unwrap();
            let gripper = rec.points.split_off(m);
            // The lab frame is E^-1 of the Euclidean one for some 4x4 E with
            // P_c^true = P_c^rec E (up to scale); M = E^-1 D E.
            let e = {
                let src: Vec<Vector4<f64>> = rec.points.iter().chain(&gripper).copied().collect();
                let dst: Vec<Vector4<f64>> =
                    s.object.iter().map(|p| p.to_homogeneous()).chain(g.iter().copied()).collect();
                super::super::homography_3d_linear(&src, &dst).unwrap().h
            };
            let motion = e.try_inverse().unwrap() * dm * e;
            let motion = motion.map(|v| v * (1.0 + 1e-3 * rng.random_range(-1.0..1.0)));
            let init = SameRigInit { lab_cameras: rec.cameras, motion, object: rec.points.clone(), gripper };
            let ml =
                refine_setpoint_same_rig(&init, &f.lab_object, &f.lab_gripper, &runtime, &BundleSettings::default())
                    .unwrap();
            assert!(ml.adjustment.initial_cost > 1e-3, "perturbed start {}", ml.adjustment.initial_cost);
            assert!(ml.adjustment.final_cost < 1e-14, "m = {m}: final cost {:.2e}", ml.adjustment.final_cost);
            for (sp, t) in ml.setpoint.iter().zip(&truth) {
                let e = max_error(sp, t);
                assert!(e < 1e-6, "m = {m}: set-point error {e:.2e} px");
            }
        }
    }

    /// The tied (same-rig) ML set-point does not depend on the start's
    /// projective frame either: cameras P G^-1, motion G M G^-1, points G X.
    #[test]
    fn same_rig_setpoint_is_invariant_to_the_initial_frame() {
        let mut rng = StdRng::seed_from_u64(208);
        for trial in 0..5 {
            let s = scene_with(&mut rng, 0.0, &SceneParams::accuracy());
            let f = frames(&s, 1, 0.5, &mut rng);
            // Runtime = the lab rig after a 20 deg move of the object.
            let d = nalgebra::Isometry3::new(Vector3::new(0.02, 0.01, 0.0), Vector3::new(0.0, 0.0, -0.35));
            let noise = PixelNoise::new(0.5).unwrap();
            let runtime = vec![StereoPoints {
                left: s
                    .object
                    .iter()
                    .map(|p| {
                        let mut q = s.lab.cams[0].project_world(&(d * p)).unwrap();
                        noise.apply(&mut rng, &mut q);
                        q
                    })
                    .collect(),
                right: s
                    .object
                    .iter()
                    .map(|p| {
                        let mut q = s.lab.cams[1].project_world(&(d * p)).unwrap();
                        noise.apply(&mut rng, &mut q);
                        q
                    })
                    .collect(),
            }];
            let all = StereoPoints {
                left: [f.lab_object[0].left.clone(), f.lab_gripper[0].left.clone()].concat(),
                right: [f.lab_object[0].right.clone(), f.lab_gripper[0].right.clone()].concat(),
            };
            let (mut rec, _) =
                super::super::reconstruct_two_view(&all, &super::super::ReconstructionSettings::linear()).unwrap();
            let gripper = rec.points.split_off(s.object.len());
            let rt_points = super::super::triangulate_all(&rec.cameras, &runtime[0], 0).unwrap();
            let rt = super::super::Reconstruction { cameras: rec.cameras, points: rt_points };
            let (_, h) = super::super::transfer_points(&rec, &gripper, &rt, &runtime[0], 0).unwrap();
            let init = SameRigInit { lab_cameras: rec.cameras, motion: h, object: rec.points.clone(), gripper };
            let g = nalgebra::Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0)) + nalgebra::Matrix4::identity();
            let gi = g.try_inverse().unwrap();
            let moved = SameRigInit {
                lab_cameras: init.lab_cameras.map(|c| ProjectiveCamera(c.0 * gi)),
                motion: g * init.motion * gi * 3.0,
                object: init.object.iter().map(|x| g * x * rng.random_range(0.2..2.0)).collect(),
                gripper: init.gripper.iter().map(|x| g * x).collect(),
            };
            let settings = BundleSettings::default();
            let a = refine_setpoint_same_rig(&init, &f.lab_object, &f.lab_gripper, &runtime, &settings).unwrap();
            let b = refine_setpoint_same_rig(&moved, &f.lab_object, &f.lab_gripper, &runtime, &settings).unwrap();
            assert!(a.adjustment.final_cost < a.adjustment.initial_cost);
            for (sa, sb) in a.setpoint.iter().flatten().zip(b.setpoint.iter().flatten()) {
                let rel = (sa - sb).norm() / sa.norm();
                assert!(rel < 1e-7, "trial {trial}: relative change {rel:.2e}");
            }
        }
    }

    /// Noise-free: from a perturbed start the BA returns the exact set-point
    /// (< 1e-6 px), for a runtime stereo rig and for one runtime camera.
    #[test]
    fn noise_free_bundle_gives_the_exact_setpoint() {
        let mut rng = StdRng::seed_from_u64(201);
        for _ in 0..5 {
            let s = scene_with(&mut rng, 0.0, &SceneParams::accuracy());
            let f = frames(&s, 1, 0.0, &mut rng);
            for (runtime, truth) in [
                (
                    RuntimeFrames::Stereo(&f.runtime),
                    vec![&s.runtime.gripper_true.left[..], &s.runtime.gripper_true.right[..]],
                ),
                (RuntimeFrames::OneCamera(&f.single), vec![&s.single_gripper_true[..]]),
            ] {
                let mut init =
                    setpoint_init(&f.lab_object, &f.lab_gripper, runtime, &TransferSettings::linear()).unwrap();
                // Perturb everything by ~1e-3 relative.
                let jitter = |rng: &mut StdRng, v: f64| v * (1.0 + 1e-3 * rng.random_range(-1.0..1.0));
                for c in init.lab_cameras.iter_mut().chain(init.runtime_cameras.iter_mut()) {
                    c.0 = c.0.map(|v| jitter(&mut rng, v));
                }
                for x in init.object.iter_mut().chain(init.gripper.iter_mut()) {
                    *x = x.map(|v| jitter(&mut rng, v));
                }
                let rt: Vec<Vec<Vec<Vector2<f64>>>> = match runtime {
                    RuntimeFrames::Stereo(fr) => per_camera(fr),
                    RuntimeFrames::OneCamera(fr) => vec![fr.to_vec()],
                };
                let ml =
                    refine_setpoint(&init, &f.lab_object, &f.lab_gripper, &rt, &BundleSettings::default()).unwrap();
                assert!(ml.adjustment.initial_cost > 1e-2, "the start is perturbed: {}", ml.adjustment.initial_cost);
                assert!(ml.adjustment.final_cost < 1e-16, "final cost {:.2e}", ml.adjustment.final_cost);
                for (sp, t) in ml.setpoint.iter().zip(&truth) {
                    let e = max_error(sp, t);
                    assert!(e < 1e-6, "set-point error {e:.2e} px");
                }
            }
        }
    }

    /// Under noise the ML cost is at most the linear pipeline's cost on the
    /// same data (the BA starts from it), and the ML set-point is on average
    /// no worse than the linear one.
    #[test]
    fn bundle_lowers_the_linear_cost_under_noise() {
        let mut rng = StdRng::seed_from_u64(202);
        let (mut lin, mut ml_err, mut cost) = (0.0, 0.0, 0.0);
        for _ in 0..10 {
            let s = scene_with(&mut rng, 0.0, &SceneParams::accuracy());
            let f = frames(&s, 1, 0.5, &mut rng);
            let ml = ml_setpoint(
                &f.lab_object,
                &f.lab_gripper,
                RuntimeFrames::Stereo(&f.runtime),
                &TransferSettings::linear(),
                &BundleSettings::default(),
            )
            .unwrap();
            let a = &ml.adjustment;
            assert!(a.final_cost <= a.initial_cost, "{} > {}", a.final_cost, a.initial_cost);
            // The reported cost is the reprojection cost of the returned estimate.
            let obs = setpoint_observations(&f.lab_object, &f.lab_gripper, &per_camera(&f.runtime)).unwrap();
            let direct = reprojection_cost(&a.cameras, &a.points, &obs).unwrap();
            assert!((direct - a.final_cost).abs() < 1e-9 * direct, "{direct} vs {}", a.final_cost);
            eprintln!("cost {:.2} -> {:.2} px^2 ({} scalar residuals)", a.initial_cost, a.final_cost, 2 * obs.len());
            cost += a.final_cost;
            assert!(a.final_cost < 0.8 * a.initial_cost);
            assert_eq!(a.status, BundleStatus::Converged);
            let truth = [&s.runtime.gripper_true.left[..], &s.runtime.gripper_true.right[..]];
            lin += mean_error(&ml.initial_setpoint, &truth);
            ml_err += mean_error(&ml.setpoint, &truth);
        }
        eprintln!("mean set-point error: linear {:.3} px, ML {:.3} px", lin / 10.0, ml_err / 10.0);
        // At the ML minimum E / sigma^2 is about chi^2 with 184 - (26 x 3 +
        // 4 x 11 - 15) = 77 degrees of freedom: mean 77 x 0.25 px^2.
        let mean_cost = cost / 10.0;
        assert!((0.75..1.25).contains(&(mean_cost / (77.0 * 0.25))), "mean cost {mean_cost}");
        assert!(ml_err < lin);
    }

    /// The ML set-point does not depend on the projective frame of the
    /// start: mapping the initial reconstruction by a random 4x4 G
    /// (P G^-1, G X with random scales) changes it by < 1e-7 relative.
    #[test]
    fn ml_setpoint_is_invariant_to_the_initial_frame() {
        let mut rng = StdRng::seed_from_u64(203);
        for trial in 0..8 {
            let s = scene_with(&mut rng, 0.0, &SceneParams::accuracy());
            let f = frames(&s, 1, 0.5, &mut rng);
            let init = setpoint_init(
                &f.lab_object,
                &f.lab_gripper,
                RuntimeFrames::Stereo(&f.runtime),
                &TransferSettings::linear(),
            )
            .unwrap();
            let g = Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0)) + Matrix4::identity();
            let gi = g.try_inverse().unwrap();
            let moved = SetpointInit {
                lab_cameras: init.lab_cameras.map(|c| ProjectiveCamera(c.0 * gi * rng.random_range(0.5..2.0))),
                runtime_cameras: init.runtime_cameras.iter().map(|c| ProjectiveCamera(c.0 * gi)).collect(),
                object: init.object.iter().map(|x| g * x * rng.random_range(-3.0..3.0)).collect(),
                gripper: init.gripper.iter().map(|x| g * x * rng.random_range(0.1..3.0)).collect(),
            };
            let rt = per_camera(&f.runtime);
            let settings = BundleSettings::default();
            let a = refine_setpoint(&init, &f.lab_object, &f.lab_gripper, &rt, &settings).unwrap();
            let b = refine_setpoint(&moved, &f.lab_object, &f.lab_gripper, &rt, &settings).unwrap();
            for (sa, sb) in a.setpoint.iter().flatten().zip(b.setpoint.iter().flatten()) {
                let rel = (sa - sb).norm() / sa.norm();
                assert!(rel < 1e-7, "trial {trial}: relative change {rel:.2e}");
            }
            assert!((a.adjustment.final_cost - b.adjustment.final_cost).abs() < 1e-9 * a.adjustment.final_cost);
        }
    }

    /// Ten learning and ten runtime frames lower the ML set-point error
    /// against one frame (median over trials).
    #[test]
    fn more_frames_lower_the_error() {
        let mut rng = StdRng::seed_from_u64(204);
        let mut e1 = Vec::new();
        let mut e10 = Vec::new();
        for _ in 0..12 {
            let s = scene_with(&mut rng, 0.0, &SceneParams::accuracy());
            let truth = [&s.runtime.gripper_true.left[..], &s.runtime.gripper_true.right[..]];
            for (k, out) in [(1, &mut e1), (10, &mut e10)] {
                let f = frames(&s, k, 0.5, &mut rng);
                let ml = ml_setpoint(
                    &f.lab_object,
                    &f.lab_gripper,
                    RuntimeFrames::Stereo(&f.runtime),
                    &TransferSettings::homography_refined(),
                    &BundleSettings::default(),
                )
                .unwrap();
                out.push(mean_error(&ml.setpoint, &truth));
            }
        }
        e1.sort_by(f64::total_cmp);
        e10.sort_by(f64::total_cmp);
        let (m1, m10) = (e1[6], e10[6]);
        eprintln!("ML median set-point error: K = 1 {m1:.3} px, K = 10 {m10:.3} px");
        assert!(m10 < 0.6 * m1, "K = 10 {m10} vs K = 1 {m1}");
    }

    #[test]
    fn bundle_error_cases() {
        let mut rng = StdRng::seed_from_u64(205);
        let s = scene_with(&mut rng, 0.0, &SceneParams::accuracy());
        let f = frames(&s, 1, 0.0, &mut rng);
        let init = setpoint_init(
            &f.lab_object,
            &f.lab_gripper,
            RuntimeFrames::Stereo(&f.runtime),
            &TransferSettings::linear(),
        )
        .unwrap();
        let mut cams = init.lab_cameras.to_vec();
        cams.extend(&init.runtime_cameras);
        let mut pts = init.object.clone();
        pts.extend(&init.gripper);
        let obs = setpoint_observations(&f.lab_object, &f.lab_gripper, &per_camera(&f.runtime)).unwrap();
        let settings = BundleSettings::default();
        assert!(bundle_adjust(&cams, &pts, &obs, &settings).is_ok());
        // A gripper point seen by one camera only.
        let one_view: Vec<_> = obs.iter().copied().filter(|o| !(o.point == 20 && o.camera == 1)).collect();
        assert!(matches!(
            bundle_adjust(&cams, &pts, &one_view, &settings),
            Err(ProjectiveError::TooFewPoints { needed: 2, got: 1, .. })
        ));
        // A runtime camera seeing 5 points.
        let few: Vec<_> = obs.iter().copied().filter(|o| o.camera != 3 || o.point < 5).collect();
        assert!(matches!(
            bundle_adjust(&cams, &pts, &few, &settings),
            Err(ProjectiveError::TooFewPoints { needed: 6, got: 5, .. })
        ));
        let mut nan = obs.clone();
        nan[7].pixel.y = f64::NAN;
        assert!(matches!(
            bundle_adjust(&cams, &pts, &nan, &settings),
            Err(ProjectiveError::NonFinite { index: 7, .. })
        ));
        let mut bad = obs.clone();
        bad[0].camera = 9;
        assert!(matches!(bundle_adjust(&cams, &pts, &bad, &settings), Err(ProjectiveError::Degenerate { .. })));
        let mut inf = pts.clone();
        inf[3] = Vector4::new(f64::INFINITY, 0.0, 0.0, 1.0);
        assert!(matches!(
            bundle_adjust(&cams, &inf, &obs, &settings),
            Err(ProjectiveError::NonFinite { index: 3, .. })
        ));
        let short = vec![f.lab_object[0].left[..5].to_vec()];
        assert!(matches!(
            setpoint_observations(&f.lab_object, &f.lab_gripper, &[short]),
            Err(ProjectiveError::LengthMismatch { .. })
        ));
    }
}
