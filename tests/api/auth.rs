//! Auth: 401 with WWW-Authenticate; another lab's ids answer 404 on every resource.

use std::time::Duration;

use serde_json::{json, Value};

use crate::support::*;

#[tokio::test]
async fn missing_or_bad_token_is_401_with_www_authenticate() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let http = client();
    for (path, auth) in [
        ("/v1/rigs", None),
        ("/v1/rigs", Some("Bearer sst_nope")),
        ("/v1/fits/x", Some("Basic abc")),
    ] {
        let mut req = http.get(server.url(path));
        if let Some(a) = auth {
            req = req.header("authorization", a);
        }
        let resp = req.send().await.unwrap();
        let www = resp
            .headers()
            .get("www-authenticate")
            .map(|v| v.to_str().unwrap().to_string());
        let p = problem(resp, 401).await;
        assert!(www.unwrap_or_default().starts_with("Bearer"), "{p}");
    }
    // Ops endpoints need no token.
    for p in ["/healthz", "/readyz", "/metrics", "/openapi.json"] {
        assert_eq!(
            http.get(server.url(p)).send().await.unwrap().status(),
            200,
            "{p}"
        );
    }
}

#[tokio::test]
async fn another_labs_resources_are_404_everywhere() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let a = Api::new(&server, &token(&db, "lab-a"));
    let b = Api::new(&server, &token(&db, "lab-b"));

    let rig = a.create_rig().await;
    let sl = a.upload_limits(&rig).await;
    let sl_id = sl["id"].as_str().unwrap();
    let tr = a.upload_trace(&rig, &synthetic_trace(30.0, 50.0)).await;
    let tr_id = tr["id"].as_str().unwrap();
    let fit = a
        .create_fit(&json!({"trace_id": tr_id, "family": "coulomb"}))
        .await;
    let fit_id = fit["id"].as_str().unwrap();
    let done = a.wait_fit(fit_id, Duration::from_secs(120), is_final).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let model_id = done["model_id"].as_str().unwrap();

    // Lab B sees none of it.
    let listed: Value = b
        .get("/v1/rigs")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(listed["rigs"], json!([]));
    let gets = [
        format!("/v1/rigs/{rig}"),
        format!("/v1/rigs/{rig}/sticking-limits/{sl_id}"),
        format!("/v1/rigs/{rig}/traces/{tr_id}"),
        format!("/v1/rigs/{rig}/models"),
        format!("/v1/fits/{fit_id}"),
        format!("/v1/fits/{fit_id}/events"),
        format!("/v1/models/{model_id}"),
    ];
    for path in &gets {
        problem(b.get(path).send().await.unwrap(), 404).await;
        assert_eq!(
            a.get(path).send().await.unwrap().status(),
            200,
            "lab A still reads {path}"
        );
    }
    problem(
        b.post_csv(&format!("/v1/rigs/{rig}/sticking-limits"), &table_3_1())
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    problem(
        b.post_csv(&format!("/v1/rigs/{rig}/traces"), "t,x,u\n0,0,0\n1,0,0\n")
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    problem(
        b.post_json("/v1/fits", &json!({"trace_id": tr_id, "family": "auto"}))
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    // B's own trace with A's sticking limits: still 404.
    let rig_b = b.create_rig().await;
    let tr_b = b.upload_trace(&rig_b, &synthetic_trace(10.0, 20.0)).await;
    problem(
        b.post_json(
            "/v1/fits",
            &json!({"trace_id": tr_b["id"], "sticking_limits_id": sl_id, "family": "auto"}),
        )
        .send()
        .await
        .unwrap(),
        404,
    )
    .await;
    problem(
        b.post(&format!("/v1/fits/{fit_id}/cancel"))
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    // And A's fit was not touched by B's cancel.
    assert_eq!(a.fit(fit_id).await["status"], "succeeded");
}
