//! Fit of the slipping force by simulator-in-the-loop Nelder-Mead (SPEC
//! §5.3), the search §4.4 did by hand (Table 4.11).
//!
//! The cost is a multiple-shooting misfit: the trace is cut into its slips
//! ([`shots`]); each slip is simulated alone from its measured start (at
//! rest on the plateau, the controller applying the static level it is
//! about to exceed), slid in time to its best alignment, and compared with
//! the log sample by sample ([`objective`]). A limit cycle's phase drift
//! never accumulates, a slip's shape separates the slipping level from the
//! viscous slope, and dwell times, which the noise in the controller's own
//! reading decides, are left out. The breakaway readings pin the static
//! levels.
//!
//! Stages, in the order [`fit`] runs them:
//! 1. [`shots::measure`]: the measured side, once;
//! 2. [`params::Spec`]: each family's parameters and their transforms;
//! 3. [`start::starts`]: a grid over each family's curve, per direction;
//! 4. [`search::nelder_mead`]: argmin's Nelder-Mead from the best starts;
//! 5. [`uncertainty`]: a Levenberg-Marquardt polish, then intervals and
//!    identifiability from the Jacobian;
//! 6. the family by the information criterion (AIC).

mod objective;
mod params;
mod search;
mod shots;
mod start;
mod uncertainty;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::controller::{Experiment, Law};
use crate::error::{Error, Result};
use crate::friction::{Direction, Family, FrictionModel};
use crate::trace::{analyze, AnalysisOptions, Trace, TraceAnalysis};

use objective::{
    clusters, fit_shot, overdispersion, pass, residuals, shot_residuals, sum_sq, Shots,
    MAX_RESIDUAL,
};
use params::Spec;
use search::{nelder_mead, Budget};
use shots::{ix, Measured, ShotStart};

/// Which families to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FamilyChoice {
    /// Fit all four and pick by the information criterion.
    Auto,
    One(Family),
}

impl FamilyChoice {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(FamilyChoice::Auto),
            other => Family::parse(other).map(FamilyChoice::One).map_err(|_| {
                Error::param(
                    "family",
                    "one of auto, coulomb, stiction, exponential, general",
                    other,
                )
            }),
        }
    }

    fn families(self) -> Vec<Family> {
        match self {
            FamilyChoice::Auto => Family::ALL.to_vec(),
            FamilyChoice::One(f) => vec![f],
        }
    }
}

/// Where the static levels come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StaticLevels {
    /// Fixed, typically from the PD sticking-limit experiment (`level_n`).
    Fixed { fs_plus_n: f64, fs_minus_n: f64 },
    /// Fitted with the slipping force, from the breakaway readings.
    Fitted,
}

/// Options of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    pub family: FamilyChoice,
    pub static_levels: StaticLevels,
    /// Artificial zero of the fitted model (0 = the exact limit).
    pub alpha_mps: f64,
    pub seed: u64,
    /// Nelder-Mead starts per family (from the best grid points).
    pub starts: usize,
    /// Budget of simulator runs of whole traces' worth of shots, over the
    /// whole fit: a hard cap.
    pub max_evaluations: u64,
    /// Stop a run when the simplex's costs have a standard deviation below this.
    pub cost_tolerance: f64,
    /// Upper bound of the viscous coefficients (N·s/m).
    pub b_max_nspm: f64,
    /// Wall-clock budget of the search (s): when it is spent the fit ends
    /// with the best model so far and [`StopReason::TimeBudget`]. `None`:
    /// no limit but the evaluations'.
    pub time_budget_s: Option<f64>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            family: FamilyChoice::Auto,
            static_levels: StaticLevels::Fitted,
            alpha_mps: 0.0,
            seed: 0,
            starts: 2,
            max_evaluations: 6000,
            cost_tolerance: 0.01,
            b_max_nspm: 100.0,
            time_budget_s: None,
        }
    }
}

/// Progress of a running fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitProgress {
    pub family: Family,
    pub evaluations: u64,
    pub iterations: u64,
    pub best_cost: f64,
}

