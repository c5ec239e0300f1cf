//! What got in a new lab user's way (issue 10): budgets that say when they
//! are capped, one default family, a trace with nothing to fit refused at
//! once, a queued fit's place, and errors that say what to change.

use std::time::Duration;

use serde_json::{json, Value};

use crate::support::*;

#[tokio::test]
async fn fit_requests_default_to_auto_and_say_when_a_budget_is_capped() {
    let db = Db::sqlite();
    let server = Server::start(&db, &["--workers", "1", "--fit-time-budget-s", "60"]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let tr = api.upload_trace(&rig, &synthetic_trace(240.0, 100.0)).await;
    let big = json!({"trace_id": tr["id"], "seed": 1,
                     "options": {"max_evaluations": 1_000_000, "time_budget_s": 100000}});
    let running = api.create_fit(&big).await;
    assert_eq!(running["family"], "auto", "{running}");
    let codes = |f: &Value| -> Vec<String> {
        f["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w["code"].as_str().unwrap().to_string())
            .collect()
    };
    assert!(
        codes(&running).contains(&"time_budget_capped".to_string()),
        "{running}"
    );
    let id = running["id"].as_str().unwrap();
    assert_eq!(running["options"]["time_budget_s"], 60.0);
    let w = &running["warnings"].as_array().unwrap()[0];
    assert!(
        w["message"].as_str().unwrap().contains("100000"),
        "{running}"
    );
    // The same on a later read.
    assert!(codes(&api.fit(id).await).contains(&"time_budget_capped".to_string()));

    // One worker, busy: the next fit is queued first in line, and says so.
    api.wait_fit(id, Duration::from_secs(30), |f| f["status"] == "running")
        .await;
    let queued = api.create_fit(&big).await;
    let qid = queued["id"].as_str().unwrap();
    assert_eq!(queued["progress"]["queue_position"], 0, "{queued}");
    let third = api.create_fit(&big).await;
    assert_eq!(third["progress"]["queue_position"], 1, "{third}");
    let running = api.fit(id).await;
    assert!(running["progress"]["queue_position"].is_null(), "{running}");
    assert_eq!(running["progress"]["max_evaluations"], 20_000);
    assert_eq!(running["progress"]["time_budget_s"], 60.0);
    for f in [id, qid, third["id"].as_str().unwrap()] {
        let r = api
            .post(&format!("/v1/fits/{f}/cancel"))
            .send()
            .await
            .unwrap();
        assert!(r.status().is_success());
    }
}

#[tokio::test]
async fn a_settled_trace_is_refused_at_once() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let mut csv = String::from("t,x,u\n");
    for k in 0..400 {
        csv.push_str(&format!("{},0.01,-0.2\n", k as f64 * 0.125));
    }
    let tr = api.upload_trace(&rig, &csv).await;
    assert_eq!(tr["analysis"]["motion"], "settled", "{tr}");
    let p = problem(
        api.post_json("/v1/fits", &json!({"trace_id": tr["id"]}))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["column"], "trace_id", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("settled"), "{p}");
}

/// A budget too small to report the families' best points is refused when
/// it is asked for (naming the minimum the core computes), not when the job
/// runs; the smallest accepted one is queued.
#[tokio::test]
async fn a_budget_too_small_to_report_is_refused_at_once() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let tr = api.upload_trace(&rig, &synthetic_trace(20.0, 100.0)).await;
    let minimum = identify::fit::minimum_evaluations(
        identify::fit::FamilyChoice::Auto,
        &identify::fit::StaticLevels::Fitted,
    );
    let body = |n: u64| json!({"trace_id": tr["id"], "options": {"max_evaluations": n}});
    let p = problem(
        api.post_json("/v1/fits", &body(minimum - 1))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["column"], "options.max_evaluations", "{p}");
    let detail = p["detail"].as_str().unwrap();
    assert!(detail.contains(&format!("at least {minimum}")), "{p}");
    let accepted = api.create_fit(&body(minimum)).await;
    assert!(accepted["id"].is_string(), "{accepted}");
}

