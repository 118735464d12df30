//! `ioc.recovery` (the recovery matrix of one segment, thesis §2.2, E1–E4) and `ioc.kkt` (the
//! inverse-KKT method on the same segment, which ignores the unseen future, eq. 2.61).

use super::{
    common_settings, demo, failed, form, record_weights, solver, true_weights, weight_error,
    Jacobians, Recovery,
};
use nalgebra::DMatrix;
use oclab_core::store::ParamKind;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};

/// `ioc.recovery` (`future = true`: `H = [H1 H2]`, the weights with the future costate) or
/// `ioc.kkt` (`future = false`: `H1` alone, the full-trajectory KKT method applied to a segment).
pub struct IocRecovery {
    future: bool,
}

impl IocRecovery {
    /// `ioc.recovery`.
    pub const RECOVERY: Self = Self { future: true };
    /// `ioc.kkt`.
    pub const KKT: Self = Self { future: false };
}

impl Method for IocRecovery {
    fn name(&self) -> &'static str {
        if self.future {
            "ioc.recovery"
        } else {
            "ioc.kkt"
        }
    }
    fn summary(&self) -> &'static str {
        if self.future {
            "IOC from a trajectory segment by the recovery matrix H(t, l) (thesis §2.2): rank, κ, weights and the identifiability verdict for l = 1, 2, …"
        } else {
            "inverse KKT on a trajectory segment (thesis eq. 2.61): the weights from H1(t, l) alone, ignoring the unseen future (the chapter-2 baseline)"
        }
    }
    fn help(&self) -> &'static str {
        "The features are the learned parameters (`learn = [...]`, a cost linear in them: the lqr's q1, q2, r, or \
         any environment's `cost = \"features\"` weights); their true values are the true weights ω. From start \
         `start` of trajectory `demo` of the data, H(t, l) is grown by the iterative update (Lemma 2.2.2, no \
         inverse) for l = 1 … `max_length` (0: as long as the data allow; H(t, l) needs u_t … u_{t+l}). At every l \
         (the metrics' step) it logs `rank` (singular values of H/‖H‖_F above `rank_tolerance`, or of H itself \
         above `absolute_tolerance` when that is > 0, the authors' `rank(H, 1e-15)`), `kappa` (σ₂/σ₁ of H/‖H‖_F, \
         eq. 2.51; not logged when +∞), `identifiable` (1 when rank = r + n − 1, the kernel is one-dimensional, \
         Lemma 2.2.1), `weight_error` (eq. 2.55 of the solver's ω̂, also below the bound, where the kernel pick is \
         arbitrary) and `theta/<feature>` (ω̂, only where the rank allows a unique estimate: rank r + n − 1, or \
         r + n under noise). At the end: `l_min` (first identifiable l, at step t), `lower_bound` ⌈(r+n−1)/m⌉ \
         (eq. 2.48), the final and true weights as run parameters, and the verdict as the run's stop reason: \
         identifiable from l_min; not identifiable (the rank stays below r + n − 1: fewer observations than the \
         bound, or features admitting two weightings, Lemma 2.2.4); or full rank r + n (no exact weights: noisy \
         data, or a relevant feature missing). `ioc.kkt` does the same with H1 alone (r columns, identifiable \
         at rank r − 1): exact only when the segment reaches the end of a free-end horizon."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = vec![
            SettingSpec::int("start", 0, "start time t of the segment").at_least(0.0),
            SettingSpec::int("max_length", 0, "longest segment length l (0: as long as the data allow)").at_least(0.0),
            SettingSpec::float(
                "rank_tolerance",
                1e-10,
                "rank: singular values of H/‖H‖_F above this (relative) count",
            ).at_least(0.0),
            SettingSpec::float(
                "absolute_tolerance",
                0.0,
                "when > 0: the rank counts singular values of H itself above this instead (the authors' rank(H, 1e-15), on which Fig. 2.3's plateaus depend; form = \"plain\" only)",
            ).at_least(0.0),
        ];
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
        let t = settings.count("start");
        let jacobians = Jacobians::new(task.model(), &task.disc, &task.params, &task.learn, traj);
        let longest = jacobians.longest_segment(t);
        if longest == 0 {
            return Err(failed(format!(
                "settings.start = {t}: H(t, l) needs the controls u_t … u_{{t+l}} with l ≥ 1, and the trajectory has {} controls (start at most {})",
                traj.u.len(),
                traj.u.len().saturating_sub(2)
            )));
        }
        let max_l = match settings.count("max_length") {
            0 => longest,
            l if l <= longest => l,
            l => {
                return Err(failed(format!(
                    "settings.max_length = {l}: from start {t} the trajectory holds segments up to l = {longest}"
                )))
            }
        };
        let form = form(settings);
        let absolute = settings.float("absolute_tolerance");
        if absolute > 0.0 && form == super::Form::Compressed {
            return Err(failed(
                "settings.absolute_tolerance applies to H itself: use form = \"plain\" with it",
            ));
        }
        let relative = settings.float("rank_tolerance");
        let (solver, signed) = (solver(settings), settings.flag("signed_error"));
        let names = task.learned_names();
        let truth = true_weights(task);
        let (n, m, r) = (traj.x[0].len(), traj.u[0].len(), names.len());
        let cols = if self.future { r + n } else { r };
        let bound = cols - 1;

        let mut verdict = Verdict::new(bound, m);
        let mut last_estimate = None;
        for (i, h) in jacobians.growth(t, form).up_to(max_l).enumerate() {
            ctx.check_cancel()?;
            let l = i + 1;
            let h = if self.future {
                h
            } else {
                let rows = h.h1.nrows();
                Recovery {
                    h1: h.h1,
                    h2: DMatrix::zeros(rows, 0),
                }
            };
            let rank = if absolute > 0.0 {
                h.absolute_rank(absolute)
            } else {
                h.rank(relative)
            };
            verdict.observe(l, rank);
            let step = l as u64;
            ctx.metric("rank", step, rank as f64)?;
            ctx.metric("identifiable", step, f64::from(u8::from(rank == bound)))?;
            let kappa = h.rank_index();
            if kappa.is_finite() {
                ctx.metric("kappa", step, kappa)?;
            }
            if let Ok(w) = solver.solve(&h.matrix(), r) {
                let e = weight_error(&w, &truth, signed);
                ctx.metric("weight_error", step, e)?;
                if rank >= bound {
                    for (name, v) in names.iter().zip(w.iter()) {
                        ctx.metric(&format!("theta/{name}"), step, *v)?;
                    }
                    last_estimate = Some(w);
                }
                ctx.progress(step, max_l as u64, e);
            }
        }
        if let Some(l_min) = verdict.l_min {
            ctx.metric("l_min", t as u64, l_min as f64)?;
        }
        ctx.metric("lower_bound", t as u64, verdict.lower_bound() as f64)?;
        record_weights(ctx, ParamKind::True, task, truth.as_slice())?;
        if let Some(w) = last_estimate {
            record_weights(ctx, ParamKind::Final, task, w.as_slice())?;
        }
        ctx.stopped(&verdict.describe(max_l, if self.future { "r + n" } else { "r" }))?;
        Ok(())
    }
}

