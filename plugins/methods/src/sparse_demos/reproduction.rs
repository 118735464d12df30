//! A learned motion reproduced over a new duration (thesis Fig. 4.6: trained on T = 1 s,
//! reproduced on T = 2 s), beside the optimal motion under the environment's θ* over the same
//! duration.

use nalgebra::DVector;
use oclab_core::{MethodError, RunContext, Task};
use oclab_oc::{solve, DdpOptions, DynObservation};

/// The observation along the optimal trajectory under θ* over a new horizon.
pub struct Reproduction {
    /// Steps of the new horizon (of the task's dt).
    pub horizon: usize,
    names: Vec<String>,
    truth: Vec<DVector<f64>>,
}

impl Reproduction {
    /// Solves θ* = the task's parameters over `horizon` steps.
    pub fn new(
        task: &Task,
        observation: &dyn DynObservation,
        horizon: usize,
        opts: &DdpOptions,
    ) -> Result<Self, String> {
        let truth = observed_over(task, observation, &task.params, horizon, opts)
            .map_err(|e| format!("the optimal trajectory under θ* over {horizon} steps: {e}"))?;
        Ok(Self {
            horizon,
            names: observation.names(),
            truth,
        })
    }

    /// The node times `τ_k = k·dt`, k = 0..=horizon, on the demonstration's axis.
    pub fn times(&self, dt: f64) -> Vec<f64> {
        (0..=self.horizon).map(|k| k as f64 * dt).collect()
    }

    /// Logs `reproduced` (one observation per node) beside θ*'s as the series
    /// `reproduced/<name>` and `truth/<name>` (step = node), and their distance:
    /// `reproduction_error` (root mean square over the nodes of ‖ŷ − y*‖) and
    /// `reproduction_max_error`.
    pub fn log(
        &self,
        ctx: &mut RunContext,
        reproduced: &[DVector<f64>],
    ) -> Result<(), MethodError> {
        let mut sum = 0.0;
        let mut worst = 0.0_f64;
        for (k, (y, star)) in reproduced.iter().zip(&self.truth).enumerate() {
            for (i, name) in self.names.iter().enumerate() {
                ctx.metric(&format!("reproduced/{name}"), k as u64, y[i])?;
                ctx.metric(&format!("truth/{name}"), k as u64, star[i])?;
            }
            let miss = (y - star).norm();
            sum += miss * miss;
            worst = worst.max(miss);
        }
        ctx.metric(
            "reproduction_error",
            0,
            (sum / self.truth.len() as f64).sqrt(),
        )?;
        ctx.metric("reproduction_max_error", 0, worst)?;
        Ok(())
    }
}

/// `g(x_k, θ)` at the nodes of the optimal trajectory under `params` over `horizon` steps.
pub fn observed_over(
    task: &Task,
    observation: &dyn DynObservation,
    params: &[f64],
    horizon: usize,
    opts: &DdpOptions,
) -> Result<Vec<DVector<f64>>, String> {
    let problem = task
        .problem_over(task.x0[0].as_slice(), params, horizon)
        .map_err(|e| e.to_string())?;
    let cold = task.env.cold_start(params, horizon);
    let sol = solve(&problem, cold.as_deref(), opts).map_err(|e| e.to_string())?;
    Ok(sol
        .traj
        .x
        .iter()
        .map(|x| observation.observe(x.as_slice(), params))
        .collect())
}
