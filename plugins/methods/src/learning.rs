//! What the learning methods share: settings, initialization, optimizers and the outer loop
//! that logs every iteration.

use oclab_core::store::ParamKind;
use oclab_core::{MethodError, RunContext, SettingSpec, Settings, Task};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;

/// The settings every gradient-based learner takes.
pub fn settings(iterations: i64, lr: f64) -> Vec<SettingSpec> {
    vec![
        SettingSpec::int("iterations", iterations, "outer (learning) iterations"),
        SettingSpec::float("lr", lr, "learning rate η"),
        SettingSpec::choice(
            "optimizer",
            &["gd", "adam", "nesterov"],
            "gd: plain gradient descent (the thesis); adam; nesterov (momentum 0.9)",
        ),
        max_step_setting(),
    ]
}

/// The `max_step` setting every [`Optimizer`] reads (gradient-norm clipping in step units).
pub fn max_step_setting() -> SettingSpec {
    SettingSpec::float(
        "max_step",
        0.0,
        "largest gradient step lr·‖g‖ of one iteration: a longer one is scaled down to it \
         (gradient-norm clipping, before momentum or Adam); 0: no limit (the thesis)",
    )
}

/// Settings of the parameter initialization θ_0 (for methods that learn environment parameters).
pub fn init_settings(width: f64) -> Vec<SettingSpec> {
    vec![
        SettingSpec::choice("init", &["same_offset", "independent", "normal", "explicit"], "θ_0 = θ* + U(−w, w): one offset shared by every parameter (the reference's pendulum, quadrotor, rocket and SysID scripts), an independent offset per parameter (its cart-pole and arm imitation scripts); θ* + N(0, w²) per parameter (`normal`: the reference's neural networks, w = 1); or `init_values`"),
        SettingSpec::float("init_width", width, "w of the initial offset (half-width of the uniform, or standard deviation of the normal)"),
        SettingSpec { name: "init_values", kind: oclab_core::SettingKind::FloatList, default: oclab_core::SettingValue::FloatList(vec![]), help: "explicit θ_0 of the learned parameters (init = \"explicit\")" },
        SettingSpec::choice("gradient", &["half_mean", "sum"], "half_mean: gradient of ½·(mean loss over trajectories), the reference code's convention its learning rates assume; sum: gradient of the summed loss (thesis eq. 3.4)"),
    ]
}

/// θ_0 for the learned entries of `truth` (indices `learn`), drawn with the run's generator.
pub fn initial_params(
    truth: &[f64],
    learn: &[usize],
    settings: &Settings,
    ctx: &RunContext,
) -> Result<Vec<f64>, MethodError> {
    let mut theta = truth.to_vec();
    let width = settings.float("init_width");
    let mut rng = ctx.rng(1);
    match settings.text("init") {
        "explicit" => {
            let values = settings.floats("init_values");
            if values.len() != learn.len() {
                return Err(MethodError::Failed {
                    iteration: None,
                    reason: format!(
                        "init_values has {} entries but {} parameters are learned",
                        values.len(),
                        learn.len()
                    ),
                });
            }
            for (&i, &v) in learn.iter().zip(values) {
                theta[i] = v;
            }
        }
        "independent" => {
            for &i in learn {
                theta[i] += rng.random_range(-width..=width);
            }
        }
        "normal" => {
            let normal = Normal::new(0.0, width.abs()).map_err(|e| MethodError::Failed {
                iteration: None,
                reason: format!("init_width: {e}"),
            })?;
            for &i in learn {
                theta[i] += normal.sample(&mut rng);
            }
        }
        _ => {
            let offset = rng.random_range(-width..=width);
            for &i in learn {
                theta[i] += offset;
            }
        }
    }
    Ok(theta)
}