/// How the caller steers a running fit: a cancellation flag polled by every
/// cost evaluation, and a progress callback (called from worker threads).
pub struct FitControl<'a> {
    pub cancel: &'a AtomicBool,
    pub progress: &'a (dyn Fn(&FitProgress) + Sync),
}

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// Every run's simplex collapsed below the cost tolerance.
    Converged,
    /// The evaluation budget ran out first (the best point so far is kept).
    MaxEvaluations,
    /// The time budget ran out first (the best point so far is kept).
    TimeBudget,
}

impl StopReason {
    pub fn name(self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::MaxEvaluations => "max_evaluations",
            StopReason::TimeBudget => "time_budget",
        }
    }
}

/// One fitted parameter with its uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamEstimate {
    /// Field path in the model, e.g. `slip_plus.b_nspm`.
    pub name: String,
    pub value: f64,
    /// Approximate 95 % interval, inside the parameter's bounds.
    pub lower: f64,
    pub upper: f64,
    pub identifiable: bool,
    pub note: Option<String>,
}

/// How well the best model reproduces the trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goodness {
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: f64,
    /// RMS misfit of the slips' paths (m).
    pub rms_path_m: f64,
    /// RMS misfit of the rest positions the slips end at (m).
    pub rms_stick_position_m: f64,
    /// Misfit of the mean breakaway readings, RMS over the two levels (N).
    pub rms_breakaway_n: f64,
}

/// The fit of one family.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub family: Family,
    pub model: FrictionModel,
    pub cost: f64,
    /// Akaike information criterion, `chi2 / s2 + 2k` with `s2` the chosen
    /// family's reduced chi-square (at least 1): differences of chi-square
    /// count in units of the misfit the best model leaves.
    pub aic: f64,
    pub parameters: Vec<ParamEstimate>,
    pub goodness: Goodness,
    pub evaluations: u64,
    pub iterations: u64,
    /// Mean square of each shot's residual sum per residual: 1 when the
    /// misfit is the log's noise, more when it runs through whole slips.
    pub overdispersion: f64,
    pub stop_reason: StopReason,
}

/// The result of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// The chosen candidate's model.
    pub model: FrictionModel,
    pub family: Family,
    pub cost: f64,
    pub evaluations: u64,
    pub iterations: u64,
    pub stop_reason: StopReason,
    pub parameters: Vec<ParamEstimate>,
    pub goodness: Goodness,
    /// All fitted families, best (lowest AIC) first.
    pub candidates: Vec<Candidate>,
    /// The measured trace's analysis the fit worked from.
    pub analysis: TraceAnalysis,
    pub static_levels: StaticLevels,
    pub notes: Vec<String>,
    spec: Spec,
}

impl FitReport {
    /// Models at the edges of the uncertainty: each identifiable parameter
    /// moved to either end of its interval, the others at their best values.
    pub fn edge_models(&self) -> Vec<(String, FrictionModel)> {
        let spec = &self.spec;
        let best = spec.values_of(&self.model);
        let mut out = Vec::new();
        for (i, p) in self.parameters.iter().enumerate() {
            if !p.identifiable {
                continue;
            }
            for (label, v) in [("lower", p.lower), ("upper", p.upper)] {
                let mut vals = best.clone();
                vals[i] = spec.internal(&spec.params[i], v, &self.model);
                if let Ok(m) = spec.model_from_values(&vals) {
                    out.push((format!("{} at {label} ({v:.4})", p.name), m));
                }
            }
        }
        out
    }
}

/// What one part of a model's misfit consists of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResidualKind {
    /// The start-up from the known initial state to the first stick.
    StartUp,
    /// A slip breaking away towards a direction, from its plateau.
    Slip(Direction),
    /// The mean breakaway reading of a static level.
    Breakaway(Direction),
}

/// One labelled part of a model's misfit.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualGroup {
    pub kind: ResidualKind,
    /// Trace time the group covers (s).
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Residuals in the group and their chi-square.
    pub count: usize,
    pub chi2: f64,
    /// RMS misfit in the group's unit: m for paths, N for readings.
    pub rms: f64,
    /// Simulated minus measured rest position at the slip's end (m).
    pub rest_error_m: Option<f64>,
    /// Where the aligned simulated breakaway sits, relative to the
    /// breakaway the analysis read off the log (s).
    pub breakaway_shift_s: Option<f64>,
}

