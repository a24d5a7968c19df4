//! Joint-rate resolution: the gripper screw becomes joint rates that respect
//! the arm's limits.
//!
//! With `J` the tip's geometric Jacobian (6 x n, base frame, reference point
//! the tip origin, linear rows first) and `V` the desired tip twist:
//!
//! ```text
//! least squares (default):
//!     min_qd  ||J qd - V||^2 + lambda ||qd||^2
//!     s.t.    lo <= qd <= hi                                      (n variables)
//!
//! direction-preserving (as Drake's DifferentialInverseKinematics):
//!     min_{qd, a}  -a + lambda ||qd||^2
//!     s.t.    J qd = a V,   lo <= qd <= hi,   0 <= a <= 1         (n + 1 variables)
//!
//! both optionally with extra rows  A_r qd <= b_r  (velocity dampers: a
//! link's closest point may approach an obstacle no faster than
//! xi (d - d_s) / (d_i - d_s), see crate::collision::velocity_dampers)
//!
//! bounds:  lo_i = max(-qd_max_i, min(0, (q_lo_i + m - q_i) / dt))
//!          hi_i = min( qd_max_i, max(0, (q_hi_i - m - q_i) / dt))
//! ```
//!
//! The position bounds look one step ahead: `q + qd dt` stays inside the limits
//! shrunk by the margin `m`; a joint already inside the margin may stay or move
//! back, never further. Zero is always feasible.
//!
//! The damping `lambda` keeps near-singular configurations from amplifying
//! joint rates. When the damped least-squares solution of the unconstrained
//! problem already satisfies every bound it *is* the QP optimum, and it is
//! returned from a Cholesky solve without calling the solver. A least-squares
//! problem with only its box (no extra rows) goes to an exact primal
//! active-set method (`Resolver::solve_box`): with `H = J^T J + lambda I`
//! and `g = J^T V`, from the feasible `qd = 0`,
//!
//! ```text
//! repeat:  solve H_FF x_F = g_F - H_FW x_W   (W: joints held at a bound, F: free)
//!          step towards x, stopping at the first bound it meets (W gains it)
//!          at x: if every held joint's gradient H x - g pushes outwards
//!          (>= 0 at a lower bound, <= 0 at an upper one): optimal; else
//!          free the joint that pulls inwards most
//! ```
//!
//! which ends in at most a few passes per joint (n <= 10 or so). Every other
//! problem (extra rows, the direction-preserving mode) goes to clarabel, whose
//! workspace is built once per mode and updated in place on later cycles.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Cholesky, DMatrix, DVector, Vector6};

/// Errors of the joint-rate resolution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResolveError {
    /// An argument (Jacobian, joint vectors, `qd`, constraint rows) whose size
    /// does not fit the resolver's `n` joints.
    #[error("size mismatch: {what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// The argument.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The size expected.
        expected: usize,
    },
    /// A NaN or infinity in the inputs, or normal equations that are not
    /// positive definite (Cholesky failed).
    #[error("non-finite value in {what}")]
    NotFinite {
        /// The input or stage at fault.
        what: &'static str,
    },
    /// A setting out of range: damping not `> 0`, margin not `>= 0`, or
    /// `dt` not `> 0`.
    #[error("invalid setting {name} = {value}: {why}")]
    InvalidSetting {
        /// The setting's name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        why: &'static str,
    },
    /// The QP solver reports the constraints (primal) infeasible.
    #[error("the joint-rate QP is infeasible ({status})")]
    Infeasible {
        /// The solver's status.
        status: &'static str,
    },
    /// The QP solver failed to set up, update or converge, or the box
    /// active-set method did not settle.
    #[error("the joint-rate QP solver failed ({status})")]
    SolverFailed {
        /// The solver's status or the failing stage.
        status: &'static str,
    },
}

/// How the screw is resolved when a bound binds (script names
/// `"least_squares"`, `"direction"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ResolveMode {
    /// Closest twist in least squares (the direction may bend).
    #[serde(rename = "least_squares")]
    LeastSquares,
    /// The whole screw scaled down so the trajectory keeps its direction.
    #[serde(rename = "direction")]
    PreserveDirection,
}

/// Settings, with documented defaults.
#[derive(Debug, Clone, Copy)]
pub struct ResolveSettings {
    /// `lambda`, damping of the joint rates (default 1e-4).
    pub damping: f64,
    /// `m`, the margin kept inside the position limits (rad or m; default 0.01).
    pub margin: f64,
    /// Default [`ResolveMode::LeastSquares`].
    pub mode: ResolveMode,
}

impl Default for ResolveSettings {
    fn default() -> Self {
        ResolveSettings { damping: 1e-4, margin: 0.01, mode: ResolveMode::LeastSquares }
    }
}

impl ResolveSettings {
    /// Checks `damping > 0` and `margin >= 0`, both finite.
    pub fn validate(&self) -> Result<(), ResolveError> {
        if !(self.damping.is_finite() && self.damping > 0.0) {
            return Err(ResolveError::InvalidSetting { name: "damping", value: self.damping, why: "must be > 0" });
        }
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return Err(ResolveError::InvalidSetting { name: "margin", value: self.margin, why: "must be >= 0" });
        }
        Ok(())
    }
}

/// How a cycle was resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResolveStatus {
    /// No bound binds: the damped least-squares solution, no QP.
    Unconstrained,
    /// A bound binds: solved by the QP.
    Constrained {
        /// Passes of the box active-set method, or the QP solver's iterations.
        iterations: u32,
    },
    /// Direction-preserving QP: the screw was scaled by `alpha` in `[0, 1]`.
    Scaled {
        /// The scale `a` applied to the screw.
        alpha: f64,
        /// The QP solver's iterations (0 when no QP ran).
        iterations: u32,
    },
}

