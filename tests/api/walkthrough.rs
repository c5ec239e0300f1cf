//! The README's walk-through, end to end, on SQLite and on PostgreSQL.

use std::time::Duration;

use serde_json::{json, Value};

use crate::support::*;

async fn walkthrough(db: Db) {
    let server = Server::start(&db, &[]);
    let t = token(&db, "lab-a");
    let api = Api::new(&server, &t);

    // Unauthenticated operations endpoints.
    let http = client();
    assert_eq!(
        http.get(server.url("/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let ready: Value = http
        .get(server.url("/readyz"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(ready["migrated"], true);
    let doc: Value = http
        .get(server.url("/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    for p in [
        "/v1/rigs",
        "/v1/rigs/{id}",
        "/v1/rigs/{id}/sticking-limits",
        "/v1/rigs/{id}/traces",
        "/v1/fits",
        "/v1/fits/{id}",
        "/v1/fits/{id}/events",
        "/v1/fits/{id}/cancel",
        "/v1/models/{id}",
        "/v1/rigs/{id}/models",
        "/healthz",
        "/readyz",
        "/metrics",
        "/openapi.json",
    ] {
        assert!(doc["paths"].get(p).is_some(), "OpenAPI lacks {p}");
    }

    // A rig.
    let rig = api.post_json("/v1/rigs", &rig_body()).send().await.unwrap();
    assert_eq!(rig.status(), 201);
    let rig: Value = rig.json().await.unwrap();
    let rig_id = rig["id"].as_str().unwrap().to_string();
    assert_eq!(rig["mass_kg"], 1.375);
    let listed: Value = api
        .get("/v1/rigs")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(listed["rigs"].as_array().unwrap().len(), 1);

    // Sticking limits: Table 3.1 gives 1.744 / -1.439.
    let sl = api.upload_limits(&rig_id).await;
    let fs_plus = sl["estimate"]["fs_plus"]["mean_n"].as_f64().unwrap();
    let fs_minus = sl["estimate"]["fs_minus"]["mean_n"].as_f64().unwrap();
    assert!((fs_plus - 1.744).abs() < 5e-4, "{fs_plus}");
    assert!((fs_minus + 1.439).abs() < 5e-4, "{fs_minus}");
    assert_eq!(sl["rows"], 10);

    // A trace.
    let trace = api
        .upload_trace(&rig_id, &synthetic_trace(60.0, 100.0))
        .await;
    assert_eq!(trace["metadata_source"], "header");
    assert_eq!(trace["experiment"]["initial_state"]["x_m"], 0.3);
    assert!(trace["analysis"].is_object());
    let trace_id = trace["id"].as_str().unwrap();

    // A fit, followed over SSE to the end.
    let fit = api
        .create_fit(&json!({"trace_id": trace_id, "sticking_limits_id": sl["id"], "family": "stiction", "seed": 42}))
        .await;
    let fit_id = fit["id"].as_str().unwrap().to_string();
    assert_eq!(fit["seed"], 42);
    let events = read_sse(
        api.get(&format!("/v1/fits/{fit_id}/events"))
            .send()
            .await
            .unwrap(),
        Duration::from_secs(120),
    )
    .await;
    let (last_kind, last) = events.last().expect("events").clone();
    assert_eq!(last_kind, "status");
    assert_eq!(last["status"], "succeeded", "{last}");
    // A fit of this trace takes a fraction of a second: its progress may
    // arrive only with the final status.
    assert!(
        events.iter().any(|(k, _)| k == "progress")
            || last["progress"]["evaluations"].as_u64().unwrap_or(0) > 0,
        "progress events: {events:?}"
    );
    let model_id = last["model_id"].as_str().unwrap().to_string();

    // The fit, the model and the compensation.
    let f = api.fit(&fit_id).await;
    assert_eq!(f["status"], "succeeded");
    assert!(f["progress"]["evaluations"].as_i64().unwrap() > 0);
    assert!(f["progress"]["elapsed_s"].as_f64().unwrap() > 0.0);
    let m: Value = api
        .get(&format!("/v1/models/{model_id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(m["model"]["family"], "stiction");
    for k in [
        "fs_plus_n",
        "fs_minus_n",
        "alpha_mps",
        "slip_plus",
        "slip_minus",
    ] {
        assert!(!m["model"][k].is_null(), "model lacks {k}: {m}");
    }
    for k in ["fs_plus_n", "fs_minus_n", "eps_m", "x_low_m", "x_high_m"] {
        assert!(
            m["compensation"][k].is_number(),
            "compensation lacks {k}: {m}"
        );
    }
    assert!(m["verification"].is_object() && m["uncertainty"].is_object());
    let history: Value = api
        .get(&format!("/v1/rigs/{rig_id}/models"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(history["models"].as_array().unwrap().len(), 1);
    assert_eq!(history["models"][0]["id"], model_id.as_str());

    // Metrics saw it all.
    let metrics = http
        .get(server.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for s in [
        "stickslip_http_requests_total",
        "stickslip_fits_queued",
        "stickslip_fits_running",
        "stickslip_fit_duration_seconds_bucket",
        "stickslip_fit_evaluations_total",
    ] {
        assert!(metrics.contains(s), "metrics lack {s}:\n{metrics}");
    }
    assert!(
        metrics.contains(r#"route="/v1/rigs/{id}/sticking-limits""#),
        "{metrics}"
    );
}

#[tokio::test]
async fn walkthrough_on_sqlite() {
    walkthrough(Db::sqlite()).await;
}

#[tokio::test]
async fn walkthrough_on_postgres() {
    walkthrough(Db::postgres().await).await;
}
