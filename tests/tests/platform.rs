//! The platform core end to end: manifest errors (located, all at once), the CLI's exit codes
//! on bad input (and that it leaves foreign files alone), the runner (resume, force, failure
//! isolation, Ctrl-C) and what a run killed with SIGKILL leaves behind.
//!
//! Test-only method plugins (`test.panic`, `test.fail_at`, `test.slow`) are registered next to
//! the real ones; runs of them go through `run_manifest` exactly as `oclab run` does.

use nalgebra::DVector;
use oclab_core::identity::{run_id, CODE_VERSION};
use oclab_core::manifest::{self, Manifest, ManifestError};
use oclab_core::runner::{open_results, run_manifest, RunOptions};
use oclab_core::store::{sha256_file, ParamKind, RunFilter, RunStatus, Store, StoreError};
use oclab_core::trajlog::{read_trajectories, Channel};
use oclab_core::Task;
use oclab_core::{Method, MethodError, Registry, RunContext, SettingSpec, SettingValue, Settings};
use oclab_oc::Trajectory;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

// ---------------------------------------------------------------------------------------------
// Test plugins and helpers.

/// One iteration of a test method: an iterate in the MCAP log, then metric `loss` at `step`.
fn iterate(task: &Task, ctx: &mut RunContext, step: usize) -> Result<(), MethodError> {
    let info = task.model().info();
    let (n, m) = (info.n(), info.m());
    let traj = Trajectory {
        x: vec![DVector::from_element(n, step as f64); task.horizon + 1],
        u: vec![DVector::zeros(m); task.horizon],
    };
    let loss = 1.0 / (step as f64 + 1.0);
    ctx.trajectory(Channel::Iterate, step as u64, &traj, None, None, Some(loss))?;
    ctx.metric("loss", step as u64, loss)
}

/// `test.panic`: three iterations, then a panic.
struct Panics;

impl Method for Panics {
    fn name(&self) -> &'static str {
        "test.panic"
    }
    fn summary(&self) -> &'static str {
        "test: logs three iterations, then panics"
    }
    fn settings(&self) -> Vec<SettingSpec> {
        Vec::new()
    }
    fn run(&self, task: &Task, _: &Settings, ctx: &mut RunContext) -> Result<(), MethodError> {
        for step in 0..3 {
            iterate(task, ctx, step)?;
        }
        panic!("deliberate test panic after 3 iterations");
    }
}

/// `test.fail_at`: iterates until iteration `fail_at`, where it fails.
struct FailsAt;

impl Method for FailsAt {
    fn name(&self) -> &'static str {
        "test.fail_at"
    }
    fn summary(&self) -> &'static str {
        "test: fails at iteration `fail_at`"
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::int("fail_at", 3, "iteration that fails")]
    }
    fn run(&self, task: &Task, s: &Settings, ctx: &mut RunContext) -> Result<(), MethodError> {
        let fail_at = s.count("fail_at");
        for step in 0.. {
            if step == fail_at {
                return Err(MethodError::at(step, "the test method gave up"));
            }
            iterate(task, ctx, step)?;
        }
        unreachable!()
    }
}

/// `test.slow`: iterates with a sleep until cancelled (or `max_iterations`), flushing metrics
/// every `flush_every` iterations (0: only when the context decides to).
struct Slow;

impl Method for Slow {
    fn name(&self) -> &'static str {
        "test.slow"
    }
    fn summary(&self) -> &'static str {
        "test: sleeps and logs every iteration until cancelled"
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::int("sleep_ms", 10, "sleep per iteration"),
            SettingSpec::int("max_iterations", 1000, "iteration cap"),
            SettingSpec::int("flush_every", 1, "flush metrics every k iterations"),
        ]
    }
    fn run(&self, task: &Task, s: &Settings, ctx: &mut RunContext) -> Result<(), MethodError> {
        let sleep = Duration::from_millis(s.count("sleep_ms") as u64);
        let flush_every = s.count("flush_every");
        for step in 0..s.count("max_iterations") {
            ctx.check_cancel()?;
            iterate(task, ctx, step)?;
            if flush_every > 0 && (step + 1) % flush_every == 0 {
                ctx.flush()?;
            }
            std::thread::sleep(sleep);
        }
        Ok(())
    }
}

/// The real environments and methods, plus the test methods.
fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry.add_method(Panics);
    registry.add_method(FailsAt);
    registry.add_method(Slow);
    registry
}

/// Where parsed manifests pretend to come from.
const FILE: &str = "/virtual/experiment.toml";

fn parse(text: &str) -> Result<Manifest, Vec<ManifestError>> {
    manifest::parse(Path::new(FILE), text, &registry()).map_err(|e| e.0)
}

fn parse_ok(text: &str) -> Manifest {
    match parse(text) {
        Ok(m) => m,
        Err(e) => panic!("manifest should be valid, got {e:#?}"),
    }
}

fn errors(text: &str) -> Vec<ManifestError> {
    match parse(text) {
        Ok(m) => panic!(
            "manifest should be refused, but it gave {} runs",
            m.runs.len()
        ),
        Err(e) => e,
    }
}

fn only_error(text: &str) -> ManifestError {
    let mut e = errors(text);
    assert_eq!(e.len(), 1, "expected exactly one error, got {e:#?}");
    e.remove(0)
}

/// 1-based line of the only line of `text` containing `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    let lines: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains(needle))
        .map(|(i, _)| i + 1)
        .collect();
    assert_eq!(lines.len(), 1, "`{needle}` should be on exactly one line");
    lines[0]
}

/// Asserts that `e` is located at the line of `needle`, names `field`, and says all of `says`.
#[track_caller]
fn assert_error(e: &ManifestError, text: &str, needle: &str, field: &str, says: &[&str]) {
    assert_eq!(e.file, Path::new(FILE), "{e:?}");
    assert_eq!(e.line, line_of(text, needle), "line of {e:?}");
    assert!(e.column >= 1, "{e:?}");
    assert_eq!(e.field, field, "field of {e:?}");
    for s in says {
        assert!(e.reason.contains(s), "reason of {e:?} should contain {s:?}");
    }
    let shown = e.to_string();
    assert!(
        shown.starts_with(&format!("{FILE}:{}:{}: ", e.line, e.column)),
        "{shown}"
    );
}

fn find<'a>(errors: &'a [ManifestError], field: &str) -> &'a ManifestError {
    errors
        .iter()
        .find(|e| e.field == field)
        .unwrap_or_else(|| panic!("no error on `{field}` in {errors:#?}"))
}

fn opts(results: &Path) -> RunOptions {
    RunOptions {
        results: results.to_path_buf(),
        jobs: 2,
        force: false,
        progress: false,
        shard: None,
        take_over: false,
        plan: None,
    }
}

/// `oclab ARGS...` through the CLI library; returns the exit code.
fn cli(args: &[&str]) -> u8 {
    oclab_cli::run(std::iter::once("oclab").chain(args.iter().copied()))
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temporary paths are UTF-8")
}

fn key_of(m: &Manifest, method: &str) -> String {
    m.runs
        .iter()
        .find(|r| r.method.label == method)
        .unwrap_or_else(|| panic!("no run of `{method}`"))
        .key(CODE_VERSION)
}

fn mcap_path(results: &Path, key: &str) -> PathBuf {
    results
        .join("runs")
        .join(run_id(key))
        .join("trajectories.mcap")
}

/// Writes a manifest file `name` into `dir`.
fn write_manifest(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn quickstart_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/quickstart.toml")
}

/// All files (names) in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

// ---------------------------------------------------------------------------------------------
// 1. Manifest errors.

#[test]
fn manifest_malformed_toml_is_located() {
    let text = "name = \"broken\"\nseeds = [0]\n\n[[env]]\nname = \"pendulum\"\nhorizon = = 20\n";
    let e = only_error(text);
    assert_error(&e, text, "horizon = = 20", "", &["not valid TOML"]);
}

#[test]
fn control_characters_in_names_are_refused() {
    // An escape sequence in a name would drive the terminal of whoever lists the runs.
    let text = "name = \"bell\\u0007\"\n[[env]]\nname = \"pendulum\"\n[[method]]\nname = \"oc.ddp\"\nlabel = \"ddp\\u001b[31m\"\n";
    let e = errors(text);
    assert_eq!(e.len(), 2, "{e:#?}");
    assert_eq!((e[0].field.as_str(), e[0].line), ("name", 1));
    assert!(e[0].reason.contains("U+0007"), "{e:?}");
    assert_eq!((e[1].field.as_str(), e[1].line), ("method[0]", 6));
    assert!(e[1].reason.contains("U+001B"), "{e:?}");
}

#[test]
fn settings_out_of_range_are_refused_at_their_field() {
    // Negative counts and rates, NaN tolerances (TOML has `nan`) and lists with NaN.
    let text = r#"name = "ranges"

[[env]]
name = "pendulum"
learn = ["wq"]
data = { source = "optimal" }

[[method]]
name = "oc.ddp"
settings = { max_iterations = -5, tolerance = nan }

[[method]]
name = "pdp.ioc"
settings = { lr = -1e-3, init = "explicit", init_values = [nan] }
"#;
    let e = errors(text);
    assert_eq!(e.len(), 4, "{e:#?}");
    let field = |f: &str| {
        e.iter()
            .find(|e| e.field == f)
            .unwrap_or_else(|| panic!("no error at {f}: {e:#?}"))
    };
    assert!(field("method[0].settings.max_iterations")
        .reason
        .contains("must be at least 0, got -5"));
    assert!(field("method[0].settings.tolerance").reason.contains("NaN"));
    assert!(field("method[1].settings.lr")
        .reason
        .contains("must be at least 0, got -0.001"));
    assert!(field("method[1].settings.init_values")
        .reason
        .contains("NaN"));
    // Every plugin's own defaults are in range.
    let registry = oclab_cli::registry();
    let specs = registry
        .methods()
        .flat_map(|m| m.settings())
        .chain(registry.envs().flat_map(|e| e.options()));
    for spec in specs {
        let value = match &spec.default {
            oclab_core::SettingValue::Float(v) => toml::Value::Float(*v),
            oclab_core::SettingValue::Int(v) => toml::Value::Integer(*v),
            oclab_core::SettingValue::Bool(v) => toml::Value::Boolean(*v),
            oclab_core::SettingValue::Text(v) => toml::Value::String(v.clone()),
            oclab_core::SettingValue::FloatList(v) => {
                toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect())
            }
        };
        assert!(
            spec.accept(&value).is_ok(),
            "the default of `{}` is refused",
            spec.name
        );
    }
}

#[test]
fn manifest_unknown_keys_suggest_the_right_one() {
    let text = r#"name = "typos"
seed = [0]

[[env]]
name = "pendulum"
horizn = 20

[[method]]
name = "oc.ddp"
settings = { tolerence = 1e-8 }
"#;
    let e = errors(text);
    assert_eq!(e.len(), 3, "{e:#?}");
    assert_error(
        &e[0],
        text,
        "seed = [0]",
        "",
        &["unknown field `seed`", "did you mean `seeds`?", "allowed:"],
    );
    assert_error(
        &e[1],
        text,
        "horizn",
        "env[0]",
        &["unknown field `horizn`", "did you mean `horizon`?", "x0"],
    );
    assert_error(
        &e[2],
        text,
        "tolerence",
        "method[0].settings.tolerence",
        &[
            "`oc.ddp` has no setting `tolerence`",
            "did you mean `tolerance`?",
            "allowed: max_iterations, tolerance",
        ],
    );
}

#[test]
fn manifest_wrong_types_are_reported_with_what_was_given() {
    let text = r#"name = "types"

[[env]]
name = "pendulum"
horizon = "twenty"
dt = "fast"
params = { wq = "ten" }

[[method]]
name = "oc.ddp"
settings = { max_iterations = 2.5 }
"#;
    let e = errors(text);
    assert_eq!(e.len(), 4, "{e:#?}");
    assert_error(
        find(&e, "env[0].horizon"),
        text,
        "twenty",
        "env[0].horizon",
        &["positive whole number", "the string \"twenty\""],
    );
    assert_error(
        find(&e, "env[0].dt"),
        text,
        "fast",
        "env[0].dt",
        &["positive number of seconds", "the string \"fast\""],
    );
    assert_error(
        find(&e, "env[0].params.wq"),
        text,
        "ten",
        "env[0].params.wq",
        &["expected a number", "the string \"ten\""],
    );
    assert_error(
        find(&e, "method[0].settings.max_iterations"),
        text,
        "2.5",
        "method[0].settings.max_iterations",
        &["expected integer", "the float 2.5"],
    );

    // A header field of the wrong type.
    let text = "name = \"types\"\nseeds = \"0\"\n\n[[env]]\nname = \"pendulum\"\n\n[[method]]\nname = \"oc.ddp\"\n";
    let e = only_error(text);
    assert_eq!(e.line, line_of(text, "seeds"), "{e:?}");
    assert!(
        e.reason.contains("invalid type") && e.reason.contains("\"0\""),
        "{e:?}"
    );
}

#[test]
fn manifest_unknown_plugins_list_the_known_ones() {
    let env =
        "name = \"plugins\"\n\n[[env]]\nname = \"pendulm\"\n\n[[method]]\nname = \"oc.ddp\"\n";
    let e = only_error(env);
    assert_error(
        &e,
        env,
        "pendulm",
        "env[0].name",
        &[
            "unknown environment `pendulm`",
            "did you mean `pendulum`?",
            "known: ",
            "cartpole",
            "oclab plugins",
        ],
    );
    let method =
        "name = \"plugins\"\n\n[[env]]\nname = \"pendulum\"\n\n[[method]]\nname = \"oc.dd\"\n";
    let e = only_error(method);
    assert_error(
        &e,
        method,
        "oc.dd",
        "method[0].name",
        &[
            "unknown method `oc.dd`",
            "did you mean `oc.ddp`?",
            "known: ",
            "oc.ilqr",
        ],
    );

    // Nothing close: no made-up suggestion, but the list.
    let text = "name = \"p\"\n[[env]]\nname = \"submarine\"\n[[method]]\nname = \"oc.ddp\"\n";
    let e = only_error(text);
    assert!(!e.reason.contains("did you mean"), "{e:?}");
    assert!(e.reason.contains("known: ") && e.reason.contains("pendulum"));
}

