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
//! 4. [`marquardt`]: Levenberg-Marquardt takes the best starts down their
//!    valleys (raced: eight iterations each on every other slip, the best
//!    two on over all of them; the general
//!    family's starts are the stiction and exponential fits, which it
//!    nests, and its grid's best), and
//!    [`search::nelder_mead`], argmin's Nelder-Mead, searches around the
//!    best of them before Levenberg-Marquardt finds the bottom;
//! 5. [`quantum`]: each fitted static level to the centre of its output
//!    quantum, where the search's smooth cost is the rig's own;
//! 6. [`uncertainty`]: a joint Levenberg-Marquardt polish, then intervals and
//!    identifiability from the Jacobian and the cost's own assumptions;
//! 7. the family by the information criterion (AIC), and the chosen
//!    family's intervals walked out along their valleys.

mod batch;
mod evaluation;
mod family;
mod marquardt;
mod objective;
mod params;
mod quantum;
mod search;
mod shots;
mod start;
mod uncertainty;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::controller::Experiment;
use crate::error::{Error, Result};
use crate::friction::{Direction, Family, FrictionModel};
use crate::trace::{Trace, TraceAnalysis};

pub use evaluation::{evaluate, Evaluation, Objective, ResidualGroup, ResidualKind};
use family::{
    intervals, level_shifts, report_family, search_family, walk_reserve, FamilySearch, Linearized,
    ASSUMPTIONS, INTERVAL_DELTA_CHI2, WALK_ROOM,
};

use params::Spec;
use search::Budget;
use shots::ix;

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

/// The AIC difference within which families count as equally supported,
/// the simplest of them chosen.
const PARSIMONY_AIC: f64 = 2.0;

/// Where the static levels come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StaticLevels {
    /// Fixed, typically from the PD sticking-limit experiment (`level_n`).
    Fixed {
        fs_plus_n: f64,
        fs_minus_n: f64,
        /// The standard uncertainty of each level (N, `[Fs+, Fs-]`, ≥ 0),
        /// which the slipping curve's intervals carry: a curve fitted
        /// against a level that is off compensates for it. For PD levels,
        /// [`LevelEstimate::standard_uncertainty_n`]; zero holds a level
        /// exact.
        ///
        /// [`LevelEstimate::standard_uncertainty_n`]: crate::static_friction::LevelEstimate::standard_uncertainty_n
        uncertainty_n: [f64; 2],
    },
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
    /// Wall-clock budget of the fit (s). The search ends with the best
    /// model so far and [`StopReason::TimeBudget`] where the time left is
    /// what reporting it takes at the pace of the evaluations so far (its
    /// intervals then are not walked along their valleys); an evaluation
    /// still running at the budget's end is abandoned. `None`: no limit but
    /// the evaluations'.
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
            max_evaluations: 10_000,
            cost_tolerance: 0.1,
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

/// How the caller steers a running fit: a cancellation flag polled within
/// every cost evaluation, and a progress callback (called from worker
/// threads).
pub struct FitControl<'a> {
    pub cancel: &'a AtomicBool,
    pub progress: &'a (dyn Fn(&FitProgress) + Sync),
}

