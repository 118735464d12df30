//! Tests of the environments' `squat` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::squat::model::*;

/// A smooth joint motion q(t) with its exact derivatives up to the jerk.
fn motion(t: f64) -> [[f64; 3]; 4] {
    let (a, w) = ([0.4, -0.9, 0.7], [1.3, 2.1, 1.7]);
    let mut out = [[0.0; 3]; 4];
    for i in 0..3 {
        let s = (w[i] * t).sin();
        let c = (w[i] * t).cos();
        let base = [std::f64::consts::FRAC_PI_2, 0.0, 0.0][i];
        out[0][i] = base + a[i] * s;
        out[1][i] = a[i] * w[i] * c;
        out[2][i] = -a[i] * w[i] * w[i] * s;
        out[3][i] = -a[i] * w[i].powi(3) * c;
    }
    out
}

fn state(t: f64) -> Vec<f64> {
    let m = motion(t);
    [m[0], m[1], m[2]].concat()
}

/// The shoulder acceleration is the second time derivative of the shoulder's position
/// along a motion (central differences of the forward kinematics).
#[test]
fn shoulder_acceleration_is_the_second_derivative_of_its_position() {
    let squat = Squat::new(SquatFeatures::Prediction);
    let mut p = squat.defaults();
    p[5] = 1.9; // a taller body scales every segment
    let body = squat.body_params(&p);
    let shoulder = |t: f64| squat.body().forward_kinematics(&motion(t)[0], &body)[3];
    let (t, h) = (0.37, 1e-4);
    let a = squat.shoulder_acceleration(&state(t), &p);
    for (axis, got) in a.iter().enumerate() {
        let fd =
            (shoulder(t + h)[axis] - 2.0 * shoulder(t)[axis] + shoulder(t - h)[axis]) / (h * h);
        assert!((got - fd).abs() <= 1e-5 * (1.0 + fd.abs()), "{got} vs {fd}");
    }
}

/// Standing still costs the gravity torques and nothing else; the power feature is
/// Σ(τ_i q̇_i / m)² with the torques of the body's inverse dynamics, which equal the change
/// of the body's energy: Σ τ_i q̇_i = dE/dt.
#[test]
fn torques_do_the_work_that_changes_the_energy() {
    let squat = Squat::new(SquatFeatures::Segmentation);
    let p = squat.defaults();
    let body = squat.body_params(&p);
    let standing = Squat::STANDING;
    let tau = squat.torques(&standing, &p);
    // Upright: every centre of mass is above the ankle, so gravity exerts no torque.
    assert!(tau.iter().all(|t| t.abs() < 1e-9), "{tau:?}");
    let energy = |t: f64| {
        let m = motion(t);
        squat.body().energy(&[m[0], m[1]].concat(), &body)
    };
    let (t, h) = (0.81, 1e-5);
    let x = state(t);
    let work: f64 = squat
        .torques(&x, &p)
        .iter()
        .zip(&x[3..6])
        .map(|(t, v)| t * v)
        .sum();
    let de = (energy(t + h) - energy(t - h)) / (2.0 * h);
    assert!(
        (work - de).abs() <= 1e-6 * (1.0 + de.abs()),
        "{work} vs {de}"
    );
    let phi = squat.features(&x, &motion(t)[3], &p);
    let power: f64 = squat
        .torques(&x, &p)
        .iter()
        .zip(&x[3..6])
        .map(|(t, v)| (t * v / 75.0).powi(2))
        .sum();
    assert!((phi[2] - power).abs() <= 1e-12 * power.max(1.0));
    assert!((phi[0] - x[6..].iter().map(|a| a * a).sum::<f64>()).abs() < 1e-12);
}
