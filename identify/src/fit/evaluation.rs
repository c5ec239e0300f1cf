//! A given model's misfit on a trace, part by part: the [`Objective`] a
//! fit descends, prepared once, and the [`Evaluation`] it gives any model.

use crate::controller::{Experiment, Law};
use crate::error::{Error, Result};
use crate::friction::{Direction, FrictionModel};
use crate::trace::{analyze, AnalysisOptions, Trace, TraceAnalysis};

use super::family::INTERVAL_DELTA_CHI2;
use super::objective::{
    fit_shot, pass, residuals_assuming, shot_residuals, sum_sq, Assumptions, Shots, Stop,
};
use super::shots::{self, ix, Measured, ShotStart};
use super::Goodness;

/// What one part of a model's misfit consists of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResidualKind {
    /// The start-up from the known initial state to the first stick.
    StartUp,
    /// A slip breaking away towards a direction, from its plateau.
    Slip(Direction),
    /// The mean breakaway reading of a static level.
    Breakaway(Direction),
}

/// One labelled part of a model's misfit.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualGroup {
    pub kind: ResidualKind,
    /// Trace time the group covers (s).
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Residuals in the group and their chi-square.
    pub count: usize,
    pub chi2: f64,
    /// RMS misfit in the group's unit: m for paths, N for readings.
    pub rms: f64,
    /// Simulated minus measured rest position at the slip's end (m).
    pub rest_error_m: Option<f64>,
    /// Where the aligned simulated breakaway sits, relative to the
    /// breakaway the analysis read off the log (s).
    pub breakaway_shift_s: Option<f64>,
}

/// A model's misfit to a trace, as the fit's cost sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub chi2: f64,
    /// Number of residuals (the degrees of freedom of a given model).
    pub residuals: usize,
    pub reduced_chi2: f64,
    /// One-sigma error of a logged position the path residuals divide by (m).
    pub sigma_x_m: f64,
    pub groups: Vec<ResidualGroup>,
}

/// The fit's cost on a trace, prepared once and evaluated for any model:
/// what one step of the search costs, and how well, say, Table 4.11's
/// parameters explain a lab's trace.
pub struct Objective<'a> {
    pub(super) exp: &'a Experiment,
    pub(super) measured: Measured,
    pub(super) analysis: TraceAnalysis,
}

impl<'a> Objective<'a> {
    pub fn new(trace: &Trace, exp: &'a Experiment) -> Result<Self> {
        if !matches!(exp.controller.law, Law::Pid) {
            return Err(Error::param(
                "controller.law",
                "pid (the fit reads a PID limit-cycle trace)",
                exp.controller.law.name(),
            ));
        }
        let analysis = analyze(
            trace,
            &AnalysisOptions::for_quantum(exp.quantization.position_m),
        );
        let measured = shots::measure(trace, exp, &analysis);
        if measured.shots.len() < 2 {
            return Err(Error::InsufficientData(format!(
                "the trace has {} slip(s) between stick plateaus that clear the noise ({} stick plateau(s) found): a fit needs at least two",
                measured.shots.len(),
                analysis.sticks.len()
            )));
        }
        Ok(Objective {
            exp,
            measured,
            analysis,
        })
    }

    /// The trace's analysis the cost was built from.
    pub fn analysis(&self) -> &TraceAnalysis {
        &self.analysis
    }

    /// The chi-square of `model` and the number of residuals it sums.
    pub fn chi2(&self, model: &FrictionModel) -> (f64, usize) {
        let r = residuals_assuming(
            &self.measured,
            self.exp,
            model,
            Shots::All,
            &Assumptions::PHYSICS,
            &Stop::NEVER,
        )
        .expect("nothing stops it");
        (sum_sq(&r), r.len())
    }

    /// The misfit of `model`, by shot and reading.
    pub fn evaluate(&self, model: &FrictionModel) -> Evaluation {
        self.evaluate_until(model, &Stop::NEVER)
            .expect("nothing stops it")
    }

