//! Leaderboards: per experiment and environment, the methods ranked by the manifest's metric,
//! and the metric curves (mean and band over seeds) the dashboard plots.
//!
//! # What is ranked
//! Each run contributes the *final* value of the metric (its row with the largest step, as
//! [`Store::final_metrics`]). Runs are grouped by experiment, environment label, method label
//! and sweep point; within a group each seed counts once (its most recently started run, so a
//! rerun under a new code version replaces the old one). Only finished runs with a finite final
//! value enter the statistics; failed, interrupted and still running runs are counted and shown,
//! never averaged in. Seeds the manifest asks for but the store has no run of are listed as
//! missing, and an environment × method pair of the manifest without any run is shown as an
//! entry with every seed missing.
//!
//! Entries are ranked by their mean over seeds (lower or higher is better as the manifest says).
//! Means within [`TIE_TOLERANCE`] (relative) of each other are ties and share a rank
//! (competition ranking: 1, 1, 3). Entries without a value are unranked and listed last.

//!
//! `render` prints leaderboards as text and CSV; `curves` aggregates metric series over
//! seeds for the dashboard's plots.

mod curves;
mod render;

use crate::identity::run_id;
use crate::manifest::leaderboard_of;
use crate::store::{RunFilter, RunRow, RunStatus, Store, StoreError};
use crate::suggest::did_you_mean;
pub use curves::{band, curve_metrics, param_error_series, series, Band};
pub use render::{fmt_num, not_in_manifest_note, render_csv, render_text};
use serde::Serialize;
use std::collections::BTreeMap;

/// Two means closer than this (relative to the larger magnitude) are a tie.
pub const TIE_TOLERANCE: f64 = 1e-9;

/// How entries are grouped into tables.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GroupBy {
    /// One table per environment, its methods ranked (the default).
    #[default]
    Env,
    /// One table per method, a row per environment with the method's rank there.
    Method,
}

/// What to rank.
#[derive(Clone, Debug, Default)]
pub struct LeaderboardOptions {
    /// Only this experiment (else every experiment of the store).
    pub experiment: Option<String>,
    /// Rank by this metric instead of the manifest's.
    pub metric: Option<String>,
    /// Whether lower is better for `metric` (default: the manifest's choice when it is the
    /// manifest's metric, else lower).
    pub lower_is_better: Option<bool>,
    /// Grouping of the tables.
    pub by: GroupBy,
}

/// Why a leaderboard cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum LeaderboardError {
    /// The experiment is not in the store.
    #[error("no experiment `{name}` in the store{hint} (known: {known})")]
    UnknownExperiment {
        /// What was asked for.
        name: String,
        /// "; did you mean …?"
        hint: String,
        /// The experiments there are.
        known: String,
    },
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// One run's part in an entry.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunResult {
    /// Full run key.
    pub key: String,
    /// Short run id (the folder name under `runs/`).
    pub id: String,
    /// Seed.
    pub seed: u64,
    /// Status.
    pub status: RunStatus,
    /// Final value of the metric, if the run logged it.
    pub value: Option<f64>,
    /// Wall time of the run, seconds.
    pub wall_s: Option<f64>,
    /// Learning (or solver) iterations: distinct steps of the run's longest metric series.
    pub iterations: u64,
    /// The error of a failed or interrupted run.
    pub error: Option<String>,
}

impl RunResult {
    /// Wall time per iteration, seconds.
    pub fn wall_per_iteration(&self) -> Option<f64> {
        self.wall_s.map(|w| w / self.iterations.max(1) as f64)
    }
}

/// One row of a leaderboard: an environment × method × sweep point over its seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Entry {
    /// Environment label.
    pub env: String,
    /// Method label.
    pub method: String,
    /// Sweep values of the point (`target.setting = value`), empty without a sweep.
    pub sweep: Vec<String>,
    /// 1-based rank among the entries of the environment (`None`: no value to rank).
    pub rank: Option<usize>,
    /// Whether another entry shares the rank.
    pub tied: bool,
    /// One run per seed (the latest), by seed.
    pub runs: Vec<RunResult>,
    /// Seeds of the manifest without any run.
    pub missing_seeds: Vec<u64>,
    /// Finished runs with a finite final value (what the statistics are over).
    pub n: usize,
    /// Mean of the final values.
    pub mean: Option<f64>,
    /// Sample standard deviation (n − 1) of the final values; `None` below two values.
    pub std: Option<f64>,
    /// Median of the final values (the middle one, or the mean of the two middle ones): the
    /// typical seed when one outlier dominates the mean, as losses spanning orders of
    /// magnitude often do.
    pub median: Option<f64>,
    /// Best final value over seeds.
    pub best: Option<f64>,
    /// Worst final value over seeds.
    pub worst: Option<f64>,
    /// Run id of the best run.
    pub best_run: Option<String>,
    /// Mean wall time per iteration of the finished runs, seconds.
    pub wall_per_iteration: Option<f64>,
    /// Mean wall time of the finished runs, seconds.
    pub wall_s: Option<f64>,
}

