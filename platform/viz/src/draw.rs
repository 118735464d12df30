//! Shapes, trajectories and series into rerun archetypes.

use crate::context::Context;
use crate::paths::{self, part};
use oclab_core::scene::{Axis, Body, Role, SceneObject, Shape};
use oclab_core::store::MetricRow;
use oclab_core::trajlog::{Channel, TrajMeta, TrajectoryRecord};
use re_sdk_types::archetypes::{
    Arrows3D, Boxes3D, Capsules3D, Clear, Cylinders3D, Ellipsoids3D, LineStrips3D, Points3D,
    Scalars, SeriesLines, TextDocument, ViewCoordinates,
};
use re_sdk_types::components::{FillMode, MediaType, Radius};
use re_sdk_types::datatypes::Quaternion;
use rerun::log::TimeColumn;
use rerun::{AsComponents, RecordingStream};
use std::collections::{BTreeMap, BTreeSet};

type Rgba = [u8; 4];

/// Body colours of the final trajectories, by body index.
const BODY_COLORS: [Rgba; 6] = [
    [0x4e, 0x79, 0xa7, 255],
    [0xf2, 0x8e, 0x2b, 255],
    [0x59, 0xa1, 0x4f, 255],
    [0xe1, 0x57, 0x59, 255],
    [0xb0, 0x7a, 0xa1, 255],
    [0x76, 0xb7, 0xb2, 255],
];
const DEMO_COLOR: Rgba = [0x9a, 0x9a, 0x9a, 150];
const ITERATE_COLOR: Rgba = [0x2c, 0xa0, 0x2c, 200];
const ARROW_COLOR: Rgba = [0xd6, 0x27, 0x28, 255];

fn f3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// Shape quaternions are scalar first (w, x, y, z).
fn quat(wxyz: [f64; 4]) -> Quaternion {
    Quaternion::from_wxyz([
        wxyz[0] as f32,
        wxyz[1] as f32,
        wxyz[2] as f32,
        wxyz[3] as f32,
    ])
}

/// The rotation taking +z onto the direction `d` (rerun's capsules extend along +z).
pub(crate) fn z_to(d: [f64; 3]) -> Quaternion {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if n == 0.0 {
        return Quaternion::IDENTITY;
    }
    let (x, y, z) = (d[0] / n, d[1] / n, d[2] / n);
    if z < -1.0 + 1e-12 {
        // Opposite: half a turn about x.
        return Quaternion::from_xyzw([1.0, 0.0, 0.0, 0.0]);
    }
    // q = (z × d, 1 + z·d), normalised.
    let (qx, qy, qz, qw) = (-y, x, 0.0, 1.0 + z);
    let m = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
    Quaternion::from_xyzw([
        (qx / m) as f32,
        (qy / m) as f32,
        (qz / m) as f32,
        (qw / m) as f32,
    ])
}

/// The point of a body that its trace follows (a capsule's far end, else its centre).
fn trace_point(shape: &Shape) -> Option<[f32; 3]> {
    match shape {
        Shape::Capsule { to, .. } => Some(f3(*to)),
        Shape::Cuboid { center, .. }
        | Shape::Ball { center, .. }
        | Shape::Cylinder { center, .. } => Some(f3(*center)),
        Shape::Arrow { .. } => None,
    }
}

/// Where a state without geometry is drawn: its first three variables.
fn phase_point(x: &[f64]) -> [f32; 3] {
    let g = |i: usize| x.get(i).copied().filter(|v| v.is_finite()).unwrap_or(0.0) as f32;
    [g(0), g(1), g(2)]
}

/// Logs through one stream and remembers every entity path it wrote.
pub(crate) struct Logger<'a> {
    rec: &'a RecordingStream,
    entities: &'a mut BTreeSet<String>,
    /// The bodies last drawn under each root, so a body missing at a later time (a control
    /// arrow at the last state, which has no control) is cleared instead of left standing.
    drawn: BTreeMap<String, BTreeSet<String>>,
}

type Res = Result<(), String>;

fn e(err: impl std::fmt::Display) -> String {
    err.to_string()
}

impl<'a> Logger<'a> {
    pub(crate) fn new(rec: &'a RecordingStream, entities: &'a mut BTreeSet<String>) -> Self {
        Self {
            rec,
            entities,
            drawn: BTreeMap::new(),
        }
    }

