//! `GET /v1/models/{id}` and `GET /v1/rigs/{id}/models`.

use axum::extract::{Path, State};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::ToSchema;

use super::{lab_rig, rfc3339};
use crate::app::AppState;
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::store::Model;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/models/{id}", get(get_model))
        .route("/v1/rigs/{id}/models", get(rig_models))
}

/// OpenAPI: a fitted model's `family`, as an enum of the families.
fn model_family_schema() -> utoipa::openapi::Object {
    utoipa::openapi::ObjectBuilder::new()
        .schema_type(utoipa::openapi::schema::Type::String)
        .enum_values(Some(
            identify::friction::Family::ALL
                .iter()
                .map(|f| f.name())
                .collect::<Vec<_>>(),
        ))
        .build()
}

/// A fitted model with what was derived from it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ModelView {
    pub id: String,
    pub rig_id: String,
    pub fit_id: String,
    pub created_at: String,
    /// The fitted family: `coulomb`, `stiction`, `exponential` or `general`.
    #[schema(schema_with = model_family_schema)]
    pub family: String,
    /// SPEC §6 friction model (`family`, `fs_plus_n`, `fs_minus_n`, `alpha_mps`, `slip_plus`, `slip_minus`).
    #[schema(value_type = Object)]
    pub model: serde_json::Value,
    /// Compensator levels for the rig's PD gains: `fs_plus_n`, `fs_minus_n`, `eps_m`, `x_low_m`, `x_high_m`, ...
    #[schema(value_type = Object)]
    pub compensation: serde_json::Value,
    /// Simulation of the rig's own sampled PD + compensation on the model (and on the uncertainty's edges).
    #[schema(value_type = Object)]
    pub verification: serde_json::Value,
    /// Per-parameter uncertainty; "not identifiable" where the trace cannot pin a parameter down.
    #[schema(value_type = Object)]
    pub uncertainty: serde_json::Value,
    #[schema(value_type = Object)]
    pub cost: serde_json::Value,
    #[schema(value_type = Object)]
    pub evaluations: serde_json::Value,
    #[schema(value_type = Object)]
    pub stop_reason: serde_json::Value,
    /// Every family fitted (for `auto`), with its criterion.
    #[schema(value_type = Object)]
    pub candidates: serde_json::Value,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ModelSummary {
    pub id: String,
    pub fit_id: String,
    pub created_at: String,
    /// The fitted family: `coulomb`, `stiction`, `exponential` or `general`.
    #[schema(schema_with = model_family_schema)]
    pub family: String,
    #[schema(value_type = Object)]
    pub model: serde_json::Value,
    #[schema(value_type = Object)]
    pub compensation: serde_json::Value,
    #[schema(value_type = Object)]
    pub cost: serde_json::Value,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigModels {
    pub rig_id: String,
    /// Oldest first: the friction drift of the rig over time.
    pub models: Vec<ModelSummary>,
}

fn body(m: &Model) -> serde_json::Value {
    serde_json::from_str(&m.body).unwrap_or_default()
}

fn pick(b: &serde_json::Value, k: &str) -> serde_json::Value {
    b.get(k).cloned().unwrap_or(serde_json::Value::Null)
}

pub fn model_view(m: &Model) -> ModelView {
    let b = body(m);
    ModelView {
        id: m.id.clone(),
        rig_id: m.rig_id.clone(),
        fit_id: m.fit_id.clone(),
        created_at: rfc3339(m.created_at_ms),
        family: m.family.clone(),
        model: pick(&b, "model"),
        compensation: pick(&b, "compensation"),
        verification: pick(&b, "verification"),
        uncertainty: pick(&b, "uncertainty"),
        cost: pick(&b, "cost"),
        evaluations: pick(&b, "evaluations"),
        stop_reason: pick(&b, "stop_reason"),
        candidates: pick(&b, "candidates"),
    }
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
    Ok(Json(model_view(&m)))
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
        models: models
            .iter()
            .map(|m| {
                let b = body(m);
                ModelSummary {
                    id: m.id.clone(),
                    fit_id: m.fit_id.clone(),
                    created_at: rfc3339(m.created_at_ms),
                    family: m.family.clone(),
                    model: pick(&b, "model"),
                    compensation: pick(&b, "compensation"),
                    cost: pick(&b, "cost"),
                }
            })
            .collect(),
    }))
}