/// Every error at once: a misspelt environment must not hide the errors of the methods.
#[test]
fn manifest_an_unknown_env_does_not_hide_method_errors() {
    let text = r#"name = "plugins"

[[env]]
name = "pendulm"

[[method]]
name = "oc.dd"

[[method]]
name = "oc.ilqr"
settings = { max_iterations = "many" }
"#;
    let e = errors(text);
    let fields: Vec<&str> = e.iter().map(|e| e.field.as_str()).collect();
    assert_eq!(
        fields,
        vec![
            "env[0].name",
            "method[0].name",
            "method[1].settings.max_iterations"
        ],
        "{e:#?}"
    );
    assert_error(
        &e[1],
        text,
        "oc.dd\"",
        "method[0].name",
        &["did you mean `oc.ddp`?"],
    );
}

#[test]
fn manifest_parameters_the_environment_does_not_have() {
    let text = r#"name = "params"

[[env]]
name = "pendulum"
params = { wqq = 3.0 }
learn = ["gravity"]

[[method]]
name = "oc.ddp"
"#;
    let e = errors(text);
    assert_eq!(e.len(), 2, "{e:#?}");
    assert_error(
        find(&e, "env[0].params.wqq"),
        text,
        "wqq",
        "env[0].params.wqq",
        &[
            "`pendulum` has no parameter `wqq`",
            "did you mean `wq`?",
            "parameters: l, m, damping, wq, wdq, wu, g",
        ],
    );
    assert_error(
        find(&e, "env[0].learn"),
        text,
        "gravity",
        "env[0].learn",
        &["`pendulum` has no parameter `gravity`", "parameters: "],
    );
}

#[test]
fn manifest_learn_patterns_select_parameters_by_prefix() {
    // `w*` selects the pendulum's weights in θ order; a pattern matching nothing and a name
    // selected twice are errors naming the entry.
    let m = parse_ok(
        r#"name = "patterns"
[[env]]
name = "pendulum"
learn = ["l", "w*"]
[env.data]
source = "optimal"
[[method]]
name = "pdp.ioc"
"#,
    );
    assert_eq!(m.runs[0].env.learn, ["l", "wq", "wdq", "wu"]);
    let text = r#"name = "patterns"
[[env]]
name = "pendulum"
learn = ["nn_*", "wq", "w*"]
[[method]]
name = "oc.ddp"
"#;
    let e = errors(text);
    assert_eq!(e.len(), 2, "{e:#?}");
    assert_error(
        &e[0],
        text,
        "nn_*",
        "env[0].learn",
        &[
            "no parameter of `pendulum` starts with `nn_`",
            "parameters: l, m",
        ],
    );
    assert_error(
        &e[1],
        text,
        "nn_*",
        "env[0].learn",
        &["`wq` is listed twice"],
    );
}

#[test]
fn manifest_vectors_of_the_wrong_dimension() {
    let text = r#"name = "dims"

[[env]]
name = "pendulum"
x0 = [[0.0, 0.0], [1.0, 0.0, 0.0]]
bounds = { lower = [-1.0, -1.0], upper = [1.0] }

[[method]]
name = "oc.ddp"
"#;
    let e = errors(text);
    assert_eq!(e.len(), 2, "{e:#?}");
    assert_error(
        find(&e, "env[0].x0"),
        text,
        "x0 =",
        "env[0].x0",
        &["state 1 has 3 entries", "the state [q, dq] has 2"],
    );
    assert_error(
        find(&e, "env[0].bounds"),
        text,
        "bounds",
        "env[0].bounds",
        &["need 1 entries each", "controls: u", "got 2 and 1"],
    );
}

#[test]
fn manifest_negative_horizon_and_empty_seeds() {
    let text = "name = \"h\"\n\n[[env]]\nname = \"pendulum\"\nhorizon = -5\n\n[[method]]\nname = \"oc.ddp\"\n";
    let e = only_error(text);
    assert_error(
        &e,
        text,
        "horizon",
        "env[0].horizon",
        &["positive whole number of steps", "the integer -5"],
    );

    let text = "name = \"s\"\nseeds = []\n\n[[env]]\nname = \"pendulum\"\n\n[[method]]\nname = \"oc.ddp\"\n";
    let e = only_error(text);
    assert_error(&e, text, "seeds", "seeds", &["at least one seed"]);
}

#[test]
fn manifest_reports_every_error_sorted_by_line() {
    // Discovery order is not file order: unknown keys come first, a method after its env.
    let text = r#"name = "multi"
seeds = []
iterate_every = 0

[[method]]
name = "oc.dd"

[[env]]
name = "pendulum"
horizon = -1
x0 = [1.0]
params = { wqq = 1.0 }
dt = 0.0
bogus = 1
"#;
    let e = errors(text);
    let got: Vec<(usize, &str)> = e.iter().map(|e| (e.line, e.field.as_str())).collect();
    assert_eq!(
        got,
        vec![
            (2, "seeds"),
            (3, "iterate_every"),
            (6, "method[0].name"),
            (10, "env[0].horizon"),
            (11, "env[0].x0"),
            (12, "env[0].params.wqq"),
            (13, "env[0].dt"),
            (14, "env[0]"),
        ],
        "{e:#?}"
    );
    assert!(e
        .windows(2)
        .all(|w| (w[0].line, w[0].column) <= (w[1].line, w[1].column)));
    let all = manifest::parse(Path::new(FILE), text, &registry())
        .err()
        .unwrap()
        .to_string();
    assert!(all.ends_with("8 errors in the manifest"), "{all}");
    assert_eq!(all.matches("error: ").count(), 8, "{all}");
}

const EXPANSION: &str = r#"name = "grid"
seeds = [0, 1]

[[env]]
name = "pendulum"
x0 = [1.0, 0.0]

[[method]]
name = "oc.ddp"

[[method]]
name = "oc.ilqr"

[[sweep]]
target = "pendulum"
setting = "params.wq"
values = [5.0, 20.0]
"#;

#[test]
fn manifest_expands_env_method_seed_sweep_in_a_fixed_order() {
    let m = parse_ok(EXPANSION);
    let got: Vec<(String, u64, f64, Vec<String>)> = m
        .runs
        .iter()
        .map(|r| {
            (
                r.method.label.clone(),
                r.seed,
                r.env.params["wq"],
                r.sweep.clone(),
            )
        })
        .collect();
    let mut want = Vec::new();
    // Order: env, method, sweep point, seed.
    for method in ["oc.ddp", "oc.ilqr"] {
        for wq in [5.0, 20.0] {
            for seed in [0, 1] {
                want.push((
                    method.to_string(),
                    seed,
                    wq,
                    vec![format!("pendulum.params.wq = {wq:?}")],
                ));
            }
        }
    }
    assert_eq!(got, want);
    // Everything else keeps its resolved default.
    for r in &m.runs {
        assert_eq!(r.env.params["g"], 10.0);
        assert_eq!(r.env.x0, vec![vec![1.0, 0.0]]);
        assert_eq!(r.env.horizon, 20);
        assert_eq!(r.experiment, "grid");
    }
    let keys: Vec<String> = m.runs.iter().map(|r| r.key(CODE_VERSION)).collect();
    let distinct: BTreeSet<&String> = keys.iter().collect();
    assert_eq!(distinct.len(), keys.len(), "run keys must be distinct");
    // Same text, same runs in the same order.
    let again: Vec<String> = parse_ok(EXPANSION)
        .runs
        .iter()
        .map(|r| r.key(CODE_VERSION))
        .collect();
    assert_eq!(keys, again);
}

#[test]
fn manifest_sweeps_a_method_setting_and_a_parameter() {
    let text = r#"name = "sweeps"

[[env]]
name = "pendulum"

[[method]]
name = "oc.ddp"
settings = { tolerance = 1e-8 }

[[sweep]]
target = "oc.ddp"
setting = "max_iterations"
values = [50, 100, 200]

[[sweep]]
target = "pendulum"
setting = "params.g"
values = [9.81, 10.0]
"#;
    let m = parse_ok(text);
    let got: Vec<(SettingValue, f64)> = m
        .runs
        .iter()
        .map(|r| {
            assert_eq!(
                r.method.settings.0["tolerance"],
                SettingValue::Float(1e-8),
                "a swept run keeps its other settings"
            );
            (
                r.method.settings.0["max_iterations"].clone(),
                r.env.params["g"],
            )
        })
        .collect();
    let want: Vec<(SettingValue, f64)> = [50, 100, 200]
        .into_iter()
        .flat_map(|it| [9.81, 10.0].map(|g| (SettingValue::Int(it), g)))
        .collect();
    assert_eq!(got, want);
    assert_eq!(
        m.runs[0].sweep,
        vec![
            "oc.ddp.max_iterations = 50".to_string(),
            "pendulum.params.g = 9.81".to_string()
        ]
    );

    // A swept value of the wrong type is reported at the sweep, under the setting's name.
    let bad = text.replace("[50, 100, 200]", "[50, \"many\"]");
    let e = only_error(&bad);
    assert_error(
        &e,
        &bad,
        "\"many\"",
        "method[0].settings.max_iterations",
        &["expected integer", "the string \"many\""],
    );
    // A sweep of a parameter the environment lacks.
    let bad = text.replace("params.g", "params.gee");
    let e = only_error(&bad);
    assert_eq!(e.field, "env[0].params.gee", "{e:?}");
    assert!(e.reason.contains("did you mean `g`?"), "{e:?}");
}

/// A sweep over one method's setting must not run the other methods once per sweep value:
/// those runs have identical resolved settings (only their `sweep` label, naming a setting
/// they do not have, differs), so they would be computed twice under two keys.
#[test]
fn manifest_sweep_of_one_method_does_not_duplicate_the_others() {
    let text = r#"name = "dup"

[[env]]
name = "pendulum"

[[method]]
name = "oc.ddp"

[[method]]
name = "oc.ilqr"

[[sweep]]
target = "oc.ddp"
setting = "max_iterations"
values = [50, 100]
"#;
    let m = parse_ok(text);
    let keys: Vec<String> = m.runs.iter().map(|r| r.key(CODE_VERSION)).collect();
    let distinct: BTreeSet<&String> = keys.iter().collect();
    let labels: Vec<(&str, &[String])> = m
        .runs
        .iter()
        .map(|r| (r.method.label.as_str(), r.sweep.as_slice()))
        .collect();
    assert_eq!(
        distinct.len(),
        keys.len(),
        "duplicate run keys in {labels:?}"
    );
    let ddp = m.runs.iter().filter(|r| r.method.label == "oc.ddp").count();
    let ilqr = m
        .runs
        .iter()
        .filter(|r| r.method.label == "oc.ilqr")
        .count();
    assert_eq!((ddp, ilqr), (2, 1), "{labels:?}");
}

/// A random sweep over the pendulum's weights, the horizon (integers) and DDP's line search.
fn random_sweep(count: usize, seed: u64) -> String {
    format!(
        r#"name = "random"
seeds = [0, 1]

[[env]]
name = "pendulum"
x0 = [1.0, 0.0]
horizon = 20

[[method]]
name = "oc.ddp"

[[method]]
name = "oc.ilqr"

[[sweep]]
kind = "random"
count = {count}
seed = {seed}
settings = [
    {{ target = "pendulum", setting = "params.wq", log_uniform = [0.1, 10.0] }},
    {{ target = "pendulum", setting = "horizon", uniform = [10, 30] }},
    {{ target = "oc.ddp", setting = "max_iterations", choice = [50, 100, 200] }},
]
"#
    )
}

#[test]
fn manifest_random_sweeps_draw_stable_points_from_their_distributions() {
    let m = parse_ok(&random_sweep(40, 7));
    // Both methods over 40 points × 2 seeds (iLQR takes the env's draws only).
    assert_eq!(m.runs.len(), 2 * 40 * 2);
    let (mut wq, mut horizons, mut iterations) = (Vec::new(), BTreeSet::new(), BTreeSet::new());
    for r in m.runs.iter().filter(|r| r.method.label == "oc.ddp") {
        let w = r.env.params["wq"];
        assert!((0.1..=10.0).contains(&w), "{w}");
        wq.push(w);
        assert!((10..=30).contains(&r.env.horizon), "{}", r.env.horizon);
        horizons.insert(r.env.horizon);
        match &r.method.settings.0["max_iterations"] {
            SettingValue::Int(i) => assert!([50, 100, 200].contains(i), "{i}"),
            other => panic!("max_iterations = {other:?}"),
        }
        iterations.insert(format!("{:?}", r.method.settings.0["max_iterations"]));
        assert_eq!(r.sweep.len(), 3, "{:?}", r.sweep);
    }
    // Log-uniform: about half the draws below 1 (the geometric middle), never all on one side.
    let below = wq.iter().filter(|w| **w < 1.0).count();
    assert!(
        (20..=60).contains(&below),
        "{below} of {} below 1",
        wq.len()
    );
    assert!(
        horizons.len() > 5 && iterations.len() == 3,
        "{horizons:?} {iterations:?}"
    );
    let ilqr: Vec<&Vec<String>> = m
        .runs
        .iter()
        .filter(|r| r.method.label == "oc.ilqr")
        .map(|r| &r.sweep)
        .collect();
    assert!(
        ilqr.iter().all(|s| s.len() == 2),
        "iLQR has no max_iterations draw"
    );

    let keys =
        |m: &Manifest| -> Vec<String> { m.runs.iter().map(|r| r.key(CODE_VERSION)).collect() };
    let all = keys(&m);
    assert_eq!(
        all.iter().collect::<BTreeSet<_>>().len(),
        all.len(),
        "distinct runs"
    );
    assert_eq!(
        keys(&parse_ok(&random_sweep(40, 7))),
        all,
        "the same seed, the same runs"
    );
    let other = keys(&parse_ok(&random_sweep(40, 8)));
    assert!(
        other.iter().all(|k| !all.contains(k)),
        "another seed, other points"
    );
    // Extending a sweep keeps its earlier points: their runs keep their keys.
    let fewer = keys(&parse_ok(&random_sweep(25, 7)));
    assert!(fewer.iter().all(|k| all.contains(k)));
}

#[test]
fn extending_a_random_sweep_runs_only_the_new_points() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let run = |count: usize| {
        let path = write_manifest(dir.path(), "random.toml", &random_sweep(count, 3));
        let m = manifest::load(&path, &registry()).unwrap();
        run_manifest(&m, &opts(&results), &AtomicBool::new(false)).unwrap()
    };
    let first = run(2);
    assert_eq!((first.finished, first.skipped), (8, 0));
    let second = run(3);
    assert_eq!((second.finished, second.skipped), (4, 8));
}

