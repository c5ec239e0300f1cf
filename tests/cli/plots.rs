//! `--plot DIR`, `--report FILE` and the progress bar (only on a terminal).

use crate::stickslip;

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("stickslip-cli-plots-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn svg(dir: &std::path::Path, name: &str) -> String {
    let s = std::fs::read_to_string(dir.join(format!("{name}.svg")))
        .unwrap_or_else(|e| panic!("{name}.svg: {e}"));
    assert!(s.starts_with("<svg") && s.contains("<title>"), "{name}");
    s
}

#[test]
fn fit_writes_its_figures_and_report() {
    let dir = temp_dir("fit");
    let report = dir.join("report.html");
    let out = stickslip(&[
        "fit",
        "--trace",
        "examples/trace-rig-8hz.csv",
        "--meta",
        "examples/meta-rig.json",
        "--sticking-limits",
        "examples/table-3-1.csv",
        "--family",
        "stiction",
        "--max-evaluations",
        "400",
        "--plot",
        dir.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Not a terminal: no progress bar, only what was written (and the
    // warning that 400 evaluations stopped the search).
    assert!(
        stderr
            .lines()
            .all(|l| l.starts_with("wrote ") || l.starts_with("warning: ")),
        "{stderr}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("family: stiction"));
    assert!(svg(&dir, "trace").contains("model, simulated per slip"));
    assert!(svg(&dir, "friction").contains("sticking limit Fs+"));
    assert!(svg(&dir, "static-levels").contains("Fs+ per row"));
    assert!(svg(&dir, "iteration-map").contains("identity"));
    assert!(svg(&dir, "verification").contains("PD + compensation"));
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert_eq!(html.matches("<svg").count(), 5);
    assert!(html.contains("examples/table-3-1.csv"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn static_friction_and_limit_cycle_write_their_figures() {
    let dir = temp_dir("sf");
    let out = stickslip(&[
        "static-friction",
        "examples/table-3-1.csv",
        "--plot",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(svg(&dir, "static-levels").contains("Fs- mean -1.439 N"));
    let out = stickslip(&[
        "limit-cycle",
        "--model",
        "examples/model-table-4-11.json",
        "--meta",
        "examples/meta-table-4-10.json",
        "--plot",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(svg(&dir, "iteration-map").contains("fixed point"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// On a terminal (a pty from `script`) the fit draws its bar on stderr;
/// `--quiet` silences it.
#[test]
fn the_progress_bar_shows_on_a_terminal_only() {
    if std::process::Command::new("script")
        .arg("--version")
        .output()
        .is_err()
    {
        panic!("`script` (util-linux) is needed to give the fit a terminal");
    }
    let bin = env!("CARGO_BIN_EXE_stickslip");
    let run = |extra: &str| {
        let cmd = format!(
            "{bin} fit --trace examples/trace-rig-8hz.csv --meta examples/meta-rig.json --family stiction --max-evaluations 400 {extra} >/dev/null"
        );
        let out = std::process::Command::new("script")
            .args(["-qec", &cmd, "/dev/null"])
            .current_dir(crate::workspace_root())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    // The bar's own text (the budget warning also says "evaluations").
    let shown = run("");
    assert!(shown.contains("/400 evaluations"), "{shown:?}");
    let quiet = run("--quiet");
    assert!(!quiet.contains("/400 evaluations"), "{quiet:?}");
}
