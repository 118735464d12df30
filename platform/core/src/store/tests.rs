//! Store tests: each works on a fresh store in its own temporary directory.

use std::path::Path;
use std::time::Instant;

use rusqlite::Connection;
use tempfile::TempDir;

use super::*;

fn temp_store() -> (TempDir, Store) {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(&dir.path().join("oclab.db")).expect("open store");
    (dir, store)
}

fn new_run(key: &str, seed: u64) -> NewRun {
    NewRun {
        key: key.to_string(),
        experiment: "exp".to_string(),
        env: "pendulum".to_string(),
        method: "gd".to_string(),
        seed,
        settings_json: "{}".to_string(),
        code_version: "test".to_string(),
        host: host_name(),
        pid: std::process::id(),
    }
}

/// A store with experiment `exp` and the given runs started.
fn store_with_runs(keys: &[&str]) -> (TempDir, Store) {
    let (dir, store) = temp_store();
    store
        .upsert_experiment("exp", "d", "m.toml", "x = 1")
        .unwrap();
    for (i, key) in keys.iter().enumerate() {
        store.begin_run(&new_run(key, i as u64)).unwrap();
    }
    (dir, store)
}

fn metric(name: &str, step: u64, value: f64) -> MetricRow {
    MetricRow {
        name: name.to_string(),
        step,
        value,
        wall_s: step as f64 * 0.5,
    }
}

fn count(store: &Store, table: &str, key: &str) -> i64 {
    store
        .conn()
        .query_row(
            &format!("SELECT count(*) FROM {table} WHERE run_key = ?1"),
            [key],
            |r| r.get(0),
        )
        .unwrap()
}

/// Names of the files in `dir`, sorted (to see that no -wal/-shm appeared).
fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn creates_schema_and_reopens() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    {
        let store = Store::open(&path).unwrap();
        let conn = store.conn();
        let version: i64 = conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION);
        let mode: String = conn
            .pragma_query_value(None, "journal_mode", |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
        let fk: i64 = conn
            .pragma_query_value(None, "foreign_keys", |r| r.get(0))
            .unwrap();
        assert_eq!(fk, 1);
        drop(conn);
        store
            .upsert_experiment("exp", "first", "a.toml", "a")
            .unwrap();
        store.begin_run(&new_run("run-1", 7)).unwrap();
    }
    let store = Store::open(&path).unwrap();
    let exp = store.experiment("exp").unwrap().unwrap();
    assert_eq!(exp.description, "first");
    assert_eq!(store.run_status("run-1").unwrap(), Some(RunStatus::Running));
    assert_eq!(store.find_run("run-1").unwrap().seed, 7);

    // Updating keeps created_at and replaces the rest.
    store
        .upsert_experiment("exp", "second", "b.toml", "b")
        .unwrap();
    let again = store.experiment("exp").unwrap().unwrap();
    assert_eq!(again.description, "second");
    assert_eq!(again.manifest_path, "b.toml");
    assert_eq!(again.created_at, exp.created_at);
    assert!(again.updated_at >= exp.updated_at);
    assert_eq!(store.experiments().unwrap().len(), 1);
    assert!(store.experiment("nope").unwrap().is_none());
}

