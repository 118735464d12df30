//! The recordings themselves (the `rerun` feature).

use super::ReplayArgs;
use crate::inspect::open_store;
use crate::{registry, Failure};
use oclab_core::identity::{run_id, CODE_VERSION};
use oclab_core::manifest::Manifest;
use oclab_core::store::{sha256_file, RunStatus, Store};
use oclab_core::Registry;
use oclab_viz::{
    start_viewer, write_blueprint, write_recording, ReplayOptions, Sink, RERUN_VERSION,
};
use std::path::{Path, PathBuf};

fn not_installed() -> String {
    format!(
        "the rerun viewer is not installed (no `rerun` on PATH): install the matching one with \
         `pip install rerun-sdk=={RERUN_VERSION}`, then open the file with `rerun FILE.rrd`"
    )
}

/// Opens `rrd` in the rerun viewer, detached.
fn spawn_viewer(rrd: &Path) -> Result<(), Failure> {
    match std::process::Command::new("rerun")
        .arg(rrd)
        .stdin(std::process::Stdio::null())
        .spawn()
    {
        Ok(_) => {
            println!("opened {} in the rerun viewer", rrd.display());
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(Failure::input(not_installed())),
        Err(e) => Err(Failure::input(format!("cannot start `rerun`: {e}"))),
    }
}

/// Registers `rrd` (under `results`) as an artifact of run `key`.
fn add_artifact(store: &Store, results: &Path, key: &str, rrd: &Path) {
    let Ok(rel) = rrd.strip_prefix(results) else {
        return;
    };
    if let Ok((sha, bytes)) = sha256_file(rrd) {
        let _ = store.add_artifact(key, "rerun", &rel.to_string_lossy(), &sha, bytes);
    }
}

pub fn replay(args: ReplayArgs) -> Result<(), Failure> {
    let registry = registry();
    if let Some(dir) = &args.blueprints {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::input(format!("cannot create {}: {e}", dir.display())))?;
        let mut names = Vec::new();
        for env in registry.envs() {
            let path = dir.join(format!("{}.rbl", env.name()));
            write_blueprint(env.name(), &path).map_err(Failure::runs)?;
            names.push(path.display().to_string());
        }
        println!("wrote {} blueprint(s): {}", names.len(), names.join(", "));
        return Ok(());
    }
    let target = args.run.clone().unwrap_or_default();
    let as_path = PathBuf::from(&target);
    let (mcap, store, key) =
        if as_path.extension().is_some_and(|e| e == "mcap") && as_path.is_file() {
            // A file: use the store of the results folder it sits in, if any.
            let store = as_path
                .parent()
                .and_then(Path::parent)
                .and_then(Path::parent)
                .map(|r| r.join("oclab.db"))
                .filter(|db| db.is_file())
                .and_then(|db| Store::open_read_only(&db).ok());
            (as_path.clone(), store, None)
        } else {
            let store = open_store(&args.results)?;
            let run = store.find_run(&target).map_err(Failure::input)?;
            let mcap = args
                .results
                .join("runs")
                .join(run_id(&run.key))
                .join("trajectories.mcap");
            if !mcap.is_file() {
                return Err(Failure::input(format!(
                    "run {} has no trajectory log at {} (status {}): nothing to replay",
                    run_id(&run.key),
                    mcap.display(),
                    run.status
                )));
            }
            (mcap, Some(store), Some(run.key))
        };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| mcap.with_file_name("run.rrd"));
    let opts = ReplayOptions {
        iterations: args.iterations.clone(),
    };
    let summary =
        write_recording(&mcap, &out, store.as_ref(), &registry, &opts).map_err(Failure::input)?;
    for note in &summary.notes {
        eprintln!("note: {note}");
    }
    let (d, i, f) = summary.trajectories;
    println!(
        "wrote {} ({} demonstration(s), {} iterate(s), {} final trajectory(ies), {} metric series, {} entities)",
        out.display(),
        d,
        i,
        f,
        summary.metrics,
        summary.entities.len()
    );
    if let (Some(store), Some(key)) = (&store, &key) {
        if args.out.is_none() && !store.is_read_only() {
            add_artifact(store, &args.results, key, &out);
        }
    }
    if args.spawn {
        spawn_viewer(&out)?;
    } else {
        println!(
            "view it: rerun {}   (viewer: pip install rerun-sdk=={RERUN_VERSION})",
            out.display()
        );
    }
    Ok(())
}

