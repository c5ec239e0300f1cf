//! Harness: start/stop the binary, tokens, HTTP helpers, SSE, synthetic data.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{json, Value};

pub const BIN: &str = env!("CARGO_BIN_EXE_stickslip");

pub fn pg_base_url() -> String {
    std::env::var("STICKSLIP_TEST_PG")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".into())
}

/// A database for one test: a temp SQLite file, or a fresh PostgreSQL schema
/// (dropped when this value drops).
pub struct Db {
    pub url: String,
    pub dir: tempfile::TempDir,
    pg_schema: Option<String>,
}

impl Db {
    pub fn sqlite() -> Db {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("stickslip.sqlite").display());
        Db {
            url,
            dir,
            pg_schema: None,
        }
    }

    /// A database at `url` that the test manages itself.
    pub fn at(url: String) -> Db {
        Db {
            url,
            dir: tempfile::tempdir().unwrap(),
            pg_schema: None,
        }
    }

    pub async fn postgres() -> Db {
        let base = pg_base_url();
        let admin = sqlx::PgPool::connect(&base).await.unwrap_or_else(|e| {
            panic!("PostgreSQL is not reachable at {base} ({e}); start it (see .ci/run) — these tests never skip")
        });
        let schema = format!("api_t_{}", uuid::Uuid::new_v4().simple());
        sqlx::query(&format!("CREATE SCHEMA {schema}"))
            .execute(&admin)
            .await
            .unwrap();
        admin.close().await;
        let sep = if base.contains('?') { '&' } else { '?' };
        let url = format!("{base}{sep}options=-c%20search_path%3D{schema}");
        Db {
            url,
            dir: tempfile::tempdir().unwrap(),
            pg_schema: Some(schema),
        }
    }
}

impl Drop for Db {
    fn drop(&mut self) {
        if let Some(schema) = self.pg_schema.take() {
            let _ = Command::new("psql")
                .arg(pg_base_url())
                .arg("-qc")
                .arg(format!("DROP SCHEMA IF EXISTS {schema} CASCADE"))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status();
        }
    }
}

/// A running `stickslip serve`.
pub struct Server {
    pub child: Child,
    pub base: String,
    pub log: PathBuf,
}

impl Server {
    pub fn start(db: &Db, extra: &[&str]) -> Server {
        Self::start_n(db, extra, 0)
    }

