//! `[env.data]`: data sources and their initial states.

use crate::settings::describe;
use crate::suggest::did_you_mean;
use std::path::Path;
use toml::Spanned;

use super::{error::*, raw::*, spec::*};

#[allow(clippy::too_many_arguments)]
pub(super) fn resolve_data(
    d: &RawData,
    field: &str,
    n: usize,
    (state_names, param_names): (&[String], &[String]),
    horizon: usize,
    task_x0: &[Vec<f64>],
    base: &Path,
    report: &mut Report,
) -> Option<DataSpec> {
    let field = format!("{field}.data");
    let x0 = match &d.x0 {
        None => InitialStates::Given(task_x0.to_vec()),
        Some(v) if v.get_ref().is_table() => drawn_states(v, &format!("{field}.x0"), report)?,
        Some(v) => InitialStates::Given(states(v, n, state_names, &format!("{field}.x0"), report)?),
    };
    let horizon = match &d.horizon {
        None => horizon,
        Some(h) if *h.get_ref() >= 1 => *h.get_ref() as usize,
        Some(h) => {
            report.at(
                Some(h.span()),
                format!("{field}.horizon"),
                format!("must be at least 1, got {}", h.get_ref()),
            );
            return None;
        }
    };
    let noise = d.noise.as_ref().map_or(0.0, |v| *v.get_ref());
    if !(noise >= 0.0 && noise.is_finite()) {
        report.at(
            d.noise.as_ref().map(|v| v.span()),
            format!("{field}.noise"),
            "must be a non-negative standard deviation",
        );
        return None;
    }
    let seed = match &d.seed {
        None => None,
        Some(v) => match u64::try_from(*v.get_ref()) {
            Ok(s) => Some(s),
            Err(_) => {
                report.at(
                    Some(v.span()),
                    format!("{field}.seed"),
                    format!("must be a non-negative integer, got {}", v.get_ref()),
                );
                None
            }
        },
    };
    let goal = match &d.goal {
        None => None,
        Some(v) => match states(v, n, state_names, &format!("{field}.goal"), report)?.as_slice() {
            [one] => Some(one.clone()),
            _ => {
                report.at(
                    Some(v.span()),
                    format!("{field}.goal"),
                    "must be one state: the final state every demonstration is pinned to",
                );
                return None;
            }
        },
    };
    let tolerance = match &d.tolerance {
        None => None,
        Some(v) if *v.get_ref() > 0.0 && v.get_ref().is_finite() => Some(*v.get_ref()),
        Some(v) => {
            report.at(
                Some(v.span()),
                format!("{field}.tolerance"),
                format!(
                    "must be a positive PMP-residual tolerance, got {}",
                    v.get_ref()
                ),
            );
            return None;
        }
    };
    let phases = resolve_phases(d, &field, n, state_names, param_names, report)?;
    let noise_controls = d.noise_controls;
    let source = d.source.get_ref().as_str();
    let optimal_only = [
        ("goal", d.goal.as_ref().map(|v| v.span())),
        ("tolerance", d.tolerance.as_ref().map(|v| v.span())),
        ("phases", d.phases.first().map(|p| p.steps.span())),
    ];
    for (key, span) in optimal_only {
        if span.is_some() && source != "optimal" {
            report.at(
                span,
                format!("{field}.{key}"),
                format!("`{key}` applies to `source = \"optimal\"` only (it is a setting of the demonstrations' solves)"),
            );
        }
    }
    if source == "mcap" && seed.is_some() {
        report.at(
            d.seed.as_ref().map(|v| v.span()),
            format!("{field}.seed"),
            "`seed` applies to `source = \"optimal\"` and `\"random_inputs\"` only (an MCAP file holds fixed data)",
        );
    }
    match source {
        "optimal" => Some(DataSpec::Optimal {
            x0,
            horizon,
            noise,
            noise_controls,
            seed,
            goal,
            tolerance,
            phases,
            expert: None,
        }),
        "random_inputs" => {
            let Some(inputs) = &d.inputs else {
                report.at(
                    Some(d.source.span()),
                    format!("{field}.inputs"),
                    "`random_inputs` needs `inputs = [lo, hi]`, the range of the uniform controls",
                );
                return None;
            };
            match inputs.get_ref().as_slice() {
                [lo, hi] if lo < hi => Some(DataSpec::RandomInputs {
                    x0,
                    horizon,
                    noise,
                    noise_controls,
                    seed,
                    inputs: [*lo, *hi],
                    expert: None,
                }),
                _ => {
                    report.at(
                        Some(inputs.span()),
                        format!("{field}.inputs"),
                        "must be `[lo, hi]` with lo < hi",
                    );
                    None
                }
            }
        }
        "mcap" => {
            let Some(p) = &d.path else {
                report.at(
                    Some(d.source.span()),
                    format!("{field}.path"),
                    "`mcap` needs `path = \"…/trajectories.mcap\"`",
                );
                return None;
            };
            let path = base.join(p.get_ref());
            if !path.is_file() {
                report.at(
                    Some(p.span()),
                    format!("{field}.path"),
                    format!("no file at {}", path.display()),
                );
                return None;
            }
            // The content is part of the run's identity: a replaced file makes new runs.
            match crate::store::sha256_file(&path) {
                Ok((sha256, _)) => Some(DataSpec::Mcap { path, sha256 }),
                Err(e) => {
                    report.at(
                        Some(p.span()),
                        format!("{field}.path"),
                        format!("cannot read {}: {e}", path.display()),
                    );
                    None
                }
            }
        }
        other => {
            let allowed = ["optimal", "random_inputs", "mcap"];
            report.at(
                Some(d.source.span()),
                format!("{field}.source"),
                format!(
                    "unknown source `{other}`{} (allowed: {})",
                    did_you_mean(other, allowed),
                    allowed.join(", ")
                ),
            );
            None
        }
    }
}

