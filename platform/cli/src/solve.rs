//! `oclab solve`.

use crate::{registry, Failure};
use oclab_core::Settings;
use oclab_oc::{
    solve_observed, BestIterate, DdpOptions, Discretization, Hessian, Integrator, ModelInfo,
    OcError, Problem, Solution,
};
use std::time::Instant;

/// Arguments of `oclab solve`.
#[derive(clap::Args)]
pub struct SolveArgs {
    /// Environment name (see `oclab plugins`).
    env: String,
    /// Override a parameter, e.g. `--param wq=5` (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    /// Initial state, comma separated, e.g. `--x0 1,0` or `--x0 -1,0`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    x0: Option<Vec<f64>>,
    /// Horizon T (control steps).
    #[arg(long)]
    horizon: Option<i64>,
    /// Time step [s].
    #[arg(long)]
    dt: Option<f64>,
    /// Integration rule: euler or rk4.
    #[arg(long, default_value = "euler")]
    integrator: String,
    /// Use iLQR (Gauss–Newton) instead of DDP.
    #[arg(long)]
    ilqr: bool,
    /// Initial control guess: the environment's cold start, as `oclab run` uses (e.g. hover
    /// thrust for the quadrotor and the rocket), or zeros.
    #[arg(long, value_enum, default_value_t = Init::Cold)]
    init: Init,
    /// Stop when the scaled PMP residual is at most this.
    #[arg(long, default_value_t = 1e-9)]
    tolerance: f64,
    /// Iteration cap.
    #[arg(long, default_value_t = 1000)]
    max_iterations: usize,
    /// Print one JSON object (cost, iterations, pmp_residual, solve_ms, x, u, costate).
    #[arg(long)]
    json: bool,
}

/// Where the solver starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Init {
    /// The environment's cold-start guess (zeros where it has none).
    Cold,
    /// Zero controls.
    Zero,
}

/// A solve's answer with what names it.
struct Solved {
    info: ModelInfo,
    outcome: Result<Solution, Stalled>,
    millis: f64,
}

/// A solve that did not converge: why, and the best iterate it reached.
#[derive(Debug)]
struct Stalled {
    error: OcError,
    best: BestIterate,
}

pub fn solve(args: SolveArgs) -> Result<(), Failure> {
    let Solved {
        info,
        outcome,
        millis,
    } = solved(&args)?;
    let rows = |v: &[nalgebra::DVector<f64>]| {
        v.iter()
            .map(|r| r.iter().copied().collect::<Vec<f64>>())
            .collect::<Vec<_>>()
    };
    let final_state = |x: &[nalgebra::DVector<f64>]| {
        let last = x.last().expect("T+1 states");
        let named: Vec<String> = info
            .states
            .iter()
            .zip(last.iter())
            .map(|(n, v)| format!("{n} = {v:.4}"))
            .collect();
        named.join(", ")
    };
    let sol = match outcome {
        Ok(sol) => sol,
        Err(Stalled { error, best }) => {
            let traj = best.traj.as_ref().expect("a solve shows its first iterate");
            if args.json {
                let out = serde_json::json!({
                    "env": args.env,
                    "error": error.to_string(),
                    "best_iterate": {
                        "iteration": best.iteration,
                        "cost": best.cost,
                        "pmp_residual": best.residual,
                        "x": rows(&traj.x),
                        "u": rows(&traj.u),
                    },
                    "solve_ms": millis,
                });
                println!("{out}");
            }
            return Err(Failure::runs(format!(
                "{}: {error}\nbest iterate: iteration {}, cost {:.6}, PMP residual {:.2e}; final state {}",
                args.env,
                best.iteration,
                best.cost,
                best.residual,
                final_state(&traj.x)
            )));
        }
    };
    if args.json {
        let out = serde_json::json!({
            "env": args.env,
            "cost": sol.cost,
            "iterations": sol.iterations,
            "pmp_residual": sol.pmp_residual,
            "solve_ms": millis,
            "states": info.states,
            "controls": info.controls,
            "x": rows(&sol.traj.x),
            "u": rows(&sol.traj.u),
            "costate": rows(&sol.costate),
        });
        println!("{out}");
    } else {
        println!(
            "{}: cost {:.6}, {} iterations, PMP residual {:.2e}, {:.2} ms",
            args.env, sol.cost, sol.iterations, sol.pmp_residual, millis
        );
        println!("final state: {}", final_state(&sol.traj.x));
    }
    Ok(())
}

