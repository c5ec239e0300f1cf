//! The fit result document: the model, its uncertainty, the compensation,
//! its verification and every family fitted. What `GET /v1/fits/{id}`
//! carries as `result`, what a model stores, and what `stickslip fit --json`
//! prints.

use identify::compensation::{Compensation, PdBand, PidRun, PidSummary, RunResult, Verification};
use identify::fit::{Candidate, FitReport, Goodness, StaticLevels, StopReason};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::analysis::TraceAnalysisDto;
use super::model::{FamilyDto, FrictionModelDto};
use super::static_friction::StaticFrictionDto;
use super::uncertainty::{ParametersDto, UncertaintyDto};
use super::warning::WarningDto;

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum StopReasonDto {
    /// Every run's simplex collapsed below the cost tolerance.
    Converged,
    /// The evaluation budget ran out first (the best point so far is kept).
    MaxEvaluations,
    /// The time budget ran out first (the best point so far is kept).
    TimeBudget,
}

impl From<StopReason> for StopReasonDto {
    fn from(s: StopReason) -> Self {
        match s {
            StopReason::Converged => StopReasonDto::Converged,
            StopReason::MaxEvaluations => StopReasonDto::MaxEvaluations,
            StopReason::TimeBudget => StopReasonDto::TimeBudget,
        }
    }
}

/// The family a fit is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FamilyChoiceDto {
    /// Fit every family, pick by an information criterion.
    #[default]
    Auto,
    Coulomb,
    Stiction,
    Exponential,
    /// eq. 4.9 with every parameter free.
    General,
}

impl FamilyChoiceDto {
    pub fn as_str(self) -> &'static str {
        match self {
            FamilyChoiceDto::Auto => "auto",
            FamilyChoiceDto::Coulomb => "coulomb",
            FamilyChoiceDto::Stiction => "stiction",
            FamilyChoiceDto::Exponential => "exponential",
            FamilyChoiceDto::General => "general",
        }
    }
}

/// Where the static levels came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub enum StaticLevelsDto {
    #[serde(rename = "fixed from sticking limits")]
    Fixed,
    #[serde(rename = "fitted from the trace")]
    Fitted,
}

/// A number, or null where the core has none (not finite).
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// How well the best model reproduces the trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GoodnessDto {
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: f64,
    /// RMS misfit of the rest positions the slips end at (m).
    pub rms_stick_position_m: f64,
    /// RMS misfit of the slips' paths (m).
    pub rms_path_m: f64,
    /// RMS misfit of the mean breakaway readings (N).
    pub rms_breakaway_n: f64,
    /// The rise of chi-square that bounds a 95 % interval (Student's 97.5 %
    /// point over the fit's slips and readings, squared, 3.84 for many,
    /// times the misfit's scale): a model within it of the fit is one the
    /// trace cannot reject.
    pub interval_delta_chi2: f64,
}

impl From<&Goodness> for GoodnessDto {
    fn from(g: &Goodness) -> Self {
        GoodnessDto {
            chi2: g.chi2,
            dof: g.dof,
            reduced_chi2: g.reduced_chi2,
            rms_stick_position_m: g.rms_stick_position_m,
            rms_path_m: g.rms_path_m,
            rms_breakaway_n: g.rms_breakaway_n,
            interval_delta_chi2: g.interval_delta_chi2,
        }
    }
}

/// The fit of one family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(remote = "Self")]
pub struct CandidateDto {
    pub family: FamilyDto,
    pub model: FrictionModelDto,
    /// Null when the search made no finite evaluation (a tiny budget).
    pub cost: Option<f64>,
    /// Akaike information criterion (lowest is chosen); null with `cost`.
    pub aic: Option<f64>,
    pub evaluations: u64,
    pub stop_reason: StopReasonDto,
    pub reduced_chi2: f64,
    /// Per parameter, nested like the model (`parameters.slip_plus.f0_n`).
    #[serde(default)]
    pub parameters: ParametersDto,
    /// Deprecated: `parameters` keyed by dotted path (`"slip_plus.f0_n"`);
    /// removed in the next release.
    pub uncertainty: UncertaintyDto,
}

