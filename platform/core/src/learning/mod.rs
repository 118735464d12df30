//! The one learning loop every learner runs on ([`executor`]) and the gradient optimizers
//! its gradient learners step with ([`optimizer`]).

pub mod executor;
pub mod optimizer;

pub use executor::{
    learn, relative_error, Evaluation, Iteration, Outcome, Plan, Step, Stepped, Stop,
    THETA_LOGGED_AT_ITERATES, THETA_LOGGED_EVERY_ITERATION,
};
pub use optimizer::{Optimizer, OptimizerKind};

use crate::SettingSpec;

/// The settings every gradient-based learner takes.
pub fn settings(iterations: i64, lr: f64) -> Vec<SettingSpec> {
    vec![
        SettingSpec::int("iterations", iterations, "outer (learning) iterations").at_least(0.0),
        SettingSpec::float("lr", lr, "learning rate η").at_least(0.0),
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
    .at_least(0.0)
}
