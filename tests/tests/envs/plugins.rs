//! Tests of the environments' `plugins` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_core::{Environment, SettingValue, Settings};
use oclab_envs::arm::ArmEnv;
use oclab_envs::cartpole::CartPoleEnv;
use oclab_envs::pendulum::PendulumEnv;
use oclab_envs::quadrotor::QuadrotorEnv;
use oclab_envs::rocket::RocketEnv;

fn envs() -> Vec<Box<dyn Environment>> {
    vec![
        Box::new(PendulumEnv),
        Box::new(CartPoleEnv),
        Box::new(ArmEnv),
        Box::new(QuadrotorEnv),
        Box::new(RocketEnv),
    ]
}

fn settings(env: &dyn Environment, cost: &str, features: &str) -> Settings {
    let mut s = Settings::defaults(&env.options());
    s.0.insert("cost".into(), SettingValue::Text(cost.into()));
    s.0.insert("features".into(), SettingValue::Text(features.into()));
    s
}

#[test]
fn every_environment_has_geometry_physics_and_observations_in_every_cost_family() {
    let observed = |name: &str| -> Vec<&'static str> {
        match name {
            "pendulum" => vec!["angle"],
            "cartpole" => vec!["angle", "configuration"],
            "arm" => vec!["end_effector", "joints"],
            _ => vec!["pose", "position"],
        }
    };
    for env in envs() {
        for (cost, features) in [
            ("weights", "distance"),
            ("features", "distance"),
            ("features", "poly"),
            ("neural", "distance"),
        ] {
            let built = env.build(&settings(env.as_ref(), cost, features)).unwrap();
            let info = built.model.info();
            assert_eq!(info.r(), built.params.len());
            let theta: Vec<f64> = built.params.iter().map(|p| p.default).collect();
            let names: Vec<&str> = built.observations.keys().map(String::as_str).collect();
            assert_eq!(names, observed(env.name()), "{}", env.name());
            let geometry = built.geometry.as_ref().expect("geometry");
            let bodies = geometry.bodies(&built.x0, None, &theta);
            assert!(!bodies.is_empty(), "{} {cost}", env.name());
            for obs in built.observations.values() {
                let jac = obs.jacobian(&built.x0, &theta);
                assert_eq!(jac.y.len(), obs.names().len());
                assert_eq!(jac.gp.ncols(), theta.len());
            }
            let physics = built.physics.as_ref().expect("physics");
            let u = vec![vec![0.0; info.m()]; 2];
            let states = physics.simulate(&built.x0, &u, &theta, 0.01).unwrap();
            assert_eq!(states.len(), 3);
            let c = physics.clearance(&states, &theta, &[]).unwrap();
            assert_eq!(c.gates_passed, 0);
            if cost == "features" {
                assert!(info.params.iter().any(|p| p.starts_with("w_")));
                assert!(info.params.iter().any(|p| p.starts_with("wf_")));
            }
            if cost == "neural" {
                let n = info.n();
                let nn = info.params.iter().filter(|p| p.starts_with("nn_")).count();
                assert_eq!(nn, n * n + 2 * n + 2, "{}", env.name());
            }
            if cost != "weights" {
                assert!(!info.params.iter().any(|p| p == "wu" || p == "wthrust"));
            }
        }
    }
}

#[test]
fn feature_geometry_reads_the_physical_parameters_through_the_map() {
    let built = PendulumEnv
        .build(&settings(&PendulumEnv, "features", "poly"))
        .unwrap();
    let mut theta: Vec<f64> = built.params.iter().map(|p| p.default).collect();
    theta[0] = 2.0; // l, still first
    let bodies = built.geometry.unwrap().bodies(&[0.0, 0.0], None, &theta);
    match &bodies[0].shape {
        oclab_core::scene::Shape::Capsule { to, .. } => assert_eq!(*to, [0.0, 0.0, -2.0]),
        other => panic!("{other:?}"),
    }
    match PendulumEnv.build(&settings(&PendulumEnv, "features", "nope")) {
        Err(e) => assert!(e.contains("unknown feature set `nope`"), "{e}"),
        Ok(_) => panic!("an unknown feature set must be refused"),
    }
}

/// `weights = "per_axis"` gives the quadrotor eq. 4.43's ten weights (and its geometry and
/// physics keep working, the physical parameters in their places); like every option that
/// does not apply, it changes nothing under a cost family that replaces the environment's
/// cost.
#[test]
fn the_quadrotor_weighs_each_axis_on_request() {
    let env = QuadrotorEnv;
    let mut s = settings(&env, "weights", "distance");
    s.0.insert("weights".into(), SettingValue::Text("per_axis".into()));
    let built = env.build(&s).unwrap();
    let names = &built.model.info().params;
    for w in [
        "wr_x", "wr_y", "wr_z", "wv_x", "wv_y", "wv_z", "wq", "ww_x", "ww_y", "ww_z",
    ] {
        assert!(names.iter().any(|n| n == w), "{w} in {names:?}");
    }
    assert!(!names.iter().any(|n| n == "wr"));
    let theta: Vec<f64> = built.params.iter().map(|p| p.default).collect();
    let u = vec![vec![2.5; 4]; 2];
    let physics = built.physics.as_ref().expect("physics");
    assert_eq!(
        physics.simulate(&built.x0, &u, &theta, 0.01).unwrap().len(),
        3
    );
    s.0.insert("cost".into(), SettingValue::Text("features".into()));
    let per_axis = env.build(&s).unwrap().model.info().params.clone();
    s.0.insert("weights".into(), SettingValue::Text("blocks".into()));
    assert_eq!(per_axis, env.build(&s).unwrap().model.info().params);
}
