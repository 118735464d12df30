//! The static dashboard: self-contained HTML pages (inline CSS, inline SVG made with
//! `plotters`, no script, no server, no CDN) with the leaderboards and plots of a store.
//!
//! [`write_site`] writes `index.html` (every experiment, its winners) and one page per
//! experiment (`<slug>.html`): per environment the ranked table, the learning curve of each
//! method (mean over seeds, min–max band), the parameter error curve when the runs learn
//! parameters, and wall time per iteration. [`leaderboard_page`] is the tables alone
//! (`oclab leaderboard --format html`), [`run_metric_svg`] one run's metric (`oclab plot`).
//!
//! `plot` draws the SVG charts; `html` writes the tables and pages.

mod html;
mod plot;

pub use html::{esc, leaderboard_page, slug, table_html};
pub use plot::{bar_chart_svg, line_chart_svg, run_metric_svg, Curve, LineChart};

use crate::leaderboard::{
    self, band, curve_metrics, fmt_num, param_error_series, series, Entry, GroupBy, Leaderboard,
    LeaderboardError, LeaderboardOptions,
};
use crate::store::{RunStatus, Store, StoreError};
use html::{colors, page, winners_text};
use plotters::style::{RGBColor, BLACK};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Most points drawn per curve (longer series are thinned evenly).
pub const MAX_POINTS: usize = 400;

/// Why the site could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// Reading the store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Making the leaderboards failed.
    #[error(transparent)]
    Leaderboard(#[from] LeaderboardError),
    /// A file could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error("plot `{title}`: {reason}")]
    Plot {
        /// The plot.
        title: String,
        /// What plotters said.
        reason: String,
    },
}

/// What [`write_site`] wrote.
#[derive(Clone, Debug, Default)]
pub struct SiteReport {
    /// The index page.
    pub index: PathBuf,
    /// One page per experiment: (experiment, file).
    pub pages: Vec<(String, PathBuf)>,
    /// Plots drawn.
    pub plots: usize,
}

/// A vertical line at the iteration bound of runs that log one as the metric `K` (the
/// correction methods' eq. 5.39), when every such run logs the same value.
fn iteration_bound(store: &Store, keys: &[&str]) -> Result<Vec<(f64, String)>, DashboardError> {
    let mut bound = None;
    for key in keys {
        for row in store.metrics(key, Some("K"))? {
            if bound.is_some_and(|b| b != row.value) {
                return Ok(Vec::new());
            }
            bound = Some(row.value);
        }
    }
    Ok(bound
        .map(|k| vec![(k, format!("bound K = {k}"))])
        .unwrap_or_default())
}

