//! `POST /v1/rigs/{id}/traces/{trace_id}/evaluate`: a given model's misfit
//! to a stored trace.

use serde_json::{json, Value};

use crate::support::*;

/// Table 4.11's stiction model: the one `synthetic_trace` simulates.
fn table_4_11() -> Value {
    json!({
        "family": "stiction", "fs_plus_n": 1.744, "fs_minus_n": -1.439, "alpha_mps": 0.01,
        "slip_plus":  {"f0_n": 1.69,  "df_n": 0.0, "v0_mps": 0.1,  "b_nspm": 20.0},
        "slip_minus": {"f0_n": -1.39, "df_n": 0.0, "v0_mps": -0.1, "b_nspm": 3.0}
    })
}

#[tokio::test]
async fn a_model_is_evaluated_against_a_stored_trace() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab-a"));
    let rig = api.create_rig().await;
    let trace = api.upload_trace(&rig, &synthetic_trace(60.0, 100.0)).await;
    let tr = trace["id"].as_str().unwrap();
    let path = format!("/v1/rigs/{rig}/traces/{tr}/evaluate");

    // The true model explains its own trace; a wrong one much less.
    let r = api.post_json(&path, &table_4_11()).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let good: Value = r.json().await.unwrap();
    assert!(good["dof"].as_u64().unwrap() > 0, "{good}");
    let groups = good["groups"].as_array().unwrap();
    assert!(!groups.is_empty(), "{good}");
    for g in groups {
        assert!(g["kind"].is_string() && g["label"].is_string(), "{g}");
        assert!(g["chi2"].is_number() && g["count"].is_number(), "{g}");
    }
    let mut wrong = table_4_11();
    wrong["slip_plus"]["b_nspm"] = json!(2.0);
    wrong["slip_minus"]["b_nspm"] = json!(30.0);
    let bad: Value = api
        .post_json(&path, &wrong)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        bad["chi2"].as_f64().unwrap() > good["chi2"].as_f64().unwrap(),
        "{good}\n{bad}"
    );

    // The `model` of a fitted model is the same document: it round-trips.
    let m = api
        .post_json(&path, &good_model_shape())
        .send()
        .await
        .unwrap();
    assert_eq!(m.status(), 200);

    // A bad model names the field.
    let mut neg = table_4_11();
    neg["slip_minus"]["f0_n"] = json!(1.39);
    let p = problem(api.post_json(&path, &neg).send().await.unwrap(), 422).await;
    assert_eq!(p["errors"][0]["column"], "slip_minus.f0_n", "{p}");
    let mut typo = table_4_11();
    typo["slip_plus"]["fk_n"] = json!(1.0);
    let p = problem(api.post_json(&path, &typo).send().await.unwrap(), 422).await;
    assert_eq!(p["errors"][0]["column"], "slip_plus.fk_n", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("fk_n"), "{p}");
    let mut missing = table_4_11();
    missing.as_object_mut().unwrap().remove("alpha_mps");
    let p = problem(api.post_json(&path, &missing).send().await.unwrap(), 422).await;
    assert!(p["detail"].as_str().unwrap().contains("alpha_mps"), "{p}");
    let r = api
        .post(&path)
        .header("content-type", "application/json")
        .body("{not json")
        .send()
        .await
        .unwrap();
    problem(r, 400).await;
    let r = api
        .post(&path)
        .header("content-type", "text/plain")
        .body(table_4_11().to_string())
        .send()
        .await
        .unwrap();
    problem(r, 415).await;

    // A trace with too few slips: 422.
    let flat: String = std::iter::once("t,x,u\n".to_string())
        .chain((0..200).map(|i| format!("{},0.3,-1.0\n", i as f64 * 0.01)))
        .collect();
    let still = api.upload_trace(&rig, &flat).await;
    let p = problem(
        api.post_json(
            &format!(
                "/v1/rigs/{rig}/traces/{}/evaluate",
                still["id"].as_str().unwrap()
            ),
            &table_4_11(),
        )
        .send()
        .await
        .unwrap(),
        422,
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("slip"), "{p}");

    // Unknown ids, another lab's ids, and no token.
    problem(
        api.post_json(
            &format!("/v1/rigs/{rig}/traces/nope/evaluate"),
            &table_4_11(),
        )
        .send()
        .await
        .unwrap(),
        404,
    )
    .await;
    let other = Api::new(&server, &token(&db, "lab-b"));
    problem(
        other.post_json(&path, &table_4_11()).send().await.unwrap(),
        404,
    )
    .await;
    // ... even with a bad body.
    problem(other.post_json(&path, &neg).send().await.unwrap(), 404).await;
    let other_rig = other.create_rig().await;
    problem(
        other
            .post_json(
                &format!("/v1/rigs/{other_rig}/traces/{tr}/evaluate"),
                &table_4_11(),
            )
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    let r = client()
        .post(server.url(&path))
        .json(&table_4_11())
        .send()
        .await
        .unwrap();
    problem(r, 401).await;
}

/// A model document as `GET /v1/models/{id}` shows it (every field explicit).
fn good_model_shape() -> Value {
    let m = stickslip_server::wire::parse_model_json(&table_4_11().to_string()).unwrap();
    stickslip_server::wire::model_to_json(&m)
}
