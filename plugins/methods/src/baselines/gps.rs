//! `baseline.gps` (spec §8.7; reference `ControlTools.GuidePS`): deterministic guided policy
//! search. Each iteration optimizes a trajectory under a penalty that pulls it to the policy,
//! fits the policy to that trajectory, and raises the multipliers of `π_w(x_t) = u_t`.

use super::{failed, init_normal, init_uniform, layer_sizes, policy_rollout};
use super::{Activation, Net};
use crate::learning::{
    learn, settings as learning_settings, Evaluation, Iteration, Optimizer, Plan, Stepped,
};
use nalgebra::{DMatrix, DVector};
use num_dual::{Derivative, Dual2SVec64};
use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{
    solve, DdpOptions, Discretization, DynModel, DynPolicy, FinalDerivs, ModelInfo, Problem,
    Scalar, Stage, StageDerivs, StageJacobian, Trajectory,
};
use std::time::Instant;

/// GPS step 1 as a model: the environment's model with the stage cost
/// `c(x, u) + λ_tᵀ(π_w(x) − u) + ρ‖π_w(x) − u‖²` at stage t, the policy parameters w fixed.
/// Its derivatives are the environment's plus the exact gradient and Hessian of the penalty
/// (second-order dual numbers over (x, u)).
pub struct Guided<'a> {
    inner: &'a dyn DynModel,
    net: &'a Net,
    w: &'a [f64],
    lambda: &'a [DVector<f64>],
    rho: f64,
}

impl<'a> Guided<'a> {
    /// The guided model of `inner` for policy `net` with parameters `w`, multipliers `lambda`
    /// (one per step) and penalty weight `rho`.
    pub fn new(
        inner: &'a dyn DynModel,
        net: &'a Net,
        w: &'a [f64],
        lambda: &'a [DVector<f64>],
        rho: f64,
    ) -> Self {
        Self {
            inner,
            net,
            w,
            lambda,
            rho,
        }
    }

    /// The multipliers of stage `s` (the last ones beyond the horizon they were made for).
    fn multipliers(&self, s: Stage) -> &DVector<f64> {
        &self.lambda[s.index.min(self.lambda.len().saturating_sub(1))]
    }

    /// `λ_tᵀ(π_w(x) − u) + ρ‖π_w(x) − u‖²` at stage `s`.
    pub fn penalty<D: Scalar>(&self, s: Stage, x: &[D], u: &[D]) -> D {
        let w: Vec<D> = self.w.iter().map(|&v| D::from(v)).collect();
        let pi = self.net.forward(x, &w);
        let lam = self.multipliers(s);
        let mut sum = D::from(0.0);
        for k in 0..u.len() {
            let d = pi[k] - u[k];
            sum += d * lam[k] + d * d * self.rho;
        }
        sum
    }

    /// The penalty's value, gradient and Hessian over `z = (x, u)`.
    fn penalty_derivs(&self, s: Stage, x: &[f64], u: &[f64]) -> (f64, DVector<f64>, DMatrix<f64>) {
        let size = x.len() + u.len();
        macro_rules! go {
            ($($k:literal),*) => {{
                $( if size <= $k { return self.penalty_second::<$k>(s, x, u); } )*
                panic!("n + m = {size} is beyond the GPS model's 64 directions")
            }};
        }
        go!(4, 8, 16, 32, 64)
    }

    fn penalty_second<const K: usize>(
        &self,
        s: Stage,
        x: &[f64],
        u: &[f64],
    ) -> (f64, DVector<f64>, DMatrix<f64>) {
        let nm = x.len() + u.len();
        let z: Vec<Dual2SVec64<K>> = x
            .iter()
            .chain(u)
            .enumerate()
            .map(|(i, &v)| Dual2SVec64::<K>::from_re(v).derivative(i))
            .collect();
        let e = self.penalty(s, &z[..x.len()], &z[x.len()..]);
        let mut g = DVector::zeros(nm);
        if let Derivative(Some(v)) = &e.v1 {
            g.copy_from_slice(&v.as_slice()[..nm]);
        }
        let h = match &e.v2 {
            Derivative(Some(h)) => DMatrix::from_column_slice(K, K, h.as_slice())
                .view((0, 0), (nm, nm))
                .into_owned(),
            Derivative(None) => DMatrix::zeros(nm, nm),
        };
        (e.re, g, h)
    }
}

