//! Warm-started forward solves for learning loops: each solve starts from the previous
//! solution moved to first order along the parameter step, and falls back to colder starts.

use nalgebra::DVector;
use oclab_core::MethodError;
use oclab_oc::{
    solve_for_sensitivity, solve_for_sensitivity_near, Curvature, DdpOptions, OcResult, Problem,
    Sensitivity, Solved,
};

/// Where the next forward solve of one demonstration starts: the last solution's controls
/// moved to first order along the parameter step ([`Sensitivity::predict_controls`]), so the
/// solve starts O(Δθ²) from its optimum instead of O(Δθ) and needs one Newton step fewer; and
/// the last solution's curvature, so its steps need first derivatives only.
pub(crate) struct WarmStart {
    /// The learned values the controls solve for.
    pub theta: Vec<f64>,
    pub u: Vec<DVector<f64>>,
    pub sens: Sensitivity,
    /// Taken by the next solve (a solve that fails leaves the others for the fallbacks).
    pub curvature: Option<Curvature>,
}

/// A forward solve and how it got there.
pub(crate) struct Forward<'p> {
    pub solved: Solved<'p>,
    /// Whether it needed a restart (a solve that restarts may land on another local optimum,
    /// so the loss can jump there).
    pub restarted: bool,
    /// Largest |u − û| over steps and controls between the optimum found and the warm start's
    /// first-order prediction û: O(‖Δθ‖²) while the solves follow one branch of optima, O(1)
    /// when they jump to another (e.g. past a fold, where the branch ends). `None` when cold.
    pub prediction_error: Option<f64>,
}

/// The forward solve of one demonstration at learned values `theta`: from the warm start's
/// prediction with its curvature, then (should that fail, e.g. after a large parameter step)
/// from the prediction and from its last controls with exact expansions, then from the
/// environment's cold-start guess. The error is the cold start's. `wrt`: the learned θ
/// indices, whose θ-blocks a warm solve makes beside its last expansion.
pub(crate) fn forward<'p>(
    problem: &'p Problem<'p>,
    theta: &[f64],
    wrt: &[usize],
    warm: Option<&mut WarmStart>,
    cold: Option<&[DVector<f64>]>,
    opts: &DdpOptions,
) -> OcResult<Forward<'p>> {
    let Some(w) = warm else {
        return solve_for_sensitivity(problem, cold, opts).map(|solved| Forward {
            solved,
            restarted: false,
            prediction_error: None,
        });
    };
    let step = DVector::from_iterator(theta.len(), theta.iter().zip(&w.theta).map(|(a, b)| a - b));
    let predicted = w.sens.predict_controls(&w.u, &step);
    let near = w.curvature.take();
    let solved = near
        .and_then(|c| solve_for_sensitivity_near(problem, Some(&predicted), c, opts, wrt).ok())
        .map(|s| (s, false))
        .or_else(|| {
            [(false, &predicted), (true, &w.u)]
                .into_iter()
                .find_map(|(restarted, start)| {
                    solve_for_sensitivity(problem, Some(start), opts)
                        .ok()
                        .map(|s| (s, restarted))
                })
        });
    let (solved, restarted) = match solved {
        Some(found) => found,
        None => (solve_for_sensitivity(problem, cold, opts)?, true),
    };
    let prediction_error = solved
        .solution
        .traj
        .u
        .iter()
        .zip(&predicted)
        .map(|(u, p)| (u - p).amax())
        .fold(0.0, f64::max);
    Ok(Forward {
        solved,
        restarted,
        prediction_error: Some(prediction_error),
    })
}

/// A pool of up to `threads` threads for the warm solves of `demos` independent
/// demonstrations, or `None` with one thread. A single demonstration gets two: a warm solve makes its θ-blocks on the second
/// while the first expands the stages ([`oclab_oc::solve_for_sensitivity_near`]). A pool of
/// its own, not the runner's: a thread waiting there for a demonstration must not pick up
/// another run.
pub(crate) fn solve_pool(
    threads: usize,
    demos: usize,
) -> Result<Option<rayon::ThreadPool>, MethodError> {
    let threads = threads.min(demos.max(2));
    if threads <= 1 {
        return Ok(None);
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build();
    pool.map(Some).map_err(|e| MethodError::Failed {
        iteration: None,
        reason: format!("cannot start {threads} threads for the demonstrations: {e}"),
    })
}