/// `oclab run --rerun`: writes `runs/<run-id>/run.rrd` for every run of the manifest that has
/// a trajectory log and no recording newer than it. Returns how many were written; problems
/// are reported on stderr and do not fail the run.
pub fn after_run(manifest: &Manifest, registry: &Registry, results: &Path) -> usize {
    let store = match Store::open(&results.join("oclab.db")) {
        Ok(s) => Some(s),
        Err(e) => {
            eprintln!("rerun: {e}; recordings without metric series");
            None
        }
    };
    let mut written = 0;
    for spec in &manifest.runs {
        let key = spec.key(CODE_VERSION);
        let dir = results.join("runs").join(run_id(&key));
        let mcap = dir.join("trajectories.mcap");
        let rrd = dir.join("run.rrd");
        if !mcap.is_file() {
            continue;
        }
        if let Some(s) = &store {
            if s.run_status(&key).ok().flatten() == Some(RunStatus::Running) {
                continue;
            }
        }
        let fresh = match (rrd.metadata(), mcap.metadata()) {
            (Ok(r), Ok(m)) => match (r.modified(), m.modified()) {
                (Ok(r), Ok(m)) => r >= m,
                _ => false,
            },
            _ => false,
        };
        if fresh {
            continue;
        }
        match write_recording(
            &mcap,
            &rrd,
            store.as_ref(),
            registry,
            &ReplayOptions::default(),
        ) {
            Ok(_) => {
                written += 1;
                if let Some(s) = &store {
                    add_artifact(s, results, &key, &rrd);
                }
            }
            Err(e) => eprintln!("rerun: run {}: {e}", run_id(&key)),
        }
    }
    written
}

/// `oclab play --rerun`: the rerun viewer every round of a game is streamed to, live.
pub struct Viewer {
    /// Its gRPC URL; `None` once it could not be reached (the game goes on, writing files).
    pub(super) url: Option<String>,
}

impl Viewer {
    /// The viewer at `url` (`--viewer`), else one started now (or already listening on rerun's
    /// default port). A viewer that cannot be started is reported, and the game goes on with
    /// the `.rrd` files only; a malformed `url` is an error.
    pub fn open(url: Option<&str>) -> Result<Viewer, Failure> {
        let url = match url {
            Some(url) => {
                let scheme = ["rerun://", "rerun+http://", "rerun+https://"]
                    .iter()
                    .any(|s| url.starts_with(s));
                if !scheme || !url.ends_with("/proxy") {
                    return Err(Failure::input(format!(
                        "--viewer {url}: not a rerun gRPC URL: it starts with rerun://, \
                         rerun+http:// or rerun+https:// and ends with /proxy, e.g. \
                         rerun+http://127.0.0.1:9876/proxy"
                    )));
                }
                url.to_string()
            }
            None => match start_viewer() {
                Ok(url) => url,
                Err(e) => {
                    eprintln!(
                        "rerun: {e}\nrerun: the rounds are not shown live; their recordings are \
                         still written (results/runs/<run-id>/run.rrd)"
                    );
                    return Ok(Viewer { url: None });
                }
            },
        };
        println!("rerun: every round is shown live in the viewer at {url}");
        Ok(Viewer { url: Some(url) })
    }

    /// Streams the recording of run `id` (under `results`) to the viewer. A viewer that does
    /// not take it is reported once, and no later round is streamed.
    pub fn show(&mut self, registry: &Registry, results: &Path, id: &str) {
        let Some(url) = &self.url else {
            return;
        };
        let mcap = results.join("runs").join(id).join("trajectories.mcap");
        let store = Store::open_read_only(&results.join("oclab.db")).ok();
        let sent = write_recording(
            &mcap,
            Sink::Viewer(url),
            store.as_ref(),
            registry,
            &ReplayOptions::default(),
        );
        if let Err(e) = sent {
            eprintln!(
                "rerun: {e}\nrerun: later rounds are not streamed (start a viewer with `rerun`, \
                 or name one with --viewer); their recordings are still written"
            );
            self.url = None;
        }
    }
}
