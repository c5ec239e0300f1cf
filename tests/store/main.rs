//! The store contract: one suite, run against SQLite and PostgreSQL.
//!
//! PostgreSQL: `STICKSLIP_TEST_PG` (default
//! `postgres://postgres@127.0.0.1:5432/test`). Each test gets its own schema,
//! created and dropped by the test. These tests never skip: when PostgreSQL
//! is down they fail, loudly.

use std::future::Future;
use std::sync::Arc;

use stickslip_server::store::postgres::PgStore;
use stickslip_server::store::sqlite::SqliteStore;
use stickslip_server::store::*;

mod contract;
mod lists;

pub fn pg_base_url() -> String {
    std::env::var("STICKSLIP_TEST_PG")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".into())
}

async fn with_sqlite<F, Fut>(f: F)
where
    F: FnOnce(DynStore) -> Fut,
    Fut: Future<Output = ()>,
{
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("store.sqlite");
    let store = SqliteStore::connect(path.to_str().unwrap(), 4)
        .await
        .unwrap();
    f(Arc::new(store)).await;
}

async fn with_pg<F, Fut>(f: F)
where
    F: FnOnce(DynStore) -> Fut,
    Fut: Future<Output = ()>,
{
    let base = pg_base_url();
    let admin = sqlx::PgPool::connect(&base).await.unwrap_or_else(|e| {
        panic!("PostgreSQL is not reachable at {base} ({e}); start it (see .ci/run) — these tests never skip")
    });
    let schema = format!("store_t_{}", uuid::Uuid::new_v4().simple());
    sqlx::query(&format!("CREATE SCHEMA {schema}"))
        .execute(&admin)
        .await
        .unwrap();
    let sep = if base.contains('?') { '&' } else { '?' };
    let url = format!("{base}{sep}options=-c%20search_path%3D{schema}");
    let store = PgStore::connect(&url, 4).await.unwrap();
    let store: DynStore = Arc::new(store);
    f(store.clone()).await;
    drop(store);
    sqlx::query(&format!("DROP SCHEMA {schema} CASCADE"))
        .execute(&admin)
        .await
        .unwrap();
}

macro_rules! contract_tests {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test]
                async fn $name() {
                    super::with_sqlite(super::$name).await;
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test]
                async fn $name() {
                    super::with_pg(super::$name).await;
                }
            )*
        }
    };
}

use contract::*;
use lists::*;

contract_tests!(
    ready_after_migrations,
    labs_and_tokens,
    rigs_are_scoped_by_lab,
    datasets_keep_raw_bytes_then_derived,
    dataset_with_result_in_one_call,
    fit_lifecycle_to_model,
    claim_is_exclusive,
    expired_lease_is_reclaimed_and_fences_old_owner,
    cancel_queued_running_finished,
    release_requeues,
    idempotency_keys,
    idempotency_reservation_expires,
    lists_are_newest_first_and_paged,
    datasets_without_result_for_the_sweep,
);
