//! What goes into the file: the metadata map, the JSON messages and their JSON Schemas.

use std::collections::{BTreeMap, HashSet};

use serde::de::Deserializer;
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use super::{Channel, TrajMeta, TrajectoryRecord};

/// The name of the MCAP metadata record that holds the [`TrajMeta`].
pub(crate) const META_NAME: &str = "oclab";
/// The version of this layout, stored in the metadata so a later layout can be told apart.
pub(crate) const FORMAT_VERSION: &str = "1";
/// The MCAP message encoding of every channel.
pub(crate) const MESSAGE_ENCODING: &str = "json";
/// The MCAP schema encoding of every channel.
pub(crate) const SCHEMA_ENCODING: &str = "jsonschema";

const NULL_NOTE: &str = "null stands for a non-finite number (NaN or infinity)";

/// The MCAP schema name of a channel (Foxglove shows it as the datatype).
pub(crate) fn schema_name(channel: Channel) -> &'static str {
    match channel {
        Channel::Demonstration => "oclab.Demonstration",
        Channel::Iterate => "oclab.Iterate",
        Channel::Final => "oclab.Final",
    }
}

// ---------------------------------------------------------------------------------------------
// Metadata record

/// The `oclab` metadata record's string map.
pub(crate) fn meta_to_map(meta: &TrajMeta) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    map.insert("trajlog_version".into(), FORMAT_VERSION.into());
    map.insert("run_key".into(), meta.run_key.clone());
    map.insert("env".into(), meta.env.clone());
    map.insert("method".into(), meta.method.clone());
    // `{:?}` round-trips every f64 (including NaN and inf) through `str::parse`.
    map.insert("dt".into(), format!("{:?}", meta.dt));
    map.insert("states".into(), json!(meta.states).to_string());
    map.insert("controls".into(), json!(meta.controls).to_string());
    map
}

/// Reads the `oclab` metadata record's map back; the error says what is wrong.
pub(crate) fn meta_from_map(map: &BTreeMap<String, String>) -> Result<TrajMeta, String> {
    let get = |key: &str| {
        map.get(key)
            .ok_or_else(|| format!("it has no `{key}` entry"))
    };
    if let Some(version) = map.get("trajlog_version") {
        if version != FORMAT_VERSION {
            return Err(format!(
                "trajlog_version is {version:?} but this build reads version {FORMAT_VERSION}; upgrade oclab"
            ));
        }
    }
    let names = |key: &str| -> Result<Vec<String>, String> {
        serde_json::from_str(get(key)?)
            .map_err(|e| format!("`{key}` is not a JSON array of strings: {e}"))
    };
    let dt = get("dt")?;
    let meta = TrajMeta {
        run_key: get("run_key")?.clone(),
        env: get("env")?.clone(),
        method: get("method")?.clone(),
        dt: dt
            .parse()
            .map_err(|_| format!("`dt` is {dt:?}, not a number"))?,
        states: names("states")?,
        controls: names("controls")?,
    };
    validate_meta(&meta)?;
    Ok(meta)
}

/// Checks that the variable names can key the row objects: non-empty and unique per list.
pub(crate) fn validate_meta(meta: &TrajMeta) -> Result<(), String> {
    for (what, names) in [("state", &meta.states), ("control", &meta.controls)] {
        let mut seen = HashSet::new();
        for name in names {
            if name.is_empty() {
                return Err(format!("a {what} name is empty ({what}s {})", list(names)));
            }
            if !seen.insert(name.as_str()) {
                return Err(format!(
                    "the {what} name {name:?} appears twice ({what}s {})",
                    list(names)
                ));
            }
        }
    }
    Ok(())
}

/// `[q, dq]`, for messages and schema descriptions.
pub(crate) fn list(names: &[String]) -> String {
    format!("[{}]", names.join(", "))
}