    fn log(&mut self, path: &str, what: &impl AsComponents) -> Res {
        self.entities.insert(path.to_string());
        self.rec.log(path, what).map_err(e)
    }

    fn log_static(&mut self, path: &str, what: &impl AsComponents) -> Res {
        self.entities.insert(path.to_string());
        self.rec.log_static(path, what).map_err(e)
    }

    /// A scalar series as one column (`values` by `times` on `timeline`), finite values only.
    fn series(&mut self, path: &str, timeline: &'static str, points: &[(i64, f64)]) -> Res {
        let (times, values): (Vec<i64>, Vec<f64>) = points
            .iter()
            .filter(|(_, v)| v.is_finite())
            .copied()
            .unzip();
        if values.is_empty() {
            return Ok(());
        }
        self.entities.insert(path.to_string());
        let columns = Scalars::new(values).columns_of_unit_batches().map_err(e)?;
        self.rec
            .send_columns(path, [TimeColumn::new_sequence(timeline, times)], columns)
            .map_err(e)
    }

    /// The coordinate frame and a note on the run.
    pub(crate) fn header(&mut self, meta: &TrajMeta, ctx: &Context, complete: bool) -> Res {
        let up = ctx.geometry.as_ref().map_or(Axis::Z, |g| g.up());
        let coordinates = match up {
            Axis::X => ViewCoordinates::RIGHT_HAND_X_UP(),
            Axis::Y => ViewCoordinates::RIGHT_HAND_Y_UP(),
            Axis::Z => ViewCoordinates::RIGHT_HAND_Z_UP(),
        };
        self.log_static(paths::WORLD, &coordinates)?;
        let mut md = format!(
            "# {} × {}\n\n* run key `{}`\n* time step {} s\n* states: {}\n* controls: {}\n",
            meta.env,
            meta.method,
            meta.run_key,
            meta.dt,
            meta.states.join(", "),
            meta.controls.join(", ")
        );
        if let Some(run) = &ctx.run {
            md.push_str(&format!(
                "* experiment `{}`, seed {}, status **{}**{}\n",
                run.experiment,
                run.seed,
                run.status,
                run.error
                    .as_ref()
                    .map(|er| format!(": {er}"))
                    .unwrap_or_default()
            ));
        }
        if !complete {
            md.push_str("* the MCAP log was cut off (the run was killed)\n");
        }
        if !ctx.params.is_empty() {
            md.push_str("\n## True parameters (used to draw the bodies)\n\n");
            for (n, v) in ctx.param_names.iter().zip(&ctx.params) {
                md.push_str(&format!("* {n} = {v}\n"));
            }
        }
        if ctx.geometry.is_none() {
            md.push_str(
                "\nThe environment has no geometry: the 3-D view shows the first three state \
                 variables of each state as a point.\n",
            );
        }
        if !ctx.settings.is_null() {
            md.push_str(&format!(
                "\n## Resolved settings\n\n```json\n{}\n```\n",
                serde_json::to_string_pretty(&ctx.settings).unwrap_or_default()
            ));
        }
        self.log_static(
            paths::RUN,
            &TextDocument::new(md).with_media_type(MediaType::markdown()),
        )
    }

    /// One scene object, static, coloured by role.
    pub(crate) fn scene_object(&mut self, obj: &SceneObject) -> Res {
        let color = match obj.role {
            Role::Obstacle => [0xc0, 0x39, 0x2b, 170],
            Role::Gate => [0x27, 0xae, 0x60, 140],
            Role::Waypoint => [0xf1, 0xc4, 0x0f, 220],
        };
        let path = format!("{}/{}", paths::SCENE, part(&obj.name));
        self.rec.reset_time();
        self.shape(&path, &obj.shape, color, true, Some(&obj.name))
    }