#[test]
fn manifest_random_sweep_mistakes_are_located() {
    let text = random_sweep(4, 1);
    let cases: [(&str, &str, &str, &str, &[&str]); 6] = [
        (
            "log_uniform = [0.1, 10.0]",
            "log_uniform = [0.0, 10.0]",
            "log_uniform = [0.0",
            "sweep[0].settings[0].log_uniform",
            &["0 < lo"],
        ),
        (
            "uniform = [10, 30]",
            "uniform = [30, 10]",
            "uniform = [30",
            "sweep[0].settings[1].uniform",
            &["lo ≤ hi"],
        ),
        (
            "uniform = [10, 30]",
            "uniform = [10, 30], choice = [1]",
            "uniform = [10",
            "sweep[0].settings[1]",
            &["exactly one distribution"],
        ),
        (
            "kind = \"random\"",
            "kind = \"randm\"",
            "kind = ",
            "sweep[0].kind",
            &["did you mean `random`?"],
        ),
        (
            "count = 4",
            "count = 0",
            "count = 0",
            "sweep[0].count",
            &["between 1 and"],
        ),
        (
            "setting = \"horizon\"",
            "setting = \"params.wq\"",
            "horizon\", uniform",
            "sweep[0].settings[1].setting",
            &["swept twice"],
        ),
    ];
    for (from, to, at, field, says) in cases {
        let bad = text.replace(from, to);
        let e = only_error(&bad);
        let needle = match at {
            "horizon\", uniform" => "setting = \"params.wq\", uniform",
            _ => at,
        };
        assert_error(&e, &bad, needle, field, says);
    }
    // A random sweep without its seed; a grid sweep with a random sweep's field.
    let e = only_error(&text.replace("seed = 1\n", ""));
    assert_eq!(e.field, "sweep[0].seed", "{e:?}");
    let grid = text.replace("kind = \"random\"\n", "");
    let e = errors(&grid);
    assert!(
        e.iter()
            .any(|e| e.field == "sweep[0].count" && e.reason.contains("only a random sweep")),
        "{e:#?}"
    );
}

const KEYED: &str = r#"name = "keys"
description = "run keys"
seeds = [0]
iterate_every = 10

[[env]]
name = "pendulum"
x0 = [1.0, 0.0]
horizon = 20
dt = 0.1
integrator = "euler"
params = { wq = 10.0 }
learn = []

[[method]]
name = "oc.ddp"
settings = { tolerance = 1e-9 }
"#;

fn parse_overridden(text: &str, overrides: &[&str]) -> Result<Manifest, Vec<ManifestError>> {
    let overrides: Vec<manifest::Override> = overrides.iter().map(|o| o.parse().unwrap()).collect();
    manifest::parse_with(Path::new(FILE), text, &registry(), &overrides).map_err(|e| e.0)
}

#[test]
fn manifest_overrides_from_the_command_line_are_applied_validated_and_recorded() {
    let text = r#"name = "overrides"

[[env]]
name = "pendulum"
learn = ["wq"]

[env.data]
source = "optimal"

[[method]]
name = "pdp.ioc"

[[method]]
name = "pdp.ioc"
label = "pdp.ioc.adam"
settings = { optimizer = "adam" }

[[sweep]]
target = "pdp.ioc"
setting = "iterations"
values = [10, 20]
"#;
    let plain = parse_ok(text);
    let m = parse_overridden(
        text,
        &[
            "pendulum.params.wq=5",
            "pendulum.x0=[1.0, 0.0]",
            "pdp.ioc.adam.lr=1e-3",
            "pdp.ioc.adam.optimizer=nesterov",
        ],
    )
    .unwrap_or_else(|e| panic!("{e:#?}"));
    assert_eq!(m.runs.len(), plain.runs.len());
    for (run, before) in m.runs.iter().zip(&plain.runs) {
        assert_eq!(run.env.params["wq"], 5.0);
        assert_eq!(run.env.x0, vec![vec![1.0, 0.0]]);
        assert_ne!(run.key(CODE_VERSION), before.key(CODE_VERSION));
        let adam = run.method.label == "pdp.ioc.adam";
        // The longest label wins: `pdp.ioc.adam.lr` is not `pdp.ioc`'s setting `adam.lr`.
        let lr = if adam { 1e-3 } else { 1e-4 };
        assert_eq!(
            run.method.settings.0["lr"],
            SettingValue::Float(lr),
            "{}",
            run.method.label
        );
        let optimizer = if adam { "nesterov" } else { "gd" };
        assert_eq!(
            run.method.settings.0["optimizer"],
            SettingValue::Text(optimizer.into())
        );
        assert!(
            run.overrides
                .contains(&"pendulum.params.wq = 5".to_string()),
            "{:?}",
            run.overrides
        );
        assert_eq!(
            run.overrides.len(),
            if adam { 4 } else { 2 },
            "{:?}",
            run.overrides
        );
        assert!(run.settings_json().contains("\"overrides\":"));
        assert_eq!(run.sweep, before.sweep, "overrides are not sweep points");
    }
    // Without overrides the settings do not mention them (so earlier run keys stay valid).
    assert!(!plain.runs[0].settings_json().contains("\"overrides\":"));

    // Errors name the override and no line of the file.
    let refused = |overrides: &[&str]| match parse_overridden(text, overrides) {
        Ok(_) => panic!("{overrides:?} should be refused"),
        Err(e) => e,
    };
    let e = refused(&["pendulm.params.wq=5"]);
    assert_eq!(e.len(), 1, "{e:#?}");
    assert_eq!(
        (e[0].field.as_str(), e[0].line),
        ("--set pendulm.params.wq", 0)
    );
    assert!(
        e[0].reason
            .contains("labels: pendulum, pdp.ioc, pdp.ioc.adam"),
        "{e:?}"
    );
    let e = refused(&["pendulum.param.wq=5"]);
    assert_eq!(e[0].field, "--set pendulum.param.wq", "{e:?}");
    let e = refused(&["pdp.ioc.lr=fast"]);
    assert_eq!(
        (e[0].field.as_str(), e[0].line),
        ("method[0].settings.lr", 0),
        "{e:?}"
    );
    assert!(
        e[0].reason.ends_with("(set by --set on the command line)"),
        "{e:?}"
    );
    let e = refused(&["pdp.ioc.iterations=5"]);
    assert!(e[0].reason.contains("swept by the manifest"), "{e:?}");
    let e = refused(&["pendulum.params.wqq=5"]);
    assert!(e[0].reason.contains("did you mean `wq`?"), "{e:?}");
    for bad in ["pdp.ioc.lr", "=1", "pdp.ioc.lr="] {
        assert!(bad.parse::<manifest::Override>().is_err(), "{bad}");
    }
}

fn single_key(text: &str) -> String {
    let m = parse_ok(text);
    assert_eq!(m.runs.len(), 1);
    m.runs[0].key(CODE_VERSION)
}

#[test]
fn manifest_run_keys_are_stable_and_change_with_every_setting() {
    let base = single_key(KEYED);
    assert_eq!(base.len(), 64);
    assert!(base.chars().all(|c| c.is_ascii_hexdigit()));
    assert_eq!(single_key(KEYED), base, "two parses, one key");

    // The same resolved run: comments, layout, description, explicit defaults.
    let same = [
        KEYED.replace("seeds = [0]", "# a comment\nseeds   =   [ 0 ]"),
        KEYED.replace("run keys", "another description"),
        KEYED.replace("params = { wq = 10.0 }\n", ""),
        KEYED.replace(
            "tolerance = 1e-9",
            "tolerance = 1e-9, max_iterations = 1000",
        ),
        KEYED.replace("integrator = \"euler\"\n", ""),
    ];
    for text in &same {
        assert_eq!(
            single_key(text),
            base,
            "same resolved run, same key:\n{text}"
        );
    }

    let changes = [
        ("horizon = 20", "horizon = 21"),
        ("dt = 0.1", "dt = 0.05"),
        ("x0 = [1.0, 0.0]", "x0 = [1.0, 0.5]"),
        ("wq = 10.0", "wq = 10.5"),
        ("seeds = [0]", "seeds = [1]"),
        ("tolerance = 1e-9", "tolerance = 1e-8"),
        ("tolerance = 1e-9", "tolerance = 1e-9, max_iterations = 499"),
        ("integrator = \"euler\"", "integrator = \"rk4\""),
        ("name = \"keys\"", "name = \"keys2\""),
        ("iterate_every = 10", "iterate_every = 5"),
        ("name = \"oc.ddp\"", "name = \"oc.ilqr\""),
        ("learn = []", "learn = [\"wq\"]"),
        (
            "learn = []",
            "learn = []\nbounds = { lower = [-5.0], upper = [5.0] }",
        ),
        (
            "name = \"pendulum\"",
            "name = \"pendulum\"\nlabel = \"pend\"",
        ),
    ];
    let mut seen = BTreeSet::from([base.clone()]);
    for (from, to) in changes {
        let text = KEYED.replacen(from, to, 1);
        assert_ne!(text, KEYED, "`{from}` not in the manifest");
        let key = single_key(&text);
        assert!(seen.insert(key), "changing `{from}` to `{to}` kept a key");
    }
}

#[test]
fn manifest_quickstart_example_is_valid() {
    let m = manifest::load(&quickstart_path(), &registry()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.name, "quickstart");
    let got: Vec<(&str, &str, u64)> = m
        .runs
        .iter()
        .map(|r| (r.env.label.as_str(), r.method.label.as_str(), r.seed))
        .collect();
    assert_eq!(
        got,
        vec![("pendulum", "oc.ddp", 0), ("pendulum", "oc.ilqr", 0)]
    );
    assert_eq!(m.runs[0].env.x0, vec![vec![0.0, 0.0], vec![1.0, 0.0]]);
    assert_eq!(m.leaderboard.metric, "cost");
}

// ---------------------------------------------------------------------------------------------
// 2. CLI exit codes on bad input.

const BAD: &str =
    "name = \"bad\"\n\n[[env]]\nname = \"pendulm\"\n\n[[method]]\nname = \"oc.ddp\"\n";

/// One pendulum swing-up, DDP and iLQR.
const SMALL: &str = r#"name = "small"
seeds = [0]

[leaderboard]
metric = "cost"

[[env]]
name = "pendulum"
x0 = [1.0, 0.0]
horizon = 20

[[method]]
name = "oc.ddp"

[[method]]
name = "oc.ilqr"
"#;

#[test]
fn cli_validate_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write_manifest(dir.path(), "bad.toml", BAD);
    let good = quickstart_path();
    assert_eq!(cli(&["validate", s(&good)]), 0);
    assert_eq!(cli(&["validate", s(&bad)]), 2);
    assert_eq!(cli(&["validate", s(&good), s(&bad)]), 2);
    assert_eq!(cli(&["validate", s(&dir.path().join("missing.toml"))]), 2);
    assert_eq!(cli(&["validate"]), 2, "no file given");

    let e = manifest::load(&dir.path().join("missing.toml"), &registry()).err();
    let e = e.expect("a missing file is an error").0;
    assert_eq!(e.len(), 1);
    assert!(e[0].reason.contains("cannot read the manifest"), "{e:?}");
    assert!(e[0].to_string().contains("missing.toml"), "{e:?}");
}

#[test]
fn cli_run_of_a_bad_manifest_creates_no_store() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write_manifest(dir.path(), "bad.toml", BAD);
    let results = dir.path().join("results");
    std::fs::create_dir(&results).unwrap();
    assert_eq!(
        cli(&["run", s(&bad), "--results", s(&results), "--quiet"]),
        2
    );
    assert_eq!(listing(&results), Vec::<String>::new(), "nothing written");
    let absent = dir.path().join("absent");
    assert_eq!(
        cli(&["run", s(&bad), "--results", s(&absent), "--quiet"]),
        2
    );
    assert!(!absent.exists(), "the results folder was not created");
    assert_eq!(
        cli(&[
            "run",
            s(&dir.path().join("missing.toml")),
            "--results",
            s(&results)
        ]),
        2
    );
    assert_eq!(listing(&results), Vec::<String>::new());
}

#[test]
fn cli_run_with_an_impossible_results_path() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_manifest(dir.path(), "small.toml", SMALL);
    let blocker = dir.path().join("blocker");
    std::fs::write(&blocker, b"a regular file").unwrap();
    let results = blocker.join("results");
    assert_eq!(
        cli(&["run", s(&good), "--results", s(&results), "--quiet"]),
        2
    );
    assert_eq!(std::fs::read(&blocker).unwrap(), b"a regular file");

    let e = open_results(&results).unwrap_err().to_string();
    assert!(e.contains(s(&results)), "{e}");
    assert!(e.contains("cannot create it"), "{e}");
    assert!(e.contains("--results"), "{e}");
}

#[test]
fn cli_run_refuses_a_store_that_is_not_sqlite_and_leaves_it_alone() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_manifest(dir.path(), "small.toml", SMALL);
    let results = dir.path().join("results");
    std::fs::create_dir(&results).unwrap();
    let db = results.join("oclab.db");
    let text: Vec<u8> = "these are my notes, not a database\n"
        .repeat(200)
        .into_bytes();
    std::fs::write(&db, &text).unwrap();

    assert_eq!(
        cli(&["run", s(&good), "--results", s(&results), "--quiet"]),
        2
    );
    assert_eq!(cli(&["runs", "--results", s(&results)]), 2);
    assert_eq!(std::fs::read(&db).unwrap(), text, "the file is untouched");
    assert_eq!(listing(&results), vec!["oclab.db".to_string()]);

    let e = Store::open(&db).unwrap_err();
    assert!(matches!(e, StoreError::NotADatabase { .. }), "{e:?}");
    let e = e.to_string();
    assert!(
        e.contains(s(&db)) && e.contains("not an oclab store"),
        "{e}"
    );
    assert!(e.contains("left untouched"), "{e}");
    assert_eq!(std::fs::read(&db).unwrap(), text);
}

