//! `ioc.incremental` — Algorithm 1 of thesis §2.3: from each start time t, grow the segment
//! until the rank index κ of `H(t, l)/‖H‖_F` reaches γ, then solve for the weights (E5–E9).

use super::{
    common_settings, demo, failed, form, record_weights, solver, true_weights, weight_error,
    Growth, Jacobians,
};
use nalgebra::DVector;
use oclab_core::store::ParamKind;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};

/// `ioc.incremental`.
pub struct IocIncremental;

/// The rank test of Algorithm 1 (eq. 2.51–2.52 with the spec's §3.2 safeguards).
#[derive(Clone, Copy, Debug)]
pub struct RankTest {
    /// Threshold γ: accept when κ ≥ γ.
    pub gamma: f64,
    /// κ counts only when H has at least `min_rows_factor · (r + n)` rows (the authors' gate:
    /// 2 for Tables 2.1–2.2, 1 for Figs 2.8–2.9); below, κ = 0.
    pub min_rows_factor: usize,
    /// κ = 0 when σ₂(H̄) is below this (both smallest singular values at rounding level).
    pub zero_tolerance: f64,
    /// Noise-free data: accept instead when the rank of H̄ (singular values above this
    /// tolerance) is r + n − 1 — κ is then +∞ or meaningless (spec §3.2).
    pub exact_rank: Option<f64>,
}

impl RankTest {
    /// κ of `h = H(t, l)` (`m` controls per step), gated.
    pub fn kappa(&self, h: &super::Recovery, m: usize, l: usize) -> f64 {
        let cols = h.h1.ncols() + h.h2.ncols();
        if m * l < self.min_rows_factor * cols {
            return 0.0;
        }
        let s = h.normalized_singular_values();
        if s[1] < self.zero_tolerance {
            0.0
        } else {
            s[1] / s[0].max(1e-300)
        }
    }

    /// Grows `growth` until κ ≥ γ: the first such `(l, κ, H)`, or `None` with the largest κ
    /// seen when the data run out first.
    pub fn first_accepted(
        &self,
        growth: Growth<'_>,
        m: usize,
    ) -> Result<(usize, f64, super::Recovery), f64> {
        let mut best = 0.0_f64;
        for (i, h) in growth.enumerate() {
            if let Some(tolerance) = self.exact_rank {
                let bound = h.h1.ncols() + h.h2.ncols() - 1;
                if h.rank(tolerance) == bound {
                    let kappa = self.kappa(&h, m, i + 1);
                    return Ok((i + 1, kappa, h));
                }
                continue;
            }
            let kappa = self.kappa(&h, m, i + 1);
            if kappa >= self.gamma {
                return Ok((i + 1, kappa, h));
            }
            best = best.max(kappa);
        }
        Err(best)
    }
}

/// The rank-test settings (shared with the multi-phase method).
pub(crate) fn rank_test_settings(gamma: f64) -> Vec<SettingSpec> {
    vec![
        SettingSpec::float("gamma", gamma, "threshold γ of the rank index: a window is accepted when κ = σ₂/σ₁ of H/‖H‖_F reaches it (eq. 2.52; thesis: 45 for the arm's Tables 2.1–2.2, 100 multi-phase)").at_least(0.0),
        SettingSpec::int("min_rows_factor", 1, "κ counts only when H(t, l) has at least this many times r + n rows (else 0): 1, or 2 as the authors' code for Tables 2.1–2.2 (a wide H with r + n − 1 rows has κ = ∞ for any data; spec §3.2)").at_least(0.0),
        SettingSpec::float("zero_tolerance", 1e-12, "κ = 0 when the second-smallest singular value of H/‖H‖_F is below this (both at rounding level: the rank is below r + n − 1)").at_least(0.0),
        SettingSpec::choice("accept", &["kappa", "rank"], "accept a window when κ ≥ γ (`kappa`, noisy data) or when the rank of H/‖H‖_F with `rank_tolerance` is r + n − 1 (`rank`, noise-free data, where κ is +∞ or rounding noise)"),
        SettingSpec::float("rank_tolerance", 1e-9, "with accept = \"rank\": singular values of H/‖H‖_F above this count").at_least(0.0),
    ]
}

/// The settings' rank test.
pub(crate) fn rank_test(settings: &Settings) -> Result<RankTest, MethodError> {
    let test = RankTest {
        gamma: settings.float("gamma"),
        min_rows_factor: settings.count("min_rows_factor"),
        zero_tolerance: settings.float("zero_tolerance"),
        exact_rank: (settings.text("accept") == "rank").then(|| settings.float("rank_tolerance")),
    };
    let positive = test.gamma > 0.0 && test.zero_tolerance >= 0.0; // false for NaN too
    if !positive || test.min_rows_factor == 0 {
        return Err(failed(
            "settings.gamma must be positive, min_rows_factor at least 1 and zero_tolerance non-negative",
        ));
    }
    Ok(test)
}

