//! `friction`: the friction curve as Figures 2.1-2.5 draw it: the sticking
//! band (the vertical segment Fs- ... Fs+ at v = 0) and the model's slipping
//! force for v > 0 and v < 0, with the band the parameters' intervals span
//! (the model evaluated at each interval's ends, `FitReport::edge_models`),
//! over the velocities the trace reaches. Each slip of the log adds one
//! measured point: its mean velocity and mean force (a slip starts and ends
//! at rest, so its mean force is its mean friction).

use identify::friction::FrictionModel;
use plotters::prelude::*;

use super::style::{self, extent, padded};
use super::{err, svg, PlotError};

/// Velocities sampled per direction: few enough that each segment spans
/// several pixels (plotters rounds to whole pixels, and a dense gentle
/// slope would come out as a staircase).
const POINTS: usize = 48;

/// A measured slip: mean velocity (m/s) and mean force (N).
pub type SlipPoint = (f64, f64);

/// The figure. `edges` are models at the ends of the parameter intervals
/// (may be empty); `v_max_mps` the largest speed to draw.
pub fn figure(
    model: &FrictionModel,
    edges: &[(String, FrictionModel)],
    slips: &[SlipPoint],
    v_max_mps: f64,
) -> Result<String, PlotError> {
    let alpha = model.alpha_mps();
    let v_max = if v_max_mps.is_finite() && v_max_mps > alpha {
        v_max_mps
    } else {
        (alpha * 10.0).max(0.1)
    };
    let grid = |sign: f64| -> Vec<f64> {
        (0..=POINTS)
            .map(|i| {
                // Denser near breakaway, where exponential curves bend.
                let f = (i as f64 / POINTS as f64).powf(1.5);
                sign * (alpha + f * (v_max - alpha))
            })
            .collect()
    };
    let curve = |m: &FrictionModel, vs: &[f64]| -> Vec<(f64, f64)> {
        vs.iter().map(|&v| (v, m.slipping_force(v))).collect()
    };
    let plus_v = grid(1.0);
    let minus_v = grid(-1.0);
    // The band per velocity: min and max over the model and its edges.
    let band = |vs: &[f64]| -> Vec<(f64, f64, f64)> {
        vs.iter()
            .map(|&v| {
                let (lo, hi) = extent(
                    std::iter::once(model)
                        .chain(edges.iter().map(|e| &e.1))
                        .map(|m| m.slipping_force(v)),
                );
                (v, lo, hi)
            })
            .collect()
    };
    let bands = [band(&plus_v), band(&minus_v)];
    let fs_span = extent(
        std::iter::once(model)
            .chain(edges.iter().map(|e| &e.1))
            .flat_map(|m| [m.fs_plus_n(), m.fs_minus_n()]),
    );
    let (flo, fhi) = extent(
        bands
            .iter()
            .flatten()
            .flat_map(|b| [b.1, b.2])
            .chain([fs_span.0, fs_span.1])
            .chain(slips.iter().map(|s| s.1)),
    );
    let (flo, fhi) = padded(flo, fhi, 0.08);
    let v_lim = v_max.max(slips.iter().fold(0.0, |m: f64, s| m.max(s.0.abs())));
    let (vlo, vhi) = padded(-v_lim, v_lim, 0.04);
    let title = "Friction force against velocity";
    svg(style::SIZE, title, |root| {
        let mut c = ChartBuilder::on(&root)
            .caption(title, style::caption())
            .margin(12)
            .margin_right(24)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(vlo..vhi, flo..fhi)
            .map_err(err)?;
        style::draw_mesh(&mut c, "velocity v (m/s)", "friction force F (N)")?;
        c.draw_series(LineSeries::new(
            [(vlo, 0.0), (vhi, 0.0)],
            style::line(style::GUIDE, 1),
        ))
        .map_err(err)?;
        if !edges.is_empty() {
            for (i, b) in bands.iter().enumerate() {
                let poly: Vec<(f64, f64)> = b
                    .iter()
                    .map(|p| (p.0, p.2))
                    .chain(b.iter().rev().map(|p| (p.0, p.1)))
                    .collect();
                let s = c
                    .draw_series(std::iter::once(Polygon::new(poly, style::BAND.filled())))
                    .map_err(err)?;
                if i == 0 {
                    // Often narrower than the line: the label says how wide.
                    let widest = bands
                        .iter()
                        .flatten()
                        .map(|p| p.2 - p.1)
                        .fold(0.0, f64::max);
                    s.label(format!(
                        "span over the parameter intervals (at most {widest:.3} N wide)"
                    ))
                    .legend(style::legend_area(style::BAND));
                }
            }
            // The static levels' own spans, as bars at v = 0.
            let w = 0.012 * (vhi - vlo);
            for (lo, hi) in [
                (fs_span.0.max(0.0), fs_span.1),
                (fs_span.0, fs_span.1.min(0.0)),
            ] {
                let lo_hi = extent(
                    std::iter::once(model)
                        .chain(edges.iter().map(|e| &e.1))
                        .flat_map(|m| [m.fs_plus_n(), m.fs_minus_n()])
                        .filter(|f| *f >= lo && *f <= hi),
                );
                if lo_hi.0.is_finite() {
                    c.draw_series(std::iter::once(Rectangle::new(
                        [(-w, lo_hi.0), (w, lo_hi.1)],
                        style::BAND.filled(),
                    )))
                    .map_err(err)?;
                }
            }
        }
        let mut first = true;
        for vs in [&plus_v, &minus_v] {
            let s = c
                .draw_series(LineSeries::new(
                    curve(model, vs),
                    style::line(style::MODEL, 3),
                ))
                .map_err(err)?;
            if first {
                s.label(format!("model slipping force ({})", model.family().name()))
                    .legend(style::legend_line(style::MODEL, 3));
                first = false;
            }
        }
        c.draw_series(LineSeries::new(
            [(0.0, model.fs_minus_n()), (0.0, model.fs_plus_n())],
            style::line(style::MODEL, 3),
        ))
        .map_err(err)?;
        for (level, colour, name) in [
            (model.fs_plus_n(), style::PLUS, "Fs+"),
            (model.fs_minus_n(), style::MINUS, "Fs-"),
        ] {
            c.draw_series(std::iter::once(Circle::new(
                (0.0, level),
                5,
                colour.filled(),
            )))
            .map_err(err)?
            .label(format!("sticking limit {name} = {level:.3} N"))
            .legend(style::legend_dot(colour));
        }
        if !slips.is_empty() {
            c.draw_series(
                slips
                    .iter()
                    .map(|&p| Circle::new(p, 4, style::MEASURED.stroke_width(2))),
            )
            .map_err(err)?
            .label("measured slips: mean velocity, mean force")
            .legend(move |(x, y)| Circle::new((x + 9, y), 4, style::MEASURED.stroke_width(2)));
        }
        style::draw_legend(&mut c, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}
