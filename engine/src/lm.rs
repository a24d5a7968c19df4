//! One Levenberg-Marquardt driver for every least-squares problem of the
//! engine: the per-cycle pose ([`crate::pose`]), the projective refinements
//! (F, triangulation, H, resection) and the projective bundle adjustment.
//!
//! A problem says how to evaluate its cost, linearise and solve its damped
//! normal equations; the driver owns the damping schedule, acceptance and
//! stopping, the same for all:
//!
//! ```text
//! min_s  c(s) = |r(s)|^2
//! step:  (J^T J + lambda D) delta = -J^T r          D: the problem's damping (diag(J^T J) + floor)
//! accept if c(s + delta) <= c(s):  lambda <- max(lambda * down, lambda_min), relinearise
//! else:                            lambda <- lambda * up  (give up past lambda_max: Stuck)
//! stop:  c <= cost_floor; an accepted decrease <= tolerance * c; a predicted
//!        decrease <= tolerance * c; a negligible step; max_iterations accepted steps
//! ```
//!
//! The driver allocates nothing; a problem that keeps its buffers in itself
//! (the pose does) runs allocation-free.

/// A least-squares problem for [`minimise`].
pub trait Problem {
    type State: Clone;
    type Step;
    /// `c(s) = |r(s)|^2`; `None` where undefined (a point behind a camera).
    fn cost(&mut self, state: &Self::State) -> Option<f64>;
    /// Forms the normal equations at `state` (called after [`Problem::cost`]
    /// at the same state). `false` if they cannot be formed.
    fn linearise(&mut self, state: &Self::State) -> bool;
    /// Solves the damped system at the last linearisation; `None` if it is
    /// singular (the driver raises `lambda`).
    fn solve(&mut self, lambda: f64) -> Option<Self::Step>;
    /// The state moved by `step` (a retraction on the problem's manifold).
    fn apply(&self, state: &Self::State, step: &Self::Step) -> Self::State;
    /// The cost decrease the linearisation predicts for `step`, if the
    /// problem can tell cheaply (then a tiny prediction stops the driver
    /// before the step is tried).
    fn predicted_decrease(&self, _step: &Self::Step) -> Option<f64> {
        None
    }
    /// Whether `step` is below the problem's resolution (stop).
    fn negligible(&self, _state: &Self::State, _step: &Self::Step) -> bool {
        false
    }
}

/// The damping schedule and the stopping rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    pub initial_lambda: f64,
    /// `lambda *= up` after a rejected step or a singular system.
    pub up: f64,
    /// `lambda *= down` after an accepted one.
    pub down: f64,
    pub min_lambda: f64,
    /// Past this the driver stops as [`Status::Stuck`].
    pub max_lambda: f64,
    /// Accepted steps at most.
    pub max_iterations: usize,
    /// Relative decrease (accepted or predicted) at which the minimum is
    /// reached.
    pub tolerance: f64,
    /// A cost at or below this is a perfect fit.
    pub cost_floor: f64,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule {
            initial_lambda: 1e-3,
            up: 8.0,
            down: 1.0 / 3.0,
            min_lambda: 1e-12,
            max_lambda: 1e16,
            max_iterations: 100,
            tolerance: 1e-13,
            cost_floor: 1e-30,
        }
    }
}

/// How [`minimise`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// A stopping rule holds: the minimum is reached.
    Converged,
    /// `max_iterations` accepted steps.
    MaxIterations,
    /// No step decreases the cost however damped (`lambda > max_lambda`).
    Stuck,
    /// The normal equations could not be formed.
    Failed,
}

/// The result of [`minimise`].
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome<S> {
    pub state: S,
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Accepted steps.
    pub iterations: usize,
    pub status: Status,
}

/// Levenberg-Marquardt from `start` (module doc). `None` if the cost at the
/// start is undefined.
pub fn minimise<P: Problem>(problem: &mut P, start: P::State, schedule: &Schedule) -> Option<Outcome<P::State>> {
    let mut state = start;
    let initial_cost = problem.cost(&state)?;
    let mut cost = initial_cost;
    let mut lambda = schedule.initial_lambda;
    let mut iterations = 0;
    let done =
        |state, cost, iterations, status| Some(Outcome { state, initial_cost, final_cost: cost, iterations, status });
    if !problem.linearise(&state) {
        return done(state, cost, iterations, Status::Failed);
    }
    loop {
        if cost <= schedule.cost_floor {
            return done(state, cost, iterations, Status::Converged);
        }
        if iterations >= schedule.max_iterations {
            return done(state, cost, iterations, Status::MaxIterations);
        }
        let Some(step) = problem.solve(lambda) else {
            lambda *= schedule.up;
            if lambda > schedule.max_lambda {
                return done(state, cost, iterations, Status::Stuck);
            }
            continue;
        };
        if problem.predicted_decrease(&step).is_some_and(|p| p <= schedule.tolerance * cost) {
            return done(state, cost, iterations, Status::Converged);
        }
        let small = problem.negligible(&state, &step);
        let trial = problem.apply(&state, &step);
        match problem.cost(&trial) {
            Some(c) if c <= cost => {
                let decrease = cost - c;
                state = trial;
                cost = c;
                iterations += 1;
                lambda = (lambda * schedule.down).max(schedule.min_lambda);
                if small || decrease <= schedule.tolerance * cost {
                    return done(state, cost, iterations, Status::Converged);
                }
                if !problem.linearise(&state) {
                    return done(state, cost, iterations, Status::Failed);
                }
            }
            _ => {
                if small {
                    // At the floating-point floor: no smaller cost exists.
                    return done(state, cost, iterations, Status::Converged);
                }
                lambda *= schedule.up;
                if lambda > schedule.max_lambda {
                    return done(state, cost, iterations, Status::Stuck);
                }
            }
        }
    }
}
