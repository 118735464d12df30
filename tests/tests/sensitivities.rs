//! PDP's three sensitivity kinds against central finite differences taken through the solver
//! or the rollout, and the Riccati solution against a dense solve of the differential PMP.

use nalgebra::DVector;
use oclab_envs::kit::rigid_body::quaternion_from_axis_angle;
use oclab_envs::{ArmClosedForm, CartPole, Pendulum, Quadrotor, Rocket, UrdfArm};
use oclab_oc::{
    closed_loop_sensitivity, finite_diff, optimal_sensitivity, rollout_sensitivity, solve,
    solve_for_sensitivity, solve_for_sensitivity_near, AuxiliarySystem, DdpOptions, Discretization,
    DynModel, Hessian, Model, ModelInfo, Policy, Problem, Scalar, Sensitivity, Stage, Trajectory,
    NEAR_ITERATIONS,
};
use std::f64::consts::FRAC_PI_2;

/// The pendulum with cost weights that switch at stage `switch`: θ = (l, m, d, wq, wdq, wu, wq2,
/// wdq2, g); stages from `switch` on, and the final cost, weigh with (wq2, wdq2).
struct PhasedPendulum {
    inner: Pendulum,
    info: ModelInfo,
    switch: usize,
}

impl PhasedPendulum {
    const DEFAULTS: [f64; 9] = [1.0, 1.0, 0.05, 10.0, 1.0, 0.1, 2.0, 5.0, 10.0];

    fn new(switch: usize) -> Self {
        let inner = Pendulum::new();
        let info = ModelInfo::new(
            &["q", "dq"],
            &["u"],
            &["l", "m", "d", "wq", "wdq", "wu", "wq2", "wdq2", "g"],
        );
        Self {
            inner,
            info,
            switch,
        }
    }

    /// The pendulum's θ of phase 1 (`late = false`) or 2.
    fn phase<D: Scalar>(p: &[D], late: bool) -> [D; 7] {
        let (wq, wdq) = if late { (p[6], p[7]) } else { (p[3], p[4]) };
        [p[0], p[1], p[2], wq, wdq, p[5], p[8]]
    }
}

impl Model for PhasedPendulum {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        Model::dynamics(&self.inner, s, x, u, &Self::phase(p, false), dxdt)
    }
    fn stage_cost<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        let late = s.index >= self.switch;
        Model::stage_cost(&self.inner, s, x, u, &Self::phase(p, late))
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        Model::final_cost(&self.inner, x, &Self::phase(p, true))
    }
}

/// The pendulum re-timed by the warp `t = β1 τ + β2 τ²` (thesis eq. 4.12): `dx/dτ = v(τ) f(x, u)`
/// and stage cost `v(τ) c(x, u)` with `v = β1 + 2 β2 τ`; θ = (l, m, d, wq, wdq, wu, β1, β2, g).
struct WarpedPendulum {
    inner: Pendulum,
    info: ModelInfo,
}

impl WarpedPendulum {
    const DEFAULTS: [f64; 9] = [1.0, 1.0, 0.05, 10.0, 1.0, 0.1, 1.0, 0.1, 10.0];

    fn new() -> Self {
        let info = ModelInfo::new(
            &["q", "dq"],
            &["u"],
            &["l", "m", "d", "wq", "wdq", "wu", "b1", "b2", "g"],
        );
        Self {
            inner: Pendulum::new(),
            info,
        }
    }

    fn pendulum<D: Scalar>(p: &[D]) -> [D; 7] {
        [p[0], p[1], p[2], p[3], p[4], p[5], p[8]]
    }

    fn rate<D: Scalar>(s: Stage, p: &[D]) -> D {
        p[6] + p[7] * (2.0 * s.time)
    }
}

impl Model for WarpedPendulum {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        Model::dynamics(&self.inner, s, x, u, &Self::pendulum(p), dxdt);
        let v = Self::rate(s, p);
        for d in dxdt.iter_mut() {
            *d *= v;
        }
    }
    fn stage_cost<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        Self::rate(s, p) * Model::stage_cost(&self.inner, s, x, u, &Self::pendulum(p))
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        Model::final_cost(&self.inner, x, &Self::pendulum(p))
    }
}