#[test]
fn migrations_apply_in_order_and_record_the_version() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    // A store of the first schema, with a run (written as v1 wrote it: this build's writer
    // knows only the newest schema), upgrades and keeps it.
    {
        let v1 = Store::open_with(&path, &schema::MIGRATIONS[..1]).unwrap();
        v1.upsert_experiment("exp", "", "a.toml", "a").unwrap();
        v1.conn()
            .execute_batch(
                "INSERT INTO runs (key, experiment, env, method, seed, settings_json, status,
                                   started_at, code_version, host, pid)
                 VALUES ('old', 'exp', 'pendulum', 'm', 3, '{}', 'running', 1, 'v', 'h', 1);",
            )
            .unwrap();
    }
    let store = Store::open(&path).unwrap();
    let old = store.find_run("old").unwrap();
    assert_eq!((old.seed, old.stop_reason), (3, None));
    // v3 gave it an id: it takes metric rows.
    store.log_metrics("old", &[metric("loss", 0, 1.0)]).unwrap();
    assert_eq!(
        store.metrics("old", None).unwrap(),
        [metric("loss", 0, 1.0)]
    );
    store
        .set_stop_reason("old", "iteration limit (3 updates)")
        .unwrap();
    assert_eq!(
        store.find_run("old").unwrap().stop_reason.as_deref(),
        Some("iteration limit (3 updates)")
    );
    drop(store);

    let next = SCHEMA_VERSION + 1;
    let mut migrations = schema::MIGRATIONS.to_vec();
    migrations.push("ALTER TABLE runs ADD COLUMN note TEXT");
    let store = Store::open_with(&path, &migrations).unwrap();
    let version: i64 = store
        .conn()
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap();
    assert_eq!(version, next);
    store
        .conn()
        .execute_batch("SELECT note FROM runs")
        .expect("the new column exists");
    drop(store);

    // A failing step is rolled back as a whole and the version stays put.
    migrations.push("CREATE TABLE half_done (x); SELECT * FROM no_such_table");
    let err = Store::open_with(&path, &migrations).unwrap_err();
    assert!(
        matches!(err, StoreError::Migration { from, to, .. } if from == next && to == next + 1),
        "{err}"
    );
    let conn = Connection::open(&path).unwrap();
    let version: i64 = conn
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap();
    assert_eq!(version, next);
    assert!(conn.execute_batch("SELECT * FROM half_done").is_err());
}

