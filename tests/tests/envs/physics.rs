//! Tests of the environments' `physics` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_core::scene::cross_check;
use oclab_core::scene::{PhysicsChecks, Role, SceneObject, Shape};
use oclab_envs::arm::ArmGeometry;
use oclab_envs::arm::ArmRapier;
use oclab_envs::cartpole::CartPoleGeometry;
use oclab_envs::cartpole::CartPoleRapier;
use oclab_envs::kit::physics::*;
use oclab_envs::kit::rigid_body::quaternion_from_axis_angle;
use oclab_envs::pendulum::PendulumGeometry;
use oclab_envs::pendulum::PendulumRapier;
use oclab_envs::quadrotor::QuadrotorGeometry;
use oclab_envs::quadrotor::QuadrotorRapier;
use oclab_envs::rocket::RocketGeometry;
use oclab_envs::rocket::RocketRapier;
use oclab_envs::UrdfArm;
use oclab_envs::{CartPole, Pendulum, Quadrotor, Rocket};
use oclab_oc::DynModel;
use std::f64::consts::PI;
use std::sync::Arc;

/// `steps` controls of size `m`, entry `f(k, i)`.
fn controls(m: usize, steps: usize, f: impl Fn(usize, usize) -> f64) -> Vec<Vec<f64>> {
    (0..steps)
        .map(|k| (0..m).map(|i| f(k, i)).collect())
        .collect()
}

/// Rapier-vs-model deviation over 1 s (10 held controls of 0.1 s) with rapier steps of
/// 1e-4 s and 2e-4 s; prints both and returns them.
fn deviations(
    name: &str,
    model: &dyn DynModel,
    checks: RapierChecks,
    x0: &[f64],
    u: &[Vec<f64>],
    p: &[f64],
) -> (f64, f64) {
    let at = |step: f64| {
        let mut c = checks.clone();
        c.step = step;
        cross_check(model, &c, x0, u, p, 0.1, None)
            .unwrap()
            .max_state_deviation
    };
    let (fine, coarse) = (at(1e-4), at(2e-4));
    eprintln!(
        "{name}: rapier vs RK4 model over 1 s, max |Δx|: step 1e-4 {fine:.2e}, step 2e-4 {coarse:.2e} (ratio {:.2})",
        coarse / fine
    );
    (fine, coarse)
}

/// The deviation is rapier's first-order integrator error: below `bound` and halving with
/// the step (ratio near 2), so no modelling difference hides behind it. Measured over 1 s
/// with steps of 1e-4 s: pendulum 6.9e-5, cart-pole 6.5e-5, two-link arm 7.7e-5, three-link
/// arm 2.9e-4, quadrotor 2.0e-4, rocket 1.6e-4, each ratio 1.96–2.07; the bounds are about
/// twice that. (A wrong sign, inertia or gravity scale shows up at 1e-2 or more and does not
/// shrink with the step.)
fn assert_first_order(name: &str, (fine, coarse): (f64, f64), bound: f64) {
    assert!(fine < bound, "{name}: deviation {fine:e} ≥ {bound:e}");
    let ratio = coarse / fine;
    assert!((1.7..2.3).contains(&ratio), "{name}: ratio {ratio}");
}

#[test]
fn pendulum_matches_rapier() {
    let p = Pendulum::DEFAULTS;
    let checks = RapierChecks::new(
        Arc::new(PendulumRapier),
        Arc::new(PendulumGeometry::default()),
    );
    let u = controls(1, 10, |k, _| 1.5 * (0.7 * k as f64).sin());
    let d = deviations("pendulum", &Pendulum::new(), checks, &[0.5, 1.0], &u, &p);
    assert_first_order("pendulum", d, 1.5e-4);
}