#[test]
fn cli_run_refuses_a_store_with_a_newer_schema_and_leaves_it_alone() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_manifest(dir.path(), "small.toml", SMALL);
    let results = dir.path().join("results");
    std::fs::create_dir(&results).unwrap();
    let db = results.join("oclab.db");
    drop(Store::open(&db).unwrap());
    {
        let conn = rusqlite::Connection::open(&db).unwrap();
        conn.pragma_update(None, "user_version", 99).unwrap();
    }
    let before = std::fs::read(&db).unwrap();

    assert_eq!(
        cli(&["run", s(&good), "--results", s(&results), "--quiet"]),
        2
    );
    assert_eq!(cli(&["runs", "--results", s(&results)]), 2);
    assert_eq!(std::fs::read(&db).unwrap(), before, "the file is untouched");

    match Store::open(&db) {
        Err(e @ StoreError::NewerSchema { found: 99, .. }) => {
            let e = e.to_string();
            assert!(e.contains(s(&db)) && e.contains("schema v99"), "{e}");
            assert!(e.contains("newer oclab"), "{e}");
        }
        other => panic!("expected NewerSchema, got {other:?}"),
    }
    let version: i64 = rusqlite::Connection::open(&db)
        .unwrap()
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap();
    assert_eq!(version, 99);
}

#[test]
fn cli_plugins_exit_codes() {
    assert_eq!(cli(&["plugins"]), 0);
    assert_eq!(cli(&["plugins", "pendulum"]), 0);
    assert_eq!(cli(&["plugins", "oc.ddp"]), 0);
    assert_eq!(cli(&["plugins", "nope"]), 2);
    assert_eq!(cli(&["no-such-command"]), 2);
    assert_eq!(cli(&["--help"]), 0);
}

#[test]
fn cli_solve_exit_codes() {
    assert_eq!(cli(&["solve", "pendulum", "--json"]), 0);
    assert_eq!(
        cli(&["solve", "pendulum", "--param", "wq=5", "--x0", "1,0"]),
        0
    );
    assert_eq!(cli(&["solve", "pendulum", "--x0", "1,2,3"]), 2);
    assert_eq!(cli(&["solve", "pendulum", "--horizon", "0"]), 2);
    assert_eq!(cli(&["solve", "pendulum", "--horizon", "-3"]), 2);
    assert_eq!(cli(&["solve", "pendulum", "--param", "nope=1"]), 2);
    assert_eq!(cli(&["solve", "pendulum", "--param", "wq"]), 2);
    assert_eq!(cli(&["solve", "pendulum", "--integrator", "rk5"]), 2);
    assert_eq!(cli(&["solve", "nope"]), 2);
}

#[test]
fn cli_inspecting_a_missing_store_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let none = dir.path().join("none");
    let none = s(&none);
    assert_eq!(cli(&["runs", "--results", none]), 2);
    assert_eq!(cli(&["show", "abcdef", "--results", none]), 2);
    assert_eq!(cli(&["export", "quickstart", "--results", none]), 2);
    assert!(!Path::new(none).exists(), "inspecting creates nothing");
}

#[test]
fn cli_run_with_a_failing_run_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let text = SMALL.replace(
        "name = \"oc.ilqr\"",
        "name = \"oc.ilqr\"\nsettings = { max_iterations = 1 }",
    );
    let manifest = write_manifest(dir.path(), "failing.toml", &text);
    let results = dir.path().join("results");
    assert_eq!(
        cli(&["run", s(&manifest), "--results", s(&results), "--quiet"]),
        1
    );
    let store = Store::open(&results.join("oclab.db")).unwrap();
    let runs = store.list_runs(&RunFilter::default()).unwrap();
    let status: Vec<(&str, RunStatus)> =
        runs.iter().map(|r| (r.method.as_str(), r.status)).collect();
    assert_eq!(
        status,
        vec![
            ("oc.ddp", RunStatus::Finished),
            ("oc.ilqr", RunStatus::Failed)
        ]
    );
    let error = runs[1].error.as_deref().unwrap();
    assert!(
        error.contains("not converged after 1 iterations"),
        "{error}"
    );
    // Rerunning skips the finished run and retries the failed one: still 1.
    assert_eq!(
        cli(&["run", s(&manifest), "--results", s(&results), "--quiet"]),
        1
    );
}

// ---------------------------------------------------------------------------------------------
// 3. The runner: runs, resume, force, and what each run leaves.

#[test]
fn runner_quickstart_runs_resumes_and_forces() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let registry = registry();
    let m = manifest::load(&quickstart_path(), &registry).unwrap();
    let cancel = AtomicBool::new(false);

    let report = run_manifest(&m, &opts(&results), &cancel).unwrap();
    assert_eq!(
        (report.finished, report.skipped, report.failed.len()),
        (2, 0, 0),
        "{report:?}"
    );
    assert_eq!(
        (report.interrupted, report.not_started, report.stale),
        (0, 0, 0)
    );

    let store = Store::open(&results.join("oclab.db")).unwrap();
    let exp = store.experiment("quickstart").unwrap().expect("recorded");
    assert_eq!(
        exp.manifest_text,
        std::fs::read_to_string(quickstart_path()).unwrap()
    );
    let mut shas = Vec::new();
    for spec in &m.runs {
        let key = spec.key(CODE_VERSION);
        let run = store.find_run(&key).unwrap();
        assert_eq!(run.status, RunStatus::Finished, "{run:?}");
        assert_eq!((run.env.as_str(), run.seed), ("pendulum", 0));
        assert_eq!(run.error, None);
        assert_eq!(run.code_version, CODE_VERSION);

        let names = store.metric_names(&key).unwrap();
        for name in [
            "cost",
            "pmp_residual",
            "iterations",
            "solve0/cost",
            "solve1/residual",
        ] {
            assert!(names.iter().any(|n| n == name), "no `{name}` in {names:?}");
        }
        let finals = store.final_metrics(&key).unwrap();
        let value = |n: &str| finals.iter().find(|(m, _, _)| m == n).unwrap().1;
        assert!(value("cost").is_finite() && value("cost") > 0.0);
        let residual = value("pmp_residual");
        assert!(residual <= 1e-9, "PMP residual {residual:e}");
        let params = store.params(&key).unwrap();
        assert!(
            params.contains(&(ParamKind::True, "g".into(), 10.0)),
            "{params:?}"
        );

        let artifacts = store.artifacts(&key).unwrap();
        assert_eq!(artifacts.len(), 1, "{artifacts:?}");
        let a = &artifacts[0];
        assert_eq!(a.kind, "trajectories");
        assert_eq!(
            a.rel_path,
            format!("runs/{}/trajectories.mcap", run_id(&key))
        );
        let (sha, bytes) = sha256_file(&results.join(&a.rel_path)).unwrap();
        assert_eq!((&a.sha256, a.bytes), (&sha, bytes));
        shas.push(sha);

        let file = read_trajectories(&mcap_path(&results, &key)).unwrap();
        assert!(file.complete);
        assert_eq!(file.meta.run_key, key);
        assert_eq!(file.meta.method, spec.method.plugin);
        assert_eq!(file.meta.states, vec!["q", "dq"]);
        assert_eq!(file.meta.controls, vec!["u"]);
        let finals: Vec<_> = file.on(Channel::Final).collect();
        assert_eq!(finals.len(), 2, "one final trajectory per initial state");
        for (i, (rec, x0)) in finals.iter().zip([[0.0, 0.0], [1.0, 0.0]]).enumerate() {
            assert_eq!(rec.index, i as u64);
            assert_eq!(rec.x.len(), 21);
            assert_eq!(rec.u.len(), 20);
            assert!(rec.x.iter().all(|x| x.len() == 2));
            assert!(rec.u.iter().all(|u| u.len() == 1));
            assert_eq!(rec.x[0], x0);
            assert!(rec.costate.is_some() && rec.cost.is_some());
        }
        assert!(file.on(Channel::Iterate).count() >= 1);
    }

    // Resume: everything finished is skipped, and nothing is rewritten.
    let report = run_manifest(&m, &opts(&results), &cancel).unwrap();
    assert_eq!((report.finished, report.skipped), (0, 2), "{report:?}");
    for (spec, sha) in m.runs.iter().zip(&shas) {
        let key = spec.key(CODE_VERSION);
        assert_eq!(&sha256_file(&mcap_path(&results, &key)).unwrap().0, sha);
    }

    // Force: everything reruns, and the store describes the new files.
    let forced = RunOptions {
        force: true,
        ..opts(&results)
    };
    let report = run_manifest(&m, &forced, &cancel).unwrap();
    assert_eq!((report.finished, report.skipped), (2, 0), "{report:?}");
    for spec in &m.runs {
        let key = spec.key(CODE_VERSION);
        assert_eq!(store.run_status(&key).unwrap(), Some(RunStatus::Finished));
        let artifacts = store.artifacts(&key).unwrap();
        assert_eq!(artifacts.len(), 1);
        let (sha, _) = sha256_file(&mcap_path(&results, &key)).unwrap();
        assert_eq!(artifacts[0].sha256, sha);
        // One set of metrics, not two: the rerun replaced the first.
        assert_eq!(store.metrics(&key, Some("cost")).unwrap().len(), 1);
    }
    assert_eq!(store.list_runs(&RunFilter::default()).unwrap().len(), 2);
}

// ---------------------------------------------------------------------------------------------
// 4. Failure isolation.

const ISOLATION: &str = r#"name = "isolation"

[[env]]
name = "pendulum"
x0 = [1.0, 0.0]
horizon = 20

[[method]]
name = "test.panic"

[[method]]
name = "oc.ddp"

[[method]]
name = "test.fail_at"
settings = { fail_at = 3 }
"#;

#[test]
fn runner_isolates_failing_and_panicking_runs() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let m = parse_ok(ISOLATION);
    let report = run_manifest(&m, &opts(&results), &AtomicBool::new(false)).unwrap();
    assert_eq!(report.finished, 1, "{report:?}");
    let failed: Vec<(&str, &str)> = report
        .failed
        .iter()
        .map(|(_, _, method, _, e)| (method.as_str(), e.as_str()))
        .collect();
    assert_eq!(failed.len(), 2, "{failed:?}");
    let (panic_key, ddp_key, fail_key) = (
        key_of(&m, "test.panic"),
        key_of(&m, "oc.ddp"),
        key_of(&m, "test.fail_at"),
    );
    assert!(report
        .failed
        .iter()
        .any(|(id, _, method, seed, e)| id == run_id(&panic_key)
            && method == "test.panic"
            && *seed == 0
            && e.contains("deliberate test panic after 3 iterations")));
    assert!(report
        .failed
        .iter()
        .any(|(id, _, _, _, e)| id == run_id(&fail_key) && e.contains("iteration 3")));

    let store = Store::open(&results.join("oclab.db")).unwrap();
    let panicked = store.find_run(&panic_key).unwrap();
    assert_eq!(panicked.status, RunStatus::Failed);
    let error = panicked.error.unwrap();
    assert!(error.starts_with("panicked: "), "{error}");
    assert!(
        error.contains("deliberate test panic after 3 iterations"),
        "{error}"
    );
    assert!(panicked.ended_at.is_some());

    assert_eq!(
        store.run_status(&ddp_key).unwrap(),
        Some(RunStatus::Finished)
    );
    assert!(!store.metrics(&ddp_key, Some("cost")).unwrap().is_empty());

    let failed = store.find_run(&fail_key).unwrap();
    assert_eq!(failed.status, RunStatus::Failed);
    let error = failed.error.unwrap();
    assert_eq!(error, "iteration 3: the test method gave up");
    let steps: Vec<u64> = store
        .metrics(&fail_key, Some("loss"))
        .unwrap()
        .iter()
        .map(|r| r.step)
        .collect();
    assert_eq!(
        steps,
        vec![0, 1, 2],
        "the metrics before the failure are kept"
    );
    // Its trajectory log is closed properly and recorded.
    let file = read_trajectories(&mcap_path(&results, &fail_key)).unwrap();
    assert!(file.complete);
    let iterates: Vec<u64> = file.on(Channel::Iterate).map(|r| r.index).collect();
    assert_eq!(iterates, vec![0, 1, 2]);
    assert_eq!(store.artifacts(&fail_key).unwrap().len(), 1);

    // A rerun retries the failures only.
    let report = run_manifest(&m, &opts(&results), &AtomicBool::new(false)).unwrap();
    assert_eq!((report.skipped, report.failed.len()), (1, 2), "{report:?}");
}

/// "Whatever the outcome, keep what was logged" (runner.rs, `run_body`): that must hold for a
/// method that panics too. It logged three iterations before its panic.
#[test]
fn runner_keeps_what_a_panicking_method_logged() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let m = parse_ok(ISOLATION);
    run_manifest(&m, &opts(&results), &AtomicBool::new(false)).unwrap();
    let key = key_of(&m, "test.panic");
    let store = Store::open(&results.join("oclab.db")).unwrap();
    assert_eq!(store.run_status(&key).unwrap(), Some(RunStatus::Failed));
    let file = read_trajectories(&mcap_path(&results, &key)).unwrap();
    let iterates: Vec<u64> = file.on(Channel::Iterate).map(|r| r.index).collect();
    assert_eq!(
        iterates,
        vec![0, 1, 2],
        "the MCAP log has the three iterates"
    );
    let steps: Vec<u64> = store
        .metrics(&key, Some("loss"))
        .unwrap()
        .iter()
        .map(|r| r.step)
        .collect();
    let artifacts = store.artifacts(&key).unwrap().len();
    assert_eq!(
        (steps, artifacts),
        (vec![0, 1, 2], 1),
        "(metric steps, artifacts) of the panicked run: its metrics and its MCAP log are lost"
    );
}

// ---------------------------------------------------------------------------------------------
// 5. Ctrl-C.