/// Extra linear constraints `a qd <= b` for the QP (velocity dampers, say):
/// the first `active` rows of `a` (`capacity x n`) and `b` count, the rest
/// are ignored. The capacity is fixed so the QP's structure is too.
#[derive(Debug, Clone)]
pub struct LinearRows {
    /// The row matrix, `capacity x n`.
    pub a: DMatrix<f64>,
    /// The right-hand sides, `capacity` entries.
    pub b: DVector<f64>,
    /// How many leading rows are in force.
    pub active: usize,
}

impl LinearRows {
    /// Room for `capacity` rows over `n` joints, none active.
    pub fn new(capacity: usize, n: usize) -> Self {
        LinearRows { a: DMatrix::zeros(capacity, n), b: DVector::zeros(capacity), active: 0 }
    }

    /// The number of rows there is room for.
    pub fn capacity(&self) -> usize {
        self.a.nrows()
    }

    fn entry(&self, r: usize, c: usize) -> f64 {
        if r < self.active {
            self.a[(r, c)]
        } else {
            0.0
        }
    }

    fn bound(&self, r: usize) -> f64 {
        if r < self.active {
            self.b[r]
        } else {
            1.0 // 0 qd <= 1: always satisfied
        }
    }

    fn satisfied(&self, x: &DVector<f64>) -> bool {
        (0..self.active).all(|r| self.a.row(r).transpose().dot(x) <= self.b[r] + 1e-12)
    }
}

/// The per-arm workspace: buffers and the QP solvers, reused every cycle.
pub struct Resolver {
    n: usize,
    settings: ResolveSettings,
    normal: DMatrix<f64>,
    rhs: DVector<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    least_squares: Option<DefaultSolver<f64>>,
    direction: Option<DefaultSolver<f64>>,
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    a_values: Vec<f64>,
    b_values: Vec<f64>,
    /// Extra-row capacity the solvers were built with.
    built_rows: usize,
    no_rows: LinearRows,
    /// The box active-set method's workspace: `H`, `g`, the iterate, the
    /// subproblem's solution, and each joint's state (-1 at its lower bound,
    /// 1 at its upper one, 0 free).
    h: DMatrix<f64>,
    g: DVector<f64>,
    x: DVector<f64>,
    sub: DVector<f64>,
    held: Vec<i8>,
}

impl std::fmt::Debug for Resolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Resolver").field("n", &self.n).field("settings", &self.settings).finish()
    }
}

impl Clone for Resolver {
    /// A clone starts with fresh solver workspaces.
    fn clone(&self) -> Self {
        Resolver::new(self.n, self.settings).expect("settings were validated")
    }
}

fn solver_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(100)
        .build()
        .expect("valid clarabel settings")
}

/// A dense CSC pattern: every entry of an `m x n` block is structurally present
/// (so in-place updates keep the pattern, zeros included). `upper` keeps only
/// the upper triangle (clarabel's `P`).
fn dense_csc(m: usize, n: usize, upper: bool, value: impl Fn(usize, usize) -> f64) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
    for c in 0..n {
        let rows = if upper { c + 1 } else { m };
        for r in 0..rows {
            rowval.push(r);
            nzval.push(value(r, c));
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

fn status_name(s: SolverStatus) -> &'static str {
    match s {
        SolverStatus::Unsolved => "unsolved",
        SolverStatus::Solved => "solved",
        SolverStatus::PrimalInfeasible => "primal infeasible",
        SolverStatus::DualInfeasible => "dual infeasible",
        SolverStatus::AlmostSolved => "almost solved",
        SolverStatus::AlmostPrimalInfeasible => "almost primal infeasible",
        SolverStatus::AlmostDualInfeasible => "almost dual infeasible",
        SolverStatus::MaxIterations => "iteration limit",
        SolverStatus::MaxTime => "time limit",
        SolverStatus::NumericalError => "numerical error",
        SolverStatus::InsufficientProgress => "insufficient progress",
        SolverStatus::CallbackTerminated => "terminated",
    }
}

/// An unbounded side of the box (a continuous joint, a URDF without a
/// velocity limit) as a bound no rate reaches: the interior-point solver
/// takes no infinities.
fn finite_bound(b: f64) -> f64 {
    b.min(UNBOUNDED)
}

/// A joint rate no arm reaches (rad/s or m/s).
const UNBOUNDED: f64 = 1e6;

/// Runs clarabel and copies the first `qd.len()` unknowns into `qd`,
/// clamped onto the box (interior-point solutions sit a hair inside it).
fn solve_into(s: &mut DefaultSolver<f64>, lo: &[f64], hi: &[f64], qd: &mut [f64]) -> Result<u32, ResolveError> {
    s.solve();
    match s.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            for i in 0..qd.len() {
                qd[i] = s.solution.x[i].clamp(lo[i], hi[i]);
            }
            Ok(s.solution.iterations)
        }
        status @ (SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible) => {
            Err(ResolveError::Infeasible { status: status_name(status) })
        }
        other => Err(ResolveError::SolverFailed { status: status_name(other) }),
    }
}

impl Resolver {
    /// A workspace for an `n`-joint arm.
    pub fn new(n: usize, settings: ResolveSettings) -> Result<Self, ResolveError> {
        settings.validate()?;
        Ok(Resolver {
            n,
            settings,
            normal: DMatrix::zeros(n, n),
            rhs: DVector::zeros(n),
            lo: vec![0.0; n],
            hi: vec![0.0; n],
            least_squares: None,
            direction: None,
            p_values: Vec::with_capacity(n * (n + 1) / 2 + 1),
            q_values: Vec::with_capacity(n + 1),
            a_values: Vec::with_capacity((6 + 2) * (n + 1)),
            b_values: Vec::with_capacity(2 * n + 8),
            built_rows: 0,
            no_rows: LinearRows::new(0, n),
            h: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
            x: DVector::zeros(n),
            sub: DVector::zeros(n),
            held: vec![0; n],
        })
    }

