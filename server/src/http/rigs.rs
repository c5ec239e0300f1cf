//! `POST /v1/rigs`, `GET /v1/rigs`, `GET /v1/rigs/{id}`.

use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{idempotent, lab_rig, rfc3339, ApiJson, Stored};
use crate::app::AppState;
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::store::{new_id, now_ms, Rig};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/rigs", get(list_rigs).post(create_rig))
        .route("/v1/rigs/{id}", get(get_rig))
}

/// A rig and the settings it usually runs with: SPEC §6's experiment
/// metadata without `initial_state`. Trace uploads without an
/// `Experiment-Metadata` header use these.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RigCreate {
    /// A name for people (not unique).
    #[schema(example = "cart-1")]
    pub name: String,
    #[schema(example = 1.375)]
    pub mass_kg: f64,
    /// SPEC §6 `controller`: `law` (pd, pid, compensated), `implementation`
    /// (sampled, continuous), `kp`, `kd`, `ki`, `rate_hz`,
    /// `position_filter_samples`, `derivative_filter_samples`, `force_limit_n`, ...
    #[schema(value_type = Object, example = json!({"law": "pid", "implementation": "sampled", "kp": 20.0, "kd": 0.5, "ki": 40.0, "rate_hz": 200.0, "position_filter_samples": 0, "derivative_filter_samples": 0, "force_limit_n": 7.6}))]
    pub controller: serde_json::Value,
    /// SPEC §6 `quantization`: `position_m`, `force_n`, `force_rounding`
    /// (nearest, floor), `velocity_mps`. 0 or omitted means none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>, example = json!({"position_m": 0.000245, "force_n": 0.0037, "force_rounding": "floor"}))]
    pub quantization: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigView {
    pub id: String,
    pub name: String,
    pub mass_kg: f64,
    #[schema(value_type = Object)]
    pub controller: serde_json::Value,
    #[schema(value_type = Object)]
    pub quantization: serde_json::Value,
    /// RFC 3339.
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RigList {
    pub rigs: Vec<RigView>,
}

pub fn rig_view(r: &Rig) -> RigView {
    let d: serde_json::Value = serde_json::from_str(&r.defaults).unwrap_or_default();
    RigView {
        id: r.id.clone(),
        name: r.name.clone(),
        mass_kg: d
            .get("mass_kg")
            .and_then(|v| v.as_f64())
            .unwrap_or(f64::NAN),
        controller: d.get("controller").cloned().unwrap_or_default(),
        quantization: d.get("quantization").cloned().unwrap_or_default(),
        created_at: rfc3339(r.created_at_ms),
    }
}

/// Validates rig defaults through the SPEC §6 parser and returns their
/// canonical JSON (`{mass_kg, controller, quantization}`).
pub fn canonical_defaults(body: &RigCreate) -> Result<serde_json::Value, ApiError> {
    let mut doc = serde_json::json!({ "mass_kg": body.mass_kg, "controller": body.controller });
    if let Some(q) = &body.quantization {
        doc["quantization"] = q.clone();
    }
    let exp = crate::wire::parse_experiment_json(&doc.to_string())
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![super::wire_field_error(&e)]))?;
    let mut canon = crate::wire::experiment_to_json(&exp);
    if let Some(o) = canon.as_object_mut() {
        o.remove("initial_state");
    }
    Ok(canon)
}

#[utoipa::path(
    post, path = "/v1/rigs", tag = "rigs",
    request_body = RigCreate,
    params(("Idempotency-Key" = Option<String>, Header, description = "Makes a retry return the first response instead of creating a second rig.")),
    responses(
        (status = 201, description = "Created", body = RigView, headers(("Location" = String, description = "/v1/rigs/{id}"))),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not application/json", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid settings (the field is named)", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn create_rig(
    State(state): State<AppState>,
    auth: AuthLab,
    headers: HeaderMap,
    ApiJson(body): ApiJson<RigCreate>,
) -> Result<Response, ApiError> {
    let raw = serde_json::to_vec(&body).unwrap_or_default();
    let st = state.clone();
    let lab = auth.lab_id.clone();
    idempotent(
        &state,
        &auth.lab_id,
        "POST /v1/rigs",
        &headers,
        &[&raw],
        || async move {
            if body.name.trim().is_empty() || body.name.len() > 200 {
                return Err(ApiError::invalid_upload(
                    "name must be 1-200 characters",
                    vec![crate::error::FieldError {
                        line: None,
                        column: Some("name".into()),
                        message: "1-200 characters".into(),
                    }],
                ));
            }
            let defaults = canonical_defaults(&body)?;
            let rig = Rig {
                id: new_id(),
                lab_id: lab,
                name: body.name.trim().to_string(),
                defaults: defaults.to_string(),
                created_at_ms: now_ms(),
            };
            st.store.insert_rig(&rig).await?;
            Ok(Stored::created(
                rig_view(&rig),
                format!("/v1/rigs/{}", rig.id),
            ))
        },
    )
    .await
}

#[utoipa::path(
    get, path = "/v1/rigs", tag = "rigs",
    responses(
        (status = 200, description = "The lab's rigs, oldest first", body = RigList),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn list_rigs(
    State(state): State<AppState>,
    auth: AuthLab,
) -> Result<Json<RigList>, ApiError> {
    let rigs = state.store.list_rigs(&auth.lab_id).await?;
    Ok(Json(RigList {
        rigs: rigs.iter().map(rig_view).collect(),
    }))
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}", tag = "rigs",
    params(("id" = String, Path, description = "Rig id")),
    responses(
        (status = 200, description = "The rig", body = RigView),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_rig(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Json<RigView>, ApiError> {
    let rig = lab_rig(&state, &auth.lab_id, &id).await?;
    Ok(Json(rig_view(&rig)))
}
