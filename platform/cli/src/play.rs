//! `oclab play`: the human–robot games of thesis §5.6. The robot plans; its motion is sketched
//! in the terminal and played step by step; the player presses keys while it plays ([`live`];
//! typed strokes such as `left@11` when input is piped); the robot learns from them
//! by `corrections` and plans again — until the rapier check finds the plan clear of every
//! obstacle and through every gate, or the round limit. Each round is one run of the game's
//! manifest (`experiments/corrections/game_<name>.toml`) whose `script` setting holds the rounds
//! played so far, so every round is in the store and its MCAP log, and `oclab replay` shows it.

use crate::{registry, Failure};
use oclab_core::identity::CODE_VERSION;
use oclab_core::manifest::{self, Override, RunSpec};
use oclab_core::runner::{run_manifest, RunOptions};
use oclab_core::scene::{Geometry, Role, SceneObject, Shape};
use oclab_core::store::{RunStatus, Store};
use oclab_core::trajlog::{read_trajectories, Channel};
use oclab_methods::corrections::{parse_script, script_rounds, KeyMap};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

mod live;

/// A game of thesis §5.6.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Game {
    /// The two-link arm past a block to the upright pose (§5.6.1, keys of Table 5.1).
    Arm,
    /// The quadrotor through a gate to its landing point (§5.6.2, keys of Table 5.3).
    Quadrotor,
}

impl Game {
    fn manifest(self) -> (&'static str, &'static str) {
        match self {
            Game::Arm => (
                "experiments/corrections/game_arm.toml",
                include_str!("../../../experiments/corrections/game_arm.toml"),
            ),
            Game::Quadrotor => (
                "experiments/corrections/game_quadrotor.toml",
                include_str!("../../../experiments/corrections/game_quadrotor.toml"),
            ),
        }
    }
    fn keys(self) -> KeyMap {
        match self {
            Game::Arm => KeyMap::Arm,
            Game::Quadrotor => KeyMap::Quadrotor,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Game::Arm => "arm",
            Game::Quadrotor => "quadrotor",
        }
    }
}

/// Arguments of `oclab play`.
#[derive(clap::Args)]
pub struct PlayArgs {
    /// The game.
    game: Game,
    /// Play the rounds of this file instead of asking (one line per round, as typed; `#`
    /// comments): a recorded game replayed.
    #[arg(long)]
    script: Option<PathBuf>,
    /// Results folder: every round is a run of the game's experiment there.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// Most rounds of corrections.
    #[arg(long, default_value_t = 10)]
    rounds: usize,
    /// Also show each round live in the rerun viewer, and write its recording,
    /// results/runs/<run-id>/run.rrd. The viewer (`rerun` on PATH:
    /// `pip install rerun-sdk==0.36.3`) is started unless one already listens on rerun's port
    /// 9876 or --viewer names one. Needs a binary built with `--features rerun`.
    #[arg(long)]
    rerun: bool,
    /// With --rerun: stream the rounds to the rerun viewer (or `rerun --serve-grpc`) at this
    /// gRPC URL instead of starting one, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, value_name = "URL", requires = "rerun")]
    viewer: Option<String>,
}

/// The key maps, for `oclab play --help`.
pub fn keys_help() -> String {
    let mut out = String::from(
        "Each round the robot's motion plays in the terminal, one control step at a time: press \
         the keys below while it plays to correct it at the step shown (keys pressed at one step \
         act together); then Enter sends the corrections (with none, Enter accepts the motion), \
         Space plays the motion again, Backspace clears, Esc quits.\n\n\
         With input piped (not a terminal), type each round's corrections as a line instead: \
         KEY@STEP (e.g. left@11: the key pressed when the robot was at control step 11), several \
         separated by spaces, keys pressed together joined by + (up+left@10); `none` to let the \
         robot try again unchanged, `done` to accept the motion, `quit` to stop. A --script file \
         holds such lines, one per round.\n",
    );
    for (game, keys, table) in [
        ("arm", KeyMap::Arm, "Table 5.1"),
        ("quadrotor", KeyMap::Quadrotor, "Table 5.3"),
    ] {
        out.push_str(&format!(
            "\nKeys of `oclab play {game}` (thesis {table}):\n"
        ));
        for (key, a, meaning) in keys.keys() {
            out.push_str(&format!("  {key:<6} a = {a:?}  {meaning}\n"));
        }
    }
    out.push_str(
        "\nExample: oclab play arm --script experiments/corrections/table_5_2.keys (the game of Table 5.2)",
    );
    out
}

