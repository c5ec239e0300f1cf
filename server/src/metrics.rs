//! Prometheus metrics through the `metrics` facade.
//!
//! Weighed: `prometheus` (TiKV; explicit registries and typed collectors,
//! more ceremony per metric), `prometheus-client` (the official OpenMetrics
//! client; typed, but label sets need their own structs), and `metrics` +
//! `metrics-exporter-prometheus` (macros anywhere in the code, one recorder
//! installed at start, text rendered on demand). We use the last: the
//! worker, the middleware and the store need no registry handle threaded
//! through them, and the exporter needs no HTTP listener of its own.
//!
//! Series:
//! - `stickslip_http_requests_total{method,route,status}` and
//!   `stickslip_http_request_duration_seconds{method,route}` (histogram);
//! - `stickslip_fits_queued`, `stickslip_fits_running` (gauges, read from the
//!   database at scrape time, so they count every instance);
//! - `stickslip_fit_workers_busy` (this process);
//! - `stickslip_fit_duration_seconds{outcome}` (histogram);
//! - `stickslip_fit_evaluations_total` (simulator evaluations of the cost).

use std::sync::OnceLock;
use std::time::Instant;

use axum::extract::{MatchedPath, Request};
use axum::middleware::Next;
use axum::response::Response;
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

#[derive(Clone)]
pub struct Metrics {
    handle: Option<PrometheusHandle>,
}

static HANDLE: OnceLock<Option<PrometheusHandle>> = OnceLock::new();

impl Metrics {
    /// Installs the global recorder once per process.
    pub fn install() -> Self {
        let handle = HANDLE
            .get_or_init(|| {
                let builder = PrometheusBuilder::new()
                    .set_buckets_for_metric(
                        Matcher::Full("stickslip_http_request_duration_seconds".into()),
                        &[
                            0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0,
                        ],
                    )
                    .and_then(|b| {
                        b.set_buckets_for_metric(
                            Matcher::Full("stickslip_fit_duration_seconds".into()),
                            &[
                                0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0,
                                900.0,
                            ],
                        )
                    });
                match builder.and_then(|b| b.install_recorder()) {
                    Ok(h) => Some(h),
                    Err(e) => {
                        tracing::warn!(error = %e, "metrics recorder not installed");
                        None
                    }
                }
            })
            .clone();
        Metrics { handle }
    }

    pub fn render(&self) -> String {
        match &self.handle {
            Some(h) => {
                h.run_upkeep();
                h.render()
            }
            None => String::new(),
        }
    }
}

/// Counts requests by route template (never the raw path: ids would explode
/// the label set) and status, and times them.
pub async fn track_requests(req: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = req.method().to_string();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_else(|| "unmatched".into());
    let resp = next.run(req).await;
    let status = resp.status().as_u16().to_string();
    metrics::counter!("stickslip_http_requests_total", "method" => method.clone(), "route" => route.clone(), "status" => status)
        .increment(1);
    metrics::histogram!("stickslip_http_request_duration_seconds", "method" => method, "route" => route)
        .record(start.elapsed().as_secs_f64());
    resp
}
