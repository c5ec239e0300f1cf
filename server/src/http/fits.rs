//! Fit jobs: `POST /v1/fits`, `GET /v1/fits/{id}`, `GET /v1/fits/{id}/events`
//! (Server-Sent Events), `POST /v1/fits/{id}/cancel`.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures_util::stream::Stream;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{idempotent, rfc3339, ApiJson, Stored};
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::state::AppState;
use crate::store::{now_ms, CancelOutcome, Fit, FitStatus, NewFit};
use crate::wire::analysis::{MotionDto, TraceAnalysisDto};
use crate::wire::fit::{FamilyChoiceDto, FitResultDto};
use crate::wire::warning::{WarningCode, WarningDto};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/fits", post(create_fit))
        .route("/v1/fits/{id}", get(get_fit))
        .route("/v1/fits/{id}/events", get(fit_events))
        .route("/v1/fits/{id}/cancel", post(cancel_fit))
}

/// The seed used when a request gives none (stored with the job, so the fit
/// can be reproduced).
pub const DEFAULT_SEED: u64 = 0;

#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitOptions {
    /// Most cost evaluations (simulations). At least what reporting the families' best
    /// points takes (a 422 names that minimum: a few dozen for one family, about a hundred
    /// for `auto`). Capped at the server's budget (the fit's `warnings` then say so, code
    /// `evaluation_budget_capped`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
    pub max_evaluations: Option<u64>,
    /// Wall-clock budget in seconds, over 0. Capped at the server's budget (the
    /// fit's `warnings` then say so, code `time_budget_capped`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub time_budget_s: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FitCreate {
    /// A trace uploaded with `POST /v1/rigs/{id}/traces`.
    pub trace_id: String,
    /// Sticking limits of the same rig: the static levels are then fixed
    /// from the PD data instead of fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sticking_limits_id: Option<String>,
    /// `auto` (fit every family, pick by an information criterion; the default, as on the
    /// CLI), `coulomb`, `stiction`, `exponential` or `general`.
    #[serde(default)]
    #[schema(example = "auto", default = "auto")]
    pub family: FamilyChoiceDto,
    /// Seed of the multi-start search (default 0). Same inputs and seed, same fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options: Option<FitOptions>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FitProgressView {
    /// Search iterations so far, over every family.
    pub iterations: i64,
    /// Cost evaluations (simulations) so far, over every family.
    pub evaluations: i64,
    /// `evaluations` out of this budget (the fit's `options.max_evaluations`).
    pub max_evaluations: i64,
    /// Best cost of the current phase so far (null before its first
    /// evaluation); it only falls within a phase, and starts again with the next.
    pub best_cost: Option<f64>,
    /// Seconds since the current attempt started (to its end when finished).
    pub elapsed_s: f64,
    /// `elapsed_s` out of this budget (the fit's `options.time_budget_s`).
    pub time_budget_s: f64,
    /// What the search is doing (pipeline-defined, e.g. the family being fitted).
    pub phase: Option<String>,
    /// While queued: how many fits are claimed before this one (0 = next).
    /// Null once it runs.
    pub queue_position: Option<i64>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct EffectiveOptions {
    /// The evaluation budget the fit runs with, after the server's cap.
    pub max_evaluations: i64,
    /// The time budget the fit runs with (s), after the server's cap.
    pub time_budget_s: f64,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FitView {
    pub id: String,
    pub rig_id: String,
    pub trace_id: String,
    pub sticking_limits_id: Option<String>,
    /// The family asked for (`auto` or one family).
    #[schema(value_type = FamilyChoiceDto)]
    pub family: String,
    pub seed: u64,
    pub options: EffectiveOptions,
    pub status: FitStatus,
    pub progress: FitProgressView,
    /// How many times a worker claimed it (more than 1 after a worker died or a shutdown re-queued it).
    pub attempts: i64,
    pub cancel_requested: bool,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Why it failed or was cancelled.
    pub failure_reason: Option<String>,
    /// The model, once succeeded: `GET /v1/models/{model_id}`.
    pub model_id: Option<String>,
    /// The whole fit result once succeeded.
    pub result: Option<FitResultDto>,
    /// What in the request was not granted as asked (a budget above the
    /// server's cap), then, once succeeded, the result's own warnings.
    pub warnings: Vec<WarningDto>,
}

pub fn fit_view(f: &Fit, result: Option<FitResultDto>) -> FitView {
    let mut warnings: Vec<WarningDto> = f
        .request_warnings
        .as_deref()
        .and_then(|w| serde_json::from_str(w).ok())
        .unwrap_or_default();
    if let Some(r) = &result {
        warnings.extend(r.warnings.iter().cloned());
    }
    let status = f.status();
    let elapsed_ms = match (f.started_at_ms, f.finished_at_ms) {
        (Some(s), Some(e)) => e - s,
        (Some(s), None) if status == FitStatus::Running => now_ms() - s,
        _ => 0,
    };
    FitView {
        id: f.id.clone(),
        rig_id: f.rig_id.clone(),
        trace_id: f.trace_id.clone(),
        sticking_limits_id: f.sticking_limits_id.clone(),
        family: f.family.clone(),
        seed: f.seed_u64(),
        options: EffectiveOptions {
            max_evaluations: f.max_evaluations,
            time_budget_s: f.time_budget_ms as f64 / 1000.0,
        },
        status,
        progress: FitProgressView {
            iterations: f.iterations,
            evaluations: f.evaluations,
            max_evaluations: f.max_evaluations,
            best_cost: f.best_cost,
            elapsed_s: elapsed_ms.max(0) as f64 / 1000.0,
            time_budget_s: f.time_budget_ms as f64 / 1000.0,
            phase: f.phase.clone(),
            queue_position: None,
        },
        attempts: f.attempts,
        cancel_requested: f.cancel_requested,
        created_at: rfc3339(f.created_at_ms),
        started_at: f.started_at_ms.map(rfc3339),
        finished_at: f.finished_at_ms.map(rfc3339),
        failure_reason: f.failure.clone(),
        model_id: f.model_id.clone(),
        result,
        warnings,
    }
}

/// The view of a fit, with its place in the queue while queued.
async fn queued_view(state: &AppState, f: &Fit, result: Option<FitResultDto>) -> FitView {
    let mut v = fit_view(f, result);
    if f.status() == FitStatus::Queued {
        v.progress.queue_position = state.store.fits_ahead(f.created_at_ms, &f.id).await.ok();
    }
    v
}

pub(crate) async fn load_fit(state: &AppState, lab: &str, id: &str) -> Result<Fit, ApiError> {
    state
        .store
        .get_fit(lab, id)
        .await?
        .ok_or_else(|| ApiError::not_found("fit"))
}

async fn view_with_result(state: &AppState, f: &Fit) -> Result<FitView, ApiError> {
    let result = match &f.model_id {
        Some(m) => match state.store.get_model(&f.lab_id, m).await? {
            Some(m) => Some(super::from_json_text("fit result", &m.body)?),
            None => None,
        },
        None => None,
    };
    Ok(queued_view(state, f, result).await)
}

fn field(column: &str, message: impl Into<String>) -> ApiError {
    let message = message.into();
    ApiError::invalid_document(
        format!("{column}: {message}"),
        vec![crate::error::FieldError {
            line: None,
            column: Some(column.into()),
            message,
        }],
    )
}

#[utoipa::path(
    post, path = "/v1/fits", tag = "fits",
    request_body = FitCreate,
    params(("Idempotency-Key" = Option<String>, Header, description = "A retry with the same key and body returns the first 202; no second job is queued.", pattern = "^[!-~]([ -~]{0,253}[!-~])?$", max_length = 255)),
    responses(
        (status = 202, description = "Queued", body = FitView, headers(("Location" = String, description = "/v1/fits/{id}")), links(("GetFit" = (operation_id = "get_fit", parameters(("id" = "$response.body#/id")))), ("FitEvents" = (operation_id = "fit_events", parameters(("id" = "$response.body#/id")))), ("CancelFit" = (operation_id = "cancel_fit", parameters(("id" = "$response.body#/id")))))),
        (status = 400, description = "Malformed JSON, or an invalid `Idempotency-Key`", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such trace or sticking limits in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "A request with this `Idempotency-Key` is still in progress", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not application/json", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown family, a rejected upload, a trace with nothing to fit (settled), datasets of different rigs, bad options", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn create_fit(
    State(state): State<AppState>,
    auth: AuthLab,
    headers: HeaderMap,
    ApiJson(req): ApiJson<FitCreate>,
) -> Result<Response, ApiError> {
    let raw = serde_json::to_vec(&req).unwrap_or_default();
    let st = state.clone();
    let lab = auth.lab_id.clone();
    let (st_stored, lab_stored) = (state.clone(), auth.lab_id.clone());
    idempotent(
        &state,
        &auth.lab_id,
        "POST /v1/fits",
        &headers,
        &[&raw],
        |id| async move {
            let trace = st
                .store
                .get_dataset(&lab, &req.trace_id)
                .await?
                .filter(|d| d.kind == "trace")
                .ok_or_else(|| ApiError::not_found("trace"))?;
            let trace = super::with_result(&st, trace).await?;
            let Some(derived) = trace.derived.as_deref() else {
                return Err(field(
                    "trace_id",
                    "that upload was rejected (invalid trace or metadata); upload a valid one",
                ));
            };
            let analysis: TraceAnalysisDto = super::from_json_text("analysis", derived)?;
            if analysis.motion == MotionDto::Settled {
                return Err(field(
                    "trace_id",
                    "the trace's analysis says the motion is settled: it has no slips between \
                     sticks, so there is nothing to fit; upload a trace of the limit cycle",
                ));
            }
            if let Some(sl) = &req.sticking_limits_id {
                let d = st
                    .store
                    .get_dataset(&lab, sl)
                    .await?
                    .filter(|d| d.kind == "sticking_limits")
                    .ok_or_else(|| ApiError::not_found("sticking-limits dataset"))?;
                let d = super::with_result(&st, d).await?;
                if d.derived.is_none() {
                    return Err(field(
                        "sticking_limits_id",
                        "that upload was rejected; upload a valid table",
                    ));
                }
                if d.rig_id != trace.rig_id {
                    return Err(field(
                        "sticking_limits_id",
                        "belongs to another rig than the trace",
                    ));
                }
            }
            let opts = req.options.clone().unwrap_or_default();
            let cfg = &st.config;
            let mut warnings = Vec::new();
            let max_evaluations = match opts.max_evaluations {
                Some(0) => return Err(field("options.max_evaluations", "must be at least 1")),
                Some(n) if n > cfg.fit_max_evaluations => {
                    warnings.push(WarningDto::new(
                        WarningCode::EvaluationBudgetCapped,
                        format!(
                            "options.max_evaluations {n} is above this server's cap of {}: the fit runs with {}",
                            cfg.fit_max_evaluations, cfg.fit_max_evaluations
                        ),
                    ));
                    cfg.fit_max_evaluations
                }
                Some(n) => n,
                None => cfg.fit_max_evaluations,
            };
            // A budget that cannot report the families' best points would
            // fail when the job runs: refuse it now, naming the minimum.
            if let Ok(choice) = identify::fit::FamilyChoice::parse(req.family.as_str()) {
                let levels = if req.sticking_limits_id.is_some() {
                    // The PD levels' values do not enter the count; their
                    // uncertainty does (it is practically never zero).
                    identify::fit::StaticLevels::Fixed {
                        fs_plus_n: 1.0,
                        fs_minus_n: -1.0,
                        uncertainty_n: [1.0; 2],
                    }
                } else {
                    identify::fit::StaticLevels::Fitted
                };
                let minimum = identify::fit::minimum_evaluations(choice, &levels);
                if max_evaluations < minimum {
                    return Err(field(
                        "options.max_evaluations",
                        format!(
                            "must be at least {minimum} for family {}{}: what reporting each family's best point takes, before any search (got {max_evaluations})",
                            req.family.as_str(),
                            if req.sticking_limits_id.is_some() {
                                " with PD levels"
                            } else {
                                " with fitted levels"
                            }
                        ),
                    ));
                }
            }
            let budget_s = cfg.fit_time_budget().as_secs_f64();
            let time_budget_s = match opts.time_budget_s {
                Some(t) if !(t.is_finite() && t > 0.0) => {
                    return Err(field(
                        "options.time_budget_s",
                        "must be a positive number of seconds",
                    ))
                }
                Some(t) if t > budget_s => {
                    warnings.push(WarningDto::new(
                        WarningCode::TimeBudgetCapped,
                        format!(
                            "options.time_budget_s {t} s is above this server's cap of {budget_s} s: the fit runs with {budget_s} s"
                        ),
                    ));
                    budget_s
                }
                Some(t) => t,
                None => budget_s,
            };
            let fit = NewFit {
                id,
                lab_id: lab.clone(),
                rig_id: trace.rig_id.clone(),
                trace_id: trace.id.clone(),
                sticking_limits_id: req.sticking_limits_id.clone(),
                family: req.family.as_str().to_string(),
                seed: req.seed.unwrap_or(DEFAULT_SEED),
                max_evaluations: max_evaluations.min(i64::MAX as u64) as i64,
                time_budget_ms: ((time_budget_s * 1000.0).ceil() as i64).max(1),
                created_at_ms: now_ms(),
                request_warnings: (!warnings.is_empty())
                    .then(|| serde_json::to_string(&warnings).unwrap_or_default()),
            };
            st.store.insert_fit(&fit).await?;
            st.wake.notify_one();
            let stored = load_fit(&st, &lab, &fit.id).await?;
            Ok(Stored {
                status: StatusCode::ACCEPTED,
                body: serde_json::to_value(queued_view(&st, &stored, None).await)
                    .unwrap_or_default(),
                location: Some(format!("/v1/fits/{}", fit.id)),
            })
        },
        move |id| {
            let (st, lab) = (st_stored.clone(), lab_stored.clone());
            async move {
                // The fit as it is now: it may have run since it was queued.
                let location = format!("/v1/fits/{id}");
                let read = get_fit(State(st), AuthLab { lab_id: lab }, Path(id)).await;
                super::answer_for_stored(StatusCode::ACCEPTED, location, read.map(|j| j.0))
            }
        },
    )
    .await
}

#[utoipa::path(
    get, path = "/v1/fits/{id}", tag = "fits",
    params(("id" = String, Path, description = "Fit id")),
    responses(
        (status = 200, description = "Status, progress, and the result or the failure reason", body = FitView, links(("GetModel" = (operation_id = "get_model", parameters(("id" = "$response.body#/model_id")))))),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_fit(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Json<FitView>, ApiError> {
    let f = load_fit(&state, &auth.lab_id, &id).await?;
    Ok(Json(view_with_result(&state, &f).await?))
}

#[utoipa::path(
    post, path = "/v1/fits/{id}/cancel", tag = "fits",
    params(("id" = String, Path, description = "Fit id")),
    responses(
        (status = 202, description = "Cancel requested: a queued fit is cancelled at once; a running one stops at its next poll of the flag", body = FitView),
        (status = 200, description = "Already finished: nothing changed", body = FitView),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn cancel_fit(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    match state.store.request_cancel(&auth.lab_id, &id).await? {
        CancelOutcome::NotFound => Err(ApiError::not_found("fit")),
        CancelOutcome::CancelledNow(f) => {
            Ok((StatusCode::ACCEPTED, Json(fit_view(&f, None))).into_response())
        }
        CancelOutcome::Requested(f) => {
            // Running here: flip the flag now. Running elsewhere: its heartbeat sees the request.
            state.registry.cancel(&f.id);
            Ok((StatusCode::ACCEPTED, Json(fit_view(&f, None))).into_response())
        }
        CancelOutcome::AlreadyFinished(f) => {
            Ok((StatusCode::OK, Json(view_with_result(&state, &f).await?)).into_response())
        }
    }
}

/// One Server-Sent Event of `GET /v1/fits/{id}/events`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FitEvent {
    pub event: FitEventKind,
    /// Its sequence number in the stream, from 1.
    pub id: String,
    /// JSON text: a `FitProgressView` for `progress`, a `FitView` for `status`.
    #[schema(content_media_type = "application/json")]
    pub data: String,
}

/// What a fit event reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FitEventKind {
    /// The search's progress changed (data: `FitProgressView`).
    Progress,
    /// The fit's status changed (data: `FitView`); the last event of the stream
    /// when the status is final.
    Status,
}

/// How often the event stream looks at the job.
const EVENT_POLL: Duration = Duration::from_millis(200);

#[utoipa::path(
    get, path = "/v1/fits/{id}/events", tag = "fits",
    params(("id" = String, Path, description = "Fit id")),
    responses(
        (status = 200, description = "`text/event-stream`. Events: `status` (data: the FitView, on every status change), `progress` (data: FitProgressView, when it changes). The stream ends after the `status` event of a final status (succeeded, failed, cancelled).", content_type = "text/event-stream", body = FitEvent),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit in this lab", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn fit_events(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let first = load_fit(&state, &auth.lab_id, &id).await?;
    struct S {
        state: AppState,
        lab: String,
        id: String,
        pending: Option<Fit>,
        last_status: Option<String>,
        last_progress: Option<(i64, i64, Option<u64>, Option<String>)>,
        seq: u64,
        done: bool,
        queue: std::collections::VecDeque<Event>,
    }
    let s = S {
        state,
        lab: auth.lab_id,
        id,
        pending: Some(first),
        last_status: None,
        last_progress: None,
        seq: 0,
        done: false,
        queue: Default::default(),
    };
    let stream = futures_util::stream::unfold(s, |mut s| async move {
        loop {
            if let Some(ev) = s.queue.pop_front() {
                return Some((Ok(ev), s));
            }
            if s.done {
                return None;
            }
            let fit = match s.pending.take() {
                Some(f) => f,
                None => {
                    let mut shutdown = s.state.shutdown.clone();
                    if *shutdown.borrow() {
                        return None;
                    }
                    tokio::select! {
                        _ = tokio::time::sleep(EVENT_POLL) => {}
                        _ = shutdown.changed() => return None,
                    }
                    match s.state.store.get_fit(&s.lab, &s.id).await {
                        Ok(Some(f)) => f,
                        _ => return None,
                    }
                }
            };
            let key = (
                fit.iterations,
                fit.evaluations,
                fit.best_cost.map(f64::to_bits),
                fit.phase.clone(),
            );
            if fit.status() == FitStatus::Running && s.last_progress.as_ref() != Some(&key) {
                s.last_progress = Some(key);
                let p = fit_view(&fit, None).progress;
                s.seq += 1;
                s.queue.push_back(
                    Event::default()
                        .event("progress")
                        .id(s.seq.to_string())
                        .data(serde_json::to_string(&p).unwrap_or_default()),
                );
            }
            if s.last_status.as_deref() != Some(fit.status.as_str()) {
                s.last_status = Some(fit.status.clone());
                let view = if fit.status().is_terminal() {
                    s.done = true;
                    view_with_result(&s.state, &fit)
                        .await
                        .unwrap_or_else(|_| fit_view(&fit, None))
                } else {
                    queued_view(&s.state, &fit, None).await
                };
                s.seq += 1;
                s.queue.push_back(
                    Event::default()
                        .event("status")
                        .id(s.seq.to_string())
                        .data(serde_json::to_string(&view).unwrap_or_default()),
                );
            }
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}
