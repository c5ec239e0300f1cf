//! HTTP resources, one `router()` per resource, and what they share:
//! the JSON extractor whose rejections are problem documents, CSV bodies,
//! idempotent replays and timestamps.

pub mod fits;
pub mod lists;
pub mod models;
pub mod ops;
pub mod plots;
pub mod rigs;
pub mod sticking_limits;
pub mod traces;
pub mod web;

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::FromRequest;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use crate::error::{ApiError, FieldError};
use crate::state::{AppState, KnownRig};
use crate::store::{IdempotencyReservation, Rig};

/// A JSON request body, read through its type: a malformed document is a
/// 400 and one that does not fit the type a 422 whose `errors` name the
/// field (`controller.kp`); not `application/json`: 415.
#[derive(Debug)]
pub struct ApiJson<T>(pub T);

impl<T, S> FromRequest<S> for ApiJson<T>
where
    T: serde::de::DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: axum::extract::Request, state: &S) -> Result<Self, ApiError> {
        let is_json = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .and_then(|ct| ct.split(';').next())
            .map(|e| {
                let e = e.trim().to_ascii_lowercase();
                e == "application/json" || (e.starts_with("application/") && e.ends_with("+json"))
            })
            .unwrap_or(false);
        if !is_json {
            return Err(ApiError::unsupported_media_type(
                "expected `Content-Type: application/json`",
            ));
        }
        let body = Bytes::from_request(req, state).await?;
        json_body(&body).map(ApiJson)
    }
}

/// Reads a JSON body as `T`; see [`ApiJson`].
pub fn json_body<T: serde::de::DeserializeOwned>(body: &[u8]) -> Result<T, ApiError> {
    // A byte-order mark is accepted, as in CSV bodies (RFC 8259 §8.1).
    let body = body.strip_prefix("\u{feff}".as_bytes()).unwrap_or(body);
    let mut de = serde_json::Deserializer::from_slice(body);
    let (path, inner) = match serde_path_to_error::deserialize::<_, T>(&mut de) {
        Ok(v) => match de.end() {
            Ok(()) => return Ok(v),
            Err(e) => (".".to_string(), e),
        },
        Err(e) => (e.path().to_string(), e.into_inner()),
    };
    if !inner.is_data() {
        // The same shape as every other body error: where, and what.
        let mut e = ApiError::new(
            StatusCode::BAD_REQUEST,
            "malformed-json",
            "Malformed JSON",
            format!("the body is not a JSON document: {inner}"),
        );
        let message = inner.to_string();
        e.errors = vec![FieldError {
            line: (inner.line() > 0).then_some(inner.line()),
            column: None,
            message: match message.rfind(" at line ") {
                Some(i) => message[..i].to_string(),
                None => message,
            },
        }];
        return Err(e);
    }
    let message = inner.to_string();
    let message = match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message,
    };
    let column = (path != ".").then_some(path);
    let detail = match &column {
        Some(c) => format!("field {c}: {message}"),
        None => message.clone(),
    };
    Err(ApiError::invalid_document(
        detail,
        vec![FieldError {
            line: None,
            column,
            message,
        }],
    ))
}

/// RFC 3339 (UTC, milliseconds) from ms since the epoch.
pub fn rfc3339(ms: i64) -> String {
    chrono::DateTime::<chrono::Utc>::from_timestamp_millis(ms)
        .map(|t| t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true))
        .unwrap_or_default()
}

/// A response we may have to replay byte for byte.
pub struct Stored {
    pub status: StatusCode,
    pub body: serde_json::Value,
    pub location: Option<String>,
}

impl Stored {
    /// `201 Created` with `view` as the body and the new resource's path.
    pub fn created(view: impl serde::Serialize, location: String) -> Self {
        Stored {
            status: StatusCode::CREATED,
            body: serde_json::to_value(view).unwrap_or_default(),
            location: Some(location),
        }
    }
}

impl IntoResponse for Stored {
    fn into_response(self) -> Response {
        let is_problem = self.status.is_client_error() || self.status.is_server_error();
        let mut body = self.body;
        if is_problem {
            crate::error::stamp_context(&mut body);
        }
        let mut resp = (self.status, body.to_string()).into_response();
        resp.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static(if is_problem {
                crate::error::PROBLEM_JSON
            } else {
                "application/json"
            }),
        );
        if let Some(loc) = self.location.and_then(|l| HeaderValue::from_str(&l).ok()) {
            resp.headers_mut().insert(header::LOCATION, loc);
        }
        resp
    }
}

