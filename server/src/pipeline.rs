//! The identification pipeline shared by the fit jobs and the offline CLI:
//! validated inputs → identify's analysis, fit, compensation design and
//! verification → typed results ([`Identification`]), which become the wire
//! documents of [`crate::wire`] (`FitResultDto`, `TraceAnalysisDto`).

use std::sync::atomic::{AtomicBool, Ordering};

use identify::compensation::{
    self, Compensation, DesignOptions, Verification, VerificationOptions,
};
use identify::controller::{Experiment, Implementation};
use identify::fit::{
    self, FamilyChoice, FitControl, FitOptions, FitProgress, FitReport, StaticLevels,
};
use identify::static_friction::{self, EstimateOptions, StaticFrictionEstimate};
use identify::trace::{analyze, AnalysisOptions, Trace, TraceAnalysis};

use crate::wire::{self, WireError};

/// A fit's stored inputs: the trace as uploaded, the experiment as
/// validated at upload, the sticking-limits table if any.
pub struct FitInputs {
    pub trace_csv: String,
    pub experiment: Experiment,
    pub sticking_limits_csv: Option<String>,
    /// auto|coulomb|stiction|exponential|general
    pub family: String,
    pub seed: u64,
    pub max_evaluations: u64,
    /// The search's own time budget (s): it ends with the best model so
    /// far when this is spent.
    pub time_budget_s: Option<f64>,
}

/// What a fit searches for and with what budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Search {
    pub family: FamilyChoice,
    pub seed: u64,
    /// A hard cap on simulator runs.
    pub max_evaluations: u64,
    /// The search's wall-clock budget (s); `None`: none.
    pub time_budget_s: Option<f64>,
}

pub struct FitProgressUpdate {
    pub iterations: u64,
    pub evaluations: u64,
    pub best_cost: f64,
    pub phase: String,
}

#[derive(Debug)]
pub enum FitFailure {
    Cancelled,
    /// Bad stored input: user error.
    Invalid(String),
    Failed(String),
}

impl std::fmt::Display for FitFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FitFailure::Cancelled => write!(f, "cancelled"),
            FitFailure::Invalid(m) => write!(f, "invalid input: {m}"),
            FitFailure::Failed(m) => write!(f, "fit failed: {m}"),
        }
    }
}

/// Parses a trace CSV into the validated core type.
pub fn parse_trace(trace_csv: &str, max_rows: usize) -> Result<Trace, WireError> {
    let cols = wire::parse_trace_csv_limited(trace_csv, max_rows)?;
    Ok(Trace::new(cols.t_s, cols.x_m, cols.u_n)?)
}

/// The most controller periods a trace may span (docs/formats.md): 2·10⁷ is
/// ~28 h at 200 Hz. One evaluation of a fit simulates the whole trace's
/// slips, period by period, so its cost is the trace's duration times the
/// controller's rate; beyond this a fit could not finish one evaluation
/// within any sensible budget.
pub const MAX_SIMULATED_PERIODS: f64 = 2e7;

/// How many float steps a controller period must span at the trace's
/// largest time: below this, `t + period` rounds and a simulation clocked by
/// the time column cannot advance reliably.
const MIN_ULPS_PER_PERIOD: f64 = 1e4;

/// The field that sets the controller's rate, as the metadata names it.
fn rate_field(exp: &Experiment) -> (&'static str, String) {
    match exp.controller.implementation {
        Implementation::Sampled { rate_hz, .. } => ("controller.rate_hz", format!("{rate_hz} Hz")),
        Implementation::Continuous { step_s } => (
            "controller.step_s",
            format!("an integration step of {step_s} s"),
        ),
    }
}

