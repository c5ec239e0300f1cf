//! Reliability under crashes: two instances of the real binary on one
//! PostgreSQL database, twenty `kill -9`s while clients upload traces and
//! ask for fits, with a one-second lease; then the invariants of issue 9 are
//! checked through the API and straight from the database.
//!
//! What a client may see while instances are being killed, and nothing else
//! (anything else is recorded as a violation and fails the test):
//! - a connection-level error (refused, reset, a response cut off): the
//!   request is retried, with the same `Idempotency-Key`, on whichever
//!   instance is up;
//! - `503` with `Retry-After`: retried after it;
//! - `409` "still in progress", and only on a retry of a key whose earlier
//!   attempt was cut off: the killed request's reservation holds until
//!   `--idempotency-reservation-s` (2 s here), then the retry takes it over.
//!
//! Every request is well formed, so any other 4xx, and any 5xx but 503, is a
//! violation, as is a request left unanswered for [`ANSWER_WITHIN`].
//!
//! Afterwards, with both instances up again:
//! - no acknowledged upload or fit lost: each reads back, the upload with
//!   the analysis it was acknowledged with, and each fit ends in a final
//!   state (succeeded, unless a fit's workers died [`jobs::MAX_ATTEMPTS`]
//!   times, which the server reports as a failure);
//! - no fit run to two results: a fit's result never changes once a client
//!   saw it final, there is at most one model per fit and it is the fit's,
//!   and single-family fits of the same trace, seed and options (twins,
//!   some of them re-run after a kill and some not) have byte-identical
//!   results;
//! - idempotency: the database holds exactly one row per logical upload and
//!   per logical fit (each is told apart by its content: a trace's body is
//!   unique, and so is a fit's `time_budget_s`), every key is answered, and
//!   its stored response names that one row.
//!
//! The schedule (kill times, victims, each client's choices and data) comes
//! from a fixed seed, printed, and `STICKSLIP_CHAOS_SEED` overrides it; the
//! interleaving with the servers' own timing cannot be fixed, so a failure
//! prints the seed and the server logs' errors.
//!
//! [`jobs::MAX_ATTEMPTS`]: stickslip_server::jobs::MAX_ATTEMPTS

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::{json, Value};

use crate::support::*;

const DEFAULT_SEED: u64 = 0x5717_c4a5_0009;
const KILLS: usize = 20;
const CLIENTS: usize = 4;
/// Fits asked for at most, and at most this many not yet seen final at a
/// time: enough to keep both workers busy (a kill lands mid-fit), few
/// enough that they drain within seconds once the kills stop.
const MAX_FITS: usize = 1500;
const MAX_OUTSTANDING_FITS: usize = 6;
/// The fits' families, each with an evaluation budget a little over the
/// least it takes (the evaluations of reporting the family: 22 for one, 112
/// for `auto`'s four), so that a fit is short (tens of milliseconds) and
/// ends on its budget or on convergence, never on its time.
const FITS: [(&str, u64); 3] = [("coulomb", 40), ("stiction", 40), ("auto", 150)];
/// Every instance: one fit worker, a 1 s lease (a killed worker's fit is
/// re-claimed by the other instance a second later), a fast poll, and a 2 s
/// idempotency reservation (a killed request's key is taken over by its
/// retry within the test).
const SERVE_ARGS: &[&str] = &[
    "--workers",
    "1",
    "--lease-s",
    "1",
    "--poll-interval-ms",
    "100",
    "--idempotency-reservation-s",
    "2",
];
/// The longest a request may go unanswered, retries included.
const ANSWER_WITHIN: Duration = Duration::from_secs(30);
/// After the last kill: every acknowledged fit is final within this.
const DRAIN_WITHIN: Duration = Duration::from_secs(60);

#[derive(Default)]
struct Counts {
    uploads_acked: AtomicUsize,
    fits_acked: AtomicUsize,
    /// Requests answered, on a retry after an attempt that was cut off
    /// (sent, then the connection died), with the first attempt's outcome
    /// (`Idempotent-Replayed`)...
    retries_replayed: AtomicUsize,
    /// ... or by running the request (the cut-off attempt had stored nothing).
    retries_ran: AtomicUsize,
    /// Attempts whose connection was refused (the instance was down).
    refused: AtomicUsize,
    /// Attempts cut off after they were sent.
    cut_off: AtomicUsize,
    unavailable_503: AtomicUsize,
    in_progress_409: AtomicUsize,
    kills_mid_fit: AtomicUsize,
}

