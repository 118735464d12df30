//! Inverse optimal control from incomplete observations (thesis chapter 2, spec
//! `ch2-ioc.md`): the recovery matrix of a trajectory segment ([`matrix`]), the weight solve
//! ([`weights`]) and the method plugins built on them.
//!
//! The features are the learned parameters: for a cost linear in its weights
//! (`c = ωᵀφ(x, u)`: the `lqr`, and every environment's `cost = "features"`), `φ = ∂c/∂ω`, so
//! `learn = [...]` picks the candidate set F and its true values are the true weights ω.

pub mod distributed;
pub mod incremental;
pub mod matrix;
pub mod multiphase;
pub mod prediction;
pub mod recovery;
pub mod weights;

pub use distributed::IocDistributed;
pub use incremental::{IocIncremental, RankTest};
pub use matrix::{
    compressed_recovery_matrices, recovery_matrices, Form, Growth, Jacobians, Recovery,
};
pub use multiphase::{
    detect_phases, window_estimates, IocMultiphase, Segmentation, WindowEstimate, Windows,
};
pub use prediction::IocPredict;
pub use recovery::IocRecovery;
pub use weights::{weight_error, WeightSolver};

use nalgebra::{DMatrix, DVector};
use oclab_core::store::ParamKind;
use oclab_core::{MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::Trajectory;

/// The settings every chapter-2 method shares: which trajectory, the form of H, the rank
/// tolerance, the weight solver and the error's sign convention.
fn common_settings() -> Vec<SettingSpec> {
    vec![
        SettingSpec::int("demo", 0, "which trajectory of the data (0-based)").at_least(0.0),
        SettingSpec::choice(
            "form",
            &["plain", "compressed"],
            "keep H(t, l) itself (`plain`, ml rows) or its square surrogate S with SᵀS = HᵀH (`compressed`, spec §2.5: same singular values and kernel, O((r+n)³) per step however long the segment)",
        ),
        SettingSpec::choice(
            "solver",
            &WeightSolver::NAMES,
            "weight solve: `least_squares` (min ‖H̄z‖² s.t. Σω = 1, thesis eq. 2.53, closed form), `null_vector` (the smallest right singular vector scaled to Σω = 1, the authors' code for Figs 2.3–2.5) or `bounded` (the same least squares with 0 ≤ ω ≤ 1, a QP by clarabel, the authors' code for Table 2.1)",
        ),
        SettingSpec::flag(
            "signed_error",
            true,
            "weight_error as thesis eq. 2.55, min over c > 0 of ‖cω̂ − ω‖/‖ω‖ (1 for an estimate pointing away from ω); false: any sign of c (the authors' code)",
        ),
    ]
}

/// The settings' weight solver.
fn solver(settings: &Settings) -> WeightSolver {
    WeightSolver::parse(settings.text("solver")).expect("a choice setting")
}

/// The settings' form of H.
fn form(settings: &Settings) -> Form {
    match settings.text("form") {
        "compressed" => Form::Compressed,
        _ => Form::Plain,
    }
}

/// The trajectory the settings' `demo` picks, once [`check_weights`] accepts the learned
/// parameters as cost weights.
fn demo<'a>(task: &'a Task, settings: &Settings) -> Result<&'a Trajectory, MethodError> {
    let i = settings.count("demo");
    let traj = task.data.get(i).map(|d| &d.traj).ok_or_else(|| {
        failed(format!(
            "settings.demo = {i}: the data hold {} trajectories",
            task.data.len()
        ))
    })?;
    check_weights(task, traj)?;
    Ok(traj)
}

/// Records `values` of the learned parameters (in `learn` order) as the run's `kind`
/// parameters.
fn record_weights(
    ctx: &mut RunContext,
    kind: ParamKind,
    task: &Task,
    values: &[f64],
) -> Result<(), MethodError> {
    let named: Vec<(String, f64)> = task
        .learned_names()
        .into_iter()
        .zip(values.iter().copied())
        .collect();
    ctx.params(kind, &named)
}

/// The padded square `[h; 0]` (at least as many rows as columns), whose SVD has all `cols`
/// singular values — the structural zeros of a wide `h` included.
pub(crate) fn padded_square(h: &DMatrix<f64>) -> DMatrix<f64> {
    let (rows, cols) = h.shape();
    let mut square = DMatrix::zeros(rows.max(cols), cols);
    square.rows_mut(0, rows).copy_from(h);
    square
}

/// The true weights ω (the learned parameters' true values) as a vector.
fn true_weights(task: &Task) -> DVector<f64> {
    DVector::from_vec(task.learned_truth())
}

/// Checks that the learned parameters are cost weights: they do not enter the dynamics, and the
/// cost is linear in them, so that their derivatives are features independent of the weights'
/// values (the mixed derivatives at the first stage of `traj` must not change when the weights
/// do). The error names the parameter.
fn check_weights(task: &Task, traj: &Trajectory) -> Result<(), MethodError> {
    let model = task.model();
    let (x, u) = (traj.x[0].as_slice(), traj.u[0].as_slice());
    let zero = vec![0.0; x.len()];
    let s = task.disc.stage(0);
    let at = |params: &[f64]| model.stage_derivs(&task.disc, s, x, u, params, &zero, &task.learn);
    let moved: Vec<f64> = task.learned_truth().iter().map(|w| 2.0 * w + 1.0).collect();
    let (a, b) = (at(&task.params), at(&task.with_learned(&moved)));
    for (j, name) in task.learned_names().iter().enumerate() {
        if a.fp.column(j).amax() != 0.0 {
            return Err(failed(format!(
                "the learned parameter `{name}` enters the dynamics: the chapter-2 methods learn the weights of a cost c = ωᵀφ(x, u) on known dynamics — learn only cost weights"
            )));
        }
        let scale = 1.0 + a.hxp.column(j).amax().max(a.hup.column(j).amax());
        let diff = (a.hxp.column(j) - b.hxp.column(j))
            .amax()
            .max((a.hup.column(j) - b.hup.column(j)).amax());
        if diff > 1e-9 * scale {
            return Err(failed(format!(
                "the cost is not linear in the learned parameter `{name}`: the chapter-2 methods read features as ∂c/∂ω, so learn only weights of a weighted-feature cost (the lqr's q1, q2, r; `cost = \"features\"` and its w_* of any environment)"
            )));
        }
    }
    Ok(())
}

/// A failure before any iteration.
fn failed(reason: impl std::fmt::Display) -> MethodError {
    MethodError::Failed {
        iteration: None,
        reason: reason.to_string(),
    }
}
