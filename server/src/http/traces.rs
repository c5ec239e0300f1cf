//! `POST /v1/rigs/{id}/traces`: a PID limit-cycle trace (docs/formats.md: CSV
//! `t,x,u`, any column order) with its experiment metadata, answered with
//! the trace analysis of docs/formats.md.
//!
//! **How the metadata travels.** The body is the CSV exactly as the rig
//! logged it; the experiment metadata goes in one request header,
//! `Experiment-Metadata`, as one-line JSON. The header is read as a JSON
//! merge patch (RFC 7396) over the rig's stored defaults (`mass_kg`,
//! `controller`, `quantization`): a complete metadata document works, and so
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

use identify::controller::Experiment;
use identify::friction::FrictionModel;

use super::{
    blocking, check_rows, idempotent, lab_rig, require_csv, rfc3339, store_upload,
    wire_field_error, Stored,
};
use crate::auth::AuthLab;
use crate::error::{ApiError, FieldError, Problem};
use crate::state::AppState;
use crate::store::{now_ms, DatasetKind, NewDataset};
use crate::wire::analysis::TraceAnalysisDto;
use crate::wire::evaluation::EvaluationDto;
use crate::wire::experiment::{self, ExperimentDto, MetadataError, ResolvedExperiment};
use crate::wire::model::FrictionModelDto;
use crate::wire::rig::RigDefaults;

pub const METADATA_HEADER: &str = "experiment-metadata";

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/rigs/{id}/traces", axum::routing::post(upload))
        .route(
            "/v1/rigs/{id}/traces/{trace_id}",
            axum::routing::get(get_one),
        )
        .route(
            "/v1/rigs/{id}/traces/{trace_id}/evaluate",
            axum::routing::post(evaluate),
        )
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TraceUploaded {
    /// Trace id: pass it as `trace_id` to `POST /v1/fits`.
    pub id: String,
    pub rig_id: String,
    /// Always `trace`.
    #[schema(example = "trace")]
    pub kind: String,
    pub rows: usize,
    /// `header` (merged over the rig's defaults) or `rig_defaults`.
    pub metadata_source: MetadataSource,
    /// The experiment the trace was taken with, as resolved and validated
    /// (docs/formats.md, every setting its controller takes explicit).
    pub experiment: ExperimentDto,
    pub analysis: TraceAnalysisDto,
    pub created_at: String,
}

/// Where a trace's experiment metadata came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum MetadataSource {
    /// The `Experiment-Metadata` header, merged over the rig's defaults.
    Header,
    /// The rig's defaults, with no initial state.
    RigDefaults,
}

impl MetadataSource {
    fn of(metadata_raw: Option<&str>) -> Self {
        match metadata_raw {
            Some(_) => MetadataSource::Header,
            None => MetadataSource::RigDefaults,
        }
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

/// The experiment of an upload: the header merged over the rig's
/// defaults, validated (parsed once, here). Its errors name the header, or
/// the field of the merged document.
pub fn resolve_experiment(
    defaults: &RigDefaults,
    header: Option<&str>,
) -> Result<ResolvedExperiment, ApiError> {
    experiment::resolve_experiment(defaults.experiment(), header).map_err(|e| match e {
        MetadataError::Patch(m) => metadata_error(m),
        MetadataError::Merged(e) => {
            let mut fe = wire_field_error(&e);
            fe.line = None;
            ApiError::invalid_upload(
                format!("Experiment-Metadata (merged over the rig's defaults): {e}"),
                vec![fe],
            )
        }
    })
}

/// The analysis of a trace upload (body as sent), or the 422 problem
/// naming what is wrong: what an upload stores, and what a raw row whose
/// result is missing gets recomputed from.
pub fn derive_trace(
    body: &[u8],
    exp: &Experiment,
    max_rows: usize,
) -> Result<TraceAnalysisDto, ApiError> {
    let text = crate::wire::csv_text(body)
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![wire_field_error(&e)]))?;
    crate::pipeline::analyze_trace(text, exp, max_rows)
        .map(|a| TraceAnalysisDto::from(&a))
        .map_err(|e| ApiError::invalid_upload(e.to_string(), vec![wire_field_error(&e)]))
}

