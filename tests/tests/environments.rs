//! The environments' manifest surface: `scene = [...]` and `checks = [...]` of an `[[env]]`
//! (validated with located errors, resolved into the run's settings), the weighted-feature cost
//! option, and a real run that records the physics and collision metrics.

use nalgebra::DVector;
use oclab_core::identity::CODE_VERSION;
use oclab_core::manifest::{self, Manifest, ManifestError};
use oclab_core::runner::{open_results, run_manifest, RunOptions};
use oclab_core::scene::{Role, Shape};
use oclab_core::settings::{SettingKind, SettingSpec, SettingValue};
use oclab_core::trajlog::{read_trajectories, Channel};
use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, Settings};
use oclab_envs::Pendulum;
use oclab_oc::{finite_diff, Discretization, ExpansionOrder, StageExpansion};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// `test.bare`: the pendulum model without geometry or physics checks.
struct Bare;

impl Environment for Bare {
    fn name(&self) -> &'static str {
        "test.bare"
    }
    fn summary(&self) -> &'static str {
        "test: an environment without physics checks"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        let params = Pendulum::PARAMS
            .iter()
            .zip(Pendulum::DEFAULTS)
            .map(|(n, d)| ParamSpec::new(n, d, ""))
            .collect();
        Ok(BuiltEnv::new(
            Arc::new(Pendulum::new()),
            params,
            vec![0.0, 0.0],
            10,
            0.1,
        ))
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry.add_env(Bare);
    registry
}

const FILE: &str = "/virtual/scene.toml";

fn parse(text: &str) -> Result<Manifest, Vec<ManifestError>> {
    manifest::parse(Path::new(FILE), text, &registry()).map_err(|e| e.0)
}

fn errors(text: &str) -> Vec<ManifestError> {
    match parse(text) {
        Ok(_) => panic!("the manifest should be refused"),
        Err(e) => e,
    }
}

/// The error on `field`, checked to sit on the line containing `needle` and to say `says`.
#[track_caller]
fn error_on(errors: &[ManifestError], text: &str, field: &str, needle: &str, says: &[&str]) {
    let e = errors
        .iter()
        .find(|e| e.field == field)
        .unwrap_or_else(|| panic!("no error on `{field}` in {errors:#?}"));
    let line = text
        .lines()
        .position(|l| l.contains(needle))
        .map(|i| i + 1)
        .unwrap_or_else(|| panic!("no line with {needle:?}"));
    assert_eq!(e.line, line, "{e:?}");
    for s in says {
        assert!(e.reason.contains(s), "{e:?} should say {s:?}");
    }
    assert!(e.to_string().starts_with(&format!("{FILE}:{line}:")), "{e}");
}

const HEAD: &str = r#"name = "scenes"
[[method]]
name = "oc.ddp"
"#;

#[test]
fn scene_and_check_errors_are_located_and_reported_together() {
    let text = format!(
        r#"{HEAD}
[[env]]
name = "pendulum"
checks = ["dynamics", "colision"]
scene = [
  {{ name = "wall", role = "obstacle", shape = "box", center = [1.0, 0.0, 0.0], size = [0.2, 0.0, 1.0] }},
  {{ name = "gate", role = "gat", shape = "sphere", center = [0.0, 0.0, 1.0], size = [0.1] }},
  {{ name = "post", role = "obstacle", shape = "cylindr", center = [0.0, 0.0, 1.0], size = [0.1, 1.0] }},
  {{ name = "ball", role = "waypoint", shape = "sphere", center = [0.0, 1.0], size = [0.1] }},
  {{ name = "disc", role = "obstacle", shape = "cylinder", center = [0.0, 0.0, 0.0], size = [-0.1, 1.0], rotation = [0.0, 0.0, 0.0, 0.0] }},
  {{ name = "orb", role = "obstacle", shape = "sphere", center = [0.0, 0.0, 0.0], size = [0.1, 0.2] }},
]
"#
    );
    let e = errors(&text);
    assert_eq!(e.len(), 8, "{e:#?}");
    error_on(
        &e,
        &text,
        "env[0].checks",
        "colision",
        &["unknown check `colision`", "did you mean `collision`?"],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[0].size",
        "\"wall\"",
        &["positive", "got 0"],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[1].role",
        "\"gate\"",
        &[
            "unknown role `gat`",
            "did you mean `gate`?",
            "obstacle, gate, waypoint",
        ],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[2].shape",
        "\"post\"",
        &["unknown shape `cylindr`", "did you mean `cylinder`?"],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[3].center",
        "\"ball\"",
        &["three finite numbers"],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[4].size",
        "\"disc\"",
        &["positive", "-0.1", "[radius, height]"],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[4].rotation",
        "\"disc\"",
        &["non-zero quaternion"],
    );
    error_on(
        &e,
        &text,
        "env[0].scene[5].size",
        "\"orb\"",
        &["[radius]", "got 2 numbers"],
    );
}

