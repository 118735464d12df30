//! Sweep grids, random sweeps and `--set` overrides: points of settings applied to the raw
//! entries.

use std::ops::Range;
use toml::Spanned;

use super::{error::*, raw::*};
use crate::suggest::did_you_mean;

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

/// One swept setting: of the env or method labelled `target`, the setting path `setting`.
#[derive(Clone)]
pub(super) struct Dim {
    pub(super) target: Spanned<String>,
    pub(super) setting: Spanned<String>,
    /// Where its values come from (errors about a value point there).
    pub(super) values: Range<usize>,
    /// Its field in errors: `sweep[0]`, `sweep[1].settings[2]`, or `--set LABEL.SETTING`.
    pub(super) field: String,
    /// A `--set` override from the command line (a one-value sweep not in the file).
    pub(super) overrides: bool,
}

impl Dim {
    /// The field name of `part` (`target`, `setting`, `values`) in errors.
    pub(super) fn field(&self, part: &str) -> String {
        match self.overrides {
            true => self.field.clone(),
            false => format!("{}.{part}", self.field),
        }
    }
}

/// One axis of the sweep grid: settings that vary together, and their points (a value per
/// setting). A grid sweep is an axis of one setting; a random sweep one of all its settings.
pub(super) struct Axis {
    pub(super) dims: Vec<Dim>,
    pub(super) points: Vec<Vec<toml::Value>>,
}

/// The axes of the manifest's `[[sweep]]` tables; mistakes are reported and their axes left out.
pub(super) fn axes(sweeps: &[RawSweep], report: &mut Report) -> Vec<Axis> {
    sweeps
        .iter()
        .enumerate()
        .filter_map(|(i, s)| match s.kind.as_ref().map(|k| k.get_ref().as_str()) {
            None | Some("grid") => grid_axis(i, s, report),
            Some("random") => random_axis(i, s, report),
            Some(other) => {
                let span = s.kind.as_ref().map(Spanned::span);
                let hint = did_you_mean(other, ["grid", "random"]);
                report.at(span, format!("sweep[{i}].kind"), format!("is `grid` (the default: `values` of one setting) or `random` (`count` points drawn from distributions), not `{other}`{hint}"));
                None
            }
        })
        .collect()
}

fn grid_axis(i: usize, s: &RawSweep, report: &mut Report) -> Option<Axis> {
    let field = format!("sweep[{i}]");
    // A random sweep's fields, given here: (name, its place if it has one).
    let misplaced = [
        ("count", s.count.as_ref().map(|v| Some(v.span()))),
        ("seed", s.seed.as_ref().map(|v| Some(v.span()))),
        ("settings", (!s.settings.is_empty()).then_some(None)),
    ];
    for (name, span) in misplaced
        .into_iter()
        .filter_map(|(n, g)| g.map(|span| (n, span)))
    {
        report.at(span, format!("{field}.{name}"), format!("only a random sweep has `{name}`; add `kind = \"random\"`, or give this grid sweep `target`, `setting` and `values`"));
    }
    let (Some(target), Some(setting), Some(values)) = (&s.target, &s.setting, &s.values) else {
        report.at(None, field, "a grid sweep needs `target`, `setting` and `values` (e.g. `target = \"pendulum\", setting = \"params.wq\", values = [1.0, 5.0]`); a random sweep says `kind = \"random\"`");
        return None;
    };
    if values.get_ref().is_empty() {
        report.at(
            Some(values.span()),
            format!("{field}.values"),
            "must list at least one value",
        );
    }
    Some(Axis {
        dims: vec![Dim {
            target: target.clone(),
            setting: setting.clone(),
            values: values.span(),
            field,
            overrides: false,
        }],
        points: values.get_ref().iter().map(|v| vec![v.clone()]).collect(),
    })
}

/// Most points a random sweep draws (a typo's `count = 1e9` would never end).
const MAX_RANDOM_POINTS: i64 = 100_000;

