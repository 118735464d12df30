//! `ioc.multiphase` — Algorithm 2 of thesis §2.4: Algorithm 1 at every start time of a long
//! trajectory, holding the previous estimate where no window up to `l_max` passes the rank
//! test (it straddles a phase switch), and the phase starts read from the jumps of ω̂(t) —
//! and `ioc.kkt_window`, the windowed-KKT baseline beside it (E10, Table 2.3).

use super::incremental::{rank_test, rank_test_settings};
use super::{common_settings, demo, failed, solver, Form, Jacobians, RankTest, WeightSolver};
use nalgebra::DVector;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};

/// `ioc.multiphase` (`windowed = false`) or `ioc.kkt_window` (`windowed = true`).
pub struct IocMultiphase {
    windowed: bool,
}

impl IocMultiphase {
    /// `ioc.multiphase`.
    pub const RECOVERY: Self = Self { windowed: false };
    /// `ioc.kkt_window`.
    pub const KKT_WINDOW: Self = Self { windowed: true };
}

/// The settings both share: the phase detection, and the common ones with the compressed form
/// first (the windows are long).
fn shared_settings() -> Vec<SettingSpec> {
    let mut s: Vec<SettingSpec> = common_settings()
        .into_iter()
        .filter(|s| s.name != "form" && s.name != "signed_error")
        .collect();
    s.extend([
        SettingSpec::choice(
            "form",
            &["compressed", "plain"],
            "keep the square surrogate S with SᵀS = HᵀH (`compressed`, spec §2.5, O((r+n)³) per step) or H itself (`plain`, ml rows)",
        ),
        SettingSpec::float(
            "jump",
            0.05,
            "a new phase starts where ω̂(t) moves farther than this (Euclidean) from the estimate the current phase began with",
        ),
        SettingSpec::int(
            "min_phase_length",
            10,
            "detected phases shorter than this are merged into the next (transient estimates around a switch)",
        ),
        SettingSpec::text(
            "segment_feature",
            "",
            "label each step `active` where ω̂ of this learned weight (e.g. `w_acceleration`, thesis §2.6.1) exceeds `segment_threshold`, and score the labels against the data's phase weights; empty: no segmentation",
        ),
        SettingSpec::float(
            "segment_threshold",
            0.8,
            "ω_th of the segmentation (thesis: 0.8 and 0.9)",
        ),
    ]);
    s
}