impl From<&Candidate> for CandidateDto {
    fn from(c: &Candidate) -> Self {
        CandidateDto {
            family: c.family.into(),
            model: (&c.model).into(),
            cost: finite(c.cost),
            aic: finite(c.aic),
            evaluations: c.evaluations,
            stop_reason: c.stop_reason.into(),
            reduced_chi2: c.goodness.reduced_chi2,
            parameters: ParametersDto::from(&c.parameters[..]),
            uncertainty: UncertaintyDto::from(&c.parameters[..]),
        }
    }
}

/// Compensator levels for the rig's PD gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CompensationDto {
    /// `F~s+` (N), applied for x < 0 inside the band.
    pub fs_plus_n: f64,
    /// `F~s-` (N), applied for x > 0 inside the band.
    pub fs_minus_n: f64,
    /// Compensator band width `eps`, the smaller of eps+, eps- (m).
    pub eps_m: f64,
    /// `x~_L = -F~s+/Kp` (m).
    pub x_low_m: f64,
    /// `x~_H = -F~s-/Kp` (m).
    pub x_high_m: f64,
    /// The rig's proportional gain the levels are designed for (N/m).
    pub kp: f64,
    /// The smaller margin of a level above its bound (N).
    pub margin_n: f64,
    /// Which bounds and levels were used, and both eps.
    pub basis: String,
}

impl From<&Compensation> for CompensationDto {
    fn from(c: &Compensation) -> Self {
        CompensationDto {
            fs_plus_n: c.fs_plus_n,
            fs_minus_n: c.fs_minus_n,
            eps_m: c.eps_m,
            x_low_m: c.x_low_m,
            x_high_m: c.x_high_m,
            kp: c.kp,
            margin_n: c.margin_n,
            basis: c.basis.clone(),
        }
    }
}

/// One simulated run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunDto {
    /// Which model: `identified`, or a parameter at an edge of its interval.
    pub model: String,
    pub x0_m: f64,
    pub converged: bool,
    /// Null when not converged.
    pub settling_time_s: Option<f64>,
    pub final_error_m: f64,
    pub max_abs_force_n: f64,
    pub sticks: usize,
}

impl From<&RunResult> for RunDto {
    fn from(r: &RunResult) -> Self {
        RunDto {
            model: r.model_label.clone(),
            x0_m: r.x0_m,
            converged: r.converged,
            settling_time_s: r.settling_time_s,
            final_error_m: r.final_error_m,
            max_abs_force_n: r.max_abs_force_n,
            sticks: r.sticks,
        }
    }
}

/// PD alone: the steady-state error band and the simulated rest positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PdAloneDto {
    pub x_low_m: f64,
    pub x_high_m: f64,
    pub worst_final_error_m: f64,
    pub runs: Vec<RunDto>,
}

impl From<&PdBand> for PdAloneDto {
    fn from(p: &PdBand) -> Self {
        PdAloneDto {
            x_low_m: p.x_low_m,
            x_high_m: p.x_high_m,
            worst_final_error_m: p.worst_final_error_m,
            runs: p.runs.iter().map(Into::into).collect(),
        }
    }
}

/// PID on one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PidRunDto {
    pub model: String,
    pub limit_cycle: bool,
    pub peak_to_peak_m: Option<f64>,
    pub period_s: Option<f64>,
    pub description: String,
}

impl From<&PidRun> for PidRunDto {
    fn from(r: &PidRun) -> Self {
        PidRunDto {
            model: r.model_label.clone(),
            limit_cycle: r.limit_cycle,
            peak_to_peak_m: r.peak_to_peak_m,
            period_s: r.period_s,
            description: r.description.clone(),
        }
    }
}

/// PID with the experiment's `ki`, on every model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PidDto {
    /// Largest peak-to-peak over the models that keep cycling.
    pub worst_peak_to_peak_m: Option<f64>,
    pub runs: Vec<PidRunDto>,
}

impl From<&PidSummary> for PidDto {
    fn from(p: &PidSummary) -> Self {
        PidDto {
            worst_peak_to_peak_m: p.worst_peak_to_peak_m,
            runs: p.runs.iter().map(Into::into).collect(),
        }
    }
}

