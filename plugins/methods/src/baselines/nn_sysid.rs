//! `baseline.nn_sysid` (spec §8.5, §8.6, thesis eq. 3.35): a neural dynamics model
//! `f_θ(x, u) ↦ x⁺`, trained on one-step residuals (or, optionally, on the rollout loss by
//! backpropagation through time) and judged by its rollout under the recorded inputs.

use super::{
    failed, init_normal, layer_sizes, log_sysid_finals, log_sysid_iterate, state_distance,
    transitions, Activation, Net, Transition,
};
use crate::learning::{learn, settings, Evaluation, Iteration, Optimizer, Plan};
use nalgebra::DVector;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::Trajectory;

fn input(x: &DVector<f64>, u: &DVector<f64>) -> Vec<f64> {
    x.iter().chain(u.iter()).copied().collect()
}

/// `Σ_pairs ‖f_θ(x, u) − x⁺‖² / count` and its exact gradient.
pub fn one_step_loss(net: &Net, theta: &[f64], data: &[Transition], count: f64) -> (f64, Vec<f64>) {
    let mut loss = 0.0;
    let mut grad = vec![0.0; theta.len()];
    for d in data {
        let tape = net.forward_tape(&input(&d.x, &d.u), theta);
        let r: Vec<f64> = tape
            .output
            .iter()
            .zip(d.next.iter())
            .map(|(a, b)| a - b)
            .collect();
        loss += r.iter().map(|v| v * v).sum::<f64>();
        let bar: Vec<f64> = r.iter().map(|v| 2.0 * v / count).collect();
        net.backward(&tape, theta, &bar, &mut grad);
    }
    (loss / count, grad)
}

/// Rolls the network out from each trajectory's x_0 under its recorded inputs: the mean over
/// trajectories of `Σ_t ‖x̂_t − x^o_t‖²`, the rollouts, and (when `gradient`) the exact gradient
/// of that mean by backpropagation through time.
pub fn rollout_loss(
    net: &Net,
    theta: &[f64],
    trajs: &[Trajectory],
    gradient: bool,
) -> Result<(f64, Vec<Trajectory>, Vec<f64>), String> {
    let count = trajs.len().max(1) as f64;
    let mut loss = 0.0;
    let mut grad = vec![0.0; if gradient { theta.len() } else { 0 }];
    let mut rolls = Vec::with_capacity(trajs.len());
    for (i, tr) in trajs.iter().enumerate() {
        let n = tr.x[0].len();
        let mut x = vec![tr.x[0].clone()];
        let mut tapes = Vec::with_capacity(tr.horizon());
        for (t, u) in tr.u.iter().enumerate() {
            let tape = net.forward_tape(&input(&x[t], u), theta);
            let next = DVector::from_column_slice(&tape.output);
            if next.iter().any(|v| !v.is_finite()) {
                return Err(format!(
                    "the network's rollout of trajectory {i} is not finite at step {}",
                    t + 1
                ));
            }
            x.push(next);
            if gradient {
                tapes.push(tape);
            }
        }
        loss += state_distance(&x, &tr.x);
        if gradient {
            let horizon = tr.horizon();
            let mut bar: Vec<f64> = vec![0.0; n];
            for t in (0..horizon).rev() {
                // Cotangent of x̂_{t+1}: its own loss term plus what flows back from step t+1.
                for (j, b) in bar.iter_mut().enumerate() {
                    *b += 2.0 * (x[t + 1][j] - tr.x[t + 1][j]) / count;
                }
                let in_bar = net.backward(&tapes[t], theta, &bar, &mut grad);
                bar = in_bar[..n].to_vec();
            }
        }
        rolls.push(Trajectory { x, u: tr.u.clone() });
    }
    Ok((loss / count, rolls, grad))
}

/// `baseline.nn_sysid`.
pub struct NnSysId;

