//! The pendulum's bodies, for rerun recordings and collision checks (conventions:
//! [`oclab_env_kit::geometry`]).

use oclab_core::scene::{Body, Geometry, Shape};
use oclab_env_kit::geometry::{body, rod_tip, ARROW_SCALE};

/// The pendulum: a rod on a pivot at the origin, in the x–z plane (z up), `q = 0` hanging
/// down, `q = π` straight up, positive `q` a rotation about −y (the tip swings toward +x).
///
/// Bodies: `rod` (a capsule from the pivot to the tip, length `l`); with a control, `torque`
/// (an arrow along the joint axis −y, `ARROW_SCALE·u` long, at the pivot).
#[derive(Clone, Debug)]
pub struct PendulumGeometry {
    /// Radius of the rod \[m\].
    pub radius: f64,
}

impl Default for PendulumGeometry {
    fn default() -> Self {
        Self { radius: 0.05 }
    }
}

impl Geometry for PendulumGeometry {
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        if x.len() < 2 || p.is_empty() {
            return Vec::new();
        }
        let pivot = [0.0; 3];
        let mut out = vec![body(
            "rod",
            Shape::Capsule {
                from: pivot,
                to: rod_tip(pivot, x[0], p[0]),
                radius: self.radius,
            },
        )];
        if let Some(&[tau, ..]) = u {
            out.push(body(
                "torque",
                Shape::Arrow {
                    origin: pivot,
                    vector: [0.0, -ARROW_SCALE * tau, 0.0],
                },
            ));
        }
        out
    }
}
