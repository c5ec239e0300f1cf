//! One error type for the HTTP API, rendered as RFC 9457
//! `application/problem+json`.
//!
//! Every 4xx and 5xx the service sends is a problem document: handlers return
//! [`ApiError`]; extractor rejections convert into it; and
//! [`problem_middleware`] rewrites whatever else (axum's own 404/405/413, a
//! caught panic) into one, adding `instance` (the request path) and the
//! request id.

use axum::extract::rejection::{BytesRejection, JsonRejection, PathRejection, QueryRejection};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

pub const PROBLEM_JSON: &str = "application/problem+json";

/// The longest `detail` or error `message` a problem document carries; a
/// longer one (it echoes a huge value) keeps its start and its end.
pub const MAX_DETAIL_BYTES: usize = 600;

/// What the renderer of a problem needs to know of the request it answers.
#[derive(Debug, Clone)]
pub struct RequestContext {
    /// The request path (the problem's `instance`).
    pub instance: String,
    pub request_id: Option<String>,
}

tokio::task_local! {
    /// Set by [`problem_middleware`] around the request's handling, so that a
    /// problem is rendered once, complete, where it is made.
    static REQUEST: RequestContext;
}

/// The context of the request being handled, if any.
pub fn request_context() -> Option<RequestContext> {
    REQUEST.try_with(|c| c.clone()).ok()
}

/// `text` cut to at most about `max` bytes: its start and its end, with what
/// was left out said in the middle.
pub fn cut(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_string();
    }
    let half = max / 2;
    let mut head = half;
    while !text.is_char_boundary(head) {
        head -= 1;
    }
    let mut tail = text.len() - half;
    while !text.is_char_boundary(tail) {
        tail += 1;
    }
    format!(
        "{} [... {} bytes left out ...] {}",
        &text[..head],
        tail - head,
        &text[tail..]
    )
}

/// Stamps `instance` and `request_id` of the current request on a problem
/// document that lacks them.
pub fn stamp_context(value: &mut serde_json::Value) {
    let (Some(ctx), Some(obj)) = (request_context(), value.as_object_mut()) else {
        return;
    };
    obj.entry("instance")
        .or_insert_with(|| serde_json::Value::String(ctx.instance));
    if let Some(id) = ctx.request_id {
        obj.entry("request_id")
            .or_insert(serde_json::Value::String(id));
    }
}

/// One located problem in an uploaded document.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, ToSchema)]
pub struct FieldError {
    /// 1-based line of the CSV (the header is line 1), when known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    /// The column (or JSON field) at fault, when known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub column: Option<String>,
    pub message: String,
}

/// An RFC 9457 problem document.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Problem {
    /// A URI reference naming the problem type (`/problems/<slug>`).
    #[serde(rename = "type")]
    pub type_: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// The request path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instance: Option<String>,
    /// The `x-request-id` of the request, to find it in the logs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// Located problems in an upload (CSV row and column, JSON field).
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub errors: Vec<FieldError>,
}

#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub slug: &'static str,
    pub title: &'static str,
    pub detail: String,
    pub errors: Vec<FieldError>,
    pub www_authenticate: Option<&'static str>,
    /// Seconds for `Retry-After` (a 503).
    pub retry_after_s: Option<u32>,
}

