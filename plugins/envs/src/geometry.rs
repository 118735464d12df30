//! How each environment looks: its bodies placed from a state, for rerun recordings and the
//! collision checks of [`crate::physics`].
//!
//! Conventions shared by every environment here:
//!
//! * world coordinates are the models' own (the pendulum and the cart-pole move in the world
//!   x–z plane with z up; the arm in the frame of its URDF; the quadrotor with z up; the rocket
//!   with x up);
//! * rotations are scalar-first unit quaternions taking body coordinates to world coordinates
//!   (for the quadrotor and the rocket that is the state's `q_{B/I}` itself: its matrix
//!   `C_{I/B} = C_{B/I}ᵀ` is the usual rotation matrix of the quaternion);
//! * [`Shape::Arrow`]s show inputs (forces, torques, thrusts) and are never collided. They are
//!   drawn with [`ARROW_SCALE`] metres per newton (or per newton-metre); every arrow points
//!   along the force or torque it shows, except the rocket's, which points along the exhaust
//!   (opposite the thrust force), so that it sticks out of the nozzle instead of hiding inside
//!   the body.
//!
//! A state or parameter vector that is too short gives no bodies (never a panic).

use crate::quadrotor::dcm_body_from_inertial;
use crate::UrdfArm;
use oclab_core::scene::{Axis, Body, Geometry, Shape};
use std::sync::Arc;

/// Length of an input arrow per unit of force [m/N] (or of torque [m/(N·m)]).
pub const ARROW_SCALE: f64 = 0.1;

/// The identity rotation.
const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

fn body(name: &str, shape: Shape) -> Body {
    Body {
        name: name.to_string(),
        shape,
    }
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|v| v * s)
}

/// `‖q‖ = 1` version of a state quaternion (identity if it is zero or not finite).
pub(crate) fn unit_quaternion(q: &[f64]) -> [f64; 4] {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_finite() && norm > 0.0 {
        [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]
    } else {
        IDENTITY
    }
}

/// World coordinates `C_{I/B}(q) v` of a body vector `v` (q unit, scalar first).
pub(crate) fn body_to_world(q: &[f64; 4], v: [f64; 3]) -> [f64; 3] {
    let c = dcm_body_from_inertial(q);
    [0, 1, 2].map(|i| c[0][i] * v[0] + c[1][i] * v[1] + c[2][i] * v[2])
}

/// Tip of a rod of length `l` hinged at `pivot` in the x–z plane at angle `q` from hanging
/// down (positive `q` swings the tip toward +x: a rotation about −y).
pub(crate) fn rod_tip(pivot: [f64; 3], q: f64, l: f64) -> [f64; 3] {
    add(pivot, [l * q.sin(), 0.0, -l * q.cos()])
}

/// The pendulum: a rod on a pivot at the origin, in the x–z plane (z up), `q = 0` hanging
/// down, `q = π` straight up, positive `q` a rotation about −y (the tip swings toward +x).
///
/// Bodies: `rod` (a capsule from the pivot to the tip, length `l`); with a control, `torque`
/// (an arrow along the joint axis −y, `ARROW_SCALE·u` long, at the pivot).
#[derive(Clone, Debug)]
pub struct PendulumGeometry {
    /// Radius of the rod [m].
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

/// The cart-pole: the cart slides on the world x axis, the pole hangs from the cart's centre
/// in the x–z plane with the pendulum's convention (`q = 0` down, `q = π` up, positive `q`
/// toward +x).
///
/// Bodies: `cart` (a cuboid centred on `[x, 0, 0]`), `pole` (a capsule from the pivot to the
/// point mass at distance `l`); with a control, `force` (an arrow along x from the cart's
/// centre, `ARROW_SCALE·u` long).
#[derive(Clone, Debug)]
pub struct CartPoleGeometry {
    /// Half the side lengths of the cart [m].
    pub cart_half_extents: [f64; 3],
    /// Radius of the pole [m].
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

/// The URDF arm: one capsule per moving link, from its joint to the next joint (the last one
/// to the tip), named after the URDF link, placed by [`UrdfArm::link_segments`] (the
/// differentiable forward kinematics). With a control, `torque<i>` arrows along each joint's
/// world axis would need the axes; they are left out: torques show as numbers in rerun.
#[derive(Clone, Debug)]
pub struct ArmGeometry {
    /// The arm.
    pub arm: Arc<UrdfArm>,
    /// Radius of every link [m] (the bundled URDFs draw 0.04 m cylinders).
    pub radius: f64,
}

impl ArmGeometry {
    /// The geometry of `arm` with 0.04 m links.
    pub fn new(arm: Arc<UrdfArm>) -> Self {
        Self { arm, radius: 0.04 }
    }
}

impl Geometry for ArmGeometry {
    fn bodies(&self, x: &[f64], _: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        let k = self.arm.dof();
        if x.len() < k || p.len() < self.arm.defaults().len() {
            return Vec::new();
        }
        self.arm
            .link_segments(&x[..k], p)
            .into_iter()
            .zip(self.arm.link_names())
            .map(|((from, to), name)| {
                body(
                    name,
                    Shape::Capsule {
                        from,
                        to,
                        radius: self.radius,
                    },
                )
            })
            .collect()
    }
}

/// The squat human ([`crate::squat::Squat`]): its shank, thigh and head-arms-trunk as
/// capsules placed by the body's forward kinematics at the model's θ, in the x–y plane with
/// y up.
#[derive(Clone, Debug)]
pub struct SquatGeometry {
    /// The model.
    pub squat: Arc<crate::squat::Squat>,
}

impl Geometry for SquatGeometry {
    fn bodies(&self, x: &[f64], _: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        if x.len() < 3 || p.len() < oclab_oc::Model::info(self.squat.as_ref()).params.len() {
            return Vec::new();
        }
        let chain = self.squat.body();
        chain
            .link_segments(&x[..3], &self.squat.body_params(p))
            .into_iter()
            .zip(chain.link_names())
            .zip([0.05, 0.07, 0.12])
            .map(|(((from, to), name), radius)| body(name, Shape::Capsule { from, to, radius }))
            .collect()
    }
    fn up(&self) -> Axis {
        Axis::Y
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadrotor::quaternion_from_axis_angle;
    use crate::{CartPole, Pendulum, Quadrotor, Rocket};
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
    }