/// Polls `cond` every 5 ms until it holds or `limit` passes.
fn wait_for(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

#[test]
fn runner_ctrl_c_interrupts_and_keeps_the_logs() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    std::fs::create_dir(&results).unwrap();
    // Metrics reach the store every 4 iterations; those in between only at the end.
    let text = r#"name = "ctrlc"
seeds = [0, 1]

[[env]]
name = "pendulum"
horizon = 5

[[method]]
name = "test.slow"
settings = { sleep_ms = 10, max_iterations = 1000, flush_every = 4 }
"#;
    let m = parse_ok(text);
    let keys: Vec<String> = m.runs.iter().map(|r| r.key(CODE_VERSION)).collect();
    let store = Store::open(&results.join("oclab.db")).unwrap();
    let cancel = AtomicBool::new(false);
    let single = RunOptions {
        jobs: 1,
        ..opts(&results)
    };
    let (report, first, seen) = std::thread::scope(|scope| {
        let runner = scope.spawn(|| run_manifest(&m, &single, &cancel));
        let mut first = None;
        let appeared = wait_for(Duration::from_secs(10), || {
            first = keys
                .iter()
                .find(|k| !store.metrics(k, None).unwrap().is_empty())
                .cloned();
            first.is_some() || runner.is_finished()
        });
        cancel.store(true, Ordering::SeqCst);
        assert!(appeared && first.is_some(), "no metrics appeared");
        let first = first.unwrap();
        let seen = store.metrics(&first, None).unwrap().len();
        (runner.join().unwrap().unwrap(), first, seen)
    });
    assert_eq!(
        (report.interrupted, report.not_started, report.finished),
        (1, 1, 0),
        "{report:?}"
    );
    assert!(report.failed.is_empty(), "{report:?}");
    let other = keys.iter().find(|k| **k != first).unwrap();
    assert_eq!(store.run_status(other).unwrap(), None, "never started");

    let run = store.find_run(&first).unwrap();
    assert_eq!(run.status, RunStatus::Interrupted);
    assert_eq!(
        run.error.as_deref(),
        Some("interrupted (Ctrl-C or SIGTERM)")
    );
    let steps: Vec<u64> = store
        .metrics(&first, Some("loss"))
        .unwrap()
        .iter()
        .map(|r| r.step)
        .collect();
    assert!(
        steps.len() >= seen && seen >= 1,
        "{seen} seen, {steps:?} kept"
    );
    assert_eq!(steps, (0..steps.len() as u64).collect::<Vec<_>>());

    // The log was finished cleanly, and has one iterate for every metric kept.
    let path = mcap_path(&results, &first);
    let file = read_trajectories(&path).unwrap();
    assert!(file.complete, "the interrupted run's MCAP log is finished");
    let iterates: Vec<u64> = file.on(Channel::Iterate).map(|r| r.index).collect();
    assert_eq!(iterates, steps, "every iterate logged has its metric");
    let artifacts = store.artifacts(&first).unwrap();
    assert_eq!(artifacts.len(), 1);
    assert_eq!(artifacts[0].sha256, sha256_file(&path).unwrap().0);
}

// ---------------------------------------------------------------------------------------------
// 6. SIGKILL.

/// Set (to a results folder) in the child process of [`sigkill_leaves_a_readable_store_and_log`].
const CHILD_RESULTS: &str = "OCLAB_TEST_SIGKILL_RESULTS";

/// A slow run that logs a trajectory and flushes its metrics every iteration. The cap keeps a
/// child that nobody kills from running longer than ~15 s.
const SLOW: &str = r#"name = "sigkill"

[[env]]
name = "pendulum"
horizon = 5

[[method]]
name = "test.slow"
settings = { sleep_ms = 5, max_iterations = 3000, flush_every = 1 }
"#;

/// The child of the SIGKILL test; does nothing unless run by it.
#[test]
#[ignore = "run by sigkill_leaves_a_readable_store_and_log in a child process"]
fn child_for_sigkill() {
    let Some(results) = std::env::var_os(CHILD_RESULTS) else {
        return;
    };
    let m = parse_ok(SLOW);
    let single = RunOptions {
        jobs: 1,
        ..opts(Path::new(&results))
    };
    run_manifest(&m, &single, &AtomicBool::new(false)).unwrap();
}

#[test]
fn sigkill_leaves_a_readable_store_and_log() {
    use std::os::unix::process::ExitStatusExt;

    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let log = dir.path().join("child.log");
    let m = parse_ok(SLOW);
    let key = m.runs[0].key(CODE_VERSION);
    let db = results.join("oclab.db");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "platform::child_for_sigkill",
            "--exact",
            "--nocapture",
            "--ignored",
        ])
        .env(CHILD_RESULTS, &results)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();

    // Enough iterations for two MCAP chunks (16 iterates each) to be on disk.
    let mut poll: Option<Store> = None;
    let mut exited = None;
    let ready = wait_for(Duration::from_secs(20), || {
        if let Some(status) = child.try_wait().unwrap() {
            exited = Some(status);
            return true;
        }
        if poll.is_none() && db.exists() {
            poll = Store::open_read_only(&db).ok();
        }
        poll.as_ref().is_some_and(|store| {
            store.run_status(&key).ok().flatten() == Some(RunStatus::Running)
                && store.metrics(&key, None).map_or(0, |m| m.len()) >= 40
        })
    });
    if !ready || exited.is_some() {
        let _ = child.kill();
        let _ = child.wait();
        panic!(
            "the child did not get going (exit: {exited:?}); its stderr:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
    }
    drop(poll);
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.signal(), Some(9), "{status:?}");

    let store = Store::open(&db).expect("a killed run's store opens");
    let run = store.find_run(&key).unwrap();
    assert_eq!(run.status, RunStatus::Running, "nobody ended it");
    assert_ne!(run.pid, std::process::id());
    let kept = store.metrics(&key, Some("loss")).unwrap();
    assert!(kept.len() >= 40, "{} metrics kept", kept.len());
    assert_eq!(store.mark_stale_runs().unwrap(), 1);
    assert_eq!(store.mark_stale_runs().unwrap(), 0, "marked once");
    let run = store.find_run(&key).unwrap();
    assert_eq!(run.status, RunStatus::Interrupted);
    assert!(run.error.unwrap().contains("stopped (killed?)"));
    assert_eq!(run.ended_at, None, "when it died is unknown");
    assert_eq!(store.metrics(&key, Some("loss")).unwrap(), kept);

    let file = read_trajectories(&mcap_path(&results, &key)).expect("a cut-off log reads");
    assert!(!file.complete, "the killed run's log has no summary");
    assert_eq!(file.meta.run_key, key);
    let iterates: Vec<u64> = file.on(Channel::Iterate).map(|r| r.index).collect();
    assert!(iterates.len() >= 32, "{} iterates", iterates.len());
    assert_eq!(iterates, (0..iterates.len() as u64).collect::<Vec<_>>());
    assert!(
        iterates.len() <= kept.len() + 1,
        "{} iterates",
        iterates.len()
    );
    drop(store);

    assert_eq!(cli(&["runs", "--results", s(&results)]), 0);
    assert_eq!(cli(&["show", run_id(&key), "--results", s(&results)]), 0);
}

// ---------------------------------------------------------------------------------------------
// 7. Export.

#[test]
fn cli_run_then_inspect_and_export() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = write_manifest(dir.path(), "small.toml", SMALL);
    let results = dir.path().join("results");
    let r = s(&results);
    assert_eq!(cli(&["run", s(&manifest), "--results", r, "--quiet"]), 0);
    assert_eq!(
        cli(&["run", s(&manifest), "--results", r, "--quiet"]),
        0,
        "all skipped"
    );
    assert_eq!(cli(&["runs", "--results", r]), 0);
    assert_eq!(cli(&["runs", "--results", r, "--status", "failed"]), 0);
    assert_eq!(cli(&["runs", "--results", r, "--status", "bogus"]), 2);

    let store = Store::open_read_only(&results.join("oclab.db")).unwrap();
    let runs = store.list_runs(&RunFilter::default()).unwrap();
    assert_eq!(runs.len(), 2);
    let counts: Vec<usize> = runs
        .iter()
        .map(|r| store.metrics(&r.key, None).unwrap().len())
        .collect();
    assert!(counts.iter().all(|&c| c > 0));
    let id = run_id(&runs[0].key);
    assert_eq!(cli(&["show", id, "--results", r]), 0);
    assert_eq!(cli(&["show", "zzzzzz", "--results", r]), 2);
    assert_eq!(cli(&["show", "ab", "--results", r]), 2, "prefix too short");

    let csv = dir.path().join("small.csv");
    assert_eq!(
        cli(&[
            "export",
            "small",
            "--format",
            "csv",
            "--out",
            s(&csv),
            "--results",
            r
        ]),
        0
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("run,experiment,env,method,seed,status,metric,step,value,wall_s")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), counts.iter().sum::<usize>());
    for (run, count) in runs.iter().zip(&counts) {
        let mine: Vec<_> = rows.iter().filter(|r| r[0] == run_id(&run.key)).collect();
        assert_eq!(mine.len(), *count);
        assert!(mine.iter().all(|r| r.len() == 10 && r[5] == "finished"));
    }
    let cost = rows.iter().find(|r| r[6] == "cost").unwrap();
    assert!(cost[8].parse::<f64>().unwrap() > 0.0);

    let json = dir.path().join("small.json");
    assert_eq!(
        cli(&[
            "export",
            "small",
            "--format",
            "json",
            "--out",
            s(&json),
            "--results",
            r
        ]),
        0
    );
    let value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let objects = value.as_array().unwrap();
    assert_eq!(objects.len(), runs.len());
    for (run, count) in runs.iter().zip(&counts) {
        let o = objects
            .iter()
            .find(|o| o["key"] == run.key.as_str())
            .unwrap();
        assert_eq!(o["run"], run_id(&run.key));
        assert_eq!(o["status"], "finished");
        assert_eq!(o["metrics"].as_array().unwrap().len(), *count);
    }

    // One run by id prefix; an unknown target.
    let one = dir.path().join("one.csv");
    assert_eq!(cli(&["export", id, "--out", s(&one), "--results", r]), 0);
    let lines = std::fs::read_to_string(&one).unwrap().lines().count();
    assert_eq!(lines, 1 + counts[0]);
    assert_eq!(cli(&["export", "nope-nothing", "--results", r]), 2);
    let nowhere = dir.path().join("no/such/dir/out.csv");
    assert_eq!(
        cli(&["export", "small", "--out", s(&nowhere), "--results", r]),
        2
    );
}

/// A pendulum learner with a neural objective whose demonstrations come from `expert`.
fn neural_pendulum(data: &str) -> String {
    format!(
        r#"name = "expert"
[[env]]
name = "pendulum"
params = {{ l = 1.2 }}
options = {{ cost = "neural" }}
learn = ["nn_w2_0"]
x0 = [[0.0, 0.0], [0.5, 0.0]]
[env.data]
{data}
[[method]]
name = "pdp.ioc"
"#
    )
}

#[test]
fn data_an_expert_with_other_options_makes_the_demonstrations() {
    let m = parse_ok(&neural_pendulum(
        "source = \"optimal\"\nexpert = { cost = \"weights\" }",
    ));
    let env = &m.runs[0].env;
    let names: Vec<&str> = env.built.params.iter().map(|p| p.name.as_str()).collect();
    assert!(
        names.contains(&"nn_w1_0_0") && !names.contains(&"wdq"),
        "{names:?}"
    );
    let demos = oclab_core::data::generate(env, 0).unwrap();
    // The expert: the weighted-cost pendulum at its defaults, with the env's l = 1.2 (a name
    // both models share).
    let pendulum = oclab_envs::Pendulum::new();
    let mut theta = oclab_envs::Pendulum::DEFAULTS.to_vec();
    theta[0] = 1.2;
    for (x0, demo) in [[0.0, 0.0], [0.5, 0.0]].iter().zip(&demos) {
        let problem = oclab_oc::Problem::new(
            &pendulum,
            oclab_oc::Discretization::euler(0.1),
            theta.clone(),
            x0.to_vec(),
            20,
        )
        .unwrap();
        let sol = oclab_oc::solve(&problem, None, &oclab_oc::DdpOptions::default()).unwrap();
        let gap = sol
            .traj
            .u
            .iter()
            .zip(&demo.traj.u)
            .map(|(a, b)| (a - b).amax())
            .fold(0.0, f64::max);
        assert!(
            gap < 1e-9,
            "demonstration from {x0:?} is the weighted-cost optimum: {gap:e}"
        );
        assert!((sol.cost - demo.cost.unwrap()).abs() < 1e-9 * sol.cost);
    }
    // `expert` is for generated data only (optimal or random-input rollouts), not for a file
    // of trajectories, and its options are checked like the env's.
    let file = tempfile::NamedTempFile::new().unwrap();
    let text = neural_pendulum(&format!(
        "source = \"mcap\"\npath = {:?}\nexpert = {{ cost = \"weights\" }}",
        file.path().display().to_string()
    ));
    let e = only_error(&text);
    assert_error(
        &e,
        &text,
        "expert =",
        "env[0].data.expert",
        &["`source = \"optimal\"` and `\"random_inputs\"` only"],
    );
    let text = neural_pendulum("source = \"optimal\"\nexpert = { cost = \"wieghts\" }");
    let e = only_error(&text);
    assert!(e.field.starts_with("env[0].data.expert"), "{e:?}");
    assert!(e.reason.contains("weights"), "{e:?}");
}

/// A pendulum SysID manifest over two seeds whose random-input data have `data` extra keys.
fn random_input_pendulum(data: &str) -> String {
    format!(
        r#"name = "data-seed"
seeds = [0, 1]
[[env]]
name = "pendulum"
learn = ["l"]
x0 = [[0.0, 0.0], [0.5, 0.0]]
[env.data]
source = "random_inputs"
inputs = [-2.0, 2.0]
noise = 0.01
{data}
[[method]]
name = "pdp.sysid"
"#
    )
}