    /// The settings the workspace was built with.
    pub fn settings(&self) -> &ResolveSettings {
        &self.settings
    }

    /// The bounds `lo <= qd <= hi` of the module docs, for state `q`.
    pub fn bounds(&self) -> (&[f64], &[f64]) {
        (&self.lo, &self.hi)
    }

    /// Resolves the tip twist `V` (base frame, tip origin, `[v; w]`) into
    /// joint rates `qd` for an arm at `q` with limits `q_lo, q_hi, qd_max`
    /// over a cycle of `dt` seconds.
    ///
    /// # Example
    ///
    /// Six joints that each drive one component of the twist (`J = I`):
    /// free of its bounds the answer is the damped least squares
    /// `qd = V / (1 + lambda)`; with joint 0's rate capped at 0.05 the QP
    /// holds it at its bound (least squares: the other joints are
    /// unchanged, `J` being diagonal).
    ///
    /// ```
    /// use nalgebra::{DMatrix, Vector6};
    /// use vgrasp_core::resolve::{ResolveSettings, ResolveStatus, Resolver};
    /// let mut r = Resolver::new(6, ResolveSettings::default()).unwrap();
    /// let (j, twist) = (DMatrix::<f64>::identity(6, 6), Vector6::new(0.1, -0.02, 0.0, 0.0, 0.0, 0.2));
    /// let (q, lo, hi) = ([0.0; 6], [-3.0; 6], [3.0; 6]);
    /// let mut qd = [0.0; 6];
    /// let free = r.solve(&j, &twist, &q, &lo, &hi, &[1.0; 6], 0.1, &mut qd).unwrap();
    /// assert_eq!(free, ResolveStatus::Unconstrained);
    /// assert!((qd[0] - 0.1 / (1.0 + 1e-4)).abs() < 1e-12 && (qd[5] - 0.2 / (1.0 + 1e-4)).abs() < 1e-12);
    /// let capped = [0.05, 1.0, 1.0, 1.0, 1.0, 1.0];
    /// let bound = r.solve(&j, &twist, &q, &lo, &hi, &capped, 0.1, &mut qd).unwrap();
    /// assert!(matches!(bound, ResolveStatus::Constrained { .. }));
    /// assert!((qd[0] - 0.05).abs() < 1e-9 && (qd[5] - 0.2 / (1.0 + 1e-4)).abs() < 1e-6, "{qd:?}");
    /// ```
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        jacobian: &DMatrix<f64>,
        twist: &Vector6<f64>,
        q: &[f64],
        q_lo: &[f64],
        q_hi: &[f64],
        qd_max: &[f64],
        dt: f64,
        qd: &mut [f64],
    ) -> Result<ResolveStatus, ResolveError> {
        let rows = std::mem::replace(&mut self.no_rows, LinearRows::new(0, 0));
        let out = self.solve_with_rows(jacobian, twist, q, q_lo, q_hi, qd_max, dt, &rows, qd);
        self.no_rows = rows;
        out
    }

    /// As [`Resolver::solve`], with extra constraints `rows.a qd <= rows.b`
    /// (the QP then also runs when the unconstrained solution breaks one).
    #[allow(clippy::too_many_arguments)]
    pub fn solve_with_rows(
        &mut self,
        jacobian: &DMatrix<f64>,
        twist: &Vector6<f64>,
        q: &[f64],
        q_lo: &[f64],
        q_hi: &[f64],
        qd_max: &[f64],
        dt: f64,
        rows: &LinearRows,
        qd: &mut [f64],
    ) -> Result<ResolveStatus, ResolveError> {
        let n = self.n;
        if rows.a.ncols() != n && rows.capacity() > 0 {
            return Err(ResolveError::SizeMismatch {
                what: "constraint row columns",
                got: rows.a.ncols(),
                expected: n,
            });
        }
        if rows.active > rows.capacity() || rows.b.len() != rows.capacity() {
            return Err(ResolveError::SizeMismatch {
                what: "active constraint rows",
                got: rows.active,
                expected: rows.capacity(),
            });
        }
        if !(rows.a.iter().all(|x| x.is_finite()) && rows.b.iter().all(|x| x.is_finite())) {
            return Err(ResolveError::NotFinite { what: "constraint rows" });
        }
        if rows.capacity() != self.built_rows {
            // A new structure: build the solvers again.
            self.least_squares = None;
            self.direction = None;
            self.built_rows = rows.capacity();
        }
        if jacobian.nrows() != 6 || jacobian.ncols() != n {
            return Err(ResolveError::SizeMismatch { what: "jacobian columns", got: jacobian.ncols(), expected: n });
        }
        for (what, v) in [("q", q), ("lower limits", q_lo), ("upper limits", q_hi), ("velocity limits", qd_max)] {
            if v.len() != n {
                return Err(ResolveError::SizeMismatch { what, got: v.len(), expected: n });
            }
        }
        if qd.len() != n {
            return Err(ResolveError::SizeMismatch { what: "qd", got: qd.len(), expected: n });
        }
        if !(jacobian.iter().all(|x| x.is_finite()) && twist.iter().all(|x| x.is_finite())) {
            return Err(ResolveError::NotFinite { what: "jacobian or twist" });
        }
        if !q.iter().all(|x| x.is_finite()) {
            return Err(ResolveError::NotFinite { what: "q" });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ResolveError::InvalidSetting { name: "dt", value: dt, why: "must be > 0" });
        }
        let m = self.settings.margin;
        for i in 0..n {
            let v = qd_max[i];
            self.lo[i] = (-v).max(((q_lo[i] + m - q[i]) / dt).min(0.0));
            self.hi[i] = v.min(((q_hi[i] - m - q[i]) / dt).max(0.0));
        }

        // Damped least squares: (J^T J + lambda I) qd = J^T V, in place.
        self.normal.gemm_tr(1.0, jacobian, jacobian, 0.0);
        for i in 0..n {
            self.normal[(i, i)] += self.settings.damping;
        }
        self.h.copy_from(&self.normal);
        jacobian.tr_mul_to(twist, &mut self.rhs);
        self.g.copy_from(&self.rhs);
        let normal = std::mem::take(&mut self.normal);
        let Some(chol) = Cholesky::new(normal) else {
            return Err(ResolveError::NotFinite { what: "normal equations" });
        };
        let mut x = std::mem::take(&mut self.rhs);
        chol.solve_mut(&mut x);
        self.normal = chol.unpack();
        if self.settings.mode == ResolveMode::PreserveDirection && self.min_norm(jacobian, twist, &mut x) {
            // The direction mode's own optimum with nothing binding: the
            // whole screw (a = 1) by the least-norm rates, not the damped
            // least-squares ones.
            let inside = (0..n).all(|i| x[i] >= self.lo[i] && x[i] <= self.hi[i]) && rows.satisfied(&x);
            if inside {
                qd.copy_from_slice(x.as_slice());
                self.rhs = x;
                return Ok(ResolveStatus::Scaled { alpha: 1.0, iterations: 0 });
            }
        } else {
            let inside = (0..n).all(|i| x[i] >= self.lo[i] && x[i] <= self.hi[i]) && rows.satisfied(&x);
            if inside && self.settings.mode == ResolveMode::LeastSquares {
                qd.copy_from_slice(x.as_slice());
                self.rhs = x;
                return Ok(ResolveStatus::Unconstrained);
            }
        }
        self.rhs = x;
        match self.settings.mode {
            ResolveMode::LeastSquares if rows.active == 0 => self.solve_box(qd),
            ResolveMode::LeastSquares => self.solve_least_squares(jacobian, twist, rows, qd),
            ResolveMode::PreserveDirection => self.solve_direction(jacobian, twist, rows, qd),
        }
    }

    /// The direction mode's unconstrained optimum into `x`: with `J` of full
    /// row rank, `qd = J^T (J J^T)^{-1} V` (the least-norm rates that give
    /// the whole screw), optimal for `-a + lambda ||qd||^2` at `a = 1` when
    /// `2 lambda ||qd||^2 <= 1`. False (x untouched) otherwise: the QP decides.
    fn min_norm(&self, jacobian: &DMatrix<f64>, twist: &Vector6<f64>, x: &mut DVector<f64>) -> bool {
        let n = self.n;
        if n < 6 {
            return false;
        }
        let mut jjt = nalgebra::Matrix6::<f64>::zeros();
        for r in 0..6 {
            for c in 0..6 {
                jjt[(r, c)] = (0..n).map(|k| jacobian[(r, k)] * jacobian[(c, k)]).sum();
            }
        }
        let Some(chol) = Cholesky::new(jjt) else { return false };
        let y = chol.solve(twist);
        let norm2: f64 = (0..n).map(|k| (0..6).map(|r| jacobian[(r, k)] * y[r]).sum::<f64>().powi(2)).sum();
        if !(norm2.is_finite() && 2.0 * self.settings.damping * norm2 <= 1.0) {
            return false;
        }
        for k in 0..n {
            x[k] = (0..6).map(|r| jacobian[(r, k)] * y[r]).sum();
        }
        true
    }

    /// `min ||J qd - V||^2 + lambda ||qd||^2` over the box `lo <= qd <= hi`
    /// by the primal active-set method of the module docs, from `H` and `g`
    /// left by [`Resolver::solve_with_rows`]. Exact (to rounding), no
    /// allocation; the status counts its passes.
    fn solve_box(&mut self, qd: &mut [f64]) -> Result<ResolveStatus, ResolveError> {
        let n = self.n;
        // Zero is feasible (the bounds contain it): start there, nothing held.
        self.x.fill(0.0);
        self.held.iter_mut().for_each(|h| *h = 0);
        let tol = 1e-12 * (1.0 + self.g.amax());
        let max_passes = 8 * n + 8;
        for pass in 1..=max_passes as u32 {
            self.solve_free_subproblem()?;
            // Step from x towards the subproblem's solution, up to the first
            // bound a free joint meets.
            let (mut alpha, mut blocking) = (1.0f64, None);
            for i in (0..n).filter(|&i| self.held[i] == 0) {
                let d = self.sub[i] - self.x[i];
                let (limit, side) = if d > 0.0 { (self.hi[i], 1) } else { (self.lo[i], -1) };
                if d.abs() > 0.0 {
                    let t = ((limit - self.x[i]) / d).max(0.0);
                    if t < alpha {
                        alpha = t;
                        blocking = Some((i, side));
                    }
                }
            }
            for i in (0..n).filter(|&i| self.held[i] == 0) {
                self.x[i] += alpha * (self.sub[i] - self.x[i]);
            }
            if let Some((i, side)) = blocking {
                self.held[i] = side;
                self.x[i] = if side > 0 { self.hi[i] } else { self.lo[i] };
                continue;
            }
            // At the subproblem's optimum: check the held joints' multipliers,
            // grad_i = (H x - g)_i (>= 0 at a lower bound, <= 0 at an upper).
            let mut worst = (tol, None);
            for i in (0..n).filter(|&i| self.held[i] != 0) {
                let grad = self.h.column(i).dot(&self.x) - self.g[i]; // H is symmetric
                let pull = -f64::from(self.held[i]) * -grad; // > 0: wants to move inwards
                if pull > worst.0 {
                    worst = (pull, Some(i));
                }
            }
            match worst.1 {
                Some(i) => self.held[i] = 0,
                None => {
                    for i in 0..n {
                        qd[i] = self.x[i].clamp(self.lo[i], self.hi[i]);
                    }
                    return Ok(ResolveStatus::Constrained { iterations: pass });
                }
            }
        }
        Err(ResolveError::SolverFailed { status: "active set did not settle" })
    }

    /// `sub_F = H_FF^{-1} (g_F - H_FW x_W)`, `sub_W = x_W`, as one n x n SPD
    /// solve (held joints' rows and columns replaced by the identity) in the
    /// reused `normal` buffer.
    fn solve_free_subproblem(&mut self) -> Result<(), ResolveError> {
        let n = self.n;
        let mut m = std::mem::take(&mut self.normal);
        for r in 0..n {
            let free_r = self.held[r] == 0;
            self.sub[r] = if free_r { self.g[r] } else { self.x[r] };
            for c in 0..n {
                let free_c = self.held[c] == 0;
                m[(r, c)] = match (free_r, free_c) {
                    (true, true) => self.h[(r, c)],
                    (false, false) if r == c => 1.0,
                    _ => 0.0,
                };
                if free_r && !free_c {
                    self.sub[r] -= self.h[(r, c)] * self.x[c];
                }
            }
        }
        let Some(chol) = Cholesky::new(m) else {
            return Err(ResolveError::NotFinite { what: "active-set subproblem" });
        };
        chol.solve_mut(&mut self.sub);
        self.normal = chol.unpack();
        Ok(())
    }

    fn solve_least_squares(
        &mut self,
        jacobian: &DMatrix<f64>,
        twist: &Vector6<f64>,
        rows: &LinearRows,
        qd: &mut [f64],
    ) -> Result<ResolveStatus, ResolveError> {
        let n = self.n;
        let k = rows.capacity();
        // P = 2 (J^T J + lambda I) (upper triangle, column-major), q = -2 J^T V.
        let jtj = |r: usize, c: usize| {
            jacobian.column(r).dot(&jacobian.column(c)) + if r == c { self.settings.damping } else { 0.0 }
        };
        self.p_values.clear();
        for c in 0..n {
            for r in 0..=c {
                self.p_values.push(2.0 * jtj(r, c));
            }
        }
        self.q_values.clear();
        self.q_values.extend((0..n).map(|i| -2.0 * jacobian.column(i).dot(twist)));
        self.b_values.clear();
        self.b_values.extend(self.hi.iter().map(|h| finite_bound(*h)));
        self.b_values.extend(self.lo.iter().map(|l| finite_bound(-l)));
        self.b_values.extend((0..k).map(|r| rows.bound(r)));
        // A = [I; -I; rows] ((2n + k) x n).
        let a_entry = |r: usize, c: usize| {
            if r == c {
                1.0
            } else if r == c + n {
                -1.0
            } else if r >= 2 * n {
                rows.entry(r - 2 * n, c)
            } else {
                0.0
            }
        };
        self.a_values.clear();
        for c in 0..n {
            for r in 0..2 * n + k {
                self.a_values.push(a_entry(r, c));
            }
        }
        if let Some(s) = self.least_squares.as_mut() {
            s.update_P(&self.p_values).map_err(|_| ResolveError::SolverFailed { status: "update" })?;
            s.update_q(&self.q_values).map_err(|_| ResolveError::SolverFailed { status: "update" })?;
            if k > 0 {
                s.update_A(&self.a_values).map_err(|_| ResolveError::SolverFailed { status: "update" })?;
            }
            s.update_b(&self.b_values).map_err(|_| ResolveError::SolverFailed { status: "update" })?;
        } else {
            let p = dense_csc(n, n, true, |r, c| 2.0 * jtj(r, c));
            let a = dense_csc(2 * n + k, n, false, a_entry);
            let cones = [SupportedConeT::NonnegativeConeT(2 * n + k)];
            let solver = DefaultSolver::new(&p, &self.q_values, &a, &self.b_values, &cones, solver_settings())
                .map_err(|_| ResolveError::SolverFailed { status: "setup" })?;
            self.least_squares = Some(solver);
        }
        let s = self.least_squares.as_mut().expect("built above");
        let iterations = solve_into(s, &self.lo, &self.hi, qd)?;
        Ok(ResolveStatus::Constrained { iterations })
    }

    fn solve_direction(
        &mut self,
        jacobian: &DMatrix<f64>,
        twist: &Vector6<f64>,
        rows: &LinearRows,
        qd: &mut [f64],
    ) -> Result<ResolveStatus, ResolveError> {
        let n = self.n;
        let k = rows.capacity();
        let lambda = self.settings.damping;
        // x = [qd; a]. Rows: J qd - a V = 0 (6, zero cone), then
        // qd <= hi, -qd <= -lo, a <= 1, -a <= 0, rows qd <= b
        // (2n + 2 + k, non-negative cone).
        let a_entry = |r: usize, c: usize| -> f64 {
            if r < 6 {
                return if c < n { jacobian[(r, c)] } else { -twist[r] };
            }
            if r >= 6 + 2 * n + 2 {
                return if c < n { rows.entry(r - 6 - 2 * n - 2, c) } else { 0.0 };
            }
            let k = r - 6;
            if c < n {
                if k == c {
                    1.0
                } else if k == c + n {
                    -1.0
                } else {
                    0.0
                }
            } else if k == 2 * n {
                1.0
            } else if k == 2 * n + 1 {
                -1.0
            } else {
                0.0
            }
        };
        let total = 6 + 2 * n + 2 + k;
        self.a_values.clear();
        for c in 0..=n {
            for r in 0..total {
                self.a_values.push(a_entry(r, c));
            }
        }
        self.b_values.clear();
        self.b_values.extend_from_slice(&[0.0; 6]);
        self.b_values.extend(self.hi.iter().map(|h| finite_bound(*h)));
        self.b_values.extend(self.lo.iter().map(|l| finite_bound(-l)));
        self.b_values.extend_from_slice(&[1.0, 0.0]);
        self.b_values.extend((0..k).map(|r| rows.bound(r)));
        if let Some(s) = self.direction.as_mut() {
            s.update_A(&self.a_values).map_err(|_| ResolveError::SolverFailed { status: "update" })?;
            s.update_b(&self.b_values).map_err(|_| ResolveError::SolverFailed { status: "update" })?;
        } else {
            // P = 2 lambda I on qd (a tiny weight on a keeps P's pattern square).
            let p = dense_csc(n + 1, n + 1, true, |r, c| if r == c { 2.0 * lambda } else { 0.0 });
            let mut q = vec![0.0; n + 1];
            q[n] = -1.0;
            let a = dense_csc(total, n + 1, false, a_entry);
            let cones = [SupportedConeT::ZeroConeT(6), SupportedConeT::NonnegativeConeT(2 * n + 2 + k)];
            let solver = DefaultSolver::new(&p, &q, &a, &self.b_values, &cones, solver_settings())
                .map_err(|_| ResolveError::SolverFailed { status: "setup" })?;
            self.direction = Some(solver);
        }
        let s = self.direction.as_mut().expect("built above");
        let iterations = solve_into(s, &self.lo, &self.hi, qd)?;
        Ok(ResolveStatus::Scaled { alpha: s.solution.x[n].clamp(0.0, 1.0), iterations })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::RobotModel;
    use proptest::prelude::*;
    use std::path::Path;

    fn panda() -> RobotModel {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots");
        RobotModel::from_urdf_file(dir.join("panda.urdf"), "panda_hand_tcp").unwrap()
    }

    const HOME: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

    fn solve(
        r: &mut Resolver,
        arm: &RobotModel,
        q: &[f64],
        twist: &Vector6<f64>,
        dt: f64,
    ) -> (Vec<f64>, ResolveStatus) {
        let j = arm.jacobian(q).unwrap();
        let mut qd = vec![0.0; arm.dof()];
        let st =
            r.solve(&j, twist, q, arm.lower_limits(), arm.upper_limits(), arm.velocity_limits(), dt, &mut qd).unwrap();
        (qd, st)
    }

    /// With no bound active, the result is the damped least-squares solution
    /// (checked against a dense QR of the stacked system [J; sqrt(lambda) I]).
    #[test]
    fn equals_least_squares_when_no_bound_binds() {
        let arm = panda();
        let mut r = Resolver::new(7, ResolveSettings::default()).unwrap();
        let twist = Vector6::new(0.02, -0.01, 0.03, 0.05, -0.02, 0.04);
        let (qd, st) = solve(&mut r, &arm, &HOME, &twist, 0.1);
        assert_eq!(st, ResolveStatus::Unconstrained);
        let j = arm.jacobian(&HOME).unwrap();
        let mut stacked = DMatrix::zeros(13, 7);
        stacked.view_mut((0, 0), (6, 7)).copy_from(&j);
        for i in 0..7 {
            stacked[(6 + i, i)] = 1e-4f64.sqrt();
        }
        let mut rhs = DVector::zeros(13);
        rhs.rows_mut(0, 6).copy_from(&twist);
        let qr = stacked.qr();
        let reference = qr.r().solve_upper_triangular(&(qr.q().transpose() * rhs)).unwrap();
        for i in 0..7 {
            assert!((qd[i] - reference[i]).abs() < 1e-9, "{i}: {} vs {}", qd[i], reference[i]);
        }
        // And it achieves the twist (7 joints, full rank: up to the damping).
        let achieved = &j * DVector::from_column_slice(&qd);
        assert!((achieved - DVector::from_column_slice(twist.as_slice())).norm() < 1e-3 * twist.norm());
    }

    /// When a velocity bound binds, the QP solution satisfies the optimality
    /// (KKT) conditions of the box-constrained problem: the gradient pushes
    /// outward at active bounds and vanishes on free joints.
    #[test]
    fn binding_velocity_limit_gives_the_box_constrained_optimum() {
        let mut arm = panda();
        arm.set_velocity_limits(&[0.05; 7]).unwrap();
        let mut r = Resolver::new(7, ResolveSettings::default()).unwrap();
        let twist = Vector6::new(0.2, -0.1, 0.1, 0.3, -0.2, 0.1);
        let (qd, st) = solve(&mut r, &arm, &HOME, &twist, 0.1);
        assert!(matches!(st, ResolveStatus::Constrained { .. }), "{st:?}");
        let j = arm.jacobian(&HOME).unwrap();
        let x = DVector::from_column_slice(&qd);
        let grad = (j.transpose() * (&j * &x - DVector::from_column_slice(twist.as_slice())) + &x * 1e-4) * 2.0;
        let scale = grad.amax().max(1e-3);
        let (lo, hi) = r.bounds();
        for i in 0..7 {
            let at_lo = (qd[i] - lo[i]).abs() < 1e-6;
            let at_hi = (qd[i] - hi[i]).abs() < 1e-6;
            if at_hi {
                assert!(grad[i] <= 1e-5 * scale, "joint {i} at upper bound, gradient {}", grad[i]);
            } else if at_lo {
                assert!(grad[i] >= -1e-5 * scale, "joint {i} at lower bound, gradient {}", grad[i]);
            } else {
                assert!(grad[i].abs() < 1e-4 * scale, "joint {i} free, gradient {}", grad[i]);
            }
        }
        // The solver workspace is reused on the next cycle.
        let (qd2, _) = solve(&mut r, &arm, &HOME, &(twist * 0.9), 0.1);
        assert!(qd2.iter().zip(&qd).any(|(a, b)| (a - b).abs() > 1e-6));
    }

    /// Direction-preserving with nothing binding: the whole screw by the
    /// least-norm rates (J qd = V exactly), which is the direction QP's own
    /// optimum: clarabel, given the same problem, agrees.
    #[test]
    fn direction_mode_returns_its_own_optimum_when_nothing_binds() {
        let arm = panda();
        let settings = ResolveSettings { mode: ResolveMode::PreserveDirection, ..Default::default() };
        let mut r = Resolver::new(7, settings).unwrap();
        let twist = Vector6::new(0.02, -0.01, 0.03, 0.05, -0.02, 0.04);
        let (qd, st) = solve(&mut r, &arm, &HOME, &twist, 0.1);
        assert_eq!(st, ResolveStatus::Scaled { alpha: 1.0, iterations: 0 });
        let j = arm.jacobian(&HOME).unwrap();
        let achieved = &j * DVector::from_column_slice(&qd);
        assert!(
            (achieved - DVector::from_column_slice(twist.as_slice())).norm() < 1e-12,
            "the screw is not met exactly"
        );
        // clarabel on the same problem (a slack row forces the QP path).
        let mut rows = LinearRows::new(1, 7);
        rows.b[0] = 1.0;
        rows.active = 1;
        let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
        let mut reference = vec![0.0; 7];
        let st = r.solve_with_rows(&j, &twist, &HOME, lo, hi, v, 0.1, &rows, &mut reference).unwrap();
        let ResolveStatus::Scaled { alpha, .. } = st else { panic!("{st:?}") };
        assert!((alpha - 1.0).abs() < 1e-6, "alpha {alpha}");
        for i in 0..7 {
            assert!((qd[i] - reference[i]).abs() < 1e-5, "joint {i}: {} vs {}", qd[i], reference[i]);
        }
    }

    /// Direction-preserving: J qd = a V with a < 1 when a bound binds.
    #[test]
    fn direction_mode_scales_the_whole_screw() {
        let mut arm = panda();
        arm.set_velocity_limits(&[0.05; 7]).unwrap();
        let settings = ResolveSettings { mode: ResolveMode::PreserveDirection, ..Default::default() };
        let mut r = Resolver::new(7, settings).unwrap();
        let twist = Vector6::new(0.2, -0.1, 0.1, 0.3, -0.2, 0.1);
        let (qd, st) = solve(&mut r, &arm, &HOME, &twist, 0.1);
        let ResolveStatus::Scaled { alpha, .. } = st else { panic!("{st:?}") };
        assert!(alpha > 0.0 && alpha < 1.0, "alpha {alpha}");
        let j = arm.jacobian(&HOME).unwrap();
        let achieved = &j * DVector::from_column_slice(&qd);
        let wanted = DVector::from_column_slice(twist.as_slice()) * alpha;
        assert!((achieved - &wanted).norm() < 1e-6 * twist.norm(), "direction bent");
        assert!(qd.iter().all(|v| v.abs() <= 0.05 + 1e-9));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let arm = panda();
        let mut r = Resolver::new(7, ResolveSettings::default()).unwrap();
        let j = arm.jacobian(&HOME).unwrap();
        let mut qd = vec![0.0; 7];
        let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
        let nan = Vector6::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert!(matches!(r.solve(&j, &nan, &HOME, lo, hi, v, 0.1, &mut qd), Err(ResolveError::NotFinite { .. })));
        assert!(matches!(
            r.solve(&j, &Vector6::zeros(), &HOME[..6], lo, hi, v, 0.1, &mut qd),
            Err(ResolveError::SizeMismatch { .. })
        ));
        assert!(r.solve(&j, &Vector6::zeros(), &HOME, lo, hi, v, 0.0, &mut qd).is_err());
        assert!(Resolver::new(7, ResolveSettings { damping: 0.0, ..Default::default() }).is_err());
    }

    #[test]
    fn unconstrained_path_does_not_allocate() {
        let arm = panda();
        let mut r = Resolver::new(7, ResolveSettings::default()).unwrap();
        let j = arm.jacobian(&HOME).unwrap();
        let mut qd = vec![0.0; 7];
        let twist = Vector6::new(0.01, 0.0, -0.01, 0.0, 0.02, 0.0);
        let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
        let before = crate::testing::allocations();
        for _ in 0..10 {
            r.solve(&j, &twist, &HOME, lo, hi, v, 0.1, &mut qd).unwrap();
        }
        assert_eq!(crate::testing::allocations(), before);
    }

    /// The exact active-set path and clarabel's interior point agree on
    /// box-constrained problems: tight velocity limits, states near the
    /// position limits, 6 and 7 joints.
    #[test]
    fn active_set_matches_clarabel() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let ur5e =
            RobotModel::from_urdf_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/ur5e.urdf"), "tool0")
                .unwrap();
        let mut bound_cases = 0;
        for case in 0..300 {
            let mut arm = if case % 2 == 0 { panda() } else { ur5e.clone() };
            let n = arm.dof();
            let v: Vec<f64> = (0..n).map(|_| rng.random_range(0.02..0.5)).collect();
            arm.set_velocity_limits(&v).unwrap();
            let (lo, hi) = (arm.lower_limits().to_vec(), arm.upper_limits().to_vec());
            let q: Vec<f64> = (0..n).map(|i| lo[i] + rng.random_range(0.0..1.0f64).powi(3) * (hi[i] - lo[i])).collect();
            let twist = Vector6::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let j = arm.jacobian(&q).unwrap();
            let mut r = Resolver::new(n, ResolveSettings::default()).unwrap();
            let mut fast = vec![0.0; n];
            let st = r.solve(&j, &twist, &q, &lo, &hi, &v, 0.1, &mut fast).unwrap();
            if st == ResolveStatus::Unconstrained {
                continue;
            }
            bound_cases += 1;
            let mut reference = vec![0.0; n];
            let rows = LinearRows::new(0, n);
            r.solve_least_squares(&j, &twist, &rows, &mut reference).unwrap();
            let cost = |x: &[f64]| {
                let x = DVector::from_column_slice(x);
                (&j * &x - DVector::from_column_slice(twist.as_slice())).norm_squared() + 1e-4 * x.norm_squared()
            };
            // The exact optimum is never worse than the interior point's, and
            // the two coincide to the interior point's tolerance.
            assert!(cost(&fast) <= cost(&reference) + 1e-9, "case {case}: {} > {}", cost(&fast), cost(&reference));
            assert!(cost(&reference) - cost(&fast) < 1e-7 * (1.0 + cost(&fast)), "case {case}");
            // (Where the cost is flat, clarabel's tolerance shows in the rates.)
            for i in 0..n {
                assert!((fast[i] - reference[i]).abs() < 1e-4, "case {case} joint {i}: {fast:?} vs {reference:?}");
            }
        }
        assert!(bound_cases > 100, "only {bound_cases} cases bound a limit");
    }

    /// Joints without limits (continuous, no velocity limit) give infinite
    /// box sides: both paths solve, and the extra-row path reports an
    /// infeasible problem (a damper row no rate within the limits meets)
    /// as its status, not a panic nor a clamp that breaks the row.
    #[test]
    fn infinite_bounds_solve_and_infeasible_rows_report_their_status() {
        let arm = panda();
        let n = 7;
        let j = arm.jacobian(&HOME).unwrap();
        let twist = Vector6::new(0.2, -0.1, 0.1, 0.3, -0.2, 0.1);
        let inf = vec![f64::INFINITY; n];
        let neg = vec![f64::NEG_INFINITY; n];
        let mut qd = vec![0.0; n];
        let mut r = Resolver::new(n, ResolveSettings::default()).unwrap();
        assert_eq!(r.solve(&j, &twist, &HOME, &neg, &inf, &inf, 0.1, &mut qd).unwrap(), ResolveStatus::Unconstrained);
        // A row (sum of rates <= -10) with finite limits elsewhere: feasible
        // only through the unbounded joints, and solved.
        let mut rows = LinearRows::new(1, n);
        rows.a.row_mut(0).fill(1.0);
        rows.b[0] = -10.0;
        rows.active = 1;
        let st = r.solve_with_rows(&j, &twist, &HOME, &neg, &inf, &inf, 0.1, &rows, &mut qd).unwrap();
        assert!(matches!(st, ResolveStatus::Constrained { .. }), "{st:?}");
        assert!(qd.iter().sum::<f64>() <= -10.0 + 1e-6, "{qd:?}");
        // The same row under 0.5 rad/s limits: infeasible, with its status.
        let v = vec![0.5; n];
        let e = r.solve_with_rows(&j, &twist, &HOME, arm.lower_limits(), arm.upper_limits(), &v, 0.1, &rows, &mut qd);
        assert!(matches!(e, Err(ResolveError::Infeasible { .. })), "{e:?}");
        assert!(e.unwrap_err().to_string().contains("infeasible"));
    }

    #[test]
    fn active_set_path_does_not_allocate() {
        let mut arm = panda();
        arm.set_velocity_limits(&[0.05; 7]).unwrap();
        let mut r = Resolver::new(7, ResolveSettings::default()).unwrap();
        let j = arm.jacobian(&HOME).unwrap();
        let mut qd = vec![0.0; 7];
        let twist = Vector6::new(0.2, -0.1, 0.1, 0.3, -0.2, 0.1);
        let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
        r.solve(&j, &twist, &HOME, lo, hi, v, 0.1, &mut qd).unwrap();
        let before = crate::testing::allocations();
        for _ in 0..10 {
            let st = r.solve(&j, &twist, &HOME, lo, hi, v, 0.1, &mut qd).unwrap();
            assert!(matches!(st, ResolveStatus::Constrained { .. }));
        }
        assert_eq!(crate::testing::allocations(), before);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
        /// Whatever the state and the screw, one step never leaves the
        /// position limits nor exceeds the velocity limits.
        #[test]
        fn limits_are_never_violated(
            t in proptest::array::uniform7(0.0f64..1.0),
            screw in proptest::array::uniform6(-2.0f64..2.0),
            direction in any::<bool>(),
            dt in 0.01f64..0.2,
        ) {
            let arm = panda();
            let (lo, hi, v) = (arm.lower_limits(), arm.upper_limits(), arm.velocity_limits());
            // Anywhere inside the limits, including right at them.
            let q: Vec<f64> = (0..7).map(|i| lo[i] + t[i] * (hi[i] - lo[i])).collect();
            let mode = if direction { ResolveMode::PreserveDirection } else { ResolveMode::LeastSquares };
            let mut r = Resolver::new(7, ResolveSettings { mode, ..Default::default() }).unwrap();
            let j = arm.jacobian(&q).unwrap();
            let mut qd = vec![0.0; 7];
            let twist = Vector6::from_column_slice(&screw);
            r.solve(&j, &twist, &q, lo, hi, v, dt, &mut qd).unwrap();
            for i in 0..7 {
                prop_assert!(qd[i].abs() <= v[i] * (1.0 + 1e-12), "joint {} rate {} > {}", i, qd[i], v[i]);
                let next = q[i] + qd[i] * dt;
                prop_assert!(next >= lo[i] - 1e-12 && next <= hi[i] + 1e-12, "joint {} leaves its limits: {}", i, next);
            }
        }
    }
}