impl From<ApiError> for Stored {
    fn from(e: ApiError) -> Self {
        Stored {
            status: e.status,
            body: serde_json::to_value(e.problem()).unwrap_or_default(),
            location: None,
        }
    }
}

pub const IDEMPOTENCY_KEY: &str = "idempotency-key";

/// The hash an idempotency record keeps of a request: its parts, each
/// prefixed with its length, through SHA-256.
pub fn request_hash(request_parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in request_parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    hex::encode(h.finalize())
}

/// The id the resource of a keyed request is created under: a function of
/// the lab, the route, the key and the request (RFC 9562 version 8, from
/// SHA-256), so that every attempt of one request targets the same row and
/// the primary key allows no second one. The resource and the key's
/// response are two commits: a request killed between them leaves its key
/// reserved and unanswered, and the retry that takes the key over must meet
/// the stored row rather than make another. Another lab cannot compute it
/// (the lab id is its own).
pub fn keyed_resource_id(lab_id: &str, route: &str, key: &str, request_hash: &str) -> String {
    let mut h = Sha256::new();
    for p in [
        "stickslip keyed resource".as_bytes(),
        lab_id.as_bytes(),
        route.as_bytes(),
        key.as_bytes(),
        request_hash.as_bytes(),
    ] {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    let mut bytes = [0u8; 16];
    bytes.copy_from_slice(&h.finalize()[..16]);
    uuid::Builder::from_custom_bytes(bytes)
        .into_uuid()
        .to_string()
}

/// What a creation answers for its resource when that is already stored
/// (`read` is the resource's own GET): the GET's view under the creation's
/// `status` and `Location`, or the rejection stored with it (a rejected
/// upload is kept); `None` when there is no such resource (a 404).
pub fn answer_for_stored<T: serde::Serialize>(
    status: StatusCode,
    location: String,
    read: Result<T, ApiError>,
) -> Result<Option<Stored>, ApiError> {
    match read {
        Ok(view) => Ok(Some(Stored {
            status,
            body: serde_json::to_value(view).unwrap_or_default(),
            location: Some(location),
        })),
        Err(e) if e.status == StatusCode::NOT_FOUND => Ok(None),
        Err(e) if e.status.is_server_error() => Err(e),
        Err(e) => Ok(Some(Stored::from(e))),
    }
}

/// Runs `f` at most once per (lab, route, `Idempotency-Key`): a retry with
/// the same key and the same request gets the first response (status, body
/// and `Location`) again; the same key with a different request is a 422;
/// a retry while the first is still in flight is a 409. Without the header,
/// `f` just runs. Server errors are not remembered, so a retry runs again.
///
/// `f` creates its resource under the id it is given; `stored` answers for
/// the resource of an id if it is already stored (see [`answer_for_stored`]).
/// A keyed request's id is [`keyed_resource_id`], the same for every attempt.
///
/// A reserved request runs in its own task, so a client that disconnects
/// does not cut it off: it finishes and its response is stored for the
/// retry. A reservation left unanswered (the process was killed) expires
/// after `--idempotency-reservation-s`, and a retry after that takes it
/// over. The killed attempt may have committed its resource before it
/// died: the retry then answers for that resource (marked replayed) instead
/// of running, and otherwise runs; should the old attempt still be running
/// and commit first, the retry's insert of the same id fails and it answers
/// for the old one's resource; the old attempt's response is not stored.
/// So one request never creates two resources, however often it is retried.
pub async fn idempotent<F, Fut, S, SFut>(
    state: &AppState,
    lab_id: &str,
    route: &str,
    headers: &HeaderMap,
    request_parts: &[&[u8]],
    f: F,
    stored: S,
) -> Result<Response, ApiError>
where
    F: FnOnce(String) -> Fut,
    Fut: std::future::Future<Output = Result<Stored, ApiError>> + Send + 'static,
    S: Fn(String) -> SFut + Send + 'static,
    SFut: std::future::Future<Output = Result<Option<Stored>, ApiError>> + Send,
{
    let Some(key) = headers.get(IDEMPOTENCY_KEY) else {
        return Ok(match f(crate::store::new_id()).await {
            Ok(s) => s.into_response(),
            Err(e) => e.into_response(),
        });
    };
    let key = key
        .to_str()
        .ok()
        .map(str::trim)
        .filter(|k| {
            !k.is_empty() && k.len() <= 255 && k.bytes().all(|b| (b' '..=b'~').contains(&b))
        })
        .ok_or_else(|| {
            ApiError::bad_request(
                "Idempotency-Key must be 1-255 printable ASCII characters (spaces inside only)",
            )
        })?
        .to_string();
    let hash = request_hash(request_parts);
    let expired_before_ms =
        crate::store::now_ms() - state.config.idempotency_reservation().as_millis() as i64;
    let replayed = |mut resp: Response| {
        resp.headers_mut()
            .insert("idempotent-replayed", HeaderValue::from_static("true"));
        resp
    };
    match state
        .store
        .reserve_idempotency_key(lab_id, route, &key, &hash, expired_before_ms)
        .await?
    {
        IdempotencyReservation::Existing(rec) => {
            if rec.request_hash != hash {
                return Err(ApiError::validation(
                    "this Idempotency-Key was already used with a different request; use a new key",
                ));
            }
            let (Some(status), Some(body)) = (rec.status_code, rec.response_body) else {
                return Err(ApiError::conflict(
                    "a request with this Idempotency-Key is still in progress; retry shortly",
                ));
            };
            let status = StatusCode::from_u16(status as u16).unwrap_or(StatusCode::OK);
            let body = serde_json::from_str(&body).unwrap_or(serde_json::Value::Null);
            Ok(replayed(
                Stored {
                    status,
                    body,
                    location: rec.location,
                }
                .into_response(),
            ))
        }
        IdempotencyReservation::Reserved(token) => {
            let id = keyed_resource_id(lab_id, route, &key, &hash);
            let work = f(id.clone());
            let store = state.store.clone();
            let (lab_id, route) = (lab_id.to_string(), route.to_string());
            let task = tokio::spawn(async move {
                let release = || store.release_idempotency_key(&lab_id, &route, &key, &token);
                // Stored by an earlier attempt that was cut off before its
                // response was (the reservation expired, or was released
                // after a server error past the commit): answered for, not
                // run again.
                let earlier = match stored(id.clone()).await {
                    Ok(s) => s,
                    Err(e) => {
                        release().await?;
                        return Err(e);
                    }
                };
                let (outcome, was_stored) = match earlier {
                    Some(s) => (s, true),
                    None => match work.await {
                        Ok(s) => (s, false),
                        Err(e) if e.status.is_server_error() => {
                            // An attempt still running may have stored the
                            // same id first: its resource is the answer.
                            match stored(id.clone()).await {
                                Ok(Some(s)) => (s, true),
                                _ => {
                                    // Not remembered: a retry runs again. Kept as an
                                    // error so that its headers (Retry-After) go out.
                                    release().await?;
                                    return Err(e);
                                }
                            }
                        }
                        Err(e) => (Stored::from(e), false),
                    },
                };
                if outcome.status.is_server_error() {
                    release().await?;
                } else if !store
                    .complete_idempotency_key(
                        &lab_id,
                        &route,
                        &key,
                        &token,
                        outcome.status.as_u16() as i64,
                        &outcome.body.to_string(),
                        outcome.location.as_deref(),
                    )
                    .await?
                {
                    tracing::warn!(
                        idempotency_key = %key,
                        "the reservation expired before the request finished; its response was not stored"
                    );
                }
                Ok::<_, ApiError>((outcome, was_stored))
            });
            let (outcome, was_stored) = task.await.map_err(ApiError::internal)??;
            let resp = outcome.into_response();
            Ok(if was_stored { replayed(resp) } else { resp })
        }
    }
}

/// Checks that the request is `text/csv` (415 otherwise).
pub fn require_csv(headers: &HeaderMap) -> Result<String, ApiError> {
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let essence = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    if essence == "text/csv" {
        // The body is read as UTF-8: a table in any other charset is refused
        // rather than misread.
        for param in ct.split(';').skip(1) {
            if let Some((name, value)) = param.split_once('=') {
                if name.trim().eq_ignore_ascii_case("charset") {
                    let value = value.trim().trim_matches('"');
                    if !(value.eq_ignore_ascii_case("utf-8") || value.eq_ignore_ascii_case("utf8"))
                    {
                        return Err(ApiError::unsupported_media_type(format!(
                            "charset `{}` is not accepted: send the table as UTF-8 (`Content-Type: text/csv; charset=utf-8`)",
                            crate::error::cut(value, 100)
                        )));
                    }
                }
            }
        }
        Ok(ct)
    } else if ct.is_empty() {
        Err(ApiError::unsupported_media_type(
            "expected `Content-Type: text/csv`; none was given",
        ))
    } else {
        Err(ApiError::unsupported_media_type(format!(
            "expected `Content-Type: text/csv`, got `{ct}`"
        )))
    }
}

/// Counts the data rows of a CSV text cheaply (non-blank lines after the
/// header), so that an oversized upload is refused before parsing.
pub fn count_data_rows(body: &[u8]) -> usize {
    body.split(|&b| b == b'\n')
        .filter(|line| line.iter().any(|b| !b.is_ascii_whitespace()))
        .count()
        .saturating_sub(1)
}

/// 413 when an upload has more rows than allowed.
pub fn check_rows(body: &Bytes, max_rows: usize) -> Result<usize, ApiError> {
    let rows = count_data_rows(body);
    if rows > max_rows {
        return Err(ApiError::too_large(format!(
            "the upload has {rows} data rows; at most {max_rows} are accepted (STICKSLIP_MAX_ROWS)"
        )));
    }
    Ok(rows)
}

pub fn wire_field_error(e: &crate::wire::WireError) -> FieldError {
    FieldError {
        line: e.line(),
        column: e.column().map(str::to_string),
        message: e.message().to_string(),
    }
}

/// 404 unless the rig exists and belongs to the lab.
pub async fn lab_rig(
    state: &AppState,
    lab_id: &str,
    rig_id: &str,
) -> Result<Arc<KnownRig>, ApiError> {
    // Rig ids are primary keys, so a cached rig of another lab means this
    // lab has no rig of that id: the same 404 the filtered read gives.
    if let Some(rig) = state.rigs.get(rig_id) {
        return if rig.lab_id == lab_id {
            Ok(rig)
        } else {
            Err(ApiError::not_found("rig"))
        };
    }
    let row = state
        .store
        .get_rig(lab_id, rig_id)
        .await?
        .ok_or_else(|| ApiError::not_found("rig"))?;
    let rig = Arc::new(known_rig(row)?);
    state.rigs.put(rig.clone());
    Ok(rig)
}

/// A stored rig row, read (a row that does not read is a server fault).
pub fn known_rig(row: Rig) -> Result<KnownRig, ApiError> {
    let id = row.id.clone();
    KnownRig::try_from(row)
        .map_err(|e| ApiError::internal(format!("the stored defaults of rig {id}: {e}")))
}

/// How long an upload waits for its derivation before it commits the raw
/// row on its own. Within it, the raw row and its result go to the store in
/// one call (each store call is a hand-off to the database's thread and
/// back, which under load costs more than the statements); past it, the
/// raw row is committed at once and the result follows when ready, so a
/// large upload whose analysis takes seconds is not left unstored for that
/// long. Every upload of normal size derives well within it, even at
/// hundreds of uploads a second on two cores.
const DERIVE_WAIT: std::time::Duration = std::time::Duration::from_millis(200);

/// Stores an upload and what `derive` makes of it: the result's JSON (from
/// `to_json`) or, when it fails validation, its problem document (the
/// upload is kept either way). An `Err` of `derive` itself (the analysis
/// thread failed) stores the raw row alone. The raw row is always committed
/// before, or together with, anything derived from it.
pub async fn store_upload<T>(
    state: &AppState,
    raw: &crate::store::NewDataset,
    derive: impl std::future::Future<Output = Result<Result<T, ApiError>, ApiError>>,
    to_json: impl FnOnce(&T) -> String,
) -> Result<Result<T, ApiError>, ApiError> {
    let result_texts = |outcome: &Result<T, ApiError>| match outcome {
        Ok(v) => (Some(to_json(v)), None),
        Err(e) => (
            None,
            Some(serde_json::to_string(&e.problem()).unwrap_or_default()),
        ),
    };
    let mut derive = std::pin::pin!(derive);
    match tokio::time::timeout(DERIVE_WAIT, &mut derive).await {
        Ok(Ok(outcome)) => {
            let (derived, error) = result_texts(&outcome);
            state
                .store
                .insert_dataset_with_result(raw, derived.as_deref(), error.as_deref())
                .await?;
            Ok(outcome)
        }
        Ok(Err(e)) => {
            state.store.insert_dataset(raw).await?;
            Err(e)
        }
        Err(_) => {
            let (inserted, derived) = tokio::join!(state.store.insert_dataset(raw), derive);
            inserted?;
            let outcome = derived?;
            let (derived, error) = result_texts(&outcome);
            state
                .store
                .set_dataset_result(&raw.id, derived.as_deref(), error.as_deref())
                .await?;
            Ok(outcome)
        }
    }
}

/// A stored upload with its result. A raw row without one (the process died
/// between the raw row's commit and its result's) gets it recomputed from
/// the stored input, here and now, and stored: an upload is never answered
/// as rejected for want of a result.
pub async fn with_result(
    state: &AppState,
    mut d: crate::store::Dataset,
) -> Result<crate::store::Dataset, ApiError> {
    if d.derived.is_some() || d.error.is_some() {
        return Ok(d);
    }
    let outcome = match d.kind.as_str() {
        "sticking_limits" => {
            let body = d.raw_body.clone();
            blocking(move || sticking_limits::derive_from_body(&body).map(|e| to_json_text(&e)))
                .await?
        }
        _ => {
            let rig = lab_rig(state, &d.lab_id, &d.rig_id).await?;
            let (stored, max_rows) = (d.clone(), state.config.max_rows);
            blocking(move || traces::rederive(&stored, &rig.defaults, max_rows)).await?
        }
    };
    match outcome {
        Ok(text) => d.derived = Some(text),
        Err(e) => d.error = Some(serde_json::to_string(&e.problem()).unwrap_or_default()),
    }
    tracing::warn!(dataset_id = %d.id, "an upload had no stored result; recomputed it from its input");
    state
        .store
        .set_dataset_result(&d.id, d.derived.as_deref(), d.error.as_deref())
        .await?;
    Ok(d)
}

/// Uploads younger than this are left to the request that stored them (it
/// may still be computing the result, on this instance or another).
const SWEEP_MIN_AGE_MS: i64 = 60_000;
/// At most this many rows per start: a backlog larger than that is finished
/// by later starts or on read (`with_result`), never by delaying this one.
const SWEEP_LIMIT: i64 = 1_000;

/// The start-up sweep: gives every raw upload left without a result by a
/// crash its result, recomputed from the stored input, so that lists show
/// it accepted or rejected rather than neither. Run off the start's path;
/// a failure is logged, and reading the upload still recomputes it.
pub async fn sweep_missing_results(state: AppState) {
    let before = crate::store::now_ms() - SWEEP_MIN_AGE_MS;
    let rows = match state
        .store
        .datasets_without_result(before, SWEEP_LIMIT)
        .await
    {
        Ok(rows) => rows,
        Err(e) => {
            tracing::warn!(error = %e, "sweep for uploads without a result failed");
            return;
        }
    };
    for (lab_id, id) in rows {
        let d = match state.store.get_dataset(&lab_id, &id).await {
            Ok(Some(d)) => d,
            Ok(None) => continue,
            Err(e) => {
                tracing::warn!(dataset_id = %id, error = %e, "sweep: cannot read an upload");
                continue;
            }
        };
        if let Err(e) = with_result(&state, d).await {
            tracing::warn!(dataset_id = %id, error = %e.detail, "sweep: cannot recompute an upload");
        }
    }
}

/// The 422 for a stored upload that was rejected, with the located errors
/// of its rejection when they were stored.
pub fn rejected(stored_problem: Option<&str>) -> ApiError {
    #[derive(serde::Deserialize)]
    struct StoredProblem {
        #[serde(default)]
        errors: Vec<FieldError>,
    }
    let errors = stored_problem
        .and_then(|p| serde_json::from_str::<StoredProblem>(p).ok())
        .map(|p| p.errors)
        .unwrap_or_default();
    ApiError::invalid_upload(
        "this upload was rejected when it arrived; its raw body is kept",
        errors,
    )
}

/// A derived document as stored.
pub fn to_json_text(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).expect("plain data serializes")
}

/// A stored derived document, read back (one that does not read is a
/// server fault: it was written by this service).
pub fn from_json_text<T: serde::de::DeserializeOwned>(
    what: &str,
    text: &str,
) -> Result<T, ApiError> {
    serde_json::from_str(text).map_err(|e| ApiError::internal(format!("the stored {what}: {e}")))
}

/// Runs CPU work (parsing, analysis) off the async runtime.
pub async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(ApiError::internal)
}

#[cfg(test)]
mod tests {
    #[test]
    fn counts_data_rows_skipping_blank_lines() {
        assert_eq!(super::count_data_rows(b""), 0);
        assert_eq!(super::count_data_rows(b"t,x,u\n"), 0);
        assert_eq!(super::count_data_rows(b"t,x,u\r\n0,0,0\r\n\r\n 1,0,0"), 2);
        assert_eq!(super::count_data_rows(b"\n\nt,x,u\n0,0,0\n  \n"), 1);
    }
}
