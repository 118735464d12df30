//! The embedded SQLite store of experiment runs (`results/oclab.db`).
//!
//! One file holds every run's identity, settings, status, parameters, metric
//! series and artifact checksums. Runs are identified by a text key (never an
//! autoincrement id) so stores written on different machines can be merged.
//!
//! Opening is careful with files that are not ours: a file that is not an
//! SQLite database, somebody else's database, or a store written by a newer
//! oclab is reported and left byte-for-byte untouched.
//!
//! Numbers: SQLite integers are signed 64-bit, so seeds, steps and sizes above
//! `i64::MAX` are refused with [`StoreError::OutOfRange`]. Non-finite floats
//! (NaN, ±inf) are stored as SQL NULL, meaning "not a finite number", and read
//! back as NaN.

mod error;
mod merge;
mod query;
mod schema;
mod types;
mod write;

#[cfg(test)]
mod tests;

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OpenFlags};
use sha2::{Digest, Sha256};

pub use error::{ParseNameError, StoreError};
pub use merge::{MergeConflict, MergeReport, UnfinishedRun};
pub use schema::SCHEMA_VERSION;
pub use types::{
    ArtifactRow, Claim, ExperimentRow, MetricRow, NewRun, ParamKind, RunFilter, RunRow, RunStatus,
};

/// How long a statement waits for another process's lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// Shortest key prefix [`Store::find_run`] accepts (shorter ones match too much by accident).
pub const MIN_KEY_PREFIX: usize = 4;

/// An open run store. `Send + Sync`: runs on a thread pool share one store;
/// the connection sits behind a mutex so each call has it to itself.
pub struct Store {
    conn: Mutex<Connection>,
    path: PathBuf,
    read_only: bool,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("path", &self.path)
            .field("read_only", &self.read_only)
            .finish_non_exhaustive()
    }
}

impl Store {
    /// Opens the store at `path` for reading and writing, creating the file if
    /// missing (its directory must exist) and upgrading its schema if older.
    ///
    /// Sets WAL journaling (readers never block the writer), foreign keys on,
    /// and a 5 s busy timeout. Files that are not oclab stores, or whose schema
    /// is newer than [`SCHEMA_VERSION`], are refused without being modified.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        // SQLite answers "database is locked" at once, without waiting in its busy handler,
        // where waiting could deadlock, e.g. several processes switching a fresh file to WAL
        // together (seen in the concurrency test). Every step of an open may be repeated, so
        // the whole open is, until the busy timeout.
        let deadline = std::time::Instant::now() + BUSY_TIMEOUT;
        loop {
            match Self::open_with(path, schema::MIGRATIONS) {
                Err(StoreError::CannotOpen { source, .. })
                    if source.sqlite_error_code() == Some(rusqlite::ErrorCode::DatabaseBusy)
                        && std::time::Instant::now() < deadline =>
                {
                    std::thread::sleep(Duration::from_millis(10));
                }
                opened => return opened,
            }
        }
    }

    /// [`Store::open`] with an explicit migration list, so tests can exercise multi-step upgrades.
    fn open_with(path: &Path, migrations: &[&str]) -> Result<Store, StoreError> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        if !dir.is_dir() {
            return Err(StoreError::MissingDirectory {
                path: path.to_path_buf(),
                dir: dir.to_path_buf(),
            });
        }
        let cannot_open = |source| StoreError::CannotOpen {
            path: path.to_path_buf(),
            source,
        };
        // No URI flag: a path is always a file name, never a `file:` URI.
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE
            | OpenFlags::SQLITE_OPEN_CREATE
            | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let mut conn = Connection::open_with_flags(path, flags).map_err(cannot_open)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(cannot_open)?;

        // Everything up to here only reads; the checks must pass before the
        // first write (switching to WAL rewrites the file header).
        // One read transaction: another process creating the schema of a fresh file at the
        // same moment is seen either before (empty) or after (its version), never between.
        {
            let snapshot = conn.transaction().map_err(cannot_open)?;
            let found = schema::read_version(&snapshot, path)?;
            schema::check_version(&snapshot, path, found, migrations.len() as i64)?;
        }

        // The result is ignored: a file system without WAL support keeps the
        // old journal mode, which is slower under concurrency but correct.
        let _mode: String = conn
            .pragma_update_and_check(None, "journal_mode", "wal", |r| r.get(0))
            .map_err(cannot_open)?;
        conn.pragma_update(None, "foreign_keys", true)
            .map_err(cannot_open)?;
        // NORMAL is durable against crashes of the process in WAL mode; only a
        // power loss can drop the last commits. That is fine for run records.
        conn.pragma_update(None, "synchronous", "NORMAL")
            .map_err(cannot_open)?;
        let before = schema::migrate(&mut conn, path, migrations)?;
        if (1..schema::REWRITES_METRICS).contains(&before)
            && migrations.len() as i64 >= schema::REWRITES_METRICS
        {
            // Best effort: the rows are migrated already; a failed VACUUM (a full disk) only
            // leaves the file at its old size.
            let _ = conn.execute_batch("VACUUM");
        }
        Ok(Store {
            conn: Mutex::new(conn),
            path: path.to_path_buf(),
            read_only: false,
        })
    }

    /// Opens an existing store for queries only (listing commands). Never
    /// creates or modifies the file; every write method returns [`StoreError::ReadOnly`].
    pub fn open_read_only(path: &Path) -> Result<Store, StoreError> {
        if !path.exists() {
            return Err(StoreError::Missing {
                path: path.to_path_buf(),
            });
        }
        let cannot_open = |source| StoreError::CannotOpen {
            path: path.to_path_buf(),
            source,
        };
        let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let conn = Connection::open_with_flags(path, flags).map_err(cannot_open)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(cannot_open)?;
        let found = schema::read_version(&conn, path)?;
        schema::check_version(&conn, path, found, SCHEMA_VERSION)?;
        if found < SCHEMA_VERSION {
            // Reading an old schema with this build's queries would fail
            // obscurely, and upgrading needs a write.
            return Err(StoreError::OlderSchema {
                path: path.to_path_buf(),
                found,
                supported: SCHEMA_VERSION,
            });
        }
        Ok(Store {
            conn: Mutex::new(conn),
            path: path.to_path_buf(),
            read_only: true,
        })
    }

    /// The file this store was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether this store came from [`Store::open_read_only`].
    pub fn is_read_only(&self) -> bool {
        self.read_only
    }

    /// The connection, for one call. A panic in another thread cannot leave
    /// the connection mid-transaction (dropping a transaction rolls it back),
    /// so a poisoned lock is safe to take over.
    fn conn(&self) -> MutexGuard<'_, Connection> {
        self.conn.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Refuses writes through a read-only store with a clear error instead of SQLITE_READONLY.
    fn writable(&self, action: &'static str) -> Result<(), StoreError> {
        if self.read_only {
            Err(StoreError::ReadOnly {
                path: self.path.clone(),
                action,
            })
        } else {
            Ok(())
        }
    }

    /// Maps an SQLite error to a `StoreError` naming this store; values that
    /// cannot be decoded (bad status text, negative seed, ...) become `Corrupt`.
    fn sql_err(&self, action: &'static str) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
        move |source| match source {
            rusqlite::Error::FromSqlConversionFailure(..)
            | rusqlite::Error::IntegralValueOutOfRange(..)
            | rusqlite::Error::InvalidColumnType(..) => StoreError::Corrupt {
                path: self.path.clone(),
                detail: source.to_string(),
            },
            source => StoreError::Sqlite {
                path: self.path.clone(),
                action,
                source,
            },
        }
    }

    /// Converts an unsigned count to SQLite's signed integers, refusing what does not fit.
    fn to_i64(&self, value: u64, what: impl FnOnce() -> String) -> Result<i64, StoreError> {
        i64::try_from(value).map_err(|_| StoreError::OutOfRange {
            path: self.path.clone(),
            what: what(),
        })
    }
}

