//! Resolution of one `[[env]]` or `[[method]]` entry: plugin, options, parameters, settings.

use crate::plugin::{BuiltEnv, Environment, Method};
use crate::registry::Registry;
use crate::settings::{describe, SettingSpec, SettingValue, Settings};
use crate::suggest::did_you_mean;
use oclab_oc::Integrator;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use toml::Spanned;

use super::{data::*, error::*, raw::*, resolve::*, scene::*, spec::*};

/// Resolves plugin settings: defaults, then the manifest's values, type-checked.
pub(super) fn resolve_settings(
    specs: &[SettingSpec],
    given: &BTreeMap<String, Spanned<toml::Value>>,
    field: &str,
    plugin: &str,
    report: &mut Report,
) -> Settings {
    let mut settings = Settings::defaults(specs);
    for (key, value) in given {
        match specs.iter().find(|s| s.name == key) {
            None => {
                let names: Vec<&str> = specs.iter().map(|s| s.name).collect();
                let allowed = if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                };
                report.at(
                    Some(value.span()),
                    format!("{field}.{key}"),
                    format!(
                        "`{plugin}` has no setting `{key}`{} (allowed: {allowed})",
                        did_you_mean(key, names.iter().copied())
                    ),
                );
            }
            Some(spec) => match spec.accept(value.get_ref()) {
                Ok(v) => {
                    settings.0.insert(key.to_string(), v);
                }
                Err(reason) => report.at(Some(value.span()), format!("{field}.{key}"), reason),
            },
        }
    }
    settings
}

pub(super) fn resolve_method<'r>(
    raw: &RawMethod,
    index: usize,
    registry: &'r Registry,
    report: &mut Report,
) -> Option<(MethodSpec, &'r Arc<dyn Method>)> {
    let field = format!("method[{index}]");
    let name = raw.name.get_ref();
    let Some(plugin) = registry.method(name) else {
        report.at(
            Some(raw.name.span()),
            format!("{field}.name"),
            registry.unknown_method(name),
        );
        return None;
    };
    let settings = resolve_settings(
        &plugin.settings(),
        &raw.settings,
        &format!("{field}.settings"),
        name,
        report,
    );
    let label = label_of(&raw.name, &raw.label).0;
    Some((
        MethodSpec {
            label,
            plugin: name.clone(),
            settings,
            method: plugin.clone(),
        },
        plugin,
    ))
}

/// File options (`urdf`, `…path`) given in `written` are relative to the manifest's folder.
pub(super) fn relative_to_manifest(
    options: &mut Settings,
    written: &BTreeMap<String, Spanned<toml::Value>>,
    base: &Path,
) {
    for (key, value) in options.0.iter_mut() {
        if let (SettingValue::Text(p), true) = (value, key == "urdf" || key.ends_with("path")) {
            if !p.is_empty() && Path::new(p.as_str()).is_relative() && written.contains_key(key) {
                *p = base.join(p.as_str()).to_string_lossy().into_owned();
            }
        }
    }
}

/// The `expert` of `[env.data]`: the env's plugin built with the env's options overridden by
/// the expert table; it must have the learner's states and controls.
#[allow(clippy::too_many_arguments)]
pub(super) fn resolve_expert(
    plugin: &dyn Environment,
    raw: &RawEnv,
    data: &RawData,
    learner: &BuiltEnv,
    field: &str,
    base: &Path,
    report: &mut Report,
) -> Option<Expert> {
    let mut written = raw.options.clone();
    written.extend(data.expert.clone());
    let errors_before = report.errors.len();
    let mut options = resolve_settings(
        &plugin.options(),
        &written,
        field,
        raw.name.get_ref(),
        report,
    );
    relative_to_manifest(&mut options, &written, base);
    if report.errors.len() > errors_before {
        return None;
    }
    let span = data.expert.values().next().map(|v| v.span());
    let built = match plugin.build(&options) {
        Ok(b) => b,
        Err(reason) => {
            report.at(span, field.to_string(), reason);
            return None;
        }
    };
    let (expert, learner) = (built.model.info(), learner.model.info());
    if expert.states != learner.states || expert.controls != learner.controls {
        report.at(
            span,
            field.to_string(),
            format!(
                "the expert's states {:?} / controls {:?} differ from the learner's {:?} / {:?}",
                expert.states, expert.controls, learner.states, learner.controls
            ),
        );
        return None;
    }
    Some(Expert { options, built })
}

