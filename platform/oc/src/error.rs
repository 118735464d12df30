//! Why an optimal-control computation could not give an answer.

use thiserror::Error;

/// An error of the engine. Every variant says what went wrong and, where it can, what to try.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum OcError {
    /// A vector has the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    Dimension {
        /// Which vector.
        what: String,
        /// Its length.
        got: usize,
        /// The length the model needs.
        expected: usize,
    },
    /// A setting is out of its domain (horizon 0, dt ≤ 0, inverted bounds, ...).
    #[error("invalid {what}: {reason}")]
    Invalid {
        /// Which setting.
        what: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The model produced NaN or infinity.
    #[error("the model returned a non-finite value ({what}) at step {step}; check the parameters and the initial state")]
    NonFinite {
        /// Which quantity.
        what: String,
        /// The time step.
        step: usize,
    },
    /// The solver hit its iteration cap before the optimality residual reached the tolerance.
    #[error("not converged after {iterations} iterations: PMP residual {residual:.3e} > tolerance {tolerance:.1e}; raise max_iterations or give a better initial guess")]
    IterationLimit {
        /// Iterations done.
        iterations: usize,
        /// The residual reached.
        residual: f64,
        /// The tolerance asked for.
        tolerance: f64,
    },
    /// No step length decreased the cost, even with the largest regularization.
    #[error("line search failed at iteration {iteration} (PMP residual {residual:.3e}, regularization {mu:.1e}): the problem may be ill-conditioned or the tolerance below what double precision allows")]
    LineSearch {
        /// The iteration.
        iteration: usize,
        /// The residual reached.
        residual: f64,
        /// The regularization reached.
        mu: f64,
    },
    /// The cost no longer changes in double precision, yet the residual is above tolerance: the
    /// problem is too ill-conditioned (long unstable horizons) for the tolerance asked.
    #[error("stalled at iteration {iteration}: the cost no longer changes in double precision but the PMP residual is {residual:.3e} > tolerance {tolerance:.1e}; the problem is too ill-conditioned for this tolerance (shorter horizon, or a looser tolerance)")]
    Stalled {
        /// The iteration.
        iteration: usize,
        /// The residual reached.
        residual: f64,
        /// The tolerance asked for.
        tolerance: f64,
    },
    /// A matrix that must be invertible is not (H_uu in the auxiliary system, for example).
    #[error("{what} is singular or not positive definite at step {step}")]
    Singular {
        /// Which matrix.
        what: String,
        /// The time step.
        step: usize,
    },
    /// A solve with a nearby solution's curvature reached a stationary point that is not a
    /// minimum (the exact backward pass there finds a `Q_uu` that is not positive definite).
    #[error("the stationary point reached at iteration {iteration} is not a minimum: Q_uu is not positive definite there; solve with exact expansions")]
    NotAMinimum {
        /// The iteration that reached it.
        iteration: usize,
    },
    /// A fixed-end solve ran out of multiplier updates before meeting its terminal constraint.
    #[error("terminal constraint not met after {updates} multiplier updates: ‖x_T − x*‖∞ = {residual:.3e} > tolerance {tolerance:.1e}; the target may be unreachable in T steps (a longer horizon, or check the target)")]
    ConstraintLimit {
        /// Multiplier updates done.
        updates: usize,
        /// The constraint residual reached.
        residual: f64,
        /// The tolerance asked for.
        tolerance: f64,
    },
    /// The auxiliary control system assumes no control bound is active.
    #[error("control bound active at step {step}: the auxiliary control system differentiates unconstrained optima only")]
    ActiveBound {
        /// The time step.
        step: usize,
    },
}

/// Shorthand for engine results.
pub type OcResult<T> = Result<T, OcError>;
