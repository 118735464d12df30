//! What is known about a run besides its MCAP log: its store row and settings, the
//! environment's geometry and true parameters, the manifest's scene objects.

use oclab_core::registry::Registry;
use oclab_core::scene::{Body, Geometry, Role, SceneObject, Shape};
use oclab_core::settings::{SettingKind, SettingSpec, SettingValue, Settings};
use oclab_core::store::{ParamKind, RunRow, Store};
use oclab_core::trajlog::{TrajMeta, TrajectoryRecord};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Everything known about the run besides its MCAP log.
pub(crate) struct Context {
    pub(crate) run: Option<RunRow>,
    pub(crate) settings: serde_json::Value,
    pub(crate) geometry: Option<Arc<dyn Geometry>>,
    pub(crate) params: Vec<f64>,
    pub(crate) param_names: Vec<String>,
    pub(crate) scene: Vec<SceneObject>,
}

/// The bodies at every state of a trajectory, if the environment has geometry.
pub(crate) fn bodies_over(ctx: &Context, record: &TrajectoryRecord) -> Option<Vec<Vec<Body>>> {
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

pub(crate) fn context(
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
}
