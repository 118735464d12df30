//! `oclab replay` and `oclab run --rerun`: rerun recordings from MCAP logs.
//!
//! They need the rerun SDK (~400 crates), which the default build leaves out: a binary built
//! without the `rerun` feature keeps the commands and flags and says how to get them.

#[cfg(feature = "rerun")]
mod record;
#[cfg(all(test, feature = "rerun"))]
mod tests;

use crate::Failure;
use std::path::PathBuf;

#[cfg(feature = "rerun")]
pub use record::{after_run, replay, Viewer};

/// Arguments of `oclab replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// Run id (any unique prefix of at least 4 characters), or the path of an MCAP file.
    #[arg(required_unless_present = "blueprints")]
    pub(crate) run: Option<String>,
    /// The recording (default: results/runs/<run-id>/run.rrd).
    #[arg(long, short)]
    pub(crate) out: Option<PathBuf>,
    /// Draw the iterates of these learning iterations only, e.g. `0,500,10000` (default: every
    /// iterate in the log).
    #[arg(long, value_delimiter = ',')]
    pub(crate) iterations: Option<Vec<u64>>,
    /// Open the recording in the rerun viewer (`pip install rerun-sdk==0.36.3` installs it).
    #[arg(long)]
    pub(crate) spawn: bool,
    /// Instead of a recording: write the viewer layout of every environment as
    /// DIR/<env>.rbl (rerun blueprint files; `dashboards/rerun` holds them).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "iterations", "spawn"])]
    pub(crate) blueprints: Option<PathBuf>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub(crate) results: PathBuf,
}

/// What a binary built without the `rerun` feature says of `what` (`oclab replay`,
/// `oclab run --rerun`), and the one command that gives a binary with it.
pub fn not_built(what: &str) -> Failure {
    Failure::input(format!(
        "{what}: this oclab was built without rerun recordings (the `rerun` cargo feature, \
         left out of the default build because the rerun SDK is ~400 crates). Build it in: \
         `cargo run --release --features rerun -- {} …` (or `cargo build --release --features rerun`)",
        what.trim_start_matches("oclab ")
    ))
}

#[cfg(not(feature = "rerun"))]
pub fn replay(_args: ReplayArgs) -> Result<(), Failure> {
    Err(not_built("oclab replay"))
}

#[cfg(all(test, not(feature = "rerun")))]
mod tests {
    use crate::run;

    /// Without the feature: both commands refuse with the command that builds them in, and
    /// `run --rerun` refuses before running anything.
    #[test]
    fn without_rerun_the_commands_say_how_to_build_it_in() {
        let dir = tempfile::tempdir().unwrap();
        let results = dir.path().join("results");
        let manifest = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../experiments/quickstart.toml"
        );
        let results_arg = results.to_str().unwrap();
        let code = run([
            "oclab",
            "run",
            manifest,
            "--results",
            results_arg,
            "--rerun",
        ]);
        assert_eq!(code, 2);
        assert!(!results.join("oclab.db").exists(), "nothing ran");
        assert_eq!(
            run(["oclab", "replay", "37f0", "--results", results_arg]),
            2
        );
        let message = super::not_built("oclab replay").message;
        assert!(
            message.contains("cargo run --release --features rerun -- replay"),
            "{message}"
        );
    }
}
