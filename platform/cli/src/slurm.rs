//! `oclab slurm`: a manifest as a Slurm array job of shards and a merge job after it.

use crate::{registry, Failure};
use oclab_core::manifest;
use oclab_core::shard::ShardPlan;
use oclab_core::slurm::{make_plan, shard_progress, SlurmJob};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Arguments of `oclab slurm`.
#[derive(clap::Args)]
pub struct SlurmArgs {
    /// The experiment manifest (TOML).
    manifest: PathBuf,
    /// Number of shards: array tasks, each `oclab run --shard I/N` into RESULTS/shard-I-of-N.
    #[arg(long, value_name = "N")]
    shards: usize,
    /// Results folder on the shared file system: the shards' folders go in it, the merge
    /// fills its store, the scripts and logs go to RESULTS/slurm/.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// Slurm partition of the jobs.
    #[arg(long, value_name = "P")]
    partition: Option<String>,
    /// Time limit of each task, in Slurm's format (`30`, `2:00:00`, `1-0`).
    #[arg(long, value_name = "T")]
    time: Option<String>,
    /// CPUs per task; each task runs that many runs at once.
    #[arg(long, value_name = "C", default_value_t = 1)]
    cpus: usize,
    /// Memory of each task (`4G`).
    #[arg(long, value_name = "M")]
    mem: Option<String>,
    /// Override one setting in every task, as `oclab run --set` does (repeatable).
    #[arg(long = "set", value_name = "LABEL.SETTING=VALUE")]
    set: Vec<manifest::Override>,
    /// Submit the scripts with sbatch (otherwise they are only written).
    #[arg(long)]
    submit: bool,
    /// Only the shards whose runs did not all finish (failed, cancelled, never started).
    #[arg(long)]
    retry_failed: bool,
    /// The oclab binary the tasks run (default: this one).
    #[arg(long, value_name = "PATH")]
    oclab: Option<PathBuf>,
    /// The sbatch program to call (a site's wrapper, say).
    #[arg(long, value_name = "PROGRAM", default_value = "sbatch")]
    sbatch: PathBuf,
    /// The squeue program to ask whether tasks of the job are still queued or running.
    #[arg(long, value_name = "PROGRAM", default_value = "squeue")]
    squeue: PathBuf,
}

pub fn slurm(args: SlurmArgs) -> Result<(), Failure> {
    let registry = registry();
    let manifest =
        manifest::load_with(&args.manifest, &registry, &args.set).map_err(Failure::input)?;
    let runs = manifest.runs.len();
    if args.shards == 0 || args.shards > runs {
        return Err(Failure::input(format!(
            "--shards {}: the manifest has {runs} run(s); give 1 ≤ N ≤ {runs}",
            args.shards
        )));
    }
    let absolute = |p: &Path, what: &str| -> Result<PathBuf, Failure> {
        std::path::absolute(p).map_err(|e| Failure::input(format!("{what} {}: {e}", p.display())))
    };
    std::fs::create_dir_all(&args.results)
        .map_err(|e| Failure::input(format!("results folder {}: {e}", args.results.display())))?;
    let oclab = match &args.oclab {
        Some(p) => absolute(p, "--oclab")?,
        None => std::env::current_exe().map_err(|e| {
            Failure::input(format!(
                "cannot tell this binary's path ({e}): give --oclab PATH"
            ))
        })?,
    };
    let job = SlurmJob {
        experiment: manifest.name.clone(),
        manifest: absolute(&args.manifest, "manifest")?,
        overrides: args
            .set
            .iter()
            .map(|o| format!("{}={}", o.path, o.value))
            .collect(),
        shards: args.shards,
        results: absolute(&args.results, "results folder")?,
        oclab,
        workdir: absolute(Path::new("."), "working directory")?,
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus: args.cpus.max(1),
        mem: args.mem.clone(),
    };
    // Which array indices to submit: the shards with runs to do (none: nothing to submit).
    let todo = match args.retry_failed {
        true => retry_plan(&job)?,
        false => new_plan(&manifest, &job)?,
    };
    let Some((plan, indices)) = todo else {
        return Ok(());
    };
    let planned = planned_shards(&plan);
    let all = indices.len() == job.shards;
    let (array, merge) = job
        .write_scripts(&planned)
        .map_err(|e| Failure::input(format!("cannot write the scripts: {e}")))?;
    println!("wrote {} and {}", array.display(), merge.display());
    let list: Vec<String> = indices.iter().map(usize::to_string).collect();
    let array_flag = (!all).then(|| format!("--array={}", list.join(",")));
    if !args.submit {
        println!(
            "submit them with the same `oclab slurm` and --submit, or by hand:\n  id=$(sbatch --parsable{} {})\n  sbatch --dependency=afterany:$id {}",
            array_flag.as_ref().map_or(String::new(), |f| format!(" {f}")),
            array.display(),
            merge.display()
        );
        return Ok(());
    }
    if args.retry_failed {
        refuse_if_queued(&args.squeue, &job.job_name())?;
    }
    let mut first = vec!["--parsable".to_string()];
    first.extend(array_flag);
    first.push(array.display().to_string());
    let array_id = sbatch(&args.sbatch, &first)?;
    let after = format!("--dependency=afterany:{array_id}");
    let merge_id = sbatch(
        &args.sbatch,
        &["--parsable".into(), after, merge.display().to_string()],
    )?;
    let tasks = match all {
        true => format!("1-{}", job.shards),
        false => list.join(","),
    };
    println!("submitted array job {array_id} (tasks {tasks} of {}) and merge job {merge_id} (starts when every task has ended)", job.shards);
    println!("  follow:      squeue -j {array_id},{merge_id}");
    println!("  afterwards:  sacct -j {array_id},{merge_id} --format=JobID,JobName,State,Elapsed,ExitCode");
    println!("  logs:        {}", job.folder().join("logs").display());
    println!(
        "  merged:      {} (store), {} (leaderboard; or `oclab leaderboard {} --results {}`)",
        job.results.join("oclab.db").display(),
        job.leaderboard_path().display(),
        job.experiment,
        job.results.display()
    );
    println!(
        "  if a task fails or is cancelled, the merge job says so; then: {}",
        job.retry_command()
    );
    Ok(())
}

