//! Experiment manifests: TOML in, a validated list of fully resolved runs out.
//!
//! Parsing is strict (serde with `deny_unknown_fields`) and validation reports every error it
//! can find at once, each with file, line, column, field and reason, plus the allowed values or
//! the closest valid name. See `experiments/README.md` for the format.

use crate::plugin::{BuiltEnv, Environment, Method};
use crate::registry::Registry;
use crate::scene::{Role, SceneObject, Shape};
use crate::settings::{describe, SettingSpec, SettingValue, Settings};
use crate::suggest::did_you_mean;
use oclab_oc::Integrator;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

// ---------------------------------------------------------------------------------------------
// The file format (what serde reads).

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHeader {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    seeds: Option<Spanned<Vec<u64>>>,
    iterate_every: Option<Spanned<i64>>,
    leaderboard: Option<RawLeaderboard>,
    #[serde(default)]
    sweep: Vec<RawSweep>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLeaderboard {
    metric: Spanned<String>,
    #[serde(default = "yes")]
    lower_is_better: bool,
}

fn yes() -> bool {
    true
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawSweep {
    target: Spanned<String>,
    setting: Spanned<String>,
    values: Spanned<Vec<toml::Value>>,
    /// A `--set` override from the command line (a one-value sweep not in the file).
    #[serde(skip)]
    overrides: bool,
}

/// The span given to values from the command line: past the end of any manifest, so their
/// errors name the field but no line of the file.
const COMMAND_LINE: Range<usize> = usize::MAX..usize::MAX;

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

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawEnv {
    name: Spanned<String>,
    label: Option<Spanned<String>>,
    #[serde(default)]
    params: BTreeMap<String, Spanned<toml::Value>>,
    #[serde(default)]
    learn: Vec<Spanned<String>>,
    x0: Option<Spanned<toml::Value>>,
    horizon: Option<Spanned<toml::Value>>,
    dt: Option<Spanned<toml::Value>>,
    integrator: Option<Spanned<toml::Value>>,
    #[serde(default)]
    options: BTreeMap<String, Spanned<toml::Value>>,
    bounds: Option<Spanned<RawBounds>>,
    data: Option<RawData>,
    #[serde(default)]
    scene: Vec<RawSceneObject>,
    #[serde(default)]
    checks: Vec<Spanned<String>>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    lower: Vec<f64>,
    upper: Vec<f64>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawData {
    source: Spanned<String>,
    x0: Option<Spanned<toml::Value>>,
    horizon: Option<Spanned<i64>>,
    noise: Option<Spanned<f64>>,
    seed: Option<Spanned<i64>>,
    inputs: Option<Spanned<Vec<f64>>>,
    path: Option<Spanned<String>>,
    #[serde(default)]
    expert: BTreeMap<String, Spanned<toml::Value>>,
}

/// One `scene` entry of an `[[env]]`.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawSceneObject {
    name: Spanned<String>,
    role: Spanned<String>,
    shape: Spanned<String>,
    center: Spanned<Vec<f64>>,
    size: Spanned<Vec<f64>>,
    rotation: Option<Spanned<Vec<f64>>>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawMethod {
    name: Spanned<String>,
    label: Option<Spanned<String>>,
    #[serde(default)]
    settings: BTreeMap<String, Spanned<toml::Value>>,
}

// ---------------------------------------------------------------------------------------------
// The resolved form (what the runner reads).

/// How data are produced for an environment.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "source", rename_all = "snake_case")]
pub enum DataSpec {
    /// Optimal trajectories of the environment at its true parameters, one per initial state,
    /// with Gaussian noise of standard deviation `noise` added to the states.
    Optimal {
        /// Initial states.
        x0: InitialStates,
        /// Horizon of each demonstration.
        horizon: usize,
        /// State noise standard deviation.
        noise: f64,
        /// Seed of the noise, when fixed for every run (`seed = …`); else the run's seed.
        #[serde(skip_serializing_if = "Option::is_none")]
        seed: Option<u64>,
        /// The environment that demonstrates, when not the learner's own (`expert = { … }`).
        #[serde(skip_serializing_if = "Option::is_none")]
        expert: Option<Expert>,
    },
    /// Rollouts under controls drawn uniformly from `[lo, hi]` (seeded by the run's seed, or by
    /// `seed` when given).
    RandomInputs {
        /// Initial states.
        x0: InitialStates,
        /// Horizon of each rollout.
        horizon: usize,
        /// State noise standard deviation.
        noise: f64,
        /// Seed of the inputs and noise, when fixed for every run (`seed = …`: one data set
        /// shared by all the manifest's seeds, as the reference's scripts record theirs once);
        /// else the run's seed.
        #[serde(skip_serializing_if = "Option::is_none")]
        seed: Option<u64>,
        /// `[lo, hi]` of the uniform input distribution.
        inputs: [f64; 2],
        /// The environment that is rolled out, when not the learner's own (`expert = { … }`).
        #[serde(skip_serializing_if = "Option::is_none")]
        expert: Option<Expert>,
    },
    /// The `/demonstrations` channel of an oclab MCAP file.
    Mcap {
        /// Path to the file (absolute, resolved against the manifest's folder).
        path: PathBuf,
    },
}

/// The initial states of generated data: given, or drawn with the data.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum InitialStates {
    /// These states, one trajectory each.
    Given(Vec<Vec<f64>>),
    /// `count` states drawn from N(0, normal² I) (every component), with the data's random stream:
    /// the reference's SysID scripts draw theirs with `np.random.randn`.
    Normal {
        /// Standard deviation of every component.
        normal: f64,
        /// How many trajectories.
        count: usize,
    },
}

/// The environment that produces the data when it is not the learner's: the same plugin built
/// with other options — e.g. the environment's true weighted cost (or physics) while the
/// learner's model has a neural one. Its θ* is its plugin's defaults with the env's `params`
/// for the names it shares.
#[derive(Clone, Serialize)]
pub struct Expert {
    /// The expert's options: the env's, overridden by the `expert` table.
    pub options: Settings,
    /// The built expert (not part of the run key).
    #[serde(skip)]
    pub built: Option<BuiltEnv>,
}

impl PartialEq for Expert {
    fn eq(&self, other: &Self) -> bool {
        self.options == other.options
    }
}

impl fmt::Debug for Expert {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Expert")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

impl Expert {
    /// The expert's θ in its model's order, taking the values of `params` (the env's θ*) for
    /// the names it shares.
    pub fn param_vector(&self, params: &BTreeMap<String, f64>) -> Vec<f64> {
        let built = self.built.as_ref().expect("validated expert is built");
        built
            .params
            .iter()
            .map(|p| params.get(&p.name).copied().unwrap_or(p.default))
            .collect()
    }
}

/// One environment entry with every value resolved.
#[derive(Clone, Serialize)]
pub struct EnvSpec {
    /// Label (unique in the manifest).
    pub label: String,
    /// Plugin name.
    pub plugin: String,
    /// Plugin options.
    pub options: Settings,
    /// Full parameter vector θ* (true values).
    pub params: BTreeMap<String, f64>,
    /// Names of learned parameters.
    pub learn: Vec<String>,
    /// Initial states of the task.
    pub x0: Vec<Vec<f64>>,
    /// Horizon T.
    pub horizon: usize,
    /// Time step.
    pub dt: f64,
    /// Integration rule name.
    pub integrator: String,
    /// Control bounds (lower, upper).
    pub bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Data for the methods, if any.
    pub data: Option<DataSpec>,
    /// Obstacles, gates and waypoints around the system (`scene = [...]`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scene: Vec<SceneObject>,
    /// Physics checks run on the final trajectories (`"dynamics"`, `"collision"`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub checks: Vec<String>,
    /// The built environment (not part of the run key).
    #[serde(skip)]
    pub built: Option<BuiltEnv>,
}

impl EnvSpec {
    /// The parameter vector in the model's θ order.
    pub fn param_vector(&self) -> Vec<f64> {
        let built = self.built.as_ref().expect("validated env is built");
        built.params.iter().map(|p| self.params[&p.name]).collect()
    }
    /// Indices of the learned parameters in θ order.
    pub fn learn_indices(&self) -> Vec<usize> {
        let built = self.built.as_ref().expect("validated env is built");
        self.learn
            .iter()
            .map(|n| {
                built
                    .params
                    .iter()
                    .position(|p| &p.name == n)
                    .expect("validated name")
            })
            .collect()
    }
    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        Integrator::parse(&self.integrator).expect("validated integrator")
    }
}

/// One method entry with its settings resolved.
#[derive(Clone, Serialize)]
pub struct MethodSpec {
    /// Label (unique in the manifest).
    pub label: String,
    /// Plugin name.
    pub plugin: String,
    /// Resolved settings (defaults filled in).
    pub settings: Settings,
}

/// How the leaderboard ranks runs.
#[derive(Clone, Debug, Serialize)]
pub struct LeaderboardSpec {
    /// Metric name (its final value per run is ranked).
    pub metric: String,
    /// Whether smaller is better.
    pub lower_is_better: bool,
}

/// One run: an environment, a method, a seed and a point of the sweep grid.
#[derive(Clone, Serialize)]
pub struct RunSpec {
    /// Experiment name.
    pub experiment: String,
    /// The environment entry (with sweep values applied).
    pub env: EnvSpec,
    /// The method entry (with sweep values applied).
    pub method: MethodSpec,
    /// Seed.
    pub seed: u64,
    /// The sweep values of this run, `target.setting = value`.
    pub sweep: Vec<String>,
    /// The `--set` overrides applied to this run, `target.setting = value` (absent when none,
    /// so runs without overrides keep their keys).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<String>,
    /// MCAP logging stride for iterates.
    pub iterate_every: usize,
}

impl RunSpec {
    /// The stable run key: SHA-256 of the resolved settings and the code version.
    pub fn key(&self, code_version: &str) -> String {
        use sha2::{Digest, Sha256};
        let json = serde_json::to_string(self).expect("run specs serialize");
        let digest = Sha256::digest(format!("{code_version}\n{json}").as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
    /// The resolved settings as JSON (stored with the run).
    pub fn settings_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("run specs serialize")
    }
}

/// A validated manifest.
pub struct Manifest {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its text (stored with the experiment).
    pub text: String,
    /// Experiment name.
    pub name: String,
    /// Free description.
    pub description: String,
    /// Seeds (non-empty, distinct).
    pub seeds: Vec<u64>,
    /// Leaderboard ranking.
    pub leaderboard: LeaderboardSpec,
    /// Every run the manifest asks for, in a deterministic order.
    pub runs: Vec<RunSpec>,
}

// ---------------------------------------------------------------------------------------------
// Errors.

/// One problem in a manifest, located.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestError {
    /// The file.
    pub file: PathBuf,
    /// 1-based line (0 when the problem has no place, e.g. an unreadable file).
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// Dotted path of the field, e.g. `env[1].horizon`.
    pub field: String,
    /// What is wrong and what is allowed.
    pub reason: String,
}

impl fmt::Display for ManifestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let place = if self.line > 0 {
            format!("{}:{}:{}", self.file.display(), self.line, self.column)
        } else {
            self.file.display().to_string()
        };
        if self.field.is_empty() {
            write!(f, "{place}: {}", self.reason)
        } else {
            write!(f, "{place}: {}: {}", self.field, self.reason)
        }
    }
}

