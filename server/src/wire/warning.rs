//! A warning on a result: the result stands, but something says it should
//! not be trusted as it is (docs/formats.md lists the codes).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// What a warning is about; stable, for scripts (`--strict` fails on any).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum WarningCode {
    /// Reduced chi-square far above 1: the model does not explain the trace
    /// (a wrong mass, wrong units, another controller than the one given).
    PoorFit,
    /// The compensator did not converge on every model in simulation.
    VerificationNotConverged,
    /// Logged positions beyond what a positioning rig reaches: millimetres as metres?
    PositionsOutOfRange,
    /// A logging interval longer than the motion's period, or than a second:
    /// milliseconds as seconds?
    LogIntervalLong,
    /// Logged forces beyond the controller's saturation `force_limit_n`.
    ForcesBeyondSaturation,
    /// The chosen family's AIC is less than 2 below the next one's.
    WeakFamilyChoice,
    /// Every parameter is flagged not identifiable.
    NothingIdentifiable,
    /// The search stopped on its evaluation budget: the best model so far.
    EvaluationBudgetReached,
    /// The `time_budget_s` asked for is above the server's cap; the cap is used.
    TimeBudgetCapped,
    /// The `max_evaluations` asked for is above the server's cap; the cap is used.
    EvaluationBudgetCapped,
}

impl WarningCode {
    pub fn as_str(self) -> &'static str {
        match self {
            WarningCode::PoorFit => "poor_fit",
            WarningCode::VerificationNotConverged => "verification_not_converged",
            WarningCode::PositionsOutOfRange => "positions_out_of_range",
            WarningCode::LogIntervalLong => "log_interval_long",
            WarningCode::ForcesBeyondSaturation => "forces_beyond_saturation",
            WarningCode::WeakFamilyChoice => "weak_family_choice",
            WarningCode::NothingIdentifiable => "nothing_identifiable",
            WarningCode::EvaluationBudgetReached => "evaluation_budget_reached",
            WarningCode::TimeBudgetCapped => "time_budget_capped",
            WarningCode::EvaluationBudgetCapped => "evaluation_budget_capped",
        }
    }
}

/// One warning: a code and a sentence saying what was seen and what to check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WarningDto {
    pub code: WarningCode,
    pub message: String,
}

impl WarningDto {
    pub fn new(code: WarningCode, message: impl Into<String>) -> Self {
        WarningDto {
            code,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for WarningDto {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}", self.code.as_str(), self.message)
    }
}