impl Method for NnSysId {
    fn name(&self) -> &'static str {
        "baseline.nn_sysid"
    }
    fn summary(&self) -> &'static str {
        "neural dynamics (SysID baseline, spec §8.5/§8.6): a tanh network (x, u) ↦ x⁺ trained on one-step residuals, judged by its rollout"
    }
    fn help(&self) -> &'static str {
        "Set-up (spec §8.5, §4.4): network (n+m)–h–n with one tanh hidden layer of width hidden_width (default \
         2(n+m), the thesis's Fig. 3.3d architecture, also used here for Figs 3.3a–c where the thesis gives none) \
         and a linear output mapping (x_t, u_t) directly to x_{t+1} (not a residual), parameter layout of \
         policies::Mlp, θ_0 ~ N(0, init_std²) with init_std 1 (reference). Training objective \
         (`objective = \"one_step\"`, the reference's NN curves, spec §10.14) one_step_loss = Σ over the recorded \
         transitions of ‖f_θ(x_t, u_t) − x_{t+1}‖², divided by the number of trajectories (as DMDc), with its \
         exact reverse-mode gradient; `objective = \"rollout\"` instead minimizes the rollout loss below by \
         backpropagation through time (the other reading of §8.6). The optimizer is the shared one: plain \
         gradient descent at lr 1e-4 (the thesis's rate for all SysID methods) by default; the Fig. 3.3d Adam \
         baseline is `optimizer = \"adam\", lr = 1e-5`, with `trajectories = 1` (the reference trains on one of \
         its three trajectories). `trajectories` limits training to the first k recorded trajectories (0: all); \
         loss is always over all of them. Logs at every iteration loss = the SysID rollout loss, mean over \
         trajectories of Σ_{t=0}^{T} ‖x̂_t − x^o_t‖² rolling the network out from the recorded x_0 under the \
         recorded inputs (what pdp.sysid logs as loss), one_step_loss, grad_norm and time/iteration_ms. The \
         rollout of trajectory 0 goes to MCAP as iterates, every final rollout as final. A non-finite loss ends \
         the run as failed at that iteration, with its history kept. Use `[env.data] source = \"random_inputs\"`."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(10000, 1e-4);
        s.extend([
            SettingSpec::int("hidden_layers", 1, "tanh hidden layers (thesis: 1)").at_least(0.0),
            SettingSpec::int(
                "hidden_width",
                0,
                "width of each hidden layer (0: 2(n+m), the thesis)",
            )
            .at_least(0.0),
            SettingSpec::float("init_std", 1.0, "θ_0 ~ N(0, init_std²) (reference: 1)")
                .at_least(0.0),
            SettingSpec::choice(
                "objective",
                &["one_step", "rollout"],
                "train on one-step residuals (eq. 3.35) or on the rollout loss (BPTT)",
            ),
            SettingSpec::int(
                "trajectories",
                0,
                "train on the first k recorded trajectories (0: all)",
            ),
        ]);
        s
    }
    fn needs_data(&self) -> bool {
        true
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let trajs: Vec<Trajectory> = task.data.iter().map(|d| d.traj.clone()).collect();
        let used = match settings.count("trajectories") {
            0 => trajs.len(),
            k => k.min(trajs.len()),
        };
        let train = &trajs[..used];
        let data = transitions(train);
        if data.is_empty() {
            return Err(failed("the data hold no transitions"));
        }
        let info = task.model().info();
        let (n, m) = (info.n(), info.m());
        let sizes = layer_sizes(
            n + m,
            settings.count("hidden_layers"),
            settings.count("hidden_width"),
            2 * (n + m),
            n,
        );
        let net = Net::new(sizes, Activation::Tanh);
        let start = init_normal(
            &mut ctx.rng(14),
            net.param_count(),
            settings.float("init_std"),
        )?;
        let rollout = settings.text("objective") == "rollout";
        let count = used as f64;
        let plan = Plan::numbered(settings.count("iterations"), start.len());
        let mut optimizer = Optimizer::new(settings, start.len());
        let mut last = Vec::new();
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let (one, one_grad) = one_step_loss(&net, theta, &data, count);
            let grad = if rollout {
                rollout_loss(&net, theta, train, true)
                    .map_err(|e| MethodError::at(k, e))?
                    .2
            } else {
                one_grad
            };
            let (loss, rolls, _) =
                rollout_loss(&net, theta, &trajs, false).map_err(|e| MethodError::at(k, e))?;
            log_sysid_iterate(ctx, it, &rolls, &trajs)?;
            last = rolls;
            Ok(Evaluation::ranked(loss, grad).metric("one_step_loss", one))
        };
        learn(ctx, &plan, start, evaluate, &mut optimizer)?;
        log_sysid_finals(ctx, &last, &trajs)
    }
}
