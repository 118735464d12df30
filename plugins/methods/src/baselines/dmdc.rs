//! `baseline.dmdc` (spec §8.4, thesis eq. 3.34): dynamic mode decomposition with control, a
//! linear model `x⁺ = A x + B u` fitted to the one-step pairs of the recorded data — by
//! gradient descent (the curve against iteration) and in closed form (least squares).

use super::{
    failed, init_normal, log_sysid_finals, log_sysid_iterate, state_distance, transitions,
    Transition,
};
use crate::learning::{learn, settings, timed, Evaluation, Iteration, Optimizer, Plan};
use nalgebra::{DMatrix, DVector};
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::Trajectory;

/// `Σ_pairs ‖[A B][x; u] − x⁺‖² / count` and its gradient with respect to `[A B]`
/// (n × (n+m)); `count` is the number of trajectories in the reference (`SysID_DMD`).
pub fn one_step_loss(ab: &DMatrix<f64>, data: &[Transition], count: f64) -> (f64, DMatrix<f64>) {
    let n = ab.nrows();
    let mut loss = 0.0;
    let mut grad = DMatrix::zeros(n, ab.ncols());
    for d in data {
        let z = stack(&d.x, &d.u);
        let r = ab * &z - &d.next;
        loss += r.norm_squared();
        grad += &r * z.transpose() * 2.0;
    }
    (loss / count, grad / count)
}

/// The least-squares `[A B] = X⁺ Z⁺` (Z⁺ the SVD pseudo-inverse of the stacked `[x; u]`
/// columns): the minimum-norm minimizer of the one-step loss.
pub fn least_squares(data: &[Transition]) -> Result<DMatrix<f64>, String> {
    let first = data.first().ok_or("no transitions")?;
    let (n, m) = (first.x.len(), first.u.len());
    let z = DMatrix::from_fn(n + m, data.len(), |i, j| {
        if i < n {
            data[j].x[i]
        } else {
            data[j].u[i - n]
        }
    });
    let y = DMatrix::from_fn(n, data.len(), |i, j| data[j].next[i]);
    let svd = z.svd(true, true);
    let largest = svd.singular_values.max();
    let tol = largest * f64::EPSILON * (n + m).max(data.len()) as f64;
    let pinv = svd.pseudo_inverse(tol).map_err(|e| e.to_string())?;
    Ok(y * pinv)
}

/// Rolls `x̂_{t+1} = A x̂_t + B u_t` out under each trajectory's recorded inputs from its x_0;
/// returns the mean over trajectories of `Σ_t ‖x̂_t − x^o_t‖²` and the rollouts.
pub fn rollout_loss(
    ab: &DMatrix<f64>,
    trajs: &[Trajectory],
) -> Result<(f64, Vec<Trajectory>), String> {
    let mut loss = 0.0;
    let mut out = Vec::with_capacity(trajs.len());
    for (i, tr) in trajs.iter().enumerate() {
        let mut x = vec![tr.x[0].clone()];
        for (t, u) in tr.u.iter().enumerate() {
            let next = ab * stack(&x[t], u);
            if next.iter().any(|v| !v.is_finite()) {
                return Err(format!(
                    "the linear model's rollout of trajectory {i} is not finite at step {}",
                    t + 1
                ));
            }
            x.push(next);
        }
        loss += state_distance(&x, &tr.x);
        out.push(Trajectory { x, u: tr.u.clone() });
    }
    Ok((loss / trajs.len() as f64, out))
}

fn stack(x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
    DVector::from_iterator(x.len() + u.len(), x.iter().chain(u.iter()).copied())
}

fn param_names(n: usize, m: usize) -> Vec<String> {
    // Column-major over [A B], as the matrix is stored.
    (0..n + m)
        .flat_map(|j| {
            (0..n).map(move |i| match j < n {
                true => format!("A[{i}][{j}]"),
                false => format!("B[{i}][{}]", j - n),
            })
        })
        .collect()
}

/// `baseline.dmdc`.
pub struct Dmdc;

