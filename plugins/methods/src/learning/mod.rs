//! What the learning methods share: settings, initialization, the gradient optimizers
//! ([`optimizer`]) and the one learning loop every learner runs on ([`executor`]).

pub mod executor;
pub mod optimizer;

pub use executor::{
    learn, relative_error, Evaluation, Iteration, Outcome, Plan, Step, Stepped, Stop,
    THETA_LOGGED_EVERY_ITERATION,
};
pub use optimizer::{Optimizer, OptimizerKind};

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
            &OptimizerKind::NAMES,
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

/// The plan of a learner of the task's learned parameters: `iterations` updates, their names,
/// and their true values (so `theta_error` is logged).
pub fn learned_plan(task: &Task, iterations: usize) -> Plan {
    Plan::new(iterations, task.learned_names()).truth(task.learned_truth())
}

/// Times a closure in milliseconds.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let started = Instant::now();
    let out = f();
    (out, started.elapsed().as_secs_f64() * 1e3)
}
