//! `GET /v1/models/{id}` and `GET /v1/rigs/{id}/models`.

use axum::extract::{Path, State};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::ToSchema;

use super::{lab_rig, rfc3339};
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::state::AppState;
use crate::store::Model;
use crate::wire::fit::{
    CandidateDto, CompensationDto, FitResultDto, StopReasonDto, VerificationDto,
};
use crate::wire::model::{FamilyDto, FrictionModelDto};
use crate::wire::uncertainty::{ParametersDto, UncertaintyDto};
use crate::wire::warning::WarningDto;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/models/{id}", get(get_model))
        .route("/v1/rigs/{id}/models", get(rig_models))
}

/// A fitted model with what was derived from it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ModelView {
    pub id: String,
    pub rig_id: String,
    pub fit_id: String,
    pub created_at: String,
    pub family: FamilyDto,
    /// Friction model (docs/formats.md): what `POST /v1/rigs/{id}/traces/{trace_id}/evaluate` takes.
    pub model: FrictionModelDto,
    /// Compensator levels for the rig's PD gains.
    pub compensation: CompensationDto,
    /// Simulation of the rig's own sampled PD + compensation on the model (and on the uncertainty's edges).
    pub verification: VerificationDto,
    /// Why the fit may not be trusted as it is; empty when nothing looks wrong.
    pub warnings: Vec<WarningDto>,
    /// Per-parameter uncertainty, nested like the model; "not identifiable"
    /// where the trace cannot pin a parameter down.
    pub parameters: ParametersDto,
    /// Deprecated: `parameters` keyed by dotted path; removed in the next release.
    pub uncertainty: UncertaintyDto,
    /// The chosen family's cost (chi-square); null when the search made no finite evaluation.
    pub cost: Option<f64>,
    /// Cost evaluations (simulations) of the fit.
    pub evaluations: u64,
    pub stop_reason: StopReasonDto,
    /// Every family fitted (for `auto`), with its criterion.
    pub candidates: Vec<CandidateDto>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ModelSummary {
    pub id: String,
    pub fit_id: String,
    pub created_at: String,
    pub family: FamilyDto,
    pub model: FrictionModelDto,
    pub compensation: CompensationDto,
    pub cost: Option<f64>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigModels {
    pub rig_id: String,
    /// Oldest first: the friction drift of the rig over time.
    pub models: Vec<ModelSummary>,
}

fn result(m: &Model) -> Result<FitResultDto, ApiError> {
    super::from_json_text("fit result", &m.body)
}

pub fn model_view(m: &Model) -> Result<ModelView, ApiError> {
    let r = result(m)?;
    Ok(ModelView {
        id: m.id.clone(),
        rig_id: m.rig_id.clone(),
        fit_id: m.fit_id.clone(),
        created_at: rfc3339(m.created_at_ms),
        family: r.model.family,
        model: r.model,
        compensation: r.compensation,
        verification: r.verification,
        warnings: r.warnings,
        parameters: r.parameters,
        uncertainty: r.uncertainty,
        cost: r.cost,
        evaluations: r.evaluations,
        stop_reason: r.stop_reason,
        candidates: r.candidates,
    })
}

fn model_summary(m: &Model) -> Result<ModelSummary, ApiError> {
    let r = result(m)?;
    Ok(ModelSummary {
        id: m.id.clone(),
        fit_id: m.fit_id.clone(),
        created_at: rfc3339(m.created_at_ms),
        family: r.model.family,
        model: r.model,
        compensation: r.compensation,
        cost: r.cost,
    })
}

#[utoipa::path(
    get, path = "/v1/models/{id}", tag = "models",
    params(("id" = String, Path, description = "Model id")),
    responses(
        (status = 200, description = "The friction model, compensation, verification and uncertainty", body = ModelView),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such model in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_model(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Json<ModelView>, ApiError> {
    let m = state
        .store
        .get_model(&auth.lab_id, &id)
        .await?
        .ok_or_else(|| ApiError::not_found("model"))?;
    Ok(Json(model_view(&m)?))
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}/models", tag = "models",
    params(("id" = String, Path, description = "Rig id")),
    responses(
        (status = 200, description = "The rig's models, oldest first", body = RigModels),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn rig_models(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Json<RigModels>, ApiError> {
    let rig = lab_rig(&state, &auth.lab_id, &id).await?;
    let models = state
        .store
        .list_models_for_rig(&auth.lab_id, &rig.id)
        .await?;
    Ok(Json(RigModels {
        rig_id: rig.id.clone(),
        models: models.iter().map(model_summary).collect::<Result<_, _>>()?,
    }))
}
