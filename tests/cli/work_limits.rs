//! Issue 9, defect 1 on the CLI: `fit`, `analyze` and `evaluate` refuse a
//! trace whose simulation would be absurd, with a plain message naming the
//! file and the column, and exit non-zero.

use super::{stickslip, TempFile};

#[test]
fn fit_analyze_and_evaluate_refuse_an_absurd_trace() {
    let trace = TempFile::new(
        "absurd-trace.csv",
        "t,x,u\n0,0.3,-6\n1,0.3,-6\n1e308,0.3,-6\n",
    );
    let long = TempFile::new("long-trace.csv", "t,x,u\n0,0.3,-6\n1,0.3,-6\n1e6,0.3,-6\n");
    let meta = "examples/meta-table-4-10.json";
    let model = "examples/model-table-4-11.json";
    for (file, expected) in [
        (&trace, "expected times within"),
        (&long, "at most 2e7 controller periods"),
    ] {
        for args in [
            vec!["fit", "--trace", file.path(), "--meta", meta],
            vec!["analyze", "--trace", file.path(), "--meta", meta],
            vec![
                "evaluate",
                "--trace",
                file.path(),
                "--meta",
                meta,
                "--model",
                model,
            ],
        ] {
            let out = stickslip(&args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{args:?} succeeded");
            assert!(
                err.contains(file.path())
                    && err.contains("column t")
                    && err.contains(expected)
                    && err.contains("controller.rate_hz"),
                "{args:?}: {err}"
            );
            assert!(!err.contains("panicked"), "{err}");
        }
    }
}
