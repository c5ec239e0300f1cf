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
    let failed = verification
        .compensated
        .iter()
        .filter(|r| !r.converged)
        .count();
    let aics: Vec<(&str, f64)> = report
        .candidates
        .iter()
        .map(|c| (c.family.name(), c.aic))
        .collect();
    let identifiable: Vec<bool> = report.parameters.iter().map(|p| p.identifiable).collect();
    w.extend(
        [
            poor_fit(report.goodness.reduced_chi2, exp.mass_kg),
            not_converged(failed, verification.compensated.len()),
            weak_family_choice(&aics),
            nothing_identifiable(&identifiable),
            budget_reached(
                match report.stop_reason {
                    StopReason::MaxEvaluations => Some("evaluation"),
                    StopReason::TimeBudget => Some("time"),
                    StopReason::Converged => None,
                },
                report.evaluations,
            ),
        ]
        .into_iter()
        .flatten(),
    );
    w
}

fn poor_fit(reduced_chi2: f64, mass_kg: f64) -> Option<WarningDto> {
    (reduced_chi2.is_finite() && reduced_chi2 > POOR_FIT_REDUCED_CHI2).then(|| {
        WarningDto::new(
            WarningCode::PoorFit,
            format!(
                "reduced chi-square {reduced_chi2:.1} (about 1 when the model explains the \
                 trace): the model does not explain the trace; check the mass ({mass_kg} kg), \
                 the gains and the units of the trace and metadata"
            ),
        )
    })
}

fn not_converged(failed: usize, runs: usize) -> Option<WarningDto> {
    (failed > 0).then(|| {
        WarningDto::new(
            WarningCode::VerificationNotConverged,
            format!(
                "the compensator did not converge in {failed} of {runs} simulated runs: do not \
                 load it into the rig as it is"
            ),
        )
    })
}

/// `aics`: the candidates' families and criteria, best first.
fn weak_family_choice(aics: &[(&str, f64)]) -> Option<WarningDto> {
    let [(best, a), (next, b), ..] = aics else {
        return None;
    };
    let margin = b - a;
    (margin.is_finite() && margin.abs() < WEAK_AIC_MARGIN).then(|| {
        let text = if margin >= 0.0 {
            format!(
                "{best} was chosen over {next} by an AIC margin of {margin:.2} (below \
                 {WEAK_AIC_MARGIN} is weak): the trace hardly tells the two apart"
            )
        } else {
            format!(
                "{best} was chosen over {next}, whose AIC is lower by only {:.2} (below \
                 {WEAK_AIC_MARGIN} is weak): the trace hardly tells the two apart, and the \
                 family with fewer parameters is kept",
                -margin
            )
        };
        WarningDto::new(WarningCode::WeakFamilyChoice, text)
    })
}

fn nothing_identifiable(identifiable: &[bool]) -> Option<WarningDto> {
    (!identifiable.is_empty() && identifiable.iter().all(|i| !i)).then(|| {
        WarningDto::new(
            WarningCode::NothingIdentifiable,
            "every parameter is flagged not identifiable: the trace does not pin the model \
             down (too few slips, or slips that all look alike)",
        )
    })
}

fn budget_reached(budget: Option<&str>, evaluations: u64) -> Option<WarningDto> {
    budget.map(|budget| {
        WarningDto::new(
            WarningCode::EvaluationBudgetReached,
            format!(
                "the search stopped on its {budget} budget after {evaluations} evaluations: \
                 this is the best model so far, not a converged one"
            ),
        )
    })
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
    fn a_fit_not_to_be_trusted_is_named() {
        assert!(poor_fit(1.01, 1.375).is_none());
        let w = poor_fit(33.9, 2.75).unwrap();
        assert_eq!(w.code, WarningCode::PoorFit);
        assert!(
            w.message.contains("33.9") && w.message.contains("2.75 kg"),
            "{w}"
        );
        assert!(poor_fit(f64::NAN, 1.0).is_none());
        assert!(not_converged(0, 45).is_none());
        assert!(not_converged(3, 45).unwrap().message.contains("3 of 45"));
        assert!(weak_family_choice(&[("stiction", 458.3), ("general", 461.0)]).is_none());
        assert!(
            weak_family_choice(&[("exponential", 83.5), ("coulomb", 85.8), ("general", 90.0)])
                .is_none()
        );
        let w = weak_family_choice(&[("exponential", 83.5), ("coulomb", 84.9)]).unwrap();
        assert!(
            w.message
                .contains("exponential was chosen over coulomb by an AIC margin of 1.40"),
            "{w}"
        );
        let w = weak_family_choice(&[("coulomb", 258.3), ("stiction", 258.0)]).unwrap();
        assert!(w.message.contains("lower by only 0.30"), "{}", w.message);
        assert!(weak_family_choice(&[("coulomb", 261.0), ("stiction", 258.0)]).is_none());
        assert!(weak_family_choice(&[("stiction", 1.0)]).is_none());
        assert!(weak_family_choice(&[("stiction", 1.0), ("general", f64::NAN)]).is_none());
        assert!(nothing_identifiable(&[]).is_none());
        assert!(nothing_identifiable(&[false, true]).is_none());
        assert!(nothing_identifiable(&[false, false]).is_some());
        assert!(budget_reached(None, 10).is_none());
        assert!(budget_reached(Some("evaluation"), 10)
            .unwrap()
            .message
            .contains("after 10 evaluations"));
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
