//! Small dense linear algebra shared by the estimators: the null vectors of
//! the DLT systems (faer's SVD), small symmetric eigen-problems (nalgebra's
//! symmetric QR), tangent bases of unit spheres (minimal updates of
//! homogeneous unknowns), and small dense problems for the shared
//! Levenberg-Marquardt driver ([`crate::lm`]).
//!
//! Why faer and not `nalgebra::SVD`: nalgebra 0.34's SVD was found to return
//! a wrong decomposition on an 8x6 matrix (`pinv(A) A != I`), and it has open
//! correctness reports. The null vector of a DLT system `A h = 0` (`|h| = 1`)
//! is the right singular vector of the smallest singular value; taking it
//! from the SVD of `A` itself (not from an eigen-decomposition of `A^T A`)
//! keeps the condition number of `A`, not its square.

use super::ProjectiveError;
use nalgebra::{Cholesky, DMatrix, DVector};

/// Eigen-decomposition of a small symmetric matrix (nalgebra's symmetric QR
/// with an iteration cap). Returns the eigenvalues in ascending order and the
/// matching unit eigenvectors as columns; `NaN`s if it cannot converge (a
/// non-finite input).
///
/// Only the symmetric part of `a` is used (`(a + a^T)/2`).
pub fn symmetric_eigen(a: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let sym = (a + a.transpose()) * 0.5;
    let eig = if sym.iter().all(|x| x.is_finite()) {
        nalgebra::SymmetricEigen::try_new(sym, f64::EPSILON, 10_000)
    } else {
        None
    };
    let Some(eig) = eig else {
        return (DVector::from_element(n, f64::NAN), DMatrix::from_element(n, n, f64::NAN));
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let values = DVector::from_iterator(n, order.iter().map(|&i| eig.eigenvalues[i]));
    let mut vectors = DMatrix::zeros(n, n);
    for (col, &i) in order.iter().enumerate() {
        vectors.set_column(col, &eig.eigenvectors.column(i));
    }
    (values, vectors)
}

/// Relative squared singular value (`sigma^2 / sigma_max^2`) at or below
/// which a direction counts as null: a singular-value ratio of about 3e-7,
/// far above the SVD's rounding (about 1e-16 relative) and far below the
/// smallest singular value of a well-posed normalised DLT system.
pub const NULL_TOL: f64 = 1e-13;

/// The least-squares null vector of `A` (`min |A h|`, `|h| = 1`) and the
/// squared singular values of `A` in ascending order, padded with zeros to
/// `A`'s column count when it has fewer rows (`values[0] = |A h|^2`: the
/// eigenvalues of `A^T A`, computed without forming it).
pub struct NullSpace {
    /// The unit null vector `h` (right singular vector of the smallest singular value).
    pub vector: DVector<f64>,
    /// Squared singular values of `A`, ascending, zero-padded to the column count.
    pub values: DVector<f64>,
}

impl NullSpace {
    /// Number of squared singular values at most `rel_tol` times the largest:
    /// the numerical dimension of the null space.
    pub fn dimension(&self, rel_tol: f64) -> usize {
        let max = self.values[self.values.len() - 1].max(f64::MIN_POSITIVE);
        self.values.iter().filter(|&&l| l <= rel_tol * max).count()
    }

    /// Condition number of `A` on the complement of its (one-dimensional)
    /// null space: `sigma_max / sigma_2`.
    pub fn condition(&self) -> f64 {
        let n = self.values.len();
        (self.values[n - 1] / self.values[1].max(0.0)).sqrt()
    }
}

/// The null vector of a DLT system from faer's SVD of `A`; `None` if the SVD
/// does not converge (a non-finite entry).
pub fn null_space(a: &DMatrix<f64>) -> Option<NullSpace> {
    let (m, n) = a.shape();
    if n == 0 || !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let fa = faer::Mat::<f64>::from_fn(m, n, |i, j| a[(i, j)]);
    // Tall systems (the usual DLT): the thin SVD has the whole V and a
    // small U. Wide ones need the full V for the null directions.
    let svd = if m >= n { fa.thin_svd() } else { fa.svd() }.ok()?;
    let (sigma, v) = (svd.S().column_vector(), svd.V());
    let k = m.min(n);
    let vector = DVector::from_fn(n, |i, _| v[(i, n - 1)]);
    // Ascending: the missing singular values (n > m) are zeros.
    let values = DVector::from_fn(n, |i, _| if i < n - k { 0.0 } else { sigma[n - 1 - i].powi(2) });
    Some(NullSpace { vector, values })
}

/// The SVD `A = U diag(s) V^T` of a small dense matrix (faer), singular
/// values descending, `U` and `V` square; `None` if it does not converge (a
/// non-finite entry).
pub fn svd(a: &DMatrix<f64>) -> Option<(DMatrix<f64>, DVector<f64>, DMatrix<f64>)> {
    let (m, n) = a.shape();
    if !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let svd = faer::Mat::<f64>::from_fn(m, n, |i, j| a[(i, j)]).svd().ok()?;
    let (u, sigma, v) = (svd.U(), svd.S().column_vector(), svd.V());
    Some((
        DMatrix::from_fn(m, m, |i, j| u[(i, j)]),
        DVector::from_fn(m.min(n), |i, _| sigma[i]),
        DMatrix::from_fn(n, n, |i, j| v[(i, j)]),
    ))
}

/// [`null_space`] of a system whose solution must be unique: errors with
/// [`ProjectiveError::NotUnique`] (saying `why`) when the numerical null space
/// has more than one dimension.
pub fn unique_null_space(
    a: &DMatrix<f64>,
    what: &'static str,
    why: &'static str,
) -> Result<NullSpace, ProjectiveError> {
    let ns =
        null_space(a).ok_or(ProjectiveError::Degenerate { what, why: "the SVD of the DLT system did not converge" })?;
    let null_dimension = ns.dimension(NULL_TOL);
    if null_dimension > 1 {
        return Err(ProjectiveError::NotUnique { what, null_dimension, why });
    }
    Ok(ns)
}

/// An orthonormal basis (the columns of an `n x (n-1)` matrix) of the
/// orthogonal complement of the unit vector `x`: the tangent space of the
/// unit sphere at `x`. From the Householder reflection `Q = I - 2 w w^T / w^T w`,
/// `w = x + sign(x_k) e_k` (`k = argmax |x_k|`), whose column `k` is `-+x`.
pub fn tangent_basis(x: &DVector<f64>) -> DMatrix<f64> {
    let n = x.len();
    let k = x.iamax();
    let mut w = x.clone();
    w[k] += if x[k] >= 0.0 { 1.0 } else { -1.0 };
    let q = DMatrix::<f64>::identity(n, n) - &w * w.transpose() * (2.0 / w.norm_squared());
    let mut basis = DMatrix::zeros(n, n - 1);
    let mut col = 0;
    for j in 0..n {
        if j != k {
            basis.set_column(col, &q.column(j));
            col += 1;
        }
    }
    basis
}

/// Outcome of [`levenberg_marquardt`]: the final state and the costs
/// `sum r_i^2` before and after.
pub struct LmOutcome<S> {
    /// The final state.
    pub state: S,
    /// `sum r_i^2` at the start.
    pub initial_cost: f64,
    /// `sum r_i^2` at the final state.
    pub final_cost: f64,
    /// Accepted steps.
    pub iterations: usize,
}

/// A problem of [`crate::lm`] whose Jacobian is taken by central
/// differences (step `1e-7`, so parameters must be of unit scale, as they are
/// after normalisation).
struct NumericProblem<'a, S> {
    dim: usize,
    residuals: &'a dyn Fn(&S) -> Option<DVector<f64>>,
    retract: &'a dyn Fn(&S, &DVector<f64>) -> S,
    jtj: DMatrix<f64>,
    g: DVector<f64>,
}

