//! `oclab`: the command line. It only wires the library crates together: parsing arguments,
//! printing tables, and mapping outcomes to exit codes (0 ok, 1 run failures, 2 bad input).
//! It is a library so that tests drive it exactly as the binary does ([`run`]).

mod inspect;
mod leaderboard;
mod merge;
mod play;
mod plugins;
mod replay;
mod run;
mod slurm;
mod solve;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::ffi::OsString;
use std::path::PathBuf;

/// oclab: control-induced robot learning — run experiment manifests, compare methods.
#[derive(Parser)]
#[command(name = "oclab", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run every environment × method × seed × sweep combination of a manifest.
    ///
    /// Runs already finished in the store are skipped (use --force to rerun them).
    ///
    /// Example: oclab run experiments/quickstart.toml --jobs 2
    Run(run::RunArgs),
    /// Merge results folders (the shards of `oclab run --shard I/N`) into one store.
    ///
    /// Runs are matched by key: missing ones are copied with their run folders, unfinished
    /// ones replaced by finished ones; a run finished in two folders with different results
    /// is reported, never overwritten. Merging twice changes nothing. Exit code 1 when a run
    /// conflicts or did not finish in its shard.
    ///
    /// Example: oclab merge results/shard-*-of-4 --into results
    Merge(merge::MergeArgs),
    /// Run a manifest on a Slurm cluster: an array job of N shards and a merge job after it.
    ///
    /// Plans the runs not finished in RESULTS or its shard folders yet, in N parts balanced by
    /// their expected times (RESULTS/slurm/oclab-NAME.plan.json), and writes
    /// RESULTS/slurm/oclab-NAME.sbatch (task I: `oclab run FILE --shard I/N --plan PLAN` into
    /// RESULTS/shard-I-of-N) and oclab-NAME-merge.sbatch (`oclab merge` of the shards into
    /// RESULTS, then the leaderboard); --submit submits both, the merge after every task.
    /// --retry-failed submits again only the shards of the plan whose runs did not all finish.
    ///
    /// Example: oclab slurm experiments/sweeps/pendulum_random.toml --shards 8 --cpus 4 --time 1:00:00 --submit
    Slurm(slurm::SlurmArgs),
    /// Check manifests without running them; reports every error with file, line and field.
    ///
    /// Example: oclab validate experiments/*.toml
    Validate {
        /// Manifest files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// List the environment and method plugins, or show one in full.
    ///
    /// Example: oclab plugins cartpole
    Plugins {
        /// A plugin name, for its full description.
        name: Option<String>,
    },
    /// List runs with their status and final metrics.
    ///
    /// Example: oclab runs --experiment quickstart --status failed
    Runs(inspect::RunsArgs),
    /// Show one run: settings, parameters, final metrics, artifacts.
    ///
    /// Example: oclab show 3fa2c1 (any unique prefix of the run id)
    Show(inspect::ShowArgs),
    /// Export the metrics of a run or of a whole experiment as CSV or JSON.
    ///
    /// Example: oclab export quickstart --format csv > quickstart.csv
    Export(inspect::ExportArgs),
    /// Solve an environment's optimal-control problem once and print the result.
    ///
    /// Example: oclab solve pendulum --param wq=5 --x0 1,0 --horizon 30 --json
    Solve(solve::SolveArgs),
    /// Rank the methods of each experiment and environment by the manifest's metric.
    ///
    /// Per method: the final value's mean ± std, median and best over seeds, runs with a value out of
    /// the seeds asked for (failed, interrupted and missing runs are counted, never averaged
    /// in), wall time per iteration. `=2` marks a tie.
    ///
    /// Example: oclab leaderboard quickstart --format table
    Leaderboard(leaderboard::LeaderboardArgs),
    /// Write the static HTML dashboard: experiments, leaderboards and plots (no server).
    ///
    /// Example: oclab dashboard --out dashboards/site, then open dashboards/site/index.html
    Dashboard(leaderboard::DashboardArgs),
    /// Plot one metric of a run over iterations as an SVG file.
    ///
    /// Example: oclab plot 37f0 --metric loss --out loss.svg
    Plot(leaderboard::PlotArgs),
    /// Build a run's rerun recording (.rrd) from its MCAP log; --spawn opens the viewer.
    ///
    /// The recording holds the 3-D scene, demonstrations and learned trajectories (time line
    /// `step`), iterates (time line `iteration`) and every metric; entity paths are listed in
    /// platform/viz/README.md. The viewer: pip install rerun-sdk==0.36.3. Needs a binary built
    /// with the `rerun` feature: cargo run --release --features rerun -- replay …
    ///
    /// Example: oclab replay 37f0 --spawn
    Replay(replay::ReplayArgs),
    /// Play a human–robot game of thesis §5.6: correct the robot's motion with key strokes
    /// until it learns a cost that clears the obstacles and passes the gates.
    ///
    /// Every round is a run of experiments/corrections/game_<GAME>.toml in the results folder
    /// (oclab runs, oclab replay); --script replays a recorded game.
    ///
    /// Example: oclab play arm
    Play(play::PlayArgs),
}

/// A failure to report: message and exit code.
#[derive(Debug)]
pub struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    /// Bad input (exit code 2).
    pub fn input(message: impl std::fmt::Display) -> Self {
        Self {
            code: 2,
            message: message.to_string(),
        }
    }
    /// Some runs failed (exit code 1).
    pub fn runs(message: impl std::fmt::Display) -> Self {
        Self {
            code: 1,
            message: message.to_string(),
        }
    }
}

/// Every plugin this binary is built with.
pub fn registry() -> oclab_core::Registry {
    let mut registry = oclab_core::Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    oclab_example_plugin::register(&mut registry);
    registry
}

/// Runs the command line `args` (the first is the program name) and returns the exit code.
pub fn run(args: impl IntoIterator<Item = impl Into<OsString> + Clone>) -> u8 {
    // The key maps of `oclab play --help` come from the method's tables.
    let command = Cli::command().mut_subcommand("play", |c| c.after_help(play::keys_help()));
    let cli = match command
        .try_get_matches_from(args)
        .and_then(|m| Cli::from_arg_matches(&m))
    {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    let result = match cli.command {
        Command::Run(args) => run::run(args),
        Command::Merge(args) => merge::merge(args),
        Command::Slurm(args) => slurm::slurm(args),
        Command::Validate { files } => run::validate(&files),
        Command::Plugins { name } => plugins::show(name.as_deref()),
        Command::Runs(args) => inspect::runs(args),
        Command::Show(args) => inspect::show(args),
        Command::Export(args) => inspect::export(args),
        Command::Solve(args) => solve::solve(args),
        Command::Leaderboard(args) => leaderboard::leaderboard(args),
        Command::Dashboard(args) => leaderboard::dashboard(args),
        Command::Plot(args) => leaderboard::plot(args),
        Command::Replay(args) => replay::replay(args),
        Command::Play(args) => play::play(args),
    };
    match result {
        Ok(()) => 0,
        Err(f) => {
            if !f.message.is_empty() {
                eprintln!("{}", f.message);
            }
            f.code
        }
    }
}
