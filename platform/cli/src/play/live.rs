//! Live play in a terminal: the robot's motion plays step by step, and the keys the player
//! presses while it plays are the round's corrections, each at the control step shown when it
//! was pressed — the thesis's players pressed keys while watching the robot (§5.6).

use crate::Failure;
use console::{Key, Term};
use oclab_methods::corrections::{parse_script, KeyMap};
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// How long one playback of a motion lasts, whatever its horizon (within [`FRAMES`]).
const PLAYBACK: Duration = Duration::from_secs(6);
/// The shortest and longest time a control step is shown.
const FRAMES: (Duration, Duration) = (Duration::from_millis(60), Duration::from_millis(400));

/// The terminal's keys, read on a thread of their own so that a motion can play while the
/// player presses them.
pub struct Keyboard {
    keys: Receiver<Key>,
    /// The terminal's settings before the game: the reader thread keeps the terminal raw
    /// while it waits for a key, so they are put back when the game ends.
    #[cfg(unix)]
    saved: Option<libc::termios>,
}

impl Keyboard {
    /// The keyboard when the game runs in a terminal; `None` when input or output is piped
    /// (the game then reads typed lines).
    pub fn open() -> Option<Self> {
        let term = Term::stdout();
        if !term.is_term() || !std::io::stdin().is_terminal() {
            return None;
        }
        #[cfg(unix)]
        let saved = {
            let mut t = std::mem::MaybeUninit::<libc::termios>::uninit();
            // SAFETY: tcgetattr writes a termios into `t` when it returns 0.
            (unsafe { libc::tcgetattr(libc::STDIN_FILENO, t.as_mut_ptr()) } == 0)
                .then(|| unsafe { t.assume_init() })
        };
        let (send, keys) = mpsc::channel();
        std::thread::spawn(move || {
            while let Ok(key) = term.read_key() {
                // Ctrl-C reaches a raw terminal as a key, not as the signal. console has put
                // the terminal back after the read: interrupt the game as Ctrl-C would.
                #[cfg(unix)]
                if quits(&key) && key != Key::Escape {
                    // SAFETY: raising a signal in this process.
                    unsafe { libc::raise(libc::SIGINT) };
                }
                if send.send(key).is_err() {
                    break;
                }
            }
        });
        Some(Self {
            keys,
            #[cfg(unix)]
            saved,
        })
    }

    /// Drops the keys pressed before now (while a round was being computed): a correction
    /// belongs to the motion it was pressed during.
    pub fn forget_pending(&self) {
        while self.keys.try_recv().is_ok() {}
    }

    /// Keys from `keys` instead of a terminal (tests).
    #[cfg(test)]
    fn from(keys: Receiver<Key>) -> Self {
        Self {
            keys,
            #[cfg(unix)]
            saved: None,
        }
    }
}

impl Drop for Keyboard {
    fn drop(&mut self) {
        #[cfg(unix)]
        if let Some(t) = &self.saved {
            // SAFETY: `t` is the terminal's own earlier settings.
            unsafe { libc::tcsetattr(libc::STDIN_FILENO, libc::TCSADRAIN, t) };
        }
    }
}

/// How long each control step of a `horizon`-step motion is shown.
pub fn frame_time(horizon: usize) -> Duration {
    (PLAYBACK / horizon.max(1) as u32).clamp(FRAMES.0, FRAMES.1)
}

/// What the player answered to a motion.
#[derive(Debug, PartialEq)]
pub enum Answer {
    /// The round's line, as a script holds it: corrections (`left@11 up+left@20`), or `done`.
    Line(String),
    /// Stop the game.
    Quit,
}

