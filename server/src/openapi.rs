//! The OpenAPI 3.1 document, generated with utoipa from the handlers'
//! annotations, and its route `GET /openapi.json` (here, so that the
//! handlers do not import the document that lists them).

use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use crate::http;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "A lab token from `stickslip token create --lab NAME`.",
                    ))
                    .build(),
            ),
        );
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "stickslip",
        description = "Identify a rig's stick-slip friction model and the levels of its friction compensator from a PD sticking-limit table and a PID limit-cycle trace.\n\nEvery error is an RFC 9457 `application/problem+json` document. Every rig, dataset, fit and model belongs to the lab of the bearer token; another lab's ids answer 404. Uploads are stored verbatim before anything is derived from them. `Idempotency-Key` on uploads and fit creation makes retries safe.",
    ),
    paths(
        http::rigs::create_rig, http::rigs::list_rigs, http::rigs::get_rig, http::rigs::list_uploads,
        http::sticking_limits::upload, http::sticking_limits::get_one,
        http::traces::upload, http::traces::get_one, http::traces::evaluate,
        http::fits::create_fit, http::fits::get_fit, http::fits::fit_events, http::fits::cancel_fit,
        http::lists::list_traces, http::lists::list_sticking_limits, http::lists::list_fits,
        http::models::get_model, http::models::rig_models,
        http::plots::list_plots, http::plots::get_plot, http::plots::get_report, http::plots::sticking_limits_plot,
        http::ops::healthz, http::ops::readyz, http::ops::metrics, serve_document,
    ),
    components(schemas(
        crate::error::Problem, crate::error::FieldError,
        crate::wire::rig::RigCreate, crate::wire::rig::RigView, crate::wire::rig::RigList, http::rigs::UploadList, http::rigs::RigUpload,
        http::sticking_limits::StickingLimitsUploaded, http::traces::TraceUploaded,
        crate::wire::evaluation::EvaluationDto,
        http::fits::FitCreate, http::fits::FitOptions, http::fits::FitEvent, http::fits::FitView, http::fits::FitProgressView, http::fits::EffectiveOptions,
        http::models::ModelView, http::models::ModelSummary, http::models::RigModels,
        http::ops::Health, http::ops::Ready,
        http::plots::PlotList, http::plots::PlotLink,
    )),
    modifiers(&BearerAuth),
    tags(
        (name = "rigs", description = "Rigs and their default experiment settings"),
        (name = "uploads", description = "Sticking-limit tables and traces, stored verbatim"),
        (name = "fits", description = "Fit jobs, their progress (SSE) and cancellation"),
        (name = "models", description = "Identified friction models and compensation"),
        (name = "ops", description = "Health, readiness, metrics, this document (no auth)"),
    )
)]
pub struct ApiDoc;

/// `GET /openapi.json`.
pub fn router<S: Clone + Send + Sync + 'static>() -> axum::Router<S> {
    axum::Router::new().route("/openapi.json", axum::routing::get(serve_document))
}

#[utoipa::path(get, path = "/openapi.json", tag = "ops",
    responses((status = 200, description = "This document", content_type = "application/json", body = Object)))]
pub async fn serve_document() -> axum::Json<serde_json::Value> {
    axum::Json(document_json())
}

pub fn document() -> utoipa::openapi::OpenApi {
    ApiDoc::openapi()
}

/// The document as served. utoipa 5 writes a response link's fields in
/// snake case (`operation_id`, `request_body`); OpenAPI names them in camel
/// case, which is what clients following links read.
pub fn document_json() -> serde_json::Value {
    let mut doc = serde_json::to_value(document()).expect("the document serializes");
    let paths = doc.get_mut("paths").and_then(|p| p.as_object_mut());
    for op in paths.into_iter().flat_map(|p| p.values_mut()) {
        let ops = op.as_object_mut().into_iter().flat_map(|o| o.values_mut());
        let responses = ops.filter_map(|o| o.get_mut("responses")?.as_object_mut());
        for response in responses.flat_map(|r| r.values_mut()) {
            let links = response.get_mut("links").and_then(|l| l.as_object_mut());
            for link in links.into_iter().flat_map(|l| l.values_mut()) {
                let Some(link) = link.as_object_mut() else {
                    continue;
                };
                for (snake, camel) in [
                    ("operation_id", "operationId"),
                    ("operation_ref", "operationRef"),
                    ("request_body", "requestBody"),
                ] {
                    if let Some(v) = link.remove(snake) {
                        link.insert(camel.to_string(), v);
                    }
                }
            }
        }
    }
    doc
}
