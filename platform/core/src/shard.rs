//! Shards: disjoint, deterministic parts of a manifest's expanded run list, so that N
//! processes (e.g. the tasks of a scheduler's array job) run one manifest between them, each
//! into its own results folder.

use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// The `index`-th (1-based) of `count` shards. Without a [`ShardPlan`], run `i` of the
/// expanded run list (manifest order) belongs to shard `i mod count + 1`: every run to exactly
/// one shard, the shards' sizes within one of each other (round-robin keeps a manifest's
/// consecutive, similar runs apart).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which shard, 1 ..= `count`.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl Shard {
    /// Whether run `position` (0-based, in the expanded run list) belongs to this shard.
    pub fn selects(&self, position: usize) -> bool {
        position % self.count + 1 == self.index
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    /// `I/N` with 1 ≤ I ≤ N, e.g. `2/8`.
    fn from_str(text: &str) -> Result<Self, String> {
        let bad = |why: &str| format!("shard `{text}`: {why} (write I/N with 1 ≤ I ≤ N, e.g. 2/8)");
        let (i, n) = text.split_once('/').ok_or_else(|| bad("no `/`"))?;
        let parse = |s: &str, what: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| bad(&format!("{what} `{s}` is not a whole number")))
        };
        let (index, count) = (parse(i, "I")?, parse(n, "N")?);
        if count == 0 {
            return Err(bad("N must be at least 1"));
        }
        if index == 0 || index > count {
            return Err(bad(&format!("I must be between 1 and {count}")));
        }
        Ok(Self { index, count })
    }
}

/// Which shard runs which run, balanced by the runs' expected costs: made once (by
/// `oclab slurm`, from the costs of runs that finished before), saved as JSON beside the
/// scripts, and read by every task, so that all agree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardPlan {
    /// The experiment it was made for.
    pub experiment: String,
    /// The runs of each shard (part `i` is shard `i + 1`).
    pub parts: Vec<Vec<PlannedRun>>,
}

/// A run in a [`ShardPlan`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// Its key.
    pub key: String,
    /// Its expected wall time in seconds (an estimate; see [`ShardPlan::balance`]).
    pub expected_s: f64,
}

impl ShardPlan {
    /// Splits `runs` (key, expected seconds) into `count` parts by longest processing time
    /// first: the runs by expected cost, largest first (equal costs in the given order), each
    /// to the part with the least expected work so far (ties: the lower index). The largest
    /// part exceeds the smallest by at most one run's cost; with equal costs it is round-robin.
    pub fn balance(experiment: &str, runs: &[(String, f64)], count: usize) -> Self {
        let mut order: Vec<usize> = (0..runs.len()).collect();
        order.sort_by(|&a, &b| runs[b].1.total_cmp(&runs[a].1).then(a.cmp(&b)));
        let mut parts: Vec<Vec<PlannedRun>> = vec![Vec::new(); count.max(1)];
        let mut loads = vec![0.0_f64; parts.len()];
        for i in order {
            let lightest = (0..loads.len())
                .min_by(|&a, &b| loads[a].total_cmp(&loads[b]).then(a.cmp(&b)))
                .unwrap_or(0);
            loads[lightest] += runs[i].1;
            parts[lightest].push(PlannedRun {
                key: runs[i].0.clone(),
                expected_s: runs[i].1,
            });
        }
        Self {
            experiment: experiment.to_string(),
            parts,
        }
    }

    /// The expected seconds of each part.
    pub fn loads(&self) -> Vec<f64> {
        self.parts
            .iter()
            .map(|p| p.iter().map(|r| r.expected_s).sum())
            .collect()
    }

    /// The keys of `shard`'s part; an error if the plan has another number of shards.
    pub fn keys(&self, shard: Shard) -> Result<HashSet<&str>, String> {
        if shard.count != self.parts.len() {
            return Err(format!(
                "the plan has {} shards, not {}: give --shard I/{}",
                self.parts.len(),
                shard.count,
                self.parts.len()
            ));
        }
        Ok(self.parts[shard.index - 1]
            .iter()
            .map(|r| r.key.as_str())
            .collect())
    }

