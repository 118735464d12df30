//! `corrections`: the thesis's cutting-plane method (Algorithm 8). Each round of corrections
//! cuts the set of possible weights through the guess θ_k (Lemma 5.3.1), and the next guess is
//! a centre of what remains — by default that of the maximum-volume inscribed ellipsoid, whose
//! volume then shrinks geometrically (Lemma 5.4.2).

use super::centre::{self, CentreRule};
use super::polytope::{Ellipsoid, Polytope};
use super::{common_settings, failed, Learner, RoundData, Session};
use nalgebra::DVector;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use rand_chacha::ChaCha8Rng;

/// The `corrections` method plugin.
pub struct Corrections;

impl Method for Corrections {
    fn name(&self) -> &'static str {
        "corrections"
    }
    fn summary(&self) -> &'static str {
        "learning cost weights from directional corrections (thesis ch. 5, Algorithm 8): cutting planes through the guess, next guess the centre of the maximum-volume inscribed ellipsoid"
    }
    fn help(&self) -> &'static str {
        "The learned parameters (`learn = [...]`) are the weights θ of a cost linear in them (`cost = \"features\"`, \
         e.g. `features = \"poly\"`); the final cost and every other parameter are known. From the box Ω₀ = \
         [`lower`, `upper`], each round k plans with θ_k by DDP (the lower-cost of a cold and a warm start, the \
         problem being non-convex), takes corrections (a, t) from the player, turns them into the cut \
         hᵀθ + b ≤ 0 with h = Σ G_tᵀa, b = Σ aᵀg_t from the reduced gradient ∇_u J = Gθ + g along the plan \
         (Lemma 5.3.1, one backward sweep), checks Lemma 5.3.2 (|hᵀθ_k + b| ≤ `cut_tolerance`·(‖h‖‖θ_k‖ + |b|), \
         else the plan was not optimal enough for the cut to be valid and the run stops saying so), cuts the \
         polytope and moves to its `centre`: `mve` (maximum-volume inscribed ellipsoid, a barrier method solved \
         in the previous ellipsoid's coordinates), `chebyshev` (largest ball, an LP by clarabel), `analytic` or \
         `gravity` (hit-and-run sampling, `samples`). `player = \"simulated\"`: the human of §5.5 who knows θ* \
         (the env's values of the learned parameters, settable with `--set`), a = −sign(∇_{u_t}J(θ*)) at \
         `per_round` steps t drawn uniformly from `earliest` … `latest`; `player = \"script\"`: the rounds of \
         `script`, one line each (`left@11`, `up+left@10`, `0,-1@34`, `none`, `done`; keys of the map `keys`, \
         Tables 5.1/5.3). `iterations` = 0 runs the bound K = ⌈r ln(R/ε)/−ln(1 − 1/r)⌉ of eq. 5.39 (R the \
         box's largest |bound|, ε = `epsilon`), or a script's rounds. Logs per round k (step k, θ_0 the box's \
         centre = the thesis's θ_1): `theta/<w>`, `theta_error` = ‖θ_k − θ*‖ and `theta_error_sq` (simulated \
         player), `log_det_B` (log det of the MVE of the current polytope, the volume proxy) beside \
         `log_volume_bound` (with the MVE rule log det B can be at most cuts·ln(1 − 1/r) + ln Vol(Ω₀) − \
         ln Vol(unit ball) if Lemma 5.4.2 holds), `cost`, `pmp_residual`, `cut/h/<w>`, `cut/b`, \
         `cut/residual`, `corrections`, `correction<i>/t`, `correction<i>/a<j>`; `K` at step 0; every plan as \
         an iterate and the last as the final trajectory. A polytope left without interior ends the run \
         with the history kept."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut out = common_settings();
        out.extend([
            SettingSpec::choice("centre", &CentreRule::NAMES, "the next guess: `mve` (maximum-volume inscribed ellipsoid, the thesis's), `chebyshev` (largest inscribed ball), `analytic`, `gravity` (centre of gravity by sampling)"),
            SettingSpec::int("samples", 4000, "hit-and-run samples of the `gravity` centre").at_least(1.0),
            SettingSpec::float("cut_tolerance", 1e-4, "Lemma 5.3.2 check: largest |hᵀθ_k + b|/(‖h‖‖θ_k‖ + |b|) of a valid cut").at_least(0.0),
        ]);
        out
    }
    fn needs_learned_params(&self) -> bool {
        true
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let session = Session::new(task, settings, ctx)?;
        let r = task.learn.len();
        let (lower, upper) = (settings.floats("lower"), settings.floats("upper"));
        let widths: f64 = lower.iter().zip(upper).map(|(l, u)| (u - l).ln()).sum();
        let half = 0.5 * r as f64;
        let log_unit_ball = half * std::f64::consts::PI.ln() - ln_gamma_half_integer(half + 1.0);
        let first = centre::mve(&session.box0, None).map_err(failed)?;
        let learner = CuttingPlane {
            rule: CentreRule::parse(settings.text("centre")).expect("a choice"),
            samples: settings.count("samples").max(1),
            cut_tolerance: settings.float("cut_tolerance"),
            sampler: ctx.rng(12),
            log_volume0: widths - log_unit_ball,
            volume_factor: (1.0 - 1.0 / r as f64).ln(),
            poly: session.box0.clone(),
            ellipsoid: first,
            cuts: 0,
        };
        session.run(task, ctx, learner)
    }
}

