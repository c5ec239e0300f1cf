//! `stickslip fit`: the fit of a trace on local files, with its figures
//! (`--plot DIR`), its report (`--report FILE`) and a progress bar on stderr
//! when stderr is a terminal (`--quiet` silences it; a pipe or a log file
//! gets nothing extra, so scripts see the same output as before).

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::anyhow;
use identify::fit::{FamilyChoice, FitControl, FitProgress};
use identify::static_friction::{estimate, EstimateOptions};
use indicatif::{ProgressBar, ProgressStyle};

use super::offline::{load_experiment, load_trace};
use crate::pipeline::{identify_rig, Identification, Search};
use crate::plot::FitFigures;
use crate::report::{self, InputFile, ReportInput};
use crate::wire::{self, WireError};

/// Arguments of `fit`.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    /// Trace CSV to fit: header t,x,u (s, m, N), any column order (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub trace: PathBuf,
    /// Experiment metadata JSON the trace was taken with: mass, controller,
    /// quantization, optional initial state (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub meta: PathBuf,
    /// PD sticking-limits CSV (header kp,x_low,x_high; N/m, m, m): fixes the
    /// static levels and gives the bounds the compensator must exceed.
    /// Default: none, the static levels are fitted from the trace.
    #[arg(long, value_name = "FILE")]
    pub sticking_limits: Option<PathBuf>,
    /// Slipping-force family: auto (fit every family, pick by quasi-AIC),
    /// coulomb, stiction, exponential or general.
    #[arg(long, default_value = "auto")]
    pub family: String,
    /// Seed of the multi-start search: the same inputs and seed give the same fit.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Budget of simulator runs (cost evaluations) over every family: a
    /// hard cap, split among an auto fit's families in proportion to their
    /// parameters; a family whose share is spent ends with its best model so
    /// far, and the fit says so (stop reason max_evaluations).
    #[arg(long, default_value_t = identify::fit::FitOptions::default().max_evaluations)]
    pub max_evaluations: u64,
    /// Wall-clock budget of the fit (s): the search ends early enough for
    /// the best model so far to be reported within it (stop reason
    /// time_budget; intervals from the Jacobian alone). Default: none.
    #[arg(long, value_name = "SECONDS")]
    pub time_budget: Option<f64>,
    /// Print exactly one JSON document (the fit result of docs/formats.md)
    /// instead of the summary. Warnings go to stderr either way.
    #[arg(long)]
    pub json: bool,
    /// Exit with status 1 when the fit has any warning (the result is still
    /// printed). Default: warnings are printed and the exit status is 0.
    #[arg(long)]
    pub strict: bool,
    /// Write the fit's figures into DIR as SVG (trace, friction,
    /// static-levels with --sticking-limits, iteration-map, verification).
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Write the fit report (one self-contained HTML file) to FILE.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// No progress bar, even on a terminal.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The progress bar: on a terminal only, and not with `--quiet`.
fn progress_bar(args: &FitArgs) -> Option<ProgressBar> {
    if args.quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = ProgressBar::new(args.max_evaluations);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} fitting {msg:32} [{bar:30}] {pos}/{len} evaluations, {elapsed}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    Some(bar)
}

pub fn run_fit(args: &FitArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let exp = load_experiment(&args.meta)?;
    let trace = load_trace(&args.trace, &exp)?;
    let family = FamilyChoice::parse(&args.family).map_err(|e| anyhow!("--family: {e}"))?;
    let mut sticking_text = None;
    let sticking = match &args.sticking_limits {
        Some(p) => {
            let text = super::read_file(p)?;
            let rows = wire::parse_sticking_limits_csv(&text)
                .map_err(|e| anyhow!("{}: {e}", p.display()))?;
            let est = estimate(&rows, &EstimateOptions::default())
                .map_err(|e| anyhow!("{}: {}", p.display(), WireError::from(e)))?;
            sticking_text = Some((text, rows, est.clone()));
            Some(est)
        }
        None => None,
    };
    let bar = progress_bar(args);
    let cancel = AtomicBool::new(false);
    let on_progress = |p: &FitProgress| {
        if let Some(b) = &bar {
            b.set_position(p.evaluations.min(args.max_evaluations));
            b.set_message(format!(
                "{} (best cost {:.4})",
                p.family.name(),
                p.best_cost
            ));
        }
    };
    let control = FitControl {
        cancel: &cancel,
        progress: &on_progress,
    };
    let fitted = identify_rig(
        &trace,
        &exp,
        sticking,
        &Search {
            family,
            seed: args.seed,
            max_evaluations: args.max_evaluations,
            time_budget_s: args.time_budget,
        },
        &control,
    );
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let id = fitted.map_err(|e| anyhow!("{}: {}", args.trace.display(), e))?;
    if args.plot.is_some() || args.report.is_some() {
        let mut figures = FitFigures::from_identification(&id, trace, exp);
        figures.sticking = sticking_text
            .as_ref()
            .map(|(_, rows, est)| (rows.clone(), est.clone()));
        if let Some(dir) = &args.plot {
            let plots: Vec<_> = figures
                .available()
                .into_iter()
                .map(|p| (p.name, figures.render(p.name)))
                .collect();
            super::write_plots(dir, plots.into_iter().filter_map(|(n, r)| Some((n, r?))))?;
        }
        if let Some(file) = &args.report {
            write_report(
                args,
                &id,
                &figures,
                sticking_text.as_ref().map(|s| &s.0),
                file,
            )?;
        }
    }
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &id.document(args.seed))?;
        writeln!(out)?;
    } else {
        write_summary(&id, out)?;
    }
    // On stderr, after the result: a script reading stdout still gets one
    // document, and a person sees them last.
    for w in &id.warnings {
        eprintln!("warning: {w}");
    }
    if args.strict && !id.warnings.is_empty() {
        return Err(anyhow!(
            "{} warning(s) and --strict: the fit is not to be trusted as it is",
            id.warnings.len()
        ));
    }
    Ok(())
}

