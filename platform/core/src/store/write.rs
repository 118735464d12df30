//! Everything that changes the store. Each method is one transaction.

use std::collections::HashMap;

use rusqlite::{params, OptionalExtension, TransactionBehavior};

use super::{finite, host_name, is_foreign_key_violation, now, process_alive};
use super::{Claim, MetricRow, NewRun, ParamKind, RunStatus, Store, StoreError};

/// Error recorded on runs whose process vanished.
const STALE_ERROR: &str = "the process running it stopped (killed?) before it finished";

/// IMMEDIATE: take the write lock up front. A deferred transaction that reads
/// and then writes can fail with SQLITE_BUSY at once, without waiting.
const WRITE: TransactionBehavior = TransactionBehavior::Immediate;

impl Store {
    /// Records an experiment, or updates its description and manifest
    /// (keeping its `created_at`).
    pub fn upsert_experiment(
        &self,
        name: &str,
        description: &str,
        manifest_path: &str,
        manifest_text: &str,
    ) -> Result<(), StoreError> {
        self.writable("record an experiment")?;
        let err = self.sql_err("recording the experiment");
        let t = now();
        self.conn()
            .execute(
                "INSERT INTO experiments
                     (name, description, manifest_path, manifest_text, created_at, updated_at)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?5)
                 ON CONFLICT (name) DO UPDATE SET
                     description = excluded.description,
                     manifest_path = excluded.manifest_path,
                     manifest_text = excluded.manifest_text,
                     updated_at = excluded.updated_at",
                params![name, description, manifest_path, manifest_text, t],
            )
            .map_err(err)?;
        Ok(())
    }

    /// Starts a run: status `running`, `started_at` now. A run already stored
    /// under the same key (a forced rerun, or a retry of a failed or
    /// interrupted run) is replaced, and its params, metrics and artifacts
    /// deleted, in the same transaction.
    pub fn begin_run(&self, rec: &NewRun) -> Result<(), StoreError> {
        self.writable("start a run")?;
        let err = self.sql_err("starting the run");
        let mut conn = self.conn();
        let tx = conn.transaction_with_behavior(WRITE).map_err(&err)?;
        self.insert_run(&tx, rec)?;
        tx.commit().map_err(&err)?;
        Ok(())
    }

    /// Starts a run unless another process holds it: the check and the start are one
    /// write transaction, so of several `oclab run` on one store exactly one starts each run.
    /// A run `running` in a live process (this one included; on another host, any) is left
    /// alone ([`Claim::Running`]); a `finished` one too unless `replace_finished`
    /// ([`Claim::Finished`]); anything else is replaced as by [`Store::begin_run`].
    pub fn claim_run(&self, rec: &NewRun, replace_finished: bool) -> Result<Claim, StoreError> {
        self.writable("start a run")?;
        let err = self.sql_err("starting the run");
        let mut conn = self.conn();
        let tx = conn.transaction_with_behavior(WRITE).map_err(&err)?;
        let existing: Option<(RunStatus, String, i64)> = tx
            .prepare_cached("SELECT status, host, pid FROM runs WHERE key = ?1")
            .map_err(&err)?
            .query_row([&rec.key], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .optional()
            .map_err(&err)?;
        match existing {
            Some((RunStatus::Running, host, pid)) => {
                let alive = host != host_name()
                    || u32::try_from(pid).is_ok_and(|pid| process_alive(pid) != Some(false));
                if alive {
                    return Ok(Claim::Running { host, pid });
                }
            }
            Some((RunStatus::Finished, _, _)) if !replace_finished => return Ok(Claim::Finished),
            _ => {}
        }
        self.insert_run(&tx, rec)?;
        tx.commit().map_err(&err)?;
        Ok(Claim::Started)
    }

    /// Replaces the run under `rec.key` (cascading to its params, metrics and artifacts) by a
    /// new `running` one, inside `tx`.
    fn insert_run(&self, tx: &rusqlite::Transaction<'_>, rec: &NewRun) -> Result<(), StoreError> {
        let seed = self.to_i64(rec.seed, || {
            format!("seed {} of run `{}`", rec.seed, rec.key)
        })?;
        let err = self.sql_err("starting the run");
        tx.prepare_cached("DELETE FROM runs WHERE key = ?1")
            .and_then(|mut s| s.execute([&rec.key]))
            .map_err(&err)?;
        tx.prepare_cached(
            "INSERT INTO runs (key, experiment, env, method, seed, settings_json, status,
                               started_at, code_version, host, pid)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
        )
        .and_then(|mut s| {
            s.execute(params![
                rec.key,
                rec.experiment,
                rec.env,
                rec.method,
                seed,
                rec.settings_json,
                RunStatus::Running,
                now(),
                rec.code_version,
                rec.host,
                rec.pid,
            ])
        })
        .map_err(|e| {
            if is_foreign_key_violation(&e) {
                StoreError::UnknownExperiment {
                    path: self.path.clone(),
                    key: rec.key.clone(),
                    experiment: rec.experiment.clone(),
                }
            } else {
                err(e)
            }
        })?;
        tx.prepare_cached("INSERT INTO run_ids (key) VALUES (?1)")
            .and_then(|mut s| s.execute([&rec.key]))
            .map_err(&err)?;
        Ok(())
    }

    /// Ends a run: sets its final `status` (not `Running`), `error`,
    /// `ended_at` (now) and `wall_s`. Apart from [`Store::mark_stale_runs`],
    /// this is the only place a run's status changes after `begin_run`.
    pub fn finish_run(
        &self,
        key: &str,
        status: RunStatus,
        error: Option<&str>,
    ) -> Result<(), StoreError> {
        self.writable("finish a run")?;
        if status == RunStatus::Running {
            return Err(StoreError::InvalidArgument {
                path: self.path.clone(),
                what: format!(
                    "finish_run(`{key}`) needs a final status (finished, failed or interrupted), got running"
                ),
            });
        }
        let changed = self
            .conn()
            .prepare_cached(
                "UPDATE runs SET status = ?2, error = ?3, ended_at = ?4, wall_s = ?4 - started_at
                 WHERE key = ?1",
            )
            .and_then(|mut s| s.execute(params![key, status, error, now()]))
            .map_err(self.sql_err("finishing the run"))?;
        if changed == 0 {
            return Err(self.unknown_run(key, "end"));
        }
        Ok(())
    }

    /// Marks as `interrupted` the runs still `running` that were started on
    /// this host by a process that no longer exists (e.g. killed with SIGKILL).
    /// Returns how many were marked.
    ///
    /// Runs of this very process count as alive. `ended_at`/`wall_s` stay NULL:
    /// when the process died is unknown. Where liveness cannot be checked (no
    /// `/proc`), nothing is marked. A pid reused by an unrelated process makes
    /// its dead run look alive; that errs on the safe side.
    pub fn mark_stale_runs(&self) -> Result<usize, StoreError> {
        self.writable("mark stale runs")?;
        if process_alive(std::process::id()).is_none() {
            return Ok(0);
        }
        let err = self.sql_err("marking stale runs");
        let me = std::process::id();
        let mut conn = self.conn();
        let tx = conn.transaction_with_behavior(WRITE).map_err(&err)?;
        let candidates: Vec<(String, i64)> = {
            let mut stmt = tx
                .prepare("SELECT key, pid FROM runs WHERE status = 'running' AND host = ?1")
                .map_err(&err)?;
            let rows = stmt
                .query_map([host_name()], |r| Ok((r.get(0)?, r.get(1)?)))
                .map_err(&err)?;
            rows.collect::<Result<_, _>>().map_err(&err)?
        };
        let mut marked = 0;
        for (key, pid) in candidates {
            // A pid that is not a valid u32 cannot belong to a live process.
            let alive =
                u32::try_from(pid).is_ok_and(|pid| pid == me || process_alive(pid) == Some(true));
            if !alive {
                marked += tx
                    .execute(
                        "UPDATE runs SET status = 'interrupted', error = ?2
                         WHERE key = ?1 AND status = 'running'",
                        params![key, STALE_ERROR],
                    )
                    .map_err(&err)?;
            }
        }
        tx.commit().map_err(&err)?;
        Ok(marked)
    }

    /// Marks interrupted every run recorded `running` by any process but this one, on any
    /// host; returns how many. For a results folder that only this process writes (a
    /// scheduler task's shard folder): a run a cancelled task left `running` on another node
    /// is dead, though that node cannot be asked ([`Store::mark_stale_runs`] only asks this
    /// one).
    pub fn take_over_runs(&self) -> Result<usize, StoreError> {
        self.writable("take over runs")?;
        let n = self
            .conn()
            .execute(
                "UPDATE runs SET status = 'interrupted', error = ?1
                 WHERE status = 'running' AND NOT (host = ?2 AND pid = ?3)",
                params![STALE_ERROR, host_name(), std::process::id()],
            )
            .map_err(self.sql_err("taking over runs"))?;
        Ok(n)
    }

    /// Stores parameter values of one kind for a run, replacing values of the
    /// same names; other names are kept. Non-finite values are stored as NULL.
    pub fn set_params(
        &self,
        key: &str,
        kind: ParamKind,
        values: &[(String, f64)],
    ) -> Result<(), StoreError> {
        self.writable("record parameters")?;
        let err = self.sql_err("recording parameters");
        let mut conn = self.conn();
        let tx = conn.transaction_with_behavior(WRITE).map_err(&err)?;
        {
            let mut stmt = tx
                .prepare_cached(
                    "INSERT INTO params (run_key, kind, name, value) VALUES (?1, ?2, ?3, ?4)
                     ON CONFLICT (run_key, kind, name) DO UPDATE SET value = excluded.value",
                )
                .map_err(&err)?;
            for (name, value) in values {
                stmt.execute(params![key, kind, name, finite(*value)])
                    .map_err(|e| self.fk_or(e, key, "parameters", &err))?;
            }
        }
        tx.commit().map_err(&err)?;
        Ok(())
    }

    /// Appends metric rows to a run, in one transaction. Non-finite values and
    /// wall times are stored as NULL ("not a finite number"); wall times are kept to the
    /// microsecond.
    pub fn log_metrics(&self, key: &str, rows: &[MetricRow]) -> Result<(), StoreError> {
        self.writable("log metrics")?;
        if rows.is_empty() {
            return Ok(());
        }
        let err = self.sql_err("logging metrics");
        let mut conn = self.conn();
        let tx = conn.transaction_with_behavior(WRITE).map_err(&err)?;
        {
            let run: i64 = tx
                .prepare_cached("SELECT id FROM run_ids WHERE key = ?1")
                .map_err(&err)?
                .query_row([key], |r| r.get(0))
                .optional()
                .map_err(&err)?
                .ok_or_else(|| self.unknown_run(key, "metrics"))?;
            let mut name_id = tx
                .prepare_cached(
                    "INSERT INTO metric_names (name) VALUES (?1)
                     ON CONFLICT (name) DO UPDATE SET name = name RETURNING id",
                )
                .map_err(&err)?;
            let mut ids: HashMap<&str, i64> = HashMap::new();
            let mut first = tx
                .prepare_cached(
                    "INSERT INTO metric_values (run, metric, step, seq, value, wall_us)
                     VALUES (?1, ?2, ?3, 0, ?4, ?5) ON CONFLICT DO NOTHING",
                )
                .map_err(&err)?;
            // A second row at the same step (rare): after the ones already there.
            let mut again = tx
                .prepare_cached(
                    "INSERT INTO metric_values (run, metric, step, seq, value, wall_us)
                     SELECT ?1, ?2, ?3, max(seq) + 1, ?4, ?5 FROM metric_values
                     WHERE run = ?1 AND metric = ?2 AND step = ?3",
                )
                .map_err(&err)?;
            for row in rows {
                let step = self.to_i64(row.step, || {
                    format!("step {} of metric `{}` of run `{key}`", row.step, row.name)
                })?;
                let metric = match ids.get(row.name.as_str()) {
                    Some(&id) => id,
                    None => {
                        let id = name_id.query_row([&row.name], |r| r.get(0)).map_err(&err)?;
                        ids.insert(&row.name, id);
                        id
                    }
                };
                let wall_us = finite(row.wall_s).map(|w| (w * 1e6).round() as i64);
                let args = params![run, metric, step, finite(row.value), wall_us];
                if first.execute(args).map_err(&err)? == 0 {
                    again.execute(args).map_err(&err)?;
                }
            }
        }
        tx.commit().map_err(&err)?;
        Ok(())
    }

    /// Records (or updates) a file a run produced; `rel_path` is relative to
    /// the results directory and identifies the artifact within the run.
    pub fn add_artifact(
        &self,
        key: &str,
        kind: &str,
        rel_path: &str,
        sha256: &str,
        bytes: u64,
    ) -> Result<(), StoreError> {
        self.writable("record an artifact")?;
        let size = self.to_i64(bytes, || format!("size {bytes} of artifact `{rel_path}`"))?;
        let err = self.sql_err("recording an artifact");
        self.conn()
            .prepare_cached(
                "INSERT INTO artifacts (run_key, kind, rel_path, sha256, bytes)
                 VALUES (?1, ?2, ?3, ?4, ?5)
                 ON CONFLICT (run_key, rel_path) DO UPDATE SET
                     kind = excluded.kind, sha256 = excluded.sha256, bytes = excluded.bytes",
            )
            .and_then(|mut s| s.execute(params![key, kind, rel_path, sha256, size]))
            .map_err(|e| self.fk_or(e, key, "artifacts", &err))?;
        Ok(())
    }

    /// Records how run `key`'s learning loop ended (see [`super::RunRow::stop_reason`]).
    pub fn set_stop_reason(&self, key: &str, reason: &str) -> Result<(), StoreError> {
        self.writable("record why a run stopped")?;
        let changed = self
            .conn()
            .execute(
                "UPDATE runs SET stop_reason = ?2 WHERE key = ?1",
                params![key, reason],
            )
            .map_err(self.sql_err("recording why the run stopped"))?;
        if changed == 0 {
            return Err(self.unknown_run(key, "record why it stopped"));
        }
        Ok(())
    }

    /// Deletes a run with its params, metrics and artifact records (not the
    /// artifact files). Returns whether the run existed.
    pub fn delete_run(&self, key: &str) -> Result<bool, StoreError> {
        self.writable("delete a run")?;
        let n = self
            .conn()
            .execute("DELETE FROM runs WHERE key = ?1", [key])
            .map_err(self.sql_err("deleting the run"))?;
        Ok(n > 0)
    }

    fn unknown_run(&self, key: &str, what: &'static str) -> StoreError {
        StoreError::UnknownRun {
            path: self.path.clone(),
            key: key.to_string(),
            what,
        }
    }

    /// A foreign-key failure on a run's child row means the run key is unknown.
    fn fk_or(
        &self,
        e: rusqlite::Error,
        key: &str,
        what: &'static str,
        err: &impl Fn(rusqlite::Error) -> StoreError,
    ) -> StoreError {
        if is_foreign_key_violation(&e) {
            self.unknown_run(key, what)
        } else {
            err(e)
        }
    }
}
