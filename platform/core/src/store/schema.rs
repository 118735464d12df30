//! The versioned schema: `PRAGMA user_version` is the number of migrations applied.

use std::path::Path;

use rusqlite::{Connection, ErrorCode, TransactionBehavior};

use super::error::StoreError;

/// Migration scripts, oldest first; script `i` takes the schema from version `i` to `i + 1`.
/// Never edit a released script: append a new one (stores in the field were made by the old ones).
pub(super) const MIGRATIONS: &[&str] = &[V1, V2, V3];

/// The schema version this build writes and reads.
pub const SCHEMA_VERSION: i64 = MIGRATIONS.len() as i64;

/// Times are unix seconds (REAL). Runs are identified by text keys, never
/// autoincrement ids, so stores written on different machines can be merged (V3's integer ids
/// are local to one file: they only keep the metric rows small).
const V1: &str = "
CREATE TABLE experiments (
    name          TEXT NOT NULL PRIMARY KEY,
    description   TEXT NOT NULL DEFAULT '',
    manifest_path TEXT NOT NULL DEFAULT '',
    manifest_text TEXT NOT NULL DEFAULT '',
    created_at    REAL NOT NULL,
    updated_at    REAL NOT NULL
);

CREATE TABLE runs (
    key           TEXT NOT NULL PRIMARY KEY,
    experiment    TEXT NOT NULL REFERENCES experiments(name),
    env           TEXT NOT NULL,
    method        TEXT NOT NULL,
    seed          INTEGER NOT NULL,
    settings_json TEXT NOT NULL,
    status        TEXT NOT NULL
                  CHECK (status IN ('running', 'finished', 'failed', 'interrupted')),
    error         TEXT,
    started_at    REAL NOT NULL,
    ended_at      REAL,
    wall_s        REAL,
    code_version  TEXT NOT NULL,
    host          TEXT NOT NULL,
    pid           INTEGER NOT NULL
);
CREATE INDEX runs_by_experiment ON runs(experiment, env, method, seed);

-- value NULL means \"not a finite number\".
CREATE TABLE params (
    run_key TEXT NOT NULL REFERENCES runs(key) ON DELETE CASCADE,
    kind    TEXT NOT NULL CHECK (kind IN ('initial', 'final', 'true')),
    name    TEXT NOT NULL,
    value   REAL,
    PRIMARY KEY (run_key, kind, name)
);

-- value / wall_s NULL means \"not a finite number\".
CREATE TABLE metrics (
    run_key TEXT NOT NULL REFERENCES runs(key) ON DELETE CASCADE,
    name    TEXT NOT NULL,
    step    INTEGER NOT NULL,
    value   REAL,
    wall_s  REAL
);
CREATE INDEX metrics_by_run ON metrics(run_key, name, step);

CREATE TABLE artifacts (
    run_key  TEXT NOT NULL REFERENCES runs(key) ON DELETE CASCADE,
    kind     TEXT NOT NULL,
    rel_path TEXT NOT NULL,
    sha256   TEXT NOT NULL,
    bytes    INTEGER NOT NULL,
    PRIMARY KEY (run_key, rel_path)
);
";

/// How a finished run's learning loop ended (e.g. "iteration limit (1000 updates)").
const V2: &str = "ALTER TABLE runs ADD COLUMN stop_reason TEXT;";

/// Metric rows of ~30 bytes instead of ~200: the run key (64 characters) and the metric name
/// were repeated in every row and again in its index. The rows now name their run and metric by
/// integer ids (local to this file; `run_ids.key` and `metric_names.name` say what they are),
/// clustered by (run, metric, step) in a `WITHOUT ROWID` table, with the wall time in whole
/// microseconds; `seq` numbers rows that share a step (0 for the first, stored in no bytes).
/// The view `metrics` gives the old columns, for sqlite3 and pandas.
const V3: &str = "
CREATE TABLE run_ids (
    id  INTEGER PRIMARY KEY,
    key TEXT NOT NULL UNIQUE REFERENCES runs(key) ON DELETE CASCADE
);
INSERT INTO run_ids (key) SELECT key FROM runs ORDER BY started_at, key;

CREATE TABLE metric_names (
    id   INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE
);
INSERT INTO metric_names (name) SELECT DISTINCT name FROM metrics ORDER BY name;

