//! The `general` family (eq. 4.9 with every parameter free) through the
//! offline commands: `examples/model-general.json` is the model of the
//! independent simulator's validation case val_08 (SPEC §7).

use super::stickslip;

/// Under Table 4.10's PID the general model (a jump at breakaway and a
/// Stribeck fall, class U) sticks on alternate sides of the reference and
/// keeps doing so: the CSV holds the motion, sticks (friction = applied
/// force, v = 0) on both sides late in the run.
#[test]
fn simulate_a_general_model() {
    let out = stickslip(&[
        "simulate",
        "--model",
        "examples/model-general.json",
        "--meta",
        "examples/meta-table-4-10.json",
        "--duration",
        "60",
        "--every",
        "0.05",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,x,v,u,friction"));
    let rows: Vec<[f64; 5]> = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|c| c.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3], v[4]]
        })
        .collect();
    assert_eq!(rows.len(), 1200);
    assert_eq!(rows[0][1], 0.3);
    let late_sticks = |side: f64| {
        rows.iter()
            .filter(|r| r[0] > 30.0 && r[2] == 0.0 && r[1] * side > 0.0 && r[3] == r[4])
            .count()
    };
    assert!(late_sticks(1.0) > 0, "no late stick at x > 0");
    assert!(late_sticks(-1.0) > 0, "no late stick at x < 0");
}

/// The iteration map of the general model has a stable non-zero fixed
/// point, as for the other class-U families (§4.3).
#[test]
fn limit_cycle_of_a_general_model() {
    let out = stickslip(&[
        "limit-cycle",
        "--model",
        "examples/model-general.json",
        "--meta",
        "examples/meta-table-4-10.json",
        "--points",
        "8",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let fixed = doc["fixed_point_m"].as_f64().unwrap();
    assert!(fixed > 1e-3, "{doc}");
    assert_eq!(doc["stable"], true, "{doc}");
}

/// A slipping curve given as a positional array is refused, naming it.
#[test]
fn a_positional_curve_is_refused() {
    let f = super::TempFile::new(
        "positional.json",
        r#"{"family": "general", "fs_plus_n": 2.2, "fs_minus_n": -1.9, "alpha_mps": 0,
            "slip_plus": [1.9, 0.5, 0.06, 2.0],
            "slip_minus": {"f0_n": -1.7, "df_n": -0.4, "v0_mps": -0.05, "b_nspm": 2.5}}"#,
    );
    let out = stickslip(&[
        "simulate",
        "--model",
        f.path(),
        "--meta",
        "examples/meta-table-4-10.json",
        "--duration",
        "1",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("slip_plus"), "{err}");
    assert!(err.contains("positional array"), "{err}");
}
