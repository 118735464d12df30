//! Learning from keyframes (Akgun et al. 2012, the thesis's \[155\]; the baseline of Fig. 4.6):
//! a Gaussian mixture over `z = (τ, y)` fitted to the waypoints by EM, and the motion
//! reproduced by Gaussian mixture regression, `ŷ(τ) = E[y | τ]`. A trajectory model, not an
//! objective: a new duration is imposed by rescaling its phase.

use super::reproduction::Reproduction;
use super::{demonstration, demonstration_settings, observation, solver_options};
use nalgebra::{DMatrix, DVector};
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use std::f64::consts::PI;

/// Covariance floor, relative to each coordinate's variance over the data: keeps a component
/// on a few nearly collinear keyframes from collapsing (scikit-learn's `reg_covar`, made
/// scale-free).
const COVARIANCE_FLOOR: f64 = 1e-6;

/// A Gaussian mixture over `z = (τ, y)`.
#[derive(Clone, Debug)]
pub struct Gmm {
    /// Mixing weights π_k.
    pub weights: Vec<f64>,
    /// Means μ_k (time first).
    pub means: Vec<DVector<f64>>,
    /// Covariances Σ_k.
    pub covariances: Vec<DMatrix<f64>>,
}

/// The outcome of [`Gmm::fit`].
#[derive(Clone, Debug)]
pub struct Fitted {
    /// The mixture.
    pub gmm: Gmm,
    /// EM iterations made.
    pub iterations: usize,
    /// Log-likelihood of the data under the mixture.
    pub log_likelihood: f64,
}

/// `log N(z; μ, Σ)` for each component (Σ factored once per component).
struct Densities {
    factors: Vec<(nalgebra::Cholesky<f64, nalgebra::Dyn>, f64)>,
}

impl Densities {
    fn new(gmm: &Gmm) -> Result<Self, String> {
        let factors = gmm
            .covariances
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let c = s.clone().cholesky().ok_or_else(|| {
                    format!(
                        "component {} has a covariance that is not positive definite",
                        k + 1
                    )
                })?;
                let log_det = 2.0 * c.l_dirty().diagonal().iter().map(|d| d.ln()).sum::<f64>();
                Ok((c, log_det))
            })
            .collect::<Result<_, String>>()?;
        Ok(Self { factors })
    }

    fn log_density(&self, k: usize, z: &DVector<f64>, mean: &DVector<f64>) -> f64 {
        let (c, log_det) = &self.factors[k];
        let d = z - mean;
        let w = c.solve(&d);
        -0.5 * (d.dot(&w) + log_det + d.len() as f64 * (2.0 * PI).ln())
    }
}

/// `log Σ exp(a_i)` and the normalized weights `exp(a_i − lse)`.
fn normalize(a: &mut [f64]) -> f64 {
    let top = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lse = top + a.iter().map(|v| (v - top).exp()).sum::<f64>().ln();
    for v in a.iter_mut() {
        *v = (*v - lse).exp();
    }
    lse
}

impl Gmm {
    /// EM on `points` (each `[τ, y…]`) with `components` Gaussians, started from equal slices
    /// of the points sorted by time (the time-based start of GMR, deterministic); stops when the
    /// log-likelihood gains less than `tolerance` (relative) or after `max_iterations`.
    pub fn fit(
        points: &[DVector<f64>],
        components: usize,
        max_iterations: usize,
        tolerance: f64,
    ) -> Result<Fitted, String> {
        let n = points.len();
        if components == 0 || components > n {
            return Err(format!(
                "`components` = {components}: give between 1 and the number of waypoints ({n})"
            ));
        }
        let dim = points[0].len();
        let mean_of = |rows: &[&DVector<f64>]| {
            rows.iter().fold(DVector::zeros(dim), |s, z| s + *z) / rows.len() as f64
        };
        let all: Vec<&DVector<f64>> = points.iter().collect();
        let centre = mean_of(&all);
        let spread = all.iter().fold(DVector::zeros(dim), |s, z| {
            s + (*z - &centre).map(|v| v * v)
        }) / n as f64;
        let floor = DMatrix::from_diagonal(&spread.map(|v| COVARIANCE_FLOOR * v.max(1e-12)));
        let covariance = |rows: &[(&DVector<f64>, f64)], mean: &DVector<f64>, total: f64| {
            rows.iter().fold(floor.clone(), |s, (z, r)| {
                let d = *z - mean;
                s + &d * d.transpose() * (*r / total)
            })
        };

        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| points[a][0].total_cmp(&points[b][0]));
        let mut gmm = Gmm {
            weights: Vec::new(),
            means: Vec::new(),
            covariances: Vec::new(),
        };
        for k in 0..components {
            let slice: Vec<&DVector<f64>> = order[k * n / components..(k + 1) * n / components]
                .iter()
                .map(|&i| &points[i])
                .collect();
            let mean = mean_of(&slice);
            let rows: Vec<(&DVector<f64>, f64)> = slice.iter().map(|z| (*z, 1.0)).collect();
            gmm.covariances
                .push(covariance(&rows, &mean, slice.len() as f64));
            gmm.means.push(mean);
            gmm.weights.push(slice.len() as f64 / n as f64);
        }

