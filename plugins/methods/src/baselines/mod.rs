//! The baselines PDP is compared with in thesis ch. 3 (spec §8), each its own method plugin:
//!
//! * [`InverseKkt`] (`baseline.inverse_kkt`, §8.1) — IOC: minimize the PMP/KKT residual of
//!   the demonstrations over θ and the costates;
//! * [`PolicyCloning`] (`baseline.policy_cloning`, §8.2) — IOC: supervised tanh network
//!   `x ↦ u` on the demonstration pairs;
//! * [`Dmdc`] (`baseline.dmdc`, §8.4) — SysID: linear model `x⁺ = A x + B u` on one-step pairs;
//! * [`NnSysId`] (`baseline.nn_sysid`, §8.5/§8.6) — SysID: neural dynamics `(x, u) ↦ x⁺`;
//! * [`Gail`] (`baseline.gail`, §8.3) — IOC: generative adversarial imitation learning;
//! * [`Gps`] (`baseline.gps`, §8.7) — control: deterministic guided policy search.
//!
//! Each logs `loss`, the quantity the leaderboard compares with PDP on the same experiment
//! (imitation loss, SysID rollout loss or control cost), next to its own training objective.
//! This module holds what they share: a fully connected network with an exact reverse-mode
//! gradient ([`Net`]), rollouts and losses.

pub mod dmdc;
pub mod gail;
pub mod gps;
pub mod inverse_kkt;
pub mod nn_sysid;
pub mod policy_cloning;

pub use dmdc::Dmdc;
pub use gail::Gail;
pub use gps::Gps;
pub use inverse_kkt::InverseKkt;
pub use nn_sysid::NnSysId;
pub use policy_cloning::PolicyCloning;