#[test]
fn not_a_database_is_refused_and_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    let bytes: Vec<u8> = b"these are my notes, not a database\n"
        .iter()
        .copied()
        .cycle()
        .take(10_000)
        .collect();
    std::fs::write(&path, &bytes).unwrap();

    let err = Store::open(&path).unwrap_err();
    assert!(matches!(err, StoreError::NotADatabase { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert!(msg.contains("--results"), "{msg}");
    let err = Store::open_read_only(&path).unwrap_err();
    assert!(matches!(err, StoreError::NotADatabase { .. }), "{err}");

    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    assert_eq!(files_in(dir.path()), ["oclab.db"]);
}

#[test]
fn newer_schema_is_refused_and_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    {
        let conn = Connection::open(&path).unwrap();
        conn.execute_batch(&format!(
            "CREATE TABLE future (x); PRAGMA user_version = {};",
            SCHEMA_VERSION + 1
        ))
        .unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();

    let err = Store::open(&path).unwrap_err();
    assert!(
        matches!(
            err,
            StoreError::NewerSchema {
                found,
                supported: SCHEMA_VERSION,
                ..
            } if found == SCHEMA_VERSION + 1
        ),
        "{err}"
    );
    let msg = err.to_string();
    let says = format!(
        "was written by a newer oclab (schema v{}, this build knows v{SCHEMA_VERSION})",
        SCHEMA_VERSION + 1
    );
    assert!(msg.contains(&says), "{msg}");
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    let err = Store::open_read_only(&path).unwrap_err();
    assert!(matches!(err, StoreError::NewerSchema { .. }), "{err}");

    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    assert_eq!(files_in(dir.path()), ["oclab.db"]);
}

#[test]
fn newer_schema_in_wal_mode_is_left_untouched() {
    // What a newer oclab would really leave behind: a WAL-mode file.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    {
        let conn = Connection::open(&path).unwrap();
        conn.execute_batch(
            "PRAGMA journal_mode = WAL; CREATE TABLE future (x); PRAGMA user_version = 9;",
        )
        .unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();
    let err = Store::open(&path).unwrap_err();
    assert!(
        matches!(err, StoreError::NewerSchema { found: 9, .. }),
        "{err}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
}

#[test]
fn foreign_database_is_refused_and_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    {
        let conn = Connection::open(&path).unwrap();
        conn.execute_batch("CREATE TABLE mine (x); INSERT INTO mine VALUES (1);")
            .unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();
    let err = Store::open(&path).unwrap_err();
    assert!(matches!(err, StoreError::ForeignDatabase { .. }), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
}

#[test]
fn missing_directory_and_missing_file_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no-such-dir").join("oclab.db");
    let err = Store::open(&path).unwrap_err();
    assert!(matches!(err, StoreError::MissingDirectory { .. }), "{err}");
    assert!(err.to_string().contains("no-such-dir"), "{err}");

    let path = dir.path().join("oclab.db");
    let err = Store::open_read_only(&path).unwrap_err();
    assert!(matches!(err, StoreError::Missing { .. }), "{err}");
    assert_eq!(
        err.to_string(),
        format!(
            "no store at {}; run `oclab run MANIFEST` first",
            path.display()
        )
    );
    assert!(!path.exists(), "read-only open must not create the file");
}

#[test]
fn read_only_store_reads_and_refuses_writes() {
    let (dir, store) = store_with_runs(&["run-a"]);
    store
        .log_metrics("run-a", &[metric("loss", 1, 2.0)])
        .unwrap();
    drop(store);
    let path = dir.path().join("oclab.db");
    let ro = Store::open_read_only(&path).unwrap();
    assert!(ro.is_read_only());
    assert_eq!(ro.list_runs(&RunFilter::default()).unwrap().len(), 1);
    assert_eq!(ro.metrics("run-a", None).unwrap().len(), 1);
    let err = ro.begin_run(&new_run("run-b", 0)).unwrap_err();
    assert!(matches!(err, StoreError::ReadOnly { .. }), "{err}");
    let err = ro.mark_stale_runs().unwrap_err();
    assert!(matches!(err, StoreError::ReadOnly { .. }), "{err}");

    // Reading while another handle writes (WAL) works.
    let rw = Store::open(&path).unwrap();
    rw.log_metrics("run-a", &[metric("loss", 2, 1.0)]).unwrap();
    assert_eq!(ro.metrics("run-a", None).unwrap().len(), 2);
}

#[test]
fn read_only_open_of_fresh_file_reports_old_schema() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    std::fs::write(&path, b"").unwrap();
    let err = Store::open_read_only(&path).unwrap_err();
    assert!(
        matches!(err, StoreError::OlderSchema { found: 0, .. }),
        "{err}"
    );
}

#[test]
fn run_lifecycle() {
    let (_dir, store) = store_with_runs(&["ok", "bad"]);
    assert_eq!(store.run_status("ok").unwrap(), Some(RunStatus::Running));
    assert_eq!(store.run_status("missing").unwrap(), None);
    let running = store.find_run("ok").unwrap();
    assert!(running.ended_at.is_none() && running.wall_s.is_none());
    assert!(running.started_at > 1.0e9);

    store.finish_run("ok", RunStatus::Finished, None).unwrap();
    store
        .finish_run("bad", RunStatus::Failed, Some("diverged"))
        .unwrap();
    let ok = store.find_run("ok").unwrap();
    assert_eq!(ok.status, RunStatus::Finished);
    assert_eq!(ok.error, None);
    let ended = ok.ended_at.unwrap();
    assert!(ended >= ok.started_at);
    assert!((ok.wall_s.unwrap() - (ended - ok.started_at)).abs() < 1e-9);
    let bad = store.find_run("bad").unwrap();
    assert_eq!(bad.status, RunStatus::Failed);
    assert_eq!(bad.error.as_deref(), Some("diverged"));

    let err = store
        .finish_run("missing", RunStatus::Finished, None)
        .unwrap_err();
    assert!(matches!(err, StoreError::UnknownRun { .. }), "{err}");
    let err = store
        .finish_run("ok", RunStatus::Running, None)
        .unwrap_err();
    assert!(matches!(err, StoreError::InvalidArgument { .. }), "{err}");

    // A retry of the failed run starts it afresh.
    store.begin_run(&new_run("bad", 1)).unwrap();
    let retried = store.find_run("bad").unwrap();
    assert_eq!(retried.status, RunStatus::Running);
    assert_eq!(retried.error, None);
    assert_eq!(retried.ended_at, None);
}

#[test]
fn status_names_round_trip() {
    for s in RunStatus::ALL {
        assert_eq!(s.as_str().parse::<RunStatus>().unwrap(), s);
        assert_eq!(s.to_string(), s.as_str());
    }
    for k in ParamKind::ALL {
        assert_eq!(k.as_str().parse::<ParamKind>().unwrap(), k);
    }
    let err = "done".parse::<RunStatus>().unwrap_err();
    assert!(err.to_string().contains("`done`"), "{err}");
    assert_eq!(
        serde_json::to_string(&RunStatus::Interrupted).unwrap(),
        "\"interrupted\""
    );
}

#[test]
fn rerun_replaces_old_metrics_params_and_artifacts() {
    let (_dir, store) = store_with_runs(&["run-1"]);
    store
        .log_metrics("run-1", &[metric("loss", 0, 3.0), metric("loss", 1, 2.0)])
        .unwrap();
    store
        .set_params("run-1", ParamKind::Final, &[("k".to_string(), 1.5)])
        .unwrap();
    store
        .add_artifact("run-1", "trajectory", "runs/run-1/traj.mcap", "ab", 10)
        .unwrap();

    let mut again = new_run("run-1", 42);
    again.settings_json = r#"{"lr":0.1}"#.to_string();
    store.begin_run(&again).unwrap();
    assert!(store.metrics("run-1", None).unwrap().is_empty());
    assert!(store.params("run-1").unwrap().is_empty());
    assert!(store.artifacts("run-1").unwrap().is_empty());
    let run = store.find_run("run-1").unwrap();
    assert_eq!(run.seed, 42);
    assert_eq!(run.settings_json, r#"{"lr":0.1}"#);
    assert_eq!(store.list_runs(&RunFilter::default()).unwrap().len(), 1);
}

#[test]
fn deleting_a_run_cascades() {
    let (_dir, store) = store_with_runs(&["gone", "kept"]);
    for key in ["gone", "kept"] {
        store.log_metrics(key, &[metric("loss", 0, 1.0)]).unwrap();
        store
            .set_params(key, ParamKind::True, &[("k".to_string(), 2.0)])
            .unwrap();
        store.add_artifact(key, "log", "a.txt", "00", 1).unwrap();
    }
    assert!(store.delete_run("gone").unwrap());
    assert!(!store.delete_run("gone").unwrap());
    for table in ["metrics", "params", "artifacts"] {
        assert_eq!(count(&store, table, "gone"), 0, "{table}");
        assert_eq!(count(&store, table, "kept"), 1, "{table}");
    }
}

#[test]
fn stale_runs_of_dead_processes_become_interrupted() {
    let (_dir, store) = store_with_runs(&[]);
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let dead_pid = child.id();
    child.wait().unwrap();

    let mut dead = new_run("dead", 0);
    dead.pid = dead_pid;
    store.begin_run(&dead).unwrap();
    store.begin_run(&new_run("mine", 1)).unwrap();
    let mut elsewhere = new_run("elsewhere", 2);
    elsewhere.host = format!("{}-other-machine", host_name());
    elsewhere.pid = dead_pid;
    store.begin_run(&elsewhere).unwrap();
    let mut done = new_run("done", 3);
    done.pid = dead_pid;
    store.begin_run(&done).unwrap();
    store.finish_run("done", RunStatus::Finished, None).unwrap();

    assert_eq!(store.mark_stale_runs().unwrap(), 1);
    let run = store.find_run("dead").unwrap();
    assert_eq!(run.status, RunStatus::Interrupted);
    assert_eq!(
        run.error.as_deref(),
        Some("the process running it stopped (killed?) before it finished")
    );
    assert_eq!(store.run_status("mine").unwrap(), Some(RunStatus::Running));
    assert_eq!(
        store.run_status("elsewhere").unwrap(),
        Some(RunStatus::Running)
    );
    assert_eq!(store.run_status("done").unwrap(), Some(RunStatus::Finished));
    // Idempotent.
    assert_eq!(store.mark_stale_runs().unwrap(), 0);
}

#[test]
fn logs_100k_metric_rows() {
    let (_dir, store) = store_with_runs(&["big"]);
    let rows: Vec<MetricRow> = (0..100_000u64)
        .map(|i| {
            let name = if i % 2 == 0 { "loss" } else { "grad_norm" };
            metric(name, i / 2, i as f64 * 0.25)
        })
        .collect();
    let start = Instant::now();
    store.log_metrics("big", &rows).unwrap();
    eprintln!(
        "log_metrics: 100000 rows in {:.1} ms",
        start.elapsed().as_secs_f64() * 1e3
    );

    assert_eq!(count(&store, "metrics", "big"), 100_000);
    let loss = store.metrics("big", Some("loss")).unwrap();
    assert_eq!(loss.len(), 50_000);
    assert_eq!(loss[0], metric("loss", 0, 0.0));
    assert_eq!(loss[123], metric("loss", 123, 246.0 * 0.25));
    assert_eq!(loss[49_999], metric("loss", 49_999, 99_998.0 * 0.25));
    assert_eq!(store.metric_names("big").unwrap(), ["grad_norm", "loss"]);
    let last = store.final_metrics("big").unwrap();
    assert_eq!(
        last,
        [
            ("grad_norm".to_string(), 99_999.0 * 0.25, 49_999),
            ("loss".to_string(), 99_998.0 * 0.25, 49_999),
        ]
    );
}

#[test]
fn version_2_metric_rows_migrate_to_integer_ids() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("oclab.db");
    // A store of schema v2, its metric rows as v2 wrote them: text keys and names, a repeated
    // step, a non-finite value, wall times finer than a microsecond.
    {
        let v2 = Store::open_with(&path, &schema::MIGRATIONS[..2]).unwrap();
        v2.upsert_experiment("exp", "", "a.toml", "a").unwrap();
        v2.conn()
            .execute_batch(
                "INSERT INTO runs (key, experiment, env, method, seed, settings_json, status,
                                   started_at, code_version, host, pid)
                 VALUES ('run-a', 'exp', 'pendulum', 'm', 0, '{}', 'finished', 1, 'v', 'h', 1),
                        ('run-b', 'exp', 'pendulum', 'm', 1, '{}', 'finished', 2, 'v', 'h', 1);
                 INSERT INTO metrics (run_key, name, step, value, wall_s) VALUES
                     ('run-a', 'loss', 0, 3.0, 0.1234564),
                     ('run-a', 'loss', 1, 2.0, 0.25),
                     ('run-a', 'loss', 1, 1.5, 0.26),
                     ('run-a', 'grad_norm', 0, NULL, NULL),
                     ('run-b', 'loss', 0, 7.0, 1.0);
                 WITH RECURSIVE k(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM k WHERE i < 20000)
                 INSERT INTO metrics (run_key, name, step, value, wall_s)
                 SELECT 'run-b', 'bulk', i, i * 0.5, i * 1e-3 FROM k;",
            )
            .unwrap();
    }
    let v2_bytes = std::fs::metadata(&path).unwrap().len();
    drop(Store::open(&path).unwrap());
    // Upgraded and vacuumed: the old rows' pages are given back (without it the file grows).
    let v3_bytes = std::fs::metadata(&path).unwrap().len();
    assert!(v3_bytes * 2 < v2_bytes, "{v2_bytes} -> {v3_bytes} bytes");
    let store = Store::open(&path).unwrap();
    let row = |name: &str, step, value, wall_s| MetricRow {
        name: name.to_string(),
        step,
        value,
        wall_s,
    };
    let a = store.metrics("run-a", None).unwrap();
    assert_eq!(a[0].name, "grad_norm");
    assert!(a[0].value.is_nan() && a[0].wall_s.is_nan());
    assert_eq!(
        a[1..],
        [
            row("loss", 0, 3.0, 0.123456),
            row("loss", 1, 2.0, 0.25),
            row("loss", 1, 1.5, 0.26),
        ]
    );
    assert_eq!(
        store.metrics("run-b", Some("loss")).unwrap(),
        [row("loss", 0, 7.0, 1.0)]
    );
    assert_eq!(
        store.final_metrics("run-a").unwrap()[1],
        ("loss".to_string(), 1.5, 1)
    );
    // The view keeps the old columns for sqlite3 and pandas; new rows appear in it too.
    store
        .log_metrics("run-b", &[metric("loss", 1, 6.0)])
        .unwrap();
    let view: Vec<(String, String, i64, f64, f64)> = {
        let conn = store.conn();
        let mut stmt = conn
            .prepare(
                "SELECT run_key, name, step, value, wall_s FROM metrics
                 WHERE run_key = 'run-b' AND name = 'loss' ORDER BY step",
            )
            .unwrap();
        let rows = stmt
            .query_map([], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?))
            })
            .unwrap();
        rows.map(Result::unwrap).collect()
    };
    assert_eq!(
        view,
        [
            ("run-b".into(), "loss".into(), 0, 7.0, 1.0),
            ("run-b".into(), "loss".into(), 1, 6.0, 0.5)
        ]
    );
    // Deleting a run still takes its rows along.
    assert!(store.delete_run("run-a").unwrap());
    assert_eq!(count(&store, "metrics", "run-a"), 0);
    assert_eq!(count(&store, "metrics", "run-b"), 20_002);
}