/// Plain gradient descent, Adam or Nesterov momentum on a vector.
pub struct Optimizer {
    kind: String,
    lr: f64,
    max_step: f64,
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Optimizer {
    /// From the `optimizer`, `lr` and `max_step` settings, for `dim` parameters.
    pub fn new(settings: &Settings, dim: usize) -> Self {
        let mut opt = Self::with(settings.text("optimizer"), settings.float("lr"), dim);
        opt.max_step = settings.float("max_step");
        opt
    }

    /// Optimizer `kind` (`gd`, `adam` or `nesterov`) with learning rate `lr`.
    pub fn with(kind: &str, lr: f64, dim: usize) -> Self {
        Self {
            kind: kind.to_string(),
            lr,
            max_step: 0.0,
            m: vec![0.0; dim],
            v: vec![0.0; dim],
            t: 0,
        }
    }

    /// Updates `x` with gradient `g`.
    pub fn step(&mut self, x: &mut [f64], g: &[f64]) {
        self.t += 1;
        let step = self.lr * g.iter().map(|gi| gi * gi).sum::<f64>().sqrt();
        let clipped: Vec<f64>;
        let g = if self.max_step > 0.0 && step > self.max_step {
            let scale = self.max_step / step;
            clipped = g.iter().map(|gi| gi * scale).collect();
            &clipped[..]
        } else {
            g
        };
        match self.kind.as_str() {
            "adam" => {
                let (b1, b2, eps) = (0.9, 0.999, 1e-8);
                for i in 0..x.len() {
                    self.m[i] = b1 * self.m[i] + (1.0 - b1) * g[i];
                    self.v[i] = b2 * self.v[i] + (1.0 - b2) * g[i] * g[i];
                    let mh = self.m[i] / (1.0 - b1.powi(self.t));
                    let vh = self.v[i] / (1.0 - b2.powi(self.t));
                    x[i] -= self.lr * mh / (vh.sqrt() + eps);
                }
            }
            "nesterov" => {
                let mu = 0.9;
                for i in 0..x.len() {
                    let prev = self.m[i];
                    self.m[i] = mu * prev - self.lr * g[i];
                    x[i] += -mu * prev + (1.0 + mu) * self.m[i];
                }
            }
            _ => x.iter_mut().zip(g).for_each(|(xi, gi)| *xi -= self.lr * gi),
        }
    }
}

/// One evaluation of the loss and its gradient.
pub struct Evaluation {
    /// The loss reported (and ranked).
    pub loss: f64,
    /// The gradient the optimizer uses (one entry per learned parameter).
    pub gradient: Vec<f64>,
    /// Forward-pass wall time.
    pub forward_ms: f64,
    /// Backward-pass wall time.
    pub backward_ms: f64,
}

/// Times a closure in milliseconds.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let started = Instant::now();
    let out = f();
    (out, started.elapsed().as_secs_f64() * 1e3)
}

/// Up to this many learned values are logged as `theta/<name>` at every iteration; more (a
/// per-step plan, a policy network) only at the run's iterate steps (`iterate_every`, and the
/// last): 150 plan entries over 50 000 iterations would be 7.5 million rows (≈ 2 GB).
pub const THETA_LOGGED_EVERY_ITERATION: usize = 32;

