//! SVG figures of a fit and of a sticking-limits upload, drawn with plotters'
//! SVG backend: one function per figure (one file each), colours and fonts in
//! [`style`]. Served by `GET /v1/fits/{id}/plots/{name}.svg`, inlined in the
//! fit report, written by the CLI's `--plot DIR`.
//!
//! Every figure is a pure function of identify's types; [`FitFigures`] holds
//! what a fit's figures need and knows which figures a fit has.

pub mod friction;
pub mod iteration_map;
pub mod static_levels;
pub mod style;
pub mod trace;
pub mod verification;

use identify::controller::{Experiment, Law};
use identify::fit::Objective;
use identify::friction::FrictionModel;
use identify::limit_cycle::{self, MapOptions};
use identify::static_friction::{StaticFrictionEstimate, StickingLimit};
use identify::trace::Trace;
use plotters::coord::Shift;
use plotters::prelude::*;

/// A figure that could not be drawn (a plotters error, or a simulation the
/// inputs do not allow).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlotError(pub String);

impl std::fmt::Display for PlotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot draw the figure: {}", self.0)
    }
}

impl std::error::Error for PlotError {}

impl From<identify::Error> for PlotError {
    fn from(e: identify::Error) -> Self {
        PlotError(e.to_string())
    }
}

pub(crate) fn err(e: impl std::fmt::Debug) -> PlotError {
    PlotError(format!("{e:?}"))
}

/// Draws on a fresh white SVG of `size` and returns its text, with a
/// `<title>` (what a screen reader and a browser tab say) added after the
/// root element's opening tag: plotters writes none.
pub(crate) fn svg(
    size: (u32, u32),
    title: &str,
    draw: impl FnOnce(DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(root.clone())?;
        root.present().map_err(err)?;
    }
    let at = buf
        .find("<svg")
        .and_then(|i| buf[i..].find('>').map(|j| i + j + 1))
        .ok_or_else(|| PlotError("the backend wrote no <svg> element".into()))?;
    let head = format!(
        " role=\"img\" aria-label=\"{}\"",
        html_escape::encode_double_quoted_attribute(title)
    );
    buf.insert_str(
        at,
        &format!("<title>{}</title>", html_escape::encode_text(title)),
    );
    buf.insert_str(at - 1, &head);
    Ok(buf)
}

/// A figure's name (its file and URL stem) and title.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlotInfo {
    pub name: &'static str,
    pub title: &'static str,
}

pub const TRACE: PlotInfo = PlotInfo {
    name: "trace",
    title: "Measured trace with the fitted model's simulation",
};
pub const FRICTION: PlotInfo = PlotInfo {
    name: "friction",
    title: "Friction curve with the span of the parameter intervals",
};
pub const STATIC_LEVELS: PlotInfo = PlotInfo {
    name: "static-levels",
    title: "Static friction levels per gain",
};
pub const ITERATION_MAP: PlotInfo = PlotInfo {
    name: "iteration-map",
    title: "Iteration map of the PID limit cycle",
};
pub const VERIFICATION: PlotInfo = PlotInfo {
    name: "verification",
    title: "Verification: PD alone, PID and PD with compensation",
};

/// How long the verification figure's runs last (s): the compensated and
/// PD runs settle in a few seconds, and a PID cycle shows a few periods.
pub const VERIFICATION_DURATION_S: f64 = 20.0;

/// What a fit's figures are drawn from.
pub struct FitFigures {
    pub trace: Trace,
    pub experiment: Experiment,
    pub model: FrictionModel,
    /// Models at the ends of the parameter intervals.
    pub edges: Vec<(String, FrictionModel)>,
    /// The compensator's `F~s+`, `F~s-` (N).
    pub levels: (f64, f64),
    /// The sticking limits the static levels were fixed from, if any.
    pub sticking: Option<(Vec<StickingLimit>, StaticFrictionEstimate)>,
}

impl FitFigures {
    /// A fresh fit's figures (the CLI: the report is at hand, with its
    /// edge models).
    pub fn from_identification(
        id: &crate::pipeline::Identification,
        trace: Trace,
        experiment: Experiment,
    ) -> Self {
        FitFigures {
            trace,
            experiment,
            model: id.report.model,
            edges: id.report.edge_models(),
            levels: (id.compensation.fs_plus_n, id.compensation.fs_minus_n),
            sticking: None,
        }
    }

    /// The figures this fit has, in the order a report shows them.
    pub fn available(&self) -> Vec<PlotInfo> {
        let mut v = vec![TRACE, FRICTION];
        if self.sticking.is_some() {
            v.push(STATIC_LEVELS);
        }
        if matches!(self.experiment.controller.law, Law::Pid) {
            v.push(ITERATION_MAP);
        }
        v.push(VERIFICATION);
        v
    }

    /// The figure `name`, or `None` when this fit has no such figure.
    pub fn render(&self, name: &str) -> Option<Result<String, PlotError>> {
        let info = self.available().into_iter().find(|p| p.name == name)?;
        Some(match info.name {
            "trace" => self.trace_svg(),
            "friction" => self.friction_svg(),
            "static-levels" => match &self.sticking {
                Some((rows, est)) => static_levels::figure(rows, est),
                None => unreachable!("listed only with sticking limits"),
            },
            "iteration-map" => {
                limit_cycle::predict(&self.model, &self.experiment, &MapOptions::default())
                    .map_err(PlotError::from)
                    .and_then(|p| iteration_map::figure(&p))
            }
            _ => self.verification_svg(),
        })
    }

    fn trace_svg(&self) -> Result<String, PlotError> {
        let obj = Objective::new(&self.trace, &self.experiment)?;
        let overlay = obj.overlay(&self.model);
        trace::figure(&self.trace, obj.analysis(), &overlay, &self.model)
    }

    fn friction_svg(&self) -> Result<String, PlotError> {
        let obj = Objective::new(&self.trace, &self.experiment)?;
        let slips: Vec<friction::SlipPoint> = obj
            .analysis()
            .slips
            .iter()
            .filter(|s| s.duration_s > 0.0)
            .map(|s| (s.jump_m / s.duration_s, s.mean_force_n))
            .collect();
        // The fastest the model's simulation of the log moves (smooth, unlike
        // a difference of the noisy log).
        let v_max = obj
            .overlay(&self.model)
            .iter()
            .flat_map(|shot| {
                shot.windows(2)
                    .filter(|w| w[1].0 > w[0].0)
                    .map(|w| ((w[1].2 - w[0].2) / (w[1].0 - w[0].0)).abs())
                    .collect::<Vec<_>>()
            })
            .fold(0.0, f64::max)
            * 1.1;
        friction::figure(&self.model, &self.edges, &slips, v_max)
    }

    fn verification_svg(&self) -> Result<String, PlotError> {
        let x0 = identify::compensation::VerificationOptions::default().starts_m[0];
        let runs = verification::simulate_runs(
            &self.model,
            &self.experiment,
            self.levels,
            x0,
            VERIFICATION_DURATION_S,
        )?;
        verification::figure(&runs)
    }
}

#[cfg(test)]
mod tests;