#[test]
fn collision_needs_a_scene_and_checks_need_physics() {
    let text = format!("{HEAD}\n[[env]]\nname = \"pendulum\"\nchecks = [\"collision\"]\n");
    let e = errors(&text);
    assert_eq!(e.len(), 1, "{e:#?}");
    error_on(
        &e,
        &text,
        "env[0].checks",
        "checks",
        &["`collision` needs a scene"],
    );
    let text = format!("{HEAD}\n[[env]]\nname = \"test.bare\"\nchecks = [\"dynamics\"]\n");
    let e = errors(&text);
    error_on(
        &e,
        &text,
        "env[0].checks",
        "checks",
        &["offers no physics checks", "`dynamics`"],
    );
    let text =
        format!("{HEAD}\n[[env]]\nname = \"pendulum\"\nchecks = [\"dynamics\", \"dynamics\"]\n");
    error_on(
        &errors(&text),
        &text,
        "env[0].checks",
        "checks",
        &["listed twice"],
    );
    // An unknown key in a scene object is refused with the allowed keys.
    let text = format!(
        "{HEAD}\n[[env]]\nname = \"pendulum\"\nscene = [{{ name = \"w\", role = \"obstacle\", shape = \"box\", centre = [0.0, 0.0, 0.0], size = [1.0, 1.0, 1.0] }}]\n"
    );
    let e = errors(&text);
    assert!(
        e.iter().any(|e| e.reason.contains("unknown field `centre`")
            && e.reason.contains("did you mean `center`?")),
        "{e:#?}"
    );
}

#[test]
fn scenes_resolve_into_the_run_settings_and_key() {
    let plain = format!("{HEAD}\n[[env]]\nname = \"quadrotor\"\n");
    let with_scene = format!(
        r#"{HEAD}
[[env]]
name = "quadrotor"
checks = ["collision", "dynamics"]
scene = [
  {{ name = "wall", role = "obstacle", shape = "box", center = [1.0, 2.0, 3.0], size = [0.2, 4.0, 6.0], rotation = [2.0, 0.0, 0.0, 0.0] }},
  {{ name = "hoop", role = "gate", shape = "cylinder", center = [0.0, 0.0, 5.0], size = [1.5, 0.1] }},
  {{ name = "mark", role = "waypoint", shape = "sphere", center = [0.0, 0.0, 2.0], size = [0.3] }},
]
"#
    );
    let m = parse(&with_scene).unwrap();
    let env = &m.runs[0].env;
    assert_eq!(env.checks, ["collision", "dynamics"]);
    assert_eq!(env.scene.len(), 3);
    assert_eq!(env.scene[0].role, Role::Obstacle);
    assert_eq!(
        env.scene[0].shape,
        Shape::Cuboid {
            center: [1.0, 2.0, 3.0],
            half_extents: [0.1, 2.0, 3.0],
            rotation: [1.0, 0.0, 0.0, 0.0]
        }
    );
    assert_eq!(
        env.scene[1].shape,
        Shape::Cylinder {
            center: [0.0, 0.0, 5.0],
            half_height: 0.05,
            radius: 1.5,
            rotation: [1.0, 0.0, 0.0, 0.0]
        }
    );
    assert_eq!(
        (env.scene[1].role, env.scene[2].role),
        (Role::Gate, Role::Waypoint)
    );
    // Visible to others in the run's settings JSON, in the form `oclab_core::scene` serializes.
    let json: serde_json::Value = serde_json::from_str(&m.runs[0].settings_json()).unwrap();
    assert_eq!(json["env"]["scene"][0]["name"], "wall");
    assert_eq!(json["env"]["scene"][1]["role"], "gate");
    assert_eq!(json["env"]["scene"][1]["shape"]["shape"], "cylinder");
    assert_eq!(json["env"]["checks"][1], "dynamics");
    // Part of the run key; a manifest without a scene keeps the key it had before scenes.
    let p = parse(&plain).unwrap();
    assert_ne!(p.runs[0].key(CODE_VERSION), m.runs[0].key(CODE_VERSION));
    let json: serde_json::Value = serde_json::from_str(&p.runs[0].settings_json()).unwrap();
    assert!(json["env"].get("scene").is_none() && json["env"].get("checks").is_none());
}

