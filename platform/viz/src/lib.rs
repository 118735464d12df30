//! oclab's rerun recordings: the 3-D scene, trajectories, iterates and metrics of a run as a
//! `.rrd` file, built from the run's MCAP log (and the store's metrics when there is a store).
//!
//! [`write_recording`] is the one entry point, used by `oclab replay` and `oclab run --rerun`.
//! Entity paths and time lines are listed in `platform/viz/README.md` (and in [`paths`]).
//! [`blueprint`] is the viewer layout of an environment; [`write_blueprint`] saves it as an
//! `.rbl` file (the `dashboards/rerun/` files).
//!
//! rerun is built with its `sdk` feature only: a file sink, no viewer, no server.

mod draw;
pub mod paths;

use oclab_core::registry::Registry;
use oclab_core::scene::{Body, Geometry, Role, SceneObject, Shape};
use oclab_core::settings::{SettingKind, SettingSpec, SettingValue, Settings};
use oclab_core::store::{ParamKind, RunRow, Store};
use oclab_core::trajlog::{read_trajectories, Channel, TrajLogError, TrajMeta, TrajectoryRecord};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial3DView, TimePanel,
    TimeSeriesView, Vertical,
};
use rerun::RecordingStreamBuilder;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    #[error("{}: cannot write the rerun recording: {reason}", path.display())]
    Rerun {
        /// The `.rrd` (or `.rbl`) file.
        path: PathBuf,
        /// What rerun said.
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

/// What [`write_recording`] wrote.
#[derive(Clone, Debug, Default)]
pub struct RecordingSummary {
    /// The `.rrd` file.
    pub path: PathBuf,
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
/// digits and `_` kept, anything else `-`, so rerun takes it unchanged.
pub fn application_id(env: &str) -> String {
    let clean: String = env
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    format!("oclab-{clean}")
}

/// The viewer layout for an environment's runs: the 3-D scene on the left; on the right the
/// metrics (loss, cost), the learned parameters, and the states and controls of the
/// trajectories. The time panel starts on the `step` time line.
pub fn blueprint(_env: &str) -> Blueprint {
    let scene = Spatial3DView::new("scene")
        .with_origin(paths::WORLD)
        .with_contents([format!("{}/**", paths::WORLD)]);
    let metrics = TimeSeriesView::new("metrics (time line: iteration)")
        .with_origin(paths::METRICS)
        .with_contents([
            format!("{}/**", paths::METRICS),
            format!("- {}/theta/**", paths::METRICS),
            format!("- {}/theta_error", paths::METRICS),
            format!("- {}/time/**", paths::METRICS),
        ]);
    // The methods log the relative parameter error `theta_error` per iteration; a method that
    // logs the parameters themselves does so as `theta/<name>`.
    let params = TimeSeriesView::new("parameter error (time line: iteration)")
        .with_origin(paths::METRICS)
        .with_contents([
            format!("{}/theta_error", paths::METRICS),
            format!("{}/theta/**", paths::METRICS),
        ]);
    let states = TimeSeriesView::new("states (time line: step)")
        .with_origin(paths::STATES)
        .with_contents([format!("{}/**", paths::STATES)]);
    let controls = TimeSeriesView::new("controls (time line: step)")
        .with_origin(paths::CONTROLS)
        .with_contents([format!("{}/**", paths::CONTROLS)]);
    let right = Vertical::new([
        ContainerLike::from(metrics),
        ContainerLike::from(params),
        ContainerLike::from(states),
        ContainerLike::from(controls),
    ]);
    let root = Horizontal::new([ContainerLike::from(scene), ContainerLike::from(right)])
        .with_column_shares([3.0, 2.0]);
    Blueprint::new(root)
        .with_auto_views(false)
        .with_time_panel(TimePanel::new().with_timeline(paths::STEP))
}

/// Saves an environment's [`blueprint`] as a rerun blueprint file (`.rbl`): open it next to a
/// recording (`rerun run.rrd pendulum.rbl`) to get the layout back after changing it.
pub fn write_blueprint(env: &str, path: &Path) -> Result<(), VizError> {
    let err = |e: &dyn std::fmt::Display| VizError::Rerun {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let app = rerun::ApplicationId::try_new(application_id(env)).map_err(|e| err(&e))?;
    let rec = RecordingStreamBuilder::new(app)
        .blueprint()
        .send_properties(false)
        .save(path)
        .map_err(|e| err(&e))?;
    blueprint(env)
        .send(
            &rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(|e| err(&e))?;
    rec.flush_blocking().map_err(|e| err(&e))?;
    Ok(())
}

/// Everything known about the run besides its MCAP log.
struct Context {
    run: Option<RunRow>,
    settings: serde_json::Value,
    geometry: Option<Arc<dyn Geometry>>,
    params: Vec<f64>,
    param_names: Vec<String>,
    scene: Vec<SceneObject>,
}

/// Builds the recording of the run whose MCAP log is `mcap` into `out` (`.rrd`).
///
/// The environment is built through `registry` from the log's environment name (with the
/// run's options when the store has the run, else the defaults); its geometry places the
/// bodies, with the run's true parameters (from the store, else the plugin defaults). With
/// `store`, every metric of the run is logged as a scalar series too.
pub fn write_recording(
    mcap: &Path,
    out: &Path,
    store: Option<&Store>,
    registry: &Registry,
    opts: &ReplayOptions,
) -> Result<RecordingSummary, VizError> {
    let file = read_trajectories(mcap)?;
    let meta = &file.meta;
    let mut summary = RecordingSummary {
        path: out.to_path_buf(),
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
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| VizError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let err = |e: &dyn std::fmt::Display| VizError::Rerun {
        path: out.to_path_buf(),
        reason: e.to_string(),
    };
    let app = rerun::ApplicationId::try_new(application_id(&meta.env)).map_err(|e| err(&e))?;
    let rec = RecordingStreamBuilder::new(app)
        .recording_id(meta.run_key.clone())
        .send_properties(true)
        .recording_name(format!(
            "{} × {} ({})",
            meta.env,
            meta.method,
            oclab_core::runner::run_id(&meta.run_key)
        ))
        .with_blueprint(blueprint(&meta.env))
        .save(out)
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
    rec.flush_blocking().map_err(|e| err(&e))?;
    drop(rec);
    Ok(summary)
}

/// The bodies at every state of a trajectory, if the environment has geometry.
fn bodies_over(ctx: &Context, record: &TrajectoryRecord) -> Option<Vec<Vec<Body>>> {
    let geometry = ctx.geometry.as_ref()?;
    Some(
        record
            .x
            .iter()
            .enumerate()
            .map(|(k, x)| {
                let u = record.u.get(k).map(Vec::as_slice);
                geometry.bodies(x, u, &ctx.params)
            })
            .collect(),
    )
}

fn context(
    meta: &TrajMeta,
    store: Option<&Store>,
    registry: &Registry,
    notes: &mut Vec<String>,
) -> Context {
    let run = store.and_then(|s| s.find_run(&meta.run_key).ok());
    let settings: serde_json::Value = run
        .as_ref()
        .and_then(|r| serde_json::from_str(&r.settings_json).ok())
        .unwrap_or(serde_json::Value::Null);
    let env_json = settings.get("env");
    let mut ctx = Context {
        run,
        settings: settings.clone(),
        geometry: None,
        params: Vec::new(),
        param_names: Vec::new(),
        scene: env_json
            .and_then(|e| e.get("scene"))
            .map(scene_objects)
            .unwrap_or_default(),
    };
    let Some(plugin) = registry.env(&meta.env) else {
        notes.push(format!(
            "environment `{}` is not in this build: states drawn as points",
            meta.env
        ));
        return ctx;
    };
    let options = options_of(&plugin.options(), env_json.and_then(|e| e.get("options")));
    let built = match plugin.build(&options) {
        Ok(b) => b,
        Err(e) => {
            notes.push(format!(
                "environment `{}` could not be built ({e}): states drawn as points",
                meta.env
            ));
            return ctx;
        }
    };
    // True parameters: the store's, else the manifest's resolved ones, else the defaults.
    let stored: BTreeMap<String, f64> = match (store, &ctx.run) {
        (Some(s), Some(r)) => s
            .params(&r.key)
            .unwrap_or_default()
            .into_iter()
            .filter(|(k, _, _)| *k == ParamKind::True)
            .map(|(_, n, v)| (n, v))
            .collect(),
        _ => BTreeMap::new(),
    };
    let resolved = env_json.and_then(|e| e.get("params"));
    ctx.param_names = built.params.iter().map(|p| p.name.clone()).collect();
    ctx.params = built
        .params
        .iter()
        .map(|p| {
            stored
                .get(&p.name)
                .copied()
                .or_else(|| {
                    resolved
                        .and_then(|r| r.get(&p.name))
                        .and_then(|v| v.as_f64())
                })
                .unwrap_or(p.default)
        })
        .collect();
    if ctx.run.is_none() {
        notes.push(
            "no store entry for the run: geometry uses the plugin's default options and parameters"
                .into(),
        );
    }
    match built.geometry {
        Some(g) => ctx.geometry = Some(g),
        None => notes.push(format!(
            "environment `{}` has no geometry yet: states drawn as points",
            meta.env
        )),
    }
    ctx
}

/// The plugin's options from the run's resolved settings (JSON), defaults where absent or of
/// the wrong type.
fn options_of(specs: &[SettingSpec], json: Option<&serde_json::Value>) -> Settings {
    let mut s = Settings::defaults(specs);
    let Some(json) = json else { return s };
    for spec in specs {
        let Some(v) = json.get(spec.name) else {
            continue;
        };
        let value = match spec.kind {
            SettingKind::Float => v.as_f64().map(SettingValue::Float),
            SettingKind::Int => v.as_i64().map(SettingValue::Int),
            SettingKind::Bool => v.as_bool().map(SettingValue::Bool),
            SettingKind::Text | SettingKind::Choice(_) => {
                v.as_str().map(|t| SettingValue::Text(t.to_string()))
            }
            SettingKind::FloatList => v
                .as_array()
                .and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<_>>>())
                .map(SettingValue::FloatList),
        };
        if let Some(value) = value {
            s.0.insert(spec.name.to_string(), value);
        }
    }
    s
}

fn arr<const N: usize>(v: Option<&serde_json::Value>) -> Option<[f64; N]> {
    let a = v?.as_array()?;
    if a.len() != N {
        return None;
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64()?;
    }
    Some(out)
}

/// A shape from its JSON form (as `oclab_core::scene::Shape` serializes: tagged by `shape`).
pub fn shape_from_json(v: &serde_json::Value) -> Option<Shape> {
    let f = |k: &str| v.get(k).and_then(|x| x.as_f64());
    let identity = [1.0, 0.0, 0.0, 0.0];
    Some(match v.get("shape")?.as_str()? {
        "capsule" => Shape::Capsule {
            from: arr(v.get("from"))?,
            to: arr(v.get("to"))?,
            radius: f("radius")?,
        },
        "cuboid" => Shape::Cuboid {
            center: arr(v.get("center"))?,
            half_extents: arr(v.get("half_extents"))?,
            rotation: arr(v.get("rotation")).unwrap_or(identity),
        },
        "ball" => Shape::Ball {
            center: arr(v.get("center"))?,
            radius: f("radius")?,
        },
        "cylinder" => Shape::Cylinder {
            center: arr(v.get("center"))?,
            half_height: f("half_height")?,
            radius: f("radius")?,
            rotation: arr(v.get("rotation")).unwrap_or(identity),
        },
        "arrow" => Shape::Arrow {
            origin: arr(v.get("origin"))?,
            vector: arr(v.get("vector"))?,
        },
        _ => return None,
    })
}

/// Scene objects from the run's resolved settings (`env.scene`: a list of `{name, role,
/// shape}`; the shape either nested under `shape` or flattened into the object).
pub fn scene_objects(v: &serde_json::Value) -> Vec<SceneObject> {
    let Some(list) = v.as_array() else {
        return Vec::new();
    };
    list.iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let role = match o.get("role").and_then(|r| r.as_str()).unwrap_or("obstacle") {
                "gate" => Role::Gate,
                "waypoint" => Role::Waypoint,
                _ => Role::Obstacle,
            };
            let shape = match o.get("shape") {
                Some(s) if s.is_object() => shape_from_json(s),
                _ => shape_from_json(o),
            }?;
            Some(SceneObject {
                name: o
                    .get("name")
                    .and_then(|n| n.as_str())
                    .map(str::to_string)
                    .unwrap_or_else(|| format!("object{i}")),
                role,
                shape,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn scene_objects_parse_nested_and_flat_shapes() {
        let objs = scene_objects(&json!([
            {"name": "wall", "role": "obstacle",
             "shape": {"shape": "cuboid", "center": [1, 0, 0], "half_extents": [0.1, 1, 1],
                       "rotation": [1, 0, 0, 0]}},
            {"name": "g", "role": "gate", "shape": "ball", "center": [0, 0, 2], "radius": 0.3},
            {"name": "bad", "shape": {"shape": "cone"}}
        ]));
        assert_eq!(objs.len(), 2);
        assert_eq!(objs[0].role, Role::Obstacle);
        assert!(matches!(objs[1].shape, Shape::Ball { radius, .. } if radius == 0.3));
        assert_eq!(objs[1].role, Role::Gate);
    }

    #[test]
    fn shapes_round_trip_through_core_serialization() {
        let shapes = [
            Shape::Capsule {
                from: [0.0, 0.0, 0.0],
                to: [0.0, 0.0, 1.0],
                radius: 0.05,
            },
            Shape::Cylinder {
                center: [0.0, 1.0, 0.0],
                half_height: 0.02,
                radius: 0.1,
                rotation: [1.0, 0.0, 0.0, 0.0],
            },
            Shape::Arrow {
                origin: [0.0; 3],
                vector: [0.0, 0.0, 2.0],
            },
        ];
        for s in shapes {
            let v = serde_json::to_value(&s).unwrap();
            assert_eq!(shape_from_json(&v), Some(s));
        }
    }

    #[test]
    fn options_come_from_json_when_they_fit() {
        let specs = vec![
            SettingSpec::float("mass", 1.0, "m"),
            SettingSpec::text("urdf", "a.urdf", "u"),
        ];
        let s = options_of(&specs, Some(&json!({"mass": 2.5, "urdf": 3})));
        assert_eq!(s.float("mass"), 2.5);
        assert_eq!(s.text("urdf"), "a.urdf");
    }

    #[test]
    fn application_ids_are_valid() {
        assert_eq!(application_id("pendulum"), "oclab-pendulum");
        assert_eq!(application_id("my env/2"), "oclab-my-env-2");
        // rerun keeps valid ids as they are (it would rename `.` and others, with a hash).
        for env in ["a b", "example.point_mass", "pendulum"] {
            let id = application_id(env);
            assert_eq!(
                rerun::ApplicationId::try_new(id.clone()).unwrap().as_str(),
                id
            );
        }
    }
}
