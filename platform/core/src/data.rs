//! Producing the data a method learns from: optimal demonstrations, random-input rollouts, or
//! trajectories read back from an MCAP log.

use crate::manifest::{DataSpec, EnvSpec, InitialStates, Phase};
use crate::plugin::{Demo, DemoPhase};
use crate::trajlog::{read_trajectories, Channel};
use nalgebra::DVector;
use oclab_oc::{solve, solve_fixed_end, DdpOptions, FixedEndOptions, Problem, Trajectory};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Random stream of data generation (methods use other streams of the same seed).
const DATA_STREAM: u64 = 0xDA7A;

/// A noise-free data set and the random stream after it (the noise continues from there).
type Clean = (Vec<Demo>, ChaCha8Rng);

/// A noise-free data set being made (or made) once, or why it could not be.
type CleanCell = Arc<OnceLock<Result<Clean, String>>>;

/// Noise-free data sets made in this process, by everything they depend on (the env spec
/// without its data's noise, and the seed): the runs of a sweep over the noise, or over
/// methods, share one set of solves. Concurrent runs wanting the same set wait for one maker.
static CLEAN: Mutex<BTreeMap<String, CleanCell>> = Mutex::new(BTreeMap::new());

/// Generates the data of `env` (empty when it asks for none), seeded by the data's own `seed`
/// when the manifest fixes one, else by the run's `seed`.
pub fn generate(env: &EnvSpec, seed: u64) -> Result<Vec<Demo>, String> {
    let Some(spec) = &env.data else {
        return Ok(Vec::new());
    };
    let seed = match spec {
        DataSpec::Optimal { seed: Some(s), .. } | DataSpec::RandomInputs { seed: Some(s), .. } => {
            *s
        }
        _ => seed,
    };
    let (mut demos, mut rng) = match spec {
        // A file may change between runs: read it every time.
        DataSpec::Mcap { .. } => clean(env, spec, seed)?,
        _ => {
            let cell = CLEAN
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .entry(clean_key(env, seed))
                .or_default()
                .clone();
            cell.get_or_init(|| clean(env, spec, seed)).clone()?
        }
    };
    add_noise(spec, &mut demos, &mut rng)?;
    Ok(demos)
}

/// What a noise-free data set depends on: the env spec with its data's noise removed, and the
/// seed.
fn clean_key(env: &EnvSpec, seed: u64) -> String {
    let mut value = serde_json::to_value(env).unwrap_or_default();
    if let Some(data) = value.get_mut("data").and_then(|d| d.as_object_mut()) {
        data.remove("noise");
        data.remove("noise_controls");
    }
    format!("{seed} {value}")
}

