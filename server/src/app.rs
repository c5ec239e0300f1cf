//! The application: router and lifecycle (the state is in [`crate::state`]).
//!
//! [`Application::build`] connects the store (creating and migrating it),
//! binds the listener at once (port 0 works; [`Application::local_addr`]
//! tells the port) and prepares the workers; [`Application::run_until_stopped`]
//! serves until the shutdown future resolves, then stops accepting, lets
//! running fits finish within the grace period (or re-queues them) and returns.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::http::{HeaderName, Request};
use axum::Router;
use tokio::net::TcpListener;
use tokio::sync::{watch, Notify};
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;

use crate::config::ServeConfig;
use crate::error::ApiError;
use crate::jobs::{self, Registry, WorkerContext};
use crate::state::AppState;
use crate::store;

pub struct Application {
    listener: TcpListener,
    addr: SocketAddr,
    state: AppState,
    shutdown_tx: watch::Sender<bool>,
}

const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// The whole HTTP surface.
pub fn router(state: AppState) -> Router {
    let api = Router::new()
        .merge(crate::http::rigs::router())
        .merge(crate::http::sticking_limits::router())
        .merge(crate::http::traces::router())
        .merge(crate::http::fits::router())
        .merge(crate::http::lists::router())
        .merge(crate::http::models::router())
        .merge(crate::http::plots::router())
        .merge(crate::http::web::router())
        .merge(crate::http::ops::router())
        .merge(crate::openapi::router())
        .fallback(|| async {
            ApiError::new(
                axum::http::StatusCode::NOT_FOUND,
                "not-found",
                "Not Found",
                "no such route",
            )
        })
        .with_state(state.clone());
    api.layer(
        ServiceBuilder::new()
            .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid))
            .layer(
                TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
                    let id = req
                        .headers()
                        .get(REQUEST_ID)
                        .and_then(|v| v.to_str().ok())
                        .unwrap_or("-")
                        .to_string();
                    tracing::info_span!("request", request_id = %id, method = %req.method(), path = %req.uri().path())
                }),
            )
            .layer(PropagateRequestIdLayer::new(REQUEST_ID))
            .layer(axum::middleware::from_fn(crate::metrics::track_requests))
            .layer(axum::middleware::from_fn(crate::error::problem_middleware))
            .layer(CatchPanicLayer::new())
            .layer(axum::middleware::from_fn_with_state(
                state.config.body_read_timeout(),
                crate::serve::body_deadline,
            ))
            .layer(axum::extract::DefaultBodyLimit::max(state.config.max_body_bytes)),
    )
}

impl Application {
    pub async fn build(config: ServeConfig) -> anyhow::Result<Self> {
        let store = store::connect(&config.database_url, config.db_pool).await?;
        let listener = TcpListener::bind(&config.bind).await?;
        let addr = listener.local_addr()?;
        let (shutdown_tx, shutdown) = watch::channel(false);
        let metrics = crate::metrics::Metrics::install();
        let state = AppState {
            store,
            config: Arc::new(config),
            registry: Arc::new(Registry::default()),
            wake: Arc::new(Notify::new()),
            rigs: Arc::new(crate::state::RigCache::default()),
            metrics,
            shutdown,
        };
        Ok(Application {
            listener,
            addr,
            state,
            shutdown_tx,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn state(&self) -> &AppState {
        &self.state
    }

    /// Serves until `signal` resolves, then shuts down gracefully.
    pub async fn run_until_stopped(
        self,
        signal: impl Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let Application {
            listener,
            state,
            shutdown_tx,
            ..
        } = self;
        let cfg = state.config.clone();
        let owner_base = format!("{}-{}", hostname(), std::process::id());
        let mut workers = Vec::new();
        for i in 0..cfg.worker_count() {
            let ctx = WorkerContext {
                store: state.store.clone(),
                owner: format!("{owner_base}-{}-w{i}", &store::new_id()[..8]),
                lease: cfg.lease(),
                heartbeat: jobs::heartbeat_for(cfg.lease()),
                shutdown_grace: cfg.shutdown_grace(),
                registry: state.registry.clone(),
                shutdown: state.shutdown.clone(),
            };
            workers.push(tokio::spawn(jobs::worker_loop(
                ctx,
                state.wake.clone(),
                cfg.poll_interval(),
            )));
        }
        tokio::spawn(crate::http::sweep_missing_results(state.clone()));
        let app = router(state.clone());
        let tx = shutdown_tx.clone();
        crate::serve::serve(listener, app, cfg.header_read_timeout(), async move {
            signal.await;
            tracing::info!(
                "shutdown requested: no new connections; running fits get the grace period"
            );
            let _ = tx.send(true);
        })
        .await?;
        let _ = shutdown_tx.send(true);
        // Workers finish or re-queue their fits within the grace period.
        let bound = cfg.shutdown_grace() + Duration::from_secs(30);
        for w in workers {
            let _ = tokio::time::timeout(bound, w).await;
        }
        tracing::info!("stopped");
        Ok(())
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/etc/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "host".into())
}

/// Resolves on SIGTERM or Ctrl-C.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
