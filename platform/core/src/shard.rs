//! Shards: disjoint, deterministic parts of a manifest's expanded run list, so that N
//! processes (e.g. the tasks of a scheduler's array job) run one manifest between them, each
//! into its own results folder.

use std::fmt;
use std::str::FromStr;

/// The `index`-th (1-based) of `count` shards. Run `i` of the expanded run list (manifest
/// order) belongs to shard `i mod count + 1`: every run to exactly one shard, the shards'
/// sizes within one of each other. (The runs' expected costs are not known before they ran;
/// round-robin keeps a manifest's consecutive, similar runs apart.)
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
}
