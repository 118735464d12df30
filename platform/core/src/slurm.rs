//! Slurm batch scripts for a sharded manifest (`oclab slurm`): an array job of one task per
//! shard, each `oclab run --shard I/N` into its own folder, and a merge job after it; and the
//! shards' progress, to resubmit the ones that did not finish.

use crate::identity::CODE_VERSION;
use crate::manifest::Manifest;
use crate::shard::Shard;
use crate::store::{RunStatus, Store, StoreError};
use std::collections::BTreeMap;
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

    /// The array job: task I runs shard I/N into [`SlurmJob::shard_folder`]. It takes over the
    /// runs a cancelled earlier task of its shard left `running` (`--take-over`): one task per
    /// shard folder runs at a time.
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
exec {oclab} run {manifest}{sets} --shard \"$SLURM_ARRAY_TASK_ID/{n}\" \\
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
            cpus = self.cpus,
        )
    }

    /// The merge job (submitted to start after every array task, however it ended): merges
    /// the shard folders into the results folder, writes the leaderboard, and fails — naming
    /// the retry command — when a shard did not finish all its runs.
    pub fn merge_script(&self) -> String {
        let name = self.job_name();
        let shards: Vec<String> = (1..=self.shards)
            .map(|i| quote(self.shard_folder(i)))
            .collect();
        format!(
            "{header}
# Written by `oclab slurm` ({version}) for experiment `{experiment}`: merges the shards of
# {array} into {results}.
set -uo pipefail
cd {workdir}
status=0
{oclab} merge \\
    {shards} \\
    --into {results} || status=$?
{oclab} leaderboard {experiment_q} --results {results} --out {board} || status=$?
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
            results = quote(&self.results),
            workdir = quote(&self.workdir),
            oclab = quote(&self.oclab),
            shards = shards.join(" \\\n    "),
            board = quote(self.leaderboard_path()),
            retry = quote(self.retry_command()),
        )
    }

    /// Writes both scripts (and creates the logs folder Slurm writes into); returns their paths.
    pub fn write_scripts(&self) -> std::io::Result<(PathBuf, PathBuf)> {
        let named = |path: &Path, e: std::io::Error| {
            std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
        };
        let logs = self.folder().join("logs");
        std::fs::create_dir_all(&logs).map_err(|e| named(&logs, e))?;
        let (array, merge) = (self.array_path(), self.merge_path());
        std::fs::write(&array, self.array_script()).map_err(|e| named(&array, e))?;
        std::fs::write(&merge, self.merge_script()).map_err(|e| named(&merge, e))?;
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

/// How far one shard got: of the runs it owns, how many its folder records finished.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardProgress {
    /// The shard.
    pub shard: Shard,
    /// Runs of the manifest in this shard.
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

/// The progress of every shard of `job`, read from the shard folders' stores (a folder
/// without a store has started nothing).
pub fn shard_progress(
    manifest: &Manifest,
    job: &SlurmJob,
) -> Result<Vec<ShardProgress>, StoreError> {
    (1..=job.shards)
        .map(|index| {
            let shard = Shard {
                index,
                count: job.shards,
            };
            let db = job.shard_folder(index).join("oclab.db");
            let store = match db.exists() {
                true => Some(Store::open_read_only(&db)?),
                false => None,
            };
            let mut progress = ShardProgress {
                shard,
                runs: 0,
                finished: 0,
                unfinished: BTreeMap::new(),
            };
            for (_, spec) in manifest
                .runs
                .iter()
                .enumerate()
                .filter(|(i, _)| shard.selects(*i))
            {
                progress.runs += 1;
                let status = match &store {
                    Some(s) => s.run_status(&spec.key(CODE_VERSION))?,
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
}
