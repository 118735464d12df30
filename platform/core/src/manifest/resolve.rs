//! From parsed entries to runs: labels, the sweep grid, seeds.

use crate::registry::Registry;
use crate::suggest::did_you_mean;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

use super::{entries::*, error::*, raw::*, spec::*, sweep::*};

/// Semantic checks and resolution of the parsed entries.
pub(super) fn check(
    header: RawHeader,
    envs: Vec<RawEnv>,
    methods: Vec<RawMethod>,
    overrides: &[Override],
    registry: &Registry,
    base: &Path,
    report: &mut Report,
) -> Option<Manifest> {
    let name = header.name.get_ref().trim().to_string();
    if name.is_empty() || name.contains(['/', '\\']) {
        report.at(
            Some(header.name.span()),
            "name",
            "must be a non-empty name without slashes",
        );
    }
    if let Some(why) = control_characters(&name) {
        report.at(Some(header.name.span()), "name", why);
    }
    let seeds = match &header.seeds {
        None => vec![0],
        Some(s) => {
            let list = s.get_ref().clone();
            if list.is_empty() {
                report.at(
                    Some(s.span()),
                    "seeds",
                    "must list at least one seed, e.g. `seeds = [0, 1, 2]`",
                );
            }
            let mut sorted = list.clone();
            sorted.sort_unstable();
            sorted.dedup();
            if sorted.len() != list.len() {
                report.at(Some(s.span()), "seeds", "lists a seed twice");
            }
            list
        }
    };
    let iterate_every = match &header.iterate_every {
        None => 10,
        Some(v) if *v.get_ref() >= 1 => *v.get_ref() as usize,
        Some(v) => {
            report.at(Some(v.span()), "iterate_every", "must be at least 1");
            1
        }
    };
    let leaderboard = match &header.leaderboard {
        Some(l) => LeaderboardSpec {
            metric: l.metric.get_ref().clone(),
            lower_is_better: l.lower_is_better,
        },
        None => LeaderboardSpec {
            metric: "loss".into(),
            lower_is_better: true,
        },
    };
    if envs.is_empty() {
        report.at(None, "env", "the manifest names no environment; add a `[[env]]` table with `name = \"pendulum\"` (see `oclab plugins`)");
    }
    if methods.is_empty() {
        report.at(None, "method", "the manifest names no method; add a `[[method]]` table with `name = \"oc.ddp\"` (see `oclab plugins`)");
    }
    unique_labels(
        envs.iter().map(|e| label_of(&e.name, &e.label)),
        "env",
        report,
    );
    unique_labels(
        methods.iter().map(|m| label_of(&m.name, &m.label)),
        "method",
        report,
    );

    // Sweep axes: grid sweeps, random sweeps and `--set` overrides.
    let env_labels: Vec<String> = envs.iter().map(|e| label_of(&e.name, &e.label).0).collect();
    let method_labels: Vec<String> = methods
        .iter()
        .map(|m| label_of(&m.name, &m.label).0)
        .collect();
    let mut axes = axes(&header.sweep, report);
    for o in overrides {
        if let Some(axis) = override_axis(o, &env_labels, &method_labels, &axes, report) {
            axes.push(axis);
        }
    }
    let mut swept: Vec<(&str, &str)> = Vec::new();
    for s in axes.iter().flat_map(|a| &a.dims) {
        let target = s.target.get_ref();
        let field = |part: &str| s.field(part);
        let path = (target.as_str(), s.setting.get_ref().as_str());
        if swept.contains(&path) {
            report.at(
                Some(s.setting.span()),
                field("setting"),
                format!(
                    "`{}.{}` is swept twice; sweep each setting once",
                    path.0, path.1
                ),
            );
        }
        swept.push(path);
        if !env_labels.contains(target) && !method_labels.contains(target) {
            let all = env_labels.iter().chain(&method_labels).map(String::as_str);
            report.at(
                Some(s.target.span()),
                field("target"),
                format!(
                    "no env or method labelled `{target}`{}",
                    did_you_mean(target, all)
                ),
            );
        }
        let setting = s.setting.get_ref();
        let env_setting = |x: &str| {
            [
                "horizon",
                "dt",
                "integrator",
                "x0",
                "data.noise",
                "data.seed",
            ]
            .contains(&x)
                || x.starts_with("params.")
                || x.starts_with("options.")
        };
        if env_labels.contains(target) && !env_setting(setting) {
            report.at(Some(s.setting.span()), field("setting"), format!("an env sweep sets `horizon`, `dt`, `integrator`, `x0`, `params.NAME`, `options.NAME`, `data.noise` or `data.seed`, not `{setting}`"));
        }
        if setting.starts_with("data.") {
            let env = env_labels
                .iter()
                .position(|l| l == target)
                .map(|i| &envs[i]);
            if env.is_some_and(|e| e.data.is_none()) {
                report.at(
                    Some(s.setting.span()),
                    field("setting"),
                    format!("`{target}` has no [env.data] for `{setting}` to set"),
                );
            }
        }
    }
    // Each env × method pair runs over the grid of the sweeps that target it (and only those).
    let mut runs = Vec::new();
    for (ei, env) in envs.iter().enumerate() {
        for (mi, method) in methods.iter().enumerate() {
            let (el, ml) = (&env_labels[ei], &method_labels[mi]);
            let before = report.errors.len();
            for point in &sweep_grid(&axes, el, ml) {
                // Both are resolved even when the other fails, so every error is reported.
                let env_spec =
                    resolve_env(&apply_env_sweep(env, point, el), ei, registry, base, report);
                let method = apply_method_sweep(method, point, ml);
                let method_spec = resolve_method(&method, mi, registry, report);
                let (Some(env_spec), Some((method_spec, plugin))) = (env_spec, method_spec) else {
                    break; // the same mistake would repeat at every grid point
                };
                if plugin.needs_data() && env.data.is_none() {
                    report.at(Some(method.name.span()), format!("method[{mi}]"), format!("`{}` learns from data, but env `{}` has no `[env.data]` table (e.g. `data = {{ source = \"optimal\", x0 = [[0.0, 0.0]] }}`)", plugin.name(), env_spec.label));
                }
                if plugin.needs_learned_params() && env_spec.learn.is_empty() {
                    report.at(
                        Some(method.name.span()),
                        format!("method[{mi}]"),
                        format!(
                            "`{}` learns parameters, but env `{}` lists none in `learn = [...]`",
                            plugin.name(),
                            env_spec.label
                        ),
                    );
                }
                let named = |overrides: bool| -> Vec<String> {
                    point
                        .iter()
                        .filter(|(d, _)| d.overrides == overrides)
                        .map(|(d, v)| {
                            format!("{}.{} = {v}", d.target.get_ref(), d.setting.get_ref())
                        })
                        .collect()
                };
                let (sweep, overridden) = (named(false), named(true));
                for &seed in &seeds {
                    runs.push(RunSpec {
                        experiment: name.clone(),
                        env: env_spec.clone(),
                        method: method_spec.clone(),
                        seed,
                        sweep: sweep.clone(),
                        overrides: overridden.clone(),
                        iterate_every,
                    });
                }
                if report.errors.len() > before {
                    break;
                }
            }
        }
    }
    // Methods are checked even when no environment is valid (or given).
    if envs.is_empty() {
        for (mi, method) in methods.iter().enumerate() {
            resolve_method(method, mi, registry, report);
        }
    }
    dedup_errors(&mut report.errors);
    Some(Manifest {
        path: PathBuf::new(),
        text: String::new(),
        name,
        description: header.description,
        seeds,
        leaderboard,
        runs,
    })
}