impl Entry {
    /// The row's name: the method (or, grouped by method, the environment) plus sweep point.
    pub fn label(&self, by: GroupBy) -> String {
        let base = match by {
            GroupBy::Env => &self.method,
            GroupBy::Method => &self.env,
        };
        if self.sweep.is_empty() {
            base.clone()
        } else {
            format!("{base} [{}]", self.sweep.join(", "))
        }
    }
    /// Runs with this status.
    pub fn count(&self, status: RunStatus) -> usize {
        self.runs.iter().filter(|r| r.status == status).count()
    }
    /// Finished runs that did not log the metric or logged a non-finite final value.
    pub fn without_value(&self) -> usize {
        self.runs
            .iter()
            .filter(|r| r.status == RunStatus::Finished && !r.value.is_some_and(f64::is_finite))
            .count()
    }
    /// The rank as shown: `1`, `=2` for a tie, `-` when unranked.
    pub fn rank_text(&self) -> String {
        match (self.rank, self.tied) {
            (Some(r), true) => format!("={r}"),
            (Some(r), false) => r.to_string(),
            (None, _) => "-".into(),
        }
    }
}

/// The tables of one experiment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Leaderboard {
    /// Experiment name.
    pub experiment: String,
    /// Its description.
    pub description: String,
    /// The ranking metric.
    pub metric: String,
    /// Whether lower is better.
    pub lower_is_better: bool,
    /// Seeds the manifest asks for.
    pub seeds: Vec<u64>,
    /// Grouping of `groups`.
    pub by: GroupBy,
    /// Tables: (environment or method label, its rows in rank order).
    pub groups: Vec<(String, Vec<Entry>)>,
    /// Runs of the experiment in the store that its manifest, as last run, no longer asks for
    /// (an environment, method or seed since removed or renamed): kept, not ranked.
    pub not_in_manifest: usize,
}

impl Leaderboard {
    /// Every entry, table by table.
    pub fn entries(&self) -> impl Iterator<Item = &Entry> {
        self.groups.iter().flat_map(|(_, e)| e.iter())
    }
    /// Number of runs in the store for this experiment (one per seed and entry).
    pub fn run_count(&self) -> usize {
        self.entries().map(|e| e.runs.len()).sum()
    }
    /// The winners of each environment (rank 1; several on a tie). Grouped by env only.
    pub fn winners(&self) -> Vec<(String, Vec<String>)> {
        let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for e in self.entries() {
            if e.rank == Some(1) {
                out.entry(e.env.clone())
                    .or_default()
                    .push(e.label(GroupBy::Env));
            }
        }
        out.into_iter().collect()
    }
}

/// What the manifest of an experiment asks for (from its stored text).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    /// Seeds (default `[0]`).
    pub seeds: Vec<u64>,
    /// Environment labels, in manifest order.
    pub envs: Vec<String>,
    /// Method labels, in manifest order.
    pub methods: Vec<String>,
}

impl Plan {
    /// Whether the manifest asks for `run`: its environment, method and seed are the manifest's.
    pub fn asks_for(&self, run: &RunRow) -> bool {
        self.envs.contains(&run.env)
            && self.methods.contains(&run.method)
            && self.seeds.contains(&run.seed)
    }
}

