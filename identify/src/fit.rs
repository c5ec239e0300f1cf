//! Fit of the slipping force by simulator-in-the-loop Nelder-Mead (SPEC
//! §5.3), the search §4.4 did by hand (Table 4.11).
//!
//! The cost compares what a control engineer compares on a limit-cycle plot,
//! per side and averaged over the stick events: stick position, dwell time,
//! breakaway force, number of sticks, and the shape of each slip (the times
//! at which it crosses 10/50/90 % of its jump), for the early and the late
//! half of the trace. Averages survive the phase drift that ruins a
//! pointwise misfit over 240 s, and a missed event moves an average a little
//! instead of shifting every later match. On a start-up transient from a
//! known state a pointwise misfit of x(t) is added, since there it is
//! meaningful.
//!
//! Both sides go through the same [`trace::analyze`](crate::trace::analyze):
//! the simulated run is logged at the measured times with the measured rest
//! tolerance, so logging artefacts cancel.
//!
//! Each residual is divided by the standard error of its measured feature
//! (spread over the sticks / sqrt(count), floored by the resolution of the
//! log), so the cost is a chi-square and its Hessian gives uncertainties.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use argmin::core::{CostFunction, Executor, State, TerminationReason, TerminationStatus};
use argmin::solver::neldermead::NelderMead;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::controller::{quantize_nearest, Experiment, Law};
use crate::error::{Error, Result};
use crate::friction::{Direction, Family, FrictionModel, SlipCurve};
use crate::simulate::Simulator;
use crate::trace::{analyze, AnalysisOptions, Side, Trace, TraceAnalysis, SLIP_FRACTIONS};

/// Which families to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FamilyChoice {
    /// Fit all three and pick by the information criterion.
    Auto,
    Only(Family),
}

impl FamilyChoice {
    pub fn parse(s: &str) -> Result<Self> {
        if s == "auto" {
            Ok(FamilyChoice::Auto)
        } else {
            Family::parse(s).map(FamilyChoice::Only).map_err(|_| {
                Error::param("family", "one of auto, coulomb, stiction, exponential", s)
            })
        }
    }
    fn families(self) -> Vec<Family> {
        match self {
            FamilyChoice::Auto => Family::ALL.to_vec(),
            FamilyChoice::Only(f) => vec![f],
        }
    }
}

/// Where the static levels come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StaticLevels {
    /// Fixed, typically from the PD sticking-limit experiment (`level_n`).
    Fixed { fs_plus_n: f64, fs_minus_n: f64 },
    /// Fitted with the slipping force, starting from the breakaway forces.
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
    /// Nelder-Mead starts per family (the first from a heuristic guess, the
    /// rest seeded at random inside the bounds).
    pub starts: usize,
    /// Budget of cost evaluations over the whole fit.
    pub max_evaluations: u64,
    /// Stop a run when the simplex's costs have a standard deviation below this.
    pub cost_tolerance: f64,
    /// Upper bound of the viscous coefficients (N·s/m).
    pub b_max_nspm: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            family: FamilyChoice::Auto,
            static_levels: StaticLevels::Fitted,
            alpha_mps: 0.0,
            seed: 0,
            starts: 2,
            max_evaluations: 3000,
            cost_tolerance: 0.05,
            b_max_nspm: 100.0,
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
}

impl StopReason {
    pub fn name(self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::MaxEvaluations => "max_evaluations",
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

/// How well the best model reproduces the measured features.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goodness {
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: f64,
    pub rms_stick_position_m: f64,
    pub rms_dwell_s: f64,
    pub rms_breakaway_n: f64,
}

/// The fit of one family.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub family: Family,
    pub model: FrictionModel,
    pub cost: f64,
    /// Akaike information criterion, `chi2 + 2k` (known-variance form).
    pub aic: f64,
    pub parameters: Vec<ParamEstimate>,
    pub goodness: Goodness,
    pub evaluations: u64,
    pub iterations: u64,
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
}

impl FitReport {
    /// Models at the edges of the uncertainty: each identifiable parameter
    /// moved to either end of its interval, the others at their best values.
    pub fn edge_models(&self) -> Vec<(String, FrictionModel)> {
        let spec = spec_for(self.family, &self.static_levels, &self.analysis, 100.0);
        // Back from the reported units (N, signed m/s) to the search's own.
        let internal = |i: usize, v: f64| spec.internal(&spec.params[i], v, &self.model);
        let best: Vec<f64> = self
            .parameters
            .iter()
            .enumerate()
            .map(|(i, p)| internal(i, p.value))
            .collect();
        let mut out = Vec::new();
        for (i, p) in self.parameters.iter().enumerate() {
            for (label, v) in [("lower", p.lower), ("upper", p.upper)] {
                let mut vals = best.clone();
                vals[i] = internal(i, v);
                if let Ok(m) = spec.model_from_values(&vals, self.model.alpha_mps()) {
                    out.push((format!("{} at {label} ({v:.4})", p.name), m));
                }
            }
        }
        out
    }
}

// ---------------------------------------------------------------------------
// Parameters and their transforms

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    FsPlus,
    FsMinus,
    /// Kinetic level as a fraction of the static level (stiction).
    F0Frac(Direction),
    /// Drop as a fraction of the static level (exponential).
    DropFrac(Direction),
    V0(Direction),
    B(Direction),
}

