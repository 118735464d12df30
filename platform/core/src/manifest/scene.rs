//! Scenes and physics checks (`scene = [...]`, `checks = [...]`).

use crate::plugin::BuiltEnv;
use crate::scene::{Role, SceneObject, Shape};
use crate::suggest::did_you_mean;

use super::{error::*, raw::*};

/// Scene roles and shapes as written in a manifest.
pub(super) const ROLES: [&str; 3] = ["obstacle", "gate", "waypoint"];
pub(super) const SHAPES: [&str; 3] = ["box", "sphere", "cylinder"];
/// The physics checks an env may ask for.
pub const CHECKS: [&str; 2] = ["dynamics", "collision"];

/// Validates the scene objects and requested checks of an env entry.
pub(super) fn resolve_scene(
    raw: &RawEnv,
    field: &str,
    built: &BuiltEnv,
    report: &mut Report,
) -> (Vec<SceneObject>, Vec<String>) {
    let mut scene = Vec::new();
    for (j, o) in raw.scene.iter().enumerate() {
        let f = format!("{field}.scene[{j}]");
        let before = report.errors.len();
        if o.name.get_ref().trim().is_empty() {
            report.at(
                Some(o.name.span()),
                format!("{f}.name"),
                "must not be empty",
            );
        }
        let role = match o.role.get_ref().as_str() {
            "obstacle" => Some(Role::Obstacle),
            "gate" => Some(Role::Gate),
            "waypoint" => Some(Role::Waypoint),
            other => {
                report.at(
                    Some(o.role.span()),
                    format!("{f}.role"),
                    format!(
                        "unknown role `{other}`{} (allowed: {})",
                        did_you_mean(other, ROLES),
                        ROLES.join(", ")
                    ),
                );
                None
            }
        };
        let center = match o.center.get_ref().as_slice() {
            &[x, y, z] if [x, y, z].iter().all(|v| v.is_finite()) => [x, y, z],
            _ => {
                report.at(
                    Some(o.center.span()),
                    format!("{f}.center"),
                    "must be three finite numbers [x, y, z]",
                );
                [0.0; 3]
            }
        };
        let rotation = match &o.rotation {
            None => [1.0, 0.0, 0.0, 0.0],
            Some(r) => {
                let q = r.get_ref();
                let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                if q.len() != 4 || !(norm.is_finite() && norm > 0.0) {
                    report.at(
                        Some(r.span()),
                        format!("{f}.rotation"),
                        "must be a non-zero quaternion [w, x, y, z] (scalar first)",
                    );
                    [1.0, 0.0, 0.0, 0.0]
                } else {
                    [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]
                }
            }
        };
        let size = o.size.get_ref();
        let (want, meaning) = match o.shape.get_ref().as_str() {
            "box" => (3, "[x, y, z] full side lengths"),
            "sphere" => (1, "[radius]"),
            "cylinder" => (2, "[radius, height] (axis along z before `rotation`)"),
            other => {
                report.at(
                    Some(o.shape.span()),
                    format!("{f}.shape"),
                    format!(
                        "unknown shape `{other}`{} (allowed: {})",
                        did_you_mean(other, SHAPES),
                        SHAPES.join(", ")
                    ),
                );
                (0, "")
            }
        };
        if want > 0 {
            if size.len() != want {
                report.at(
                    Some(o.size.span()),
                    format!("{f}.size"),
                    format!(
                        "a {} needs size = {meaning}, got {} numbers",
                        o.shape.get_ref(),
                        size.len()
                    ),
                );
            } else if let Some(bad) = size.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                report.at(
                    Some(o.size.span()),
                    format!("{f}.size"),
                    format!("every size must be positive, got {bad} (size = {meaning})"),
                );
            }
        }
        if report.errors.len() > before {
            continue;
        }
        let shape = match o.shape.get_ref().as_str() {
            "box" => Shape::Cuboid {
                center,
                half_extents: [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
                rotation,
            },
            "sphere" => Shape::Ball {
                center,
                radius: size[0],
            },
            _ => Shape::Cylinder {
                center,
                half_height: size[1] / 2.0,
                radius: size[0],
                rotation,
            },
        };
        if let Some(role) = role {
            scene.push(SceneObject {
                name: o.name.get_ref().clone(),
                role,
                shape,
            });
        }
    }
    let mut checks: Vec<String> = Vec::new();
    for c in &raw.checks {
        let name = c.get_ref();
        let f = format!("{field}.checks");
        if !CHECKS.contains(&name.as_str()) {
            report.at(
                Some(c.span()),
                f,
                format!(
                    "unknown check `{name}`{} (allowed: {})",
                    did_you_mean(name, CHECKS),
                    CHECKS.join(", ")
                ),
            );
        } else if checks.contains(name) {
            report.at(Some(c.span()), f, format!("`{name}` is listed twice"));
        } else if built.physics.is_none() {
            report.at(
                Some(c.span()),
                f,
                format!(
                    "env `{}` offers no physics checks, so it cannot run `{name}`",
                    raw.name.get_ref()
                ),
            );
        } else if name == "collision" && raw.scene.is_empty() {
            report.at(
                Some(c.span()),
                f,
                "`collision` needs a scene: add `scene = [{ name = \"wall\", role = \"obstacle\", shape = \"box\", center = [..], size = [..] }]`",
            );
        } else {
            checks.push(name.clone());
        }
    }
    (scene, checks)
}