/// The plots of one environment's entries.
fn env_plots(
    store: &Store,
    board: &Leaderboard,
    rows: &[Entry],
    colors: &BTreeMap<String, RGBColor>,
) -> Result<Vec<(String, String)>, DashboardError> {
    let mut plots = Vec::new();
    let env = rows.first().map(|e| e.env.as_str()).unwrap_or("");
    let usable = |e: &Entry| -> Vec<String> {
        e.runs
            .iter()
            .filter(|r| r.status != RunStatus::Running)
            .map(|r| r.key.clone())
            .collect()
    };
    let keys: Vec<String> = rows.iter().flat_map(usable).collect();
    let key_refs: Vec<&str> = keys.iter().map(String::as_str).collect();
    let color_of = |e: &Entry| colors.get(&e.label(GroupBy::Env)).copied().unwrap_or(BLACK);
    let learning_curve = |m: &str| m == board.metric || m == "loss";
    for metric in curve_metrics(store, &key_refs, &board.metric)? {
        let mut curves = Vec::new();
        for e in rows {
            let all = usable(e)
                .iter()
                .map(|k| series(store, k, &metric))
                .collect::<Result<Vec<_>, _>>()?;
            if let Some(b) = band(&all, MAX_POINTS) {
                curves.push(Curve {
                    name: e.label(GroupBy::Env),
                    color: color_of(e),
                    band: b,
                });
            }
        }
        if !curves.is_empty() {
            let chart = LineChart {
                title: match learning_curve(&metric) {
                    true => format!("{metric} over iterations — {env}"),
                    false => format!("{metric} by step — {env}"),
                },
                x_label: match learning_curve(&metric) {
                    true => "iteration".into(),
                    false => {
                        "step (as the method logs it: iteration, start time t or length l)".into()
                    }
                },
                y_label: metric.clone(),
                curves,
                marks: match learning_curve(&metric) {
                    true => iteration_bound(store, &key_refs)?,
                    false => Vec::new(),
                },
            };
            plots.push((
                line_chart_svg(&chart)?,
                format!(
                    "{} per {} for each method: the line is the mean over seeds, the \
                     shaded band spans the smallest to the largest seed.{}",
                    esc(&metric),
                    if learning_curve(&metric) {
                        "iteration"
                    } else {
                        "step"
                    },
                    if metric != board.metric {
                        format!(
                            " (The ranking metric <code>{}</code> has a single value per run.)",
                            esc(&board.metric)
                        )
                    } else {
                        String::new()
                    }
                ),
            ));
        }
    }
    let mut curves = Vec::new();
    for e in rows {
        let all = usable(e)
            .iter()
            .map(|k| param_error_series(store, k))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(b) = band(&all, MAX_POINTS) {
            curves.push(Curve {
                name: e.label(GroupBy::Env),
                color: color_of(e),
                band: b,
            });
        }
    }
    if !curves.is_empty() {
        plots.push((
            line_chart_svg(&LineChart {
                title: format!("parameter error — {env}"),
                x_label: "iteration".into(),
                y_label: "‖θ − θ*‖ / ‖θ*‖".into(),
                curves,
                marks: iteration_bound(store, &key_refs)?,
            })?,
            "Relative error of the learned parameters against the true ones over iterations \
             (mean over seeds, min–max band)."
                .into(),
        ));
    }
    let bars: Vec<(String, RGBColor, f64)> = rows
        .iter()
        .filter_map(|e| {
            e.wall_per_iteration
                .map(|w| (e.label(GroupBy::Env), color_of(e), w * 1e3))
        })
        .collect();
    if !bars.is_empty() {
        plots.push((
            bar_chart_svg(
                &format!("wall time per iteration — {env}"),
                "milliseconds per iteration (mean over finished runs)",
                &bars,
            )?,
            "Wall time of a run divided by its number of iterations (the length of its longest \
             metric series), averaged over the finished runs."
                .into(),
        ));
    }
    Ok(plots)
}

fn experiment_page(store: &Store, board: &Leaderboard) -> Result<(String, usize), DashboardError> {
    let colors = colors(board);
    let mut body = String::new();
    let _ = write!(
        body,
        "<p><a href=\"index.html\">← all experiments</a></p>\n<div class=\"callout\"><b>Who won</b> \
         (by final <code>{}</code>, {}):<br>{}</div>\n",
        esc(&board.metric),
        if board.lower_is_better {
            "lower is better"
        } else {
            "higher is better"
        },
        winners_text(board).join("<br>")
    );
    if board.not_in_manifest > 0 {
        let _ = writeln!(
            body,
            "<p>{}</p>",
            esc(&leaderboard::not_in_manifest_note(board))
        );
    }
    let mut plots = 0;
    for (env, rows) in &board.groups {
        let _ = write!(
            body,
            "<h2 id=\"env-{}\">{}</h2>\n{}",
            esc(&slug(env)),
            esc(env),
            table_html(board, rows, &colors)
        );
        let figs = env_plots(store, board, rows, &colors)?;
        if !figs.is_empty() {
            body.push_str("<div class=\"plots\">\n");
            for (svg, caption) in &figs {
                let _ = writeln!(
                    body,
                    "<figure>{svg}<figcaption>{caption}</figcaption></figure>"
                );
            }
            body.push_str("</div>\n");
            plots += figs.len();
        }
        let _ = write!(
            body,
            "<details><summary>{} runs of {} (ids, errors, how to replay)</summary>\n<table>\
             <thead><tr><th>run</th><th>method</th><th>seed</th><th>status</th><th>final {}</th>\
             <th>iterations</th><th>wall</th><th>note</th></tr></thead><tbody>\n",
            rows.iter().map(|e| e.runs.len()).sum::<usize>(),
            esc(env),
            esc(&board.metric)
        );
        for e in rows {
            for r in &e.runs {
                let status = if r.status == RunStatus::Finished {
                    r.status.to_string()
                } else {
                    format!("<span class=\"bad\">{}</span>", r.status)
                };
                let _ = writeln!(
                    body,
                    "<tr><td><code>{}</code></td><td>{}</td><td class=\"num\">{}</td><td>{status}</td>\
                     <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td></tr>",
                    esc(&r.id),
                    esc(&e.label(GroupBy::Env)),
                    r.seed,
                    r.value.map_or("—".into(), fmt_num),
                    r.iterations,
                    r.wall_s.map_or("—".into(), |w| format!("{} s", fmt_num(w))),
                    esc(r.error.as_deref().unwrap_or(""))
                );
            }
            for s in &e.missing_seeds {
                let _ = writeln!(
                    body,
                    "<tr><td>—</td><td>{}</td><td class=\"num\">{s}</td><td class=\"bad\">missing</td>\
                     <td></td><td></td><td></td><td>no run in the store</td></tr>",
                    esc(&e.label(GroupBy::Env))
                );
            }
        }
        body.push_str(
            "</tbody></table><p class=\"note\">See a run's motion in rerun: \
             <code>oclab replay RUN --spawn</code>, or open \
             <code>results/runs/RUN/run.rrd</code> with <code>rerun</code>.</p></details>\n",
        );
    }
    let header = format!(
        "<h1>{}</h1><p>{}</p><p class=\"muted\">seeds {} · ranked by final {}</p>",
        esc(&board.experiment),
        esc(&board.description),
        esc(&format!("{:?}", board.seeds)),
        esc(&board.metric)
    );
    Ok((
        page(&format!("{} — oclab", board.experiment), &header, &body),
        plots,
    ))
}

