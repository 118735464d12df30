//! What the environments' geometries (their bodies placed from a state, for rerun recordings
//! and the collision checks of [`crate::physics`]) are built from, and their conventions:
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

use crate::rigid_body::dcm_body_from_inertial;
use oclab_core::scene::{Body, Shape};

/// Length of an input arrow per unit of force [m/N] (or of torque [m/(N·m)]).
pub const ARROW_SCALE: f64 = 0.1;

/// The identity rotation.
pub const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

/// A named body.
pub fn body(name: &str, shape: Shape) -> Body {
    Body {
        name: name.to_string(),
        shape,
    }
}

/// `a + b`.
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `s a`.
pub fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|v| v * s)
}

/// `‖q‖ = 1` version of a state quaternion (identity if it is zero or not finite).
pub fn unit_quaternion(q: &[f64]) -> [f64; 4] {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_finite() && norm > 0.0 {
        [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]
    } else {
        IDENTITY
    }
}

/// World coordinates `C_{I/B}(q) v` of a body vector `v` (q unit, scalar first).
pub fn body_to_world(q: &[f64; 4], v: [f64; 3]) -> [f64; 3] {
    let c = dcm_body_from_inertial(q);
    [0, 1, 2].map(|i| c[0][i] * v[0] + c[1][i] * v[1] + c[2][i] * v[2])
}

/// Tip of a rod of length `l` hinged at `pivot` in the x–z plane at angle `q` from hanging
/// down (positive `q` swings the tip toward +x: a rotation about −y).
pub fn rod_tip(pivot: [f64; 3], q: f64, l: f64) -> [f64; 3] {
    add(pivot, [l * q.sin(), 0.0, -l * q.cos()])
}