-- value / wall_us NULL means \"not a finite number\".
CREATE TABLE metric_values (
    run     INTEGER NOT NULL REFERENCES run_ids(id) ON DELETE CASCADE,
    metric  INTEGER NOT NULL REFERENCES metric_names(id),
    step    INTEGER NOT NULL,
    seq     INTEGER NOT NULL,
    value   REAL,
    wall_us INTEGER,
    PRIMARY KEY (run, metric, step, seq)
) WITHOUT ROWID;
INSERT INTO metric_values (run, metric, step, seq, value, wall_us)
SELECT r.id, n.id, m.step,
       row_number() OVER (PARTITION BY m.run_key, m.name, m.step ORDER BY m.rowid) - 1,
       m.value, CAST(round(m.wall_s * 1e6) AS INTEGER)
FROM metrics m JOIN run_ids r ON r.key = m.run_key JOIN metric_names n ON n.name = m.name;

DROP INDEX metrics_by_run;
DROP TABLE metrics;

CREATE VIEW metrics (run_key, name, step, value, wall_s) AS
SELECT r.key, n.name, v.step, v.value, v.wall_us / 1e6
FROM metric_values v JOIN run_ids r ON r.id = v.run JOIN metric_names n ON n.id = v.metric;
";

/// Reads the schema version. This is the first statement run on a file, so a
/// file that is not a database is recognised here, before anything writes.
pub(super) fn read_version(conn: &Connection, path: &Path) -> Result<i64, StoreError> {
    conn.pragma_query_value(None, "user_version", |r| r.get(0))
        .map_err(|e| match e.sqlite_error_code() {
            Some(ErrorCode::NotADatabase) => StoreError::NotADatabase {
                path: path.to_path_buf(),
            },
            _ => StoreError::Sqlite {
                path: path.to_path_buf(),
                action: "reading the schema version",
                source: e,
            },
        })
}

/// Refuses files this build must not touch. Reads only.
pub(super) fn check_version(
    conn: &Connection,
    path: &Path,
    found: i64,
    supported: i64,
) -> Result<(), StoreError> {
    if found < 0 {
        return Err(bad_version(path, found));
    }
    if found > supported {
        return Err(StoreError::NewerSchema {
            path: path.to_path_buf(),
            found,
            supported,
        });
    }
    if found == 0 {
        // Version 0 is either a fresh (empty) file or somebody else's database.
        let tables: i64 = conn
            .query_row("SELECT count(*) FROM sqlite_schema", [], |r| r.get(0))
            .map_err(|e| StoreError::Sqlite {
                path: path.to_path_buf(),
                action: "reading the schema",
                source: e,
            })?;
        if tables > 0 {
            return Err(StoreError::ForeignDatabase {
                path: path.to_path_buf(),
            });
        }
    }
    Ok(())
}

/// The schema version whose migration rewrites every metric row (v3): a store upgraded across
/// it is vacuumed afterwards, to give back the old rows' pages (six sevenths of the file).
pub(super) const REWRITES_METRICS: i64 = 3;

/// Applies `migrations[version..]`, each in its own transaction together with its
/// `user_version` bump, so a failure leaves the file at the last good version. Returns the
/// version the file had before.
pub(super) fn migrate(
    conn: &mut Connection,
    path: &Path,
    migrations: &[&str],
) -> Result<i64, StoreError> {
    let supported = migrations.len() as i64;
    let mut before = None;
    loop {
        let sql_err = |action| {
            let path = path.to_path_buf();
            move |source| StoreError::Sqlite {
                path,
                action,
                source,
            }
        };
        // IMMEDIATE takes the write lock before re-reading the version, so two
        // processes opening a fresh file at once cannot both apply a step.
        let tx = conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(sql_err("locking the file to upgrade its schema"))?;
        let version = read_version(&tx, path)?;
        if version > supported {
            return Err(StoreError::NewerSchema {
                path: path.to_path_buf(),
                found: version,
                supported,
            });
        }
        let from = *before.get_or_insert(version);
        let index = usize::try_from(version).map_err(|_| bad_version(path, version))?;
        let Some(script) = migrations.get(index) else {
            return Ok(from);
        };
        let step = |source| StoreError::Migration {
            path: path.to_path_buf(),
            from: version,
            to: version + 1,
            source,
        };
        tx.execute_batch(script).map_err(step)?;
        tx.pragma_update(None, "user_version", version + 1)
            .map_err(step)?;
        tx.commit().map_err(step)?;
    }
}

fn bad_version(path: &Path, version: i64) -> StoreError {
    StoreError::Corrupt {
        path: path.to_path_buf(),
        detail: format!("schema version {version} is negative"),
    }
}
