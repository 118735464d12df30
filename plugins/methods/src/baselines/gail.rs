//! `baseline.gail` (spec §8.3, thesis Fig. 3.2d, Ho & Ermon's generative adversarial imitation
//! learning \[129\]): a Gaussian policy and a discriminator trained against each other; the
//! policy is judged, like every imitation method here, by its deterministic rollout's
//! imitation loss.

use super::policy_cloning::pairs;
use super::{
    demonstration_problems, ensure_finite, failed, imitation_rollouts, init_pytorch,
    log_imitation_finals, log_imitation_iterate, Activation, Net,
};
use crate::learning::{learn, timed, Evaluation, Iteration, Optimizer, OptimizerKind, Plan};
use crate::learning::{optimizer::norm, Stepped};
use oclab_core::{Method, MethodError, RunContext, SettingSpec, SettingValue, Settings, Task};
use oclab_oc::{Problem, Trajectory};
use rand::Rng;
use rand_distr::StandardNormal;

/// `softplus(z) = log(1 + eᶻ)`, without overflow.
fn softplus(z: f64) -> f64 {
    z.max(0.0) + (-z.abs()).exp().ln_1p()
}

/// The logistic function.
fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// The discriminator's input for a state–control pair: `[x, u]` standardized per component
/// by the expert pairs' mean and standard deviation, so that its tanh units see O(1) inputs
/// whatever the system's units.
pub struct Standardize {
    mean: Vec<f64>,
    inv_std: Vec<f64>,
}