pub(super) fn dedup_errors(errors: &mut Vec<ManifestError>) {
    let mut seen = Vec::new();
    errors.retain(|e| {
        let k = (e.line, e.column, e.reason.clone());
        if seen.contains(&k) {
            false
        } else {
            seen.push(k);
            true
        }
    });
}

/// Why a name printed in tables and on terminals cannot hold `text`: a control character (an
/// escape sequence would drive the terminal), named by its code point.
fn control_characters(text: &str) -> Option<String> {
    text.chars().find(|c| c.is_control()).map(|c| {
        format!(
            "must not contain control characters (it holds U+{:04X}); names are printed in tables and terminals",
            u32::from(c)
        )
    })
}

pub(super) fn label_of(
    name: &Spanned<String>,
    label: &Option<Spanned<String>>,
) -> (String, Range<usize>) {
    match label {
        Some(l) => (l.get_ref().clone(), l.span()),
        None => (name.get_ref().clone(), name.span()),
    }
}

pub(super) fn unique_labels(
    labels: impl Iterator<Item = (String, Range<usize>)>,
    what: &str,
    report: &mut Report,
) {
    let mut seen: Vec<String> = Vec::new();
    for (i, (label, span)) in labels.enumerate() {
        if let Some(why) = control_characters(&label) {
            report.at(Some(span.clone()), format!("{what}[{i}]"), why);
        }
        if seen.contains(&label) {
            report.at(
                Some(span),
                format!("{what}[{i}]"),
                format!("a second {what} is called `{label}`; give one a distinct `label`"),
            );
        }
        seen.push(label);
    }
}