struct Case {
    model: Box<dyn DynModel>,
    params: Vec<f64>,
    x0: Vec<f64>,
    horizon: usize,
    /// Initial control guess of the nominal solve (`None`: zeros).
    hover: Option<Vec<f64>>,
}

fn case(model: Box<dyn DynModel>, params: &[f64], x0: Vec<f64>, horizon: usize) -> Case {
    Case {
        model,
        params: params.to_vec(),
        x0,
        horizon,
        hover: None,
    }
}

fn cases() -> Vec<(&'static str, Case)> {
    let arm = -FRAC_PI_2;
    let mut quad_x0 = vec![0.0; 13];
    quad_x0[..3].copy_from_slice(&[-2.0, -1.5, 2.0]);
    quad_x0[6..10].copy_from_slice(&quaternion_from_axis_angle(0.3, [1.0, -1.0, 0.5]));
    let mut rocket_x0 = vec![0.0; 13];
    rocket_x0[..6].copy_from_slice(&[4.0, -2.0, 1.5, -0.5, 0.0, 0.0]);
    rocket_x0[6..10].copy_from_slice(&quaternion_from_axis_angle(0.5, [0.0, 1.0, -1.0]));
    let urdf = UrdfArm::two_link_default();
    let urdf_params = urdf.defaults().to_vec();
    vec![
        (
            "pendulum",
            case(
                Box::new(Pendulum::new()),
                &Pendulum::DEFAULTS,
                vec![0.3, 0.0],
                20,
            ),
        ),
        (
            "cartpole",
            case(
                Box::new(CartPole::new()),
                &CartPole::DEFAULTS,
                vec![0.0, 0.25, 0.0, 0.0],
                30,
            ),
        ),
        (
            "arm (closed form)",
            case(
                Box::new(ArmClosedForm::new()),
                &ArmClosedForm::DEFAULTS,
                vec![arm, 0.0, 0.0, 0.0],
                35,
            ),
        ),
        (
            "arm (URDF)",
            case(Box::new(urdf), &urdf_params, vec![arm, 0.0, 0.0, 0.0], 35),
        ),
        (
            "quadrotor",
            Case {
                hover: Some(vec![2.5; 4]),
                ..case(
                    Box::new(Quadrotor::new()),
                    &Quadrotor::DEFAULTS,
                    quad_x0,
                    20,
                )
            },
        ),
        (
            "rocket",
            Case {
                hover: Some(vec![10.0, 0.0, 0.0]),
                ..case(Box::new(Rocket::new()), &Rocket::DEFAULTS, rocket_x0, 20)
            },
        ),
        (
            "pendulum, weights switching at stage 8",
            case(
                Box::new(PhasedPendulum::new(8)),
                &PhasedPendulum::DEFAULTS,
                vec![0.3, 0.0],
                20,
            ),
        ),
        (
            "pendulum, time-warped",
            case(
                Box::new(WarpedPendulum::new()),
                &WarpedPendulum::DEFAULTS,
                vec![0.3, 0.0],
                20,
            ),
        ),
    ]
}

#[test]
fn stage_varying_models_have_exact_derivatives_at_every_stage() {
    let phased = PhasedPendulum::new(8);
    let warped = WarpedPendulum::new();
    let models: [(&dyn DynModel, &[f64]); 2] = [
        (&phased, &PhasedPendulum::DEFAULTS),
        (&warped, &WarpedPendulum::DEFAULTS),
    ];
    let (x, u, lam) = ([0.7, -0.4], [0.9], [0.3, -1.2]);
    for (model, p) in models {
        for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
            for t in [0, 7, 8, 19] {
                let s = disc.stage(t);
                for (block, err) in finite_diff::derivatives(model, &disc, s, &x, &u, p, &lam) {
                    assert!(
                        err < 1e-7,
                        "{:?} stage {t} {block}: {err:e}",
                        disc.integrator
                    );
                }
            }
        }
    }
    // The stage changes what is differentiated: the phased cost's c_x at stages 7 and 8 differ
    // (weights 10 and 2 on q), the warped dynamics' F at stages 0 and 19 (rates 1 and 1.38).
    let disc = Discretization::euler(0.1);
    let at =
        |m: &dyn DynModel, p: &[f64], t| m.stage_jacobian(&disc, disc.stage(t), &x, &u, p, &[]);
    let (a, b) = (
        at(&phased, &PhasedPendulum::DEFAULTS, 7),
        at(&phased, &PhasedPendulum::DEFAULTS, 8),
    );
    assert!(
        (a.cx[0] / b.cx[0] - 5.0).abs() < 1e-12,
        "{} {}",
        a.cx[0],
        b.cx[0]
    );
    let (a, b) = (
        at(&warped, &WarpedPendulum::DEFAULTS, 0),
        at(&warped, &WarpedPendulum::DEFAULTS, 19),
    );
    let ratio = (b.fx[(0, 1)]) / (a.fx[(0, 1)]);
    assert!((ratio - 1.38).abs() < 1e-12, "{ratio}");
}