#[tokio::test]
async fn json_and_csv_errors_say_what_to_change() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    // A bad family is a document error naming the field, not an "upload".
    let p = problem(
        api.post_json("/v1/fits", &json!({"trace_id": "x", "family": "stribeck"}))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["title"], "Invalid document", "{p}");
    assert_eq!(p["errors"][0]["column"], "family", "{p}");
    assert!(p["type"].as_str().unwrap().ends_with("invalid-document"));
    // Not JSON at all: 400, and still `errors[]` with the line.
    let r = api
        .post("/v1/fits")
        .header("content-type", "application/json")
        .body("{\n  \"trace_id\": \n")
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    // A byte-order mark before a JSON body is accepted.
    let mut body = "\u{feff}".as_bytes().to_vec();
    body.extend(serde_json::to_vec(&rig_body()).unwrap());
    let r = api
        .post("/v1/rigs")
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    // A spreadsheet's export: `;` separators.
    let p = problem(
        api.post_csv(
            &format!("/v1/rigs/{rig}/traces"),
            "t;x;u\n0;0,1;1\n0,1;0,2;1\n",
        )
        .send()
        .await
        .unwrap(),
        422,
    )
    .await;
    let detail = p["detail"].as_str().unwrap();
    assert!(
        detail.contains("the header has one column \"t;x;u\": the separator must be a comma"),
        "{p}"
    );
    assert_eq!(p["errors"][0]["line"], 1, "{p}");
    // Header case and an ignored column are fine.
    let csv = synthetic_trace(60.0, 100.0).replacen("t,x,u", "T,X,U", 1);
    api.upload_trace(&rig, &csv).await;
}

#[tokio::test]
async fn lists_are_newest_first_a_page_at_a_time() {
    let db = Db::sqlite();
    let server = Server::start(&db, &["--workers", "1"]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let csv = synthetic_trace(60.0, 100.0);
    let mut traces = Vec::new();
    for _ in 0..3 {
        traces.push(api.upload_trace(&rig, &csv).await["id"].clone());
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let limits = api.upload_limits(&rig).await["id"].clone();
    let get = |path: String| {
        let api = &api;
        async move {
            let r = api.get(&path).send().await.unwrap();
            assert_eq!(r.status(), 200, "{path}");
            r.json::<Value>().await.unwrap()
        }
    };
    let page = get(format!("/v1/rigs/{rig}/traces?limit=2")).await;
    let ids: Vec<&Value> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| &i["id"])
        .collect();
    assert_eq!(ids, [&traces[2], &traces[1]], "{page}");
    assert_eq!(page["items"][0]["status"], "accepted");
    let next = page["next"].as_str().unwrap();
    let page = get(format!("/v1/rigs/{rig}/traces?limit=2&before={next}")).await;
    assert_eq!(page["items"].as_array().unwrap().len(), 1, "{page}");
    assert_eq!(page["items"][0]["id"], traces[0]);
    assert!(page["next"].is_null(), "{page}");
    let page = get(format!("/v1/rigs/{rig}/sticking-limits")).await;
    assert_eq!(page["items"][0]["id"], limits, "{page}");
    assert_eq!(page["items"].as_array().unwrap().len(), 1);

    let body = json!({"trace_id": traces[0], "options": {"max_evaluations": 1_000_000}});
    let first = api.create_fit(&body).await["id"].clone();
    tokio::time::sleep(Duration::from_millis(5)).await;
    let second = api.create_fit(&body).await["id"].clone();
    let page = get("/v1/fits".to_string()).await;
    let ids: Vec<&Value> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| &i["id"])
        .collect();
    assert_eq!(ids, [&second, &first], "{page}");
    for f in [&first, &second] {
        api.post(&format!("/v1/fits/{}/cancel", f.as_str().unwrap()))
            .send()
            .await
            .unwrap();
    }

    let p = problem(
        api.get(&format!("/v1/rigs/{rig}/traces?limit=0"))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["column"], "limit", "{p}");
    let other = Api::new(&server, &token(&db, "other"));
    problem(
        other
            .get(&format!("/v1/rigs/{rig}/traces"))
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
}