impl<S: Clone> crate::lm::Problem for NumericProblem<'_, S> {
    type State = S;
    type Step = DVector<f64>;

    fn cost(&mut self, s: &S) -> Option<f64> {
        (self.residuals)(s).map(|r| r.norm_squared())
    }

    fn linearise(&mut self, s: &S) -> bool {
        const STEP: f64 = 1e-7;
        let Some(r) = (self.residuals)(s) else { return false };
        let mut jac = DMatrix::zeros(r.len(), self.dim);
        for k in 0..self.dim {
            let mut d = DVector::zeros(self.dim);
            d[k] = STEP;
            let plus = (self.residuals)(&(self.retract)(s, &d));
            d[k] = -STEP;
            let minus = (self.residuals)(&(self.retract)(s, &d));
            match (plus, minus) {
                (Some(p), Some(m)) => jac.set_column(k, &((p - m) / (2.0 * STEP))),
                _ => return false,
            }
        }
        self.jtj = jac.transpose() * &jac;
        self.g = jac.transpose() * &r;
        true
    }

    fn solve(&mut self, lambda: f64) -> Option<DVector<f64>> {
        let max_diag = self.jtj.diagonal().max().max(f64::MIN_POSITIVE);
        let mut a = self.jtj.clone();
        for i in 0..self.dim {
            a[(i, i)] += lambda * self.jtj[(i, i)].max(1e-12 * max_diag);
        }
        Cholesky::new(a).map(|c| -c.solve(&self.g))
    }

    fn apply(&self, s: &S, step: &DVector<f64>) -> S {
        (self.retract)(s, step)
    }

    fn negligible(&self, _s: &S, step: &DVector<f64>) -> bool {
        step.norm() < 1e-13
    }
}