/// The data of `spec` before noise, and the random stream after them.
fn clean(env: &EnvSpec, spec: &DataSpec, seed: u64) -> Result<Clean, String> {
    let built = &env.built;
    let model = built.model.as_ref();
    let params = env.param_vector();
    let disc = env.discretization();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(DATA_STREAM);
    let demos = match spec {
        DataSpec::Optimal {
            x0,
            horizon,
            expert,
            goal,
            tolerance,
            phases,
            ..
        } => {
            let (demonstrator, theta) = match expert {
                Some(e) => (&e.built, e.param_vector(&env.params)),
                None => (built, params.clone()),
            };
            let opts = DdpOptions {
                tolerance: tolerance.unwrap_or(DdpOptions::default().tolerance),
                ..DdpOptions::default()
            };
            // One phase over the horizon, or the manifest's phases one after the other.
            let single = [Phase {
                steps: *horizon,
                goal: goal.clone().unwrap_or_default(),
                params: Default::default(),
            }];
            let stretches: &[Phase] = if phases.is_empty() { &single } else { phases };
            initial_states(x0, model.info().n(), &mut rng)?
                .iter()
                .enumerate()
                .map(|(i, x)| {
                    let mut demo = Demo {
                        traj: Trajectory {
                            x: vec![DVector::from_column_slice(x)],
                            u: Vec::new(),
                        },
                        cost: Some(0.0),
                        phases: Vec::new(),
                    };
                    for (j, phase) in stretches.iter().enumerate() {
                        let mut theta = theta.clone();
                        for (name, v) in &phase.params {
                            let k = demonstrator.params.iter().position(|p| &p.name == name);
                            theta[k.expect("phase parameters are checked")] = *v;
                        }
                        let start = demo.traj.x.last().expect("x0").as_slice().to_vec();
                        let failed = |e: oclab_oc::OcError| match phases.len() {
                            0 => format!("demonstration {i} (x0 = {x:?}): {e}"),
                            _ => format!("demonstration {i} (x0 = {x:?}), phase {j}: {e}"),
                        };
                        let problem = Problem::new(
                            demonstrator.model.as_ref(),
                            disc,
                            theta.clone(),
                            start,
                            phase.steps,
                        )
                        .map_err(|e| e.to_string())?;
                        let guess = demonstrator.cold_start(&theta, phase.steps);
                        let (traj, cost) = if phase.goal.is_empty() {
                            let sol = solve(&problem, guess.as_deref(), &opts).map_err(failed)?;
                            (sol.traj, sol.cost)
                        } else {
                            let fixed = FixedEndOptions::default();
                            let sol = solve_fixed_end(
                                &problem,
                                &phase.goal,
                                guess.as_deref(),
                                &opts,
                                &fixed,
                            )
                            .map_err(failed)?;
                            (sol.solution.traj, sol.cost)
                        };
                        if !phases.is_empty() {
                            demo.phases.push(DemoPhase {
                                start: demo.traj.u.len(),
                                params: theta,
                            });
                        }
                        demo.traj.x.extend(traj.x.into_iter().skip(1));
                        demo.traj.u.extend(traj.u);
                        demo.cost = demo.cost.map(|c| c + cost);
                    }
                    Ok(demo)
                })
                .collect::<Result<Vec<_>, String>>()?
        }
        DataSpec::RandomInputs {
            x0,
            horizon,
            inputs: [lo, hi],
            expert,
            ..
        } => {
            let m = model.info().m();
            let (system, theta) = match expert {
                Some(e) => (&e.built, e.param_vector(&env.params)),
                None => (built, params.clone()),
            };
            initial_states(x0, model.info().n(), &mut rng)?
                .iter()
                .enumerate()
                .map(|(i, x)| {
                    let controls: Vec<DVector<f64>> = (0..*horizon)
                        .map(|_| DVector::from_fn(m, |_, _| rng.random_range(*lo..*hi)))
                        .collect();
                    let problem = Problem::new(
                        system.model.as_ref(),
                        disc,
                        theta.clone(),
                        x.to_vec(),
                        *horizon,
                    )
                    .map_err(|e| e.to_string())?;
                    let traj = problem
                        .rollout(&controls)
                        .map_err(|e| format!("rollout {i} (x0 = {x:?}): {e}"))?;
                    Ok(Demo {
                        traj,
                        cost: None,
                        phases: Vec::new(),
                    })
                })
                .collect::<Result<Vec<_>, String>>()?
        }
        DataSpec::Mcap { path, sha256 } => {
            let now =
                crate::store::sha256_file(path).map_err(|e| format!("{}: {e}", path.display()))?;
            if &now.0 != sha256 {
                return Err(format!(
                    "{}: the file changed after the manifest was read; run again to use its new content",
                    path.display()
                ));
            }
            let file = read_trajectories(path).map_err(|e| e.to_string())?;
            let info = model.info();
            if file.meta.states != info.states || file.meta.controls != info.controls {
                return Err(format!(
                    "{}: its states {:?} / controls {:?} are not those of `{}` ({:?} / {:?})",
                    path.display(),
                    file.meta.states,
                    file.meta.controls,
                    env.plugin,
                    info.states,
                    info.controls
                ));
            }
            let demos: Vec<Demo> = file
                .on(Channel::Demonstration)
                .map(|r| Demo {
                    traj: Trajectory {
                        x: r.x.iter().map(|v| DVector::from_vec(v.clone())).collect(),
                        u: r.u.iter().map(|v| DVector::from_vec(v.clone())).collect(),
                    },
                    cost: r.cost,
                    phases: Vec::new(),
                })
                .collect();
            if demos.is_empty() {
                return Err(format!(
                    "{}: no messages on /demonstrations",
                    path.display()
                ));
            }
            demos
        }
    };
    Ok((demos, rng))
}

/// Adds the data's Gaussian noise (states after x_0, and controls if asked) from `rng`.
fn add_noise(spec: &DataSpec, demos: &mut [Demo], rng: &mut ChaCha8Rng) -> Result<(), String> {
    let (noise, on_controls) = match spec {
        DataSpec::Optimal {
            noise,
            noise_controls,
            ..
        }
        | DataSpec::RandomInputs {
            noise,
            noise_controls,
            ..
        } => (*noise, *noise_controls),
        DataSpec::Mcap { .. } => (0.0, false),
    };
    if noise > 0.0 {
        let normal = Normal::new(0.0, noise).map_err(|e| e.to_string())?;
        for d in demos.iter_mut() {
            // x_0 stays exact: methods start their own solves from it.
            for x in d.traj.x.iter_mut().skip(1) {
                x.iter_mut().for_each(|v| *v += normal.sample(rng));
            }
            if on_controls {
                for u in d.traj.u.iter_mut() {
                    u.iter_mut().for_each(|v| *v += normal.sample(rng));
                }
            }
        }
    }
    Ok(())
}

/// The states the trajectories start from: as given, or drawn from `rng` (`n` components each).
fn initial_states(
    x0: &InitialStates,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Vec<f64>>, String> {
    match x0 {
        InitialStates::Given(x0) => Ok(x0.clone()),
        InitialStates::Normal { normal, count } => {
            let dist = Normal::new(0.0, *normal).map_err(|e| format!("x0: {e}"))?;
            Ok((0..*count)
                .map(|_| (0..n).map(|_| dist.sample(rng)).collect())
                .collect())
        }
    }
}
