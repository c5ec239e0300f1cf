//! The evaluation document: a given model's misfit to a trace, as the fit's
//! cost sees it, split into its labelled parts.

use identify::fit::{Evaluation, ResidualGroup, ResidualKind};
use serde::Serialize;
use utoipa::ToSchema;

/// What one part of the misfit covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ResidualKindDto {
    /// The start-up from the known initial state to the first stick.
    StartUp,
    /// A slip breaking away towards +x, compared sample by sample.
    SlipPlus,
    /// A slip breaking away towards -x.
    SlipMinus,
    /// The mean breakaway reading of Fs+ against the model's level.
    BreakawayPlus,
    /// The mean breakaway reading of Fs-.
    BreakawayMinus,
}

/// One labelled part of the misfit.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ResidualGroupDto {
    pub kind: ResidualKindDto,
    /// A readable label, e.g. `slip towards +x, t 12.34-13.01 s`.
    pub label: String,
    /// Trace time covered (s).
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Residuals in the group.
    pub count: usize,
    /// Their chi-square (sum of squared standardized residuals).
    pub chi2: f64,
    /// RMS misfit: m for slips and the start-up, N for breakaway readings.
    pub rms: f64,
    /// Simulated minus measured rest position at the slip's end (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rest_error_m: Option<f64>,
    /// Aligned simulated breakaway minus the breakaway read off the log (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub breakaway_shift_s: Option<f64>,
}

/// A model's misfit to a trace.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct EvaluationDto {
    pub chi2: f64,
    /// Number of residuals: the degrees of freedom of a given model.
    pub dof: usize,
    pub reduced_chi2: f64,
    /// One-sigma error of a logged position the path residuals divide by (m).
    pub sigma_x_m: f64,
    pub groups: Vec<ResidualGroupDto>,
}

fn group(g: &ResidualGroup) -> ResidualGroupDto {
    use identify::friction::Direction::{Negative, Positive};
    let (kind, what) = match g.kind {
        ResidualKind::StartUp => (ResidualKindDto::StartUp, "start-up from the initial state"),
        ResidualKind::Slip(Positive) => (ResidualKindDto::SlipPlus, "slip towards +x"),
        ResidualKind::Slip(Negative) => (ResidualKindDto::SlipMinus, "slip towards -x"),
        ResidualKind::Breakaway(Positive) => {
            (ResidualKindDto::BreakawayPlus, "breakaway readings of Fs+")
        }
        ResidualKind::Breakaway(Negative) => {
            (ResidualKindDto::BreakawayMinus, "breakaway readings of Fs-")
        }
    };
    ResidualGroupDto {
        kind,
        label: format!("{what}, t {:.2}-{:.2} s", g.t_start_s, g.t_end_s),
        t_start_s: g.t_start_s,
        t_end_s: g.t_end_s,
        count: g.count,
        chi2: g.chi2,
        rms: g.rms,
        rest_error_m: g.rest_error_m,
        breakaway_shift_s: g.breakaway_shift_s,
    }
}

impl From<&Evaluation> for EvaluationDto {
    fn from(e: &Evaluation) -> Self {
        EvaluationDto {
            chi2: e.chi2,
            dof: e.residuals,
            reduced_chi2: e.reduced_chi2,
            sigma_x_m: e.sigma_x_m,
            groups: e.groups.iter().map(group).collect(),
        }
    }
}