#[test]
fn metric_rows_take_at_most_32_bytes_on_disk() {
    // As runs log them: 20 metrics per iteration, flushed 500 rows at a time, two runs.
    let (dir, store) = store_with_runs(&["a", "b"]);
    let names: Vec<String> = (0..20).map(|j| format!("theta/w_{j}")).collect();
    for key in ["a", "b"] {
        let rows: Vec<MetricRow> = (0..2_000u64)
            .flat_map(|k| {
                names
                    .iter()
                    .map(move |n| metric(n, k, 1.0 / (k as f64 + 1.5)))
            })
            .collect();
        for batch in rows.chunks(500) {
            store.log_metrics(key, batch).unwrap();
        }
    }
    drop(store); // the last connection checkpoints the write-ahead log into the file
    let bytes = std::fs::metadata(dir.path().join("oclab.db"))
        .unwrap()
        .len();
    let per_row = bytes as f64 / 80_000.0;
    eprintln!("{bytes} bytes for 80 000 metric rows: {per_row:.1} bytes/row");
    assert!(per_row <= 32.0, "{per_row} bytes per metric row");
}

#[test]
fn final_metrics_take_the_largest_step() {
    let (_dir, store) = store_with_runs(&["r"]);
    // Logged out of order, with a repeated final step: the later row wins.
    store
        .log_metrics(
            "r",
            &[
                metric("b", 5, 1.0),
                metric("a", 9, 9.0),
                metric("a", 2, 2.0),
                metric("b", 7, 3.0),
                metric("b", 7, 4.0),
            ],
        )
        .unwrap();
    assert_eq!(
        store.final_metrics("r").unwrap(),
        [("a".to_string(), 9.0, 9), ("b".to_string(), 4.0, 7)]
    );
    let all = store.metrics("r", None).unwrap();
    let order: Vec<(&str, u64)> = all.iter().map(|m| (m.name.as_str(), m.step)).collect();
    assert_eq!(order, [("a", 2), ("a", 9), ("b", 5), ("b", 7), ("b", 7)]);
    assert!(store.final_metrics("unknown").unwrap().is_empty());
}

