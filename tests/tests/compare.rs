//! Compare and look: leaderboards (ranking with ties, failures and missing seeds on a synthetic
//! store), the static dashboard (tables and inline SVG plots) and `oclab plot`. The rerun
//! recordings are tested with the `rerun` feature, in `platform/cli/src/replay/tests.rs`.

use oclab_core::dashboard::write_site;
use oclab_core::identity::run_id;
use oclab_core::leaderboard::{
    leaderboards, render_csv, render_text, Entry, GroupBy, Leaderboard, LeaderboardOptions,
};
use oclab_core::store::{MetricRow, NewRun, ParamKind, RunStatus, Store};
use std::path::Path;

fn cli(args: &[&str]) -> u8 {
    oclab_cli::run(std::iter::once("oclab").chain(args.iter().copied()))
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temporary paths are UTF-8")
}

const MANIFEST: &str = r#"
name = "synthetic"
description = "a store made by hand"
seeds = [0, 1, 2]
[leaderboard]
metric = "loss"
lower_is_better = true
[[env]]
name = "pendulum"
[[env]]
name = "cartpole"
[[method]]
name = "a"
[[method]]
name = "b"
[[method]]
name = "c"
"#;

/// One run: `loss` over `steps` iterations ending at `last`, and `theta/wq` converging to 10.
fn add_run(
    store: &Store,
    env: &str,
    method: &str,
    seed: u64,
    status: RunStatus,
    last: Option<f64>,
) {
    let key = format!("{env}-{method}-{seed}-0000000000000000");
    store
        .begin_run(&NewRun {
            key: key.clone(),
            experiment: "synthetic".into(),
            env: env.into(),
            method: method.into(),
            seed,
            settings_json: "{}".into(),
            code_version: "test".into(),
            host: "h".into(),
            pid: std::process::id(),
        })
        .unwrap();
    store
        .set_params(&key, ParamKind::True, &[("wq".into(), 10.0)])
        .unwrap();
    if let Some(last) = last {
        let mut rows = Vec::new();
        for k in 0..=10u64 {
            let f = 1.0 - k as f64 / 10.0;
            rows.push(MetricRow {
                name: "loss".into(),
                step: k,
                value: last + 5.0 * f + seed as f64 * 0.1 * f,
                wall_s: k as f64,
            });
            rows.push(MetricRow {
                name: "theta/wq".into(),
                step: k,
                value: 10.0 + 3.0 * f,
                wall_s: k as f64,
            });
        }
        store.log_metrics(&key, &rows).unwrap();
    }
    if status != RunStatus::Running {
        let error = (status != RunStatus::Finished).then_some("it broke at iteration 3");
        store.finish_run(&key, status, error).unwrap();
    }
}

/// pendulum: `a` finishes seeds 0-2 with final losses 1, 2, 3 (mean 2); `b` finishes seed 0
/// with 2 (mean 2: a tie with `a`), fails seed 1 (after logging 0.5, not counted) and lacks
/// seed 2; `c` fails everywhere. cartpole: `a` finishes seed 0 with 5 and seed 1 with 7; `b`,
/// `c` never ran.
fn synthetic_store(dir: &Path) -> Store {
    let store = Store::open(&dir.join("oclab.db")).unwrap();
    store
        .upsert_experiment("synthetic", "a store made by hand", "m.toml", MANIFEST)
        .unwrap();
    use RunStatus::*;
    add_run(&store, "pendulum", "a", 0, Finished, Some(1.0));
    add_run(&store, "pendulum", "a", 1, Finished, Some(2.0));
    add_run(&store, "pendulum", "a", 2, Finished, Some(3.0));
    add_run(&store, "pendulum", "b", 0, Finished, Some(2.0));
    add_run(&store, "pendulum", "b", 1, Failed, Some(0.5));
    for seed in 0..3 {
        add_run(&store, "pendulum", "c", seed, Failed, None);
    }
    add_run(&store, "cartpole", "a", 0, Finished, Some(5.0));
    add_run(&store, "cartpole", "a", 1, Finished, Some(7.0));
    store
}

/// No script and nothing fetched: no `src`, no `<link>`, no `url(...)`/`@import` in the CSS, and
/// links only to the site's own pages (an SVG's `xmlns` URI names a namespace, fetches nothing).
fn assert_self_contained(html: &str) {
    for bad in [
        "<script", "<link", "src=", "url(", "@import", "<iframe", "<img",
    ] {
        assert!(
            !html.contains(bad),
            "`{bad}` in a page that must be self-contained"
        );
    }
    for href in html.split("href=\"").skip(1) {
        let target = &href[..href.find('"').unwrap()];
        assert!(
            target.ends_with(".html") && !target.contains(':'),
            "link to {target}"
        );
    }
}

