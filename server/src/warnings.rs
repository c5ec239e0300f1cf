//! Why a fit that ran to its end may still not be trusted: computed from
//! identify's report and the inputs it was given, so that the service and
//! the CLI say the same (`warnings` of the fit result, docs/formats.md).
//!
//! Each check is one a lab tripped over: a mass given twice too large fits
//! with reduced chi-square 34 and "converged"; positions in millimetres or
//! time in milliseconds fit too, to nonsense.

use identify::compensation::Verification;
use identify::controller::Experiment;
use identify::fit::{FitReport, StopReason};
use identify::trace::Trace;

use crate::cli::decimal::clean;
use crate::wire::warning::{WarningCode, WarningDto};

/// Above this reduced chi-square the misfit is not the log's noise. A model
/// that explains a trace leaves about 1 or less (the twelve validation
/// traces of an independent simulator: 0.33-0.84; the README's example 1.01);
/// a mass given twice too large leaves about 100, millimetres for metres 10^5.
pub const POOR_FIT_REDUCED_CHI2: f64 = 5.0;

/// Beyond this a position is not a positioning rig's (the dissertation's
/// rig spans ±0.5 m): most likely millimetres logged as metres.
pub const MAX_PLAUSIBLE_POSITION_M: f64 = 2.0;

/// A log slower than this cannot follow stick-slip (the dissertation logged
/// at 8 Hz and faster): most likely milliseconds logged as seconds.
pub const MAX_PLAUSIBLE_LOG_INTERVAL_S: f64 = 1.0;

/// An AIC difference below this is weak evidence for one family over another.
pub const WEAK_AIC_MARGIN: f64 = 2.0;

/// The warnings of one fit.
pub fn fit_warnings(
    trace: &Trace,
    exp: &Experiment,
    report: &FitReport,
    verification: &Verification,
) -> Vec<WarningDto> {
    let mut w = input_warnings(trace, exp, report.analysis.period_s);
    let chi = report.goodness.reduced_chi2;
    if chi.is_finite() && chi > POOR_FIT_REDUCED_CHI2 {
        w.push(WarningDto::new(
            WarningCode::PoorFit,
            format!(
                "reduced chi-square {chi:.1} (about 1 when the model explains the trace): the \
                 model does not explain the trace; check the mass ({} kg), the gains and the \
                 units of the trace and metadata",
                exp.mass_kg
            ),
        ));
    }
    if !verification.all_converged {
        let failed = verification
            .compensated
            .iter()
            .filter(|r| !r.converged)
            .count();
        w.push(WarningDto::new(
            WarningCode::VerificationNotConverged,
            format!(
                "the compensator did not converge in {failed} of {} simulated runs: do not \
                 load it into the rig as it is",
                verification.compensated.len()
            ),
        ));
    }
    if let [best, next, ..] = report.candidates.as_slice() {
        let margin = next.aic - best.aic;
        if margin.is_finite() && margin < WEAK_AIC_MARGIN {
            w.push(WarningDto::new(
                WarningCode::WeakFamilyChoice,
                format!(
                    "{} was chosen over {} by an AIC margin of {margin:.2} (below {WEAK_AIC_MARGIN} \
                     is weak): the trace hardly tells the two apart",
                    best.family.name(),
                    next.family.name()
                ),
            ));
        }
    }
    if !report.parameters.is_empty() && report.parameters.iter().all(|p| !p.identifiable) {
        w.push(WarningDto::new(
            WarningCode::NothingIdentifiable,
            "every parameter is flagged not identifiable: the trace does not pin the model down \
             (too few slips, or slips that all look alike)",
        ));
    }
    if matches!(report.stop_reason, StopReason::MaxEvaluations) {
        w.push(WarningDto::new(
            WarningCode::EvaluationBudgetReached,
            format!(
                "the search stopped on its evaluation budget after {} evaluations: this is the \
                 best model so far, not a converged one",
                report.evaluations
            ),
        ));
    }
    w
}