#[test]
fn data_seed_gives_every_run_the_same_data_set() {
    let inputs = |text: &str, run: usize| -> Vec<Vec<f64>> {
        let m = parse_ok(text);
        let spec = &m.runs[run];
        oclab_core::data::generate(&spec.env, spec.seed)
            .unwrap()
            .iter()
            .flat_map(|d| {
                d.traj
                    .u
                    .iter()
                    .chain(&d.traj.x)
                    .map(|v| v.as_slice().to_vec())
            })
            .collect()
    };
    // Without a data seed each run draws its own inputs and noise…
    let own = random_input_pendulum("");
    assert_ne!(inputs(&own, 0), inputs(&own, 1));
    // …with one, both runs learn from the data set that run seed would have drawn.
    let fixed = random_input_pendulum("seed = 1");
    assert_eq!(inputs(&fixed, 0), inputs(&fixed, 1));
    assert_eq!(inputs(&fixed, 0), inputs(&own, 1));

    // Initial states drawn with the data (the reference draws its SysID x_0 ~ N(0, I)).
    let drawn = |data: &str, run: usize| -> Vec<Vec<f64>> {
        let m =
            parse_ok(&random_input_pendulum(data).replace("x0 = [[0.0, 0.0], [0.5, 0.0]]\n", ""));
        let spec = &m.runs[run];
        oclab_core::data::generate(&spec.env, spec.seed)
            .unwrap()
            .iter()
            .map(|d| d.traj.x[0].as_slice().to_vec())
            .collect()
    };
    let x0 = drawn("x0 = { normal = 2.0, count = 3 }", 0);
    assert_eq!(x0.len(), 3);
    assert!(
        x0.iter().flatten().all(|v| v.abs() > 0.0 && v.abs() < 20.0),
        "{x0:?}"
    );
    assert_ne!(x0, drawn("x0 = { normal = 2.0, count = 3 }", 1));
    let fixed = "x0 = { normal = 2.0, count = 3 }\nseed = 5";
    assert_eq!(drawn(fixed, 0), drawn(fixed, 1));
    for bad in [
        "{ normal = 1.0 }",
        "{ normal = -1.0, count = 2 }",
        "{ normal = 1.0, count = 2, mean = 3.0 }",
        "{ normal = 1.0, count = 1000000000 }",
    ] {
        let text = random_input_pendulum(&format!("x0 = {bad}"))
            .replace("x0 = [[0.0, 0.0], [0.5, 0.0]]\n", "");
        assert_error(
            &only_error(&text),
            &text,
            "x0 = {",
            "env[0].data.x0",
            &["normal = σ, count = k"],
        );
    }

    let text = random_input_pendulum("seed = -3");
    assert_error(
        &only_error(&text),
        &text,
        "seed = -3",
        "env[0].data.seed",
        &["non-negative integer", "-3"],
    );
    let file = tempfile::NamedTempFile::new().unwrap();
    let text = format!(
        "name = \"x\"\n[[env]]\nname = \"pendulum\"\nlearn = [\"l\"]\n[env.data]\nsource = \"mcap\"\npath = {:?}\nseed = 2\n[[method]]\nname = \"pdp.sysid\"\n",
        file.path().display().to_string()
    );
    assert_error(
        &only_error(&text),
        &text,
        "seed = 2",
        "env[0].data.seed",
        &["applies to", "MCAP"],
    );
}

#[test]
fn runs_that_differ_only_in_their_datas_noise_share_one_set_of_solves() {
    // The noise-free demonstrations are made once per process (and the noise continues from
    // the stream they leave): the noisy and noise-free runs see the same controls and x0, the
    // states differ by the noise, and generating again gives the same data.
    let text = r#"
name = "shared-clean-data"
[[env]]
name = "lqr"
learn = ["q1"]
[env.data]
source = "optimal"
x0 = [[2.0, -2.0], [1.0, 0.5]]
seed = 4
[[method]]
name = "ioc.recovery"
[[sweep]]
target = "lqr"
setting = "data.noise"
values = [0.0, 0.1]
"#;
    let m = manifest::parse(Path::new("/virtual/shared.toml"), text, &registry()).unwrap();
    let data: Vec<_> = m
        .runs
        .iter()
        .map(|r| oclab_core::data::generate(&r.env, r.seed).unwrap())
        .collect();
    let again = oclab_core::data::generate(&m.runs[1].env, m.runs[1].seed).unwrap();
    for (clean, noisy) in data[0].iter().zip(&data[1]) {
        assert_eq!(clean.traj.u, noisy.traj.u, "controls of one solve");
        assert_eq!(clean.traj.x[0], noisy.traj.x[0], "x0 stays exact");
        let moved = (&clean.traj.x[5] - &noisy.traj.x[5]).amax();
        assert!(moved > 1e-3 && moved < 1.0, "noise of σ = 0.1: {moved}");
    }
    for (a, b) in data[1].iter().zip(&again) {
        assert_eq!(a.traj.x, b.traj.x, "the same noise draws");
    }
}

// ---------------------------------------------------------------------------------------------
// 7. Concurrent `oclab run`s on one results folder.

/// Set (to a results folder) in the children of [`concurrent_runs_execute_every_run_once`] and
/// [`sigkill_at_random_moments_loses_nothing`].
const CONCURRENT_RESULTS: &str = "OCLAB_TEST_CONCURRENT_RESULTS";

/// Six short runs that log a trajectory and a metric every iteration.
const SHARED: &str = r#"name = "concurrent"
seeds = [0, 1, 2, 3, 4, 5]

[[env]]
name = "pendulum"
horizon = 5

[[method]]
name = "test.slow"
settings = { sleep_ms = 2, max_iterations = 60, flush_every = 1 }
"#;

/// A second experiment for the same folder, run beside [`SHARED`] by the concurrency test.
const OTHER: &str = r#"name = "concurrent_other"
seeds = [0, 1, 2, 3]

[[env]]
name = "cartpole"
horizon = 4

[[method]]
name = "test.slow"
settings = { sleep_ms = 3, max_iterations = 40, flush_every = 1 }
"#;

/// Set to `other` in a child that runs [`OTHER`] rather than [`SHARED`].
const CONCURRENT_MANIFEST: &str = "OCLAB_TEST_CONCURRENT_MANIFEST";

/// A child of the concurrency test and of the crash harness; does nothing unless run by them.
#[test]
#[ignore = "run by concurrent_runs_execute_every_run_once and sigkill_at_random_moments_loses_nothing in child processes"]
fn child_for_concurrency() {
    let Some(results) = std::env::var_os(CONCURRENT_RESULTS) else {
        return;
    };
    let text = match std::env::var(CONCURRENT_MANIFEST).as_deref() {
        Ok("other") => OTHER,
        _ => SHARED,
    };
    let report = run_manifest(
        &parse_ok(text),
        &opts(Path::new(&results)),
        &AtomicBool::new(false),
    )
    .unwrap();
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    println!(
        "finished {} skipped {} elsewhere {}",
        report.finished, report.skipped, report.elsewhere
    );
}

#[test]
fn concurrent_runs_execute_every_run_once() {
    // Issue 22, defect 1: four processes started together on a fresh folder, two with one
    // manifest and two with another, then four more on the same folder. Each run is executed
    // by exactly one of them, with one set of rows and a complete log, and no process sees a
    // lock or schema error.
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let manifests = [("shared", parse_ok(SHARED)), ("other", parse_ok(OTHER))];
    for round in 0..2 {
        let children: Vec<_> = (0..4)
            .map(|i| {
                let which = i % manifests.len();
                let log = dir.path().join(format!("child{round}{i}.log"));
                let child = Command::new(std::env::current_exe().unwrap())
                    .args([
                        "platform::child_for_concurrency",
                        "--exact",
                        "--nocapture",
                        "--ignored",
                    ])
                    .env(CONCURRENT_RESULTS, &results)
                    .env(CONCURRENT_MANIFEST, manifests[which].0)
                    .stdout(std::fs::File::create(&log).unwrap())
                    .stderr(std::fs::File::create(log.with_extension("err")).unwrap())
                    .spawn()
                    .unwrap();
                (which, child, log)
            })
            .collect();
        let mut finished = [0; 2];
        for (which, mut child, log) in children {
            let status = child.wait().unwrap();
            let out = std::fs::read_to_string(&log).unwrap_or_default();
            let err = std::fs::read_to_string(log.with_extension("err")).unwrap_or_default();
            assert!(status.success(), "a child failed:\n{out}\n{err}");
            let line = out.lines().find(|l| l.starts_with("finished ")).unwrap();
            finished[which] += line.split(' ').nth(1).unwrap().parse::<usize>().unwrap();
        }
        for ((name, m), finished) in manifests.iter().zip(finished) {
            let want = if round == 0 { m.runs.len() } else { 0 };
            assert_eq!(finished, want, "round {round}, {name}: runs executed");
        }
    }
    let store = Store::open(&results.join("oclab.db")).unwrap();
    for (_, m) in &manifests {
        let iterations = m.runs[0].method.settings.count("max_iterations");
        for run in &m.runs {
            let key = run.key(CODE_VERSION);
            assert_eq!(store.run_status(&key).unwrap(), Some(RunStatus::Finished));
            assert_eq!(
                store.metrics(&key, Some("loss")).unwrap().len(),
                iterations,
                "{key}"
            );
            let file = read_trajectories(&mcap_path(&results, &key)).unwrap();
            assert!(file.complete, "{key}: log complete");
            assert_eq!(file.on(Channel::Iterate).count(), iterations);
        }
    }
}

/// Set (to a folder) in the child of [`sigterm_interrupts_runs_as_ctrl_c_does`].
const SIGTERM_DIR: &str = "OCLAB_TEST_SIGTERM_DIR";

/// A long learning run (stopped long before its last iteration).
const LONG: &str = r#"name = "sigterm"

[[env]]
name = "pendulum"
horizon = 20
learn = ["wq", "wdq"]
x0 = [[1.0, 0.0]]

[env.data]
source = "optimal"

[[method]]
name = "pdp.ioc"
settings = { lr = 1e-6, iterations = 1000000 }
"#;

/// The child of the SIGTERM test: `oclab run` through the CLI, which installs the handlers.
#[test]
#[ignore = "run by sigterm_interrupts_runs_as_ctrl_c_does in a child process"]
fn child_for_sigterm() {
    let Some(dir) = std::env::var_os(SIGTERM_DIR) else {
        return;
    };
    let dir = Path::new(&dir);
    let manifest = write_manifest(dir, "long.toml", LONG);
    let results = dir.join("results");
    std::process::exit(cli(&["run", s(&manifest), "--results", s(&results), "--quiet"]).into());
}

#[test]
fn sigterm_interrupts_runs_as_ctrl_c_does() {
    // Issue 22, defect 8: a scheduler's SIGTERM left runs `running`.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("results").join("oclab.db");
    let key = parse_ok(LONG).runs[0].key(CODE_VERSION);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["platform::child_for_sigterm", "--exact", "--ignored"])
        .env(SIGTERM_DIR, dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut poll: Option<Store> = None;
    let going = wait_for(Duration::from_secs(60), || {
        if poll.is_none() && db.exists() {
            poll = Store::open_read_only(&db).ok();
        }
        poll.as_ref()
            .is_some_and(|store| store.metrics(&key, Some("loss")).map_or(0, |m| m.len()) >= 20)
    });
    drop(poll);
    let sent = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    assert!(going && sent.success(), "the child did not get going");
    let store = Store::open(&db).unwrap();
    let run = store.find_run(&key).unwrap();
    assert_eq!(run.status, RunStatus::Interrupted, "{status:?}");
    assert!(run.ended_at.is_some(), "ended by the process itself");
    assert!(
        read_trajectories(&mcap_path(&dir.path().join("results"), &key))
            .unwrap()
            .complete
    );
}

#[test]
fn replacing_an_mcap_data_file_makes_new_runs() {
    // Issue 22, defect 4: the run key ignored the content of `source = "mcap"` data, so a
    // replaced file kept results computed from the old one.
    let dir = tempfile::tempdir().unwrap();
    let made = |seed: u64| {
        let m = parse_ok(&random_input_pendulum(&format!("seed = {seed}")));
        let results = dir.path().join(format!("made{seed}"));
        run_manifest(&m, &opts(&results), &AtomicBool::new(false)).unwrap();
        mcap_path(&results, &m.runs[0].key(CODE_VERSION))
    };
    let (first, second) = (made(1), made(2));
    let data = dir.path().join("data.mcap");
    std::fs::copy(&first, &data).unwrap();
    let text = format!(
        "name = \"from-file\"\n[[env]]\nname = \"pendulum\"\nlearn = [\"l\"]\n[env.data]\nsource = \"mcap\"\npath = {:?}\n[[method]]\nname = \"pdp.sysid\"\nsettings = {{ iterations = 3 }}\n",
        data.display().to_string()
    );
    let results = dir.path().join("results");
    let run = || run_manifest(&parse_ok(&text), &opts(&results), &AtomicBool::new(false)).unwrap();
    assert_eq!((run().finished, run().skipped), (1, 1));
    let old_key = parse_ok(&text).runs[0].key(CODE_VERSION);
    std::fs::copy(&second, &data).unwrap();
    let new_key = parse_ok(&text).runs[0].key(CODE_VERSION);
    assert_ne!(old_key, new_key, "the key follows the file's content");
    let again = run();
    assert_eq!((again.finished, again.skipped), (1, 0));
    // A file replaced between reading the manifest and running it is refused, not used.
    let m = parse_ok(&text);
    std::fs::copy(&first, &data).unwrap();
    let forced = RunOptions {
        force: true,
        ..opts(&results)
    };
    let report = run_manifest(&m, &forced, &AtomicBool::new(false)).unwrap();
    assert_eq!(report.failed.len(), 1);
    assert!(
        report.failed[0]
            .4
            .contains("changed after the manifest was read"),
        "{:?}",
        report.failed
    );
}

#[test]
fn a_horizon_that_cannot_fit_in_memory_is_refused_before_any_run() {
    // Issue 22, defect 3: a horizon of 1e9 validated, then aborted on a 32 GB allocation.
    let text = "name = \"big\"\n[[env]]\nname = \"pendulum\"\nhorizon = 1000000000\n[[method]]\nname = \"oc.ddp\"\n";
    assert_error(
        &only_error(text),
        text,
        "horizon = 1000000000",
        "env[0].horizon",
        &["GB", "available", "shorter horizon"],
    );
    assert_eq!(
        cli(&["solve", "pendulum", "--horizon", "1000000000"]),
        2,
        "the solve command refuses it too"
    );
}

#[test]
fn physical_sizes_must_stay_positive_in_manifests_and_in_learning() {
    // Issue 22, defect 6: pdp.ioc at lr 1e6 ended `finished` with negative masses and lengths.
    let text = "name = \"neg\"\n[[env]]\nname = \"pendulum\"\nparams = { m = -1.0 }\n[[method]]\nname = \"oc.ddp\"\n";
    assert_error(
        &only_error(text),
        text,
        "params =",
        "env[0].params.m",
        &["physical size", "positive", "-1"],
    );
    let text = r#"name = "huge-lr"
[[env]]
name = "pendulum"
horizon = 20
learn = ["l", "m", "damping", "wq", "wdq"]
x0 = [[0.0, 0.0], [1.0, 0.0]]
[env.data]
source = "optimal"
[[method]]
name = "pdp.ioc"
settings = { lr = 1e6, iterations = 100 }
"#;
    let dir = tempfile::tempdir().unwrap();
    let report = run_manifest(&parse_ok(text), &opts(dir.path()), &AtomicBool::new(false)).unwrap();
    assert_eq!(report.finished, 0);
    let why = &report.failed[0].4;
    assert!(
        why.contains("must be positive") && why.contains("smaller lr"),
        "{why}"
    );
    // The same learner at a sane rate is not stopped.
    let sane = text.replace("lr = 1e6", "lr = 1e-5");
    let report =
        run_manifest(&parse_ok(&sane), &opts(dir.path()), &AtomicBool::new(false)).unwrap();
    assert_eq!(report.finished, 1, "{:?}", report.failed);
}

