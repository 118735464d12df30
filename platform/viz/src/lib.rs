//! oclab's rerun recordings: the 3-D scene, trajectories, iterates and metrics of a run as a
//! `.rrd` file, built from the run's MCAP log (and the store's metrics when there is a store).
//!
//! [`write_recording`] is the one entry point, used by `oclab replay`, `oclab run --rerun` and
//! `oclab play --rerun`; it writes an `.rrd` file or streams to a running viewer ([`Sink`]).
//! Entity paths and time lines are listed in `platform/viz/README.md` (and in [`paths`]).
//! [`blueprint()`] is the viewer layout of an environment; [`write_blueprint`] saves it as an
//! `.rbl` file (the `dashboards/rerun/` files).
//!
//! rerun is built with its SDK only: a file sink and a gRPC client (to a viewer started with
//! [`start_viewer`] or by hand), no viewer and no server of its own.
mod blueprint;
mod context;
mod draw;
pub mod paths;

pub use blueprint::{application_id, blueprint, write_blueprint};
pub use context::{scene_objects, shape_from_json};

use context::{bodies_over, context};
use oclab_core::registry::Registry;
use oclab_core::store::Store;
use oclab_core::trajlog::{read_trajectories, Channel, TrajLogError};
use rerun::RecordingStreamBuilder;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The rerun version this crate is built against; the viewer must be the same version
/// (`pip install rerun-sdk==RERUN_VERSION`).
pub const RERUN_VERSION: &str = "0.36.3";

/// What can go wrong making a recording. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// The MCAP log could not be read.
    #[error(transparent)]
    TrajLog(#[from] TrajLogError),
    /// rerun refused to create or write the recording.
    #[error("{target}: cannot write the rerun recording: {reason}")]
    Rerun {
        /// The `.rrd` (or `.rbl`) file, or the viewer's URL.
        target: String,
        /// What rerun said.
        reason: String,
    },
    /// No rerun viewer could be started.
    #[error("cannot start the rerun viewer: {reason}")]
    Spawn {
        /// What rerun said (it names the executable it looked for and how to install it).
        reason: String,
    },
    /// The output folder could not be created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
}

/// How to build a recording.
#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// Learning iterations whose iterates are drawn (`None`: every iterate in the log).
    pub iterations: Option<Vec<u64>>,
}

/// Where [`write_recording`] sends a recording.
#[derive(Clone, Copy, Debug)]
pub enum Sink<'a> {
    /// An `.rrd` file (its folder is created).
    File(&'a Path),
    /// A running rerun viewer (or `rerun --serve-grpc`), by its gRPC URL, e.g.
    /// `rerun+http://127.0.0.1:9876/proxy`.
    Viewer(&'a str),
}

impl std::fmt::Display for Sink<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Sink::File(path) => write!(f, "{}", path.display()),
            Sink::Viewer(url) => write!(f, "the rerun viewer at {url}"),
        }
    }
}

impl<'a> From<&'a Path> for Sink<'a> {
    fn from(path: &'a Path) -> Self {
        Sink::File(path)
    }
}

impl<'a> From<&'a PathBuf> for Sink<'a> {
    fn from(path: &'a PathBuf) -> Self {
        Sink::File(path)
    }
}

/// How long a recording streamed to a viewer may take to arrive before [`write_recording`]
/// reports the viewer unreachable.
const VIEWER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Starts a rerun viewer (the `rerun` executable on `PATH`) listening on rerun's default port,
/// unless something already listens there, and returns the URL to stream to.
pub fn start_viewer() -> Result<String, VizError> {
    let opts = rerun::SpawnOptions {
        wait_for_bind: true,
        ..Default::default()
    };
    let info = rerun::spawn(&opts).map_err(|e| VizError::Spawn {
        reason: e.to_string(),
    })?;
    Ok(format!("rerun+http://127.0.0.1:{}/proxy", info.port))
}

/// What [`write_recording`] wrote.
#[derive(Clone, Debug, Default)]
pub struct RecordingSummary {
    /// The `.rrd` file, or the viewer's URL.
    pub target: String,
    /// Every entity path logged, sorted.
    pub entities: BTreeSet<String>,
    /// Whether the environment's geometry drew the bodies (else states are drawn as points).
    pub geometry: bool,
    /// Trajectories drawn: demonstrations, iterates, final.
    pub trajectories: (usize, usize, usize),
    /// Metric series from the store.
    pub metrics: usize,
    /// Things the recording lacks and why (unknown environment, no store, …).
    pub notes: Vec<String>,
}