fn random_axis(i: usize, s: &RawSweep, report: &mut Report) -> Option<Axis> {
    let field = format!("sweep[{i}]");
    for (given, name) in [
        (s.target.as_ref().map(Spanned::span), "target"),
        (s.setting.as_ref().map(Spanned::span), "setting"),
        (s.values.as_ref().map(Spanned::span), "values"),
    ] {
        if let Some(span) = given {
            report.at(Some(span), format!("{field}.{name}"), "a random sweep lists what it draws in `settings = [{ target = \"…\", setting = \"…\", uniform = [lo, hi] }]` (or `log_uniform`, `choice`), not in `target`, `setting`, `values`");
        }
    }
    let count = match &s.count {
        Some(c) if (1..=MAX_RANDOM_POINTS).contains(c.get_ref()) => *c.get_ref() as usize,
        Some(c) => {
            report.at(
                Some(c.span()),
                format!("{field}.count"),
                format!("must be between 1 and {MAX_RANDOM_POINTS}"),
            );
            return None;
        }
        None => {
            report.at(
                None,
                format!("{field}.count"),
                "a random sweep needs `count`, the number of points it draws (e.g. `count = 20`)",
            );
            return None;
        }
    };
    let seed = match &s.seed {
        Some(v) if *v.get_ref() >= 0 => *v.get_ref() as u64,
        Some(v) => {
            report.at(
                Some(v.span()),
                format!("{field}.seed"),
                "must be a non-negative integer",
            );
            return None;
        }
        None => {
            report.at(None, format!("{field}.seed"), "a random sweep needs `seed` (e.g. `seed = 1`): the points are drawn from it, so the same seed gives the same runs");
            return None;
        }
    };
    if s.settings.is_empty() {
        report.at(None, format!("{field}.settings"), "a random sweep needs at least one setting to draw: `settings = [{ target = \"pendulum\", setting = \"params.wq\", log_uniform = [0.1, 10.0] }]`");
        return None;
    }
    let mut dims = Vec::new();
    let mut laws = Vec::new();
    for (j, d) in s.settings.iter().enumerate() {
        let field = format!("{field}.settings[{j}]");
        let (law, span) = distribution(d, &field, report)?;
        dims.push(Dim {
            target: d.target.clone(),
            setting: d.setting.clone(),
            values: span,
            field,
            overrides: false,
        });
        laws.push(law);
    }
    // Point p's value of a setting depends on (seed, p, setting) alone: a larger `count` keeps
    // the earlier points (and their run keys), and adding a setting leaves the others' draws.
    let points = (0..count)
        .map(|p| {
            dims.iter()
                .zip(&laws)
                .map(|(d, law)| law.draw(&mut point_rng(seed, p, d)))
                .collect()
        })
        .collect();
    Some(Axis { dims, points })
}

/// The distribution one setting of a random sweep is drawn from.
enum Law {
    Uniform(f64, f64),
    /// Integers in `lo..=hi` (both bounds given as integers).
    UniformInt(i64, i64),
    LogUniform(f64, f64),
    Choice(Vec<toml::Value>),
}

impl Law {
    fn draw(&self, rng: &mut rand_chacha::ChaCha8Rng) -> toml::Value {
        use rand::Rng;
        match self {
            Law::Uniform(lo, hi) => toml::Value::Float(lo + (hi - lo) * rng.random::<f64>()),
            Law::UniformInt(lo, hi) => toml::Value::Integer(rng.random_range(*lo..=*hi)),
            Law::LogUniform(lo, hi) => {
                let u = rng.random::<f64>();
                toml::Value::Float((lo.ln() + (hi.ln() - lo.ln()) * u).exp())
            }
            Law::Choice(values) => values[rng.random_range(0..values.len())].clone(),
        }
    }
}

fn point_rng(seed: u64, point: usize, dim: &Dim) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    use sha2::{Digest, Sha256};
    let text = format!(
        "{seed}\n{point}\n{}.{}",
        dim.target.get_ref(),
        dim.setting.get_ref()
    );
    rand_chacha::ChaCha8Rng::from_seed(Sha256::digest(text.as_bytes()).into())
}