/// A stored trace's result (the analysis' JSON, or its 422), recomputed
/// from its stored input.
pub fn rederive(
    d: &crate::store::Dataset,
    rig_defaults: &RigDefaults,
    max_rows: usize,
) -> Result<String, ApiError> {
    let exp = match &d.experiment {
        Some(e) => crate::wire::parse_experiment_json(e).map_err(ApiError::internal)?,
        None => resolve_experiment(rig_defaults, d.metadata_raw.as_deref())?.experiment,
    };
    derive_trace(&d.raw_body, &exp, max_rows).map(|a| super::to_json_text(&a))
}

#[utoipa::path(
    post, path = "/v1/rigs/{id}/traces", tag = "uploads", operation_id = "upload_trace",
    params(
        ("id" = String, Path, description = "Rig id"),
        ("Experiment-Metadata" = Option<String>, Header,
            description = "One-line JSON: experiment metadata (docs/formats.md), read as a JSON merge patch (RFC 7396) over the rig's defaults. Absent: the rig's defaults with no initial state.",
            example = r#"{"initial_state":{"x_m":0.3,"v_mps":0.0}}"#),
        ("Idempotency-Key" = Option<String>, Header, description = "A retry with the same key, body and metadata returns the first response; no second trace is stored.", pattern = "^[!-~]([ -~]{0,253}[!-~])?$", max_length = 255),
    ),
    request_body(content = String, content_type = "text/csv",
        description = "Trace (docs/formats.md): header `t,x,u` (s, m, N) in any order, time strictly increasing, any logging rate.",
        example = "t,x,u\n0.00,0.3000,-6.0\n0.01,0.3000,-6.0\n0.02,0.3000,-6.0\n"),
    responses(
        (status = 201, description = "Stored; the analysis computed at once", body = TraceUploaded, headers(("Location" = String, description = "/v1/rigs/{rig}/traces/{id}")), links(("GetTrace" = (operation_id = "get_trace", parameters(("id" = "$response.body#/rig_id"), ("trace_id" = "$response.body#/id")))), ("EvaluateTrace" = (operation_id = "evaluate_trace", parameters(("id" = "$response.body#/rig_id"), ("trace_id" = "$response.body#/id")))), ("CreateFit" = (operation_id = "create_fit", request_body = json!({"trace_id": "$response.body#/id", "family": "coulomb", "options": {"max_evaluations": 20}}))))),
        (status = 400, description = "An invalid `Idempotency-Key` (or `Experiment-Metadata` sent twice)", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "A request with this `Idempotency-Key` is still in progress", body = Problem, content_type = "application/problem+json"),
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
    let (st_stored, lab_stored, rig_stored) = (state.clone(), auth.lab_id.clone(), rig.id.clone());
    idempotent(
        &state,
        &auth.lab_id,
        &route,
        &headers,
        &[&hashed, meta_bytes.as_bytes()],
        |id| async move {
            let resolved = resolve_experiment(&rig.defaults, metadata_raw.as_deref());
            let created_at_ms = now_ms();
            // The raw body (and header) is stored verbatim, whatever the
            // analysis makes of it: nothing a rig sends is lost. The
            // experiment is stored as validated, canonical.
            let raw = NewDataset {
                id: id.clone(),
                lab_id: lab,
                rig_id: rig.id.clone(),
                kind: DatasetKind::Trace,
                content_type,
                raw_body: body.to_vec(),
                metadata_raw: metadata_raw.clone(),
                experiment: resolved
                    .as_ref()
                    .ok()
                    .map(|r| super::to_json_text(&r.document)),
                created_at_ms,
            };
            let derive = async move {
                match resolved {
                    Err(e) => Err(e),
                    Ok(resolved) => {
                        blocking(move || {
                            derive_trace(&body, &resolved.experiment, max_rows)
                                .map(|a| (resolved.document, a))
                        })
                        .await
                    }
                }
            };
            let (experiment, analysis) = store_upload(&st, &raw, derive, |(_, analysis)| {
                super::to_json_text(analysis)
            })
            .await??;
            let view = TraceUploaded {
                id: id.clone(),
                rig_id: rig.id.clone(),
                kind: "trace".into(),
                rows,
                metadata_source: MetadataSource::of(metadata_raw.as_deref()),
                experiment,
                analysis,
                created_at: rfc3339(created_at_ms),
            };
            Ok(Stored::created(
                view,
                format!("/v1/rigs/{}/traces/{id}", rig.id),
            ))
        },
        move |id| {
            let (st, lab, rig_id) = (st_stored.clone(), lab_stored.clone(), rig_stored.clone());
            async move {
                let location = format!("/v1/rigs/{rig_id}/traces/{id}");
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
    get, path = "/v1/rigs/{id}/traces/{trace_id}", tag = "uploads", operation_id = "get_trace",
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
    let experiment: ExperimentDto =
        super::from_json_text("experiment", d.experiment.as_deref().unwrap_or_default())?;
    Ok(axum::Json(TraceUploaded {
        rows: super::count_data_rows(&d.raw_body),
        metadata_source: MetadataSource::of(d.metadata_raw.as_deref()),
        experiment,
        analysis: super::from_json_text("analysis", &derived)?,
        created_at: rfc3339(d.created_at_ms),
        id: d.id,
        rig_id: d.rig_id,
        kind: d.kind,
    }))
}

/// A stored trace of the lab's rig, with its result (404 otherwise).
async fn lab_trace(
    state: &AppState,
    lab_id: &str,
    rig_id: &str,
    trace_id: &str,
) -> Result<crate::store::Dataset, ApiError> {
    let rig = lab_rig(state, lab_id, rig_id).await?;
    let d = state
        .store
        .get_dataset(lab_id, trace_id)
        .await?
        .filter(|d| d.rig_id == rig.id && d.kind == "trace")
        .ok_or_else(|| ApiError::not_found("trace"))?;
    super::with_result(state, d).await
}

#[utoipa::path(
    post, path = "/v1/rigs/{id}/traces/{trace_id}/evaluate", tag = "models", operation_id = "evaluate_trace",
    params(("id" = String, Path, description = "Rig id"), ("trace_id" = String, Path, description = "Trace id")),
    request_body(content = FrictionModelDto, description = "A friction model (docs/formats.md): the `model` of `GET /v1/models/{id}`, or one of your own (e.g. Table 4.11's)."),
    responses(
        (status = 200, description = "The model's misfit to the trace, as the fit's cost sees it, by slip and reading", body = EvaluationDto),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such trace for this rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not application/json", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "An invalid model (`errors` names the field), a trace that was rejected, one not taken under a PID law, or one with too few slips", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn evaluate(
    State(state): State<AppState>,
    auth: AuthLab,
    Path((rig_id, trace_id)): Path<(String, String)>,
    body: Result<super::ApiJson<FrictionModelDto>, ApiError>,
) -> Result<axum::Json<EvaluationDto>, ApiError> {
    // Another lab's ids are a 404 whatever the body.
    let d = lab_trace(&state, &auth.lab_id, &rig_id, &trace_id).await?;
    let super::ApiJson(dto) = body?;
    let model = FrictionModel::try_from(&dto)
        .map_err(|e| ApiError::invalid_document(e.to_string(), vec![wire_field_error(&e)]))?;
    if d.derived.is_none() {
        return Err(super::rejected(d.error.as_deref()));
    }
    let exp = crate::wire::parse_experiment_json(d.experiment.as_deref().unwrap_or_default())
        .map_err(ApiError::internal)?;
    let evaluation = blocking(move || {
        let text = crate::wire::csv_text(&d.raw_body).map_err(ApiError::internal)?;
        let trace = crate::pipeline::parse_trace(text, usize::MAX).map_err(ApiError::internal)?;
        identify::fit::evaluate(&trace, &exp, &model).map_err(|e| {
            let e = crate::wire::WireError::from(e);
            ApiError::invalid_upload(
                format!("this trace cannot be evaluated: {e}"),
                vec![wire_field_error(&e)],
            )
        })
    })
    .await??;
    Ok(axum::Json(EvaluationDto::from(&evaluation)))
}