        let mut previous = f64::NEG_INFINITY;
        let mut resp = vec![vec![0.0; components]; n];
        for iteration in 1..=max_iterations.max(1) {
            // E step: responsibilities and the log-likelihood of the current mixture.
            let densities = Densities::new(&gmm)?;
            let mut log_likelihood = 0.0;
            for (z, r) in points.iter().zip(resp.iter_mut()) {
                for (k, rk) in r.iter_mut().enumerate() {
                    *rk = gmm.weights[k].ln() + densities.log_density(k, z, &gmm.means[k]);
                }
                log_likelihood += normalize(r);
            }
            if !log_likelihood.is_finite() {
                return Err("the mixture's log-likelihood is not finite".into());
            }
            let converged =
                (log_likelihood - previous).abs() <= tolerance * log_likelihood.abs().max(1.0);
            if converged || iteration == max_iterations.max(1) {
                return Ok(Fitted {
                    gmm,
                    iterations: iteration,
                    log_likelihood,
                });
            }
            previous = log_likelihood;
            // M step.
            for k in 0..components {
                let total: f64 = resp.iter().map(|r| r[k]).sum();
                if total < 1e-9 {
                    return Err(format!(
                        "component {} of {components} lost every waypoint; use fewer components or more waypoints",
                        k + 1
                    ));
                }
                let mean = points
                    .iter()
                    .zip(&resp)
                    .fold(DVector::zeros(dim), |s, (z, r)| s + z * r[k])
                    / total;
                let rows: Vec<(&DVector<f64>, f64)> =
                    points.iter().zip(&resp).map(|(z, r)| (z, r[k])).collect();
                gmm.covariances[k] = covariance(&rows, &mean, total);
                gmm.means[k] = mean;
                gmm.weights[k] = total / n as f64;
            }
        }
        unreachable!("the loop returns at its last iteration")
    }

    /// Gaussian mixture regression: `E[y | τ] = Σ_k h_k(τ) (μ_y,k + Σ_yτ,k (τ − μ_τ,k) / Σ_ττ,k)`,
    /// `h_k ∝ π_k N(τ; μ_τ,k, Σ_ττ,k)`.
    pub fn regress(&self, tau: f64) -> DVector<f64> {
        let mut h: Vec<f64> = (0..self.weights.len())
            .map(|k| {
                let (m, v) = (self.means[k][0], self.covariances[k][(0, 0)]);
                self.weights[k].ln() - 0.5 * ((tau - m).powi(2) / v + (2.0 * PI * v).ln())
            })
            .collect();
        normalize(&mut h);
        let dim = self.means[0].len() - 1;
        h.iter()
            .enumerate()
            .fold(DVector::zeros(dim), |s, (k, hk)| {
                let (m, s_k) = (&self.means[k], &self.covariances[k]);
                let slope = s_k.view((1, 0), (dim, 1)).column(0) / s_k[(0, 0)];
                s + (m.rows(1, dim) + slope * (tau - m[0])) * *hk
            })
    }
}

/// `sparse_demos.keyframes`: the keyframe baseline of thesis Fig. 4.6.
pub struct Keyframes;

