//! The identification pipeline shared by the fit jobs and the offline CLI:
//! stored or local inputs (CSV and JSON text) → identify's analysis, fit,
//! compensation design and verification → the JSON documents of the API.
//!
//! This is the one place where core results become wire documents; the field
//! names are a contract (SPEC §6, and the `fit` output of the CLI).

use std::sync::atomic::{AtomicBool, Ordering};

use identify::compensation::{
    self, Compensation, DesignOptions, Verification, VerificationOptions,
};
use identify::controller::Experiment;
use identify::fit::{
    self, FamilyChoice, FitControl, FitOptions, FitProgress, FitReport, StaticLevels,
};
use identify::static_friction::{self, EstimateOptions, StaticFrictionEstimate};
use identify::trace::{analyze, AnalysisOptions, Trace, TraceAnalysis};
use serde_json::{json, Value};

use crate::wire::{self, WireError};

pub struct FitInputs {
    pub trace_csv: String,
    pub experiment_json: String,
    pub sticking_limits_csv: Option<String>,
    /// auto|coulomb|stiction|exponential|general
    pub family: String,
    pub seed: u64,
    pub max_evaluations: u64,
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

/// The trace analysis for the upload response.
pub fn analyze_trace(
    trace_csv: &str,
    experiment_json: &str,
    max_rows: usize,
) -> Result<Value, WireError> {
    let trace = parse_trace(trace_csv, max_rows)?;
    let exp = wire::parse_experiment_json(experiment_json)?;
    let a = analyze(
        &trace,
        &AnalysisOptions::for_quantum(exp.quantization.position_m),
    );
    Ok(analysis_to_json(&a))
}

/// Everything the service returns for a fit.
pub struct Identification {
    pub report: FitReport,
    pub compensation: Compensation,
    pub verification: Verification,
    pub sticking: Option<StaticFrictionEstimate>,
}

/// Fits, designs the compensator and verifies it (synchronous; call it off
/// the async runtime). `cancel` reaches the running search.
pub fn identify_rig(
    trace: &Trace,
    exp: &Experiment,
    sticking: Option<StaticFrictionEstimate>,
    family: FamilyChoice,
    seed: u64,
    max_evaluations: u64,
    control: &FitControl,
) -> Result<Identification, identify::Error> {
    let static_levels = match &sticking {
        Some(s) => StaticLevels::Fixed {
            fs_plus_n: s.fs_plus.level_n,
            fs_minus_n: s.fs_minus.level_n,
        },
        None => StaticLevels::Fitted,
    };
    let options = FitOptions {
        family,
        static_levels,
        seed,
        max_evaluations,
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
    Ok(Identification {
        report,
        compensation,
        verification,
        sticking,
    })
}

/// Runs synchronously (call it inside tokio::task::spawn_blocking); polls `cancel`; calls `progress` from worker threads.
pub fn run_fit(
    inputs: &FitInputs,
    cancel: &AtomicBool,
    progress: &(dyn Fn(FitProgressUpdate) + Sync),
) -> Result<Value, FitFailure> {
    if cancel.load(Ordering::SeqCst) {
        return Err(FitFailure::Cancelled);
    }
    let invalid = |e: WireError| FitFailure::Invalid(e.to_string());
    let trace = parse_trace(&inputs.trace_csv, usize::MAX).map_err(invalid)?;
    let exp = wire::parse_experiment_json(&inputs.experiment_json).map_err(invalid)?;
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
    let cb = |p: &FitProgress| {
        progress(FitProgressUpdate {
            iterations: p.iterations,
            evaluations: p.evaluations,
            best_cost: p.best_cost,
            phase: format!("fitting {}", p.family.name()),
        })
    };
    let control = FitControl {
        cancel,
        progress: &cb,
    };
    match identify_rig(
        &trace,
        &exp,
        sticking,
        family,
        inputs.seed,
        inputs.max_evaluations,
        &control,
    ) {
        Ok(id) => Ok(identification_to_json(&id, inputs.seed)),
        Err(identify::Error::Cancelled) => Err(FitFailure::Cancelled),
        Err(
            e @ (identify::Error::InvalidParameter { .. }
            | identify::Error::InvalidRow { .. }
            | identify::Error::InsufficientData(_)),
        ) => Err(FitFailure::Invalid(e.to_string())),
        Err(e) => Err(FitFailure::Failed(e.to_string())),
    }
}

/// JSON of a trace analysis.
pub fn analysis_to_json(a: &TraceAnalysis) -> Value {
    let side = |s: &identify::trace::SideStats| {
        json!({
            "sticks": s.count,
            "mean_x_m": s.mean_x_m, "std_x_m": s.std_x_m,
            "dwells": s.dwell_count, "mean_dwell_s": s.mean_dwell_s, "std_dwell_s": s.std_dwell_s,
            "breakaways": s.breakaway_count, "mean_breakaway_n": s.mean_breakaway_n, "std_breakaway_n": s.std_breakaway_n,
        })
    };
    let side_name = |s: identify::trace::Side| match s {
        identify::trace::Side::Plus => "plus",
        identify::trace::Side::Minus => "minus",
        identify::trace::Side::Zero => "zero",
    };
    json!({
        "rows": a.rows,
        "duration_s": a.duration_s,
        "log_interval_s": a.log_interval_s,
        "noise_m": a.noise_m,
        "rest_tolerance_m": a.rest_tolerance_m,
        "motion": a.motion.name(),
        "possible_families": a.possible_families.iter().map(|f| f.name()).collect::<Vec<_>>(),
        "period_s": a.period_s,
        "amplitude_pp_m": a.amplitude_pp_m,
        "fs_plus_breakaway_n": a.fs_plus_breakaway_n(),
        "fs_minus_breakaway_n": a.fs_minus_breakaway_n(),
        "stick_plus": side(&a.plus),
        "stick_minus": side(&a.minus),
        "sticks": a.sticks.iter().map(|s| json!({
            "start_s": s.start_s, "end_s": s.end_s, "dwell_s": s.dwell_s, "x_m": s.x_m,
            "side": side_name(s.side), "breakaway_force_n": s.breakaway_force_n,
        })).collect::<Vec<_>>(),
        // A slip starts and ends at rest: its mean applied force is its mean
        // slipping force (F_o + b·jump/T for a linear curve).
        "slips": a.slips.iter().map(|s| json!({
            "from_side": side_name(s.from_side), "start_s": s.start_s, "duration_s": s.duration_s,
            "jump_m": s.jump_m, "mean_force_n": s.mean_force_n,
        })).collect::<Vec<_>>(),
        "notes": a.notes,
    })
}

fn params_json(ps: &[fit::ParamEstimate]) -> Value {
    Value::Object(
        ps.iter()
            .map(|p| {
                (
                    p.name.clone(),
                    json!({"value": p.value, "lower": p.lower, "upper": p.upper, "identifiable": p.identifiable, "note": p.note}),
                )
            })
            .collect(),
    )
}

pub fn compensation_to_json(c: &Compensation) -> Value {
    json!({
        "fs_plus_n": c.fs_plus_n, "fs_minus_n": c.fs_minus_n, "eps_m": c.eps_m,
        "x_low_m": c.x_low_m, "x_high_m": c.x_high_m, "kp": c.kp, "margin_n": c.margin_n, "basis": c.basis,
    })
}

pub fn verification_to_json(v: &Verification) -> Value {
    let run = |r: &compensation::RunResult| {
        json!({"model": r.model_label, "x0_m": r.x0_m, "converged": r.converged, "settling_time_s": r.settling_time_s,
               "final_error_m": r.final_error_m, "max_abs_force_n": r.max_abs_force_n, "sticks": r.sticks})
    };
    json!({
        "converged": v.all_converged,
        "worst_final_error_m": v.worst_final_error_m,
        "worst_settling_time_s": v.worst_settling_time_s,
        "runs": v.compensated.iter().map(run).collect::<Vec<_>>(),
        "pd_alone": {
            "x_low_m": v.pd_alone.x_low_m, "x_high_m": v.pd_alone.x_high_m,
            "worst_final_error_m": v.pd_alone.worst_final_error_m,
            "runs": v.pd_alone.runs.iter().map(run).collect::<Vec<_>>(),
        },
        "pid": v.pid.as_ref().map(|p| json!({
            "worst_peak_to_peak_m": p.worst_peak_to_peak_m,
            "runs": p.runs.iter().map(|r| json!({"model": r.model_label, "limit_cycle": r.limit_cycle,
                "peak_to_peak_m": r.peak_to_peak_m, "period_s": r.period_s, "description": r.description})).collect::<Vec<_>>(),
        })),
    })
}

/// The `fit` document: model, compensation, verification, cost, evaluations,
/// stop reason, uncertainty, candidates.
pub fn identification_to_json(id: &Identification, seed: u64) -> Value {
    let r = &id.report;
    json!({
        "model": wire::model_to_json(&r.model),
        "compensation": compensation_to_json(&id.compensation),
        "verification": verification_to_json(&id.verification),
        "cost": r.cost,
        "evaluations": r.evaluations,
        "iterations": r.iterations,
        "stop_reason": r.stop_reason.name(),
        "seed": seed,
        "uncertainty": params_json(&r.parameters),
        "goodness": {
            "chi2": r.goodness.chi2, "dof": r.goodness.dof, "reduced_chi2": r.goodness.reduced_chi2,
            "rms_stick_position_m": r.goodness.rms_stick_position_m, "rms_path_m": r.goodness.rms_path_m,
            "rms_breakaway_n": r.goodness.rms_breakaway_n,
        },
        "static_levels": match r.static_levels {
            StaticLevels::Fixed { .. } => "fixed from sticking limits",
            StaticLevels::Fitted => "fitted from the trace",
        },
        "static_friction": id.sticking.as_ref().map(wire::static_friction_to_json),
        "candidates": r.candidates.iter().map(|c| json!({
            "family": c.family.name(), "model": wire::model_to_json(&c.model), "cost": c.cost, "aic": c.aic,
            "evaluations": c.evaluations, "stop_reason": c.stop_reason.name(),
            "reduced_chi2": c.goodness.reduced_chi2, "uncertainty": params_json(&c.parameters),
        })).collect::<Vec<_>>(),
        "analysis": analysis_to_json(&r.analysis),
        "notes": r.notes,
    })
}
