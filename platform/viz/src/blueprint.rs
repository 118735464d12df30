//! The viewer layout of an environment's recordings, and the application id it matches on.

use crate::{paths, VizError};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial3DView, TimePanel,
    TimeSeriesView, Vertical,
};
use rerun::RecordingStreamBuilder;
use std::path::Path;

/// digits and `_` kept, anything else `-`, so rerun takes it unchanged.
pub fn application_id(env: &str) -> String {
    let clean: String = env
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    format!("oclab-{clean}")
}

/// The viewer layout for an environment's runs: the 3-D scene on the left; on the right the
/// metrics (loss, cost), the learned parameters, and the states and controls of the
/// trajectories. The time panel starts on the `step` time line.
pub fn blueprint(_env: &str) -> Blueprint {
    let scene = Spatial3DView::new("scene")
        .with_origin(paths::WORLD)
        .with_contents([format!("{}/**", paths::WORLD)]);
    let metrics = TimeSeriesView::new("metrics (time line: iteration)")
        .with_origin(paths::METRICS)
        .with_contents([
            format!("{}/**", paths::METRICS),
            format!("- {}/theta/**", paths::METRICS),
            format!("- {}/theta_error", paths::METRICS),
            format!("- {}/time/**", paths::METRICS),
        ]);
    // The methods log the relative parameter error `theta_error` per iteration; a method that
    // logs the parameters themselves does so as `theta/<name>`.
    let params = TimeSeriesView::new("parameter error (time line: iteration)")
        .with_origin(paths::METRICS)
        .with_contents([
            format!("{}/theta_error", paths::METRICS),
            format!("{}/theta/**", paths::METRICS),
        ]);
    let states = TimeSeriesView::new("states (time line: step)")
        .with_origin(paths::STATES)
        .with_contents([format!("{}/**", paths::STATES)]);
    let controls = TimeSeriesView::new("controls (time line: step)")
        .with_origin(paths::CONTROLS)
        .with_contents([format!("{}/**", paths::CONTROLS)]);
    let right = Vertical::new([
        ContainerLike::from(metrics),
        ContainerLike::from(params),
        ContainerLike::from(states),
        ContainerLike::from(controls),
    ]);
    let root = Horizontal::new([ContainerLike::from(scene), ContainerLike::from(right)])
        .with_column_shares([3.0, 2.0]);
    Blueprint::new(root)
        .with_auto_views(false)
        .with_time_panel(TimePanel::new().with_timeline(paths::STEP))
}

/// Saves an environment's [`blueprint`] as a rerun blueprint file (`.rbl`): open it next to a
/// recording (`rerun run.rrd pendulum.rbl`) to get the layout back after changing it.
pub fn write_blueprint(env: &str, path: &Path) -> Result<(), VizError> {
    let err = |e: &dyn std::fmt::Display| VizError::Rerun {
        target: path.display().to_string(),
        reason: e.to_string(),
    };
    let app = rerun::ApplicationId::try_new(application_id(env)).map_err(|e| err(&e))?;
    let rec = RecordingStreamBuilder::new(app)
        .blueprint()
        .send_properties(false)
        .save(path)
        .map_err(|e| err(&e))?;
    blueprint(env)
        .send(
            &rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(|e| err(&e))?;
    rec.flush_blocking().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn application_ids_are_valid() {
        assert_eq!(application_id("pendulum"), "oclab-pendulum");
        assert_eq!(application_id("my env/2"), "oclab-my-env-2");
        // rerun keeps valid ids as they are (it would rename `.` and others, with a hash).
        for env in ["a b", "example.point_mass", "pendulum"] {
            let id = application_id(env);
            assert_eq!(
                rerun::ApplicationId::try_new(id.clone()).unwrap().as_str(),
                id
            );
        }
    }
}
