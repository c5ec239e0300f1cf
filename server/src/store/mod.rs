//! Persistence: one async [`Store`] trait, two backends.
//!
//! - [`sqlite::SqliteStore`]: the default, a file in the working directory
//!   (WAL journal, `synchronous = NORMAL`, busy timeout).
//! - [`postgres::PgStore`]: when `DATABASE_URL` starts with `postgres://`.
//!
//! Both backends run the same SQL (written once in [`sql`], with `$N`
//! placeholders that both accept); only job claiming and the one-call upload
//! insert differ (`FOR UPDATE SKIP
//! LOCKED` on PostgreSQL, a single atomic `UPDATE ... RETURNING` on SQLite,
//! which serialises writers). The contract suite in `tests/store/` runs
//! against both.
//!
//! Invariants:
//! - every row of `rigs`, `datasets`, `fits` and `models` carries a `lab_id`,
//!   and every read that takes a lab filters on it (another lab's id reads as
//!   absent);
//! - an upload's raw body is committed before anything derived from it, or
//!   in the same call ([`Store::insert_dataset_with_result`]), never after;
//!   derivations go to their own `dataset_results` row and never rewrite
//!   the raw one;
//! - a fit's terminal transition (success with its model, failure, release)
//!   only happens while the caller still holds the lease (`lease_owner`), so a
//!   worker whose lease expired and was re-claimed cannot overwrite the new
//!   owner's result.

pub mod postgres;
mod sql;
pub mod sqlite;

use std::sync::Arc;

use async_trait::async_trait;
use serde::Serialize;

pub type StoreResult<T> = Result<T, sqlx::Error>;

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A fresh random id (UUID v4, hyphenated).
pub fn new_id() -> String {
    uuid::Uuid::new_v4().to_string()
}

#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Lab {
    pub id: String,
    pub name: String,
    pub created_at_ms: i64,
}

#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Rig {
    pub id: String,
    pub lab_id: String,
    pub name: String,
    /// JSON: `{mass_kg, controller, quantization}` (docs/formats.md: without `initial_state`).
    pub defaults: String,
    pub created_at_ms: i64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    StickingLimits,
    Trace,
}

impl DatasetKind {
    pub fn as_str(self) -> &'static str {
        match self {
            DatasetKind::StickingLimits => "sticking_limits",
            DatasetKind::Trace => "trace",
        }
    }
}

/// An upload as it arrived.
#[derive(Debug, Clone, PartialEq)]
pub struct NewDataset {
    pub id: String,
    pub lab_id: String,
    pub rig_id: String,
    pub kind: DatasetKind,
    pub content_type: String,
    pub raw_body: Vec<u8>,
    pub metadata_raw: Option<String>,
    pub experiment: Option<String>,
    pub created_at_ms: i64,
}

#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Dataset {
    pub id: String,
    pub lab_id: String,
    pub rig_id: String,
    pub kind: String,
    pub content_type: String,
    pub raw_body: Vec<u8>,
    pub metadata_raw: Option<String>,
    pub experiment: Option<String>,
    pub derived: Option<String>,
    pub error: Option<String>,
    pub created_at_ms: i64,
}

/// A dataset without its body, as a page of `GET /v1/rigs/{id}/traces` (or
/// `/sticking-limits`) lists it.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct UploadRow {
    pub id: String,
    pub rig_id: String,
    pub kind: String,
    pub created_at_ms: i64,
    /// Its result (estimate or analysis) is stored.
    pub accepted: bool,
    /// It was rejected (the error is stored).
    pub rejected: bool,
}

/// Where a page of a newest-first list starts: after the row created at
/// `created_at_ms` with this `id` (rows are ordered by both, descending).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cursor {
    pub created_at_ms: i64,
    pub id: String,
}

impl Cursor {
    /// Before every row.
    pub fn start() -> Self {
        Cursor {
            created_at_ms: i64::MAX,
            id: String::new(),
        }
    }
}

/// A stored upload without its body: what a rig's upload list shows.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct DatasetSummary {
    pub id: String,
    pub kind: String,
    pub created_at_ms: i64,
    pub bytes: i64,
    /// Why the upload was rejected, if it was.
    pub error: Option<String>,
}

/// Where a fit job is: queued, running, then succeeded, failed or cancelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FitStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl FitStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            FitStatus::Queued => "queued",
            FitStatus::Running => "running",
            FitStatus::Succeeded => "succeeded",
            FitStatus::Failed => "failed",
            FitStatus::Cancelled => "cancelled",
        }
    }
    pub fn parse(s: &str) -> Option<FitStatus> {
        Some(match s {
            "queued" => FitStatus::Queued,
            "running" => FitStatus::Running,
            "succeeded" => FitStatus::Succeeded,
            "failed" => FitStatus::Failed,
            "cancelled" => FitStatus::Cancelled,
            _ => return None,
        })
    }
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            FitStatus::Succeeded | FitStatus::Failed | FitStatus::Cancelled
        )
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct NewFit {
    pub id: String,
    pub lab_id: String,
    pub rig_id: String,
    pub trace_id: String,
    pub sticking_limits_id: Option<String>,
    pub family: String,
    pub seed: u64,
    pub max_evaluations: i64,
    pub time_budget_ms: i64,
    pub created_at_ms: i64,
    /// JSON array of the request's warnings (a budget above the cap), if any.
    pub request_warnings: Option<String>,
}