/// The outer loop: evaluates, logs `loss`, `grad_norm`, `time/forward_ms`, `time/backward_ms`
/// and `theta/<name>` (see [`THETA_LOGGED_EVERY_ITERATION`]) at every iteration (and a final
/// evaluation after the last update), steps the optimizer, and turns a non-finite loss into a
/// failure at that iteration. `evaluate(θ, k)` returns the loss and gradient at θ.
pub fn run_loop(
    ctx: &mut RunContext,
    settings: &Settings,
    names: &[String],
    start: Vec<f64>,
    mut evaluate: impl FnMut(&[f64], usize, &mut RunContext) -> Result<Evaluation, MethodError>,
) -> Result<Vec<f64>, MethodError> {
    let iterations = settings.count("iterations");
    let mut theta = start;
    let initial: Vec<(String, f64)> = names.iter().cloned().zip(theta.iter().copied()).collect();
    ctx.params(ParamKind::Initial, &initial)?;
    let mut opt = Optimizer::new(settings, theta.len());
    for k in 0..=iterations {
        ctx.check_cancel()?;
        let e = evaluate(&theta, k, ctx)?;
        let grad_norm = e.gradient.iter().map(|g| g * g).sum::<f64>().sqrt();
        if !e.loss.is_finite() || !grad_norm.is_finite() {
            return Err(MethodError::at(k, format!("the loss or its gradient is not finite (loss {:e}, |g| {grad_norm:e}); try a smaller lr", e.loss)));
        }
        let step = k as u64;
        ctx.metrics(
            step,
            &[
                ("loss", e.loss),
                ("grad_norm", grad_norm),
                ("time/forward_ms", e.forward_ms),
                ("time/backward_ms", e.backward_ms),
            ],
        )?;
        if names.len() <= THETA_LOGGED_EVERY_ITERATION || ctx.log_iterate(k, k == iterations) {
            for (name, v) in names.iter().zip(&theta) {
                ctx.metric(&format!("theta/{name}"), step, *v)?;
            }
        }
        ctx.progress(step, iterations as u64, e.loss);
        if k < iterations {
            opt.step(&mut theta, &e.gradient);
        }
    }
    let last: Vec<(String, f64)> = names.iter().cloned().zip(theta.iter().copied()).collect();
    ctx.params(ParamKind::Final, &last)?;
    Ok(theta)
}

/// Relative distance `‖θ − θ*‖ / ‖θ*‖` of the learned entries to their true values.
pub fn relative_error(task: &Task, learned: &[f64]) -> f64 {
    let truth: Vec<f64> = task.learn.iter().map(|&i| task.params[i]).collect();
    let num: f64 = learned
        .iter()
        .zip(&truth)
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    let den: f64 = truth.iter().map(|b| b * b).sum();
    (num / den.max(1e-300)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Minimizes ½ Σ c_i x_i² from x = 1 and returns the final x.
    fn minimize(kind: &str, lr: f64, steps: usize) -> Vec<f64> {
        let curvature = [1.0, 10.0];
        let mut opt = Optimizer::with(kind, lr, 2);
        let mut x = vec![1.0, 1.0];
        for _ in 0..steps {
            let g: Vec<f64> = x.iter().zip(curvature).map(|(xi, c)| c * xi).collect();
            opt.step(&mut x, &g);
        }
        x
    }

    #[test]
    fn every_optimizer_converges_on_a_quadratic_and_momentum_is_faster() {
        let norm = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let gd = norm(&minimize("gd", 0.01, 200));
        let nesterov = norm(&minimize("nesterov", 0.01, 200));
        let adam = norm(&minimize("adam", 0.01, 2000));
        // GD contracts the flat direction by (1 − 0.01) per step: 0.99^200 = 0.134.
        assert!((gd - 0.99f64.powi(200)).abs() < 1e-3, "gd {gd}");
        assert!(nesterov < 1e-3 * gd, "nesterov {nesterov} vs gd {gd}");
        assert!(adam < 0.05, "adam {adam}");
    }

    #[test]
    fn max_step_clips_a_long_gradient_step_and_leaves_short_ones() {
        let mut opt = Optimizer::with("gd", 1e-2, 2);
        opt.max_step = 0.1;
        let mut x = vec![0.0, 0.0];
        opt.step(&mut x, &[300.0, 400.0]); // lr·‖g‖ = 5 > 0.1
        assert!(
            (x[0] + 0.06).abs() < 1e-15 && (x[1] + 0.08).abs() < 1e-15,
            "{x:?}"
        );
        opt.step(&mut x, &[3.0, 4.0]); // lr·‖g‖ = 0.05: unchanged
        assert!(
            (x[0] + 0.09).abs() < 1e-15 && (x[1] + 0.12).abs() < 1e-15,
            "{x:?}"
        );
    }
}
