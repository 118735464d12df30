//! `oclab leaderboard`, `oclab dashboard`, `oclab plot`: comparing runs from the store.

use crate::inspect::open_store;
use crate::Failure;
use oclab_core::dashboard::{leaderboard_page, run_metric_svg, write_site};
use oclab_core::identity::run_id;
use oclab_core::leaderboard::{
    leaderboards, render_csv, render_text, series, GroupBy, LeaderboardOptions,
};
use oclab_core::manifest::leaderboard_of;
use std::io::Write;
use std::path::PathBuf;

/// Output formats of `oclab leaderboard`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum BoardFormat {
    /// Aligned text tables.
    Table,
    /// One row per entry.
    Csv,
    /// Everything, including each run.
    Json,
    /// A self-contained HTML page with the tables.
    Html,
}

/// Grouping of `oclab leaderboard`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum By {
    /// A table per environment, its methods ranked.
    Env,
    /// A table per method, a row per environment (with the method's rank there).
    Method,
}

/// Arguments of `oclab leaderboard`.
#[derive(clap::Args)]
pub struct LeaderboardArgs {
    /// Only this experiment (default: every experiment in the store).
    experiment: Option<String>,
    /// Rank by this metric's final value instead of the manifest's `[leaderboard] metric`.
    #[arg(long, short)]
    metric: Option<String>,
    /// With --metric: larger values are better (default: lower is better, or the manifest's
    /// choice for its own metric).
    #[arg(long)]
    higher_is_better: bool,
    /// Group the tables by environment or by method.
    #[arg(long, value_enum, default_value = "env")]
    by: By,
    /// Output format.
    #[arg(long, short, value_enum, default_value = "table")]
    format: BoardFormat,
    /// Write to this file instead of standard output.
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

/// Arguments of `oclab dashboard`.
#[derive(clap::Args)]
pub struct DashboardArgs {
    /// Folder of the site (created if missing; its pages are overwritten).
    #[arg(long, short, default_value = "dashboards/site")]
    out: PathBuf,
    /// Results folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

/// Arguments of `oclab plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    /// Run id (any unique prefix of at least 4 characters).
    run: String,
    /// The metric (default: `loss` if the run logged it, else the experiment's ranking metric).
    #[arg(long, short)]
    metric: Option<String>,
    /// The SVG file (default: results/runs/<run-id>/<metric>.svg).
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

fn write_out(out: &Option<PathBuf>, text: &str) -> Result<(), Failure> {
    match out {
        Some(p) => std::fs::write(p, text)
            .map_err(|e| Failure::input(format!("cannot write {}: {e}", p.display()))),
        None => {
            let mut stdout = std::io::stdout().lock();
            stdout
                .write_all(text.as_bytes())
                .and_then(|_| stdout.flush())
                .map_err(|e| Failure::runs(format!("writing the leaderboard: {e}")))
        }
    }
}

pub fn leaderboard(args: LeaderboardArgs) -> Result<(), Failure> {
    let store = open_store(&args.results)?;
    if args.higher_is_better && args.metric.is_none() {
        return Err(Failure::input(
            "--higher-is-better goes with --metric M (the manifest's metric has its own direction)",
        ));
    }
    let opts = LeaderboardOptions {
        experiment: args.experiment.clone(),
        metric: args.metric.clone(),
        lower_is_better: args.higher_is_better.then_some(false),
        by: match args.by {
            By::Env => GroupBy::Env,
            By::Method => GroupBy::Method,
        },
    };
    let boards = leaderboards(&store, &opts).map_err(Failure::input)?;
    if boards.is_empty() {
        eprintln!("no experiments in the store yet: run `oclab run MANIFEST` first");
    }
    let text = match args.format {
        BoardFormat::Table => render_text(&boards),
        BoardFormat::Csv => render_csv(&boards),
        BoardFormat::Json => {
            let mut s =
                serde_json::to_string_pretty(&boards).map_err(|e| Failure::runs(e.to_string()))?;
            s.push('\n');
            s
        }
        BoardFormat::Html => leaderboard_page(&boards),
    };
    write_out(&args.out, &text)
}

pub fn dashboard(args: DashboardArgs) -> Result<(), Failure> {
    let store = open_store(&args.results)?;
    let report = write_site(&store, &args.out).map_err(Failure::input)?;
    println!(
        "dashboard: {} experiment page(s), {} plot(s) in {}",
        report.pages.len(),
        report.plots,
        args.out.display()
    );
    println!("open {} in a browser", report.index.display());
    Ok(())
}

pub fn plot(args: PlotArgs) -> Result<(), Failure> {
    let store = open_store(&args.results)?;
    let run = store.find_run(&args.run).map_err(Failure::input)?;
    let names = store.metric_names(&run.key).map_err(Failure::input)?;
    let metric = match args.metric {
        Some(m) => m,
        None if names.iter().any(|n| n == "loss") => "loss".into(),
        None => store
            .experiment(&run.experiment)
            .ok()
            .flatten()
            .and_then(|e| leaderboard_of(&e.manifest_text))
            .map(|(m, _)| m)
            .unwrap_or_else(|| "loss".into()),
    };
    if !names.contains(&metric) {
        return Err(Failure::input(format!(
            "run {} logged no metric `{metric}`{}; it has: {}",
            run_id(&run.key),
            oclab_core::suggest::did_you_mean(&metric, names.iter().map(String::as_str)),
            if names.is_empty() {
                "none".into()
            } else {
                names.join(", ")
            }
        )));
    }
    let points = series(&store, &run.key, &metric).map_err(Failure::input)?;
    if points.is_empty() {
        return Err(Failure::input(format!(
            "metric `{metric}` of run {} has no finite value to plot",
            run_id(&run.key)
        )));
    }
    let title = format!(
        "{metric} — {} × {}, seed {} ({})",
        run.env,
        run.method,
        run.seed,
        run_id(&run.key)
    );
    let svg = run_metric_svg(&title, &metric, &points).map_err(Failure::runs)?;
    let out = args.out.unwrap_or_else(|| {
        args.results
            .join("runs")
            .join(run_id(&run.key))
            .join(format!("{}.svg", metric.replace('/', "_")))
    });
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::input(format!("cannot create {}: {e}", dir.display())))?;
    }
    std::fs::write(&out, svg)
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", out.display())))?;
    println!(
        "wrote {} ({} points of `{metric}`)",
        out.display(),
        points.len()
    );
    Ok(())
}
