//! The hardening defects of issue 9, each reproduced over TCP against the
//! real binary and a real database.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::support::*;

async fn sqlite_pool(db: &Db) -> sqlx::SqlitePool {
    sqlx::SqlitePool::connect(&db.url).await.unwrap()
}

fn host_port(server: &Server) -> String {
    server.base.trim_start_matches("http://").to_string()
}

/// Sends raw bytes and reads until the server closes or `within` passes:
/// (what was read, how long the connection stayed open).
fn raw_exchange(server: &Server, send: &[u8], within: Duration) -> (String, Duration) {
    let mut s = TcpStream::connect(host_port(server)).unwrap();
    s.set_read_timeout(Some(within)).unwrap();
    let start = Instant::now();
    // A server that refuses the request may close before reading it all.
    let _ = s.write_all(send);
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(_) => break,
        }
        if start.elapsed() > within {
            break;
        }
    }
    (String::from_utf8_lossy(&out).into_owned(), start.elapsed())
}

/// Issue 9.2: a key whose request was cut off (here: the row a kill -9
/// leaves, reserved and never answered) expires; the retry runs once and is
/// then replayed.
#[tokio::test]
async fn an_idempotency_reservation_cut_off_expires() {
    let db = Db::sqlite();
    let server = Server::start(&db, &["--idempotency-reservation-s", "1"]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let path = format!("/v1/rigs/{rig}/sticking-limits");
    let body = table_3_1();
    let pool = sqlite_pool(&db).await;
    let (lab_id,): (String,) = sqlx::query_as("SELECT id FROM labs WHERE name = 'lab'")
        .fetch_one(&pool)
        .await
        .unwrap();
    sqlx::query(
        "INSERT INTO idempotency_keys (lab_id, route, key, request_hash, created_at_ms) VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(&lab_id)
    .bind(format!("POST /v1/rigs/{rig}/sticking-limits"))
    .bind("cut-off")
    .bind(stickslip_server::http::request_hash(&[body.as_bytes()]))
    .bind(stickslip_server::store::now_ms())
    .execute(&pool)
    .await
    .unwrap();
    let send = || {
        api.post_csv(&path, &body)
            .header("idempotency-key", "cut-off")
            .send()
    };
    // Within the reservation: still in progress.
    problem(send().await.unwrap(), 409).await;
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let first = send().await.unwrap();
    assert_eq!(first.status(), 201, "the expired reservation runs again");
    assert!(first.headers().get("idempotent-replayed").is_none());
    let first: Value = first.json().await.unwrap();
    let again = send().await.unwrap();
    assert_eq!(again.status(), 201);
    assert_eq!(again.headers()["idempotent-replayed"], "true");
    assert_eq!(
        again.json::<Value>().await.unwrap(),
        first,
        "replayed, not run twice"
    );
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM datasets")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(n, 1, "one dataset");
}

/// Issue 9.3: a raw row whose result was never committed (kill -9 between
/// the two commits) is recomputed from its stored input, not answered 422.
#[tokio::test]
async fn a_raw_row_without_its_result_is_recomputed() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let sl = api.upload_limits(&rig).await;
    let tr = api.upload_trace(&rig, &synthetic_trace(5.0, 50.0)).await;
    // The state after the crash: the raw rows without their results.
    let pool = sqlite_pool(&db).await;
    sqlx::query("DELETE FROM dataset_results")
        .execute(&pool)
        .await
        .unwrap();
    let sl_path = format!(
        "/v1/rigs/{rig}/sticking-limits/{}",
        sl["id"].as_str().unwrap()
    );
    let r = api.get(&sl_path).send().await.unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let got: Value = r.json().await.unwrap();
    assert_eq!(got["estimate"], sl["estimate"]);
    let tr_path = format!("/v1/rigs/{rig}/traces/{}", tr["id"].as_str().unwrap());
    let got: Value = api
        .get(&tr_path)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(got["analysis"], tr["analysis"], "{got}");
    // Stored again, and a fit can use them.
    let (n,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM dataset_results WHERE derived IS NOT NULL")
            .fetch_one(&pool)
            .await
            .unwrap();
    assert_eq!(n, 2);
    sqlx::query("DELETE FROM dataset_results")
        .execute(&pool)
        .await
        .unwrap();
    api.create_fit(&json!({"trace_id": tr["id"], "sticking_limits_id": sl["id"], "family": "coulomb", "options": {"max_evaluations": 300}}))
        .await;
}

/// Issue 9.4: an error echoing a value over 1 MiB is a complete, short
/// problem; malformed and oversized request heads are problems too.
#[tokio::test]
async fn huge_echoes_and_bad_heads_are_complete_problems() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let huge = "9".repeat(1_500_000) + "x";
    let mut bad = rig_body();
    bad["mass_kg"] = json!(huge);
    let r = api
        .post_json("/v1/rigs", &bad)
        .header("x-request-id", "req-big")
        .send()
        .await
        .unwrap();
    let text_len = r.content_length();
    let p = problem(r, 422).await;
    assert_eq!(p["request_id"], "req-big", "{p}");
    assert!(
        p.to_string().len() < 4096,
        "{:?} {}",
        text_len,
        p.to_string().len()
    );
    let csv = format!("kp,x_low,x_high\n10,-0.1,0.1\n12,{huge},0.1\n");
    let p = problem(
        api.post_csv(&format!("/v1/rigs/{rig}/sticking-limits"), &csv)
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert!(p.to_string().len() < 4096);
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    assert_eq!(p["errors"][0]["column"], "x_low", "{p}");

    for (req, status) in [
        (
            b"GET /healthz HTTP/1.1\r\nHost: x\r\nbad header\r\n\r\n".to_vec(),
            400,
        ),
        (oversized_head(), 431),
    ] {
        let (resp, _) = raw_exchange(&server, &req, Duration::from_secs(10));
        assert!(
            resp.starts_with(&format!("HTTP/1.1 {status} ")),
            "{}",
            &resp[..resp.len().min(300)]
        );
        let lower = resp.to_ascii_lowercase();
        assert!(
            lower.contains("content-type: application/problem+json"),
            "{resp}"
        );
        let body: Value = serde_json::from_str(resp.split("\r\n\r\n").nth(1).unwrap()).unwrap();
        assert_eq!(body["status"], status);
        assert!(body["detail"].is_string());
    }
}

/// A request head that fills hyper's whole read buffer (8192 + 4096 * 100
/// bytes) without ending: refused as too large once all of it is read, so
/// the server closes with nothing left unread (no reset losing the answer).
fn oversized_head() -> Vec<u8> {
    let mut head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: ".to_vec();
    head.resize(8192 + 4096 * 100, b'a');
    head
}

/// Issue 9.5: a trickled head is cut off; a body that never comes is a 408.
#[tokio::test]
async fn slow_heads_and_missing_bodies_time_out() {
    let db = Db::sqlite();
    let server = Server::start(
        &db,
        &["--header-read-timeout-s", "1", "--body-read-timeout-s", "1"],
    );
    let tok = token(&db, "lab");
    // One header byte every 200 ms.
    let mut s = TcpStream::connect(host_port(&server)).unwrap();
    let start = Instant::now();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        .unwrap();
    let closed = loop {
        std::thread::sleep(Duration::from_millis(200));
        if s.write_all(b"X").is_err() || start.elapsed() > Duration::from_secs(8) {
            break start.elapsed();
        }
        s.set_read_timeout(Some(Duration::from_millis(1))).unwrap();
        let mut b = [0u8; 16];
        if let Ok(0) = s.read(&mut b) {
            break start.elapsed();
        }
    };
    assert!(
        closed < Duration::from_secs(5),
        "the trickled head held the connection {closed:?}"
    );
    // A body announced and never sent.
    let req = format!(
        "POST /v1/rigs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {tok}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{"
    );
    let (resp, took) = raw_exchange(&server, req.as_bytes(), Duration::from_secs(10));
    assert!(resp.starts_with("HTTP/1.1 408 "), "{resp}");
    assert!(
        resp.to_ascii_lowercase()
            .contains("application/problem+json"),
        "{resp}"
    );
    assert!(took < Duration::from_secs(5), "{took:?}");
}

/// Issue 9.6: a complete SPEC §6 document naming another law or
/// implementation than the rig's defaults stands for itself.
#[tokio::test]
async fn a_complete_metadata_document_stands_for_itself() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let csv = synthetic_trace(5.0, 50.0);
    let quant = json!({"position_m": 0.000245, "force_n": 0.0037, "force_rounding": "floor"});
    for controller in [
        json!({"law": "pd", "implementation": "continuous", "kp": 20.0, "kd": 0.5, "force_limit_n": 7.6}),
        json!({"law": "compensated", "implementation": "sampled", "kp": 20.0, "kd": 0.5, "rate_hz": 200.0,
               "fs_plus_tilde_n": 1.7, "fs_minus_tilde_n": -1.4, "force_limit_n": 7.6}),
    ] {
        let doc = json!({"mass_kg": 1.375, "controller": controller, "quantization": quant,
                         "initial_state": {"x_m": 0.3, "v_mps": 0.0}});
        let r = api
            .post_csv(&format!("/v1/rigs/{rig}/traces"), &csv)
            .header("experiment-metadata", doc.to_string())
            .send()
            .await
            .unwrap();
        let status = r.status();
        let body: Value = r.json().await.unwrap();
        assert_eq!(status, 201, "{body}");
        let got = &body["experiment"]["controller"];
        for (k, v) in doc["controller"].as_object().unwrap() {
            assert_eq!(&got[k], v, "{k}: {body}");
        }
        assert!(got.get("ki").is_none(), "{body}");
        if doc["controller"]["implementation"] == "continuous" {
            assert!(got.get("rate_hz").is_none(), "{body}");
        }
    }
    // Only the law named: the rest of the rig's settings that a PD takes.
    let r = api
        .post_csv(&format!("/v1/rigs/{rig}/traces"), &csv)
        .header("experiment-metadata", r#"{"controller":{"law":"pd"}}"#)
        .send()
        .await
        .unwrap();
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["experiment"]["controller"]["rate_hz"], 200.0, "{body}");
    assert!(
        body["experiment"]["controller"].get("ki").is_none(),
        "{body}"
    );
}

/// Issue 9.7: invalid UTF-8 and an unterminated quote name line and column.
#[tokio::test]
async fn utf8_and_quote_errors_name_line_and_column() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    let rig = api.create_rig().await;
    let path = format!("/v1/rigs/{rig}/sticking-limits");
    let mut body = b"kp,x_low,x_high\n10,-0.1,0.1\n12,-0.".to_vec();
    body.extend_from_slice(&[0xff, 0xfe]);
    body.extend_from_slice(b"2,0.1\n");
    let p = problem(
        api.post(&path)
            .header("content-type", "text/csv")
            .body(body)
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    assert_eq!(p["errors"][0]["column"], "x_low", "{p}");
    assert!(!p["detail"].as_str().unwrap().contains("index"), "{p}");
    let p = problem(
        api.post_csv(
            &path,
            "kp,x_low,x_high\n10,-0.1,0.1\n12,-0.2,\"0.1\n14,-0.3,0.2\n",
        )
        .send()
        .await
        .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    assert_eq!(p["errors"][0]["column"], "x_high", "{p}");
    // The same for a trace.
    let mut body = b"t,x,u\n0,0.3,0\n0.1,0.3,".to_vec();
    body.push(0xc3);
    body.extend_from_slice(b"\n");
    let p = problem(
        api.post(&format!("/v1/rigs/{rig}/traces"))
            .header("content-type", "text/csv")
            .body(body)
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(p["errors"][0]["line"], 3, "{p}");
    assert_eq!(p["errors"][0]["column"], "u", "{p}");
}

/// Issue 9.8: a database outage is a 503 problem with Retry-After, and
/// `/readyz` does not echo the database's own error.
#[tokio::test]
async fn a_database_outage_is_503_with_retry_after() {
    // PostgreSQL: the server's role is refused and its connections ended.
    let base = pg_base_url();
    let admin = sqlx::PgPool::connect(&base).await.unwrap();
    let name = format!("out_{}", uuid::Uuid::new_v4().simple());
    for q in [
        format!("CREATE ROLE {name} LOGIN"),
        format!("CREATE SCHEMA {name} AUTHORIZATION {name}"),
    ] {
        sqlx::query(&q).execute(&admin).await.unwrap();
    }
    let url = {
        let rest = base
            .split_once('@')
            .map(|(_, r)| r)
            .unwrap_or("127.0.0.1:5432/test");
        let sep = if rest.contains('?') { '&' } else { '?' };
        format!("postgres://{name}@{rest}{sep}options=-c%20search_path%3D{name}")
    };
    let db = Db::at(url);
    let server = Server::start(&db, &[]);
    let api = Api::new(&server, &token(&db, "lab"));
    api.create_rig().await;
    for q in [
        format!("ALTER ROLE {name} NOLOGIN"),
        format!("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE usename = '{name}'"),
    ] {
        sqlx::query(&q).execute(&admin).await.unwrap();
    }
    let r = api.post_json("/v1/rigs", &rig_body()).send().await.unwrap();
    let retry = r
        .headers()
        .get("retry-after")
        .map(|v| v.to_str().unwrap().to_string());
    let p = problem(r, 503).await;
    assert!(retry.is_some(), "{p}");
    let r = client().get(server.url("/readyz")).send().await.unwrap();
    let p = problem(r, 503).await;
    assert_eq!(p["detail"], "database unavailable", "{p}");
    assert!(!p.to_string().contains(&name));
    drop(server);
    for q in [
        format!("DROP SCHEMA {name} CASCADE"),
        format!("DROP ROLE {name}"),
    ] {
        let _ = sqlx::query(&q).execute(&admin).await;
    }
}

/// Issue 9.9: token revoke at once; the scheme's case; two metadata
/// headers; a charset other than UTF-8.
#[tokio::test]
async fn revoke_scheme_case_two_metadata_headers_and_charset() {
    let db = Db::sqlite();
    let server = Server::start(&db, &[]);
    let tok = token(&db, "lab");
    let api = Api::new(&server, &tok);
    let rig = api.create_rig().await;
    for scheme in ["BEARER", "bEaReR"] {
        let r = api
            .http
            .get(api.url("/v1/rigs"))
            .header("authorization", format!("{scheme} {tok}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{scheme}");
    }
    let r = api
        .post_csv(
            &format!("/v1/rigs/{rig}/traces"),
            &synthetic_trace(1.0, 50.0),
        )
        .header("experiment-metadata", initial_state_header())
        .header("experiment-metadata", initial_state_header())
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["errors"][0]["column"], "Experiment-Metadata", "{p}");
    let r = api
        .post(&format!("/v1/rigs/{rig}/sticking-limits"))
        .header("content-type", "text/csv; charset=iso-8859-1")
        .body(table_3_1())
        .send()
        .await
        .unwrap();
    problem(r, 415).await;
    let r = api
        .post(&format!("/v1/rigs/{rig}/sticking-limits"))
        .header("content-type", "text/csv; charset=\"UTF-8\"")
        .body(table_3_1())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    // Revoked: the next request is refused, without waiting for a cache.
    let out = std::process::Command::new(BIN)
        .current_dir(db.dir.path())
        .args([
            "token",
            "revoke",
            "--token",
            &tok,
            "--database-url",
            &db.url,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    problem(api.get("/v1/rigs").send().await.unwrap(), 401).await;
}
