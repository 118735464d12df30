//! The gradient optimizers: plain gradient descent (the thesis), Adam and Nesterov momentum,
//! with optional gradient-norm clipping.

use super::executor::{Step, Stepped};
use crate::{MethodError, Settings};

/// Which update rule an [`Optimizer`] applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OptimizerKind {
    /// `θ ← θ − η g` (the thesis).
    Gd,
    /// Adam (β₁ 0.9, β₂ 0.999, ε 1e-8).
    Adam,
    /// Nesterov momentum 0.9.
    Nesterov,
}

impl OptimizerKind {
    /// The names the `optimizer` setting accepts, in the order of its help text.
    pub const NAMES: [&'static str; 3] = ["gd", "adam", "nesterov"];

    /// The kind named `name` (one of [`Self::NAMES`]).
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "gd" => Some(Self::Gd),
            "adam" => Some(Self::Adam),
            "nesterov" => Some(Self::Nesterov),
            _ => None,
        }
    }
}

/// Plain gradient descent, Adam or Nesterov momentum on a vector. As a [`Step`] it consumes
/// a gradient, logs its norm as `grad_norm` and never stops the loop early.
pub struct Optimizer {
    kind: OptimizerKind,
    lr: f64,
    max_step: f64,
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Optimizer {
    /// From the `optimizer`, `lr` and `max_step` settings, for `dim` parameters.
    pub fn new(settings: &Settings, dim: usize) -> Self {
        // The setting is a validated choice of `OptimizerKind::NAMES`.
        let kind = OptimizerKind::named(settings.text("optimizer")).unwrap_or(OptimizerKind::Gd);
        Self::with(kind, settings.float("lr"), dim).max_step(settings.float("max_step"))
    }

    /// Optimizer `kind` with learning rate `lr` for `dim` parameters, without clipping.
    pub fn with(kind: OptimizerKind, lr: f64, dim: usize) -> Self {
        Self {
            kind,
            lr,
            max_step: 0.0,
            m: vec![0.0; dim],
            v: vec![0.0; dim],
            t: 0,
        }
    }

    /// Scales a step `lr·‖g‖` longer than `max_step` down to it (0: no limit).
    pub fn max_step(mut self, max_step: f64) -> Self {
        self.max_step = max_step;
        self
    }

    /// Updates `x` with gradient `g`.
    pub fn update(&mut self, x: &mut [f64], g: &[f64]) {
        self.t += 1;
        let step = self.lr * norm(g);
        let clipped: Vec<f64>;
        let g = if self.max_step > 0.0 && step > self.max_step {
            let scale = self.max_step / step;
            clipped = g.iter().map(|gi| gi * scale).collect();
            &clipped[..]
        } else {
            g
        };
        match self.kind {
            OptimizerKind::Adam => {
                let (b1, b2, eps) = (0.9, 0.999, 1e-8);
                for i in 0..x.len() {
                    self.m[i] = b1 * self.m[i] + (1.0 - b1) * g[i];
                    self.v[i] = b2 * self.v[i] + (1.0 - b2) * g[i] * g[i];
                    let mh = self.m[i] / (1.0 - b1.powi(self.t));
                    let vh = self.v[i] / (1.0 - b2.powi(self.t));
                    x[i] -= self.lr * mh / (vh.sqrt() + eps);
                }
            }
            OptimizerKind::Nesterov => {
                let mu = 0.9;
                for i in 0..x.len() {
                    let prev = self.m[i];
                    self.m[i] = mu * prev - self.lr * g[i];
                    x[i] += -mu * prev + (1.0 + mu) * self.m[i];
                }
            }
            OptimizerKind::Gd => x.iter_mut().zip(g).for_each(|(xi, gi)| *xi -= self.lr * gi),
        }
    }
}

/// The Euclidean norm of `g`.
pub fn norm(g: &[f64]) -> f64 {
    g.iter().map(|gi| gi * gi).sum::<f64>().sqrt()
}

impl Step<Vec<f64>> for Optimizer {
    fn inspect(&self, gradient: &Vec<f64>) -> Vec<(&'static str, f64)> {
        vec![("grad_norm", norm(gradient))]
    }
    fn hint(&self) -> &'static str {
        "; try a smaller lr"
    }
    fn step(
        &mut self,
        theta: &mut [f64],
        gradient: Vec<f64>,
        _k: usize,
    ) -> Result<Stepped, MethodError> {
        self.update(theta, &gradient);
        Ok(Stepped::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Minimizes ½ Σ c_i x_i² from x = 1 and returns the final x.
    fn minimize(kind: OptimizerKind, lr: f64, steps: usize) -> Vec<f64> {
        let curvature = [1.0, 10.0];
        let mut opt = Optimizer::with(kind, lr, 2);
        let mut x = vec![1.0, 1.0];
        for _ in 0..steps {
            let g: Vec<f64> = x.iter().zip(curvature).map(|(xi, c)| c * xi).collect();
            opt.update(&mut x, &g);
        }
        x
    }

    #[test]
    fn every_optimizer_converges_on_a_quadratic_and_momentum_is_faster() {
        let gd = norm(&minimize(OptimizerKind::Gd, 0.01, 200));
        let nesterov = norm(&minimize(OptimizerKind::Nesterov, 0.01, 200));
        let adam = norm(&minimize(OptimizerKind::Adam, 0.01, 2000));
        // GD contracts the flat direction by (1 − 0.01) per step: 0.99^200 = 0.134.
        assert!((gd - 0.99f64.powi(200)).abs() < 1e-3, "gd {gd}");
        assert!(nesterov < 1e-3 * gd, "nesterov {nesterov} vs gd {gd}");
        assert!(adam < 0.05, "adam {adam}");
    }

    #[test]
    fn max_step_clips_a_long_gradient_step_and_leaves_short_ones() {
        let mut opt = Optimizer::with(OptimizerKind::Gd, 1e-2, 2).max_step(0.1);
        let mut x = vec![0.0, 0.0];
        opt.update(&mut x, &[300.0, 400.0]); // lr·‖g‖ = 5 > 0.1
        assert!(
            (x[0] + 0.06).abs() < 1e-15 && (x[1] + 0.08).abs() < 1e-15,
            "{x:?}"
        );
        opt.update(&mut x, &[3.0, 4.0]); // lr·‖g‖ = 0.05: unchanged
        assert!(
            (x[0] + 0.09).abs() < 1e-15 && (x[1] + 0.12).abs() < 1e-15,
            "{x:?}"
        );
    }

    #[test]
    fn every_optimizer_name_is_a_kind() {
        for name in OptimizerKind::NAMES {
            assert!(OptimizerKind::named(name).is_some(), "{name}");
        }
        assert_eq!(OptimizerKind::named("sgd"), None);
    }
}
