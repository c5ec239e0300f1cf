//! Lists, newest first, a page at a time: a rig's traces and sticking-limit
//! tables (`GET /v1/rigs/{id}/traces`, `GET /v1/rigs/{id}/sticking-limits`)
//! and a lab's fits (`GET /v1/fits`). A page ends with the cursor of the
//! next one (`next`), which `before` takes; the cursor is the last row's
//! creation time and id, so rows added meanwhile do not shift the pages.

use axum::extract::{Path, Query, State};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::fits::{fit_view, FitView};
use super::{lab_rig, rfc3339};
use crate::auth::AuthLab;
use crate::error::{ApiError, FieldError, Problem};
use crate::state::AppState;
use crate::store::{Cursor, UploadRow};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/rigs/{id}/traces", get(list_traces))
        .route("/v1/rigs/{id}/sticking-limits", get(list_sticking_limits))
        .route("/v1/fits", get(list_fits))
}

/// Rows per page when the request does not say.
pub const DEFAULT_LIMIT: i64 = 50;
/// Most rows per page.
pub const MAX_LIMIT: i64 = 200;

/// The page asked for.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PageQuery {
    /// Rows per page, 1-200 (default 50).
    #[param(minimum = 1, maximum = 200)]
    pub limit: Option<i64>,
    /// The `next` of the previous page; omitted: the newest rows.
    pub before: Option<String>,
}

fn page_error(column: &str, message: &str) -> ApiError {
    ApiError::invalid_document(
        format!("{column}: {message}"),
        vec![FieldError {
            line: None,
            column: Some(column.into()),
            message: message.into(),
        }],
    )
}

impl PageQuery {
    fn limit(&self) -> Result<i64, ApiError> {
        match self.limit {
            None => Ok(DEFAULT_LIMIT),
            Some(n) if (1..=MAX_LIMIT).contains(&n) => Ok(n),
            Some(_) => Err(page_error("limit", "must be 1-200")),
        }
    }

    fn cursor(&self) -> Result<Cursor, ApiError> {
        let Some(b) = &self.before else {
            return Ok(Cursor::start());
        };
        let bad = || page_error("before", "not a cursor: pass the `next` of a page");
        let (ms, id) = b.split_once('.').ok_or_else(bad)?;
        let created_at_ms = ms.parse().map_err(|_| bad())?;
        Ok(Cursor {
            created_at_ms,
            id: id.to_string(),
        })
    }
}

fn next_cursor(len: usize, limit: i64, last: Option<(i64, &str)>) -> Option<String> {
    // A full page may have more after it; a short one is the last.
    (len as i64 == limit)
        .then_some(last)
        .flatten()
        .map(|(ms, id)| format!("{ms}.{id}"))
}

/// Whether an upload was accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum UploadStatus {
    /// Its estimate or analysis is stored: `GET` it by id.
    Accepted,
    /// It was rejected: `GET` it by id for the reason.
    Rejected,
    /// Stored, its result not yet (it is computed on the next read).
    Pending,
}

/// One upload in a list.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct UploadSummary {
    pub id: String,
    pub rig_id: String,
    pub created_at: String,
    pub status: UploadStatus,
}

/// A page of a rig's uploads, newest first.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct UploadPage {
    pub items: Vec<UploadSummary>,
    /// Pass as `before` for the next page; null on the last page.
    pub next: Option<String>,
}

/// A page of a lab's fits, newest first (without their results: `GET
/// /v1/fits/{id}` has them).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FitPage {
    pub items: Vec<FitView>,
    /// Pass as `before` for the next page; null on the last page.
    pub next: Option<String>,
}

async fn uploads(
    state: &AppState,
    lab: &str,
    rig_id: &str,
    kind: &str,
    q: &PageQuery,
) -> Result<UploadPage, ApiError> {
    let (limit, cursor) = (q.limit()?, q.cursor()?);
    lab_rig(state, lab, rig_id).await?;
    let rows: Vec<UploadRow> = state
        .store
        .list_datasets(lab, rig_id, kind, &cursor, limit)
        .await?;
    let next = next_cursor(
        rows.len(),
        limit,
        rows.last().map(|r| (r.created_at_ms, r.id.as_str())),
    );
    let items = rows
        .into_iter()
        .map(|r| UploadSummary {
            status: match (r.accepted, r.rejected) {
                (true, _) => UploadStatus::Accepted,
                (false, true) => UploadStatus::Rejected,
                (false, false) => UploadStatus::Pending,
            },
            id: r.id,
            rig_id: r.rig_id,
            created_at: rfc3339(r.created_at_ms),
        })
        .collect();
    Ok(UploadPage { items, next })
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}/traces", tag = "uploads",
    params(("id" = String, Path, description = "Rig id"), PageQuery),
    responses(
        (status = 200, description = "The rig's traces, newest first", body = UploadPage),
        (status = 400, description = "A query that does not parse (`limit` not an integer, an unknown parameter)", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad `limit` or `before`", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn list_traces(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
    Query(q): Query<PageQuery>,
) -> Result<Json<UploadPage>, ApiError> {
    Ok(Json(uploads(&state, &auth.lab_id, &id, "trace", &q).await?))
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}/sticking-limits", tag = "uploads",
    params(("id" = String, Path, description = "Rig id"), PageQuery),
    responses(
        (status = 200, description = "The rig's sticking-limit tables, newest first", body = UploadPage),
        (status = 400, description = "A query that does not parse (`limit` not an integer, an unknown parameter)", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad `limit` or `before`", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn list_sticking_limits(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
    Query(q): Query<PageQuery>,
) -> Result<Json<UploadPage>, ApiError> {
    Ok(Json(
        uploads(&state, &auth.lab_id, &id, "sticking_limits", &q).await?,
    ))
}

#[utoipa::path(
    get, path = "/v1/fits", tag = "fits",
    params(PageQuery),
    responses(
        (status = 200, description = "The lab's fits, newest first, without their results", body = FitPage),
        (status = 400, description = "A query that does not parse (`limit` not an integer, an unknown parameter)", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad `limit` or `before`", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn list_fits(
    State(state): State<AppState>,
    auth: AuthLab,
    Query(q): Query<PageQuery>,
) -> Result<Json<FitPage>, ApiError> {
    let (limit, cursor) = (q.limit()?, q.cursor()?);
    let rows = state.store.list_fits(&auth.lab_id, &cursor, limit).await?;
    let next = next_cursor(
        rows.len(),
        limit,
        rows.last().map(|f| (f.created_at_ms, f.id.as_str())),
    );
    let items = rows.iter().map(|f| fit_view(f, None)).collect();
    Ok(Json(FitPage { items, next }))
}
