//! Load generator for `scripts/load/run.sh`: N concurrent clients, each
//! posting the same body in a loop for a fixed time (bounded), against one
//! URL on this machine. Prints requests/s and latency percentiles.
//!
//! `cargo run --release -p stickslip-server --example load -- URL TOKEN FILE CONTENT_TYPE CLIENTS SECONDS [HEADER:VALUE]`

use std::time::{Duration, Instant};

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 7 {
        eprintln!("usage: load URL TOKEN FILE CONTENT_TYPE CLIENTS SECONDS [HEADER:VALUE]");
        std::process::exit(2);
    }
    let url = args[1].clone();
    assert!(
        url.starts_with("http://127.")
            || url.starts_with("http://localhost")
            || url.starts_with("http://[::1]"),
        "only loopback targets"
    );
    let token = args[2].clone();
    let body = bytes::Bytes::from(std::fs::read(&args[3]).expect("body file"));
    let content_type = args[4].clone();
    let clients: usize = args[5].parse().expect("clients");
    let seconds: f64 = args[6].parse().expect("seconds");
    let extra = args
        .get(7)
        .and_then(|h| h.split_once(':'))
        .map(|(k, v)| (k.to_string(), v.to_string()));
    let http = reqwest::Client::builder()
        .pool_max_idle_per_host(clients)
        .timeout(Duration::from_secs(30))
        .build()
        .unwrap();

    // Warm-up: one request, which must succeed.
    let mut warm = http
        .post(&url)
        .bearer_auth(&token)
        .header("content-type", &content_type)
        .body(body.clone());
    if let Some((k, v)) = &extra {
        warm = warm.header(k, v);
    }
    let r = warm.send().await.expect("warm-up request");
    assert!(
        r.status().is_success(),
        "warm-up: {} {}",
        r.status(),
        r.text().await.unwrap_or_default()
    );

    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let (http, url, token, body, ct, extra) = (
            http.clone(),
            url.clone(),
            token.clone(),
            body.clone(),
            content_type.clone(),
            extra.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut errors = 0u64;
            while Instant::now() < deadline {
                let t0 = Instant::now();
                let mut req = http
                    .post(&url)
                    .bearer_auth(&token)
                    .header("content-type", &ct)
                    .body(body.clone());
                if let Some((k, v)) = &extra {
                    req = req.header(k, v);
                }
                match req.send().await {
                    Ok(r) if r.status().is_success() => {
                        let _ = r.bytes().await;
                        lat.push(t0.elapsed());
                    }
                    _ => errors += 1,
                }
            }
            (lat, errors)
        }));
    }
    let mut lat = Vec::new();
    let mut errors = 0;
    for t in tasks {
        let (l, e) = t.await.unwrap();
        lat.extend(l);
        errors += e;
    }
    let elapsed = start.elapsed().as_secs_f64();
    lat.sort();
    let pct = |p: f64| {
        lat.get(
            ((lat.len() as f64 * p).ceil() as usize)
                .saturating_sub(1)
                .min(lat.len().saturating_sub(1)),
        )
        .copied()
        .unwrap_or_default()
    };
    println!(
        "requests={} errors={} elapsed_s={:.2} rate_per_s={:.0} p50_ms={:.2} p90_ms={:.2} p99_ms={:.2} max_ms={:.2}",
        lat.len(),
        errors,
        elapsed,
        lat.len() as f64 / elapsed,
        pct(0.50).as_secs_f64() * 1e3,
        pct(0.90).as_secs_f64() * 1e3,
        pct(0.99).as_secs_f64() * 1e3,
        lat.last().copied().unwrap_or_default().as_secs_f64() * 1e3,
    );
}