/// The keys pressed while a motion played, by control step.
#[derive(Debug, Default)]
struct Strokes(BTreeMap<usize, Vec<&'static str>>);

impl Strokes {
    /// Records `key` at step `t` if it is a key of `keys` (keys at the same step are pressed
    /// together); returns whether it was.
    fn press(&mut self, keys: KeyMap, key: &Key, t: usize) -> bool {
        let Some(name) = key_name(keys, key) else {
            return false;
        };
        let at = self.0.entry(t).or_default();
        if !at.contains(&name) {
            at.push(name);
        }
        true
    }
    /// The round's line: `KEY[+KEY…]@t …`, or `done` when no key was pressed.
    fn line(&self) -> String {
        if self.0.is_empty() {
            return "done".into();
        }
        let strokes: Vec<String> = (self.0.iter())
            .map(|(t, names)| format!("{}@{t}", names.join("+")))
            .collect();
        strokes.join(" ")
    }
}

/// The name in `keys` of a pressed key: the arrows are `up`, `down`, `left`, `right`, letters
/// themselves.
fn key_name(keys: KeyMap, key: &Key) -> Option<&'static str> {
    let name = match key {
        Key::ArrowUp => "up".to_string(),
        Key::ArrowDown => "down".to_string(),
        Key::ArrowLeft => "left".to_string(),
        Key::ArrowRight => "right".to_string(),
        Key::Char(c) => c.to_lowercase().to_string(),
        _ => return None,
    };
    keys.keys().iter().map(|(k, _, _)| *k).find(|k| *k == name)
}

/// Whether a key stops the game: Esc, or Ctrl-C (a plain character while the terminal is raw).
fn quits(key: &Key) -> bool {
    matches!(key, Key::Escape | Key::CtrlC | Key::Char('\u{3}'))
}

