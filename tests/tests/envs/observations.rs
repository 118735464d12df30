//! Tests of the environments' `observations` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::arm::EndEffector;
use oclab_envs::kit::observations::*;
use oclab_envs::kit::rigid_body::quaternion_from_axis_angle;
use oclab_envs::UrdfArm;
use oclab_envs::{Pendulum, Quadrotor};
use oclab_oc::Observation;
use oclab_oc::{DynObservation, Model};
use std::sync::Arc;

/// Worst `|J − J_fd| / max(1, |J_fd|)` of an observation's Jacobians (x then θ) against
/// central differences with step `h`.
fn jacobian_error(obs: &dyn DynObservation, x: &[f64], p: &[f64], h: f64) -> f64 {
    let jac = obs.jacobian(x, p);
    let mut worst = 0.0_f64;
    let z: Vec<f64> = x.iter().chain(p).copied().collect();
    let n = x.len();
    for j in 0..z.len() {
        let at = |s: f64| {
            let mut zz = z.clone();
            zz[j] += s;
            obs.observe(&zz[..n], &zz[n..])
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);
        for i in 0..fd.len() {
            let exact = if j < n {
                jac.gx[(i, j)]
            } else {
                jac.gp[(i, j - n)]
            };
            worst = worst.max((exact - fd[i]).abs() / fd[i].abs().max(1.0));
        }
    }
    worst
}

#[test]
fn state_components_pick_the_named_states() {
    let info = Quadrotor::new().info().clone();
    let pose = StateComponents::new(&info, &["rx", "ry", "rz", "q0", "q1", "q2", "q3"]).unwrap();
    let x: Vec<f64> = (0..13).map(|i| i as f64).collect();
    let y = DynObservation::observe(&pose, &x, &Quadrotor::DEFAULTS);
    assert_eq!(y.as_slice(), &[0.0, 1.0, 2.0, 6.0, 7.0, 8.0, 9.0]);
    assert!(StateComponents::new(&info, &["nope"]).is_none());
    let angle = StateComponents::new(Pendulum::new().info(), &["q"]).unwrap();
    let jac = angle.jacobian(&[0.3, -1.0], &Pendulum::DEFAULTS);
    assert_eq!(jac.gx.as_slice(), &[1.0, 0.0]);
    assert!(jac.gp.iter().all(|v| *v == 0.0));
    let q = quaternion_from_axis_angle(0.4, [1.0, 2.0, 0.0]);
    let mut x = vec![0.5; 13];
    x[6..10].copy_from_slice(&q);
    assert!(jacobian_error(&pose, &x, &Quadrotor::DEFAULTS, 1e-4) < 1e-12);
}

#[test]
fn end_effector_is_the_tip_and_its_jacobians_match_finite_differences() {
    let arm = Arc::new(UrdfArm::three_link_default());
    let ee = EndEffector { arm: arm.clone() };
    let p = arm.defaults().to_vec();
    let straight = DynObservation::observe(&ee, &[0.0; 6], &p);
    assert!((straight[0] - 2.4).abs() < 1e-15 && straight[1].abs() < 1e-15);
    let x = [0.4, -0.9, 1.3, 0.2, 0.1, -0.3];
    let err = jacobian_error(&ee, &x, &p, 1e-4);
    eprintln!("end-effector Jacobian vs central differences: {err:.1e}");
    assert!(err < 1e-7, "{err:e}");
    let joints = StateComponents::leading(arm.info(), 3);
    assert_eq!(Observation::names(&joints), ["q1", "q2", "q3"]);
}
