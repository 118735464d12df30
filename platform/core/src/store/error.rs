//! The store's error type: every message names the file and says what to do next.

use std::path::PathBuf;

/// Everything that can go wrong opening, writing or querying a run store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The directory that should hold a new store does not exist.
    #[error(
        "cannot create the store {}: directory {} does not exist; create it first or use another --results directory",
        path.display(),
        dir.display()
    )]
    MissingDirectory {
        /// The store file that was asked for.
        path: PathBuf,
        /// Its (missing) parent directory.
        dir: PathBuf,
    },

    /// A read-only open found no file.
    #[error("no store at {}; run `oclab run MANIFEST` first", path.display())]
    Missing {
        /// The store file that was asked for.
        path: PathBuf,
    },

    /// SQLite could not open or create the file (permissions, a directory in the way, ...).
    #[error(
        "cannot open the store {} ({source}): check that the file and its directory are writable by you",
        path.display()
    )]
    CannotOpen {
        /// The store file.
        path: PathBuf,
        /// What SQLite reported.
        source: rusqlite::Error,
    },

    /// The file exists but is not an SQLite database.
    #[error(
        "{} is not an oclab store (it is not an SQLite database); it was left untouched: move it away or use another --results directory",
        path.display()
    )]
    NotADatabase {
        /// The offending file.
        path: PathBuf,
    },

    /// The file is an SQLite database that some other program owns.
    #[error(
        "{} is an SQLite database but not an oclab store (it has tables but no oclab schema version); it was left untouched: move it away or use another --results directory",
        path.display()
    )]
    ForeignDatabase {
        /// The offending file.
        path: PathBuf,
    },

    /// The file's schema is newer than this build understands.
    #[error(
        "{} was written by a newer oclab (schema v{found}, this build knows v{supported}): upgrade oclab or use another --results directory",
        path.display()
    )]
    NewerSchema {
        /// The store file.
        path: PathBuf,
        /// `PRAGMA user_version` of the file.
        found: i64,
        /// The newest schema this build knows.
        supported: i64,
    },

    /// A read-only open found a schema older than this build's (it cannot migrate without writing).
    #[error(
        "{} has schema v{found} but this build reads v{supported}: run a writing command such as `oclab run MANIFEST` once to upgrade it",
        path.display()
    )]
    OlderSchema {
        /// The store file.
        path: PathBuf,
        /// `PRAGMA user_version` of the file.
        found: i64,
        /// The schema this build reads.
        supported: i64,
    },

    /// A migration script failed; its transaction was rolled back.
    #[error(
        "upgrading the store {} from schema v{from} to v{to} failed ({source}); the file was left at v{from}: report this as an oclab bug",
        path.display()
    )]
    Migration {
        /// The store file.
        path: PathBuf,
        /// Version before the failed step.
        from: i64,
        /// Version the failed step would have produced.
        to: i64,
        /// What SQLite reported.
        source: rusqlite::Error,
    },

    /// A write was attempted through [`Store::open_read_only`](super::Store::open_read_only).
    #[error(
        "the store {} was opened read-only, so it cannot {action}: this is an oclab bug (the command should open it with Store::open)",
        path.display()
    )]
    ReadOnly {
        /// The store file.
        path: PathBuf,
        /// What was attempted, e.g. "start a run".
        action: &'static str,
    },

    /// A write named a run key that is not in the store.
    #[error(
        "no run `{key}` in the store {}: the run must be started (begin_run) before its {what} can be recorded",
        path.display()
    )]
    UnknownRun {
        /// The store file.
        path: PathBuf,
        /// The run key that was not found.
        key: String,
        /// What was being recorded, e.g. "metrics".
        what: &'static str,
    },

    /// `begin_run` named an experiment that is not in the store.
    #[error(
        "run `{key}` belongs to experiment `{experiment}`, which is not in the store {}: record the experiment (upsert_experiment) before starting its runs",
        path.display()
    )]
    UnknownExperiment {
        /// The store file.
        path: PathBuf,
        /// The run being started.
        key: String,
        /// The experiment it names.
        experiment: String,
    },

    /// `find_run` matched nothing.
    #[error(
        "no run matching `{query}` in the store {}: list the runs to see their keys",
        path.display()
    )]
    NoSuchRun {
        /// The store file.
        path: PathBuf,
        /// The key or prefix that was looked up.
        query: String,
    },

    /// `find_run` matched more than one run.
    #[error(
        "`{prefix}` matches {total} runs in the store {}: {}{}; type more characters of the key",
        path.display(),
        candidates.join(", "),
        if *total > candidates.len() { ", ..." } else { "" }
    )]
    AmbiguousRun {
        /// The store file.
        path: PathBuf,
        /// The prefix that was looked up.
        prefix: String,
        /// The first few matching keys, sorted.
        candidates: Vec<String>,
        /// How many keys matched in all.
        total: usize,
    },

    /// `find_run` got a prefix shorter than the minimum (short prefixes match too much by accident).
    #[error("run key prefix `{prefix}` is too short: give at least {min} characters of the key")]
    PrefixTooShort {
        /// The prefix that was looked up.
        prefix: String,
        /// The minimum length.
        min: usize,
    },

    /// A number does not fit SQLite's signed 64-bit integers.
    #[error("{what} does not fit the store {} (largest allowed value is {}): use a smaller value", path.display(), i64::MAX)]
    OutOfRange {
        /// The store file.
        path: PathBuf,
        /// Which value, e.g. "seed 18446744073709551615 of run `k`".
        what: String,
    },

    /// The caller passed an argument that makes no sense (a bug in the caller, reported instead of panicking).
    #[error("invalid request to the store {}: {what}", path.display())]
    InvalidArgument {
        /// The store file.
        path: PathBuf,
        /// What was wrong.
        what: String,
    },

    /// A row holds a value this build cannot read (edited by hand, or damaged).
    #[error(
        "the store {} holds a value oclab cannot read ({detail}): the file was edited outside oclab or is damaged; repair it or move it away",
        path.display()
    )]
    Corrupt {
        /// The store file.
        path: PathBuf,
        /// What could not be read.
        detail: String,
    },

    /// A file beside the store (a run folder) could not be written.
    #[error("{action}: {} failed: {source}; check the disk space and permissions, then retry", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// What the system reported.
        source: std::io::Error,
    },

    /// Any other SQLite failure.
    #[error("{action} in the store {} failed: {source}{}", path.display(), hint(source))]
    Sqlite {
        /// The store file.
        path: PathBuf,
        /// What was being done, e.g. "logging metrics".
        action: &'static str,
        /// What SQLite reported.
        source: rusqlite::Error,
    },
}

/// A next step for the SQLite failures a user can do something about.
fn hint(e: &rusqlite::Error) -> &'static str {
    use rusqlite::ErrorCode as C;
    match e.sqlite_error_code() {
        Some(C::DatabaseBusy | C::DatabaseLocked) => {
            "; another program kept the file locked for over 5 s: retry, or stop the other program"
        }
        Some(C::ReadOnly | C::PermissionDenied | C::CannotOpen) => {
            "; check that the file and its directory are writable by you"
        }
        Some(C::DiskFull) => "; free some disk space and retry",
        Some(C::DatabaseCorrupt) => {
            "; the file is damaged: restore it from a backup or move it away"
        }
        _ => "",
    }
}

/// Why a run status or parameter kind name could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{value}`: expected one of {expected}")]
pub struct ParseNameError {
    /// What was being parsed, e.g. "run status".
    pub what: &'static str,
    /// The text that did not parse.
    pub value: String,
    /// The accepted names, comma-separated.
    pub expected: &'static str,
}
