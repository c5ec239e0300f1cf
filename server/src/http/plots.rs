//! What a lab engineer looks at: a fit's figures (`GET /v1/fits/{id}/plots`,
//! `GET /v1/fits/{id}/plots/{name}.svg`), its report
//! (`GET /v1/fits/{id}/report.html`) and the figure of a sticking-limits
//! upload (`GET /v1/rigs/{id}/sticking-limits/{dataset_id}/plot.svg`).
//!
//! Figures are drawn on request from the stored inputs and the stored result
//! (a fit is a pure function of them, so nothing is cached or stored twice),
//! off the async runtime: the trace and verification figures run the
//! simulator.

use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::ToSchema;

use super::rfc3339;
use crate::auth::AuthLab;
use crate::error::{ApiError, Problem};
use crate::plot::{self, FitFigures};
use crate::report::{self, InputFile, ReportInput};
use crate::state::AppState;
use crate::store::Fit;
use crate::wire::fit::FitResultDto;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/fits/{id}/plots", get(list_plots))
        .route("/v1/fits/{id}/plots/{file}", get(get_plot))
        .route("/v1/fits/{id}/report.html", get(get_report))
        .route(
            "/v1/rigs/{id}/sticking-limits/{dataset_id}/plot.svg",
            get(sticking_limits_plot),
        )
}

/// One figure of a fit.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PlotLink {
    /// `trace`, `friction`, `static-levels` (with sticking limits),
    /// `iteration-map`, `verification`.
    pub name: String,
    pub title: String,
    /// `GET` it for the SVG.
    pub href: String,
}

/// A fit's figures.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PlotList {
    pub fit_id: String,
    pub plots: Vec<PlotLink>,
    /// The report with every figure inline.
    pub report_href: String,
}

fn svg_response(svg: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            // Drawn from immutable stored inputs: a browser may keep it.
            (header::CACHE_CONTROL, "private, max-age=3600"),
        ],
        svg,
    )
        .into_response()
}

/// A succeeded fit of this lab with its result; 404 for another lab's or an
/// unknown id (the same answer), 409 while it has no result.
async fn succeeded(state: &AppState, lab: &str, id: &str) -> Result<(Fit, FitResultDto), ApiError> {
    let f = super::fits::load_fit(state, lab, id).await?;
    let model = match &f.model_id {
        Some(m) => state.store.get_model(lab, m).await?,
        None => None,
    };
    let Some(model) = model else {
        return Err(ApiError::conflict(format!(
            "the fit has no result yet (status {}): its figures exist once it has succeeded",
            f.status
        )));
    };
    let result: FitResultDto = super::from_json_text("fit result", &model.body)?;
    Ok((f, result))
}

/// What the figures are drawn from, and the report's inputs.
async fn figures(
    state: &AppState,
    f: &Fit,
    r: &FitResultDto,
) -> Result<(FitFigures, Vec<InputFile>), ApiError> {
    let inputs = crate::jobs::load_inputs(&state.store, f)
        .await
        .map_err(ApiError::internal)?;
    let trace =
        crate::pipeline::parse_trace(&inputs.trace_csv, usize::MAX).map_err(ApiError::internal)?;
    let model =
        identify::friction::FrictionModel::try_from(&r.model).map_err(ApiError::internal)?;
    let sticking = match &inputs.sticking_limits_csv {
        Some(csv) => {
            let rows = crate::wire::parse_sticking_limits_csv(csv).map_err(ApiError::internal)?;
            let est = identify::static_friction::estimate(&rows, &Default::default())
                .map_err(ApiError::internal)?;
            Some((rows, est))
        }
        None => None,
    };
    let mut files = vec![InputFile::new(
        "trace",
        &format!("trace {}", f.trace_id),
        inputs.trace_csv.as_bytes(),
    )];
    let experiment_json = serde_json::to_string_pretty(
        &crate::wire::experiment::ExperimentDto::from(&inputs.experiment),
    )
    .unwrap_or_default();
    files.push(InputFile::new(
        "experiment metadata (canonical, as stored)",
        &format!("trace {}", f.trace_id),
        experiment_json.as_bytes(),
    ));
    if let (Some(id), Some(csv)) = (&f.sticking_limits_id, &inputs.sticking_limits_csv) {
        files.push(InputFile::new(
            "sticking limits",
            &format!("sticking limits {id}"),
            csv.as_bytes(),
        ));
    }
    Ok((
        FitFigures {
            trace,
            experiment: inputs.experiment,
            model,
            edges: r.edge_models(),
            levels: (r.compensation.fs_plus_n, r.compensation.fs_minus_n),
            sticking,
        },
        files,
    ))
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(ApiError::internal)
}

