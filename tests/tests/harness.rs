//! Running a manifest given as text in a temporary results folder, and reading back what the
//! runs logged (shared by the method-plugin tests).

use oclab_core::identity::{run_id, CODE_VERSION};
use oclab_core::manifest::{self, Manifest};
use oclab_core::runner::{run_manifest, RunOptions};
use oclab_core::store::Store;
use oclab_core::trajlog::{read_trajectories, Channel};
use oclab_core::Registry;
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// A finished manifest run: its store, the manifest and the temporary results folder.
pub struct Ran {
    pub store: Store,
    pub manifest: Manifest,
    pub results: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

impl Ran {
    /// The key of the first run whose method label is `label`, or `env/method` for a manifest
    /// with several environments.
    pub fn key(&self, label: &str) -> String {
        self.manifest
            .runs
            .iter()
            .find(|r| {
                r.method.label == label || format!("{}/{}", r.env.label, r.method.label) == label
            })
            .unwrap_or_else(|| panic!("no run of `{label}`"))
            .key(CODE_VERSION)
    }
    /// `(step, value)` of metric `name` of the run of `label`, by step.
    pub fn series(&self, label: &str, name: &str) -> Vec<(u64, f64)> {
        self.series_of(&self.key(label), name)
    }
    /// `(step, value)` of metric `name` of the run with `key`, by step.
    pub fn series_of(&self, key: &str, name: &str) -> Vec<(u64, f64)> {
        let mut rows: Vec<(u64, f64)> = self
            .store
            .metrics(key, Some(name))
            .unwrap()
            .iter()
            .map(|r| (r.step, r.value))
            .collect();
        rows.sort_by_key(|r| r.0);
        rows
    }
    /// The stop reason (verdict) the run of `label` recorded.
    pub fn stop_reason(&self, label: &str) -> String {
        let run = self.store.find_run(&self.key(label)).unwrap();
        run.stop_reason.unwrap_or_default()
    }
    /// The largest value of metric `name` of the run of `label`.
    pub fn values_max(&self, label: &str, name: &str) -> f64 {
        let s = self.series(label, name);
        assert!(!s.is_empty(), "`{name}` of {label} has no values");
        s.iter().map(|r| r.1).fold(f64::NEG_INFINITY, f64::max)
    }
    pub fn first_last(&self, label: &str, name: &str) -> (f64, f64) {
        let s = self.series(label, name);
        assert!(s.len() >= 2, "`{name}` of {label} has {} values", s.len());
        (s[0].1, s[s.len() - 1].1)
    }
    /// Iterates and final trajectories are in the run's MCAP log.
    pub fn assert_trajectories(&self, label: &str, finals: usize) {
        let key = self.key(label);
        let path = self
            .results
            .join("runs")
            .join(run_id(&key))
            .join("trajectories.mcap");
        let file = read_trajectories(&path).unwrap();
        assert!(file.complete);
        assert!(file.on(Channel::Iterate).count() >= 2, "{label}: iterates");
        assert_eq!(file.on(Channel::Final).count(), finals, "{label}: finals");
    }
}

/// Parses and runs `text`; every run must finish unless `may_fail`.
pub fn run_with(registry: &Registry, text: &str, may_fail: bool) -> Ran {
    let manifest = match manifest::parse(Path::new("/virtual/test.toml"), text, registry) {
        Ok(m) => m,
        Err(e) => panic!("manifest should be valid: {:#?}", e.0),
    };
    run_manifest_in_tempdir(manifest, may_fail, 1)
}

/// [`run_with`] with `--jobs jobs` (a single run gets them all); every run must finish.
pub fn run_with_jobs(registry: &Registry, text: &str, jobs: usize) -> Ran {
    let manifest = match manifest::parse(Path::new("/virtual/test.toml"), text, registry) {
        Ok(m) => m,
        Err(e) => panic!("manifest should be valid: {:#?}", e.0),
    };
    run_manifest_in_tempdir(manifest, false, jobs)
}

/// Loads and runs the repository's manifest `path` (e.g. `experiments/quickstart.toml`);
/// every run must finish.
pub fn run_file(registry: &Registry, path: &str) -> Ran {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path);
    let manifest = manifest::load(&path, registry).unwrap_or_else(|e| panic!("{e}"));
    run_manifest_in_tempdir(manifest, false, 1)
}

fn run_manifest_in_tempdir(manifest: Manifest, may_fail: bool, jobs: usize) -> Ran {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let opts = RunOptions {
        results: results.clone(),
        jobs,
        force: false,
        progress: false,
        shard: None,
        take_over: false,
        plan: None,
    };
    let report = run_manifest(&manifest, &opts, &AtomicBool::new(false)).unwrap();
    if !may_fail {
        assert!(report.failed.is_empty(), "{:#?}", report.failed);
        assert_eq!(report.finished, manifest.runs.len(), "{report:?}");
    }
    let store = Store::open(&results.join("oclab.db")).unwrap();
    Ran {
        store,
        manifest,
        results,
        _dir: dir,
    }
}