#[test]
fn feature_costs_are_an_env_option_with_learnable_weights() {
    let text = format!(
        "{HEAD}\n[[env]]\nname = \"pendulum\"\noptions = {{ cost = \"features\", features = \"poly\" }}\nparams = {{ w_q = 0.3, wf_dq_sq = 5.0 }}\nlearn = [\"w_q_sq\", \"w_q\"]\n"
    );
    let m = parse(&text).unwrap();
    let env = &m.runs[0].env;
    let names: Vec<&str> = env.built.params.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "l",
            "m",
            "damping",
            "g",
            "w_q_sq",
            "w_q",
            "w_dq_sq",
            "w_u_sq",
            "wf_q_err_sq",
            "wf_dq_sq"
        ]
    );
    assert_eq!((env.params["w_q"], env.params["wf_dq_sq"]), (0.3, 5.0));
    // The old weights are gone: a typo-like miss gets the new names.
    let text = format!(
        "{HEAD}\n[[env]]\nname = \"pendulum\"\noptions = {{ cost = \"features\" }}\nparams = {{ wq = 1.0 }}\n"
    );
    let e = errors(&text);
    assert!(
        e[0].field == "env[0].params.wq" && e[0].reason.contains("w_q_err_sq"),
        "{e:#?}"
    );
    let text =
        format!("{HEAD}\n[[env]]\nname = \"pendulum\"\noptions = {{ features = \"polly\" }}\n");
    let e = errors(&text);
    assert!(
        e[0].field == "env[0].options.features" && e[0].reason.contains("did you mean `poly`?"),
        "{e:#?}"
    );
}

