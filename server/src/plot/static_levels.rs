//! `static-levels`: Table 3.1 as a plot. Each sticking-limit row gives one
//! Fs+ and one Fs- (eq. 3.4), drawn against its gain; beside them each
//! level's mean, its upper bound (what the compensator must exceed), the
//! trend the estimate tested (level against sticking position, drawn at each
//! row's position so it lines up with the rows) and the rows flagged as
//! outliers.

use identify::static_friction::{LevelEstimate, StaticFrictionEstimate, StickingLimit};
use plotters::prelude::*;

use super::style::{self, extent, padded};
use super::{err, svg, PlotError};

pub fn figure(rows: &[StickingLimit], est: &StaticFrictionEstimate) -> Result<String, PlotError> {
    let (klo, khi) = padded_kp(rows);
    let levels = [
        (&est.fs_plus, style::PLUS, "Fs+", true),
        (&est.fs_minus, style::MINUS, "Fs-", false),
    ];
    let (flo, fhi) = extent(
        levels
            .iter()
            .flat_map(|(l, ..)| l.levels_n.iter().copied().chain([l.bound_n, l.mean_n])),
    );
    let (flo, fhi) = padded(flo.min(0.0), fhi.max(0.0), 0.08);
    let title = "Static friction levels per gain (sticking limits)";
    svg(style::SIZE, title, |root| {
        let mut c = ChartBuilder::on(&root)
            .caption(title, style::caption())
            .margin(12)
            .margin_right(24)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(klo..khi, flo..fhi)
            .map_err(err)?;
        style::draw_mesh(
            &mut c,
            "proportional gain Kp (N/m)",
            "static friction level (N)",
        )?;
        c.draw_series(LineSeries::new(
            [(klo, 0.0), (khi, 0.0)],
            style::line(style::GUIDE, 1),
        ))
        .map_err(err)?;
        for (level, colour, name, plus) in levels {
            draw_level(&mut c, rows, level, colour, name, plus, (klo, khi))?;
        }
        if est.fs_plus.outliers.len() + est.fs_minus.outliers.len() > 0 {
            // Only the legend entry; the crosses are drawn per level.
            c.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(err)?
                .label("outlier (left out of mean, bound and trend)")
                .legend(|(x, y)| Cross::new((x + 9, y), 6, style::FLAG.stroke_width(2)));
        }
        style::draw_legend(&mut c, SeriesLabelPosition::MiddleRight)?;
        Ok(())
    })
}

fn padded_kp(rows: &[StickingLimit]) -> (f64, f64) {
    let (lo, hi) = extent(rows.iter().map(|r| r.kp));
    padded(lo, hi, 0.06)
}

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn draw_level(
    c: &mut Chart<'_, '_>,
    rows: &[StickingLimit],
    level: &LevelEstimate,
    colour: RGBColor,
    name: &str,
    plus: bool,
    (klo, khi): (f64, f64),
) -> Result<(), PlotError> {
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .zip(&level.levels_n)
        .map(|(r, &f)| (r.kp, f))
        .collect();
    c.draw_series(pts.iter().map(|&p| Circle::new(p, 5, colour.filled())))
        .map_err(err)?
        .label(format!("{name} per row"))
        .legend(style::legend_dot(colour));
    c.draw_series(
        level
            .outliers
            .iter()
            .filter_map(|&i| pts.get(i))
            .map(|&p| Cross::new(p, 9, style::FLAG.stroke_width(2))),
    )
    .map_err(err)?;
    c.draw_series(DashedLineSeries::new(
        [(klo, level.mean_n), (khi, level.mean_n)],
        6,
        6,
        style::line(colour, 1),
    ))
    .map_err(err)?
    .label(format!("{name} mean {:.3} N", level.mean_n))
    .legend(style::legend_line(colour, 1));
    c.draw_series(LineSeries::new(
        [(klo, level.bound_n), (khi, level.bound_n)],
        style::line(colour, 3),
    ))
    .map_err(err)?
    .label(format!("{name} bound {:.3} N", level.bound_n))
    .legend(style::legend_line(colour, 3));
    if let Some(tr) = &level.trend {
        let mut line: Vec<(f64, f64)> = rows
            .iter()
            .enumerate()
            .filter(|(i, _)| !level.outliers.contains(i))
            .map(|(_, r)| {
                let x = if plus { r.x_low_m } else { r.x_high_m };
                (r.kp, tr.intercept_n + tr.slope_n_per_m * x)
            })
            .collect();
        line.sort_by(|a, b| a.0.total_cmp(&b.0));
        c.draw_series(DashedLineSeries::new(line, 2, 4, style::line(colour, 2)))
            .map_err(err)?
            .label(format!(
                "{name} trend against position, p = {:.3} ({})",
                tr.p_value,
                if tr.significant {
                    "significant"
                } else {
                    "not significant"
                }
            ))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 4, y), (x + 8, y), (x + 18, y)], colour)
            });
    }
    Ok(())
}
