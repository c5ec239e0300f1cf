//! The fit report: one self-contained HTML file per fit (figures inline as
//! SVG, no scripts, no external resources) that a lab engineer can mail,
//! archive or print: the model with its intervals and what is not
//! identifiable, the compensator's levels, the verification, the inputs with
//! their sha256 checksums, and the versions that made it.
//!
//! Every text that comes from data (labels, notes, file names) goes through
//! `html_escape`; the only markup not built here is the figures' SVG, which
//! plotters writes with its own text escaping.

use std::fmt::Write as _;

use html_escape::{encode_double_quoted_attribute as attr, encode_text as text};
use sha2::{Digest, Sha256};

use crate::plot::{FitFigures, PlotInfo};
use crate::wire::fit::{FitResultDto, RunDto};

/// One input of the fit, as the report names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputFile {
    /// What it is: "trace", "experiment metadata", "sticking limits".
    pub role: String,
    /// A file name or a stored dataset's id.
    pub name: String,
    pub bytes: usize,
    pub sha256: String,
}

impl InputFile {
    pub fn new(role: &str, name: &str, body: &[u8]) -> Self {
        InputFile {
            role: role.into(),
            name: name.into(),
            bytes: body.len(),
            sha256: hex::encode(Sha256::digest(body)),
        }
    }
}

/// What a report is made of.
pub struct ReportInput<'a> {
    /// The heading, e.g. "Fit 3f2a…" or the trace's file name.
    pub title: String,
    pub result: &'a FitResultDto,
    pub figures: &'a FitFigures,
    pub inputs: Vec<InputFile>,
    /// When the fit was made (RFC 3339), if known.
    pub fitted_at: Option<String>,
}

/// The versions that made a report.
pub fn versions() -> String {
    format!(
        "stickslip {} (identify {}, plotters 0.3)",
        env!("CARGO_PKG_VERSION"),
        env!("CARGO_PKG_VERSION")
    )
}

const STYLE: &str = include_str!("report.css");

/// The report's HTML. A figure that cannot be drawn is replaced by a note
/// saying why, so one bad figure does not lose the rest of the report.
pub fn render(r: &ReportInput) -> String {
    let d = r.result;
    let mut h = String::with_capacity(256 * 1024);
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{}</title><style>{STYLE}</style></head><body><main>",
        text(&r.title)
    );
    let _ = write!(h, "<header><h1>{}</h1><p class=\"meta\">", text(&r.title));
    if let Some(t) = &r.fitted_at {
        let _ = write!(h, "Fitted {} · ", text(t));
    }
    let _ = write!(h, "{} · seed {}</p></header>", text(&versions()), d.seed);

    summary(&mut h, d);
    model(&mut h, d);
    compensation(&mut h, d);
    verification(&mut h, d);
    figures(&mut h, r.figures);
    inputs(&mut h, &r.inputs);
    candidates(&mut h, d);
    if !d.notes.is_empty() || !d.analysis.notes.is_empty() {
        h.push_str("<section id=\"notes\"><h2>Notes</h2><ul>");
        for n in d.notes.iter().chain(&d.analysis.notes) {
            let _ = write!(h, "<li>{}</li>", text(n));
        }
        h.push_str("</ul></section>");
    }
    h.push_str("</main></body></html>\n");
    h
}

fn family_name(f: crate::wire::model::FamilyDto) -> &'static str {
    identify::friction::Family::from(f).name()
}

fn num(x: f64, unit: &str) -> String {
    let v = if x != 0.0 && x.abs() < 0.01 {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    };
    if unit.is_empty() {
        v
    } else {
        format!("{v} {unit}")
    }
}

fn opt(x: Option<f64>, unit: &str) -> String {
    x.map_or("–".into(), |v| num(v, unit))
}

fn summary(h: &mut String, d: &FitResultDto) {
    let c = &d.compensation;
    let v = &d.verification;
    let verdict = if v.converged {
        "<strong class=\"ok\">converges</strong> on every model and start"
    } else {
        "<strong class=\"bad\">does not converge</strong> on every model and start: do not load these levels"
    };
    let motion = serde_json::to_value(d.analysis.motion)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
        .replace('_', " ");
    let _ = write!(
        h,
        "<section id=\"summary\"><h2>Summary</h2><dl class=\"summary\">\
         <dt>Model</dt><dd>{} (static levels {})</dd>\
         <dt>Compensator levels</dt><dd><span class=\"big\">F~s+ = {} · F~s− = {}</span></dd>\
         <dt>Verification</dt><dd>the compensated controller {verdict}</dd>\
         <dt>Trace</dt><dd>{} rows over {}; motion: {}</dd></dl></section>",
        text(family_name(d.model.family)),
        text(
            &serde_json::to_value(d.static_levels)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default()
        ),
        num(c.fs_plus_n, "N"),
        num(c.fs_minus_n, "N"),
        d.analysis.rows,
        format_args!("{:.1} s", d.analysis.duration_s),
        text(&motion),
    );
}