pub(super) fn resolve_env(
    raw: &RawEnv,
    index: usize,
    registry: &Registry,
    base: &Path,
    report: &mut Report,
) -> Option<EnvSpec> {
    let field = format!("env[{index}]");
    let name = raw.name.get_ref();
    let Some(plugin) = registry.env(name) else {
        report.at(
            Some(raw.name.span()),
            format!("{field}.name"),
            registry.unknown_env(name),
        );
        return None;
    };
    let errors_before = report.errors.len();
    let mut options = resolve_settings(
        &plugin.options(),
        &raw.options,
        &format!("{field}.options"),
        name,
        report,
    );
    relative_to_manifest(&mut options, &raw.options, base);
    if report.errors.len() > errors_before {
        return None;
    }
    let built = match plugin.build(&options) {
        Ok(b) => b,
        Err(reason) => {
            let span = raw
                .options
                .values()
                .next()
                .map(|v| v.span())
                .unwrap_or(raw.name.span());
            report.at(Some(span), format!("{field}.options"), reason);
            return None;
        }
    };
    let info = built.model.info().clone();
    let (n, m) = (info.n(), info.m());
    let names: Vec<&str> = built.params.iter().map(|p| p.name.as_str()).collect();
    let mut params: BTreeMap<String, f64> = built
        .params
        .iter()
        .map(|p| (p.name.clone(), p.default))
        .collect();
    for (key, value) in &raw.params {
        let f = format!("{field}.params.{key}");
        if !params.contains_key(key) {
            report.at(
                Some(value.span()),
                f,
                format!(
                    "`{name}` has no parameter `{key}`{} (parameters: {})",
                    did_you_mean(key, names.iter().copied()),
                    names.join(", ")
                ),
            );
            continue;
        }
        let positive = built.params.iter().any(|p| &p.name == key && p.positive);
        match number(value.get_ref()) {
            Some(v) if positive && v <= 0.0 => report.at(
                Some(value.span()),
                f,
                format!("`{key}` is a physical size and must be positive, got {v}"),
            ),
            Some(v) if v.is_finite() => {
                params.insert(key.clone(), v);
            }
            _ => report.at(
                Some(value.span()),
                f,
                format!("expected a number, got {}", describe(value.get_ref())),
            ),
        }
    }
    // An entry is a parameter name, or a prefix ending in `*` that selects every parameter
    // starting with it (in θ order), e.g. `nn_*` for a network's weights.
    let mut learn: Vec<String> = Vec::new();
    for l in &raw.learn {
        let key = l.get_ref();
        let selected: Vec<String> = match key.strip_suffix('*') {
            Some(prefix) => names
                .iter()
                .filter(|n| n.starts_with(prefix))
                .map(|n| n.to_string())
                .collect(),
            None if params.contains_key(key) => vec![key.clone()],
            None => Vec::new(),
        };
        if selected.is_empty() {
            let what = if key.ends_with('*') {
                format!(
                    "no parameter of `{name}` starts with `{}`",
                    key.trim_end_matches('*')
                )
            } else {
                format!(
                    "`{name}` has no parameter `{key}`{}",
                    did_you_mean(key, names.iter().copied())
                )
            };
            report.at(
                Some(l.span()),
                format!("{field}.learn"),
                format!("{what} (parameters: {})", names.join(", ")),
            );
        }
        for n in selected {
            if learn.contains(&n) {
                report.at(
                    Some(l.span()),
                    format!("{field}.learn"),
                    format!("`{n}` is listed twice"),
                );
            } else {
                learn.push(n);
            }
        }
    }
    let x0 = match &raw.x0 {
        None => vec![built.x0.clone()],
        Some(v) => states(v, n, &info.states, &format!("{field}.x0"), report).unwrap_or_default(),
    };
    let horizon = match &raw.horizon {
        None => built.horizon,
        Some(v) => {
            let horizon = positive_int(v, &format!("{field}.horizon"), report).unwrap_or(1);
            let budget = crate::budget::available_bytes()
                .map(|bytes| crate::budget::check_horizon(n, info.m(), horizon, bytes));
            if let Some(Err(why)) = budget {
                report.at(Some(v.span()), format!("{field}.horizon"), why);
            }
            horizon
        }
    };
    let dt = match &raw.dt {
        None => built.dt,
        Some(v) => match number(v.get_ref()) {
            Some(dt) if dt > 0.0 && dt.is_finite() => dt,
            _ => {
                report.at(
                    Some(v.span()),
                    format!("{field}.dt"),
                    format!(
                        "must be a positive number of seconds, got {}",
                        describe(v.get_ref())
                    ),
                );
                1.0
            }
        },
    };
    let integrator = match &raw.integrator {
        None => Integrator::Euler,
        Some(v) => match v.get_ref().as_str().and_then(Integrator::parse) {
            Some(integrator) => integrator,
            None => {
                report.at(
                    Some(v.span()),
                    format!("{field}.integrator"),
                    format!(
                        "expected \"euler\" or \"rk4\", got {}",
                        describe(v.get_ref())
                    ),
                );
                Integrator::Euler
            }
        },
    };
    let bounds = raw.bounds.as_ref().and_then(|b| {
        let (lo, hi) = (&b.get_ref().lower, &b.get_ref().upper);
        let f = format!("{field}.bounds");
        if lo.len() != m || hi.len() != m {
            report.at(
                Some(b.span()),
                f,
                format!(
                    "`lower` and `upper` need {m} entries each (controls: {}), got {} and {}",
                    info.controls.join(", "),
                    lo.len(),
                    hi.len()
                ),
            );
            None
        } else if lo
            .iter()
            .zip(hi)
            .any(|(l, h)| l.partial_cmp(h).is_none_or(|o| o.is_gt()))
        {
            report.at(
                Some(b.span()),
                f,
                "every lower bound must be ≤ its upper bound",
            );
            None
        } else {
            Some((lo.clone(), hi.clone()))
        }
    });
    let mut data = raw.data.as_ref().and_then(|d| {
        let names = (&info.states[..], &info.params[..]);
        resolve_data(d, &field, n, names, horizon, &x0, base, report)
    });
    if let Some(d) = raw.data.as_ref().filter(|d| !d.expert.is_empty()) {
        let span = d.expert.values().next().map(|v| v.span());
        let f = format!("{field}.data.expert");
        match &mut data {
            Some(DataSpec::Optimal { expert, .. } | DataSpec::RandomInputs { expert, .. }) => {
                *expert = resolve_expert(plugin.as_ref(), raw, d, &built, &f, base, report);
            }
            Some(_) => report.at(
                span,
                f,
                "`expert` applies to `source = \"optimal\"` and `\"random_inputs\"` only",
            ),
            None => {}
        }
    }
    let (scene, checks) = resolve_scene(raw, &field, &built, report);
    let learn_indices = learn
        .iter()
        .filter_map(|n| built.params.iter().position(|p| &p.name == n))
        .collect();
    Some(EnvSpec {
        label: label_of(&raw.name, &raw.label).0,
        plugin: name.clone(),
        options,
        params,
        learn,
        x0,
        horizon,
        dt,
        integrator,
        bounds,
        data,
        scene,
        checks,
        learn_indices,
        built,
    })
}
