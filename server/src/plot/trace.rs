//! `trace`: the measured x(t) and u(t) with the fitted model's simulation laid
//! over it, shot by shot, as Figure 4.10 lays the fitted cycle over the
//! measured one. Sticks (the analysis's plateaus) are shaded in both panels;
//! the force panel carries the model's static levels, which every breakaway
//! of the log should reach.

use identify::friction::FrictionModel;
use identify::trace::{Trace, TraceAnalysis};
use plotters::prelude::*;

use super::style::{self, decimate, extent, padded};
use super::{err, svg, PlotError};

/// Points per series: enough for the eye at 900 px.
const MAX_POINTS: usize = 3000;

/// The figure. `overlay` is `Objective::overlay(model)`: per slip, the logged
/// samples it compares, `(t, measured x, simulated x)`.
pub fn figure(
    trace: &Trace,
    analysis: &TraceAnalysis,
    overlay: &[Vec<(f64, f64, f64)>],
    model: &FrictionModel,
) -> Result<String, PlotError> {
    let t = trace.t_s();
    let (t0, t1) = (t[0], t[t.len() - 1].max(t[0] + 1e-9));
    let xs: Vec<(f64, f64)> = t.iter().copied().zip(trace.x_m().iter().copied()).collect();
    let us: Vec<(f64, f64)> = t.iter().copied().zip(trace.u_n().iter().copied()).collect();
    let sims: Vec<Vec<(f64, f64)>> = overlay
        .iter()
        .map(|shot| shot.iter().map(|&(t, _, x)| (t, x)).collect())
        .collect();
    let (xlo, xhi) = extent(
        xs.iter()
            .map(|p| p.1)
            .chain(sims.iter().flatten().map(|p| p.1)),
    );
    // Headroom above the data for the legend, so it covers none of it.
    let (xlo, xhi) = padded(xlo, xhi + 0.4 * (xhi - xlo), 0.05);
    let (ulo, uhi) = extent(
        us.iter()
            .map(|p| p.1)
            .chain([model.fs_plus_n(), model.fs_minus_n()]),
    );
    let (ulo, uhi) = padded(ulo, uhi + 0.55 * (uhi - ulo), 0.05);
    let title = "Measured trace and the fitted model's simulation";
    svg(style::SIZE_TWO_PANELS, title, |root| {
        let root = root.titled(title, style::caption()).map_err(err)?;
        let (top, bottom) = root.split_vertically(310);

        let mut cx = ChartBuilder::on(&top)
            .margin(10)
            .margin_right(24)
            .x_label_area_size(36)
            .y_label_area_size(72)
            .build_cartesian_2d(t0..t1, xlo..xhi)
            .map_err(err)?;
        style::draw_mesh(&mut cx, "time t (s)", "position x (m)")?;
        cx.draw_series(stick_rects(analysis, (xlo, xhi)))
            .map_err(err)?;
        cx.draw_series(LineSeries::new(
            decimate(&xs, MAX_POINTS),
            style::line(style::MEASURED, 1),
        ))
        .map_err(err)?
        .label("measured x")
        .legend(style::legend_line(style::MEASURED, 2));
        let per_shot = (MAX_POINTS / sims.len().max(1)).max(50);
        for (i, s) in sims.iter().enumerate() {
            let series = cx
                .draw_series(LineSeries::new(
                    decimate(s, per_shot),
                    style::line(style::MODEL, 2),
                ))
                .map_err(err)?;
            if i == 0 {
                series
                    .label("model, simulated per slip")
                    .legend(style::legend_line(style::MODEL, 2));
            }
        }
        style::draw_legend(&mut cx, SeriesLabelPosition::UpperRight)?;

        let mut cu = ChartBuilder::on(&bottom)
            .margin(10)
            .margin_right(24)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(t0..t1, ulo..uhi)
            .map_err(err)?;
        style::draw_mesh(&mut cu, "time t (s)", "control force u (N)")?;
        cu.draw_series(stick_rects(analysis, (ulo, uhi)))
            .map_err(err)?
            .label("stick (at rest)")
            .legend(style::legend_area(style::STICK));
        cu.draw_series(LineSeries::new(
            decimate(&us, MAX_POINTS),
            style::line(style::MEASURED, 1),
        ))
        .map_err(err)?
        .label("measured u")
        .legend(style::legend_line(style::MEASURED, 2));
        for (level, colour, name) in [
            (model.fs_plus_n(), style::PLUS, "model Fs+"),
            (model.fs_minus_n(), style::MINUS, "model Fs-"),
        ] {
            cu.draw_series(DashedLineSeries::new(
                [(t0, level), (t1, level)],
                8,
                5,
                style::line(colour, 2),
            ))
            .map_err(err)?
            .label(format!("{name} = {level:.3} N"))
            .legend(style::legend_line(colour, 2));
        }
        style::draw_legend(&mut cu, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// One shaded rectangle per stick, full panel height, drawn behind the data.
fn stick_rects(analysis: &TraceAnalysis, (lo, hi): (f64, f64)) -> Vec<Rectangle<(f64, f64)>> {
    analysis
        .sticks
        .iter()
        .map(|s| Rectangle::new([(s.start_s, lo), (s.end_s, hi)], style::STICK.filled()))
        .collect()
}