fn entry<'a>(b: &'a Leaderboard, env: &str, method: &str) -> &'a Entry {
    b.entries()
        .find(|e| e.env == env && e.method == method)
        .unwrap_or_else(|| panic!("no entry {env} × {method}"))
}

#[test]
fn leaderboard_ranks_with_ties_failures_and_missing_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let store = synthetic_store(dir.path());
    let boards = leaderboards(&store, &LeaderboardOptions::default()).unwrap();
    assert_eq!(boards.len(), 1);
    let b = &boards[0];
    assert_eq!((b.metric.as_str(), b.lower_is_better), ("loss", true));
    assert_eq!(b.seeds, [0, 1, 2]);
    let envs: Vec<&str> = b.groups.iter().map(|(g, _)| g.as_str()).collect();
    assert_eq!(envs, ["pendulum", "cartpole"], "manifest order");

    let a = entry(b, "pendulum", "a");
    assert_eq!((a.rank, a.tied, a.n), (Some(1), true, 3));
    assert!((a.mean.unwrap() - 2.0).abs() < 1e-12);
    assert!((a.std.unwrap() - 1.0).abs() < 1e-12);
    assert_eq!(a.best, Some(1.0));
    assert_eq!(
        a.best_run.as_deref(),
        Some(run_id("pendulum-a-0-0000000000000000"))
    );
    let bb = entry(b, "pendulum", "b");
    assert_eq!((bb.rank, bb.tied, bb.n), (Some(1), true, 1), "a tie with a");
    assert_eq!(bb.count(RunStatus::Failed), 1);
    assert_eq!(bb.missing_seeds, [2]);
    assert_eq!(bb.best, Some(2.0), "the failed run's 0.5 is not counted");
    assert_eq!(bb.std, None, "one value has no spread");
    let c = entry(b, "pendulum", "c");
    assert_eq!((c.rank, c.n, c.count(RunStatus::Failed)), (None, 0, 3));
    assert_eq!(b.groups[0].1.last().unwrap().method, "c", "unranked last");

    let ca = entry(b, "cartpole", "a");
    assert_eq!(
        (ca.rank, ca.tied, ca.missing_seeds.clone()),
        (Some(1), false, vec![2])
    );
    for m in ["b", "c"] {
        let e = entry(b, "cartpole", m);
        assert_eq!(e.runs.len(), 0);
        assert_eq!(
            e.missing_seeds,
            [0, 1, 2],
            "a pair of the manifest without runs"
        );
        assert_eq!(e.rank, None);
    }
    assert!(
        a.wall_per_iteration.is_some() && a.runs.iter().all(|r| r.iterations == 11),
        "11 steps per run"
    );

    let text = render_text(&boards);
    for needle in [
        "=1",
        "1/3 (1 failed, missing seed 2)",
        "0/3 (3 failed)",
        "0/3 (missing seed 0,1,2)",
        "2 ± 1",
    ] {
        assert!(text.contains(needle), "`{needle}` not in\n{text}");
    }
    let csv = render_csv(&boards);
    assert_eq!(csv.lines().count(), 1 + 6, "{csv}");
    assert!(csv
        .lines()
        .nth(1)
        .unwrap()
        .starts_with("synthetic,pendulum,a,"));

    // Higher is better flips the order; a metric nobody logged ranks nobody.
    let hi = leaderboards(
        &store,
        &LeaderboardOptions {
            lower_is_better: Some(false),
            ..LeaderboardOptions::default()
        },
    )
    .unwrap();
    let p = &hi[0].groups[0].1;
    assert_eq!(p[0].rank_text(), "=1");
    assert_eq!(entry(&hi[0], "cartpole", "a").best, Some(7.0));
    let none = leaderboards(
        &store,
        &LeaderboardOptions {
            metric: Some("nothing".into()),
            ..LeaderboardOptions::default()
        },
    )
    .unwrap();
    assert!(none[0].entries().all(|e| e.rank.is_none()));
    assert_eq!(entry(&none[0], "pendulum", "a").without_value(), 3);

    // By method: a table per method, its rank per environment kept.
    let by = leaderboards(
        &store,
        &LeaderboardOptions {
            by: GroupBy::Method,
            ..LeaderboardOptions::default()
        },
    )
    .unwrap();
    let names: Vec<&str> = by[0].groups.iter().map(|(g, _)| g.as_str()).collect();
    assert_eq!(names, ["a", "b", "c"]);
    let envs: Vec<&str> = by[0].groups[0].1.iter().map(|e| e.env.as_str()).collect();
    assert_eq!(envs, ["pendulum", "cartpole"]);

    let unknown = leaderboards(
        &store,
        &LeaderboardOptions {
            experiment: Some("synthetik".into()),
            ..LeaderboardOptions::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(unknown.contains("did you mean `synthetic`"), "{unknown}");
}

#[test]
fn cli_leaderboard_formats_and_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    drop(synthetic_store(dir.path()));
    let r = s(dir.path());
    let out = dir.path().join("board.json");
    assert_eq!(
        cli(&[
            "leaderboard",
            "synthetic",
            "--results",
            r,
            "--format",
            "json",
            "--out",
            s(&out)
        ]),
        0
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(json[0]["experiment"], "synthetic");
    assert_eq!(json[0]["groups"][0][1][0]["rank"], 1);
    for format in ["table", "csv", "html"] {
        let out = dir.path().join(format!("board.{format}"));
        assert_eq!(
            cli(&[
                "leaderboard",
                "--results",
                r,
                "-f",
                format,
                "-o",
                s(&out),
                "--by",
                "method"
            ]),
            0
        );
        assert!(std::fs::metadata(&out).unwrap().len() > 100);
    }
    let html = std::fs::read_to_string(dir.path().join("board.html")).unwrap();
    assert!(html.contains("<table class=\"leaderboard\">"));
    assert_eq!(cli(&["leaderboard", "nope", "--results", r]), 2);
    assert_eq!(
        cli(&["leaderboard", "--higher-is-better", "--results", r]),
        2
    );
    assert_eq!(cli(&["leaderboard", "--format", "pdf", "--results", r]), 2);
    let empty = tempfile::tempdir().unwrap();
    assert_eq!(
        cli(&["leaderboard", "--results", s(empty.path())]),
        2,
        "no store"
    );
    assert_eq!(cli(&["leaderboard", "--help"]), 0);
    assert_eq!(cli(&["dashboard", "--help"]), 0);
    assert_eq!(cli(&["plot", "--help"]), 0);
    assert_eq!(cli(&["replay", "--help"]), 0);
}

#[test]
fn dashboard_pages_hold_tables_and_svg_plots() {
    let dir = tempfile::tempdir().unwrap();
    let store = synthetic_store(dir.path());
    let site = dir.path().join("site");
    let report = write_site(&store, &site).unwrap();
    assert_eq!(report.pages.len(), 1);
    // pendulum: loss, parameter error, timing; cartpole: the same.
    assert_eq!(report.plots, 6);
    let index = std::fs::read_to_string(&report.index).unwrap();
    assert!(index.contains("<table class=\"experiments\">"));
    assert!(index.contains("href=\"exp-synthetic.html\""));
    assert!(index.contains("tie: <b>a</b>, <b>b</b>"), "{index}");
    let page = std::fs::read_to_string(&report.pages[0].1).unwrap();
    assert!(page.starts_with("<!DOCTYPE html>"));
    assert_eq!(page.matches("<table class=\"leaderboard\">").count(), 2);
    assert_eq!(page.matches("<svg").count(), 6);
    for needle in [
        "loss over iterations — pendulum",
        "parameter error — pendulum",
        "wall time per iteration — cartpole",
        "iteration",
        "missing seed 2",
        "3 failed",
        "it broke at iteration 3",
    ] {
        assert!(page.contains(needle), "`{needle}` not on the page");
    }
    assert_self_contained(&page);
    assert_self_contained(&index);
    // The CLI writes the same.
    let out = dir.path().join("site2");
    assert_eq!(
        cli(&["dashboard", "--results", s(dir.path()), "--out", s(&out)]),
        0
    );
    assert!(out.join("index.html").is_file() && out.join("exp-synthetic.html").is_file());
}

#[test]
fn plot_writes_an_svg_of_one_run() {
    let dir = tempfile::tempdir().unwrap();
    drop(synthetic_store(dir.path()));
    let r = s(dir.path());
    let out = dir.path().join("loss.svg");
    let id = "pendulum-a-0";
    assert_eq!(
        cli(&[
            "plot",
            id,
            "--metric",
            "loss",
            "--out",
            s(&out),
            "--results",
            r
        ]),
        0
    );
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("loss") && svg.contains("iteration"));
    assert_eq!(
        cli(&["plot", id, "--metric", "los", "--results", r]),
        2,
        "unknown metric"
    );
    assert_eq!(cli(&["plot", "zzzz", "--results", r]), 2, "unknown run");
    // Default metric and file: loss, under the run's folder.
    assert_eq!(cli(&["plot", id, "--results", r]), 0);
    assert!(dir
        .path()
        .join("runs")
        .join("pendulum-a-0")
        .join("loss.svg")
        .is_file());
}
