//! The rocket's bodies, for rerun recordings and collision checks (conventions:
//! [`oclab_env_kit::geometry`]).

use oclab_core::scene::{Axis, Body, Geometry, Shape};
use oclab_env_kit::geometry::{add, body, body_to_world, scale, unit_quaternion, ARROW_SCALE};

/// The rocket: a `body` capsule along body x, centred on `r`, spanning exactly `[−l/2, l/2]`
/// along the body axis (the segment is shortened by the radius at both ends), with the engine
/// gimbal at `−l/2`. With a control, `thrust` is an arrow from the gimbal along the **exhaust**,
/// `−ARROW_SCALE·C_{I/B}T_B`: opposite the thrust force the engine applies (a vertical landing
/// burn draws a flame pointing down).
#[derive(Clone, Debug)]
pub struct RocketGeometry {
    /// Body radius as a fraction of the length `l`.
    pub radius: f64,
}

impl Default for RocketGeometry {
    fn default() -> Self {
        Self { radius: 0.05 }
    }
}

impl Geometry for RocketGeometry {
    /// The rocket model has x up (gravity along −x).
    fn up(&self) -> Axis {
        Axis::X
    }
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        if x.len() < 10 || p.len() < 5 {
            return Vec::new();
        }
        let l = p[4];
        let radius = self.radius * l;
        let r = [x[0], x[1], x[2]];
        let q = unit_quaternion(&x[6..10]);
        let axis = body_to_world(&q, [1.0, 0.0, 0.0]);
        let half = (l / 2.0 - radius).max(0.0);
        let mut out = vec![body(
            "body",
            Shape::Capsule {
                from: add(r, scale(axis, -half)),
                to: add(r, scale(axis, half)),
                radius,
            },
        )];
        if let Some(t) = u.filter(|u| u.len() >= 3) {
            let force = body_to_world(&q, [t[0], t[1], t[2]]);
            out.push(body(
                "thrust",
                Shape::Arrow {
                    origin: add(r, scale(axis, -l / 2.0)),
                    vector: scale(force, -ARROW_SCALE),
                },
            ));
        }
        out
    }
}
