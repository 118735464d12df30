//! Expands a manifest into runs and executes them on a thread pool: resume, progress bars,
//! failure isolation and Ctrl-C.

use crate::context::MethodError;
use crate::context::{record, RunContext};
use crate::data;
use crate::identity::{run_id, CODE_VERSION};
use crate::manifest::{Manifest, RunSpec};
use crate::plugin::Task;
use crate::shard::{Shard, ShardPlan};
use crate::store::{
    host_name, sha256_file, Claim, NewRun, ParamKind, RunStatus, Store, StoreError,
};
use crate::trajlog::{Channel, TrajMeta, TrajectoryWriter};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// How to run a manifest.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Results folder (holds `oclab.db` and `runs/`).
    pub results: PathBuf,
    /// Worker threads.
    pub jobs: usize,
    /// Rerun runs that already finished.
    pub force: bool,
    /// Draw progress bars (off in tests and when stderr is not a terminal).
    pub progress: bool,
    /// Run only this shard's part of the run list (`oclab run --shard I/N`); `None`: all.
    pub shard: Option<Shard>,
    /// Run only the runs this plan gives `shard` (`oclab run --plan FILE`); needs `shard`.
    pub plan: Option<Arc<ShardPlan>>,
    /// Take runs left `running` by any other process, on any host, as dead
    /// ([`Store::take_over_runs`]): for a folder only this process writes.
    pub take_over: bool,
}

/// What happened to the runs of a manifest.
#[derive(Clone, Debug, Default)]
pub struct RunReport {
    /// Runs that finished now.
    pub finished: usize,
    /// Runs skipped because they had finished before.
    pub skipped: usize,
    /// Runs that failed: (run id, env, method, seed, error).
    pub failed: Vec<(String, String, String, u64, String)>,
    /// Runs stopped by Ctrl-C.
    pub interrupted: usize,
    /// Runs never started because of Ctrl-C.
    pub not_started: usize,
    /// Runs found `running` from a killed process and marked interrupted.
    pub stale: usize,
    /// Runs left alone because another live process is running them.
    pub elsewhere: usize,
}

