//! `oclab runs`, `oclab show`, `oclab export`: reading the store.

use crate::Failure;
use oclab_core::identity::run_id;
use oclab_core::manifest::leaderboard_of;
use oclab_core::store::{RunFilter, RunRow, RunStatus, Store};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `oclab runs`.
#[derive(clap::Args)]
pub struct RunsArgs {
    /// Only runs of this experiment.
    #[arg(long, short)]
    experiment: Option<String>,
    /// Only runs with this status: running, finished, failed or interrupted.
    #[arg(long, short)]
    status: Option<RunStatus>,
    /// Only runs of this environment (label).
    #[arg(long)]
    env: Option<String>,
    /// Only runs of this method (label).
    #[arg(long)]
    method: Option<String>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

/// Arguments of `oclab show`.
#[derive(clap::Args)]
pub struct ShowArgs {
    /// Run id (any unique prefix of at least 4 characters).
    run: String,
    /// Results folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

/// Output formats of `oclab export`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    /// One row per metric value.
    Csv,
    /// One object per run.
    Json,
}

/// Arguments of `oclab export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// A run id (prefix) or an experiment name.
    target: String,
    /// Output format.
    #[arg(long, value_enum, default_value = "csv")]
    format: Format,
    /// Write to this file instead of standard output.
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

/// Opens an existing store and marks runs of killed processes as interrupted; a store this
/// user cannot write (a shared or archived results folder) is opened read-only, as is.
pub fn open_store(results: &Path) -> Result<Store, Failure> {
    let path = results.join("oclab.db");
    if !path.exists() {
        return Err(Failure::input(format!(
            "no store at {}; run `oclab run MANIFEST` first, or pass --results DIR",
            path.display()
        )));
    }
    let store = match Store::open(&path) {
        Ok(store) => store,
        Err(e) => match Store::open_read_only(&path) {
            Ok(store) => {
                eprintln!("note: {} opened read-only ({e})", path.display());
                return Ok(store);
            }
            Err(_) => return Err(Failure::input(e)),
        },
    };
    if let Ok(n) = store.mark_stale_runs() {
        if n > 0 {
            eprintln!("note: {n} run(s) of a process that stopped before they finished are now marked interrupted");
        }
    }
    Ok(store)
}

pub fn runs(args: RunsArgs) -> Result<(), Failure> {
    let store = open_store(&args.results)?;
    let filter = RunFilter {
        experiment: args.experiment,
        status: args.status,
        env: args.env,
        method: args.method,
    };
    let rows = store.list_runs(&filter).map_err(Failure::input)?;
    if rows.is_empty() {
        println!("no runs match");
        return Ok(());
    }
    println!(
        "{:<12}  {:<18} {:<14} {:<16} {:>4}  {:<11} {:>8}  metric",
        "run", "experiment", "env", "method", "seed", "status", "wall s"
    );
    for r in &rows {
        let metric = headline_metric(&store, r);
        println!(
            "{:<12}  {:<18} {:<14} {:<16} {:>4}  {:<11} {:>8}  {}",
            run_id(&r.key),
            r.experiment,
            r.env,
            r.method,
            r.seed,
            r.status.as_str(),
            r.wall_s.map_or("-".into(), |w| format!("{w:.2}")),
            metric
        );
    }
    Ok(())
}

/// `metric = value` for the experiment's leaderboard metric, if the run logged it.
fn headline_metric(store: &Store, run: &RunRow) -> String {
    let Ok(Some(exp)) = store.experiment(&run.experiment) else {
        return String::new();
    };
    let Some((metric, _)) = leaderboard_of(&exp.manifest_text) else {
        return String::new();
    };
    let finals = store.final_metrics(&run.key).unwrap_or_default();
    match finals.iter().find(|(n, _, _)| *n == metric) {
        Some((_, v, _)) => format!("{metric} = {v:.6e}"),
        None => match &run.error {
            Some(e) => format!("error: {}", e.chars().take(60).collect::<String>()),
            None => String::new(),
        },
    }
}

pub fn show(args: ShowArgs) -> Result<(), Failure> {
    let store = open_store(&args.results)?;
    let run = store.find_run(&args.run).map_err(Failure::input)?;
    println!("run {}  ({})", run_id(&run.key), run.key);
    println!(
        "  experiment {}  env {}  method {}  seed {}",
        run.experiment, run.env, run.method, run.seed
    );
    println!(
        "  status {}{}",
        run.status.as_str(),
        run.error
            .as_ref()
            .map_or(String::new(), |e| format!(": {e}"))
    );
    if let Some(reason) = &run.stop_reason {
        println!("  stopped: {reason}");
    }
    let settings: serde_json::Value = serde_json::from_str(&run.settings_json).unwrap_or_default();
    if let Some(overrides) = settings["overrides"].as_array() {
        let list: Vec<&str> = overrides.iter().filter_map(|o| o.as_str()).collect();
        println!("  overridden on the command line: {}", list.join(", "));
    }
    println!(
        "  wall {}  code {}  host {}",
        run.wall_s.map_or("-".into(), |w| format!("{w:.3} s")),
        run.code_version,
        run.host
    );
    let params = store.params(&run.key).map_err(Failure::input)?;
    if !params.is_empty() {
        println!("parameters:");
        for (kind, name, value) in params {
            println!("  {:<8} {:<12} {value}", kind.as_str(), name);
        }
    }
    let finals = store.final_metrics(&run.key).map_err(Failure::input)?;
    if !finals.is_empty() {
        println!("final metrics (value at the last step):");
        for (name, value, step) in finals {
            println!("  {name:<28} {value:<14.8e} (step {step})");
        }
    }
    let artifacts = store.artifacts(&run.key).map_err(Failure::input)?;
    if !artifacts.is_empty() {
        println!("artifacts (under {}):", args.results.display());
        for a in artifacts {
            println!(
                "  {:<14} {}  {} bytes  sha256 {}",
                a.kind,
                a.rel_path,
                a.bytes,
                &a.sha256[..16.min(a.sha256.len())]
            );
        }
    }
    println!("settings:\n{}", run.settings_json);
    Ok(())
}

pub fn export(args: ExportArgs) -> Result<(), Failure> {
    let store = open_store(&args.results)?;
    let runs = if store
        .experiment(&args.target)
        .map_err(Failure::input)?
        .is_some()
    {
        let filter = RunFilter {
            experiment: Some(args.target.clone()),
            ..RunFilter::default()
        };
        store.list_runs(&filter).map_err(Failure::input)?
    } else {
        vec![store.find_run(&args.target).map_err(|e| {
            Failure::input(format!(
                "`{}` is no experiment, and as a run id: {e}",
                args.target
            ))
        })?]
    };
    let mut out: Box<dyn Write> = match &args.out {
        Some(p) => Box::new(
            std::fs::File::create(p)
                .map_err(|e| Failure::input(format!("{}: {e}", p.display())))?,
        ),
        None => Box::new(std::io::stdout().lock()),
    };
    let io = |e: std::io::Error| Failure::runs(format!("writing the export: {e}"));
    match args.format {
        Format::Csv => {
            writeln!(
                out,
                "run,experiment,env,method,seed,status,metric,step,value,wall_s"
            )
            .map_err(io)?;
            for r in &runs {
                for m in store.metrics(&r.key, None).map_err(Failure::input)? {
                    writeln!(
                        out,
                        "{},{},{},{},{},{},{},{},{},{}",
                        run_id(&r.key),
                        csv(&r.experiment),
                        csv(&r.env),
                        csv(&r.method),
                        r.seed,
                        r.status.as_str(),
                        csv(&m.name),
                        m.step,
                        m.value,
                        m.wall_s
                    )
                    .map_err(io)?;
                }
            }
        }
        Format::Json => {
            let mut all = Vec::new();
            for r in &runs {
                let metrics = store.metrics(&r.key, None).map_err(Failure::input)?;
                all.push(serde_json::json!({
                    "run": run_id(&r.key), "key": r.key, "experiment": r.experiment, "env": r.env,
                    "method": r.method, "seed": r.seed, "status": r.status.as_str(), "error": r.error,
                    "stop_reason": r.stop_reason,
                    "metrics": metrics,
                }));
            }
            serde_json::to_writer_pretty(&mut out, &all)
                .map_err(|e| Failure::runs(e.to_string()))?;
            writeln!(out).map_err(io)?;
        }
    }
    Ok(())
}

fn csv(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
