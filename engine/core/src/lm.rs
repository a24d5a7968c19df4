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
    /// The unknowns `s` (a pose, a matrix, a joint vector).
    type State: Clone;
    /// An update `delta` of the unknowns, as [`Problem::solve`] returns it.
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
    /// `lambda` at the start.
    pub initial_lambda: f64,
    /// `lambda *= up` after a rejected step or a singular system.
    pub up: f64,
    /// `lambda *= down` after an accepted one.
    pub down: f64,
    /// `lambda` never goes below this after an accepted step.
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
    /// The state reached (the start if no step was accepted).
    pub state: S,
    /// The cost `c` at the start.
    pub initial_cost: f64,
    /// The cost `c` at `state`.
    pub final_cost: f64,
    /// Accepted steps.
    pub iterations: usize,
    /// Why the driver stopped.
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `c(x) = (x - 3)^2 + 1` on the line: the driver reaches `x = 3` and
    /// reports the cost; a problem whose every step raises the cost ends
    /// `Stuck`, and the iteration cap ends `MaxIterations`.
    struct Parabola {
        slope_sign: f64,
        x: f64,
    }

    impl Problem for Parabola {
        type State = f64;
        type Step = f64;
        fn cost(&mut self, x: &f64) -> Option<f64> {
            Some((x - 3.0).powi(2) + 1.0)
        }
        fn linearise(&mut self, x: &f64) -> bool {
            self.x = *x;
            true
        }
        fn solve(&mut self, lambda: f64) -> Option<f64> {
            // J = 1, r = x - 3 (plus a constant): (1 + lambda) d = -(x - 3);
            // the wrong problem always steps 1 uphill, however damped.
            if self.slope_sign > 0.0 {
                Some(-(self.x - 3.0) / (1.0 + lambda))
            } else {
                Some(1.0)
            }
        }
        fn apply(&self, x: &f64, d: &f64) -> f64 {
            x + d
        }
    }

    #[test]
    fn the_driver_minimises_and_reports_how_it_ended() {
        let mut p = Parabola { slope_sign: 1.0, x: 0.0 };
        let out = minimise(&mut p, 10.0, &Schedule { tolerance: 1e-15, ..Default::default() }).unwrap();
        assert!((out.state - 3.0).abs() < 1e-6 && (out.final_cost - 1.0).abs() < 1e-12, "{out:?}");
        assert_eq!((out.initial_cost, out.status), (50.0, Status::Converged));
        let mut wrong = Parabola { slope_sign: -1.0, x: 0.0 };
        let out = minimise(&mut wrong, 10.0, &Schedule::default()).unwrap();
        assert_eq!((out.status, out.iterations, out.state), (Status::Stuck, 0, 10.0));
        let mut p = Parabola { slope_sign: 1.0, x: 0.0 };
        let out = minimise(&mut p, 10.0, &Schedule { max_iterations: 2, initial_lambda: 10.0, ..Default::default() });
        assert_eq!(out.unwrap().status, Status::MaxIterations);
    }
}