/// `phases = [{ steps, goal, params }, …]`: each phase's length, final state and parameter
/// overrides (names of the env's θ); not with `goal` or `horizon`, which the phases replace.
fn resolve_phases(
    d: &RawData,
    field: &str,
    n: usize,
    state_names: &[String],
    param_names: &[String],
    report: &mut Report,
) -> Option<Vec<Phase>> {
    if d.phases.is_empty() {
        return Some(Vec::new());
    }
    for (key, span) in [
        ("goal", d.goal.as_ref().map(|v| v.span())),
        ("horizon", d.horizon.as_ref().map(|v| v.span())),
    ] {
        if span.is_some() {
            report.at(
                span,
                format!("{field}.{key}"),
                format!("`phases` give each phase its steps and goal: remove `{key}`"),
            );
        }
    }
    let before = report.errors.len();
    let mut out = Vec::new();
    for (i, p) in d.phases.iter().enumerate() {
        let f = format!("{field}.phases[{i}]");
        let steps = *p.steps.get_ref();
        if steps < 1 {
            report.at(
                Some(p.steps.span()),
                format!("{f}.steps"),
                format!("must be at least 1, got {steps}"),
            );
        }
        let goal = match states(&p.goal, n, state_names, &format!("{f}.goal"), report) {
            Some(g) if g.len() == 1 => g[0].clone(),
            Some(_) => {
                report.at(
                    Some(p.goal.span()),
                    format!("{f}.goal"),
                    "must be one state",
                );
                Vec::new()
            }
            None => Vec::new(),
        };
        let mut params = std::collections::BTreeMap::new();
        for (name, v) in &p.params {
            if !param_names.contains(name) {
                report.at(
                    Some(v.span()),
                    format!("{f}.params.{name}"),
                    format!(
                        "no parameter `{name}`{}",
                        did_you_mean(name, param_names.iter().map(String::as_str))
                    ),
                );
                continue;
            }
            match number(v.get_ref()).filter(|x| x.is_finite()) {
                Some(x) => {
                    params.insert(name.clone(), x);
                }
                None => report.at(
                    Some(v.span()),
                    format!("{f}.params.{name}"),
                    format!("must be a finite number, got {}", describe(v.get_ref())),
                ),
            }
        }
        out.push(Phase {
            steps: steps.max(0) as usize,
            goal,
            params,
        });
    }
    (report.errors.len() == before).then_some(out)
}