#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Fit {
    pub id: String,
    pub lab_id: String,
    pub rig_id: String,
    pub trace_id: String,
    pub sticking_limits_id: Option<String>,
    pub family: String,
    pub seed: i64,
    pub max_evaluations: i64,
    pub time_budget_ms: i64,
    pub status: String,
    pub cancel_requested: bool,
    pub iterations: i64,
    pub evaluations: i64,
    pub best_cost: Option<f64>,
    pub phase: Option<String>,
    pub attempts: i64,
    pub lease_owner: Option<String>,
    pub lease_expires_at_ms: Option<i64>,
    pub created_at_ms: i64,
    pub started_at_ms: Option<i64>,
    pub finished_at_ms: Option<i64>,
    pub failure: Option<String>,
    pub model_id: Option<String>,
    pub request_warnings: Option<String>,
}

impl Fit {
    pub fn status(&self) -> FitStatus {
        FitStatus::parse(&self.status).unwrap_or(FitStatus::Failed)
    }
    /// The seed as the caller gave it.
    pub fn seed_u64(&self) -> u64 {
        self.seed as u64
    }
}

/// Progress of a running fit, as the worker reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    pub iterations: i64,
    pub evaluations: i64,
    pub best_cost: Option<f64>,
    pub phase: Option<String>,
}

/// What a lease renewal found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// False when the lease was lost (expired and re-claimed, or the job
    /// was finished elsewhere): the worker must stop and write nothing.
    pub lease_held: bool,
    pub cancel_requested: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct NewModel {
    pub id: String,
    pub lab_id: String,
    pub rig_id: String,
    pub fit_id: String,
    pub family: String,
    pub body: String,
    pub created_at_ms: i64,
}

#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Model {
    pub id: String,
    pub lab_id: String,
    pub rig_id: String,
    pub fit_id: String,
    pub family: String,
    pub body: String,
    pub created_at_ms: i64,
}

/// The outcome of asking for a cancel.
#[derive(Debug, Clone, PartialEq)]
pub enum CancelOutcome {
    NotFound,
    /// It was queued and is now cancelled.
    CancelledNow(Fit),
    /// It is running: the flag is set and the worker will stop it.
    Requested(Fit),
    /// It had already finished; nothing changed.
    AlreadyFinished(Fit),
}

/// A stored response for an idempotency key.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct IdempotencyRecord {
    pub request_hash: String,
    pub status_code: Option<i64>,
    pub response_body: Option<String>,
    pub location: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum IdempotencyReservation {
    /// The key is new (or its earlier reservation expired unanswered) and is
    /// now reserved for this request, under this token: only the holder of
    /// the token can complete or release it.
    Reserved(String),
    /// The key is known: the first request's record.
    Existing(IdempotencyRecord),
}