#[test]
fn one_experiment_name_is_one_manifest_and_its_leaderboard_ranks_what_it_asks_for() {
    // Issue 22, defect 5: reusing an experiment's name mixed old runs into the new leaderboard.
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let two_methods = "name = \"reuse\"\ndescription = \"first\"\n[[env]]\nname = \"pendulum\"\nhorizon = 10\n[[method]]\nname = \"oc.ddp\"\n[[method]]\nname = \"oc.ilqr\"\n";
    let first = write_manifest(dir.path(), "first.toml", two_methods);
    let cancel = AtomicBool::new(false);
    let load = |p: &Path| manifest::load(p, &registry()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        run_manifest(&load(&first), &opts(&results), &cancel)
            .unwrap()
            .finished,
        2
    );

    // Another file of the same name is refused before anything is written, naming both files.
    let other = write_manifest(
        dir.path(),
        "other.toml",
        &two_methods.replace("\"first\"", "\"other\""),
    );
    let err = run_manifest(&load(&other), &opts(&results), &cancel)
        .unwrap_err()
        .to_string();
    for says in [
        "experiment `reuse`",
        "first.toml",
        "other.toml",
        "Give this manifest another `name`",
    ] {
        assert!(err.contains(says), "{err}");
    }
    let store = Store::open(&results.join("oclab.db")).unwrap();
    assert_eq!(
        store.experiment("reuse").unwrap().unwrap().description,
        "first"
    );
    assert_eq!(store.list_runs(&RunFilter::default()).unwrap().len(), 2);

    // The same file, edited to drop a method: its run stays in the store but off the board.
    std::fs::write(
        &first,
        two_methods.replace("[[method]]\nname = \"oc.ilqr\"\n", ""),
    )
    .unwrap();
    let report = run_manifest(&load(&first), &opts(&results), &cancel).unwrap();
    assert_eq!((report.finished, report.skipped), (0, 1));
    let boards = oclab_core::leaderboard::leaderboards(
        &store,
        &oclab_core::leaderboard::LeaderboardOptions {
            experiment: Some("reuse".into()),
            ..Default::default()
        },
    )
    .unwrap();
    let methods: Vec<&str> = boards[0].entries().map(|e| e.method.as_str()).collect();
    assert_eq!(methods, ["oc.ddp"]);
    assert_eq!(boards[0].not_in_manifest, 1);
    let text = oclab_core::leaderboard::render_text(&boards);
    assert!(
        text.contains("1 run(s) of an earlier version of the manifest"),
        "{text}"
    );
    assert_eq!(store.list_runs(&RunFilter::default()).unwrap().len(), 2);
}

/// If set (to a folder), [`sigkill_at_random_moments_loses_nothing`] copies the cut-off logs
/// there as `<trial>-<run id>-<records read>.mcap`, for `.ci/run` to read them with the official
/// MCAP reader too (`.ci/check_mcap.py --cut-off N`).
const KEEP_CUT_LOGS: &str = "OCLAB_KEEP_CUT_LOGS";

/// What a results folder must hold after any crash: an intact database without rows of
/// missing runs; finished runs with all their rows and a complete log whose recorded hash is
/// the file's; other runs readable up to their last chunk. Returns the finished runs and the
/// runs cut off mid-way (some rows logged).
fn assert_survived(results: &Path, m: &Manifest, trial: usize) -> (usize, usize) {
    let db = results.join("oclab.db");
    let conn = rusqlite::Connection::open(&db).unwrap();
    let ok: String = conn
        .query_row("PRAGMA integrity_check", [], |r| r.get(0))
        .unwrap();
    assert_eq!(ok, "ok", "trial {trial}: integrity_check");
    for table in ["metrics", "params", "artifacts"] {
        let orphans: i64 = conn
            .query_row(
                &format!(
                    "SELECT count(*) FROM {table} WHERE run_key NOT IN (SELECT key FROM runs)"
                ),
                [],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(orphans, 0, "trial {trial}: rows of missing runs in {table}");
    }
    drop(conn);
    let store = Store::open(&db).unwrap();
    let (mut finished, mut cut) = (0, 0);
    for run in &m.runs {
        let key = run.key(CODE_VERSION);
        let path = mcap_path(results, &key);
        let status = store.run_status(&key).unwrap();
        if status.is_some_and(|s| s != RunStatus::Finished)
            && !store.metrics(&key, Some("loss")).unwrap().is_empty()
        {
            cut += 1;
        }
        match status {
            Some(RunStatus::Finished) => {
                finished += 1;
                let loss = store.metrics(&key, Some("loss")).unwrap().len();
                assert_eq!(
                    loss, 60,
                    "trial {trial}: {key} finished with {loss} loss rows"
                );
                let file = read_trajectories(&path).unwrap();
                assert!(file.complete, "trial {trial}: {key}: log complete");
                assert_eq!(file.on(Channel::Iterate).count(), 60);
                let artifacts = store.artifacts(&key).unwrap();
                assert!(
                    !artifacts.is_empty(),
                    "trial {trial}: {key} has no artifact"
                );
                for a in artifacts {
                    let (sha, bytes) = sha256_file(&results.join(&a.rel_path)).unwrap();
                    assert_eq!((sha, bytes), (a.sha256, a.bytes), "trial {trial}: {key}");
                }
            }
            Some(RunStatus::Failed) => panic!("trial {trial}: {key} failed"),
            // Killed mid-run: whatever reached the log is readable; a log cut before its
            // metadata (killed as it was created) holds nothing to read.
            Some(_) if path.exists() => match read_trajectories(&path) {
                Ok(file) => {
                    if let (false, Some(dir)) = (file.complete, std::env::var_os(KEEP_CUT_LOGS)) {
                        let name = format!("{trial}-{}-{}.mcap", run_id(&key), file.records.len());
                        std::fs::create_dir_all(&dir).unwrap();
                        std::fs::copy(&path, Path::new(&dir).join(name)).unwrap();
                    }
                }
                Err(oclab_core::trajlog::TrajLogError::Incomplete { .. })
                | Err(oclab_core::trajlog::TrajLogError::NotMcap { .. }) => {}
                Err(e) => panic!("trial {trial}: {key}: {e}"),
            },
            _ => {}
        }
    }
    (finished, cut)
}

#[test]
fn sigkill_at_random_moments_loses_nothing() {
    // Issue 22's crash harness: `oclab run` killed with SIGKILL at 50 random moments on one
    // results folder, each next process resuming what the last left; after every kill the
    // folder passes `assert_survived`, and a last process finishes every run exactly once.
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let m = parse_ok(SHARED);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
    let child = || {
        Command::new(std::env::current_exe().unwrap())
            .args(["platform::child_for_concurrency", "--exact", "--ignored"])
            .env(CONCURRENT_RESULTS, &results)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let (mut killed, mut finished, mut completed, mut cut) = (0, 0, 0, 0);
    for trial in 0..50 {
        let mut process = child();
        std::thread::sleep(Duration::from_millis(rng.random_range(20..400)));
        if process.try_wait().unwrap().is_none() {
            process.kill().unwrap();
            killed += 1;
        }
        process.wait().unwrap();
        let (done, cut_now) = assert_survived(&results, &m, trial);
        (finished, cut) = (done, cut + cut_now);
        if finished == m.runs.len() {
            // Start over on a fresh folder: the kills are what is under test.
            std::fs::remove_dir_all(&results).unwrap();
            completed += 1;
        }
    }
    eprintln!(
        "{killed} of 50 processes killed, {cut} runs cut off mid-way; the folder completed {completed} times"
    );
    assert!(killed >= 25, "only {killed} of 50 processes were killed");
    assert!(cut >= 10, "only {cut} runs were cut off mid-way");
    let status = child().wait().unwrap();
    assert!(status.success());
    assert_eq!(
        assert_survived(&results, &m, 50),
        (m.runs.len(), 0),
        "{finished}"
    );
}

/// Random edits of a text (on characters): spans deleted, tokens that matter to TOML, XML and
/// numbers inserted, lines doubled. The fuzzing of issue 22, bounded, with a fixed seed.
fn mutate_text(text: &str, rng: &mut rand_chacha::ChaCha8Rng) -> String {
    use rand::Rng;
    const TOKENS: [&str; 24] = [
        "[",
        "]",
        "{",
        "}",
        "=",
        "\"",
        ",",
        "\n",
        "-",
        ".",
        "1e308",
        "-1e308",
        "nan",
        "inf",
        "-1",
        "0",
        "1e9",
        "[[env]]",
        "[[method]]",
        "<",
        "/>",
        "\u{0}",
        "é",
        "\u{1b}[2J",
    ];
    let mut chars: Vec<char> = text.chars().collect();
    for _ in 0..rng.random_range(1..5) {
        let at = rng.random_range(0..=chars.len());
        match rng.random_range(0..3) {
            0 => {
                let end = (at + rng.random_range(1..20)).min(chars.len());
                chars.drain(at..end);
            }
            1 => {
                let token = TOKENS[rng.random_range(0..TOKENS.len())];
                chars.splice(at..at, token.chars());
            }
            _ => {
                let start = chars[..at]
                    .iter()
                    .rposition(|&c| c == '\n')
                    .map_or(0, |i| i + 1);
                let end = chars[at..]
                    .iter()
                    .position(|&c| c == '\n')
                    .map_or(chars.len(), |i| at + i + 1);
                let line: Vec<char> = chars[start..end].to_vec();
                chars.splice(start..start, line);
            }
        }
    }
    chars.into_iter().collect()
}

/// Random damage to bytes: bits flipped, spans zeroed or doubled, the end cut off.
fn mutate_bytes(bytes: &[u8], rng: &mut rand_chacha::ChaCha8Rng) -> Vec<u8> {
    use rand::Rng;
    let mut out = bytes.to_vec();
    for _ in 0..rng.random_range(1..4) {
        if out.is_empty() {
            break;
        }
        let at = rng.random_range(0..out.len());
        match rng.random_range(0..4) {
            0 => out[at] ^= 1 << rng.random_range(0..8),
            1 => {
                let end = (at + rng.random_range(1..64)).min(out.len());
                out[at..end].fill(0);
            }
            2 => {
                let end = (at + rng.random_range(1..64)).min(out.len());
                let span = out[at..end].to_vec();
                out.splice(at..at, span);
            }
            _ => out.truncate(at),
        }
    }
    out
}

#[test]
fn random_damage_to_manifests_urdfs_and_logs_is_an_error_never_a_panic() {
    // Issue 22's fuzzing, blind but cheap enough for every `cargo test`: seeded random
    // mutations of the kept fuzz corpus through the fuzz targets' checks. Every damaged input
    // is accepted or refused with an error naming its file; none panics.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
    let registry = crate::fuzz_plugin_checks::registry();
    let scratch = tempfile::tempdir().unwrap();
    let scratch = scratch.path().join("fuzz.mcap");
    for target in ["manifest", "urdf", "mcap"] {
        let corpus = fuzz_corpus(target);
        let (mut accepted, mut refused) = (0, 0);
        for case in 0..2000 {
            let (name, base) = &corpus[rng.random_range(0..corpus.len())];
            let data = match target {
                "mcap" => mutate_bytes(base, &mut rng),
                _ => mutate_text(&String::from_utf8_lossy(base), &mut rng).into_bytes(),
            };
            match fuzz_check(target, &data, &registry, &scratch) {
                Ok(true) => accepted += 1,
                Ok(false) => refused += 1,
                Err(()) => {
                    let kept = std::env::temp_dir().join(format!("oclab-fuzz-{target}-{case}"));
                    std::fs::write(&kept, &data).unwrap();
                    panic!(
                        "case {case}: {target} {name} mutated broke the check; kept as {}",
                        kept.display()
                    )
                }
            }
        }
        eprintln!("{target}: {accepted} accepted, {refused} refused");
        assert!(
            refused > 500 && accepted > 0,
            "{target}: {accepted} / {refused}"
        );
    }
}

/// The fuzz targets (fuzz/targets), each through its check (fuzz/src).
const FUZZ_TARGETS: [&str; 4] = ["manifest", "urdf", "mcap", "plot"];

/// Runs `data` through the check of fuzz target `target`, with every plugin registered;
/// returns whether the input was accepted, or `Err` with the panic of a broken rule.
fn fuzz_check(target: &str, data: &[u8], registry: &Registry, scratch: &Path) -> Result<bool, ()> {
    let check = || match target {
        "manifest" => crate::fuzz_checks::manifest(data, registry),
        "urdf" => crate::fuzz_plugin_checks::urdf(data),
        "mcap" => crate::fuzz_checks::mcap(data, scratch),
        _ => crate::fuzz_checks::plot(data),
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(check)).map_err(|_| ())
}

/// The kept fuzz corpus of `target` (fuzz/corpus/TARGET): (file name, bytes).
fn fuzz_corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    listing(&dir)
        .into_iter()
        .map(|name| {
            let data = std::fs::read(dir.join(&name)).unwrap();
            (name, data)
        })
        .collect()
}

#[test]
fn the_kept_fuzz_corpus_is_accepted_or_refused_clearly() {
    // The AFL++ targets' kept corpus (seeds, and what fuzzing runs found to reach new code)
    // through the targets' own checks, so every `cargo test` repeats them without an
    // instrumented build; under a watchdog, since a hang is a finding too.
    let (done, wait) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let registry = crate::fuzz_plugin_checks::registry();
        let scratch = tempfile::tempdir().unwrap();
        let scratch = scratch.path().join("fuzz.mcap");
        let mut counts = Vec::new();
        for target in FUZZ_TARGETS {
            let corpus = fuzz_corpus(target);
            let mut accepted = 0;
            for (name, data) in &corpus {
                match fuzz_check(target, data, &registry, &scratch) {
                    Ok(ok) => accepted += usize::from(ok),
                    Err(()) => panic!("fuzz/corpus/{target}/{name} breaks its target's check"),
                }
            }
            counts.push((target, corpus.len(), accepted));
        }
        done.send(counts).unwrap();
    });
    let counts = wait
        .recv_timeout(Duration::from_secs(120))
        .expect("the fuzz corpus did not pass within 120 s (a hang)");
    eprintln!("fuzz corpus (target, files, accepted): {counts:?}");
    for (target, files, accepted) in counts {
        // The seeds are valid inputs.
        assert!(
            accepted > 0,
            "fuzz/corpus/{target}: {accepted} of {files} accepted"
        );
    }
}

