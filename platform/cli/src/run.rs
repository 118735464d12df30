//! `oclab run` and `oclab validate`.

use crate::{registry, Failure};
use oclab_core::manifest;
use oclab_core::runner::{run_manifest, RunOptions};
use oclab_core::shard::{Shard, ShardPlan};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Arguments of `oclab run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The experiment manifest (TOML).
    manifest: PathBuf,
    /// Results folder: the store `oclab.db` and `runs/<run-id>/` go there (default `results`;
    /// with --shard I/N, `results/shard-I-of-N`).
    #[arg(long)]
    results: Option<PathBuf>,
    /// Run only the I-th of N disjoint parts of the manifest's runs (run i of the expanded
    /// list goes to part i mod N + 1), e.g. one task of a scheduler's array job: `--shard 2/8`.
    #[arg(long, value_name = "I/N")]
    shard: Option<Shard>,
    /// With --shard: run the runs this shard plan gives shard I instead of every N-th run (the
    /// plan `oclab slurm` writes, balanced by the runs' expected costs).
    #[arg(long, value_name = "FILE", requires = "shard")]
    plan: Option<PathBuf>,
    /// Take runs this results folder records as `running` in another process, on any host, as
    /// dead and rerun them: for a folder no other process writes, such as a scheduler task's
    /// shard folder after a cancelled task (`oclab slurm` passes it).
    #[arg(long)]
    take_over: bool,
    /// Runs executed in parallel (default: all cores).
    #[arg(long, short)]
    jobs: Option<usize>,
    /// Rerun runs that already finished.
    #[arg(long)]
    force: bool,
    /// No progress bars.
    #[arg(long, short)]
    quiet: bool,
    /// Also write each run's rerun recording, results/runs/<run-id>/run.rrd (see `oclab replay`;
    /// needs a binary built with `--features rerun`).
    #[arg(long)]
    rerun: bool,
    /// Override one setting for this invocation, with the setting paths of `[[sweep]]`:
    /// `LABEL.params.NAME`, `LABEL.options.NAME`, `LABEL.horizon`, `LABEL.dt`, `LABEL.x0`,
    /// `LABEL.integrator` for an env, `LABEL.SETTING` for a method (repeatable; e.g.
    /// `--set pendulum.params.wq=5 --set pdp.ioc.lr=1e-3`). Validated like the manifest and
    /// recorded in each run's settings, so overridden runs get their own keys.
    #[arg(long = "set", value_name = "LABEL.SETTING=VALUE")]
    set: Vec<manifest::Override>,
}

pub fn run(args: RunArgs) -> Result<(), Failure> {
    // Refused before anything runs, not after the runs.
    if args.rerun && !cfg!(feature = "rerun") {
        return Err(crate::replay::not_built("oclab run --rerun"));
    }
    let registry = registry();
    let manifest =
        manifest::load_with(&args.manifest, &registry, &args.set).map_err(Failure::input)?;
    let plan = match &args.plan {
        Some(path) => Some(Arc::new(ShardPlan::load(path).map_err(Failure::input)?)),
        None => None,
    };
    let cancel = Arc::new(AtomicBool::new(false));
    let flag = cancel.clone();
    // First Ctrl-C: stop cleanly, keeping what was logged; second: leave at once.
    let _ = ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!(
            "\ninterrupted: finishing the logs of the running runs (Ctrl-C again to quit now)"
        );
    });
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let opts = RunOptions {
        results: results_folder(args.results.clone(), args.shard),
        jobs,
        force: args.force,
        progress: !args.quiet && std::io::stderr().is_terminal(),
        shard: args.shard,
        take_over: args.take_over,
        plan,
    };
    let report = run_manifest(&manifest, &opts, &cancel).map_err(Failure::input)?;
    if report.stale > 0 {
        eprintln!("note: {} run(s) of a process that stopped before they finished are now marked interrupted", report.stale);
    }
    println!(
        "{}{}: {} finished, {} skipped (already finished), {} failed, {} interrupted{}",
        manifest.name,
        args.shard
            .map_or(String::new(), |s| format!(" (shard {s})")),
        report.finished,
        report.skipped,
        report.failed.len(),
        report.interrupted,
        if report.not_started > 0 {
            format!(", {} not started", report.not_started)
        } else {
            String::new()
        }
    );
    if report.elsewhere > 0 {
        println!(
            "  {} run(s) left to another `oclab run` that is running them on this results folder; run this again when it is done to pick up any it did not finish",
            report.elsewhere
        );
    }
    for (id, env, method, seed, error) in &report.failed {
        println!("  failed {id} {env} × {method} seed {seed}: {error}");
    }
    #[cfg(feature = "rerun")]
    if args.rerun {
        let n = crate::replay::after_run(&manifest, &registry, &opts.results);
        println!(
            "rerun: {n} recording(s) written ({}/runs/<run-id>/run.rrd; view one with `rerun FILE`)",
            opts.results.display()
        );
    }
    println!(
        "results in {} (see `oclab runs --results {}`)",
        opts.results.display(),
        opts.results.display()
    );
    if report.failed.is_empty() && report.interrupted == 0 && report.not_started == 0 {
        Ok(())
    } else {
        Err(Failure::runs(""))
    }
}

/// The results folder: `given`, else `results`, or `results/shard-I-of-N` for a shard (its
/// own folder, so that shards on a shared file system never write one store).
fn results_folder(given: Option<PathBuf>, shard: Option<Shard>) -> PathBuf {
    given.unwrap_or_else(|| match shard {
        Some(s) => PathBuf::from(format!("results/shard-{}-of-{}", s.index, s.count)),
        None => PathBuf::from("results"),
    })
}

pub fn validate(files: &[PathBuf]) -> Result<(), Failure> {
    let registry = registry();
    let mut bad = 0;
    for f in files {
        match manifest::load(f, &registry) {
            Ok(m) => println!(
                "{}: ok — experiment `{}`, {} runs",
                f.display(),
                m.name,
                m.runs.len()
            ),
            Err(errors) => {
                bad += 1;
                eprintln!("{errors}");
            }
        }
    }
    if bad == 0 {
        Ok(())
    } else {
        Err(Failure::input(""))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_shard_without_results_gets_its_own_folder() {
        let shard = "2/8".parse().ok();
        assert_eq!(
            results_folder(None, shard),
            Path::new("results/shard-2-of-8")
        );
        assert_eq!(results_folder(None, None), Path::new("results"));
        let given = PathBuf::from("/scratch/r");
        assert_eq!(results_folder(Some(given.clone()), shard), given);
    }
}
