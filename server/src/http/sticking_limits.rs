//! `POST /v1/rigs/{id}/sticking-limits`: a PD sticking-limit table (CSV
//! `kp,x_low,x_high`, docs/formats.md), answered with the static-friction
//! estimate, computed at once.

use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::Router;
use serde::Serialize;
use utoipa::ToSchema;

use super::{
    blocking, check_rows, idempotent, lab_rig, require_csv, rfc3339, store_upload,
    wire_field_error, Stored,
};
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::state::AppState;
use crate::store::{now_ms, DatasetKind, NewDataset};
use crate::wire::static_friction::StaticFrictionDto;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/rigs/{id}/sticking-limits", axum::routing::post(upload))
        .route(
            "/v1/rigs/{id}/sticking-limits/{dataset_id}",
            axum::routing::get(get_one),
        )
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StickingLimitsUploaded {
    /// Dataset id: pass it as `sticking_limits_id` to `POST /v1/fits`.
    pub id: String,
    pub rig_id: String,
    /// Always `sticking_limits`.
    #[schema(example = "sticking_limits")]
    pub kind: String,
    pub rows: usize,
    /// Static-friction estimate (docs/formats.md).
    pub estimate: StaticFrictionDto,
    pub created_at: String,
}

/// Parses and estimates; the error is a 422 problem naming the line and column.
pub fn derive_estimate(text: &str) -> Result<StaticFrictionDto, ApiError> {
    let rows = crate::wire::parse_sticking_limits_csv(text)
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![wire_field_error(&e)]))?;
    let est = identify::static_friction::estimate(
        &rows,
        &identify::static_friction::EstimateOptions::default(),
    )
    .map_err(|e| ApiError::invalid_upload(e.to_string(), Vec::new()))?;
    Ok(StaticFrictionDto::from(&est))
}

/// [`derive_estimate`] of a body as sent (which must be UTF-8).
pub fn derive_from_body(body: &[u8]) -> Result<StaticFrictionDto, ApiError> {
    let text = crate::wire::csv_text(body)
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![wire_field_error(&e)]))?;
    derive_estimate(text)
}

#[utoipa::path(
    post, path = "/v1/rigs/{id}/sticking-limits", tag = "uploads", operation_id = "upload_sticking_limits",
    params(
        ("id" = String, Path, description = "Rig id"),
        ("Idempotency-Key" = Option<String>, Header, description = "A retry with the same key and body returns the first response; no second dataset is stored.", pattern = "^[!-~]([ -~]{0,253}[!-~])?$", max_length = 255),
    ),
    request_body(content = String, content_type = "text/csv",
        description = "Sticking limits (docs/formats.md): header `kp,x_low,x_high` (N/m, m, m), one row per trial, `x_low < 0 < x_high`; columns in any order.",
        example = "kp,x_low,x_high\n8,-0.221,0.178\n10,-0.171,0.145\n12,-0.146,0.121\n"),
    responses(
        (status = 201, description = "Stored; the estimate computed at once", body = StickingLimitsUploaded, headers(("Location" = String, description = "/v1/rigs/{rig}/sticking-limits/{id}")), links(("GetStickingLimits" = (operation_id = "get_sticking_limits", parameters(("id" = "$response.body#/rig_id"), ("dataset_id" = "$response.body#/id")))))),
        (status = 400, description = "An invalid `Idempotency-Key`", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "A request with this `Idempotency-Key` is still in progress", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body or row count over the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not text/csv", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid table: `errors` names the line and column. The upload is kept.", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn upload(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(rig_id): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let rig = lab_rig(&state, &auth.lab_id, &rig_id).await?;
    let content_type = require_csv(&headers)?;
    check_rows(&body, state.config.max_rows)?;
    let route = format!("POST /v1/rigs/{}/sticking-limits", rig.id);
    let st = state.clone();
    let lab = auth.lab_id.clone();
    let hashed = body.clone();
    let (st_stored, lab_stored, rig_stored) = (state.clone(), auth.lab_id.clone(), rig.id.clone());
    idempotent(
        &state,
        &auth.lab_id,
        &route,
        &headers,
        &[&hashed],
        |id| async move {
            let created_at_ms = now_ms();
            // The raw body is stored verbatim, whatever the estimate makes of
            // it: nothing a rig sends is lost.
            let raw = NewDataset {
                id: id.clone(),
                lab_id: lab,
                rig_id: rig.id.clone(),
                kind: DatasetKind::StickingLimits,
                content_type,
                raw_body: body.to_vec(),
                metadata_raw: None,
                experiment: None,
                created_at_ms,
            };
            let derive = blocking(move || derive_from_body(&body));
            let estimate = store_upload(&st, &raw, derive, super::to_json_text).await??;
            let view = StickingLimitsUploaded {
                id: id.clone(),
                rig_id: rig.id.clone(),
                kind: "sticking_limits".into(),
                rows: estimate.rows,
                estimate,
                created_at: rfc3339(created_at_ms),
            };
            Ok(Stored::created(
                view,
                format!("/v1/rigs/{}/sticking-limits/{id}", rig.id),
            ))
        },
        move |id| {
            let (st, lab, rig_id) = (st_stored.clone(), lab_stored.clone(), rig_stored.clone());
            async move {
                let location = format!("/v1/rigs/{rig_id}/sticking-limits/{id}");
                let read = get_one(State(st), AuthLab { lab_id: lab }, Path((rig_id, id))).await;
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
    get, path = "/v1/rigs/{id}/sticking-limits/{dataset_id}", tag = "uploads", operation_id = "get_sticking_limits",
    params(("id" = String, Path, description = "Rig id"), ("dataset_id" = String, Path, description = "Dataset id")),
    responses(
        (status = 200, description = "The stored estimate (as at upload)", body = StickingLimitsUploaded),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such dataset for this rig in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_one(
    State(state): State<AppState>,
    auth: AuthLab,
    Path((rig_id, dataset_id)): Path<(String, String)>,
) -> Result<axum::Json<StickingLimitsUploaded>, ApiError> {
    let d = state
        .store
        .get_dataset(&auth.lab_id, &dataset_id)
        .await?
        .filter(|d| d.rig_id == rig_id && d.kind == "sticking_limits")
        .ok_or_else(|| ApiError::not_found("sticking-limits dataset"))?;
    let d = super::with_result(&state, d).await?;
    let Some(derived) = d.derived else {
        return Err(super::rejected(d.error.as_deref()));
    };
    let estimate: StaticFrictionDto = super::from_json_text("estimate", &derived)?;
    Ok(axum::Json(StickingLimitsUploaded {
        id: d.id,
        rig_id: d.rig_id,
        kind: d.kind,
        rows: estimate.rows,
        estimate,
        created_at: rfc3339(d.created_at_ms),
    }))
}