#[test]
fn plots_of_any_values_render_or_say_why() {
    // Issue 22's fuzzing of the plot ranges (defect 2 hung on ~300 decades): series of random
    // length and steps, their values mixing every magnitude from 1e-300 to 1e300 of either
    // sign with zeros, NaN and infinities, each drawn (its non-finite steps left out, as a
    // diverged run's) or, with no finite value, refused saying so; in bounded time.
    use rand::{Rng, SeedableRng};
    let (done, wait) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        let (mut drawn, mut refused) = (0, 0);
        for case in 0..1000 {
            let n = rng.random_range(0..40);
            let mut step = 0_u64;
            let points: Vec<(u64, f64)> = (0..n)
                .map(|_| {
                    step += rng.random_range(0..3);
                    let value = match rng.random_range(0..8) {
                        0 => f64::NAN,
                        1 => f64::INFINITY,
                        2 => f64::NEG_INFINITY,
                        3 => 0.0,
                        _ => {
                            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                            sign * 10f64.powf(rng.random_range(-300.0..300.0))
                        }
                    };
                    (step, value)
                })
                .collect();
            // A series of finite values is drawn; one with none to draw (its non-finite
            // values mixed into every step) is refused, saying so.
            let finite = points.iter().all(|p| p.1.is_finite());
            match oclab_core::dashboard::run_metric_svg("fuzz", "loss", &points) {
                Ok(svg) => {
                    assert!(svg.contains("<svg"), "case {case}: {points:?}");
                    drawn += 1;
                }
                Err(e) => {
                    let e = e.to_string();
                    assert!(
                        (points.is_empty() || !finite) && e.contains("no finite values to draw"),
                        "case {case}: {e}: {points:?}"
                    );
                    refused += 1;
                }
            }
        }
        done.send((drawn, refused)).unwrap();
    });
    let (drawn, refused) = wait
        .recv_timeout(Duration::from_secs(120))
        .expect("plotting 1000 random series did not end within 120 s (a hang)");
    eprintln!("plots: {drawn} drawn, {refused} refused");
    assert!(drawn > 500, "{drawn} / {refused}");
}

#[test]
fn shards_run_disjoint_parts_whose_union_is_the_whole_manifest() {
    let dir = tempfile::tempdir().unwrap();
    // 2 methods × 3 seeds = 6 runs (each with both initial states), into 5 shards.
    let text = SMALL
        .replace("seeds = [0]", "seeds = [0, 1, 2]")
        .replace("x0 = [1.0, 0.0]", "x0 = [[1.0, 0.0], [0.5, 0.0]]");
    let path = write_manifest(dir.path(), "sharded.toml", &text);
    let manifest = parse_ok(&text);
    let n = manifest.runs.len();
    assert!(n > 5, "{n} runs");
    let keys = |results: &Path| -> Vec<String> {
        let store = Store::open(&results.join("oclab.db")).unwrap();
        let runs = store.list_runs(&RunFilter::default()).unwrap();
        assert!(runs.iter().all(|r| r.status == RunStatus::Finished));
        runs.into_iter().map(|r| r.key).collect()
    };
    let mut union = Vec::new();
    for i in 1..=5 {
        let results = dir.path().join(format!("shard{i}"));
        let shard = format!("{i}/5");
        let args = [
            "run",
            s(&path),
            "--shard",
            &shard,
            "--results",
            s(&results),
            "-q",
        ];
        assert_eq!(cli(&args), 0);
        let mine = keys(&results);
        assert_eq!(mine.len(), (n + 5 - i) / 5, "shard {i} of {n} runs");
        union.extend(mine);
    }
    let mut whole: Vec<String> = manifest.runs.iter().map(|r| r.key(CODE_VERSION)).collect();
    whole.sort();
    union.sort();
    assert_eq!(union, whole, "every run in exactly one shard");
    // A bad shard is refused before anything runs.
    assert_eq!(cli(&["run", s(&path), "--shard", "6/5", "-q"]), 2);
}

/// The leaderboard of a results folder as CSV, without its wall-time columns (the last two).
fn board_without_times(results: &Path) -> String {
    let out = results.join("board.csv");
    let args = [
        "leaderboard",
        "--format",
        "csv",
        "--results",
        s(results),
        "--out",
        s(&out),
    ];
    assert_eq!(cli(&args), 0);
    let text = std::fs::read_to_string(&out).unwrap();
    text.lines()
        .map(|l| l.rsplitn(3, ',').nth(2).unwrap_or(l).to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

/// A stand-in for `sbatch` or `squeue` in `dir`: appends its arguments to `calls`, prints `say`.
fn fake_slurm_program(dir: &Path, name: &str, say: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join(name);
    let calls = dir.join(format!("{name}.calls"));
    let script = format!(
        "#!/bin/sh\necho \"$*\" >> '{}'\nprintf '%s' '{say}'\n",
        calls.display()
    );
    std::fs::write(&path, script).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[test]
fn slurm_writes_an_array_job_and_a_merge_job_and_retries_only_unfinished_shards() {
    let dir = tempfile::tempdir().unwrap();
    let text = SMALL.replace("seeds = [0]", "seeds = [0, 1, 2]");
    let path = write_manifest(dir.path(), "cluster.toml", &text);
    let results = dir.path().join("results");
    let sbatch = fake_slurm_program(dir.path(), "sbatch", "4242");
    let idle = fake_slurm_program(dir.path(), "squeue", "");
    let base = ["slurm", s(&path), "--shards", "3", "--results", s(&results)];
    let with = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        cli(&args)
    };
    // Written only: both scripts, valid bash, one task per shard.
    assert_eq!(with(&["--cpus", "2", "--time", "0:30:00"]), 0);
    let array = results.join("slurm/oclab-small.sbatch");
    let merge = results.join("slurm/oclab-small-merge.sbatch");
    for script in [&array, &merge] {
        let check = Command::new("bash").arg("-n").arg(script).status().unwrap();
        assert!(check.success(), "{}", script.display());
    }
    let text = std::fs::read_to_string(&array).unwrap();
    for line in [
        "#SBATCH --array=1-3",
        "#SBATCH --cpus-per-task=2",
        "#SBATCH --time=0:30:00",
        "--shard \"$SLURM_ARRAY_TASK_ID/3\"",
        "--take-over",
    ] {
        assert!(text.contains(line), "{line} in\n{text}");
    }
    assert!(
        results.join("slurm/logs").is_dir(),
        "Slurm does not create its log folder"
    );
    assert!(
        !dir.path().join("sbatch.calls").exists(),
        "nothing submitted without --submit"
    );

    // Submitted: the array, then the merge after it.
    assert_eq!(with(&["--submit", "--sbatch", s(&sbatch)]), 0);
    let calls = std::fs::read_to_string(dir.path().join("sbatch.calls")).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 2, "{calls:?}");
    assert_eq!(calls[0], format!("--parsable {}", array.display()));
    assert_eq!(
        calls[1],
        format!("--parsable --dependency=afterany:4242 {}", merge.display())
    );

    // Shards 1 and 3 ran their parts of the plan; a retry submits task 2 alone, and none
    // while tasks are queued.
    let plan = results.join("slurm/oclab-small.plan.json");
    assert!(
        text.contains(&format!("--plan {}", plan.display())),
        "{text}"
    );
    let run_shard = |i: usize| {
        let (shard, folder) = (format!("{i}/3"), results.join(format!("shard-{i}-of-3")));
        let args = [
            "run",
            s(&path),
            "--shard",
            &shard,
            "--plan",
            s(&plan),
            "--results",
            s(&folder),
            "-q",
        ];
        assert_eq!(cli(&args), 0);
    };
    run_shard(1);
    run_shard(3);
    let busy = fake_slurm_program(dir.path(), "squeue-busy", "4243_2 RUNNING");
    let retry = ["--retry-failed", "--submit", "--sbatch", s(&sbatch)];
    assert_eq!(with(&[&retry[..], &["--squeue", s(&busy)]].concat()), 2);
    assert_eq!(with(&[&retry[..], &["--squeue", s(&idle)]].concat()), 0);
    let calls = std::fs::read_to_string(dir.path().join("sbatch.calls")).unwrap();
    let last: Vec<&str> = calls.lines().skip(2).collect();
    assert_eq!(
        last[0],
        format!("--parsable --array=2 {}", array.display()),
        "{last:?}"
    );
    // A new submission plans only the runs not finished anywhere: shard 2's two, on two tasks.
    assert_eq!(with(&["--submit", "--sbatch", s(&sbatch)]), 0);
    let calls = std::fs::read_to_string(dir.path().join("sbatch.calls")).unwrap();
    let last: Vec<&str> = calls.lines().skip(4).collect();
    assert_eq!(
        last[0],
        format!("--parsable --array=1,2 {}", array.display()),
        "{last:?}"
    );
    run_shard(1);
    run_shard(2);
    // Everything finished: nothing to retry, nothing to submit.
    assert_eq!(with(&[&retry[..], &["--squeue", s(&idle)]].concat()), 0);
    assert_eq!(with(&["--submit", "--sbatch", s(&sbatch)]), 0);
    let calls = std::fs::read_to_string(dir.path().join("sbatch.calls")).unwrap();
    assert_eq!(calls.lines().count(), 6, "{calls}");
    // A plan for other shards, or without --shard, is refused before anything runs.
    let folder = results.join("elsewhere");
    let bad = [
        "run",
        s(&path),
        "--shard",
        "1/4",
        "--plan",
        s(&plan),
        "--results",
        s(&folder),
        "-q",
    ];
    assert_eq!(cli(&bad), 2);
    assert!(!folder.exists());
    // Bad shard counts are refused.
    let bad = |n: &str| cli(&["slurm", s(&path), "--shards", n, "--results", s(&results)]);
    assert_eq!((bad("0"), bad("7")), (2, 2));
}

#[test]
fn merged_shards_give_the_leaderboard_of_one_local_run() {
    let dir = tempfile::tempdir().unwrap();
    let text = SMALL.replace("seeds = [0]", "seeds = [0, 1, 2]");
    let path = write_manifest(dir.path(), "merged.toml", &text);
    let local = dir.path().join("local");
    assert_eq!(cli(&["run", s(&path), "--results", s(&local), "-q"]), 0);
    let shards: Vec<PathBuf> = (1..=3)
        .map(|i| {
            let results = dir.path().join(format!("shard-{i}"));
            let shard = format!("{i}/3");
            let args = [
                "run",
                s(&path),
                "--shard",
                &shard,
                "--results",
                s(&results),
                "-q",
            ];
            assert_eq!(cli(&args), 0);
            results
        })
        .collect();
    let merged = dir.path().join("merged");
    let merge = |extra: &[&Path]| {
        let mut args = vec!["merge"];
        args.extend(shards.iter().map(|p| s(p)));
        args.extend(extra.iter().map(|p| s(p)));
        args.extend(["--into", s(&merged)]);
        cli(&args)
    };
    assert_eq!(merge(&[]), 0);
    let board = board_without_times(&merged);
    assert!(board.lines().count() == 3, "two methods ranked:\n{board}");
    assert_eq!(board, board_without_times(&local));
    // Every run folder came along: the merged store replays as the local one.
    let store = Store::open(&merged.join("oclab.db")).unwrap();
    let runs = store.list_runs(&RunFilter::default()).unwrap();
    assert_eq!(runs.len(), 6);
    for r in &runs {
        assert!(mcap_path(&merged, &r.key).is_file(), "{}", r.key);
    }
    drop(store);
    // Merging again changes nothing; a missing shard is reported (exit 1), the rest merged.
    let nowhere = dir.path().join("shard-4");
    assert_eq!(merge(&[&nowhere]), 1);
    assert_eq!(board_without_times(&merged), board);
}

/// A URDF of `n` thin rods in a plane, each 1 m and 1 kg, joints about z.
fn planar_arm_urdf(n: usize) -> String {
    let mut text = String::from("<robot name=\"planar\">\n<link name=\"l0\"/>\n");
    for i in 1..=n {
        let at = if i == 1 { 0.0 } else { 1.0 };
        text.push_str(&format!(
            "<joint name=\"j{i}\" type=\"continuous\"><parent link=\"l{}\"/><child link=\"l{i}\"/>\
             <origin xyz=\"{at} 0 0\" rpy=\"0 0 0\"/><axis xyz=\"0 0 1\"/></joint>\n\
             <link name=\"l{i}\"><inertial><origin xyz=\"0.5 0 0\" rpy=\"0 0 0\"/><mass value=\"1\"/>\
             <inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0.0833\" iyz=\"0\" izz=\"0.0833\"/></inertial></link>\n",
            i - 1
        ));
    }
    text.push_str(&format!(
        "<joint name=\"tool\" type=\"fixed\"><parent link=\"l{n}\"/><child link=\"tip\"/>\
         <origin xyz=\"1 0 0\" rpy=\"0 0 0\"/></joint>\n<link name=\"tip\"/>\n</robot>\n"
    ));
    text
}

/// Arms of 5 to 10 joints differentiate in 30 dual directions, whose second-order numbers
/// overflowed a worker thread's default 2 MiB stack: the process aborted (a 5-joint URDF).
#[test]
fn a_six_joint_urdf_arm_runs_on_the_runners_threads() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("six.urdf");
    std::fs::write(&urdf, planar_arm_urdf(6)).unwrap();
    let text = format!(
        "name = \"six\"\n[[env]]\nname = \"arm\"\noptions = {{ urdf = \"{}\" }}\nhorizon = 5\n\n[[method]]\nname = \"oc.ddp\"\n",
        urdf.display()
    );
    let path = write_manifest(dir.path(), "six.toml", &text);
    let results = dir.path().join("results");
    assert_eq!(
        cli(&["run", s(&path), "--results", s(&results), "-q", "-j", "1"]),
        0
    );
    let store = Store::open(&results.join("oclab.db")).unwrap();
    let runs = store.list_runs(&RunFilter::default()).unwrap();
    assert_eq!(runs[0].status, RunStatus::Finished, "{:?}", runs[0].error);
}
