//! A fit's figures and report, and the figure of a sticking-limits upload:
//! served as SVG / HTML, listed, lab-scoped like every other resource.

use std::time::Duration;

use serde_json::{json, Value};

use crate::support::*;

async fn get_text(api: &Api, path: &str) -> (u16, String, String) {
    let r = api.get(path).send().await.unwrap();
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    (status, ct, r.text().await.unwrap())
}

async fn plots_of_a_fit(db: Db) {
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab-a"));
    let other = Api::new(&server, &token(&db, "lab-b"));
    let rig = api.create_rig().await;
    let sl = api.upload_limits(&rig).await;
    let sl_id = sl["id"].as_str().unwrap();
    let tr = api.upload_trace(&rig, &synthetic_trace(30.0, 50.0)).await;

    // The rig's uploads, oldest first, without bodies; another lab's rig is
    // as unknown as a random id.
    let ups: Value = api
        .get(&format!("/v1/rigs/{rig}/uploads"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let kinds: Vec<&str> = ups["uploads"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["sticking_limits", "trace"]);
    assert_eq!(
        ups["uploads"][0]["href"],
        format!("/v1/rigs/{rig}/sticking-limits/{sl_id}")
    );
    assert_eq!(ups["uploads"][1]["rejected"], false);
    let a = problem(
        other
            .get(&format!("/v1/rigs/{rig}/uploads"))
            .send()
            .await
            .unwrap(),
        404,
    )
    .await;
    let b = problem(
        other.get("/v1/rigs/nope/uploads").send().await.unwrap(),
        404,
    )
    .await;
    assert_eq!(a["detail"], b["detail"]);

    // The sticking limits' figure, at once.
    let (s, ct, svg) = get_text(
        &api,
        &format!("/v1/rigs/{rig}/sticking-limits/{sl_id}/plot.svg"),
    )
    .await;
    assert_eq!((s, ct.as_str()), (200, "image/svg+xml"));
    assert!(svg.starts_with("<svg") && svg.contains("Fs+ per row") && svg.contains("Fs- bound"));

    let fit = api
        .create_fit(&json!({"trace_id": tr["id"], "sticking_limits_id": sl_id, "family": "stiction", "options": {"max_evaluations": 300}}))
        .await;
    let fit_id = fit["id"].as_str().unwrap().to_string();
    // Before it has succeeded (or while it runs) there is nothing to draw.
    let early = api
        .get(&format!("/v1/fits/{fit_id}/plots"))
        .send()
        .await
        .unwrap();
    if early.status() != 200 {
        problem(early, 409).await;
    }
    let done = api
        .wait_fit(&fit_id, Duration::from_secs(120), is_final)
        .await;
    assert_eq!(done["status"], "succeeded", "{done}");

    let list: Value = api
        .get(&format!("/v1/fits/{fit_id}/plots"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let names: Vec<&str> = list["plots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "trace",
            "friction",
            "static-levels",
            "iteration-map",
            "verification"
        ]
    );
    for p in list["plots"].as_array().unwrap() {
        let href = p["href"].as_str().unwrap();
        assert!(p["title"].as_str().unwrap().len() > 5);
        let (s, ct, svg) = get_text(&api, href).await;
        assert_eq!((s, ct.as_str()), (200, "image/svg+xml"), "{href}");
        assert!(svg.starts_with("<svg") && svg.contains("<title>"), "{href}");
        assert!(
            svg.contains("<polyline") || svg.contains("<circle"),
            "{href}"
        );
    }
    let (_, _, trace_svg) = get_text(&api, &format!("/v1/fits/{fit_id}/plots/trace.svg")).await;
    assert!(trace_svg.contains("model, simulated per slip"));

    // The report: self-contained HTML with every figure inline.
    let (s, ct, html) = get_text(&api, list["report_href"].as_str().unwrap()).await;
    assert_eq!((s, ct.as_str()), (200, "text/html; charset=utf-8"));
    assert_eq!(html.matches("<svg").count(), names.len());
    assert!(html.contains("Compensation") && html.contains(tr["id"].as_str().unwrap()));

    // Unknown figure names: 404 problems.
    for bad in ["nonsense.svg", "trace", "trace.png", "..%2Ftrace.svg"] {
        problem(
            api.get(&format!("/v1/fits/{fit_id}/plots/{bad}"))
                .send()
                .await
                .unwrap(),
            404,
        )
        .await;
    }
    // Another lab's ids answer exactly as random ids do.
    let random = "00000000000000000000000000000000";
    for (mine, theirs) in [
        (
            format!("/v1/fits/{random}/plots"),
            format!("/v1/fits/{fit_id}/plots"),
        ),
        (
            format!("/v1/fits/{random}/plots/trace.svg"),
            format!("/v1/fits/{fit_id}/plots/trace.svg"),
        ),
        (
            format!("/v1/fits/{random}/report.html"),
            format!("/v1/fits/{fit_id}/report.html"),
        ),
        (
            format!("/v1/rigs/{rig}/sticking-limits/{random}/plot.svg"),
            format!("/v1/rigs/{rig}/sticking-limits/{sl_id}/plot.svg"),
        ),
    ] {
        let a = problem(other.get(&mine).send().await.unwrap(), 404).await;
        let b = problem(other.get(&theirs).send().await.unwrap(), 404).await;
        assert_eq!(a["detail"], b["detail"], "{theirs}");
        assert_eq!(a["type"], b["type"]);
    }
    // Without a token: 401.
    let r = client()
        .get(server.url(&format!("/v1/fits/{fit_id}/plots")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);

    // In the contract.
    let doc: Value = client()
        .get(server.url("/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    for p in [
        "/v1/fits/{id}/plots",
        "/v1/fits/{id}/plots/{file}",
        "/v1/fits/{id}/report.html",
        "/v1/rigs/{id}/sticking-limits/{dataset_id}/plot.svg",
    ] {
        assert!(doc["paths"].get(p).is_some(), "OpenAPI lacks {p}");
    }
}

#[tokio::test]
async fn plots_and_report_on_sqlite() {
    plots_of_a_fit(Db::sqlite()).await;
}

#[tokio::test]
async fn plots_and_report_on_postgres() {
    plots_of_a_fit(Db::postgres().await).await;
}

/// The page and its assets: public, embedded, under their own CSP.
#[tokio::test]
async fn the_web_page_is_served() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let http = client();
    for (path, ct, needle) in [
        (
            "/",
            "text/html; charset=utf-8",
            "<script type=\"module\" src=\"/ui/app.js\">",
        ),
        ("/ui/app.js", "text/javascript; charset=utf-8", "/v1/rigs"),
        ("/ui/app.css", "text/css; charset=utf-8", ".layout"),
    ] {
        let r = http.get(server.url(path)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
        assert_eq!(r.headers()["content-type"], ct, "{path}");
        let csp = r.headers()["content-security-policy"]
            .to_str()
            .unwrap()
            .to_string();
        assert!(
            csp.contains("script-src 'self'") && !csp.contains("unsafe-eval"),
            "{csp}"
        );
        assert!(r.text().await.unwrap().contains(needle), "{path}");
    }
}