    fn shape(
        &mut self,
        path: &str,
        shape: &Shape,
        color: Rgba,
        is_static: bool,
        label: Option<&str>,
    ) -> Res {
        macro_rules! put {
            ($a:expr) => {{
                let a = $a;
                let a = match label {
                    Some(l) => a.with_labels([l.to_string()]),
                    None => a,
                };
                if is_static {
                    self.log_static(path, &a)
                } else {
                    self.log(path, &a)
                }
            }};
        }
        match *shape {
            Shape::Capsule { from, to, radius } => {
                let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                put!(
                    Capsules3D::from_lengths_and_radii([len as f32], [radius as f32])
                        .with_translations([f3(from)])
                        .with_quaternions([z_to(d)])
                        .with_colors([color])
                        .with_fill_mode(FillMode::Solid)
                )
            }
            Shape::Cuboid {
                center,
                half_extents,
                rotation,
            } => put!(
                Boxes3D::from_centers_and_half_sizes([f3(center)], [f3(half_extents)])
                    .with_quaternions([quat(rotation)])
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid)
            ),
            Shape::Ball { center, radius } => {
                put!(
                    Ellipsoids3D::from_centers_and_radii([f3(center)], [radius as f32])
                        .with_colors([color])
                        .with_fill_mode(FillMode::Solid)
                )
            }
            Shape::Cylinder {
                center,
                half_height,
                radius,
                rotation,
            } => put!(Cylinders3D::from_lengths_and_radii(
                [(2.0 * half_height) as f32],
                [radius as f32]
            )
            .with_centers([f3(center)])
            .with_quaternions([quat(rotation)])
            .with_colors([color])
            .with_fill_mode(FillMode::Solid)),
            Shape::Arrow { origin, vector } => put!(Arrows3D::from_vectors([f3(vector)])
                .with_origins([f3(origin)])
                .with_colors([ARROW_COLOR])),
        }
    }

    /// Bodies under `root/<name>` at the current time.
    fn bodies(&mut self, root: &str, bodies: &[Body], demo: bool) -> Res {
        let mut used: BTreeMap<String, usize> = BTreeMap::new();
        let mut now = BTreeSet::new();
        for (i, b) in bodies.iter().enumerate() {
            let mut name = part(&b.name);
            let n = used.entry(name.clone()).or_default();
            *n += 1;
            if *n > 1 {
                name = format!("{name}_{n}");
            }
            let color = if demo {
                DEMO_COLOR
            } else if root == paths::ITERATES {
                ITERATE_COLOR
            } else {
                BODY_COLORS[i % BODY_COLORS.len()]
            };
            self.shape(&format!("{root}/{name}"), &b.shape, color, false, None)?;
            now.insert(name);
        }
        let before = self.drawn.insert(root.to_string(), now.clone());
        for gone in before.unwrap_or_default().difference(&now) {
            self.rec
                .log(format!("{root}/{gone}"), &Clear::flat())
                .map_err(e)?;
        }
        Ok(())
    }

    /// The traces of a trajectory: one line per traced body, or the phase path.
    fn traces(record: &TrajectoryRecord, bodies: Option<&[Vec<Body>]>) -> Vec<Vec<[f32; 3]>> {
        match bodies {
            Some(steps) => {
                let count = steps.first().map_or(0, Vec::len);
                (0..count)
                    .filter_map(|j| {
                        let line: Vec<[f32; 3]> = steps
                            .iter()
                            .filter_map(|b| b.get(j).and_then(|b| trace_point(&b.shape)))
                            .collect();
                        (line.len() >= 2).then_some(line)
                    })
                    .collect()
            }
            None => vec![record.x.iter().map(|x| phase_point(x)).collect()],
        }
    }

    /// One trajectory of the log.
    pub(crate) fn trajectory(
        &mut self,
        meta: &TrajMeta,
        channel: Channel,
        record: &TrajectoryRecord,
        bodies: Option<&[Vec<Body>]>,
    ) -> Res {
        let traces = Self::traces(record, bodies);
        let demo = channel == Channel::Demonstration;
        let color = if demo {
            DEMO_COLOR
        } else if channel == Channel::Iterate {
            ITERATE_COLOR
        } else {
            [0x1f, 0x4e, 0x79, 230]
        };
        let strips = LineStrips3D::new(traces)
            .with_colors([color])
            .with_radii([Radius::new_ui_points(if demo { 1.0 } else { 1.8 })]);
        self.rec.reset_time();
        if channel == Channel::Iterate {
            self.rec
                .set_time_sequence(paths::ITERATION, record.index as i64);
            self.log(&format!("{}/trace", paths::ITERATES), &strips)?;
            match bodies.and_then(|b| b.last()) {
                Some(last) => self.bodies(paths::ITERATES, last, false)?,
                None => {
                    if let Some(x) = record.x.last() {
                        self.log(
                            &format!("{}/state", paths::ITERATES),
                            &Points3D::new([phase_point(x)])
                                .with_colors([ITERATE_COLOR])
                                .with_radii([Radius::new_ui_points(5.0)]),
                        )?;
                    }
                }
            }
            let at = [record.index as i64];
            if let Some(c) = record.cost {
                self.series(
                    &format!("{}/cost", paths::ITERATE_SCALARS),
                    paths::ITERATION,
                    &[(at[0], c)],
                )?;
            }
            if let Some(l) = record.loss {
                self.series(
                    &format!("{}/loss", paths::ITERATE_SCALARS),
                    paths::ITERATION,
                    &[(at[0], l)],
                )?;
            }
            self.rec.reset_time();
            return Ok(());
        }
        let root = format!("{}/{}", paths::channel_root(channel), record.index);
        self.log_static(&format!("{root}/trace"), &strips)?;
        for (k, x) in record.x.iter().enumerate() {
            self.rec.set_time_sequence(paths::STEP, k as i64);
            match bodies.and_then(|b| b.get(k)) {
                Some(bs) => self.bodies(&root, bs, demo)?,
                None => self.log(
                    &format!("{root}/state"),
                    &Points3D::new([phase_point(x)])
                        .with_colors([if demo { DEMO_COLOR } else { BODY_COLORS[0] }])
                        .with_radii([Radius::new_ui_points(5.0)]),
                )?,
            }
        }
        self.rec.reset_time();
        let ch = channel.name();
        for (j, name) in meta.states.iter().enumerate() {
            let pts: Vec<(i64, f64)> = record
                .x
                .iter()
                .enumerate()
                .filter_map(|(k, x)| x.get(j).map(|v| (k as i64, *v)))
                .collect();
            self.series(
                &format!("{}/{ch}/{}/{}", paths::STATES, record.index, part(name)),
                paths::STEP,
                &pts,
            )?;
        }
        for (j, name) in meta.controls.iter().enumerate() {
            let pts: Vec<(i64, f64)> = record
                .u
                .iter()
                .enumerate()
                .filter_map(|(k, u)| u.get(j).map(|v| (k as i64, *v)))
                .collect();
            self.series(
                &format!("{}/{ch}/{}/{}", paths::CONTROLS, record.index, part(name)),
                paths::STEP,
                &pts,
            )?;
        }
        Ok(())
    }

    /// Every metric of the store as a series over `iteration`; returns how many.
    pub(crate) fn metrics(&mut self, rows: &[MetricRow]) -> Result<usize, String> {
        let mut by_name: BTreeMap<&str, Vec<(i64, f64)>> = BTreeMap::new();
        for r in rows {
            by_name
                .entry(r.name.as_str())
                .or_default()
                .push((r.step as i64, r.value));
        }
        for (name, pts) in &by_name {
            let path = paths::metric(name);
            self.log_static(&path, &SeriesLines::new().with_names([name.to_string()]))?;
            self.series(&path, paths::ITERATION, pts)?;
        }
        Ok(by_name.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotate(q: Quaternion, v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = q.xyzw().map(f64::from);
        // v' = v + 2w(q×v) + 2 q×(q×v)
        let c = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let qv = [x, y, z];
        let t = c(qv, v).map(|c| 2.0 * c);
        let u = c(qv, t);
        [0, 1, 2].map(|i| v[i] + w * t[i] + u[i])
    }

    #[test]
    fn capsules_point_along_their_segment() {
        for d in [
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 3.0],
            [0.0, 0.0, -1.0],
            [1.0, -2.0, 0.5],
        ] {
            let n: f64 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let n = n.sqrt();
            let r = rotate(z_to(d), [0.0, 0.0, 1.0]);
            for i in 0..3 {
                assert!((r[i] - d[i] / n).abs() < 1e-6, "{d:?} -> {r:?}");
            }
        }
    }

    #[test]
    fn phase_points_pad_short_states() {
        assert_eq!(phase_point(&[1.0, 2.0]), [1.0, 2.0, 0.0]);
        assert_eq!(phase_point(&[f64::NAN, 1.0, 2.0, 3.0]), [0.0, 1.0, 2.0]);
    }
}