impl Counts {
    fn get(c: &AtomicUsize) -> usize {
        c.load(Ordering::SeqCst)
    }
    fn bump(c: &AtomicUsize) {
        c.fetch_add(1, Ordering::SeqCst);
    }
}

struct AckedUpload {
    key: String,
    id: String,
    rows: Value,
    analysis: Value,
}

impl AckedUpload {
    /// Its analysis found breakaways both ways: a fit can use it.
    fn fittable(&self) -> bool {
        self.analysis["motion"] != "settled"
            && self.analysis["fs_plus_breakaway_n"].is_number()
            && self.analysis["fs_minus_breakaway_n"].is_number()
    }
}

struct AckedFit {
    key: String,
    id: String,
    trace_id: String,
    seed: u64,
    family: (&'static str, u64),
}

#[derive(Default)]
struct Ledger {
    uploads: Vec<AckedUpload>,
    fits: Vec<AckedFit>,
    /// A fit's `(status, result)` as a client first saw it final.
    first_final: HashMap<String, (Value, Value)>,
}

/// What the clients and the killer share.
struct Chaos {
    http: reqwest::Client,
    token: String,
    rig: String,
    /// The instances' current base URLs (a restarted instance gets a new port).
    bases: RwLock<[String; 2]>,
    stop: AtomicBool,
    fits_asked: AtomicUsize,
    counts: Counts,
    ledger: Mutex<Ledger>,
    violations: Mutex<Vec<String>>,
}

impl Chaos {
    fn violation(&self, v: String) {
        eprintln!("chaos: VIOLATION {v}");
        self.violations.lock().unwrap().push(v);
    }
    fn base(&self, instance: usize) -> String {
        self.bases.read().unwrap()[instance].clone()
    }
}

/// An answer the client accepts.
struct Answer {
    body: Value,
    replayed: bool,
    /// An earlier attempt of this request was cut off.
    cut: bool,
}

/// Sends a request until it is answered, on `instance` first and on the
/// other after a connection error; see the module's doc for what counts as
/// a violation (recorded; `None` returned).
async fn send(
    chaos: &Chaos,
    what: &str,
    mut instance: usize,
    build: impl Fn(&reqwest::Client, &str) -> reqwest::RequestBuilder,
) -> Option<Answer> {
    let started = Instant::now();
    let mut cut = false;
    loop {
        if started.elapsed() > ANSWER_WITHIN {
            chaos.violation(format!("{what}: no answer within {ANSWER_WITHIN:?}"));
            return None;
        }
        let base = chaos.base(instance);
        let resp = match build(&chaos.http, &base)
            .bearer_auth(&chaos.token)
            .send()
            .await
        {
            Ok(r) => r,
            Err(e) => {
                if e.is_connect() {
                    Counts::bump(&chaos.counts.refused);
                } else {
                    Counts::bump(&chaos.counts.cut_off);
                    cut = true;
                }
                instance ^= 1;
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let status = resp.status().as_u16();
        let replayed = resp.headers().get("idempotent-replayed").is_some();
        let retry_after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        // A response cut off mid-body is a connection-level error too.
        let text = match resp.text().await {
            Ok(t) => t,
            Err(_) => {
                Counts::bump(&chaos.counts.cut_off);
                cut = true;
                instance ^= 1;
                continue;
            }
        };
        match status {
            200..=299 => match serde_json::from_str(&text) {
                Ok(body) => {
                    return Some(Answer {
                        body,
                        replayed,
                        cut,
                    })
                }
                Err(e) => {
                    chaos.violation(format!(
                        "{what}: {status} with a body that is not JSON ({e}): {text}"
                    ));
                    return None;
                }
            },
            503 => {
                Counts::bump(&chaos.counts.unavailable_503);
                let Some(s) = retry_after else {
                    chaos.violation(format!("{what}: 503 without Retry-After: {text}"));
                    return None;
                };
                tokio::time::sleep(Duration::from_secs(s).min(Duration::from_secs(1))).await;
            }
            409 if cut => {
                Counts::bump(&chaos.counts.in_progress_409);
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
            _ => {
                chaos.violation(format!("{what} (on instance {instance}): {status} {text}"));
                return None;
            }
        }
    }
}

/// A rig trace (the rig of Table 4.10 under Table 4.11's stiction model)
/// with sensor noise drawn from `seed`, so that every upload's body is its
/// own: a second row with the same body can only be a duplicate.
fn noisy_trace(seed: u64) -> String {
    synthetic_trace_with(20.0, 50.0, 5e-5, seed)
}

async fn upload(
    chaos: &Chaos,
    rng: &mut StdRng,
    client: usize,
    n: usize,
    seen: &mut HashSet<String>,
) {
    let csv = loop {
        let csv = noisy_trace(rng.gen());
        if seen.insert(csv.clone()) {
            break csv;
        }
    };
    let key = format!("upload-{client}-{n}");
    let path = format!("/v1/rigs/{}/traces", chaos.rig);
    let answer = send(
        chaos,
        &format!("upload {key}"),
        rng.gen_range(0..2),
        |http, base| {
            http.post(format!("{base}{path}"))
                .header("content-type", "text/csv")
                .header("experiment-metadata", initial_state_header())
                .header("idempotency-key", &key)
                .body(csv.clone())
        },
    )
    .await;
    let Some(a) = answer else { return };
    count_retry(chaos, &a);
    Counts::bump(&chaos.counts.uploads_acked);
    chaos.ledger.lock().unwrap().uploads.push(AckedUpload {
        key,
        id: a.body["id"].as_str().unwrap_or_default().to_string(),
        rows: a.body["rows"].clone(),
        analysis: a.body["analysis"].clone(),
    });
}

fn count_retry(chaos: &Chaos, a: &Answer) {
    if a.cut {
        if a.replayed {
            Counts::bump(&chaos.counts.retries_replayed);
        } else {
            Counts::bump(&chaos.counts.retries_ran);
        }
    }
}

/// Asks for a fit on an acknowledged trace, unless enough are in flight.
async fn create_fit(chaos: &Chaos, rng: &mut StdRng, client: usize, n: usize) -> bool {
    // One fit in three is a twin of an earlier one (same trace, seed and
    // options): the two must end with the same model whoever ran them,
    // however often.
    let (trace_id, seed, family) = {
        let l = chaos.ledger.lock().unwrap();
        let fittable: Vec<&AckedUpload> = l.uploads.iter().filter(|u| u.fittable()).collect();
        if fittable.is_empty() || l.fits.len() - l.first_final.len() >= MAX_OUTSTANDING_FITS {
            return false;
        }
        if !l.fits.is_empty() && rng.gen_range(0..3) == 0 {
            let twin = &l.fits[rng.gen_range(0..l.fits.len())];
            (twin.trace_id.clone(), twin.seed, twin.family)
        } else {
            let t = fittable[rng.gen_range(0..fittable.len())];
            (
                t.id.clone(),
                rng.gen_range(0..1_000_000u64),
                FITS[rng.gen_range(0..FITS.len())],
            )
        }
    };
    let k = chaos.fits_asked.fetch_add(1, Ordering::SeqCst);
    if k >= MAX_FITS {
        return false;
    }
    // The time budget is far above what the fit needs (so it does not
    // change the result) and different for each fit: a fit row is told
    // apart by it.
    let body = json!({"trace_id": trace_id, "family": family.0, "seed": seed,
                      "options": {"max_evaluations": family.1, "time_budget_s": 100.0 + 0.1 * k as f64}});
    let key = format!("fit-{client}-{n}");
    let answer = send(
        chaos,
        &format!("fit {key}"),
        rng.gen_range(0..2),
        |http, base| {
            http.post(format!("{base}/v1/fits"))
                .header("idempotency-key", &key)
                .json(&body)
        },
    )
    .await;
    let Some(a) = answer else { return true };
    count_retry(chaos, &a);
    Counts::bump(&chaos.counts.fits_acked);
    chaos.ledger.lock().unwrap().fits.push(AckedFit {
        key,
        id: a.body["id"].as_str().unwrap_or_default().to_string(),
        trace_id,
        seed,
        family,
    });
    true
}

/// Reads a fit; once final, its status and result must never change.
async fn observe_fit(chaos: &Chaos, id: &str, instance: usize) -> Option<Value> {
    let f = send(chaos, &format!("GET fit {id}"), instance, |http, base| {
        http.get(format!("{base}/v1/fits/{id}"))
    })
    .await?
    .body;
    if is_final(&f) {
        let now = (f["status"].clone(), f["result"].clone());
        let changed = {
            let mut l = chaos.ledger.lock().unwrap();
            match l.first_final.get(id) {
                None => {
                    l.first_final.insert(id.to_string(), now.clone());
                    None
                }
                Some(first) => (*first != now).then(|| first.0.clone()),
            }
        };
        if let Some(first) = changed {
            chaos.violation(format!(
                "fit {id} changed after it was final: first {first}, now {}",
                now.0
            ));
        }
    }
    Some(f)
}

async fn client(chaos: Arc<Chaos>, client: usize, seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed.wrapping_add(1 + client as u64));
    let mut seen = HashSet::new();
    let mut n = 0;
    while !chaos.stop.load(Ordering::SeqCst) {
        n += 1;
        let roll = rng.gen_range(0..10);
        if roll < 4 && create_fit(&chaos, &mut rng, client, n).await {
            continue;
        }
        // A fit not yet seen final, if any (so that the in-flight count
        // above stays true), else any.
        let watch = {
            let l = chaos.ledger.lock().unwrap();
            let open: Vec<&AckedFit> = l
                .fits
                .iter()
                .filter(|f| !l.first_final.contains_key(&f.id))
                .collect();
            match (open.is_empty(), l.fits.is_empty()) {
                (false, _) => Some(open[rng.gen_range(0..open.len())].id.clone()),
                (true, false) => Some(l.fits[rng.gen_range(0..l.fits.len())].id.clone()),
                (true, true) => None,
            }
        };
        match watch {
            Some(id) if roll < 7 => {
                observe_fit(&chaos, &id, rng.gen_range(0..2)).await;
            }
            _ => upload(&chaos, &mut rng, client, n, &mut seen).await,
        }
    }
}

/// Kills an instance `KILLS` times, at seeded moments, restarting it each
/// time after a seeded pause (the other instance takes the load meanwhile).
async fn killer(
    chaos: Arc<Chaos>,
    db: Arc<Db>,
    pool: sqlx::PgPool,
    mut servers: Vec<Server>,
    seed: u64,
) -> Vec<Server> {
    let mut rng = StdRng::seed_from_u64(seed);
    for _ in 0..KILLS {
        tokio::time::sleep(Duration::from_millis(rng.gen_range(300..1000))).await;
        let victim = rng.gen_range(0..2);
        let pid = servers[victim].pid();
        // The victim's worker owns `<host>-<pid>-...` leases.
        let (mid_fit,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM fits WHERE status = 'running' AND lease_owner LIKE $1",
        )
        .bind(format!("%-{pid}-%"))
        .fetch_one(&pool)
        .await
        .unwrap();
        servers[victim].kill();
        if mid_fit > 0 {
            Counts::bump(&chaos.counts.kills_mid_fit);
        }
        tokio::time::sleep(Duration::from_millis(rng.gen_range(0..400))).await;
        let db2 = db.clone();
        let fresh = tokio::task::spawn_blocking(move || Server::start(&db2, SERVE_ARGS))
            .await
            .unwrap();
        chaos.bases.write().unwrap()[victim] = fresh.base.clone();
        // The killed one's log stays in the database's directory.
        servers[victim] = fresh;
    }
    servers
}

fn log_errors(db: &Db) -> String {
    let mut out = String::new();
    let mut paths: Vec<_> = std::fs::read_dir(db.dir.path())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "log"))
        .collect();
    paths.sort();
    for p in paths {
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        for line in text
            .lines()
            .filter(|l| l.contains("ERROR") || l.contains("WARN") || l.contains("panicked"))
        {
            out.push_str(&format!(
                "{}: {line}\n",
                p.file_name().unwrap().to_string_lossy()
            ));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_instances_on_postgres_survive_twenty_kill_9s() {
    let seed = std::env::var("STICKSLIP_CHAOS_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_SEED);
    let wall = Instant::now();
    let db = Arc::new(Db::postgres().await);
    let pool = sqlx::PgPool::connect(&db.url).await.unwrap();
    let servers = vec![
        Server::start(&db, SERVE_ARGS),
        Server::start(&db, SERVE_ARGS),
    ];
    let token = token(&db, "lab");
    let rig = Api::new(&servers[0], &token).create_rig().await;
    let chaos = Arc::new(Chaos {
        http: reqwest::Client::builder()
            .timeout(Duration::from_secs(20))
            .build()
            .unwrap(),
        token,
        rig: rig.clone(),
        bases: RwLock::new([servers[0].base.clone(), servers[1].base.clone()]),
        stop: AtomicBool::new(false),
        fits_asked: AtomicUsize::new(0),
        counts: Counts::default(),
        ledger: Mutex::new(Ledger::default()),
        violations: Mutex::new(Vec::new()),
    });

    // The chaos: clients against both instances while the killer works.
    let clients: Vec<_> = (0..CLIENTS)
        .map(|c| tokio::spawn(client(chaos.clone(), c, seed)))
        .collect();
    let servers = tokio::spawn(killer(
        chaos.clone(),
        db.clone(),
        pool.clone(),
        servers,
        seed,
    ))
    .await
    .unwrap();
    let chaos_s = wall.elapsed();
    chaos.stop.store(true, Ordering::SeqCst);
    for c in clients {
        tokio::time::timeout(ANSWER_WITHIN + Duration::from_secs(10), c)
            .await
            .expect("a client did not stop")
            .unwrap();
    }

    // Every acknowledged fit ends in a final state now that instances run.
    let fit_ids: Vec<String> = chaos
        .ledger
        .lock()
        .unwrap()
        .fits
        .iter()
        .map(|f| f.id.clone())
        .collect();
    let drain = Instant::now();
    let mut finals: HashMap<String, Value> = HashMap::new();
    while finals.len() < fit_ids.len() && drain.elapsed() < DRAIN_WITHIN {
        for (i, id) in fit_ids.iter().enumerate() {
            if finals.contains_key(id) {
                continue;
            }
            if let Some(f) = observe_fit(&chaos, id, i % 2).await {
                if is_final(&f) {
                    finals.insert(id.clone(), f);
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    for id in fit_ids.iter().filter(|id| !finals.contains_key(*id)) {
        chaos.violation(format!(
            "acknowledged fit {id} is not final {DRAIN_WITHIN:?} after the last kill"
        ));
    }

    let api = Api::new(&servers[1], &chaos.token);
    let ledger = std::mem::take(&mut *chaos.ledger.lock().unwrap());
    let (gave_up, reclaimed) = check_through_the_api(&chaos, &api, &ledger, &finals).await;
    let twins = check_the_database(&chaos, &pool, &ledger).await;

    let c = &chaos.counts;
    eprintln!(
        "chaos (seed {seed}): kills {KILLS} ({} mid-fit), uploads acknowledged {}, fits acknowledged {}, \
         fits finished {} (succeeded {}, gave up {gave_up}, re-claimed after a kill {reclaimed}, \
         single-family twin pairs {twins}), \
         retries replayed {}, retries run anew {}, attempts cut off {}, attempts refused {}, \
         503s {}, 409s on a retry {}, \
         chaos {:.1} s, total {:.1} s",
        Counts::get(&c.kills_mid_fit),
        Counts::get(&c.uploads_acked),
        Counts::get(&c.fits_acked),
        finals.len(),
        finals.values().filter(|f| f["status"] == "succeeded").count(),
        Counts::get(&c.retries_replayed),
        Counts::get(&c.retries_ran),
        Counts::get(&c.cut_off),
        Counts::get(&c.refused),
        Counts::get(&c.unavailable_503),
        Counts::get(&c.in_progress_409),
        chaos_s.as_secs_f64(),
        wall.elapsed().as_secs_f64(),
    );
    let violations = chaos.violations.lock().unwrap().clone();
    assert!(
        violations.is_empty(),
        "{} violations (seed {seed}):\n{}\nserver logs' warnings and errors:\n{}",
        violations.len(),
        violations.join("\n"),
        log_errors(&db)
    );
    assert!(
        Counts::get(&c.kills_mid_fit) > 0 && Counts::get(&c.cut_off) > 0,
        "the kills hit neither a fit nor a request: the test tested nothing"
    );
    drop(servers);
    pool.close().await;
}

/// Nothing acknowledged is lost, nothing final changed: every upload reads
/// back as it was acknowledged, every fit is final, unchanged, and its
/// model reads. Returns (fits given up on, fits re-claimed after a kill).
async fn check_through_the_api(
    chaos: &Chaos,
    api: &Api,
    ledger: &Ledger,
    finals: &HashMap<String, Value>,
) -> (usize, usize) {
    let rig = &chaos.rig;
    for u in &ledger.uploads {
        let r = api
            .get(&format!("/v1/rigs/{rig}/traces/{}", u.id))
            .send()
            .await
            .unwrap();
        let status = r.status();
        let got: Value = r.json().await.unwrap_or(Value::Null);
        if status != 200 || got["analysis"] != u.analysis || got["rows"] != u.rows {
            chaos.violation(format!(
                "acknowledged upload {} ({}) reads {status}: {got}",
                u.id, u.key
            ));
        }
    }
    let mut gave_up = 0;
    let mut reclaimed = 0;
    for f in &ledger.fits {
        let Some(got) = finals.get(&f.id) else {
            continue;
        };
        let again = api.fit(&f.id).await;
        let first = ledger.first_final.get(&f.id);
        if first != Some(&(again["status"].clone(), again["result"].clone())) {
            chaos.violation(format!("fit {} changed after it was final: {again}", f.id));
        }
        if got["attempts"].as_i64() > Some(1) {
            reclaimed += 1;
        }
        match got["status"].as_str() {
            Some("succeeded") => {
                let m = api
                    .get(&format!(
                        "/v1/models/{}",
                        got["model_id"].as_str().unwrap_or("-")
                    ))
                    .send()
                    .await
                    .unwrap();
                if m.status() != 200 {
                    chaos.violation(format!("fit {}: its model reads {}", f.id, m.status()));
                }
            }
            Some("failed")
                if got["failure_reason"]
                    .as_str()
                    .is_some_and(|r| r.starts_with("gave up after")) =>
            {
                gave_up += 1
            }
            _ => chaos.violation(format!("fit {} ({}) ended {got}", f.id, f.key)),
        }
    }
    (gave_up, reclaimed)
}

/// One row per logical upload and fit, each key answered with that row,
/// every fit final and unleased, one model per succeeded fit, single-family
/// twins alike. Returns the number of twin pairs compared.
async fn check_the_database(chaos: &Chaos, pool: &sqlx::PgPool, ledger: &Ledger) -> usize {
    let acked_uploads: HashMap<&str, &AckedUpload> =
        ledger.uploads.iter().map(|u| (u.id.as_str(), u)).collect();
    let acked_fits: HashMap<&str, &AckedFit> =
        ledger.fits.iter().map(|f| (f.id.as_str(), f)).collect();
    let (datasets, distinct_bodies): (i64, i64) = sqlx::query_as(
        "SELECT COUNT(*), COUNT(DISTINCT raw_body) FROM datasets WHERE kind = 'trace'",
    )
    .fetch_one(pool)
    .await
    .unwrap();
    if datasets != distinct_bodies {
        chaos.violation(format!(
            "{datasets} trace rows for {distinct_bodies} distinct bodies: an upload was stored twice"
        ));
    }
    let rows: Vec<(String, bool)> = sqlx::query_as(
        "SELECT d.id, (r.derived IS NOT NULL) FROM datasets d \
         LEFT JOIN dataset_results r ON r.dataset_id = d.id WHERE d.kind = 'trace'",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    for (id, derived) in &rows {
        if !acked_uploads.contains_key(id.as_str()) {
            chaos.violation(format!(
                "trace row {id} is no acknowledged upload's (a key ran twice?)"
            ));
        } else if !derived {
            chaos.violation(format!("trace row {id} has no analysis after it was read"));
        }
    }
    if rows.len() != ledger.uploads.len() {
        chaos.violation(format!(
            "{} trace rows for {} acknowledged uploads",
            rows.len(),
            ledger.uploads.len()
        ));
    }
    let fits: Vec<(String, String, i64, Option<String>)> =
        sqlx::query_as("SELECT id, status, time_budget_ms, lease_owner FROM fits")
            .fetch_all(pool)
            .await
            .unwrap();
    let budgets: HashSet<i64> = fits.iter().map(|f| f.2).collect();
    if budgets.len() != fits.len() {
        chaos.violation(format!(
            "{} fit rows for {} distinct requests: a fit was queued twice",
            fits.len(),
            budgets.len()
        ));
    }
    for (id, status, _, lease_owner) in &fits {
        if !acked_fits.contains_key(id.as_str()) {
            chaos.violation(format!(
                "fit row {id} ({status}) is no acknowledged fit's (a key ran twice?)"
            ));
        }
        if !matches!(status.as_str(), "succeeded" | "failed" | "cancelled") || lease_owner.is_some()
        {
            chaos.violation(format!(
                "fit row {id} is {status}, leased to {lease_owner:?}"
            ));
        }
    }
    let (bad_models,): (i64,) = sqlx::query_as(
        "SELECT COUNT(*) FROM models m LEFT JOIN fits f ON f.id = m.fit_id \
         WHERE f.id IS NULL OR f.status <> 'succeeded' OR f.model_id IS DISTINCT FROM m.id",
    )
    .fetch_one(pool)
    .await
    .unwrap();
    let (succeeded_without_model,): (i64,) = sqlx::query_as(
        "SELECT COUNT(*) FROM fits f WHERE f.status = 'succeeded' \
         AND NOT EXISTS (SELECT 1 FROM models m WHERE m.fit_id = f.id AND m.id = f.model_id)",
    )
    .fetch_one(pool)
    .await
    .unwrap();
    if bad_models + succeeded_without_model > 0 {
        chaos.violation(format!(
            "{bad_models} models not their succeeded fit's, {succeeded_without_model} succeeded fits without their model"
        ));
    }
    // Single-family twins only: `auto` fits its families side by side on one
    // shared evaluation budget, so how the budget falls between them, and
    // each candidate's reported evaluations, depend on thread timing (the
    // numerical core's doing, not the service's).
    let twins: Vec<(String, String, bool)> = sqlx::query_as(
        "SELECT a.fit_id, b.fit_id, a.body = b.body FROM models a JOIN fits fa ON fa.id = a.fit_id \
         JOIN fits fb ON fb.trace_id = fa.trace_id AND fb.seed = fa.seed AND fb.family = fa.family \
              AND fb.max_evaluations = fa.max_evaluations AND fb.id > fa.id \
         JOIN models b ON b.fit_id = fb.id WHERE fa.family <> 'auto'",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    for (a, b, same) in &twins {
        if !same {
            chaos.violation(format!(
                "twin fits {a} and {b} (same trace, seed and options) ended with different models"
            ));
        }
    }
    let keys: Vec<(String, String, Option<i64>, Option<String>)> =
        sqlx::query_as("SELECT route, key, status_code, response_body FROM idempotency_keys")
            .fetch_all(pool)
            .await
            .unwrap();
    let acked_by_key: HashMap<&str, &str> = ledger
        .uploads
        .iter()
        .map(|u| (u.key.as_str(), u.id.as_str()))
        .chain(ledger.fits.iter().map(|f| (f.key.as_str(), f.id.as_str())))
        .collect();
    for (route, key, status, body) in &keys {
        let stored_id = body
            .as_deref()
            .and_then(|b| serde_json::from_str::<Value>(b).ok())
            .and_then(|b| b["id"].as_str().map(str::to_string));
        let ok = matches!(status, Some(201 | 202))
            && acked_by_key.get(key.as_str()).copied() == stored_id.as_deref();
        if !ok {
            chaos.violation(format!(
                "key {key} of {route}: stored {status:?} naming {stored_id:?}, acknowledged as {:?}",
                acked_by_key.get(key.as_str())
            ));
        }
    }
    if keys.len() != acked_by_key.len() {
        chaos.violation(format!(
            "{} keys stored for {} acknowledged requests",
            keys.len(),
            acked_by_key.len()
        ));
    }
    twins.len()
}