impl Kind {
    /// The direction of motion whose slips the parameter shapes.
    fn direction(self) -> Direction {
        match self {
            Kind::FsPlus => Direction::Positive,
            Kind::FsMinus => Direction::Negative,
            Kind::F0Frac(d) | Kind::DropFrac(d) | Kind::V0(d) | Kind::B(d) => d,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Param {
    kind: Kind,
    name: &'static str,
    lo: f64,
    hi: f64,
    log: bool,
    guess: f64,
    /// Initial simplex step in z: small where the trace pins the parameter
    /// sharply (the static levels, through the breakaway forces).
    step: f64,
}

impl Param {
    /// Unconstrained z → bounded value (logistic, on a log scale if `log`):
    /// bounds are held by the transform, never by clipping.
    fn value(&self, z: f64) -> f64 {
        let s = 1.0 / (1.0 + (-z).exp());
        if self.log {
            (self.lo.ln() + (self.hi.ln() - self.lo.ln()) * s).exp()
        } else {
            self.lo + (self.hi - self.lo) * s
        }
    }
    /// z of `value` pulled 2 % of the range inside the bounds: a start
    /// on a bound would sit where the transform is flat.
    fn z_inside(&self, value: f64) -> f64 {
        let (lo, hi) = (self.lo.min(self.hi), self.lo.max(self.hi));
        let pad = 0.02 * (hi - lo);
        self.z(value.clamp(lo + pad, hi - pad))
    }
    fn z(&self, value: f64) -> f64 {
        let s = if self.log {
            (value.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (value - self.lo) / (self.hi - self.lo)
        };
        let s = s.clamp(1e-6, 1.0 - 1e-6);
        (s / (1.0 - s)).ln()
    }
}

#[derive(Debug, Clone)]
struct Spec {
    family: Family,
    params: Vec<Param>,
    fs_plus: f64,
    fs_minus: f64,
}

fn spec_for(family: Family, levels: &StaticLevels, a: &TraceAnalysis, b_max: f64) -> Spec {
    let mut params = Vec::new();
    let (fs_plus, fs_minus) = match *levels {
        StaticLevels::Fixed {
            fs_plus_n,
            fs_minus_n,
        } => (fs_plus_n, fs_minus_n),
        StaticLevels::Fitted => {
            let p = a.fs_plus_breakaway_n().unwrap_or(1.0).abs().max(1e-3);
            let m = -a.fs_minus_breakaway_n().unwrap_or(-1.0).abs().max(1e-3);
            params.push(Param {
                kind: Kind::FsPlus,
                name: "fs_plus_n",
                lo: 0.92 * p,
                hi: 1.08 * p,
                log: false,
                guess: p,
                step: 0.3,
            });
            params.push(Param {
                kind: Kind::FsMinus,
                name: "fs_minus_n",
                lo: 1.08 * m,
                hi: 0.92 * m,
                log: false,
                guess: m,
                step: 0.3,
            });
            (p, m)
        }
    };
    use Direction::{Negative as N, Positive as P};
    match family {
        Family::Coulomb => {}
        Family::Stiction => {
            params.push(Param {
                kind: Kind::F0Frac(P),
                name: "slip_plus.f0_n",
                lo: 0.05,
                hi: 0.9995,
                log: false,
                guess: 0.9,
                step: 0.7,
            });
            params.push(Param {
                kind: Kind::F0Frac(N),
                name: "slip_minus.f0_n",
                lo: 0.05,
                hi: 0.9995,
                log: false,
                guess: 0.9,
                step: 0.7,
            });
        }
        // replaced by the new fit
        Family::Exponential | Family::General => {
            params.push(Param {
                kind: Kind::DropFrac(P),
                name: "slip_plus.df_n",
                lo: 5e-4,
                hi: 0.95,
                log: false,
                guess: 0.1,
                step: 0.7,
            });
            params.push(Param {
                kind: Kind::DropFrac(N),
                name: "slip_minus.df_n",
                lo: 5e-4,
                hi: 0.95,
                log: false,
                guess: 0.1,
                step: 0.7,
            });
            params.push(Param {
                kind: Kind::V0(P),
                name: "slip_plus.v0_mps",
                lo: 1e-4,
                hi: 2.0,
                log: true,
                guess: 0.05,
                step: 0.7,
            });
            params.push(Param {
                kind: Kind::V0(N),
                name: "slip_minus.v0_mps",
                lo: 1e-4,
                hi: 2.0,
                log: true,
                guess: 0.05,
                step: 0.7,
            });
        }
    }
    params.push(Param {
        kind: Kind::B(P),
        name: "slip_plus.b_nspm",
        lo: 0.0,
        hi: b_max,
        log: false,
        guess: 1.0,
        step: 0.7,
    });
    params.push(Param {
        kind: Kind::B(N),
        name: "slip_minus.b_nspm",
        lo: 0.0,
        hi: b_max,
        log: false,
        guess: 1.0,
        step: 0.7,
    });
    Spec {
        family,
        params,
        fs_plus,
        fs_minus,
    }
}

impl Spec {
    /// |Fs| of direction `d` the fractions refer to: the breakaway reading
    /// or the PD level.
    fn fs_abs(&self, d: Direction) -> f64 {
        match d {
            Direction::Positive => self.fs_plus.abs(),
            Direction::Negative => self.fs_minus.abs(),
        }
    }

    fn values(&self, z: &[f64]) -> Vec<f64> {
        self.params
            .iter()
            .zip(z)
            .map(|(p, &z)| p.value(z))
            .collect()
    }

    /// Model from natural values (fractions resolved against Fs).
    fn model_from_values(&self, vals: &[f64], alpha: f64) -> Result<FrictionModel> {
        let (mut fsp, mut fsm) = (self.fs_plus, self.fs_minus);
        for (p, &v) in self.params.iter().zip(vals) {
            match p.kind {
                Kind::FsPlus => fsp = v,
                Kind::FsMinus => fsm = v,
                _ => {}
            }
        }
        // [f0, df, v0, b] per direction: index 0 positive, 1 negative.
        let mut c = [[fsp, 0.0, 0.0, 0.0], [fsm, 0.0, 0.0, 0.0]];
        let ix = |d: Direction| usize::from(d == Direction::Negative);
        let fs = |d: Direction| if d == Direction::Positive { fsp } else { fsm };
        for (p, &v) in self.params.iter().zip(vals) {
            match p.kind {
                Kind::F0Frac(d) => c[ix(d)][0] = v * fs(d),
                Kind::DropFrac(d) => c[ix(d)][1] = v * fs(d),
                Kind::V0(d) => c[ix(d)][2] = v * d.sign(),
                Kind::B(d) => c[ix(d)][3] = v,
                _ => {}
            }
        }
        let curve = |d: Direction| {
            let t = c[ix(d)];
            SlipCurve::new(d, t[0], t[1], t[2], t[3])
        };
        FrictionModel::new(
            self.family,
            fsp,
            fsm,
            alpha,
            curve(Direction::Positive)?,
            curve(Direction::Negative)?,
        )
    }

    /// Inverse of [`Spec::reported`].
    fn internal(&self, p: &Param, v: f64, model: &FrictionModel) -> f64 {
        match p.kind {
            Kind::F0Frac(d) | Kind::DropFrac(d) => v / model.static_level_n(d),
            Kind::V0(d) => v * d.sign(),
            _ => v,
        }
    }

    /// Natural value of a parameter as the model reports it (N for levels).
    fn reported(&self, p: &Param, v: f64, model: &FrictionModel) -> f64 {
        match p.kind {
            Kind::F0Frac(d) | Kind::DropFrac(d) => v * model.static_level_n(d),
            Kind::V0(d) => v * d.sign(),
            _ => v,
        }
    }
}

// ---------------------------------------------------------------------------
// Features

/// A measured feature with its standard error.
#[derive(Debug, Clone, Copy)]
struct Feature {
    value: f64,
    sigma: f64,
}

/// Feature vector layout: for side (plus, minus) × half (early, late):
/// count, mean x, mean dwell, mean breakaway; then per side of origin of the
/// slip × half: the three fraction times.
const PER_GROUP: usize = 4 + SLIP_FRACTIONS.len();
const N_FEATURES: usize = 4 * PER_GROUP;

#[derive(Debug, Clone, Copy)]
enum FeatureKind {
    Count,
    Position,
    Dwell,
    Force,
    Time,
}

fn kind_of(i: usize) -> FeatureKind {
    match i % PER_GROUP {
        0 => FeatureKind::Count,
        1 => FeatureKind::Position,
        2 => FeatureKind::Dwell,
        3 => FeatureKind::Force,
        _ => FeatureKind::Time,
    }
}

#[derive(Clone, Copy)]
struct Floors {
    /// The position quantum the controller reads with.
    quantum_m: f64,
    x_m: f64,
    f_n: f64,
    /// The controller's period: the grain of the simulated motion.
    period_s: f64,
    log_interval_s: f64,
}

impl Floors {
    /// Of a time read between two samples: uncertain by the logging
    /// interval, uniformly (Δt/sqrt 12), and never below a controller
    /// period, the grain of the simulated motion.
    fn t_s(&self) -> f64 {
        (self.log_interval_s / 12f64.sqrt()).max(self.period_s)
    }
}

/// Length of the coarse stage's window (s).
const COARSE_WINDOW_S: f64 = 120.0;

fn features(a: &TraceAnalysis, split_s: f64, floors: &Floors) -> [Option<Feature>; N_FEATURES] {
    let mut out = [None; N_FEATURES];
    let stat = |vals: &[f64], floor: f64| -> Option<Feature> {
        if vals.is_empty() {
            return None;
        }
        let n = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / n;
        let var = if vals.len() > 1 {
            vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Some(Feature {
            value: mean,
            sigma: (var / n + floor * floor).sqrt(),
        })
    };
    for (si, side) in [Side::Plus, Side::Minus].into_iter().enumerate() {
        for half in 0..2 {
            let g = (si * 2 + half) * PER_GROUP;
            let in_half = |t: f64| if half == 0 { t < split_s } else { t >= split_s };
            let sticks: Vec<_> = a
                .sticks
                .iter()
                .filter(|s| s.side == side && in_half(s.start_s))
                .collect();
            let n = sticks.len() as f64;
            out[g] = Some(Feature {
                value: n,
                sigma: 0.5 + 0.05 * n,
            });
            let xs: Vec<f64> = sticks.iter().map(|s| s.x_m).collect();
            out[g + 1] = stat(&xs, floors.x_m);
            let dw: Vec<f64> = sticks
                .iter()
                .filter(|s| s.start_index > 0 && s.breakaway_force_n.is_some())
                .map(|s| s.dwell_s)
                .collect();
            // While stuck the force ramps at Ki·e, with e the *quantized*
            // stick position: the dwell of a noise-free simulation moves in
            // steps of dwell·q/|x| as a parameter moves the stick across a
            // quantum, while the measured sticks land at spread positions
            // and average those steps out. That step, uniform over its
            // phase, is the simulation's own error: q/(|x|·sqrt 12) of it.
            let dwell_floor = match (out[g + 1], dw.is_empty()) {
                (Some(x), false) if x.value.abs() > floors.quantum_m => {
                    let mean = dw.iter().sum::<f64>() / dw.len() as f64;
                    let quant = mean * floors.quantum_m / (x.value.abs() * 12f64.sqrt());
                    floors.t_s().hypot(quant)
                }
                _ => floors.t_s(),
            };
            out[g + 2] = stat(&dw, dwell_floor);
            let fb: Vec<f64> = sticks.iter().filter_map(|s| s.breakaway_force_n).collect();
            out[g + 3] = stat(&fb, floors.f_n);
            let slips: Vec<_> = a
                .slips
                .iter()
                .filter(|s| s.from_side == side && in_half(s.start_s))
                .collect();
            // A slip's shape: the times at which it crosses fixed fractions
            // of its jump. Where the log times a departure well (the
            // parabola fit, at a fast rate) they are read from the
            // departure. Where it cannot (a slow log: the midpoint rule,
            // uncertain by Δt/sqrt 12, and moved a sample by the noise)
            // every such time would carry that error: then the others are
            // read from the midpoint crossing, interpolated while the mass
            // moves fast, and only that one from the departure.
            let mid = SLIP_FRACTIONS.len() / 2;
            let slow_log = floors.t_s() > floors.period_s;
            // Linear interpolation between samples Δt apart misses a
            // crossing by up to (Δt²/8)·|ẍ/ẋ|; for a half-sine slip of
            // duration T at the outer fractions (10 %, 90 %)
            // |ẍ/ẋ| = (π/T)·cot(acos 0.8) = (4/3)·π/T.
            let interpolation_s = {
                let mean_t =
                    slips.iter().map(|s| s.duration_s).sum::<f64>() / slips.len().max(1) as f64;
                let dt = floors.log_interval_s;
                dt * dt / 8.0 * std::f64::consts::PI / mean_t.max(dt) * 4.0 / 3.0
            };
            for k in 0..SLIP_FRACTIONS.len() {
                let from_mid = slow_log && k != mid;
                let v: Vec<f64> = if from_mid {
                    slips
                        .iter()
                        .filter(|s| s.fraction_times_s[k] != 0.0 && s.fraction_times_s[mid] != 0.0)
                        .map(|s| s.fraction_times_s[k] - s.fraction_times_s[mid])
                        .collect()
                } else {
                    slips
                        .iter()
                        .map(|s| s.fraction_times_s[k])
                        .filter(|&v| v > 0.0)
                        .collect()
                };
                let floor = if from_mid {
                    floors.period_s.max(interpolation_s)
                } else {
                    floors.t_s()
                };
                out[g + 4 + k] = stat(&v, floor);
            }
        }
    }
    out
}

/// Windows of the start-up transient's pointwise misfit: one RMS over the
/// whole transient lets a good stretch average a bad one away.
const TRANSIENT_WINDOWS: usize = 10;

/// The windows `[a, b)` of a start-up transient of `len` samples.
fn transient_windows(len: usize) -> impl Iterator<Item = (usize, usize)> {
    let k = TRANSIENT_WINDOWS.clamp(1, len.max(1));
    (0..k)
        .map(move |i| (i * len / k, ((i + 1) * len / k).max(i * len / k + 1)))
        .filter(move |(a, b)| *b <= len && a < b)
}

/// Residual of a missing feature (or a spurious one), in standard errors.
const MISSING_RESIDUAL: f64 = 10.0;
/// Cap of a single residual: keeps the cost finite whatever the model does.
const MAX_RESIDUAL: f64 = 1e3;

// ---------------------------------------------------------------------------
// The problem

/// Everything fixed during a fit.
struct Context<'a> {
    exp: &'a Experiment,
    /// Measured times from the start of the simulated window, relative.
    log_t: Vec<f64>,
    start: Start,
    measured: [Option<Feature>; N_FEATURES],
    split_s: f64,
    floors: Floors,
    analysis_opts: AnalysisOptions,
    /// Samples and x of the transient used for a pointwise misfit.
    transient: Option<(usize, Vec<f64>, f64)>,
    alpha: f64,
}

#[derive(Debug, Clone, Copy)]
enum Start {
    Known {
        x_m: f64,
        v_mps: f64,
    },
    Plateau {
        x_m: f64,
        u_n: f64,
        entered_from: Option<Direction>,
    },
}

impl Context<'_> {
    /// Simulates the model over the measured window, logged like the trace.
    fn simulated_trace(&self, model: &FrictionModel) -> Option<Trace> {
        self.simulated_trace_with(model, None)
    }

    /// [`Context::simulated_trace`] with sensor noise `noise[k]` added to
    /// logged sample k before it is quantized.
    fn simulated_trace_with(&self, model: &FrictionModel, noise: Option<&[f64]>) -> Option<Trace> {
        let dx = |k: usize| noise.map_or(0.0, |n| n[k]);
        let mut sim = match self.start {
            Start::Known { x_m, v_mps } => Simulator::from_state(model, self.exp, x_m, v_mps),
            Start::Plateau {
                x_m,
                u_n,
                entered_from,
            } => Simulator::at_rest(model, self.exp, x_m, u_n, entered_from),
        };
        let q = self.exp.quantization.position_m;
        let n = self.log_t.len();
        let mut t = Vec::with_capacity(n);
        let mut x = Vec::with_capacity(n);
        let mut u = Vec::with_capacity(n);
        let mut k = 0;
        let end = self.log_t[n - 1];
        let period = sim.period_s();
        let mut held = false;
        while k < n {
            if held {
                // Stuck: run the periods that hold the mass in the
                // simulator's tight loop, logging the held position.
                let left = ((end - sim.time_s()) / period).ceil().max(1.0) as u64;
                let xh = sim.state().x_m;
                let log_t = &self.log_t;
                sim.skip_stuck(left, &mut |p| {
                    while k < n && log_t[k] < p.t1_s {
                        t.push(log_t[k]);
                        x.push(quantize_nearest(q, xh + dx(k)));
                        u.push(p.u_n());
                        k += 1;
                    }
                });
                if k >= n {
                    break;
                }
            }
            let s = sim.step(&mut |_| {});
            held = s.stuck;
            let t_next = sim.time_s();
            let x_next = sim.state().x_m;
            while k < n && self.log_t[k] < t_next {
                // Linear between controller samples: the plant moves smoothly
                // within a period, while the force is held.
                let f = ((self.log_t[k] - s.t_s) / (t_next - s.t_s)).clamp(0.0, 1.0);
                let xi = s.x_m + f * (x_next - s.x_m);
                t.push(self.log_t[k]);
                x.push(quantize_nearest(q, xi + dx(k)));
                u.push(s.u_n);
                k += 1;
            }
            if !x_next.is_finite() || x_next.abs() > 1e3 || t_next > end + 1.0 {
                break;
            }
        }
        if t.len() < n {
            return None;
        }
        Trace::new(t, x, u).ok()
    }

    /// How much sensor noise moves the breakaway readings of `model`'s
    /// motion, per side `(Fs+, Fs-)`: the noisy readings less the clean
    /// ones, averaged over a few fixed noise draws of `sigma_m`. The fit
    /// compares a noisy measured trace with clean simulations, so this is a
    /// systematic error of the static levels that no statistic of the fit
    /// shows.
    fn reading_noise_bias(&self, model: &FrictionModel, sigma_m: f64) -> (f64, f64) {
        const DRAWS: u64 = 3;
        let readings = |a: &TraceAnalysis| (a.fs_plus_breakaway_n(), a.fs_minus_breakaway_n());
        let Some(clean) = self.simulated_trace(model) else {
            return (0.0, 0.0);
        };
        let (cp, cm) = readings(&analyze(&clean, &self.analysis_opts));
        let normal =
            rand_distr::Normal::new(0.0, sigma_m.max(f64::MIN_POSITIVE)).expect("sigma > 0");
        let (mut bp, mut bm, mut np, mut nm) = (0.0, 0.0, 0, 0);
        for draw in 0..DRAWS {
            let mut rng = ChaCha8Rng::seed_from_u64(0xB1A5 + draw);
            let noise: Vec<f64> = (0..self.log_t.len())
                .map(|_| rand_distr::Distribution::sample(&normal, &mut rng))
                .collect();
            let Some(tr) = self.simulated_trace_with(model, Some(&noise)) else {
                continue;
            };
            let (p, m) = readings(&analyze(&tr, &self.analysis_opts));
            if let (Some(p), Some(c)) = (p, cp) {
                bp += p - c;
                np += 1;
            }
            if let (Some(m), Some(c)) = (m, cm) {
                bm += m - c;
                nm += 1;
            }
        }
        (bp / np.max(1) as f64, bm / nm.max(1) as f64)
    }

    fn residuals(&self, model: &FrictionModel) -> Vec<f64> {
        let Some(tr) = self.simulated_trace(model) else {
            return vec![MISSING_RESIDUAL; N_FEATURES];
        };
        let a = analyze(&tr, &self.analysis_opts);
        let sim = features(&a, self.split_s, &self.floors);
        let mut r = Vec::with_capacity(N_FEATURES + 1);
        for (m, s) in self.measured.iter().zip(sim.iter()) {
            let v = match (m, s) {
                (Some(m), Some(s)) => (s.value - m.value) / m.sigma,
                (Some(_), None) | (None, Some(_)) => MISSING_RESIDUAL,
                (None, None) => 0.0,
            };
            r.push(if v.is_finite() {
                v.clamp(-MAX_RESIDUAL, MAX_RESIDUAL)
            } else {
                MAX_RESIDUAL
            });
        }
        if let Some((len, ref xm, sigma)) = self.transient {
            // The start-up transient from a known state, pointwise: the RMS
            // misfit of x over each of a few consecutive windows.
            for (a, b) in transient_windows(len) {
                let ms = tr.x_m()[a..b]
                    .iter()
                    .zip(&xm[a..b])
                    .map(|(p, q)| (p - q).powi(2))
                    .sum::<f64>()
                    / (b - a) as f64;
                let v = ms.sqrt() / sigma;
                r.push(if v.is_finite() {
                    v.min(MAX_RESIDUAL)
                } else {
                    MAX_RESIDUAL
                });
            }
        }
        r
    }
}

struct Run<'a> {
    ctx: &'a Context<'a>,
    spec: &'a Spec,
    evals: AtomicU64,
    budget: u64,
    best: Mutex<(f64, Vec<f64>)>,
    /// Every evaluated point, for the uncertainty.
    visited: Mutex<Vec<(f64, Vec<f64>)>>,
    control: &'a FitControl<'a>,
    shared_evals: &'a AtomicU64,
    shared_best: &'a Mutex<f64>,
    iterations: AtomicU64,
}

/// A distinct error tells the run's driver that the budget or the caller
/// stopped it; the best point so far is kept in `Run::best`.
#[derive(Debug, thiserror::Error)]
#[error("stopped")]
struct Stopped;

fn chi2(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// argmin takes its problem by value: a borrowed view of the run.
struct RunRef<'r, 'a>(&'r Run<'a>);

impl CostFunction for RunRef<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let this = self.0;
        this.cost_of(z)
    }
}

impl Run<'_> {
    fn cost_of(&self, z: &[f64]) -> std::result::Result<f64, argmin::core::Error> {
        let n = self.evals.fetch_add(1, Ordering::Relaxed);
        let in_init = n <= self.spec.params.len() as u64;
        if self.control.cancel.load(Ordering::Relaxed) || n >= self.budget {
            // argmin's initial simplex unwraps its costs: answer it with a
            // finite cost and stop only afterwards.
            if in_init {
                return Ok(MAX_RESIDUAL * MAX_RESIDUAL);
            }
            return Err(Stopped.into());
        }
        let cost = cost_at(self.ctx, self.spec, z, self.ctx.alpha);
        {
            let mut b = self.best.lock().unwrap_or_else(|e| e.into_inner());
            if cost < b.0 {
                *b = (cost, z.to_vec());
            }
        }
        self.visited
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((cost, z.to_vec()));
        let total = self.shared_evals.fetch_add(1, Ordering::Relaxed) + 1;
        let best = {
            let mut sb = self.shared_best.lock().unwrap_or_else(|e| e.into_inner());
            if cost < *sb {
                *sb = cost;
            }
            *sb
        };
        if total.is_multiple_of(16) {
            (self.control.progress)(&FitProgress {
                family: self.spec.family,
                evaluations: total,
                iterations: self.iterations.load(Ordering::Relaxed),
                best_cost: best,
            });
        }
        Ok(cost)
    }
}