fn index_page(boards: &[Leaderboard]) -> String {
    let mut body = String::new();
    if boards.is_empty() {
        body.push_str(
            "<p>No experiments in the store yet: run <code>oclab run MANIFEST</code>, then \
             <code>oclab dashboard</code> again.</p>\n",
        );
    } else {
        body.push_str(
            "<table class=\"experiments\"><thead><tr><th>experiment</th><th>description</th>\
             <th>runs</th><th>ranked by</th><th>winner per environment</th></tr></thead><tbody>\n",
        );
        for b in boards {
            let failed: usize = b.entries().map(|e| e.count(RunStatus::Failed)).sum();
            let missing: usize = b.entries().map(|e| e.missing_seeds.len()).sum();
            let mut runs = b.run_count().to_string();
            if failed > 0 {
                let _ = write!(runs, " <span class=\"bad\">({failed} failed)</span>");
            }
            if missing > 0 {
                let _ = write!(runs, " ({missing} missing)");
            }
            let _ =
                writeln!(
                body,
                "<tr><td><a href=\"{}.html\">{}</a></td><td>{}</td><td class=\"num\">{runs}</td>\
                 <td><code>{}</code> ({})</td><td>{}</td></tr>",
                slug(&b.experiment),
                esc(&b.experiment),
                esc(&b.description),
                esc(&b.metric),
                if b.lower_is_better { "lower is better" } else { "higher is better" },
                winners_text(b).join("<br>")
            );
        }
        body.push_str("</tbody></table>\n");
    }
    page(
        "oclab dashboard",
        "<h1>oclab dashboard</h1><p>Every experiment of the store: which method won, and how \
         learning went.</p>",
        &body,
    )
}

/// Writes the static site for every experiment of `store` into `out` (created if missing).
pub fn write_site(store: &Store, out: &Path) -> Result<SiteReport, DashboardError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DashboardError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let boards = leaderboard::leaderboards(store, &LeaderboardOptions::default())?;
    let mut report = SiteReport::default();
    for b in &boards {
        let (html, plots) = experiment_page(store, b)?;
        let path = out.join(format!("{}.html", slug(&b.experiment)));
        std::fs::write(&path, html).map_err(io(&path))?;
        report.pages.push((b.experiment.clone(), path));
        report.plots += plots;
    }
    let index = out.join("index.html");
    std::fs::write(&index, index_page(&boards)).map_err(io(&index))?;
    report.index = index;
    Ok(report)
}
