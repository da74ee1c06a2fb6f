//! Line plots as PNG, in the style of the paper's Figures 9 and 12. The font is embedded
//! (DejaVu Sans) so a machine without fonts draws the same picture.

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::Once;

/// One curve: a legend label and (x, y) points.
pub struct Series {
    /// The legend's text.
    pub label: String,
    /// (x, y) in the axes' units, joined in this order.
    pub points: Vec<(f64, f64)>,
}

/// A horizontal reference line, e.g. the effort threshold.
pub struct RefLine {
    /// The legend's text.
    pub label: String,
    /// Its height, in the y axis' units (the y range always takes it in).
    pub y: f64,
}

/// One figure: curves, dashed red reference lines across the whole x range, a legend. The axes
/// fit the data.
pub struct LinePlot<'a> {
    /// The caption above the chart.
    pub title: &'a str,
    /// The x axis' name, with its unit, e.g. "time (s)".
    pub x_label: &'a str,
    /// The y axis' name, with its unit, e.g. "effort (mA)".
    pub y_label: &'a str,
    /// The curves, coloured in turn from a six-colour palette.
    pub series: &'a [Series],
    /// The reference lines; may be empty.
    pub ref_lines: &'a [RefLine],
}

static FONT: Once = Once::new();

fn ensure_font() {
    FONT.call_once(|| {
        // Registering can only fail on a malformed font, and this one is compiled in.
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

/// Draws `plot` into a PNG at `path`, 900x500 pixels.
pub fn draw_png(path: &Path, plot: &LinePlot<'_>) -> anyhow::Result<()> {
    ensure_font();
    let xs = plot.series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let ys = plot.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).chain(plot.ref_lines.iter().map(|r| r.y));
    let (x0, x1) = bounds(xs).unwrap_or((0.0, 1.0));
    let (y0, y1) = bounds(ys).unwrap_or((0.0, 1.0));
    let pad = ((y1 - y0) * 0.08).max(1e-6);
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(plot.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1.max(x0 + 1e-6), (y0 - pad)..(y1 + pad))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label)
        .y_desc(plot.y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for (i, s) in plot.series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), colour.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    for r in plot.ref_lines {
        let style = RED.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new([(x0, r.y), (x1, r.y)], 8, 6, style))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(r.label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.filter(|v| v.is_finite()).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_a_threshold_line() {
        let dir = std::env::temp_dir().join(format!("legi-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let path = dir.join("effort.png");
        let series =
            [Series { label: "coxa".into(), points: (0..100).map(|i| (i as f64 * 0.01, -30.0 * i as f64)).collect() }];
        let lines = [RefLine { label: "threshold -3200 mA".into(), y: -3200.0 }];
        let plot = LinePlot { title: "effort", x_label: "t (s)", y_label: "mA", series: &series, ref_lines: &lines };
        draw_png(&path, &plot).expect("plot");
        let bytes = std::fs::read(&path).unwrap_or_default();
        assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"), "a real PNG, {} bytes", bytes.len());
        std::fs::remove_dir_all(&dir).ok();
    }
}