    fn start_n(db: &Db, extra: &[&str], n: usize) -> Server {
        let log = db
            .dir
            .path()
            .join(format!("server-{}-{n}.log", std::process::id()));
        let log = if log.exists() {
            return Self::start_n(db, extra, n + 1);
        } else {
            log
        };
        let mut child = Command::new(BIN)
            .current_dir(db.dir.path())
            .args([
                "serve",
                "--bind",
                "127.0.0.1:0",
                "--database-url",
                &db.url,
                "--log-format",
                "text",
            ])
            .args(extra)
            .env("RUST_LOG", "info,sqlx=warn")
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("start stickslip serve");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(addr) = line.strip_prefix("listening on ") {
                    let _ = tx.send(addr.trim().to_string());
                }
            }
        });
        let base = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(b) => b,
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "server did not report its address; log:\n{}",
                    std::fs::read_to_string(&log).unwrap_or_default()
                )
            }
        };
        Server { child, base, log }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGKILL: the process gets no chance to clean up.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then waits (bounded) for the exit.
    pub fn terminate(&mut self, within: Duration) -> std::process::ExitStatus {
        Command::new("kill")
            .arg("-TERM")
            .arg(self.pid().to_string())
            .status()
            .unwrap();
        let start = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return st;
            }
            assert!(
                start.elapsed() < within,
                "server did not exit within {within:?} of SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `stickslip token create --lab NAME --database-url URL`: the token on the last line of stdout.
pub fn token(db: &Db, lab: &str) -> String {
    let out = Command::new(BIN)
        .current_dir(db.dir.path())
        .args(["token", "create", "--lab", lab, "--database-url", &db.url])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "token create failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let last = stdout.lines().last().expect("a line").trim().to_string();
    assert!(
        last.starts_with("sst_") && last.len() == 68,
        "token line: {last:?}"
    );
    last
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

/// The lab's API, with its token.
#[derive(Clone)]
pub struct Api {
    pub http: reqwest::Client,
    pub base: String,
    pub token: String,
}

impl Api {
    pub fn new(server: &Server, token: &str) -> Api {
        Api {
            http: client(),
            base: server.base.clone(),
            token: token.to_string(),
        }
    }
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }
    pub fn get(&self, path: &str) -> reqwest::RequestBuilder {
        self.http.get(self.url(path)).bearer_auth(&self.token)
    }
    pub fn post(&self, path: &str) -> reqwest::RequestBuilder {
        self.http.post(self.url(path)).bearer_auth(&self.token)
    }
    pub fn post_json(&self, path: &str, body: &Value) -> reqwest::RequestBuilder {
        self.post(path).json(body)
    }
    pub fn post_csv(&self, path: &str, csv: &str) -> reqwest::RequestBuilder {
        self.post(path)
            .header("content-type", "text/csv")
            .body(csv.to_string())
    }

    pub async fn create_rig(&self) -> String {
        let r = self
            .post_json("/v1/rigs", &rig_body())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        r.json::<Value>().await.unwrap()["id"]
            .as_str()
            .unwrap()
            .to_string()
    }
    pub async fn upload_limits(&self, rig: &str) -> Value {
        let r = self
            .post_csv(&format!("/v1/rigs/{rig}/sticking-limits"), &table_3_1())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        r.json().await.unwrap()
    }
    pub async fn upload_trace(&self, rig: &str, csv: &str) -> Value {
        let r = self
            .post_csv(&format!("/v1/rigs/{rig}/traces"), csv)
            .header("experiment-metadata", initial_state_header())
            .send()
            .await
            .unwrap();
        let status = r.status();
        let body: Value = r.json().await.unwrap();
        assert_eq!(status, 201, "{body}");
        body
    }
    pub async fn create_fit(&self, body: &Value) -> Value {
        let r = self.post_json("/v1/fits", body).send().await.unwrap();
        let status = r.status();
        let loc = r
            .headers()
            .get("location")
            .map(|v| v.to_str().unwrap().to_string());
        let body: Value = r.json().await.unwrap();
        assert_eq!(status, 202, "{body}");
        assert_eq!(
            loc.as_deref(),
            Some(format!("/v1/fits/{}", body["id"].as_str().unwrap()).as_str())
        );
        body
    }
    pub async fn fit(&self, id: &str) -> Value {
        let r = self.get(&format!("/v1/fits/{id}")).send().await.unwrap();
        assert_eq!(r.status(), 200);
        r.json().await.unwrap()
    }
    /// Polls the fit until `pred` holds (bounded).
    pub async fn wait_fit(
        &self,
        id: &str,
        within: Duration,
        pred: impl Fn(&Value) -> bool,
    ) -> Value {
        let start = Instant::now();
        loop {
            let f = self.fit(id).await;
            if pred(&f) {
                return f;
            }
            assert!(
                start.elapsed() < within,
                "fit {id} did not reach the expected state within {within:?}: {f}"
            );
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
    }
}

pub fn is_final(f: &Value) -> bool {
    matches!(
        f["status"].as_str(),
        Some("succeeded" | "failed" | "cancelled")
    )
}

/// Reads a whole SSE stream (bounded): `(event, data)` pairs.
pub async fn read_sse(resp: reqwest::Response, within: Duration) -> Vec<(String, Value)> {
    assert_eq!(resp.status(), 200);
    assert!(resp.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/event-stream"));
    let mut stream = resp.bytes_stream();
    let mut buf = String::new();
    let mut events = Vec::new();
    let deadline = tokio::time::Instant::now() + within;
    loop {
        let chunk = tokio::time::timeout_at(deadline, stream.next())
            .await
            .expect("SSE stream did not end in time");
        let Some(chunk) = chunk else { break };
        buf.push_str(&String::from_utf8_lossy(&chunk.unwrap()));
        while let Some(i) = buf.find("\n\n") {
            let block: String = buf.drain(..i + 2).collect();
            let mut event = String::from("message");
            let mut data = String::new();
            for line in block.lines() {
                if let Some(e) = line.strip_prefix("event:") {
                    event = e.trim().to_string();
                } else if let Some(d) = line.strip_prefix("data:") {
                    data.push_str(d.trim_start());
                }
            }
            if !data.is_empty() {
                events.push((
                    event,
                    serde_json::from_str(&data).unwrap_or(Value::String(data)),
                ));
            }
        }
    }
    events
}

pub fn table_3_1() -> String {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/table-3-1.csv");
    std::fs::read_to_string(p).expect("examples/table-3-1.csv")
}

/// The rig of Table 4.10 (SPEC §6's example), as rig defaults.
pub fn rig_body() -> Value {
    json!({
        "name": "cart-1",
        "mass_kg": 1.375,
        "controller": { "law": "pid", "implementation": "sampled", "kp": 20.0, "kd": 0.5, "ki": 40.0,
                        "rate_hz": 200.0, "position_filter_samples": 0, "derivative_filter_samples": 0,
                        "force_limit_n": 7.6 },
        "quantization": { "position_m": 0.000245, "force_n": 0.0037, "force_rounding": "floor" }
    })
}

pub fn initial_state_header() -> &'static str {
    r#"{"initial_state":{"x_m":0.3,"v_mps":0.0}}"#
}

/// A synthetic rig trace (Table 4.11's stiction model on the rig of Table
/// 4.10, from x0 = 0.3 m), as CSV.
pub fn synthetic_trace(duration_s: f64, log_hz: f64) -> String {
    synthetic_trace_with(duration_s, log_hz, 0.0, 7)
}

/// [`synthetic_trace`] with the logger's position noise (m, RMS) drawn
/// from `seed`.
pub fn synthetic_trace_with(duration_s: f64, log_hz: f64, noise_m: f64, seed: u64) -> String {
    use identify::friction::FrictionModel;
    use identify::synthetic::{rig_trace, LoggerOptions};
    let mut doc = rig_body();
    doc.as_object_mut().unwrap().remove("name");
    doc["initial_state"] = json!({"x_m": 0.3, "v_mps": 0.0});
    let exp = stickslip_server::wire::parse_experiment_json(&doc.to_string()).unwrap();
    let model = FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.01).unwrap();
    let tr = rig_trace(
        &model,
        &exp,
        &LoggerOptions {
            noise_m,
            seed,
            ..LoggerOptions::new(duration_s, log_hz)
        },
    )
    .unwrap();
    let mut s = String::from("t,x,u\n");
    for i in 0..tr.len() {
        s.push_str(&format!(
            "{},{},{}\n",
            tr.t_s()[i],
            tr.x_m()[i],
            tr.u_n()[i]
        ));
    }
    s
}

/// Asserts an RFC 9457 problem document and returns it.
pub async fn problem(resp: reqwest::Response, status: u16) -> Value {
    assert_eq!(resp.status().as_u16(), status, "status");
    let ct = resp
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string());
    assert_eq!(ct.as_deref(), Some("application/problem+json"));
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["status"], status, "{body}");
    for k in ["type", "title", "detail", "instance"] {
        assert!(body[k].is_string(), "problem lacks `{k}`: {body}");
    }
    body
}