/// Every problem found in a manifest.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestErrors(pub Vec<ManifestError>);

impl fmt::Display for ManifestErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for e in &self.0 {
            writeln!(f, "error: {e}")?;
        }
        write!(
            f,
            "{} error{} in the manifest",
            self.0.len(),
            if self.0.len() == 1 { "" } else { "s" }
        )
    }
}

impl std::error::Error for ManifestErrors {}

/// Collects located errors while validation goes on.
struct Report<'a> {
    file: &'a Path,
    text: &'a str,
    errors: Vec<ManifestError>,
}

impl Report<'_> {
    fn at(
        &mut self,
        span: Option<Range<usize>>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) {
        let (line, column) = match span {
            Some(s) if s != COMMAND_LINE => line_col(self.text, s.start),
            _ => (0, 0),
        };
        self.errors.push(ManifestError {
            file: self.file.to_path_buf(),
            line,
            column,
            field: field.into(),
            reason: reason.into(),
        });
    }
    /// Records a serde/toml error, turning "unknown field" lists into a suggestion.
    fn toml(&mut self, field: &str, err: &toml::de::Error) {
        self.at(err.span(), field, improve_message(err.message()));
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// `unknown field `horizn`, expected one of `a`, `b`` → `unknown field `horizn`; did you mean
/// `horizon`? (allowed: a, b)`.
fn improve_message(msg: &str) -> String {
    let msg = msg.trim();
    if let Some(rest) = msg.strip_prefix("unknown field `") {
        if let Some((field, tail)) = rest.split_once('`') {
            let allowed: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
            return format!(
                "unknown field `{field}`{} (allowed: {})",
                did_you_mean(field, allowed.iter().copied()),
                allowed.join(", ")
            );
        }
    }
    msg.to_string()
}

// ---------------------------------------------------------------------------------------------
// Loading.

/// Reads and validates the manifest at `path`; on failure returns every error found.
pub fn load(path: &Path, registry: &Registry) -> Result<Manifest, ManifestErrors> {
    load_with(path, registry, &[])
}

/// [`load`] with command-line overrides applied to every run they address.
pub fn load_with(
    path: &Path,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Manifest, ManifestErrors> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        ManifestErrors(vec![ManifestError {
            file: path.to_path_buf(),
            line: 0,
            column: 0,
            field: String::new(),
            reason: format!("cannot read the manifest: {e}"),
        }])
    })?;
    parse_with(path, &text, registry, overrides)
}