    /// [`Objective::evaluate`], `None` where `stop` stopped it first.
    fn evaluate_until(&self, model: &FrictionModel, stop: &Stop) -> Option<Evaluation> {
        let m = &self.measured;
        let mut groups = Vec::new();
        let mut buf = Vec::new();
        let (fits, readings) = pass(m, self.exp, model, &Assumptions::PHYSICS, stop)?;
        for (shot, f) in m.shots.iter().zip(&fits) {
            buf.clear();
            shot_residuals(m, shot, f, &mut buf);
            let chi2 = sum_sq(&buf);
            let (kind, shift) = match shot.start {
                ShotStart::Known => (ResidualKind::StartUp, None),
                ShotStart::Breakaway { direction, .. } => (
                    ResidualKind::Slip(direction),
                    Some(f.tau_s - shot.departure_s),
                ),
            };
            groups.push(ResidualGroup {
                kind,
                t_start_s: m.t[shot.first],
                t_end_s: m.t[shot.last - 1],
                count: buf.len(),
                chi2,
                // In metres, of the misfit itself: the chi-square is of
                // the whitened residuals.
                rms: (sum_sq(&f.misfit_m) / f.misfit_m.len().max(1) as f64).sqrt(),
                rest_error_m: Some(f.path.rest_x_m() - shot.rest_x_m),
                breakaway_shift_s: shift,
            });
        }
        for d in [Direction::Positive, Direction::Negative] {
            if let (Some(r), Some(rd)) = (readings[ix(d)], m.readings[ix(d)].as_ref()) {
                groups.push(ResidualGroup {
                    kind: ResidualKind::Breakaway(d),
                    t_start_s: m.t[0],
                    t_end_s: *m.t.last().expect("a trace has samples"),
                    count: 1,
                    chi2: r * r,
                    rms: (r * rd.stderr_n).abs(),
                    rest_error_m: None,
                    breakaway_shift_s: None,
                });
            }
        }
        let chi2: f64 = groups.iter().map(|g| g.chi2).sum();
        let n: usize = groups.iter().map(|g| g.count).sum();
        Some(Evaluation {
            chi2,
            residuals: n,
            reduced_chi2: chi2 / n.max(1) as f64,
            sigma_x_m: m.sigma_x_m,
            groups,
        })
    }

    /// Each shot of `model` laid over the log: per shot, the logged samples
    /// it compares, `(t_s, measured x_m, simulated x_m)`, the simulation
    /// slid to its best alignment (what a plot of the fit shows).
    pub fn overlay(&self, model: &FrictionModel) -> Vec<Vec<(f64, f64, f64)>> {
        let m = &self.measured;
        m.shots
            .iter()
            .map(|shot| {
                let f = fit_shot(
                    m,
                    self.exp,
                    model,
                    shot,
                    &Assumptions::PHYSICS,
                    &Stop::NEVER,
                )
                .expect("nothing stops it");
                (shot.first..shot.last)
                    .map(|i| (m.t[i], m.x[i], f.path.at(m.t[i] - f.tau_s).0))
                    .collect()
            })
            .collect()
    }

    /// How well `model` of `k` parameters reproduces the trace; `None`
    /// where `stop` stopped it first.
    pub(super) fn goodness(
        &self,
        model: &FrictionModel,
        k: usize,
        stop: &Stop,
    ) -> Option<Goodness> {
        let e = self.evaluate_until(model, stop)?;
        let dof = e.residuals.saturating_sub(k).max(1);
        let rms = |it: &mut dyn Iterator<Item = (f64, usize)>| {
            let (mut s, mut n) = (0.0, 0usize);
            for (v, c) in it {
                s += v;
                n += c;
            }
            if n > 0 {
                (s / n as f64).sqrt()
            } else {
                0.0
            }
        };
        let slips = |g: &&ResidualGroup| !matches!(g.kind, ResidualKind::Breakaway(_));
        Some(Goodness {
            interval_delta_chi2: INTERVAL_DELTA_CHI2 * (e.chi2 / dof as f64).max(1.0),
            chi2: e.chi2,
            dof,
            reduced_chi2: e.chi2 / dof as f64,
            rms_path_m: rms(&mut e
                .groups
                .iter()
                .filter(slips)
                .map(|g| (g.rms * g.rms * g.count as f64, g.count))),
            rms_stick_position_m: rms(&mut e
                .groups
                .iter()
                .filter(slips)
                .filter_map(|g| g.rest_error_m.map(|r| (r * r, 1)))),
            rms_breakaway_n: rms(&mut e
                .groups
                .iter()
                .filter(|g| matches!(g.kind, ResidualKind::Breakaway(_)))
                .map(|g| (g.rms * g.rms, 1))),
        })
    }
}

/// The misfit of a given model against a trace: how well, say, Table
/// 4.11's parameters explain a lab's trace.
pub fn evaluate(trace: &Trace, exp: &Experiment, model: &FrictionModel) -> Result<Evaluation> {
    Ok(Objective::new(trace, exp)?.evaluate(model))
}