impl Method for IocMultiphase {
    fn name(&self) -> &'static str {
        if self.windowed {
            "ioc.kkt_window"
        } else {
            "ioc.multiphase"
        }
    }
    fn summary(&self) -> &'static str {
        if self.windowed {
            "windowed KKT (the multi-phase baseline of thesis §2.4): weights from H1(t, L) over a fixed window at every start time, ignoring the future"
        } else {
            "multi-phase IOC (thesis Algorithm 2): the weights ω̂(t) at every start time, held across phase switches, and the detected phase starts"
        }
    }
    fn help(&self) -> &'static str {
        "Features: the learned parameters (as ioc.recovery), one union set for every phase. ioc.multiphase: for each \
         start t = 0 … T−1 of trajectory `demo`, H(t, l) grows (compressed by default) until the rank test passes \
         (κ ≥ `gamma` from r + n rows, or `accept = \"rank\"` for noise-free data) with l ≤ `max_length` (l_max); \
         ω̂(t) is then the weight solve, else ω̂(t) = ω̂(t−1) (Case B: the window straddles a switch; eq. 2.81). \
         ioc.kkt_window: ω̂(t) = argmin ‖H1(t, L)ω‖² s.t. Σω = 1 over the fixed window L = `window` (shorter at the \
         end of the data), the windowed-KKT method [28]. Both: phases are read from ω̂(t) — a new one starts where \
         ω̂(t) moves farther than `jump` from the estimate its phase began with; phases shorter than \
         `min_phase_length` are merged into the next. Logs per t (the step): `theta/<feature>`, `held` (1 where \
         ω̂(t) is held), `weight_error` = min over c ≠ 0 of ‖cω̂(t) − ω(t)‖ with ω(t) the true weights of t's phase \
         (from the data's `phases`), and for ioc.multiphase `l_min`, `kappa`. At step 0: `mean_weight_error` (eq. \
         2.82 literally: the T + 1 terms t = 0 … T summed and divided by T; starts before the first estimate take \
         the first one), `mean_l_min`, `phases_detected`; `phase_start/<j>` (j = 1, 2, …) the detected starts and \
         `true_phase_start/<j>` the data's. The stop reason lists both. With `segment_feature` set (thesis §2.6.1, \
         E13): `active` per t (1 where ω̂_f(t) > `segment_threshold`), and at step 0 `segmentation_accuracy` (the \
         thesis's formula as written, ½(TAS/(TAS+FBS) + TBS/(TBS+FAS)), TAS = active steps labelled active, FBS = \
         between-phase steps labelled active, …), `balanced_accuracy` (½(TAS/(TAS+FAS) + TBS/(TBS+FBS)), spec \
         §10.16), `mean_theta_active/<feature>` and `mean_theta_between/<feature>` (ω̂ averaged over the steps \
         labelled each way); a step is truly active where its phase's true weights, normalized to Σω = 1, put more \
         than the threshold on f."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = if self.windowed {
            vec![SettingSpec::int(
                "window",
                950,
                "window length L (thesis: 950 and 1000)",
            )]
        } else {
            let mut s = vec![SettingSpec::int(
                "max_length",
                1000,
                "l_max: the longest window tried from a start (thesis: 1000, longer than every phase)",
            ).at_least(0.0)];
            s.extend(rank_test_settings(100.0));
            s
        };
        s.extend(shared_settings());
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
        let phases = &task.data[settings.count("demo")].phases;
        let form = match settings.text("form") {
            "plain" => Form::Plain,
            _ => Form::Compressed,
        };
        let solver = solver(settings);
        let names = task.learned_names();
        let r = names.len();
        let m = traj.u[0].len();
        let jacobians = Jacobians::new(task.model(), &task.disc, &task.params, &task.learn, traj);
        // t = 0 … T with T + 1 = the number of controls; windows start at t ≤ T − 1.
        let last = traj.u.len() - 1;
        let truth_at = |t: usize| -> DVector<f64> {
            let params = phases
                .iter()
                .rev()
                .find(|p| p.start <= t)
                .map_or(&task.params, |p| &p.params);
            DVector::from_iterator(r, task.learn.iter().map(|&i| params[i]))
        };

        let windows = if self.windowed {
            match settings.count("window") {
                0 => return Err(failed("settings.window must be at least 1")),
                length => Windows::Fixed { length },
            }
        } else {
            match settings.count("max_length") {
                0 => return Err(failed("settings.max_length must be at least 1")),
                max_length => Windows::Shortest {
                    test: rank_test(settings)?,
                    max_length,
                },
            }
        };
        let found = window_estimates(&jacobians, windows, form, solver, m, |t| {
            ctx.progress(t as u64 + 1, last as u64, 0.0);
            ctx.check_cancel()
        })?;
        let mut estimates: Vec<Option<DVector<f64>>> = vec![None; last + 1];
        let mut held = vec![true; last + 1];
        let mut lengths = Vec::new();
        for (t, e) in found.into_iter().enumerate() {
            let Some(e) = e else { continue };
            if let Some(kappa) = e.kappa {
                ctx.metric("l_min", t as u64, e.length as f64)?;
                ctx.metric("kappa", t as u64, kappa)?;
                lengths.push(e.length as f64);
            }
            estimates[t] = Some(e.omega);
            held[t] = false;
        }
        // Hold the previous estimate (eq. 2.81); starts before the first estimate take it.
        let Some(first) = estimates.iter().flatten().next().cloned() else {
            return Err(failed(
                "no start time passed the rank test within max_length: no weights to hold — lower gamma, or more data per phase",
            ));
        };
        let mut current = first;
        let omega: Vec<DVector<f64>> = estimates
            .iter()
            .map(|e| {
                if let Some(w) = e {
                    current = w.clone();
                }
                current.clone()
            })
            .collect();

        let mut total = 0.0;
        for (t, w) in omega.iter().enumerate() {
            let step = t as u64;
            let truth = truth_at(t);
            let term = super::weight_error(w, &truth, false) * truth.norm();
            total += term;
            ctx.metric("weight_error", step, term)?;
            ctx.metric("held", step, f64::from(u8::from(held[t])))?;
            for (name, v) in names.iter().zip(w.iter()) {
                ctx.metric(&format!("theta/{name}"), step, *v)?;
            }
        }
        let starts = detect_phases(
            &omega,
            settings.float("jump"),
            settings.count("min_phase_length"),
        );
        let mean_error = total / last as f64;
        ctx.metric("mean_weight_error", 0, mean_error)?;
        if !lengths.is_empty() {
            let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
            ctx.metric("mean_l_min", 0, mean)?;
        }
        ctx.metric("phases_detected", 0, starts.len() as f64)?;
        for (j, &s) in starts.iter().enumerate() {
            ctx.metric(&format!("phase_start/{}", j + 1), 0, s as f64)?;
        }
        for (j, p) in phases.iter().enumerate() {
            ctx.metric(&format!("true_phase_start/{}", j + 1), 0, p.start as f64)?;
        }
        let segment = settings.text("segment_feature");
        if !segment.is_empty() {
            let truth: Vec<DVector<f64>> = (0..omega.len()).map(truth_at).collect();
            let threshold = settings.float("segment_threshold");
            log_segmentation(ctx, &names, &omega, &truth, segment, threshold)?;
        }
        let list = |v: &[usize]| {
            v.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let truth: Vec<usize> = phases.iter().map(|p| p.start).collect();
        ctx.stopped(&format!(
            "{} phases detected, starting at t = {}{}; e_ω (2.82) = {mean_error:.3e}",
            starts.len(),
            list(&starts),
            if truth.is_empty() {
                String::new()
            } else {
                format!(" (the data's: {})", list(&truth))
            }
        ))?;
        Ok(())
    }
}

