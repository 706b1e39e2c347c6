//! Line charts of the training log as SVG text (plotters' SVG backend), inlined in the report.
//! Text is emitted as SVG `<text>` in a generic sans-serif font, so no font files are needed and
//! the browser lays the labels out. A dashed vertical line marks where stage 2 starts; single
//! end-of-run values (test PSNR, test SSIM) are drawn as labelled dots.

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;

/// Pixel size of one chart, and the width of its legend panel on the right (so the legend
/// never hides a curve).
const SIZE: (u32, u32) = (640, 320);
const LEGEND_WIDTH: u32 = 170;
const GREY: RGBColor = RGBColor(90, 90, 90);

/// Tableau's ten colours: distinct in print and for the common colour-vision deficiencies.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One curve of a chart.
pub struct Line<'a> {
    pub label: String,
    pub points: &'a [(f64, f64)],
}

/// One value shown as a dot (e.g. the final test PSNR at the last iteration).
pub struct Dot {
    pub label: String,
    pub at: (f64, f64),
}

/// What one chart shows.
pub struct Chart<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub lines: Vec<Line<'a>>,
    pub dots: Vec<Dot>,
    /// Logarithmic y axis (losses span decades); non-positive values are left out.
    pub log_y: bool,
    /// Iteration where stage 2 starts (marked), if the run got there.
    pub stage2_start: Option<f64>,
    /// Right end of the x axis.
    pub x_max: f64,
}

/// The chart as an SVG document, or `None` when it has nothing to draw.
pub fn svg(chart: &Chart) -> anyhow::Result<Option<String>> {
    let keep = |y: f64| y.is_finite() && (!chart.log_y || y > 0.0);
    let ys: Vec<f64> = chart
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .chain(chart.dots.iter().map(|d| d.at.1))
        .filter(|&y| keep(y))
        .collect();
    let (Some(lo), Some(hi)) = (
        ys.iter().copied().reduce(f64::min),
        ys.iter().copied().reduce(f64::max),
    ) else {
        return Ok(None);
    };
    let x = 0.0..chart.x_max.max(1.0);
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let (plot, side) = root.split_horizontally(SIZE.0 - LEGEND_WIDTH);
        if chart.log_y {
            // Half a decade of room at both ends; a flat series still gets a decade.
            let (lo, hi) = (lo / 10f64.sqrt(), hi * 10f64.sqrt());
            draw(&plot, chart, x, (lo..hi).log_scale(), (lo, hi), None, keep)?;
        } else {
            let pad = if hi > lo {
                0.05 * (hi - lo)
            } else {
                0.5 + 0.05 * hi.abs()
            };
            let (lo, hi) = (lo - pad, hi + pad);
            draw(&plot, chart, x, lo..hi, (lo, hi), Some(&tick), keep)?;
        }
        legend(&side, chart)?;
        root.present()?;
    }
    Ok(Some(text))
}

/// A linear axis tick without trailing zeros (`30000`, `0.95`).
fn tick(v: &f64) -> String {
    let text = format!("{v:.4}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".into()
    } else {
        text.into()
    }
}

fn line_colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

/// Draws `chart` on `area` with y axis `y` spanning `y_span`; `y_tick` formats the y labels
/// (plotters' own formatting when `None`).
fn draw<Y>(
    area: &DrawingArea<SVGBackend, Shift>,
    chart: &Chart,
    x: Range<f64>,
    y: Y,
    y_span: (f64, f64),
    y_tick: Option<&dyn Fn(&f64) -> String>,
    keep: impl Fn(f64) -> bool,
) -> anyhow::Result<()>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut ctx = ChartBuilder::on(area)
        .caption(chart.title, ("sans-serif", 17))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)?;
    let x_tick = |v: &f64| format!("{v:.0}");
    let mut mesh = ctx.configure_mesh();
    mesh.x_desc("iteration")
        .y_desc(chart.y_label)
        .label_style(("sans-serif", 12))
        .x_label_formatter(&x_tick)
        .light_line_style(WHITE.mix(0.0));
    if let Some(f) = y_tick {
        mesh.y_label_formatter(f);
    }
    mesh.draw()?;
    for (k, line) in chart.lines.iter().enumerate() {
        let points = line.points.iter().copied().filter(|p| keep(p.1));
        ctx.draw_series(LineSeries::new(points, line_colour(k).stroke_width(2)))?;
    }
    for (k, dot) in chart.dots.iter().enumerate() {
        let colour = line_colour(chart.lines.len() + k);
        ctx.draw_series(std::iter::once(Circle::new(dot.at, 5, colour.filled())))?;
    }
    if let Some(start) = chart.stage2_start {
        let ends = [(start, y_span.0), (start, y_span.1)];
        ctx.draw_series(DashedLineSeries::new(ends, 6, 4, GREY.stroke_width(1)))?;
    }
    Ok(())
}

/// One legend entry per line, dot and the stage-2 mark, top to bottom.
fn legend(area: &DrawingArea<SVGBackend, Shift>, chart: &Chart) -> anyhow::Result<()> {
    let style =
        TextStyle::from(("sans-serif", 12).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let mut y = 44;
    let label =
        |text: &str, y: i32| area.draw(&Text::new(text.to_string(), (30, y), style.clone()));
    for (k, line) in chart.lines.iter().enumerate() {
        area.draw(&PathElement::new(
            vec![(4, y), (24, y)],
            line_colour(k).stroke_width(2),
        ))?;
        label(&line.label, y)?;
        y += 18;
    }
    for (k, dot) in chart.dots.iter().enumerate() {
        let colour = line_colour(chart.lines.len() + k);
        area.draw(&Circle::new((14, y), 4, colour.filled()))?;
        label(&dot.label, y)?;
        y += 18;
    }
    if chart.stage2_start.is_some() {
        area.draw(&DashedPathElement::new(
            vec![(4, y), (24, y)],
            4,
            3,
            GREY.stroke_width(1),
        ))?;
        label("stage 2 starts", y)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_ticks_drop_trailing_zeros() {
        assert_eq!(tick(&30000.0), "30000");
        assert_eq!(tick(&0.95), "0.95");
        assert_eq!(tick(&-0.00001), "0");
    }

    #[test]
    fn a_report_chart_is_an_svg_with_its_labels_and_nothing_to_draw_gives_none() {
        let points = [(10.0, 1.0), (20.0, 0.1), (30.0, 0.0)];
        let chart = Chart {
            title: "Losses",
            y_label: "loss",
            lines: vec![Line {
                label: "total".into(),
                points: &points,
            }],
            dots: vec![],
            log_y: true,
            stage2_start: Some(20.0),
            x_max: 30.0,
        };
        let svg = svg(&chart).expect("drawn").expect("something to draw");
        assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
        for text in ["Losses", "total", "stage 2 starts", "iteration"] {
            assert!(svg.contains(text), "no '{text}' in the chart");
        }
        let empty = Chart {
            lines: vec![Line {
                label: "zero".into(),
                points: &points[2..],
            }],
            stage2_start: None,
            ..chart
        };
        assert!(svg_is_none(&empty));
    }

    fn svg_is_none(chart: &Chart) -> bool {
        svg(chart).expect("no drawing error").is_none()
    }
}
