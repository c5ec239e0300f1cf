//! Issue 9, defect 1: a trace whose simulation would be absurd (a time column
//! reaching 1e308, or more controller periods than a fit can simulate) is
//! refused at upload, naming the `t` column and the controller's rate.

use crate::support::*;

async fn refused(api: &Api, rig: &str, csv: &str) -> serde_json::Value {
    let resp = api
        .post_csv(&format!("/v1/rigs/{rig}/traces"), csv)
        .header("experiment-metadata", initial_state_header())
        .send()
        .await
        .unwrap();
    problem(resp, 422).await
}

#[tokio::test]
async fn an_absurd_trace_is_refused_at_upload_naming_the_field() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;

    // The issue's trace: before, accepted, and every fit on it ran forever.
    let p = refused(&api, &rig, "t,x,u\n0,0.3,-6\n1,0.3,-6\n1e308,0.3,-6\n").await;
    assert_eq!(p["errors"][0]["column"], "t", "{p}");
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert!(
        m.contains("expected times within") && m.contains("controller.rate_hz"),
        "{p}"
    );

    // A short span at an epoch of 1e10 s: 5 ms is not resolved there.
    let p = refused(
        &api,
        &rig,
        "t,x,u\n1e10,0.3,-6\n10000000001,0.3,-6\n10000000002,0.3,-6\n",
    )
    .await;
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert!(m.contains("within ±2.252e9 s"), "{p}");

    // 1e6 s at the rig's 200 Hz: 2e8 periods, ten times the limit.
    let p = refused(&api, &rig, "t,x,u\n0,0.3,-6\n1,0.3,-6\n1e6,0.3,-6\n").await;
    assert_eq!(p["errors"][0]["column"], "t", "{p}");
    let m = p["errors"][0]["message"].as_str().unwrap();
    assert!(
        m.contains("at most 2e7 controller periods")
            && m.contains("100000 s at 200 Hz, controller.rate_hz"),
        "{p}"
    );
    assert!(p["detail"].as_str().unwrap().contains("column t"), "{p}");

    // A slower controller is allowed a longer trace: the limit is periods.
    let resp = api
        .post_csv(
            &format!("/v1/rigs/{rig}/traces"),
            "t,x,u\n0,0.3,-6\n1,0.3,-6\n1e6,0.3,-6\n",
        )
        .header(
            "experiment-metadata",
            r#"{"controller":{"rate_hz":10},"initial_state":{"x_m":0.3,"v_mps":0.0}}"#,
        )
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 201, "{}", resp.text().await.unwrap());

    // An ordinary trace is untouched.
    api.upload_trace(&rig, &synthetic_trace(20.0, 100.0)).await;
}
