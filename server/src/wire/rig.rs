//! The rig documents: what `POST /v1/rigs` takes, what a rig stores as its
//! defaults (docs/formats.md's experiment metadata without `initial_state`), and what
//! the rig resources answer.

use identify::controller::Experiment;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::experiment::{ControllerDto, ExperimentDto, QuantizationDto};
use super::WireError;

/// A rig and the settings it usually runs with: docs/formats.md's experiment
/// metadata without `initial_state`. Trace uploads without an
/// `Experiment-Metadata` header use these.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"name": "cart-1", "mass_kg": 1.375,
    "controller": {"law": "pid", "implementation": "sampled", "kp": 20.0, "kd": 0.5, "ki": 40.0,
                   "rate_hz": 200.0, "position_filter_samples": 0, "derivative_filter_samples": 0, "force_limit_n": 7.6},
    "quantization": {"position_m": 0.000245, "force_n": 0.0037, "force_rounding": "floor"}}))]
pub struct RigCreate {
    /// A name for people (not unique), 1-200 characters, not all blank.
    #[schema(example = "cart-1", min_length = 1, max_length = 200, pattern = r"\S")]
    pub name: String,
    #[schema(example = 1.375)]
    pub mass_kg: f64,
    pub controller: ControllerDto,
    /// Omitted: no quantization.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantization: Option<QuantizationDto>,
}

/// A rig's stored defaults, validated and canonical (every setting its law
/// and implementation take, explicit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RigDefaults {
    pub mass_kg: f64,
    pub controller: ControllerDto,
    pub quantization: QuantizationDto,
}

impl RigDefaults {
    /// Validates the settings of a new rig through the core's constructors
    /// (errors name the field, e.g. `controller.kp`) and returns them canonical.
    pub fn validate(body: &RigCreate) -> Result<RigDefaults, WireError> {
        let doc = ExperimentDto {
            mass_kg: body.mass_kg,
            controller: body.controller.clone(),
            quantization: body.quantization.clone(),
            initial_state: None,
        };
        let exp = Experiment::try_from(&doc)?;
        Ok(RigDefaults::from(ExperimentDto::from(&exp)))
    }

    /// The experiment these defaults describe, with no initial state.
    pub fn experiment(&self) -> ExperimentDto {
        ExperimentDto {
            mass_kg: self.mass_kg,
            controller: self.controller.clone(),
            quantization: Some(self.quantization.clone()),
            initial_state: None,
        }
    }
}

impl From<ExperimentDto> for RigDefaults {
    fn from(e: ExperimentDto) -> Self {
        RigDefaults {
            mass_kg: e.mass_kg,
            controller: e.controller,
            quantization: e.quantization.unwrap_or_default(),
        }
    }
}

/// A rig as the API shows it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigView {
    pub id: String,
    pub name: String,
    pub mass_kg: f64,
    pub controller: ControllerDto,
    pub quantization: QuantizationDto,
    /// RFC 3339.
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigList {
    pub rigs: Vec<RigView>,
}