#[test]
fn cartpole_matches_rapier() {
    let p = CartPole::DEFAULTS;
    let checks = RapierChecks::new(
        Arc::new(CartPoleRapier),
        Arc::new(CartPoleGeometry::default()),
    );
    let u = controls(1, 10, |k, _| 2.0 * (0.5 * k as f64).cos());
    let x0 = [0.0, 0.5, 0.2, -0.3];
    let d = deviations("cart-pole", &CartPole::new(), checks, &x0, &u, &p);
    assert_first_order("cart-pole", d, 1.5e-4);
}

#[test]
fn urdf_arm_matches_rapier_multibody() {
    for (name, arm) in [
        ("two-link arm", UrdfArm::two_link_default()),
        ("three-link arm", UrdfArm::three_link_default()),
    ] {
        let arm = Arc::new(arm);
        let k = arm.dof();
        let mut p = arm.defaults().to_vec();
        *p.last_mut().unwrap() = 10.0; // gravity on: the vertical plane
        let checks = RapierChecks::new(
            Arc::new(ArmRapier(arm.clone())),
            Arc::new(ArmGeometry::new(arm.clone())),
        );
        let u = controls(k, 10, |t, i| (0.4 * t as f64 + i as f64).sin());
        let mut x0 = vec![0.0; 2 * k];
        x0[..k].copy_from_slice(&[-1.2, 0.5, 0.3][..k]);
        x0[k..].copy_from_slice(&[0.2, -0.4, 0.6][..k]);
        let d = deviations(name, arm.as_ref(), checks, &x0, &u, &p);
        assert_first_order(name, d, 6e-4);
    }
}

#[test]
fn quadrotor_matches_rapier_rigid_body() {
    let mut p = Quadrotor::DEFAULTS;
    p[..3].copy_from_slice(&[0.6, 0.8, 1.2]); // unequal inertias: gyroscopic terms matter
    let checks = RapierChecks::new(
        Arc::new(QuadrotorRapier),
        Arc::new(QuadrotorGeometry::default()),
    );
    let q = quaternion_from_axis_angle(0.6, [1.0, -2.0, 0.5]);
    let mut x0 = vec![1.0, -2.0, 3.0, 0.5, -0.3, 0.2];
    x0.extend(q);
    x0.extend([0.4, -0.3, 0.5]);
    let u = controls(4, 10, |k, i| 2.5 + 0.3 * (0.9 * k as f64 + i as f64).sin());
    let d = deviations("quadrotor", &Quadrotor::new(), checks, &x0, &u, &p);
    assert_first_order("quadrotor", d, 4e-4);
}

#[test]
fn rocket_matches_rapier_rigid_body() {
    let p = Rocket::DEFAULTS;
    let checks = RapierChecks::new(Arc::new(RocketRapier), Arc::new(RocketGeometry::default()));
    let q = quaternion_from_axis_angle(0.5, [0.0, 1.0, -1.0]);
    let mut x0 = vec![10.0, -8.0, 5.0, -0.5, 0.3, 0.0];
    x0.extend(q);
    x0.extend([0.2, -0.3, 0.25]);
    let u = controls(3, 10, |k, i| match i {
        0 => 10.0 + (0.5 * k as f64).sin(),
        1 => 0.3 * (0.8 * k as f64).cos(),
        _ => -0.2 * (0.6 * k as f64).sin(),
    });
    let d = deviations("rocket", &Rocket::new(), checks, &x0, &u, &p);
    assert_first_order("rocket", d, 4e-4);
}

#[test]
fn bad_simulation_inputs_are_errors() {
    let checks = RapierChecks::new(
        Arc::new(PendulumRapier),
        Arc::new(PendulumGeometry::default()),
    );
    let p = Pendulum::DEFAULTS;
    let u = vec![vec![0.0]; 3];
    assert!(checks.simulate(&[0.0], &u, &p, 0.1).is_err());
    assert!(checks
        .simulate(&[0.0, 0.0], &[vec![0.0, 1.0]], &p, 0.1)
        .is_err());
    assert!(checks.simulate(&[0.0, f64::NAN], &u, &p, 0.1).is_err());
    assert!(checks.simulate(&[0.0, 0.0], &u, &p, -0.1).is_err());
    assert!(checks.simulate(&[0.0, 0.0], &u, &p[..3], 0.1).is_err());
    let states = checks.simulate(&[0.0, 0.0], &u, &p, 0.1).unwrap();
    assert_eq!(states.len(), 4);
    // At rest hanging down, with no input, it stays put.
    assert!(
        states.iter().flatten().all(|v| v.abs() < 1e-12),
        "{states:?}"
    );
    assert!(checks.clearance(&[vec![0.0]], &p, &[]).is_err());
}