/// Whether SQLite refused a statement because a referenced row does not exist.
fn is_foreign_key_violation(e: &rusqlite::Error) -> bool {
    e.sqlite_error()
        .is_some_and(|e| e.extended_code == rusqlite::ffi::SQLITE_CONSTRAINT_FOREIGNKEY)
}

/// Now, in unix seconds. A clock before 1970 gives 0 rather than failing a run.
fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Non-finite floats are stored as NULL ("not a finite number").
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Whether process `pid` exists on this machine; `None` where that cannot be
/// told (no `/proc`), so callers never mark live runs as dead by mistake.
fn process_alive(pid: u32) -> Option<bool> {
    if !Path::new("/proc/self").exists() {
        return None;
    }
    Some(Path::new(&format!("/proc/{pid}")).exists())
}

/// This machine's host name, as recorded in [`NewRun::host`]: from
/// `/proc/sys/kernel/hostname`, else `$HOSTNAME`, else `"unknown"`.
pub fn host_name() -> String {
    let from_proc = std::fs::read_to_string("/proc/sys/kernel/hostname").ok();
    let from_env = std::env::var("HOSTNAME").ok();
    [from_proc, from_env]
        .into_iter()
        .flatten()
        .map(|s| s.trim().to_string())
        .find(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".to_string())
}

/// Hex SHA-256 digest and size in bytes of the file at `path`, read in a
/// stream (artifacts can be large). Errors name the file.
pub fn sha256_file(path: &Path) -> io::Result<(String, u64)> {
    let named =
        |e: io::Error| io::Error::new(e.kind(), format!("cannot hash {}: {e}", path.display()));
    let mut file = File::open(path).map_err(named)?;
    let mut hasher = Sha256::new();
    let bytes = io::copy(&mut file, &mut hasher).map_err(named)?;
    let hex = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>();
    Ok((hex, bytes))
}
