//! `baseline.inverse_kkt` (spec §8.1, thesis eq. 3.31): learn θ and the costates of every
//! demonstration by gradient descent on the squared PMP (KKT) residual of the demonstrations.

use super::{failed, trajectory_distance};
use crate::learning::{
    init_settings, initial_params, learn, settings, timed, Evaluation, Iteration, Optimizer, Plan,
};
use nalgebra::DVector;
use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{costates, solve, DdpOptions, Discretization, DynModel, Solution, Trajectory};
use rand_distr::{Distribution, StandardNormal};

/// The KKT residual of a set of demonstrations and its exact gradient.
#[derive(Clone, Debug)]
pub struct KktResidual {
    /// `Σ_demos [Σ_{t=t0}^{T−1} (‖λ_t − ∂H_t/∂x_t‖² + ‖∂H_t/∂u_t‖²) + ‖λ_T − ∂h/∂x_T‖²]`
    /// (the costate condition exists from t = 1; `t0` = 1, or 0 with the first input condition).
    pub value: f64,
    /// Gradient with respect to the learned parameters (in `learn` order).
    pub d_theta: DVector<f64>,
    /// Gradient with respect to the costates: `d_lambda[i][t − 1]` for `λ_t` of demo i.
    pub d_lambda: Vec<Vec<DVector<f64>>>,
}

/// Evaluates the residual on `demos` with parameters `params` (the full θ vector) and costates
/// `lambdas` (`lambdas[i][t − 1] = λ_t`, t = 1..T_i), differentiated with respect to the
/// parameters `learn` and the costates. `H_t = c(x_t, u_t) + λ_{t+1}ᵀ f(x_t, u_t)`; the
/// θ-gradient uses the exact mixed second derivatives `∂²H/∂x∂θ`, `∂²H/∂u∂θ`, `∂²h/∂x∂θ`.
#[allow(clippy::too_many_arguments)]
pub fn kkt_residual(
    model: &dyn DynModel,
    disc: &Discretization,
    params: &[f64],
    learn: &[usize],
    demos: &[Trajectory],
    lambdas: &[Vec<DVector<f64>>],
    first_input: bool,
) -> KktResidual {
    let r = learn.len();
    let mut value = 0.0;
    let mut d_theta = DVector::zeros(r);
    let mut d_lambda = Vec::with_capacity(demos.len());
    for (demo, lam) in demos.iter().zip(lambdas) {
        let horizon = demo.horizon();
        let n = demo.x[0].len();
        let mut g: Vec<DVector<f64>> = vec![DVector::zeros(n); horizon];
        let start = if first_input { 0 } else { 1 };
        for t in start..horizon {
            // λ_{t+1} = lam[t]; λ_t = lam[t − 1].
            let s = model.stage_derivs(
                disc,
                disc.stage(t),
                demo.x[t].as_slice(),
                demo.u[t].as_slice(),
                params,
                lam[t].as_slice(),
                learn,
            );
            let hu = &s.cu + s.fu.tr_mul(&lam[t]);
            value += hu.norm_squared();
            d_theta += s.hup.tr_mul(&hu) * 2.0;
            g[t] += &s.fu * &hu * 2.0;
            if t >= 1 {
                let a = &lam[t - 1] - (&s.cx + s.fx.tr_mul(&lam[t]));
                value += a.norm_squared();
                d_theta -= s.hxp.tr_mul(&a) * 2.0;
                g[t - 1] += &a * 2.0;
                g[t] -= &s.fx * &a * 2.0;
            }
        }
        let fin = model.final_derivs(demo.x[horizon].as_slice(), params, learn);
        let e = &lam[horizon - 1] - &fin.hx;
        value += e.norm_squared();
        d_theta -= fin.hxp.tr_mul(&e) * 2.0;
        g[horizon - 1] += &e * 2.0;
        d_lambda.push(g);
    }
    KktResidual {
        value,
        d_theta,
        d_lambda,
    }
}

/// `baseline.inverse_kkt`.
pub struct InverseKkt;

