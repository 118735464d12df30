//! Proof that the inner Riccati loops allocate nothing beyond their per-solve workspaces: a
//! counting global allocator (per thread, so parallel tests do not interfere) around the DDP
//! backward pass, the line search and the auxiliary-system sweep.

use crate::aux::{AuxiliarySystem, RiccatiWorkspace};
use crate::ddp::{self, DdpOptions, Hessian};
use crate::derivs::ExpansionOrder;
use crate::discretize::Discretization;
use crate::model::{Model, ModelInfo, Scalar, Stage};
use crate::problem::Problem;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations<R>(f: impl FnOnce() -> R) -> (usize, R) {
    let before = ALLOCATIONS.with(|c| c.get());
    let r = f();
    (ALLOCATIONS.with(|c| c.get()) - before, r)
}

/// A damped pendulum swing-up with one or two controls (two: `Q_uu` is a matrix, and the
/// backward pass takes its dynamic-size path; one: a static-size instance).
pub(crate) struct Pendulum {
    info: ModelInfo,
}

impl Model for Pendulum {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        dxdt[0] = x[1];
        let second = u.get(1).map_or(D::from(0.0), |&v| v * 0.5);
        dxdt[1] = (u[0] + second - p[0] * 10.0 * x[0].sin() - p[1] * x[1]) / p[0];
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        let effort = u.iter().fold(D::from(0.0), |acc, &v| acc + v * v);
        self.final_cost(x, p) + effort * 0.01
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let dq = x[0] - std::f64::consts::PI;
        p[2] * dq * dq + x[1] * x[1]
    }
}

pub(crate) fn problem(model: &Pendulum, horizon: usize) -> Problem<'_> {
    Problem::new(
        model,
        Discretization::euler(0.1),
        vec![1.0, 0.1, 10.0],
        vec![0.0, 0.0],
        horizon,
    )
    .unwrap()
}

pub(crate) fn model() -> Pendulum {
    model_with_controls(2)
}

fn model_with_controls(m: usize) -> Pendulum {
    Pendulum {
        info: ModelInfo::new(&["q", "dq"], &["u1", "u2"][..m], &["m", "damping", "wq"]),
    }
}

#[test]
fn ddp_backward_pass_and_line_search_allocate_nothing() {
    for (model, horizon) in [(model(), 10), (model(), 40), (model_with_controls(1), 10)] {
        let problem = problem(&model, horizon);
        let traj = problem.rollout(&problem.zero_controls()).unwrap();
        let cost = problem.cost(&traj);
        let mut ws = ddp::Workspace::new(&problem, None);
        let (x, u, p) = (&traj.x, &traj.u, &problem.params);
        let (expand, ()) = allocations(|| {
            problem.model.stage_expansions(
                &problem.disc,
                x,
                u,
                p,
                ExpansionOrder::Exact,
                &mut ws.exp,
            )
        });
        assert!(
            expand <= 1,
            "expansion allocated {expand} times (T = {horizon})"
        );
        let fin = problem.model.final_derivs(x[horizon].as_slice(), p, &[]);
        for hessian in [Hessian::Exact, Hessian::GaussNewton] {
            let (count, ok) = allocations(|| {
                ddp::backward(&problem, &traj, &fin.hx, &fin.hxx, 1e-6, hessian, &mut ws)
            });
            assert!(ok, "{hessian:?} backward pass failed");
            assert_eq!(
                count,
                0,
                "{hessian:?} backward pass allocated (T = {horizon}, m = {})",
                problem.model.info().m()
            );
            let (count, step) =
                allocations(|| ddp::line_search(&problem, &traj, cost, 1e-6, &mut ws));
            assert!(step.is_some(), "line search found no step");
            assert_eq!(count, 0, "line search allocated (T = {horizon})");
        }
    }
}

#[test]
fn bounded_backward_pass_and_line_search_allocate_nothing() {
    for m in [2, 1] {
        bounded_allocations(m);
    }
}

fn bounded_allocations(m: usize) {
    let model = model_with_controls(m);
    let problem = problem(&model, 20)
        .with_bounds(vec![-0.5; m], vec![0.5; m])
        .unwrap();
    let traj = problem.rollout(&problem.zero_controls()).unwrap();
    let mut ws = ddp::Workspace::new(&problem, None);
    let (x, u, p) = (&traj.x, &traj.u, &problem.params);
    problem
        .model
        .stage_expansions(&problem.disc, x, u, p, ExpansionOrder::Exact, &mut ws.exp);
    let fin = problem.model.final_derivs(x[20].as_slice(), p, &[]);
    for hessian in [Hessian::Exact, Hessian::GaussNewton] {
        let (count, ok) = allocations(|| {
            ddp::backward(&problem, &traj, &fin.hx, &fin.hxx, 1e-6, hessian, &mut ws)
        });
        assert!(ok, "{hessian:?} backward pass failed");
        assert_eq!(
            count, 0,
            "{hessian:?} bounded backward pass allocated (m = {m})"
        );
        let clamped =
            ws.k.iter()
                .flat_map(|k| k.iter())
                .filter(|v| v.abs() >= 0.5 - 1e-12);
        assert!(clamped.count() > 0, "the bounds must be active somewhere");
        let cost = problem.cost(&traj);
        let (count, step) = allocations(|| ddp::line_search(&problem, &traj, cost, 1e-6, &mut ws));
        assert!(step.is_some(), "line search found no step");
        assert_eq!(count, 0, "bounded line search allocated");
    }
}

#[test]
fn auxiliary_riccati_sweep_allocates_nothing() {
    let model = model();
    for horizon in [10, 40] {
        let problem = problem(&model, horizon);
        let sol = ddp::solve(&problem, None, &DdpOptions::default()).unwrap();
        let aux = AuxiliarySystem::along(&problem, &sol, &[0, 1, 2]).unwrap();
        let mut ws = RiccatiWorkspace::for_system(&aux);
        let (count, res) = allocations(|| aux.solve_into(&mut ws));
        res.unwrap();
        assert_eq!(count, 0, "Riccati sweep allocated (T = {horizon})");
        // The same numbers as the allocating entry point.
        let sens = aux.solve().unwrap();
        assert_eq!(&sens.dx, &ws.sensitivity().dx);
        assert_eq!(&sens.du, &ws.sensitivity().du);
    }
}