/// Levenberg-Marquardt ([`crate::lm::minimise`]) on `min_s |r(s)|^2` over a
/// manifold state `S` updated by `retract(s, delta)`, `delta` in `R^dim`,
/// with a central-difference Jacobian taken at `delta = 0`.
///
/// Damping `diag(J^T J)` (floored at `1e-12` of its largest entry), `lambda`
/// from `1e-3`, `/3` on success, `*8` on failure. Residuals returning `None`
/// (e.g. a point projecting to infinity) reject the step. Returns `None` if
/// `r(start)` is `None`.
pub fn levenberg_marquardt<S: Clone>(
    start: S,
    dim: usize,
    residuals: &dyn Fn(&S) -> Option<DVector<f64>>,
    retract: &dyn Fn(&S, &DVector<f64>) -> S,
    max_iterations: usize,
) -> Option<LmOutcome<S>> {
    let mut problem = NumericProblem { dim, residuals, retract, jtj: DMatrix::zeros(0, 0), g: DVector::zeros(0) };
    let schedule = crate::lm::Schedule { max_iterations, ..Default::default() };
    let out = crate::lm::minimise(&mut problem, start, &schedule)?;
    Some(LmOutcome {
        state: out.state,
        initial_cost: out.initial_cost,
        final_cost: out.final_cost,
        iterations: out.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_matrix(rng: &mut impl Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
    }

    /// Decomposition identities: A V = V diag(l), V^T V = I, ascending order;
    /// eigenvalues agree with faer's (independent) self-adjoint solver.
    #[test]
    fn symmetric_eigen_diagonalises_random_symmetric_matrices() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        for n in [2, 3, 4, 9, 12, 16] {
            let b = random_matrix(&mut rng, n + 3, n);
            let a = b.transpose() * &b;
            let (l, v) = symmetric_eigen(&a);
            let recon = &v * DMatrix::from_diagonal(&l) * v.transpose();
            assert!((recon - &a).norm() < 1e-12 * a.norm(), "n = {n}");
            assert!((v.transpose() * &v - DMatrix::identity(n, n)).norm() < 1e-12);
            assert!(l.as_slice().windows(2).all(|w| w[0] <= w[1]));
            let fa = faer::Mat::<f64>::from_fn(n, n, |i, j| a[(i, j)]);
            let reference = fa.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
            for (x, y) in l.iter().zip(&reference) {
                assert!((x - y).abs() < 1e-11 * l[n - 1], "{x} vs {y}");
            }
        }
    }

    /// The failure mode seen with nalgebra's SVD (8x6): build an 8x6 A whose
    /// rows are all orthogonal to a chosen unit h0; the null vector must be
    /// +-h0, and an arbitrary wrong vector must not pass the residual check.
    #[test]
    fn null_vector_of_an_8x6_system_is_the_true_one() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        for _ in 0..20 {
            let h0 = random_matrix(&mut rng, 6, 1).column(0).normalize();
            let mut a = random_matrix(&mut rng, 8, 6);
            for mut row in a.row_iter_mut() {
                let d = row.dot(&h0.transpose());
                row -= h0.transpose() * d;
            }
            let ns = null_space(&a).unwrap();
            assert!((ns.vector.dot(&h0).abs() - 1.0).abs() < 1e-12);
            assert!((&a * &ns.vector).norm() < 1e-12 * a.norm());
            assert_eq!(ns.dimension(NULL_TOL), 1);
            // A wrong candidate (e.g. another eigenvector) has a large residual.
            let (_, vecs) = symmetric_eigen(&(a.transpose() * &a));
            assert!((&a * vecs.column(1)).norm() > 1e-3);
            // The squared singular values are A^T A's eigenvalues.
            let (l, _) = symmetric_eigen(&(a.transpose() * &a));
            for (x, y) in ns.values.iter().zip(l.iter()) {
                assert!((x - y).abs() < 1e-12 * l[5], "{x} vs {y}");
            }
        }
    }

    /// Fewer rows than columns (8 points for the 9 entries of F): the missing
    /// singular values count as zeros, so a 7x9 system has a 2-D null space;
    /// NaN is refused, not looped on.
    #[test]
    fn wide_systems_and_nan() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let a = random_matrix(&mut rng, 8, 9);
        let ns = null_space(&a).unwrap();
        assert_eq!(ns.dimension(NULL_TOL), 1);
        assert!((&a * &ns.vector).norm() < 1e-12 * a.norm());
        assert_eq!(null_space(&random_matrix(&mut rng, 7, 9)).unwrap().dimension(NULL_TOL), 2);
        let mut bad = a.clone();
        bad[(3, 4)] = f64::NAN;
        assert!(null_space(&bad).is_none());
        assert!(matches!(unique_null_space(&bad, "F", "?"), Err(ProjectiveError::Degenerate { .. })));
        let (l, _) = symmetric_eigen(&(bad.transpose() * &bad));
        assert!(l.iter().all(|x| x.is_nan()));
    }

    #[test]
    fn tangent_basis_is_orthonormal_and_orthogonal_to_x() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for n in [3, 4, 12, 16] {
            let x = random_matrix(&mut rng, n, 1).column(0).normalize();
            let b = tangent_basis(&x);
            assert!((b.transpose() * &b - DMatrix::identity(n - 1, n - 1)).norm() < 1e-13);
            assert!((b.transpose() * &x).norm() < 1e-13);
        }
    }

    /// LM fits a Rosenbrock-like curve y = a exp(b t) from a poor start.
    #[test]
    fn lm_fits_an_exponential() {
        let ts: Vec<f64> = (0..20).map(|i| i as f64 / 10.0).collect();
        let (a0, b0) = (2.0, -1.3);
        let res = |s: &DVector<f64>| {
            Some(DVector::from_iterator(ts.len(), ts.iter().map(|t| s[0] * (s[1] * t).exp() - a0 * (b0 * t).exp())))
        };
        let out = levenberg_marquardt(DVector::from_vec(vec![1.0, 0.5]), 2, &res, &|s, d| s + d, 100).unwrap();
        assert!((out.state[0] - a0).abs() < 1e-8 && (out.state[1] - b0).abs() < 1e-8);
        assert!(out.final_cost < out.initial_cost);
    }
}
