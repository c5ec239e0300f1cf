//! The lab engineer's web page at `/`: plain HTML, CSS and one JavaScript
//! module, embedded in the binary (no build step, nothing fetched from
//! elsewhere at run time). The page is public; everything it shows comes
//! from the token-protected API, called from the browser with the token the
//! engineer pastes.

use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;

const INDEX: &str = include_str!("../web/index.html");
const APP_JS: &str = include_str!("../web/app.js");
const APP_CSS: &str = include_str!("../web/app.css");

/// Only this origin; images from blob URLs (the figures, fetched with the
/// token) and inline SVG; the report in a sandboxed `srcdoc` frame, which
/// inherits this policy: its one inline `<style>` needs 'unsafe-inline'
/// for styles (scripts stay 'self' only).
const CSP: &str =
    "default-src 'self'; img-src 'self' blob: data:; style-src 'self' 'unsafe-inline'; \
                   script-src 'self'; connect-src 'self'; frame-src 'self' blob: about:; \
                   object-src 'none'; base-uri 'none'; form-action 'self'";

/// Bytes the embedded assets add to the binary.
pub const ASSET_BYTES: usize = INDEX.len() + APP_JS.len() + APP_CSS.len();

pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route("/", get(index))
        .route("/ui/app.js", get(app_js))
        .route("/ui/app.css", get(app_css))
}

fn asset(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CONTENT_SECURITY_POLICY, CSP),
            // The assets change with the binary: revalidate each load.
            (header::CACHE_CONTROL, "no-cache"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
}

async fn index() -> impl IntoResponse {
    asset("text/html; charset=utf-8", INDEX)
}

async fn app_js() -> impl IntoResponse {
    asset("text/javascript; charset=utf-8", APP_JS)
}

async fn app_css() -> impl IntoResponse {
    asset("text/css; charset=utf-8", APP_CSS)
}