/// What the ranks over l say about identifiability (Lemmas 2.2.1 and 2.2.4, eq. 2.48).
#[derive(Debug)]
struct Verdict {
    /// `r + n − 1` (or `r − 1` for H1 alone): the rank of a one-dimensional kernel.
    bound: usize,
    /// Control dimension (rows per step).
    m: usize,
    /// First l at the bound.
    l_min: Option<usize>,
    /// First l of full column rank, and the largest rank seen.
    full_from: Option<usize>,
    max_rank: usize,
}

impl Verdict {
    fn new(bound: usize, m: usize) -> Self {
        Self {
            bound,
            m,
            l_min: None,
            full_from: None,
            max_rank: 0,
        }
    }

    /// The necessary length ⌈(r + n − 1)/m⌉ (eq. 2.48).
    fn lower_bound(&self) -> usize {
        self.bound.div_ceil(self.m)
    }

    fn observe(&mut self, l: usize, rank: usize) {
        self.max_rank = self.max_rank.max(rank);
        if rank == self.bound && self.l_min.is_none() {
            self.l_min = Some(l);
        }
        if rank > self.bound && self.full_from.is_none() {
            self.full_from = Some(l);
        }
    }

    /// The verdict after lengths 1 … `max_l`; `cols` names the column count (`r + n`).
    fn describe(&self, max_l: usize, cols: &str) -> String {
        let bound = self.bound;
        let mut out = match (self.l_min, self.full_from) {
            (Some(l), _) => format!(
                "identifiable from l = {l}: rank H = {cols} − 1 = {bound} (the necessary length ⌈({cols} − 1)/m⌉ is {})",
                self.lower_bound()
            ),
            (None, Some(l)) => format!(
                "full column rank {cols} = {} from l = {l}: no weights make the segment exactly optimal — noisy data (test the rank index κ instead, ioc.incremental) or a relevant feature missing from the candidates (Lemma 2.2.4)",
                bound + 1
            ),
            (None, None) if self.m * max_l < bound => format!(
                "not identifiable: too few observations — l ≤ {max_l} gives at most {} rows, rank {cols} − 1 = {bound} needs l ≥ {}",
                self.m * max_l,
                self.lower_bound()
            ),
            (None, None) => format!(
                "not identifiable: the rank stays at {} < {cols} − 1 = {bound} up to l = {max_l} — the candidate features admit more than one weighting (dependent features, Lemma 2.2.4) or the segment is not informative enough",
                self.max_rank
            ),
        };
        if let (Some(_), Some(full)) = (self.l_min, self.full_from) {
            out.push_str(&format!(
                "; full column rank from l = {full} (noise or a missing feature)"
            ));
        }
        out
    }
}
