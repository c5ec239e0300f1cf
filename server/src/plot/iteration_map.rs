//! `iteration-map`: the §4.3 iteration map `x_i -> x_{i+1}` (Figures
//! 4.6-4.8): the simulated map, its quadratic fit with the residual band,
//! the identity line, and the fixed point where the fit crosses it (the
//! limit cycle's amplitude on the x > 0 side; 0 for a converging Coulomb
//! model).

use identify::limit_cycle::LimitCyclePrediction;
use plotters::prelude::*;

use super::style::{self, extent, padded};
use super::{err, svg, PlotError};

pub fn figure(p: &LimitCyclePrediction) -> Result<String, PlotError> {
    let (lo, hi) = extent(
        p.map
            .iter()
            .flat_map(|m| [m.0, m.1])
            .chain([p.fixed_point_m]),
    );
    let (lo, hi) = padded(lo.min(0.0), hi, 0.05);
    let (xlo, xhi) = extent(p.map.iter().map(|m| m.0));
    let n = 120;
    let fit: Vec<(f64, f64)> = (0..=n)
        .map(|i| {
            let x = xlo + (xhi - xlo) * i as f64 / n as f64;
            (x, p.fit.eval(x))
        })
        .collect();
    let r = p.fit.max_residual_m;
    let title = "Iteration map of the PID limit cycle (§4.3)";
    svg(style::SIZE, title, |root| {
        let mut c = ChartBuilder::on(&root)
            .caption(title, style::caption())
            .margin(12)
            .margin_right(24)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(lo..hi, lo..hi)
            .map_err(err)?;
        style::draw_mesh(
            &mut c,
            "stick position x_i (m)",
            "next stick position x_i+1 (m)",
        )?;
        c.draw_series(DashedLineSeries::new(
            [(lo, lo), (hi, hi)],
            8,
            5,
            style::line(style::GUIDE, 2),
        ))
        .map_err(err)?
        .label("identity x_i+1 = x_i")
        .legend(style::legend_line(style::GUIDE, 2));
        if r > 0.0 && fit.len() > 1 {
            let poly: Vec<(f64, f64)> = fit
                .iter()
                .map(|&(x, y)| (x, y + r))
                .chain(fit.iter().rev().map(|&(x, y)| (x, y - r)))
                .collect();
            c.draw_series(std::iter::once(Polygon::new(poly, style::BAND.filled())))
                .map_err(err)?
                .label(format!("fit ± largest residual ({r:.2e} m)"))
                .legend(style::legend_area(style::BAND));
        }
        c.draw_series(LineSeries::new(fit, style::line(style::MODEL, 2)))
            .map_err(err)?
            .label(format!(
                "quadratic fit {:.4} + {:.4} x + {:.4} x²",
                p.fit.a0, p.fit.a1, p.fit.a2
            ))
            .legend(style::legend_line(style::MODEL, 2));
        c.draw_series(
            p.map
                .iter()
                .map(|&m| Circle::new(m, 4, style::MODEL.filled())),
        )
        .map_err(err)?
        .label("simulated map (model)")
        .legend(style::legend_dot(style::MODEL));
        let fp = p.fixed_point_m;
        c.draw_series(std::iter::once(Cross::new(
            (fp, fp),
            9,
            style::FLAG.stroke_width(3),
        )))
        .map_err(err)?
        .label(format!(
            "fixed point {fp:.4} ± {:.4} m, slope {:.3} ({})",
            p.delta_m,
            p.slope,
            if p.stable { "stable" } else { "unstable" }
        ))
        .legend(|(x, y)| Cross::new((x + 9, y), 6, style::FLAG.stroke_width(3)));
        if let Some(s) = p.simulated_fixed_point_m {
            c.draw_series(std::iter::once(Circle::new(
                (s, s),
                8,
                style::FLAG.stroke_width(2),
            )))
            .map_err(err)?
            .label(format!("fixed point of the simulated map {s:.4} m"))
            .legend(|(x, y)| Circle::new((x + 9, y), 6, style::FLAG.stroke_width(2)));
        }
        style::draw_legend(&mut c, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}
