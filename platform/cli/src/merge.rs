//! `oclab merge`: shard results folders into one.

use crate::Failure;
use oclab_core::identity::run_id;
use oclab_core::runner::open_results;
use std::path::PathBuf;

/// Arguments of `oclab merge`.
#[derive(clap::Args)]
pub struct MergeArgs {
    /// Results folders to merge (e.g. results/shard-*-of-8), each holding an `oclab.db`.
    #[arg(required = true, value_name = "DIR")]
    from: Vec<PathBuf>,
    /// The results folder to merge them into (created if missing).
    #[arg(long, value_name = "DIR")]
    into: PathBuf,
}

pub fn merge(args: MergeArgs) -> Result<(), Failure> {
    let into = open_results(&args.into).map_err(Failure::input)?;
    let (mut troubles, mut unfinished) = (0, 0);
    for from in &args.from {
        let report = match into.merge_from(from) {
            Ok(r) => r,
            Err(e) => {
                // The other folders are still merged; this one is reported at the end.
                troubles += 1;
                eprintln!("{}: not merged: {e}", from.display());
                continue;
            }
        };
        println!(
            "{}: {} added, {} replaced (were unfinished here), {} already here, {} kept (unfinished there), {} conflict(s)",
            from.display(),
            report.added,
            report.replaced,
            report.identical,
            report.kept,
            report.conflicts.len()
        );
        for c in &report.conflicts {
            troubles += 1;
            match c.key.is_empty() {
                true => println!("  conflict: {}", c.reason),
                false => println!("  conflict {}: {}", run_id(&c.key), c.reason),
            }
        }
        for u in &report.unfinished {
            unfinished += 1;
            println!(
                "  {} {}: {}",
                u.status.as_str(),
                run_id(&u.key),
                u.error.as_deref().unwrap_or("(no error recorded)")
            );
        }
    }
    let results = args.into.display();
    println!("merged into {results} (see `oclab leaderboard --results {results}`)");
    if unfinished > 0 {
        println!("{unfinished} run(s) did not finish in their shard: rerun that shard's `oclab run … --shard I/N` (it skips what finished), or `oclab slurm … --retry-failed`, then merge again");
    }
    match troubles + unfinished {
        0 => Ok(()),
        _ => Err(Failure::runs("")),
    }
}
