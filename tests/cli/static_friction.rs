//! `stickslip static-friction FILE.csv [--json]` on Table 3.1 and on bad
//! files (SPEC §5.1, §6).

use crate::{stickslip, TempFile};

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

#[test]
fn json_on_table_3_1_is_one_document_with_the_spec_numbers() {
    let o = stickslip(&["static-friction", "examples/table-3-1.csv", "--json"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&stdout(&o)).expect("exactly one JSON document on stdout");
    assert_eq!(v["rows"], 10);
    let f = |side: &str, field: &str| {
        v[side][field]
            .as_f64()
            .unwrap_or_else(|| panic!("{side}.{field}"))
    };
    assert!((f("fs_plus", "mean_n") - 1.744).abs() < 5e-4);
    assert!((f("fs_plus", "std_n") - 0.033).abs() < 5e-4);
    assert!((f("fs_minus", "mean_n") + 1.439).abs() < 5e-4);
    assert!((f("fs_minus", "std_n") - 0.033).abs() < 5e-4);
    assert!((f("fs_plus", "stderr_n") - 0.0104).abs() < 1e-4);
    assert!((f("fs_plus", "min_n") - 1.705).abs() < 5e-4);
    assert!((f("fs_plus", "max_n") - 1.791).abs() < 5e-4);
    assert!((f("fs_plus", "bound_n") - 1.875).abs() < 1e-3);
    assert!(f("fs_minus", "bound_n") <= f("fs_minus", "min_n"));
    let t = &v["fs_plus"]["trend"];
    assert!((t["slope_n_per_m"].as_f64().unwrap() + 0.26).abs() < 0.01);
    assert!((t["p_value"].as_f64().unwrap() - 0.17).abs() < 0.01);
    assert_eq!(t["significant"], false);
    assert_eq!(v["fs_plus"]["outliers"], serde_json::json!([]));
    assert_eq!(
        v["fs_plus"]["bound_method"],
        "one-sided normal tolerance bound, 99% content, 95% confidence"
    );
}

#[test]
fn summary_on_table_3_1() {
    let o = stickslip(&["static-friction", "examples/table-3-1.csv"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let s = stdout(&o);
    assert!(
        s.contains("1.7444 ± 0.0329") && s.contains("-1.4395 ± 0.0332"),
        "{s}"
    );
    assert!(
        s.contains("bound") && s.contains("outliers") && s.contains("trend"),
        "{s}"
    );
    assert!(
        serde_json::from_str::<serde_json::Value>(&s).is_err(),
        "the default output is a table"
    );
}

#[test]
fn a_bad_row_fails_naming_file_line_and_column() {
    let f = TempFile::new("bad-row.csv", "kp,x_low,x_high\n10,-0.1,0.1\n12,abc,0.1\n");
    let o = stickslip(&["static-friction", f.path(), "--json"]);
    assert!(!o.status.success());
    assert!(o.stdout.is_empty(), "nothing on stdout on error");
    let e = stderr(&o);
    assert!(e.contains(f.path()), "{e}");
    assert!(
        e.contains("line 3 (data row 2), column x_low: expected a number, got \"abc\""),
        "{e}"
    );
}

#[test]
fn a_missing_file_fails_naming_it() {
    let o = stickslip(&["static-friction", "no/such/limits.csv"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("no/such/limits.csv") && e.contains("no such file"),
        "{e}"
    );
}

#[test]
fn a_positive_x_low_fails_naming_the_column() {
    let f = TempFile::new(
        "pos.csv",
        "kp,x_low,x_high\n8,-0.221,0.185\n10,0.179,0.148\n12,-0.142,0.119\n",
    );
    let o = stickslip(&["static-friction", f.path()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("line 3 (data row 2), column x_low"), "{e}");
}
