//! `analyze`, `simulate`, `limit-cycle` and `evaluate`: the trace-side
//! offline subcommands (`fit` has its own module), on local files, through
//! the same pipeline as the service.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{anyhow, Context};
use identify::controller::{Experiment, Implementation};
use identify::limit_cycle::{predict, MapOptions};
use identify::simulate::{simulate, Record, SimOptions};
use identify::trace::{analyze, AnalysisOptions};
use serde_json::json;

use super::decimal::{clean, on_grid};
use crate::pipeline::parse_trace_for;
use crate::wire::analysis::TraceAnalysisDto;
use crate::wire::{self, WireError};

pub(super) fn load_experiment(path: &PathBuf) -> anyhow::Result<Experiment> {
    let text = super::read_file(path)?;
    wire::parse_experiment_json(&text).map_err(|e| anyhow!("{}: {e}", path.display()))
}

/// A trace file, refused (naming the file and column) if its simulation under
/// `exp` would be absurd, as the service refuses it at upload.
pub(super) fn load_trace(
    path: &PathBuf,
    exp: &Experiment,
) -> anyhow::Result<identify::trace::Trace> {
    let text = super::read_file(path)?;
    parse_trace_for(&text, exp, usize::MAX)
        .map_err(|e: WireError| anyhow!("{}: {e}", path.display()))
}

/// Arguments of `analyze`.
#[derive(Debug, Clone, clap::Args)]
pub struct AnalyzeArgs {
    /// Trace CSV: header t,x,u (s, m, N), any column order (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub trace: PathBuf,
    /// Experiment metadata JSON the trace was taken with (docs/formats.md): the
    /// position quantum sets the rest tolerance.
    #[arg(long, value_name = "FILE")]
    pub meta: PathBuf,
    /// Print exactly one JSON document (the trace analysis of docs/formats.md)
    /// instead of the summary. Default: the summary.
    #[arg(long)]
    pub json: bool,
}

pub fn run_analyze(args: &AnalyzeArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let exp = load_experiment(&args.meta)?;
    let trace = load_trace(&args.trace, &exp)?;
    let a = analyze(
        &trace,
        &AnalysisOptions::for_quantum(exp.quantization.position_m),
    );
    for w in crate::warnings::input_warnings(&trace, &exp, a.period_s) {
        eprintln!("warning: {w}");
    }
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &TraceAnalysisDto::from(&a))?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "trace {}: {} rows over {:.2} s, logged every {:.4} s",
        args.trace.display(),
        a.rows,
        a.duration_s,
        a.log_interval_s
    )?;
    writeln!(
        out,
        "motion: {} (possible families: {})",
        a.motion.name(),
        a.possible_families
            .iter()
            .map(|f| f.name())
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    for (name, s) in [("x > 0", &a.plus), ("x < 0", &a.minus)] {
        writeln!(
            out,
            "sticks at {name}: {:3}  position {:+.5} ± {:.5} m  dwell {:.3} ± {:.3} s  breakaway {:+.4} ± {:.4} N",
            s.count, s.mean_x_m, s.std_x_m, s.mean_dwell_s, s.std_dwell_s, s.mean_breakaway_n, s.std_breakaway_n
        )?;
    }
    if let Some(p) = a.period_s {
        writeln!(out, "period: {p:.3} s")?;
    }
    if let Some(pp) = a.amplitude_pp_m {
        writeln!(out, "peak to peak of the last sticks: {pp:.5} m")?;
    }
    for n in &a.notes {
        writeln!(out, "note: {n}")?;
    }
    Ok(())
}

/// Arguments of `simulate`.
#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    /// Friction model JSON (docs/formats.md), e.g. the `model` of a fit result.
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Experiment metadata JSON: the controller and the initial state, which
    /// is required here (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub meta: PathBuf,
    /// Simulated time, in seconds.
    #[arg(long, value_name = "SECONDS")]
    pub duration: f64,
    /// Interval between printed rows, in seconds. Default: every controller
    /// sample (sampled) or every millisecond (continuous).
    #[arg(long, value_name = "SECONDS")]
    pub every: Option<f64>,
}

