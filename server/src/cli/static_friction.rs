//! `stickslip static-friction FILE.csv [--json]`: static friction on a local
//! sticking-limits table.

use std::io::Write;
use std::path::PathBuf;

use anyhow::anyhow;
use identify::static_friction::{
    estimate, EstimateOptions, LevelEstimate, StaticFrictionEstimate, Trend,
};

use crate::wire::static_friction::StaticFrictionDto;
use crate::wire::{parse_sticking_limits_csv, WireError};

/// Arguments of `static-friction`.
#[derive(Debug, Clone, clap::Args)]
pub struct StaticFrictionArgs {
    /// Sticking-limits CSV: header kp,x_low,x_high (N/m, m, m), one row per gain.
    pub file: PathBuf,
    /// Print exactly one JSON document (the API's static-friction estimate)
    /// instead of the summary table.
    #[arg(long)]
    pub json: bool,
    /// Write the figure of the levels per gain into DIR (static-levels.svg).
    #[arg(long, value_name = "DIR")]
    pub plot: Option<std::path::PathBuf>,
}

/// Reads `args.file`, estimates `Fs+`/`Fs-` with the default settings and
/// writes the summary (or the JSON) to `out`. Errors name the file, the
/// line and the column.
pub fn run(args: &StaticFrictionArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let path = args.file.display().to_string();
    let text = super::read_file(&args.file)?;
    let rows = parse_sticking_limits_csv(&text).map_err(|e| anyhow!("{path}: {e}"))?;
    let est = estimate(&rows, &EstimateOptions::default())
        .map_err(|e| anyhow!("{path}: {}", WireError::from(e)))?;
    if let Some(dir) = &args.plot {
        super::write_plots(
            dir,
            [(
                crate::plot::STATIC_LEVELS.name,
                crate::plot::static_levels::figure(&rows, &est),
            )],
        )?;
    }
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &StaticFrictionDto::from(&est))?;
        writeln!(out)?;
    } else {
        write_summary(&path, &est, out)?;
    }
    Ok(())
}

