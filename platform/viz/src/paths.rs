//! The entity paths and time lines of an oclab recording (documented in
//! `platform/viz/README.md`; keep both in step).

/// Time line of the states and controls of a trajectory: the trajectory step `k` (0..=T).
pub const STEP: &str = "step";
/// Time line of learning: the iteration of an iterate or of a metric value.
pub const ITERATION: &str = "iteration";

/// Root of the 3-D scene (right-handed, z up).
pub const WORLD: &str = "/world";
/// Scene objects of the manifest: `/world/scene/<name>` (static).
pub const SCENE: &str = "/world/scene";
/// Demonstrations: `/world/demonstrations/<i>/<body>` over `step`, `…/<i>/trace` (static).
pub const DEMONSTRATIONS: &str = "/world/demonstrations";
/// Final (learned) trajectories: `/world/final/<i>/<body>` over `step`, `…/<i>/trace` (static).
pub const FINAL: &str = "/world/final";
/// Iterates: `/world/iterates/trace` and `/world/iterates/<body>` (bodies at the last step),
/// over `iteration`.
pub const ITERATES: &str = "/world/iterates";
/// States as scalar series: `/states/<channel>/<i>/<state name>` over `step`.
pub const STATES: &str = "/states";
/// Controls as scalar series: `/controls/<channel>/<i>/<control name>` over `step`.
pub const CONTROLS: &str = "/controls";
/// Cost and loss of the iterates from the MCAP log: `/iterates/cost`, `/iterates/loss` over
/// `iteration`.
pub const ITERATE_SCALARS: &str = "/iterates";
/// Every metric of the store: `/metrics/<name>` (a `/` in the name nests), over `iteration`.
pub const METRICS: &str = "/metrics";
/// A markdown note on the run (static).
pub const RUN: &str = "/run";

/// The entity path of a channel's trajectories in the 3-D scene.
pub fn channel_root(channel: oclab_core::trajlog::Channel) -> &'static str {
    use oclab_core::trajlog::Channel;
    match channel {
        Channel::Demonstration => DEMONSTRATIONS,
        Channel::Iterate => ITERATES,
        Channel::Final => FINAL,
    }
}

/// A name made safe as one entity path part (keeps letters, digits, `_`, `-`, `.`).
pub fn part(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "_".into()
    } else {
        s
    }
}

/// `/metrics/<name>`, each `/`-separated piece of the metric name made safe.
pub fn metric(name: &str) -> String {
    let mut p = METRICS.to_string();
    for piece in name.split('/').filter(|s| !s.is_empty()) {
        p.push('/');
        p.push_str(&part(piece));
    }
    p
}

#[cfg(test)]
mod tests {
    #[test]
    fn names_become_safe_paths() {
        assert_eq!(super::metric("solve0/cost"), "/metrics/solve0/cost");
        assert_eq!(super::metric("theta/m c"), "/metrics/theta/m_c");
        assert_eq!(super::part(""), "_");
    }
}
