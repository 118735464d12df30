//! Merging another results folder's store (a shard's) into this one: `oclab merge`.
//!
//! The other store is attached to this connection and copied run by run with
//! `INSERT … SELECT`, so no store is ever loaded into memory. Run and metric ids are local to
//! a file; runs are matched by key and metrics by name. One transaction per merged store:
//! a failure leaves this store as it was.

use std::path::{Path, PathBuf};

use rusqlite::{params, OptionalExtension, Transaction};

use super::{sha256_file, RunStatus, Store, StoreError};
use crate::identity::run_id;

/// What merging one store did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MergeReport {
    /// Runs this store did not have, copied with their run folders.
    pub added: usize,
    /// Runs this store had unfinished (failed, interrupted), replaced by the other's finished run.
    pub replaced: usize,
    /// Finished runs both stores hold with the same results: nothing to do.
    pub identical: usize,
    /// Runs the other store has unfinished while this one has them finished or unfinished
    /// already: this store's record is kept.
    pub kept: usize,
    /// Runs, or experiments, that could not be merged, and why; this store's records are kept.
    pub conflicts: Vec<MergeConflict>,
    /// The other store's runs that did not finish (failed, interrupted, running).
    pub unfinished: Vec<UnfinishedRun>,
}

/// A run (or a whole experiment, with `key` empty) left out of a merge.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeConflict {
    /// The experiment.
    pub experiment: String,
    /// The run key; empty when the experiment itself conflicts.
    pub key: String,
    /// Why, in words that say what to do.
    pub reason: String,
}

/// A run of the merged store that did not finish there.
#[derive(Clone, Debug, PartialEq)]
pub struct UnfinishedRun {
    /// The run key.
    pub key: String,
    /// Its status there.
    pub status: RunStatus,
    /// Its error, if it recorded one.
    pub error: Option<String>,
}

/// The metrics that measure time, not results: two runs of the same key differ there.
const TIMING_METRICS: &str = "time/%";

impl Store {
    /// Merges the store of the results folder `other` (its `oclab.db` and `runs/`) into this
    /// one, whose results folder is this file's folder.
    ///
    /// Runs are matched by key. A run this store lacks is copied with its parameters, metrics,
    /// artifact records and run folder; one it holds unfinished is replaced by the other's
    /// finished run; a finished run in both is compared (parameters and metric values, not
    /// wall times nor `time/*` metrics) and, if the results differ, reported in
    /// [`MergeReport::conflicts`] and left as this store has it. So merging twice changes
    /// nothing. An experiment recorded from two different manifest files is a conflict too:
    /// none of its runs are merged (the same file edited between runs is not). Artifact files are checked against their recorded
    /// SHA-256 before they are copied.
    pub fn merge_from(&self, other: &Path) -> Result<MergeReport, StoreError> {
        self.writable("merge another store")?;
        let source = other.join("oclab.db");
        // Validates the file (a store, of this schema) without writing to it.
        drop(Store::open_read_only(&source)?);
        let here = self.path.parent().unwrap_or(Path::new(".")).to_path_buf();
        if same_file(&source, &self.path) == Some(true) {
            return Err(StoreError::InvalidArgument {
                path: source,
                what: "it is the store being merged into; name another results folder".into(),
            });
        }
        let err = self.sql_err("merging another store");
        let mut conn = self.conn();
        conn.execute(
            "ATTACH DATABASE ?1 AS other",
            [source.to_string_lossy().as_ref()],
        )
        .map_err(&err)?;
        let merged = (|| {
            let tx = conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
                .map_err(&err)?;
            let mut merge = Merge {
                store: self,
                tx: &tx,
                from: other,
                into: &here,
                report: MergeReport::default(),
                staged: Vec::new(),
            };
            let all = merge.all();
            let (report, staged) = (merge.report, merge.staged);
            let done = all.and_then(|()| tx.commit().map_err(&err));
            if let Err(e) = done {
                for (part, _) in &staged {
                    let _ = std::fs::remove_dir_all(part);
                }
                return Err(e);
            }
            // The records are in; now the folders they name take their places.
            for (part, to) in &staged {
                let placed = match to.exists() {
                    true => std::fs::remove_dir_all(to),
                    false => Ok(()),
                };
                placed
                    .and_then(|()| std::fs::rename(part, to))
                    .map_err(|e| StoreError::Io {
                        path: to.clone(),
                        action: "putting a merged run folder in place",
                        source: e,
                    })?;
            }
            Ok(report)
        })();
        // Detached whatever happened, so the connection serves the next call.
        let detached = conn.execute("DETACH DATABASE other", []).map_err(&err);
        let report = merged?;
        detached?;
        Ok(report)
    }
}

