//! Idempotency-Key: a retry returns the original response, no duplicate.

use serde_json::{json, Value};

use crate::support::*;

#[tokio::test]
async fn retries_with_an_idempotency_key_replay_the_first_response() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let other = Api::new(&server, &token(&db, "other-lab"));
    let rig = api.create_rig().await;
    let path = format!("/v1/rigs/{rig}/sticking-limits");

    let send = |key: &'static str, body: String| {
        let api = api.clone();
        let path = path.clone();
        async move {
            let r = api
                .post_csv(&path, &body)
                .header("idempotency-key", key)
                .send()
                .await
                .unwrap();
            let status = r.status().as_u16();
            let loc = r
                .headers()
                .get("location")
                .map(|v| v.to_str().unwrap().to_string());
            (status, loc, r.json::<Value>().await.unwrap())
        }
    };
    let first = send("k-1", table_3_1()).await;
    let again = send("k-1", table_3_1()).await;
    assert_eq!(first.0, 201);
    assert_eq!(
        first, again,
        "same status, Location and body: the same dataset"
    );
    let fresh = send("k-2", table_3_1()).await;
    assert_ne!(fresh.2["id"], first.2["id"], "a new key is a new upload");
    // Same key, different body: 422.
    let changed = send("k-1", table_3_1().replace("8,", "9,")).await;
    assert_eq!(changed.0, 422, "{:?}", changed.2);
    // A rejected upload replays its rejection too.
    let bad1 = send("k-bad", "kp,x_low,x_high\n1,2,3\n".into()).await;
    let bad2 = send("k-bad", "kp,x_low,x_high\n1,2,3\n".into()).await;
    assert_eq!(bad1.0, 422);
    assert_eq!(bad1.2["errors"], bad2.2["errors"]);
    // Keys are per lab: the other lab's key k-1 is its own.
    let r = other
        .post_csv(&path, &table_3_1())
        .header("idempotency-key", "k-1")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404, "and lab B still cannot reach lab A's rig");

    // Traces and fits too.
    let csv = synthetic_trace(5.0, 50.0);
    let t1 = api
        .post_csv(&format!("/v1/rigs/{rig}/traces"), &csv)
        .header("idempotency-key", "t-1")
        .send()
        .await
        .unwrap();
    assert_eq!(t1.status(), 201);
    let t1: Value = t1.json().await.unwrap();
    let t2: Value = api
        .post_csv(&format!("/v1/rigs/{rig}/traces"), &csv)
        .header("idempotency-key", "t-1")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(t1, t2);
    let body = json!({"trace_id": t1["id"], "family": "coulomb", "seed": 3});
    let f1 = api
        .post_json("/v1/fits", &body)
        .header("idempotency-key", "f-1")
        .send()
        .await
        .unwrap();
    assert_eq!(f1.status(), 202);
    let f1: Value = f1.json().await.unwrap();
    let f2 = api
        .post_json("/v1/fits", &body)
        .header("idempotency-key", "f-1")
        .send()
        .await
        .unwrap();
    assert_eq!(f2.status(), 202, "the original status");
    assert_eq!(
        f2.headers()["location"],
        format!("/v1/fits/{}", f1["id"].as_str().unwrap()).as_str()
    );
    let f2: Value = f2.json().await.unwrap();
    assert_eq!(f1, f2, "no second job");
    let f3 = api
        .post_json(
            "/v1/fits",
            &json!({"trace_id": t1["id"], "family": "stiction"}),
        )
        .header("idempotency-key", "f-1")
        .send()
        .await
        .unwrap();
    problem(f3, 422).await;
}

/// A request killed after its resource's commit and before its response's
/// leaves the key reserved and unanswered. Once the reservation expires,
/// the retry answers for that resource (marked replayed) instead of making
/// a second one; tests/api/chaos.rs meets the same state by `kill -9`.
#[tokio::test]
async fn a_retry_after_a_kill_between_the_commits_makes_no_second_resource() {
    let db = Db::sqlite();
    let server = Server::start(&db, &["--idempotency-reservation-s", "1"]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let csv = synthetic_trace(20.0, 50.0);
    let upload = || {
        api.post_csv(&format!("/v1/rigs/{rig}/traces"), &csv)
            .header("experiment-metadata", initial_state_header())
            .header("idempotency-key", "t-killed")
            .send()
    };
    let t1 = upload().await.unwrap();
    assert_eq!(t1.status(), 201);
    let t1: Value = t1.json().await.unwrap();
    let body = json!({"trace_id": t1["id"], "family": "coulomb", "seed": 4, "options": {"max_evaluations": 40}});
    let fit = || {
        api.post_json("/v1/fits", &body)
            .header("idempotency-key", "f-killed")
            .send()
    };
    let f1 = fit().await.unwrap();
    assert_eq!(f1.status(), 202);
    let f1: Value = f1.json().await.unwrap();

    // What the kill leaves: both rows stored, both keys reserved long ago
    // and never answered.
    let pool = sqlx::SqlitePool::connect(&db.url).await.unwrap();
    sqlx::query(
        "UPDATE idempotency_keys SET status_code = NULL, response_body = NULL, location = NULL, \
         created_at_ms = created_at_ms - 60000",
    )
    .execute(&pool)
    .await
    .unwrap();

    for _ in 0..2 {
        let t2 = upload().await.unwrap();
        assert_eq!(t2.status(), 201);
        assert_eq!(t2.headers()["idempotent-replayed"], "true");
        assert_eq!(
            t2.headers()["location"],
            format!("/v1/rigs/{rig}/traces/{}", t1["id"].as_str().unwrap()).as_str()
        );
        let t2: Value = t2.json().await.unwrap();
        assert_eq!(t2, t1, "the stored trace, as its upload answered it");
        let f2 = fit().await.unwrap();
        assert_eq!(f2.status(), 202);
        assert_eq!(f2.headers()["idempotent-replayed"], "true");
        let f2: Value = f2.json().await.unwrap();
        assert_eq!(f2["id"], f1["id"], "the stored fit, as it is now");
    }
    for (table, n) in [("datasets", 1), ("fits", 1)] {
        let (got,): (i64,) = sqlx::query_as(&format!("SELECT COUNT(*) FROM {table}"))
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(got, n, "{table}: no second row");
    }
}