#[async_trait]
pub trait Store: Send + Sync + 'static {
    /// "sqlite" or "postgres".
    fn backend(&self) -> &'static str;
    /// The database answers and every embedded migration is applied.
    async fn ready(&self) -> StoreResult<bool>;

    /// The lab of that name, created if new.
    async fn ensure_lab(&self, name: &str) -> StoreResult<Lab>;
    async fn insert_token(&self, lab_id: &str, token_hash: &str) -> StoreResult<()>;
    async fn lab_for_token(&self, token_hash: &str) -> StoreResult<Option<String>>;
    /// Deletes a token; false if there was none.
    async fn delete_token(&self, token_hash: &str) -> StoreResult<bool>;

    async fn insert_rig(&self, rig: &Rig) -> StoreResult<()>;
    async fn get_rig(&self, lab_id: &str, id: &str) -> StoreResult<Option<Rig>>;
    async fn list_rigs(&self, lab_id: &str) -> StoreResult<Vec<Rig>>;

    /// Stores the raw upload (committed before anything is derived).
    async fn insert_dataset(&self, d: &NewDataset) -> StoreResult<()>;
    /// Records what was derived from an upload, or why it was rejected.
    async fn set_dataset_result(
        &self,
        id: &str,
        derived: Option<&str>,
        error: Option<&str>,
    ) -> StoreResult<()>;
    /// Stores the raw upload together with what was derived from it (or
    /// why it was rejected), in one call: for an upload whose derivation was
    /// ready by the time it is stored. The raw row is never left out when
    /// the result is written: PostgreSQL writes both in one statement,
    /// SQLite commits the raw row first and then the result (one call to
    /// the connection, two statements).
    async fn insert_dataset_with_result(
        &self,
        d: &NewDataset,
        derived: Option<&str>,
        error: Option<&str>,
    ) -> StoreResult<()>;
    async fn get_dataset(&self, lab_id: &str, id: &str) -> StoreResult<Option<Dataset>>;
    /// Raw uploads without a stored result (the process died between the
    /// two commits), created before `before_ms`, oldest first, at most
    /// `limit`: `(lab_id, id)`, for the start-up sweep.
    async fn datasets_without_result(
        &self,
        before_ms: i64,
        limit: i64,
    ) -> StoreResult<Vec<(String, String)>>;
    /// A rig's datasets of one kind, newest first, after `after`; at most `limit`.
    async fn list_datasets(
        &self,
        lab_id: &str,
        rig_id: &str,
        kind: &str,
        after: &Cursor,
        limit: i64,
    ) -> StoreResult<Vec<UploadRow>>;
    /// A rig's uploads, oldest first, without their bodies.
    async fn list_datasets_for_rig(
        &self,
        lab_id: &str,
        rig_id: &str,
    ) -> StoreResult<Vec<DatasetSummary>>;

    async fn insert_fit(&self, f: &NewFit) -> StoreResult<()>;
    async fn get_fit(&self, lab_id: &str, id: &str) -> StoreResult<Option<Fit>>;
    /// A lab's fits, newest first, after `after`; at most `limit`.
    async fn list_fits(&self, lab_id: &str, after: &Cursor, limit: i64) -> StoreResult<Vec<Fit>>;
    /// Claims the oldest queued fit, or a running one whose lease expired.
    async fn claim_fit(&self, owner: &str, now_ms: i64, lease_ms: i64) -> StoreResult<Option<Fit>>;
    /// Renews the lease and records progress.
    async fn heartbeat(
        &self,
        id: &str,
        owner: &str,
        progress: &Progress,
        lease_until_ms: i64,
    ) -> StoreResult<Heartbeat>;
    /// Stores the model and marks the fit succeeded, atomically; false if the lease was lost.
    async fn complete_fit(
        &self,
        id: &str,
        owner: &str,
        progress: &Progress,
        model: &NewModel,
    ) -> StoreResult<bool>;
    /// Marks the fit failed or cancelled; false if the lease was lost.
    async fn finish_fit(
        &self,
        id: &str,
        owner: &str,
        status: FitStatus,
        progress: &Progress,
        failure: Option<&str>,
    ) -> StoreResult<bool>;
    /// Gives the fit back to the queue (graceful shutdown); false if the lease was lost.
    async fn release_fit(&self, id: &str, owner: &str) -> StoreResult<bool>;
    async fn request_cancel(&self, lab_id: &str, id: &str) -> StoreResult<CancelOutcome>;
    /// (queued, running) across all labs, for metrics.
    async fn fit_counts(&self) -> StoreResult<(i64, i64)>;
    /// How many queued fits (of any lab) are claimed before this one.
    async fn fits_ahead(&self, created_at_ms: i64, id: &str) -> StoreResult<i64>;

    async fn get_model(&self, lab_id: &str, id: &str) -> StoreResult<Option<Model>>;
    /// A rig's models, oldest first.
    async fn list_models_for_rig(&self, lab_id: &str, rig_id: &str) -> StoreResult<Vec<Model>>;

    /// Reserves `key` for a request. A key already answered, or reserved
    /// at or after `expired_before_ms`, is `Existing`; a reservation of the
    /// same request older than that (its request was cut off: a disconnect,
    /// a crash) is taken over and answered `Reserved` with a new token.
    async fn reserve_idempotency_key(
        &self,
        lab_id: &str,
        route: &str,
        key: &str,
        request_hash: &str,
        expired_before_ms: i64,
    ) -> StoreResult<IdempotencyReservation>;
    /// Stores the response of the reservation `token`; false (nothing
    /// written) when that reservation expired and was taken over.
    #[allow(clippy::too_many_arguments)]
    async fn complete_idempotency_key(
        &self,
        lab_id: &str,
        route: &str,
        key: &str,
        token: &str,
        status: i64,
        body: &str,
        location: Option<&str>,
    ) -> StoreResult<bool>;
    /// Forgets a reservation whose request failed with a server error, so that a retry can run.
    async fn release_idempotency_key(
        &self,
        lab_id: &str,
        route: &str,
        key: &str,
        token: &str,
    ) -> StoreResult<()>;
}

pub type DynStore = Arc<dyn Store>;

/// Opens (creating and migrating) the store a URL names: `postgres://` or
/// `postgresql://` for PostgreSQL, anything else as SQLite (`sqlite://path`,
/// `sqlite:path` or a bare path).
pub async fn connect(url: &str, pool_size: u32) -> anyhow::Result<DynStore> {
    if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Arc::new(postgres::PgStore::connect(url, pool_size).await?))
    } else {
        Ok(Arc::new(
            sqlite::SqliteStore::connect(url, pool_size).await?,
        ))
    }
}
