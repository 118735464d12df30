//! Tests of the environments' `lqr` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::lqr::model::*;
use oclab_oc::{solve, DdpOptions, Discretization, Problem};

/// E1's trajectory (spec ch. 2 §4.1, checked there against the exact Riccati recursion):
/// DDP solves the LQ problem exactly, and its last control is 0 (x_{T+1} is free).
#[test]
fn lqr_reproduces_the_chapter_2_trajectory() {
    let model = Lqr::new();
    let problem = Problem::new(
        &model,
        Discretization::euler(1.0),
        Lqr::DEFAULTS.to_vec(),
        Lqr::X0.to_vec(),
        Lqr::HORIZON,
    )
    .unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    let (x, u) = (&sol.traj.x, &sol.traj.u);
    let close = |got: f64, want: f64| (got - want).abs() <= 1e-7;
    assert!(
        close(x[1][0], -3.91083852) && close(x[1][1], -1.73251555),
        "{:?}",
        x[1]
    );
    assert!(
        close(x[2][0], 3.08646935) && close(x[2][1], 0.99192360),
        "{:?}",
        x[2]
    );
    assert!(close(u[0][0], 0.08916148) && close(u[1][0], 0.90814638));
    assert!(
        close(x[51][0], -0.00878296) && close(x[51][1], -0.00073591),
        "{:?}",
        x[51]
    );
    assert!(u[50][0].abs() <= 1e-12, "u_T = {}", u[50][0]);
    assert!(sol.pmp_residual <= 1e-9);
}

/// E4 (spec ch. 2 §4.4): far from the end of a long horizon the optimal control is the
/// infinite-horizon feedback `u = −K x` with the DARE gain K = [0.14723743, 0.19181733].
#[test]
fn lqr_early_controls_follow_the_infinite_horizon_gain() {
    let model = Lqr::new();
    let problem = Problem::new(
        &model,
        Discretization::euler(1.0),
        Lqr::DEFAULTS.to_vec(),
        Lqr::X0.to_vec(),
        200,
    )
    .unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    // Least squares for K over the first 20 steps (u_k = −K x_k): the 2×2 normal equations.
    let (mut a, mut b) = ([[0.0; 2]; 2], [0.0; 2]);
    for t in 0..20 {
        let (x, u) = (&sol.traj.x[t], -sol.traj.u[t][0]);
        for i in 0..2 {
            b[i] += x[i] * u;
            for j in 0..2 {
                a[i][j] += x[i] * x[j];
            }
        }
    }
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    let k = [
        (a[1][1] * b[0] - a[0][1] * b[1]) / det,
        (a[0][0] * b[1] - a[1][0] * b[0]) / det,
    ];
    assert!(
        (k[0] - 0.14723743).abs() <= 1e-7 && (k[1] - 0.19181733).abs() <= 1e-7,
        "K = {k:?}"
    );
}