fn write_report(
    args: &FitArgs,
    id: &Identification,
    figures: &FitFigures,
    sticking_text: Option<&String>,
    file: &Path,
) -> anyhow::Result<()> {
    let name = |p: &Path| p.display().to_string();
    let mut inputs = vec![
        InputFile::new(
            "trace",
            &name(&args.trace),
            super::read_file(&args.trace)?.as_bytes(),
        ),
        InputFile::new(
            "experiment metadata",
            &name(&args.meta),
            super::read_file(&args.meta)?.as_bytes(),
        ),
    ];
    if let (Some(p), Some(t)) = (&args.sticking_limits, sticking_text) {
        inputs.push(InputFile::new("sticking limits", &name(p), t.as_bytes()));
    }
    let doc = id.document(args.seed);
    let html = report::render(&ReportInput {
        title: format!("Fit report: {}", name(&args.trace)),
        result: &doc,
        figures,
        inputs,
        fitted_at: Some(chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)),
    });
    std::fs::write(file, html).map_err(|e| anyhow!("cannot write {}: {e}", file.display()))
}

fn write_summary(id: &Identification, out: &mut dyn Write) -> anyhow::Result<()> {
    let r = &id.report;
    let m = &r.model;
    writeln!(
        out,
        "family: {} (cost {:.2}, reduced chi2 {:.2}, {} evaluations, {})",
        r.family.name(),
        r.cost,
        r.goodness.reduced_chi2,
        r.evaluations,
        r.stop_reason.name()
    )?;
    writeln!(
        out,
        "static levels: Fs+ {:+.4} N, Fs- {:+.4} N, alpha {} m/s",
        m.fs_plus_n(),
        m.fs_minus_n(),
        m.alpha_mps()
    )?;
    for p in &r.parameters {
        writeln!(
            out,
            "  {:20} {:+.5}  95% [{:+.5}, {:+.5}]{}",
            p.name,
            p.value,
            p.lower,
            p.upper,
            if p.identifiable {
                String::new()
            } else {
                format!("  NOT IDENTIFIABLE: {}", p.note.clone().unwrap_or_default())
            }
        )?;
    }
    let c = &id.compensation;
    writeln!(
        out,
        "compensation: F~s+ {:+.4} N, F~s- {:+.4} N, eps {:.5} m, x~L {:+.5} m, x~H {:+.5} m",
        c.fs_plus_n, c.fs_minus_n, c.eps_m, c.x_low_m, c.x_high_m
    )?;
    let v = &id.verification;
    writeln!(
        out,
        "verification: {} over {} runs (worst final error {:.5} m, worst settling {})",
        if v.all_converged {
            "converged"
        } else {
            "NOT converged"
        },
        v.compensated.len(),
        v.worst_final_error_m,
        v.worst_settling_time_s
            .map_or("-".to_string(), |t| format!("{t:.2} s"))
    )?;
    writeln!(
        out,
        "PD alone rests in [{:+.5}, {:+.5}] m",
        v.pd_alone.x_low_m, v.pd_alone.x_high_m
    )?;
    if let Some(p) = &v.pid {
        writeln!(
            out,
            "PID: worst limit cycle {}",
            p.worst_peak_to_peak_m
                .map_or("none".into(), |a| format!("{a:.5} m peak to peak"))
        )?;
    }
    for c in &r.candidates {
        writeln!(
            out,
            "candidate {:12} aic {:10.2} cost {:10.2}",
            c.family.name(),
            c.aic,
            c.cost
        )?;
    }
    for n in &r.notes {
        writeln!(out, "note: {n}")?;
    }
    Ok(())
}
