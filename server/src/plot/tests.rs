//! Each figure drawn from the examples: an SVG with its title, axes and
//! series labels.

use super::*;
use crate::wire;

fn figures(with_sticking: bool) -> FitFigures {
    let trace = crate::pipeline::parse_trace(
        include_str!("../../../examples/trace-rig-8hz.csv"),
        usize::MAX,
    )
    .unwrap();
    let experiment =
        wire::parse_experiment_json(include_str!("../../../examples/meta-rig.json")).unwrap();
    let model =
        wire::parse_model_json(include_str!("../../../examples/model-table-4-11.json")).unwrap();
    let mut dto = wire::model::FrictionModelDto::from(&model);
    dto.slip_plus.b_nspm *= 1.3;
    let edge = FrictionModel::try_from(&dto).unwrap();
    let sticking = with_sticking.then(|| {
        let rows = wire::parse_sticking_limits_csv(include_str!("../../../examples/table-3-1.csv"))
            .unwrap();
        let est = identify::static_friction::estimate(&rows, &Default::default()).unwrap();
        (rows, est)
    });
    FitFigures {
        trace,
        experiment,
        model,
        edges: vec![("slip_plus.b_nspm at upper".into(), edge)],
        levels: (2.0, -2.0),
        sticking,
    }
}

fn check(svg: &str, expected: &[&str]) {
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(200)]);
    assert!(svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("<title>") && svg.contains("role=\"img\""));
    assert!(svg.len() > 2000, "{} bytes", svg.len());
    for e in expected {
        assert!(svg.contains(e), "no {e:?} in the figure");
    }
}

#[test]
fn a_fit_lists_its_figures() {
    let names = |f: &FitFigures| f.available().iter().map(|p| p.name).collect::<Vec<_>>();
    assert_eq!(
        names(&figures(false)),
        ["trace", "friction", "iteration-map", "verification"]
    );
    assert_eq!(
        names(&figures(true)),
        [
            "trace",
            "friction",
            "static-levels",
            "iteration-map",
            "verification"
        ]
    );
    assert!(figures(false).render("static-levels").is_none());
    assert!(figures(false).render("nonsense").is_none());
}

#[test]
fn trace_figure() {
    let svg = figures(false).render("trace").unwrap().unwrap();
    check(
        &svg,
        &[
            "measured x",
            "model, simulated per slip",
            "stick (at rest)",
            "model Fs+",
            "model Fs-",
            "time t (s)",
            "position x (m)",
            "control force u (N)",
            "<polyline",
            "<rect",
        ],
    );
    // The measured log is grey, the model blue, in every figure.
    assert!(
        svg.contains("#444444") && svg.contains("#1F6FB4"),
        "colours"
    );
}

#[test]
fn friction_figure() {
    let svg = figures(false).render("friction").unwrap().unwrap();
    check(
        &svg,
        &[
            "velocity v (m/s)",
            "friction force F (N)",
            "model slipping force (stiction)",
            "sticking limit Fs+ = 1.744 N",
            "sticking limit Fs- = -1.439 N",
            "span over the parameter intervals",
            "measured slips",
            "<polygon",
        ],
    );
}

#[test]
fn static_levels_figure() {
    let svg = figures(true).render("static-levels").unwrap().unwrap();
    check(
        &svg,
        &[
            "proportional gain Kp (N/m)",
            "static friction level (N)",
            "Fs+ per row",
            "Fs- per row",
            "Fs+ mean 1.744 N",
            "Fs- mean -1.439 N",
            "Fs+ bound",
            "trend against position",
        ],
    );
}

#[test]
fn iteration_map_figure() {
    let svg = figures(false).render("iteration-map").unwrap().unwrap();
    check(
        &svg,
        &[
            "stick position x_i (m)",
            "next stick position x_i+1 (m)",
            "identity x_i+1 = x_i",
            "quadratic fit",
            "simulated map (model)",
            "fixed point",
        ],
    );
}

#[test]
fn verification_figure() {
    let svg = figures(false).render("verification").unwrap().unwrap();
    check(
        &svg,
        &[
            "PD alone",
            "PID",
            "PD + compensation",
            "PD sticking band",
            "x0 = 0.3 m",
            "control force u (N)",
        ],
    );
}

#[test]
fn titles_are_escaped() {
    let svg = svg((100, 100), "a <b> & \"c\"", |_| Ok(())).unwrap();
    assert!(
        svg.contains("<title>a &lt;b&gt; &amp; \"c\"</title>"),
        "{svg}"
    );
    assert!(
        svg.contains("aria-label=\"a &lt;b&gt; &amp; &quot;c&quot;\""),
        "{svg}"
    );
}
