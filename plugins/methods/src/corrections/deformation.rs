//! `corrections.deformation`: the comparison method of §5.5.3 (refs. \[38\], \[164\] of the thesis).
//! A correction is read as a *corrected trajectory*: the plan's controls deformed by the
//! finite-difference smoothing of [166, 168], `ū = u + μ M⁻¹ā` (eq. 5.50, `M = AᵀA` with `A`
//! the first-difference matrix, so the nudge at step t spreads smoothly over the horizon), the
//! states re-simulated; θ then follows the feature difference of the two trajectories,
//! `θ ← θ ∓ α (φ(ξ̄) − φ(ξ))` (eq. 5.51, `φ(ξ) = Σ_t φ(x_t, u_t)`).
//!
//! The thesis leaves M's scale, the sign and the start open (spec §3.10 item 9). Here the
//! deformation is scaled so that its largest entry is `magnitude`, the sign is `minus` (a
//! *cost* lowered on the corrected trajectory; `plus` is the printed eq. 5.51), θ starts at the
//! box's centre like the cutting plane, and is kept in the box Ω₀ (`project`).

use super::polytope::Polytope;
use super::{common_settings, Learner, RoundData, Session};
use nalgebra::{DMatrix, DVector};
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};

/// The `corrections.deformation` method plugin.
pub struct Deformation;

impl Method for Deformation {
    fn name(&self) -> &'static str {
        "corrections.deformation"
    }
    fn summary(&self) -> &'static str {
        "the baseline of thesis §5.5.3: a correction deforms the plan (ū = u + μM⁻¹ā), and θ follows the feature difference of the two trajectories (eq. 5.51)"
    }
    fn help(&self) -> &'static str {
        "Same task, box Ω₀, player and planner as `corrections` (its settings are shared). Each round deforms the \
         plan's controls by ū = u + δu, δu = M⁻¹ā scaled so that its largest entry is `magnitude` (M = AᵀA, A \
         the (T+1)×T first-difference matrix; the corrections of a round add), re-simulates the states, and steps \
         θ ← θ − α(φ(ξ̄) − φ(ξ)) (`sign = \"minus\"`, lowering the cost of the corrected trajectory) or + (`plus`, \
         eq. 5.51 as printed), with φ(ξ) = Σ_t φ(x_t, u_t) the trajectory's feature sums and α = `alpha`; \
         `project` keeps θ in Ω₀. Starts at the box's centre. Logs what `corrections` logs (no cut or volume) \
         and `feature_change_norm` = ‖φ(ξ̄) − φ(ξ)‖."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut out = common_settings();
        out.extend([
            SettingSpec::float("alpha", 6e-4, "step size α of eq. 5.51 (the thesis's best found)").at_least(0.0),
            SettingSpec::float("magnitude", 1.0, "largest entry of the control deformation δu = μM⁻¹ā").at_least(0.0),
            SettingSpec::choice("sign", &["minus", "plus"], "θ ← θ − α Δφ (`minus`, the corrected trajectory's cost lowered) or + (`plus`, eq. 5.51 as printed)"),
            SettingSpec::flag("project", true, "keep θ in the box Ω₀"),
        ]);
        out
    }
    fn needs_learned_params(&self) -> bool {
        true
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let session = Session::new(task, settings, ctx)?;
        let learner = Deformer {
            task,
            alpha: settings.float("alpha"),
            magnitude: settings.float("magnitude"),
            descend: settings.text("sign") == "minus",
            bounds: settings.flag("project").then(|| {
                (
                    settings.floats("lower").to_vec(),
                    settings.floats("upper").to_vec(),
                )
            }),
            centre: settings
                .floats("lower")
                .iter()
                .zip(settings.floats("upper"))
                .map(|(l, u)| 0.5 * (l + u))
                .collect(),
            smoothing: smoothing(task.horizon),
        };
        session.run(task, ctx, learner)
    }
}

/// `M⁻¹` for `M = AᵀA`, `A` the (T+1)×T first-difference matrix (`M` = tridiag(−1, 2, −1)).
fn smoothing(horizon: usize) -> DMatrix<f64> {
    let m = DMatrix::from_fn(horizon, horizon, |i, j| match i.abs_diff(j) {
        0 => 2.0,
        1 => -1.0,
        _ => 0.0,
    });
    m.cholesky()
        .expect("tridiag(−1, 2, −1) is positive definite")
        .inverse()
}

struct Deformer<'a> {
    task: &'a Task,
    alpha: f64,
    magnitude: f64,
    descend: bool,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
    centre: Vec<f64>,
    smoothing: DMatrix<f64>,
}

impl Deformer<'_> {
    /// `Σ_t φ(x_t, u_t)` of the learned weights' features along `(x, u)` at θ `params` (the
    /// cost is linear in them: `φ_i = c(θ + e_i) − c(θ)`).
    fn feature_sums(&self, params: &[f64], x: &[DVector<f64>], u: &[DVector<f64>]) -> DVector<f64> {
        let (task, model) = (self.task, self.task.model());
        let mut out = DVector::zeros(task.learn.len());
        for (t, (xt, ut)) in x.iter().zip(u).enumerate() {
            let s = task.disc.stage(t);
            let base = model.stage_cost(s, xt.as_slice(), ut.as_slice(), params);
            for (j, &i) in task.learn.iter().enumerate() {
                let mut p = params.to_vec();
                p[i] += 1.0;
                out[j] += model.stage_cost(s, xt.as_slice(), ut.as_slice(), &p) - base;
            }
        }
        out
    }
}

impl Learner for Deformer<'_> {
    type Signal = DVector<f64>;

    fn start(&mut self, _box0: &Polytope) -> Result<DVector<f64>, MethodError> {
        Ok(DVector::from_vec(self.centre.clone()))
    }

    fn interpret(
        &mut self,
        round: &RoundData,
        _names: &[String],
        ctx: &mut RunContext,
    ) -> Result<DVector<f64>, MethodError> {
        let traj = &round.plan.traj;
        let mut delta: Vec<DVector<f64>> = traj.u.iter().map(|u| u * 0.0).collect();
        for c in round.corrections {
            for (s, d) in delta.iter_mut().enumerate() {
                *d += &c.a * self.smoothing[(s, c.t)];
            }
        }
        let largest = delta.iter().map(|d| d.amax()).fold(0.0, f64::max);
        let scale = self.magnitude / largest.max(f64::MIN_POSITIVE);
        let corrected: Vec<DVector<f64>> = traj
            .u
            .iter()
            .zip(&delta)
            .map(|(u, d)| u + d * scale)
            .collect();
        let params = self.task.with_learned(round.theta.as_slice());
        let problem = self.task.problem(&self.task.x0[0], &params)?;
        let deformed = problem.rollout(&corrected)?;
        let change = self.feature_sums(&params, &deformed.x, &deformed.u)
            - self.feature_sums(&params, &traj.x, &traj.u);
        ctx.metric("feature_change_norm", round.k as u64, change.norm())?;
        Ok(change)
    }

    fn update(
        &mut self,
        theta: &mut [f64],
        change: DVector<f64>,
        _k: usize,
    ) -> Result<(), MethodError> {
        let sign = if self.descend { -1.0 } else { 1.0 };
        for (j, v) in theta.iter_mut().enumerate() {
            *v += sign * self.alpha * change[j];
            if let Some((lo, hi)) = &self.bounds {
                *v = v.clamp(lo[j], hi[j]);
            }
        }
        Ok(())
    }
}