impl Method for Keyframes {
    fn name(&self) -> &'static str {
        "sparse_demos.keyframes"
    }
    fn summary(&self) -> &'static str {
        "baseline (thesis Fig. 4.6, [155]): a Gaussian mixture over (time, observation) fitted to the waypoints, the motion reproduced by Gaussian mixture regression"
    }
    fn help(&self) -> &'static str {
        "Learning from keyframes (Akgun et al., the thesis's [155]): the waypoints (τ_i, y*_i) — listed, or drawn from \
         the optimal trajectory under θ* (`waypoints = \"truth\"`), as for sparse_demos — are points of a Gaussian \
         mixture over (τ, y) with `components` Gaussians, fitted by EM from equal time slices (deterministic); the \
         motion is E[y | τ] (Gaussian mixture regression). It learns no objective, so a new duration \
         (`reproduce_horizon` steps of dt) is imposed by rescaling the phase: ŷ(τ) = E[y | τ·T/T_new]. Logs loss \
         (Σ w_i ‖ŷ(τ_i) − y*_i‖² at the waypoints), waypoint_error, em_iterations, log_likelihood and, with \
         reproduce_horizon, reproduction_error / reproduction_max_error against θ*'s optimal motion over the new \
         duration and the series reproduced/<y> and truth/<y> (step = node). The environment's solver is used \
         only for θ*'s motions."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = demonstration_settings();
        s.extend([
            SettingSpec::int(
                "components",
                5,
                "Gaussians in the mixture (at most the number of waypoints)",
            )
            .at_least(1.0),
            SettingSpec::int("em_iterations", 500, "most EM iterations").at_least(1.0),
            SettingSpec::float(
                "em_tolerance",
                1e-10,
                "EM stops when the log-likelihood gains less than this (relative)",
            )
            .at_least(0.0),
            SettingSpec::float("tolerance", 1e-10, "PMP residual tolerance of θ*'s solves")
                .at_least(0.0),
        ]);
        s
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let setup = |reason: String| MethodError::Failed {
            iteration: None,
            reason,
        };
        let observation = observation(task, settings.text("observation")).map_err(setup)?;
        let opts = solver_options(settings);
        let waypoints =
            demonstration(task, settings, observation.as_ref(), &opts).map_err(setup)?;
        let points: Vec<DVector<f64>> = waypoints
            .times
            .iter()
            .zip(&waypoints.values)
            .map(|(t, y)| {
                let mut z = vec![*t];
                z.extend(y.iter());
                DVector::from_vec(z)
            })
            .collect();
        let fitted = Gmm::fit(
            &points,
            settings.count("components"),
            settings.count("em_iterations"),
            settings.float("em_tolerance"),
        )
        .map_err(|e| setup(format!("the mixture fit: {e}")))?;
        let gmm = &fitted.gmm;
        let (mut loss, mut worst) = (0.0, 0.0_f64);
        for ((t, y), w) in waypoints
            .times
            .iter()
            .zip(&waypoints.values)
            .zip(&waypoints.weights)
        {
            let miss = (gmm.regress(*t) - y).norm();
            loss += w * miss * miss;
            worst = worst.max(miss);
        }
        ctx.metrics(
            0,
            &[
                ("loss", loss),
                ("waypoint_error", worst),
                ("em_iterations", fitted.iterations as f64),
                ("log_likelihood", fitted.log_likelihood),
                ("waypoints", waypoints.len() as f64),
            ],
        )?;
        let horizon = settings.count("reproduce_horizon");
        if horizon > 0 {
            let truth =
                Reproduction::new(task, observation.as_ref(), horizon, &opts).map_err(setup)?;
            let phase = task.horizon as f64 / horizon as f64;
            let reproduced: Vec<DVector<f64>> = truth
                .times(task.disc.dt)
                .iter()
                .map(|t| gmm.regress(t * phase))
                .collect();
            truth.log(ctx, &reproduced)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn em_recovers_two_separated_lines_and_gmr_follows_them() {
        // y = 1 + 2τ on [0, 1] and y = 5 − τ on [2, 3], 20 points each.
        let points: Vec<DVector<f64>> = (0..40)
            .map(|i| {
                let (tau, y) = if i < 20 {
                    let t = i as f64 / 19.0;
                    (t, 1.0 + 2.0 * t)
                } else {
                    let t = 2.0 + (i - 20) as f64 / 19.0;
                    (t, 5.0 - t)
                };
                DVector::from_vec(vec![tau, y])
            })
            .collect();
        let fitted = Gmm::fit(&points, 2, 200, 1e-12).unwrap();
        let g = &fitted.gmm;
        assert!((g.weights[0] - 0.5).abs() < 1e-9, "{g:?}");
        assert!((g.means[0][0] - 0.5).abs() < 1e-9 && (g.means[1][0] - 2.5).abs() < 1e-9);
        // Within each line the regression is that line (the lines are exact, so each
        // component's τ–y covariance carries their slope).
        for (tau, y) in [(0.3, 1.6), (0.7, 2.4), (2.2, 2.8), (2.9, 2.1)] {
            let got = g.regress(tau)[0];
            assert!((got - y).abs() < 1e-4, "τ = {tau}: {got} vs {y}");
        }
        // EM never lowers the likelihood: the fit beats its own start (one iteration).
        let start = Gmm::fit(&points, 2, 1, 1e-12).unwrap();
        assert!(fitted.log_likelihood >= start.log_likelihood);
        let err = Gmm::fit(&points, 41, 10, 1e-9).unwrap_err();
        assert!(
            err.contains("between 1 and the number of waypoints (40)"),
            "{err}"
        );
    }
}