/// The case's initial control guess for every step.
fn guess(c: &Case, horizon: usize) -> Option<Vec<DVector<f64>>> {
    c.hover
        .as_ref()
        .map(|h| vec![DVector::from_column_slice(h); horizon])
}

fn tight() -> DdpOptions {
    DdpOptions {
        tolerance: 1e-12,
        ..DdpOptions::default()
    }
}

fn flatten(traj: &Trajectory) -> DVector<f64> {
    let v: Vec<f64> = traj
        .x
        .iter()
        .chain(&traj.u)
        .flat_map(|v| v.iter().copied())
        .collect();
    DVector::from_vec(v)
}

fn flatten_column(s: &Sensitivity, j: usize) -> DVector<f64> {
    let v: Vec<f64> =
        s.dx.iter()
            .chain(&s.du)
            .flat_map(|m| m.column(j).iter().copied().collect::<Vec<_>>())
            .collect();
    DVector::from_vec(v)
}

/// Relative error of every parameter column of `sens` against central differences of `traj_at`.
fn worst_column_error(
    sens: &Sensitivity,
    params: &[f64],
    wrt: &[usize],
    traj_at: impl Fn(&[f64]) -> Trajectory,
) -> f64 {
    let mut worst: f64 = 0.0;
    for (j, &i) in wrt.iter().enumerate() {
        let h = 1e-5 * params[i].abs().max(1.0);
        let (mut plus, mut minus) = (params.to_vec(), params.to_vec());
        plus[i] += h;
        minus[i] -= h;
        let fd = (flatten(&traj_at(&plus)) - flatten(&traj_at(&minus))) / (2.0 * h);
        let exact = flatten_column(sens, j);
        let err = (&exact - &fd).norm() / fd.norm().max(1e-8);
        worst = worst.max(err);
    }
    worst
}

#[test]
fn optimal_trajectory_gradient_matches_finite_differences() {
    for (name, c) in cases() {
        let disc = Discretization::euler(0.1);
        let problem = Problem::new(
            c.model.as_ref(),
            disc,
            c.params.clone(),
            c.x0.clone(),
            c.horizon,
        )
        .unwrap();
        let sol = solve(&problem, guess(&c, c.horizon).as_deref(), &tight()).unwrap();
        // Every parameter but gravity (zero for the arm, fixed by convention elsewhere).
        let wrt: Vec<usize> = (0..c.params.len() - 1).collect();
        let sens = optimal_sensitivity(&problem, &sol, &wrt).unwrap();
        let err = worst_column_error(&sens, &c.params, &wrt, |p| {
            let pr =
                Problem::new(c.model.as_ref(), disc, p.to_vec(), c.x0.clone(), c.horizon).unwrap();
            solve(&pr, Some(&sol.traj.u), &tight()).unwrap().traj
        });
        eprintln!("{name}: IOC sensitivity relative error {err:.2e}");
        assert!(err <= 1e-5, "{name}: {err}");
    }
}

#[test]
fn rollout_gradient_matches_finite_differences() {
    for (name, c) in cases() {
        let disc = Discretization::rk4(0.05);
        let m = c.model.info().m();
        let controls: Vec<DVector<f64>> = (0..c.horizon)
            .map(|t| DVector::from_fn(m, |i, _| ((t * (i + 2)) as f64 * 0.7).sin() * 2.0))
            .collect();
        let wrt: Vec<usize> = (0..c.params.len()).collect();
        let problem = Problem::new(
            c.model.as_ref(),
            disc,
            c.params.clone(),
            c.x0.clone(),
            c.horizon,
        )
        .unwrap();
        let (_, sens) = rollout_sensitivity(&problem, &controls, &wrt).unwrap();
        let err = worst_column_error(&sens, &c.params, &wrt, |p| {
            let pr =
                Problem::new(c.model.as_ref(), disc, p.to_vec(), c.x0.clone(), c.horizon).unwrap();
            pr.rollout(&controls).unwrap()
        });
        eprintln!("{name}: SysID sensitivity relative error {err:.2e}");
        assert!(err <= 1e-7, "{name}: {err}");
    }
}