impl DynModel for Guided<'_> {
    fn info(&self) -> &ModelInfo {
        self.inner.info()
    }
    fn dynamics(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        self.inner.dynamics(s, x, u, p)
    }
    fn step(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
    ) -> DVector<f64> {
        self.inner.step(disc, s, x, u, p)
    }
    fn stage_cost(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> f64 {
        self.inner.stage_cost(s, x, u, p) + self.penalty(s, x, u)
    }
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64 {
        self.inner.final_cost(x, p)
    }
    fn stage_derivs(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        lam_next: &[f64],
        wrt: &[usize],
    ) -> StageDerivs {
        let d = self.inner.stage_derivs(disc, s, x, u, p, lam_next, wrt);
        let (e, g, h) = self.penalty_derivs(s, x, u);
        let (n, m) = (x.len(), u.len());
        StageDerivs {
            cost: d.cost + e,
            cx: d.cx + g.rows(0, n),
            cu: d.cu + g.rows(n, m),
            hxx: d.hxx + h.view((0, 0), (n, n)),
            hxu: d.hxu + h.view((0, n), (n, m)),
            huu: d.huu + h.view((n, n), (m, m)),
            ..d
        }
    }
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
        self.inner.final_derivs(x, p, wrt)
    }
    fn stage_jacobian(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        wrt: &[usize],
    ) -> StageJacobian {
        let d = self.inner.stage_jacobian(disc, s, x, u, p, wrt);
        let (e, g, _) = self.penalty_derivs(s, x, u);
        let (n, m) = (x.len(), u.len());
        StageJacobian {
            cost: d.cost + e,
            cx: d.cx + g.rows(0, n),
            cu: d.cu + g.rows(n, m),
            ..d
        }
    }
}

/// The supervised objective of GPS step 2 over the trajectories `trajs` (one per initial
/// state) with multipliers `lambdas`: `Σ_i Σ_t λ_tᵀ d_t + ρ‖d_t‖²`, `d_t = π_w(x_t) − u_t`,
/// and its exact gradient.
pub fn policy_objective(
    net: &Net,
    w: &[f64],
    trajs: &[Trajectory],
    lambdas: &[Vec<DVector<f64>>],
    rho: f64,
) -> (f64, Vec<f64>) {
    let mut value = 0.0;
    let mut grad = vec![0.0; w.len()];
    for (tr, lam) in trajs.iter().zip(lambdas) {
        for (t, u) in tr.u.iter().enumerate() {
            let tape = net.forward_tape(tr.x[t].as_slice(), w);
            let mut bar = vec![0.0; u.len()];
            for k in 0..u.len() {
                let d = tape.output[k] - u[k];
                value += lam[t][k] * d + rho * d * d;
                bar[k] = lam[t][k] + 2.0 * rho * d;
            }
            net.backward(&tape, w, &bar, &mut grad);
        }
    }
    (value, grad)
}

/// Minimizes [`policy_objective`] from `w` by Levenberg–Marquardt on its least-squares form
/// `ρ Σ ‖d_t + λ_t/(2ρ)‖² − Σ ‖λ_t‖²/(4ρ)` (at most `steps` accepted or rejected steps).
fn fit_gauss_newton(
    net: &Net,
    w: &mut [f64],
    trajs: &[Trajectory],
    lambdas: &[Vec<DVector<f64>>],
    rho: f64,
    steps: usize,
) {
    let p = w.len();
    let mut value = policy_objective(net, w, trajs, lambdas, rho).0;
    let mut mu: Option<f64> = None;
    for _ in 0..steps {
        // Residuals r = d + λ/(2ρ) and their Jacobian ∂π/∂w, stacked over steps and controls.
        let mut jtj = DMatrix::<f64>::zeros(p, p);
        let mut jtr = DVector::<f64>::zeros(p);
        for (tr, lam) in trajs.iter().zip(lambdas) {
            for (t, u) in tr.u.iter().enumerate() {
                let pj = DynPolicy::jacobian(net, t, tr.x[t].as_slice(), w);
                let r = &pj.u - u + &lam[t] / (2.0 * rho);
                jtj += pj.up.tr_mul(&pj.up);
                jtr += pj.up.tr_mul(&r);
            }
        }
        if jtr.norm() <= 1e-14 * (1.0 + value.abs()) {
            return;
        }
        let scale = (jtj.trace() / p as f64).max(1e-12);
        let mut damping = mu.unwrap_or(1e-3 * scale);
        loop {
            let mut a = jtj.clone();
            for i in 0..p {
                a[(i, i)] += damping;
            }
            let Some(chol) = a.cholesky() else {
                damping *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-&jtr));
            let trial: Vec<f64> = w.iter().zip(delta.iter()).map(|(a, b)| a + b).collect();
            let v = policy_objective(net, &trial, trajs, lambdas, rho).0;
            if v.is_finite() && v < value {
                let gain = value - v;
                w.copy_from_slice(&trial);
                value = v;
                mu = Some((damping / 3.0).max(1e-12 * scale));
                if gain <= 1e-15 * (1.0 + value.abs()) {
                    return;
                }
                break;
            }
            damping *= 10.0;
            if damping > 1e12 * scale {
                return;
            }
        }
    }
}