struct RunResult {
    visited: Vec<(f64, Vec<f64>)>,
    cost: f64,
    z: Vec<f64>,
    evals: u64,
    iterations: u64,
    converged: bool,
}

/// `step` scales each parameter's own initial simplex step.
fn run_nelder_mead(run: &Run, z0: Vec<f64>, step: f64, tol: f64, max_iters: u64) -> RunResult {
    let mut simplex = vec![z0.clone()];
    for i in 0..z0.len() {
        let mut v = z0.clone();
        v[i] += step * run.spec.params[i].step;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(tol)
        .expect("tolerance is positive");
    let res = Executor::new(RunRef(run), solver)
        .configure(|s| s.max_iters(max_iters))
        .run();
    let (iters, converged) = match &res {
        Ok(r) => (
            r.state().get_iter(),
            matches!(
                r.state().get_termination_status(),
                TerminationStatus::Terminated(TerminationReason::SolverConverged)
            ),
        ),
        Err(_) => (0, false),
    };
    run.iterations.fetch_add(iters, Ordering::Relaxed);
    let (cost, z) = run.best.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let visited = std::mem::take(&mut *run.visited.lock().unwrap_or_else(|e| e.into_inner()));
    RunResult {
        visited,
        cost,
        z,
        evals: run.evals.load(Ordering::Relaxed),
        iterations: iters,
        converged,
    }
}

// ---------------------------------------------------------------------------
// The fit

/// The measured side of a fit: the analysis and the contexts of the coarse
/// and the full stage.
struct Prepared<'a> {
    coarse: Context<'a>,
    full: Context<'a>,
    measured: TraceAnalysis,
    notes: Vec<String>,
}