/// `u = tanh(W x + b)·s` per control: small, nonlinear, state dependent.
struct TanhPolicy {
    n: usize,
    m: usize,
}

impl Policy for TanhPolicy {
    fn state_dim(&self) -> usize {
        self.n
    }
    fn control_dim(&self) -> usize {
        self.m
    }
    fn param_count(&self) -> usize {
        self.m * (self.n + 1)
    }
    fn control<D: Scalar>(&self, _t: usize, x: &[D], th: &[D], u: &mut [D]) {
        for i in 0..self.m {
            let row = &th[i * (self.n + 1)..(i + 1) * (self.n + 1)];
            let mut a = row[self.n];
            for j in 0..self.n {
                a += row[j] * x[j];
            }
            u[i] = a.tanh() * 3.0;
        }
    }
}

#[test]
fn closed_loop_gradient_matches_finite_differences() {
    for (name, c) in cases() {
        let info = c.model.info().clone();
        let policy = TanhPolicy {
            n: info.n(),
            m: info.m(),
        };
        let theta: Vec<f64> = (0..policy.param_count())
            .map(|k| ((k as f64) * 1.3).sin() * 0.5)
            .collect();
        let problem = Problem::new(
            c.model.as_ref(),
            Discretization::euler(0.05),
            c.params.clone(),
            c.x0.clone(),
            c.horizon,
        )
        .unwrap();
        let roll = closed_loop_sensitivity(&problem, &policy, &theta).unwrap();
        let wrt: Vec<usize> = (0..theta.len()).collect();
        let err = worst_column_error(&roll.sensitivity, &theta, &wrt, |th| {
            closed_loop_sensitivity(&problem, &policy, th).unwrap().traj
        });
        // The cost gradient too.
        let mut fd = DVector::zeros(theta.len());
        for k in 0..theta.len() {
            let h = 1e-6;
            let (mut a, mut b) = (theta.clone(), theta.clone());
            a[k] += h;
            b[k] -= h;
            fd[k] = (closed_loop_sensitivity(&problem, &policy, &a).unwrap().cost
                - closed_loop_sensitivity(&problem, &policy, &b).unwrap().cost)
                / (2.0 * h);
        }
        let gerr = (&roll.gradient - &fd).norm() / fd.norm();
        eprintln!(
            "{name}: closed-loop sensitivity error {err:.2e}, cost gradient error {gerr:.2e}"
        );
        assert!(err <= 1e-7 && gerr <= 1e-6, "{name}: {err} {gerr}");
    }
}

#[test]
fn riccati_equals_dense_differential_pmp_solve() {
    for (name, c) in cases() {
        let horizon = 8;
        let problem = Problem::new(
            c.model.as_ref(),
            Discretization::euler(0.1),
            c.params.clone(),
            c.x0.clone(),
            horizon,
        )
        .unwrap();
        let sol = solve(&problem, guess(&c, horizon).as_deref(), &tight()).unwrap();
        let wrt: Vec<usize> = (0..c.params.len()).collect();
        let aux = AuxiliarySystem::along(&problem, &sol, &wrt).unwrap();
        let riccati = aux.solve().unwrap();
        let dense = aux.solve_dense().unwrap();
        let mut worst: f64 = 0.0;
        for j in 0..wrt.len() {
            let (a, b) = (flatten_column(&riccati, j), flatten_column(&dense, j));
            worst = worst.max((&a - &b).amax() / (1.0 + b.amax()));
        }
        eprintln!("{name}: Riccati vs dense {worst:.1e}");
        assert!(worst <= 1e-10, "{name}: {worst}");
    }
}