#[test]
fn non_finite_values_are_stored_as_null() {
    let (_dir, store) = store_with_runs(&["r"]);
    store
        .log_metrics(
            "r",
            &[
                metric("x", 0, f64::NAN),
                metric("x", 1, f64::INFINITY),
                metric("x", 2, f64::NEG_INFINITY),
                metric("x", 3, 1.0),
            ],
        )
        .unwrap();
    store
        .set_params("r", ParamKind::Final, &[("k".to_string(), f64::NAN)])
        .unwrap();
    let nulls: i64 = store
        .conn()
        .query_row(
            "SELECT count(*) FROM metrics WHERE value IS NULL",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(nulls, 3);
    let values: Vec<f64> = store
        .metrics("r", Some("x"))
        .unwrap()
        .iter()
        .map(|m| m.value)
        .collect();
    assert!(values[..3].iter().all(|v| v.is_nan()));
    assert_eq!(values[3], 1.0);
    assert!(store.params("r").unwrap()[0].2.is_nan());
}

#[test]
fn params_upsert_and_order() {
    let (_dir, store) = store_with_runs(&["r"]);
    let kv = |k: &str, v: f64| (k.to_string(), v);
    store
        .set_params("r", ParamKind::True, &[kv("m", 1.0)])
        .unwrap();
    store
        .set_params("r", ParamKind::Initial, &[kv("m", 0.5), kv("l", 2.0)])
        .unwrap();
    store
        .set_params("r", ParamKind::Initial, &[kv("m", 0.7)])
        .unwrap();
    store
        .set_params("r", ParamKind::Final, &[kv("m", 0.9)])
        .unwrap();
    assert_eq!(
        store.params("r").unwrap(),
        [
            (ParamKind::Initial, "l".to_string(), 2.0),
            (ParamKind::Initial, "m".to_string(), 0.7),
            (ParamKind::Final, "m".to_string(), 0.9),
            (ParamKind::True, "m".to_string(), 1.0),
        ]
    );
}

#[test]
fn artifacts_upsert_and_hash() {
    let (dir, store) = store_with_runs(&["r"]);
    let file = dir.path().join("abc.txt");
    std::fs::write(&file, b"abc").unwrap();
    let (sha, bytes) = sha256_file(&file).unwrap();
    assert_eq!(
        sha,
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
    assert_eq!(bytes, 3);
    store.add_artifact("r", "log", "abc.txt", "old", 1).unwrap();
    store
        .add_artifact("r", "log", "abc.txt", &sha, bytes)
        .unwrap();
    assert_eq!(
        store.artifacts("r").unwrap(),
        [ArtifactRow {
            run_key: "r".to_string(),
            kind: "log".to_string(),
            rel_path: "abc.txt".to_string(),
            sha256: sha,
            bytes: 3,
        }]
    );
    let err = sha256_file(&dir.path().join("missing")).unwrap_err();
    assert!(err.to_string().contains("missing"), "{err}");
}

#[test]
fn find_run_by_prefix() {
    let (_dir, store) = store_with_runs(&["abcd1111", "abcd2222", "abce3333", "ab"]);
    assert_eq!(store.find_run("abcd1").unwrap().key, "abcd1111");
    assert_eq!(store.find_run("abce").unwrap().key, "abce3333");
    assert_eq!(store.find_run("abcd2222").unwrap().key, "abcd2222");
    // An exact key shorter than the prefix minimum still matches.
    assert_eq!(store.find_run("ab").unwrap().key, "ab");

    match store.find_run("abcd").unwrap_err() {
        StoreError::AmbiguousRun {
            candidates, total, ..
        } => {
            assert_eq!(candidates, ["abcd1111", "abcd2222"]);
            assert_eq!(total, 2);
        }
        e => panic!("unexpected {e}"),
    }
    let err = store.find_run("zzzz").unwrap_err();
    assert!(matches!(err, StoreError::NoSuchRun { .. }), "{err}");
    let err = store.find_run("abc").unwrap_err();
    assert!(matches!(err, StoreError::PrefixTooShort { .. }), "{err}");
    // Wildcards are literal.
    let err = store.find_run("abc%").unwrap_err();
    assert!(matches!(err, StoreError::NoSuchRun { .. }), "{err}");
}

#[test]
fn list_runs_filters_and_orders() {
    let (_dir, store) = temp_store();
    store.upsert_experiment("e1", "", "", "").unwrap();
    store.upsert_experiment("e2", "", "", "").unwrap();
    let run = |key: &str, exp: &str, env: &str, method: &str, seed: u64| {
        let mut r = new_run(key, seed);
        r.experiment = exp.to_string();
        r.env = env.to_string();
        r.method = method.to_string();
        store.begin_run(&r).unwrap();
    };
    run("k5", "e2", "a", "m", 0);
    run("k4", "e1", "b", "m", 0);
    run("k3", "e1", "a", "n", 0);
    run("k2", "e1", "a", "m", 10);
    run("k1", "e1", "a", "m", 2);
    store.finish_run("k3", RunStatus::Finished, None).unwrap();

    let keys = |f: RunFilter| -> Vec<String> {
        store
            .list_runs(&f)
            .unwrap()
            .into_iter()
            .map(|r| r.key)
            .collect()
    };
    assert_eq!(keys(RunFilter::default()), ["k1", "k2", "k3", "k4", "k5"]);
    let only = |exp: Option<&str>, status, env: Option<&str>, method: Option<&str>| RunFilter {
        experiment: exp.map(String::from),
        status,
        env: env.map(String::from),
        method: method.map(String::from),
    };
    assert_eq!(keys(only(Some("e2"), None, None, None)), ["k5"]);
    assert_eq!(
        keys(only(None, Some(RunStatus::Finished), None, None)),
        ["k3"]
    );
    assert_eq!(
        keys(only(Some("e1"), None, Some("a"), Some("m"))),
        ["k1", "k2"]
    );
    assert!(keys(only(Some("e3"), None, None, None)).is_empty());
}

#[test]
fn foreign_keys_are_enforced() {
    let (_dir, store) = store_with_runs(&["r"]);
    let err = store
        .log_metrics("ghost", &[metric("loss", 0, 1.0)])
        .unwrap_err();
    assert!(
        matches!(&err, StoreError::UnknownRun { key, .. } if key == "ghost"),
        "{err}"
    );
    let err = store
        .set_params("ghost", ParamKind::Final, &[("k".to_string(), 1.0)])
        .unwrap_err();
    assert!(matches!(err, StoreError::UnknownRun { .. }), "{err}");
    let err = store.add_artifact("ghost", "k", "p", "s", 1).unwrap_err();
    assert!(matches!(err, StoreError::UnknownRun { .. }), "{err}");
    let mut orphan = new_run("orphan", 0);
    orphan.experiment = "no-such-experiment".to_string();
    let err = store.begin_run(&orphan).unwrap_err();
    assert!(matches!(err, StoreError::UnknownExperiment { .. }), "{err}");
    // A failed batch leaves nothing behind.
    let err = store
        .log_metrics("r", &[metric("ok", 0, 1.0), metric("ok", u64::MAX, 1.0)])
        .unwrap_err();
    assert!(matches!(err, StoreError::OutOfRange { .. }), "{err}");
    assert!(store.metrics("r", None).unwrap().is_empty());
}

#[test]
fn out_of_range_seed_is_an_error() {
    let (_dir, store) = store_with_runs(&[]);
    let err = store.begin_run(&new_run("r", u64::MAX)).unwrap_err();
    assert!(matches!(err, StoreError::OutOfRange { .. }), "{err}");
    store.begin_run(&new_run("r", i64::MAX as u64)).unwrap();
    assert_eq!(store.find_run("r").unwrap().seed, i64::MAX as u64);
}

#[test]
fn corrupt_values_are_reported_not_panicked_on() {
    let (_dir, store) = store_with_runs(&["r"]);
    store
        .conn()
        .execute_batch("UPDATE runs SET seed = -1")
        .unwrap();
    let err = store.find_run("r").unwrap_err();
    assert!(matches!(err, StoreError::Corrupt { .. }), "{err}");
}

#[test]
fn store_is_shared_across_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Store>();

    let keys: Vec<String> = (0..8).map(|i| format!("run-{i}")).collect();
    let refs: Vec<&str> = keys.iter().map(String::as_str).collect();
    let (_dir, store) = store_with_runs(&refs);
    std::thread::scope(|s| {
        for key in &keys {
            let store = &store;
            s.spawn(move || {
                for step in 0..50 {
                    store
                        .log_metrics(key, &[metric("loss", step, 1.0)])
                        .unwrap();
                }
                store.finish_run(key, RunStatus::Finished, None).unwrap();
            });
        }
    });
    for key in &keys {
        assert_eq!(count(&store, "metrics", key), 50);
        assert_eq!(store.run_status(key).unwrap(), Some(RunStatus::Finished));
    }
}

#[test]
fn host_name_is_never_empty() {
    assert!(!host_name().is_empty());
}