pub fn run_simulate(args: &SimulateArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let model_text = super::read_file(&args.model)?;
    let model = wire::parse_model_json(&model_text)
        .map_err(|e| anyhow!("{}: {e}", args.model.display()))?;
    let exp = load_experiment(&args.meta)?;
    // Without a start the simulator would begin at rest at x = 0, a state
    // no PID trace is in: a CSV of zeros that looks like an answer.
    if exp.initial_state.is_none() {
        return Err(anyhow!(
            "{}: no `initial_state`: a simulation starts from a known state; add \
             `\"initial_state\": {{\"x_m\": 0.3, \"v_mps\": 0.0}}` (m, m/s; docs/formats.md). \
             To lay a fitted model over its trace, use `stickslip evaluate --overlay FILE`",
            args.meta.display()
        ));
    }
    let (record, t_quantum) = match (args.every, exp.controller.implementation) {
        (every, Implementation::Continuous { step_s }) => {
            (Record::Every(every.unwrap_or(1e-3)), step_s)
        }
        (Some(dt), _) => (Record::Every(dt), exp.controller.implementation.period_s()),
        (None, _) => (
            Record::EveryPeriod,
            exp.controller.implementation.period_s(),
        ),
    };
    let opts =
        SimOptions::new(args.duration, record).map_err(|e| anyhow!("--duration/--every: {e}"))?;
    let tr = simulate(&model, &exp, &opts);
    let f_quantum = exp.quantization.force_n;
    let mut w = csv::Writer::from_writer(out);
    w.write_record(["t", "x", "v", "u", "friction"])?;
    for i in 0..tr.len() {
        w.write_record([
            on_grid(tr.t_s[i], t_quantum),
            clean(tr.x_m[i]),
            clean(tr.v_mps[i]),
            on_grid(tr.u_n[i], f_quantum),
            on_grid(tr.friction_n[i], f_quantum),
        ])?;
    }
    w.flush().context("writing the CSV")?;
    Ok(())
}

/// Arguments of `limit-cycle`.
#[derive(Debug, Clone, clap::Args)]
pub struct LimitCycleArgs {
    /// Friction model JSON (docs/formats.md), e.g. the `model` of a fit result.
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Experiment metadata JSON with a pid law: mass, gains, quantization
    /// (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub meta: PathBuf,
    /// Number of map points (starting positions x_i) over [0.25, 1.1] x_H.
    #[arg(long, default_value_t = MapOptions::default().points)]
    pub points: usize,
    /// Print exactly one JSON document (map, quadratic fit, fixed point, slope)
    /// instead of the summary. Default: the summary.
    #[arg(long)]
    pub json: bool,
    /// Write the iteration map's figure into DIR (iteration-map.svg).
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
}

pub fn run_limit_cycle(args: &LimitCycleArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let model_text = super::read_file(&args.model)?;
    let model = wire::parse_model_json(&model_text)
        .map_err(|e| anyhow!("{}: {e}", args.model.display()))?;
    let exp = load_experiment(&args.meta)?;
    let opts = MapOptions {
        points: args.points,
        ..MapOptions::default()
    };
    let p = predict(&model, &exp, &opts).map_err(|e| anyhow!("{}: {e}", args.meta.display()))?;
    if let Some(dir) = &args.plot {
        super::write_plots(
            dir,
            [(
                crate::plot::ITERATION_MAP.name,
                crate::plot::iteration_map::figure(&p),
            )],
        )?;
    }
    if args.json {
        let doc = json!({
            "map": p.map.iter().map(|(a, b)| [a, b]).collect::<Vec<_>>(),
            "fit": {"a0": p.fit.a0, "a1": p.fit.a1, "a2": p.fit.a2, "max_residual_m": p.fit.max_residual_m},
            "fixed_point_m": p.fixed_point_m,
            "delta_m": p.delta_m,
            "slope": p.slope,
            "stable": p.stable,
            "simulated_fixed_point_m": p.simulated_fixed_point_m,
            "x_high_m": p.x_high_m,
            "notes": p.notes,
        });
        serde_json::to_writer_pretty(&mut *out, &doc)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "iteration map over [{:.4}, {:.4}] m ({} points)",
        p.map.first().map_or(0.0, |m| m.0),
        p.map.last().map_or(0.0, |m| m.0),
        p.map.len()
    )?;
    for (a, b) in &p.map {
        writeln!(out, "  x_i {a:.5}  ->  x_i+1 {b:.5}")?;
    }
    writeln!(
        out,
        "fit: x_i+1 = {:.6} + {:.6} x + {:.6} x^2 (max residual {:.2e} m)",
        p.fit.a0, p.fit.a1, p.fit.a2, p.fit.max_residual_m
    )?;
    writeln!(
        out,
        "fixed point {:.5} ± {:.5} m, slope {:.4} ({})",
        p.fixed_point_m,
        p.delta_m,
        p.slope,
        if p.stable { "stable" } else { "unstable" }
    )?;
    if let Some(s) = p.simulated_fixed_point_m {
        writeln!(out, "fixed point of the simulated map: {s:.5} m")?;
    }
    for n in &p.notes {
        writeln!(out, "note: {n}")?;
    }
    Ok(())
}

