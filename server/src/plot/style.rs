//! What every figure shares: one colour per *thing* (the measured log is
//! always the same grey, the fitted model always the same blue, Fs+ always
//! red...), so a reader who learned one figure can read the next, plus the
//! fonts, sizes and small drawing helpers.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Figure size in SVG user units (px): wide enough for a laptop, scalable.
pub const SIZE: (u32, u32) = (900, 560);
/// Height of a two-panel figure.
pub const SIZE_TWO_PANELS: (u32, u32) = (900, 680);

pub const FONT: &str = "sans-serif";

/// The measured log.
pub const MEASURED: RGBColor = RGBColor(0x44, 0x44, 0x44);
/// The fitted model (its simulation, its curves, its map).
pub const MODEL: RGBColor = RGBColor(0x1f, 0x6f, 0xb4);
/// The span of the model over its parameters' intervals.
pub const BAND: RGBAColor = RGBAColor(0x1f, 0x6f, 0xb4, 0.18);
/// Sticks (the mass at rest), shaded behind a time series.
pub const STICK: RGBAColor = RGBAColor(0xf2, 0x9b, 0x30, 0.20);
/// The positive static level Fs+ and everything of that direction.
pub const PLUS: RGBColor = RGBColor(0xc6, 0x28, 0x28);
/// The negative static level Fs- and everything of that direction.
pub const MINUS: RGBColor = RGBColor(0x6a, 0x3d, 0x9a);
/// Reference lines (the identity, x = 0).
pub const GUIDE: RGBColor = RGBColor(0x99, 0x99, 0x99);
/// Controllers in the verification.
pub const PD: RGBColor = RGBColor(0xa0, 0x52, 0x2d);
pub const PID: RGBColor = RGBColor(0x2e, 0x8b, 0x57);
pub const COMPENSATED: RGBColor = MODEL;
/// Something flagged (outliers, a fixed point).
pub const FLAG: RGBColor = RGBColor(0x00, 0x00, 0x00);

pub fn caption() -> TextStyle<'static> {
    (FONT, 20).into_font().into()
}

pub fn label() -> TextStyle<'static> {
    (FONT, 15).into_font().into()
}

pub fn tick() -> TextStyle<'static> {
    (FONT, 13).into_font().into()
}

/// A note drawn in a corner of the plot area.
pub fn note() -> TextStyle<'static> {
    TextStyle::from((FONT, 13).into_font())
        .color(&MEASURED)
        .pos(Pos::new(HPos::Left, VPos::Top))
}

/// A line of the given colour and width.
pub fn line(c: impl Color, width: u32) -> ShapeStyle {
    c.stroke_width(width)
}

/// The legend swatch of a line.
pub fn legend_line(c: RGBColor, width: u32) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(width))
}

/// The legend swatch of a filled area.
pub fn legend_area(c: RGBAColor) -> impl Fn((i32, i32)) -> Rectangle<(i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 6), (x + 18, y + 6)], c.filled())
}

/// The legend swatch of a marker.
pub fn legend_dot(c: RGBColor) -> impl Fn((i32, i32)) -> Circle<(i32, i32), i32> {
    move |(x, y)| Circle::new((x + 9, y), 4, c.filled())
}

/// The mesh every figure draws: the axis descriptions, small ticks printed
/// by [`fmt_tick`], no light grid lines.
pub fn draw_mesh<'a, DB>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), super::PlotError>
where
    DB: DrawingBackend + 'a,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(tick())
        .axis_desc_style(label())
        .x_label_formatter(&fmt_tick)
        .y_label_formatter(&fmt_tick)
        .light_line_style(WHITE)
        .draw()
        .map_err(super::err)
}

/// The legend every figure draws: small type on a light box, at `at`.
pub fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    at: SeriesLabelPosition,
) -> Result<(), super::PlotError>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .label_font(tick())
        .background_style(WHITE.mix(0.85))
        .border_style(GUIDE)
        .position(at)
        .draw()
        .map_err(super::err)
}

/// `(lo, hi)` widened by `frac` of the span on each side; a degenerate span
/// gets a unit (or relative) width so an axis is never empty.
pub fn padded(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && lo <= hi {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let span = hi - lo;
    let pad = if span > 0.0 {
        span * frac
    } else {
        0.5 * lo.abs().max(1e-3)
    };
    (lo - pad, hi + pad)
}

/// Min and max of the finite values.
pub fn extent(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

/// At most about `max` points of a series, keeping each bucket's lowest and
/// highest sample so that a decimated plot still shows every peak and stick
/// (a 24 000-row log would otherwise make a megabyte of SVG path).
pub fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    let bucket = points.len().div_ceil(max.max(2) / 2).max(1);
    if bucket <= 2 {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(2 * points.len() / bucket + 2);
    for chunk in points.chunks(bucket) {
        let lo = chunk.iter().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = chunk.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(&lo), Some(&hi)) = (lo, hi) {
            // In time order, so the path does not double back.
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

/// Formats a tick value without float noise (`0.30000000000000004`).
pub fn fmt_tick(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_extremes_and_order() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (i as f64, if i == 4321 { 9.0 } else { 0.0 }))
            .collect();
        let d = decimate(&pts, 500);
        assert!(d.len() <= 520, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 9.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        assert_eq!(decimate(&pts[..10], 500).len(), 10);
    }

    #[test]
    fn padded_never_empty() {
        assert!(padded(1.0, 1.0, 0.05).0 < 1.0);
        assert_eq!(padded(f64::INFINITY, f64::NEG_INFINITY, 0.0), (0.0, 1.0));
        assert_eq!(fmt_tick(&0.30000000000000004), "0.3");
        assert_eq!(fmt_tick(&-0.00001), "0");
    }
}