/// Checks that a record's rows fit the variable names and its time stamps its states.
pub(crate) fn validate_record(meta: &TrajMeta, rec: &TrajectoryRecord) -> Result<(), String> {
    if rec.t.len() != rec.x.len() {
        return Err(format!(
            "t has {} time stamps but x has {} states (there must be one time stamp per state)",
            rec.t.len(),
            rec.x.len()
        ));
    }
    let check = |field: &str, rows: &[Vec<f64>], names: &[String], what: &str| match rows
        .iter()
        .position(|r| r.len() != names.len())
    {
        Some(k) => Err(format!(
            "{field}[{k}] has {} values but there are {} {what}s {}",
            rows[k].len(),
            names.len(),
            list(names)
        )),
        None => Ok(()),
    };
    check("x", &rec.x, &meta.states, "state")?;
    check("u", &rec.u, &meta.controls, "control")?;
    if let Some(costate) = &rec.costate {
        check("costate", costate, &meta.states, "state")?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Messages: writing

/// A number that is written as `null` when it is not finite (JSON has no NaN or infinity).
struct Num(f64);

impl Serialize for Num {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_finite() {
            s.serialize_f64(self.0)
        } else {
            s.serialize_none()
        }
    }
}

struct Seq<'a>(&'a [f64]);

impl Serialize for Seq<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter().map(|&v| Num(v)))
    }
}

/// Rows as objects keyed by the variable names.
struct Rows<'a> {
    names: &'a [String],
    rows: &'a [Vec<f64>],
}

struct Row<'a> {
    names: &'a [String],
    values: &'a [f64],
}

impl Serialize for Rows<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.rows.iter().map(|values| Row {
            names: self.names,
            values,
        }))
    }
}

impl Serialize for Row<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(
            self.names
                .iter()
                .zip(self.values)
                .map(|(n, &v)| (n, Num(v))),
        )
    }
}

#[derive(Serialize)]
struct WireOut<'a> {
    index: u64,
    t: Seq<'a>,
    x: Rows<'a>,
    u: Rows<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    costate: Option<Rows<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    cost: Option<Num>,
    #[serde(skip_serializing_if = "Option::is_none")]
    loss: Option<Num>,
}

/// The JSON message for a record already checked by [`validate_record`].
pub(crate) fn encode_message(
    meta: &TrajMeta,
    rec: &TrajectoryRecord,
) -> Result<Vec<u8>, serde_json::Error> {
    let rows = |names, rows| Rows { names, rows };
    serde_json::to_vec(&WireOut {
        index: rec.index,
        t: Seq(&rec.t),
        x: rows(&meta.states, &rec.x),
        u: rows(&meta.controls, &rec.u),
        costate: rec.costate.as_deref().map(|c| rows(&meta.states, c)),
        cost: rec.cost.map(Num),
        loss: rec.loss.map(Num),
    })
}

// ---------------------------------------------------------------------------------------------
// Messages: reading

type WireRow = BTreeMap<String, Option<f64>>;

#[derive(Deserialize)]
struct WireIn {
    index: u64,
    t: Vec<Option<f64>>,
    x: Vec<WireRow>,
    u: Vec<WireRow>,
    #[serde(default)]
    costate: Option<Vec<WireRow>>,
    // Absent means None; a present `null` is a non-finite value, hence NaN.
    #[serde(default, deserialize_with = "de_present_nan")]
    cost: Option<f64>,
    #[serde(default, deserialize_with = "de_present_nan")]
    loss: Option<f64>,
}

fn de_present_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Ok(Some(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN)))
}

fn unrow(field: &str, rows: Vec<WireRow>, names: &[String]) -> Result<Vec<Vec<f64>>, String> {
    rows.into_iter()
        .enumerate()
        .map(|(k, mut row)| {
            let values = names
                .iter()
                .map(|n| match row.remove(n) {
                    Some(v) => Ok(v.unwrap_or(f64::NAN)),
                    None => Err(format!("{field}[{k}] has no value for `{n}`")),
                })
                .collect::<Result<Vec<_>, _>>()?;
            match row.keys().next() {
                Some(extra) => Err(format!(
                    "{field}[{k}] has `{extra}`, which is not one of {}",
                    list(names)
                )),
                None => Ok(values),
            }
        })
        .collect()
}