fn distribution(d: &RawDraw, field: &str, report: &mut Report) -> Option<(Law, Range<usize>)> {
    let given: Vec<(&str, &Spanned<Vec<toml::Value>>)> = [
        ("uniform", &d.uniform),
        ("log_uniform", &d.log_uniform),
        ("choice", &d.choice),
    ]
    .into_iter()
    .filter_map(|(name, v)| v.as_ref().map(|v| (name, v)))
    .collect();
    let [(name, values)] = given[..] else {
        report.at(Some(d.setting.span()), field.to_string(), "needs exactly one distribution: `uniform = [lo, hi]`, `log_uniform = [lo, hi]` (0 < lo) or `choice = [a, b, …]`");
        return None;
    };
    let (span, list) = (values.span(), values.get_ref());
    let field = format!("{field}.{name}");
    let mut bad = |why: &str| {
        report.at(Some(span.clone()), field.clone(), why.to_string());
        None
    };
    let law = match name {
        "choice" if list.is_empty() => return bad("must list at least one value"),
        "choice" => Law::Choice(list.clone()),
        _ => {
            let bounds: Vec<f64> = list.iter().filter_map(super::data::number).collect();
            let &[lo, hi] = &bounds[..] else {
                return bad("must be two numbers `[lo, hi]`");
            };
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return bad("must be finite bounds with lo ≤ hi");
            }
            match (name, &list[..]) {
                ("log_uniform", _) if lo <= 0.0 => {
                    return bad("needs 0 < lo (it draws the logarithm uniformly)")
                }
                ("log_uniform", _) => Law::LogUniform(lo, hi),
                (_, [toml::Value::Integer(a), toml::Value::Integer(b)]) => Law::UniformInt(*a, *b),
                _ => Law::Uniform(lo, hi),
            }
        }
    };
    Some((law, span))
}

/// The one-value axis an override stands for: its target is the longest env or method label
/// that `LABEL.` prefixes its path with (labels may hold dots: `pdp.ioc.adam.lr`).
pub(super) fn override_axis(
    o: &Override,
    env_labels: &[String],
    method_labels: &[String],
    axes: &[Axis],
    report: &mut Report,
) -> Option<Axis> {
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
    if axes
        .iter()
        .flat_map(|a| &a.dims)
        .any(|d| d.target.get_ref() == target && *d.setting.get_ref() == setting)
    {
        report.at(None, field, format!("`{target}.{setting}` is swept by the manifest's `[[sweep]]`; drop the sweep or the override"));
        return None;
    }
    Some(Axis {
        dims: vec![Dim {
            target: Spanned::new(COMMAND_LINE, target.clone()),
            setting: Spanned::new(COMMAND_LINE, setting),
            values: COMMAND_LINE,
            field,
            overrides: true,
        }],
        points: vec![vec![o.value.clone()]],
    })
}

/// A point of the grid: the value of each swept setting.
pub(super) type SweepPoint<'a> = Vec<(&'a Dim, &'a toml::Value)>;

/// The grid of the env labelled `env` × the method labelled `method`: every combination of a
/// point of each axis that sets one of theirs, restricted to their settings (a point that
/// then repeats an earlier one of its axis is left out: it would be the same run).
pub(super) fn sweep_grid<'a>(axes: &'a [Axis], env: &str, method: &str) -> Vec<SweepPoint<'a>> {
    let mut grid: Vec<SweepPoint> = vec![Vec::new()];
    for axis in axes {
        let mine = |d: &Dim| d.target.get_ref() == env || d.target.get_ref() == method;
        if !axis.dims.iter().any(mine) {
            continue;
        }
        let mut points: Vec<SweepPoint> = Vec::new();
        for values in &axis.points {
            let point: SweepPoint = axis
                .dims
                .iter()
                .zip(values)
                .filter(|(d, _)| mine(d))
                .collect();
            if !points
                .iter()
                .any(|p| p.iter().map(|a| a.1).eq(point.iter().map(|a| a.1)))
            {
                points.push(point);
            }
        }
        grid = grid
            .into_iter()
            .flat_map(|prefix| {
                points.iter().map(move |point| {
                    let mut p = prefix.clone();
                    p.extend(point.iter().copied());
                    p
                })
            })
            .collect();
    }
    grid
}

pub(super) fn sweep_value(d: &Dim, v: &toml::Value) -> Spanned<toml::Value> {
    Spanned::new(d.values.clone(), v.clone())
}

pub(super) fn apply_env_sweep(env: &RawEnv, point: &SweepPoint, label: &str) -> RawEnv {
    let mut env = env.clone();
    for (d, v) in point.iter().filter(|(d, _)| d.target.get_ref() == label) {
        let setting = d.setting.get_ref();
        let value = sweep_value(d, v);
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
    for (d, v) in point.iter().filter(|(d, _)| d.target.get_ref() == label) {
        method
            .settings
            .insert(d.setting.get_ref().clone(), sweep_value(d, v));
    }
    method
}