impl ApiError {
    pub fn new(
        status: StatusCode,
        slug: &'static str,
        title: &'static str,
        detail: impl Into<String>,
    ) -> Self {
        ApiError {
            status,
            slug,
            title,
            detail: detail.into(),
            errors: Vec::new(),
            www_authenticate: None,
            retry_after_s: None,
        }
    }
    pub fn not_found(what: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not-found",
            "Not Found",
            format!("no such {what}"),
        )
    }
    pub fn unauthorized(detail: impl Into<String>, invalid_token: bool) -> Self {
        let mut e = Self::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "Unauthorized",
            detail,
        );
        e.www_authenticate = Some(if invalid_token {
            r#"Bearer realm="stickslip", error="invalid_token""#
        } else {
            r#"Bearer realm="stickslip""#
        });
        e
    }
    pub fn validation(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "validation",
            "Unprocessable Content",
            detail,
        )
    }
    pub fn invalid_upload(detail: impl Into<String>, errors: Vec<FieldError>) -> Self {
        let mut e = Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-upload",
            "Invalid upload",
            detail,
        );
        e.errors = errors;
        e
    }
    /// A JSON request body that does not fit its document (a field missing,
    /// unknown, of the wrong type or out of range): `errors` name the field
    /// by its path, as they name a CSV's line and column.
    pub fn invalid_document(detail: impl Into<String>, errors: Vec<FieldError>) -> Self {
        let mut e = Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-document",
            "Invalid document",
            detail,
        );
        e.errors = errors;
        e
    }
    pub fn unsupported_media_type(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            "Unsupported Media Type",
            detail,
        )
    }
    pub fn too_large(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too-large",
            "Content Too Large",
            detail,
        )
    }
    pub fn conflict(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "conflict", "Conflict", detail)
    }
    pub fn bad_request(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::BAD_REQUEST,
            "bad-request",
            "Bad Request",
            detail,
        )
    }
    pub fn unavailable(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable",
            "Service Unavailable",
            detail,
        )
    }
    pub fn internal(err: impl std::fmt::Display) -> Self {
        tracing::error!(error = %err, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal Server Error",
            "internal error; see the server log",
        )
    }

    pub fn problem(&self) -> Problem {
        Problem {
            type_: format!("/problems/{}", self.slug),
            title: self.title.to_string(),
            status: self.status.as_u16(),
            detail: cut(&self.detail, MAX_DETAIL_BYTES),
            instance: None,
            request_id: None,
            errors: self
                .errors
                .iter()
                .take(100)
                .map(|e| FieldError {
                    line: e.line,
                    column: e.column.as_deref().map(|c| cut(c, 200)),
                    message: cut(&e.message, MAX_DETAIL_BYTES),
                })
                .collect(),
        }
    }

    /// The problem document of the request being handled: with its
    /// `instance` and `request_id`.
    pub fn problem_here(&self) -> Problem {
        let mut p = self.problem();
        if let Some(ctx) = request_context() {
            p.instance = Some(ctx.instance);
            p.request_id = ctx.request_id;
        }
        p
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}: {}",
            self.status.as_u16(),
            self.title,
            self.detail
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self.problem_here()).unwrap_or_default();
        let mut resp = (self.status, body).into_response();
        resp.headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if let Some(w) = self.www_authenticate {
            resp.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static(w));
        }
        if let Some(s) = self.retry_after_s {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        resp
    }
}

/// Whether a database error means the database cannot be reached or used
/// just now (down, restarting, out of connections, locked), rather than a
/// fault of the statement.
pub fn is_outage(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_)
        | sqlx::Error::Tls(_)
        | sqlx::Error::PoolTimedOut
        | sqlx::Error::PoolClosed
        | sqlx::Error::WorkerCrashed => true,
        sqlx::Error::Database(d) => {
            let code = d.code().unwrap_or_default();
            // PostgreSQL: connection exceptions (08), login refused (28),
            // too many connections (53300), shutting down (57P0x).
            // SQLite: busy (5), locked (6), I/O error (10), full (13), can't open (14),
            // with their extended codes (low byte).
            match code.parse::<i64>() {
                Ok(n) if d.kind() == sqlx::error::ErrorKind::Other && code.len() < 5 => {
                    matches!(n & 0xff, 5 | 6 | 10 | 13 | 14)
                }
                _ => {
                    code.starts_with("08")
                        || code.starts_with("28")
                        || code == "53300"
                        || code.starts_with("57P")
                }
            }
        }
        _ => false,
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        if is_outage(&e) {
            tracing::error!(error = %e, "database unavailable");
            let mut a = ApiError::unavailable("the database is unavailable; retry later");
            a.retry_after_s = Some(RETRY_AFTER_S);
            return a;
        }
        ApiError::internal(format!("database: {e}"))
    }
}

/// `Retry-After` of a 503 for a database outage, in seconds.
pub const RETRY_AFTER_S: u32 = 5;

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        match r {
            JsonRejection::MissingJsonContentType(_) => {
                ApiError::unsupported_media_type("expected `Content-Type: application/json`")
            }
            JsonRejection::JsonSyntaxError(e) => ApiError::new(
                StatusCode::BAD_REQUEST,
                "malformed-json",
                "Malformed JSON",
                e.body_text(),
            ),
            JsonRejection::JsonDataError(e) => {
                // The same shape as `http::json_body`'s: the field in `errors`,
                // without axum's preamble.
                let text = e.body_text();
                let text = text
                    .strip_prefix("Failed to deserialize the JSON body into the target type: ")
                    .unwrap_or(&text);
                let (column, message) = match text.split_once(": ") {
                    Some((path, m)) if !path.contains(' ') => (Some(path.to_string()), m),
                    _ => (None, text),
                };
                ApiError::invalid_document(
                    text.to_string(),
                    vec![FieldError {
                        line: None,
                        column,
                        message: message.to_string(),
                    }],
                )
            }
            JsonRejection::BytesRejection(b) => b.into(),
            other => ApiError::new(
                other.status(),
                "bad-request",
                "Bad Request",
                other.body_text(),
            ),
        }
    }
}

