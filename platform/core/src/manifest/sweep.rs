//! Sweep grids and `--set` overrides: points of settings applied to the raw entries.

use std::ops::Range;
use toml::Spanned;

use super::{error::*, raw::*};

/// The span given to values from the command line: past the end of any manifest, so their
/// errors name the field but no line of the file.
pub(super) const COMMAND_LINE: Range<usize> = usize::MAX..usize::MAX;

/// One `--set LABEL.SETTING=VALUE` override of `oclab run`: the setting paths of `[[sweep]]`
/// (`pendulum.params.wq`, `pendulum.horizon`, `pdp.ioc.lr`), applied to every run of the
/// labelled env or method and recorded in the runs' settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Override {
    /// `LABEL.SETTING`.
    pub path: String,
    /// The value, read as TOML (`5`, `1e-3`, `[0.0, 1.0]`, `"rk4"`); a bare word is a string.
    pub value: toml::Value,
}

impl std::str::FromStr for Override {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        let Some((path, value)) = text.split_once('=') else {
            return Err(format!(
                "`{text}` is not LABEL.SETTING=VALUE (e.g. `pendulum.params.wq=5` or `pdp.ioc.lr=1e-3`)"
            ));
        };
        let (path, value) = (path.trim(), value.trim());
        if path.is_empty() || value.is_empty() {
            return Err(format!(
                "`{text}` is not LABEL.SETTING=VALUE: both sides are needed"
            ));
        }
        let value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        Ok(Self {
            path: path.to_string(),
            value,
        })
    }
}

/// The one-value sweep an override stands for: its target is the longest env or method label
/// that `LABEL.` prefixes its path with (labels may hold dots: `pdp.ioc.adam.lr`).
pub(super) fn override_sweep(
    o: &Override,
    env_labels: &[String],
    method_labels: &[String],
    sweeps: &[RawSweep],
    report: &mut Report,
) -> Option<RawSweep> {
    let field = format!("--set {}", o.path);
    let labels = env_labels.iter().chain(method_labels);
    let Some(target) = labels
        .filter(|l| o.path.len() > l.len() + 1 && o.path.starts_with(&format!("{l}.")))
        .max_by_key(|l| l.len())
    else {
        let all: Vec<&str> = env_labels
            .iter()
            .chain(method_labels)
            .map(String::as_str)
            .collect();
        report.at(None, field, format!("`{}` does not start with an env or method label and a setting (labels: {}; e.g. `{}.lr=1e-3`)", o.path, all.join(", "), method_labels.first().map_or("pdp.ioc", String::as_str)));
        return None;
    };
    let setting = o.path[target.len() + 1..].to_string();
    if sweeps
        .iter()
        .any(|s| s.target.get_ref() == target && *s.setting.get_ref() == setting)
    {
        report.at(None, field, format!("`{target}.{setting}` is swept by the manifest's `[[sweep]]`; drop the sweep or the override"));
        return None;
    }
    Some(RawSweep {
        target: Spanned::new(COMMAND_LINE, target.clone()),
        setting: Spanned::new(COMMAND_LINE, setting),
        values: Spanned::new(COMMAND_LINE, vec![o.value.clone()]),
        overrides: true,
    })
}

pub(super) type SweepPoint<'a> = Vec<(&'a RawSweep, toml::Value)>;

pub(super) fn sweep_grid(sweeps: &[RawSweep]) -> Vec<SweepPoint<'_>> {
    let mut grid: Vec<SweepPoint> = vec![Vec::new()];
    for s in sweeps {
        let values = s.values.get_ref();
        if values.is_empty() {
            continue;
        }
        grid = grid
            .into_iter()
            .flat_map(|point| {
                values.iter().map(move |v| {
                    let mut p = point.clone();
                    p.push((s, v.clone()));
                    p
                })
            })
            .collect();
    }
    grid
}

pub(super) fn sweep_value(s: &RawSweep, v: &toml::Value) -> Spanned<toml::Value> {
    Spanned::new(s.values.span(), v.clone())
}

pub(super) fn apply_env_sweep(env: &RawEnv, point: &SweepPoint, label: &str) -> RawEnv {
    let mut env = env.clone();
    for (s, v) in point.iter().filter(|(s, _)| s.target.get_ref() == label) {
        let setting = s.setting.get_ref();
        let value = sweep_value(s, v);
        if let Some(p) = setting.strip_prefix("params.") {
            env.params.insert(p.to_string(), value);
        } else if let Some(o) = setting.strip_prefix("options.") {
            env.options.insert(o.to_string(), value);
        } else {
            match setting.as_str() {
                "horizon" => env.horizon = Some(value),
                "dt" => env.dt = Some(value),
                "integrator" => env.integrator = Some(value),
                "x0" => env.x0 = Some(value),
                // Not numbers are refused by the data's own checks (NaN, −1).
                "data.noise" => {
                    if let Some(d) = env.data.as_mut() {
                        let v = super::data::number(value.get_ref()).unwrap_or(f64::NAN);
                        d.noise = Some(Spanned::new(value.span(), v));
                    }
                }
                "data.seed" => {
                    if let Some(d) = env.data.as_mut() {
                        let v = value.get_ref().as_integer().unwrap_or(-1);
                        d.seed = Some(Spanned::new(value.span(), v));
                    }
                }
                _ => {} // reported by `resolve`
            }
        }
    }
    env
}

pub(super) fn apply_method_sweep(method: &RawMethod, point: &SweepPoint, label: &str) -> RawMethod {
    let mut method = method.clone();
    for (s, v) in point.iter().filter(|(s, _)| s.target.get_ref() == label) {
        method
            .settings
            .insert(s.setting.get_ref().clone(), sweep_value(s, v));
    }
    method
}