impl<'a> FitControl<'a> {
    /// A fit steered by `cancel` alone, its progress unreported.
    pub fn cancelled_by(cancel: &'a AtomicBool) -> Self {
        fn unreported(_: &FitProgress) {}
        FitControl {
            cancel,
            progress: &unreported,
        }
    }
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
    /// The rise of chi-square that bounds a 95 % interval: the square of
    /// Student's 97.5 % point over the fit's clusters (slips and readings;
    /// 3.84 for many) in units of the misfit's scale (the reduced
    /// chi-square, or the overdispersion where the misfit runs through
    /// the slips, at least 1). A model that scores within it of the fit
    /// is one the trace cannot reject.
    pub interval_delta_chi2: f64,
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
    /// Mean square of each block's residual sum per residual (a shot's
    /// start plateau, the halves of its motion, its rest; each reading):
    /// 1 when the misfit is the log's noise, more when it runs through a
    /// slip.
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

fn check_options(options: &FitOptions) -> Result<()> {
    if !(options.alpha_mps >= 0.0 && options.alpha_mps.is_finite()) {
        return Err(Error::param("alpha_mps", ">= 0", options.alpha_mps));
    }
    if let StaticLevels::Fixed {
        fs_plus_n,
        fs_minus_n,
        uncertainty_n,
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
        if !uncertainty_n.iter().all(|u| *u >= 0.0 && u.is_finite()) {
            return Err(Error::param(
                "static_levels.uncertainty_n",
                ">= 0 and finite",
                format!("{:?}", uncertainty_n),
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

/// What reporting each family's best point takes (its residuals, its
/// goodness, its Jacobian, the cost's assumptions, the levels' shifts and
/// quanta), set aside before any search.
fn report_reserve(specs: &[Spec]) -> u64 {
    specs
        .iter()
        .map(|s| {
            2 * s.len() as u64 + 4 + ASSUMPTIONS as u64 + level_shifts(s) as u64 + quantum::RESERVE
        })
        .sum()
}

/// The smallest `max_evaluations` that [`fit`] accepts for `family` with
/// `static_levels`: one more than what reporting the families' best points
/// takes. A service can refuse a smaller budget when it is asked for,
/// before any trace is read; [`fit`] refuses it with
/// [`Error::BudgetTooSmall`].
pub fn minimum_evaluations(family: FamilyChoice, static_levels: &StaticLevels) -> u64 {
    let defaults = FitOptions::default();
    let (fs, fit_levels, level_sd) = match *static_levels {
        StaticLevels::Fixed {
            fs_plus_n,
            fs_minus_n,
            uncertainty_n,
        } => ((fs_plus_n, fs_minus_n), false, uncertainty_n),
        // What the reserve counts is the parameters, not the levels' values.
        StaticLevels::Fitted => ((1.0, -1.0), true, [0.0; 2]),
    };
    let specs: Vec<Spec> = family
        .families()
        .iter()
        .map(|&f| {
            Spec::new(f, fs, fit_levels, defaults.b_max_nspm, defaults.alpha_mps)
                .with_level_uncertainty(level_sd)
        })
        .collect();
    report_reserve(&specs) + 1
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
    let (fs, fit_levels, level_sd) = match options.static_levels {
        StaticLevels::Fixed {
            fs_plus_n,
            fs_minus_n,
            uncertainty_n,
        } => ((fs_plus_n, fs_minus_n), false, uncertainty_n),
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
                [0.0; 2],
            )
        }
    };
    let families = options.family.families();
    let specs: Vec<Spec> = families
        .iter()
        .map(|&f| {
            Spec::new(f, fs, fit_levels, options.b_max_nspm, options.alpha_mps)
                .with_level_uncertainty(level_sd)
        })
        .collect();
    let reserve = report_reserve(&specs);
    // The chosen family's valley walk, where the budget has room for it
    // beside a search worth the name; linear intervals otherwise. It
    // starts from what the family's report worked out at its best point.
    let walk_cost = specs
        .iter()
        .map(|s| walk_reserve(s.len()))
        .max()
        .unwrap_or(0);
    let walk = options.max_evaluations >= WALK_ROOM * (reserve + walk_cost);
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
    let budget = Budget::new(
        control,
        options.max_evaluations,
        reserve + if walk { walk_cost } else { 0 },
        // A search the clock cut is not walked (below).
        reserve,
        deadline,
    );
    // What each family's stages plan for, and the hard cap of each: the
    // search's budget in proportion to its parameters (a family with more
    // has longer valleys to descend).
    let share = budget.search_max / families.len() as u64;
    let weight: u64 = specs.iter().map(|s| s.len() as u64).sum::<u64>().max(1);
    // Per family, its candidate beside its spec, and its best point, and
    // whether its cap cut its search.
    type BestPoint = (Family, Linearized);
    type Searched = ((Candidate, Spec, bool), BestPoint);
    // The longest searches (the most parameters) first: the shortest then
    // fill in at the end, where one alone would leave a core idle (val_01:
    // 0.54 s against 0.56 s in Family::ALL's order, medians of ten).
    let mut order: Vec<Spec> = specs;
    order.sort_by_key(|s| std::cmp::Reverse(s.len()));
    let mines: Vec<Budget> = order
        .iter()
        .map(|spec| budget.share(budget.search_max * spec.len() as u64 / weight))
        .collect();
    // The general family nests stiction and the exponential: it is searched
    // from their fits (best first) as well as from its own grid
    // ([`family::search_family`]), so that its cost is not left above
    // theirs. Their searches come first, side by side; then the general
    // search runs beside every report and Coulomb's search, which need
    // nothing from it and keep the other core busy.
    let general = order
        .iter()
        .position(|s| s.family == Family::General)
        .filter(|_| families.len() > 1);
    let feeds =
        |s: &Spec| general.is_some() && matches!(s.family, Family::Stiction | Family::Exponential);
    // Per family, its search where it feeds the general one (`None` for
    // the others), `Some(None)` where the caller cancelled it.
    let first: Vec<Option<Option<FamilySearch>>> = (0..order.len())
        .into_par_iter()
        .map(|i| {
            feeds(&order[i]).then(|| search_family(&obj, &order[i], options, &mines[i], share, &[]))
        })
        .collect();
    if first.iter().any(|f| matches!(f, Some(None))) {
        return Err(Error::Cancelled);
    }
    let slots: Vec<Option<FamilySearch>> = first.into_iter().map(Option::flatten).collect();
    let mut nested: Vec<(f64, FrictionModel)> = slots
        .iter()
        .flatten()
        .map(|f| (f.cost(), f.model))
        .collect();
    nested.sort_by(|a, b| a.0.total_cmp(&b.0));
    let nested: Vec<FrictionModel> = nested.into_iter().map(|(_, m)| m).collect();
    let searched: Option<Vec<Searched>> = slots
        .into_par_iter()
        .enumerate()
        .map(|(i, found)| {
            let (spec, mine) = (&order[i], &mines[i]);
            let found = match found {
                Some(f) => f,
                None => {
                    let from: &[FrictionModel] = if general == Some(i) { &nested } else { &[] };
                    search_family(&obj, spec, options, mine, share, from)?
                }
            };
            let (mut c, z) = report_family(&obj, spec, mine, found)?;
            c.evaluations = mine.evaluations.load(Ordering::Relaxed);
            let family = c.family;
            Some(((c, spec.clone(), mine.capped()), (family, z)))
        })
        .collect();
    let (results, best_points): (Vec<(Candidate, Spec, bool)>, Vec<BestPoint>) = match searched {
        Some(s) if !control.cancel.load(Ordering::Relaxed) => s.into_iter().unzip(),
        _ => return Err(Error::Cancelled),
    };
    let capped = results.iter().any(|r| r.2);
    let mut fitted: Vec<(Candidate, Spec)> = results.into_iter().map(|(c, s, _)| (c, s)).collect();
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
    // Within the criterion's own noise of the best, the fewest parameters:
    // a family whose extra parameters buy less than 2 in AIC has
    // parameters the trace does not inform (Burnham and Anderson; Arnold
    // 2010), and choosing it would claim a drop the trace cannot show. Not
    // Coulomb on a sustained cycle, which it cannot make (§4.3).
    let cycles = obj.analysis.motion == crate::trace::Motion::LimitCycle;
    if let Some(best_aic) = fitted.first().map(|(c, _)| c.aic) {
        let simplest = fitted
            .iter()
            .enumerate()
            .filter(|(_, (c, _))| c.aic - best_aic < PARSIMONY_AIC)
            .filter(|(_, (c, _))| !(cycles && c.family == Family::Coulomb))
            .min_by_key(|(_, (_, spec))| spec.len())
            .map(|(i, _)| i);
        if let Some(i) = simplest.filter(|&i| i > 0) {
            let chosen = fitted.remove(i);
            fitted.insert(0, chosen);
        }
    }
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
        if fitted.len() > 1 && (fitted[1].0.aic - fitted[0].0.aic).abs() < PARSIMONY_AIC {
            notes.push(format!(
                "the trace barely tells {} from {} (AIC within {PARSIMONY_AIC}): the one with fewer parameters is chosen",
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
    let (mut best, spec) = fitted[0].clone();
    let stop_reason_searched = match budget.reason() {
        Some(StopReason::TimeBudget) => Some(StopReason::TimeBudget),
        _ => capped.then_some(StopReason::MaxEvaluations),
    };
    // The chosen family's intervals walked out along their valleys, to the
    // criterion's own scale: a difference of chi-square that the family
    // choice calls noise is not a difference an interval may exclude.
    if !walk {
        notes.push("intervals from the Jacobian alone: the evaluation budget leaves no room to walk them out along their valleys".into());
    }
    // Past the deadline the walk, most of the reports' evaluations, would
    // run that far over the time budget.
    let late = stop_reason_searched == Some(StopReason::TimeBudget);
    if walk && late {
        notes.push("intervals from the Jacobian alone: the time budget ran out before they could be walked out along their valleys".into());
    }
    let walk = walk && !late;
    // A report whose search ran out before one whole evaluation has no
    // residuals to walk from.
    if let Some((_, at)) = best_points
        .iter()
        .find(|(f, at)| walk && *f == best.family && !at.r.is_empty())
    {
        // The same critical value as the linear intervals': few slips
        // leave the criterion's scale itself uncertain.
        let crit = uncertainty::critical_value(objective::clusters(m, at.r.len()).len());
        let threshold = INTERVAL_DELTA_CHI2.max(crit * crit) * s2;
        best.goodness.interval_delta_chi2 = threshold;
        fitted[0].0.goodness.interval_delta_chi2 = threshold;
        let (parameters, _) =
            intervals(&obj, &spec, at, &budget, Some(threshold)).ok_or(Error::Cancelled)?;
        best.parameters = parameters;
        fitted[0].0.parameters = best.parameters.clone();
    }
    if obj.analysis.motion == crate::trace::Motion::LimitCycle && best.family == Family::Coulomb {
        notes.push("the trace cycles, which Coulomb friction cannot sustain (§4.3): treat this fit with suspicion".into());
    }
    let candidates: Vec<Candidate> = fitted.into_iter().map(|(c, _)| c).collect();
    let evaluations = budget.evaluations.load(Ordering::Relaxed);
    let iterations = candidates.iter().map(|c| c.iterations).sum();
    let stop_reason = stop_reason_searched.unwrap_or(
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
