//! `POST /v1/rigs/{id}/traces`: a PID limit-cycle trace (SPEC §6 CSV
//! `t,x,u`, any column order) with its experiment metadata, answered with
//! the trace analysis of SPEC §5.2.
//!
//! **How the metadata travels.** The body is the CSV exactly as the rig
//! logged it; the experiment metadata goes in one request header,
//! `Experiment-Metadata`, as one-line JSON. The header is read as a JSON
//! merge patch (RFC 7396) over the rig's stored defaults (`mass_kg`,
//! `controller`, `quantization`): a complete SPEC §6 document works, and so
//! does just `{"initial_state": {"x_m": 0.3, "v_mps": 0}}`. Without the
//! header the rig's defaults apply with no initial state (the trace starts
//! on the cycle). Keeping the body pure CSV means a logger's file can be sent
//! as is (`curl --data-binary @trace.csv`) and stored byte for byte.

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
use crate::app::AppState;
use crate::auth::AuthLab;
use crate::error::{ApiError, FieldError, Problem};
use crate::store::{new_id, now_ms, DatasetKind, NewDataset};

pub const METADATA_HEADER: &str = "experiment-metadata";

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/rigs/{id}/traces", axum::routing::post(upload))
        .route(
            "/v1/rigs/{id}/traces/{trace_id}",
            axum::routing::get(get_one),
        )
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TraceUploaded {
    /// Trace id: pass it as `trace_id` to `POST /v1/fits`.
    pub id: String,
    pub rig_id: String,
    pub kind: String,
    pub rows: usize,
    /// `header` (merged over the rig's defaults) or `rig_defaults`.
    pub metadata_source: String,
    /// The experiment the trace was taken with, as resolved (SPEC §6).
    #[schema(value_type = Object)]
    pub experiment: serde_json::Value,
    /// SPEC §5.2 trace analysis: stick intervals, stick positions and
    /// breakaway forces per side, dwell times, period, limit cycle or
    /// converging, possible slip classes.
    #[schema(value_type = Object)]
    pub analysis: serde_json::Value,
    pub created_at: String,
}

/// RFC 7396 JSON merge patch.
pub fn merge_patch(target: &mut serde_json::Value, patch: &serde_json::Value) {
    match patch {
        serde_json::Value::Object(p) => {
            if !target.is_object() {
                *target = serde_json::Value::Object(Default::default());
            }
            let t = target.as_object_mut().expect("object");
            for (k, v) in p {
                if v.is_null() {
                    t.remove(k);
                } else {
                    merge_patch(t.entry(k.clone()).or_insert(serde_json::Value::Null), v);
                }
            }
        }
        other => *target = other.clone(),
    }
}

fn metadata_error(message: String) -> ApiError {
    ApiError::invalid_upload(
        format!("Experiment-Metadata header: {message}"),
        vec![FieldError {
            line: None,
            column: Some("Experiment-Metadata".into()),
            message,
        }],
    )
}

/// Settings that only some controllers take (SPEC §6): the key, and whether
/// a controller of that law and implementation takes it.
type Takes = fn(&str, &str) -> bool;
const CONTROLLER_ONLY: [(&str, Takes); 7] = [
    ("ki", |law, _| law == "pid"),
    ("fs_plus_tilde_n", |law, _| law == "compensated"),
    ("fs_minus_tilde_n", |law, _| law == "compensated"),
    ("rate_hz", |_, imp| imp == "sampled"),
    ("position_filter_samples", |_, imp| imp == "sampled"),
    ("derivative_filter_samples", |_, imp| imp == "sampled"),
    ("step_s", |_, imp| imp == "continuous"),
];