/// `Solved::sensitivity` (from the solver's own last expansion; for iLQR the dynamics
/// Hessians are added after convergence) equals `optimal_sensitivity` (a fresh expansion), and
/// the sensitivity's prediction of the optimal controls after a parameter step,
/// `u + (∂u/∂θ)Δθ`, is second-order accurate: its error falls about 4× when the step halves,
/// while that of the unmoved controls falls 2×.
#[test]
fn solved_sensitivity_reuses_the_expansion_and_predicts_the_next_optimum() {
    for (name, c) in cases() {
        let disc = Discretization::euler(0.1);
        let at = |p: &[f64]| {
            Problem::new(c.model.as_ref(), disc, p.to_vec(), c.x0.clone(), c.horizon).unwrap()
        };
        let problem = at(&c.params);
        let wrt: Vec<usize> = (0..c.params.len() - 1).collect();
        let hessians = [Hessian::Exact, Hessian::GaussNewton];
        for hessian in if name == "cartpole" {
            &hessians[..]
        } else {
            &hessians[..1]
        } {
            let opts = DdpOptions {
                hessian: *hessian,
                ..tight()
            };
            let solved =
                solve_for_sensitivity(&problem, guess(&c, c.horizon).as_deref(), &opts).unwrap();
            // Column by column, relative to the fresh one's size.
            let same = |reused: &Sensitivity, fresh: &Sensitivity, what: &str| {
                for j in 0..wrt.len() {
                    let (a, b) = (flatten_column(reused, j), flatten_column(fresh, j));
                    let gap = (&a - &b).amax() / (1.0 + b.amax());
                    assert!(gap <= 1e-12, "{name} ({what}), column {j}: {gap:e}");
                }
            };
            let reused = solved.sensitivity(&wrt).unwrap();
            let fresh = optimal_sensitivity(&problem, &solved.solution, &wrt).unwrap();
            same(&reused, &fresh, &format!("{hessian:?}"));
            if *hessian != Hessian::Exact {
                continue;
            }
            // A warm solve of a nearby problem from this solution and its curvature makes
            // the θ-blocks beside its last (exact) expansion: the same sensitivity again.
            // From the first-order prediction, as a learning loop starts it.
            let (first, curvature) = solved.into_parts();
            let mut p = c.params.clone();
            let mut step = DVector::zeros(wrt.len());
            step[0] = 1e-3 * p[wrt[0]].abs().max(1.0);
            p[wrt[0]] += step[0];
            let nearby = at(&p);
            let predicted = reused.predict_controls(&first.traj.u, &step);
            let near =
                solve_for_sensitivity_near(&nearby, Some(&predicted), curvature, &opts, &wrt)
                    .unwrap();
            assert!(
                near.solution.iterations < NEAR_ITERATIONS,
                "{name}: the borrowed curvature served"
            );
            let fresh = optimal_sensitivity(&nearby, &near.solution, &wrt).unwrap();
            same(&near.sensitivity(&wrt).unwrap(), &fresh, "near");
        }
        let sol = solve(&problem, guess(&c, c.horizon).as_deref(), &tight()).unwrap();
        let sens = optimal_sensitivity(&problem, &sol, &wrt).unwrap();
        let direction = DVector::from_iterator(
            wrt.len(),
            wrt.iter()
                .map(|&i| if i % 2 == 0 { 1e-3 } else { -1e-3 } * c.params[i].abs().max(1.0)),
        );
        let errors = |h: f64| {
            let step = &direction * h;
            let mut p = c.params.clone();
            for (j, &i) in wrt.iter().enumerate() {
                p[i] += step[j];
            }
            let next = solve(&at(&p), Some(&sol.traj.u), &tight()).unwrap().traj.u;
            let gap = |u: &[DVector<f64>]| {
                u.iter()
                    .zip(&next)
                    .map(|(a, b)| (a - b).amax())
                    .fold(0.0, f64::max)
            };
            (
                gap(&sens.predict_controls(&sol.traj.u, &step)),
                gap(&sol.traj.u),
            )
        };
        let ((pred1, last1), (pred2, last2)) = (errors(1.0), errors(0.5));
        eprintln!(
            "{name}: prediction error {pred1:.2e} → {pred2:.2e}, unmoved {last1:.2e} → {last2:.2e}"
        );
        assert!(
            (3.0..=5.0).contains(&(pred1 / pred2)),
            "{name}: {pred1:e} → {pred2:e}"
        );
        assert!(
            (1.7..=2.3).contains(&(last1 / last2)),
            "{name}: {last1:e} → {last2:e}"
        );
        assert!(pred1 < 0.1 * last1, "{name}: {pred1:e} vs {last1:e}");
    }
}
