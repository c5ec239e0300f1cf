use super::*;
use crate::pipeline::{identify_rig, parse_trace};
use crate::plot::FitFigures;
use crate::wire;
use identify::fit::{FamilyChoice, FitControl};
use std::sync::atomic::AtomicBool;

#[test]
fn a_report_has_every_part_and_escapes_its_inputs() {
    let trace_csv = include_str!("../../../examples/trace-rig-8hz.csv");
    let meta = include_str!("../../../examples/meta-rig.json");
    let trace = parse_trace(trace_csv, usize::MAX).unwrap();
    let exp = wire::parse_experiment_json(meta).unwrap();
    let cancel = AtomicBool::new(false);
    let control = FitControl::cancelled_by(&cancel);
    let id = identify_rig(
        &trace,
        &exp,
        None,
        &crate::pipeline::Search {
            family: FamilyChoice::One(identify::friction::Family::Stiction),
            seed: 0,
            max_evaluations: 300,
            time_budget_s: None,
        },
        &control,
    )
    .unwrap();
    let doc = id.document(0);
    let figures = FitFigures::from_identification(&id, trace, exp);
    let html = render(&ReportInput {
        title: "Fit of <rig & co>".into(),
        result: &doc,
        figures: &figures,
        inputs: vec![
            InputFile::new(
                "trace",
                "<script>alert(1)</script>.csv",
                trace_csv.as_bytes(),
            ),
            InputFile::new("experiment metadata", "meta.json", meta.as_bytes()),
        ],
        fitted_at: Some("2026-12-15T00:00:00Z".into()),
    });
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(html.contains("<title>Fit of &lt;rig &amp; co&gt;</title>"));
    assert!(!html.contains("<script>"), "inputs' names are escaped");
    assert!(html.contains("&lt;script&gt;alert(1)&lt;/script&gt;.csv"));
    assert!(html.contains(&hex::encode(Sha256::digest(trace_csv.as_bytes()))));
    for part in [
        "id=\"summary\"",
        "id=\"model\"",
        "id=\"compensation\"",
        "id=\"verification\"",
        "id=\"inputs\"",
        "id=\"plot-trace\"",
        "id=\"plot-friction\"",
        "id=\"plot-iteration-map\"",
        "id=\"plot-verification\"",
        "slip_plus.b_nspm",
        "95 % interval",
        "stickslip ",
    ] {
        assert!(html.contains(part), "no {part}");
    }
    assert_eq!(html.matches("<svg").count(), 4);
    // Self-contained: nothing fetched when it is opened.
    assert!(!html.contains("src=") && !html.contains("<link"));
}