/// A model's misfit to a trace, as the fit's cost sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub chi2: f64,
    /// Number of residuals (the degrees of freedom of a given model).
    pub residuals: usize,
    pub reduced_chi2: f64,
    /// One-sigma error of a logged position the path residuals divide by (m).
    pub sigma_x_m: f64,
    pub groups: Vec<ResidualGroup>,
}

/// The fit's cost on a trace, prepared once and evaluated for any model:
/// what one step of the search costs, and how well, say, Table 4.11's
/// parameters explain a lab's trace.
pub struct Objective<'a> {
    exp: &'a Experiment,
    measured: Measured,
    analysis: TraceAnalysis,
}

impl<'a> Objective<'a> {
    pub fn new(trace: &Trace, exp: &'a Experiment) -> Result<Self> {
        if !matches!(exp.controller.law, Law::Pid) {
            return Err(Error::param(
                "controller.law",
                "pid (the fit reads a PID limit-cycle trace)",
                exp.controller.law.name(),
            ));
        }
        let analysis = analyze(
            trace,
            &AnalysisOptions::for_quantum(exp.quantization.position_m),
        );
        let measured = shots::measure(trace, exp, &analysis);
        if measured.shots.len() < 2 {
            return Err(Error::InsufficientData(format!(
                "the trace has {} slip(s) between stick plateaus that clear the noise ({} stick plateau(s) found): a fit needs at least two",
                measured.shots.len(),
                analysis.sticks.len()
            )));
        }
        Ok(Objective {
            exp,
            measured,
            analysis,
        })
    }

    /// The trace's analysis the cost was built from.
    pub fn analysis(&self) -> &TraceAnalysis {
        &self.analysis
    }

    /// The chi-square of `model` and the number of residuals it sums.
    pub fn chi2(&self, model: &FrictionModel) -> (f64, usize) {
        let r = residuals(&self.measured, self.exp, model, Shots::All);
        (sum_sq(&r), r.len())
    }

    /// The misfit of `model`, by shot and reading.
    pub fn evaluate(&self, model: &FrictionModel) -> Evaluation {
        let m = &self.measured;
        let mut groups = Vec::new();
        let mut buf = Vec::new();
        let (fits, readings) = pass(m, self.exp, model);
        for (shot, f) in m.shots.iter().zip(&fits) {
            buf.clear();
            shot_residuals(m, shot, f, &mut buf);
            let chi2 = sum_sq(&buf);
            let (kind, shift) = match shot.start {
                ShotStart::Known => (ResidualKind::StartUp, None),
                ShotStart::Breakaway { direction, .. } => (
                    ResidualKind::Slip(direction),
                    Some(f.tau_s - shot.departure_s),
                ),
            };
            groups.push(ResidualGroup {
                kind,
                t_start_s: m.t[shot.first],
                t_end_s: m.t[shot.last - 1],
                count: buf.len(),
                chi2,
                rms: (chi2 / buf.len().max(1) as f64).sqrt() * m.sigma_x_m,
                rest_error_m: Some(f.path.rest_x_m() - shot.rest_x_m),
                breakaway_shift_s: shift,
            });
        }
        for d in [Direction::Positive, Direction::Negative] {
            if let (Some(r), Some(rd)) = (readings[ix(d)], m.readings[ix(d)].as_ref()) {
                groups.push(ResidualGroup {
                    kind: ResidualKind::Breakaway(d),
                    t_start_s: m.t[0],
                    t_end_s: *m.t.last().expect("a trace has samples"),
                    count: 1,
                    chi2: r * r,
                    rms: (r * rd.stderr_n).abs(),
                    rest_error_m: None,
                    breakaway_shift_s: None,
                });
            }
        }
        let chi2: f64 = groups.iter().map(|g| g.chi2).sum();
        let n: usize = groups.iter().map(|g| g.count).sum();
        Evaluation {
            chi2,
            residuals: n,
            reduced_chi2: chi2 / n.max(1) as f64,
            sigma_x_m: m.sigma_x_m,
            groups,
        }
    }