#[utoipa::path(
    get, path = "/v1/fits/{id}/plots", tag = "fits",
    params(("id" = String, Path, description = "Fit id")),
    responses(
        (status = 200, description = "The fit's figures", body = PlotList),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The fit has not succeeded (yet)", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn list_plots(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Json<PlotList>, ApiError> {
    let (f, _) = succeeded(&state, &auth.lab_id, &id).await?;
    let mut names = vec![plot::TRACE, plot::FRICTION];
    if f.sticking_limits_id.is_some() {
        names.push(plot::STATIC_LEVELS);
    }
    // Every fit is of a PID trace (the fit takes no other), so every fit
    // has its iteration map.
    names.extend([plot::ITERATION_MAP, plot::VERIFICATION]);
    Ok(Json(PlotList {
        plots: names
            .into_iter()
            .map(|p| PlotLink {
                name: p.name.into(),
                title: p.title.into(),
                href: format!("/v1/fits/{}/plots/{}.svg", f.id, p.name),
            })
            .collect(),
        report_href: format!("/v1/fits/{}/report.html", f.id),
        fit_id: f.id,
    }))
}

#[utoipa::path(
    get, path = "/v1/fits/{id}/plots/{file}", tag = "fits",
    params(("id" = String, Path, description = "Fit id"),
           ("file" = String, Path, description = "`{name}.svg`, a name from `GET /v1/fits/{id}/plots`")),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml", body = String),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit in this lab, or no such figure of it", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The fit has not succeeded (yet)", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_plot(
    State(state): State<AppState>,
    auth: AuthLab,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let (f, r) = succeeded(&state, &auth.lab_id, &id).await?;
    let no_such = || ApiError::not_found("figure of this fit");
    let name = file.strip_suffix(".svg").ok_or_else(no_such)?.to_string();
    let (figs, _) = figures(&state, &f, &r).await?;
    let svg = blocking(move || figs.render(&name))
        .await?
        .ok_or_else(no_such)?
        .map_err(ApiError::internal)?;
    Ok(svg_response(svg))
}

#[utoipa::path(
    get, path = "/v1/fits/{id}/report.html", tag = "fits",
    params(("id" = String, Path, description = "Fit id")),
    responses(
        (status = 200, description = "The fit report: one self-contained HTML file (figures inline, no scripts, nothing fetched)", content_type = "text/html", body = String),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such fit in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The fit has not succeeded (yet)", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn get_report(
    State(state): State<AppState>,
    auth: AuthLab,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let (f, r) = succeeded(&state, &auth.lab_id, &id).await?;
    let (figs, inputs) = figures(&state, &f, &r).await?;
    let title = format!("Fit report {}", f.id);
    let fitted_at = f.finished_at_ms.map(rfc3339);
    let html = blocking(move || {
        report::render(&ReportInput {
            title,
            result: &r,
            figures: &figs,
            inputs,
            fitted_at,
        })
    })
    .await?;
    Ok((
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            // Nothing in the report runs or loads anything.
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'none'; style-src 'unsafe-inline'; img-src data:",
            ),
        ],
        html,
    )
        .into_response())
}

#[utoipa::path(
    get, path = "/v1/rigs/{id}/sticking-limits/{dataset_id}/plot.svg", tag = "uploads",
    params(("id" = String, Path, description = "Rig id"), ("dataset_id" = String, Path, description = "Dataset id")),
    responses(
        (status = 200, description = "The static levels per gain, with mean, bound, trend and outliers", content_type = "image/svg+xml", body = String),
        (status = 401, description = "Missing or bad token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such dataset for this rig in this lab", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "The stored upload was rejected: it has no estimate to draw", body = Problem, content_type = "application/problem+json"),
    ),
    security(("bearer" = []))
)]
pub async fn sticking_limits_plot(
    State(state): State<AppState>,
    auth: AuthLab,
    Path((rig_id, dataset_id)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let d = state
        .store
        .get_dataset(&auth.lab_id, &dataset_id)
        .await?
        .filter(|d| d.rig_id == rig_id && d.kind == "sticking_limits")
        .ok_or_else(|| ApiError::not_found("sticking-limits dataset"))?;
    let csv = String::from_utf8(d.raw_body)
        .map_err(|_| ApiError::validation("the stored upload is not UTF-8 text"))?;
    let svg = blocking(move || -> Result<String, ApiError> {
        let rows = crate::wire::parse_sticking_limits_csv(&csv)
            .map_err(|e| ApiError::validation(e.to_string()))?;
        let est = identify::static_friction::estimate(&rows, &Default::default())
            .map_err(|e| ApiError::validation(e.to_string()))?;
        plot::static_levels::figure(&rows, &est).map_err(ApiError::internal)
    })
    .await??;
    Ok(svg_response(svg))
}