/// Labels each step active where ω̂'s share of the learned weight `feature` exceeds `threshold`,
/// scores the labels against the true weights `truth` (per step) and logs `active`,
/// `segmentation_accuracy`, `balanced_accuracy` and the mean ω̂ of each class.
fn log_segmentation(
    ctx: &mut RunContext,
    names: &[String],
    omega: &[DVector<f64>],
    truth: &[DVector<f64>],
    feature: &str,
    threshold: f64,
) -> Result<(), MethodError> {
    let f = names.iter().position(|n| n == feature).ok_or_else(|| {
        failed(format!(
            "settings.segment_feature: `{feature}` is not a learned weight (learned: {})",
            names.join(", ")
        ))
    })?;
    let active = |w: &DVector<f64>| w[f] / w.sum() > threshold;
    let labels: Vec<bool> = omega.iter().map(active).collect();
    let truth: Vec<bool> = truth.iter().map(active).collect();
    let scores = Segmentation::score(&labels, &truth).ok_or_else(|| {
        failed(format!(
            "settings.segment_feature: the data's phases are all {} at ω_th = {threshold}: nothing to segment",
            if truth[0] { "active" } else { "between" }
        ))
    })?;
    for (t, &a) in labels.iter().enumerate() {
        ctx.metric("active", t as u64, f64::from(u8::from(a)))?;
    }
    ctx.metric("segmentation_accuracy", 0, scores.as_written)?;
    ctx.metric("balanced_accuracy", 0, scores.balanced)?;
    for (class, wanted) in [("active", true), ("between", false)] {
        let steps: Vec<&DVector<f64>> = omega
            .iter()
            .zip(&labels)
            .filter(|(_, &a)| a == wanted)
            .map(|(w, _)| w)
            .collect();
        if steps.is_empty() {
            continue;
        }
        let mean = steps
            .iter()
            .fold(DVector::zeros(names.len()), |acc, w| acc + *w)
            / steps.len() as f64;
        for (name, v) in names.iter().zip(mean.iter()) {
            ctx.metric(&format!("mean_theta_{class}/{name}"), 0, *v)?;
        }
    }
    Ok(())
}

/// How each start time's window is chosen.
#[derive(Clone, Copy, Debug)]
pub enum Windows {
    /// Algorithm 2: the shortest window up to `max_length` that passes `test`.
    Shortest {
        /// The rank test.
        test: RankTest,
        /// l_max.
        max_length: usize,
    },
    /// The windowed-KKT baseline: `H1` alone over the fixed window `length` (shorter at the
    /// end of the data).
    Fixed {
        /// L.
        length: usize,
    },
}

/// One start time's estimate.
#[derive(Clone, Debug)]
pub struct WindowEstimate {
    /// The window length l.
    pub length: usize,
    /// Its rank index κ ([`Windows::Shortest`] only).
    pub kappa: Option<f64>,
    /// ω̂(t), `Σ ω̂_i = 1`.
    pub omega: DVector<f64>,
}

/// ω̂(t) for every start `t = 0 … K − 2` of the trajectory behind `jac` (`None` where no
/// window qualifies); `each(t)` runs after every start (progress, cancellation).
pub fn window_estimates(
    jac: &Jacobians,
    windows: Windows,
    form: Form,
    solver: WeightSolver,
    m: usize,
    mut each: impl FnMut(usize) -> Result<(), MethodError>,
) -> Result<Vec<Option<WindowEstimate>>, MethodError> {
    let r = jac.weights();
    let mut out = Vec::with_capacity(jac.len());
    for t in 0..jac.len().saturating_sub(1) {
        let found = match windows {
            Windows::Shortest { test, max_length } => {
                let growth = jac.growth(t, form).up_to(max_length);
                test.first_accepted(growth, m)
                    .ok()
                    .map(|(l, kappa, h)| (l, Some(kappa), h.matrix()))
            }
            // H1 needs r − 1 rows at least.
            Windows::Fixed { length } => {
                let l = length.min(jac.longest_segment(t));
                (m * l + 1 >= r)
                    .then(|| jac.growth(t, form).up_to(l).last())
                    .flatten()
                    .map(|h| (l, None, h.h1))
            }
        };
        let estimate = match found {
            Some((length, kappa, h)) => {
                let omega = solver
                    .solve(&h, r)
                    .map_err(|why| MethodError::at(t, format!("start {t}: {why}")))?;
                Some(WindowEstimate {
                    length,
                    kappa,
                    omega,
                })
            }
            None => None,
        };
        out.push(estimate);
        each(t)?;
    }
    Ok(out)
}