/// The rig's own sampled PD + compensation simulated on the model and on
/// models at the edges of its uncertainty; PD alone; the PID cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VerificationDto {
    /// Every compensated run converged.
    pub converged: bool,
    pub worst_final_error_m: f64,
    /// Null if any run did not converge.
    pub worst_settling_time_s: Option<f64>,
    /// The compensated runs.
    pub runs: Vec<RunDto>,
    pub pd_alone: PdAloneDto,
    /// Null when the experiment has no integral action.
    pub pid: Option<PidDto>,
}

impl From<&Verification> for VerificationDto {
    fn from(v: &Verification) -> Self {
        VerificationDto {
            converged: v.all_converged,
            worst_final_error_m: v.worst_final_error_m,
            worst_settling_time_s: v.worst_settling_time_s,
            runs: v.compensated.iter().map(Into::into).collect(),
            pd_alone: (&v.pd_alone).into(),
            pid: v.pid.as_ref().map(Into::into),
        }
    }
}

/// Everything a fit found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(remote = "Self")]
pub struct FitResultDto {
    /// The chosen family's model.
    pub model: FrictionModelDto,
    /// Why this fit may not be trusted as it is; empty when nothing looks
    /// wrong. Read these first (`stickslip fit --strict` fails on any).
    #[serde(default)]
    pub warnings: Vec<WarningDto>,
    pub compensation: CompensationDto,
    pub verification: VerificationDto,
    /// The chosen family's cost (chi-square); null when the search made no
    /// finite evaluation (a tiny budget).
    pub cost: Option<f64>,
    /// Cost evaluations (simulations) over every family.
    pub evaluations: u64,
    pub iterations: u64,
    pub stop_reason: StopReasonDto,
    /// The seed of the multi-start search.
    pub seed: u64,
    /// Per parameter, nested like the model (`parameters.slip_plus.f0_n`):
    /// value, approximate 95 % interval, identifiable.
    #[serde(default)]
    pub parameters: ParametersDto,
    /// Deprecated: `parameters` keyed by dotted path (`"slip_plus.f0_n"`);
    /// removed in the next release.
    pub uncertainty: UncertaintyDto,
    pub goodness: GoodnessDto,
    pub static_levels: StaticLevelsDto,
    /// The estimate the static levels were fixed from; null when fitted.
    pub static_friction: Option<StaticFrictionDto>,
    /// Every family fitted, best (lowest AIC) first.
    pub candidates: Vec<CandidateDto>,
    /// The measured trace's analysis the fit worked from.
    pub analysis: TraceAnalysisDto,
    pub notes: Vec<String>,
}

impl FitResultDto {
    pub fn new(
        report: &FitReport,
        compensation: &Compensation,
        verification: &Verification,
        static_friction: Option<StaticFrictionDto>,
        seed: u64,
        warnings: Vec<WarningDto>,
    ) -> Self {
        let r = report;
        FitResultDto {
            model: (&r.model).into(),
            warnings,
            compensation: compensation.into(),
            verification: verification.into(),
            cost: finite(r.cost),
            evaluations: r.evaluations,
            iterations: r.iterations,
            stop_reason: r.stop_reason.into(),
            seed,
            parameters: ParametersDto::from(&r.parameters[..]),
            uncertainty: UncertaintyDto::from(&r.parameters[..]),
            goodness: (&r.goodness).into(),
            static_levels: match r.static_levels {
                StaticLevels::Fixed { .. } => StaticLevelsDto::Fixed,
                StaticLevels::Fitted => StaticLevelsDto::Fitted,
            },
            static_friction,
            candidates: r.candidates.iter().map(Into::into).collect(),
            analysis: (&r.analysis).into(),
            notes: r.notes.clone(),
        }
    }
}

// Documents stored before `parameters` existed read with it made from
// `uncertainty` (the derives are inherent functions under `remote = "Self"`).
impl Serialize for CandidateDto {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        CandidateDto::serialize(self, s)
    }
}

impl<'de> Deserialize<'de> for CandidateDto {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut c = CandidateDto::deserialize(d)?;
        c.parameters = ParametersDto::from(&c.uncertainty);
        Ok(c)
    }
}

impl Serialize for FitResultDto {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        FitResultDto::serialize(self, s)
    }
}

