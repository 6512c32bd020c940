//! Line and point charts for Silt's outputs and reports, written as PNG and SVG.
//!
//! Text is drawn with the DejaVu Sans font embedded in this crate (`assets/`, Bitstream Vera
//! licence), through plotters' `ab_glyph` feature: no fontconfig or other system font library
//! is needed at build or run time.

#![warn(missing_docs)]

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    /// A polyline through the points.
    Line,
    /// A small circle at each point.
    Points,
    /// A polyline with a circle at each point.
    LinePoints,
}

/// One named series of a chart.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// `(x, y)` points; non-finite ones are skipped (they break a line).
    pub points: Vec<(f64, f64)>,
    /// Line or points.
    pub mark: Mark,
}

/// A chart: axes, labels and series.
#[derive(Clone, Debug, Default)]
pub struct Chart {
    /// Caption.
    pub title: String,
    /// Label of the x axis, with its unit.
    pub x_label: String,
    /// Label of the y axis, with its unit.
    pub y_label: String,
    /// The series, drawn in order with a fixed palette.
    pub series: Vec<Series>,
    /// Axis ranges; `None` fits the data with a 5 % margin.
    pub x_range: Option<(f64, f64)>,
    /// See `x_range`.
    pub y_range: Option<(f64, f64)>,
}

/// A chart that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    /// The output file.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(90, 90, 90),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
                .map_err(|_| "the embedded font is not a valid TrueType file".to_string())
        })
        .clone()
}

fn fitted(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 * lo.abs().max(1.0) };
    (lo - pad, hi + pad)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, chart: &Chart) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<DB::ErrorType>| err.to_string();
    root.fill(&WHITE).map_err(e)?;
    let all = || chart.series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = chart.x_range.unwrap_or_else(|| fitted(all().map(|p| p.0)));
    let (y0, y1) = chart.y_range.unwrap_or_else(|| fitted(all().map(|p| p.1)));
    let mut plot = ChartBuilder::on(&root)
        .caption(&chart.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(62)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    plot.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(e)?;
    for (k, series) in chart.series.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let inside = |&&(x, y): &&(f64, f64)| x.is_finite() && y.is_finite();
        let annotation = match series.mark {
            Mark::Line | Mark::LinePoints => {
                // A non-finite point splits the line into separate pieces.
                let mut pieces: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
                for &(x, y) in &series.points {
                    if x.is_finite() && y.is_finite() {
                        pieces.last_mut().expect("never empty").push((x, y));
                    } else if !pieces.last().expect("never empty").is_empty() {
                        pieces.push(Vec::new());
                    }
                }
                if series.mark == Mark::LinePoints {
                    plot.draw_series(series.points.iter().filter(inside).map(|&p| Circle::new(p, 3, color.filled())))
                        .map_err(e)?;
                }
                let mut annotation = None;
                for piece in pieces.into_iter().filter(|p| !p.is_empty()) {
                    annotation = Some(plot.draw_series(LineSeries::new(piece, color.stroke_width(2))).map_err(e)?);
                }
                annotation
            }
            Mark::Points => Some(
                plot.draw_series(series.points.iter().filter(inside).map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(e)?,
            ),
        };
        if let Some(annotation) = annotation {
            annotation
                .label(series.name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
    }
    plot.configure_series_labels()
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// Writes `chart` as a PNG of `size` pixels.
pub fn write_png(chart: &Chart, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    let fail = |message: String| PlotError { path: path.display().to_string(), message };
    register_font().map_err(fail)?;
    draw(BitMapBackend::new(path, size).into_drawing_area(), chart).map_err(fail)
}

/// Writes `chart` as an SVG of `size` (its text names the font family; viewers supply it).
pub fn write_svg(chart: &Chart, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    let fail = |message: String| PlotError { path: path.display().to_string(), message };
    register_font().map_err(fail)?;
    draw(SVGBackend::new(path, size).into_drawing_area(), chart).map_err(fail)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_png_and_svg_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let chart = Chart {
            title: "parabola".into(),
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            series: vec![
                Series {
                    name: "y = x²".into(),
                    points: (0..20).map(|k| (k as f64 * 0.1, (k as f64 * 0.1).powi(2))).collect(),
                    mark: Mark::Line,
                },
                Series {
                    name: "gap".into(),
                    points: vec![(0.0, 1.0), (f64::NAN, 1.0), (1.0, 2.0)],
                    mark: Mark::Points,
                },
            ],
            ..Chart::default()
        };
        let png = dir.path().join("c.png");
        let svg = dir.path().join("c.svg");
        write_png(&chart, &png, (640, 480)).unwrap();
        write_svg(&chart, &svg, (640, 480)).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("parabola") && text.contains("x [m]"));
    }
}
