//! `oc.ddp` and `oc.ilqr`: plan with the engine's solver from each initial state of the task
//! at the environment's true parameters.

use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{solve_observed, BestIterate, DdpOptions, Hessian};
use std::time::Instant;

/// The optimal-control solver as a method: DDP (exact Hessian) or iLQR (Gauss–Newton).
pub struct OcSolve {
    name: &'static str,
    hessian: Hessian,
}

impl OcSolve {
    /// Differential dynamic programming.
    pub const DDP: Self = Self {
        name: "oc.ddp",
        hessian: Hessian::Exact,
    };
    /// Iterative LQR (the thesis's planning baseline).
    pub const ILQR: Self = Self {
        name: "oc.ilqr",
        hessian: Hessian::GaussNewton,
    };
}

impl Method for OcSolve {
    fn name(&self) -> &'static str {
        self.name
    }
    fn summary(&self) -> &'static str {
        match self.hessian {
            Hessian::Exact => "plan with DDP (second order) from each initial state; certifies the PMP residual",
            Hessian::GaussNewton => "plan with iLQR (Gauss–Newton DDP) from each initial state; certifies the PMP residual",
        }
    }
    fn help(&self) -> &'static str {
        "Solves min Σ c(x,u,θ*) + h(x_T,θ*) from every initial state of the env entry (x0), with \
         backtracking line search and adaptive regularization, until the scaled PMP residual \
         max_t ‖∂H_t/∂u_t‖∞ is below `tolerance`. Logs per solve i the metrics solve<i>/cost and \
         solve<i>/residual at every iteration, and loss = solve0/cost at every iteration (the planning \
         leaderboard's metric, comparable with pdp.control's control cost from the same single x0), and at step 0 the totals cost (sum over initial \
         states), pmp_residual (max), iterations (sum) and time/solve_ms. Iterates of solve 0 \
         and every final trajectory (with costates) go to the MCAP log."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::int("max_iterations", 1000, "iteration cap of each solve").at_least(0.0),
            SettingSpec::float(
                "tolerance",
                1e-9,
                "stop when the scaled PMP residual is at most this",
            )
            .at_least(0.0),
        ]
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let opts = DdpOptions {
            hessian: self.hessian,
            max_iterations: settings.count("max_iterations"),
            tolerance: settings.float("tolerance"),
            ..DdpOptions::default()
        };
        let (mut total_cost, mut worst, mut iterations, mut millis) = (0.0, 0.0_f64, 0.0, 0.0);
        for (i, x0) in task.x0.iter().enumerate() {
            ctx.check_cancel()?;
            let problem = task.problem(x0, &task.params)?;
            let started = Instant::now();
            let mut log_error = None;
            let cost_name = format!("solve{i}/cost");
            let res_name = format!("solve{i}/residual");
            let guess = task.env.cold_start(&task.params, task.horizon);
            let mut best = BestIterate::default();
            let solved = solve_observed(&problem, guess.as_deref(), &opts, &mut |it| {
                best.observe(it);
                let step = it.iteration as u64;
                // Solve 0's cost is also `loss`, so the planner sits on the same leaderboard as
                // pdp.control (whose loss is the control cost) on a one-x0 task.
                let logged = ctx
                    .metrics(step, &[(&cost_name, it.cost), (&res_name, it.residual)])
                    .and_then(|_| match i {
                        0 => ctx.metric("loss", step, it.cost),
                        _ => Ok(()),
                    })
                    .and_then(|_| match i == 0 && ctx.log_iterate(it.iteration, false) {
                        true => ctx.trajectory(
                            Channel::Iterate,
                            step,
                            it.traj,
                            None,
                            Some(it.cost),
                            None,
                        ),
                        false => Ok(()),
                    });
                ctx.progress(step, opts.max_iterations as u64, it.cost);
                if let Err(e) = logged {
                    log_error.get_or_insert(e);
                }
            });
            if let Some(e) = log_error {
                return Err(e);
            }
            let sol = match solved {
                Ok(sol) => sol,
                Err(e) => {
                    // A stalled solve leaves its best iterate to look at.
                    let traj = best.traj.as_ref().expect("a solve shows its first iterate");
                    ctx.trajectory(Channel::Final, i as u64, traj, None, Some(best.cost), None)?;
                    return Err(MethodError::Failed {
                        iteration: None,
                        reason: format!(
                            "solve {i} (x0 = {x0:?}): {e}; its best iterate (iteration {}, cost {:.6}, PMP residual {:.2e}) is logged as final trajectory {i}",
                            best.iteration, best.cost, best.residual
                        ),
                    });
                }
            };
            millis += started.elapsed().as_secs_f64() * 1e3;
            // The last iterate always goes to the log (the observer did not know it was last).
            if i == 0 && !ctx.log_iterate(sol.iterations, false) {
                ctx.trajectory(
                    Channel::Iterate,
                    sol.iterations as u64,
                    &sol.traj,
                    None,
                    Some(sol.cost),
                    None,
                )?;
            }
            ctx.trajectory(
                Channel::Final,
                i as u64,
                &sol.traj,
                Some(&sol.costate),
                Some(sol.cost),
                None,
            )?;
            total_cost += sol.cost;
            worst = worst.max(sol.pmp_residual);
            iterations += sol.iterations as f64;
        }
        ctx.metrics(
            0,
            &[
                ("cost", total_cost),
                ("pmp_residual", worst),
                ("iterations", iterations),
                ("time/solve_ms", millis),
            ],
        )
    }
}