/// What the inputs alone say about their units: positions, logging interval
/// (against `period_s`, the motion's period, when known) and forces.
pub fn input_warnings(trace: &Trace, exp: &Experiment, period_s: Option<f64>) -> Vec<WarningDto> {
    let mut w = Vec::new();
    let max_abs = |v: &[f64]| v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let x_max = max_abs(trace.x_m());
    if x_max > MAX_PLAUSIBLE_POSITION_M {
        w.push(WarningDto::new(
            WarningCode::PositionsOutOfRange,
            format!(
                "positions reach {} m, beyond a positioning rig's range: the column x \
                 takes metres (millimetres logged as metres?)",
                clean(x_max)
            ),
        ));
    }
    let t = trace.t_s();
    let mut steps: Vec<f64> = t.windows(2).map(|p| p[1] - p[0]).collect();
    if !steps.is_empty() {
        steps.sort_by(f64::total_cmp);
        let dt = steps[steps.len() / 2];
        let longer_than_period = period_s.is_some_and(|p| dt > p);
        if dt > MAX_PLAUSIBLE_LOG_INTERVAL_S || longer_than_period {
            let against = match period_s {
                Some(p) if longer_than_period => {
                    format!("longer than the motion's period ({} s)", clean(p))
                }
                _ => format!("slower than stick-slip can be followed (at most {MAX_PLAUSIBLE_LOG_INTERVAL_S} s)"),
            };
            w.push(WarningDto::new(
                WarningCode::LogIntervalLong,
                format!(
                    "logged every {} s, {against}: the column t takes seconds \
                     (milliseconds logged as seconds?)",
                    clean(dt)
                ),
            ));
        }
    }
    if let Some(limit) = exp.controller.force_limit_n {
        let u_max = max_abs(trace.u_n());
        let slack = exp.quantization.force_n.max(1e-9 * limit);
        if u_max > limit + slack {
            w.push(WarningDto::new(
                WarningCode::ForcesBeyondSaturation,
                format!(
                    "logged forces reach {} N, beyond the controller's saturation \
                     force_limit_n = {limit} N: check the units of u and the metadata",
                    clean(u_max)
                ),
            ));
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn experiment() -> Experiment {
        crate::wire::parse_experiment_json(include_str!("../../examples/meta-rig.json")).unwrap()
    }

    fn codes(w: &[WarningDto]) -> Vec<WarningCode> {
        w.iter().map(|w| w.code).collect()
    }

    fn trace(scale_t: f64, scale_x: f64, u: f64) -> Trace {
        let t: Vec<f64> = (0..100).map(|k| k as f64 * 0.125 * scale_t).collect();
        let x: Vec<f64> = (0..100)
            .map(|k| 0.01 * scale_x * if k % 20 < 10 { 1.0 } else { -1.0 })
            .collect();
        Trace::new(t, x, vec![u; 100]).unwrap()
    }

    #[test]
    fn units_that_look_wrong_are_named() {
        let exp = experiment();
        assert!(input_warnings(&trace(1.0, 1.0, 1.0), &exp, Some(5.0)).is_empty());
        let w = input_warnings(&trace(1.0, 1000.0, 1.0), &exp, Some(5.0));
        assert_eq!(codes(&w), [WarningCode::PositionsOutOfRange]);
        assert!(w[0].message.contains("reach 10 m"), "{}", w[0]);
        let w = input_warnings(&trace(1000.0, 1.0, 1.0), &exp, Some(5000.0));
        assert_eq!(codes(&w), [WarningCode::LogIntervalLong]);
        assert!(w[0].message.contains("logged every 125 s"), "{}", w[0]);
        // Slower than the motion's own period: the log cannot show it.
        let w = input_warnings(&trace(1.0, 1.0, 1.0), &exp, Some(0.1));
        assert_eq!(codes(&w), [WarningCode::LogIntervalLong]);
        let w = input_warnings(&trace(1.0, 1.0, 9.0), &exp, Some(5.0));
        assert_eq!(codes(&w), [WarningCode::ForcesBeyondSaturation]);
        assert!(w[0].message.contains("7.6 N"), "{}", w[0]);
    }
}