/// Refuses a trace whose simulation would be absurd under `exp`: one that
/// spans more than [`MAX_SIMULATED_PERIODS`] controller periods, or whose
/// times are so large that a controller period is not resolved in them.
/// Shared by the upload, the fit job and the CLI, so none of them starts a
/// fit that cannot end.
pub fn check_simulated_work(trace: &Trace, exp: &Experiment) -> Result<(), WireError> {
    let t = trace.t_s();
    let (first, last) = (t[0], t[t.len() - 1]);
    let period = exp.controller.implementation.period_s();
    let (field, rate) = rate_field(exp);
    // A CSV error, so that it reads "column t" as the table's other errors do.
    let invalid = |message: String| WireError::csv(None, Some("t"), message);
    let largest = first.abs().max(last.abs());
    let max_abs_t = period / (MIN_ULPS_PER_PERIOD * f64::EPSILON);
    if largest > max_abs_t {
        return Err(invalid(format!(
            "expected times within ±{max_abs_t:.3e} s (so that one controller period, \
             {period} s at {rate} ({field}), is resolved in them), got t = {largest:e} s"
        )));
    }
    let duration = last - first;
    let periods = duration / period;
    // Two times near ±f64::MAX give an infinite span.
    if !periods.is_finite() || periods > MAX_SIMULATED_PERIODS {
        // The usual cause is a time column in milliseconds: say so.
        let every = duration / (t.len().max(2) - 1) as f64;
        let hint = if every > 1.0 {
            format!("; its rows are logged every {every} s: is the time column in milliseconds?")
        } else {
            String::new()
        };
        return Err(invalid(format!(
            "expected a trace spanning at most {MAX_SIMULATED_PERIODS:e} controller periods \
             ({:.0} s at {rate}, {field}), got {duration:e} s from t = {first} s to t = {last} s \
             ({periods:.3e} periods){hint}",
            MAX_SIMULATED_PERIODS * period
        )));
    }
    Ok(())
}

/// A trace as [`parse_trace`] reads it, refused if its simulation under
/// `exp` would be absurd ([`check_simulated_work`]).
pub fn parse_trace_for(
    trace_csv: &str,
    exp: &Experiment,
    max_rows: usize,
) -> Result<Trace, WireError> {
    let trace = parse_trace(trace_csv, max_rows)?;
    check_simulated_work(&trace, exp)?;
    Ok(trace)
}

/// The trace analysis of an upload, under the experiment it was taken with.
pub fn analyze_trace(
    trace_csv: &str,
    exp: &Experiment,
    max_rows: usize,
) -> Result<TraceAnalysis, WireError> {
    let trace = parse_trace_for(trace_csv, exp, max_rows)?;
    Ok(analyze(
        &trace,
        &AnalysisOptions::for_quantum(exp.quantization.position_m),
    ))
}

/// Everything the service returns for a fit.
pub struct Identification {
    pub report: FitReport,
    pub compensation: Compensation,
    pub verification: Verification,
    pub sticking: Option<StaticFrictionEstimate>,
    /// Why the result may not be trusted (empty when nothing looks wrong).
    pub warnings: Vec<wire::warning::WarningDto>,
}

impl Identification {
    /// The fit result document.
    pub fn document(&self, seed: u64) -> wire::fit::FitResultDto {
        wire::fit::FitResultDto::new(
            &self.report,
            &self.compensation,
            &self.verification,
            self.sticking.as_ref().map(Into::into),
            seed,
            self.warnings.clone(),
        )
    }
}

