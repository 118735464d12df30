//! The static dashboard: self-contained HTML pages (inline CSS, inline SVG made with
//! `plotters`, no script, no server, no CDN) with the leaderboards and plots of a store.
//!
//! [`write_site`] writes `index.html` (every experiment, its winners) and one page per
//! experiment (`<slug>.html`): per environment the ranked table, the learning curve of each
//! method (mean over seeds, min–max band), the parameter error curve when the runs learn
//! parameters, and wall time per iteration. [`leaderboard_page`] is the tables alone
//! (`oclab leaderboard --format html`), [`run_metric_svg`] one run's metric (`oclab plot`).

use crate::leaderboard::{
    self, band, curve_metric, param_error_series, series, Band, Entry, GroupBy, Leaderboard,
    LeaderboardError, LeaderboardOptions,
};
use crate::store::{RunStatus, Store, StoreError};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Most points drawn per curve (longer series are thinned evenly).
pub const MAX_POINTS: usize = 400;
/// Size of one plot in pixels.
const PLOT: (u32, u32) = (580, 360);

/// Colours of the methods (Tableau 10), in manifest order.
const PALETTE: [RGBColor; 10] = [
    RGBColor(0x4e, 0x79, 0xa7),
    RGBColor(0xf2, 0x8e, 0x2b),
    RGBColor(0xe1, 0x57, 0x59),
    RGBColor(0x76, 0xb7, 0xb2),
    RGBColor(0x59, 0xa1, 0x4f),
    RGBColor(0xed, 0xc9, 0x48),
    RGBColor(0xb0, 0x7a, 0xa1),
    RGBColor(0xff, 0x9d, 0xa7),
    RGBColor(0x9c, 0x75, 0x5f),
    RGBColor(0xba, 0xb0, 0xac),
];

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

// ---------------------------------------------------------------------------------------------
// Plots.

/// One curve of a line chart.
#[derive(Clone, Debug)]
pub struct Curve {
    /// Legend text.
    pub name: String,
    /// Colour.
    pub color: RGBColor,
    /// Mean and band (a single run has a band of zero width).
    pub band: Band,
}

/// A line chart: curves with bands over seeds.
#[derive(Clone, Debug)]
pub struct LineChart {
    /// Title (in the SVG).
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// Curves.
    pub curves: Vec<Curve>,
}

/// Numbers as people read them: 5 significant digits, scientific when very small or large.
pub fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "NaN".into()
        } else {
            format!("{v}")
        };
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.4e}");
        // 1.2300e-5 -> 1.23e-5
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        }
    } else {
        let decimals = if a == 0.0 {
            0
        } else {
            (4 - a.log10().floor() as i32).clamp(0, 7) as usize
        };
        let s = format!("{v:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    }
}

fn plot_err(title: &str) -> impl Fn(String) -> DashboardError + '_ {
    move |reason| DashboardError::Plot {
        title: title.to_string(),
        reason,
    }
}