fn prepare<'a>(trace: &Trace, exp: &'a Experiment, options: &FitOptions) -> Result<Prepared<'a>> {
    if !matches!(exp.controller.law, Law::Pid) {
        return Err(Error::param(
            "controller.law",
            "pid (the fit reads a PID limit-cycle trace)",
            exp.controller.law.name(),
        ));
    }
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
    let q = exp.quantization.position_m;
    let analysis_opts = AnalysisOptions::for_quantum(q);
    let full = analyze(trace, &analysis_opts);

    // Where the simulation starts.
    let (start, i0, notes) = match exp.initial_state {
        Some(s) => (
            Start::Known {
                x_m: s.x_m,
                v_mps: s.v_mps,
            },
            0usize,
            vec!["simulation starts from the known initial state".to_string()],
        ),
        None => {
            let Some(p) = full.sticks.first() else {
                return Err(Error::InsufficientData(
                    "no stick plateau in the trace and no initial_state: nothing to start the simulation from".into(),
                ));
            };
            let entered = p.entered_from.or(Some(if p.x_m >= 0.0 {
                Direction::Positive
            } else {
                Direction::Negative
            }));
            (
                Start::Plateau { x_m: p.x_m, u_n: trace.u_n()[p.start_index], entered_from: entered },
                p.start_index,
                vec![format!(
                    "no initial state: simulation starts at rest on the first stick plateau (t = {:.3} s, x = {:.5} m), integrator recovered from the logged force",
                    trace.t_s()[p.start_index],
                    p.x_m
                )],
            )
        }
    };
    let t0 = trace.t_s()[i0];
    let window = Trace::new(
        trace.t_s()[i0..].iter().map(|t| t - t0).collect(),
        trace.x_m()[i0..].to_vec(),
        trace.u_n()[i0..].to_vec(),
    )
    .map_err(|_| {
        Error::InsufficientData("fewer than 3 samples after the first stick plateau".into())
    })?;
    let opts_fixed_noise = AnalysisOptions {
        noise_m: Some(full.noise_m),
        ..analysis_opts
    };
    let measured_a = analyze(&window, &opts_fixed_noise);
    if measured_a.sticks.len() < 2 {
        return Err(Error::InsufficientData(format!(
            "the trace has {} stick plateau(s) after its start: a fit needs the motion to stick at least twice",
            measured_a.sticks.len()
        )));
    }
    let floors = Floors {
        quantum_m: q,
        // The sampled, quantized controller moves stick positions by a
        // quantum or two and times by a controller period from one run to
        // the next: below that a misfit means nothing.
        x_m: (2.0 * q).max(full.noise_m).max(1e-6),
        period_s: exp.controller.implementation.period_s(),
        log_interval_s: full.log_interval_s,
        f_n: 2.0 * exp.quantization.force_n.max(1e-4)
            + 0.002
                * measured_a
                    .plus
                    .mean_breakaway_n
                    .abs()
                    .max(measured_a.minus.mean_breakaway_n.abs()),
    };
    let make_ctx = |horizon_s: f64| -> Context {
        let len = window
            .t_s()
            .iter()
            .take_while(|&&t| t <= horizon_s)
            .count()
            .max(3);
        let sub = Trace::new(
            window.t_s()[..len].to_vec(),
            window.x_m()[..len].to_vec(),
            window.u_n()[..len].to_vec(),
        )
        .expect("a prefix of a valid trace is valid");
        let a = analyze(&sub, &opts_fixed_noise);
        let split_s = 0.5 * sub.duration_s();
        let transient = match start {
            Start::Known { .. } => {
                let end_t = a.sticks.get(1).map_or(sub.duration_s(), |s| s.start_s);
                let n = sub.t_s().iter().take_while(|&&t| t <= end_t).count().max(2);
                Some((n, sub.x_m()[..n].to_vec(), 5.0 * floors.x_m))
            }
            Start::Plateau { .. } => None,
        };
        Context {
            exp,
            log_t: sub.t_s().to_vec(),
            start,
            measured: features(&a, split_s, &floors),
            split_s,
            floors: Floors { ..floors },
            analysis_opts: opts_fixed_noise,
            transient,
            alpha: options.alpha_mps,
        }
    };
    // Coarse stage on the first stretch of the trace (enough cycles for the
    // averages), refinement and uncertainty on all of it.
    let full_s = window.duration_s();
    // A transient from a known state is one story, not a cycle repeated:
    // a window that cut its last sticks would leave the coarse stage free
    // to move the levels their breakaways pin, and the refinement would
    // start from there.
    let coarse_s = if full_s > 1.5 * COARSE_WINDOW_S && !matches!(start, Start::Known { .. }) {
        measured_a
            .period_s
            .map_or(COARSE_WINDOW_S, |p| (6.0 * p).max(COARSE_WINDOW_S))
            .min(full_s)
    } else {
        full_s
    };
    let coarse = make_ctx(coarse_s);
    let ctx = make_ctx(full_s);
    Ok(Prepared {
        coarse,
        full: ctx,
        measured: measured_a,
        notes,
    })
}

