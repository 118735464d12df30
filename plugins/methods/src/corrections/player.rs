//! Who corrects the robot: a simulated human who knows θ* (spec ch. 5 §3.8, eqs. 5.45/5.48) or
//! a script of key strokes (a recorded game, e.g. Table 5.2), read with the key maps of the
//! thesis's games (Tables 5.1 and 5.3).

use super::cut::{Correction, ReducedGradient};
use nalgebra::DVector;
use rand::Rng;

/// A key map: key name → correction direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyMap {
    /// No keys: scripts give directions as numbers (`0,1@11`).
    None,
    /// The two-link arm game (Table 5.1): torques on joints 1 and 2.
    Arm,
    /// The quadrotor game (Table 5.3): rotor thrusts `[T1, T2, T3, T4]`.
    Quadrotor,
}

impl KeyMap {
    /// The names of the `keys` setting.
    pub const NAMES: [&'static str; 3] = ["none", "arm", "quadrotor"];

    /// Parses a name of [`KeyMap::NAMES`].
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "none" => Some(Self::None),
            "arm" => Some(Self::Arm),
            "quadrotor" => Some(Self::Quadrotor),
            _ => None,
        }
    }

    /// The keys, their directions and meanings.
    pub fn keys(self) -> &'static [(&'static str, &'static [f64], &'static str)] {
        match self {
            Self::None => &[],
            Self::Arm => &[
                ("up", &[1.0, 0.0], "counter-clockwise torque on joint 1"),
                ("down", &[-1.0, 0.0], "clockwise torque on joint 1"),
                ("left", &[0.0, 1.0], "counter-clockwise torque on joint 2"),
                ("right", &[0.0, -1.0], "clockwise torque on joint 2"),
            ],
            Self::Quadrotor => &[
                (
                    "up",
                    &[1.0, 1.0, 1.0, 1.0],
                    "upward force at the centre of mass",
                ),
                ("down", &[-1.0, -1.0, -1.0, -1.0], "downward force"),
                ("w", &[0.0, 1.0, 0.0, -1.0], "negative torque about body x"),
                ("s", &[0.0, -1.0, 0.0, 1.0], "positive torque about body x"),
                ("a", &[1.0, 0.0, -1.0, 0.0], "negative torque about body y"),
                ("d", &[-1.0, 0.0, 1.0, 0.0], "positive torque about body y"),
            ],
        }
    }

    /// The direction of `key`.
    pub fn direction(self, key: &str) -> Option<&'static [f64]> {
        self.keys()
            .iter()
            .find(|(name, _, _)| *name == key)
            .map(|(_, a, _)| *a)
    }

    fn names(self) -> String {
        self.keys()
            .iter()
            .map(|(n, _, _)| *n)
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One round of a script.
#[derive(Clone, Debug, PartialEq)]
pub enum Round {
    /// These corrections (none: the player watched and let it pass).
    Correct(Vec<Correction>),
    /// The player accepts the motion: the game ends.
    Done,
}

/// Parses a player script: one line per round, in order, optionally numbered (`3: …`);
/// a round is `done`, `none` (or empty after its number), or key strokes `KEY@t` — a key of
/// `keys`, keys pressed together joined by `+` (`up+left@10`, their directions add), or a
/// direction as numbers (`0,-1@34`). `#` starts a comment. `m` is the control dimension and
/// `horizon` the number of control steps (`t` must be below it). The error names the line.
pub fn parse_script(
    text: &str,
    keys: KeyMap,
    m: usize,
    horizon: usize,
) -> Result<Vec<Round>, String> {
    Ok(script_rounds(text, keys, m, horizon)?
        .into_iter()
        .map(|(round, _)| round)
        .collect())
}

/// [`parse_script`], with each round's text (its line without number and comment; `none` for
/// an empty one), as a game replays it.
pub fn script_rounds(
    text: &str,
    keys: KeyMap,
    m: usize,
    horizon: usize,
) -> Result<Vec<(Round, &str)>, String> {
    let mut rounds: Vec<(Round, &str)> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let at = |why: String| format!("script line {}: {why} (in `{}`)", i + 1, raw.trim());
        let body = match line.split_once(':') {
            Some((num, rest)) => {
                let expected = rounds.len() + 1;
                match num.trim().parse::<usize>() {
                    Ok(k) if k == expected => rest.trim(),
                    _ => {
                        return Err(at(format!(
                        "`{}` should be the round number {expected} (rounds are listed in order)",
                        num.trim()
                    )))
                    }
                }
            }
            None => line,
        };
        if matches!(rounds.last(), Some((Round::Done, _))) {
            return Err(at("a round after `done` (the game has ended)".into()));
        }
        let round = match body {
            "done" => Round::Done,
            "" | "none" => Round::Correct(Vec::new()),
            _ => Round::Correct(
                body.split_whitespace()
                    .map(|item| stroke(item, keys, m, horizon).map_err(&at))
                    .collect::<Result<_, _>>()?,
            ),
        };
        rounds.push((round, if body.is_empty() { "none" } else { body }));
    }
    if rounds.is_empty() {
        return Err("the script has no rounds (one line per round: key strokes such as `left@11`, `none` or `done`)".into());
    }
    Ok(rounds)
}

