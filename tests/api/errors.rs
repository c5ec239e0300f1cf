//! Every error class is an RFC 9457 problem document.

use serde_json::json;

use crate::support::*;

#[tokio::test]
async fn every_error_class_is_a_problem_document() {
    let db = Db::sqlite();
    let server = Server::start(&db, &["--max-body-bytes", "20000", "--max-rows", "100"]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;

    // Malformed JSON: 400.
    let r = api
        .post("/v1/rigs")
        .header("content-type", "application/json")
        .body("{\"name\":")
        .send()
        .await
        .unwrap();
    problem(r, 400).await;
    // Wrong content type: 415 (JSON endpoint and CSV endpoint).
    let r = api
        .post("/v1/rigs")
        .header("content-type", "text/plain")
        .body("{}")
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    let r = api
        .post(&format!("/v1/rigs/{rig}/sticking-limits"))
        .header("content-type", "application/json")
        .body(table_3_1())
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    let r = api
        .post(&format!("/v1/rigs/{rig}/traces"))
        .body("t,x,u\n")
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    // Missing field / wrong type / unknown field: 422.
    problem(
        api.post_json("/v1/rigs", &json!({"name": "x"}))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    problem(
        api.post_json(
            "/v1/rigs",
            &json!({"name": "x", "mass_kg": "heavy", "controller": {}}),
        )
        .send()
        .await
        .unwrap(),
        422,
    )
    .await;
    // Physically invalid rig settings name the field.
    let mut bad = rig_body();
    bad["controller"]["kp"] = json!(-20.0);
    let p = problem(api.post_json("/v1/rigs", &bad).send().await.unwrap(), 422).await;
    assert!(p["detail"].as_str().unwrap().contains("kp"), "{p}");
    // Body too large: 413.
    let big = format!("kp,x_low,x_high\n{}", "10,-0.1,0.1\n".repeat(3000));
    problem(
        api.post_csv(&format!("/v1/rigs/{rig}/sticking-limits"), &big)
            .send()
            .await
            .unwrap(),
        413,
    )
    .await;
    // Too many rows: 413.
    let rows = format!("kp,x_low,x_high\n{}", "10,-0.1,0.1\n".repeat(150));
    let p = problem(
        api.post_csv(&format!("/v1/rigs/{rig}/sticking-limits"), &rows)
            .send()
            .await
            .unwrap(),
        413,
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("rows"), "{p}");
    // CSV errors name the line and the column: 422.
    let csv = "kp,x_low,x_high\n10,-0.1,0.1\n12,0.2,0.1\n";
    let p = problem(
        api.post_csv(&format!("/v1/rigs/{rig}/sticking-limits"), csv)
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    assert_eq!(p["errors"][0]["column"], "x_low", "{p}");
    let p = problem(
        api.post_csv(
            &format!("/v1/rigs/{rig}/traces"),
            "t,x,u\n0,0,0\n0.1,abc,0\n",
        )
        .send()
        .await
        .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    assert_eq!(p["errors"][0]["column"], "x", "{p}");
    // Bad Experiment-Metadata header: 422 naming the header.
    let p = problem(
        api.post_csv(&format!("/v1/rigs/{rig}/traces"), "t,x,u\n0,0,0\n0.1,0,0\n")
            .header("experiment-metadata", "{not json")
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["column"], "Experiment-Metadata", "{p}");
    // Unknown ids and routes: 404; wrong method: 405.
    problem(
        api.get("/v1/rigs/00000000-0000-0000-0000-000000000000")
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    problem(api.get("/v1/fits/nope").send().await.unwrap(), 404).await;
    problem(api.get("/v1/models/nope").send().await.unwrap(), 404).await;
    problem(api.get("/v1/nothing-here").send().await.unwrap(), 404).await;
    problem(
        api.http
            .delete(api.url("/v1/rigs"))
            .bearer_auth(&api.token)
            .send()
            .await
            .unwrap(),
        405,
    )
    .await;
    // Fit requests: unknown family, unknown trace, a rejected upload.
    let tr = api.upload_trace(&rig, &synthetic_trace(0.5, 50.0)).await;
    let p = problem(
        api.post_json(
            "/v1/fits",
            &json!({"trace_id": tr["id"], "family": "magic"}),
        )
        .send()
        .await
        .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["column"], "family", "{p}");
    problem(
        api.post_json("/v1/fits", &json!({"trace_id": "nope", "family": "auto"}))
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    problem(
        api.post_json("/v1/fits", &json!({"family": "auto"}))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    // Problems carry the request id.
    let r = api
        .get("/v1/fits/nope")
        .header("x-request-id", "req-123")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["x-request-id"], "req-123");
    let p = problem(r, 404).await;
    assert_eq!(p["request_id"], "req-123");
    // The server is still healthy: nothing above was a 500.
    assert!(!server.log_text().contains("panicked"));
    assert_eq!(
        client()
            .get(server.url("/readyz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
}