    fn shape<'a>(bodies: &'a [Body], name: &str) -> &'a Shape {
        &bodies
            .iter()
            .find(|b| b.name == name)
            .unwrap_or_else(|| panic!("no body {name} in {bodies:?}"))
            .shape
    }

    fn capsule(s: &Shape) -> ([f64; 3], [f64; 3], f64) {
        match s {
            Shape::Capsule { from, to, radius } => (*from, *to, *radius),
            other => panic!("not a capsule: {other:?}"),
        }
    }

    #[test]
    fn pendulum_tip_hangs_down_at_zero_and_stands_up_at_pi() {
        let g = PendulumGeometry::default();
        let mut p = Pendulum::DEFAULTS;
        p[0] = 1.5;
        let down = g.bodies(&[0.0, 0.0], None, &p);
        assert_eq!(down.len(), 1);
        let (from, to, _) = capsule(shape(&down, "rod"));
        assert!(close(from, [0.0; 3], 0.0) && close(to, [0.0, 0.0, -1.5], 1e-15));
        let up = g.bodies(&[PI, 0.0], Some(&[2.0]), &p);
        let (_, to, _) = capsule(shape(&up, "rod"));
        assert!(close(to, [0.0, 0.0, 1.5], 1e-15), "{to:?}");
        let (_, side, _) = capsule(shape(&g.bodies(&[FRAC_PI_2, 0.0], None, &p), "rod"));
        assert!(close(side, [1.5, 0.0, 0.0], 1e-15), "{side:?}");
        assert_eq!(
            shape(&up, "torque"),
            &Shape::Arrow {
                origin: [0.0; 3],
                vector: [0.0, -0.2, 0.0]
            }
        );
        assert!(g.bodies(&[0.0], None, &p).is_empty());
    }