fn p_text(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// Three decimals, or three significant digits for small magnitudes.
fn num3(x: f64) -> String {
    if x != 0.0 && x.abs() < 0.01 {
        format!("{x:.2e}")
    } else {
        format!("{x:.3}")
    }
}

fn trend_text(t: &Option<Trend>, unit: &str) -> String {
    match t {
        None => "n/a (fewer than 4 rows)".to_owned(),
        Some(t) => format!(
            "{} {unit}, p = {}{}",
            num3(t.slope_n_per_m),
            p_text(t.p_value),
            if t.significant { " *" } else { "" }
        ),
    }
}

fn outlier_text(l: &LevelEstimate) -> String {
    if l.outliers.is_empty() {
        "none".to_owned()
    } else {
        l.outliers
            .iter()
            .map(|i| format!("row {} (line {})", i + 1, i + 2))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn level_source(l: &LevelEstimate) -> &'static str {
    match &l.trend {
        Some(t) if t.significant => "intercept",
        _ => "mean",
    }
}

/// The human-readable report: an aligned table, then the methods in words.
fn write_summary(
    path: &str,
    e: &StaticFrictionEstimate,
    out: &mut dyn Write,
) -> std::io::Result<()> {
    let (p, m) = (&e.fs_plus, &e.fs_minus);
    let table: [(&str, String, String); 9] = [
        ("", "Fs+ (N)".into(), "Fs- (N)".into()),
        (
            "mean ± std",
            format!("{:.4} ± {:.4}", p.mean_n, p.std_n),
            format!("{:.4} ± {:.4}", m.mean_n, m.std_n),
        ),
        (
            "stderr",
            format!("{:.4}", p.stderr_n),
            format!("{:.4}", m.stderr_n),
        ),
        (
            "min .. max",
            format!("{:.4} .. {:.4}", p.min_n, p.max_n),
            format!("{:.4} .. {:.4}", m.min_n, m.max_n),
        ),
        (
            "level at x = 0",
            format!("{:.4} ({})", p.level_n, level_source(p)),
            format!("{:.4} ({})", m.level_n, level_source(m)),
        ),
        (
            "bound",
            format!("{:.4} (k = {:.3})", p.bound_n, p.bound_factor_k),
            format!("{:.4} (k = {:.3})", m.bound_n, m.bound_factor_k),
        ),
        ("outliers", outlier_text(p), outlier_text(m)),
        (
            "trend vs position",
            trend_text(&p.trend, "N/m"),
            trend_text(&m.trend, "N/m"),
        ),
        (
            "trend vs kp",
            trend_text(&p.gain_trend, "m"),
            trend_text(&m.gain_trend, "m"),
        ),
    ];
    writeln!(
        out,
        "static friction from {} sticking-limit rows in {path}",
        e.rows
    )?;
    writeln!(out)?;
    let w0 = table.iter().map(|r| r.0.chars().count()).max().unwrap_or(0);
    let w1 = table.iter().map(|r| r.1.chars().count()).max().unwrap_or(0);
    for (label, a, b) in &table {
        // `{:<w$}` pads by chars, so "±" aligns.
        writeln!(out, "  {label:<w0$}   {a:<w1$}   {b}")?;
    }
    writeln!(out)?;
    let alpha = p
        .trend
        .as_ref()
        .or(m.trend.as_ref())
        .map(|t| t.alpha)
        .unwrap_or(0.01);
    writeln!(out, "bound (Fs+): {}", p.bound_method)?;
    writeln!(out, "bound (Fs-): {}", m.bound_method)?;
    writeln!(
        out,
        "level at x = 0: the position trend's intercept where it is significant (*, p < {alpha}), \
         else the mean of the rows that are not outliers"
    )?;
    writeln!(out, "outliers (Fs+): {}", p.outlier_method)?;
    writeln!(out, "outliers (Fs-): {}", m.outlier_method)?;
    writeln!(
        out,
        "trend: least-squares line of the level against the sticking position (x_low for Fs+, \
         x_high for Fs-) and against kp, over the rows that are not outliers; two-sided t-test on the slope"
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::tests::TempFile;

    const TABLE: &str = include_str!("../../../examples/table-3-1.csv");

    fn run_on(tag: &str, contents: &str, json: bool) -> anyhow::Result<String> {
        let f = TempFile::new(tag, contents.as_bytes());
        let mut out = Vec::new();
        run(
            &StaticFrictionArgs {
                file: f.0.clone(),
                json,
                plot: None,
            },
            &mut out,
        )?;
        Ok(String::from_utf8(out).unwrap())
    }

    #[test]
    fn json_on_table_3_1() {
        let text = run_on("t31.json.csv", TABLE, true).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["rows"], 10);
        let p = &v["fs_plus"];
        let num = |s: &serde_json::Value, f: &str| s[f].as_f64().unwrap();
        assert!((num(p, "mean_n") - 1.744).abs() < 5e-4);
        assert!((num(p, "std_n") - 0.033).abs() < 5e-4);
        assert!((num(p, "stderr_n") - 0.0104).abs() < 1e-4);
        assert!((num(p, "bound_n") - 1.875).abs() < 1e-3);
        assert!((num(&p["trend"], "slope_n_per_m") + 0.26).abs() < 0.01);
        assert!((num(&p["trend"], "p_value") - 0.17).abs() < 0.01);
        assert_eq!(p["outliers"], serde_json::json!([]));
        let m = &v["fs_minus"];
        assert!((num(m, "mean_n") + 1.439).abs() < 5e-4);
        assert!((num(m, "std_n") - 0.033).abs() < 5e-4);
        assert!(num(m, "bound_n") < num(m, "min_n"));
    }

    #[test]
    fn summary_on_table_3_1() {
        let text = run_on("t31.txt.csv", TABLE, false).unwrap();
        assert!(text.contains("10 sticking-limit rows"), "{text}");
        assert!(text.contains("1.7444 ± 0.0329"), "{text}");
        assert!(text.contains("-1.4395 ± 0.0332"), "{text}");
        assert!(text.contains("1.875"), "{text}");
        assert!(text.contains("(k = 3.981)"), "{text}");
        assert!(text.contains("-0.263 N/m, p = 0.168"), "{text}");
        assert!(
            text.contains("one-sided normal tolerance bound, 99% content, 95% confidence"),
            "{text}"
        );
        // Columns line up: every table row starts its Fs- column at the same place.
        let rows: Vec<&str> = text.lines().skip(2).take(9).collect();
        let pos = |l: &str, needle: &str| {
            l.chars().count() - l[l.find(needle).unwrap()..].chars().count()
        };
        assert_eq!(pos(rows[0], "Fs- (N)"), pos(rows[1], "-1.4395"), "{text}");
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let e = run_on(
            "bad.csv",
            "kp,x_low,x_high\n10,-0.1,0.1\n12,abc,0.1\n",
            false,
        )
        .unwrap_err();
        let s = format!("{e:#}");
        assert!(
            s.contains("bad.csv: line 3 (data row 2), column x_low: expected a number"),
            "{s}"
        );
        let e = run_on("pos.csv", "kp,x_low,x_high\n10,0.1,0.1\n", true).unwrap_err();
        assert!(
            format!("{e:#}").contains("line 2 (data row 1), column x_low"),
            "{e:#}"
        );
        let e = run_on(
            "few.csv",
            "kp,x_low,x_high\n10,-0.1,0.1\n12,-0.1,0.1\n",
            true,
        )
        .unwrap_err();
        let s = format!("{e:#}");
        assert!(s.contains("few.csv") && s.contains("at least 3"), "{s}");
        let e = run(
            &StaticFrictionArgs {
                file: "/nonexistent/x.csv".into(),
                json: false,
                plot: None,
            },
            &mut Vec::new(),
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("/nonexistent/x.csv"), "{e:#}");
    }
}