fn object(name: &str, role: Role, center: [f64; 3], half: [f64; 3]) -> SceneObject {
    SceneObject {
        name: name.into(),
        role,
        shape: Shape::Cuboid {
            center,
            half_extents: half,
            rotation: [1.0, 0.0, 0.0, 0.0],
        },
    }
}

#[test]
fn pendulum_tip_clearance_to_a_box_is_exact() {
    let g = PendulumGeometry::default();
    let p = Pendulum::DEFAULTS;
    // Rod tip at z = −1 hanging down, radius 0.05; the box's top face at z = −1.3.
    let floor = object("floor", Role::Obstacle, [0.0, 0.0, -1.5], [0.5, 0.5, 0.2]);
    let states = vec![vec![0.3, 0.0], vec![0.0, 0.0], vec![PI, 0.0]];
    let c = clearance(&g, &states, &p, std::slice::from_ref(&floor)).unwrap();
    eprintln!("pendulum clearance to the box: {:.15}", c.min_clearance);
    assert!((c.min_clearance - 0.25).abs() < 1e-12, "{c:?}");
    assert_eq!((c.first_collision, c.gates_passed), (None, 0));
    // Raised by 0.3 m the box's top is at −1.0: 5 cm of the rod's end sink into it.
    let raised = object("floor", Role::Obstacle, [0.0, 0.0, -1.2], [0.5, 0.5, 0.2]);
    let c = clearance(&g, &states, &p, &[raised]).unwrap();
    assert!((c.min_clearance + 0.05).abs() < 1e-9, "{c:?}");
    assert_eq!(c.first_collision, Some(0));
    // A sphere beside the upright tip and no obstacle at all.
    let ball = SceneObject {
        name: "ball".into(),
        role: Role::Obstacle,
        shape: Shape::Ball {
            center: [1.0, 0.0, 1.0],
            radius: 0.5,
        },
    };
    let c = clearance(&g, &[vec![PI, 0.0]], &p, &[ball]).unwrap();
    assert!((c.min_clearance - 0.45).abs() < 1e-12, "{c:?}");
    let c = clearance(&g, &states, &p, &[]).unwrap();
    assert_eq!(c.min_clearance, f64::INFINITY);
}

#[test]
fn quadrotor_flies_through_a_gate() {
    let g = QuadrotorGeometry::default();
    let p = Quadrotor::DEFAULTS; // l = 0.4: rotors at ±0.2 m, discs of radius 0.08 m
                                 // A gate in the plane x = 0: posts (obstacles) whose inner faces are at y = ±0.9, and
                                 // the opening between them (the gate volume).
    let scene = [
        object(
            "left post",
            Role::Obstacle,
            [0.0, 1.0, 1.5],
            [0.1, 0.1, 1.5],
        ),
        object(
            "right post",
            Role::Obstacle,
            [0.0, -1.0, 1.5],
            [0.1, 0.1, 1.5],
        ),
        object("opening", Role::Gate, [0.0, 0.0, 1.5], [0.05, 0.8, 1.0]),
    ];
    let fly = |y: f64| -> Vec<Vec<f64>> {
        (0..=12)
            .map(|k| {
                let mut x = vec![0.0; 13];
                x[..3].copy_from_slice(&[-3.0 + 0.5 * k as f64, y, 1.5]);
                x[6] = 1.0;
                x
            })
            .collect()
    };
    let c = clearance(&g, &fly(0.0), &p, &scene).unwrap();
    eprintln!("quadrotor through the gate: {c:?}");
    // Rotor 4's disc reaches y = 0.28: 0.62 m from the post.
    assert!((c.min_clearance - 0.62).abs() < 1e-6, "{c:?}");
    assert_eq!((c.first_collision, c.gates_passed), (None, 1));
    // 0.7 m to the side the disc (to y = 0.98) cuts into the left post at x = 0.
    let c = clearance(&g, &fly(0.7), &p, &scene).unwrap();
    assert!((c.min_clearance + 0.08).abs() < 1e-6, "{c:?}");
    // The disc (radius 0.08) reaches the post's face at x = −0.1 between the nodes at
    // x = −0.5 and x = 0: during step 5.
    assert_eq!((c.first_collision, c.gates_passed), (Some(5), 1));
    // Flying above the gate passes nothing and hits nothing.
    let high: Vec<Vec<f64>> = fly(0.0)
        .into_iter()
        .map(|mut x| {
            x[2] = 4.0;
            x
        })
        .collect();
    let c = clearance(&g, &high, &p, &scene).unwrap();
    assert_eq!((c.first_collision, c.gates_passed), (None, 0));
}