use crate::learning::Iteration;
use nalgebra::{DMatrixView, DMatrixViewMut, DVector, DVectorView};
use oclab_core::trajlog::Channel;
use oclab_core::{MethodError, RunContext, Task};
use oclab_oc::{OcError, Policy, Problem, Scalar, Trajectory};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Hidden-layer nonlinearity of a [`Net`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `tanh` (the thesis's networks; identical to [`crate::policies::Mlp`]).
    Tanh,
    /// None: every layer affine (the reference code's GPS policy, `a = (a)` in `GuidePS`).
    Linear,
    /// `max(0, ·)` (the thesis's GAIL policy).
    Relu,
}

impl Activation {
    /// The hidden-layer nonlinearity applied to `s`.
    fn apply<D: Scalar>(self, s: D) -> D {
        match self {
            Activation::Tanh => s.tanh(),
            Activation::Linear => s,
            Activation::Relu if s.re() > 0.0 => s,
            Activation::Relu => D::zero(),
        }
    }

    /// Its derivative, from the activation's output `y`.
    fn slope(self, y: f64) -> f64 {
        match self {
            Activation::Tanh => 1.0 - y * y,
            Activation::Linear => 1.0,
            Activation::Relu => f64::from(y > 0.0),
        }
    }
}

/// A fully connected network with the parameter layout of [`crate::policies::Mlp`]: each
/// layer's weights (row-major, out × in) followed by its biases. Generic forward pass (so
/// its Jacobians are exact with dual numbers) and an exact reverse-mode gradient for `f64`.
#[derive(Clone, Debug)]
pub struct Net {
    sizes: Vec<usize>,
    activation: Activation,
}

/// Activations of one forward pass, kept for [`Net::backward`].
pub struct Tape {
    /// Input of every layer (`inputs[0]` is the network input).
    inputs: Vec<Vec<f64>>,
    /// The output.
    pub output: Vec<f64>,
}

impl Net {
    /// Layer sizes `[in, h_1, …, h_k, out]`.
    pub fn new(sizes: Vec<usize>, activation: Activation) -> Self {
        assert!(sizes.len() >= 2, "a network needs input and output sizes");
        Self { sizes, activation }
    }

    /// Layer sizes.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of parameters.
    pub fn param_count(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// Evaluates the network on `input` with parameters `theta`.
    pub fn forward<D: Scalar>(&self, input: &[D], theta: &[D]) -> Vec<D> {
        let mut a = input.to_vec();
        let mut offset = 0;
        let layers = self.sizes.len() - 1;
        for l in 0..layers {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let w = &theta[offset..offset + fan_in * fan_out];
            let b = &theta[offset + fan_in * fan_out..offset + fan_in * fan_out + fan_out];
            offset += fan_in * fan_out + fan_out;
            a = (0..fan_out)
                .map(|o| {
                    let mut s = b[o];
                    for i in 0..fan_in {
                        s += w[o * fan_in + i] * a[i];
                    }
                    if l + 1 < layers {
                        self.activation.apply(s)
                    } else {
                        s
                    }
                })
                .collect();
        }
        a
    }

    /// Layer `l`'s weights, viewed as the `fan_in × fan_out` column-major matrix `Wᵀ` (the
    /// row-major `out × in` layout read column by column), and its biases.
    fn layer<'a>(
        &self,
        theta: &'a [f64],
        offset: usize,
        l: usize,
    ) -> (DMatrixView<'a, f64>, &'a [f64]) {
        let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
        let w = &theta[offset..offset + fan_in * fan_out];
        let b = &theta[offset + fan_in * fan_out..offset + fan_in * fan_out + fan_out];
        (DMatrixView::from_slice(w, fan_in, fan_out), b)
    }

    /// Forward pass that keeps what the backward pass needs (the `f64` path, through
    /// matrix–vector products).
    pub fn forward_tape(&self, input: &[f64], theta: &[f64]) -> Tape {
        let layers = self.sizes.len() - 1;
        let mut inputs = Vec::with_capacity(layers);
        let mut a = DVector::from_column_slice(input);
        let mut offset = 0;
        for l in 0..layers {
            let (wt, b) = self.layer(theta, offset, l);
            offset += wt.len() + b.len();
            let mut next = DVector::from_column_slice(b);
            next.gemv_tr(1.0, &wt, &a, 1.0);
            if l + 1 < layers {
                next.apply(|s| *s = self.activation.apply(*s));
            }
            inputs.push(std::mem::replace(&mut a, next).data.into());
        }
        Tape {
            inputs,
            output: a.data.into(),
        }
    }

    /// Reverse pass: adds `(∂out/∂θ)ᵀ out_bar` to `theta_bar` and returns `(∂out/∂in)ᵀ out_bar`.
    pub fn backward(
        &self,
        tape: &Tape,
        theta: &[f64],
        out_bar: &[f64],
        theta_bar: &mut [f64],
    ) -> Vec<f64> {
        let layers = self.sizes.len() - 1;
        let mut offsets = Vec::with_capacity(layers);
        let mut offset = 0;
        for l in 0..layers {
            offsets.push(offset);
            offset += self.sizes[l] * self.sizes[l + 1] + self.sizes[l + 1];
        }
        // `bar` is the cotangent of layer l's output (after its activation).
        let mut bar = DVector::from_column_slice(out_bar);
        for l in (0..layers).rev() {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            // Cotangent of the pre-activation: through the activation's slope at its output,
            // which is the input of layer l + 1 (the last layer is affine).
            if l + 1 < layers {
                for (b, y) in bar.iter_mut().zip(&tape.inputs[l + 1]) {
                    *b *= self.activation.slope(*y);
                }
            }
            let a = DVectorView::from_slice(&tape.inputs[l], fan_in);
            let off = offsets[l];
            let (w_bar, b_bar) =
                theta_bar[off..off + fan_in * fan_out + fan_out].split_at_mut(fan_in * fan_out);
            DMatrixViewMut::from_slice(w_bar, fan_in, fan_out).ger(1.0, &a, &bar, 1.0);
            b_bar.iter_mut().zip(bar.iter()).for_each(|(p, g)| *p += g);
            let (wt, _) = self.layer(theta, off, l);
            bar = wt * &bar;
        }
        bar.data.into()
    }
}

impl Policy for Net {
    fn state_dim(&self) -> usize {
        self.sizes[0]
    }
    fn control_dim(&self) -> usize {
        *self.sizes.last().expect("non-empty")
    }
    fn param_count(&self) -> usize {
        Net::param_count(self)
    }
    fn control<D: Scalar>(&self, _t: usize, x: &[D], theta: &[D], u: &mut [D]) {
        u.copy_from_slice(&self.forward(x, theta));
    }
}

/// `[input, width × layers, output]` (width 0: `default_width`).
pub fn layer_sizes(
    input: usize,
    layers: usize,
    width: usize,
    default_width: usize,
    output: usize,
) -> Vec<usize> {
    let width = if width == 0 { default_width } else { width };
    let mut sizes = vec![input];
    sizes.extend(std::iter::repeat_n(width, layers));
    sizes.push(output);
    sizes
}

/// Parameters drawn i.i.d. from `N(0, std²)`.
pub fn init_normal(rng: &mut impl Rng, count: usize, std: f64) -> Result<Vec<f64>, MethodError> {
    let normal = Normal::new(0.0, std.abs()).map_err(|e| failed(e.to_string()))?;
    Ok((0..count).map(|_| normal.sample(rng)).collect())
}

/// Parameters drawn i.i.d. from `U(lo, hi)`.
pub fn init_uniform(rng: &mut impl Rng, count: usize, lo: f64, hi: f64) -> Vec<f64> {
    (0..count).map(|_| rng.random_range(lo..hi)).collect()
}

/// PyTorch's default `nn.Linear` initialization: weights and biases of a layer with `fan_in`
/// inputs from `U(−1/√fan_in, 1/√fan_in)`.
pub fn init_pytorch(rng: &mut impl Rng, sizes: &[usize]) -> Vec<f64> {
    let mut theta = Vec::new();
    for w in sizes.windows(2) {
        let bound = 1.0 / (w[0] as f64).sqrt();
        theta.extend((0..w[0] * w[1] + w[1]).map(|_| rng.random_range(-bound..bound)));
    }
    theta
}

/// A failure outside the iterations.
pub fn failed(reason: impl std::fmt::Display) -> MethodError {
    MethodError::Failed {
        iteration: None,
        reason: reason.to_string(),
    }
}

/// `Err(at(k))` unless `value` is finite.
pub fn ensure_finite(k: usize, what: &str, value: f64, hint: &str) -> Result<(), MethodError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(MethodError::at(
            k,
            format!("{what} is not finite ({value}){hint}"),
        ))
    }
}