impl Method for InverseKkt {
    fn name(&self) -> &'static str {
        "baseline.inverse_kkt"
    }
    fn summary(&self) -> &'static str {
        "inverse KKT (IOC baseline, spec §8.1): gradient descent on the demonstrations' PMP residual over θ and the costates"
    }
    fn help(&self) -> &'static str {
        "Set-up (spec §8.1, reference code `*_inverseKKT.py`): decision variables are the learned parameters θ and \
         the costates λ_1..λ_T of every demonstration. Objective `kkt_residual` = Σ over demonstrations (a sum, as \
         the reference; not a mean) of Σ_{t=1}^{T−1} (‖λ_t − ∂H_t/∂x_t‖² + ‖∂H_t/∂u_t‖²) + ‖λ_T − ∂h/∂x_T‖², \
         H_t = c + λ_{t+1}ᵀ f, evaluated on the demonstration states and controls; the t = 0 input condition is \
         skipped as in the reference (`first_input = true` adds it). Exact gradient: the residual is linear in λ, \
         and its θ-gradient uses the engine's ∂²H/∂x∂θ, ∂²H/∂u∂θ and ∂²h/∂x∂θ. Update: the shared optimizer (plain \
         gradient descent by default, as the reference) on [θ; λ] with lr 1e-7 (reference cart-pole and quadrotor; \
         use 1e-6 for the arm), 10 000 iterations (reference; 20 000 for the quadrotor). \
         Initialization `start = \"truth_noise\"` (reference): θ_0 = θ* + noise and λ_0 = λ* + noise with \
         noise = noise_std·N(0,1) + noise_shift per entry (reference: 0.1·randn − 0.05), where λ* are the \
         demonstrations' costates from the backward PMP recursion at θ* (our stand-in for IPOPT's multipliers; \
         they agree at an optimum). `start = \"pdp\"`: θ_0 from the same `init` settings and random stream as \
         pdp.ioc (so the same seed starts both methods at the same θ_0), λ_0 the backward-recursion costates along \
         the demonstrations at θ_0 (no noise). \
         Logs at every iteration kkt_residual, grad_norm, theta/<name>, theta_error and time/iteration_ms (the \
         whole iteration); every `eval_every` iterations and at the first and last: loss = the imitation loss, mean \
         over demonstrations of ‖ξ_θ − ξ_d‖² (states and controls) with ξ_θ the engine's DDP solution from the \
         demonstration's x_0 over its horizon (warm-started from the previous evaluation; the first from zero \
         controls, as pdp.ioc), and time/eval_ms. Iterates of demonstration 0 (at evaluated iterations) and the \
         final solutions go to MCAP. A non-finite residual or a failed solve ends the run as failed at that \
         iteration, with its history kept."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(10000, 1e-7);
        s.extend([
            SettingSpec::choice(
                "start",
                &["truth_noise", "pdp"],
                "truth_noise: θ and λ at their true values plus noise (reference); pdp: θ_0 as pdp.ioc, λ_0 from the backward recursion at θ_0",
            ),
            SettingSpec::float("noise_std", 0.1, "standard deviation of the initial noise (start = truth_noise)").at_least(0.0),
            SettingSpec::float("noise_shift", -0.05, "mean of the initial noise (reference: −σ/2)"),
            SettingSpec::int("eval_every", 10, "solve the OC problems for the imitation loss every this many iterations (and at the first and last)").at_least(1.0),
            SettingSpec::flag("first_input", false, "also include the t = 0 input condition ‖∂H_0/∂u_0‖² (the reference skips it)"),
            SettingSpec::float("tolerance", 1e-9, "PMP residual tolerance of the evaluation solves").at_least(0.0),
        ]);
        s.extend(
            init_settings(0.45)
                .into_iter()
                .filter(|s| s.name != "gradient"),
        );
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
        let demos: Vec<Trajectory> = task.data.iter().map(|d| d.traj.clone()).collect();
        if demos.iter().any(|d| d.horizon() == 0) {
            return Err(failed("a demonstration has no controls"));
        }
        let first_input = settings.flag("first_input");
        let iterations = settings.count("iterations");
        let eval_every = settings.count("eval_every").max(1);
        let opts = DdpOptions {
            tolerance: settings.float("tolerance"),
            ..DdpOptions::default()
        };
        let r = task.learn.len();

        // Initial θ (learned entries) and costates.
        let truth: Vec<f64> = task.learn.iter().map(|&i| task.params[i]).collect();
        let (theta0, noisy) = match settings.text("start") {
            "pdp" => {
                let full = initial_params(&task.params, &task.learn, settings, ctx)?;
                (task.learn.iter().map(|&i| full[i]).collect(), false)
            }
            _ => (truth.clone(), true),
        };
        let lambda_at = task.with_learned(if noisy { &truth } else { &theta0 });
        let mut z = theta0;
        for (i, d) in demos.iter().enumerate() {
            let problem = task.problem_over(d.x[0].as_slice(), &lambda_at, d.horizon())?;
            let c = costates(&problem, d)
                .map_err(|e| failed(format!("costates of demonstration {i}: {e}")))?;
            for l in &c.lambda {
                z.extend(l.iter());
            }
        }
        if noisy {
            let (std, shift) = (settings.float("noise_std"), settings.float("noise_shift"));
            let mut rng = ctx.rng(11);
            for v in z.iter_mut() {
                let e: f64 = StandardNormal.sample(&mut rng);
                *v += std * e + shift;
            }
        }
        let unpack = |z: &[f64]| -> Vec<Vec<DVector<f64>>> {
            let mut off = r;
            demos
                .iter()
                .map(|d| {
                    let n = d.x[0].len();
                    (0..d.horizon())
                        .map(|_| {
                            let v = DVector::from_column_slice(&z[off..off + n]);
                            off += n;
                            v
                        })
                        .collect()
                })
                .collect()
        };
        // z = [θ; λ]: the plan names the learned θ; the costates are stepped with it.
        let plan = Plan::learned(task, iterations);
        let mut optimizer = Optimizer::new(settings, z.len());
        let mut warm: Vec<Option<Vec<DVector<f64>>>> = vec![None; demos.len()];
        let mut last: Vec<Solution> = Vec::new();
        let evaluate = |z: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let params = task.with_learned(&z[..r]);
            let lambdas = unpack(z);
            let res = kkt_residual(
                task.model(),
                &task.disc,
                &params,
                &task.learn,
                &demos,
                &lambdas,
                first_input,
            );
            let mut grad: Vec<f64> = res.d_theta.iter().copied().collect();
            for g in res.d_lambda.iter().flatten() {
                grad.extend(g.iter());
            }
            let e = Evaluation::unranked(grad).metric("kkt_residual", res.value);
            if !(k.is_multiple_of(eval_every) || it.last) {
                return Ok(e);
            }
            let (out, eval_ms) = timed(|| imitation(task, &params, &demos, &warm, &opts, k));
            let (loss, sols) = out?;
            if it.logs_iterate(ctx) {
                let s = &sols[0];
                let l = trajectory_distance(&s.traj, &demos[0]);
                ctx.trajectory(
                    Channel::Iterate,
                    it.step(),
                    &s.traj,
                    Some(&s.costate),
                    Some(s.cost),
                    Some(l),
                )?;
            }
            for (w, s) in warm.iter_mut().zip(&sols) {
                *w = Some(s.traj.u.clone());
            }
            last = sols;
            Ok(Evaluation {
                loss: Some(loss),
                ..e.metric("time/eval_ms", eval_ms)
            })
        };
        learn(ctx, &plan, z, evaluate, &mut optimizer)?;
        for (i, s) in last.iter().enumerate() {
            let l = trajectory_distance(&s.traj, &demos[i]);
            ctx.trajectory(
                Channel::Final,
                i as u64,
                &s.traj,
                Some(&s.costate),
                Some(s.cost),
                Some(l),
            )?;
        }
        Ok(())
    }
}

/// Mean imitation loss over the demonstrations with the OC solutions at `params`.
fn imitation(
    task: &Task,
    params: &[f64],
    demos: &[Trajectory],
    warm: &[Option<Vec<DVector<f64>>>],
    opts: &DdpOptions,
    k: usize,
) -> Result<(f64, Vec<Solution>), MethodError> {
    let mut sols = Vec::with_capacity(demos.len());
    let mut loss = 0.0;
    for (i, d) in demos.iter().enumerate() {
        let problem = task
            .problem_over(d.x[0].as_slice(), params, d.horizon())
            .map_err(|e| MethodError::at(k, e))?;
        let s = solve(&problem, warm[i].as_deref(), opts).map_err(|e| {
            MethodError::at(
                k,
                format!("OC solve of demonstration {i} for the imitation loss: {e}"),
            )
        })?;
        loss += trajectory_distance(&s.traj, d);
        sols.push(s);
    }
    Ok((loss / demos.len() as f64, sols))
}
