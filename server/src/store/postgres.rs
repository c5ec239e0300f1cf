//! PostgreSQL backend: one pool; several instances can share a database,
//! since jobs are claimed with `FOR UPDATE SKIP LOCKED`.

use std::time::Duration;

use sqlx::postgres::{PgPool, PgPoolOptions};

use super::sql::impl_store;

pub struct PgStore {
    pub(crate) read: PgPool,
    pub(crate) write: PgPool,
}

const CLAIM_SQL: &str = "UPDATE fits SET status = 'running', lease_owner = $1, lease_expires_at_ms = $3, \
     attempts = attempts + 1, started_at_ms = $2, iterations = 0, evaluations = 0, best_cost = NULL, phase = NULL \
     WHERE id = (SELECT id FROM fits WHERE status = 'queued' OR (status = 'running' AND lease_expires_at_ms < $2) \
                 ORDER BY created_at_ms, id LIMIT 1 FOR UPDATE SKIP LOCKED) \
     RETURNING *";

/// An upload and its result in one statement, so one round trip and one
/// transaction: both rows are stored or neither. The result row's foreign
/// key is checked at the end of the statement, when the raw row exists.
const UPLOAD_WITH_RESULT_SQL: &str = concat!(
    "WITH d AS (",
    super::sql::insert_dataset_sql!(),
    " RETURNING id) \
     INSERT INTO dataset_results (dataset_id, derived, error) SELECT id, $10, $11 FROM d"
);

impl PgStore {
    pub fn migrator() -> &'static sqlx::migrate::Migrator {
        static M: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/postgres");
        &M
    }

    /// Connects to `url` and applies the migrations (serialised across
    /// instances by sqlx's advisory lock). A `search_path` can be chosen with
    /// `?options=-c%20search_path%3Dname`.
    pub async fn connect(url: &str, pool_size: u32) -> anyhow::Result<Self> {
        let pool = PgPoolOptions::new()
            .max_connections(pool_size.max(2))
            .acquire_timeout(Duration::from_secs(30))
            .connect(url)
            .await?;
        Self::migrator().run(&pool).await?;
        Ok(PgStore {
            read: pool.clone(),
            write: pool,
        })
    }
}

impl_store!(
    PgStore,
    sqlx::Postgres,
    "postgres",
    CLAIM_SQL,
    UPLOAD_WITH_RESULT_SQL
);