/// A document whose controller names its `law` or `implementation` stands
/// for itself: the rig's defaults fill only what it omits, and only with
/// settings its controller takes (a rig's sampled PID leaves no `rate_hz`
/// or `ki` in a continuous or compensated controller). Removes from the
/// defaults those the document's controller would not take.
fn drop_defaults_of_other_controllers(doc: &mut serde_json::Value, patch: &serde_json::Value) {
    let Some(pc) = patch.get("controller").and_then(|c| c.as_object()) else {
        return;
    };
    if !pc.contains_key("law") && !pc.contains_key("implementation") {
        return;
    }
    let named = |k: &str| {
        pc.get(k)
            .or_else(|| doc.get("controller").and_then(|c| c.get(k)))
            .and_then(|v| v.as_str())
            .unwrap_or("")
            .to_string()
    };
    let (law, imp) = (named("law"), named("implementation"));
    if let Some(dc) = doc.get_mut("controller").and_then(|c| c.as_object_mut()) {
        for (key, takes) in CONTROLLER_ONLY {
            if !takes(&law, &imp) && !pc.contains_key(key) {
                dc.remove(key);
            }
        }
    }
    // `quantization.velocity_mps` is for a continuous controller only.
    let patch_gives_velocity = patch
        .get("quantization")
        .and_then(|q| q.get("velocity_mps"))
        .is_some();
    if imp != "continuous" && !patch_gives_velocity {
        if let Some(q) = doc.get_mut("quantization").and_then(|q| q.as_object_mut()) {
            q.remove("velocity_mps");
        }
    }
}

/// The experiment JSON for an upload: the header merged over the rig's defaults.
pub fn resolve_experiment(
    defaults: &str,
    header: Option<&str>,
) -> Result<serde_json::Value, ApiError> {
    let mut doc: serde_json::Value = serde_json::from_str(defaults).map_err(ApiError::internal)?;
    if let Some(h) = header {
        let patch: serde_json::Value =
            serde_json::from_str(h).map_err(|e| metadata_error(format!("not valid JSON: {e}")))?;
        if !patch.is_object() {
            return Err(metadata_error("expected a JSON object".into()));
        }
        drop_defaults_of_other_controllers(&mut doc, &patch);
        merge_patch(&mut doc, &patch);
    }
    Ok(doc)
}

/// The analysis of a trace upload (body as sent, experiment as resolved),
/// or the 422 problem naming what is wrong: what an upload stores, and what
/// a raw row whose result is missing gets recomputed from.
pub fn derive_trace(
    body: &[u8],
    experiment: serde_json::Value,
    max_rows: usize,
) -> Result<(serde_json::Value, serde_json::Value), ApiError> {
    let text = crate::wire::csv_text(body)
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![wire_field_error(&e)]))?;
    let exp_text = experiment.to_string();
    // Validate the metadata on its own first, so its errors name the header.
    crate::wire::parse_experiment_json(&exp_text).map_err(|e| {
        let mut fe = wire_field_error(&e);
        fe.line = None;
        ApiError::invalid_upload(
            format!("Experiment-Metadata (merged over the rig's defaults): {e}"),
            vec![fe],
        )
    })?;
    crate::pipeline::analyze_trace(text, &exp_text, max_rows)
        .map(|a| (experiment, a))
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![wire_field_error(&e)]))
}

/// What a stored trace's result is, recomputed from its stored input.
pub fn rederive(
    d: &crate::store::Dataset,
    rig_defaults: &str,
    max_rows: usize,
) -> Result<serde_json::Value, ApiError> {
    let experiment = match &d.experiment {
        Some(e) => serde_json::from_str(e).map_err(ApiError::internal)?,
        None => resolve_experiment(rig_defaults, d.metadata_raw.as_deref())?,
    };
    derive_trace(&d.raw_body, experiment, max_rows).map(|(_, analysis)| analysis)
}