/// Validates manifest `text` (as if read from `path`, which also anchors relative paths).
pub fn parse(path: &Path, text: &str, registry: &Registry) -> Result<Manifest, ManifestErrors> {
    parse_with(path, text, registry, &[])
}

/// [`parse`] with command-line overrides.
pub fn parse_with(
    path: &Path,
    text: &str,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Manifest, ManifestErrors> {
    let mut report = Report {
        file: path,
        text,
        errors: Vec::new(),
    };
    let root = match DeTable::parse(text) {
        Ok(root) => root,
        Err(e) => {
            report.at(
                e.span(),
                "",
                format!("not valid TOML: {}", e.message().trim()),
            );
            return Err(ManifestErrors(report.errors));
        }
    };
    let root_span = root.span();
    let mut table = root.into_inner();
    let envs_raw = take_array(&mut table, "env", &mut report);
    let methods_raw = take_array(&mut table, "method", &mut report);
    let header: Option<RawHeader> = deserialize(
        Spanned::new(root_span, DeValue::Table(table)),
        "",
        &mut report,
    );
    let envs: Vec<RawEnv> = envs_raw
        .into_iter()
        .enumerate()
        .filter_map(|(i, v)| deserialize(v, &format!("env[{i}]"), &mut report))
        .collect();
    let methods: Vec<RawMethod> = methods_raw
        .into_iter()
        .enumerate()
        .filter_map(|(i, v)| deserialize(v, &format!("method[{i}]"), &mut report))
        .collect();
    let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    // A header that does not parse still lets the entries be checked, under a placeholder name.
    let header_ok = header.is_some();
    let header = header.unwrap_or(RawHeader {
        name: Spanned::new(0..0, "unnamed".into()),
        description: String::new(),
        seeds: None,
        iterate_every: None,
        leaderboard: None,
        sweep: Vec::new(),
    });
    let checked = check(
        header,
        envs,
        methods,
        overrides,
        registry,
        &base,
        &mut report,
    )
    .filter(|_| header_ok);
    match checked {
        Some(mut m) if report.errors.is_empty() => {
            m.path = path.to_path_buf();
            m.text = text.to_string();
            Ok(m)
        }
        _ => {
            report.errors.sort_by_key(|e| (e.line, e.column));
            Err(ManifestErrors(report.errors))
        }
    }
}

fn take_array<'i>(
    table: &mut DeTable<'i>,
    key: &str,
    report: &mut Report,
) -> Vec<Spanned<DeValue<'i>>> {
    let Some(v) = table.remove(key) else {
        return Vec::new();
    };
    let span = v.span();
    match v.into_inner() {
        DeValue::Array(items) => items.into_iter().collect(),
        _ => {
            report.at(Some(span), key, format!("expected `[[{key}]]` tables"));
            Vec::new()
        }
    }
}