pub(super) fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

pub(super) fn positive_int(
    v: &Spanned<toml::Value>,
    field: &str,
    report: &mut Report,
) -> Option<usize> {
    match v.get_ref() {
        toml::Value::Integer(i) if *i >= 1 => Some(*i as usize),
        other => {
            report.at(
                Some(v.span()),
                field,
                format!(
                    "must be a positive whole number of steps, got {}",
                    describe(other)
                ),
            );
            None
        }
    }
}

/// Most initial states `x0 = { normal, count }` may draw (a typo of a few digits must not hang
/// the run generating data).
pub(super) const MAX_DRAWN_STATES: i64 = 100_000;

/// `x0 = { normal = σ, count = k }`: k initial states drawn from N(0, σ² I).
pub(super) fn drawn_states(
    v: &Spanned<toml::Value>,
    field: &str,
    report: &mut Report,
) -> Option<InitialStates> {
    let table = v.get_ref().as_table()?;
    let usage = "`x0 = { normal = σ, count = k }` draws k initial states from N(0, σ² I)";
    if let Some(key) = table
        .keys()
        .find(|k| !["normal", "count"].contains(&k.as_str()))
    {
        report.at(
            Some(v.span()),
            field,
            format!("unknown key `{key}`: {usage}"),
        );
        return None;
    }
    let normal = table.get("normal").and_then(number);
    let count = table.get("count").and_then(toml::Value::as_integer);
    match (normal, count) {
        (Some(normal), Some(count))
            if normal >= 0.0 && normal.is_finite() && (1..=MAX_DRAWN_STATES).contains(&count) =>
        {
            Some(InitialStates::Normal {
                normal,
                count: count as usize,
            })
        }
        _ => {
            report.at(
                Some(v.span()),
                field,
                format!(
                    "{usage}, with σ ≥ 0 and k an integer in 1 ..= {MAX_DRAWN_STATES}; got {}",
                    v.get_ref()
                ),
            );
            None
        }
    }
}

/// One state `[a, b]` or a list of states `[[a, b], [c, d]]`, each of dimension `n`.
pub(super) fn states(
    v: &Spanned<toml::Value>,
    n: usize,
    names: &[String],
    field: &str,
    report: &mut Report,
) -> Option<Vec<Vec<f64>>> {
    let wrong = |report: &mut Report, why: String| {
        report.at(Some(v.span()), field, why);
        None
    };
    let toml::Value::Array(items) = v.get_ref() else {
        return wrong(
            report,
            format!(
                "expected a state [{}] or a list of states, got {}",
                names.join(", "),
                describe(v.get_ref())
            ),
        );
    };
    let as_vec = |a: &[toml::Value]| a.iter().map(number).collect::<Option<Vec<f64>>>();
    let list: Vec<Vec<f64>> =
        if items.iter().all(|i| matches!(i, toml::Value::Array(_))) && !items.is_empty() {
            let mut out = Vec::new();
            for i in items {
                let toml::Value::Array(a) = i else {
                    unreachable!()
                };
                match as_vec(a) {
                    Some(s) => out.push(s),
                    None => return wrong(report, "every entry of a state must be a number".into()),
                }
            }
            out
        } else {
            match as_vec(items) {
                Some(s) => vec![s],
                None => {
                    return wrong(
                        report,
                        "expected numbers, or a list of lists of numbers".into(),
                    )
                }
            }
        };
    if list.is_empty() {
        return wrong(report, "needs at least one state".into());
    }
    for (i, s) in list.iter().enumerate() {
        if s.len() != n {
            return wrong(
                report,
                format!(
                    "state {i} has {} entries, but the state [{}] has {n}",
                    s.len(),
                    names.join(", ")
                ),
            );
        }
        if s.iter().any(|v| !v.is_finite()) {
            return wrong(report, format!("state {i} has a non-finite entry"));
        }
    }
    Some(list)
}
