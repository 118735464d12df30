//! Tests of the environments' `quadrotor` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::kit::rigid_body::*;
use oclab_envs::quadrotor::model::*;
use oclab_oc::{finite_diff, solve, DdpOptions, Discretization, DynModel, Problem};
use oclab_oc::{Model, Stage};

fn state(r: [f64; 3], v: [f64; 3], q: [f64; 4], w: [f64; 3]) -> Vec<f64> {
    r.iter().chain(&v).chain(&q).chain(&w).copied().collect()
}

fn simulate(
    model: &Quadrotor,
    disc: &Discretization,
    x0: &[f64],
    u: &[f64],
    p: &[f64],
    steps: usize,
) -> Vec<Vec<f64>> {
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
    let model = Quadrotor::new();
    let p = Quadrotor::DEFAULTS;
    let hover = p[3] * p[11] / 4.0;
    let x0 = state([1.0, -2.0, 3.0], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
    let xs = simulate(
        &model,
        &Discretization::rk4(0.01),
        &x0,
        &[hover; 4],
        &p,
        100,
    );
    let drift = xs
        .iter()
        .flat_map(|x| x.iter().zip(&x0).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max);
    eprintln!("quadrotor hover drift over 100 RK4 steps: {drift:e}");
    assert!(drift < 1e-12, "drift {drift:e}");
}

#[test]
fn rk4_keeps_the_quaternion_unit() {
    let model = Quadrotor::new();
    let q = quaternion_from_axis_angle(0.7, [1.0, 2.0, 3.0]);
    let x0 = state([0.0; 3], [0.0; 3], q, [0.5, -0.3, 0.8]);
    let xs = simulate(
        &model,
        &Discretization::rk4(0.01),
        &x0,
        &[3.0, 2.0, 2.5, 2.8],
        &Quadrotor::DEFAULTS,
        200,
    );
    let worst = xs
        .iter()
        .map(|x| ((x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]).sqrt() - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!("quadrotor max | |q| - 1 | over 200 RK4 steps of 0.01: {worst:e}");
    assert!(worst < 1e-10, "norm drift {worst:e}");
}

#[test]
fn derivatives_match_finite_differences() {
    let model = Quadrotor::new();
    let q = quaternion_from_axis_angle(0.9, [1.0, -2.0, 0.5]);
    let x = state([0.3, -0.2, 1.1], [0.4, -0.5, 0.2], q, [0.3, -0.7, 0.4]);
    let u = [2.1, 3.0, 2.4, 2.7];
    // Unequal inertias so the gyroscopic term is exercised.
    let mut p = Quadrotor::DEFAULTS;
    p[..3].copy_from_slice(&[1.2, 0.9, 1.5]);
    let lam: Vec<f64> = (0..13).map(|i| 0.5 * ((i + 1) as f64).sin()).collect();
    for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
        for (block, err) in
            finite_diff::derivatives(&model, &disc, Stage::default(), &x, &u, &p, &lam)
        {
            eprintln!("quadrotor {:?} {block}: {err:.1e}", disc.integrator);
            assert!(
                err <= 1e-6,
                "{:?} {block}: rel err {err:e}",
                disc.integrator
            );
        }
    }
}

#[test]
fn ddp_solves_the_planning_task() {
    let model = Quadrotor::new();
    let x0 = state([-8.0, -6.0, 9.0], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
    let problem = Problem::new(
        &model,
        Discretization::euler(0.1),
        Quadrotor::DEFAULTS.to_vec(),
        x0,
        35,
    )
    .unwrap();
    let opts = DdpOptions::default();
    let cold = solve(&problem, None, &opts).unwrap();
    let hover = vec![problem.zero_controls()[0].add_scalar(2.5); 35];
    let warm = solve(&problem, Some(&hover), &opts).unwrap();
    for (start, sol) in [("zero", &cold), ("hover", &warm)] {
        eprintln!(
            "quadrotor planning from {start} controls: cost {:.10} iterations {} residual {:e}",
            sol.cost, sol.iterations, sol.pmp_residual
        );
        assert!(sol.pmp_residual <= 1e-9);
    }
    // Both starts (and iLQR) reach the same optimum; the reference does not publish it.
    assert!((cold.cost - warm.cost).abs() < 1e-6);
    assert!(
        (cold.cost - 3122.9994008482).abs() < 1e-6,
        "cost {}",
        cold.cost
    );
}

#[test]
fn roll_torque_and_free_fall_have_the_right_signs() {
    let model = Quadrotor::new();
    let p = Quadrotor::DEFAULTS;
    let x0 = state([0.0; 3], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
    // T4 > T2: rotor 4 sits on +y, so the torque is +x, ω_x grows, the body rotates
    // positively about x (q1 > 0) and its thrust axis tips toward −y.
    let mut dx = vec![0.0; 13];
    Model::dynamics(
        &model,
        Stage::default(),
        &x0,
        &[2.5, 2.0, 2.5, 3.0],
        &p,
        &mut dx,
    );
    assert!((dx[10] - 1.0 * p[4] / 2.0 / p[0]).abs() < 1e-15 && dx[11] == 0.0);
    let xs = simulate(
        &model,
        &Discretization::rk4(0.01),
        &x0,
        &[2.5, 2.0, 2.5, 3.0],
        &p,
        50,
    );
    let last = xs.last().unwrap();
    assert!(
        last[7] > 0.0 && last[4] < 0.0,
        "q1 {} vy {}",
        last[7],
        last[4]
    );
    // Rotors 1 and 3 spin the body about +z.
    Model::dynamics(
        &model,
        Stage::default(),
        &x0,
        &[3.0, 2.0, 3.0, 2.0],
        &p,
        &mut dx,
    );
    assert!(dx[12] > 0.0);
    // Zero thrust: free fall at −g along z (RK4 is exact for constant acceleration).
    let xs = simulate(&model, &Discretization::rk4(0.01), &x0, &[0.0; 4], &p, 100);
    let last = xs.last().unwrap();
    assert!((last[5] + p[11]).abs() < 1e-12 && (last[2] + 0.5 * p[11]).abs() < 1e-12);
}

#[test]
fn torque_free_tumbling_conserves_inertial_angular_momentum() {
    // L_I = C_{I/B} J ω is constant without torque only if the Euler equation's
    // gyroscopic sign and the quaternion kinematics agree with C_{B/I}'s convention.
    let model = Quadrotor::new();
    let mut p = Quadrotor::DEFAULTS;
    p[..3].copy_from_slice(&[1.0, 2.0, 3.0]);
    let q = quaternion_from_axis_angle(0.4, [0.0, 1.0, 1.0]);
    let x0 = state([0.0; 3], [0.0; 3], q, [0.3, 1.0, -0.5]);
    let momentum = |x: &[f64]| {
        let c = dcm_body_from_inertial(&x[6..10]);
        let jw = [p[0] * x[10], p[1] * x[11], p[2] * x[12]];
        (0..3)
            .map(|i| (0..3).map(|k| c[k][i] * jw[k]).sum::<f64>())
            .collect::<Vec<_>>()
    };
    let l0 = momentum(&x0);
    let xs = simulate(&model, &Discretization::rk4(0.01), &x0, &[0.0; 4], &p, 500);
    let worst = xs
        .iter()
        .map(|x| {
            momentum(x)
                .iter()
                .zip(&l0)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    eprintln!("quadrotor torque-free |ΔL_I| over 500 RK4 steps: {worst:e}");
    assert!(worst < 1e-8, "angular momentum drift {worst:e}");
}

#[test]
fn axis_angle_quaternion_is_unit_and_normalizes_the_axis() {
    let q = quaternion_from_axis_angle(1.0, [0.0, 2.0, -2.0]);
    let s = (0.5_f64).sin() / 2.0_f64.sqrt();
    assert!((q[0] - 0.5_f64.cos()).abs() < 1e-15 && q[1] == 0.0);
    assert!((q[2] - s).abs() < 1e-15 && (q[3] + s).abs() < 1e-15);
    assert_eq!(
        Model::info(&Quadrotor::new()).params.len(),
        Quadrotor::DEFAULTS.len()
    );
}

/// The per-axis cost of eq. 4.43: with every axis weighed as its block it is the block cost;
/// each axis weight scales its own square only; its derivatives (the θ-blocks of the new
/// weights included) match finite differences.
#[test]
fn the_per_axis_cost_weighs_each_axis() {
    let (blocks, axes) = (Quadrotor::new(), Quadrotor::per_axis());
    let q = quaternion_from_axis_angle(0.9, [1.0, -2.0, 0.5]);
    let x = state([0.3, -0.2, 1.1], [0.4, -0.5, 0.2], q, [0.3, -0.7, 0.4]);
    let u = [2.1, 3.0, 2.4, 2.7];
    let mut pb = Quadrotor::DEFAULTS;
    pb[6..10].copy_from_slice(&[0.7, 1.3, 2.0, 0.4]);
    let mut pa = Quadrotor::PER_AXIS_DEFAULTS;
    pa[..12].copy_from_slice(&pb);
    for (i, w) in [
        (12, 0.7),
        (13, 0.7),
        (14, 1.3),
        (15, 1.3),
        (16, 0.4),
        (17, 0.4),
    ] {
        pa[i] = w;
    }
    let s = Stage::default();
    let (cb, ca) = (
        DynModel::stage_cost(&blocks, s, &x, &u, &pb),
        DynModel::stage_cost(&axes, s, &x, &u, &pa),
    );
    assert!((cb - ca).abs() <= 1e-14 * cb.abs(), "{cb} against {ca}");
    let fb = DynModel::final_cost(&blocks, &x, &pb);
    assert!((fb - DynModel::final_cost(&axes, &x, &pa)).abs() <= 1e-14 * fb.abs());
    // Each axis weight multiplies its own coordinate's square, in stage and final cost.
    for (index, coordinate) in [
        (6, 0),
        (12, 1),
        (13, 2),
        (7, 3),
        (14, 4),
        (15, 5),
        (9, 10),
        (16, 11),
        (17, 12),
    ] {
        let mut more = pa;
        more[index] += 1.0;
        let grew = DynModel::stage_cost(&axes, s, &x, &u, &more) - ca;
        let want = x[coordinate] * x[coordinate];
        assert!(
            (grew - want).abs() <= 1e-12,
            "{}: {grew} against {want}",
            Quadrotor::PER_AXIS[index]
        );
        let grew_final =
            DynModel::final_cost(&axes, &x, &more) - DynModel::final_cost(&axes, &x, &pa);
        assert!((grew_final - want).abs() <= 1e-12);
    }
    let lam: Vec<f64> = (0..13).map(|i| 0.5 * ((i + 1) as f64).sin()).collect();
    for (block, err) in
        finite_diff::derivatives(&axes, &Discretization::rk4(0.1), s, &x, &u, &pa, &lam)
    {
        assert!(err <= 1e-6, "per-axis {block}: rel err {err:e}");
    }
}
