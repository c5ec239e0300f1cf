//! Structured logs with `tracing`: JSON lines (default) or text, on stderr,
//! filtered by `RUST_LOG` (default `info`). Each request runs in a span that
//! carries its `x-request-id` (set by tower-http when the client sends none,
//! and echoed in the response and in problem documents).

use tracing_subscriber::EnvFilter;

pub fn init(format: &str) {
    let filter = EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| EnvFilter::new("info,sqlx=warn,tower_http=info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = if format == "text" {
        builder.try_init()
    } else {
        builder.json().with_current_span(true).try_init()
    };
}
