//! Trajectory logs: the `trajectories.mcap` file of a run.
//!
//! Each run writes `results/runs/<run-id>/trajectories.mcap` with [`TrajectoryWriter`]: the
//! demonstrations, the iterates of learning and the final trajectory, on three MCAP channels
//! ([`Channel`]). The file is plain MCAP, so `mcap info`, the official readers and Foxglove open
//! it; oclab reads it back with [`read_trajectories`].
//!
//! # Format
//! - A `Metadata` record named `oclab`, written right after the MCAP header, holds the
//!   [`TrajMeta`] as a string map: `run_key`, `env`, `method`, `dt` (Rust's round-tripping `{:?}`
//!   of the `f64`), `states` and `controls` (JSON arrays of strings) and `trajlog_version` (`"1"`).
//! - Messages are JSON (`message_encoding = "json"`), one [`TrajectoryRecord`] each:
//!   `{"index": 3, "t": [0.0, 0.1], "x": [{"q": 0.0, "dq": 1.0}, ...], "u": [{"tau": 0.5}, ...],
//!   "costate": [...], "cost": 1.5, "loss": 0.2}`. Each row of `x`, `u` and `costate` is an
//!   object keyed by the variable names of the [`TrajMeta`] (`costate` rows by the state names),
//!   because Foxglove's JSON Schema support has no arrays of arrays: with named rows a plot path
//!   such as `/iterates.x[:].q` works. `costate`, `cost` and `loss` are left out when `None`.
//! - **Non-finite numbers**: JSON has no NaN or infinity, so every non-finite `f64` (NaN, +inf,
//!   -inf) is written as `null` and read back as NaN (the sign and kind of an infinity are lost).
//! - Each channel has its own JSON Schema (draft 2020-12, `schema_encoding = "jsonschema"`)
//!   generated from the [`TrajMeta`]: its title and descriptions name the environment, the
//!   method and the variables, and the row objects have one property per variable. It keeps to
//!   the subset Foxglove parses (one `type` string per property, no nested arrays); as it says,
//!   a `null` stands for a non-finite number.
//! - Time stamps (`log_time` = `publish_time`, nanoseconds): see [`TrajectoryWriter::write`]:
//!   1 ms per demonstration or iteration index, so Foxglove's timeline spreads them out.
//!   `sequence` counts the messages of each channel from 0.
//!
//! # Crash safety
//! Chunks are closed often (after every demonstration or final trajectory, after
//! [`CHUNK_MAX_MESSAGES`] messages, or once a chunk holds [`CHUNK_TARGET_BYTES`]), and the file is
//! flushed after each one. A process killed mid-run leaves a file without summary or footer;
//! [`read_trajectories`] reads it up to its last complete chunk and says `complete: false`.

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

mod reader;
mod wire;
mod writer;

#[cfg(test)]
mod tests;

pub use reader::read_trajectories;
pub use writer::{TrajectoryWriter, CHUNK_MAX_MESSAGES, CHUNK_TARGET_BYTES};

/// What a trajectory file is about: the run and the names of the variables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajMeta {
    /// The run's key (as in the run store).
    pub run_key: String,
    /// The environment plugin's name.
    pub env: String,
    /// The learning method plugin's name.
    pub method: String,
    /// The time step of the discretization, in seconds.
    pub dt: f64,
    /// The names of the state variables, in the order of a state vector; each non-empty and
    /// unique, as they key the JSON rows.
    pub states: Vec<String>,
    /// The names of the control variables, in the order of a control vector; each non-empty
    /// and unique.
    pub controls: Vec<String>,
}

/// The kind of a trajectory, i.e. the MCAP channel it is written to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// A demonstration the method learns from (topic `/demonstrations`).
    Demonstration,
    /// The trajectory at one iteration of learning (topic `/iterates`).
    Iterate,
    /// The trajectory the run ends with (topic `/final`).
    Final,
}

impl Channel {
    /// All channels, in the order they are declared in a file.
    pub const ALL: [Channel; 3] = [Channel::Demonstration, Channel::Iterate, Channel::Final];