/// Plays the game.
pub fn play(args: PlayArgs) -> Result<(), Failure> {
    if args.rerun && !cfg!(feature = "rerun") {
        return Err(crate::replay::not_built("oclab play --rerun"));
    }
    let registry = registry();
    let (path, text) = args.game.manifest();
    let path = Path::new(path);
    let build = |script: &str| {
        let set = Override {
            path: "corrections.script".into(),
            value: toml::Value::String(script.into()),
        };
        manifest::parse_with(path, text, &registry, &[set]).map_err(Failure::input)
    };
    let first = build("done")?;
    let spec = first.runs[0].clone();
    let keys = args.game.keys();
    let (m, horizon) = (spec.env.built.model.info().m(), spec.env.horizon);
    let mut scripted = match &args.script {
        Some(file) => Some(read_script(file, keys, m, horizon)?.into_iter()),
        None => None,
    };
    // In a terminal the motion plays and the player presses keys; piped input is read as lines.
    let keyboard = match scripted.is_some() {
        true => None,
        false => live::Keyboard::open(),
    };
    if keyboard.is_none() {
        println!("{}", keys_line(keys));
    }
    #[cfg(feature = "rerun")]
    let mut viewer = match args.rerun {
        true => Some(crate::replay::Viewer::open(args.viewer.as_deref())?),
        false => None,
    };
    let state_names = &spec.env.built.model.info().states;
    let replayed = scripted.is_some();
    let mut played: Vec<String> = Vec::new();
    let mut accepted = false;
    let mut rounds = || -> Result<(), Failure> {
        for round in 1..=args.rounds + 1 {
            let script = played
                .iter()
                .map(String::as_str)
                .chain(["done"])
                .collect::<Vec<_>>();
            let manifest = build(&script.join("\n"))?;
            let shown = run_round(&manifest, &args.results)?;
            #[cfg(feature = "rerun")]
            if args.rerun && crate::replay::after_run(&manifest, &registry, &args.results) > 0 {
                println!(
                    "rerun: {}/runs/{}/run.rrd",
                    args.results.display(),
                    shown.id
                );
            }
            #[cfg(feature = "rerun")]
            if let Some(viewer) = viewer.as_mut() {
                viewer.show(&registry, &args.results, &shown.id);
            }
            let verdict = verdict(&spec, &shown.states, &shown.params)?;
            println!(
                "\nround {round}: θ = [{}], cost {:.3}, {}",
                shown
                    .theta
                    .iter()
                    .map(|v| format!("{v:.2}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                shown.cost,
                verdict.describe()
            );
            if let Some(geometry) = &spec.env.built.geometry {
                println!(
                    "{}",
                    sketch(
                        geometry.as_ref(),
                        &spec.env.scene,
                        &shown.states,
                        &shown.params
                    )
                );
            }
            println!("(run {} in {})", shown.id, args.results.display());
            if verdict.accomplished() {
                println!("mission accomplished after {} round(s) of corrections: θ = the learned weights of run {}", round - 1, shown.id);
                return Ok(());
            }
            if round > args.rounds {
                println!("round limit ({}) reached", args.rounds);
                return Ok(());
            }
            let line = match scripted.as_mut() {
                Some(lines) => match lines.next() {
                    Some(line) => {
                        println!("correction> {line}");
                        line
                    }
                    None => {
                        println!("the script has no more rounds");
                        return Ok(());
                    }
                },
                None => match &keyboard {
                    Some(keyboard) => {
                        keyboard.forget_pending();
                        let frame = live::frame_time(horizon);
                        match live::watch(keyboard, keys, m, &shown.states, state_names, frame)? {
                            live::Answer::Line(line) => line,
                            live::Answer::Quit => return Ok(()),
                        }
                    }
                    None => match ask(keys, m, horizon)? {
                        Some(line) => line,
                        None => return Ok(()),
                    },
                },
            };
            match line.as_str() {
                "done" => {
                    println!(
                        "accepted by the player: θ = the learned weights of run {}",
                        shown.id
                    );
                    accepted = true;
                    return Ok(());
                }
                "quit" => return Ok(()),
                _ => played.push(line),
            }
        }
        Ok(())
    };
    let outcome = rounds();
    // A game played by hand is kept as a script, so that it can be replayed and studied.
    if !replayed && !played.is_empty() {
        let file = save_game(&args.results, args.game, &played, accepted)?;
        println!(
            "your strokes: {} (play them again: oclab play {} --script {})",
            file.display(),
            args.game.name(),
            file.display()
        );
    }
    outcome
}

/// Writes the rounds of a game played by hand to `<results>/games/<game>-<time>.keys`, as
/// `--script` reads them (`done` last when the player accepted the motion).
fn save_game(
    results: &Path,
    game: Game,
    played: &[String],
    accepted: bool,
) -> Result<PathBuf, Failure> {
    let dir = results.join("games");
    let io = |e: std::io::Error| {
        Failure::input(format!("{}: cannot write the game: {e}", dir.display()))
    };
    std::fs::create_dir_all(&dir).map_err(io)?;
    let time = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let file = dir.join(format!("{}-{time}.keys", game.name()));
    let mut text = format!(
        "# oclab play {}: the strokes of a game played by hand, one round a line\n",
        game.name()
    );
    for line in played
        .iter()
        .map(String::as_str)
        .chain(accepted.then_some("done"))
    {
        text.push_str(line);
        text.push('\n');
    }
    std::fs::write(&file, text).map_err(io)?;
    Ok(file)
}

/// The rounds of a script file as typed, each checked (the error names the file and line).
fn read_script(
    file: &Path,
    keys: KeyMap,
    m: usize,
    horizon: usize,
) -> Result<Vec<String>, Failure> {
    let text = std::fs::read_to_string(file)
        .map_err(|e| Failure::input(format!("{}: cannot read the script: {e}", file.display())))?;
    let rounds = script_rounds(&text, keys, m, horizon)
        .map_err(|e| Failure::input(format!("{}: {e}", file.display())))?;
    Ok(rounds
        .into_iter()
        .map(|(_, line)| line.to_string())
        .collect())
}

/// Asks the player for a round's line until it parses; `None` at the end of input.
fn ask(keys: KeyMap, m: usize, horizon: usize) -> Result<Option<String>, Failure> {
    let stdin = std::io::stdin();
    loop {
        print!("correction> ");
        std::io::stdout()
            .flush()
            .map_err(|e| Failure::input(e.to_string()))?;
        let mut line = String::new();
        if stdin
            .lock()
            .read_line(&mut line)
            .map_err(|e| Failure::input(e.to_string()))?
            == 0
        {
            return Ok(None);
        }
        let line = line.trim().to_string();
        match line.as_str() {
            "" => continue,
            "quit" | "done" | "none" => return Ok(Some(line)),
            _ => match parse_script(&line, keys, m, horizon) {
                Ok(_) => return Ok(Some(line)),
                Err(e) => println!(
                    "{}; try again ({})",
                    e.replace("script line 1: ", ""),
                    keys_line(keys)
                ),
            },
        }
    }
}

fn keys_line(keys: KeyMap) -> String {
    let names: Vec<&str> = keys.keys().iter().map(|(k, _, _)| *k).collect();
    format!(
        "keys: {} — type KEY@STEP (e.g. {}@10), several per round, `none`, `done` or `quit` (oclab play --help: the key map)",
        names.join(", "),
        names[0]
    )
}

/// What one round's run ended with.
struct Shown {
    id: String,
    theta: Vec<f64>,
    cost: f64,
    states: Vec<Vec<f64>>,
    params: Vec<f64>,
}

/// Runs the round's manifest (skipped if the store has it) and reads its final plan.
fn run_round(manifest: &manifest::Manifest, results: &Path) -> Result<Shown, Failure> {
    let opts = RunOptions {
        results: results.to_path_buf(),
        jobs: 1,
        force: false,
        progress: false,
        shard: None,
        take_over: false,
        plan: None,
    };
    run_manifest(manifest, &opts, &AtomicBool::new(false)).map_err(Failure::input)?;
    let spec: &RunSpec = &manifest.runs[0];
    let key = spec.key(CODE_VERSION);
    let store = Store::open(&results.join("oclab.db")).map_err(Failure::input)?;
    let run = store.find_run(&key).map_err(Failure::input)?;
    let id = oclab_core::identity::run_id(&key);
    if run.status != RunStatus::Finished {
        return Err(Failure::runs(format!(
            "the round's run {id} {:?}: {}",
            run.status,
            run.error.unwrap_or_default()
        )));
    }
    let file = read_trajectories(&results.join("runs").join(id).join("trajectories.mcap"))
        .map_err(Failure::input)?;
    let last = file
        .on(Channel::Final)
        .last()
        .ok_or_else(|| Failure::runs(format!("run {id} logged no final trajectory")))?;
    let params = spec.env.param_vector();
    let finals = store.final_metrics(&key).map_err(Failure::input)?;
    let theta = spec
        .env
        .learn
        .iter()
        .map(|name| {
            finals
                .iter()
                .find(|(n, _, _)| *n == format!("theta/{name}"))
                .map_or(f64::NAN, |(_, v, _)| *v)
        })
        .collect();
    Ok(Shown {
        id: id.to_string(),
        theta,
        cost: last.cost.unwrap_or(f64::NAN),
        states: last.x.clone(),
        params,
    })
}

/// The rapier check of a plan against the scene.
struct Verdict {
    first_collision: Option<usize>,
    clearance: f64,
    gates: usize,
    gates_passed: usize,
}

impl Verdict {
    fn accomplished(&self) -> bool {
        self.first_collision.is_none() && self.gates_passed == self.gates
    }
    fn describe(&self) -> String {
        let contact = match self.first_collision {
            Some(t) => format!("touches an obstacle at step {t}"),
            None if self.clearance.is_finite() => {
                format!("clear of the obstacles by {:.2}", self.clearance)
            }
            None => "no obstacle".into(),
        };
        format!(
            "{contact}, through {} of {} gate(s)",
            self.gates_passed, self.gates
        )
    }
}

fn verdict(spec: &RunSpec, states: &[Vec<f64>], params: &[f64]) -> Result<Verdict, Failure> {
    let physics = spec.env.built.physics.as_ref().ok_or_else(|| {
        Failure::input(format!(
            "the `{}` environment has no physics checks",
            spec.env.plugin
        ))
    })?;
    let c = physics
        .clearance(states, params, &spec.env.scene)
        .map_err(Failure::runs)?;
    Ok(Verdict {
        first_collision: c.first_collision,
        clearance: c.min_clearance,
        gates: spec
            .env
            .scene
            .iter()
            .filter(|o| o.role == Role::Gate)
            .count(),
        gates_passed: c.gates_passed,
    })
}

/// A text sketch of a motion in the plane of the two horizontal-or-up axes: the bodies at five
/// moments (digits 0–4 at steps 0, T/4, T/2, 3T/4, T), their paths (`.`), obstacles (`#`) and
/// gates (`o`).
pub fn sketch(
    geometry: &dyn Geometry,
    scene: &[SceneObject],
    states: &[Vec<f64>],
    params: &[f64],
) -> String {
    const COLS: usize = 72;
    const ROWS: usize = 26;
    // The arm moves in x–y (up y); the quadrotor is seen from above (x–y, up z).
    let plane = |p: &[f64; 3]| (p[0], p[1]);
    let points = |shape: &Shape| -> Vec<(f64, f64)> {
        match shape {
            Shape::Capsule { from, to, .. } => (0..=8)
                .map(|i| {
                    let w = i as f64 / 8.0;
                    let p = [0, 1, 2].map(|k| from[k] + w * (to[k] - from[k]));
                    plane(&p)
                })
                .collect(),
            Shape::Ball { center, .. }
            | Shape::Cuboid { center, .. }
            | Shape::Cylinder { center, .. } => {
                vec![plane(center)]
            }
            Shape::Arrow { .. } => Vec::new(),
        }
    };
    let last = states.len().saturating_sub(1);
    let moments: Vec<usize> = (0..5).map(|j| j * last / 4).collect();
    let path: Vec<(f64, f64)> = states
        .iter()
        .flat_map(|x| geometry.bodies(x, None, params))
        .flat_map(|b| points(&b.shape))
        .collect();
    let extent = |shape: &Shape| -> Vec<(f64, f64)> {
        match shape {
            Shape::Cuboid {
                center,
                half_extents,
                ..
            } => vec![
                plane(&[
                    center[0] - half_extents[0],
                    center[1] - half_extents[1],
                    0.0,
                ]),
                plane(&[
                    center[0] + half_extents[0],
                    center[1] + half_extents[1],
                    0.0,
                ]),
            ],
            Shape::Ball { center, radius } => vec![
                plane(&[center[0] - radius, center[1] - radius, 0.0]),
                plane(&[center[0] + radius, center[1] + radius, 0.0]),
            ],
            other => points(other),
        }
    };
    let all: Vec<(f64, f64)> = path
        .iter()
        .copied()
        .chain(scene.iter().flat_map(|o| extent(&o.shape)))
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in &all {
        (x0, x1, y0, y1) = (x0.min(*x), x1.max(*x), y0.min(*y), y1.max(*y));
    }
    // One row is twice as tall as a column is wide.
    let unit = ((x1 - x0) / (COLS - 1) as f64)
        .max((y1 - y0) / (ROWS - 1) as f64 * 0.5)
        .max(1e-9);
    let rows = (((y1 - y0) / (2.0 * unit)).ceil() as usize + 1).min(ROWS);
    let mut grid = vec![vec![' '; COLS]; rows];
    let cell = |x: f64, y: f64| -> Option<(usize, usize)> {
        let c = ((x - x0) / unit).round();
        let r = ((y1 - y) / (2.0 * unit)).round();
        (c >= 0.0 && r >= 0.0 && (c as usize) < COLS && (r as usize) < rows)
            .then_some((r as usize, c as usize))
    };
    for object in scene {
        let mark = match object.role {
            Role::Obstacle => '#',
            Role::Gate => 'o',
            Role::Waypoint => '+',
        };
        let inside = |x: f64, y: f64| match &object.shape {
            Shape::Cuboid {
                center,
                half_extents,
                ..
            } => {
                (x - center[0]).abs() <= half_extents[0] && (y - center[1]).abs() <= half_extents[1]
            }
            Shape::Ball { center, radius } => (x - center[0]).hypot(y - center[1]) <= *radius,
            _ => false,
        };
        for (r, row) in grid.iter_mut().enumerate() {
            for (c, ch) in row.iter_mut().enumerate() {
                let (x, y) = (x0 + c as f64 * unit, y1 - r as f64 * 2.0 * unit);
                if inside(x, y) {
                    *ch = mark;
                }
            }
        }
        if let Shape::Ball { center, .. } = &object.shape {
            if let Some((r, c)) = cell(center[0], center[1]) {
                grid[r][c] = mark;
            }
        }
    }
    for (x, y) in &path {
        if let Some((r, c)) = cell(*x, *y) {
            if grid[r][c] == ' ' {
                grid[r][c] = '.';
            }
        }
    }
    for (j, &t) in moments.iter().enumerate() {
        let digit = char::from(b'0' + j as u8);
        for b in geometry.bodies(&states[t], None, params) {
            for (x, y) in points(&b.shape) {
                if let Some((r, c)) = cell(x, y) {
                    grid[r][c] = digit;
                }
            }
        }
    }
    let mut out: String = grid
        .iter()
        .map(|row| row.iter().collect::<String>().trim_end().to_string())
        .collect::<Vec<_>>()
        .join("\n");
    out.push_str(&format!(
        "\n0–4: the robot at steps {}; . its path; # obstacle; o gate or target",
        moments
            .iter()
            .map(|t| t.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_game_played_by_hand_is_saved_as_the_script_that_replays_it() {
        let dir = tempfile::tempdir().unwrap();
        let played = ["left@11 up@20".to_string(), "none".to_string()];
        let file = save_game(dir.path(), Game::Arm, &played, true).unwrap();
        assert!(file.starts_with(dir.path().join("games")));
        let rounds = read_script(&file, KeyMap::Arm, 2, 50).unwrap();
        assert_eq!(rounds, ["left@11 up@20", "none", "done"]);
    }
}
