//! What a method run writes through — metrics (batched into the store), parameters,
//! trajectories (MCAP), progress, the cancellation flag — and the error it ends with.

use crate::store::{MetricRow, ParamKind, Store};
use crate::trajlog::{Channel, TrajectoryRecord, TrajectoryWriter};
use indicatif::ProgressBar;
use nalgebra::DVector;
use oclab_oc::{OcError, Trajectory};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Rows buffered before a metrics batch is written.
const FLUSH_ROWS: usize = 4096;
/// Longest time metrics wait in the buffer.
const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// Why a method stopped without finishing.
#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    /// Ctrl-C: the run keeps what it logged and is marked `interrupted`.
    #[error("interrupted")]
    Interrupted,
    /// The method could not go on; `iteration` says where, if it was iterating.
    #[error("{}{reason}", .iteration.map(|i| format!("iteration {i}: ")).unwrap_or_default())]
    Failed {
        /// Learning iteration at which it failed.
        iteration: Option<usize>,
        /// What happened.
        reason: String,
    },
    /// Writing the run's logs failed.
    #[error("logging failed: {0}")]
    Log(String),
}

impl MethodError {
    /// A failure at a learning iteration.
    pub fn at(iteration: usize, reason: impl std::fmt::Display) -> Self {
        Self::Failed {
            iteration: Some(iteration),
            reason: reason.to_string(),
        }
    }
}

impl From<OcError> for MethodError {
    fn from(e: OcError) -> Self {
        Self::Failed {
            iteration: None,
            reason: e.to_string(),
        }
    }
}

/// The logging and control surface one method run sees.
pub struct RunContext<'a> {
    key: String,
    store: &'a Store,
    seed: u64,
    run_dir: PathBuf,
    dt: f64,
    started: Instant,
    pending: Vec<MetricRow>,
    last_flush: Instant,
    traj: Option<TrajectoryWriter>,
    cancel: &'a AtomicBool,
    progress: ProgressBar,
    iterate_every: usize,
    /// The last `/final` trajectory written under each index (for the physics checks).
    finals: BTreeMap<u64, Trajectory>,
    /// Threads the run may use for its own parallel work (see [`RunContext::threads`]).
    threads: usize,
}