#[test]
fn a_run_records_the_physics_and_collision_metrics() {
    let dir = tempfile::tempdir().unwrap();
    // The swing-up from hanging down: the rod (length 1, radius 0.05) ends near upright, under
    // a ceiling whose underside is at z = 1.5, through a small gate ball at the top.
    let text = r#"name = "obstacles-test"
[[env]]
name = "pendulum"
horizon = 20
dt = 0.1
checks = ["dynamics", "collision"]
scene = [
  { name = "ceiling", role = "obstacle", shape = "box", center = [0.0, 0.0, 1.75], size = [4.0, 4.0, 0.5] },
  { name = "top", role = "gate", shape = "sphere", center = [0.0, 0.0, 1.0], size = [0.3] },
]
[[method]]
name = "oc.ddp"
"#;
    let path = dir.path().join("obstacles.toml");
    std::fs::write(&path, text).unwrap();
    let m = manifest::load(&path, &registry()).unwrap();
    let results = dir.path().join("results");
    let opts = RunOptions {
        results: results.clone(),
        jobs: 1,
        force: false,
        progress: false,
        shard: None,
        take_over: false,
        plan: None,
    };
    let report = run_manifest(&m, &opts, &AtomicBool::new(false)).unwrap();
    assert_eq!(report.finished, 1, "{:?}", report.failed);
    let key = m.runs[0].key(CODE_VERSION);
    let store = open_results(&results).unwrap();
    let metric = |name: &str| -> f64 {
        store
            .final_metrics(&key)
            .unwrap()
            .into_iter()
            .find(|(n, _, _)| n == name)
            .unwrap_or_else(|| panic!("no metric {name}"))
            .1
    };
    // The clearance follows from the final trajectory: 1.5 − 0.05 − max_k(−cos q_k).
    let file = read_trajectories(
        &results
            .join("runs")
            .join(&key[..12])
            .join("trajectories.mcap"),
    )
    .unwrap();
    let fin = file.on(Channel::Final).next().expect("a final trajectory");
    let top = fin.x.iter().map(|x| -x[0].cos()).fold(f64::MIN, f64::max);
    let clearance = metric("collision/min_clearance");
    eprintln!(
        "pendulum swing-up: clearance {clearance}, highest tip {top}, state deviation {:.2e}, plan deviation {:.2e}",
        metric("physics/max_state_deviation"),
        metric("physics/max_plan_deviation")
    );
    // (To 1e-7: the MCAP log stores the states as JSON numbers, rounded at ~1e-9.)
    assert!(
        (clearance - (1.45 - top)).abs() < 1e-7,
        "{clearance} vs {}",
        1.45 - top
    );
    assert_eq!(metric("collision/collides"), 0.0);
    assert_eq!(metric("collision/gates_passed"), 1.0);
    // Rapier vs the analytic model under the planned controls over 2 s: first-order integrator
    // error (measured 9.7e-5).
    assert!(metric("physics/max_state_deviation") < 5e-4);
    // The plan itself is an Euler discretization with dt = 0.1, and open-loop controls near
    // the upright equilibrium amplify the difference: measured 5.4 (rad/s), far coarser.
    assert!(metric("physics/max_plan_deviation") > metric("physics/max_state_deviation"));
}

#[test]
fn the_example_obstacles_manifest_runs_and_the_arm_hits_the_block() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/obstacles.toml");
    let m = manifest::load(&path, &registry()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.runs.len(), 2);
    let dir = tempfile::tempdir().unwrap();
    let opts = RunOptions {
        results: dir.path().to_path_buf(),
        jobs: 1,
        force: false,
        progress: false,
        shard: None,
        take_over: false,
        plan: None,
    };
    let report = run_manifest(&m, &opts, &AtomicBool::new(false)).unwrap();
    assert_eq!(report.finished, 2, "{:?}", report.failed);
    let store = open_results(dir.path()).unwrap();
    for run in &m.runs {
        assert_eq!(run.env.checks, ["dynamics", "collision"]);
        let metrics = store.final_metrics(&run.key(CODE_VERSION)).unwrap();
        let get = |name: &str| metrics.iter().find(|(n, _, _)| n == name).unwrap().1;
        eprintln!(
            "obstacles.toml {}: min clearance {:.4}, collides {}, gates {}, state deviation {:.2e}",
            run.env.label,
            get("collision/min_clearance"),
            get("collision/collides"),
            get("collision/gates_passed"),
            get("physics/max_state_deviation")
        );
        // The arm's distance cost swings link 1 through the block (thesis Fig. 4.12 a–d);
        // the pendulum clears the ceiling.
        let expect_hit = run.env.label == "arm";
        assert_eq!(get("collision/collides"), f64::from(u8::from(expect_hit)));
    }
}