/// One stroke `KEY[+KEY…]@t` or `a1,a2,…@t`.
fn stroke(item: &str, keys: KeyMap, m: usize, horizon: usize) -> Result<Correction, String> {
    let (what, time) = item.split_once('@').ok_or_else(|| {
        format!("`{item}` is not a stroke `KEY@t` (a key, or a direction such as 0,1, then @ and the control step)")
    })?;
    let t: usize = time
        .parse()
        .map_err(|_| format!("`{time}` is not a control step (a whole number ≥ 0)"))?;
    if t >= horizon {
        return Err(format!(
            "step {t} is outside the horizon (control steps 0 … {})",
            horizon.saturating_sub(1)
        ));
    }
    let numbers: Result<Vec<f64>, _> = what.split(',').map(str::parse::<f64>).collect();
    let a = match numbers {
        Ok(a) => a,
        Err(_) => {
            let mut sum = vec![0.0; m];
            for key in what.split('+') {
                let dir = keys.direction(key).ok_or_else(|| match keys {
                    KeyMap::None => format!(
                        "`{key}` is not a direction of {m} numbers, and no key map is set (settings.keys = \"arm\" or \"quadrotor\")"
                    ),
                    _ => format!(
                        "`{key}` is not a key of the {keys:?} map ({}) nor a direction of numbers",
                        keys.names()
                    ),
                })?;
                if dir.len() != m {
                    return Err(format!(
                        "the {keys:?} key map gives {} numbers per key, the robot has {m} controls",
                        dir.len()
                    ));
                }
                sum.iter_mut().zip(dir).for_each(|(s, d)| *s += d);
            }
            sum
        }
    };
    if a.len() != m {
        return Err(format!(
            "the direction `{what}` has {} numbers, the robot has {m} controls",
            a.len()
        ));
    }
    if a.iter().any(|v| !v.is_finite()) || a.iter().all(|&v| v == 0.0) {
        return Err(format!(
            "the direction `{what}` is zero or not finite (a zero correction says nothing; keys pressed together must not cancel)"
        ));
    }
    Ok(Correction {
        t,
        a: DVector::from_vec(a),
    })
}

/// The simulated human of §5.5: at `per_round` steps drawn uniformly from `earliest ..= latest`,
/// the direction `a = −sign(∇_{u_t} J(u, θ*))` (entry-wise; zero entries stay zero, and a step
/// whose gradient block is zero is skipped: a zero correction would be the empty cut 0 < 0).
pub fn simulated(
    grad: &ReducedGradient,
    truth: &DVector<f64>,
    earliest: usize,
    latest: usize,
    per_round: usize,
    rng: &mut impl Rng,
) -> Vec<Correction> {
    let steepest = grad.gradient(truth);
    (0..per_round)
        .filter_map(|_| {
            let t = rng.random_range(earliest..=latest);
            let a = steepest[t].map(|g| if g == 0.0 { 0.0 } else { -g.signum() });
            (a.iter().any(|&v| v != 0.0)).then_some(Correction { t, a })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_5_2_script_parses_with_the_arm_keys() {
        // Spec T5-10: the key maps, keys pressed together, and steps below the horizon.
        let script = "# Table 5.2\n1: left@11\n2: left@16\n3: down@34\n4: done\n";
        let rounds = parse_script(script, KeyMap::Arm, 2, 50).unwrap();
        let first = Correction {
            t: 11,
            a: DVector::from_vec(vec![0.0, 1.0]),
        };
        assert_eq!(rounds[0], Round::Correct(vec![first]));
        assert_eq!(rounds[3], Round::Done);
        let both = parse_script("up+left@10 0,-1@3\nnone", KeyMap::Arm, 2, 50).unwrap();
        match &both[0] {
            Round::Correct(c) => {
                assert_eq!(c[0].a.as_slice(), &[1.0, 1.0]);
                assert_eq!((c[1].t, c[1].a.as_slice()), (3, &[0.0, -1.0][..]));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(both[1], Round::Correct(vec![]));
        let quad = parse_script("up@8 up@20\ndown@14\n\ns@13", KeyMap::Quadrotor, 4, 50).unwrap();
        assert_eq!(quad.len(), 3);
        assert_eq!(
            KeyMap::Quadrotor.direction("s"),
            Some(&[0.0, -1.0, 0.0, 1.0][..])
        );
    }

    #[test]
    fn malformed_scripts_name_the_line_and_the_reason() {
        let err = |text: &str, keys| parse_script(text, keys, 2, 50).unwrap_err();
        for (text, keys, line, reason) in [
            (
                "left@11\ndwn@3",
                KeyMap::Arm,
                "line 2",
                "not a key of the Arm map",
            ),
            ("left@50", KeyMap::Arm, "line 1", "outside the horizon"),
            ("left", KeyMap::Arm, "line 1", "not a stroke"),
            ("up+down@4", KeyMap::Arm, "line 1", "zero"),
            ("1,0,0@4", KeyMap::None, "line 1", "has 3 numbers"),
            ("up@4", KeyMap::None, "line 1", "no key map"),
            ("up@4", KeyMap::Quadrotor, "line 1", "4 numbers per key"),
            ("1: up@1\n3: up@2", KeyMap::Arm, "line 2", "round number 2"),
            ("done\nup@2", KeyMap::Arm, "line 2", "after `done`"),
            ("up@-1", KeyMap::Arm, "line 1", "not a control step"),
        ] {
            let e = err(text, keys);
            assert!(e.contains(line) && e.contains(reason), "{text}: {e}");
        }
        assert!(err("# only a comment", KeyMap::Arm).contains("no rounds"));
    }
}