fn model(h: &mut String, d: &FitResultDto) {
    let m = &d.model;
    h.push_str("<section id=\"model\"><h2>Friction model</h2><table><caption>The identified model, eq. 4.9 per direction</caption><thead><tr><th scope=\"col\">parameter</th><th scope=\"col\">value</th><th scope=\"col\">95 % interval</th><th scope=\"col\">identifiable</th></tr></thead><tbody>");
    let rows: [(&str, f64, &str); 10] = [
        ("fs_plus_n", m.fs_plus_n, "N"),
        ("fs_minus_n", m.fs_minus_n, "N"),
        ("slip_plus.f0_n", m.slip_plus.f0_n, "N"),
        ("slip_plus.df_n", m.slip_plus.df_n, "N"),
        ("slip_plus.v0_mps", m.slip_plus.v0_mps, "m/s"),
        ("slip_plus.b_nspm", m.slip_plus.b_nspm, "N·s/m"),
        ("slip_minus.f0_n", m.slip_minus.f0_n, "N"),
        ("slip_minus.df_n", m.slip_minus.df_n, "N"),
        ("slip_minus.v0_mps", m.slip_minus.v0_mps, "m/s"),
        ("slip_minus.b_nspm", m.slip_minus.b_nspm, "N·s/m"),
    ];
    for (name, value, unit) in rows {
        let u = d.uncertainty.0.get(name);
        let (interval, ident) = match u {
            Some(u) if u.identifiable => (
                format!("[{}, {}]", num(u.lower, ""), num(u.upper, "")),
                "yes".to_string(),
            ),
            Some(u) => (
                format!("[{}, {}]", num(u.lower, ""), num(u.upper, "")),
                format!(
                    "<strong class=\"bad\">not identifiable</strong>{}",
                    u.note
                        .as_deref()
                        .map(|n| format!(": {}", text(n)))
                        .unwrap_or_default()
                ),
            ),
            None if name.starts_with("fs_") && d.static_friction.is_some() => {
                ("fixed from the sticking limits".into(), "–".into())
            }
            None if value == 0.0 && (name.ends_with(".df_n") || name.ends_with(".v0_mps")) => {
                // Not a parameter of this family (coulomb, stiction): no row.
                continue;
            }
            None => ("fixed".into(), "–".into()),
        };
        let _ = write!(
            h,
            "<tr><th scope=\"row\"><code>{}</code></th><td>{}</td><td>{}</td><td>{}</td></tr>",
            text(name),
            num(value, unit),
            text(&interval),
            ident
        );
    }
    let g = &d.goodness;
    let _ = write!(
        h,
        "</tbody></table><p>alpha (zero band) {} · reduced chi² {} · RMS path misfit {} · RMS rest-position misfit {} · RMS breakaway misfit {} · {} evaluations, {}</p></section>",
        num(m.alpha_mps, "m/s"),
        num(g.reduced_chi2, ""),
        num(g.rms_path_m, "m"),
        num(g.rms_stick_position_m, "m"),
        num(g.rms_breakaway_n, "N"),
        d.evaluations,
        match d.stop_reason {
            crate::wire::fit::StopReasonDto::Converged => "the search converged",
            crate::wire::fit::StopReasonDto::MaxEvaluations => "stopped by the evaluation budget",
            crate::wire::fit::StopReasonDto::TimeBudget => "stopped by the time budget",
        },
    );
}

fn compensation(h: &mut String, d: &FitResultDto) {
    let c = &d.compensation;
    let _ = write!(
        h,
        "<section id=\"compensation\"><h2>Compensation (Chapter 5)</h2><table><tbody>\
         <tr><th scope=\"row\">F~s+ (applied for x &lt; 0 inside the band)</th><td>{}</td></tr>\
         <tr><th scope=\"row\">F~s− (applied for x &gt; 0 inside the band)</th><td>{}</td></tr>\
         <tr><th scope=\"row\">eps</th><td>{}</td></tr>\
         <tr><th scope=\"row\">x~L</th><td>{}</td></tr>\
         <tr><th scope=\"row\">x~H</th><td>{}</td></tr>\
         <tr><th scope=\"row\">Kp</th><td>{}</td></tr>\
         <tr><th scope=\"row\">margin over the bounds</th><td>{}</td></tr>\
         </tbody></table><p class=\"basis\">{}</p></section>",
        num(c.fs_plus_n, "N"),
        num(c.fs_minus_n, "N"),
        num(c.eps_m, "m"),
        num(c.x_low_m, "m"),
        num(c.x_high_m, "m"),
        num(c.kp, "N/m"),
        num(c.margin_n, "N"),
        text(&c.basis)
    );
}