/// The saved plan and the shards of it whose runs did not all finish, each listed with its
/// unfinished runs; `None` when every shard finished.
fn retry_plan(job: &SlurmJob) -> Result<Option<(ShardPlan, Vec<usize>)>, Failure> {
    let plan = ShardPlan::load(&job.plan_path()).map_err(|e| {
        Failure::input(format!(
            "{e}; nothing was submitted from here before (submit without --retry-failed first)"
        ))
    })?;
    if plan.parts.len() != job.shards || plan.experiment != job.experiment {
        return Err(Failure::input(format!(
            "{} is a plan of {} shards for `{}`; retry with --shards {}",
            job.plan_path().display(),
            plan.parts.len(),
            plan.experiment,
            plan.parts.len()
        )));
    }
    let progress = shard_progress(&plan, job).map_err(Failure::input)?;
    let mut again = Vec::new();
    for p in progress.iter().filter(|p| !p.done()) {
        again.push(p.shard.index);
        let what: Vec<String> = p
            .unfinished
            .iter()
            .map(|(status, n)| format!("{n} {}", status.map_or("not started", |s| s.as_str())))
            .collect();
        println!(
            "shard {}: {} of {} runs finished ({})",
            p.shard,
            p.finished,
            p.runs,
            what.join(", ")
        );
    }
    if again.is_empty() {
        println!(
            "every shard finished its runs: nothing to retry (merge them with `{} merge {}/shard-*-of-{} --into {}`)",
            job.oclab.display(),
            job.results.display(),
            job.shards,
            job.results.display()
        );
        return Ok(None);
    }
    Ok(Some((plan, again)))
}

/// A new plan of the runs not finished anywhere yet, saved for the tasks, and its shards with
/// runs; `None` when every run finished already.
fn new_plan(
    manifest: &manifest::Manifest,
    job: &SlurmJob,
) -> Result<Option<(ShardPlan, Vec<usize>)>, Failure> {
    let (plan, done) = make_plan(manifest, job).map_err(Failure::input)?;
    let todo: usize = plan.parts.iter().map(Vec::len).sum();
    if todo == 0 {
        println!(
            "all {} runs finished in {} or its shard folders already: nothing to submit (see `oclab leaderboard {} --results {}`)",
            manifest.runs.len(),
            job.results.display(),
            job.experiment,
            job.results.display()
        );
        return Ok(None);
    }
    std::fs::create_dir_all(job.folder())
        .and_then(|()| plan.save(&job.plan_path()))
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", job.plan_path().display())))?;
    let loads = plan.loads();
    let (lo, hi) = loads.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), &l| {
        (lo.min(l), hi.max(l))
    });
    println!(
        "plan: {todo} run(s) in {} shards{}, expected {lo:.1}–{hi:.1} s of work per shard (from the wall times of finished runs; 1 s per run where none are known) → {}",
        job.shards,
        match done {
            0 => String::new(),
            n => format!(" ({n} finished before, left out)"),
        },
        job.plan_path().display()
    );
    let nonempty = planned_shards(&plan);
    Ok(Some((plan, nonempty)))
}

/// The shards (1-based) the plan gives runs.
fn planned_shards(plan: &ShardPlan) -> Vec<usize> {
    (1..=plan.parts.len())
        .filter(|&i| !plan.parts[i - 1].is_empty())
        .collect()
}

/// Runs `sbatch ARGS` and returns the job id it printed (`--parsable`: `ID[;CLUSTER]`).
fn sbatch(program: &Path, args: &[String]) -> Result<String, Failure> {
    let out = Command::new(program).args(args).output().map_err(|e| {
        Failure::input(format!(
            "cannot run {} ({e}): is this a Slurm login node? Without --submit the scripts are only written",
            program.display()
        ))
    })?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if !out.status.success() || id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(Failure::input(format!(
            "{} {} failed ({}): {}{}",
            program.display(),
            args.join(" "),
            out.status,
            stdout.trim(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    Ok(id)
}

/// A retry must not start a second task on a shard folder a task still writes.
fn refuse_if_queued(squeue: &Path, name: &str) -> Result<(), Failure> {
    let out = Command::new(squeue)
        .args(["--noheader", "--format=%i %T", &format!("--name={name}")])
        .output()
        .map_err(|e| {
            Failure::input(format!(
                "cannot run {} ({e}) to check that no task of {name} still runs",
                squeue.display()
            ))
        })?;
    let listed = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(Failure::input(format!(
            "{} failed: {}",
            squeue.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    if !listed.trim().is_empty() {
        return Err(Failure::input(format!(
            "jobs named {name} are still queued or running:\n{}\nwait for them (squeue --name={name}) or cancel them (scancel --name={name}), then retry",
            listed.trim_end()
        )));
    }
    Ok(())
}