/// The scores of a segmentation into active and between-phase steps (thesis §2.6.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segmentation {
    /// The thesis's accuracy as written: `½(TAS/(TAS+FBS) + TBS/(TBS+FAS))`, the mean of the two
    /// classes' precisions (a class never labelled scores 0).
    pub as_written: f64,
    /// The balanced accuracy `½(TAS/(TAS+FAS) + TBS/(TBS+FBS))`, the mean of the two classes'
    /// recalls.
    pub balanced: f64,
}

impl Segmentation {
    /// Scores `labels` (true: active) against `truth`; `None` when the truth has one class only.
    pub fn score(labels: &[bool], truth: &[bool]) -> Option<Self> {
        let count = |l: bool, t: bool| {
            labels
                .iter()
                .zip(truth)
                .filter(|&(&a, &b)| a == l && b == t)
                .count() as f64
        };
        let (tas, tbs) = (count(true, true), count(false, false));
        let (fas, fbs) = (count(false, true), count(true, false));
        if tas + fas == 0.0 || tbs + fbs == 0.0 {
            return None;
        }
        let ratio = |a: f64, b: f64| if a + b > 0.0 { a / (a + b) } else { 0.0 };
        Some(Self {
            as_written: 0.5 * (ratio(tas, fbs) + ratio(tbs, fas)),
            balanced: 0.5 * (ratio(tas, fas) + ratio(tbs, fbs)),
        })
    }
}

/// Phase starts from the estimates ω̂(0), ω̂(1), …: a new phase begins where ω̂(t) is farther
/// than `jump` from the estimate the current phase began with; phases shorter than
/// `min_length` are merged into the next one (their start is dropped).
pub fn detect_phases(omega: &[DVector<f64>], jump: f64, min_length: usize) -> Vec<usize> {
    let mut starts = vec![0];
    let mut anchor = match omega.first() {
        Some(w) => w,
        None => return Vec::new(),
    };
    for (t, w) in omega.iter().enumerate().skip(1) {
        if (w - anchor).norm() > jump {
            if t - starts[starts.len() - 1] < min_length && starts.len() > 1 {
                starts.pop();
            }
            starts.push(t);
            anchor = w;
        }
    }
    starts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_start_at_jumps_and_short_transients_merge_into_the_next() {
        let w = |a: f64| DVector::from_column_slice(&[a, 1.0 - a]);
        let mut omega: Vec<DVector<f64>> = (0..100).map(|_| w(0.75)).collect();
        omega.extend([w(0.6), w(0.55), w(0.52)]); // a transient at 100–102
        omega.extend((0..100).map(|_| w(0.5)));
        omega.extend((0..50).map(|i| w(0.2 + 1e-4 * i as f64))); // small drift within a phase
        assert_eq!(detect_phases(&omega, 0.05, 10), vec![0, 103, 203]);
        assert_eq!(detect_phases(&omega[..100], 0.05, 10), vec![0]);
    }

    /// 6 truly active steps of which 4 are labelled so, 4 between steps of which 1 is labelled
    /// active: TAS = 4, FAS = 2, TBS = 3, FBS = 1.
    #[test]
    fn segmentation_scores_follow_the_thesis_formula_and_the_balanced_one() {
        let truth = [
            true, true, true, true, true, true, false, false, false, false,
        ];
        let labels = [
            true, true, true, true, false, false, true, false, false, false,
        ];
        let s = Segmentation::score(&labels, &truth).unwrap();
        assert!((s.as_written - 0.5 * (4.0 / 5.0 + 3.0 / 5.0)).abs() < 1e-15);
        assert!((s.balanced - 0.5 * (4.0 / 6.0 + 3.0 / 4.0)).abs() < 1e-15);
        assert_eq!(Segmentation::score(&labels, &[true; 10]), None);
        let perfect = Segmentation::score(&truth, &truth).unwrap();
        assert_eq!((perfect.as_written, perfect.balanced), (1.0, 1.0));
    }
}