    /// The MCAP topic of this channel.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::Demonstration => "/demonstrations",
            Channel::Iterate => "/iterates",
            Channel::Final => "/final",
        }
    }

    /// The channel whose topic is `topic`, if any.
    pub fn from_topic(topic: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == topic)
    }

    /// A short lower-case name ("demonstration", "iterate", "final").
    pub fn name(self) -> &'static str {
        match self {
            Channel::Demonstration => "demonstration",
            Channel::Iterate => "iterate",
            Channel::Final => "final",
        }
    }
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One trajectory: states, controls and, where the method has them, costates, cost and loss.
///
/// With serde (e.g. `serde_json`), a `null` inside `t`, `x`, `u` or `costate` deserializes to
/// NaN, matching `serde_json`'s writing of non-finite numbers as `null`. (This is the struct's
/// own serde form, with plain arrays; the MCAP messages use named rows, see the module docs.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryRecord {
    /// The demonstration's number, or the learning iteration.
    pub index: u64,
    /// The time stamps of the states, in seconds (T+1 of them).
    #[serde(deserialize_with = "wire::de_nan_seq")]
    pub t: Vec<f64>,
    /// The T+1 states x_0..x_T, each as long as [`TrajMeta::states`].
    #[serde(deserialize_with = "wire::de_nan_rows")]
    pub x: Vec<Vec<f64>>,
    /// The T controls u_0..u_{T-1}, each as long as [`TrajMeta::controls`].
    #[serde(deserialize_with = "wire::de_nan_rows")]
    pub u: Vec<Vec<f64>>,
    /// The costates λ_1..λ_T, each as long as [`TrajMeta::states`], if the method has them.
    #[serde(default, deserialize_with = "wire::de_nan_opt_rows")]
    pub costate: Option<Vec<Vec<f64>>>,
    /// The trajectory's cost, if known.
    #[serde(default)]
    pub cost: Option<f64>,
    /// The learning loss at this trajectory, if any.
    #[serde(default)]
    pub loss: Option<f64>,
}

/// A trajectory file read back by [`read_trajectories`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryFile {
    /// The run and variable names, from the `oclab` metadata record.
    pub meta: TrajMeta,
    /// Every record, in file order, with its channel.
    pub records: Vec<(Channel, TrajectoryRecord)>,
    /// `true` if the file ends with its summary and footer (the writer was finished); `false`
    /// if it was cut off (e.g. the run was killed), in which case `records` holds everything up
    /// to the last complete chunk.
    pub complete: bool,
}

impl TrajectoryFile {
    /// The records of one channel, in file order.
    pub fn on(&self, channel: Channel) -> impl Iterator<Item = &TrajectoryRecord> + '_ {
        self.records
            .iter()
            .filter(move |(c, _)| *c == channel)
            .map(|(_, r)| r)
    }
}

/// Everything that can go wrong writing or reading a trajectory file. Every message names the
/// file.
#[derive(Debug, thiserror::Error)]
pub enum TrajLogError {
    /// The file could not be created, opened, read, written or synced.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The trajectory file.
        path: PathBuf,
        /// What was being done ("cannot create", "cannot read", ...).
        what: &'static str,
        /// What the operating system reported.
        source: std::io::Error,
    },

    /// The MCAP library failed while writing (usually an I/O error underneath).
    #[error("{}: cannot write the MCAP file: {source}", path.display())]
    Write {
        /// The trajectory file.
        path: PathBuf,
        /// What the MCAP library reported.
        source: mcap::McapError,
    },

    /// The [`TrajMeta`] given to [`TrajectoryWriter::create`] cannot be written.
    #[error("{}: invalid trajectory metadata: {reason}", path.display())]
    InvalidMeta {
        /// The trajectory file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// A record given to [`TrajectoryWriter::write`] does not fit the [`TrajMeta`]; nothing was
    /// written and the writer can go on.
    #[error("{}: cannot write {channel} {index}: {reason}", path.display())]
    InvalidRecord {
        /// The trajectory file.
        path: PathBuf,
        /// The channel it was for.
        channel: Channel,
        /// The record's index.
        index: u64,
        /// What is wrong.
        reason: String,
    },

    /// The file does not start with the MCAP magic bytes.
    #[error("{} is not an MCAP file (it does not start with the MCAP magic bytes)", path.display())]
    NotMcap {
        /// The offending file.
        path: PathBuf,
    },

    /// The file was cut off before its `oclab` metadata record was complete.
    #[error(
        "{} is incomplete (cut off, e.g. the run was killed early) and has no oclab metadata: there is nothing to read",
        path.display()
    )]
    Incomplete {
        /// The offending file.
        path: PathBuf,
    },

    /// The file is a complete MCAP file without an `oclab` metadata record.
    #[error(
        "{} is an MCAP file but has no `oclab` metadata record: it was not written by oclab's trajectory log",
        path.display()
    )]
    MissingMetadata {
        /// The offending file.
        path: PathBuf,
    },

    /// The `oclab` metadata record is malformed.
    #[error("{}: bad `oclab` metadata record: {reason}", path.display())]
    BadMetadata {
        /// The offending file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// The file claims to be complete (it has a footer) but its content is damaged, or it
    /// breaks the MCAP format in a way a cut-off file cannot.
    #[error("{} is damaged: {reason}", path.display())]
    Corrupt {
        /// The offending file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// A complete, checksummed message is not a valid trajectory record.
    #[error("{}: message {sequence} on {topic} is not a valid trajectory record: {reason}", path.display())]
    BadMessage {
        /// The offending file.
        path: PathBuf,
        /// The message's topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// What is wrong.
        reason: String,
    },
}

/// The result type of this module.
pub type Result<T, E = TrajLogError> = std::result::Result<T, E>;
