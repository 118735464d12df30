//! `ioc.predict` — on-the-fly motion prediction of thesis §2.6.2 (E14): learn the weights
//! from the beginning of a motion by Algorithm 1, then predict the rest by solving the forward
//! problem to the motion's known goal with them (eq. 2.110), and score the prediction
//! (eq. 2.111).

use super::incremental::{rank_test, rank_test_settings};
use super::{
    common_settings, demo, failed, form, record_weights, solver, true_weights, weight_error,
    Jacobians,
};
use nalgebra::DVector;
use oclab_core::store::ParamKind;
use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{solve_fixed_end, DdpOptions, FixedEndOptions, Trajectory};

/// `ioc.predict`.
pub struct IocPredict;

impl Method for IocPredict {
    fn name(&self) -> &'static str {
        "ioc.predict"
    }
    fn summary(&self) -> &'static str {
        "on-the-fly motion prediction (thesis §2.6.2): weights from the shortest identifying start of a motion (Algorithm 1 at t = 0), then the rest of the motion predicted by the forward problem to its known goal"
    }
    fn help(&self) -> &'static str {
        "Features: the learned parameters (as ioc.recovery). Stage 1: H(0, l) grows from l = 1 until the rank test \
         passes (κ ≥ `gamma`, thesis γ = 4; or `accept = \"rank\"` for noise-free data) within `max_length`; \
         T_c = l_min(0) and ω̂ the weight solve (Σω̂ = 1). Stage 2 (eq. 2.110): from the observed x_{T_c}, the \
         fixed-end problem to the data's final state x_T (the known goal) over the known remaining horizon \
         T − T_c, with θ* except the learned weights, which are ω̂, solved to `tolerance`. Logs at step 0: \
         `l_min` (T_c), `kappa`, `observed_fraction` (T_c/T), `prediction_error` (eq. 2.111: \
         Σ_{k=T_c}^{T} ‖x̂_k − x_k‖ / (T − T_c), the full state), `weight_error` (eq. 2.55) and \
         `theta/<feature>`; per step k ≥ T_c `prediction_gap` = ‖x̂_k − x_k‖. The final trajectory (MCAP \
         `/final`) is the observed start followed by the prediction, for replay beside the data."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = vec![
            SettingSpec::int(
                "max_length",
                0,
                "the longest observed start tried (0: the whole motion but its last step)",
            )
            .at_least(0.0),
            SettingSpec::float(
                "tolerance",
                1e-10,
                "the prediction solve's tolerance (as the data's)",
            )
            .at_least(0.0),
        ];
        s.extend(rank_test_settings(4.0));
        s.extend(common_settings());
        s
    }
    fn needs_data(&self) -> bool {
        true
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
        let traj = demo(task, settings)?;
        let horizon = traj.u.len();
        let names = task.learned_names();
        let r = names.len();
        let m = traj.u[0].len();
        let test = rank_test(settings)?;
        // Leave at least one step to predict.
        let longest = match settings.count("max_length") {
            0 => horizon - 1,
            l => l.min(horizon - 1),
        };
        let jacobians = Jacobians::new(task.model(), &task.disc, &task.params, &task.learn, traj);
        let growth = jacobians.growth(0, form(settings)).up_to(longest);
        let (observed, kappa, h) = test.first_accepted(growth, m).map_err(|best| {
            failed(format!(
                "no start of the motion up to {longest} steps identifies the weights (largest κ {best:.3e} < γ = {}): lower gamma, or observe more",
                test.gamma
            ))
        })?;
        let omega = solver(settings).solve(&h.matrix(), r).map_err(|why| {
            failed(format!(
                "the weight solve on the first {observed} steps: {why}"
            ))
        })?;

        // Stage 2: the rest of the motion from x_{T_c} to the known goal x_T.
        let theta = task.with_learned(omega.as_slice());
        let start = traj.x[observed].as_slice();
        let goal = traj.x[horizon].as_slice();
        let problem = task
            .problem_over(start, &theta, horizon - observed)
            .map_err(|e| failed(format!("the prediction problem: {e}")))?;
        let opts = DdpOptions {
            tolerance: settings.float("tolerance"),
            ..DdpOptions::default()
        };
        let guess = task.env.cold_start(&theta, horizon - observed);
        let predicted = solve_fixed_end(
            &problem,
            goal,
            guess.as_deref(),
            &opts,
            &FixedEndOptions::default(),
        )
        .map_err(|e| {
            failed(format!(
                "the prediction from x_{observed} with the learned weights {:?} did not solve: {e}",
                omega.as_slice()
            ))
        })?
        .solution
        .traj;

        // Eq. 2.111: the T − T_c + 1 gaps k = T_c … T, divided by T − T_c.
        let mut total = 0.0;
        for (k, x) in predicted.x.iter().enumerate() {
            let gap = (x - &traj.x[observed + k]).norm();
            total += gap;
            ctx.metric("prediction_gap", (observed + k) as u64, gap)?;
        }
        let error = total / (horizon - observed) as f64;
        let truth = true_weights(task);
        ctx.metrics(
            0,
            &[
                ("l_min", observed as f64),
                ("kappa", kappa),
                ("observed_fraction", observed as f64 / horizon as f64),
                ("prediction_error", error),
                ("weight_error", weight_error(&omega, &truth, true)),
            ],
        )?;
        for (name, v) in names.iter().zip(omega.iter()) {
            ctx.metric(&format!("theta/{name}"), 0, *v)?;
        }
        record_weights(ctx, ParamKind::Final, task, omega.as_slice())?;
        let whole = Trajectory {
            x: traj.x[..observed]
                .iter()
                .chain(&predicted.x)
                .cloned()
                .collect(),
            u: traj.u[..observed]
                .iter()
                .chain(&predicted.u)
                .cloned()
                .collect::<Vec<DVector<f64>>>(),
        };
        ctx.trajectory(Channel::Final, 0, &whole, None, None, None)?;
        ctx.stopped(&format!(
            "weights from the first {observed} of {horizon} steps ({:.1} %), κ = {kappa:.3e}; prediction error (2.111) {error:.4e}",
            100.0 * observed as f64 / horizon as f64
        ))?;
        Ok(())
    }
}