/// Reads the seeds and the env and method labels of a manifest's text (`None` if it does
/// not parse).
pub fn plan_of(manifest_text: &str) -> Option<Plan> {
    let value: toml::Table = toml::from_str(manifest_text).ok()?;
    let seeds = match value.get("seeds") {
        Some(toml::Value::Array(a)) => a
            .iter()
            .filter_map(|v| v.as_integer().and_then(|i| u64::try_from(i).ok()))
            .collect(),
        _ => vec![0],
    };
    let labels = |key: &str| -> Vec<String> {
        value
            .get(key)
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|t| {
                        let t = t.as_table()?;
                        t.get("label")
                            .or_else(|| t.get("name"))
                            .and_then(|v| v.as_str())
                            .map(str::to_string)
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    Some(Plan {
        seeds,
        envs: labels("env"),
        methods: labels("method"),
    })
}

/// The leaderboards of the store's experiments (or of the one asked for).
pub fn leaderboards(
    store: &Store,
    opts: &LeaderboardOptions,
) -> Result<Vec<Leaderboard>, LeaderboardError> {
    let experiments = store.experiments()?;
    let chosen: Vec<_> = match &opts.experiment {
        Some(name) => {
            let found: Vec<_> = experiments.iter().filter(|e| &e.name == name).collect();
            if found.is_empty() {
                let names: Vec<&str> = experiments.iter().map(|e| e.name.as_str()).collect();
                return Err(LeaderboardError::UnknownExperiment {
                    name: name.clone(),
                    hint: did_you_mean(name, names.iter().copied()),
                    known: if names.is_empty() {
                        "none yet; run `oclab run MANIFEST` first".into()
                    } else {
                        names.join(", ")
                    },
                });
            }
            found
        }
        None => experiments.iter().collect(),
    };
    let mut out = Vec::new();
    for exp in chosen {
        let (manifest_metric, manifest_lower) =
            leaderboard_of(&exp.manifest_text).unwrap_or(("loss".into(), true));
        let metric = opts.metric.clone().unwrap_or(manifest_metric.clone());
        let lower = opts
            .lower_is_better
            .unwrap_or(if metric == manifest_metric {
                manifest_lower
            } else {
                true
            });
        let parsed = plan_of(&exp.manifest_text);
        let mut runs = store.list_runs(&RunFilter {
            experiment: Some(exp.name.clone()),
            ..RunFilter::default()
        })?;
        let stored = runs.len();
        if let Some(plan) = &parsed {
            runs.retain(|r| plan.asks_for(r));
        }
        let not_in_manifest = stored - runs.len();
        let plan = parsed.unwrap_or_default();
        let entries = entries_of(store, &runs, &plan, &metric, lower)?;
        out.push(Leaderboard {
            experiment: exp.name.clone(),
            description: exp.description.clone(),
            metric,
            lower_is_better: lower,
            seeds: plan.seeds.clone(),
            by: opts.by,
            groups: group(entries, opts.by, &plan),
            not_in_manifest,
        });
    }
    Ok(out)
}

/// The sweep values of a run (from its resolved settings).
fn sweep_of(run: &RunRow) -> Vec<String> {
    serde_json::from_str::<serde_json::Value>(&run.settings_json)
        .ok()
        .and_then(|v| {
            v.get("sweep")?.as_array().map(|a| {
                a.iter()
                    .filter_map(|s| s.as_str().map(str::to_string))
                    .collect()
            })
        })
        .unwrap_or_default()
}

type EntryKey = (String, String, Vec<String>);

/// Builds the entries (ranked per environment) of one experiment's runs.
fn entries_of(
    store: &Store,
    runs: &[RunRow],
    plan: &Plan,
    metric: &str,
    lower: bool,
) -> Result<Vec<Entry>, StoreError> {
    // Latest run per (env, method, sweep, seed).
    let mut latest: BTreeMap<EntryKey, BTreeMap<u64, &RunRow>> = BTreeMap::new();
    for r in runs {
        let key = (r.env.clone(), r.method.clone(), sweep_of(r));
        let seeds = latest.entry(key).or_default();
        match seeds.get(&r.seed) {
            Some(old) if old.started_at >= r.started_at => {}
            _ => {
                seeds.insert(r.seed, r);
            }
        }
    }
    // Pairs of the manifest without any run.
    for env in &plan.envs {
        for method in &plan.methods {
            let any = latest.keys().any(|(e, m, _)| e == env && m == method);
            if !any {
                latest.insert((env.clone(), method.clone(), Vec::new()), BTreeMap::new());
            }
        }
    }
    let mut entries = Vec::new();
    for ((env, method, sweep), seeds) in latest {
        let mut results = Vec::new();
        for (&seed, run) in &seeds {
            results.push(run_result(store, run, seed, metric)?);
        }
        let missing_seeds = plan
            .seeds
            .iter()
            .copied()
            .filter(|s| !seeds.contains_key(s))
            .collect();
        entries.push(summarize(env, method, sweep, results, missing_seeds, lower));
    }
    rank(&mut entries, lower);
    Ok(entries)
}

fn run_result(
    store: &Store,
    run: &RunRow,
    seed: u64,
    metric: &str,
) -> Result<RunResult, StoreError> {
    let finals = store.final_metrics(&run.key)?;
    let value = finals
        .iter()
        .find(|(n, _, _)| n == metric)
        .map(|(_, v, _)| *v);
    let iterations = store
        .metric_step_counts(&run.key)?
        .into_iter()
        .map(|(_, n)| n)
        .max()
        .unwrap_or(0);
    Ok(RunResult {
        key: run.key.clone(),
        id: run_id(&run.key).to_string(),
        seed,
        status: run.status,
        value,
        wall_s: run.wall_s,
        iterations,
        error: run.error.clone(),
    })
}

/// Statistics of one entry over its finished runs with a finite value.
pub fn summarize(
    env: String,
    method: String,
    sweep: Vec<String>,
    runs: Vec<RunResult>,
    missing_seeds: Vec<u64>,
    lower: bool,
) -> Entry {
    let good: Vec<&RunResult> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Finished && r.value.is_some_and(f64::is_finite))
        .collect();
    let values: Vec<f64> = good.iter().filter_map(|r| r.value).collect();
    let n = values.len();
    let mean = (n > 0).then(|| values.iter().sum::<f64>() / n as f64);
    let std = mean
        .filter(|_| n > 1)
        .map(|m| (values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1) as f64).sqrt());
    let median = median(&values);
    let better = |a: f64, b: f64| if lower { a < b } else { a > b };
    let mut best: Option<&RunResult> = None;
    let mut worst: Option<f64> = None;
    for r in &good {
        let v = r.value.unwrap_or(f64::NAN);
        if best.is_none_or(|b| better(v, b.value.unwrap_or(f64::NAN))) {
            best = Some(r);
        }
        if worst.is_none_or(|w| better(w, v)) {
            worst = Some(v);
        }
    }
    let finished: Vec<&RunResult> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Finished)
        .collect();
    let mean_of = |xs: Vec<f64>| (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64);
    let wall_per_iteration = mean_of(
        finished
            .iter()
            .filter_map(|r| r.wall_per_iteration())
            .collect(),
    );
    let wall_s = mean_of(finished.iter().filter_map(|r| r.wall_s).collect());
    Entry {
        env,
        method,
        sweep,
        rank: None,
        tied: false,
        best: best.and_then(|r| r.value),
        best_run: best.map(|r| r.id.clone()),
        worst,
        runs,
        missing_seeds,
        n,
        mean,
        std,
        median,
        wall_per_iteration,
        wall_s,
    }
}