impl Standardize {
    /// From the expert pairs `[x, u]` (a component that never varies is only centred).
    pub fn fit(pairs: &[Vec<f64>]) -> Self {
        let dim = pairs.first().map_or(0, Vec::len);
        let count = pairs.len().max(1) as f64;
        let mean: Vec<f64> = (0..dim)
            .map(|j| pairs.iter().map(|p| p[j]).sum::<f64>() / count)
            .collect();
        let inv_std = (0..dim)
            .map(|j| {
                let var = pairs.iter().map(|p| (p[j] - mean[j]).powi(2)).sum::<f64>() / count;
                if var > 1e-12 {
                    1.0 / var.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        Self { mean, inv_std }
    }

    /// The standardized `[x, u]`.
    pub fn pair(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        x.iter()
            .chain(u)
            .zip(self.mean.iter().zip(&self.inv_std))
            .map(|(v, (m, s))| (v - m) * s)
            .collect()
    }
}

/// Mean over `states` of KL(π_old(·|x) ‖ π_new(·|x)) between the Gaussian policies with
/// parameters `old` and `new` (network weights followed by log σ, `m` of them).
pub fn mean_kl(net: &Net, old: &[f64], new: &[f64], m: usize, states: &[&[f64]]) -> f64 {
    let (w_old, ls_old) = old.split_at(old.len() - m);
    let (w_new, ls_new) = new.split_at(new.len() - m);
    let mut kl = 0.0;
    for x in states {
        let (mu_old, mu_new) = (
            net.forward_tape(x, w_old).output,
            net.forward_tape(x, w_new).output,
        );
        for j in 0..m {
            let (var_old, var_new) = ((2.0 * ls_old[j]).exp(), (2.0 * ls_new[j]).exp());
            let d = mu_old[j] - mu_new[j];
            kl += ls_new[j] - ls_old[j] + (var_old + d * d) / (2.0 * var_new) - 0.5;
        }
    }
    kl / states.len().max(1) as f64
}

/// The discriminator's logistic loss and its exact gradient: with `D = sigmoid(net([x, u]))`
/// the probability that a pair is the expert's, `−mean_expert log D − mean_policy log(1 − D)`.
pub fn discriminator_loss(
    net: &Net,
    theta: &[f64],
    expert: &[Vec<f64>],
    policy: &[Vec<f64>],
) -> (f64, Vec<f64>) {
    let mut loss = 0.0;
    let mut grad = vec![0.0; theta.len()];
    for (set, label) in [(expert, 1.0), (policy, 0.0)] {
        let scale = 1.0 / set.len().max(1) as f64;
        for input in set {
            let tape = net.forward_tape(input, theta);
            let z = tape.output[0];
            // −log D = softplus(−z), −log(1 − D) = softplus(z); d/dz = sigmoid(z) − label.
            loss += scale
                * if label == 1.0 {
                    softplus(-z)
                } else {
                    softplus(z)
                };
            net.backward(&tape, theta, &[scale * (sigmoid(z) - label)], &mut grad);
        }
    }
    (loss, grad)
}

/// One sampled step of the Gaussian policy: state, sampled control and its advantage.
pub struct Sample {
    /// `x_t`.
    pub x: Vec<f64>,
    /// `u_t ~ N(μ_θ(x_t), diag σ²)`.
    pub u: Vec<f64>,
    /// Its (normalized) advantage.
    pub advantage: f64,
}

/// The policy-gradient surrogate `−mean_s A_s log π(u_s | x_s)` of the Gaussian policy
/// `N(net(x), diag exp(2·log_std))` and its exact gradient, `(∂/∂θ, ∂/∂log_std)`.
pub fn policy_surrogate(
    net: &Net,
    theta: &[f64],
    log_std: &[f64],
    samples: &[Sample],
) -> (f64, Vec<f64>, Vec<f64>) {
    let scale = 1.0 / samples.len().max(1) as f64;
    let var: Vec<f64> = log_std.iter().map(|l| (2.0 * l).exp()).collect();
    let (mut loss, mut g_theta, mut g_std) =
        (0.0, vec![0.0; theta.len()], vec![0.0; log_std.len()]);
    for s in samples {
        let tape = net.forward_tape(&s.x, theta);
        let mut mu_bar = vec![0.0; var.len()];
        for j in 0..var.len() {
            let d = s.u[j] - tape.output[j];
            let log_p =
                -0.5 * d * d / var[j] - log_std[j] - 0.5 * (2.0 * std::f64::consts::PI).ln();
            loss -= scale * s.advantage * log_p;
            mu_bar[j] = -scale * s.advantage * d / var[j];
            g_std[j] -= scale * s.advantage * (d * d / var[j] - 1.0);
        }
        net.backward(&tape, theta, &mu_bar, &mut g_theta);
    }
    (loss, g_theta, g_std)
}

/// The widest hidden layer accepted.
const MAX_WIDTH: f64 = 100_000.0;

/// Reads a list of layer widths (positive integers) from `settings`.
fn widths(settings: &Settings, name: &str) -> Result<Vec<usize>, MethodError> {
    settings
        .floats(name)
        .iter()
        .map(|&w| {
            // The upper bound keeps a typo from asking for terabytes of weights.
            if (1.0..=MAX_WIDTH).contains(&w) && w.fract() == 0.0 {
                Ok(w as usize)
            } else {
                Err(failed(format!(
                    "{name}: {w} is not a whole layer width between 1 and {MAX_WIDTH}"
                )))
            }
        })
        .collect()
}

fn widths_setting(name: &'static str, help: &'static str) -> SettingSpec {
    SettingSpec {
        default: SettingValue::FloatList(vec![400.0, 300.0]),
        ..SettingSpec::list(name, help).at_least(1.0)
    }
}

/// One iteration's stochastic rollouts: the demonstration each starts from, and its samples.
type Batch = Vec<(usize, Vec<Sample>)>;

/// Rolls the Gaussian policy out `per_demo` times from every demonstration's `x_0` through
/// the true dynamics.
fn sample_rollouts(
    problems: &[Problem],
    net: &Net,
    theta: &[f64],
    std: &[f64],
    per_demo: usize,
    rng: &mut impl Rng,
    k: usize,
) -> Result<Batch, MethodError> {
    let mut rollouts = Vec::with_capacity(problems.len() * per_demo);
    for (i, p) in problems.iter().enumerate() {
        for _ in 0..per_demo {
            let mut x = p.x0.clone();
            let mut samples = Vec::with_capacity(p.horizon);
            for t in 0..p.horizon {
                let mu = net.forward_tape(x.as_slice(), theta).output;
                let u: Vec<f64> = mu
                    .iter()
                    .zip(std)
                    .map(|(m, s)| m + s * rng.sample::<f64, _>(StandardNormal))
                    .collect();
                let next = p
                    .model
                    .step(&p.disc, p.disc.stage(t), x.as_slice(), &u, &p.params);
                if next.iter().chain(&u).any(|v| !v.is_finite()) {
                    return Err(MethodError::at(
                        k,
                        format!("a sampled rollout from demonstration {i}'s x_0 diverged at step {} (non-finite state); try a smaller lr or action_std", t + 1),
                    ));
                }
                samples.push(Sample {
                    x: x.as_slice().to_vec(),
                    u,
                    advantage: 0.0,
                });
                x = next;
            }
            rollouts.push((i, samples));
        }
    }
    Ok(rollouts)
}

/// Fills in the advantages of `batch` from the discriminator's rewards `r = −log(1 − D)`:
/// reward-to-go minus the mean reward-to-go of the rollouts from the same demonstration at the
/// same step, normalized to unit standard deviation over the batch. Returns the mean reward.
fn advantages(
    batch: &mut Batch,
    disc: &Net,
    phi: &[f64],
    inputs: &Standardize,
    demos: usize,
) -> f64 {
    let to_go: Vec<Vec<f64>> = batch
        .iter()
        .map(|(_, samples)| {
            let rewards: Vec<f64> = samples
                .iter()
                .map(|s| softplus(disc.forward_tape(&inputs.pair(&s.x, &s.u), phi).output[0]))
                .collect();
            let mut g = vec![0.0; rewards.len()];
            let mut acc = 0.0;
            for t in (0..rewards.len()).rev() {
                acc += rewards[t];
                g[t] = acc;
            }
            g
        })
        .collect();
    let count: usize = to_go.iter().map(Vec::len).sum();
    // A rollout's reward-to-go at step 0 is its total reward.
    let mean_reward = to_go
        .iter()
        .map(|g| g.first().copied().unwrap_or(0.0))
        .sum::<f64>()
        / count.max(1) as f64;
    let mut baseline: Vec<Vec<(f64, f64)>> = vec![Vec::new(); demos];
    for ((i, _), g) in batch.iter().zip(&to_go) {
        let b = &mut baseline[*i];
        b.resize(b.len().max(g.len()), (0.0, 0.0));
        for (t, v) in g.iter().enumerate() {
            b[t].0 += v;
            b[t].1 += 1.0;
        }
    }
    let mut adv: Vec<f64> = Vec::with_capacity(count);
    for ((i, _), g) in batch.iter().zip(&to_go) {
        adv.extend(g.iter().enumerate().map(|(t, v)| {
            let (sum, n) = baseline[*i][t];
            v - sum / n
        }));
    }
    let sd = (adv.iter().map(|a| a * a).sum::<f64>() / adv.len().max(1) as f64).sqrt();
    let mut it = adv.into_iter();
    for (_, samples) in batch.iter_mut() {
        for s in samples {
            s.advantage = it.next().unwrap_or(0.0) / (sd + 1e-8);
        }
    }
    mean_reward
}

/// `baseline.gail`.
pub struct Gail;

impl Method for Gail {
    fn name(&self) -> &'static str {
        "baseline.gail"
    }
    fn summary(&self) -> &'static str {
        "generative adversarial imitation learning (neural-objective IRL baseline, spec §8.3): Gaussian ReLU policy against a tanh discriminator, judged by its rollout"
    }
    fn help(&self) -> &'static str {
        "Set-up (thesis §3.10.2, spec §8.3): policy network n–400–300–m with ReLU hidden layers (policy_widths), \
         discriminator (n+m)–400–300–1 with tanh hidden layers and a sigmoid output (discriminator_widths), no \
         policy (entropy) regularizer (λ = 0). Everything else is unspecified in the thesis, and the reference \
         repository has no GAIL code, so chosen here: PyTorch's nn.Linear initialization for both networks; a \
         Gaussian policy N(μ_θ(x), diag σ²) whose log σ is learned, starting at log action_std; each iteration \
         samples `rollouts` stochastic rollouts from every demonstration's x_0 over its horizon through the true \
         dynamics, takes disc_steps Adam steps (disc_lr) on the discriminator's logistic loss (expert pairs \
         against this iteration's pairs), then one step of the policy optimizer (lr) on the policy-gradient \
         surrogate −mean A·log π(u|x) with reward r = −log(1 − D(x, u)) (D the expert probability), advantage \
         = reward-to-go minus its mean over the rollouts from the same x_0 at the same step, normalized to unit \
         standard deviation; the step is halved until the mean KL divergence between the old and new policy on \
         the batch is at most max_kl (default 0.01, the δ of Ho & Ermon's TRPO steps, whose natural-gradient \
         direction is replaced here by the optimizer's). The discriminator sees [x, u] standardized by the \
         expert pairs' mean and standard deviation. Logs disc_loss, reward (mean per step), policy_std (mean \
         σ), policy_kl and step_fraction (the trust region's), grad_norm and time/iteration_ms at every \
         iteration; every eval_every iterations (and the first and last) loss = the rollout imitation \
         loss of the deterministic policy μ_θ (mean over demonstrations of ‖ξ_π − ξ_d‖², states and \
         controls; what the leaderboard compares with pdp.ioc) and time/eval_ms. Rollouts of demonstration 0 \
         go to MCAP as iterates, every demonstration's final rollout as final; the final policy weights and \
         log σ are stored as final parameters. A diverging rollout ends the run as failed at that iteration, \
         with its history kept."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::int("iterations", 1000, "adversarial iterations (rollouts, discriminator steps, one policy step)").at_least(0.0),
            SettingSpec::float("lr", 1e-4, "policy learning rate").at_least(0.0),
            SettingSpec::choice("optimizer", &["adam", "gd", "nesterov"], "policy optimizer (default adam; the thesis's is unknown)"),
            crate::learning::max_step_setting(),
            SettingSpec::float("disc_lr", 1e-4, "discriminator learning rate (Adam)").at_least(0.0),
            SettingSpec::int("disc_steps", 1, "discriminator steps per iteration").at_least(0.0),
            SettingSpec::int("rollouts", 4, "stochastic rollouts per demonstration and iteration (at least 2: the advantage baseline averages over them)").at_least(1.0),
            SettingSpec::float("max_kl", 0.01, "trust region: a policy step is halved until the mean KL divergence between the old and new policies on the batch is at most this (TRPO's δ in Ho & Ermon; ∞ disables)").at_least(0.0),
            SettingSpec::float("action_std", 1.0, "initial standard deviation σ of the Gaussian policy (log σ is learned)").at_least(0.0),
            widths_setting("policy_widths", "hidden widths of the ReLU policy network (thesis: [400, 300])"),
            widths_setting("discriminator_widths", "hidden widths of the tanh discriminator (thesis: [400, 300])"),
            SettingSpec::int("eval_every", 10, "roll the deterministic policy out for the imitation loss every this many iterations (and at the first and last)").at_least(1.0),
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
        let per_demo = settings.count("rollouts");
        if per_demo < 2 {
            return Err(failed(format!(
                "rollouts = {per_demo}: at least 2 are needed (the advantage baseline is their mean)"
            )));
        }
        let disc_steps = settings.count("disc_steps");
        if disc_steps == 0 {
            return Err(failed(
                "disc_steps = 0: the discriminator needs at least one step per iteration",
            ));
        }
        let action_std = settings.float("action_std");
        if !(action_std > 0.0 && action_std.is_finite()) {
            return Err(failed(format!(
                "action_std = {action_std}: it must be positive"
            )));
        }
        let layer = |input: usize, hidden: Vec<usize>, output: usize| {
            let mut sizes = vec![input];
            sizes.extend(hidden);
            sizes.push(output);
            sizes
        };
        let policy = Net::new(
            layer(n, widths(settings, "policy_widths")?, m),
            Activation::Relu,
        );
        let disc = Net::new(
            layer(n + m, widths(settings, "discriminator_widths")?, 1),
            Activation::Tanh,
        );
        let mut rng = ctx.rng(13);
        // θ = [policy weights; log σ].
        let mut start = init_pytorch(&mut rng, policy.sizes());
        let mut phi = init_pytorch(&mut rng, disc.sizes());
        let weights = start.len();
        start.extend(std::iter::repeat_n(action_std.ln(), m));
        let demos: Vec<Trajectory> = task.data.iter().map(|d| d.traj.clone()).collect();
        let raw: Vec<Vec<f64>> = pairs(&demos)
            .iter()
            .map(|p| p.x.iter().chain(p.u.iter()).copied().collect())
            .collect();
        let inputs = Standardize::fit(&raw);
        let expert: Vec<Vec<f64>> = raw.iter().map(|p| inputs.pair(&p[..n], &p[n..])).collect();
        let problems = demonstration_problems(task, &demos)?;
        let names = (0..weights)
            .map(|i| format!("p{i}"))
            .chain((0..m).map(|j| format!("log_std{j}")))
            .collect();
        let plan = Plan::new(settings.count("iterations"), names);
        let eval_every = settings.count("eval_every").max(1);
        let max_kl = settings.float("max_kl");
        let mut policy_opt = Optimizer::new(settings, start.len());
        let mut disc_opt =
            Optimizer::with(OptimizerKind::Adam, settings.float("disc_lr"), phi.len());
        let mut last = Vec::new();
        let evaluate = |params: &[f64], it: Iteration, ctx: &mut RunContext| {
            if !(it.index.is_multiple_of(eval_every) || it.last) {
                return Ok(Evaluation::unranked(()));
            }
            let theta = &params[..weights];
            let (out, eval_ms) =
                timed(|| imitation_rollouts(&problems, &demos, &policy, theta, it.index));
            let (loss, rolls) = out?;
            log_imitation_iterate(ctx, it, &rolls)?;
            last = rolls;
            Ok(Evaluation::ranked(loss, ()).metric("time/eval_ms", eval_ms))
        };
        let mut step = |params: &mut [f64], (): (), k: usize| -> Result<Stepped, MethodError> {
            let (theta, log_std) = params.split_at(weights);
            let std: Vec<f64> = log_std.iter().map(|l| l.exp()).collect();
            let mut batch =
                sample_rollouts(&problems, &policy, theta, &std, per_demo, &mut rng, k)?;
            let generated: Vec<Vec<f64>> = batch
                .iter()
                .flat_map(|(_, s)| s.iter().map(|s| inputs.pair(&s.x, &s.u)))
                .collect();
            let mut disc_loss = f64::NAN;
            for _ in 0..disc_steps {
                let (l, g) = discriminator_loss(&disc, &phi, &expert, &generated);
                ensure_finite(k, "the discriminator loss", l, "; try a smaller disc_lr")?;
                disc_loss = l;
                disc_opt.update(&mut phi, &g);
            }
            let reward = advantages(&mut batch, &disc, &phi, &inputs, problems.len());
            let samples: Vec<Sample> = batch.into_iter().flat_map(|(_, s)| s).collect();
            let (_, g_theta, g_std) = policy_surrogate(&policy, theta, log_std, &samples);
            let old = params.to_vec();
            let grad: Vec<f64> = g_theta.into_iter().chain(g_std).collect();
            let grad_norm = norm(&grad);
            ensure_finite(k, "the policy gradient", grad_norm, "; try a smaller lr")?;
            policy_opt.update(params, &grad);
            // The trust region: halve the step until the policy moves by at most max_kl.
            let states: Vec<&[f64]> = samples.iter().map(|s| s.x.as_slice()).collect();
            let (mut kl, mut fraction) = (mean_kl(&policy, &old, params, m, &states), 1.0);
            while kl > max_kl && fraction > 1e-3 {
                fraction *= 0.5;
                params
                    .iter_mut()
                    .zip(&old)
                    .for_each(|(p, o)| *p = o + 0.5 * (*p - o));
                kl = mean_kl(&policy, &old, params, m, &states);
            }
            let policy_std = params[weights..].iter().map(|l| l.exp()).sum::<f64>() / m as f64;
            Ok(Stepped {
                metrics: vec![
                    ("disc_loss", disc_loss),
                    ("reward", reward),
                    ("policy_std", policy_std),
                    ("policy_kl", kl),
                    ("step_fraction", fraction),
                    ("grad_norm", grad_norm),
                ],
                done: None,
            })
        };
        learn(ctx, &plan, start, evaluate, &mut step)?;
        log_imitation_finals(ctx, &last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::init_uniform;
    use rand::SeedableRng;

    /// Central differences of `f` at `x`, one coordinate at a time.
    fn central(f: impl Fn(&[f64]) -> f64, x: &[f64]) -> Vec<f64> {
        let h = 1e-6;
        (0..x.len())
            .map(|i| {
                let (mut p, mut q) = (x.to_vec(), x.to_vec());
                p[i] += h;
                q[i] -= h;
                (f(&p) - f(&q)) / (2.0 * h)
            })
            .collect()
    }

    fn assert_close(what: &str, got: &[f64], want: &[f64]) {
        let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-7 * scale.max(1.0),
                "{what}[{i}]: {g} vs {w}"
            );
        }
    }