/// Deserializes one table; an unknown key is reported and dropped, and deserialization retried,
/// so that every unknown key of the table is reported, not just the first.
fn deserialize<T: for<'de> Deserialize<'de>>(
    v: Spanned<DeValue<'_>>,
    field: &str,
    report: &mut Report,
) -> Option<T> {
    use serde::de::IntoDeserializer;
    let mut v = v;
    for _ in 0..64 {
        match T::deserialize(v.clone().into_deserializer()) {
            Ok(t) => return Some(t),
            Err(e) => {
                report.toml(field, &e);
                let unknown = e
                    .message()
                    .strip_prefix("unknown field `")
                    .and_then(|r| r.split_once('`'))
                    .map(|(k, _)| k.to_string());
                let removed = match (unknown, v.get_mut()) {
                    (Some(key), DeValue::Table(t)) => t.remove(key.as_str()).is_some(),
                    _ => false,
                };
                if !removed {
                    return None;
                }
            }
        }
    }
    None
}

/// Semantic checks and resolution of the parsed entries.
fn check(
    mut header: RawHeader,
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

    // Sweep grid: every combination of every sweep entry's values.
    let env_labels: Vec<String> = envs.iter().map(|e| label_of(&e.name, &e.label).0).collect();
    let method_labels: Vec<String> = methods
        .iter()
        .map(|m| label_of(&m.name, &m.label).0)
        .collect();
    for o in overrides {
        if let Some(sweep) = override_sweep(o, &env_labels, &method_labels, &header.sweep, report) {
            header.sweep.push(sweep);
        }
    }
    for (i, s) in header.sweep.iter().enumerate() {
        let target = s.target.get_ref();
        let field = |part: &str| match s.overrides {
            true => format!("--set {target}.{}", s.setting.get_ref()),
            false => format!("sweep[{i}].{part}"),
        };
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
            ["horizon", "dt", "integrator", "x0"].contains(&x)
                || x.starts_with("params.")
                || x.starts_with("options.")
        };
        if env_labels.contains(target) && !env_setting(setting) {
            report.at(Some(s.setting.span()), field("setting"), format!("an env sweep sets `horizon`, `dt`, `integrator`, `x0`, `params.NAME` or `options.NAME`, not `{setting}`"));
        }
        if s.values.get_ref().is_empty() {
            report.at(
                Some(s.values.span()),
                field("values"),
                "must list at least one value",
            );
        }
    }
    // Each env × method pair runs over the grid of the sweeps that target it (and only those).
    let mut runs = Vec::new();
    for (ei, env) in envs.iter().enumerate() {
        for (mi, method) in methods.iter().enumerate() {
            let (el, ml) = (&env_labels[ei], &method_labels[mi]);
            let relevant: Vec<RawSweep> = header
                .sweep
                .iter()
                .filter(|s| s.target.get_ref() == el || s.target.get_ref() == ml)
                .cloned()
                .collect();
            let before = report.errors.len();
            for point in &sweep_grid(&relevant) {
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
                        .filter(|(s, _)| s.overrides == overrides)
                        .map(|(s, v)| {
                            format!("{}.{} = {v}", s.target.get_ref(), s.setting.get_ref())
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

fn dedup_errors(errors: &mut Vec<ManifestError>) {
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

fn label_of(name: &Spanned<String>, label: &Option<Spanned<String>>) -> (String, Range<usize>) {
    match label {
        Some(l) => (l.get_ref().clone(), l.span()),
        None => (name.get_ref().clone(), name.span()),
    }
}

fn unique_labels(
    labels: impl Iterator<Item = (String, Range<usize>)>,
    what: &str,
    report: &mut Report,
) {
    let mut seen: Vec<String> = Vec::new();
    for (i, (label, span)) in labels.enumerate() {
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

/// The one-value sweep an override stands for: its target is the longest env or method label
/// that `LABEL.` prefixes its path with (labels may hold dots: `pdp.ioc.adam.lr`).
fn override_sweep(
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

type SweepPoint<'a> = Vec<(&'a RawSweep, toml::Value)>;

fn sweep_grid(sweeps: &[RawSweep]) -> Vec<SweepPoint<'_>> {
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

fn sweep_value(s: &RawSweep, v: &toml::Value) -> Spanned<toml::Value> {
    Spanned::new(s.values.span(), v.clone())
}

fn apply_env_sweep(env: &RawEnv, point: &SweepPoint, label: &str) -> RawEnv {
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
                _ => {} // reported by `check`
            }
        }
    }
    env
}

fn apply_method_sweep(method: &RawMethod, point: &SweepPoint, label: &str) -> RawMethod {
    let mut method = method.clone();
    for (s, v) in point.iter().filter(|(s, _)| s.target.get_ref() == label) {
        method
            .settings
            .insert(s.setting.get_ref().clone(), sweep_value(s, v));
    }
    method
}

/// Resolves plugin settings: defaults, then the manifest's values, type-checked.
fn resolve_settings(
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

fn resolve_method<'r>(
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
        },
        plugin,
    ))
}

/// File options (`urdf`, `…path`) given in `written` are relative to the manifest's folder.
fn relative_to_manifest(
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
fn resolve_expert(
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
    Some(Expert {
        options,
        built: Some(built),
    })
}

fn resolve_env(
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
        match number(value.get_ref()) {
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
        Some(v) => positive_int(v, &format!("{field}.horizon"), report).unwrap_or(1),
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
        None => "euler".to_string(),
        Some(v) => match v.get_ref() {
            toml::Value::String(s) if Integrator::parse(s).is_some() => s.clone(),
            other => {
                report.at(
                    Some(v.span()),
                    format!("{field}.integrator"),
                    format!("expected \"euler\" or \"rk4\", got {}", describe(other)),
                );
                "euler".into()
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
    let mut data = raw
        .data
        .as_ref()
        .and_then(|d| resolve_data(d, &field, n, &info.states, horizon, &x0, base, report));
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
        built: Some(built),
    })
}

// ---------------------------------------------------------------------------------------------
// Scenes and physics checks (`scene = [...]`, `checks = [...]`).

/// Scene roles and shapes as written in a manifest.
const ROLES: [&str; 3] = ["obstacle", "gate", "waypoint"];
const SHAPES: [&str; 3] = ["box", "sphere", "cylinder"];
/// The physics checks an env may ask for.
pub const CHECKS: [&str; 2] = ["dynamics", "collision"];

/// Validates the scene objects and requested checks of an env entry.
fn resolve_scene(
    raw: &RawEnv,
    field: &str,
    built: &BuiltEnv,
    report: &mut Report,
) -> (Vec<SceneObject>, Vec<String>) {
    let mut scene = Vec::new();
    for (j, o) in raw.scene.iter().enumerate() {
        let f = format!("{field}.scene[{j}]");
        let before = report.errors.len();
        if o.name.get_ref().trim().is_empty() {
            report.at(
                Some(o.name.span()),
                format!("{f}.name"),
                "must not be empty",
            );
        }
        let role = match o.role.get_ref().as_str() {
            "obstacle" => Some(Role::Obstacle),
            "gate" => Some(Role::Gate),
            "waypoint" => Some(Role::Waypoint),
            other => {
                report.at(
                    Some(o.role.span()),
                    format!("{f}.role"),
                    format!(
                        "unknown role `{other}`{} (allowed: {})",
                        did_you_mean(other, ROLES),
                        ROLES.join(", ")
                    ),
                );
                None
            }
        };
        let center = match o.center.get_ref().as_slice() {
            &[x, y, z] if [x, y, z].iter().all(|v| v.is_finite()) => [x, y, z],
            _ => {
                report.at(
                    Some(o.center.span()),
                    format!("{f}.center"),
                    "must be three finite numbers [x, y, z]",
                );
                [0.0; 3]
            }
        };
        let rotation = match &o.rotation {
            None => [1.0, 0.0, 0.0, 0.0],
            Some(r) => {
                let q = r.get_ref();
                let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                if q.len() != 4 || !(norm.is_finite() && norm > 0.0) {
                    report.at(
                        Some(r.span()),
                        format!("{f}.rotation"),
                        "must be a non-zero quaternion [w, x, y, z] (scalar first)",
                    );
                    [1.0, 0.0, 0.0, 0.0]
                } else {
                    [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]
                }
            }
        };
        let size = o.size.get_ref();
        let (want, meaning) = match o.shape.get_ref().as_str() {
            "box" => (3, "[x, y, z] full side lengths"),
            "sphere" => (1, "[radius]"),
            "cylinder" => (2, "[radius, height] (axis along z before `rotation`)"),
            other => {
                report.at(
                    Some(o.shape.span()),
                    format!("{f}.shape"),
                    format!(
                        "unknown shape `{other}`{} (allowed: {})",
                        did_you_mean(other, SHAPES),
                        SHAPES.join(", ")
                    ),
                );
                (0, "")
            }
        };
        if want > 0 {
            if size.len() != want {
                report.at(
                    Some(o.size.span()),
                    format!("{f}.size"),
                    format!(
                        "a {} needs size = {meaning}, got {} numbers",
                        o.shape.get_ref(),
                        size.len()
                    ),
                );
            } else if let Some(bad) = size.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                report.at(
                    Some(o.size.span()),
                    format!("{f}.size"),
                    format!("every size must be positive, got {bad} (size = {meaning})"),
                );
            }
        }
        if report.errors.len() > before {
            continue;
        }
        let shape = match o.shape.get_ref().as_str() {
            "box" => Shape::Cuboid {
                center,
                half_extents: [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
                rotation,
            },
            "sphere" => Shape::Ball {
                center,
                radius: size[0],
            },
            _ => Shape::Cylinder {
                center,
                half_height: size[1] / 2.0,
                radius: size[0],
                rotation,
            },
        };
        if let Some(role) = role {
            scene.push(SceneObject {
                name: o.name.get_ref().clone(),
                role,
                shape,
            });
        }
    }
    let mut checks: Vec<String> = Vec::new();
    for c in &raw.checks {
        let name = c.get_ref();
        let f = format!("{field}.checks");
        if !CHECKS.contains(&name.as_str()) {
            report.at(
                Some(c.span()),
                f,
                format!(
                    "unknown check `{name}`{} (allowed: {})",
                    did_you_mean(name, CHECKS),
                    CHECKS.join(", ")
                ),
            );
        } else if checks.contains(name) {
            report.at(Some(c.span()), f, format!("`{name}` is listed twice"));
        } else if built.physics.is_none() {
            report.at(
                Some(c.span()),
                f,
                format!(
                    "env `{}` offers no physics checks, so it cannot run `{name}`",
                    raw.name.get_ref()
                ),
            );
        } else if name == "collision" && raw.scene.is_empty() {
            report.at(
                Some(c.span()),
                f,
                "`collision` needs a scene: add `scene = [{ name = \"wall\", role = \"obstacle\", shape = \"box\", center = [..], size = [..] }]`",
            );
        } else {
            checks.push(name.clone());
        }
    }
    (scene, checks)
}

#[allow(clippy::too_many_arguments)]
fn resolve_data(
    d: &RawData,
    field: &str,
    n: usize,
    state_names: &[String],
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
    let source = d.source.get_ref().as_str();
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
            seed,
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
            Some(DataSpec::Mcap { path })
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

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn positive_int(v: &Spanned<toml::Value>, field: &str, report: &mut Report) -> Option<usize> {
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
const MAX_DRAWN_STATES: i64 = 100_000;

/// `x0 = { normal = σ, count = k }`: k initial states drawn from N(0, σ² I).
fn drawn_states(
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
fn states(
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

/// The `[leaderboard]` metric and direction of a stored manifest text (`loss`, lower is better,
/// when it has none); `None` if the text no longer parses.
pub fn leaderboard_of(manifest_text: &str) -> Option<(String, bool)> {
    let value: toml::Table = toml::from_str(manifest_text).ok()?;
    let Some(board) = value.get("leaderboard").and_then(|v| v.as_table()) else {
        return Some(("loss".into(), true));
    };
    let metric = board.get("metric")?.as_str()?.to_string();
    let lower = board
        .get("lower_is_better")
        .and_then(|v| v.as_bool())
        .unwrap_or(true);
    Some((metric, lower))
}
