//! Metric curves over iterations, aggregated over the seeds of an entry: what the dashboard
//! plots.

use crate::store::{ParamKind, Store, StoreError};
use serde::Serialize;
use std::collections::BTreeMap;

/// A metric over iterations, aggregated over runs: mean and min–max band per step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Band {
    /// Steps (iterations), increasing.
    pub steps: Vec<u64>,
    /// Mean over the runs that logged the step.
    pub mean: Vec<f64>,
    /// Smallest value at the step.
    pub lo: Vec<f64>,
    /// Largest value at the step.
    pub hi: Vec<f64>,
    /// Runs that contributed.
    pub runs: usize,
}

/// A run's metric `name` as `(step, value)`, the last value logged per step, finite only.
pub fn series(store: &Store, key: &str, name: &str) -> Result<Vec<(u64, f64)>, StoreError> {
    let mut out: Vec<(u64, f64)> = Vec::new();
    for row in store.metrics(key, Some(name))? {
        if !row.value.is_finite() {
            continue;
        }
        match out.last_mut() {
            Some((s, v)) if *s == row.step => *v = row.value,
            _ => out.push((row.step, row.value)),
        }
    }
    Ok(out)
}

/// The relative parameter error ‖θ_k − θ*‖ / ‖θ*‖ of a run over iterations: its
/// `theta_error` metric if it logged one, else computed from its `theta/NAME` series and true
/// parameters (over the names it logged). Empty when it has neither.
pub fn param_error_series(store: &Store, key: &str) -> Result<Vec<(u64, f64)>, StoreError> {
    let logged = series(store, key, "theta_error")?;
    if !logged.is_empty() {
        return Ok(logged);
    }
    let truth: BTreeMap<String, f64> = store
        .params(key)?
        .into_iter()
        .filter(|(k, _, _)| *k == ParamKind::True)
        .map(|(_, n, v)| (n, v))
        .collect();
    let mut by_step: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
    let mut norm = 0.0;
    let mut names = 0;
    for name in store.metric_names(key)? {
        let Some(param) = name.strip_prefix("theta/") else {
            continue;
        };
        let Some(&t) = truth.get(param) else { continue };
        norm += t * t;
        names += 1;
        for (step, v) in series(store, key, &name)? {
            let e = by_step.entry(step).or_default();
            e.0 += (v - t) * (v - t);
            e.1 += 1;
        }
    }
    if names == 0 {
        return Ok(Vec::new());
    }
    let norm = norm.sqrt().max(f64::MIN_POSITIVE);
    Ok(by_step
        .into_iter()
        .filter(|(_, (_, n))| *n == names)
        .map(|(s, (sq, _))| (s, sq.sqrt() / norm))
        .collect())
}

/// Mean and min–max band over several series, at every step some series has, thinned to at
/// most `max_points` steps (evenly, keeping the first and the last). `None` when no series
/// has two steps (nothing to draw as a curve).
pub fn band(all: &[Vec<(u64, f64)>], max_points: usize) -> Option<Band> {
    let used: Vec<&Vec<(u64, f64)>> = all.iter().filter(|s| !s.is_empty()).collect();
    if !used.iter().any(|s| s.len() >= 2) {
        return None;
    }
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for s in &used {
        for &(step, v) in s.iter() {
            at.entry(step).or_default().push(v);
        }
    }
    let steps: Vec<u64> = at.keys().copied().collect();
    let keep: Vec<u64> = thin(&steps, max_points.max(2));
    let mut b = Band {
        steps: Vec::new(),
        mean: Vec::new(),
        lo: Vec::new(),
        hi: Vec::new(),
        runs: used.len(),
    };
    for s in keep {
        let vs = &at[&s];
        b.steps.push(s);
        b.mean.push(vs.iter().sum::<f64>() / vs.len() as f64);
        b.lo.push(vs.iter().copied().fold(f64::INFINITY, f64::min));
        b.hi.push(vs.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    }
    Some(b)
}

fn thin(steps: &[u64], max: usize) -> Vec<u64> {
    if steps.len() <= max {
        return steps.to_vec();
    }
    let last = steps.len() - 1;
    let mut idx: Vec<usize> = (0..max).map(|i| i * last / (max - 1)).collect();
    idx.dedup();
    idx.into_iter().map(|i| steps[i]).collect()
}

/// Most metrics [`curve_metrics`] draws when the ranking metric has no series of its own.
const MAX_CURVES: usize = 6;

/// The metrics to draw as curves of an entry set: the ranking metric if it has a series (its
/// learning curve), else `loss`; else every metric with a series of at least two steps — the
/// per-start-time or per-length series of methods that rank by a summary, such as chapter 2's
/// `l_min`, `kappa` and `theta/<feature>` — except `time/*`, with `theta/*` only when there are
/// at most four, by name, at most six. Empty if no run has a series.
pub fn curve_metrics(
    store: &Store,
    keys: &[&str],
    ranking: &str,
) -> Result<Vec<String>, StoreError> {
    let mut lengths: BTreeMap<String, u64> = BTreeMap::new();
    for key in keys {
        for (name, n) in store.metric_step_counts(key)? {
            let e = lengths.entry(name).or_default();
            *e = (*e).max(n);
        }
    }
    let has = |n: &str| lengths.get(n).is_some_and(|&l| l >= 2);
    if has(ranking) {
        return Ok(vec![ranking.to_string()]);
    }
    if has("loss") {
        return Ok(vec!["loss".into()]);
    }
    let series: Vec<&String> = lengths
        .iter()
        .filter(|(n, &l)| l >= 2 && !n.starts_with("time/"))
        .map(|(n, _)| n)
        .collect();
    let weights = series.iter().filter(|n| n.starts_with("theta/")).count();
    Ok(series
        .into_iter()
        .filter(|n| weights <= 4 || !n.starts_with("theta/"))
        .take(MAX_CURVES)
        .cloned()
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_thin_and_aggregate() {
        let a: Vec<(u64, f64)> = (0..1000).map(|s| (s, s as f64)).collect();
        let b: Vec<(u64, f64)> = (0..10).map(|s| (s, 2.0 * s as f64)).collect();
        let band = band(&[a, b, vec![]], 50).unwrap();
        assert_eq!(band.runs, 2);
        assert!(band.steps.len() <= 50);
        assert_eq!((band.steps[0], *band.steps.last().unwrap()), (0, 999));
        assert_eq!(band.mean[0], 0.0);
        assert!(super::band(&[vec![(0, 1.0)]], 10).is_none());
        let small = super::band(&[vec![(0, 1.0), (1, 3.0)], vec![(1, 5.0)]], 10).unwrap();
        assert_eq!(small.mean, [1.0, 4.0]);
        assert_eq!((small.lo[1], small.hi[1]), (3.0, 5.0));
    }
}
