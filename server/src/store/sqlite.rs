//! SQLite backend: WAL journal, one writer connection (SQLite serialises
//! writers anyway; queueing them in the pool avoids busy-wait back-off and
//! keeps tail latency low) and a pool of readers.

use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

use super::sql::impl_store;

pub struct SqliteStore {
    pub(crate) read: SqlitePool,
    pub(crate) write: SqlitePool,
}

/// Claims in one statement: SQLite runs it as one write transaction, so two
/// workers can never claim the same job.
const CLAIM_SQL: &str = "UPDATE fits SET status = 'running', lease_owner = $1, lease_expires_at_ms = $3, \
     attempts = attempts + 1, started_at_ms = $2, iterations = 0, evaluations = 0, best_cost = NULL, phase = NULL \
     WHERE id = (SELECT id FROM fits WHERE status = 'queued' OR (status = 'running' AND lease_expires_at_ms < $2) \
                 ORDER BY created_at_ms, id LIMIT 1) \
     RETURNING *";

/// An upload and its result in one call to the connection's worker thread
/// (each call is a hand-off to that thread and back, which under load costs
/// more than the statements). sqlx runs the two statements in order and
/// stops at the first error; each commits on its own, so the raw row is
/// committed before its result, as when they are stored apart. `$N` binds
/// the same argument in both statements.
const UPLOAD_WITH_RESULT_SQL: &str = concat!(
    super::sql::insert_dataset_sql!(),
    "; INSERT INTO dataset_results (dataset_id, derived, error) VALUES ($1, $10, $11)"
);

impl SqliteStore {
    pub fn migrator() -> &'static sqlx::migrate::Migrator {
        static M: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/sqlite");
        &M
    }

    /// Opens `url` (`sqlite://path`, `sqlite:path` or a bare path), creating
    /// the file if needed, and applies the migrations.
    pub async fn connect(url: &str, pool_size: u32) -> anyhow::Result<Self> {
        let opts = if url.starts_with("sqlite:") {
            SqliteConnectOptions::from_str(url)?
        } else {
            SqliteConnectOptions::new().filename(url)
        };
        let opts = opts
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        // No ping before each acquire: the connection lives in this process
        // (a worker thread), so there is no peer that could have gone away,
        // and the ping is one more thread hand-off on every query.
        let write = SqlitePoolOptions::new()
            .max_connections(1)
            .test_before_acquire(false)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(opts.clone())
            .await?;
        Self::migrator().run(&write).await?;
        let read = SqlitePoolOptions::new()
            .max_connections(pool_size.max(1))
            .test_before_acquire(false)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(opts.read_only(true))
            .await?;
        Ok(SqliteStore { read, write })
    }
}

impl_store!(
    SqliteStore,
    sqlx::Sqlite,
    "sqlite",
    CLAIM_SQL,
    UPLOAD_WITH_RESULT_SQL
);