/// Decodes a JSON message back into a record (`null` → NaN); the error says what is wrong.
pub(crate) fn decode_message(meta: &TrajMeta, data: &[u8]) -> Result<TrajectoryRecord, String> {
    let w: WireIn = serde_json::from_slice(data).map_err(|e| e.to_string())?;
    let rec = TrajectoryRecord {
        index: w.index,
        t: w.t.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect(),
        x: unrow("x", w.x, &meta.states)?,
        u: unrow("u", w.u, &meta.controls)?,
        costate: w
            .costate
            .map(|c| unrow("costate", c, &meta.states))
            .transpose()?,
        cost: w.cost,
        loss: w.loss,
    };
    validate_record(meta, &rec)?;
    Ok(rec)
}

// serde helpers for `TrajectoryRecord`'s own Deserialize: `null` → NaN inside the arrays.

fn nan(v: Vec<Option<f64>>) -> Vec<f64> {
    v.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect()
}

pub(crate) fn de_nan_seq<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(nan(Vec::deserialize(d)?))
}

pub(crate) fn de_nan_rows<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
    let rows: Vec<Vec<Option<f64>>> = Vec::deserialize(d)?;
    Ok(rows.into_iter().map(nan).collect())
}

pub(crate) fn de_nan_opt_rows<'de, D: Deserializer<'de>>(
    d: D,
) -> Result<Option<Vec<Vec<f64>>>, D::Error> {
    let rows: Option<Vec<Vec<Option<f64>>>> = Option::deserialize(d)?;
    Ok(rows.map(|rows| rows.into_iter().map(nan).collect()))
}

// ---------------------------------------------------------------------------------------------
// JSON Schema

/// The schema of one row object: one number property per variable.
fn row_schema(kind: &str, names: &[String]) -> Value {
    let properties: Map<String, Value> = names
        .iter()
        .map(|n| {
            let p = json!({
                "type": "number",
                "description": format!("{kind} {n}; {NULL_NOTE}"),
            });
            (n.clone(), p)
        })
        .collect();
    json!({
        "type": "object",
        "title": kind,
        "description": format!("{kind} {}", list(names)),
        "properties": properties,
        "required": names,
        "additionalProperties": false,
    })
}

/// The JSON Schema (draft 2020-12) of a channel's messages, naming the run's variables.
///
/// It keeps to what Foxglove's JSON Schema parser takes: an object root, one `type` string per
/// property, arrays of numbers or of objects only. So `null` (non-finite) values are noted in the
/// descriptions rather than allowed by a `["number", "null"]` type.
pub(crate) fn json_schema(meta: &TrajMeta, channel: Channel) -> Value {
    let (what, index) = match channel {
        Channel::Demonstration => ("A demonstration", "the demonstration's number"),
        Channel::Iterate => ("The trajectory at one learning iteration", "the iteration"),
        Channel::Final => ("The final trajectory", "the index given by the method"),
    };
    let states = list(&meta.states);
    let controls = list(&meta.controls);
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": format!("oclab {channel} trajectory: states {states}, controls {controls}"),
        "description": format!(
            "{what} of oclab run {:?} (env {:?}, method {:?}, dt {:?} s). States {states}, \
             controls {controls}. Each row of x, u and costate is an object keyed by variable \
             name; {NULL_NOTE}.",
            meta.run_key, meta.env, meta.method, meta.dt
        ),
        "type": "object",
        "properties": {
            "index": {"type": "integer", "minimum": 0, "description": index},
            "t": {
                "type": "array",
                "description": format!("time stamps of the T+1 states, in seconds; {NULL_NOTE}"),
                "items": {"type": "number"},
            },
            "x": {
                "type": "array",
                "description": format!("the T+1 states x_0..x_T, each state {states}"),
                "items": row_schema("state", &meta.states),
            },
            "u": {
                "type": "array",
                "description": format!("the T controls u_0..u_T-1, each control {controls}"),
                "items": row_schema("control", &meta.controls),
            },
            "costate": {
                "type": "array",
                "description": format!(
                    "the T costates lambda_1..lambda_T, each keyed by the states {states}; \
                     absent if the method has none"
                ),
                "items": row_schema("costate", &meta.states),
            },
            "cost": {
                "type": "number",
                "description": format!("the trajectory's cost; absent if unknown; {NULL_NOTE}"),
            },
            "loss": {
                "type": "number",
                "description": format!("the learning loss; absent if none; {NULL_NOTE}"),
            },
        },
        "required": ["index", "t", "x", "u"],
    })
}
