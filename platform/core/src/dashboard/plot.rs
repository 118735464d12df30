//! SVG charts drawn with plotters: curves with a band over seeds, horizontal bars.

use super::{DashboardError, MAX_POINTS};
use crate::leaderboard::{band, fmt_num, Band};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;

/// Size of one plot in pixels.
const PLOT: (u32, u32) = (580, 360);

/// Colours of the methods (Tableau 10), in manifest order.
pub(crate) const PALETTE: [RGBColor; 10] = [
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
    /// Vertical lines at these x with their labels (an iteration bound).
    pub marks: Vec<(f64, String)>,
}

fn plot_err(title: &str) -> impl Fn(String) -> DashboardError + '_ {
    move |reason| DashboardError::Plot {
        title: title.to_string(),
        reason,
    }
}

/// Widest span of a logarithmic y axis drawn by plotters' own log scale; wider spans (a
/// diverged baseline beside a converged run) plot log10 y on a linear axis.
const MAX_LOG_AXIS_DECADES: f64 = 30.0;

/// Draws a line chart as an SVG document (log y axis when every value is positive and they
/// span more than two decades).
pub fn line_chart_svg(chart: &LineChart) -> Result<String, DashboardError> {
    let err = plot_err(&chart.title);
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    // The axes span the finite values; a diverged run's infinities and NaNs are left out of the
    // drawing (and counted in its legend), not allowed to blank the whole figure.
    for c in &chart.curves {
        for (i, &s) in c.band.steps.iter().enumerate() {
            let (lo, hi) = (c.band.lo[i], c.band.hi[i]);
            if lo.is_finite() && hi.is_finite() {
                x0 = x0.min(s as f64);
                x1 = x1.max(s as f64);
                y0 = y0.min(lo);
                y1 = y1.max(hi);
            }
        }
    }
    if !(x0.is_finite() && y0.is_finite() && y1.is_finite()) {
        return Err(err("no finite values to draw".into()));
    }
    for (x, _) in &chart.marks {
        x1 = x1.max(*x);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let decades = if y0 > 0.0 {
        y1.log10() - y0.log10()
    } else {
        0.0
    };
    let linear = |v: f64| v;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        if decades > MAX_LOG_AXIS_DECADES {
            // plotters' logarithmic axis does not return on such spans: plot log10 y on a
            // linear axis labelled with the powers of ten.
            let (lo, hi) = (y0.log10(), y1.log10());
            let pad = 0.04 * (hi - lo);
            let power = |v: &f64| fmt_num(10f64.powf(*v));
            draw_lines(
                &root,
                chart,
                x0..x1,
                (lo - pad)..(hi + pad),
                (y0, y1),
                f64::log10,
                &power,
            )
            .map_err(&err)?;
        } else if decades > 2.0 {
            let (lo, hi) = (y0 / 1.5, (y1 * 1.5).min(f64::MAX));
            let y_fmt = |v: &f64| fmt_num(*v);
            let span = (y0, y1);
            draw_lines(
                &root,
                chart,
                x0..x1,
                (lo..hi).log_scale(),
                span,
                linear,
                &y_fmt,
            )
            .map_err(&err)?;
        } else {
            // The axis and its width must be finite, or plotters' tick search loops forever
            // (found by fuzzing: -1.7e308 beside values near 1, or one value of 1.8e308). The
            // extremes are clamped to ±LIMIT first, so every sum below stays finite; a value
            // farther out is drawn at the axis' edge.
            const LIMIT: f64 = 0.49 * f64::MAX;
            let (y0, y1) = (y0.clamp(-LIMIT, LIMIT), y1.clamp(-LIMIT, LIMIT));
            let (centre, half) = if y1 > y0 {
                (0.5 * y0 + 0.5 * y1, 0.62 * (0.5 * y1 - 0.5 * y0))
            } else {
                (y0, 0.5 * y0.abs().max(1.0))
            };
            let axis = (centre - half)..(centre + half);
            let y_fmt = |v: &f64| fmt_num(*v);
            let span = (y0, y1);
            draw_lines(&root, chart, x0..x1, axis, span, linear, &y_fmt).map_err(&err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

/// Draws `chart` on axes `x`, `y`; every value is drawn at `map(value)`, the marks span the
/// values `span`, and the y ticks are labelled by `y_fmt`.
#[allow(clippy::too_many_arguments)]
fn draw_lines<YR>(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    chart: &LineChart,
    x: Range<f64>,
    y: YR,
    span: (f64, f64),
    map: impl Fn(f64) -> f64,
    y_fmt: &dyn Fn(&f64) -> String,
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
    let x_fmt = |v: &f64| format!("{v:.0}");
    ctx.configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(y_fmt)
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
        // The steps whose band and mean are finite where drawn.
        let drawn: Vec<usize> = (0..b.steps.len())
            .filter(|&i| {
                [b.lo[i], b.hi[i], b.mean[i]]
                    .iter()
                    .all(|v| map(*v).is_finite())
            })
            .collect();
        let at = |i: usize, v: &[f64]| (b.steps[i] as f64, map(v[i]));
        if drawn.iter().any(|&i| b.hi[i] > b.lo[i]) {
            let mut outline: Vec<(f64, f64)> = drawn.iter().map(|&i| at(i, &b.hi)).collect();
            outline.extend(drawn.iter().rev().map(|&i| at(i, &b.lo)));
            ctx.draw_series(std::iter::once(Polygon::new(outline, color.mix(0.18))))
                .map_err(e)?;
        }
        let points: Vec<(f64, f64)> = drawn.iter().map(|&i| at(i, &b.mean)).collect();
        let mut name = if b.runs > 1 {
            format!("{} ({} seeds)", c.name, b.runs)
        } else {
            c.name.clone()
        };
        let left_out = b.steps.len() - drawn.len();
        if left_out > 0 {
            name.push_str(&format!(" ({left_out} non-finite steps not drawn)"));
        }
        if points.is_empty() {
            continue;
        }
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
    let grey = RGBColor(0x55, 0x55, 0x55);
    for (at, label) in &chart.marks {
        let line = vec![(*at, map(span.0)), (*at, map(span.1))];
        ctx.draw_series(DashedLineSeries::new(line, 6, 4, grey.stroke_width(2)))
            .map_err(e)?
            .label(label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2))
            });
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
    // Only finite lengths span the axis, and its end stays finite (an infinite axis makes
    // plotters' tick search loop forever).
    let max = bars
        .iter()
        .map(|b| b.2)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let max = if max > 0.0 {
        (max * 1.25).min(f64::MAX)
    } else {
        1.0
    };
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
        marks: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
            marks: vec![(5.0, "K = 5".into())],
        })
        .unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        for text in [
            "iteration",
            "loss",
            "pdp.ioc (2 seeds)",
            "<polygon",
            "K = 5",
        ] {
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

    /// A diverged run beside a converged one (issue 22: 300 decades made the dashboard hang):
    /// every span renders, in bounded time, with its extremes on the axis. The spans of mixed
    /// signs (a linear axis) up to ±f64::MAX, the lone values near it and the infinite bar
    /// were found by fuzzing (fuzz/, target `plot`) or beside its findings.
    #[test]
    fn metrics_spanning_hundreds_of_decades_render() {
        let spans = [
            (7e-30, 5.8e289),
            (1e-300, 1e300),
            (1e-3, 1e25),
            (0.5, 2e3),
            (-1.7432711650807207e308, 10.0),
            (-1e308, 1e308),
            (f64::MIN, f64::MAX),
            (-4.98e187, 3.25e273),
            (1e290, 1.7e308),
        ];
        let alone = [-1.79e308, 1.79e308, f64::MAX, f64::MIN, 1e-320, 0.0];
        let bar = [f64::MAX, f64::INFINITY, f64::NAN, -1e308];
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for (lo, hi) in spans {
                let points = [(0, hi), (1, 1.0), (2, lo), (3, 0.03)];
                let svg = run_metric_svg("x", "loss", &points);
                tx.send((format!("[{lo:e}, {hi:e}]"), svg, "<polyline"))
                    .unwrap();
            }
            for v in alone {
                let svg = run_metric_svg("x", "loss", &[(0, v), (1, v)]);
                tx.send((format!("{v:e} alone"), svg, "<polyline")).unwrap();
            }
            for v in bar {
                let bars = [("a".into(), PALETTE[0], 1.0), ("b".into(), PALETTE[1], v)];
                let svg = bar_chart_svg("t", "ms", &bars);
                tx.send((format!("a bar of {v:e}"), svg, "<rect")).unwrap();
            }
        });
        for _ in 0..spans.len() + alone.len() + bar.len() {
            let (case, svg, tag) = rx
                .recv_timeout(std::time::Duration::from_secs(20))
                .expect("a chart did not render within 20 s");
            let svg = svg.unwrap_or_else(|e| panic!("{case}: {e}"));
            assert!(svg.starts_with("<svg") && svg.contains(tag), "{case}");
        }
    }
}