/// Arguments of `evaluate`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvaluateArgs {
    /// Trace CSV: header t,x,u (s, m, N), any column order (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub trace: PathBuf,
    /// Experiment metadata JSON the trace was taken with (docs/formats.md).
    #[arg(long, value_name = "FILE")]
    pub meta: PathBuf,
    /// Friction model JSON to evaluate (the `model` document of a fit).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Print exactly one JSON document (the evaluation of docs/formats.md)
    /// instead of the summary. Default: the summary.
    #[arg(long)]
    pub json: bool,
    /// Also write the simulated slips laid over the log to this CSV
    /// (shot, t, x_measured, x_simulated; -, s, m, m). Default: none.
    #[arg(long, value_name = "FILE")]
    pub overlay: Option<PathBuf>,
}

pub fn run_evaluate(args: &EvaluateArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let exp = load_experiment(&args.meta)?;
    let trace = load_trace(&args.trace, &exp)?;
    let text = super::read_file(&args.model)?;
    let model =
        wire::parse_model_json(&text).map_err(|e| anyhow!("{}: {e}", args.model.display()))?;
    let e = identify::fit::evaluate(&trace, &exp, &model)
        .map_err(|e| anyhow!("{}: {e}", args.trace.display()))?;
    if let Some(path) = &args.overlay {
        let obj = identify::fit::Objective::new(&trace, &exp)
            .map_err(|e| anyhow!("{}: {e}", args.trace.display()))?;
        let mut w = csv::Writer::from_path(path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        w.write_record(["shot", "t", "x_measured", "x_simulated"])?;
        for (k, shot) in obj.overlay(&model).iter().enumerate() {
            for &(t, xm, xs) in shot {
                w.serialize((k, t, xm, xs))?;
            }
        }
        w.flush()?;
    }
    let doc = wire::evaluation::EvaluationDto::from(&e);
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &doc)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "chi2 {:.2} over {} residuals (reduced {:.3}); position error {:.2e} m per sample",
        doc.chi2, doc.dof, doc.reduced_chi2, doc.sigma_x_m
    )?;
    let mut worst: Vec<&wire::evaluation::ResidualGroupDto> = doc.groups.iter().collect();
    worst.sort_by(|a, b| b.chi2.total_cmp(&a.chi2));
    writeln!(out, "largest parts of the misfit:")?;
    for g in worst.iter().take(12) {
        write!(
            out,
            "  {:<48} chi2 {:9.2} over {:4}, rms {:.3e}",
            g.label, g.chi2, g.count, g.rms
        )?;
        if let Some(r) = g.rest_error_m {
            write!(out, ", rest {r:+.2e} m")?;
        }
        if let Some(s) = g.breakaway_shift_s {
            write!(out, ", breakaway {s:+.3} s")?;
        }
        writeln!(out)?;
    }
    Ok(())
}
