//! `POST /v1/rigs`, `GET /v1/rigs`, `GET /v1/rigs/{id}`.

use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::routing::get;
use axum::{Json, Router};
use utoipa::ToSchema;

use super::{idempotent, known_rig, lab_rig, rfc3339, wire_field_error, ApiJson, Stored};
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::state::{AppState, KnownRig};
use crate::store::{now_ms, Rig};
use crate::wire::rig::{RigCreate, RigDefaults, RigList, RigView};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/rigs", get(list_rigs).post(create_rig))
        .route("/v1/rigs/{id}", get(get_rig))
        .route("/v1/rigs/{id}/uploads", get(list_uploads))
}

pub fn rig_view(r: &KnownRig) -> RigView {
    RigView {
        id: r.id.clone(),
        name: r.name.clone(),
        mass_kg: r.defaults.mass_kg,
        controller: r.defaults.controller.clone(),
        quantization: r.defaults.quantization.clone(),
        created_at: rfc3339(r.created_at_ms),
    }
}

#[utoipa::path(
    post, path = "/v1/rigs", tag = "rigs",
    request_body = RigCreate,
    params(("Idempotency-Key" = Option<String>, Header, description = "Makes a retry return the first response instead of creating a second rig.", pattern = "^[!-~]([ -~]{0,253}[!-~])?$", max_length = 255)),
    responses(
        (status = 201, description = "Created", body = RigView, headers(("Location" = String, description = "/v1/rigs/{id}")), links(("GetRig" = (operation_id = "get_rig", parameters(("id" = "$response.body#/id")))), ("RigModels" = (operation_id = "rig_models", parameters(("id" = "$response.body#/id")))), ("UploadStickingLimits" = (operation_id = "upload_sticking_limits", parameters(("id" = "$response.body#/id")))), ("UploadTrace" = (operation_id = "upload_trace", parameters(("id" = "$response.body#/id")))))),
        (status = 400, description = "Malformed JSON, or an invalid `Idempotency-Key`", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "A request with this `Idempotency-Key` is still in progress", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not application/json", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid settings (`errors` names the field), or an `Idempotency-Key` used with another request", body = Problem, content_type = "application/problem+json"),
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
    let (st_stored, lab_stored) = (state.clone(), auth.lab_id.clone());
    idempotent(
        &state,
        &auth.lab_id,
        "POST /v1/rigs",
        &headers,
        &[&raw],
        |id| async move {
            if body.name.trim().is_empty() || body.name.chars().count() > 200 {
                return Err(ApiError::invalid_document(
                    "name must be 1-200 characters",
                    vec![crate::error::FieldError {
                        line: None,
                        column: Some("name".into()),
                        message: "1-200 characters".into(),
                    }],
                ));
            }
            let defaults = RigDefaults::validate(&body).map_err(|e| {
                ApiError::invalid_document(e.to_string(), vec![wire_field_error(&e)])
            })?;
            let rig = KnownRig {
                id,
                lab_id: lab,
                name: body.name.trim().to_string(),
                defaults,
                created_at_ms: now_ms(),
            };
            st.store
                .insert_rig(&Rig {
                    id: rig.id.clone(),
                    lab_id: rig.lab_id.clone(),
                    name: rig.name.clone(),
                    defaults: super::to_json_text(&rig.defaults),
                    created_at_ms: rig.created_at_ms,
                })
                .await?;
            Ok(Stored::created(
                rig_view(&rig),
                format!("/v1/rigs/{}", rig.id),
            ))
        },
        move |id| {
            let (st, lab) = (st_stored.clone(), lab_stored.clone());
            async move {
                let location = format!("/v1/rigs/{id}");
                let read = get_rig(State(st), AuthLab { lab_id: lab }, Path(id)).await;
                super::answer_for_stored(
                    axum::http::StatusCode::CREATED,
                    location,
                    read.map(|j| j.0),
                )
            }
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
    let rigs = rigs
        .into_iter()
        .map(|r| known_rig(r).map(|r| rig_view(&r)))
        .collect::<Result<_, _>>()?;
    Ok(Json(RigList { rigs }))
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

/// One stored upload of a rig.
#[derive(Debug, Clone, serde::Serialize, ToSchema)]
pub struct RigUpload {
    pub id: String,
    /// `sticking_limits` or `trace`.
    pub kind: String,
    pub created_at: String,
    /// Size of the body as uploaded.
    pub bytes: i64,
    /// The upload was stored but rejected (its `GET` gives the problem).
    pub rejected: bool,
    /// `GET` it for the stored result.
    pub href: String,
}

/// A rig's uploads, oldest first.
#[derive(Debug, Clone, serde::Serialize, ToSchema)]
pub struct UploadList {
    pub rig_id: String,
    pub uploads: Vec<RigUpload>,
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}/uploads", tag = "uploads",
    params(("id" = String, Path, description = "Rig id")),
    responses(
        (status = 200, description = "The rig's uploads, oldest first, without their bodies", body = UploadList),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn list_uploads(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Json<UploadList>, ApiError> {
    let rig = lab_rig(&state, &auth.lab_id, &id).await?;
    let list = state
        .store
        .list_datasets_for_rig(&auth.lab_id, &rig.id)
        .await?;
    let uploads = list
        .into_iter()
        .map(|d| RigUpload {
            href: match d.kind.as_str() {
                "sticking_limits" => format!("/v1/rigs/{}/sticking-limits/{}", rig.id, d.id),
                _ => format!("/v1/rigs/{}/traces/{}", rig.id, d.id),
            },
            rejected: d.error.is_some(),
            created_at: rfc3339(d.created_at_ms),
            bytes: d.bytes,
            kind: d.kind,
            id: d.id,
        })
        .collect();
    Ok(Json(UploadList {
        rig_id: rig.id.clone(),
        uploads,
    }))
}