/// A problem with the results folder or store, before any run started.
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    /// Another manifest already recorded an experiment of this name in the results folder.
    #[error(
        "experiment `{name}` in {results} comes from {other}, not from {this}; two manifests of one name would mix their runs on one leaderboard. Give this manifest another `name`, or run it with another --results DIR",
        results = results.display(),
        other = other.display(),
        this = this.display()
    )]
    NameTaken {
        /// The experiment name.
        name: String,
        /// The results folder.
        results: PathBuf,
        /// The manifest recorded for it.
        other: PathBuf,
        /// The manifest given now.
        this: PathBuf,
    },
    /// The results folder cannot be created or written.
    #[error("results folder {path}: {reason}; choose another with --results DIR")]
    Results {
        /// The folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A shard plan that does not fit the run (`oclab run --plan`).
    #[error("{0}")]
    Plan(String),
    /// The store could not be opened or written.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// The manifest recorded for an experiment (`recorded`, as stored), if it is another file that
/// still exists than `this` (canonical). A recorded path that no longer resolves (the file
/// moved, or a relative path recorded from another working directory) is not held against it.
fn other_manifest(recorded: &str, this: &Path) -> Option<PathBuf> {
    let recorded = std::fs::canonicalize(recorded).ok()?;
    (recorded != this).then_some(recorded)
}

/// Opens (creating if needed) the store of a results folder, checking it is writable.
pub fn open_results(results: &Path) -> Result<Store, RunnerError> {
    let bad = |reason: String| RunnerError::Results {
        path: results.to_path_buf(),
        reason,
    };
    std::fs::create_dir_all(results).map_err(|e| bad(format!("cannot create it ({e})")))?;
    let probe = results.join(".oclab-write-test");
    std::fs::write(&probe, b"").map_err(|e| bad(format!("not writable ({e})")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(Store::open(&results.join("oclab.db"))?)
}

/// The stack of each worker thread. Models keep their per-evaluation data on the stack: with
/// the 30-direction second-order duals the engine once used, the rigid-body recursions of a
/// URDF arm of 5 to 10 joints overflowed the 2 MiB a thread gets by default (a 5-joint arm
/// aborted the process). Only touched pages are ever committed.
const RUN_STACK_BYTES: usize = 64 << 20;

/// Runs every run of `manifest` that has not finished yet (all of them with `force`).
pub fn run_manifest(
    manifest: &Manifest,
    opts: &RunOptions,
    cancel: &AtomicBool,
) -> Result<RunReport, RunnerError> {
    // A plan that does not fit is refused before the results folder is touched.
    let planned = match (&opts.plan, opts.shard) {
        (Some(plan), _) if plan.experiment != manifest.name => {
            return Err(RunnerError::Plan(format!(
                "the shard plan was made for experiment `{}`, not `{}`",
                plan.experiment, manifest.name
            )))
        }
        (Some(plan), Some(shard)) => Some(plan.keys(shard).map_err(RunnerError::Plan)?),
        (Some(_), None) => {
            return Err(RunnerError::Plan(
                "a shard plan needs the shard to run: give --shard I/N".into(),
            ))
        }
        (None, _) => None,
    };
    let store = open_results(&opts.results)?;
    let mut report = RunReport {
        stale: match opts.take_over {
            true => store.take_over_runs()?,
            false => store.mark_stale_runs()?,
        },
        ..RunReport::default()
    };
    // The experiment's name is its identity in the store: a second manifest of the same name
    // would mix its runs into the first's leaderboard and overwrite its description.
    let path = std::fs::canonicalize(&manifest.path).unwrap_or_else(|_| manifest.path.clone());
    if let Some(other) = store
        .experiment(&manifest.name)?
        .and_then(|e| other_manifest(&e.manifest_path, &path))
    {
        return Err(RunnerError::NameTaken {
            name: manifest.name.clone(),
            results: opts.results.clone(),
            other,
            this: path,
        });
    }
    store.upsert_experiment(
        &manifest.name,
        &manifest.description,
        &path.display().to_string(),
        &manifest.text,
    )?;
    let mut todo = Vec::new();
    for (i, spec) in manifest.runs.iter().enumerate() {
        let key = spec.key(CODE_VERSION);
        let mine = match (&planned, opts.shard) {
            (Some(keys), _) => keys.contains(key.as_str()),
            (None, Some(shard)) => shard.selects(i),
            (None, None) => true,
        };
        if !mine {
            continue;
        }
        let done = store.run_status(&key)? == Some(RunStatus::Finished);
        if done && !opts.force {
            report.skipped += 1;
        } else {
            todo.push((key, spec));
        }
    }
    let bars = MultiProgress::with_draw_target(if opts.progress {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let overall = bars.add(ProgressBar::new(todo.len() as u64));
    overall.set_style(style(
        "{prefix:>10} [{bar:30}] {pos}/{len} runs  {elapsed_precise}",
    ));
    overall.set_prefix(manifest.name.clone());
    let jobs = opts.jobs.clamp(1, todo.len().max(1));
    // Cores of `--jobs` that no run occupies go to the runs' own parallel work.
    let threads_per_run = opts.jobs.max(1) / jobs;
    let pool = rayon::ThreadPoolBuilder::new()
        .stack_size(RUN_STACK_BYTES)
        .num_threads(jobs)
        .build()
        .map_err(|e| RunnerError::Results {
            path: opts.results.clone(),
            reason: e.to_string(),
        })?;
    let outcomes = Mutex::new(Vec::new());
    pool.install(|| {
        todo.par_iter().for_each(|(key, spec)| {
            if cancel.load(Ordering::Relaxed) {
                outcomes.lock().unwrap().push(Outcome::NotStarted);
                return;
            }
            let bar = bars.insert_before(&overall, ProgressBar::new(1));
            bar.set_style(style("{prefix:>30} [{bar:20}] {pos}/{len} {msg}"));
            bar.set_prefix(format!(
                "{} {}×{} s{}",
                run_id(key),
                spec.env.label,
                spec.method.label,
                spec.seed
            ));
            let outcome = execute(
                key,
                spec,
                &store,
                &opts.results,
                opts.force,
                cancel,
                bar,
                threads_per_run,
            );
            overall.inc(1);
            outcomes.lock().unwrap().push(outcome);
        })
    });
    overall.finish_and_clear();
    for o in outcomes.into_inner().unwrap() {
        match o {
            Outcome::Finished => report.finished += 1,
            Outcome::Skipped => report.skipped += 1,
            Outcome::Elsewhere => report.elsewhere += 1,
            Outcome::Interrupted => report.interrupted += 1,
            Outcome::NotStarted => report.not_started += 1,
            Outcome::Failed(id, env, method, seed, e) => {
                report.failed.push((id, env, method, seed, e))
            }
        }
    }
    report.failed.sort();
    Ok(report)
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .expect("valid template")
        .progress_chars("=> ")
}

enum Outcome {
    Finished,
    /// Finished by another process since the run list was made.
    Skipped,
    /// Running in another process.
    Elsewhere,
    Interrupted,
    NotStarted,
    Failed(String, String, String, u64, String),
}

/// Runs one spec to its end and records the outcome; never panics on a method's behalf.
/// `threads`: see [`RunContext::threads`].
#[allow(clippy::too_many_arguments)]
fn execute(
    key: &str,
    spec: &RunSpec,
    store: &Store,
    results: &Path,
    force: bool,
    cancel: &AtomicBool,
    bar: ProgressBar,
    threads: usize,
) -> Outcome {
    let failed = |e: String| {
        Outcome::Failed(
            run_id(key).into(),
            spec.env.label.clone(),
            spec.method.label.clone(),
            spec.seed,
            e,
        )
    };
    let begin = NewRun {
        key: key.to_string(),
        experiment: spec.experiment.clone(),
        env: spec.env.label.clone(),
        method: spec.method.label.clone(),
        seed: spec.seed,
        settings_json: spec.settings_json(),
        code_version: CODE_VERSION.to_string(),
        host: host_name(),
        pid: std::process::id(),
    };
    match store.claim_run(&begin, force) {
        Ok(Claim::Started) => {}
        Ok(Claim::Finished) => return Outcome::Skipped,
        Ok(Claim::Running { .. }) => return Outcome::Elsewhere,
        Err(e) => return failed(format!("could not record the run: {e}")),
    }
    let result = catch_unwind(AssertUnwindSafe(|| {
        run_body(key, spec, store, results, cancel, bar, threads)
    }));
    let (status, error) = match result {
        Ok(Ok(())) => (RunStatus::Finished, None),
        Ok(Err(MethodError::Interrupted)) => (
            RunStatus::Interrupted,
            Some("interrupted (Ctrl-C or SIGTERM)".to_string()),
        ),
        Ok(Err(e)) => (RunStatus::Failed, Some(e.to_string())),
        Err(panic) => (
            RunStatus::Failed,
            Some(format!("panicked: {}", panic_message(&panic))),
        ),
    };
    if let Err(e) = store.finish_run(key, status, error.as_deref()) {
        return failed(format!("could not record the end of the run: {e}"));
    }
    match status {
        RunStatus::Finished => Outcome::Finished,
        RunStatus::Interrupted => Outcome::Interrupted,
        _ => failed(error.unwrap_or_default()),
    }
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// The task a run's method receives: its environment built, at its parameters, with `data`
/// (from [`data::generate`]).
pub fn task(spec: &RunSpec, data: Vec<crate::plugin::Demo>) -> Task {
    let env = &spec.env;
    Task {
        experiment: spec.experiment.clone(),
        env_label: env.label.clone(),
        env: env.built.clone(),
        params: env.param_vector(),
        learn: env.learn_indices.clone(),
        x0: env.x0.clone(),
        horizon: env.horizon,
        disc: env.discretization(),
        bounds: env.bounds.clone(),
        data,
    }
}

fn run_body(
    key: &str,
    spec: &RunSpec,
    store: &Store,
    results: &Path,
    cancel: &AtomicBool,
    bar: ProgressBar,
    threads: usize,
) -> Result<(), MethodError> {
    let log = |e: &dyn std::fmt::Display| MethodError::Log(e.to_string());
    let method = &spec.method.method;
    let env = &spec.env;
    let info = env.built.model.info().clone();
    let truth: Vec<(String, f64)> = info
        .params
        .iter()
        .cloned()
        .zip(env.param_vector())
        .collect();
    store
        .set_params(key, ParamKind::True, &truth)
        .map_err(|e| log(&e))?;
    let rel_dir = PathBuf::from("runs").join(run_id(key));
    let run_dir = results.join(&rel_dir);
    std::fs::create_dir_all(&run_dir).map_err(|e| log(&format!("{}: {e}", run_dir.display())))?;
    let meta = TrajMeta {
        run_key: key.to_string(),
        env: env.plugin.clone(),
        method: spec.method.plugin.clone(),
        dt: env.dt,
        states: info.states.clone(),
        controls: info.controls.clone(),
    };
    let mcap_path = run_dir.join("trajectories.mcap");
    let mut writer = TrajectoryWriter::create(&mcap_path, &meta).map_err(|e| log(&e))?;
    let demos = data::generate(env, spec.seed).map_err(|reason| MethodError::Failed {
        iteration: None,
        reason: format!("data: {reason}"),
    })?;
    for (i, d) in demos.iter().enumerate() {
        writer
            .write(
                Channel::Demonstration,
                &record(&d.traj, env.dt, i as u64, None, d.cost, None),
            )
            .map_err(|e| log(&e))?;
    }
    let task = task(spec, demos);
    let mut ctx = RunContext::new(
        key,
        store,
        spec.seed,
        run_dir,
        env.dt,
        Some(writer),
        cancel,
        bar,
        spec.iterate_every,
    )
    .with_threads(threads);
    // A panic inside the method is a failure of this run; the logs below are kept either way.
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        method.run(&task, &spec.method.settings, &mut ctx)
    }))
    .unwrap_or_else(|panic| {
        Err(MethodError::Failed {
            iteration: None,
            reason: format!("panicked: {}", panic_message(&panic)),
        })
    });
    // The physics checks the manifest asked for, on the trajectories the method ended with.
    let outcome = outcome.and_then(|()| {
        catch_unwind(AssertUnwindSafe(|| physics_checks(env, &task, &mut ctx))).unwrap_or_else(
            |panic| {
                Err(MethodError::Failed {
                    iteration: None,
                    reason: format!("physics check panicked: {}", panic_message(&panic)),
                })
            },
        )
    });
    // Whatever the outcome, keep what was logged: flush metrics, close the MCAP file.
    let closed = ctx.close();
    if let Ok(Some(path)) = &closed {
        if let Ok((sha, bytes)) = sha256_file(path) {
            let rel = rel_dir.join("trajectories.mcap");
            store
                .add_artifact(key, "trajectories", &rel.to_string_lossy(), &sha, bytes)
                .map_err(|e| log(&e))?;
        }
    }
    outcome?;
    closed.map(|_| ()).map_err(|e| log(&e))
}

// ---------------------------------------------------------------------------------------------
// Physics checks (`checks = ["dynamics", "collision"]` of an `[[env]]`).

/// Runs the env's requested checks on the run's final trajectories (at the true parameters θ*:
/// the real system executes the controls) and logs, at step 0:
///
/// * `dynamics`: `physics/max_state_deviation` (physics engine vs the analytic model under the
///   same controls, see [`crate::scene::cross_check`]) and `physics/max_plan_deviation`
///   (physics engine vs the final trajectory's own states), the largest over the trajectories;
/// * `collision`: `collision/min_clearance` (smallest over the trajectories; not logged when the
///   scene has no obstacle), `collision/collides` (1 if any trajectory touches an obstacle) and
///   `collision/gates_passed` (the fewest gates any one trajectory passed).
fn physics_checks(
    env: &crate::manifest::EnvSpec,
    task: &Task,
    ctx: &mut RunContext,
) -> Result<(), MethodError> {
    if env.checks.is_empty() {
        return Ok(());
    }
    let fail = |what: &str, reason: String| MethodError::Failed {
        iteration: None,
        reason: format!("{what} check: {reason}"),
    };
    let Some(physics) = task.env.physics.as_ref() else {
        return Err(fail(
            "physics",
            "the environment offers no physics checks".into(),
        ));
    };
    let finals: Vec<(u64, oclab_oc::Trajectory)> = ctx
        .final_trajectories()
        .into_iter()
        .map(|(i, t)| (i, t.clone()))
        .collect();
    if finals.is_empty() {
        return Err(fail(
            "physics",
            "the method wrote no /final trajectory to check".into(),
        ));
    }
    let rows = |v: &[nalgebra::DVector<f64>]| -> Vec<Vec<f64>> {
        v.iter().map(|r| r.iter().copied().collect()).collect()
    };
    if env.checks.iter().any(|c| c == "dynamics") {
        let (mut state, mut plan) = (0.0_f64, 0.0_f64);
        for (i, traj) in &finals {
            let states = rows(&traj.x);
            let Some(x0) = states.first() else {
                return Err(fail("dynamics", format!("final trajectory {i} is empty")));
            };
            let c = crate::scene::cross_check(
                task.model(),
                physics.as_ref(),
                x0,
                &rows(&traj.u),
                &task.params,
                task.disc.dt,
                Some(&states),
            )
            .map_err(|e| fail("dynamics", format!("final trajectory {i}: {e}")))?;
            state = state.max(c.max_state_deviation);
            plan = plan.max(c.max_plan_deviation.unwrap_or(0.0));
        }
        ctx.metric("physics/max_state_deviation", 0, state)?;
        ctx.metric("physics/max_plan_deviation", 0, plan)?;
    }
    if env.checks.iter().any(|c| c == "collision") {
        let (mut clearance, mut collides, mut gates) = (f64::INFINITY, false, usize::MAX);
        for (i, traj) in &finals {
            let c = physics
                .clearance(&rows(&traj.x), &task.params, &env.scene)
                .map_err(|e| fail("collision", format!("final trajectory {i}: {e}")))?;
            clearance = clearance.min(c.min_clearance);
            collides |= c.first_collision.is_some();
            gates = gates.min(c.gates_passed);
        }
        if clearance.is_finite() {
            ctx.metric("collision/min_clearance", 0, clearance)?;
        }
        ctx.metric("collision/collides", 0, f64::from(u8::from(collides)))?;
        ctx.metric("collision/gates_passed", 0, gates as f64)?;
    }
    Ok(())
}