/// `Σ_t ‖x_t − x^d_t‖² + Σ_t ‖u_t − u^d_t‖²` (the imitation loss of one demonstration).
pub fn trajectory_distance(a: &Trajectory, b: &Trajectory) -> f64 {
    let dx: f64 =
        a.x.iter()
            .zip(&b.x)
            .map(|(p, q)| (p - q).norm_squared())
            .sum();
    let du: f64 =
        a.u.iter()
            .zip(&b.u)
            .map(|(p, q)| (p - q).norm_squared())
            .sum();
    dx + du
}

/// `Σ_t ‖x_t − x^o_t‖²` over the states (the SysID loss of one trajectory).
pub fn state_distance(x: &[DVector<f64>], xo: &[DVector<f64>]) -> f64 {
    x.iter().zip(xo).map(|(p, q)| (p - q).norm_squared()).sum()
}

/// Rolls out `u_t = π(x_t)` of `net` with parameters `theta` through `problem`'s dynamics
/// (its true model), returning the trajectory and its cost `Σ c + h`.
pub fn policy_rollout(
    problem: &Problem,
    net: &Net,
    theta: &[f64],
) -> Result<(Trajectory, f64), OcError> {
    let (model, p) = (problem.model, &problem.params);
    let mut x = vec![problem.x0.clone()];
    let mut u = Vec::with_capacity(problem.horizon);
    let mut cost = 0.0;
    for t in 0..problem.horizon {
        let ut = DVector::from_vec(net.forward(x[t].as_slice(), theta));
        let s = problem.disc.stage(t);
        cost += model.stage_cost(s, x[t].as_slice(), ut.as_slice(), p);
        let next = model.step(&problem.disc, s, x[t].as_slice(), ut.as_slice(), p);
        if next.iter().chain(ut.iter()).any(|v| !v.is_finite()) {
            return Err(OcError::NonFinite {
                what: "closed-loop state".into(),
                step: t + 1,
            });
        }
        x.push(next);
        u.push(ut);
    }
    cost += model.final_cost(x[problem.horizon].as_slice(), p);
    Ok((Trajectory { x, u }, cost))
}

