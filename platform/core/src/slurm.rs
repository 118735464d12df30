//! Slurm batch scripts for a sharded manifest (`oclab slurm`): an array job of one task per
//! shard, each `oclab run --shard I/N` into its own folder, and a merge job after it; and the
//! shards' progress, to resubmit the ones that did not finish.

use crate::identity::CODE_VERSION;
use crate::leaderboard::median;
use crate::manifest::Manifest;
use crate::shard::{Shard, ShardPlan};
use crate::store::{RunFilter, RunStatus, Store, StoreError};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// An `oclab slurm` job: what it runs, where, and with which resources. Paths are absolute
/// (the tasks run on other nodes, from the same shared file system).
#[derive(Clone, Debug)]
pub struct SlurmJob {
    /// The experiment's name (the manifest's `name`).
    pub experiment: String,
    /// The manifest file.
    pub manifest: PathBuf,
    /// `--set` overrides, as `LABEL.SETTING=VALUE` (passed on to every task).
    pub overrides: Vec<String>,
    /// Number of shards, one array task each.
    pub shards: usize,
    /// The results folder: shards write `shard-I-of-N/` in it; the merge fills it.
    pub results: PathBuf,
    /// The `oclab` binary the tasks run.
    pub oclab: PathBuf,
    /// The working directory of the tasks.
    pub workdir: PathBuf,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` of each task (Slurm's formats: `30`, `2:00:00`, `1-0`).
    pub time: Option<String>,
    /// `--cpus-per-task`: the task's `--jobs`.
    pub cpus: usize,
    /// `--mem` of each task (`4G`).
    pub mem: Option<String>,
}

impl SlurmJob {
    /// The jobs' name: `oclab-` and the experiment's name, with characters a job name should
    /// not hold replaced by `_`.
    pub fn job_name(&self) -> String {
        let clean: String = self
            .experiment
            .chars()
            .map(|c| match c.is_ascii_alphanumeric() || "-_.".contains(c) {
                true => c,
                false => '_',
            })
            .collect();
        format!("oclab-{clean}")
    }

    /// The results folder of shard `index` (1-based), as `oclab run --shard` names it.
    pub fn shard_folder(&self, index: usize) -> PathBuf {
        self.results
            .join(format!("shard-{index}-of-{}", self.shards))
    }

    /// Where the scripts and the tasks' logs go: `<results>/slurm/`.
    pub fn folder(&self) -> PathBuf {
        self.results.join("slurm")
    }

    /// The array job's script file.
    pub fn array_path(&self) -> PathBuf {
        self.folder().join(format!("{}.sbatch", self.job_name()))
    }

    /// The merge job's script file.
    pub fn merge_path(&self) -> PathBuf {
        self.folder()
            .join(format!("{}-merge.sbatch", self.job_name()))
    }

    /// The shard plan the tasks share.
    pub fn plan_path(&self) -> PathBuf {
        self.folder().join(format!("{}.plan.json", self.job_name()))
    }

    /// The merged leaderboard the merge job writes.
    pub fn leaderboard_path(&self) -> PathBuf {
        self.folder()
            .join(format!("{}-leaderboard.txt", self.job_name()))
    }

    /// The `oclab slurm` command line that resubmits the shards that did not finish.
    pub fn retry_command(&self) -> String {
        let mut words = vec![
            quote(&self.oclab),
            "slurm".into(),
            quote(&self.manifest),
            format!("--shards {}", self.shards),
            format!("--results {}", quote(&self.results)),
        ];
        words.extend(self.overrides.iter().map(|o| format!("--set {}", quote(o))));
        words.push("--retry-failed --submit".into());
        words.join(" ")
    }

    fn header(&self, name: &str, log: &str, cpus: usize) -> String {
        let mut lines = vec![
            "#!/bin/bash".to_string(),
            format!("#SBATCH --job-name={name}"),
            format!(
                "#SBATCH --output={}",
                self.folder().join("logs").join(log).display()
            ),
            format!("#SBATCH --cpus-per-task={cpus}"),
        ];
        let optional = [
            ("partition", &self.partition),
            ("time", &self.time),
            ("mem", &self.mem),
        ];
        for (flag, value) in optional {
            if let Some(v) = value {
                lines.push(format!("#SBATCH --{flag}={v}"));
            }
        }
        lines.join("\n")
    }

    /// The array job: task I runs its part of the plan ([`SlurmJob::plan_path`]) into
    /// [`SlurmJob::shard_folder`]. It takes over the runs a cancelled earlier task of its shard
    /// left `running` (`--take-over`): one task per shard folder runs at a time.
    pub fn array_script(&self) -> String {
        let name = self.job_name();
        let sets: String = self
            .overrides
            .iter()
            .map(|o| format!(" --set {}", quote(o)))
            .collect();
        format!(
            "{header}
#SBATCH --array=1-{n}
# Written by `oclab slurm` ({version}) for experiment `{experiment}`: task I runs shard I/{n}
# of the manifest into {results}/shard-I-of-{n}; the job {merge} merges them.
set -euo pipefail
cd {workdir}
exec {oclab} run {manifest}{sets} --shard \"$SLURM_ARRAY_TASK_ID/{n}\" --plan {plan} \\
    --results {results}/\"shard-$SLURM_ARRAY_TASK_ID-of-{n}\" \\
    --jobs \"${{SLURM_CPUS_PER_TASK:-{cpus}}}\" --take-over --quiet
",
            header = self.header(&name, &format!("{name}-%A_%a.out"), self.cpus),
            n = self.shards,
            version = CODE_VERSION,
            experiment = self.experiment,
            results = quote(&self.results),
            merge = self.merge_path().display(),
            workdir = quote(&self.workdir),
            oclab = quote(&self.oclab),
            manifest = quote(&self.manifest),
            plan = quote(self.plan_path()),
            cpus = self.cpus,
        )
    }

    /// The merge job (submitted to start after every array task, however it ended): merges
    /// every shard folder that has a store into the results folder, writes the leaderboard,
    /// and fails — naming the retry command — when a shard of `planned` (those the plan gives
    /// runs) wrote no store or did not finish all its runs.
    pub fn merge_script(&self, planned: &[usize]) -> String {
        let name = self.job_name();
        let planned: Vec<String> = planned.iter().map(usize::to_string).collect();
        format!(
            "{header}
# Written by `oclab slurm` ({version}) for experiment `{experiment}`: merges the shards of
# {array} into {results}.
set -uo pipefail
cd {workdir}
status=0
folders=()
for i in $(seq 1 {n}); do
    folder={results}/\"shard-$i-of-{n}\"
    if [ -e \"$folder/oclab.db\" ]; then
        folders+=(\"$folder\")
    elif [[ \" {planned} \" == *\" $i \"* ]]; then
        echo \"shard $i/{n} wrote no store: its task never ran, or failed before its first run\"
        status=1
    fi
done
if [ ${{#folders[@]}} -gt 0 ]; then
    {oclab} merge \"${{folders[@]}}\" --into {results} || status=$?
    {oclab} leaderboard {experiment_q} --results {results} --out {board} || status=$?
fi
if [ \"$status\" != 0 ]; then
    echo \"oclab: some shards did not finish (above); resubmit them with:\" >&2
    echo {retry} >&2
fi
exit \"$status\"
",
            header = self.header(&format!("{name}-merge"), &format!("{name}-merge-%j.out"), 1),
            version = CODE_VERSION,
            experiment = self.experiment,
            experiment_q = quote(&self.experiment),
            array = self.array_path().display(),
            n = self.shards,
            planned = planned.join(" "),
            results = quote(&self.results),
            workdir = quote(&self.workdir),
            oclab = quote(&self.oclab),
            board = quote(self.leaderboard_path()),
            retry = quote(self.retry_command()),
        )
    }

    /// Writes both scripts (and creates the logs folder Slurm writes into); returns their
    /// paths. `planned`: the shards the plan gives runs.
    pub fn write_scripts(&self, planned: &[usize]) -> std::io::Result<(PathBuf, PathBuf)> {
        let named = |path: &Path, e: std::io::Error| {
            std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
        };
        let logs = self.folder().join("logs");
        std::fs::create_dir_all(&logs).map_err(|e| named(&logs, e))?;
        let (array, merge) = (self.array_path(), self.merge_path());
        std::fs::write(&array, self.array_script()).map_err(|e| named(&array, e))?;
        std::fs::write(&merge, self.merge_script(planned)).map_err(|e| named(&merge, e))?;
        Ok((array, merge))
    }
}

/// A word for bash: single-quoted unless it is plainly safe.
fn quote(word: impl AsRef<std::ffi::OsStr>) -> String {
    let word = word.as_ref().to_string_lossy();
    let safe = |c: char| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c);
    if !word.is_empty() && word.chars().all(safe) {
        word.into_owned()
    } else {
        format!("'{}'", word.replace('\'', "'\\''"))
    }
}

/// The stores a plan learns from: the results folder's (the merged runs) and the shard folders'.
fn stores(job: &SlurmJob) -> Result<Vec<Store>, StoreError> {
    std::iter::once(job.results.join("oclab.db"))
        .chain((1..=job.shards).map(|i| job.shard_folder(i).join("oclab.db")))
        .filter(|db| db.exists())
        .map(|db| Store::open_read_only(&db))
        .collect()
}

/// The shard plan of `manifest`'s runs that have not finished in the results folder or a shard
/// folder yet, balanced by their expected costs ([`expected_seconds`] over the wall times of
/// the experiment's finished runs there); returns it with the number of runs left out.
pub fn make_plan(manifest: &Manifest, job: &SlurmJob) -> Result<(ShardPlan, usize), StoreError> {
    let filter = RunFilter {
        experiment: Some(manifest.name.clone()),
        status: Some(RunStatus::Finished),
        ..RunFilter::default()
    };
    let mut finished = HashSet::new();
    let mut samples = Vec::new();
    for store in stores(job)? {
        for run in store.list_runs(&filter)? {
            if let Some(wall) = run.wall_s {
                samples.push((run.env.clone(), run.method.clone(), wall));
            }
            finished.insert(run.key);
        }
    }
    let runs: Vec<(String, f64)> = manifest
        .runs
        .iter()
        .map(|spec| (spec.key(CODE_VERSION), spec))
        .filter(|(key, _)| !finished.contains(key))
        .map(|(key, spec)| {
            let cost = expected_seconds(&samples, &spec.env.label, &spec.method.label);
            (key, cost)
        })
        .collect();
    let done = manifest.runs.len() - runs.len();
    Ok((ShardPlan::balance(&manifest.name, &runs, job.shards), done))
}

/// The expected wall time of a run of `env` × `method`: the median of the finished runs of
/// the same pair in `samples` (env, method, seconds); without any, the median of all; with no
/// sample at all, 1 (every run alike: the plan is round-robin).
pub fn expected_seconds(samples: &[(String, String, f64)], env: &str, method: &str) -> f64 {
    let pair: Vec<f64> = samples
        .iter()
        .filter(|(e, m, _)| e == env && m == method)
        .map(|s| s.2)
        .collect();
    let all: Vec<f64> = samples.iter().map(|s| s.2).collect();
    median(&pair).or_else(|| median(&all)).unwrap_or(1.0)
}

/// How far one shard got: of the runs its plan part holds, how many its folder records finished.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardProgress {
    /// The shard.
    pub shard: Shard,
    /// Runs in this shard's part of the plan.
    pub runs: usize,
    /// Of them, finished in the shard's folder.
    pub finished: usize,
    /// The others, by status; `None`: never started (or no store yet).
    pub unfinished: BTreeMap<Option<RunStatus>, usize>,
}

impl ShardProgress {
    /// Whether every run of the shard finished.
    pub fn done(&self) -> bool {
        self.finished == self.runs
    }
}

/// The progress of every shard of `plan`, read from the shard folders' stores (a folder
/// without a store has started nothing).
pub fn shard_progress(plan: &ShardPlan, job: &SlurmJob) -> Result<Vec<ShardProgress>, StoreError> {
    plan.parts
        .iter()
        .enumerate()
        .map(|(i, part)| {
            let shard = Shard {
                index: i + 1,
                count: plan.parts.len(),
            };
            let db = job.shard_folder(shard.index).join("oclab.db");
            let store = match db.exists() {
                true => Some(Store::open_read_only(&db)?),
                false => None,
            };
            let mut progress = ShardProgress {
                shard,
                runs: part.len(),
                finished: 0,
                unfinished: BTreeMap::new(),
            };
            for run in part {
                let status = match &store {
                    Some(s) => s.run_status(&run.key)?,
                    None => None,
                };
                match status {
                    Some(RunStatus::Finished) => progress.finished += 1,
                    other => *progress.unfinished.entry(other).or_default() += 1,
                }
            }
            Ok(progress)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_quoted_for_bash() {
        assert_eq!(quote("/scratch/r-1/x.toml"), "/scratch/r-1/x.toml");
        assert_eq!(quote("my results"), "'my results'");
        assert_eq!(quote("it's"), "'it'\\''s'");
        assert_eq!(quote(""), "''");
        assert_eq!(quote("pdp.lr=1e-3"), "pdp.lr=1e-3");
        assert_eq!(quote("x0=[1.0, 0.0]"), "'x0=[1.0, 0.0]'");
    }

    #[test]
    fn expected_costs_come_from_the_same_pair_then_from_all_runs() {
        let s = |e: &str, m: &str, w: f64| (e.to_string(), m.to_string(), w);
        let samples = [
            s("arm", "pdp", 9.0),
            s("arm", "pdp", 11.0),
            s("arm", "pdp", 30.0),
            s("pendulum", "pdp", 1.0),
        ];
        assert_eq!(expected_seconds(&samples, "arm", "pdp"), 11.0);
        assert_eq!(expected_seconds(&samples, "pendulum", "pdp"), 1.0);
        assert_eq!(
            expected_seconds(&samples, "rocket", "pdp"),
            10.0,
            "median of all four"
        );
        assert_eq!(expected_seconds(&[], "arm", "pdp"), 1.0);
    }
}