impl<'a> RunContext<'a> {
    /// A context writing run `key`'s metrics to `store` and trajectories to `traj`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        key: &str,
        store: &'a Store,
        seed: u64,
        run_dir: PathBuf,
        dt: f64,
        traj: Option<TrajectoryWriter>,
        cancel: &'a AtomicBool,
        progress: ProgressBar,
        iterate_every: usize,
    ) -> Self {
        Self {
            key: key.to_string(),
            store,
            seed,
            run_dir,
            dt,
            started: Instant::now(),
            pending: Vec::new(),
            last_flush: Instant::now(),
            traj,
            cancel,
            progress,
            iterate_every: iterate_every.max(1),
            finals: BTreeMap::new(),
            threads: 1,
        }
    }

    /// The same context with `threads` threads for the run's own parallel work.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// Threads the run may use for its own parallel work, e.g. independent demonstrations:
    /// the cores `--jobs` grants that no other run of the manifest occupies (1 when the runs
    /// outnumber the jobs; a context made by [`RunContext::new`] has 1).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The run's seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// A deterministic random generator for this run (seeded by the run's seed and `stream`,
    /// so independent uses do not share a sequence).
    pub fn rng(&self, stream: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(stream);
        rng
    }
    /// The run's folder under `results/runs/`.
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// Logs one scalar at `step` (e.g. the learning iteration).
    pub fn metric(&mut self, name: &str, step: u64, value: f64) -> Result<(), MethodError> {
        let wall_s = self.started.elapsed().as_secs_f64();
        self.pending.push(MetricRow {
            name: name.to_string(),
            step,
            value,
            wall_s,
        });
        if self.pending.len() >= FLUSH_ROWS || self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Logs several scalars at one step.
    pub fn metrics(&mut self, step: u64, values: &[(&str, f64)]) -> Result<(), MethodError> {
        for (name, v) in values {
            self.metric(name, step, *v)?;
        }
        Ok(())
    }

    /// Records parameter values (initial or final) of the run.
    pub fn params(&mut self, kind: ParamKind, values: &[(String, f64)]) -> Result<(), MethodError> {
        self.store
            .set_params(&self.key, kind, values)
            .map_err(|e| MethodError::Log(e.to_string()))
    }

    /// Records how the run's learning loop ended (shown by `oclab show`).
    pub fn stopped(&mut self, reason: &str) -> Result<(), MethodError> {
        self.store
            .set_stop_reason(&self.key, reason)
            .map_err(|e| MethodError::Log(e.to_string()))
    }

    /// Whether iterate `iteration` should go to the trajectory log (every k-th, and the last).
    pub fn log_iterate(&self, iteration: usize, last: bool) -> bool {
        last || iteration.is_multiple_of(self.iterate_every)
    }

    /// Writes a trajectory to the run's MCAP log.
    pub fn trajectory(
        &mut self,
        channel: Channel,
        index: u64,
        traj: &Trajectory,
        costate: Option<&[DVector<f64>]>,
        cost: Option<f64>,
        loss: Option<f64>,
    ) -> Result<(), MethodError> {
        if channel == Channel::Final {
            self.finals.insert(index, traj.clone());
        }
        let Some(writer) = self.traj.as_mut() else {
            return Ok(());
        };
        let rec = record(traj, self.dt, index, costate, cost, loss);
        writer
            .write(channel, &rec)
            .map_err(|e| MethodError::Log(e.to_string()))
    }

    /// The last `/final` trajectory written under each index, by index (what the run ends with).
    pub fn final_trajectories(&self) -> Vec<(u64, &Trajectory)> {
        self.finals.iter().map(|(&i, t)| (i, t)).collect()
    }

    /// Shows progress: `iteration` of `total`, with the current loss.
    pub fn progress(&self, iteration: u64, total: u64, loss: f64) {
        if self.progress.length() != Some(total) {
            self.progress.set_length(total);
        }
        self.progress.set_position(iteration);
        self.progress.set_message(format!("loss {loss:.4e}"));
    }

    /// `Err(Interrupted)` once Ctrl-C was pressed: call it in every long loop.
    pub fn check_cancel(&self) -> Result<(), MethodError> {
        if self.cancel.load(Ordering::Relaxed) {
            Err(MethodError::Interrupted)
        } else {
            Ok(())
        }
    }

    /// Writes buffered metrics in one transaction.
    pub fn flush(&mut self) -> Result<(), MethodError> {
        if !self.pending.is_empty() {
            self.store
                .log_metrics(&self.key, &self.pending)
                .map_err(|e| MethodError::Log(e.to_string()))?;
            self.pending.clear();
        }
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Flushes metrics and closes the trajectory log (writing its summary).
    pub(crate) fn close(mut self) -> Result<Option<PathBuf>, String> {
        self.flush().map_err(|e| e.to_string())?;
        self.progress.finish_and_clear();
        match self.traj.take() {
            Some(w) => {
                let path = w.path().to_path_buf();
                w.finish().map_err(|e| e.to_string())?;
                Ok(Some(path))
            }
            None => Ok(None),
        }
    }
}

/// Converts an engine trajectory into a log record with time stamps `t = k·dt`.
pub fn record(
    traj: &Trajectory,
    dt: f64,
    index: u64,
    costate: Option<&[DVector<f64>]>,
    cost: Option<f64>,
    loss: Option<f64>,
) -> TrajectoryRecord {
    let rows = |v: &[DVector<f64>]| v.iter().map(|r| r.iter().copied().collect()).collect();
    TrajectoryRecord {
        index,
        t: (0..traj.x.len()).map(|k| k as f64 * dt).collect(),
        x: rows(&traj.x),
        u: rows(&traj.u),
        costate: costate.map(rows),
        cost,
        loss,
    }
}
