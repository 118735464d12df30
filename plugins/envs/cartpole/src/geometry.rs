//! The cart-pole's bodies, for rerun recordings and collision checks (conventions:
//! [`oclab_env_kit::geometry`]).

use oclab_core::scene::{Body, Geometry, Shape};
use oclab_env_kit::geometry::{body, rod_tip, ARROW_SCALE, IDENTITY};

/// The cart-pole: the cart slides on the world x axis, the pole hangs from the cart's centre
/// in the x–z plane with the pendulum's convention (`q = 0` down, `q = π` up, positive `q`
/// toward +x).
///
/// Bodies: `cart` (a cuboid centred on `[x, 0, 0]`), `pole` (a capsule from the pivot to the
/// point mass at distance `l`); with a control, `force` (an arrow along x from the cart's
/// centre, `ARROW_SCALE·u` long).
#[derive(Clone, Debug)]
pub struct CartPoleGeometry {
    /// Half the side lengths of the cart \[m\].
    pub cart_half_extents: [f64; 3],
    /// Radius of the pole \[m\].
    pub radius: f64,
}

impl Default for CartPoleGeometry {
    fn default() -> Self {
        Self {
            cart_half_extents: [0.2, 0.1, 0.1],
            radius: 0.03,
        }
    }
}

impl Geometry for CartPoleGeometry {
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        if x.len() < 4 || p.len() < 3 {
            return Vec::new();
        }
        let pivot = [x[0], 0.0, 0.0];
        let mut out = vec![
            body(
                "cart",
                Shape::Cuboid {
                    center: pivot,
                    half_extents: self.cart_half_extents,
                    rotation: IDENTITY,
                },
            ),
            body(
                "pole",
                Shape::Capsule {
                    from: pivot,
                    to: rod_tip(pivot, x[1], p[2]),
                    radius: self.radius,
                },
            ),
        ];
        if let Some(&[f, ..]) = u {
            out.push(body(
                "force",
                Shape::Arrow {
                    origin: pivot,
                    vector: [ARROW_SCALE * f, 0.0, 0.0],
                },
            ));
        }
        out
    }
}