/// Fits, designs the compensator and verifies it (synchronous; call it off
/// the async runtime). `cancel` reaches the running search.
pub fn identify_rig(
    trace: &Trace,
    exp: &Experiment,
    sticking: Option<StaticFrictionEstimate>,
    search: &Search,
    control: &FitControl,
) -> Result<Identification, identify::Error> {
    let Search {
        family,
        seed,
        max_evaluations,
        time_budget_s,
    } = *search;
    let static_levels = match &sticking {
        Some(s) => StaticLevels::Fixed {
            fs_plus_n: s.fs_plus.level_n,
            fs_minus_n: s.fs_minus.level_n,
            uncertainty_n: [
                s.fs_plus.standard_uncertainty_n(),
                s.fs_minus.standard_uncertainty_n(),
            ],
        },
        None => StaticLevels::Fitted,
    };
    let options = FitOptions {
        family,
        static_levels,
        seed,
        max_evaluations,
        time_budget_s,
        ..FitOptions::default()
    };
    let report = fit::fit(trace, exp, &options, control)?;
    let m = &report.model;
    // The compensator must exceed the upper bounds of the static levels:
    // from the PD statistics when we have them, else the upper ends of the
    // fitted levels' intervals.
    let (bp, bm) = match &sticking {
        Some(s) => (
            s.fs_plus.bound_n.max(m.fs_plus_n()),
            s.fs_minus.bound_n.min(m.fs_minus_n()),
        ),
        None => {
            let upper = |name: &str, v: f64, pick: fn(f64, f64) -> f64| {
                report
                    .parameters
                    .iter()
                    .find(|p| p.name == name)
                    .map_or(v, |p| pick(p.lower, p.upper))
            };
            (
                upper("fs_plus_n", m.fs_plus_n(), f64::max).max(m.fs_plus_n()),
                upper("fs_minus_n", m.fs_minus_n(), f64::min).min(m.fs_minus_n()),
            )
        }
    };
    let compensation = compensation::design(
        bp,
        bm,
        m.fs_plus_n(),
        m.fs_minus_n(),
        exp.controller.gains.kp,
        exp.quantization.force_n,
        &DesignOptions::default(),
    )?;
    let mut models = vec![("identified".to_string(), report.model)];
    models.extend(report.edge_models());
    if control.cancel.load(Ordering::Relaxed) {
        return Err(identify::Error::Cancelled);
    }
    let verification =
        compensation::verify(&models, exp, &compensation, &VerificationOptions::default())?;
    let warnings = crate::warnings::fit_warnings(trace, exp, &report, &verification);
    Ok(Identification {
        report,
        compensation,
        verification,
        sticking,
        warnings,
    })
}

/// Runs synchronously (call it inside tokio::task::spawn_blocking); polls `cancel`; calls `progress` from worker threads.
pub fn run_fit(
    inputs: &FitInputs,
    cancel: &AtomicBool,
    progress: &(dyn Fn(FitProgressUpdate) + Sync),
) -> Result<Identification, FitFailure> {
    if cancel.load(Ordering::SeqCst) {
        return Err(FitFailure::Cancelled);
    }
    let invalid = |e: WireError| FitFailure::Invalid(e.to_string());
    let exp = &inputs.experiment;
    // A trace stored before the limit existed is refused here, not run.
    let trace = parse_trace_for(&inputs.trace_csv, exp, usize::MAX).map_err(invalid)?;
    let sticking = match &inputs.sticking_limits_csv {
        Some(csv) => {
            let rows = wire::parse_sticking_limits_csv(csv).map_err(invalid)?;
            Some(
                static_friction::estimate(&rows, &EstimateOptions::default())
                    .map_err(|e| FitFailure::Invalid(e.to_string()))?,
            )
        }
        None => None,
    };
    let family =
        FamilyChoice::parse(&inputs.family).map_err(|e| FitFailure::Invalid(e.to_string()))?;
    // The search reports each family's own best, and the families' reports
    // interleave; a best cost that rose when the phase changed would read as
    // the fit getting worse. Per phase, the best only falls.
    let best_by_phase = std::sync::Mutex::new(std::collections::BTreeMap::<String, f64>::new());
    let cb = |p: &FitProgress| {
        let phase = format!("fitting {}", p.family.name());
        let best_cost = {
            let mut best = best_by_phase.lock().unwrap_or_else(|e| e.into_inner());
            let b = best.entry(phase.clone()).or_insert(f64::INFINITY);
            if p.best_cost < *b {
                *b = p.best_cost;
            }
            *b
        };
        progress(FitProgressUpdate {
            iterations: p.iterations,
            evaluations: p.evaluations,
            best_cost,
            phase,
        })
    };
    let control = FitControl {
        cancel,
        progress: &cb,
    };
    match identify_rig(
        &trace,
        exp,
        sticking,
        &Search {
            family,
            seed: inputs.seed,
            max_evaluations: inputs.max_evaluations,
            time_budget_s: inputs.time_budget_s,
        },
        &control,
    ) {
        Ok(id) => Ok(id),
        Err(identify::Error::Cancelled) => Err(FitFailure::Cancelled),
        Err(
            e @ (identify::Error::InvalidParameter { .. }
            | identify::Error::InvalidRow { .. }
            | identify::Error::InsufficientData(_)
            | identify::Error::BudgetTooSmall { .. }),
        ) => Err(FitFailure::Invalid(e.to_string())),
        Err(e) => Err(FitFailure::Failed(e.to_string())),
    }
}
