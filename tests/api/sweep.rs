//! Issue 9, defect 3: at start, a sweep gives every raw upload left without a
//! result by a crash its result, recomputed from the stored input, before any
//! client reads it (reading it recomputes it too: tests/api/hardening.rs).

use std::time::{Duration, Instant};

use crate::support::*;

#[tokio::test]
async fn the_start_up_sweep_recomputes_a_raw_row_without_its_result() {
    let db = Db::sqlite();
    let mut server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let tr = api.upload_trace(&rig, &synthetic_trace(5.0, 50.0)).await;
    let id = tr["id"].as_str().unwrap().to_string();
    server.kill();

    // The state a kill -9 between the two commits leaves, a while ago (the
    // sweep leaves a young upload to the request that is storing it).
    let pool = sqlx::SqlitePool::connect(&db.url).await.unwrap();
    sqlx::query("DELETE FROM dataset_results")
        .execute(&pool)
        .await
        .unwrap();
    sqlx::query("UPDATE datasets SET created_at_ms = created_at_ms - 120000")
        .execute(&pool)
        .await
        .unwrap();

    let server = Server::start(&db, &[]);
    let start = Instant::now();
    loop {
        let (n,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM dataset_results WHERE dataset_id = $1 AND derived IS NOT NULL",
        )
        .bind(&id)
        .fetch_one(&pool)
        .await
        .unwrap();
        if n == 1 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no result swept in\n{}",
            server.log_text()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let api = Api {
        base: server.base.clone(),
        ..api
    };
    let r = api
        .get(&format!("/v1/rigs/{rig}/traces/{id}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let got: serde_json::Value = r.json().await.unwrap();
    assert_eq!(got["analysis"], tr["analysis"], "{got}");
}