#[utoipa::path(
    post, path = "/v1/rigs/{id}/traces", tag = "uploads",
    params(
        ("id" = String, Path, description = "Rig id"),
        ("Experiment-Metadata" = Option<String>, Header,
            description = "One-line JSON: SPEC §6 experiment metadata, read as a JSON merge patch (RFC 7396) over the rig's defaults. Absent: the rig's defaults with no initial state.",
            example = r#"{"initial_state":{"x_m":0.3,"v_mps":0.0}}"#),
        ("Idempotency-Key" = Option<String>, Header, description = "A retry with the same key, body and metadata returns the first response; no second trace is stored."),
    ),
    request_body(content = String, content_type = "text/csv",
        description = "SPEC §6 trace: header `t,x,u` (s, m, N) in any order, time strictly increasing, any logging rate.",
        example = "t,x,u\n0.00,0.3000,-6.0\n0.01,0.3000,-6.0\n"),
    responses(
        (status = 201, description = "Stored; the analysis computed at once", body = TraceUploaded, headers(("Location" = String, description = "/v1/rigs/{rig}/traces/{id}"))),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body or row count over the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not text/csv", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid trace or metadata: `errors` names the line and column (or field). The upload is kept.", body = Problem, content_type = "application/problem+json"),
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
    let rows = check_rows(&body, state.config.max_rows)?;
    if headers.get_all(METADATA_HEADER).iter().nth(1).is_some() {
        let mut e = ApiError::bad_request(
            "Experiment-Metadata was sent more than once: send one header with one JSON document",
        );
        e.errors = vec![FieldError {
            line: None,
            column: Some("Experiment-Metadata".into()),
            message: "sent more than once".into(),
        }];
        return Err(e);
    }
    let metadata_raw = match headers.get(METADATA_HEADER) {
        Some(v) => Some(
            v.to_str()
                .map_err(|_| {
                    metadata_error(
                        "not visible ASCII (escape non-ASCII characters as \\uXXXX)".into(),
                    )
                })?
                .to_string(),
        ),
        None => None,
    };
    let route = format!("POST /v1/rigs/{}/traces", rig.id);
    let meta_bytes = metadata_raw.clone().unwrap_or_default();
    let st = state.clone();
    let lab = auth.lab_id.clone();
    let max_rows = state.config.max_rows;
    let hashed = body.clone();
    idempotent(
        &state,
        &auth.lab_id,
        &route,
        &headers,
        &[&hashed, meta_bytes.as_bytes()],
        || async move {
            let resolved = resolve_experiment(&rig.defaults, metadata_raw.as_deref());
            let id = new_id();
            let created_at_ms = now_ms();
            // The raw body (and header) is stored verbatim, whatever the
            // analysis makes of it: nothing a rig sends is lost.
            let raw = NewDataset {
                id: id.clone(),
                lab_id: lab,
                rig_id: rig.id.clone(),
                kind: DatasetKind::Trace,
                content_type,
                raw_body: body.to_vec(),
                metadata_raw: metadata_raw.clone(),
                experiment: resolved.as_ref().ok().map(|v| v.to_string()),
                created_at_ms,
            };
            let derive = async move {
                match resolved {
                    Err(e) => Err(e),
                    Ok(experiment) => {
                        blocking(move || derive_trace(&body, experiment, max_rows)).await
                    }
                }
            };
            let (experiment, analysis) =
                store_upload(&st, &raw, derive, |(_, analysis)| analysis.to_string()).await??;
            let view = TraceUploaded {
                id: id.clone(),
                rig_id: rig.id.clone(),
                kind: "trace".into(),
                rows,
                metadata_source: if metadata_raw.is_some() {
                    "header"
                } else {
                    "rig_defaults"
                }
                .into(),
                experiment,
                analysis,
                created_at: rfc3339(created_at_ms),
            };
            Ok(Stored::created(
                view,
                format!("/v1/rigs/{}/traces/{id}", rig.id),
            ))
        },
    )
    .await
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}/traces/{trace_id}", tag = "uploads",
    params(("id" = String, Path, description = "Rig id"), ("trace_id" = String, Path, description = "Trace id")),
    responses(
        (status = 200, description = "The stored analysis (as at upload)", body = TraceUploaded),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such trace for this rig in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_one(
    State(state): State<AppState>,
    auth: AuthLab,
    Path((rig_id, trace_id)): Path<(String, String)>,
) -> Result<axum::Json<TraceUploaded>, ApiError> {
    let d = state
        .store
        .get_dataset(&auth.lab_id, &trace_id)
        .await?
        .filter(|d| d.rig_id == rig_id && d.kind == "trace")
        .ok_or_else(|| ApiError::not_found("trace"))?;
    let d = super::with_result(&state, d).await?;
    let Some(derived) = d.derived else {
        return Err(super::rejected(d.error.as_deref()));
    };
    Ok(axum::Json(TraceUploaded {
        id: d.id,
        rig_id: d.rig_id,
        kind: d.kind,
        rows: super::count_data_rows(&d.raw_body),
        metadata_source: if d.metadata_raw.is_some() {
            "header"
        } else {
            "rig_defaults"
        }
        .into(),
        experiment: d
            .experiment
            .and_then(|e| serde_json::from_str(&e).ok())
            .unwrap_or_default(),
        analysis: serde_json::from_str(&derived).unwrap_or_default(),
        created_at: rfc3339(d.created_at_ms),
    }))
}
