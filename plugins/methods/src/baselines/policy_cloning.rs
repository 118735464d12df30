//! `baseline.policy_cloning` (spec §8.2, thesis eq. 3.32): a tanh network `x ↦ u` fitted by
//! supervised learning to every demonstration pair `(x_t, u_t)`; its imitation loss is measured
//! by rolling the cloned policy out through the true dynamics.

use super::{
    demonstration_problems, imitation_rollouts, init_normal, init_pytorch, layer_sizes,
    log_imitation_finals, log_imitation_iterate, Activation, Net,
};
use crate::learning::{learn, timed, Evaluation, Iteration, Optimizer, Plan};
use nalgebra::DVector;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::Trajectory;

/// A supervised pair `(x, u)`.
#[derive(Clone, Debug)]
pub struct Pair {
    /// State.
    pub x: DVector<f64>,
    /// Demonstrated control.
    pub u: DVector<f64>,
}

/// Every `(x_t, u_t)`, t = 0..T−1, of the demonstrations.
pub fn pairs<'a>(demos: impl IntoIterator<Item = &'a Trajectory>) -> Vec<Pair> {
    demos
        .into_iter()
        .flat_map(|d| {
            d.u.iter().enumerate().map(|(t, u)| Pair {
                x: d.x[t].clone(),
                u: u.clone(),
            })
        })
        .collect()
}

/// The supervised loss `Σ_pairs ‖π_θ(x) − u‖²` (divided by the number of pairs when `mean`)
/// and its exact gradient with respect to θ (reverse mode through the network).
pub fn supervised_loss(net: &Net, theta: &[f64], data: &[Pair], mean: bool) -> (f64, Vec<f64>) {
    let scale = if mean {
        1.0 / data.len().max(1) as f64
    } else {
        1.0
    };
    let mut loss = 0.0;
    let mut grad = vec![0.0; theta.len()];
    for p in data {
        let tape = net.forward_tape(p.x.as_slice(), theta);
        let d: Vec<f64> = tape
            .output
            .iter()
            .zip(p.u.iter())
            .map(|(a, b)| a - b)
            .collect();
        loss += d.iter().map(|v| v * v).sum::<f64>();
        let bar: Vec<f64> = d.iter().map(|v| 2.0 * scale * v).collect();
        net.backward(&tape, theta, &bar, &mut grad);
    }
    (loss * scale, grad)
}

/// `baseline.policy_cloning`.
pub struct PolicyCloning;

impl Method for PolicyCloning {
    fn name(&self) -> &'static str {
        "baseline.policy_cloning"
    }
    fn summary(&self) -> &'static str {
        "neural policy cloning (IOC baseline, spec §8.2): supervised tanh network x ↦ u on the demonstration pairs, judged by its rollout"
    }
    fn help(&self) -> &'static str {
        "Set-up (spec §8.2): policy n–h–m with one tanh hidden layer of width hidden_width (default 10·n, as the \
         reference's PyTorch network; hidden_layers adds more) and a linear output, the parameter layout of \
         policies::Mlp. Training objective supervised_loss = Σ over all demonstration pairs (x_t, u_t), t < T, of \
         ‖π_θ(x_t) − u_t‖², divided by the number of pairs (`reduction = \"mean\"`, the PyTorch MSE convention up \
         to the factor m; `sum` is the thesis's eq. 3.32), with its exact gradient (reverse mode through the \
         network, checked against the dual-number Jacobian). Not in the thesis or the reference repository (its \
         training script is missing, spec §8.2, §10.13), so chosen here: the optimizer (default Adam, lr 1e-4 as \
         the reference's saved runs; `gd` and `nesterov` available), the initialization (default PyTorch's \
         nn.Linear rule U(±1/√fan_in) for weights and biases; `normal`: N(0, init_std²)), and full-batch steps. \
         Default 30 000 steps: the reference plots every 3rd step, so x = 10 000 on its axis is step 30 000. \
         Logs supervised_loss, grad_norm and time/iteration_ms at every step; every eval_every steps (and the \
         first and last) loss = the rollout imitation loss, mean over demonstrations of ‖ξ_π − ξ_d‖² (states \
         and controls) with ξ_π the cloned policy rolled out from the demonstration's x_0 over its horizon \
         through the true dynamics (what the leaderboard compares with pdp.ioc, spec §10.13), and \
         time/eval_ms. Rollouts of demonstration 0 go to MCAP as iterates, every demonstration's final rollout \
         as final. A non-finite loss ends the run as failed at that step, with its history kept."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::int("iterations", 30000, "optimizer steps").at_least(0.0),
            SettingSpec::float("lr", 1e-4, "learning rate").at_least(0.0),
            SettingSpec::choice("optimizer", &["adam", "gd", "nesterov"], "adam (default here; the reference's optimizer is unknown), gd, nesterov"),
            crate::learning::max_step_setting(),
            SettingSpec::int("hidden_layers", 1, "tanh hidden layers (reference: 1)").at_least(0.0),
            SettingSpec::int("hidden_width", 0, "width of each hidden layer (0: 10·n, the reference)").at_least(0.0),
            SettingSpec::choice("init", &["pytorch", "normal"], "pytorch: U(±1/√fan_in) per layer (nn.Linear default); normal: N(0, init_std²)"),
            SettingSpec::float("init_std", 1.0, "standard deviation of the `normal` initialization").at_least(0.0),
            SettingSpec::choice("reduction", &["mean", "sum"], "supervised loss averaged over the pairs, or summed (eq. 3.32)"),
            SettingSpec::int("eval_every", 1, "roll the policy out for the imitation loss every this many steps (and at the first and last)").at_least(1.0),
        ]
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
        let info = task.model().info();
        let (n, m) = (info.n(), info.m());
        let sizes = layer_sizes(
            n,
            settings.count("hidden_layers"),
            settings.count("hidden_width"),
            10 * n,
            m,
        );
        let net = Net::new(sizes, Activation::Tanh);
        let mut rng = ctx.rng(12);
        let start = match settings.text("init") {
            "normal" => init_normal(&mut rng, net.param_count(), settings.float("init_std"))?,
            _ => init_pytorch(&mut rng, net.sizes()),
        };
        let demos: Vec<Trajectory> = task.data.iter().map(|d| d.traj.clone()).collect();
        let data = pairs(&demos);
        let mean = settings.text("reduction") == "mean";
        let problems = demonstration_problems(task, &demos)?;
        let plan = Plan::numbered(settings.count("iterations"), start.len());
        let eval_every = settings.count("eval_every").max(1);
        let mut optimizer = Optimizer::new(settings, start.len());
        let mut last = Vec::new();
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let (sup, grad) = supervised_loss(&net, theta, &data, mean);
            let e = Evaluation::unranked(grad).metric("supervised_loss", sup);
            if !(it.index.is_multiple_of(eval_every) || it.last) {
                return Ok(e);
            }
            let (out, eval_ms) =
                timed(|| imitation_rollouts(&problems, &demos, &net, theta, it.index));
            let (loss, rolls) = out?;
            log_imitation_iterate(ctx, it, &rolls)?;
            last = rolls;
            Ok(Evaluation {
                loss: Some(loss),
                ..e.metric("time/eval_ms", eval_ms)
            })
        };
        learn(ctx, &plan, start, evaluate, &mut optimizer)?;
        log_imitation_finals(ctx, &last)
    }
}