/// Draws a line chart as an SVG document (log y axis when every value is positive and they
/// span more than two decades).
pub fn line_chart_svg(chart: &LineChart) -> Result<String, DashboardError> {
    let err = plot_err(&chart.title);
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in &chart.curves {
        for (i, &s) in c.band.steps.iter().enumerate() {
            x0 = x0.min(s as f64);
            x1 = x1.max(s as f64);
            y0 = y0.min(c.band.lo[i]);
            y1 = y1.max(c.band.hi[i]);
        }
    }
    if !(x0.is_finite() && y0.is_finite() && y1.is_finite()) {
        return Err(err("no finite values to draw".into()));
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let log = y0 > 0.0 && y1 / y0 > 100.0;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        if log {
            let (lo, hi) = (y0 / 1.5, y1 * 1.5);
            draw_lines(&root, chart, x0..x1, (lo..hi).log_scale()).map_err(&err)?;
        } else {
            let pad = if y1 > y0 {
                0.06 * (y1 - y0)
            } else {
                0.5 * y0.abs().max(1.0)
            };
            draw_lines(&root, chart, x0..x1, (y0 - pad)..(y1 + pad)).map_err(&err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

fn draw_lines<YR>(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    chart: &LineChart,
    x: Range<f64>,
    y: YR,
) -> Result<(), String>
where
    YR: AsRangedCoord<Value = f64>,
    YR::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
    let mut ctx = ChartBuilder::on(root)
        .caption(&chart.title, ("sans-serif", 21))
        .margin(14)
        .x_label_area_size(42)
        .y_label_area_size(72)
        .build_cartesian_2d(x, y)
        .map_err(e)?;
    let y_fmt = |v: &f64| fmt_num(*v);
    let x_fmt = |v: &f64| format!("{v:.0}");
    ctx.configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_labels(8)
        .y_labels(7)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(0xee, 0xee, 0xee))
        .bold_line_style(RGBColor(0xd8, 0xd8, 0xd8))
        .draw()
        .map_err(e)?;
    for c in &chart.curves {
        let b = &c.band;
        let color = c.color;
        if b.lo.iter().zip(&b.hi).any(|(l, h)| h > l) {
            let mut outline: Vec<(f64, f64)> = b
                .steps
                .iter()
                .zip(&b.hi)
                .map(|(&s, &v)| (s as f64, v))
                .collect();
            outline.extend(
                b.steps
                    .iter()
                    .zip(&b.lo)
                    .rev()
                    .map(|(&s, &v)| (s as f64, v)),
            );
            ctx.draw_series(std::iter::once(Polygon::new(outline, color.mix(0.18))))
                .map_err(e)?;
        }
        let points: Vec<(f64, f64)> = b
            .steps
            .iter()
            .zip(&b.mean)
            .map(|(&s, &v)| (s as f64, v))
            .collect();
        let name = if b.runs > 1 {
            format!("{} ({} seeds)", c.name, b.runs)
        } else {
            c.name.clone()
        };
        if points.len() == 1 {
            ctx.draw_series(std::iter::once(Circle::new(points[0], 4, color.filled())))
                .map_err(e)?
        } else {
            ctx.draw_series(LineSeries::new(points, color.stroke_width(2)))
                .map_err(e)?
        }
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3)));
    }
    ctx.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(0xbb, 0xbb, 0xbb))
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(e)?;
    Ok(())
}

/// Horizontal bars (one per name) as an SVG document.
pub fn bar_chart_svg(
    title: &str,
    x_label: &str,
    bars: &[(String, RGBColor, f64)],
) -> Result<String, DashboardError> {
    let err = plot_err(title);
    if bars.is_empty() {
        return Err(err("no bars".into()));
    }
    let max = bars.iter().map(|b| b.2).fold(0.0, f64::max);
    let max = if max > 0.0 { max * 1.25 } else { 1.0 };
    let longest = bars.iter().map(|b| b.0.chars().count()).max().unwrap_or(4);
    let names: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
    let height = (110 + 46 * bars.len() as u32).max(200);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (PLOT.0, height)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<std::io::Error>| err(e.to_string());
        root.fill(&WHITE).map_err(e)?;
        let n = bars.len();
        let mut ctx = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 21))
            .margin(14)
            .x_label_area_size(42)
            .y_label_area_size((longest as u32 * 8 + 20).clamp(60, 300))
            .build_cartesian_2d(0.0..max, 0.0..n as f64)
            .map_err(e)?;
        let x_fmt = |v: &f64| fmt_num(*v);
        let no_label = |_: &f64| String::new();
        ctx.configure_mesh()
            .disable_y_mesh()
            .y_labels(0)
            .y_label_formatter(&no_label)
            .x_desc(x_label)
            .x_label_formatter(&x_fmt)
            .x_labels(6)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .light_line_style(RGBColor(0xee, 0xee, 0xee))
            .bold_line_style(RGBColor(0xd8, 0xd8, 0xd8))
            .draw()
            .map_err(e)?;
        // Row 0 is at the bottom: the first bar goes on top.
        let row = |i: usize| (n - 1 - i) as f64;
        ctx.draw_series(bars.iter().enumerate().map(|(i, (_, color, v))| {
            let y = row(i);
            Rectangle::new([(0.0, y + 0.2), (*v, y + 0.8)], color.filled())
        }))
        .map_err(e)?;
        let font = |h: HPos| {
            ("sans-serif", 15)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(h, VPos::Center))
        };
        ctx.draw_series(bars.iter().enumerate().map(|(i, (_, _, v))| {
            Text::new(
                format!(" {}", fmt_num(*v)),
                (*v, row(i) + 0.5),
                font(HPos::Left),
            )
        }))
        .map_err(e)?;
        // The names, left of the axis (outside the plotting area).
        for (i, name) in names.iter().enumerate() {
            let (x, y) = ctx.backend_coord(&(0.0, row(i) + 0.5));
            root.draw(&Text::new(name.clone(), (x - 8, y), font(HPos::Right)))
                .map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    Ok(svg)
}