    #[test]
    fn cartpole_cart_rides_the_x_axis_and_the_pole_swings_from_it() {
        let g = CartPoleGeometry::default();
        let p = CartPole::DEFAULTS;
        let b = g.bodies(&[0.7, PI, 0.0, 0.0], Some(&[-3.0]), &p);
        match shape(&b, "cart") {
            Shape::Cuboid { center, .. } => assert_eq!(*center, [0.7, 0.0, 0.0]),
            other => panic!("{other:?}"),
        }
        let (from, to, _) = capsule(shape(&b, "pole"));
        assert!(close(from, [0.7, 0.0, 0.0], 0.0) && close(to, [0.7, 0.0, p[2]], 1e-15));
        match shape(&b, "force") {
            Shape::Arrow { vector, .. } => assert!(close(*vector, [-0.3, 0.0, 0.0], 1e-15)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn arm_links_follow_the_forward_kinematics() {
        let arm = Arc::new(UrdfArm::two_link_default());
        let g = ArmGeometry::new(arm.clone());
        let p = arm.defaults().to_vec();
        // q1 = π/2 points link 1 up (+y); q2 = −π/2 turns link 2 back to +x.
        let b = g.bodies(&[FRAC_PI_2, -FRAC_PI_2, 0.0, 0.0], None, &p);
        let names: Vec<&str> = b.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["link1", "link2"]);
        let (a0, a1, r) = capsule(&b[0].shape);
        let (b0, b1, _) = capsule(&b[1].shape);
        assert!(close(a0, [0.0; 3], 1e-15) && close(a1, [0.0, 1.0, 0.0], 1e-15));
        assert!(
            close(b0, a1, 0.0) && close(b1, [1.0, 1.0, 0.0], 1e-15),
            "{b1:?}"
        );
        assert_eq!(r, 0.04);
        assert!(g.bodies(&[0.0], None, &p).is_empty());
    }

    #[test]
    fn the_standing_human_is_upright_and_a_taller_one_longer() {
        use crate::{Squat, SquatFeatures};
        let squat = Arc::new(Squat::new(SquatFeatures::Segmentation));
        let g = SquatGeometry {
            squat: squat.clone(),
        };
        let mut p = squat.defaults();
        let b = g.bodies(&Squat::STANDING, None, &p);
        let names: Vec<&str> = b.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["shank", "thigh", "hat"]);
        // Winter's segment lengths for 1.75 m: 0.246, 0.245 and 0.288 of the height.
        let (_, shoulder, _) = capsule(&b[2].shape);
        let height = (0.246 + 0.245 + 0.288) * 1.75;
        assert!(close(shoulder, [0.0, height, 0.0], 1e-12), "{shoulder:?}");
        p[4] = 1.9; // body_height
        let (_, taller, _) = capsule(&g.bodies(&Squat::STANDING, None, &p)[2].shape);
        assert!((taller[1] - height * 1.9 / 1.75).abs() < 1e-12);
        assert_eq!(g.up(), Axis::Y);
        assert!(g.bodies(&Squat::STANDING, None, &p[..2]).is_empty());
    }

    #[test]
    fn quadrotor_rotors_sit_at_half_the_arm_length() {
        let g = QuadrotorGeometry::default();
        let p = Quadrotor::DEFAULTS;
        let l = p[4];
        let mut x = vec![0.0; 13];
        x[..3].copy_from_slice(&[1.0, 2.0, 3.0]);
        x[6] = 1.0;
        let b = g.bodies(&x, Some(&[1.0, 2.0, 3.0, 4.0]), &p);
        let centre = |name: &str| match shape(&b, name) {
            Shape::Cylinder { center, .. } => *center,
            other => panic!("{other:?}"),
        };
        let want = [
            [1.0 + l / 2.0, 2.0, 3.0],
            [1.0, 2.0 - l / 2.0, 3.0],
            [1.0 - l / 2.0, 2.0, 3.0],
            [1.0, 2.0 + l / 2.0, 3.0],
        ];
        for (i, w) in want.iter().enumerate() {
            assert!(close(centre(&format!("rotor{}", i + 1)), *w, 1e-15));
            match shape(&b, &format!("thrust{}", i + 1)) {
                Shape::Arrow { origin, vector } => {
                    assert!(close(*origin, *w, 1e-15));
                    assert!(close(*vector, [0.0, 0.0, 0.1 * (i + 1) as f64], 1e-15));
                }
                other => panic!("{other:?}"),
            }
        }
        // Rolled by +90° about x: body +y (rotor 4) goes to world +z, thrust to world −y
        // (the model's roll test: the thrust axis tips toward −y).
        let q = quaternion_from_axis_angle(FRAC_PI_2, [1.0, 0.0, 0.0]);
        x[6..10].copy_from_slice(&q);
        let b = g.bodies(&x, Some(&[1.0; 4]), &p);
        match shape(&b, "rotor4") {
            Shape::Cylinder {
                center, rotation, ..
            } => {
                assert!(close(*center, [1.0, 2.0, 3.0 + l / 2.0], 1e-15));
                assert_eq!(*rotation, q);
            }
            other => panic!("{other:?}"),
        }
        match shape(&b, "thrust1") {
            Shape::Arrow { vector, .. } => assert!(close(*vector, [0.0, -0.1, 0.0], 1e-15)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn rocket_body_points_along_body_x_and_the_flame_leaves_the_gimbal() {
        let g = RocketGeometry::default();
        let p = Rocket::DEFAULTS;
        let l = p[4];
        let mut x = vec![0.0; 13];
        x[..3].copy_from_slice(&[5.0, 1.0, -1.0]);
        x[6] = 1.0;
        let b = g.bodies(&x, Some(&[10.0, 0.0, 0.0]), &p);
        let (from, to, radius) = capsule(shape(&b, "body"));
        assert_eq!(radius, 0.05 * l);
        assert!(close(from, [5.0 - l / 2.0 + radius, 1.0, -1.0], 1e-15));
        assert!(close(to, [5.0 + l / 2.0 - radius, 1.0, -1.0], 1e-15));
        match shape(&b, "thrust") {
            Shape::Arrow { origin, vector } => {
                assert!(close(*origin, [5.0 - l / 2.0, 1.0, -1.0], 1e-15));
                // Upward thrust force, so the exhaust arrow points down (−x).
                assert!(close(*vector, [-1.0, 0.0, 0.0], 1e-15));
            }
            other => panic!("{other:?}"),
        }
        // Lying along world +y after a +90° turn about z.
        x[6..10].copy_from_slice(&quaternion_from_axis_angle(FRAC_PI_2, [0.0, 0.0, 1.0]));
        let (from, to, _) = capsule(shape(&g.bodies(&x, None, &p), "body"));
        assert!(
            close(from, [5.0, 1.0 - l / 2.0 + radius, -1.0], 1e-15),
            "{from:?}"
        );
        assert!(close(to, [5.0, 1.0 + l / 2.0 - radius, -1.0], 1e-15));
    }
}
