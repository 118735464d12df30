//! Read-only queries. Asking about an unknown run key gives empty results, not an error.

use rusqlite::{params, OptionalExtension, Row};

use super::{
    ArtifactRow, ExperimentRow, MetricRow, ParamKind, RunFilter, RunRow, RunStatus, Store,
    StoreError, MIN_KEY_PREFIX,
};

/// At most this many keys are listed in an ambiguous-prefix error.
const MAX_CANDIDATES: usize = 10;

const RUN_COLUMNS: &str = "key, experiment, env, method, seed, settings_json, status, error,
     started_at, ended_at, wall_s, code_version, host, pid, stop_reason";

fn run_row(r: &Row<'_>) -> rusqlite::Result<RunRow> {
    Ok(RunRow {
        key: r.get(0)?,
        experiment: r.get(1)?,
        env: r.get(2)?,
        method: r.get(3)?,
        seed: r.get(4)?,
        settings_json: r.get(5)?,
        status: r.get(6)?,
        error: r.get(7)?,
        started_at: r.get(8)?,
        ended_at: r.get(9)?,
        wall_s: r.get(10)?,
        code_version: r.get(11)?,
        host: r.get(12)?,
        pid: r.get(13)?,
        stop_reason: r.get(14)?,
    })
}

/// NULL means "not a finite number"; NaN is the closest f64.
fn real(r: &Row<'_>, i: usize) -> rusqlite::Result<f64> {
    Ok(r.get::<_, Option<f64>>(i)?.unwrap_or(f64::NAN))
}

fn experiment_row(r: &Row<'_>) -> rusqlite::Result<ExperimentRow> {
    Ok(ExperimentRow {
        name: r.get(0)?,
        description: r.get(1)?,
        manifest_path: r.get(2)?,
        manifest_text: r.get(3)?,
        created_at: r.get(4)?,
        updated_at: r.get(5)?,
    })
}

impl Store {
    /// Runs a query and collects its rows, with errors naming the store.
    fn rows<T>(
        &self,
        action: &'static str,
        sql: &str,
        args: impl rusqlite::Params,
        f: impl FnMut(&Row<'_>) -> rusqlite::Result<T>,
    ) -> Result<Vec<T>, StoreError> {
        let err = self.sql_err(action);
        let conn = self.conn();
        let mut stmt = conn.prepare_cached(sql).map_err(&err)?;
        let rows = stmt.query_map(args, f).map_err(&err)?;
        rows.collect::<Result<Vec<T>, _>>().map_err(&err)
    }

    /// The status of run `key`, or `None` if there is no such run.
    pub fn run_status(&self, key: &str) -> Result<Option<RunStatus>, StoreError> {
        self.conn()
            .query_row("SELECT status FROM runs WHERE key = ?1", [key], |r| {
                r.get(0)
            })
            .optional()
            .map_err(self.sql_err("reading the run status"))
    }

    /// Runs matching `filter`, ordered by experiment, env, method, seed, key.
    pub fn list_runs(&self, filter: &RunFilter) -> Result<Vec<RunRow>, StoreError> {
        let sql = format!(
            "SELECT {RUN_COLUMNS} FROM runs
             WHERE (?1 IS NULL OR experiment = ?1) AND (?2 IS NULL OR status = ?2)
               AND (?3 IS NULL OR env = ?3) AND (?4 IS NULL OR method = ?4)
             ORDER BY experiment, env, method, seed, key"
        );
        self.rows(
            "listing runs",
            &sql,
            params![filter.experiment, filter.status, filter.env, filter.method],
            run_row,
        )
    }

    /// The run whose key is `key_or_prefix`, or else the only run whose key
    /// starts with it (at least [`MIN_KEY_PREFIX`] characters).
    pub fn find_run(&self, key_or_prefix: &str) -> Result<RunRow, StoreError> {
        let exact = self.rows(
            "looking up the run",
            &format!("SELECT {RUN_COLUMNS} FROM runs WHERE key = ?1"),
            [key_or_prefix],
            run_row,
        )?;
        if let Some(run) = exact.into_iter().next() {
            return Ok(run);
        }
        let len = key_or_prefix.chars().count();
        if len < MIN_KEY_PREFIX {
            return Err(StoreError::PrefixTooShort {
                prefix: key_or_prefix.to_string(),
                min: MIN_KEY_PREFIX,
            });
        }
        // substr, not LIKE/GLOB: keys may contain wildcard characters.
        let mut matches = self.rows(
            "looking up the run",
            &format!("SELECT {RUN_COLUMNS} FROM runs WHERE substr(key, 1, ?2) = ?1 ORDER BY key"),
            params![key_or_prefix, i64::try_from(len).unwrap_or(i64::MAX)],
            run_row,
        )?;
        match matches.len() {
            0 => Err(StoreError::NoSuchRun {
                path: self.path.clone(),
                query: key_or_prefix.to_string(),
            }),
            1 => Ok(matches.remove(0)),
            total => Err(StoreError::AmbiguousRun {
                path: self.path.clone(),
                prefix: key_or_prefix.to_string(),
                candidates: matches
                    .into_iter()
                    .take(MAX_CANDIDATES)
                    .map(|r| r.key)
                    .collect(),
                total,
            }),
        }
    }

    /// A run's parameters, ordered initial, final, true, then by name.
    /// NaN stands for a stored NULL (not a finite number).
    pub fn params(&self, key: &str) -> Result<Vec<(ParamKind, String, f64)>, StoreError> {
        self.rows(
            "reading parameters",
            "SELECT kind, name, value FROM params WHERE run_key = ?1
             ORDER BY CASE kind WHEN 'initial' THEN 0 WHEN 'final' THEN 1 ELSE 2 END, name",
            [key],
            |r| Ok((r.get(0)?, r.get(1)?, real(r, 2)?)),
        )
    }

    /// A run's metric rows (all, or only metric `name`), ordered by name, step
    /// and then logging order. NaN stands for a stored NULL.
    pub fn metrics(&self, key: &str, name: Option<&str>) -> Result<Vec<MetricRow>, StoreError> {
        let row = |r: &Row<'_>| {
            Ok(MetricRow {
                name: r.get(0)?,
                step: r.get(1)?,
                value: real(r, 2)?,
                wall_s: r
                    .get::<_, Option<i64>>(3)?
                    .map_or(f64::NAN, |us| us as f64 / 1e6),
            })
        };
        // Two statements, so that each reads the (run, metric) range of the clustered table.
        match name {
            Some(name) => self.rows(
                "reading metrics",
                "SELECT n.name, v.step, v.value, v.wall_us
                 FROM metric_names n CROSS JOIN metric_values v ON v.metric = n.id
                 WHERE n.name = ?2 AND v.run = (SELECT id FROM run_ids WHERE key = ?1)
                 ORDER BY v.step, v.seq",
                params![key, name],
                row,
            ),
            None => self.rows(
                "reading metrics",
                "SELECT n.name, v.step, v.value, v.wall_us
                 FROM metric_values v JOIN metric_names n ON n.id = v.metric
                 WHERE v.run = (SELECT id FROM run_ids WHERE key = ?1)
                 ORDER BY n.name, v.step, v.seq",
                [key],
                row,
            ),
        }
    }