/// Whether two means are a tie.
pub fn is_tie(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= TIE_TOLERANCE * a.abs().max(b.abs())
}

/// Ranks the entries of each environment by mean (competition ranking with ties) and sorts
/// them: by environment, then rank, unranked last.
pub fn rank(entries: &mut [Entry], lower: bool) {
    let key = |e: &Entry| e.mean.map(|m| if lower { m } else { -m });
    entries.sort_by(|a, b| {
        a.env.cmp(&b.env).then_with(|| match (key(a), key(b)) {
            (Some(x), Some(y)) => x.total_cmp(&y),
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => std::cmp::Ordering::Equal,
        })
    });
    let mut start = 0;
    while start < entries.len() {
        let env = entries[start].env.clone();
        let end = start + entries[start..].iter().take_while(|e| e.env == env).count();
        let group = &mut entries[start..end];
        let mut position = 0;
        let mut previous: Option<(f64, usize)> = None;
        for i in 0..group.len() {
            let Some(m) = group[i].mean else { continue };
            position += 1;
            let r = match previous {
                Some((p, r)) if is_tie(p, m) => {
                    group[i].tied = true;
                    group[i - 1].tied = true;
                    r
                }
                _ => position,
            };
            group[i].rank = Some(r);
            // Ties chain against the first of their run of equal values.
            if previous.is_none_or(|(p, _)| !is_tie(p, m)) {
                previous = Some((m, r));
            }
        }
        start = end;
    }
}

/// Puts ranked entries into tables.
fn group(entries: Vec<Entry>, by: GroupBy, plan: &Plan) -> Vec<(String, Vec<Entry>)> {
    // Tables in manifest order, then any other label alphabetically.
    let order =
        |labels: &[String], name: &str| labels.iter().position(|l| l == name).unwrap_or(usize::MAX);
    let mut groups: Vec<(String, Vec<Entry>)> = Vec::new();
    for e in entries {
        let name = match by {
            GroupBy::Env => e.env.clone(),
            GroupBy::Method => e.method.clone(),
        };
        match groups.iter_mut().find(|(g, _)| *g == name) {
            Some((_, list)) => list.push(e),
            None => groups.push((name, vec![e])),
        }
    }
    let labels = match by {
        GroupBy::Env => &plan.envs,
        GroupBy::Method => &plan.methods,
    };
    groups.sort_by(|(a, _), (b, _)| {
        order(labels, a)
            .cmp(&order(labels, b))
            .then_with(|| a.cmp(b))
    });
    if by == GroupBy::Method {
        for (_, list) in &mut groups {
            list.sort_by(|a, b| {
                order(&plan.envs, &a.env)
                    .cmp(&order(&plan.envs, &b.env))
                    .then_with(|| a.env.cmp(&b.env))
                    .then_with(|| a.sweep.cmp(&b.sweep))
            });
        }
    }
    groups
}

