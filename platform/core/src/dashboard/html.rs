//! The HTML of the dashboard: escaping, the page frame and its CSS, leaderboard tables.

use super::plot::PALETTE;
use crate::leaderboard::{self, fmt_num, Entry, GroupBy, Leaderboard};
use crate::store::RunStatus;
use plotters::style::RGBColor;
use std::collections::BTreeMap;
use std::fmt::Write as _;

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

/// The page file name of an experiment: the name itself where it is made of ASCII letters,
/// digits, `-` and `_`; otherwise those characters with `_` for the others and a hash of the
/// whole name, so that names differing only in punctuation ("col x", "col.x") get their own
/// pages.
pub fn slug(name: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    let s: String = name
        .chars()
        .map(|c| if plain(c) { c } else { '_' })
        .collect();
    if name.chars().all(plain) {
        return format!("exp-{s}");
    }
    use sha2::{Digest, Sha256};
    let digest = Sha256::digest(name.as_bytes());
    let tag: String = digest[..4].iter().map(|b| format!("{b:02x}")).collect();
    format!("exp-{s}-{tag}")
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

pub(crate) fn page(title: &str, header: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<header>{header}</header>\n\
         <main>\n{body}</main>\n</body>\n</html>\n",
        esc(title)
    )
}

/// Colours by method label: manifest order first (as the leaderboard lists them), then others.
pub(crate) fn colors(board: &Leaderboard) -> BTreeMap<String, RGBColor> {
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
         <th>final {} (mean ± std over seeds)</th><th>median</th><th>best seed</th><th>runs with a value</th>\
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
             <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{best}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
            if winner { " class=\"winner\"" } else { "" },
            e.rank_text(),
            esc(&label),
            mean_pm(e),
            e.median.map_or("—".into(), fmt_num),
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

pub(crate) fn winners_text(board: &Leaderboard) -> Vec<String> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_slugs() {
        assert_eq!(esc("<a & 'b'>"), "&lt;a &amp; &#39;b&#39;&gt;");
        assert_eq!(slug("pdp-cart_pole"), "exp-pdp-cart_pole");
        let (a, b) = (slug("col x"), slug("col.x"));
        assert!(
            a.starts_with("exp-col_x-") && b.starts_with("exp-col_x-"),
            "{a} {b}"
        );
        assert_ne!(a, b);
        assert_ne!(slug("col_x"), a);
    }
}