/// The solve `args` ask for.
fn solved(args: &SolveArgs) -> Result<Solved, Failure> {
    let registry = registry();
    let plugin = registry
        .env(&args.env)
        .ok_or_else(|| Failure::input(registry.unknown_env(&args.env)))?;
    let built = plugin
        .build(&Settings::defaults(&plugin.options()))
        .map_err(Failure::input)?;
    let info = built.model.info().clone();
    let mut params: Vec<f64> = built.params.iter().map(|p| p.default).collect();
    for kv in &args.params {
        let (name, value) = kv.split_once('=').ok_or_else(|| {
            Failure::input(format!(
                "--param {kv}: expected NAME=VALUE, e.g. --param wq=5"
            ))
        })?;
        let i = info.param_index(name.trim()).ok_or_else(|| {
            Failure::input(format!(
                "--param {kv}: `{}` has no parameter `{name}`{} (parameters: {})",
                args.env,
                oclab_core::suggest::did_you_mean(name, info.params.iter().map(String::as_str)),
                info.params.join(", ")
            ))
        })?;
        params[i] = value
            .trim()
            .parse()
            .map_err(|_| Failure::input(format!("--param {kv}: `{value}` is not a number")))?;
    }
    let horizon = match args.horizon {
        None => built.horizon,
        Some(t) if t >= 1 => t as usize,
        Some(t) => return Err(Failure::input(format!("--horizon {t}: must be at least 1"))),
    };
    if let Some(bytes) = oclab_core::budget::available_bytes() {
        let info = built.model.info();
        oclab_core::budget::check_horizon(info.n(), info.m(), horizon, bytes)
            .map_err(|why| Failure::input(format!("--horizon: {why}")))?;
    }
    let integrator = Integrator::parse(&args.integrator).ok_or_else(|| {
        Failure::input(format!(
            "--integrator {}: expected euler or rk4",
            args.integrator
        ))
    })?;
    let disc = Discretization {
        dt: args.dt.unwrap_or(built.dt),
        integrator,
    };
    let x0 = args.x0.clone().unwrap_or(built.x0.clone());
    let problem = Problem::new(built.model.as_ref(), disc, params, x0, horizon).map_err(|e| {
        Failure::input(format!(
            "{}: {e} (states: [{}])",
            args.env,
            info.states.join(", ")
        ))
    })?;
    let opts = DdpOptions {
        hessian: if args.ilqr {
            Hessian::GaussNewton
        } else {
            Hessian::Exact
        },
        tolerance: args.tolerance,
        max_iterations: args.max_iterations,
        ..DdpOptions::default()
    };
    let warm = match args.init {
        Init::Cold => built.cold_start(&problem.params, horizon),
        Init::Zero => None,
    };
    let started = Instant::now();
    let mut best = BestIterate::default();
    let outcome = solve_observed(&problem, warm.as_deref(), &opts, &mut |it| best.observe(it))
        .map_err(|error| Stalled { error, best });
    Ok(Solved {
        info,
        outcome,
        millis: started.elapsed().as_secs_f64() * 1e3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use oclab_envs::kit::rigid_body::quaternion_from_axis_angle;

    #[derive(Parser)]
    struct Command {
        #[command(flatten)]
        args: SolveArgs,
    }

    fn solve_with(args: &[&str]) -> Result<Solved, Failure> {
        let command = Command::parse_from(std::iter::once("solve").chain(args.iter().copied()));
        solved(&command.args)
    }

    #[test]
    fn solve_starts_where_runs_start_unless_told_otherwise() {
        // The thesis's landing problem (results/REPRODUCTION.md): from hover thrust DDP finds
        // 4578.2787; from zero thrust, the worse local optimum 5233.2965.
        let q = quaternion_from_axis_angle(1.0, [0.0, 1.0, -1.0]);
        let mut x0 = vec![10.0, -8.0, 5.0, -0.5, 0.0, 0.0];
        x0.extend(q);
        x0.extend([0.0; 3]);
        let x0: Vec<String> = x0.iter().map(f64::to_string).collect();
        let x0 = x0.join(",");
        let base = ["rocket", "--horizon", "40", "--x0", x0.as_str()];
        let cost = |extra: &[&str]| {
            let args: Vec<&str> = base.iter().chain(extra).copied().collect();
            solve_with(&args).unwrap().outcome.unwrap().cost
        };
        let (cold, zero) = (cost(&[]), cost(&["--init", "zero"]));
        assert!((cold - 4578.2787).abs() < 1e-3, "{cold}");
        assert!((zero - 5233.2965).abs() < 1e-3, "{zero}");
    }

    #[test]
    fn a_negative_first_coordinate_needs_no_equals_sign() {
        // `--x0 -1,0` is a value, not a flag (clap's negative-number rule takes `-1` only).
        let from = |args: &[&str]| {
            let command = Command::parse_from(std::iter::once("solve").chain(args.iter().copied()));
            command.args.x0.clone()
        };
        assert_eq!(from(&["pendulum", "--x0", "-1,0"]), Some(vec![-1.0, 0.0]));
        assert_eq!(
            from(&["pendulum", "--x0", "-0.5,-2", "--horizon", "5"]),
            Some(vec![-0.5, -2.0])
        );
        assert!(solve_with(&["pendulum", "--x0", "-1,0", "--horizon", "10"]).is_ok());
    }

    #[test]
    fn solve_keeps_the_iteration_cap_and_tolerance_it_is_given() {
        let capped = solve_with(&["pendulum", "--max-iterations", "2"]).unwrap();
        let Err(Stalled { error, best }) = capped.outcome else {
            panic!("2 iterations do not converge");
        };
        assert!(
            matches!(error, OcError::IterationLimit { iterations: 2, .. }),
            "{error}"
        );
        // The stall keeps the best iterate it reached: the last, as every step lowers the cost.
        let start = solve_with(&["pendulum", "--max-iterations", "0"]).unwrap();
        let Err(Stalled { best: first, .. }) = start.outcome else {
            panic!("0 iterations do not converge");
        };
        assert_eq!((best.iteration, first.iteration), (2, 0));
        assert!(best.cost < first.cost, "{} vs {}", best.cost, first.cost);
        let loose = solve_with(&["pendulum", "--tolerance", "1e-3"]).unwrap();
        let tight = solve_with(&["pendulum"]).unwrap();
        let (loose, tight) = (loose.outcome.unwrap(), tight.outcome.unwrap());
        assert!(loose.pmp_residual <= 1e-3);
        assert!(loose.iterations < tight.iterations);
    }
}