/// The cutting-plane learner: the polytope after the cuts so far and its maximum-volume
/// ellipsoid (the frame of the next solve).
struct CuttingPlane {
    rule: CentreRule,
    samples: usize,
    cut_tolerance: f64,
    sampler: ChaCha8Rng,
    /// `ln Vol(Ω₀) − ln Vol(unit ball)`: where `log_volume_bound` starts.
    log_volume0: f64,
    /// `ln(1 − 1/r)`.
    volume_factor: f64,
    poly: Polytope,
    ellipsoid: Ellipsoid,
    cuts: usize,
}

impl CuttingPlane {
    /// The rule's centre of the polytope, computed in the coordinates of its MVE.
    fn centre(&mut self, k: usize) -> Result<DVector<f64>, MethodError> {
        let (poly, frame) = (&self.poly, Some(&self.ellipsoid));
        let found = match self.rule {
            CentreRule::Mve => Ok(self.ellipsoid.d.clone()),
            CentreRule::Chebyshev => centre::chebyshev(poly, frame).map(|(c, _)| c),
            CentreRule::Analytic => centre::analytic(poly, frame),
            CentreRule::Gravity => centre::gravity(poly, frame, self.samples, &mut self.sampler),
        };
        found.map_err(|e| MethodError::at(k, e))
    }
}

impl Learner for CuttingPlane {
    type Signal = super::Cut;

    fn start(&mut self, _box0: &Polytope) -> Result<DVector<f64>, MethodError> {
        self.centre(0)
    }

    fn metrics(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("log_det_B", self.ellipsoid.log_det()),
            (
                "log_volume_bound",
                self.log_volume0 + self.cuts as f64 * self.volume_factor,
            ),
        ]
    }

    fn interpret(
        &mut self,
        round: &RoundData,
        names: &[String],
        ctx: &mut RunContext,
    ) -> Result<super::Cut, MethodError> {
        let (k, step) = (round.k, round.k as u64);
        let cut = round.grad.cut(round.corrections);
        let residual = cut.relative_residual(round.theta);
        for (name, v) in names.iter().zip(cut.h.iter()) {
            ctx.metric(&format!("cut/h/{name}"), step, *v)?;
        }
        ctx.metrics(step, &[("cut/b", cut.b), ("cut/residual", residual)])?;
        if cut.h.iter().all(|&v| v == 0.0) {
            return Err(MethodError::at(
                k,
                "the corrections give a zero cut normal h: the learned weights do not change the plan's gradient at those steps (features that vanish along the plan); correct at other steps",
            ));
        }
        if residual.is_nan() || residual > self.cut_tolerance {
            return Err(MethodError::at(
                k,
                format!(
                    "the cut does not pass through θ_k: |hᵀθ_k + b| / (‖h‖‖θ_k‖ + |b|) = {residual:.2e} > settings.cut_tolerance = {:.1e} (Lemma 5.3.2) — the plan is not optimal enough for the correction to give a valid cut; lower settings.tolerance or raise settings.max_iterations",
                    self.cut_tolerance
                ),
            ));
        }
        Ok(cut)
    }

    fn update(&mut self, theta: &mut [f64], cut: super::Cut, k: usize) -> Result<(), MethodError> {
        self.poly.cut(&cut.h, cut.b);
        self.ellipsoid =
            centre::mve(&self.poly, Some(&self.ellipsoid)).map_err(|e| MethodError::at(k, e))?;
        self.cuts += 1;
        let next = self.centre(k)?;
        theta.copy_from_slice(next.as_slice());
        Ok(())
    }
}

/// `ln Γ(x)` for x a positive multiple of ½ (the unit ball's volume π^{r/2}/Γ(r/2 + 1)).
fn ln_gamma_half_integer(x: f64) -> f64 {
    // Γ(1) = 1, Γ(½) = √π, Γ(x + 1) = x Γ(x).
    let (mut v, mut acc) = if (x.fract() - 0.5).abs() < 1e-12 {
        (0.5, 0.5 * std::f64::consts::PI.ln())
    } else {
        (1.0, 0.0)
    };
    while v + 0.5 < x {
        acc += v.ln();
        v += 1.0;
    }
    acc
}

#[cfg(test)]
mod tests {
    #[test]
    fn unit_ball_volumes() {
        let ln_ball = |r: f64| {
            0.5 * r * std::f64::consts::PI.ln() - super::ln_gamma_half_integer(0.5 * r + 1.0)
        };
        let pi = std::f64::consts::PI;
        for (r, volume) in [
            (1.0, 2.0),
            (2.0, pi),
            (3.0, 4.0 * pi / 3.0),
            (4.0, pi * pi / 2.0),
        ] {
            assert!((ln_ball(r) - f64::ln(volume)).abs() < 1e-12, "r = {r}");
        }
    }
}