/// The fit's cost on a whole trace, prepared once (the measured features,
/// the start on a plateau) and evaluated for any model: what one step of the
/// search costs, and how well, say, Table 4.11's parameters explain a lab's
/// trace.
pub struct Objective<'a> {
    prepared: Prepared<'a>,
}

impl<'a> Objective<'a> {
    pub fn new(trace: &Trace, exp: &'a Experiment, alpha_mps: f64) -> Result<Self> {
        let options = FitOptions {
            alpha_mps,
            ..FitOptions::default()
        };
        Ok(Objective {
            prepared: prepare(trace, exp, &options)?,
        })
    }

    /// Every residual of `model` (in standard errors), labelled: what a
    /// misfit consists of.
    pub fn residuals(&self, model: &FrictionModel) -> Vec<(String, f64)> {
        let r = self.prepared.full.residuals(model);
        r.into_iter()
            .enumerate()
            .map(|(i, v)| {
                let label = if i < N_FEATURES {
                    let g = i / PER_GROUP;
                    let side = if g < 2 { "x>0" } else { "x<0" };
                    let half = if g.is_multiple_of(2) { "early" } else { "late" };
                    let what = match i % PER_GROUP {
                        0 => "stick count".to_string(),
                        1 => "stick x".to_string(),
                        2 => "dwell".to_string(),
                        3 => "breakaway force".to_string(),
                        // From the departure, or at a slow log (but for
                        // the midpoint itself) from the midpoint crossing.
                        k => format!("slip {:.0} % time", 100.0 * SLIP_FRACTIONS[k - 4]),
                    };
                    format!("{side} {half} {what}")
                } else {
                    "start-up transient".to_string()
                };
                (label, v)
            })
            .collect()
    }

    /// The chi-square of `model` and the number of features it sums.
    pub fn chi2(&self, model: &FrictionModel) -> (f64, usize) {
        let full = &self.prepared.full;
        let r = full.residuals(model);
        let used = full.measured.iter().filter(|m| m.is_some()).count()
            + full
                .transient
                .as_ref()
                .map_or(0, |(len, _, _)| transient_windows(*len).count());
        (chi2(&r), used)
    }
}

/// The chi-square of a given model against a trace (the fit's cost on the
/// whole trace) and its degrees of freedom: how well, say, Table 4.11's
/// parameters explain a lab's trace.
pub fn evaluate(trace: &Trace, exp: &Experiment, model: &FrictionModel) -> Result<(f64, usize)> {
    Ok(Objective::new(trace, exp, model.alpha_mps())?.chi2(model))
}

