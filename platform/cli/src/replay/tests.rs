//! Recordings of whole runs (`oclab run --rerun`, `oclab replay`, the library beneath them),
//! driven through the command line as a user runs it; .ci/run checks their entities with the
//! official rerun tools.

use oclab_core::identity::{run_id, CODE_VERSION};
use oclab_core::manifest;
use oclab_core::store::Store;
use oclab_viz::{write_recording, ReplayOptions};
use std::path::{Path, PathBuf};

fn cli(args: &[&str]) -> u8 {
    crate::run(std::iter::once("oclab").chain(args.iter().copied()))
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temporary paths are UTF-8")
}

fn quickstart_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/quickstart.toml")
}

/// `oclab run` of the quickstart into `results` with `extra` flags; its exit code.
fn run_quickstart(results: &Path, extra: &[&str]) -> u8 {
    let (manifest, results) = (quickstart_path(), results.to_path_buf());
    let mut args = vec!["run", s(&manifest), "--results", s(&results), "--quiet"];
    args.extend(extra);
    cli(&args)
}

#[test]
fn replay_and_run_rerun_write_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let m = manifest::load(&quickstart_path(), &crate::registry()).unwrap();
    assert_eq!(run_quickstart(&results, &["--rerun"]), 0);
    for spec in &m.runs {
        let rrd = results
            .join("runs")
            .join(run_id(&spec.key(CODE_VERSION)))
            .join("run.rrd");
        let bytes = std::fs::metadata(&rrd).map(|m| m.len()).unwrap_or(0);
        assert!(bytes > 1000, "{} has {bytes} bytes", rrd.display());
    }
    let key = m.runs[0].key(CODE_VERSION);
    let id = run_id(&key);
    let store = Store::open(&results.join("oclab.db")).unwrap();
    let artifacts = store.artifacts(&key).unwrap();
    assert!(artifacts.iter().any(|a| a.kind == "rerun"), "{artifacts:?}");

    // `oclab replay` to another file; then the entities, straight from the library.
    let out = dir.path().join("again.rrd");
    assert_eq!(
        cli(&["replay", id, "--results", s(&results), "--out", s(&out)]),
        0
    );
    assert!(std::fs::metadata(&out).unwrap().len() > 1000);
    let mcap = results.join("runs").join(id).join("trajectories.mcap");
    let registry = crate::registry();
    let sum = write_recording(
        &mcap,
        &dir.path().join("lib.rrd"),
        Some(&store),
        &registry,
        &ReplayOptions::default(),
    )
    .unwrap();
    let (demos, iterates, finals) = sum.trajectories;
    assert_eq!(
        (demos, finals),
        (0, 2),
        "quickstart: no data, two initial states"
    );
    assert!(iterates > 0);
    for e in [
        "/world",
        "/run",
        "/world/final/0/trace",
        "/world/final/1/trace",
        "/world/iterates/trace",
        "/world/final/0/rod",
        "/world/final/0/torque",
        "/world/iterates/rod",
        "/states/final/0/q",
        "/controls/final/0/u",
        "/iterates/cost",
        "/metrics/cost",
        "/metrics/solve0/cost",
    ] {
        assert!(
            sum.entities.contains(e),
            "no entity {e} in {:?}",
            sum.entities
        );
    }
    assert!(sum.metrics >= 4);
    // Without a store (an old log alone): still a recording, without metric series.
    let bare = write_recording(
        &mcap,
        &dir.path().join("bare.rrd"),
        None,
        &registry,
        &ReplayOptions {
            iterations: Some(vec![0, 99_999]),
        },
    )
    .unwrap();
    assert_eq!(
        bare.trajectories.1, 1,
        "only iteration 0 asked for (and present)"
    );
    assert!(
        bare.notes.iter().any(|n| n.contains("99999")),
        "{:?}",
        bare.notes
    );
    assert!(!bare.entities.iter().any(|e| e.starts_with("/metrics")));
    assert!(
        std::fs::metadata(dir.path().join("bare.rrd"))
            .unwrap()
            .len()
            > 500
    );
    // The MCAP path works as RUN too.
    assert_eq!(
        cli(&["replay", s(&mcap), "--out", s(&dir.path().join("p.rrd"))]),
        0
    );
    assert_eq!(cli(&["replay", "ffffffff", "--results", s(&results)]), 2);
    // Blueprints, one per environment.
    let bp = dir.path().join("bp");
    assert_eq!(cli(&["replay", "--blueprints", s(&bp)]), 0);
    for env in registry.envs() {
        let f = bp.join(format!("{}.rbl", env.name()));
        assert!(
            std::fs::metadata(&f).unwrap().len() > 200,
            "{}",
            f.display()
        );
    }
}

const SCENES: &str = r#"
name = "scenes"
seeds = [0]
[leaderboard]
metric = "cost"
[[env]]
name = "pendulum"
horizon = 10
scene = [
  { name = "ceiling", role = "obstacle", shape = "box", center = [0.0, 0.0, 1.75], size = [4.0, 4.0, 0.5] },
  { name = "top", role = "gate", shape = "sphere", center = [0.0, 0.0, 1.0], size = [0.3] },
  { name = "hoop", role = "waypoint", shape = "cylinder", center = [0.0, 0.0, -1.0], size = [0.2, 0.05] },
]
[[env]]
name = "cartpole"
horizon = 10
[[env]]
name = "arm"
horizon = 10
[[env]]
name = "quadrotor"
horizon = 10
[[env]]
name = "rocket"
horizon = 10
[[method]]
name = "oc.ddp"
"#;