impl Method for Dmdc {
    fn name(&self) -> &'static str {
        "baseline.dmdc"
    }
    fn summary(&self) -> &'static str {
        "DMDc (SysID baseline, spec §8.4): linear model x⁺ = A x + B u fitted to one-step pairs, by gradient descent and in closed form"
    }
    fn help(&self) -> &'static str {
        "Set-up (spec §8.4, reference `SysID_DMD`): training objective one_step_loss = Σ over every recorded \
         transition (x_t, u_t, x_{t+1}) of ‖A x_t + B u_t − x_{t+1}‖², divided by the number of trajectories (as \
         the reference), minimized by the shared optimizer (plain gradient descent, lr 1e-4 = the thesis's rate \
         \"for all methods\", 10 000 iterations; spec §10.15) with its exact gradient. Not stated anywhere, so \
         chosen here: the initial model, `init = \"identity\"` (A = I, B = 0, the persistence model a \
         discretized ODE starts from) by default, or zeros, or N(0, init_std²) entries. The closed-form \
         least-squares solution [A B] = X⁺·pinv([X; U]) (SVD pseudo-inverse, minimum norm) is logged once at \
         step 0 as lstsq/one_step_loss and lstsq/loss. Logs at every iteration loss = the SysID rollout loss, \
         mean over trajectories of Σ_{t=0}^{T} ‖x̂_t − x^o_t‖² rolling the current (A, B) out from the recorded \
         x_0 under the recorded inputs (what pdp.sysid logs as loss), one_step_loss, grad_norm, lstsq/distance \
         (‖[A B] − [A B]_lstsq‖_F / ‖[A B]_lstsq‖_F) and time/iteration_ms. The model's rollout of trajectory 0 \
         goes to MCAP as iterates, every trajectory's final rollout as final; the initial and final [A B] \
         entries are the run's parameters. A non-finite loss ends the run as failed at that iteration, with its \
         history kept. Use `[env.data] source = \"random_inputs\"`."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(10000, 1e-4);
        s.extend([
            SettingSpec::choice(
                "init",
                &["identity", "zeros", "normal"],
                "initial model: A = I, B = 0; all zeros; or N(0, init_std²) entries",
            ),
            SettingSpec::float(
                "init_std",
                0.1,
                "standard deviation of the `normal` initialization",
            )
            .at_least(0.0),
        ]);
        s
    }
    fn needs_data(&self) -> bool {
        true
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let trajs: Vec<Trajectory> = task.data.iter().map(|d| d.traj.clone()).collect();
        let data = transitions(&trajs);
        if data.is_empty() {
            return Err(failed("the data hold no transitions"));
        }
        let info = task.model().info();
        let (n, m) = (info.n(), info.m());
        let count = trajs.len() as f64;
        let ab = match settings.text("init") {
            "zeros" => DMatrix::zeros(n, n + m),
            "normal" => DMatrix::from_vec(
                n,
                n + m,
                init_normal(&mut ctx.rng(13), n * (n + m), settings.float("init_std"))?,
            ),
            _ => {
                let mut ab = DMatrix::zeros(n, n + m);
                ab.view_mut((0, 0), (n, n)).fill_with_identity();
                ab
            }
        };

        let (ls, ls_ms) = timed(|| least_squares(&data));
        let ls = ls.map_err(|e| failed(format!("least squares: {e}")))?;
        let (ls_one, _) = one_step_loss(&ls, &data, count);
        let (ls_roll, _) =
            rollout_loss(&ls, &trajs).map_err(|e| failed(format!("least squares: {e}")))?;
        ctx.metrics(
            0,
            &[
                ("lstsq/one_step_loss", ls_one),
                ("lstsq/loss", ls_roll),
                ("time/lstsq_ms", ls_ms),
            ],
        )?;
        let ls_norm = ls.norm().max(1e-300);

        // θ is [A B] column by column (the order of `param_names`).
        let plan = Plan::new(settings.count("iterations"), param_names(n, m));
        let mut optimizer = Optimizer::new(settings, n * (n + m));
        let mut last = Vec::new();
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let ab = DMatrix::from_column_slice(n, n + m, theta);
            let (one, grad) = one_step_loss(&ab, &data, count);
            let (loss, rolls) =
                rollout_loss(&ab, &trajs).map_err(|e| MethodError::at(it.index, e))?;
            let distance = (&ab - &ls).norm() / ls_norm;
            log_sysid_iterate(ctx, it, &rolls, &trajs)?;
            last = rolls;
            Ok(Evaluation::ranked(loss, grad.as_slice().to_vec())
                .metric("one_step_loss", one)
                .metric("lstsq/distance", distance))
        };
        learn(ctx, &plan, ab.as_slice().to_vec(), evaluate, &mut optimizer)?;
        log_sysid_finals(ctx, &last, &trajs)
    }
}
