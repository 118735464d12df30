//! What the learning methods share: the platform's learning loop and optimizers
//! ([`oclab_core::learning`], re-exported here) and the thesis's conventions for θ_0.

pub use oclab_core::learning::{
    learn, max_step_setting, optimizer, relative_error, settings, Evaluation, Iteration, Optimizer,
    OptimizerKind, Outcome, Plan, Step, Stepped, Stop, THETA_LOGGED_EVERY_ITERATION,
};

use oclab_core::{MethodError, RunContext, SettingSpec, Settings};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;

/// Settings of the parameter initialization θ_0 (for methods that learn environment parameters).
pub fn init_settings(width: f64) -> Vec<SettingSpec> {
    vec![
        SettingSpec::choice("init", &["same_offset", "independent", "normal", "explicit"], "θ_0 = θ* + U(−w, w): one offset shared by every parameter (the reference's pendulum, quadrotor, rocket and SysID scripts), an independent offset per parameter (its cart-pole and arm imitation scripts); θ* + N(0, w²) per parameter (`normal`: the reference's neural networks, w = 1); or `init_values`"),
        SettingSpec::float("init_width", width, "w of the initial offset (half-width of the uniform, or standard deviation of the normal)").at_least(0.0),
        SettingSpec::list("init_values", "explicit θ_0 of the learned parameters (init = \"explicit\")"),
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

/// Times a closure in milliseconds.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let started = Instant::now();
    let out = f();
    (out, started.elapsed().as_secs_f64() * 1e3)
}