    /// Each shot of `model` laid over the log: per shot, the logged samples
    /// it compares, `(t_s, measured x_m, simulated x_m)`, the simulation
    /// slid to its best alignment (what a plot of the fit shows).
    pub fn overlay(&self, model: &FrictionModel) -> Vec<Vec<(f64, f64, f64)>> {
        let m = &self.measured;
        m.shots
            .iter()
            .map(|shot| {
                let f = fit_shot(m, self.exp, model, shot);
                (shot.first..shot.last)
                    .map(|i| (m.t[i], m.x[i], f.path.at(m.t[i] - f.tau_s).0))
                    .collect()
            })
            .collect()
    }

    fn goodness(&self, model: &FrictionModel, k: usize) -> Goodness {
        let e = self.evaluate(model);
        let dof = e.residuals.saturating_sub(k).max(1);
        let rms = |it: &mut dyn Iterator<Item = (f64, usize)>| {
            let (mut s, mut n) = (0.0, 0usize);
            for (v, c) in it {
                s += v;
                n += c;
            }
            if n > 0 {
                (s / n as f64).sqrt()
            } else {
                0.0
            }
        };
        let slips = |g: &&ResidualGroup| !matches!(g.kind, ResidualKind::Breakaway(_));
        Goodness {
            chi2: e.chi2,
            dof,
            reduced_chi2: e.chi2 / dof as f64,
            rms_path_m: rms(&mut e
                .groups
                .iter()
                .filter(slips)
                .map(|g| (g.rms * g.rms * g.count as f64, g.count))),
            rms_stick_position_m: rms(&mut e
                .groups
                .iter()
                .filter(slips)
                .filter_map(|g| g.rest_error_m.map(|r| (r * r, 1)))),
            rms_breakaway_n: rms(&mut e
                .groups
                .iter()
                .filter(|g| matches!(g.kind, ResidualKind::Breakaway(_)))
                .map(|g| (g.rms * g.rms, 1))),
        }
    }
}

/// The misfit of a given model against a trace: how well, say, Table
/// 4.11's parameters explain a lab's trace.
pub fn evaluate(trace: &Trace, exp: &Experiment, model: &FrictionModel) -> Result<Evaluation> {
    Ok(Objective::new(trace, exp)?.evaluate(model))
}

fn check_options(options: &FitOptions) -> Result<()> {
    if !(options.alpha_mps >= 0.0 && options.alpha_mps.is_finite()) {
        return Err(Error::param("alpha_mps", ">= 0", options.alpha_mps));
    }
    if let StaticLevels::Fixed {
        fs_plus_n,
        fs_minus_n,
    } = options.static_levels
    {
        if !(fs_plus_n > 0.0 && fs_minus_n < 0.0 && fs_plus_n.is_finite() && fs_minus_n.is_finite())
        {
            return Err(Error::param(
                "static_levels",
                "fs_plus_n > 0 > fs_minus_n",
                format!("{fs_plus_n}/{fs_minus_n}"),
            ));
        }
    }
    if let Some(t) = options.time_budget_s {
        if !(t > 0.0 && t.is_finite()) {
            return Err(Error::param("time_budget_s", "> 0 and finite", t));
        }
    }
    if !(options.b_max_nspm > 0.0) {
        return Err(Error::param("b_max_nspm", "> 0", options.b_max_nspm));
    }
    Ok(())
}

/// A point of the whole cost: `(cost, z, residuals)`.
type Seen = (f64, Vec<f64>, Vec<f64>);