#[test]
fn the_path_between_nodes_is_checked() {
    let g = QuadrotorGeometry::default();
    let p = Quadrotor::DEFAULTS; // reaches 0.28 m from its centre
    let level = |x: f64| {
        let mut s = vec![0.0; 13];
        s[..3].copy_from_slice(&[x, 0.0, 1.5]);
        s[6] = 1.0;
        s
    };
    // Two nodes 2 m apart, neither within 0.7 m of x = 0, where a 4 cm thin gate and,
    // behind it, a thin wall stand.
    let states = [level(-1.0), level(1.0)];
    let gate = object("opening", Role::Gate, [0.0, 0.0, 1.5], [0.02, 1.0, 1.0]);
    let c = clearance(&g, &states, &p, std::slice::from_ref(&gate)).unwrap();
    assert_eq!((c.first_collision, c.gates_passed), (None, 1), "{c:?}");
    let wall = object("wall", Role::Obstacle, [0.0, 0.0, 1.5], [0.02, 1.0, 1.0]);
    let c = clearance(&g, &states, &p, &[wall]).unwrap();
    assert_eq!(c.first_collision, Some(0), "{c:?}");
    assert!(c.min_clearance < 0.0, "{c:?}");
    // One node alone is still checked.
    let c = clearance(&g, &states[..1], &p, &[gate]).unwrap();
    assert_eq!((c.first_collision, c.gates_passed), (None, 0), "{c:?}");
}

#[test]
fn rotated_cylinders_and_rocket_capsules_collide_where_expected() {
    let g = RocketGeometry::default();
    let p = Rocket::DEFAULTS; // l = 1: body from x = −0.5 to 0.5 about r, radius 0.05
    let mut x = vec![0.0; 13];
    x[..3].copy_from_slice(&[2.0, 0.0, 0.0]);
    x[6] = 1.0;
    // A landing pad: a cylinder of radius 1, 0.2 m high, its axis along world x (turned
    // from z by −90° about y), top face at x = 1.
    let pad = SceneObject {
        name: "pad".into(),
        role: Role::Obstacle,
        shape: Shape::Cylinder {
            center: [0.9, 0.0, 0.0],
            half_height: 0.1,
            radius: 1.0,
            rotation: quaternion_from_axis_angle(-PI / 2.0, [0.0, 1.0, 0.0]),
        },
    };
    let c = clearance(&g, &[x.clone()], &p, std::slice::from_ref(&pad)).unwrap();
    eprintln!("rocket tail to pad: {c:?}");
    assert!((c.min_clearance - 0.5).abs() < 1e-6, "{c:?}");
    x[0] = 1.4;
    let c = clearance(&g, &[x], &p, &[pad]).unwrap();
    assert!((c.min_clearance + 0.1).abs() < 1e-6, "{c:?}");
    assert_eq!(c.first_collision, Some(0));
}