#[test]
fn recordings_draw_every_environment_and_its_scene() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scenes.toml");
    std::fs::write(&path, SCENES).unwrap();
    let results = dir.path().join("results");
    let registry = crate::registry();
    let m = manifest::load(&path, &registry).unwrap();
    assert_eq!(
        cli(&["run", s(&path), "--results", s(&results), "--quiet"]),
        0
    );
    let store = Store::open(&results.join("oclab.db")).unwrap();
    // The bodies each environment's geometry names (plugins/envs/*/src/geometry.rs), and the
    // arm's links from its URDF.
    let arm_links: Vec<String> = {
        let arm = registry.env("arm").unwrap();
        let built = arm
            .build(&oclab_core::Settings::defaults(&arm.options()))
            .unwrap();
        let g = built.geometry.expect("the arm has geometry");
        let p: Vec<f64> = built.params.iter().map(|p| p.default).collect();
        let bodies = g.bodies(&built.x0, None, &p);
        bodies.into_iter().map(|b| b.name).collect()
    };
    assert!(arm_links.len() >= 2, "{arm_links:?}");
    let mut quad: Vec<String> = vec!["hub".into()];
    for part in ["arm", "rotor", "thrust"] {
        quad.extend((1..=4).map(|i| format!("{part}{i}")));
    }
    let expected: Vec<(&str, Vec<String>)> = vec![
        ("pendulum", vec!["rod".into(), "torque".into()]),
        (
            "cartpole",
            vec!["cart".into(), "pole".into(), "force".into()],
        ),
        ("arm", arm_links),
        ("quadrotor", quad),
        ("rocket", vec!["body".into(), "thrust".into()]),
    ];
    for spec in &m.runs {
        let key = spec.key(CODE_VERSION);
        let mcap = results
            .join("runs")
            .join(run_id(&key))
            .join("trajectories.mcap");
        let out = dir.path().join(format!("{}.rrd", spec.env.label));
        let sum = write_recording(&mcap, &out, Some(&store), &registry, &Default::default())
            .unwrap_or_else(|e| panic!("{}: {e}", spec.env.label));
        assert!(sum.geometry, "{}: {:?}", spec.env.label, sum.notes);
        assert!(
            sum.trajectories.2 >= 1,
            "{}: a final trajectory",
            spec.env.label
        );
        let bodies = &expected
            .iter()
            .find(|(e, _)| *e == spec.env.label)
            .unwrap()
            .1;
        // Iterates show their bodies at the last state, which has no control: no arrows.
        let arrow = |b: &str| {
            ["torque", "force", "thrust"]
                .iter()
                .any(|a| b.starts_with(a))
        };
        for b in bodies {
            let roots: &[&str] = if arrow(b) {
                &["/world/final/0"]
            } else {
                &["/world/final/0", "/world/iterates"]
            };
            for root in roots {
                let e = format!("{root}/{b}");
                assert!(
                    sum.entities.contains(&e),
                    "{}: no {e} in {:?}",
                    spec.env.label,
                    sum.entities
                );
            }
        }
        let scene: Vec<&String> = sum
            .entities
            .iter()
            .filter(|e| e.starts_with("/world/scene/"))
            .collect();
        if spec.env.label == "pendulum" {
            assert_eq!(
                scene,
                [
                    "/world/scene/ceiling",
                    "/world/scene/hoop",
                    "/world/scene/top"
                ]
            );
        } else {
            assert!(scene.is_empty(), "{scene:?}");
        }
        let bytes = std::fs::metadata(&out).unwrap().len();
        assert!(bytes > 10_000, "{}: {bytes} bytes", out.display());
    }
}

/// `oclab play --rerun --viewer URL`: a URL that is not rerun's gRPC one is refused naming the
/// flag; a viewer that does not answer is an error naming its URL, within the timeout, and the
/// game's viewer then stops streaming instead of failing each round. (.ci/run streams a whole
/// game to a real `rerun --serve-grpc` and checks what it received.)
#[test]
fn a_viewer_that_is_not_there_is_reported() {
    let bad = super::Viewer::open(Some("http://127.0.0.1:9876"))
        .err()
        .unwrap();
    assert!(
        bad.message.contains("--viewer http://127.0.0.1:9876"),
        "{}",
        bad.message
    );

    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    assert_eq!(run_quickstart(&results, &[]), 0);
    let m = manifest::load(&quickstart_path(), &crate::registry()).unwrap();
    let key = m.runs[0].key(CODE_VERSION);
    let id = run_id(&key);
    let mcap = results.join("runs").join(id).join("trajectories.mcap");
    // A port nothing listens on: bound, then released.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let start = std::time::Instant::now();
    let err = write_recording(
        &mcap,
        oclab_viz::Sink::Viewer(&url),
        None,
        &crate::registry(),
        &ReplayOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains(&url), "{err}");
    assert!(start.elapsed() < std::time::Duration::from_secs(30));
    let mut viewer = super::Viewer::open(Some(&url)).unwrap();
    viewer.show(&crate::registry(), &results, id);
    assert!(viewer.url.is_none(), "streaming stops after a failed round");
}