/// The deterministic policy's rollout from one demonstration's `x_0`: trajectory, its cost,
/// and its imitation loss ([`trajectory_distance`] to the demonstration).
pub struct Imitation {
    /// The closed-loop trajectory.
    pub traj: Trajectory,
    /// Its cost `Σ c + h` under the true model.
    pub cost: f64,
    /// `‖ξ_π − ξ_d‖²`.
    pub loss: f64,
}

/// The true-parameter problem of every demonstration: from its `x_0` over its horizon (what a
/// policy's imitation rollouts run on).
pub fn demonstration_problems<'t>(
    task: &'t Task,
    demos: &[Trajectory],
) -> Result<Vec<Problem<'t>>, MethodError> {
    Ok(demos
        .iter()
        .map(|d| task.problem_over(d.x[0].as_slice(), &task.params, d.horizon()))
        .collect::<Result<Vec<_>, _>>()?)
}

/// Rolls `net` (parameters `theta`) out from every demonstration's `x_0` over its horizon
/// (`problems[i]` is demonstration `i`'s problem): the mean imitation loss over the
/// demonstrations, which the leaderboard compares with `pdp.ioc`'s, and each rollout. A
/// diverging rollout or a non-finite loss fails iteration `k`.
pub fn imitation_rollouts(
    problems: &[Problem],
    demos: &[Trajectory],
    net: &Net,
    theta: &[f64],
    k: usize,
) -> Result<(f64, Vec<Imitation>), MethodError> {
    let mut rolls = Vec::with_capacity(problems.len());
    for (i, (p, d)) in problems.iter().zip(demos).enumerate() {
        let (traj, cost) = policy_rollout(p, net, theta).map_err(|e| {
            MethodError::at(
                k,
                format!("rollout of the policy from demonstration {i}'s x_0: {e}"),
            )
        })?;
        let loss = trajectory_distance(&traj, d);
        rolls.push(Imitation { traj, cost, loss });
    }
    let loss = rolls.iter().map(|r| r.loss).sum::<f64>() / problems.len().max(1) as f64;
    ensure_finite(k, "the rollout imitation loss", loss, "")?;
    Ok((loss, rolls))
}

/// Logs rollout 0 as the iterate of iteration `it` (when the run logs iterates there).
pub fn log_imitation_iterate(
    ctx: &mut RunContext,
    it: Iteration,
    rolls: &[Imitation],
) -> Result<(), MethodError> {
    if it.logs_iterate(ctx) {
        let r = &rolls[0];
        ctx.trajectory(
            Channel::Iterate,
            it.step(),
            &r.traj,
            None,
            Some(r.cost),
            Some(r.loss),
        )?;
    }
    Ok(())
}

/// Logs every demonstration's final rollout.
pub fn log_imitation_finals(ctx: &mut RunContext, rolls: &[Imitation]) -> Result<(), MethodError> {
    for (i, r) in rolls.iter().enumerate() {
        ctx.trajectory(
            Channel::Final,
            i as u64,
            &r.traj,
            None,
            Some(r.cost),
            Some(r.loss),
        )?;
    }
    Ok(())
}