/// Plays the motion `states` (one per step, named `names`) until the player answers: the keys
/// of `keys` pressed while it plays are corrections at the step shown, `frame` long each;
/// Enter sends them (none: accepts the motion), Space plays the motion again, Backspace
/// clears the corrections, Esc quits.
pub fn watch(
    keyboard: &Keyboard,
    keys: KeyMap,
    m: usize,
    states: &[Vec<f64>],
    names: &[String],
    frame: Duration,
) -> Result<Answer, Failure> {
    let horizon = states.len().saturating_sub(1);
    let mut strokes = Strokes::default();
    println!(
        "watch the motion: press {} while it plays to correct it at that step · Enter: send · \
         Space: watch again · Backspace: clear · Esc: quit",
        keys.keys()
            .iter()
            .map(|(k, _, _)| *k)
            .collect::<Vec<_>>()
            .join(" ")
    );
    loop {
        let mut sent = false;
        'play: for (t, state) in states[..horizon].iter().enumerate() {
            draw(t, horizon, state, names, &strokes)?;
            let until = Instant::now() + frame;
            loop {
                match keyboard
                    .keys
                    .recv_timeout(until.saturating_duration_since(Instant::now()))
                {
                    Ok(key) if quits(&key) => {
                        println!();
                        return Ok(Answer::Quit);
                    }
                    Ok(Key::Enter) => {
                        sent = true;
                        break 'play;
                    }
                    Ok(Key::Backspace) => {
                        strokes = Strokes::default();
                        draw(t, horizon, state, names, &strokes)?;
                    }
                    Ok(key) => {
                        if strokes.press(keys, &key, t) {
                            draw(t, horizon, state, names, &strokes)?;
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => break,
                    Err(RecvTimeoutError::Disconnected) => return Ok(Answer::Quit),
                }
            }
        }
        println!();
        let mut prompt = true;
        loop {
            if sent {
                let line = strokes.line();
                match parse_script(&line, keys, m, horizon) {
                    Ok(_) => return Ok(Answer::Line(line)),
                    Err(e) => {
                        println!("{}: cleared", e.replace("script line 1: ", ""));
                        strokes = Strokes::default();
                    }
                }
            }
            sent = false;
            if prompt {
                println!(
                    "corrections: {} · Enter: {} · Space: watch again · Backspace: clear · Esc: quit",
                    match strokes.0.is_empty() {
                        true => "none".to_string(),
                        false => strokes.line(),
                    },
                    if strokes.0.is_empty() { "accept the motion" } else { "send" }
                );
            }
            prompt = true;
            match keyboard.keys.recv() {
                Ok(key) if quits(&key) => return Ok(Answer::Quit),
                Ok(Key::Enter) => sent = true,
                Ok(Key::Char(' ')) => break,
                Ok(Key::Backspace) => strokes = Strokes::default(),
                // Other keys, and the map's once the motion has played, change nothing.
                Ok(_) => prompt = false,
                Err(_) => return Ok(Answer::Quit),
            }
        }
    }
}

/// One line of the playback, redrawn in place: the step, a bar, the first states, the
/// corrections so far.
fn draw(
    t: usize,
    horizon: usize,
    state: &[f64],
    names: &[String],
    strokes: &Strokes,
) -> Result<(), Failure> {
    const WIDTH: usize = 30;
    let filled = (t + 1) * WIDTH / horizon.max(1);
    let shown = (state.len() / 2).clamp(1, 3);
    let values: Vec<String> = (names.iter().zip(state).take(shown))
        .map(|(n, v)| format!("{n} {v:+.2}"))
        .collect();
    let pressed = match strokes.0.is_empty() {
        true => String::new(),
        false => format!("  · {}", strokes.line()),
    };
    print!(
        "\r  step {t:>3}/{horizon} [{}{}] {}{pressed}\x1b[K",
        "#".repeat(filled),
        "-".repeat(WIDTH - filled),
        values.join("  ")
    );
    std::io::stdout()
        .flush()
        .map_err(|e| Failure::input(format!("cannot write to the terminal: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keyboard(keys: &[Key]) -> Keyboard {
        let (send, recv) = mpsc::channel();
        for k in keys {
            send.send(k.clone()).unwrap();
        }
        // Keep the channel open: a closed one would read as the player leaving.
        std::mem::forget(send);
        Keyboard::from(recv)
    }

    fn motion(steps: usize) -> (Vec<Vec<f64>>, Vec<String>) {
        let states = (0..=steps).map(|t| vec![t as f64, 0.0, 0.0, 0.0]).collect();
        let names = ["q1", "q2", "dq1", "dq2"].map(String::from).to_vec();
        (states, names)
    }

    #[test]
    fn keys_pressed_while_the_motion_plays_are_corrections_at_the_step_shown() {
        let (states, names) = motion(5);
        let frame = Duration::from_millis(1);
        // Queued keys arrive during the first step shown; Enter ends the playback and sends.
        let kb = keyboard(&[Key::ArrowLeft, Key::ArrowUp, Key::ArrowLeft, Key::Enter]);
        let answer = watch(&kb, KeyMap::Arm, 2, &states, &names, frame).unwrap();
        assert_eq!(answer, Answer::Line("left+up@0".into()));
        // Nothing pressed: Enter accepts the motion.
        let kb = keyboard(&[Key::Enter]);
        let answer = watch(&kb, KeyMap::Arm, 2, &states, &names, frame).unwrap();
        assert_eq!(answer, Answer::Line("done".into()));
        // Keys outside the map are ignored; Backspace clears; Esc quits.
        let kb = keyboard(&[Key::Char('w'), Key::ArrowDown, Key::Backspace, Key::Escape]);
        assert_eq!(
            watch(&kb, KeyMap::Arm, 2, &states, &names, frame).unwrap(),
            Answer::Quit
        );
        // Keys pressed together that cancel out are refused and cleared, not sent.
        let kb = keyboard(&[Key::ArrowUp, Key::ArrowDown, Key::Enter, Key::Escape]);
        assert_eq!(
            watch(&kb, KeyMap::Arm, 2, &states, &names, frame).unwrap(),
            Answer::Quit
        );
    }

    #[test]
    fn strokes_are_lines_the_script_parser_reads_back() {
        let mut s = Strokes::default();
        assert!(s.press(KeyMap::Quadrotor, &Key::Char('W'), 3));
        assert!(s.press(KeyMap::Quadrotor, &Key::ArrowUp, 12));
        assert!(
            !s.press(KeyMap::Quadrotor, &Key::ArrowLeft, 12),
            "no `left` in Table 5.3"
        );
        assert!(s.press(KeyMap::Quadrotor, &Key::Char('a'), 12));
        assert_eq!(s.line(), "w@3 up+a@12");
        let rounds = parse_script(&s.line(), KeyMap::Quadrotor, 4, 30).unwrap();
        assert_eq!(rounds.len(), 1);
        assert_eq!(key_name(KeyMap::Arm, &Key::ArrowRight), Some("right"));
        assert_eq!(key_name(KeyMap::Arm, &Key::Char('d')), None);
    }

    #[test]
    fn a_step_is_shown_long_enough_to_react_and_short_enough_to_watch() {
        assert_eq!(frame_time(30), Duration::from_millis(200));
        assert_eq!(frame_time(1000), FRAMES.0);
        assert_eq!(frame_time(2), FRAMES.1);
    }
}