impl<'de> Deserialize<'de> for FitResultDto {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut r = FitResultDto::deserialize(d)?;
        r.parameters = ParametersDto::from(&r.uncertainty);
        Ok(r)
    }
}

impl FitResultDto {
    /// The models at the ends of the parameter intervals, from the stored
    /// document: what `FitReport::edge_models` gives at fit time (each
    /// identifiable parameter moved to either end of its interval, the others
    /// at their best values). The fit's parameters are fractions of the
    /// static level (`f0 = f0_frac·Fs`, `df = drop_frac·f0`), so moving a
    /// static level carries its curve's `f0` and `df` along, and moving `f0`
    /// carries `df`. Models that the validated constructors refuse are left
    /// out.
    pub fn edge_models(&self) -> Vec<(String, identify::friction::FrictionModel)> {
        let mut out = Vec::new();
        for (name, u) in &self.uncertainty.0 {
            if !u.identifiable {
                continue;
            }
            for (label, v) in [("lower", u.lower), ("upper", u.upper)] {
                let mut m = self.model.clone();
                let scale = |c: &mut super::model::SlipCurveDto, r: f64| {
                    c.f0_n *= r;
                    c.df_n *= r;
                };
                let ratio = |old: f64| if old != 0.0 { v / old } else { 1.0 };
                match name.as_str() {
                    "fs_plus_n" => {
                        scale(&mut m.slip_plus, ratio(m.fs_plus_n));
                        m.fs_plus_n = v;
                    }
                    "fs_minus_n" => {
                        scale(&mut m.slip_minus, ratio(m.fs_minus_n));
                        m.fs_minus_n = v;
                    }
                    "slip_plus.f0_n" => {
                        let r = ratio(m.slip_plus.f0_n);
                        scale(&mut m.slip_plus, r);
                    }
                    "slip_minus.f0_n" => {
                        let r = ratio(m.slip_minus.f0_n);
                        scale(&mut m.slip_minus, r);
                    }
                    "slip_plus.df_n" => m.slip_plus.df_n = v,
                    "slip_minus.df_n" => m.slip_minus.df_n = v,
                    "slip_plus.v0_mps" => m.slip_plus.v0_mps = v,
                    "slip_minus.v0_mps" => m.slip_minus.v0_mps = v,
                    "slip_plus.b_nspm" => m.slip_plus.b_nspm = v,
                    "slip_minus.b_nspm" => m.slip_minus.b_nspm = v,
                    _ => continue,
                }
                if let Ok(model) = identify::friction::FrictionModel::try_from(&m) {
                    out.push((format!("{name} at {label} ({v:.4})"), model));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod edge_tests {
    use crate::pipeline::{identify_rig, parse_trace};
    use identify::fit::{FamilyChoice, FitControl};

    /// The stored document gives the fit's own edge models back.
    #[test]
    fn edge_models_from_the_document_are_the_fits() {
        let trace = parse_trace(
            include_str!("../../../examples/trace-rig-8hz.csv"),
            usize::MAX,
        )
        .unwrap();
        let exp =
            super::super::parse_experiment_json(include_str!("../../../examples/meta-rig.json"))
                .unwrap();
        let cancel = std::sync::atomic::AtomicBool::new(false);
        let control = FitControl::cancelled_by(&cancel);
        let search = crate::pipeline::Search {
            family: FamilyChoice::Auto,
            seed: 0,
            max_evaluations: 400,
            time_budget_s: None,
        };
        let id = identify_rig(&trace, &exp, None, &search, &control).unwrap();
        let mut fit = id.report.edge_models();
        let mut doc = id.document(0).edge_models();
        fit.sort_by(|a, b| a.0.cmp(&b.0));
        doc.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(fit.len(), doc.len());
        for ((na, a), (nb, b)) in fit.iter().zip(&doc) {
            assert_eq!(na, nb);
            for p in [
                "fs_plus_n",
                "fs_minus_n",
                "slip_plus.f0_n",
                "slip_minus.f0_n",
                "slip_plus.df_n",
                "slip_minus.b_nspm",
            ] {
                let (x, y) = (a.parameter(p).unwrap(), b.parameter(p).unwrap());
                assert!(
                    (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                    "{na}: {p} {x} vs {y}"
                );
            }
        }
    }
}