    /// Reads a plan written by [`ShardPlan::save`]; errors name the file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("shard plan {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| {
            format!(
                "shard plan {}: not a plan written by `oclab slurm` ({e})",
                path.display()
            )
        })
    }

    /// Writes the plan as JSON (beside, then renamed: a task never reads half a plan).
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        let part = path.with_extension("json.part");
        std::fs::write(&part, text)?;
        std::fs::rename(&part, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shards_partition_the_run_list_for_every_count_up_to_64() {
        for runs in [0, 1, 7, 63, 64, 65, 200] {
            for count in 1..=64 {
                let mut owner = vec![0; runs];
                let mut sizes = Vec::new();
                for index in 1..=count {
                    let shard: Shard = format!("{index}/{count}").parse().unwrap();
                    let mine: Vec<usize> = (0..runs).filter(|&i| shard.selects(i)).collect();
                    for &i in &mine {
                        owner[i] += 1;
                    }
                    sizes.push(mine.len());
                }
                assert!(owner.iter().all(|&o| o == 1), "{runs} runs, {count} shards");
                let (min, max) = (sizes.iter().min(), sizes.iter().max());
                assert!(
                    max.unwrap() - min.unwrap() <= 1,
                    "{runs}/{count}: {sizes:?}"
                );
            }
        }
    }

    #[test]
    fn malformed_shards_say_what_to_write() {
        for (text, why) in [
            ("3", "no `/`"),
            ("0/4", "I must be between 1 and 4"),
            ("5/4", "I must be between 1 and 4"),
            ("1/0", "N must be at least 1"),
            ("a/4", "I `a` is not a whole number"),
            ("1/-2", "N `-2` is not a whole number"),
        ] {
            let err = text.parse::<Shard>().unwrap_err();
            assert!(err.contains(why) && err.contains("I/N"), "{text}: {err}");
        }
        assert_eq!("2/8".parse::<Shard>().unwrap().to_string(), "2/8");
    }

    #[test]
    fn a_plan_balances_known_costs_and_is_round_robin_for_equal_ones() {
        let runs = |costs: &[f64]| -> Vec<(String, f64)> {
            costs
                .iter()
                .enumerate()
                .map(|(i, &c)| (format!("k{i}"), c))
                .collect()
        };
        // One long run and ten short ones: the long one alone on a shard.
        let mut costs = vec![10.0];
        costs.extend([1.0; 10]);
        let plan = ShardPlan::balance("e", &runs(&costs), 2);
        assert_eq!(plan.loads(), vec![10.0, 10.0]);
        assert_eq!(plan.parts[0].len(), 1);
        // Round-robin order for equal costs, as without a plan.
        let plan = ShardPlan::balance("e", &runs(&[1.0; 7]), 3);
        for index in 1..=3 {
            let shard = Shard { index, count: 3 };
            let keys = plan.keys(shard).unwrap();
            let want: HashSet<String> = (0..7)
                .filter(|&i| shard.selects(i))
                .map(|i| format!("k{i}"))
                .collect();
            assert_eq!(keys, want.iter().map(String::as_str).collect());
        }
        assert!(plan.keys(Shard { index: 1, count: 4 }).is_err());
        // Every run in exactly one part, the loads within one run's cost of each other.
        let costs: Vec<f64> = (0..50).map(|i| 1.0 + ((i * 37) % 11) as f64).collect();
        for count in 1..=8 {
            let plan = ShardPlan::balance("e", &runs(&costs), count);
            let mut keys: Vec<&str> = plan
                .parts
                .iter()
                .flatten()
                .map(|r| r.key.as_str())
                .collect();
            keys.sort_unstable();
            keys.dedup();
            assert_eq!(keys.len(), 50);
            let loads = plan.loads();
            let (lo, hi) = (
                loads.iter().cloned().fold(f64::INFINITY, f64::min),
                loads.iter().cloned().fold(0.0, f64::max),
            );
            assert!(hi - lo <= 11.0, "{count}: {loads:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plan.json");
        plan.save(&path).unwrap();
        assert_eq!(ShardPlan::load(&path).unwrap(), plan);
        std::fs::write(&path, "{").unwrap();
        assert!(ShardPlan::load(&path).unwrap_err().contains("not a plan"));
    }
}
