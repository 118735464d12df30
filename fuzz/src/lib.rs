//! The properties the fuzz targets check, one function per input kind: oclab's rule for bad
//! input is an error naming the file, never a panic. Each function returns whether the input
//! was accepted, and panics (a crash, for the fuzzer) when it breaks the rule.
//!
//! Shared by the AFL++ targets (`targets/`) and by the test that replays the kept corpus
//! (`tests/tests/platform.rs`, which includes this file and `plugins.rs`), so that both check
//! the same thing. The checks that need the environment and method plugins are in
//! `plugins.rs`, which only the targets built with the feature `plugins` include.

use std::path::Path;

use oclab_core::{manifest, Registry};

/// Panics unless `error`'s message names `file`.
pub fn assert_names(error: &dyn std::fmt::Display, file: &str) {
    let message = error.to_string();
    assert!(
        message.contains(file),
        "an error without its file: {message}"
    );
}

/// The manifest parser and validator, with the plugins of `registry`: any text is a manifest
/// or an error naming the file.
pub fn manifest(data: &[u8], registry: &Registry) -> bool {
    // Not UTF-8: `manifest::load` refuses such files (naming them) before parsing.
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let parsed = manifest::parse(Path::new("/virtual/fuzz.toml"), text, registry);
    if let Err(e) = &parsed {
        assert_names(e, "fuzz.toml");
    }
    parsed.is_ok()
}

/// The trajectory-log reader of `replay` and the dashboard: any bytes, written to `scratch`
/// (a file named `fuzz.mcap`), are a log (complete, or cut off up to a chunk) or an error
/// naming the file.
pub fn mcap(data: &[u8], scratch: &Path) -> bool {
    std::fs::write(scratch, data).expect("the scratch file");
    let read = oclab_core::trajlog::read_trajectories(scratch);
    if let Err(e) = &read {
        assert_names(e, "fuzz.mcap");
    }
    read.is_ok()
}

/// The dashboard's metric plots. Nine bytes a point: the gap to the previous step (0–255),
/// then the value's bits (every f64, NaN and infinities included). The series renders, or is
/// refused saying it has no finite values to draw; a series of finite values always renders.
/// (Non-finite values are left out with their steps, so a series with some finite values can
/// still have none left to draw.)
pub fn plot(data: &[u8]) -> bool {
    let mut step = 0_u64;
    let points: Vec<(u64, f64)> = data
        .chunks_exact(9)
        .map(|c| {
            step += u64::from(c[0]);
            (step, f64::from_le_bytes(c[1..].try_into().unwrap()))
        })
        .collect();
    match oclab_core::dashboard::run_metric_svg("fuzz", "loss", &points) {
        Ok(svg) => {
            assert!(svg.contains("<svg"));
            true
        }
        Err(e) => {
            let message = e.to_string();
            let all_finite = !points.is_empty() && points.iter().all(|p| p.1.is_finite());
            assert!(
                !all_finite && message.contains("no finite values to draw"),
                "refused: {message}"
            );
            false
        }
    }
}