/// The median of `values` (the mean of the middle two for an even count); `None` if empty.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(sorted[n / 2]),
        _ => Some(0.5 * (sorted[n / 2 - 1] + sorted[n / 2])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, status: RunStatus, value: Option<f64>) -> RunResult {
        RunResult {
            key: format!("k{seed}"),
            id: format!("id{seed}"),
            seed,
            status,
            value,
            wall_s: Some(2.0),
            iterations: 4,
            error: None,
        }
    }

    fn entry(method: &str, values: &[f64]) -> Entry {
        let runs = values
            .iter()
            .enumerate()
            .map(|(i, v)| run(i as u64, RunStatus::Finished, Some(*v)))
            .collect();
        summarize("env".into(), method.into(), vec![], runs, vec![], true)
    }

    #[test]
    fn the_median_is_the_typical_seed_when_an_outlier_dominates_the_mean() {
        let e = entry("m", &[3e-27, 280.0, 1e-6, 4e-7, 5e-6]);
        assert_eq!(e.median, Some(1e-6));
        assert!(e.mean.unwrap() > 50.0);
        assert_eq!(entry("m", &[4.0, 1.0, 3.0, 2.0]).median, Some(2.5));
        assert_eq!(entry("m", &[]).median, None);
    }

    #[test]
    fn statistics_skip_failures_and_non_finite_values() {
        let runs = vec![
            run(0, RunStatus::Finished, Some(1.0)),
            run(1, RunStatus::Finished, Some(3.0)),
            run(2, RunStatus::Failed, Some(0.1)),
            run(3, RunStatus::Finished, Some(f64::NAN)),
            run(4, RunStatus::Interrupted, None),
        ];
        let e = summarize("e".into(), "m".into(), vec![], runs, vec![5], true);
        assert_eq!(e.n, 2);
        assert_eq!(e.mean, Some(2.0));
        assert!((e.std.unwrap() - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(e.median, Some(2.0));
        assert_eq!((e.best, e.worst), (Some(1.0), Some(3.0)));
        assert_eq!(e.best_run.as_deref(), Some("id0"));
        assert_eq!(e.count(RunStatus::Failed), 1);
        assert_eq!(e.without_value(), 1);
        assert_eq!(e.wall_per_iteration, Some(0.5));
        let higher = summarize(
            "e".into(),
            "m".into(),
            vec![],
            e.runs.clone(),
            vec![],
            false,
        );
        assert_eq!((higher.best, higher.worst), (Some(3.0), Some(1.0)));
    }

    #[test]
    fn ties_share_a_rank_and_empty_entries_are_unranked() {
        let mut es = vec![
            entry("c", &[2.0]),
            entry("none", &[]),
            entry("a", &[1.0, 3.0]),
            entry("b", &[2.0 * (1.0 + 1e-12)]),
            entry("d", &[5.0]),
        ];
        rank(&mut es, true);
        let got: Vec<(String, String)> = es
            .iter()
            .map(|e| (e.method.clone(), e.rank_text()))
            .collect();
        let names: Vec<&str> = got.iter().map(|(m, _)| m.as_str()).collect();
        assert_eq!(&names[3..], ["d", "none"]);
        let ranks: Vec<&str> = got.iter().map(|(_, r)| r.as_str()).collect();
        assert_eq!(ranks, ["=1", "=1", "=1", "4", "-"]);
        rank(&mut es, false);
        assert_eq!(es[0].method, "d");
        assert_eq!(es[0].rank_text(), "1");
    }

    #[test]
    fn plans_read_seeds_and_labels() {
        let p = plan_of(
            "name='x'\nseeds=[3,4]\n[[env]]\nname='pendulum'\nlabel='p2'\n[[env]]\nname='arm'\n[[method]]\nname='oc.ddp'\n",
        )
        .unwrap();
        assert_eq!(p.seeds, [3, 4]);
        assert_eq!(p.envs, ["p2", "arm"]);
        assert_eq!(p.methods, ["oc.ddp"]);
        assert_eq!(plan_of("name='x'").unwrap().seeds, [0]);
        assert!(plan_of("not toml [").is_none());
    }
}