/// Every combination of an environment's choice options (other options at their defaults).
fn option_combinations(specs: &[SettingSpec]) -> Vec<Settings> {
    let mut all = vec![Settings::defaults(specs)];
    for spec in specs {
        if let SettingKind::Choice(words) = spec.kind {
            all = all
                .into_iter()
                .flat_map(|s| {
                    words.iter().map(move |w| {
                        let mut s = s.clone();
                        s.0.insert(spec.name.to_string(), SettingValue::Text(w.to_string()));
                        s
                    })
                })
                .collect();
        }
    }
    all
}

#[test]
fn every_registered_environment_has_exact_derivatives_with_every_option() {
    // A new environment (or option) is checked here without a test of its own: its stage
    // Jacobians, Hamiltonian Hessians and θ-blocks against finite differences, at a stage
    // away from 0, with both integrators, at a state, control and θ off the reference ones.
    let registry = oclab_cli::registry();
    let wiggle = |i: usize, scale: f64| scale * ((i as f64) * 1.7 + 0.3).sin();
    let mut checked = std::collections::BTreeSet::new();
    for env in registry.envs() {
        for settings in option_combinations(&env.options()) {
            let what = format!("{} {settings:?}", env.name());
            let built = env
                .build(&settings)
                .unwrap_or_else(|e| panic!("{what}: {e}"));
            let info = built.model.info();
            // Options that do not apply (a feature set without cost = "features") build the
            // same model again: one check per parameter list, state order and link inertia.
            let inertia = settings.0.get("inertia").map(|v| format!("{v:?}"));
            if !checked.insert((
                env.name(),
                info.params.clone(),
                info.states.clone(),
                inertia,
            )) {
                continue;
            }
            let p: Vec<f64> = built
                .params
                .iter()
                .enumerate()
                .map(|(i, s)| s.default * (1.0 + wiggle(i, 0.05)) + wiggle(i + 7, 0.05))
                .collect();
            let x: Vec<f64> = (0..info.n())
                .map(|i| built.x0[i] + wiggle(i, 0.3))
                .collect();
            let guess = built.cold_start(&p, 1).map(|u| u[0].as_slice().to_vec());
            let u: Vec<f64> = (0..info.m())
                .map(|j| guess.as_ref().map_or(0.0, |g| g[j]) + wiggle(j + 3, 0.5))
                .collect();
            let lam: Vec<f64> = (0..info.n()).map(|i| wiggle(i + 11, 1.0)).collect();
            for disc in [
                Discretization::euler(built.dt),
                Discretization::rk4(built.dt),
            ] {
                let s = disc.stage(3);
                let model = built.model.as_ref();
                for (block, err) in finite_diff::derivatives(model, &disc, s, &x, &u, &p, &lam) {
                    assert!(err <= 1e-6, "{what} {:?} {block}: {err:e}", disc.integrator);
                }
                // What a solver does at its solution: the Hessians added to a first-order (or
                // Gauss–Newton) expansion there give the exact expansion, to the last bit.
                let (xs, us) = (
                    [DVector::from_column_slice(&x)],
                    [DVector::from_column_slice(&u)],
                );
                let expanded = |orders: &[ExpansionOrder]| {
                    let mut e = [StageExpansion::zeros(info.n(), info.m())];
                    for &order in orders {
                        model.stage_expansions(&disc, &xs, &us, &p, order, &mut e);
                    }
                    let [e] = e;
                    (e.f, e.cost, e.fx, e.fu, e.cx, e.cu, e.czz, e.fzz)
                };
                let exact = expanded(&[ExpansionOrder::Exact]);
                for lower in [ExpansionOrder::First, ExpansionOrder::GaussNewton] {
                    assert!(
                        expanded(&[lower, ExpansionOrder::Hessians]) == exact,
                        "{what} {:?}: {lower:?} then Hessians is not Exact",
                        disc.integrator
                    );
                }
            }
        }
    }
    let count = checked.len();
    println!("{count} environment configurations checked against finite differences");
    assert!(count >= 5 * 2 * 4, "{count}");
}
