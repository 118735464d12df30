//! Tests of the environments' `rocket` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::kit::rigid_body::*;
use oclab_envs::rocket::model::*;
use oclab_oc::finite_diff;
use oclab_oc::{solve, DdpOptions, Discretization, DynModel, Problem};
use oclab_oc::{Model, Stage};

fn state(r: [f64; 3], v: [f64; 3], q: [f64; 4], w: [f64; 3]) -> Vec<f64> {
    r.iter().chain(&v).chain(&q).chain(&w).copied().collect()
}

fn simulate(
    disc: &Discretization,
    x0: &[f64],
    u: &[f64],
    p: &[f64],
    steps: usize,
) -> Vec<Vec<f64>> {
    let model = Rocket::new();
    let mut xs = vec![x0.to_vec()];
    for _ in 0..steps {
        let next = model
            .step(disc, Stage::default(), xs.last().unwrap(), u, p)
            .as_slice()
            .to_vec();
        xs.push(next);
    }
    xs
}

#[test]
fn hover_thrust_holds_the_state() {
    let p = Rocket::DEFAULTS;
    let x0 = state([10.0, -8.0, 5.0], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
    let xs = simulate(
        &Discretization::rk4(0.01),
        &x0,
        &[p[3] * p[11], 0.0, 0.0],
        &p,
        100,
    );
    let drift = xs
        .iter()
        .flat_map(|x| x.iter().zip(&x0).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max);
    eprintln!("rocket hover drift over 100 RK4 steps: {drift:e}");
    assert!(drift < 1e-12, "drift {drift:e}");
}

#[test]
fn rk4_keeps_the_quaternion_unit() {
    let q = quaternion_from_axis_angle(1.0, [0.0, 1.0, -1.0]);
    let x0 = state([10.0, -8.0, 5.0], [-0.5, 0.0, 0.0], q, [0.4, -0.6, 0.9]);
    let xs = simulate(
        &Discretization::rk4(0.01),
        &x0,
        &[9.0, 0.7, -0.4],
        &Rocket::DEFAULTS,
        200,
    );
    let worst = xs
        .iter()
        .map(|x| ((x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]).sqrt() - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!("rocket max | |q| - 1 | over 200 RK4 steps of 0.01: {worst:e}");
    assert!(worst < 1e-10, "norm drift {worst:e}");
}

#[test]
fn derivatives_match_finite_differences() {
    let model = Rocket::new();
    let q = quaternion_from_axis_angle(0.8, [0.3, 1.0, -0.6]);
    let x = state([4.0, -2.0, 1.5], [-0.6, 0.3, 0.2], q, [0.2, -0.5, 0.35]);
    let u = [9.5, 0.8, -0.6];
    let lam: Vec<f64> = (0..13).map(|i| 0.5 * ((i + 2) as f64).cos()).collect();
    for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
        for (block, err) in finite_diff::derivatives(
            &model,
            &disc,
            Stage::default(),
            &x,
            &u,
            &Rocket::DEFAULTS,
            &lam,
        ) {
            eprintln!("rocket {:?} {block}: {err:.1e}", disc.integrator);
            assert!(
                err <= 1e-6,
                "{:?} {block}: rel err {err:e}",
                disc.integrator
            );
        }
    }
}

#[test]
fn ddp_solves_the_imitation_demo() {
    let model = Rocket::new();
    let q = quaternion_from_axis_angle(1.0, [0.0, 1.0, -1.0]);
    let x0 = state([10.0, -8.0, 5.0], [-0.5, 0.0, 0.0], q, [0.0; 3]);
    let problem = Problem::new(
        &model,
        Discretization::euler(0.1),
        Rocket::DEFAULTS.to_vec(),
        x0,
        40,
    )
    .unwrap();
    let opts = DdpOptions::default();
    let cold = solve(&problem, None, &opts).unwrap();
    // From hover thrust [m g, 0, 0] instead of zeros.
    let mut hover = problem.zero_controls();
    hover
        .iter_mut()
        .for_each(|u| u[0] = Rocket::DEFAULTS[3] * Rocket::DEFAULTS[11]);
    let warm = solve(&problem, Some(&hover), &opts).unwrap();
    for (start, sol) in [("zero", &cold), ("hover", &warm)] {
        eprintln!(
            "rocket landing from {start} controls: cost {:.10} iterations {} residual {:e}",
            sol.cost, sol.iterations, sol.pmp_residual
        );
        assert!(sol.pmp_residual <= 1e-9);
    }
    // The problem has several local optima: from zero thrust the rocket starts falling and
    // DDP settles on a somersault (nose through −x and back), a worse stationary point
    // than the direct tilt-up found from hover (and from other starts tried).
    assert!(
        warm.cost < cold.cost - 100.0,
        "hover {} zero {}",
        warm.cost,
        cold.cost
    );
    assert!(
        (warm.cost - 4578.2786667065).abs() < 1e-6,
        "cost {}",
        warm.cost
    );
}

#[test]
fn free_fall_and_side_thrust_have_the_right_signs() {
    let model = Rocket::new();
    let p = Rocket::DEFAULTS;
    let x0 = state([10.0, 0.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
    // No thrust: falls at −g along x (up), nothing else moves.
    let xs = simulate(&Discretization::rk4(0.01), &x0, &[0.0; 3], &p, 100);
    let last = xs.last().unwrap();
    assert!((last[3] + p[11]).abs() < 1e-12 && (last[0] - (10.0 - 0.5 * p[11])).abs() < 1e-12);
    assert!(last[1..3]
        .iter()
        .chain(&last[4..6])
        .all(|v| v.abs() < 1e-15));
    // +y thrust at the tail (x = −l/2) pushes the tail toward +y: the nose turns toward −y,
    // a negative rotation about z of rate −(l/2)·Ty/Jz.
    let mut dx = vec![0.0; 13];
    Model::dynamics(
        &model,
        Stage::default(),
        &x0,
        &[10.0, 1.0, 0.0],
        &p,
        &mut dx,
    );
    assert!((dx[12] + p[4] / 2.0 / p[2]).abs() < 1e-15 && dx[10] == 0.0 && dx[11] == 0.0);
    assert!((dx[4] - 1.0 / p[3]).abs() < 1e-15);
    let xs = simulate(&Discretization::rk4(0.01), &x0, &[10.0, 1.0, 0.0], &p, 50);
    let last = xs.last().unwrap();
    let nose = dcm_body_from_inertial(&last[6..10])[0]; // C_{I/B} e_x = first row of C_{B/I}
    assert!(
        last[9] < 0.0 && nose[1] < 0.0,
        "q3 {} nose {:?}",
        last[9],
        nose
    );
    // Tilt is zero upright and 1 lying flat.
    let flat = quaternion_from_axis_angle(std::f64::consts::FRAC_PI_2, [0.0, 0.0, 1.0]);
    let xf = state([0.0; 3], [0.0; 3], flat, [0.0; 3]);
    let base = Model::final_cost(&model, &x0, &p);
    let tilted = Model::final_cost(
        &model,
        &state([10.0, 0.0, 0.0], [0.0; 3], flat, [0.0; 3]),
        &p,
    );
    assert!(
        (tilted - base - p[7]).abs() < 1e-12
            && (Model::final_cost(&model, &xf, &p) - p[7]).abs() < 1e-12
    );
}