    fn points(rng: &mut impl Rng, count: usize, dim: usize) -> Vec<Vec<f64>> {
        (0..count)
            .map(|_| init_uniform(rng, dim, -1.5, 1.5))
            .collect()
    }

    #[test]
    fn discriminator_gradient_matches_finite_differences() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let net = Net::new(vec![3, 7, 5, 1], Activation::Tanh);
        let phi = init_uniform(&mut rng, net.param_count(), -1.0, 1.0);
        let (expert, policy) = (points(&mut rng, 6, 3), points(&mut rng, 9, 3));
        let (loss, grad) = discriminator_loss(&net, &phi, &expert, &policy);
        // Each half is a mean of positive logistic losses; at random weights, about log 2 each.
        assert!(loss > 0.0 && loss.is_finite());
        let fd = central(|p| discriminator_loss(&net, p, &expert, &policy).0, &phi);
        assert_close("∂/∂φ", &grad, &fd);
    }

    #[test]
    fn policy_surrogate_gradient_matches_finite_differences() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let net = Net::new(vec![3, 8, 6, 2], Activation::Relu);
        let theta = init_uniform(&mut rng, net.param_count(), -1.0, 1.0);
        let log_std = vec![-0.3, 0.4];
        let samples: Vec<Sample> = (0..10)
            .map(|i| Sample {
                x: init_uniform(&mut rng, 3, -1.5, 1.5),
                u: init_uniform(&mut rng, 2, -2.0, 2.0),
                advantage: (i as f64 * 0.9).sin(),
            })
            .collect();
        let (_, g_theta, g_std) = policy_surrogate(&net, &theta, &log_std, &samples);
        let fd_theta = central(|t| policy_surrogate(&net, t, &log_std, &samples).0, &theta);
        let fd_std = central(|l| policy_surrogate(&net, &theta, l, &samples).0, &log_std);
        assert_close("∂/∂θ", &g_theta, &fd_theta);
        assert_close("∂/∂log σ", &g_std, &fd_std);
    }

    #[test]
    fn kl_of_the_trust_region_is_that_of_the_gaussians() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(6);
        let net = Net::new(vec![2, 5, 2], Activation::Relu);
        let mut old = init_uniform(&mut rng, net.param_count(), -1.0, 1.0);
        old.extend([0.1, -0.4]);
        let states = points(&mut rng, 7, 2);
        let states: Vec<&[f64]> = states.iter().map(Vec::as_slice).collect();
        assert_eq!(mean_kl(&net, &old, &old, 2, &states), 0.0);
        // Same means, σ scaled by e^0.3 in both dimensions: 2·(0.3 + e^−0.6/2 − 1/2).
        let mut wider = old.clone();
        let r = wider.len();
        wider[r - 2] += 0.3;
        wider[r - 1] += 0.3;
        let want = 2.0 * (0.3 + (-0.6f64).exp() / 2.0 - 0.5);
        assert!((mean_kl(&net, &old, &wider, 2, &states) - want).abs() < 1e-14);
        // Shifted means only: KL = mean ‖Δμ / σ‖² / 2 > 0.
        let mut moved = old.clone();
        moved[0] += 0.5;
        assert!(mean_kl(&net, &old, &moved, 2, &states) > 0.0);
    }

    #[test]
    fn expert_pairs_are_standardized_to_zero_mean_and_unit_deviation() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let raw: Vec<Vec<f64>> = (0..50)
            .map(|_| {
                vec![
                    3.0 + rng.random_range(-1.0..1.0),
                    100.0 * rng.random_range(-1.0..1.0),
                    2.0,
                ]
            })
            .collect();
        let inputs = Standardize::fit(&raw);
        let z: Vec<Vec<f64>> = raw.iter().map(|p| inputs.pair(&p[..2], &p[2..])).collect();
        for j in 0..3 {
            let mean = z.iter().map(|p| p[j]).sum::<f64>() / 50.0;
            let var = z.iter().map(|p| (p[j] - mean).powi(2)).sum::<f64>() / 50.0;
            assert!(mean.abs() < 1e-12, "component {j}: mean {mean}");
            // The constant control is only centred.
            let want = if j == 2 { 0.0 } else { 1.0 };
            assert!((var - want).abs() < 1e-12, "component {j}: variance {var}");
        }
    }

    #[test]
    fn advantages_are_centred_per_start_and_step_and_normalized() {
        let net = Net::new(vec![3, 4, 1], Activation::Tanh);
        let phi: Vec<f64> = (0..net.param_count()).map(|i| (i as f64).cos()).collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let mut batch: Batch = (0..6)
            .map(|r| {
                let samples = (0..4)
                    .map(|_| Sample {
                        x: init_uniform(&mut rng, 2, -1.0, 1.0),
                        u: init_uniform(&mut rng, 1, -1.0, 1.0),
                        advantage: 0.0,
                    })
                    .collect();
                (r % 2, samples)
            })
            .collect();
        let inputs = Standardize::fit(&[vec![0.0; 3], vec![1.0; 3]]);
        advantages(&mut batch, &net, &phi, &inputs, 2);
        let all: Vec<f64> = batch
            .iter()
            .flat_map(|(_, s)| s.iter().map(|s| s.advantage))
            .collect();
        let rms = (all.iter().map(|a| a * a).sum::<f64>() / all.len() as f64).sqrt();
        assert!((rms - 1.0).abs() < 1e-6, "rms {rms}");
        for start in 0..2 {
            for t in 0..4 {
                let sum: f64 = batch
                    .iter()
                    .filter(|(i, _)| *i == start)
                    .map(|(_, s)| s[t].advantage)
                    .sum();
                assert!(sum.abs() < 1e-9, "start {start}, step {t}: {sum}");
            }
        }
    }
}
