//! `verification`: the compensator checked by simulation, as Figures 5.3-5.5
//! set it beside the plain controllers: PD alone (comes to rest inside the
//! band [x_L, x_H], eq. 3.4), PID (the limit cycle, §4) and PD with the
//! compensation (converges to the reference), all on the identified model,
//! under the rig's own controller, from the same start.

use identify::controller::{Experiment, InitialState, Law};
use identify::friction::FrictionModel;
use identify::simulate::{simulate, Record, SimOptions, Trajectory};
use plotters::prelude::*;

use super::style::{self, decimate, extent, fmt_tick, padded};
use super::{err, svg, PlotError};

/// Points per series.
const MAX_POINTS: usize = 2500;

/// The three runs of the figure.
pub struct Runs {
    pub x0_m: f64,
    pub pd: Trajectory,
    /// `None` when the rig's controller has no integral action.
    pub pid: Option<Trajectory>,
    pub compensated: Trajectory,
    /// The PD band `[x_L, x_H]` of the model.
    pub pd_band_m: (f64, f64),
    /// The compensator's `[x~_L, x~_H]`.
    pub comp_band_m: (f64, f64),
}

/// Simulates the three runs: `exp`'s controller with its law replaced, from
/// rest at `x0_m`, for `duration_s`. `levels` are the compensator's `F~s+`,
/// `F~s-`.
pub fn simulate_runs(
    model: &FrictionModel,
    exp: &Experiment,
    levels: (f64, f64),
    x0_m: f64,
    duration_s: f64,
) -> identify::Result<Runs> {
    let start = exp.with_initial_state(Some(InitialState {
        x_m: x0_m,
        v_mps: 0.0,
    }))?;
    // One sample per 5 ms is finer than the eye and than most rigs' logs.
    let opts = SimOptions::new(duration_s, Record::Every(0.005))?;
    let run = |law: Law| -> identify::Result<Trajectory> {
        Ok(simulate(model, &start.with_law(law)?, &opts))
    };
    let kp = exp.controller.gains.kp;
    Ok(Runs {
        x0_m,
        pd: run(Law::Pd)?,
        pid: if exp.controller.gains.ki > 0.0 {
            Some(run(Law::Pid)?)
        } else {
            None
        },
        compensated: run(Law::Compensated {
            fs_plus_tilde_n: levels.0,
            fs_minus_tilde_n: levels.1,
        })?,
        pd_band_m: (-model.fs_plus_n() / kp, -model.fs_minus_n() / kp),
        comp_band_m: (-levels.0 / kp, -levels.1 / kp),
    })
}

pub fn figure(r: &Runs) -> Result<String, PlotError> {
    let mut series: Vec<(&str, RGBColor, &Trajectory)> = vec![("PD alone", style::PD, &r.pd)];
    if let Some(pid) = &r.pid {
        series.push(("PID", style::PID, pid));
    }
    series.push(("PD + compensation", style::COMPENSATED, &r.compensated));
    let t1 = series
        .iter()
        .filter_map(|s| s.2.t_s.last().copied())
        .fold(1e-3, f64::max);
    let (xlo, xhi) = extent(series.iter().flat_map(|s| s.2.x_m.iter().copied()).chain([
        r.x0_m,
        r.pd_band_m.0,
        r.pd_band_m.1,
    ]));
    let (xlo, xhi) = padded(xlo, xhi, 0.06);
    let (ulo, uhi) = extent(series.iter().flat_map(|s| s.2.u_n.iter().copied()));
    // Headroom above the force traces for the legend.
    let (ulo, uhi) = padded(ulo, uhi + 0.35 * (uhi - ulo), 0.06);
    let title = format!(
        "Verification on the identified model, from rest at x0 = {} m",
        fmt_tick(&r.x0_m)
    );
    svg(style::SIZE_TWO_PANELS, &title, |root| {
        let root = root.titled(&title, style::caption()).map_err(err)?;
        let (top, bottom) = root.split_vertically(330);
        let mut cx = ChartBuilder::on(&top)
            .margin(10)
            .margin_right(24)
            .x_label_area_size(36)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..t1, xlo..xhi)
            .map_err(err)?;
        style::draw_mesh(&mut cx, "time t (s)", "position x (m)")?;
        cx.draw_series(std::iter::once(Rectangle::new(
            [(0.0, r.pd_band_m.0), (t1, r.pd_band_m.1)],
            style::STICK.filled(),
        )))
        .map_err(err)?
        .label(format!(
            "PD sticking band [x_L, x_H] = [{}, {}] m",
            fmt_tick(&r.pd_band_m.0),
            fmt_tick(&r.pd_band_m.1)
        ))
        .legend(style::legend_area(style::STICK));
        cx.draw_series(LineSeries::new(
            [(0.0, 0.0), (t1, 0.0)],
            style::line(style::GUIDE, 1),
        ))
        .map_err(err)?;
        for &(name, colour, traj) in &series {
            let pts: Vec<(f64, f64)> = traj
                .t_s
                .iter()
                .copied()
                .zip(traj.x_m.iter().copied())
                .collect();
            let fin = traj.x_m.last().copied().unwrap_or(f64::NAN);
            cx.draw_series(LineSeries::new(
                decimate(&pts, MAX_POINTS),
                style::line(colour, 2),
            ))
            .map_err(err)?
            .label(format!("{name} (ends at x = {} m)", fmt_tick(&fin)))
            .legend(style::legend_line(colour, 2));
        }
        style::draw_legend(&mut cx, SeriesLabelPosition::UpperRight)?;

        let mut cu = ChartBuilder::on(&bottom)
            .margin(10)
            .margin_right(24)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..t1, ulo..uhi)
            .map_err(err)?;
        style::draw_mesh(&mut cu, "time t (s)", "control force u (N)")?;
        for &(name, colour, traj) in &series {
            let pts: Vec<(f64, f64)> = traj
                .t_s
                .iter()
                .copied()
                .zip(traj.u_n.iter().copied())
                .collect();
            cu.draw_series(LineSeries::new(
                decimate(&pts, MAX_POINTS),
                style::line(colour, 1),
            ))
            .map_err(err)?
            .label(name)
            .legend(style::legend_line(colour, 2));
        }
        style::draw_legend(&mut cu, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}
