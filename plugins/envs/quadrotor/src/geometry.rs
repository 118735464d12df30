//! The quadrotor's bodies, for rerun recordings and collision checks (conventions:
//! [`oclab_env_kit::geometry`]).

use oclab_core::scene::{Body, Geometry, Shape};
use oclab_env_kit::geometry::{add, body, body_to_world, scale, unit_quaternion, ARROW_SCALE};

/// The quadrotor: a flat `hub` cuboid at `r` rotated by the state quaternion, four rotor arms
/// `arm1..arm4` (capsules from the centre to the rotors) and rotor discs `rotor1..rotor4`
/// (cylinders about body z). Rotor i sits on body +x, −y, −x, +y (i = 1..4) at `l/2` from the
/// centre, as in the model's torque map. With a control, `thrust1..thrust4` are arrows from
/// each rotor along body z, `ARROW_SCALE·T_i` long.
#[derive(Clone, Debug)]
pub struct QuadrotorGeometry {
    /// Rotor disc radius as a fraction of the arm length `l`.
    pub rotor_radius: f64,
    /// Arm (capsule) radius as a fraction of `l`.
    pub arm_radius: f64,
}

impl Default for QuadrotorGeometry {
    fn default() -> Self {
        Self {
            rotor_radius: 0.2,
            arm_radius: 0.03,
        }
    }
}

impl QuadrotorGeometry {
    /// Body-frame positions of the four rotors for arm length `l`.
    pub fn rotor_offsets(l: f64) -> [[f64; 3]; 4] {
        let h = l / 2.0;
        [[h, 0.0, 0.0], [0.0, -h, 0.0], [-h, 0.0, 0.0], [0.0, h, 0.0]]
    }
}

impl Geometry for QuadrotorGeometry {
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        if x.len() < 10 || p.len() < 5 {
            return Vec::new();
        }
        let l = p[4];
        let r = [x[0], x[1], x[2]];
        let q = unit_quaternion(&x[6..10]);
        let mut out = vec![body(
            "hub",
            Shape::Cuboid {
                center: r,
                half_extents: [0.15 * l, 0.15 * l, 0.05 * l],
                rotation: q,
            },
        )];
        let up = body_to_world(&q, [0.0, 0.0, 1.0]);
        let rotors = Self::rotor_offsets(l).map(|o| add(r, body_to_world(&q, o)));
        for (i, rotor) in rotors.iter().enumerate() {
            out.push(body(
                &format!("arm{}", i + 1),
                Shape::Capsule {
                    from: r,
                    to: *rotor,
                    radius: self.arm_radius * l,
                },
            ));
            out.push(body(
                &format!("rotor{}", i + 1),
                Shape::Cylinder {
                    center: *rotor,
                    half_height: 0.02 * l,
                    radius: self.rotor_radius * l,
                    rotation: q,
                },
            ));
        }
        if let Some(thrust) = u.filter(|u| u.len() >= 4) {
            for (i, rotor) in rotors.iter().enumerate() {
                out.push(body(
                    &format!("thrust{}", i + 1),
                    Shape::Arrow {
                        origin: *rotor,
                        vector: scale(up, ARROW_SCALE * thrust[i]),
                    },
                ));
            }
        }
        out
    }
}
