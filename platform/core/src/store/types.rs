//! Plain data that goes into and comes out of the store.

use std::fmt;
use std::str::FromStr;

use rusqlite::types::{FromSql, FromSqlError, FromSqlResult, ToSql, ToSqlOutput, ValueRef};
use serde::Serialize;

use super::error::ParseNameError;

/// Where a run is in its life. Stored as the lowercase name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Started and not (yet) finished.
    Running,
    /// Ended normally.
    Finished,
    /// Ended with an error (see the run's `error`).
    Failed,
    /// Stopped before it ended: Ctrl-C, or its process died (see [`Store::mark_stale_runs`](super::Store::mark_stale_runs)).
    Interrupted,
}

impl RunStatus {
    /// Every status, in life-cycle order.
    pub const ALL: [RunStatus; 4] = [
        RunStatus::Running,
        RunStatus::Finished,
        RunStatus::Failed,
        RunStatus::Interrupted,
    ];

    /// The name stored in the database and shown to users.
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Running => "running",
            RunStatus::Finished => "finished",
            RunStatus::Failed => "failed",
            RunStatus::Interrupted => "interrupted",
        }
    }
}

impl fmt::Display for RunStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for RunStatus {
    type Err = ParseNameError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RunStatus::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| ParseNameError {
                what: "run status",
                value: s.to_string(),
                expected: "running, finished, failed, interrupted",
            })
    }
}

/// Which set of parameters a value belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ParamKind {
    /// The starting guess handed to the method.
    Initial,
    /// What the method ended with.
    Final,
    /// The ground truth, when the environment knows it.
    True,
}

impl ParamKind {
    /// Every kind, in the order queries return them.
    pub const ALL: [ParamKind; 3] = [ParamKind::Initial, ParamKind::Final, ParamKind::True];

    /// The name stored in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            ParamKind::Initial => "initial",
            ParamKind::Final => "final",
            ParamKind::True => "true",
        }
    }
}

impl fmt::Display for ParamKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ParamKind {
    type Err = ParseNameError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ParamKind::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| ParseNameError {
                what: "parameter kind",
                value: s.to_string(),
                expected: "initial, final, true",
            })
    }
}

/// Both enums go into SQL as their names and come out by parsing them, so a
/// bad name in the file surfaces as a conversion error (reported as `Corrupt`).
macro_rules! sql_name {
    ($t:ty) => {
        impl ToSql for $t {
            fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
                Ok(ToSqlOutput::from(self.as_str()))
            }
        }
        impl FromSql for $t {
            fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
                value
                    .as_str()?
                    .parse()
                    .map_err(|e| FromSqlError::Other(Box::new(e)))
            }
        }
    };
}
sql_name!(RunStatus);
sql_name!(ParamKind);

/// What [`Store::claim_run`](super::Store::claim_run) found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Claim {
    /// The run is now `running` in this process.
    Started,
    /// It had finished (and was not to be replaced).
    Finished,
    /// A live process holds it.
    Running {
        /// Its host.
        host: String,
        /// Its process id.
        pid: i64,
    },
}

/// What [`Store::begin_run`](super::Store::begin_run) records about a run that is starting.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NewRun {
    /// The run's identity: a text key, stable across machines so stores can be merged.
    pub key: String,
    /// Name of the experiment (must already be recorded with `upsert_experiment`).
    pub experiment: String,
    /// Environment plugin name.
    pub env: String,
    /// Method plugin name.
    pub method: String,
    /// Random seed; must be at most `i64::MAX` (SQLite integers are signed).
    pub seed: u64,
    /// The run's resolved settings, as JSON text.
    pub settings_json: String,
    /// Version of the code that ran it (e.g. a git describe string).
    pub code_version: String,
    /// Host name of the machine running it (see [`host_name`](super::host_name)).
    pub host: String,
    /// Process id running it, used to spot runs whose process died.
    pub pid: u32,
}

/// One row of the `runs` table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRow {
    /// The run key.
    pub key: String,
    /// Experiment name.
    pub experiment: String,
    /// Environment plugin name.
    pub env: String,
    /// Method plugin name.
    pub method: String,
    /// Random seed.
    pub seed: u64,
    /// Resolved settings as JSON text.
    pub settings_json: String,
    /// Current status.
    pub status: RunStatus,
    /// Error message of a failed or interrupted run.
    pub error: Option<String>,
    /// Start time, unix seconds.
    pub started_at: f64,
    /// End time, unix seconds; `None` while running, and for runs found dead
    /// by `mark_stale_runs` (when they died is unknown).
    pub ended_at: Option<f64>,
    /// `ended_at - started_at`, seconds.
    pub wall_s: Option<f64>,
    /// Version of the code that ran it.
    pub code_version: String,
    /// Host that ran it.
    pub host: String,
    /// Process id that ran it.
    pub pid: u32,
    /// How its learning loop ended, when the method reports it (e.g. "iteration limit
    /// (1000 updates)", or the reason a step gave for being done).
    pub stop_reason: Option<String>,
}

/// One logged metric value.
///
/// Non-finite numbers (NaN, ±inf) are stored as SQL NULL, which means "not a
/// finite number"; they read back as NaN.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricRow {
    /// Metric name, e.g. "loss".
    pub name: String,
    /// Step (iteration) the value belongs to; at most `i64::MAX`.
    pub step: u64,
    /// The value.
    pub value: f64,
    /// Seconds since the run started when the value was logged.
    pub wall_s: f64,
}

/// One file a run left behind.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ArtifactRow {
    /// The run it belongs to.
    pub run_key: String,
    /// What it is, e.g. "trajectory".
    pub kind: String,
    /// Path relative to the results directory.
    pub rel_path: String,
    /// Hex SHA-256 of its contents.
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// One row of the `experiments` table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentRow {
    /// Experiment name (its identity).
    pub name: String,
    /// Free-text description.
    pub description: String,
    /// Path of the manifest it was last run from.
    pub manifest_path: String,
    /// The manifest's text at that time.
    pub manifest_text: String,
    /// First recorded, unix seconds.
    pub created_at: f64,
    /// Last recorded, unix seconds.
    pub updated_at: f64,
}

/// Which runs [`Store::list_runs`](super::Store::list_runs) returns; `None` fields match everything.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunFilter {
    /// Only runs of this experiment.
    pub experiment: Option<String>,
    /// Only runs with this status.
    pub status: Option<RunStatus>,
    /// Only runs on this environment.
    pub env: Option<String>,
    /// Only runs of this method.
    pub method: Option<String>,
}