/// One family's search: grid, Nelder-Mead from the best starts, polish,
/// intervals.
fn fit_family(
    obj: &Objective,
    spec: &Spec,
    options: &FitOptions,
    budget: &Budget,
    share: u64,
) -> (Candidate, Vec<f64>) {
    let (m, exp) = (&obj.measured, obj.exp);
    let raw_res = |z: &[f64]| -> Option<Vec<f64>> {
        let model = spec.model(z).ok()?;
        Some(residuals(m, exp, &model, Shots::All))
    };
    let worst = MAX_RESIDUAL * MAX_RESIDUAL * m.x.len() as f64;
    // The best point of the whole cost seen so far, with its residuals:
    // where the budget or the clock stops the search, that is the result.
    let seen: Mutex<Option<Seen>> = Mutex::new(None);
    let keep = |z: &[f64], r: &[f64]| {
        let c = sum_sq(r);
        let mut b = seen.lock().unwrap_or_else(|e| e.into_inner());
        if b.as_ref().is_none_or(|b| c < b.0) {
            *b = Some((c, z.to_vec(), r.to_vec()));
        }
    };
    // What the search evaluates: each run spends from the budget first.
    let res = |z: &[f64]| -> Option<Vec<f64>> {
        if !budget.spend() {
            return None;
        }
        let r = raw_res(z)?;
        keep(z, &r);
        Some(r)
    };
    // Starts: the best grid points of each direction. The shooting cost is
    // a smooth least-squares problem, and it separates by direction: a slip
    // towards +x is shaped by Fs+ and the positive curve alone. So each
    // direction is searched on its own, over its half of the parameters and
    // its half of the shots: Levenberg-Marquardt takes each start down its
    // valley (the slipping level, the drop, its velocity and the viscous
    // slope trade along narrow, curved valleys that a simplex crawls along
    // and can collapse in), Nelder-Mead searches around the best of them,
    // and Levenberg-Marquardt finds the bottom. A joint polish over both
    // directions and every shot (the start-up's included) ends it.
    let n_starts = options.starts.max(1) + 3;
    let spend = || budget.spend();
    let (starts, scan_evals) = start::starts(m, exp, spec, n_starts, (share / 2) as usize, &spend);
    let mut z_joint = starts[0].clone();
    let mut iterations = 0;
    let mut converged = true;
    let mut evals_dir = 0;
    let per_direction = share.saturating_sub(scan_evals).max(80) / 2;
    // A start-up shot is shaped by both curves: a second sweep over the
    // directions, from where the first left them, settles the coupling.
    let sweeps = if m.shots.iter().any(|s| s.direction().is_none()) {
        2
    } else {
        1
    };
    let plan = (0..sweeps).flat_map(|k| [(k, Direction::Positive), (k, Direction::Negative)]);
    for (sweep, d) in plan {
        let idx: Vec<usize> = (0..spec.len())
            .filter(|&i| spec.params[i].kind.direction() == d)
            .collect();
        if idx.is_empty() || m.shots.iter().all(|s| s.direction() != Some(d)) {
            continue;
        }
        let base = z_joint.clone();
        let embed = |zd: &[f64]| {
            let mut z = base.clone();
            for (k, &i) in idx.iter().enumerate() {
                z[i] = zd[k];
            }
            z
        };
        let raw_res_d = |zd: &[f64]| -> Option<Vec<f64>> {
            let model = spec.model(&embed(zd)).ok()?;
            Some(residuals(m, exp, &model, Shots::Breaking(d)))
        };
        let res_d = |zd: &[f64]| -> Option<Vec<f64>> {
            if !budget.spend() {
                return None;
            }
            raw_res_d(zd)
        };
        let cost_d = |zd: &[f64]| -> f64 { raw_res_d(zd).map_or(worst, |r| sum_sq(&r)) };
        let mut best: Option<(Vec<f64>, f64)> = None;
        let here = [z_joint.clone()];
        let from: &[Vec<f64>] = if sweep == 0 { &starts } else { &here };
        for z0 in from {
            if budget.exhausted() {
                break;
            }
            let zd0: Vec<f64> = idx.iter().map(|&i| z0[i]).collect();
            let (zd, c, e) = uncertainty::polish(&res_d, &zd0, 15);
            evals_dir += e;
            if best.as_ref().is_none_or(|b| c < b.1) {
                best = Some((zd, c));
            }
        }
        let Some((zd, c)) = best else { continue };
        let steps: Vec<f64> = idx
            .iter()
            .map(|&i| {
                if matches!(spec.params[i].kind, params::Kind::Fs(_)) {
                    0.05
                } else {
                    0.3
                }
            })
            .collect();
        let run = nelder_mead(
            &cost_d,
            spec.family,
            budget,
            zd.clone(),
            &steps,
            options.cost_tolerance,
            per_direction.saturating_sub(evals_dir / 2).max(40),
        );
        iterations += run.iterations;
        converged &= run.converged;
        let (mut zd, c) = if run.cost < c {
            (run.z, run.cost)
        } else {
            (zd, c)
        };
        if !budget.exhausted() {
            let (zp, cp, e) = uncertainty::polish(&res_d, &zd, 10);
            evals_dir += e;
            if cp < c {
                zd = zp;
            }
        }
        z_joint = embed(&zd);
    }
    // The joint polish, where the budget allows; then the best point seen.
    let _ = res(&z_joint);
    if !budget.exhausted() {
        let _ = uncertainty::polish(&res, &z_joint, 8);
    }
    let k = spec.len();
    let (c, z, r) = match seen.into_inner().unwrap_or_else(|e| e.into_inner()) {
        Some(best) => best,
        None => {
            // The budget ran out before one whole evaluation: report the
            // best start, out of the reserve.
            budget.report(1);
            let r = raw_res(&z_joint).unwrap_or_default();
            (sum_sq(&r), z_joint, r)
        }
    };
    let model = spec
        .model(&z)
        .expect("the transforms keep parameters valid");
    let dof = r.len().saturating_sub(k).max(1);
    let s2 = (c / dof as f64).max(1.0);
    // The intervals and the goodness come out of the reserve.
    budget.report(2 * k as u64 + 1);
    let j = uncertainty::jacobian(&raw_res, &z, r.len());
    let cl = clusters(m, r.len());
    let parameters = uncertainty::estimates(spec, &z, &model, j.as_ref(), s2, &r, &cl);
    let c_hat = overdispersion(&r, &cl);
    let goodness = obj.goodness(&model, k);
    (
        Candidate {
            family: spec.family,
            model,
            cost: c,
            aic: c + 2.0 * k as f64,
            parameters,
            goodness,
            evaluations: 0,
            iterations,
            overdispersion: c_hat,
            stop_reason: budget.reason().unwrap_or(if converged {
                StopReason::Converged
            } else {
                StopReason::MaxEvaluations
            }),
        },
        z,
    )
}