/// Writes the policy's rollout from x0 0 as iterate `k` (when the log stride says so).
fn log_rollout(
    ctx: &mut RunContext,
    it: Iteration,
    rolls: &[(Trajectory, f64)],
) -> Result<(), MethodError> {
    if !it.logs_iterate(ctx) {
        return Ok(());
    }
    let (traj, cost) = &rolls[0];
    ctx.trajectory(
        Channel::Iterate,
        it.step(),
        traj,
        None,
        Some(*cost),
        Some(*cost),
    )
}

/// `baseline.gps`.
pub struct Gps;

impl Method for Gps {
    fn name(&self) -> &'static str {
        "baseline.gps"
    }
    fn summary(&self) -> &'static str {
        "deterministic guided policy search (control baseline, spec §8.7): trajectory optimization with a policy penalty, supervised policy fit, dual ascent"
    }
    fn help(&self) -> &'static str {
        "Set-up (spec §8.7, §7.5; reference `ControlTools.GuidePS`), per iteration and for every initial state: \
         (1) trajectory optimization of Σ_t [c(x_t,u_t) + λ_tᵀ(π_w(x_t) − u_t) + ρ‖π_w(x_t) − u_t‖²] + h(x_T) \
         with w fixed, solved by the engine's DDP on a wrapper model (the environment's model plus the penalty, read at \
         each stage's index; exact penalty gradient and Hessian by dual numbers), warm-started from the \
         previous iteration's controls (the first from the initial policy's rollout; the reference starts IPOPT \
         from zeros); (2) supervised policy fit min_w Σ_t [λ_tᵀ(π_w(x_t) − u_t) + ρ‖π_w(x_t) − u_t‖²] on that \
         trajectory, warm from the previous w: `policy_solver = \"gauss_newton\"` (default) runs up to \
         policy_steps Levenberg–Marquardt steps on its least-squares form, our stand-in for the reference's \
         IPOPT solve to optimality; `gradient` takes policy_steps steps of the shared optimizer at `lr`; (3) dual \
         ascent λ_t ← λ_t + dual_lr·(π_w(x_t) − u_t) with the new w; (4) loss = the control cost Σ c + h of \
         rolling π_w out through the true dynamics (mean over initial states). Step 0 logs the initial \
         policy's loss, step k the loss after k iterations; steps 1–3 of the iteration from step k's \
         policy log their metrics at step k. Defaults: ρ = 200 (reference cart-pole; 1000 for the \
         arm), λ_0 = 1 (reference), dual_lr 1e-6 (the thesis's \"most stable\" value; the reference's saved runs \
         use 1e-4…1e-5 on the cart-pole and 1e-5…1e-7 on the arm), 1000 iterations, policy n–n–n–m \
         (hidden_layers 2 of width n: PDP's control default and the reference's cart-pole GPS; the arm uses \
         hidden_layers = 1), w_0 ~ U(0, 1) (reference). `activation = \"tanh\"` (default) trains the thesis's \
         tanh network, the same family as pdp.control; the reference's GuidePS network has no activation at all \
         (`a = (a)`), available as `linear`. Control bounds of the task are not applied (neither the policy \
         rollout nor the reference applies them). Logs loss, traj_cost (cost c + h of the optimized \
         trajectories), gps_objective (their penalized cost), policy_objective (after the fit), \
         constraint_violation (RMS of ‖π_w(x_t) − u_t‖ after the fit), lambda_rms, solver_iterations, \
         time/iteration_ms (the whole iteration) and time/eval_ms (step 4); at the end oc_optimum (DDP from each x_0) and \
         optimality_gap = (loss − optimum)/|optimum|, as pdp.control. Policy rollouts from x0 0 go to MCAP as \
         iterates, the final rollouts as final. A failed trajectory optimization or a non-finite loss ends the \
         run as failed at that iteration, with its history kept."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = learning_settings(1000, 1e-3);
        s[0].help = "GPS iterations";
        s[1].help = "learning rate of the `gradient` policy solver";
        s[2].help = "optimizer of the `gradient` policy solver";
        s.extend([
            SettingSpec::float("rho", 200.0, "penalty weight ρ (reference: 200 cart-pole, 1000 arm)"),
            SettingSpec::float("dual_lr", 1e-6, "dual ascent step η on the multipliers (thesis 1e-6)").at_least(0.0),
            SettingSpec::float("lambda_init", 1.0, "initial multipliers λ_0 (reference: 1)"),
            SettingSpec::int("hidden_layers", 2, "hidden layers of the policy (reference: 2 cart-pole, 1 arm)").at_least(0.0),
            SettingSpec::int("hidden_width", 0, "width of each hidden layer (0: n)").at_least(0.0),
            SettingSpec::choice("activation", &["tanh", "linear"], "hidden activation: tanh (thesis) or none (the reference's GuidePS)"),
            SettingSpec::choice("init", &["uniform01", "normal"], "w_0 ~ U(0, 1) (reference) or N(0, init_std²)"),
            SettingSpec::float("init_std", 1.0, "standard deviation of the `normal` initialization").at_least(0.0),
            SettingSpec::choice("policy_solver", &["gauss_newton", "gradient"], "supervised fit: Levenberg–Marquardt (stand-in for the reference's IPOPT) or gradient steps"),
            SettingSpec::int("policy_steps", 20, "steps of the supervised fit per iteration").at_least(0.0),
            SettingSpec::float("tolerance", 1e-9, "PMP residual tolerance of the trajectory optimization").at_least(0.0),
            SettingSpec::int("max_solver_iterations", 500, "iteration cap of each trajectory optimization").at_least(0.0),
        ]);
        s
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let info = task.model().info();
        let (n, m, horizon) = (info.n(), info.m(), task.horizon);
        let sizes = layer_sizes(
            n,
            settings.count("hidden_layers"),
            settings.count("hidden_width"),
            n,
            m,
        );
        let activation = match settings.text("activation") {
            "linear" => Activation::Linear,
            _ => Activation::Tanh,
        };
        let net = Net::new(sizes, activation);
        let mut rng = ctx.rng(15);
        let start = match settings.text("init") {
            "normal" => init_normal(&mut rng, net.param_count(), settings.float("init_std"))?,
            _ => init_uniform(&mut rng, net.param_count(), 0.0, 1.0),
        };
        let rho = settings.float("rho");
        let dual_lr = settings.float("dual_lr");
        let gradient_solver = settings.text("policy_solver") == "gradient";
        let policy_steps = settings.count("policy_steps");
        let opts = DdpOptions {
            tolerance: settings.float("tolerance"),
            max_iterations: settings.count("max_solver_iterations"),
            ..DdpOptions::default()
        };
        let iterations = settings.count("iterations");
        let problems = task
            .x0
            .iter()
            .map(|x0| task.problem(x0, &task.params))
            .collect::<Result<Vec<_>, _>>()?;
        let count = problems.len() as f64;
        let mut lambdas: Vec<Vec<DVector<f64>>> =
            vec![
                vec![DVector::from_element(m, settings.float("lambda_init")); horizon];
                problems.len()
            ];
        let plan = Plan::numbered(iterations, start.len());
        let mut opt = Optimizer::new(settings, start.len());

        // (4) The evaluation: the policy's rollouts and their mean control cost; their controls
        // are the signal, from which the first trajectory optimizations start.
        let mut rolls: Vec<(Trajectory, f64)> = Vec::new();
        let evaluate = |w: &[f64], it: Iteration, ctx: &mut RunContext| {
            let started = Instant::now();
            rolls.clear();
            let mut total = 0.0;
            for (i, p) in problems.iter().enumerate() {
                let (traj, cost) = policy_rollout(p, &net, w).map_err(|e| {
                    MethodError::at(it.index, format!("rollout of the policy from x0 {i}: {e}"))
                })?;
                total += cost;
                rolls.push((traj, cost));
            }
            log_rollout(ctx, it, &rolls)?;
            let controls: Vec<Vec<DVector<f64>>> = rolls.iter().map(|(t, _)| t.u.clone()).collect();
            let eval_ms = started.elapsed().as_secs_f64() * 1e3;
            Ok(Evaluation::ranked(total / count, controls).metric("time/eval_ms", eval_ms))
        };
        // Steps (1)–(3).
        let mut warm: Vec<Vec<DVector<f64>>> = Vec::new();
        let mut step = |w: &mut [f64], rollout_controls: Vec<Vec<DVector<f64>>>, k: usize| {
            if warm.is_empty() {
                warm = rollout_controls;
            }
            // (1) Trajectory optimization against the current policy and multipliers.
            let (mut traj_cost, mut objective, mut solver_iterations) = (0.0, 0.0, 0.0);
            let mut trajs = Vec::with_capacity(problems.len());
            for (i, p) in problems.iter().enumerate() {
                let guided = Guided::new(task.model(), &net, w, &lambdas[i], rho);
                let x0: Vec<f64> = p.x0.iter().copied().collect();
                let gp = Problem::new(&guided, task.disc, task.params.clone(), x0, horizon)?;
                let sol = solve(&gp, Some(&warm[i]), &opts).map_err(|e| {
                    MethodError::at(k, format!("trajectory optimization from x0 {i}: {e}"))
                })?;
                traj_cost += p.cost(&sol.traj);
                objective += sol.cost;
                solver_iterations += sol.iterations as f64;
                warm[i] = sol.traj.u.clone();
                trajs.push(sol.traj);
            }
            // (2) Supervised policy fit on those trajectories.
            if gradient_solver {
                for _ in 0..policy_steps {
                    let (_, g) = policy_objective(&net, w, &trajs, &lambdas, rho);
                    opt.update(w, &g);
                }
            } else {
                fit_gauss_newton(&net, w, &trajs, &lambdas, rho, policy_steps);
            }
            let (policy_value, _) = policy_objective(&net, w, &trajs, &lambdas, rho);
            // (3) Dual ascent on the multipliers of π_w(x_t) = u_t.
            let (mut violation, mut lam_sq, mut pairs) = (0.0, 0.0, 0.0);
            for (tr, lam) in trajs.iter().zip(lambdas.iter_mut()) {
                for (t, u) in tr.u.iter().enumerate() {
                    let d = DVector::from_vec(net.forward(tr.x[t].as_slice(), w)) - u;
                    violation += d.norm_squared();
                    lam[t] += &d * dual_lr;
                    lam_sq += lam[t].norm_squared();
                    pairs += 1.0;
                }
            }
            Ok(Stepped {
                metrics: vec![
                    ("traj_cost", traj_cost / count),
                    ("gps_objective", objective / count),
                    ("policy_objective", policy_value / count),
                    ("constraint_violation", (violation / pairs).sqrt()),
                    ("lambda_rms", (lam_sq / (pairs * m as f64)).sqrt()),
                    ("solver_iterations", solver_iterations),
                ],
                done: None,
            })
        };
        learn(ctx, &plan, start, evaluate, &mut step)?;
        let (mut optimum, mut achieved) = (0.0, 0.0);
        for (i, ((traj, cost), p)) in rolls.iter().zip(&problems).enumerate() {
            ctx.trajectory(
                Channel::Final,
                i as u64,
                traj,
                None,
                Some(*cost),
                Some(*cost),
            )?;
            let sol = solve(p, None, &DdpOptions::default())
                .map_err(|e| failed(format!("reference optimum from x0 {i}: {e}")))?;
            optimum += sol.cost;
            achieved += cost;
        }
        ctx.metrics(
            0,
            &[
                ("oc_optimum", optimum / count),
                ("optimality_gap", (achieved - optimum) / optimum.abs()),
            ],
        )
    }
}