fn runs_table(h: &mut String, caption: &str, runs: &[RunDto]) {
    let _ = write!(
        h,
        "<table><caption>{}</caption><thead><tr><th scope=\"col\">model</th><th scope=\"col\">x0</th><th scope=\"col\">converged</th><th scope=\"col\">settling time</th><th scope=\"col\">final error</th><th scope=\"col\">max |force|</th><th scope=\"col\">sticks</th></tr></thead><tbody>",
        text(caption)
    );
    for r in runs {
        let _ = write!(
            h,
            "<tr><th scope=\"row\">{}</th><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            text(&r.model),
            num(r.x0_m, "m"),
            if r.converged { "yes" } else { "<strong class=\"bad\">no</strong>" },
            opt(r.settling_time_s, "s"),
            num(r.final_error_m, "m"),
            num(r.max_abs_force_n, "N"),
            r.sticks
        );
    }
    h.push_str("</tbody></table>");
}

fn verification(h: &mut String, d: &FitResultDto) {
    let v = &d.verification;
    let _ = write!(
        h,
        "<section id=\"verification\"><h2>Verification</h2><p>The rig's own controller with the compensation, simulated on the identified model and on models at the edges of its intervals: {} · worst final error {} · worst settling time {}.</p>",
        if v.converged { "<strong class=\"ok\">all converged</strong>" } else { "<strong class=\"bad\">not all converged</strong>" },
        num(v.worst_final_error_m, "m"),
        opt(v.worst_settling_time_s, "s"),
    );
    runs_table(h, "PD + compensation", &v.runs);
    let _ = write!(
        h,
        "<p>PD alone rests in [{}, {}] (worst final error {}).</p>",
        num(v.pd_alone.x_low_m, "m"),
        num(v.pd_alone.x_high_m, "m"),
        num(v.pd_alone.worst_final_error_m, "m")
    );
    if let Some(p) = &v.pid {
        let _ = write!(
            h,
            "<p>PID: worst limit cycle {}.</p><ul>",
            opt(p.worst_peak_to_peak_m, "m peak to peak")
        );
        for r in &p.runs {
            let _ = write!(h, "<li>{}: {}</li>", text(&r.model), text(&r.description));
        }
        h.push_str("</ul>");
    }
    h.push_str("</section>");
}

fn figures(h: &mut String, f: &FitFigures) {
    h.push_str("<section id=\"figures\"><h2>Figures</h2>");
    for PlotInfo { name, title } in f.available() {
        let _ = write!(h, "<figure id=\"plot-{}\" class=\"plot\">", attr(name));
        match f.render(name) {
            Some(Ok(svg)) => h.push_str(&svg),
            Some(Err(e)) => {
                let _ = write!(h, "<p class=\"bad\">{}</p>", text(&e.to_string()));
            }
            None => {}
        }
        let _ = write!(h, "<figcaption>{}</figcaption></figure>", text(title));
    }
    h.push_str("</section>");
}

fn inputs(h: &mut String, inputs: &[InputFile]) {
    h.push_str("<section id=\"inputs\"><h2>Inputs</h2><table><thead><tr><th scope=\"col\">input</th><th scope=\"col\">name</th><th scope=\"col\">bytes</th><th scope=\"col\">sha256</th></tr></thead><tbody>");
    for i in inputs {
        let _ = write!(
            h,
            "<tr><th scope=\"row\">{}</th><td>{}</td><td>{}</td><td><code>{}</code></td></tr>",
            text(&i.role),
            text(&i.name),
            i.bytes,
            text(&i.sha256)
        );
    }
    h.push_str("</tbody></table></section>");
}

fn candidates(h: &mut String, d: &FitResultDto) {
    h.push_str("<section id=\"candidates\"><h2>Families fitted</h2><table><thead><tr><th scope=\"col\">family</th><th scope=\"col\">AIC</th><th scope=\"col\">cost</th><th scope=\"col\">reduced chi²</th><th scope=\"col\">evaluations</th></tr></thead><tbody>");
    for c in &d.candidates {
        let _ = write!(
            h,
            "<tr><th scope=\"row\">{}</th><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            text(family_name(c.family)),
            opt(c.aic, ""),
            opt(c.cost, ""),
            num(c.reduced_chi2, ""),
            c.evaluations
        );
    }
    h.push_str("</tbody></table></section>");
}

#[cfg(test)]
mod tests;