/// Fits the slipping force (and, if asked, the static levels) to a PID
/// limit-cycle trace taken with `exp`.
pub fn fit(
    trace: &Trace,
    exp: &Experiment,
    options: &FitOptions,
    control: &FitControl,
) -> Result<FitReport> {
    let Prepared {
        coarse,
        full: ctx,
        measured: measured_a,
        mut notes,
    } = prepare(trace, exp, options)?;

    let families = options.family.families();
    let starts = options.starts.max(1);
    let jobs: Vec<(usize, Family, usize)> = families
        .iter()
        .enumerate()
        .flat_map(|(fi, &f)| (0..starts).map(move |s| (fi, f, s)))
        .collect();
    // Budget: the refinement of each family gets a share as large as a start.
    let per_run = (options.max_evaluations / (jobs.len() as u64 + families.len() as u64)).max(20);
    let shared_evals = AtomicU64::new(0);
    let shared_best = Mutex::new(f64::INFINITY);
    let specs: Vec<Spec> = families
        .iter()
        .map(|&f| spec_for(f, &options.static_levels, &measured_a, options.b_max_nspm))
        .collect();

    let balance = slip_balance(&measured_a);
    let run_one = |ctx: &Context, spec: &Spec, z0: Vec<f64>, step: f64, budget: u64| -> RunResult {
        let run = Run {
            ctx,
            spec,
            evals: AtomicU64::new(0),
            budget,
            best: Mutex::new((f64::INFINITY, z0.clone())),
            visited: Mutex::new(Vec::new()),
            control,
            shared_evals: &shared_evals,
            shared_best: &shared_best,
            iterations: AtomicU64::new(0),
        };
        run_nelder_mead(&run, z0, step, options.cost_tolerance, budget)
    };

    let scans: Vec<Vec<(f64, Vec<f64>)>> = specs
        .iter()
        .map(|spec| {
            let guess: Vec<f64> = spec.params.iter().map(|p| p.z(p.guess)).collect();
            let levels = calibrate_levels(&coarse, spec, guess, &measured_a, options.alpha_mps);
            valley_scan(&coarse, spec, &balance, &levels, options.alpha_mps)
        })
        .collect();
    let results: Vec<(usize, RunResult)> = jobs
        .par_iter()
        .map(|&(fi, _f, s)| {
            let spec = &specs[fi];
            let guess: Vec<f64> = spec.params.iter().map(|p| p.z(p.guess)).collect();
            let z0 = match scans[fi].get(s.wrapping_sub(1)) {
                Some((_, z)) if s > 0 => {
                    // A little jitter, so that no start sits on a grid point
                    // another family's or start's simplex also visits.
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        options.seed
                            ^ ((fi as u64) << 32)
                            ^ (s as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                    );
                    z.iter().map(|v| v + rng.gen_range(-0.05..0.05)).collect()
                }
                _ => guess,
            };
            let z0 = calibrate_levels(&coarse, spec, z0, &measured_a, options.alpha_mps);
            (fi, run_one(&coarse, spec, z0, 1.0, per_run))
        })
        .collect();
    if control.cancel.load(Ordering::Relaxed) {
        return Err(Error::Cancelled);
    }

    // Per family: refine the best start with a fresh, smaller simplex
    // (Nelder-Mead restarts escape a collapsed simplex).
    let candidates: Vec<Candidate> = specs
        .par_iter()
        .enumerate()
        .map(|(fi, spec)| {
            let mine: Vec<&RunResult> = results
                .iter()
                .filter(|(i, _)| *i == fi)
                .map(|(_, r)| r)
                .collect();
            let best = mine
                .iter()
                .min_by(|a, b| a.cost.total_cmp(&b.cost))
                .expect("at least one start");
            // The simplex runs, the valley scan, and two calibration
            // simulations per start and for the scan's levels.
            let calibrated = spec
                .params
                .iter()
                .any(|p| matches!(p.kind, Kind::FsPlus | Kind::FsMinus));
            let mut evals: u64 = mine.iter().map(|r| r.evals).sum::<u64>()
                + scans[fi].len() as u64
                + if calibrated {
                    2 * (mine.len() as u64 + 1)
                } else {
                    0
                };
            let mut iterations: u64 = mine.iter().map(|r| r.iterations).sum();
            let mut converged = mine.iter().all(|r| r.converged);
            // Stiction is the exponential family's v_o -> 0 limit: its best
            // start, carried over, is a start the exponential search may not
            // have found in its larger space.
            let mut z_start = best.z.clone();
            if spec.family == Family::Exponential {
                let nested = specs
                    .iter()
                    .position(|s| s.family == Family::Stiction)
                    .and_then(|si| {
                        results
                            .iter()
                            .filter(|(i, _)| *i == si)
                            .map(|(_, r)| r)
                            .min_by(|a, b| a.cost.total_cmp(&b.cost))
                            .map(|r| stiction_as_exponential(&specs[si], &r.z, spec))
                    });
                if let Some(z) = nested {
                    if cost_at(&coarse, spec, &z, options.alpha_mps) < best.cost {
                        z_start = z;
                    }
                }
            }
            let refined = run_one(&ctx, spec, z_start, 0.25, per_run);
            evals += refined.evals;
            iterations += refined.iterations;
            converged &= refined.converged;
            // The refinement starts at the coarse optimum and keeps its best point,
            // so its result is never worse on the full trace.
            let (cost, z) = (refined.cost, refined.z.clone());
            let (hess_evals, cand) =
                candidate(&ctx, spec, &z, cost, options.alpha_mps, &refined.visited);
            let mut cand = cand;
            cand.evaluations = evals + hess_evals;
            cand.iterations = iterations;
            cand.stop_reason = if converged {
                StopReason::Converged
            } else {
                StopReason::MaxEvaluations
            };
            cand
        })
        .collect();
    if control.cancel.load(Ordering::Relaxed) {
        return Err(Error::Cancelled);
    }
    let mut candidates = candidates;
    candidates.sort_by(|a, b| a.aic.total_cmp(&b.aic));
    // The chosen family gets profile intervals: along each parameter the
    // others are re-optimised, which follows the valleys of correlated
    // parameters (kinetic level against viscous slope, drop against its
    // velocity scale) that a slice across them misses.
    {
        let fi = families
            .iter()
            .position(|&f| f == candidates[0].family)
            .expect("a fitted family");
        let spec = &specs[fi];
        let c = &mut candidates[0];
        let internal: Vec<f64> = c
            .parameters
            .iter()
            .enumerate()
            .map(|(i, p)| spec.internal(&spec.params[i], p.value, &c.model))
            .collect();
        let z: Vec<f64> = spec
            .params
            .iter()
            .zip(&internal)
            .map(|(p, &v)| p.z(v))
            .collect();
        let threshold = c.cost + 3.84 * c.goodness.reduced_chi2.max(1.0);
        let (evals, edges) = profile(
            &ctx,
            spec,
            &z,
            threshold,
            options.alpha_mps,
            &balance,
            control,
        );
        c.evaluations += evals;
        for (i, (lo_z, hi_z)) in edges.into_iter().enumerate() {
            let p = &spec.params[i];
            let (a, b) = (
                spec.reported(p, p.value(lo_z), &c.model),
                spec.reported(p, p.value(hi_z), &c.model),
            );
            let est = &mut c.parameters[i];
            est.lower = est.lower.min(a.min(b));
            est.upper = est.upper.max(a.max(b));
            let (x, y) = (
                spec.reported(p, p.lo, &c.model),
                spec.reported(p, p.hi, &c.model),
            );
            let span = (est.upper - est.lower) / (x - y).abs().max(1e-300);
            if est.identifiable && (span >= 0.5 || lo_z <= -7.9 || hi_z >= 7.9) {
                est.identifiable = false;
                est.note = Some("the profile of the cost stays below the 95 % threshold far along this parameter: the trace does not pin it down".into());
            }
        }
    }
    // The static levels' intervals also carry what no chi-square of the
    // fit shows:
    // - the noise's systematic shift of the breakaway readings (see
    //   `reading_noise_bias`), with the noise read off the trace less its
    //   quantization part;
    // - the grain of a sampled breakaway: the rig breaks free at the first
    //   controller period whose (truncated) force exceeds the level, so a
    //   level anywhere within one period's ramp (Ki·|x|·T at the side's
    //   mean stick position) and one force quantum of it makes the same
    //   motion, and the cost is flat across that width.
    {
        let c = &mut candidates[0];
        let q = exp.quantization.position_m;
        let sigma = (measured_a.noise_m.powi(2) - q * q / 12.0).max(0.0).sqrt();
        if c.parameters.iter().any(|p| p.name.starts_with("fs_")) {
            let (bp, bm) = if sigma > 0.0 {
                c.evaluations += 4;
                ctx.reading_noise_bias(&c.model, sigma)
            } else {
                (0.0, 0.0)
            };
            let grain = |side: &crate::trace::SideStats| {
                exp.quantization.force_n
                    + exp.controller.gains.ki.abs()
                        * side.mean_x_m.abs()
                        * exp.controller.implementation.period_s()
            };
            for p in c.parameters.iter_mut() {
                // Sticks at x < 0 break away towards positive x.
                let b = match p.name.as_str() {
                    "fs_plus_n" => bp.abs().hypot(grain(&measured_a.minus)),
                    "fs_minus_n" => bm.abs().hypot(grain(&measured_a.plus)),
                    _ => continue,
                };
                p.lower -= b;
                p.upper += b;
            }
        }
    }
    let best = candidates[0].clone();
    if families.len() > 1 {
        notes.push(format!(
            "family chosen by AIC (chi2 + 2k): {}",
            candidates
                .iter()
                .map(|c| format!("{} {:.1}", c.family.name(), c.aic))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if measured_a.motion == crate::trace::Motion::LimitCycle && best.family == Family::Coulomb {
        notes.push("the trace cycles, which Coulomb friction cannot sustain (§4.3): treat this fit with suspicion".into());
    }
    let evaluations = candidates.iter().map(|c| c.evaluations).sum();
    let iterations = candidates.iter().map(|c| c.iterations).sum();
    let stop_reason = if candidates
        .iter()
        .all(|c| c.stop_reason == StopReason::Converged)
    {
        StopReason::Converged
    } else {
        StopReason::MaxEvaluations
    };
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
        analysis: measured_a,
        static_levels: options.static_levels,
        notes,
    })
}

/// The chi-square of `spec` at `z` on `ctx` (the cap if `z` makes no model).
fn cost_at(ctx: &Context, spec: &Spec, z: &[f64], alpha: f64) -> f64 {
    spec.model_from_values(&spec.values(z), alpha)
        .map(|m| chi2(&ctx.residuals(&m)))
        .ok()
        .filter(|c| c.is_finite())
        .unwrap_or(MAX_RESIDUAL * MAX_RESIDUAL)
}

/// A stiction point `z_s` as a point of the exponential family: the same
/// static levels and viscous slopes, the drop `Fs - F_o`, and a velocity
/// scale well below the slip speeds (the drop done within a few mm/s).
fn stiction_as_exponential(stiction: &Spec, z_s: &[f64], exponential: &Spec) -> Vec<f64> {
    let vals = stiction.values(z_s);
    let find = |k: Kind| {
        stiction
            .params
            .iter()
            .position(|p| p.kind == k)
            .map(|i| vals[i])
    };
    exponential
        .params
        .iter()
        .map(|p| {
            let v = match p.kind {
                Kind::FsPlus | Kind::FsMinus | Kind::B(_) => find(p.kind),
                Kind::DropFrac(d) => find(Kind::F0Frac(d)).map(|f| 1.0 - f),
                Kind::V0(_) => Some(3e-3),
                Kind::F0Frac(_) => None,
            };
            v.map_or(0.0, |v| p.z(v.clamp(p.lo.min(p.hi), p.lo.max(p.hi))))
        })
        .collect()
}

/// Moves the fitted static levels of start `z0` so that the simulation's
/// breakaway readings match the measured ones (two steps; a reading moves
/// one for one with its level). A reading sits above the level by the force
/// ramp over the departure's lag, which depends on the slipping curve (a
/// drop that opens slowly leaves slowly): started at the raw reading, the
/// levels begin that lag too high, and a simplex that has to move them and
/// the curve together rarely comes back.
fn calibrate_levels(
    ctx: &Context,
    spec: &Spec,
    mut z0: Vec<f64>,
    measured: &TraceAnalysis,
    alpha: f64,
) -> Vec<f64> {
    let fitted: Vec<(usize, Param)> = spec
        .params
        .iter()
        .enumerate()
        .filter(|(_, p)| matches!(p.kind, Kind::FsPlus | Kind::FsMinus))
        .map(|(i, p)| (i, *p))
        .collect();
    if fitted.is_empty() {
        return z0;
    }
    for _ in 0..2 {
        let Ok(model) = spec.model_from_values(&spec.values(&z0), alpha) else {
            return z0;
        };
        let Some(tr) = ctx.simulated_trace(&model) else {
            return z0;
        };
        let sim = analyze(&tr, &ctx.analysis_opts);
        for (i, p) in &fitted {
            let (m, s) = match p.kind {
                Kind::FsPlus => (measured.fs_plus_breakaway_n(), sim.fs_plus_breakaway_n()),
                _ => (measured.fs_minus_breakaway_n(), sim.fs_minus_breakaway_n()),
            };
            if let (Some(m), Some(s)) = (m, s) {
                z0[*i] = p.z_inside(p.value(z0[*i]) - (s - m));
            }
        }
    }
    z0
}

/// Per direction of motion (positive, negative): the mean slipping force
/// over the slips, as a magnitude, and their mean speed. A slip starts and
/// ends at rest, so its mean applied force is its mean friction: for a
/// linear curve `F_o + b·v̄` exactly. One equation for two unknowns, it
/// draws the valley along which the kinetic level and the viscous slope
/// trade off (over the narrow band of speeds a limit cycle reaches).
fn slip_balance(a: &TraceAnalysis) -> [Option<(f64, f64)>; 2] {
    let of = |from: Side| {
        let slips: Vec<_> = a
            .slips
            .iter()
            .filter(|s| s.from_side == from && s.duration_s > 0.0)
            .collect();
        if slips.is_empty() {
            return None;
        }
        let n = slips.len() as f64;
        let f = slips.iter().map(|s| s.mean_force_n.abs()).sum::<f64>() / n;
        let v = slips
            .iter()
            .map(|s| s.jump_m.abs() / s.duration_s)
            .sum::<f64>()
            / n;
        Some((f, v))
    };
    // Sticks at x < 0 break away towards positive x.
    [of(Side::Minus), of(Side::Plus)]
}

/// Viscous slopes (N·s/m) and velocity scales (m/s) of the valley scan.
const B_GRID: [f64; 6] = [0.3, 1.0, 2.0, 4.0, 8.0, 16.0];
const V0_GRID: [f64; 3] = [0.005, 0.02, 0.08];

/// A point of `spec` on the momentum-balance valley: the static levels at
/// `z_levels`'s, the viscous slopes `b` per direction, the velocity scale
/// `v0`, and each direction's slipping level where its slips' mean force
/// puts it (for the exponential family the high-speed level, `Fs - dF`).
fn valley_point(
    spec: &Spec,
    balance: &[Option<(f64, f64)>; 2],
    z_levels: &[f64],
    b: [f64; 2],
    v0: f64,
) -> Vec<f64> {
    let ix = |d: Direction| usize::from(d == Direction::Negative);
    let level = |d: Direction| balance[ix(d)].map(|(f, v)| (f - b[ix(d)] * v) / spec.fs_abs(d));
    spec.params
        .iter()
        .zip(z_levels)
        .map(|(p, &z)| match p.kind {
            Kind::FsPlus | Kind::FsMinus => z,
            Kind::B(d) => p.z_inside(b[ix(d)]),
            Kind::F0Frac(d) => level(d).map_or(p.z(p.guess), |l| p.z_inside(l)),
            Kind::DropFrac(d) => level(d).map_or(p.z(p.guess), |l| {
                // Over a slip the drop has not fully opened: the mean
                // friction is Fs - dF (1 - <e^(-v/v0)>) + b v̄, not Fs - dF + b v̄.
                let v_bar = balance[ix(d)].map_or(0.0, |(_, v)| v);
                let open = 1.0 - mean_exp_over_slip(v_bar, v0);
                p.z_inside((1.0 - l) / open.max(0.05))
            }),
            Kind::V0(_) => p.z_inside(v0),
        })
        .collect()
}

/// `<e^(-v/v0)>` over a slip whose speed rises and falls as a half sine
/// with mean `v_bar` (peak `π v̄ / 2`): how much of an exponential drop is
/// still closed, on average, while the mass slips.
fn mean_exp_over_slip(v_bar: f64, v0: f64) -> f64 {
    const N: usize = 32;
    let peak = 0.5 * std::f64::consts::PI * v_bar / v0.max(1e-12);
    (0..N)
        .map(|k| {
            let th = std::f64::consts::PI * (k as f64 + 0.5) / N as f64;
            (-peak * th.sin()).exp()
        })
        .sum::<f64>()
        / N as f64
}

/// Scans the momentum-balance valley on a grid of viscous slopes per
/// direction (and velocity scales, for the exponential family): each point
/// one evaluation on the coarse window. The cost of a limit cycle is rough
/// on the scale of a simplex step, so a simplex finds the valley's good
/// stretch only if it starts there; returns the points best first.
fn valley_scan(
    ctx: &Context,
    spec: &Spec,
    balance: &[Option<(f64, f64)>; 2],
    z_levels: &[f64],
    alpha: f64,
) -> Vec<(f64, Vec<f64>)> {
    if balance.iter().all(Option::is_none) {
        return Vec::new();
    }
    let has = |f: fn(&Kind) -> bool| spec.params.iter().any(|p| f(&p.kind));
    let v0s: &[f64] = if has(|k| matches!(k, Kind::V0(_))) {
        &V0_GRID
    } else {
        &V0_GRID[..1]
    };
    let mut grid = Vec::new();
    for &v0 in v0s {
        for &bp in &B_GRID {
            for &bm in &B_GRID {
                grid.push(valley_point(spec, balance, z_levels, [bp, bm], v0));
            }
        }
    }
    let mut scored: Vec<(f64, Vec<f64>)> = grid
        .into_par_iter()
        .map(|z| (cost_at(ctx, spec, &z, alpha), z))
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored
}

/// Profile-likelihood edges in z for every parameter: step outwards along
/// it, re-optimising the others with a short Nelder-Mead from the previous
/// step's optimum, until the profiled cost exceeds `threshold`.
fn profile(
    ctx: &Context,
    spec: &Spec,
    z: &[f64],
    threshold: f64,
    alpha: f64,
    balance: &[Option<(f64, f64)>; 2],
    control: &FitControl,
) -> (u64, Vec<(f64, f64)>) {
    const OFFSETS: [f64; 5] = [0.15, 0.4, 0.9, 1.9, 3.9];
    // Iterations of the inner search (about 1.5 evaluations each).
    const INNER_BUDGET: u64 = 20;
    let k = z.len();
    let evals = AtomicU64::new(0);
    let edge = |i: usize, dir: f64| -> f64 {
        // The others re-optimised: those of the same direction of motion.
        // A direction's level, drop, velocity scale and slope trade off
        // along its own slips; the other direction's hardly move with
        // them, and a short inner search spread over all of them would
        // re-optimise none (the exponential family has seven others).
        let free: Vec<usize> = (0..k)
            .filter(|&j| {
                j != i && spec.params[j].kind.direction() == spec.params[i].kind.direction()
            })
            .collect();
        let mut others: Vec<f64> = free.iter().map(|&j| z[j]).collect();
        let mut last = z[i];
        let (mut over, mut edge_z) = (0, None);
        for off in OFFSETS {
            if control.cancel.load(Ordering::Relaxed) {
                break;
            }
            let zi = z[i] + dir * off;
            let full = |o: &[f64]| -> Vec<f64> {
                let mut v = z.to_vec();
                v[i] = zi;
                for (&j, &oj) in free.iter().zip(o) {
                    v[j] = oj;
                }
                v
            };
            let cost_of_others = |o: &[f64]| -> f64 {
                evals.fetch_add(1, Ordering::Relaxed);
                cost_at(ctx, spec, &full(o), alpha)
            };
            // Start the others on the valley: moving a level (or a slope)
            // alone climbs straight out of it, and a short inner search
            // would not find its way back.
            if let Some(j) = valley_partner(spec, i) {
                if let Some(jo) = free.iter().position(|&f| f == j) {
                    others[jo] = follow_valley(spec, balance, z, j, &full(&others));
                }
            }
            let best = if free.is_empty() {
                cost_of_others(&others)
            } else {
                let (c, o) =
                    inner_nelder_mead(&cost_of_others, others.clone(), spec, &free, INNER_BUDGET);
                others = o;
                c
            };
            // The edge lies between the last accepted step and the first
            // one above the threshold after it: report that one, so the
            // interval is rounded outwards. One step above it is not yet the
            // edge: the simulated events make the cost rough on the scale
            // of a step, and a lone spike would cut a valley short.
            last = zi;
            if best > threshold {
                over += 1;
                edge_z.get_or_insert(zi);
                if over >= 2 {
                    break;
                }
            } else {
                over = 0;
                edge_z = None;
            }
        }
        edge_z.unwrap_or(last)
    };
    let edges: Vec<(f64, f64)> = (0..k)
        .into_par_iter()
        .map(|i| (edge(i, -1.0), edge(i, 1.0)))
        .collect();
    (evals.load(Ordering::Relaxed), edges)
}

/// The parameter that trades off against parameter `i` along the
/// momentum-balance valley: a direction's slipping level and its slope.
fn valley_partner(spec: &Spec, i: usize) -> Option<usize> {
    let d = match spec.params[i].kind {
        Kind::F0Frac(d) | Kind::DropFrac(d) | Kind::B(d) => d,
        _ => return None,
    };
    let is_level = |k: Kind| matches!(k, Kind::F0Frac(e) | Kind::DropFrac(e) if e == d);
    let is_slope = |k: Kind| matches!(k, Kind::B(e) if e == d);
    let want_slope = !matches!(spec.params[i].kind, Kind::B(_));
    spec.params.iter().position(|p| {
        if want_slope {
            is_slope(p.kind)
        } else {
            is_level(p.kind)
        }
    })
}

/// z of partner `j` that keeps `level + b·v̄` of the optimum `z_opt` at
/// the other values of `cur` (SI, per direction; the level is
/// the kinetic level of stiction or the high-speed level `Fs - dF` of the
/// exponential family). Unchanged if the trace has no slips that way.
fn follow_valley(
    spec: &Spec,
    balance: &[Option<(f64, f64)>; 2],
    z_opt: &[f64],
    j: usize,
    cur: &[f64],
) -> f64 {
    let d = match spec.params[j].kind {
        Kind::F0Frac(d) | Kind::DropFrac(d) | Kind::B(d) => d,
        _ => return cur[j],
    };
    let Some((_, v_bar)) = balance[usize::from(d == Direction::Negative)] else {
        return cur[j];
    };
    let fs = spec.fs_abs(d);
    // The mean slipping level over a slip: the kinetic level of stiction;
    // for the exponential family `Fs - dF·open`, with `open` the part of
    // the drop open on average while slipping (see `mean_exp_over_slip`).
    let combo = |z: &[f64]| -> (f64, f64, f64) {
        let (mut level, mut b, mut frac, mut v0) = (0.0, 0.0, None, None);
        for (p, &zp) in spec.params.iter().zip(z) {
            match p.kind {
                Kind::F0Frac(e) if e == d => level = fs * p.value(zp),
                Kind::DropFrac(e) if e == d => frac = Some(p.value(zp)),
                Kind::V0(e) if e == d => v0 = Some(p.value(zp)),
                Kind::B(e) if e == d => b = p.value(zp),
                _ => {}
            }
        }
        let open = v0.map_or(1.0, |v0| (1.0 - mean_exp_over_slip(v_bar, v0)).max(0.05));
        if let Some(f) = frac {
            level = fs * (1.0 - f * open);
        }
        (level, b, open)
    };
    let (l_opt, b_opt, _) = combo(z_opt);
    let target = l_opt + b_opt * v_bar;
    let (l_now, b_now, open_now) = combo(cur);
    let p = &spec.params[j];
    match p.kind {
        Kind::B(_) => p.z(((target - l_now) / v_bar.max(1e-9)).max(0.0)),
        Kind::F0Frac(_) => p.z((target - b_now * v_bar) / fs),
        Kind::DropFrac(_) => p.z((1.0 - (target - b_now * v_bar) / fs) / open_now),
        _ => cur[j],
    }
}

/// The profile's inner problem: argmin's Nelder-Mead over the other
/// parameters, with a small iteration budget.
struct Inner<'f>(&'f dyn Fn(&[f64]) -> f64);

