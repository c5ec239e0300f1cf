//! Command line and environment (clap with `env`).

use std::time::Duration;

use clap::{Args, Parser, Subcommand};

/// The default database: a SQLite file in the working directory.
pub const DEFAULT_DATABASE_URL: &str = "sqlite://stickslip.sqlite";

#[derive(Debug, Parser)]
#[command(
    name = "stickslip",
    version,
    about = "Identify stick-slip friction and its compensation from two cheap rig experiments."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP service.
    Serve(ServeConfig),
    /// Manage bearer tokens.
    #[command(subcommand)]
    Token(TokenCommand),
    #[command(flatten)]
    Offline(crate::cli::Command),
}

#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Create a token for a lab (the lab is created if new); prints the token alone on the last line.
    Create {
        /// Name of the lab the token is for (created if new); every resource
        /// made with the token belongs to this lab.
        #[arg(long)]
        lab: String,
        /// The database the service runs on: `postgres://...`, or a SQLite
        /// file (`sqlite://path` or a path).
        #[arg(long, env = "DATABASE_URL", default_value = DEFAULT_DATABASE_URL)]
        database_url: String,
    },
    /// Revoke a token (effective at once, in every instance sharing the database).
    Revoke {
        /// The token as `token create` printed it.
        #[arg(long)]
        token: String,
        /// The database the service runs on: `postgres://...`, or a SQLite
        /// file (`sqlite://path` or a path).
        #[arg(long, env = "DATABASE_URL", default_value = DEFAULT_DATABASE_URL)]
        database_url: String,
    },
}

#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on (port 0 picks a free port).
    #[arg(long, env = "STICKSLIP_BIND", default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// `postgres://...` for PostgreSQL, otherwise a SQLite file (`sqlite://path` or a path).
    #[arg(long, env = "DATABASE_URL", default_value = DEFAULT_DATABASE_URL)]
    pub database_url: String,
    /// Fit workers in this process, each running one fit at a time (default: the number of cores).
    #[arg(long, env = "STICKSLIP_WORKERS")]
    pub workers: Option<usize>,
    /// Database connections (readers, for SQLite; the writer is one connection).
    #[arg(long, env = "STICKSLIP_DB_POOL", default_value_t = 8)]
    pub db_pool: u32,
    /// Largest request body, in bytes.
    #[arg(long, env = "STICKSLIP_MAX_BODY_BYTES", default_value_t = 32 * 1024 * 1024)]
    pub max_body_bytes: usize,
    /// Most data rows in one upload.
    #[arg(long, env = "STICKSLIP_MAX_ROWS", default_value_t = 1_000_000)]
    pub max_rows: usize,
    /// Wall-clock budget of one fit, in seconds (also the most a request may ask for).
    #[arg(long, env = "STICKSLIP_FIT_TIME_BUDGET_S", default_value_t = 300.0)]
    pub fit_time_budget_s: f64,
    /// Simulator evaluations budget of one fit (also the most a request may ask for).
    #[arg(long, env = "STICKSLIP_FIT_MAX_EVALUATIONS", default_value_t = 20_000)]
    pub fit_max_evaluations: u64,
    /// Lease of a claimed fit, in seconds: a fit whose worker stopped renewing it is re-claimed after this.
    #[arg(long, env = "STICKSLIP_LEASE_S", default_value_t = 30.0)]
    pub lease_s: f64,
    /// How often idle workers look for jobs (new jobs in this process wake them at once), in ms.
    #[arg(long, env = "STICKSLIP_POLL_INTERVAL_MS", default_value_t = 1000)]
    pub poll_interval_ms: u64,
    /// On SIGTERM, how long running fits may take to finish before they are re-queued, in seconds.
    #[arg(long, env = "STICKSLIP_SHUTDOWN_GRACE_S", default_value_t = 10.0)]
    pub shutdown_grace_s: f64,
    /// How long a client may take to send a request's head (request line and headers), in seconds;
    /// past it the connection is closed. Also how long an idle keep-alive connection stays open.
    #[arg(long, env = "STICKSLIP_HEADER_READ_TIMEOUT_S", default_value_t = 10.0)]
    pub header_read_timeout_s: f64,
    /// How long a client may take to send a request's body once its head arrived, in seconds;
    /// past it the request is answered 408.
    #[arg(long, env = "STICKSLIP_BODY_READ_TIMEOUT_S", default_value_t = 60.0)]
    pub body_read_timeout_s: f64,
    /// How long an unanswered Idempotency-Key reservation holds, in seconds: after it, a retry of a
    /// request that was cut off (a crash) runs again instead of answering 409.
    #[arg(
        long,
        env = "STICKSLIP_IDEMPOTENCY_RESERVATION_S",
        default_value_t = 60.0
    )]
    pub idempotency_reservation_s: f64,
    /// Log format on stderr: `json` (one JSON object a line) or `text`; filtered by `RUST_LOG`.
    #[arg(long, env = "STICKSLIP_LOG_FORMAT", default_value = "json")]
    pub log_format: String,
}

impl ServeConfig {
    /// A configuration with the defaults, for tests and embedding.
    pub fn for_tests(database_url: impl Into<String>) -> Self {
        ServeConfig {
            bind: "127.0.0.1:0".into(),
            database_url: database_url.into(),
            workers: Some(1),
            db_pool: 4,
            max_body_bytes: 32 * 1024 * 1024,
            max_rows: 1_000_000,
            fit_time_budget_s: 300.0,
            fit_max_evaluations: 20_000,
            lease_s: 30.0,
            poll_interval_ms: 1000,
            shutdown_grace_s: 10.0,
            idempotency_reservation_s: 60.0,
            header_read_timeout_s: 10.0,
            body_read_timeout_s: 60.0,
            log_format: "text".into(),
        }
    }
    pub fn worker_count(&self) -> usize {
        self.workers
            .unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            })
            .max(1)
    }
    pub fn lease(&self) -> Duration {
        Duration::from_secs_f64(self.lease_s.clamp(0.2, 86_400.0))
    }
    pub fn fit_time_budget(&self) -> Duration {
        Duration::from_secs_f64(self.fit_time_budget_s.clamp(0.001, 86_400.0 * 7.0))
    }
    pub fn shutdown_grace(&self) -> Duration {
        Duration::from_secs_f64(self.shutdown_grace_s.clamp(0.0, 3600.0))
    }
    pub fn header_read_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.header_read_timeout_s.clamp(0.1, 3600.0))
    }
    pub fn body_read_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.body_read_timeout_s.clamp(0.1, 86_400.0))
    }
    pub fn idempotency_reservation(&self) -> Duration {
        Duration::from_secs_f64(self.idempotency_reservation_s.clamp(0.1, 86_400.0))
    }
    pub fn poll_interval(&self) -> Duration {
        Duration::from_millis(self.poll_interval_ms.clamp(10, 60_000))
    }
}