/// The request body did not arrive in time.
#[derive(Debug, Clone, Copy)]
pub struct BodyTimeout(pub std::time::Duration);

impl std::fmt::Display for BodyTimeout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the request body did not arrive within {} s",
            self.0.as_secs_f64()
        )
    }
}

impl std::error::Error for BodyTimeout {}

/// The body timeout in an error's chain of sources, if it is there.
fn body_timeout(e: &(dyn std::error::Error + 'static)) -> Option<BodyTimeout> {
    let mut cur = Some(e);
    while let Some(e) = cur {
        if let Some(t) = e.downcast_ref::<BodyTimeout>() {
            return Some(*t);
        }
        cur = e.source();
    }
    None
}

impl From<BytesRejection> for ApiError {
    fn from(r: BytesRejection) -> Self {
        if let Some(t) = body_timeout(&r) {
            return ApiError::new(
                StatusCode::REQUEST_TIMEOUT,
                "timeout",
                "Request Timeout",
                format!("{t} (STICKSLIP_BODY_READ_TIMEOUT_S)"),
            );
        }
        if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::too_large(format!("the body exceeds the limit: {}", r.body_text()))
        } else {
            ApiError::new(r.status(), "bad-request", "Bad Request", r.body_text())
        }
    }
}

impl From<PathRejection> for ApiError {
    fn from(r: PathRejection) -> Self {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "not-found",
            "Not Found",
            r.body_text(),
        )
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        ApiError::bad_request(r.body_text())
    }
}

fn title_for(status: StatusCode) -> (&'static str, &'static str) {
    match status.as_u16() {
        400 => ("bad-request", "Bad Request"),
        401 => ("unauthorized", "Unauthorized"),
        404 => ("not-found", "Not Found"),
        405 => ("method-not-allowed", "Method Not Allowed"),
        408 => ("timeout", "Request Timeout"),
        409 => ("conflict", "Conflict"),
        413 => ("too-large", "Content Too Large"),
        415 => ("unsupported-media-type", "Unsupported Media Type"),
        422 => ("validation", "Unprocessable Content"),
        429 => ("too-many-requests", "Too Many Requests"),
        503 => ("unavailable", "Service Unavailable"),
        s if s >= 500 => ("internal", "Internal Server Error"),
        _ => ("client-error", "Client Error"),
    }
}

/// Makes every error response a problem document. The request's path and
/// id are put where the renderers read them ([`request_context`]), so that
/// a problem made by a handler or an extractor is complete as rendered and
/// passes through untouched; only an error response that is not a problem
/// document (axum's own 404/405, a caught panic) is rendered here.
pub async fn problem_middleware(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let ctx = RequestContext {
        instance: req.uri().path().to_string(),
        request_id: req
            .headers()
            .get("x-request-id")
            .and_then(|v| v.to_str().ok())
            .map(str::to_string),
    };
    let resp = REQUEST.scope(ctx.clone(), next.run(req)).await;
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_problem = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .map(|v| v.as_bytes().starts_with(PROBLEM_JSON.as_bytes()))
        .unwrap_or(false);
    if is_problem {
        return resp;
    }
    let (mut parts, body) = resp.into_parts();
    // These bodies are short texts; a long one is cut anyway.
    let bytes = axum::body::to_bytes(body, 64 * 1024)
        .await
        .unwrap_or_default();
    let (slug, title) = title_for(status);
    let text = String::from_utf8_lossy(&bytes).trim().to_string();
    let path = &ctx.instance;
    let detail = if text.is_empty() {
        match status.as_u16() {
            404 => format!("no route for {path}"),
            405 => format!("method not allowed on {path}"),
            _ => title.to_string(),
        }
    } else {
        text
    };
    let mut problem = ApiError::new(status, slug, title, detail).problem();
    problem.instance = Some(ctx.instance);
    problem.request_id = ctx.request_id;
    let body = serde_json::to_vec(&problem).unwrap_or_default();
    parts
        .headers
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
    parts.headers.remove(header::CONTENT_LENGTH);
    Response::from_parts(parts, axum::body::Body::from(body))
}