/// One run's metric over steps as an SVG document (`oclab plot`).
pub fn run_metric_svg(
    title: &str,
    metric: &str,
    points: &[(u64, f64)],
) -> Result<String, DashboardError> {
    let b = Band {
        steps: points.iter().map(|p| p.0).collect(),
        mean: points.iter().map(|p| p.1).collect(),
        lo: points.iter().map(|p| p.1).collect(),
        hi: points.iter().map(|p| p.1).collect(),
        runs: 1,
    };
    let b = band(&[points.to_vec()], MAX_POINTS).unwrap_or(b);
    line_chart_svg(&LineChart {
        title: title.to_string(),
        x_label: "iteration".into(),
        y_label: metric.to_string(),
        curves: vec![Curve {
            name: metric.to_string(),
            color: PALETTE[0],
            band: b,
        }],
    })
}

// ---------------------------------------------------------------------------------------------
// HTML.

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// The page file name of an experiment.
pub fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("exp-{s}")
}

const CSS: &str = r#"
:root { --fg: #1d232b; --muted: #5b6672; --line: #d9dee4; --head: #f3f5f8; --win: #fff6d6; --bad: #b42318; }
* { box-sizing: border-box; }
body { font-family: system-ui, -apple-system, "Segoe UI", "DejaVu Sans", "Liberation Sans", sans-serif;
       color: var(--fg); margin: 0; background: #fafbfc; line-height: 1.45; }
header { background: #22303f; color: #fff; padding: 18px 32px; }
header a { color: #cfe3ff; }
header h1 { margin: 0 0 4px 0; font-size: 24px; }
header p { margin: 0; color: #d6dde6; }
header .muted { color: #aab6c4; }
main { padding: 20px 32px 48px 32px; max-width: 1300px; }
h2 { font-size: 20px; margin: 32px 0 8px 0; border-bottom: 2px solid var(--line); padding-bottom: 4px; }
h3 { font-size: 16px; margin: 20px 0 6px 0; }
table { border-collapse: collapse; background: #fff; font-size: 14px; margin: 6px 0 10px 0; }
th, td { border: 1px solid var(--line); padding: 6px 10px; text-align: left; vertical-align: top; }
th { background: var(--head); font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.winner td { background: var(--win); }
tr.winner td.rank { font-weight: 700; }
.swatch { display: inline-block; width: 12px; height: 12px; border-radius: 2px; margin-right: 6px; vertical-align: -1px; }
.bad { color: var(--bad); font-weight: 600; }
.muted { color: var(--muted); }
.note { color: var(--muted); font-size: 13px; margin: 4px 0 12px 0; }
.callout { background: #fff; border-left: 4px solid #e0a400; padding: 8px 14px; margin: 10px 0; }
.plots { display: flex; flex-wrap: wrap; gap: 14px; }
figure { margin: 0; background: #fff; border: 1px solid var(--line); padding: 4px; }
figure svg { display: block; }
figcaption { font-size: 12px; color: var(--muted); padding: 2px 6px 4px 6px; max-width: 580px; }
code { background: #eef1f5; padding: 1px 4px; border-radius: 3px; font-size: 13px; }
details { margin: 8px 0; }
summary { cursor: pointer; color: #1f5fa8; }
"#;

fn page(title: &str, header: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<header>{header}</header>\n\
         <main>\n{body}</main>\n</body>\n</html>\n",
        esc(title)
    )
}

/// Colours by method label: manifest order first (as the leaderboard lists them), then others.
fn colors(board: &Leaderboard) -> BTreeMap<String, RGBColor> {
    let plan = board
        .groups
        .iter()
        .flat_map(|(_, es)| es.iter().map(|e| e.label(GroupBy::Env)));
    let mut out = BTreeMap::new();
    for name in plan {
        let n = out.len();
        out.entry(name).or_insert(PALETTE[n % PALETTE.len()]);
    }
    out
}

fn hex(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

fn mean_pm(e: &Entry) -> String {
    match (e.mean, e.std) {
        (Some(m), Some(s)) => format!("{} ± {}", fmt_num(m), fmt_num(s)),
        (Some(m), None) => fmt_num(m),
        _ => "—".into(),
    }
}

/// The runs column: `3/5` (+ what is missing, failed or interrupted).
fn runs_cell(e: &Entry, seeds: usize) -> String {
    let mut s = format!("{}/{}", e.n, seeds.max(e.runs.len()));
    let mut notes = Vec::new();
    let failed = e.count(RunStatus::Failed);
    let interrupted = e.count(RunStatus::Interrupted);
    let running = e.count(RunStatus::Running);
    if failed > 0 {
        notes.push(format!("<span class=\"bad\">{failed} failed</span>"));
    }
    if interrupted > 0 {
        notes.push(format!(
            "<span class=\"bad\">{interrupted} interrupted</span>"
        ));
    }
    if running > 0 {
        notes.push(format!("{running} running"));
    }
    if e.without_value() > 0 {
        notes.push(format!(
            "<span class=\"bad\">{} without a finite value</span>",
            e.without_value()
        ));
    }
    if !e.missing_seeds.is_empty() {
        let seeds: Vec<String> = e.missing_seeds.iter().map(|s| s.to_string()).collect();
        notes.push(format!("missing seed {}", seeds.join(", ")));
    }
    if !notes.is_empty() {
        let _ = write!(s, " ({})", notes.join(", "));
    }
    s
}

/// One leaderboard table as HTML.
pub fn table_html(
    board: &Leaderboard,
    rows: &[Entry],
    colors: &BTreeMap<String, RGBColor>,
) -> String {
    let by = board.by;
    let dir = if board.lower_is_better {
        "lower is better"
    } else {
        "higher is better"
    };
    let what = match by {
        GroupBy::Env => "method",
        GroupBy::Method => "environment",
    };
    let mut h = String::new();
    let _ = write!(
        h,
        "<table class=\"leaderboard\">\n<thead><tr><th>rank</th><th>{what}</th>\
         <th>final {} (mean ± std over seeds)</th><th>best seed</th><th>runs with a value</th>\
         <th>wall time / iteration</th><th>wall time / run</th></tr></thead>\n<tbody>\n",
        esc(&board.metric)
    );
    for e in rows {
        let label = e.label(by);
        let color = colors
            .get(&e.label(GroupBy::Env))
            .map(|c| hex(*c))
            .unwrap_or_else(|| "#999".into());
        let winner = e.rank == Some(1) && by == GroupBy::Env;
        let best = match (e.best, &e.best_run) {
            (Some(b), Some(id)) => {
                format!("{} <span class=\"muted\">({})</span>", fmt_num(b), esc(id))
            }
            _ => "—".into(),
        };
        let _ = writeln!(
            h,
            "<tr{}><td class=\"rank num\">{}</td><td><span class=\"swatch\" style=\"background:{color}\"></span>{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{best}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
            if winner { " class=\"winner\"" } else { "" },
            e.rank_text(),
            esc(&label),
            mean_pm(e),
            runs_cell(e, board.seeds.len()),
            e.wall_per_iteration.map_or("—".into(), |w| format!("{} ms", fmt_num(w * 1e3))),
            e.wall_s.map_or("—".into(), |w| format!("{} s", fmt_num(w))),
        );
    }
    let _ = write!(
        h,
        "</tbody></table>\n<p class=\"note\">Ranked by the final <code>{}</code> ({dir}), mean over \
         the finished runs with a finite value; <code>=k</code> marks a tie (means within {:e} \
         relative); failed, interrupted and missing runs are counted, never averaged in.</p>\n",
        esc(&board.metric),
        leaderboard::TIE_TOLERANCE
    );
    h
}

fn winners_text(board: &Leaderboard) -> Vec<String> {
    let mut out = Vec::new();
    for (env, rows) in &board.groups {
        let first: Vec<&Entry> = rows.iter().filter(|e| e.rank == Some(1)).collect();
        let text = match first.as_slice() {
            [] => "no finished run with a value yet".to_string(),
            [w] => format!(
                "<b>{}</b> ({} {})",
                esc(&w.label(GroupBy::Env)),
                esc(&board.metric),
                mean_pm(w)
            ),
            tied => format!(
                "tie: {} ({} {})",
                tied.iter()
                    .map(|w| format!("<b>{}</b>", esc(&w.label(GroupBy::Env))))
                    .collect::<Vec<_>>()
                    .join(", "),
                esc(&board.metric),
                mean_pm(tied[0])
            ),
        };
        out.push(format!("{}: {text}", esc(env)));
    }
    out
}

/// The leaderboards alone as a page (no plots): `oclab leaderboard --format html`.
pub fn leaderboard_page(boards: &[Leaderboard]) -> String {
    let mut body = String::new();
    for b in boards {
        let colors = colors(b);
        let _ = write!(
            body,
            "<h2>{}</h2>\n<p>{}</p>\n",
            esc(&b.experiment),
            esc(&b.description)
        );
        for (name, rows) in &b.groups {
            let _ = write!(
                body,
                "<h3>{}</h3>\n{}",
                esc(name),
                table_html(b, rows, &colors)
            );
        }
    }
    if boards.is_empty() {
        body.push_str(
            "<p>No experiments in the store yet: run <code>oclab run MANIFEST</code>.</p>\n",
        );
    }
    page(
        "oclab leaderboard",
        "<h1>oclab leaderboard</h1><p>Methods ranked per experiment and environment.</p>",
        &body,
    )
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
    if let Some(metric) = curve_metric(store, &key_refs, &board.metric)? {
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
                title: format!("{metric} over iterations — {env}"),
                x_label: "iteration".into(),
                y_label: metric.clone(),
                curves,
            };
            plots.push((
                line_chart_svg(&chart)?,
                format!(
                    "{} per iteration for each method: the line is the mean over seeds, the \
                     shaded band spans the smallest to the largest seed.{}",
                    esc(&metric),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_well() {
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(12.345678), "12.346");
        assert_eq!(fmt_num(1.5), "1.5");
        assert_eq!(fmt_num(2.5e-7), "2.5e-7");
        assert_eq!(fmt_num(123456.0), "1.2346e5");
        assert_eq!(fmt_num(f64::NAN), "NaN");
        assert_eq!(fmt_num(-0.5), "-0.5");
    }

    #[test]
    fn escapes_and_slugs() {
        assert_eq!(esc("<a & 'b'>"), "&lt;a &amp; &#39;b&#39;&gt;");
        assert_eq!(slug("pdp cart/pole"), "exp-pdp_cart_pole");
    }

    #[test]
    fn charts_are_svg_with_labels_and_legend() {
        let b = band(
            &[
                vec![(0, 10.0), (1, 1.0), (2, 0.01)],
                vec![(0, 12.0), (1, 2.0)],
            ],
            100,
        )
        .unwrap();
        let svg = line_chart_svg(&LineChart {
            title: "loss — cartpole".into(),
            x_label: "iteration".into(),
            y_label: "loss".into(),
            curves: vec![Curve {
                name: "pdp.ioc".into(),
                color: PALETTE[0],
                band: b,
            }],
        })
        .unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        for text in ["iteration", "loss", "pdp.ioc (2 seeds)", "<polygon"] {
            assert!(svg.contains(text), "missing {text}");
        }
        let bars = bar_chart_svg(
            "time",
            "ms",
            &[("a".into(), PALETTE[0], 1.0), ("b".into(), PALETTE[1], 3.0)],
        )
        .unwrap();
        assert!(
            bars.contains("\na\n") && bars.contains("\nb\n") && bars.contains("<rect"),
            "{bars}"
        );
        let single = bar_chart_svg("t", "ms", &[("only".into(), PALETTE[0], 2.0)]).unwrap();
        assert!(single.contains("\nonly\n"), "{single}");
        let one = run_metric_svg("x", "cost", &[(0, 3.0)]).unwrap();
        assert!(one.contains("<circle"));
    }
}
