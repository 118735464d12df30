//! Leaderboards as aligned text tables (`oclab leaderboard`) and as CSV.

use super::{Entry, GroupBy, Leaderboard};
use crate::store::RunStatus;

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

/// The runs cell of the text table: `3/5`, with failures and missing seeds after it.
fn runs_text(e: &Entry, seeds: usize) -> String {
    let mut s = format!("{}/{}", e.n, seeds.max(e.runs.len()));
    let mut notes = Vec::new();
    for (status, word) in [
        (RunStatus::Failed, "failed"),
        (RunStatus::Interrupted, "interrupted"),
        (RunStatus::Running, "running"),
    ] {
        let n = e.count(status);
        if n > 0 {
            notes.push(format!("{n} {word}"));
        }
    }
    if e.without_value() > 0 {
        notes.push(format!("{} without value", e.without_value()));
    }
    if !e.missing_seeds.is_empty() {
        let seeds: Vec<String> = e.missing_seeds.iter().map(|s| s.to_string()).collect();
        notes.push(format!("missing seed {}", seeds.join(",")));
    }
    if !notes.is_empty() {
        s.push_str(&format!(" ({})", notes.join(", ")));
    }
    s
}

/// Why some of an experiment's runs are not on its leaderboard.
pub fn not_in_manifest_note(b: &Leaderboard) -> String {
    format!(
        "{} run(s) of an earlier version of the manifest (an environment, method or seed it no longer has) are kept in the store but not ranked: `oclab runs --experiment {}` lists them",
        b.not_in_manifest, b.experiment
    )
}

/// The leaderboards as aligned text tables (`oclab leaderboard`).
pub fn render_text(boards: &[Leaderboard]) -> String {
    let mut out = String::new();
    for b in boards {
        out.push_str(&format!(
            "{} — ranked by final {} ({}), seeds {:?}\n",
            b.experiment,
            b.metric,
            if b.lower_is_better {
                "lower is better"
            } else {
                "higher is better"
            },
            b.seeds
        ));
        if !b.description.is_empty() {
            out.push_str(&format!("  {}\n", b.description));
        }
        if b.not_in_manifest > 0 {
            out.push_str(&format!("  {}\n", not_in_manifest_note(b)));
        }
        for (name, rows) in &b.groups {
            let head = vec![
                "rank".to_string(),
                match b.by {
                    GroupBy::Env => "method".into(),
                    GroupBy::Method => "env".into(),
                },
                format!("{} mean ± std", b.metric),
                "median".into(),
                "best (run)".into(),
                "runs".into(),
                "wall/iter".into(),
            ];
            let mut table = vec![head];
            for e in rows {
                table.push(vec![
                    e.rank_text(),
                    e.label(b.by),
                    match (e.mean, e.std) {
                        (Some(m), Some(s)) => format!("{} ± {}", fmt_num(m), fmt_num(s)),
                        (Some(m), None) => fmt_num(m),
                        _ => "-".into(),
                    },
                    e.median.map_or("-".into(), fmt_num),
                    match (e.best, &e.best_run) {
                        (Some(v), Some(id)) => format!("{} ({id})", fmt_num(v)),
                        _ => "-".into(),
                    },
                    runs_text(e, b.seeds.len()),
                    e.wall_per_iteration
                        .map_or("-".into(), |w| format!("{} ms", fmt_num(w * 1e3))),
                ]);
            }
            let widths: Vec<usize> = (0..table[0].len())
                .map(|c| {
                    table
                        .iter()
                        .map(|r| r[c].chars().count())
                        .max()
                        .unwrap_or(0)
                })
                .collect();
            out.push_str(&format!("\n  {name}\n"));
            for row in &table {
                let cells: Vec<String> = row
                    .iter()
                    .zip(&widths)
                    .map(|(c, w)| format!("{c:<w$}"))
                    .collect();
                out.push_str(&format!("    {}\n", cells.join("  ").trim_end()));
            }
        }
        out.push('\n');
    }
    out
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The leaderboards as CSV, one row per entry.
pub fn render_csv(boards: &[Leaderboard]) -> String {
    let mut out = String::from(
        "experiment,env,method,sweep,metric,lower_is_better,rank,tied,n,mean,std,median,best,worst,best_run,\
         runs,finished,failed,interrupted,running,without_value,missing_seeds,wall_s_per_iteration,wall_s\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    for b in boards {
        for e in b.entries() {
            let missing: Vec<String> = e.missing_seeds.iter().map(|s| s.to_string()).collect();
            let row = [
                csv_field(&b.experiment),
                csv_field(&e.env),
                csv_field(&e.method),
                csv_field(&e.sweep.join("; ")),
                csv_field(&b.metric),
                b.lower_is_better.to_string(),
                e.rank.map_or(String::new(), |r| r.to_string()),
                e.tied.to_string(),
                e.n.to_string(),
                opt(e.mean),
                opt(e.std),
                opt(e.median),
                opt(e.best),
                opt(e.worst),
                e.best_run.clone().unwrap_or_default(),
                e.runs.len().to_string(),
                e.count(RunStatus::Finished).to_string(),
                e.count(RunStatus::Failed).to_string(),
                e.count(RunStatus::Interrupted).to_string(),
                e.count(RunStatus::Running).to_string(),
                e.without_value().to_string(),
                missing.join(" "),
                opt(e.wall_per_iteration),
                opt(e.wall_s),
            ];
            out.push_str(&row.join(","));
            out.push('\n');
        }
    }
    out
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
}