/// Fits the slipping force (and, if asked, the static levels) to a PID
/// limit-cycle trace taken with `exp`.
pub fn fit(
    trace: &Trace,
    exp: &Experiment,
    options: &FitOptions,
    control: &FitControl,
) -> Result<FitReport> {
    check_options(options)?;
    let obj = Objective::new(trace, exp)?;
    let m = &obj.measured;
    let (fs, fit_levels) = match options.static_levels {
        StaticLevels::Fixed {
            fs_plus_n,
            fs_minus_n,
        } => ((fs_plus_n, fs_minus_n), false),
        StaticLevels::Fitted => {
            let level = |d: Direction| {
                m.readings[ix(d)].as_ref().map(|r| r.level_n(d.sign())).ok_or_else(|| {
                    Error::InsufficientData(format!(
                        "no breakaway towards {} in the trace: its static level cannot be fitted (give the PD sticking limits)",
                        if d == Direction::Positive { "+x" } else { "-x" }
                    ))
                })
            };
            (
                (level(Direction::Positive)?, level(Direction::Negative)?),
                true,
            )
        }
    };
    let families = options.family.families();
    let specs: Vec<Spec> = families
        .iter()
        .map(|&f| Spec::new(f, fs, fit_levels, options.b_max_nspm, options.alpha_mps))
        .collect();
    // Each family's report: its residuals, its goodness, its Jacobian.
    let reserve: u64 = specs.iter().map(|s| 2 * s.len() as u64 + 2).sum();
    if options.max_evaluations <= reserve {
        return Err(Error::BudgetTooSmall {
            field: "max_evaluations",
            minimum: reserve,
            why: format!(
                "the evaluations that reporting {} takes, before any search",
                families
                    .iter()
                    .map(|f| f.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            got: options.max_evaluations,
        });
    }
    let deadline = options
        .time_budget_s
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let budget = Budget::new(control, options.max_evaluations, reserve, deadline);
    let share = budget.search_max / families.len() as u64;
    let mut fitted: Vec<(Candidate, Spec)> = specs
        .into_par_iter()
        .map(|spec| {
            let before = budget.evaluations.load(Ordering::Relaxed);
            let (mut c, _) = fit_family(&obj, &spec, options, &budget, share);
            // Shared counter: attribute what this family spent (approximate
            // when families run side by side).
            c.evaluations = budget.evaluations.load(Ordering::Relaxed) - before;
            (c, spec)
        })
        .collect();
    if control.cancel.load(Ordering::Relaxed) {
        return Err(Error::Cancelled);
    }
    // The criterion in units of the misfit the best-fitting model leaves
    // (quasi-AIC, Burnham and Anderson): where a misfit runs through whole
    // slips, chi-square differences are inflated by the same factor as the
    // chi-square's spread, and a family's extra parameters would buy their
    // way in on it.
    let s2 = fitted
        .iter()
        .min_by(|a, b| a.0.cost.total_cmp(&b.0.cost))
        .map_or(1.0, |(c, _)| c.overdispersion.max(c.goodness.reduced_chi2))
        .max(1.0);
    for (c, spec) in fitted.iter_mut() {
        c.aic = c.cost / s2 + 2.0 * spec.len() as f64;
    }
    // A drop over a velocity scale the slip passes within its first two
    // controller periods is a jump the rig cannot tell from stiction's: such
    // a candidate stands for the simpler family, which the criterion then
    // weighs alone.
    let period = exp.controller.implementation.period_s();
    let jump_like = |c: &Candidate| {
        matches!(c.family, Family::Exponential | Family::General)
            && [Direction::Positive, Direction::Negative].iter().all(|&d| {
                let curve = c.model.slip(d);
                let fs = c.model.static_level_n(d);
                let accel = (fs - curve.kinetic_level_n()).abs() / exp.mass_kg;
                curve.df_n == 0.0 || curve.v0_mps.abs() < 2.0 * accel * period
            })
    };
    let has_stiction = fitted.iter().any(|(c, _)| c.family == Family::Stiction);
    let mut set_aside = Vec::new();
    if has_stiction {
        for (c, _) in fitted.iter_mut() {
            if jump_like(c) {
                set_aside.push(c.family.name());
                c.aic = f64::INFINITY;
            }
        }
    }
    fitted.sort_by(|a, b| a.0.aic.total_cmp(&b.0.aic));
    let mut notes = vec![format!(
        "{} slips fitted one by one from their measured starts (multiple shooting); position error {:.2e} m per sample",
        m.shots.len(),
        m.sigma_x_m
    )];
    if exp.initial_state.is_some() {
        notes.push("the start-up from the known initial state is one more shot".into());
    }
    if families.len() > 1 {
        notes.push(format!(
            "family chosen by AIC (chi2/{s2:.2} + 2k): {}",
            fitted
                .iter()
                .map(|(c, _)| format!("{} {:.1}", c.family.name(), c.aic))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        if fitted.len() > 1 && fitted[1].0.aic - fitted[0].0.aic < 2.0 {
            notes.push(format!(
                "the trace barely tells {} from {} (AIC within 2)",
                fitted[0].0.family.name(),
                fitted[1].0.family.name()
            ));
        }
    }
    if !set_aside.is_empty() {
        notes.push(format!(
            "{} set aside: its drop is over within two controller periods of breakaway, a jump the rig cannot tell from stiction",
            set_aside.join(", ")
        ));
    }
    let (best, spec) = fitted[0].clone();
    if obj.analysis.motion == crate::trace::Motion::LimitCycle && best.family == Family::Coulomb {
        notes.push("the trace cycles, which Coulomb friction cannot sustain (§4.3): treat this fit with suspicion".into());
    }
    let candidates: Vec<Candidate> = fitted.into_iter().map(|(c, _)| c).collect();
    let evaluations = budget.evaluations.load(Ordering::Relaxed);
    let iterations = candidates.iter().map(|c| c.iterations).sum();
    let stop_reason = budget.reason().unwrap_or(
        if candidates
            .iter()
            .all(|c| c.stop_reason == StopReason::Converged)
        {
            StopReason::Converged
        } else {
            StopReason::MaxEvaluations
        },
    );
    Ok(FitReport {
        model: best.model,
        family: best.family,
        cost: best.cost,
        evaluations,
        iterations,
        stop_reason,
        parameters: best.parameters.clone(),
        goodness: best.goodness,
        candidates,
        analysis: obj.analysis.clone(),
        static_levels: options.static_levels,
        notes,
        spec,
    })
}
