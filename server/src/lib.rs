//! The stickslip service: HTTP API (axum), storage (sqlx: SQLite or
//! PostgreSQL), fit jobs, and the offline CLI.

pub mod app;
pub mod auth;
pub mod cli;
pub mod config;
pub mod error;
pub mod http;
pub mod jobs;
pub mod metrics;
pub mod openapi;
pub mod pipeline;
pub mod plot;
pub mod report;
pub mod serve;
pub mod state;
pub mod store;
pub mod telemetry;
pub mod warnings;
pub mod wire;

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;

use config::{Cli, Command, TokenCommand};

/// The `stickslip` binary.
pub fn main_entry() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(cfg) => run_async(serve(cfg)),
        Command::Token(TokenCommand::Create { lab, database_url }) => {
            run_async(token_create(lab, database_url))
        }
        Command::Token(TokenCommand::Revoke {
            token,
            database_url,
        }) => run_async(token_revoke(token, database_url)),
        Command::Offline(cmd) => cli::run(cmd),
    }
}

fn run_async(fut: impl std::future::Future<Output = anyhow::Result<()>>) -> ExitCode {
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let code = match rt.block_on(fut) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    };
    // A fit abandoned at the end of a shutdown's grace (its job already
    // re-queued) may still be in a blocking thread, which dropping the
    // runtime would wait for.
    rt.shutdown_timeout(std::time::Duration::from_millis(200));
    code
}

async fn serve(cfg: config::ServeConfig) -> anyhow::Result<()> {
    telemetry::init(&cfg.log_format);
    let app = app::Application::build(cfg).await?;
    let addr = app.local_addr();
    tracing::info!(%addr, backend = app.state().store.backend(), "listening");
    // A parseable line for scripts and tests.
    println!("listening on http://{addr}");
    let _ = std::io::stdout().flush();
    app.run_until_stopped(app::shutdown_signal()).await
}

async fn token_create(lab: String, database_url: String) -> anyhow::Result<()> {
    let lab = lab.trim().to_string();
    if lab.is_empty() || lab.len() > 200 {
        anyhow::bail!("--lab must be 1-200 characters");
    }
    let store = store::connect(&database_url, 1).await?;
    let lab = store.ensure_lab(&lab).await?;
    let token = auth::generate_token();
    store
        .insert_token(&lab.id, &auth::hash_token(&token))
        .await?;
    eprintln!(
        "created a token for lab `{}` ({}); it is shown only once:",
        lab.name, lab.id
    );
    println!("{token}");
    Ok(())
}

async fn token_revoke(token: String, database_url: String) -> anyhow::Result<()> {
    let store = store::connect(&database_url, 1).await?;
    if store.delete_token(&auth::hash_token(token.trim())).await? {
        eprintln!("revoked the token");
        Ok(())
    } else {
        anyhow::bail!("no such token (already revoked, or another database)")
    }
}
