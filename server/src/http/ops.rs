//! Unauthenticated operations endpoints: `/healthz`, `/readyz`, `/metrics`
//! (`/openapi.json` is served by [`crate::openapi`]).

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::ToSchema;

use crate::error::{ApiError, Problem};
use crate::state::AppState;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    pub status: String,
    pub version: String,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Ready {
    pub status: String,
    /// sqlite or postgres.
    pub database: String,
    pub migrated: bool,
}

#[utoipa::path(get, path = "/healthz", tag = "ops",
    responses((status = 200, description = "The process is up", body = Health)))]
pub async fn healthz() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
    })
}

#[utoipa::path(get, path = "/readyz", tag = "ops",
    responses(
        (status = 200, description = "The database is reachable and migrated", body = Ready),
        (status = 503, description = "Not ready", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn readyz(State(state): State<AppState>) -> Result<Json<Ready>, ApiError> {
    match state.store.ready().await {
        Ok(true) => Ok(Json(Ready {
            status: "ready".into(),
            database: state.store.backend().into(),
            migrated: true,
        })),
        Ok(false) => Err(ApiError::unavailable(
            "the database is reachable but not fully migrated",
        )),
        Err(e) => {
            // The database's own words (its name, its host) stay in the log.
            tracing::error!(error = %e, "readiness: database unavailable");
            let mut e = ApiError::unavailable("database unavailable");
            e.retry_after_s = Some(crate::error::RETRY_AFTER_S);
            Err(e)
        }
    }
}

#[utoipa::path(get, path = "/metrics", tag = "ops",
    responses((status = 200, description = "Prometheus text exposition", content_type = "text/plain", body = String)))]
pub async fn metrics(State(state): State<AppState>) -> Response {
    if let Ok((queued, running)) = state.store.fit_counts().await {
        metrics::gauge!("stickslip_fits_queued").set(queued as f64);
        metrics::gauge!("stickslip_fits_running").set(running as f64);
    }
    (
        StatusCode::OK,
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        state.metrics.render(),
    )
        .into_response()
}
