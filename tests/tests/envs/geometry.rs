//! Tests of the environments' `geometry` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_core::scene::{Axis, Body, Geometry, Shape};
use oclab_envs::arm::ArmGeometry;
use oclab_envs::cartpole::CartPoleGeometry;
use oclab_envs::kit::rigid_body::quaternion_from_axis_angle;
use oclab_envs::pendulum::PendulumGeometry;
use oclab_envs::quadrotor::QuadrotorGeometry;
use oclab_envs::rocket::RocketGeometry;
use oclab_envs::squat::SquatGeometry;
use oclab_envs::UrdfArm;
use oclab_envs::{CartPole, Pendulum, Quadrotor, Rocket};
use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::Arc;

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
    use oclab_envs::{Squat, SquatFeatures};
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