impl Method for IocIncremental {
    fn name(&self) -> &'static str {
        "ioc.incremental"
    }
    fn summary(&self) -> &'static str {
        "incremental IOC (thesis Algorithm 1): for every start time, the shortest segment whose rank index κ reaches γ, and its weights"
    }
    fn help(&self) -> &'static str {
        "Features: the learned parameters (as ioc.recovery). For each start t (`start` ≥ 0: that one; −1: t = 0, 1, … \
         until the first start whose window runs out of data, the thesis's offline sweep), H(t, l) grows by the \
         iterative update from l = 1 until κ(t, l) ≥ `gamma` (κ = σ₂/σ₁ of H/‖H‖_F, gated by `min_rows_factor` and \
         `zero_tolerance`; or, with `accept = \"rank\"` for noise-free data, until the rank of H/‖H‖_F is r + n − 1), or \
         `max_length`, or the data run out. l_min(t) is that l (`authors_length_count` adds 1, \
         as the authors' counter, which Table 2.1's 8 % floor needs with min_rows_factor = 2). Logs per start (the \
         metrics' step is t): `l_min`, `kappa`, `weight_error` (eq. 2.55) and `theta/<feature>` (ω̂(t), Σω̂ = 1 by \
         `solver`). At step 0: `mean_l_min`, `mean_l_min_fraction` (mean l_min/T, T the data's last control index, \
         Tables 2.1–2.2), `mean_weight_error`, `successful_starts`. Final parameters: the mean ω̂ over successful \
         starts. The stop reason says how many starts succeeded and, when none did, the largest κ seen."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = vec![
            SettingSpec::int(
                "start",
                -1,
                "start time t (−1: every start from 0 until one runs out of data)",
            )
            .at_least(-1.0),
            SettingSpec::int(
                "max_length",
                0,
                "longest segment tried (0: as long as the data allow)",
            )
            .at_least(0.0),
            SettingSpec::flag(
                "authors_length_count",
                false,
                "report l_min + 1, as the authors' code (Table 2.1's 8 % floor)",
            ),
        ];
        s.extend(rank_test_settings(45.0));
        s.extend(common_settings());
        s
    }
    fn needs_data(&self) -> bool {
        true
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
        let traj = demo(task, settings)?;
        let test = rank_test(settings)?;
        let (form, solver) = (form(settings), solver(settings));
        let signed = settings.flag("signed_error");
        let offset = usize::from(settings.flag("authors_length_count"));
        let names = task.learned_names();
        let truth = true_weights(task);
        let m = traj.u[0].len();
        let jacobians = Jacobians::new(task.model(), &task.disc, &task.params, &task.learn, traj);
        let horizon = traj.u.len() - 1;
        let starts: Vec<usize> = match settings.int("start") {
            -1 => (0..horizon).collect(),
            t if t >= 0 && (t as usize) < horizon => vec![t as usize],
            t => {
                return Err(failed(format!(
                    "settings.start = {t}: the trajectory's starts are 0 … {} (or −1 for all)",
                    horizon.saturating_sub(1)
                )))
            }
        };
        let max_length = match settings.count("max_length") {
            0 => usize::MAX,
            l => l,
        };

        let (mut lengths, mut errors) = (Vec::new(), Vec::new());
        let mut mean = DVector::zeros(names.len());
        let mut ran_out = None;
        for &t in &starts {
            ctx.check_cancel()?;
            let growth = jacobians.growth(t, form).up_to(max_length);
            let (l, kappa, h) = match test.first_accepted(growth, m) {
                Ok(found) => found,
                Err(best) => {
                    ran_out = Some((t, best));
                    break;
                }
            };
            let step = t as u64;
            let l_min = l + offset;
            ctx.metric("l_min", step, l_min as f64)?;
            ctx.metric("kappa", step, kappa)?;
            lengths.push(l_min as f64);
            match solver.solve(&h.matrix(), names.len()) {
                Ok(w) => {
                    let e = weight_error(&w, &truth, signed);
                    ctx.metric("weight_error", step, e)?;
                    for (name, v) in names.iter().zip(w.iter()) {
                        ctx.metric(&format!("theta/{name}"), step, *v)?;
                    }
                    errors.push(e);
                    mean += &w;
                }
                Err(why) => return Err(MethodError::at(t, format!("start {t}, l = {l}: {why}"))),
            }
            ctx.progress(
                step + 1,
                starts.len() as u64,
                *errors.last().unwrap_or(&0.0),
            );
        }

        let count = lengths.len();
        let average = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let describe_gate = match test.exact_rank {
            Some(tol) => format!("rank r + n − 1 (tolerance {tol:e})"),
            None => format!("κ ≥ γ = {}", test.gamma),
        };
        let reason = match (count, ran_out) {
            (0, Some((t, best))) => format!(
                "no start reached {describe_gate}: the window from t = {t} ran out of data (largest κ {best:.3e}) — more data, a smaller γ, or less noise"
            ),
            (_, Some((t, _))) if starts.len() > 1 => format!(
                "{describe_gate} from {count} start times (t = 0 … {}); the window from t = {t} ran out of data",
                count - 1
            ),
            _ => format!("{describe_gate} from {count} of {} start times", starts.len()),
        };
        if count > 0 {
            ctx.metrics(
                0,
                &[
                    ("mean_l_min", average(&lengths)),
                    ("mean_l_min_fraction", average(&lengths) / horizon as f64),
                    ("mean_weight_error", average(&errors)),
                    ("successful_starts", count as f64),
                ],
            )?;
            mean /= count as f64;
            record_weights(ctx, ParamKind::Final, task, mean.as_slice())?;
        }
        record_weights(ctx, ParamKind::True, task, truth.as_slice())?;
        ctx.stopped(&reason)?;
        Ok(())
    }
}