/// The rerun application id of an environment's recordings (blueprints match on it): letters,
/// Builds the recording of the run whose MCAP log is `mcap` into `sink`: an `.rrd` file (a
/// path converts) or a running viewer.
///
/// The environment is built through `registry` from the log's environment name (with the
/// run's options when the store has the run, else the defaults); its geometry places the
/// bodies, with the run's true parameters (from the store, else the plugin defaults). With
/// `store`, every metric of the run is logged as a scalar series too.
pub fn write_recording<'a>(
    mcap: &Path,
    sink: impl Into<Sink<'a>>,
    store: Option<&Store>,
    registry: &Registry,
    opts: &ReplayOptions,
) -> Result<RecordingSummary, VizError> {
    let sink = sink.into();
    let file = read_trajectories(mcap)?;
    let meta = &file.meta;
    let mut summary = RecordingSummary {
        target: sink.to_string(),
        ..RecordingSummary::default()
    };
    if !file.complete {
        summary.notes.push(
            "the MCAP log was cut off (killed run): drawing what it holds up to its last complete chunk"
                .into(),
        );
    }
    let ctx = context(meta, store, registry, &mut summary.notes);
    summary.geometry = ctx.geometry.is_some();
    if let Sink::File(out) = sink {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| VizError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
    }
    let err = |e: &dyn std::fmt::Display| VizError::Rerun {
        target: sink.to_string(),
        reason: e.to_string(),
    };
    let app = rerun::ApplicationId::try_new(application_id(&meta.env)).map_err(|e| err(&e))?;
    let builder = RecordingStreamBuilder::new(app)
        .recording_id(meta.run_key.clone())
        .send_properties(true)
        .recording_name(format!(
            "{} × {} ({})",
            meta.env,
            meta.method,
            oclab_core::identity::run_id(&meta.run_key)
        ))
        .with_blueprint(blueprint(&meta.env));
    let rec = match sink {
        Sink::File(out) => builder.save(out),
        Sink::Viewer(url) => builder.connect_grpc_opts(url),
    }
    .map_err(|e| err(&e))?;
    let mut log = draw::Logger::new(&rec, &mut summary.entities);
    log.header(meta, &ctx, file.complete).map_err(|e| err(&e))?;
    for obj in &ctx.scene {
        log.scene_object(obj).map_err(|e| err(&e))?;
    }
    let wanted: Option<BTreeSet<u64>> = opts
        .iterations
        .as_ref()
        .map(|v| v.iter().copied().collect());
    let mut seen_iterates = BTreeSet::new();
    for (channel, record) in &file.records {
        if *channel == Channel::Iterate {
            if wanted.as_ref().is_some_and(|w| !w.contains(&record.index)) {
                continue;
            }
            seen_iterates.insert(record.index);
        }
        let bodies = bodies_over(&ctx, record);
        log.trajectory(meta, *channel, record, bodies.as_deref())
            .map_err(|e| err(&e))?;
        match channel {
            Channel::Demonstration => summary.trajectories.0 += 1,
            Channel::Iterate => summary.trajectories.1 += 1,
            Channel::Final => summary.trajectories.2 += 1,
        }
    }
    if let Some(w) = &wanted {
        let missing: Vec<String> = w
            .difference(&seen_iterates)
            .map(|i| i.to_string())
            .collect();
        if !missing.is_empty() {
            let logged: Vec<String> = file
                .on(Channel::Iterate)
                .map(|r| r.index.to_string())
                .collect();
            summary.notes.push(format!(
                "no iterate logged at iteration {} (logged: {})",
                missing.join(", "),
                if logged.is_empty() {
                    "none".into()
                } else {
                    logged.join(", ")
                }
            ));
        }
    }
    match (store, &ctx.run) {
        (Some(store), Some(run)) => {
            let rows = store.metrics(&run.key, None).map_err(|e| err(&e))?;
            summary.metrics = log.metrics(&rows).map_err(|e| err(&e))?;
        }
        (Some(_), None) => summary
            .notes
            .push("the store has no run with this key: no metric series".into()),
        (None, _) => summary
            .notes
            .push("no store: metric series left out (cost and loss of the iterates are in)".into()),
    }
    drop(log);
    match sink {
        Sink::File(_) => rec.flush_blocking(),
        Sink::Viewer(_) => rec.flush_with_timeout(VIEWER_TIMEOUT),
    }
    .map_err(|e| err(&e))?;
    drop(rec);
    Ok(summary)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_viewer_version_is_the_crate_version() {
        let manifest = include_str!("../../../Cargo.toml");
        let pin = format!("rerun = {{ version = \"={}\"", super::RERUN_VERSION);
        assert!(
            manifest.contains(&pin),
            "RERUN_VERSION differs from the workspace's rerun pin"
        );
    }
}