/// Whether `a` and `b` name the same file; `None` if either does not resolve.
fn same_file(a: &Path, b: &Path) -> Option<bool> {
    Some(std::fs::canonicalize(a).ok()? == std::fs::canonicalize(b).ok()?)
}

/// One merge in progress, inside its transaction.
struct Merge<'a> {
    store: &'a Store,
    tx: &'a Transaction<'a>,
    /// The other results folder.
    from: &'a Path,
    /// This results folder.
    into: &'a Path,
    report: MergeReport,
    /// Run folders copied beside their places (`runs/.<id>.merging`), moved in after the
    /// commit: (staged copy, its place).
    staged: Vec<(PathBuf, PathBuf)>,
}

/// A run of the other store, as the merge sees it.
struct OtherRun {
    key: String,
    experiment: String,
    status: RunStatus,
    error: Option<String>,
}

impl Merge<'_> {
    fn err(&self) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
        self.store.sql_err("merging another store")
    }

    /// Every row of `sql` (with `params`), mapped by `map`.
    fn rows<T>(
        &self,
        sql: &str,
        params: impl rusqlite::Params,
        map: impl FnMut(&rusqlite::Row<'_>) -> rusqlite::Result<T>,
    ) -> Result<Vec<T>, StoreError> {
        let mut stmt = self.tx.prepare(sql).map_err(self.err())?;
        let rows = stmt.query_map(params, map).map_err(self.err())?;
        rows.collect::<Result<_, _>>().map_err(self.err())
    }

    fn all(&mut self) -> Result<(), StoreError> {
        let refused = self.experiments()?;
        self.tx
            .execute(
                "INSERT INTO main.metric_names (name) SELECT name FROM other.metric_names
                 WHERE true ON CONFLICT (name) DO NOTHING",
                [],
            )
            .map_err(self.err())?;
        // One row per run (not per metric): small enough to hold.
        let runs = self.rows(
            "SELECT key, experiment, status, error FROM other.runs ORDER BY key",
            [],
            |r| {
                Ok(OtherRun {
                    key: r.get(0)?,
                    experiment: r.get(1)?,
                    status: r.get(2)?,
                    error: r.get(3)?,
                })
            },
        )?;
        for run in runs {
            if refused.contains(&run.experiment) {
                continue;
            }
            if run.status != RunStatus::Finished {
                self.report.unfinished.push(UnfinishedRun {
                    key: run.key.clone(),
                    status: run.status,
                    error: run.error.clone(),
                });
            }
            self.run(&run)?;
        }
        Ok(())
    }

    /// Copies the other store's experiments, keeping the newer description and manifest text
    /// of one both have (a manifest edited between runs, a sweep extended); returns the names
    /// recorded here from another manifest file than there — two manifests of one name, as
    /// `oclab run` refuses them — whose runs are not merged.
    fn experiments(&mut self) -> Result<Vec<String>, StoreError> {
        let pairs: Vec<(String, String, String)> = self.rows(
            "SELECT o.name, m.manifest_path, o.manifest_path FROM other.experiments o
             JOIN main.experiments m ON m.name = o.name",
            [],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )?;
        // As the runner judges it: paths that no longer resolve are not held against a store.
        let clashes: Vec<String> = pairs
            .into_iter()
            .filter(|(_, here, there)| same_file(Path::new(here), Path::new(there)) == Some(false))
            .map(|(name, _, _)| name)
            .collect();
        for name in &clashes {
            self.report.conflicts.push(MergeConflict {
                experiment: name.clone(),
                key: String::new(),
                reason: format!(
                    "experiment `{name}` was run from another manifest file in {}; none of its runs were merged (merge it into another folder)",
                    self.from.display()
                ),
            });
        }
        let mut upsert = self
            .tx
            .prepare(
                "INSERT INTO main.experiments
                     (name, description, manifest_path, manifest_text, created_at, updated_at)
                 SELECT name, description, manifest_path, manifest_text, created_at, updated_at
                 FROM other.experiments WHERE name = ?1
                 ON CONFLICT (name) DO UPDATE SET
                     description = excluded.description,
                     manifest_text = excluded.manifest_text,
                     updated_at = excluded.updated_at
                 WHERE excluded.updated_at > main.experiments.updated_at",
            )
            .map_err(self.err())?;
        let names: Vec<String> =
            self.rows("SELECT name FROM other.experiments", [], |r| r.get(0))?;
        for name in names.iter().filter(|n| !clashes.contains(n)) {
            upsert.execute([name]).map_err(self.err())?;
        }
        Ok(clashes)
    }

    fn run(&mut self, run: &OtherRun) -> Result<(), StoreError> {
        let here: Option<RunStatus> = self
            .tx
            .query_row(
                "SELECT status FROM main.runs WHERE key = ?1",
                [&run.key],
                |r| r.get(0),
            )
            .optional()
            .map_err(self.err())?;
        let finished = run.status == RunStatus::Finished;
        match here {
            None => {
                if self.copy(run)? {
                    self.report.added += 1;
                }
            }
            Some(RunStatus::Finished) if finished => match self.difference(&run.key)? {
                None => self.report.identical += 1,
                Some(what) => self.conflict(
                    run,
                    format!(
                        "finished in both stores with different {what}; this store's record is kept (compare them with `oclab show {}` in each folder)",
                        run_id(&run.key)
                    ),
                ),
            },
            Some(_) if finished => {
                self.tx
                    .execute("DELETE FROM main.runs WHERE key = ?1", [&run.key])
                    .map_err(self.err())?;
                if self.copy(run)? {
                    self.report.replaced += 1;
                }
            }
            Some(_) => self.report.kept += 1,
        }
        Ok(())
    }

    fn conflict(&mut self, run: &OtherRun, reason: String) {
        self.report.conflicts.push(MergeConflict {
            experiment: run.experiment.clone(),
            key: run.key.clone(),
            reason,
        });
    }

    /// What differs between the finished run `key` of both stores: `None` if nothing.
    fn difference(&self, key: &str) -> Result<Option<&'static str>, StoreError> {
        let params: i64 = self
            .tx
            .query_row(
                "SELECT count(*) FROM (
                     SELECT kind, name, value FROM main.params WHERE run_key = ?1
                     EXCEPT SELECT kind, name, value FROM other.params WHERE run_key = ?1
                     UNION ALL
                     SELECT kind, name, value FROM other.params WHERE run_key = ?1
                     EXCEPT SELECT kind, name, value FROM main.params WHERE run_key = ?1)",
                [key],
                |r| r.get(0),
            )
            .map_err(self.err())?;
        if params > 0 {
            return Ok(Some("parameters"));
        }
        let id = |db: &str| -> Result<i64, StoreError> {
            self.tx
                .query_row(
                    &format!("SELECT id FROM {db}.run_ids WHERE key = ?1"),
                    [key],
                    |r| r.get(0),
                )
                .map_err(self.err())
        };
        let (here, there) = (id("main")?, id("other")?);
        // Both directions, each an anti-join on the clustered primary keys.
        let one_way = |a: &str, b: &str| {
            format!(
                "SELECT EXISTS (
                     SELECT 1 FROM {a}.metric_values v JOIN {a}.metric_names n ON n.id = v.metric
                     WHERE v.run = ?1 AND n.name NOT LIKE '{TIMING_METRICS}' AND NOT EXISTS (
                         SELECT 1 FROM {b}.metric_names m JOIN {b}.metric_values w
                         ON w.run = ?2 AND w.metric = m.id AND w.step = v.step AND w.seq = v.seq
                         WHERE m.name = n.name AND w.value IS v.value))"
            )
        };
        for (sql, ids) in [
            (one_way("main", "other"), [here, there]),
            (one_way("other", "main"), [there, here]),
        ] {
            let differs: bool = self
                .tx
                .query_row(&sql, ids, |r| r.get(0))
                .map_err(self.err())?;
            if differs {
                return Ok(Some("metric values"));
            }
        }
        Ok(None)
    }

    /// Copies run `run.key` (absent here) with its rows and its run folder. A run whose
    /// artifact files do not match their checksums is a conflict, not copied: returns false.
    fn copy(&mut self, run: &OtherRun) -> Result<bool, StoreError> {
        if let Err(reason) = self.copy_folder(&run.key) {
            self.conflict(run, reason);
            return Ok(false);
        }
        let err = self.err();
        let key = [&run.key];
        self.tx
            .execute(
                "INSERT INTO main.runs (key, experiment, env, method, seed, settings_json, status,
                     error, started_at, ended_at, wall_s, code_version, host, pid, stop_reason)
                 SELECT key, experiment, env, method, seed, settings_json,
                     iif(status = 'running', 'interrupted', status),
                     iif(status = 'running', ?2, error),
                     started_at, ended_at, wall_s, code_version, host, pid, stop_reason
                 FROM other.runs WHERE key = ?1",
                params![
                    run.key,
                    format!(
                        "still running in {} when it was merged (its process was killed, or the merge came too early)",
                        self.from.display()
                    )
                ],
            )
            .map_err(&err)?;
        let id: i64 = self
            .tx
            .query_row(
                "INSERT INTO main.run_ids (key) VALUES (?1) RETURNING id",
                key,
                |r| r.get(0),
            )
            .map_err(&err)?;
        self.tx
            .execute(
                "INSERT INTO main.params (run_key, kind, name, value)
                 SELECT run_key, kind, name, value FROM other.params WHERE run_key = ?1",
                key,
            )
            .map_err(&err)?;
        self.tx
            .execute(
                "INSERT INTO main.metric_values (run, metric, step, seq, value, wall_us)
                 SELECT ?2, m.id, v.step, v.seq, v.value, v.wall_us
                 FROM other.run_ids r JOIN other.metric_values v ON v.run = r.id
                 JOIN other.metric_names n ON n.id = v.metric
                 JOIN main.metric_names m ON m.name = n.name
                 WHERE r.key = ?1",
                params![run.key, id],
            )
            .map_err(&err)?;
        self.tx
            .execute(
                "INSERT INTO main.artifacts (run_key, kind, rel_path, sha256, bytes)
                 SELECT run_key, kind, rel_path, sha256, bytes FROM other.artifacts
                 WHERE run_key = ?1",
                key,
            )
            .map_err(&err)?;
        Ok(true)
    }

    /// Copies `runs/<id>/` of the other folder beside its place here, after checking its
    /// artifacts against their recorded checksums; [`Store::merge_from`] moves it in after
    /// the commit, so a failure never leaves half a folder, or a folder without its record.
    fn copy_folder(&mut self, key: &str) -> Result<(), String> {
        let rel = PathBuf::from("runs").join(run_id(key));
        let (from, to) = (self.from.join(&rel), self.into.join(&rel));
        let artifacts: Vec<(String, String)> = self
            .rows(
                "SELECT rel_path, sha256 FROM other.artifacts WHERE run_key = ?1",
                [key],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .map_err(|e| e.to_string())?;
        for (rel_path, sha) in &artifacts {
            let file = self.from.join(rel_path);
            match sha256_file(&file) {
                Ok((found, _)) if &found == sha => {}
                Ok(_) => {
                    return Err(format!(
                        "{} does not match the checksum its store recorded (corrupt or changed); the run was not merged",
                        file.display()
                    ))
                }
                Err(e) => return Err(format!("{e}; the run was not merged")),
            }
        }
        if !from.is_dir() {
            return Ok(()); // a run that failed before it wrote anything
        }
        let part = self
            .into
            .join("runs")
            .join(format!(".{}.merging", run_id(key)));
        let io = |what: &str, e: std::io::Error| format!("{what}: {e}; the run was not merged");
        let _ = std::fs::remove_dir_all(&part);
        copy_dir(&from, &part).map_err(|e| io(&format!("copying {}", from.display()), e))?;
        self.staged.push((part, to));
        Ok(())
    }
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), target)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::{host_name, MetricRow, NewRun, ParamKind};
    use super::*;
    use tempfile::TempDir;

    /// A results folder whose store holds experiment `exp` (manifest text `manifest`).
    fn folder(manifest: &str) -> (TempDir, Store) {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("oclab.db")).unwrap();
        store
            .upsert_experiment("exp", "", "m.toml", manifest)
            .unwrap();
        (dir, store)
    }

    /// Records run `key` with status `status`, a loss series scaled by `scale`, a timing
    /// metric, a parameter and an artifact file in its run folder.
    fn run(dir: &TempDir, store: &Store, key: &str, status: RunStatus, scale: f64) {
        store
            .begin_run(&NewRun {
                key: key.into(),
                experiment: "exp".into(),
                env: "pendulum".into(),
                method: "gd".into(),
                seed: 0,
                settings_json: "{}".into(),
                code_version: "test".into(),
                host: host_name(),
                pid: std::process::id(),
            })
            .unwrap();
        let rows: Vec<MetricRow> = (0..50)
            .flat_map(|step| {
                [
                    ("loss", scale / (1.0 + step as f64)),
                    ("time/iteration_ms", rand_ms(step)),
                ]
                .map(|(name, value)| MetricRow {
                    name: name.into(),
                    step,
                    value,
                    wall_s: rand_ms(step),
                })
            })
            .collect();
        store.log_metrics(key, &rows).unwrap();
        store
            .set_params(key, ParamKind::Final, &[("wq".into(), scale)])
            .unwrap();
        let rel = format!("runs/{}/trajectories.mcap", run_id(key));
        let file = dir.path().join(&rel);
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        std::fs::write(&file, format!("bytes of {key}")).unwrap();
        let (sha, bytes) = sha256_file(&file).unwrap();
        store
            .add_artifact(key, "trajectories", &rel, &sha, bytes)
            .unwrap();
        if status != RunStatus::Running {
            store
                .finish_run(
                    key,
                    status,
                    Some("why").filter(|_| status != RunStatus::Finished),
                )
                .unwrap();
        }
    }

    /// A different number at every call: wall times and timings differ between two runs of
    /// one key.
    fn rand_ms(step: u64) -> f64 {
        static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        (call % 97) as f64 + step as f64
    }

    fn loss(store: &Store, key: &str) -> Vec<f64> {
        store
            .metrics(key, Some("loss"))
            .unwrap()
            .iter()
            .map(|m| m.value)
            .collect()
    }

    fn total_rows(store: &Store) -> i64 {
        store
            .conn()
            .query_row("SELECT count(*) FROM metric_values", [], |r| r.get(0))
            .unwrap()
    }

    const KEYS: [&str; 4] = ["aaaa1111", "bbbb2222", "cccc3333", "dddd4444"];

    #[test]
    fn shards_merge_into_one_store_and_merging_again_changes_nothing() {
        let (a_dir, a) = folder("m");
        run(&a_dir, &a, KEYS[0], RunStatus::Finished, 1.0);
        run(&a_dir, &a, KEYS[1], RunStatus::Finished, 2.0);
        let (b_dir, b) = folder("m");
        run(&b_dir, &b, KEYS[2], RunStatus::Finished, 3.0);
        run(&b_dir, &b, KEYS[3], RunStatus::Failed, 4.0);
        let (into_dir, into) = folder("m");

        let first = into.merge_from(a_dir.path()).unwrap();
        assert_eq!((first.added, first.identical), (2, 0));
        let second = into.merge_from(b_dir.path()).unwrap();
        assert_eq!((second.added, second.unfinished.len()), (2, 1));
        assert_eq!(second.unfinished[0].key, KEYS[3]);
        assert_eq!(second.unfinished[0].status, RunStatus::Failed);
        for (key, source) in [(KEYS[0], &a), (KEYS[1], &a), (KEYS[2], &b), (KEYS[3], &b)] {
            assert_eq!(loss(&into, key), loss(source, key), "{key}");
            assert_eq!(into.params(key).unwrap(), source.params(key).unwrap());
            assert_eq!(
                into.run_status(key).unwrap(),
                source.run_status(key).unwrap()
            );
            let artifacts = into.artifacts(key).unwrap();
            assert_eq!(artifacts, source.artifacts(key).unwrap());
            let (sha, _) = sha256_file(&into_dir.path().join(&artifacts[0].rel_path)).unwrap();
            assert_eq!(sha, artifacts[0].sha256, "the run folder came along");
        }
        let rows = total_rows(&into);
        assert_eq!(rows, 4 * 100);

        for source in [a_dir.path(), b_dir.path()] {
            let again = into.merge_from(source).unwrap();
            assert_eq!(again.added + again.replaced, 0, "{again:?}");
            assert!(again.conflicts.is_empty(), "{again:?}");
        }
        assert_eq!(total_rows(&into), rows);
        assert_eq!(into.list_runs(&Default::default()).unwrap().len(), 4);
        let leftovers: Vec<_> = std::fs::read_dir(into_dir.path().join("runs"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }

    #[test]
    fn different_results_of_one_run_are_reported_and_not_overwritten() {
        let (a_dir, a) = folder("m");
        run(&a_dir, &a, KEYS[0], RunStatus::Finished, 1.0);
        let (b_dir, b) = folder("m");
        run(&b_dir, &b, KEYS[0], RunStatus::Finished, 1.5);
        let (c_dir, c) = folder("m");
        // Same results, other wall times and timing metrics: the same run.
        run(&c_dir, &c, KEYS[0], RunStatus::Finished, 1.0);
        let (_into_dir, into) = folder("m");
        into.merge_from(a_dir.path()).unwrap();

        let same = into.merge_from(c_dir.path()).unwrap();
        assert_eq!((same.identical, same.conflicts.len()), (1, 0), "{same:?}");
        let clash = into.merge_from(b_dir.path()).unwrap();
        assert_eq!(clash.conflicts.len(), 1, "{clash:?}");
        assert_eq!(clash.conflicts[0].key, KEYS[0]);
        assert!(clash.conflicts[0].reason.contains("different"), "{clash:?}");
        assert_eq!(loss(&into, KEYS[0]), loss(&a, KEYS[0]), "kept as it was");

        // Only the metric values differ from `a` when the parameters agree.
        b.set_params(KEYS[0], ParamKind::Final, &[("wq".into(), 1.0)])
            .unwrap();
        let clash = into.merge_from(b_dir.path()).unwrap();
        assert!(
            clash.conflicts[0].reason.contains("metric values"),
            "{clash:?}"
        );
    }

    #[test]
    fn an_unfinished_run_is_replaced_by_a_finished_one_never_the_reverse() {
        let (a_dir, a) = folder("m");
        run(&a_dir, &a, KEYS[0], RunStatus::Interrupted, 1.0);
        run(&a_dir, &a, KEYS[1], RunStatus::Running, 1.0);
        let (b_dir, b) = folder("m");
        run(&b_dir, &b, KEYS[0], RunStatus::Finished, 2.0);
        let (_into_dir, into) = folder("m");
        let first = into.merge_from(a_dir.path()).unwrap();
        assert_eq!(first.unfinished.len(), 2);
        // A run still `running` in a shard (killed) arrives interrupted, so it can be rerun.
        let killed = into.find_run(KEYS[1]).unwrap();
        assert_eq!(killed.status, RunStatus::Interrupted);
        assert!(killed.error.unwrap().contains("still running"));

        let second = into.merge_from(b_dir.path()).unwrap();
        assert_eq!(second.replaced, 1, "{second:?}");
        assert_eq!(into.run_status(KEYS[0]).unwrap(), Some(RunStatus::Finished));
        assert_eq!(loss(&into, KEYS[0]), loss(&b, KEYS[0]));
        let third = into.merge_from(a_dir.path()).unwrap();
        assert_eq!((third.kept, third.replaced), (2, 0), "{third:?}");
        assert_eq!(loss(&into, KEYS[0]), loss(&b, KEYS[0]));
    }

    #[test]
    fn corrupt_artifacts_and_other_manifests_are_conflicts_not_merged() {
        let (a_dir, a) = folder("m");
        run(&a_dir, &a, KEYS[0], RunStatus::Finished, 1.0);
        run(&a_dir, &a, KEYS[1], RunStatus::Finished, 1.0);
        let file = a_dir
            .path()
            .join(&a.artifacts(KEYS[1]).unwrap()[0].rel_path);
        std::fs::write(&file, "damaged").unwrap();
        let (into_dir, into) = folder("m");
        let report = into.merge_from(a_dir.path()).unwrap();
        assert_eq!(report.added, 1);
        assert_eq!(report.conflicts.len(), 1);
        assert!(
            report.conflicts[0].reason.contains("checksum"),
            "{report:?}"
        );
        assert_eq!(into.run_status(KEYS[1]).unwrap(), None);
        assert!(!into_dir.path().join("runs").join(run_id(KEYS[1])).exists());

        // Another manifest file of the same name: a conflict, none of its runs merged.
        let (b_dir, b) = folder("m");
        run(&b_dir, &b, KEYS[2], RunStatus::Finished, 1.0);
        let (first, second) = (a_dir.path().join("m.toml"), b_dir.path().join("m.toml"));
        for (file, store) in [(&first, &into), (&second, &b)] {
            std::fs::write(file, "name = \"exp\"").unwrap();
            let path = file.display().to_string();
            store.upsert_experiment("exp", "", &path, "m").unwrap();
        }
        let report = into.merge_from(b_dir.path()).unwrap();
        assert_eq!((report.added, report.conflicts.len()), (0, 1), "{report:?}");
        assert!(report.conflicts[0].key.is_empty());
        assert!(report.conflicts[0].reason.contains("another manifest file"));
        // The same file, edited since (a sweep extended): merged, the newer text kept.
        b.upsert_experiment("exp", "", &first.display().to_string(), "m, extended")
            .unwrap();
        let report = into.merge_from(b_dir.path()).unwrap();
        assert_eq!((report.added, report.conflicts.len()), (1, 0), "{report:?}");
        let text = into.experiment("exp").unwrap().unwrap().manifest_text;
        assert_eq!(text, "m, extended");

        let itself = into.merge_from(into_dir.path()).unwrap_err();
        assert!(itself.to_string().contains("merged into"), "{itself}");
        let missing = into
            .merge_from(&into_dir.path().join("nowhere"))
            .unwrap_err();
        assert!(matches!(missing, StoreError::Missing { .. }), "{missing}");
    }
}
