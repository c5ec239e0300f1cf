//! Fit jobs: cancel, time budget, a server killed mid-fit, SIGTERM.

use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::support::*;

/// A long trace and a large budget: a fit that runs for a while.
fn long_fit_body(trace_id: &Value) -> Value {
    json!({"trace_id": trace_id, "family": "auto", "seed": 1, "options": {"max_evaluations": 1_000_000}})
}

/// A trace whose `auto` fit runs for seconds (32 minutes logged at 100 Hz:
/// about 6 s here, 3 s at 16 minutes), so that a test can act on it while it
/// runs. At 4 minutes the fit took 1.5 s, which a shutdown's grace (1 s)
/// after half a second of search outlasted.
async fn setup_long(api: &Api) -> Value {
    let rig = api.create_rig().await;
    let tr = api
        .upload_trace(&rig, &synthetic_trace(1920.0, 100.0))
        .await;
    tr["id"].clone()
}

#[tokio::test]
async fn cancel_reaches_the_running_search_and_a_queued_fit() {
    let db = Db::sqlite();
    let server = Server::start(&db, &["--workers", "1"]);
    let api = Api::new(&server, &token(&db, "lab"));
    let trace = setup_long(&api).await;
    let running = api.create_fit(&long_fit_body(&trace)).await;
    let running_id = running["id"].as_str().unwrap();
    let queued = api.create_fit(&long_fit_body(&trace)).await;
    let queued_id = queued["id"].as_str().unwrap();
    api.wait_fit(running_id, Duration::from_secs(30), |f| {
        f["status"] == "running"
    })
    .await;

    // The queued one (one worker, busy) is cancelled at once.
    let r = api
        .post(&format!("/v1/fits/{queued_id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(api.fit(queued_id).await["status"], "cancelled");

    // The running one stops at its next poll of the flag; the SSE stream ends with it.
    let events = api
        .get(&format!("/v1/fits/{running_id}/events"))
        .send()
        .await
        .unwrap();
    let started = Instant::now();
    let r = api
        .post(&format!("/v1/fits/{running_id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let events = read_sse(events, Duration::from_secs(30)).await;
    let (kind, last) = events.last().unwrap();
    assert_eq!(
        (kind.as_str(), last["status"].as_str()),
        ("status", Some("cancelled")),
        "{events:?}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "cancel took {:?}",
        started.elapsed()
    );
    let f = api.fit(running_id).await;
    assert_eq!(f["status"], "cancelled");
    assert!(f["model_id"].is_null());
    // Cancelling a finished fit changes nothing.
    let r = api
        .post(&format!("/v1/fits/{running_id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
}

#[tokio::test]
async fn a_fit_on_its_time_budget_ends_with_the_best_model_so_far() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let trace = setup_long(&api).await;
    let mut body = long_fit_body(&trace);
    body["options"]["time_budget_s"] = json!(0.2);
    let fit = api.create_fit(&body).await;
    let f = api
        .wait_fit(
            fit["id"].as_str().unwrap(),
            Duration::from_secs(30),
            is_final,
        )
        .await;
    // The search stops itself at 80 % of the budget with its best model,
    // says so, and the compensation is designed from that model.
    assert_eq!(f["status"], "succeeded", "{f}");
    assert_eq!(f["result"]["stop_reason"], "time_budget", "{f}");
    assert!(f["result"]["model"]["fs_plus_n"].is_number(), "{f}");
}

#[tokio::test]
async fn a_server_killed_mid_fit_loses_nothing_and_the_job_completes_after_its_lease() {
    let db = Db::sqlite();
    let lease = ["--lease-s", "1", "--poll-interval-ms", "100"];
    let mut server = Server::start(&db, &lease);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let sl = api.upload_limits(&rig).await;
    let csv = synthetic_trace(240.0, 100.0);
    let tr = api.upload_trace(&rig, &csv).await;
    let body = json!({"trace_id": tr["id"], "sticking_limits_id": sl["id"], "family": "auto", "seed": 9,
                      "options": {"max_evaluations": 1_000_000}});
    let fit = api.create_fit(&body).await;
    let id = fit["id"].as_str().unwrap().to_string();
    api.wait_fit(&id, Duration::from_secs(30), |f| {
        f["status"] == "running" && f["progress"]["evaluations"].as_i64() > Some(0)
    })
    .await;
    server.kill();

    let server = Server::start(&db, &lease);
    let api = Api {
        base: server.base.clone(),
        ..api
    };
    let f = api.wait_fit(&id, Duration::from_secs(240), is_final).await;
    assert_eq!(f["status"], "succeeded", "{f}\n{}", server.log_text());
    assert_eq!(
        f["attempts"], 2,
        "re-claimed once after the lease expired: {f}"
    );
    // Nothing lost: the uploads and the model are all there.
    let t: Value = api
        .get(&format!(
            "/v1/rigs/{rig}/traces/{}",
            tr["id"].as_str().unwrap()
        ))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(t["rows"], tr["rows"]);
    assert_eq!(t["analysis"], tr["analysis"]);
    let m = api
        .get(&format!("/v1/models/{}", f["model_id"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(m.status(), 200);
}

#[tokio::test]
async fn sigterm_requeues_a_running_fit_and_the_next_start_completes_it() {
    let db = Db::sqlite();
    let grace = Duration::from_secs(1);
    let mut server = Server::start(
        &db,
        &["--shutdown-grace-s", "1", "--poll-interval-ms", "100"],
    );
    let api = Api::new(&server, &token(&db, "lab"));
    let trace = setup_long(&api).await;
    let fit = api.create_fit(&long_fit_body(&trace)).await;
    let id = fit["id"].as_str().unwrap().to_string();
    api.wait_fit(&id, Duration::from_secs(30), |f| f["status"] == "running")
        .await;
    // Mid-search: the fit does not end by itself within the grace, so the
    // exit is the grace's doing (the job is given back at its end, not when
    // the fit next looks at its flag).
    tokio::time::sleep(Duration::from_millis(500)).await;
    let sent = Instant::now();
    let status = server.terminate(Duration::from_secs(30));
    let took = sent.elapsed();
    assert!(
        status.success(),
        "clean exit on SIGTERM: {status:?}\n{}",
        server.log_text()
    );
    assert!(
        took < grace + Duration::from_secs(2),
        "SIGTERM took {took:?} with a grace of {grace:?}"
    );
    assert!(
        server.log_text().contains("requeued"),
        "{}",
        server.log_text()
    );

    // Restarted (no lease to wait for: it was released), the fit runs again to the end.
    let server = Server::start(&db, &["--poll-interval-ms", "100"]);
    let api = Api {
        base: server.base.clone(),
        ..api
    };
    let f = api.wait_fit(&id, Duration::from_secs(240), is_final).await;
    assert_eq!(f["status"], "succeeded", "{f}");
    assert_eq!(
        f["attempts"], 1,
        "a release does not count as a failed attempt: {f}"
    );
}