    /// For each metric of a run, ordered by name: `(name, value, step)` of its
    /// row with the largest step (the last logged, if several share it).
    pub fn final_metrics(&self, key: &str) -> Result<Vec<(String, f64, u64)>, StoreError> {
        self.rows(
            "reading final metrics",
            // Per metric name, the last row of its (run, metric) range: index seeks, where a
            // window over the run's rows sorts all of them (CROSS JOIN keeps names outermost:
            // without statistics the planner would scan the run's rows instead).
            "WITH run AS (SELECT id FROM run_ids WHERE key = ?1),
             last AS (
                 SELECT n.id AS metric, n.name,
                        (SELECT step FROM metric_values WHERE run = (SELECT id FROM run)
                         AND metric = n.id ORDER BY step DESC, seq DESC LIMIT 1) AS step,
                        (SELECT seq FROM metric_values WHERE run = (SELECT id FROM run)
                         AND metric = n.id ORDER BY step DESC, seq DESC LIMIT 1) AS seq
                 FROM metric_names n)
             SELECT last.name, v.value, v.step FROM last CROSS JOIN metric_values v
                 ON v.run = (SELECT id FROM run) AND v.metric = last.metric
                 AND v.step = last.step AND v.seq = last.seq
             ORDER BY last.name",
            [key],
            |r| Ok((r.get(0)?, real(r, 1)?, r.get(2)?)),
        )
    }

    /// The distinct metric names a run logged, sorted.
    pub fn metric_names(&self, key: &str) -> Result<Vec<String>, StoreError> {
        self.rows(
            "reading metric names",
            "SELECT n.name FROM metric_names n
             WHERE EXISTS (SELECT 1 FROM metric_values v WHERE v.metric = n.id
                           AND v.run = (SELECT id FROM run_ids WHERE key = ?1))
             ORDER BY n.name",
            [key],
            |r| r.get(0),
        )
    }

    /// For each metric of a run, ordered by name: `(name, number of distinct steps)`, the
    /// length of its series (what the leaderboard counts as iterations).
    pub fn metric_step_counts(&self, key: &str) -> Result<Vec<(String, u64)>, StoreError> {
        self.rows(
            "counting metric steps",
            "SELECT n.name, count(DISTINCT v.step)
             FROM metric_values v JOIN metric_names n ON n.id = v.metric
             WHERE v.run = (SELECT id FROM run_ids WHERE key = ?1)
             GROUP BY v.metric ORDER BY n.name",
            [key],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
    }

    /// A run's artifacts, ordered by path.
    pub fn artifacts(&self, key: &str) -> Result<Vec<ArtifactRow>, StoreError> {
        self.rows(
            "reading artifacts",
            "SELECT run_key, kind, rel_path, sha256, bytes FROM artifacts
             WHERE run_key = ?1 ORDER BY rel_path",
            [key],
            |r| {
                Ok(ArtifactRow {
                    run_key: r.get(0)?,
                    kind: r.get(1)?,
                    rel_path: r.get(2)?,
                    sha256: r.get(3)?,
                    bytes: r.get(4)?,
                })
            },
        )
    }

    /// Every experiment, ordered by name.
    pub fn experiments(&self) -> Result<Vec<ExperimentRow>, StoreError> {
        self.rows(
            "listing experiments",
            "SELECT name, description, manifest_path, manifest_text, created_at, updated_at
             FROM experiments ORDER BY name",
            [],
            experiment_row,
        )
    }

    /// The experiment called `name`, if recorded.
    pub fn experiment(&self, name: &str) -> Result<Option<ExperimentRow>, StoreError> {
        Ok(self
            .rows(
                "reading the experiment",
                "SELECT name, description, manifest_path, manifest_text, created_at, updated_at
                 FROM experiments WHERE name = ?1",
                [name],
                experiment_row,
            )?
            .into_iter()
            .next())
    }
}