/// A recorded transition `(x_t, u_t) → x_{t+1}`.
#[derive(Clone, Debug)]
pub struct Transition {
    /// `x_t`.
    pub x: DVector<f64>,
    /// `u_t`.
    pub u: DVector<f64>,
    /// `x_{t+1}`.
    pub next: DVector<f64>,
}

/// Every one-step transition of `trajs`.
pub fn transitions<'a>(trajs: impl IntoIterator<Item = &'a Trajectory>) -> Vec<Transition> {
    trajs
        .into_iter()
        .flat_map(|tr| {
            (0..tr.horizon()).map(move |t| Transition {
                x: tr.x[t].clone(),
                u: tr.u[t].clone(),
                next: tr.x[t + 1].clone(),
            })
        })
        .collect()
}

/// Logs a SysID baseline's rollouts: rollout 0 as the iterate of iteration `it` (when the run
/// logs iterates there), labelled with its state distance to the recorded trajectory.
pub fn log_sysid_iterate(
    ctx: &mut RunContext,
    it: Iteration,
    rolls: &[Trajectory],
    recorded: &[Trajectory],
) -> Result<(), MethodError> {
    if it.logs_iterate(ctx) {
        let l = state_distance(&rolls[0].x, &recorded[0].x);
        ctx.trajectory(Channel::Iterate, it.step(), &rolls[0], None, None, Some(l))?;
    }
    Ok(())
}

/// Logs a SysID baseline's final rollouts, one per recorded trajectory.
pub fn log_sysid_finals(
    ctx: &mut RunContext,
    rolls: &[Trajectory],
    recorded: &[Trajectory],
) -> Result<(), MethodError> {
    for (i, (roll, tr)) in rolls.iter().zip(recorded).enumerate() {
        let l = state_distance(&roll.x, &tr.x);
        ctx.trajectory(Channel::Final, i as u64, roll, None, None, Some(l))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policies::Mlp;
    use oclab_oc::DynPolicy;
    use rand::SeedableRng;

    fn theta(count: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        init_uniform(&mut rng, count, -1.0, 1.0)
    }

    #[test]
    fn tanh_net_is_the_mlp() {
        let sizes = vec![3, 5, 4, 2];
        let (net, mlp) = (Net::new(sizes.clone(), Activation::Tanh), Mlp::new(sizes));
        let th = theta(net.param_count(), 1);
        let x = [0.3, -0.7, 1.1];
        assert_eq!(net.param_count(), mlp.param_count());
        let (a, b) = (net.forward(&x, &th), mlp.forward(&x, &th));
        let tape = net.forward_tape(&x, &th);
        for i in 0..2 {
            assert!((a[i] - b[i]).abs() < 1e-15 && (tape.output[i] - b[i]).abs() < 1e-15);
        }
    }

    #[test]
    fn backward_is_the_exact_jacobian() {
        for act in [Activation::Tanh, Activation::Linear, Activation::Relu] {
            let net = Net::new(vec![3, 6, 5, 2], act);
            let th = theta(net.param_count(), 2);
            let x = [0.4, -1.2, 0.8];
            let jac = DynPolicy::jacobian(&net, 0, &x, &th);
            let bar = [0.7, -1.3];
            let mut g = vec![0.0; th.len()];
            let tape = net.forward_tape(&x, &th);
            let gx = net.backward(&tape, &th, &bar, &mut g);
            let bar_v = DVector::from_column_slice(&bar);
            let want_p = jac.up.tr_mul(&bar_v);
            let want_x = jac.ux.tr_mul(&bar_v);
            for i in 0..th.len() {
                assert!((g[i] - want_p[i]).abs() < 1e-12, "{act:?} θ[{i}]");
            }
            for i in 0..3 {
                assert!((gx[i] - want_x[i]).abs() < 1e-12, "{act:?} x[{i}]");
            }
        }
    }
}