impl CostFunction for Inner<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok((self.0)(x))
    }
}

fn inner_nelder_mead(
    f: &dyn Fn(&[f64]) -> f64,
    x0: Vec<f64>,
    spec: &Spec,
    free: &[usize],
    budget: u64,
) -> (f64, Vec<f64>) {
    let steps: Vec<f64> = free.iter().map(|&j| 0.3 * spec.params[j].step).collect();
    let mut simplex = vec![x0.clone()];
    for (j, st) in steps.iter().enumerate() {
        let mut v = x0.clone();
        v[j] += st;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(0.05)
        .expect("tolerance is positive");
    match Executor::new(Inner(f), solver)
        .configure(|s| s.max_iters(budget))
        .run()
    {
        Ok(r) => {
            let st = r.state();
            let x = st.get_best_param().cloned().unwrap_or(x0);
            (st.get_best_cost(), x)
        }
        Err(_) => (f(&x0), x0),
    }
}

/// Builds a candidate at `z`: model, goodness and uncertainties from a
/// finite-difference Hessian of the chi-square in the unconstrained
/// coordinates. Returns the evaluations it used.
fn candidate(
    ctx: &Context,
    spec: &Spec,
    z: &[f64],
    cost: f64,
    alpha: f64,
    visited: &[(f64, Vec<f64>)],
) -> (u64, Candidate) {
    let vals = spec.values(z);
    let model = spec
        .model_from_values(&vals, alpha)
        .expect("transform keeps parameters valid");
    let r = ctx.residuals(&model);
    let k = spec.params.len();
    let used = r
        .iter()
        .zip(ctx.measured.iter().map(Some).chain(std::iter::repeat(None)))
        .filter(|(_, m)| m.is_none_or(|m| m.is_some()))
        .count();
    let dof = used.saturating_sub(k).max(1);
    let mut evals = 1u64;

    // Goodness in physical units.
    let mut sq = [0.0f64; 3];
    let mut cnt = [0usize; 3];
    for (i, m) in ctx.measured.iter().enumerate() {
        if let Some(m) = m {
            let slot = match kind_of(i) {
                FeatureKind::Position => 0,
                FeatureKind::Dwell => 1,
                FeatureKind::Force => 2,
                _ => continue,
            };
            sq[slot] += (r[i] * m.sigma).powi(2);
            cnt[slot] += 1;
        }
    }
    let rms = |i: usize| {
        if cnt[i] > 0 {
            (sq[i] / cnt[i] as f64).sqrt()
        } else {
            0.0
        }
    };
    let goodness = Goodness {
        chi2: cost,
        dof,
        reduced_chi2: cost / dof as f64,
        rms_stick_position_m: rms(0),
        rms_dwell_s: rms(1),
        rms_breakaway_n: rms(2),
    };

    // Uncertainty. The sampled, quantized controller makes the cost rugged at
    // small scales (a stick that lands one controller period later moves a
    // feature by a step), so local curvature (a finite-difference Hessian)
    // is noise. Instead: every point the refinement visited whose cost is
    // within the 95 % threshold of the best (the Nelder-Mead simplex crawls
    // along the valley of correlated parameters, e.g. kinetic level against
    // viscous slope), widened by a profile check along each axis.
    let threshold = cost + 3.84 * goodness.reduced_chi2.max(1.0);
    let f = |zz: &[f64]| -> f64 { cost_at(ctx, spec, zz, alpha) };
    let mut z_lo = z.to_vec();
    let mut z_hi = z.to_vec();
    for (c, zz) in visited {
        if *c <= threshold {
            for i in 0..k {
                z_lo[i] = z_lo[i].min(zz[i]);
                z_hi[i] = z_hi[i].max(zz[i]);
            }
        }
    }
    let profile: Vec<(f64, f64)> = (0..k)
        .into_par_iter()
        .map(|i| {
            let edge = |dir: f64| -> f64 {
                let mut d = 0.0;
                let mut step = 0.05;
                // Walk out until the cost exceeds the threshold or the
                // transform saturates (|z| > 8: within 0.03 % of a bound).
                while (z[i] + dir * (d + step)).abs() <= 8.0 {
                    let mut zz = z.to_vec();
                    zz[i] += dir * (d + step);
                    if f(&zz) > threshold {
                        break;
                    }
                    d += step;
                    step *= 1.6;
                }
                z[i] + dir * d
            };
            (edge(-1.0), edge(1.0))
        })
        .collect();
    evals += (k * 16) as u64;
    let var_z: Vec<(f64, f64)> = (0..k)
        .map(|i| (z_lo[i].min(profile[i].0), z_hi[i].max(profile[i].1)))
        .collect();
    let mut parameters = Vec::with_capacity(k);
    for (i, p) in spec.params.iter().enumerate() {
        let (lo_z, hi_z) = var_z[i];
        let (a, b) = (
            spec.reported(p, p.value(lo_z), &model),
            spec.reported(p, p.value(hi_z), &model),
        );
        let (lower, upper) = if a <= b { (a, b) } else { (b, a) };
        let (blo, bhi) = {
            let (x, y) = (
                spec.reported(p, p.lo, &model),
                spec.reported(p, p.hi, &model),
            );
            if x <= y {
                (x, y)
            } else {
                (y, x)
            }
        };
        let span = (upper - lower) / (bhi - blo).max(1e-300);
        let mut identifiable = span < 0.5 && lo_z > -7.9 && hi_z < 7.9;
        let mut note = (!identifiable)
            .then(|| "the trace does not pin this parameter down (flat cost along it)".to_string());
        if let Kind::V0(d) = p.kind {
            // v0 shapes a drop that barely exists.
            let drop = (model.slip(d).df_n / model.static_level_n(d)).abs();
            if drop < 0.02 {
                identifiable = false;
                note = Some(format!(
                    "the drop is {:.1} % of the static level: its velocity scale cannot be seen",
                    drop * 100.0
                ));
            }
        }
        parameters.push(ParamEstimate {
            name: p.name.to_string(),
            value: spec.reported(p, vals[i], &model),
            lower,
            upper,
            identifiable,
            note,
        });
    }
    let aic = cost + 2.0 * k as f64;
    (
        evals,
        Candidate {
            family: spec.family,
            model,
            cost,
            aic,
            parameters,
            goodness,
            evaluations: 0,
            iterations: 0,
            stop_reason: StopReason::Converged,
        },
    )
}
