//! One evaluation of the cost: every shot simulated from its measured start,
//! aligned in time, and compared with the log sample by sample; plus the
//! breakaway readings against the static levels.
//!
//! A shot's breakaway instant is known to the log only to a sample (and the
//! controller's noise moves it further), so each simulated slip is slid
//! along the time axis to where it fits best (a few Gauss-Newton steps on
//! one variable, with its closed-form derivative, the simulated velocity).
//! What is left is the slip's shape and its rest position: what the
//! slipping force decides.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use crate::controller::{breakaway_threshold, quantize_nearest, Experiment, Rounding};
use crate::friction::{Direction, FrictionModel};
use crate::simulate::Simulator;

use super::shots::{ix, ControllerNoise, Measured, Shot, ShotStart};

/// A residual is capped here (in standard errors) so that a wild model's
/// cost stays finite: argmin's Nelder-Mead unwraps its costs.
pub(crate) const MAX_RESIDUAL: f64 = 1e3;

/// When an evaluation gives up part-way: the caller's cancel flag and, for
/// a search's evaluations, the fit's deadline. One evaluation of a long
/// trace simulates millions of controller periods, so the shot loop asks
/// every [`POLL_PERIODS`] periods, not only between evaluations.
#[derive(Clone, Copy)]
pub(crate) struct Stop<'a> {
    pub cancel: Option<&'a AtomicBool>,
    pub deadline: Option<Instant>,
}

impl Stop<'_> {
    /// An evaluation asked for by itself (`evaluate`, `chi2`): it runs to
    /// its end.
    pub(crate) const NEVER: Stop<'static> = Stop {
        cancel: None,
        deadline: None,
    };

    /// Whether the evaluation must stop now.
    pub(crate) fn now(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
            || self.deadline.is_some_and(|d| Instant::now() >= d)
    }
}

/// How many controller periods a shot simulates between two looks at its
/// [`Stop`]: a few hundred microseconds of simulation, against a look's
/// tens of nanoseconds.
pub(crate) const POLL_PERIODS: usize = 4096;

/// Which shots a cost sums.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Shots {
    All,
    /// Only the slips breaking away towards one direction, whose cost the
    /// other direction's slipping curve barely touches (and a start-up,
    /// which both curves shape).
    Breaking(Direction),
    /// Of [`Shots::Breaking`]'s slips every other one (a start-up always),
    /// where there are at least [`MIN_SAMPLED`] of them: what the search
    /// ranks its candidate starts on, at half the cost. A rank needs the
    /// shape the slips share, not each one.
    Sampled(Direction),
}

/// The fewest slips of one direction that [`Shots::Sampled`] halves.
pub(crate) const MIN_SAMPLED: usize = 12;

/// What the cost models but the trace cannot settle, as shifts per
/// direction (indexed by [`ix`]; N, towards the push): the cost at zero
/// shifts is the fit's, and the parameters' response to each shift is the
/// systematic part of their intervals.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Assumptions {
    /// On the controller's sum at breakaway: the mean edge of the output's
    /// quantum stands for an edge anywhere within it.
    pub sum_shift_n: [f64; 2],
    /// On the predicted breakaway reading: the logged force is a staircase
    /// sampled at the logger's own instants, and where its fitted ramp
    /// stands against the output depends on the quantizer and on the
    /// logger's phase against the controller's clock.
    pub reading_shift_n: [f64; 2],
    /// On where a breakaway starts (m, towards the slip): the mass stands
    /// anywhere within the quantum of the reading it is held at, and where
    /// decides when the controller's reading first ticks over and how far
    /// from the logged start the slip comes to rest.
    pub start_shift_m: [f64; 2],
    /// The output's exact quantum edge instead of its mean: see
    /// [`breakaway_sum`].
    pub exact_edge: bool,
}

impl Assumptions {
    /// The search's cost: smooth in the static levels.
    pub(crate) const NONE: Assumptions = Assumptions {
        sum_shift_n: [0.0; 2],
        reading_shift_n: [0.0; 2],
        start_shift_m: [0.0; 2],
        exact_edge: false,
    };
    /// The rig's physics, for a given model's cost: the same as the
    /// search's wherever each static level is the centre of its quantum.
    pub(crate) const PHYSICS: Assumptions = Assumptions {
        exact_edge: true,
        ..Assumptions::NONE
    };
}

/// The simulated path of one shot, sampled at the controller's periods from
/// the shot's start up to its horizon, or to where it comes to rest for
/// good: past its last sample it holds that state.
pub(crate) struct Path {
    period: f64,
    inv_period: f64,
    x: Vec<f64>,
    v: Vec<f64>,
    /// The path holds its start, at rest, up to this time (s)...
    still_to_s: f64,
    /// ...and its rest position, at rest, from this time on (infinite
    /// when it is still moving at its end): a misfit sums the samples
    /// outside the two against a constant, without interpolating.
    rest_from_s: f64,
}

impl Path {
    fn new(period: f64, x: Vec<f64>, v: Vec<f64>) -> Path {
        let (x0, xr) = (x[0], x[x.len() - 1]);
        let still = |j: &usize| x[*j] == x0 && v[*j] == 0.0;
        let still_to = (0..x.len()).take_while(still).last().unwrap_or(0);
        let rest_from_s = if v[v.len() - 1] == 0.0 {
            let k = (0..x.len())
                .rev()
                .take_while(|&j| x[j] == xr && v[j] == 0.0)
                .last()
                .unwrap_or(x.len() - 1);
            k as f64 * period
        } else {
            f64::INFINITY
        };
        Path {
            period,
            inv_period: 1.0 / period,
            still_to_s: still_to as f64 * period,
            rest_from_s,
            x,
            v,
        }
    }

    /// Position and velocity at time `s` after the start: cubic Hermite
    /// between periods (exact for the constant acceleration of a held force
    /// on a linear curve without viscosity, and within micrometres with it).
    #[inline]
    pub(crate) fn at(&self, s: f64) -> (f64, f64) {
        let (x, v, _) = self.at_with_acceleration(s);
        (x, v)
    }

    /// [`Path::at`] and the acceleration there: the cubic's second
    /// derivative.
    #[inline]
    fn at_with_acceleration(&self, s: f64) -> (f64, f64, f64) {
        if s <= 0.0 {
            return (self.x[0], 0.0, 0.0);
        }
        let f = s * self.inv_period;
        // Through i64, one truncating instruction where a float's
        // conversion to usize takes a dozen: f is positive here and far
        // below 2^63.
        let k = f as i64 as usize;
        if k + 1 >= self.x.len() {
            let last = self.x.len() - 1;
            return (self.x[last], self.v[last], 0.0);
        }
        let u = f - k as f64;
        // The cubic in u in Horner's form, x0 + u (c1 + u (c2 + u c3)): a
        // third of the Hermite basis's products, on the loop every
        // alignment runs over a slip's samples.
        let (x0, x1) = (self.x[k], self.x[k + 1]);
        let (hv0, hv1) = (self.period * self.v[k], self.period * self.v[k + 1]);
        let d = x1 - x0;
        let c2 = 3.0 * d - 2.0 * hv0 - hv1;
        let c3 = hv0 + hv1 - 2.0 * d;
        let x = x0 + u * (hv0 + u * (c2 + u * c3));
        let v = (hv0 + u * (2.0 * c2 + 3.0 * u * c3)) * self.inv_period;
        let a = (2.0 * c2 + 6.0 * u * c3) * self.inv_period * self.inv_period;
        (x, v, a)
    }

    /// First time the path crosses `level` going `dir`.
    fn crossing(&self, level: f64, dir: f64) -> Option<f64> {
        self.x.windows(2).enumerate().find_map(|(k, w)| {
            let (a, b) = (dir * (w[0] - level), dir * (w[1] - level));
            (a < 0.0 && b >= 0.0).then(|| (k as f64 + (-a) / (b - a)) * self.period)
        })
    }

    pub(crate) fn rest_x_m(&self) -> f64 {
        *self.x.last().expect("a path has its start")
    }
}

/// The force the controller applies, on average, in the period in which the
/// mass breaks away from rest at `x_m` towards `d`: see [`breakaway_sum`].
pub(crate) fn breakaway_force_n(
    model: &FrictionModel,
    exp: &Experiment,
    x_m: f64,
    d: Direction,
    assume: &Assumptions,
) -> f64 {
    breakaway_sum(model, exp, x_m, d, assume).1
}

/// `(controller sum, output)` of the breakaway period, each its mean over
/// where the ramp and the static level fall within the output's quantum.
///
/// The mass breaks away in the first period whose output passes Fs. The
/// sum climbs `step` a period, so it lands anywhere within one step past
/// the edge where the output first passes Fs: half a step on, on average.
/// That edge lies within a quantum of Fs: half a quantum above it under a
/// truncating output (which gives `sum - q / 2` on average), on it under a
/// rounding one. The exact edge is a staircase in Fs, flat over every
/// quantum, that no search can descend; its mean is off by at most half a
/// quantum, which a fit's Fs absorbs (0.1-0.2 % of the level). The sum sets
/// the integral the slip carries, and with it, through `Kp`, where the slip
/// comes to rest: taking Fs itself for the edge, as if the output were
/// exact, puts every rest `q / 2 Kp` too far (half a position quantum on
/// the validation rigs), a bias in every slip.
///
/// A given model's cost (`exact_edge`) takes the exact edge instead: the
/// rig breaks away at the same sum for every Fs within one output quantum,
/// and the mean edge is that exact edge only where Fs is the quantum's
/// centre. A fit ends with each fitted level at the centre of its quantum
/// (see `fit::snap_levels`), where the two agree.
fn breakaway_sum(
    model: &FrictionModel,
    exp: &Experiment,
    x_m: f64,
    d: Direction,
    assume: &Assumptions,
) -> (f64, f64) {
    let fs = model.static_level_n(d);
    let s = d.sign();
    let q = exp.quantization.force_n;
    let e = -quantize_nearest(exp.quantization.position_m, x_m);
    let step = (exp.controller.gains.ki * e * exp.controller.implementation.period_s()).abs();
    let edge = match exp.quantization.force_rounding {
        Rounding::Floor => fs + 0.5 * q,
        Rounding::Nearest => fs,
    };
    // The output: the first level past Fs (half a quantum on, on average)
    // while the ramp climbs less than a quantum a period, half a step on
    // when it climbs more.
    let shift = s * assume.sum_shift_n[ix(d)];
    if assume.exact_edge {
        let (threshold, level) = breakaway_threshold(q, exp.quantization.force_rounding, fs, s);
        return (
            threshold + s * 0.5 * step + shift,
            level + s * 0.5 * (step.max(q) - q) + shift,
        );
    }
    (
        edge + s * 0.5 * step + shift,
        fs + s * 0.5 * step.max(q) + shift,
    )
}

/// Where the shot's simulation starts (m): a breakaway at its logged
/// reading, moved by the assumed start shift.
fn shot_x_m(shot: &Shot, assume: &Assumptions) -> f64 {
    match shot.start {
        ShotStart::Breakaway { x_m, direction, .. } => {
            x_m + direction.sign() * assume.start_shift_m[ix(direction)]
        }
        ShotStart::Known => 0.0,
    }
}

/// Simulates one shot over `horizon_s` from its start; `None` where
/// `stop` said to stop first.
#[allow(clippy::too_many_arguments)]
pub(crate) fn simulate_shot(
    model: &FrictionModel,
    exp: &Experiment,
    shot: &Shot,
    horizon_s: f64,
    kick_n: f64,
    assume: &Assumptions,
    noise: &ControllerNoise,
    stop: &Stop,
) -> Option<Path> {
    if stop.now() {
        return None;
    }
    // The breakaway period's output, applied once the simulator is set.
    let mut breakaway = None;
    let mut sim = match shot.start {
        ShotStart::Breakaway {
            direction,
            entered_from,
            ..
        } => {
            let x_m = shot_x_m(shot, assume);
            let (sum, applied) = breakaway_sum(model, exp, x_m, direction, assume);
            breakaway = Some((direction, applied));
            let mut sim = Simulator::at_rest(model, exp, x_m, sum, entered_from);
            dither(&mut sim, noise);
            // The controller adds one period's integral before its output.
            let e = -sim.controller().reading_m(x_m);
            let u_rest =
                sum - exp.controller.gains.ki * e * exp.controller.implementation.period_s();
            sim.controller_mut().set_at_rest(x_m, u_rest);
            sim
        }
        ShotStart::Known => {
            let mut sim = Simulator::new(model, exp);
            dither(&mut sim, noise);
            sim
        }
    };
    let period = sim.period_s();
    let steps = ((horizon_s / period).ceil() as usize + 1).min(10_000_000);
    let mut x = Vec::with_capacity(steps + 1);
    let mut v = Vec::with_capacity(steps + 1);
    x.push(sim.state().x_m);
    v.push(sim.state().v_mps);
    if let Some((direction, applied)) = breakaway {
        // The period that breaks the mass free carries the kick the noise
        // in the controller's reading gave it; the periods after it carry
        // the smooth ramp, which was that far short of the level.
        sim.step_applying(|_| applied, &mut |_| {});
        x.push(sim.state().x_m);
        v.push(sim.state().v_mps);
        sim.controller_mut()
            .shift_integral_force(-direction.sign() * kick_n);
    }
    let mut next_look = x.len() + POLL_PERIODS;
    while x.len() <= steps {
        if x.len() >= next_look {
            if stop.now() {
                return None;
            }
            next_look = x.len() + POLL_PERIODS;
        }
        let held = sim.skip_stuck((steps + 1 - x.len()) as u64, &mut |_| {});
        if held > 0 {
            let (xs, vs) = (sim.state().x_m, sim.state().v_mps);
            for _ in 0..held {
                x.push(xs);
                v.push(vs);
            }
            continue;
        }
        // Come to rest with the force surely short of either level until
        // the horizon: the rest of the path is that rest, which only the
        // controller's state had to show.
        if sim.stays_stuck_for((steps + 1 - x.len()) as u64) {
            // At rest, the path ends here: past its end it holds its last
            // state. Held within the Karnopp band, it moves.
            let (xs, vs) = (sim.state().x_m, sim.state().v_mps);
            if vs != 0.0 {
                x.resize(steps + 1, xs);
                v.resize(steps + 1, vs);
            }
            break;
        }
        sim.step(&mut |_| {});
        x.push(sim.state().x_m);
        v.push(sim.state().v_mps);
    }
    Some(Path::new(period, x, v))
}

/// The shot's quantizers as the rig's noisy reading sees them on average.
fn dither(sim: &mut Simulator, noise: &ControllerNoise) {
    sim.controller_mut()
        .set_dither(noise.reading_m, noise.output_n)
        .expect("the measured noise is finite and not negative");
}

/// The time window a shot's breakaway may be slid over.
fn tau_bounds(m: &Measured, shot: &Shot) -> (f64, f64) {
    match shot.start {
        ShotStart::Known => (-0.05, 0.05),
        ShotStart::Breakaway { .. } => (m.t[shot.first], shot.mid_t_s),
    }
}

/// The sums of squares (m²) of a shot's still parts, its samples before
/// the simulated slip leaves (`..a`, against the start) and after it comes
/// to rest (`c..`, against the rest): kept from one slide to the next,
/// which moves `a` and `c` by a few samples, so that only those are
/// summed again. The still parts are most of a window.
struct Still {
    a: usize,
    c: usize,
    pre: f64,
    post: f64,
}

impl Still {
    /// Nothing summed: no sample before, none after.
    fn new(n: usize) -> Self {
        Still {
            a: 0,
            c: n,
            pre: 0.0,
            post: 0.0,
        }
    }

    /// The sums for the parts `..a` and `c..` of `x`.
    fn move_to(&mut self, x: &[f64], (x0, xr): (f64, f64), a: usize, c: usize) {
        let sq = |xs: &[f64], at: f64| xs.iter().map(|&xi| (xi - at) * (xi - at)).sum::<f64>();
        if a >= self.a {
            self.pre += sq(&x[self.a..a], x0);
        } else {
            self.pre -= sq(&x[a..self.a], x0);
        }
        if c <= self.c {
            self.post += sq(&x[c..self.c], xr);
        } else {
            self.post -= sq(&x[self.c..c], xr);
        }
        // An empty part sums to nothing, not to what the subtractions
        // left of their rounding.
        if a == 0 {
            self.pre = 0.0;
        }
        if c == x.len() {
            self.post = 0.0;
        }
        (self.a, self.c) = (a, c);
    }
}

/// Sum of squares (m²) of the shot's misfit with its breakaway at `tau`,
/// and the terms of the slide: `Σ r v` and `Σ (v² - r a)` (half the first
/// and second derivatives of the sum in `tau`), the second replaced by
/// Gauss-Newton's `Σ v²` where it is not positive; and the moving part's
/// bounds `(a, c)`.
///
/// Only the samples the simulated slip moves through are interpolated: the
/// window's stick before it and its rest after it (most of the window) are
/// constants, which add to the sum of squares ([`Still`]) and to neither
/// slope.
///
/// The moving samples' misfits (m) go to `r[a..c]`, one per sample of the
/// shot; [`fill_still`] writes the others for the slide kept.
#[inline]
fn misfit(
    m: &Measured,
    shot: &Shot,
    path: &Path,
    tau: f64,
    r: &mut [f64],
    still: &mut Still,
) -> (f64, f64, f64, (usize, usize)) {
    let t = &m.t[shot.first..shot.last];
    let x = &m.x[shot.first..shot.last];
    let a = t.partition_point(|&ti| ti - tau <= path.still_to_s);
    let c = a + t[a..].partition_point(|&ti| ti - tau < path.rest_from_s);
    still.move_to(x, (path.x[0], path.rest_x_m()), a, c);
    let mut sse = still.pre + still.post;
    let (mut g, mut h, mut ra) = (0.0, 0.0, 0.0);
    for ((ri, &ti), &xi) in r[a..c].iter_mut().zip(&t[a..c]).zip(&x[a..c]) {
        let (xs, vs, acc) = path.at_with_acceleration(ti - tau);
        let e = xi - xs;
        *ri = e;
        sse += e * e;
        g += e * vs;
        h += vs * vs;
        ra += e * acc;
    }
    (sse, g, if h - ra > 0.0 { h - ra } else { h }, (a, c))
}

/// The still parts' misfits (m), outside the moving part `(a, c)` that
/// [`misfit`] wrote.
fn fill_still(m: &Measured, shot: &Shot, path: &Path, (a, c): (usize, usize), r: &mut [f64]) {
    let x = &m.x[shot.first..shot.last];
    let (x0, xr) = (path.x[0], path.rest_x_m());
    for (ri, &xi) in r[..a].iter_mut().zip(&x[..a]) {
        *ri = xi - x0;
    }
    for (ri, &xi) in r[c..].iter_mut().zip(&x[c..]) {
        *ri = xi - xr;
    }
}

/// The slide that fits the shot best, and each sample's misfit there (m).
pub(crate) fn align(m: &Measured, shot: &Shot, path: &Path) -> (f64, Vec<f64>) {
    let (lo, hi) = tau_bounds(m, shot);
    let tau0 = match shot.start {
        ShotStart::Known => 0.0,
        ShotStart::Breakaway { .. } => {
            // Towards the first slip's midpoint: a shot that runs on
            // through a short stop may come to rest on the far side.
            let dir = (shot.mid_x_m - path.x[0]).signum();
            let s_mid = path
                .crossing(shot.mid_x_m, dir)
                .or_else(|| path.crossing(0.5 * (path.x[0] + path.rest_x_m()), dir))
                .unwrap_or(shot.mid_t_s - shot.departure_s);
            shot.mid_t_s - s_mid
        }
    };
    let mut tau = tau0.clamp(lo, hi);
    let n = shot.last - shot.first;
    let (mut best, mut trial) = (vec![0.0; n], vec![0.0; n]);
    let mut still = Still::new(n);
    let (mut sse, mut g, mut h, mut moving) = misfit(m, shot, path, tau, &mut best, &mut still);
    for _ in 0..8 {
        if h <= 0.0 {
            break;
        }
        // r = x - X(t - tau): dr/dtau = V(t - tau).
        let mut step = -g / h;
        // A step that would not count as a move needs no evaluation to
        // be refused.
        if (tau + step).clamp(lo, hi) - tau == 0.0 || step.abs() <= 1e-7 {
            break;
        }
        let mut accepted = false;
        for _ in 0..4 {
            let next = (tau + step).clamp(lo, hi);
            let (s2, g2, h2, at) = misfit(m, shot, path, next, &mut trial, &mut still);
            if s2 <= sse {
                let moved = (next - tau).abs();
                (tau, sse, g, h, moving) = (next, s2, g2, h2, at);
                std::mem::swap(&mut best, &mut trial);
                accepted = moved > 1e-7;
                break;
            }
            step *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    fill_still(m, shot, path, moving, &mut best);
    (tau, best)
}

/// Horizon a shot's simulation must cover: the window's end seen from the
/// earliest breakaway allowed.
fn horizon_s(m: &Measured, shot: &Shot) -> f64 {
    let (lo, _) = tau_bounds(m, shot);
    m.t[shot.last - 1] - lo + 0.01
}

/// Everything the cost compares, for one model.
pub(crate) struct ShotFit {
    pub tau_s: f64,
    pub path: Path,
    /// Each logged sample of the shot less the aligned path there (m).
    pub misfit_m: Vec<f64>,
}

pub(crate) fn fit_shot(
    m: &Measured,
    exp: &Experiment,
    model: &FrictionModel,
    shot: &Shot,
    assume: &Assumptions,
    stop: &Stop,
) -> Option<ShotFit> {
    let kick = shot
        .direction()
        .and_then(|d| m.readings[ix(d)].as_ref())
        .map_or(0.0, |r| r.bias_n);
    let horizon = horizon_s(m, shot);
    let path = simulate_shot(model, exp, shot, horizon, kick, assume, &m.noise, stop)?;
    let (tau_s, misfit_m) = align(m, shot, &path);
    Some(ShotFit {
        tau_s,
        path,
        misfit_m,
    })
}

/// [`fit_shot`] of each of `shots`, in their order; `None` where `stop`
/// stopped one. The shots are independent, so they share the cores: a
/// search's chain of evaluations otherwise leaves one idle wherever it
/// runs alone (the last direction of the last family). Each shot's fit is
/// the same wherever it runs, and they are combined in order after.
pub(crate) fn fit_shots(
    m: &Measured,
    exp: &Experiment,
    model: &FrictionModel,
    shots: &[&Shot],
    assume: &Assumptions,
    stop: &Stop,
) -> Option<Vec<ShotFit>> {
    shots
        .par_iter()
        .with_min_len(SHOTS_PER_TASK)
        .map(|s| fit_shot(m, exp, model, s, assume, stop))
        .collect()
}

/// The fewest shots a task of [`fit_shots`] takes: a slip's simulation is
/// some ten microseconds, a task's hand-over under a microsecond.
const SHOTS_PER_TASK: usize = 2;

/// Pushes the shot's residuals (in standard errors), whitened against the
/// two errors that a whole part of the shot shares: the start's (its
/// plateau's median stands for where the mass was, so the simulated motion
/// and rest are offset by its error) and the logged rest's own. Counted
/// sample by sample, such an offset weighs as often as the part has
/// samples, where it is one draw. The residuals are `W r` with `WᵀW` the
/// inverse of the samples' covariance (`σ² I` plus each shared offset's
/// variance over its part): their sum of squares is the generalized least
/// squares', their number the samples'.
pub(crate) fn shot_residuals(m: &Measured, shot: &Shot, f: &ShotFit, out: &mut Vec<f64>) {
    let inv = 1.0 / m.sigma_x_m;
    let from = out.len();
    out.extend(f.misfit_m.iter().map(|r| r * inv));
    let r = &mut out[from..];
    let var = m.sigma_x_m * m.sigma_x_m;
    let (_, motion, rest) = shot.parts();
    whiten(
        r,
        motion,
        shot.start_var_m2 / var,
        rest,
        shot.rest_var_m2 / var,
    );
    for v in r.iter_mut() {
        *v = v.clamp(-MAX_RESIDUAL, MAX_RESIDUAL);
    }
}

/// `r ← W r` for the covariance `I + α g gᵀ + β h hᵀ` (in units of the
/// samples' variance), `g` the indicator of `r[g0..]` and `h` of `r[h0..]`
/// (`g0 ≤ h0`): `W = W₂ W₁`, `W₁ = (I + α g gᵀ)^(-1/2) = I - c₁ g gᵀ` and
/// `W₂ = (I + β u uᵀ)^(-1/2)` with `u = W₁ h`, each a rank-one update.
fn whiten(r: &mut [f64], g0: usize, alpha: f64, h0: usize, beta: f64) {
    let n = r.len();
    let (ng, nh) = ((n - g0) as f64, (n - h0) as f64);
    let c1 = if alpha > 0.0 && ng > 0.0 {
        (1.0 - 1.0 / (1.0 + alpha * ng).sqrt()) / ng
    } else {
        0.0
    };
    if c1 > 0.0 {
        let s: f64 = r[g0..].iter().sum();
        for v in &mut r[g0..] {
            *v -= c1 * s;
        }
    }
    if !(beta > 0.0 && nh > 0.0) {
        return;
    }
    // u = h - c1 nh g: -c1 nh over [g0, h0), 1 - c1 nh over [h0, n).
    let (u_mid, u_rest) = (-c1 * nh, 1.0 - c1 * nh);
    // Positive: u_rest = 1 - c1 nh ≥ 1 - c1 ng = 1/√(1 + α ng).
    let uu = (h0 - g0) as f64 * u_mid * u_mid + nh * u_rest * u_rest;
    let c2 = (1.0 - 1.0 / (1.0 + beta * uu).sqrt()) / uu;
    let ur = u_mid * r[g0..h0].iter().sum::<f64>() + u_rest * r[h0..].iter().sum::<f64>();
    for v in &mut r[g0..h0] {
        *v -= c2 * u_mid * ur;
    }
    for v in &mut r[h0..] {
        *v -= c2 * u_rest * ur;
    }
}

/// Per direction: the sum of (logged force at the aligned breakaway minus
/// the force the model breaks away at) and the number of shots.
pub(crate) type ReadingSums = [(f64, usize); 2];

fn add_reading(
    sums: &mut ReadingSums,
    m: &Measured,
    exp: &Experiment,
    model: &FrictionModel,
    shot: &Shot,
    tau: f64,
    assume: &Assumptions,
) {
    if let (ShotStart::Breakaway { x_m, direction, .. }, Some(u)) = (shot.start, shot.force_at(tau))
    {
        let bias = m.readings[ix(direction)].as_ref().map_or(0.0, |r| r.bias_n);
        let s = &mut sums[ix(direction)];
        let k = ix(direction);
        let predicted = breakaway_force_n(model, exp, x_m, direction, assume)
            + direction.sign() * assume.reading_shift_n[k];
        s.0 += u - (predicted - direction.sign() * bias);
        s.1 += 1;
    }
}

/// The breakaway readings' residual of direction `d` (in standard errors):
/// their mean against the force at which the model breaks away. Each
/// reading is the logged force at the instant the aligned simulation breaks
/// away, so a creeping breakaway is read where its shape says it began,
/// not where the log first shows motion.
pub(crate) fn reading_residual(m: &Measured, sums: &ReadingSums, d: Direction) -> Option<f64> {
    reading_residual_of(m, sums, d, 1.0)
}

/// [`reading_residual`] of a mean over `share` of the shots its standard
/// error is for: a mean of fewer readings scatters more.
fn reading_residual_of(m: &Measured, sums: &ReadingSums, d: Direction, share: f64) -> Option<f64> {
    let r = m.readings[ix(d)].as_ref()?;
    let (sum, n) = sums[ix(d)];
    let stderr = r.stderr_n / share.sqrt();
    (n > 0).then(|| ((sum / n as f64) / stderr).clamp(-MAX_RESIDUAL, MAX_RESIDUAL))
}

/// Whether `which` takes `shot`.
fn takes(which: Shots, shot: &Shot) -> bool {
    match (which, shot.direction()) {
        (Shots::All, _) => true,
        (Shots::Breaking(d) | Shots::Sampled(d), Some(s)) => d == s,
        // A start-up may hunt across zero before its first stick: both
        // curves shape it.
        (Shots::Breaking(_) | Shots::Sampled(_), None) => true,
    }
}

/// Whether `which` takes the `k`-th of the slips [`takes`] takes (a
/// start-up aside), of `n` such slips in all.
fn samples_of(which: Shots, k: usize, n: usize) -> bool {
    !matches!(which, Shots::Sampled(_)) || n < MIN_SAMPLED || k.is_multiple_of(2)
}

/// All residuals of `model` for the shots selected; `None` where `stop`
/// said to stop first.
pub(crate) fn residuals(
    m: &Measured,
    exp: &Experiment,
    model: &FrictionModel,
    which: Shots,
    stop: &Stop,
) -> Option<Vec<f64>> {
    residuals_assuming(m, exp, model, which, &Assumptions::NONE, stop)
}

/// [`residuals`] under shifted [`Assumptions`].
pub(crate) fn residuals_assuming(
    m: &Measured,
    exp: &Experiment,
    model: &FrictionModel,
    which: Shots,
    assume: &Assumptions,
    stop: &Stop,
) -> Option<Vec<f64>> {
    // Only a sampled cost needs the count; every other takes all it takes.
    let slips = if matches!(which, Shots::Sampled(_)) {
        m.shots
            .iter()
            .filter(|s| s.direction().is_some() && takes(which, s))
            .count()
    } else {
        0
    };
    let (mut chosen, mut k, mut taken) = (Vec::new(), 0, 0);
    for shot in m.shots.iter().filter(|s| takes(which, s)) {
        if shot.direction().is_some() {
            k += 1;
            if !samples_of(which, k - 1, slips) {
                continue;
            }
            taken += 1;
        }
        chosen.push(shot);
    }
    let fits = fit_shots(m, exp, model, &chosen, assume, stop)?;
    let mut out = Vec::with_capacity(m.x.len().min(1 << 20));
    let mut sums: ReadingSums = [(0.0, 0); 2];
    for (shot, f) in chosen.iter().zip(&fits) {
        shot_residuals(m, shot, f, &mut out);
        add_reading(&mut sums, m, exp, model, shot, f.tau_s, assume);
    }
    let share = if slips > 0 {
        taken as f64 / slips as f64
    } else {
        1.0
    };
    for d in [Direction::Positive, Direction::Negative] {
        out.extend(reading_residual_of(m, &sums, d, share));
    }
    Some(out)
}

/// Every shot's fit and the readings' residuals: what an evaluation
/// reports, part by part.
pub(crate) fn pass(
    m: &Measured,
    exp: &Experiment,
    model: &FrictionModel,
    assume: &Assumptions,
    stop: &Stop,
) -> Option<(Vec<ShotFit>, [Option<f64>; 2])> {
    let mut sums: ReadingSums = [(0.0, 0); 2];
    let shots: Vec<&Shot> = m.shots.iter().collect();
    let fits = fit_shots(m, exp, model, &shots, assume, stop)?;
    for (shot, f) in shots.iter().zip(&fits) {
        add_reading(&mut sums, m, exp, model, shot, f.tau_s, assume);
    }
    let r = [Direction::Positive, Direction::Negative].map(|d| reading_residual(m, &sums, d));
    Some((fits, r))
}

/// The residual count of each cluster of [`residuals`] with `Shots::All`,
/// in order: one per shot, then one per breakaway reading.
pub(crate) fn clusters(m: &Measured, r_len: usize) -> Vec<usize> {
    let mut c: Vec<usize> = m.shots.iter().map(|s| s.last - s.first).collect();
    let shots: usize = c.iter().sum();
    c.extend(std::iter::repeat_n(1, r_len.saturating_sub(shots)));
    c
}

/// The blocks the misfit's scale is read over ([`overdispersion`]), in
/// residual counts: each shot's start plateau, each half of its motion and
/// its rest, then the readings one by one. Not whole shots: the whitened
/// residuals ([`shot_residuals`]) of a slip sum to what its start's quantum
/// leaves, so a whole shot's sum no longer shows a misfit that runs
/// through the slip, and a misfit of its shape (behind the log early on,
/// ahead of it later, as the stiction cycle's slips under the controller's
/// noise are) cancels in it but not over each half.
pub(crate) fn misfit_blocks(m: &Measured, r_len: usize) -> Vec<usize> {
    let mut c = Vec::new();
    for s in &m.shots {
        let (n, motion, rest) = s.parts();
        let mid = motion + (rest - motion) / 2;
        for part in [motion, mid - motion, rest - mid, n - rest] {
            if part > 0 {
                c.push(part);
            }
        }
    }
    let shots: usize = c.iter().sum();
    c.extend(std::iter::repeat_n(1, r_len.saturating_sub(shots)));
    c
}

/// Overdispersion of residuals `r` over `clusters`: the mean square of each
/// cluster's sum per residual (1 for independent residuals of unit
/// variance; up to a cluster's size for a misfit that runs through it).
pub(crate) fn overdispersion(r: &[f64], clusters: &[usize]) -> f64 {
    let mut at = 0;
    let mut s = 0.0;
    for &n in clusters {
        let sum: f64 = r[at..(at + n).min(r.len())].iter().sum();
        s += sum * sum;
        at += n;
    }
    s / r.len().max(1) as f64
}

pub(crate) fn sum_sq(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Experiment;

    #[test]
    fn the_breakaway_period_applies_the_first_output_beyond_the_level() {
        let exp = Experiment::table_4_10();
        let m = FrictionModel::stiction(1.744, -1.439, 1.2, -1.0, 2.0, 3.0, 0.0).unwrap();
        let q = exp.quantization.force_n;
        let up = breakaway_force_n(&m, &exp, -0.004, Direction::Positive, &Assumptions::NONE);
        assert!(up > 1.744 && up <= 1.744 + q + 1e-12, "{up}");
        let down = breakaway_force_n(&m, &exp, 0.004, Direction::Negative, &Assumptions::NONE);
        assert!(down < -1.439 && down >= -1.439 - q - 1e-12, "{down}");
    }

    /// A slip towards +x from rest at -5 mm.
    fn breakaway_shot() -> Shot {
        Shot {
            start: ShotStart::Breakaway {
                x_m: -0.005,
                direction: Direction::Positive,
                entered_from: Some(Direction::Negative),
            },
            first: 0,
            last: 2,
            mid_t_s: 0.1,
            mid_x_m: 0.0,
            rest_x_m: 0.005,
            departure_s: 0.0,
            force_ramp: None,
            force_noise_n: 0.0,
            force_noise_robust_n: 0.0,
            moving_from: 1,
            rest_from: 2,
            start_var_m2: 0.0,
            rest_var_m2: 0.0,
        }
    }

    #[test]
    fn a_shot_breaks_away_at_once_and_comes_to_rest() {
        let exp = Experiment::table_4_10().with_initial_state(None).unwrap();
        let m = FrictionModel::stiction(1.744, -1.439, 1.2, -1.0, 2.0, 3.0, 0.0).unwrap();
        let shot = breakaway_shot();
        let p = simulate_shot(
            &m,
            &exp,
            &shot,
            3.0,
            0.0,
            &Assumptions::NONE,
            &ControllerNoise::default(),
            &Stop::NEVER,
        )
        .expect("nothing stops it");
        // Moving within the first two periods: the start force is beyond Fs+.
        assert!(p.x[2] > -0.005, "{:?}", &p.x[..3]);
        assert!(p.rest_x_m() > -0.004, "rest at {}", p.rest_x_m());
        assert!(p.v[2..].contains(&0.0), "comes to rest");
        let (x, v) = p.at(0.0123);
        assert!(x > -0.005 && v > 0.0);
    }

    #[test]
    fn a_start_shift_moves_the_slips_of_its_direction_towards_the_slip() {
        let exp = Experiment::table_4_10().with_initial_state(None).unwrap();
        let m = FrictionModel::stiction(1.744, -1.439, 1.2, -1.0, 2.0, 3.0, 0.0).unwrap();
        let q = exp.quantization.position_m;
        let shot = breakaway_shot();
        let from = |shot: &Shot, assume: &Assumptions| {
            simulate_shot(
                &m,
                &exp,
                shot,
                3.0,
                0.0,
                assume,
                &ControllerNoise::default(),
                &Stop::NEVER,
            )
            .expect("nothing stops it")
        };
        let run = |assume: &Assumptions| from(&shot, assume);
        let at_reading = run(&Assumptions::NONE);
        let mut towards = Assumptions::NONE;
        towards.start_shift_m[ix(Direction::Positive)] = 0.3 * q;
        let shifted = run(&towards);
        assert!((shifted.x[0] - (at_reading.x[0] + 0.3 * q)).abs() < 1e-15);
        // The same reading and the same force, a third of a quantum on: the
        // reading ticks over sooner, and the slip comes to rest elsewhere.
        assert!(
            (shifted.rest_x_m() - at_reading.rest_x_m()).abs() > 1e-3 * q,
            "{} {}",
            shifted.rest_x_m(),
            at_reading.rest_x_m()
        );
        let mut other = Assumptions::NONE;
        other.start_shift_m[ix(Direction::Negative)] = 0.3 * q;
        let untouched = run(&other);
        assert_eq!(untouched.x, at_reading.x);
        // A slip towards -x from +5 mm starts a third of a quantum further
        // down under the same shift.
        let down = Shot {
            start: ShotStart::Breakaway {
                x_m: 0.005,
                direction: Direction::Negative,
                entered_from: Some(Direction::Positive),
            },
            mid_x_m: 0.0,
            rest_x_m: -0.005,
            ..shot
        };
        let start = |assume: &Assumptions| from(&down, assume).x[0];
        assert!((start(&other) - (start(&Assumptions::NONE) - 0.3 * q)).abs() < 1e-15);
    }

    #[test]
    fn a_shot_stops_part_way_when_its_stop_says_so() {
        let exp = Experiment::table_4_10().with_initial_state(None).unwrap();
        let m = FrictionModel::stiction(1.744, -1.439, 1.2, -1.0, 2.0, 3.0, 0.0).unwrap();
        let shot = breakaway_shot();
        let run = |horizon_s: f64, stop: &Stop| {
            simulate_shot(
                &m,
                &exp,
                &shot,
                horizon_s,
                0.0,
                &Assumptions::NONE,
                &ControllerNoise::default(),
                stop,
            )
        };
        // The rig limit-cycles under its PID: a long shot slips again and
        // again, and is simulated period by period to its horizon.
        let p = run(60.0, &Stop::NEVER).expect("nothing stops it");
        let slips =
            p.v.windows(2)
                .filter(|w| w[0] == 0.0 && w[1] != 0.0)
                .count();
        assert!(slips >= 3, "{slips} slips in 60 s");
        let cancel = AtomicBool::new(true);
        let cancelled = Stop {
            cancel: Some(&cancel),
            deadline: None,
        };
        assert!(run(60.0, &cancelled).is_none(), "cancelled before it began");
        // A deadline that passes during a shot of millions of periods stops
        // it there: the look at its start passed, a later one did not.
        let soon = Stop {
            cancel: None,
            deadline: Some(Instant::now() + std::time::Duration::from_millis(1)),
        };
        assert!(run(1e5, &soon).is_none(), "stopped part-way");
    }

    #[test]
    fn the_path_between_periods_is_the_hermite_cubic() {
        // Sampled from a cubic motion with its exact speeds, the
        // interpolant is that cubic, its speed and its acceleration.
        let (h, n) = (0.005, 40);
        let x = |s: f64| 0.01 + 0.3 * s - 2.0 * s * s + 7.0 * s * s * s;
        let v = |s: f64| 0.3 - 4.0 * s + 21.0 * s * s;
        let acc = |s: f64| -4.0 + 42.0 * s;
        let at: Vec<f64> = (0..n).map(|k| k as f64 * h).collect();
        let path = Path::new(
            h,
            at.iter().map(|&s| x(s)).collect(),
            at.iter().map(|&s| v(s)).collect(),
        );
        for s in [0.0013, 0.0371, 0.1004, 0.1949] {
            let (xs, vs, a) = path.at_with_acceleration(s);
            assert!((xs - x(s)).abs() < 1e-15, "x at {s}: {xs} against {}", x(s));
            assert!((vs - v(s)).abs() < 1e-12, "v at {s}: {vs} against {}", v(s));
            assert!(
                (a - acc(s)).abs() < 1e-9,
                "a at {s}: {a} against {}",
                acc(s)
            );
        }
        // Before its start it holds its start, at rest; past its end, its
        // last state.
        assert_eq!(path.at_with_acceleration(-0.01), (x(0.0), 0.0, 0.0));
        let end = (n - 1) as f64 * h;
        assert_eq!(path.at_with_acceleration(1.0), (x(end), v(end), 0.0));
    }

    #[test]
    fn the_alignment_finds_the_slide_of_a_shifted_log() {
        let exp = Experiment::table_4_10().with_initial_state(None).unwrap();
        let model = FrictionModel::stiction(1.744, -1.439, 1.2, -1.0, 2.0, 3.0, 0.0).unwrap();
        let mut shot = breakaway_shot();
        let run = |shot: &Shot| {
            simulate_shot(
                &model,
                &exp,
                shot,
                3.0,
                0.0,
                &Assumptions::NONE,
                &ControllerNoise::default(),
                &Stop::NEVER,
            )
            .expect("nothing stops it")
        };
        let path = run(&shot);
        // The cubic's acceleration is its velocity's slope.
        for s in [0.0123, 0.0371, 0.1004] {
            let (_, _, a) = path.at_with_acceleration(s);
            let e = 1e-7;
            let slope = (path.at(s + e).1 - path.at(s - e).1) / (2.0 * e);
            assert!(
                (a - slope).abs() <= 1e-6 * a.abs().max(1e-3),
                "{s}: {a} {slope}"
            );
        }
        // A log of that path at 100 Hz, its breakaway 23.7 ms after the
        // window opens: the slide found is that, and the misfit nothing.
        let tau = 0.0237;
        let t: Vec<f64> = (0..300).map(|i| i as f64 * 0.01).collect();
        let x: Vec<f64> = t.iter().map(|&ti| path.at(ti - tau).0).collect();
        let mid_x = 0.5 * (path.x[0] + path.rest_x_m());
        let k = x.iter().position(|&xi| xi >= mid_x).expect("it crosses");
        shot.last = t.len();
        shot.mid_x_m = mid_x;
        shot.mid_t_s = t[k];
        shot.rest_x_m = path.rest_x_m();
        let m = Measured {
            t,
            x,
            sigma_x_m: 1e-4,
            shots: vec![shot],
            readings: [None, None],
            noise: ControllerNoise::default(),
        };
        let (found, misfit_m) = align(&m, &m.shots[0], &path);
        assert!((found - tau).abs() < 1e-6, "slide {found} against {tau}");
        assert_eq!(misfit_m.len(), 300);
        let worst = misfit_m.iter().fold(0.0f64, |w, r| w.max(r.abs()));
        assert!(worst < 1e-8, "misfit up to {worst} m");
    }

    /// A stiction rig's limit cycle of `duration_s` logged at 100 Hz with
    /// both noises (from 30 s on), its truth, and the experiment it was
    /// taken with, without a known start.
    fn stiction_cycle(
        seed: u64,
        duration_s: f64,
    ) -> (FrictionModel, Experiment, crate::trace::Trace) {
        use crate::synthetic::{rig_trace, LoggerOptions};
        let truth = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
        let rig = Experiment::table_4_10();
        let log = LoggerOptions {
            noise_m: 5e-5,
            controller_noise_m: 7.5e-5,
            skip_s: 30.0,
            seed,
            ..LoggerOptions::new(duration_s, 100.0)
        };
        let trace = rig_trace(&truth, &rig, &log).unwrap();
        (truth, rig.with_initial_state(None).unwrap(), trace)
    }

    #[test]
    fn a_sampled_cost_takes_every_other_slip_of_its_direction() {
        let (truth, exp, trace) = stiction_cycle(3, 220.0);
        let obj = crate::fit::Objective::new(&trace, &exp).unwrap();
        let m = &obj.measured;
        let d = Direction::Positive;
        let slips: Vec<&Shot> = m
            .shots
            .iter()
            .filter(|s| s.direction() == Some(d))
            .collect();
        assert!(slips.len() >= MIN_SAMPLED, "{} slips", slips.len());
        let run = |which| residuals(m, &exp, &truth, which, &Stop::NEVER).unwrap();
        // Each slip's samples, then the mean reading's one residual.
        let samples = |shots: &[&Shot]| shots.iter().map(|s| s.last - s.first).sum::<usize>() + 1;
        let every_other: Vec<&Shot> = slips.iter().step_by(2).copied().collect();
        assert_eq!(run(Shots::Breaking(d)).len(), samples(&slips));
        assert_eq!(run(Shots::Sampled(d)).len(), samples(&every_other));
        // Too few slips to halve: all of them.
        assert!(samples_of(Shots::Sampled(d), 1, MIN_SAMPLED - 1));
        assert!(!samples_of(Shots::Sampled(d), 1, MIN_SAMPLED));
        assert!(samples_of(Shots::Breaking(d), 1, MIN_SAMPLED));
    }

    #[test]
    fn the_still_parts_sums_kept_from_slide_to_slide_are_the_direct_sums() {
        let x: Vec<f64> = (0..60)
            .map(|i| 0.01 + 1e-4 * ((i * 37 % 11) as f64))
            .collect();
        let (x0, xr) = (0.0105, 0.0109);
        let direct = |a: usize, c: usize| {
            x[..a].iter().map(|v| (v - x0).powi(2)).sum::<f64>()
                + x[c..].iter().map(|v| (v - xr).powi(2)).sum::<f64>()
        };
        // What rounding scales with: the sums of every sample's square.
        let scale = direct(x.len(), 0);
        let mut still = Still::new(x.len());
        for (a, c) in [
            (10, 40),
            (12, 38),
            (7, 45),
            (7, 45),
            (0, 60),
            (30, 30),
            (9, 41),
        ] {
            still.move_to(&x, (x0, xr), a, c);
            let want = direct(a, c);
            let got = still.pre + still.post;
            assert!(
                (got - want).abs() <= 1e-13 * scale,
                "({a}, {c}): {got} against {want}"
            );
        }
        still.move_to(&x, (x0, xr), 0, 60);
        assert_eq!(still.pre + still.post, 0.0, "nothing still, nothing summed");
    }

    #[test]
    fn shots_fitted_side_by_side_are_those_fitted_one_by_one() {
        let (_, exp, trace) = stiction_cycle(5, 120.0);
        let obj = crate::fit::Objective::new(&trace, &exp).unwrap();
        let m = &obj.measured;
        assert!(m.shots.len() >= 8, "{} shots", m.shots.len());
        let model = FrictionModel::stiction(1.75, -1.43, 1.4, -1.25, 3.0, 4.0, 0.0).unwrap();
        let none = &Assumptions::NONE;
        let mut serial = Vec::new();
        let mut sums: ReadingSums = [(0.0, 0); 2];
        for shot in &m.shots {
            let f = fit_shot(m, &exp, &model, shot, none, &Stop::NEVER).unwrap();
            shot_residuals(m, shot, &f, &mut serial);
            add_reading(&mut sums, m, &exp, &model, shot, f.tau_s, none);
        }
        for d in [Direction::Positive, Direction::Negative] {
            serial.extend(reading_residual(m, &sums, d));
        }
        for _ in 0..3 {
            let side_by_side = residuals(m, &exp, &model, Shots::All, &Stop::NEVER).unwrap();
            assert_eq!(side_by_side, serial, "to the bit, whatever the threads do");
        }
    }

    /// `rᵀ C⁻¹ r` by a dense solve, `C = I + α g gᵀ + β h hᵀ`.
    fn dense_gls(r: &[f64], g0: usize, alpha: f64, h0: usize, beta: f64) -> f64 {
        let n = r.len();
        let c = nalgebra::DMatrix::from_fn(n, n, |i, j| {
            let id = if i == j { 1.0 } else { 0.0 };
            let g = if i >= g0 && j >= g0 { alpha } else { 0.0 };
            let h = if i >= h0 && j >= h0 { beta } else { 0.0 };
            id + g + h
        });
        let r = nalgebra::DVector::from_column_slice(r);
        let x = c.clone().lu().solve(&r).unwrap();
        r.dot(&x)
    }

    #[test]
    fn whitened_residuals_sum_to_the_generalized_least_squares() {
        let r0: Vec<f64> = (0..14)
            .map(|i| ((i * 7 % 11) as f64 - 5.0) * 0.3 + 0.8)
            .collect();
        for (g0, alpha, h0, beta) in [
            (3, 0.7, 9, 1.3),
            (0, 2.0, 14, 0.5),
            (4, 0.0, 10, 1.0),
            (5, 1.0, 5, 1.0),
            (14, 1.0, 14, 1.0),
        ] {
            let mut r = r0.clone();
            whiten(&mut r, g0, alpha, h0, beta);
            let got: f64 = r.iter().map(|v| v * v).sum();
            let want = dense_gls(&r0, g0, alpha, h0, beta);
            assert!(
                (got - want).abs() < 1e-10 * want,
                "{g0} {alpha} {h0} {beta}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn an_offset_shared_by_a_rest_weighs_as_one_draw_not_one_per_sample() {
        // 30 samples at rest, each one standard error off in the same way:
        // sample by sample 30, as one offset of variance 1 (and each
        // sample's own 1/30) about 1/(1 + 1/30).
        let mut r = vec![1.0; 30];
        whiten(&mut r, 0, 0.0, 0, 1.0);
        let chi2: f64 = r.iter().map(|v| v * v).sum();
        assert!((chi2 - 1.0 / (1.0 + 1.0 / 30.0)).abs() < 1e-12, "{chi2}");
        // Scatter about the offset still counts sample by sample:
        // alternating 2 and 0 is a mean of 1, counted once, and ±1 about
        // it thirty times.
        let mut r: Vec<f64> = (0..30)
            .map(|i| if i % 2 == 0 { 2.0 } else { 0.0 })
            .collect();
        whiten(&mut r, 0, 0.0, 0, 1.0);
        let chi2: f64 = r.iter().map(|v| v * v).sum();
        assert!((chi2 - (30.0 + 30.0 / 31.0)).abs() < 1e-12, "{chi2}");
    }

    #[test]
    fn a_slip_offset_by_its_start_s_error_costs_one_draw_not_one_per_sample() {
        // 40 samples: 10 on the start's plateau, 20 in motion, 10 at rest;
        // the motion and the rest one standard error off, as a start one
        // standard error from the plateau's median puts them.
        let sigma = 1e-4;
        let shot = Shot {
            last: 40,
            moving_from: 10,
            rest_from: 30,
            start_var_m2: sigma * sigma,
            ..breakaway_shot()
        };
        let m = Measured {
            t: (0..40).map(|i| 0.01 * i as f64).collect(),
            x: vec![0.0; 40],
            sigma_x_m: sigma,
            shots: vec![shot],
            readings: [None, None],
            noise: ControllerNoise::default(),
        };
        let f = ShotFit {
            tau_s: 0.0,
            path: Path::new(0.005, vec![0.0; 2], vec![0.0; 2]),
            misfit_m: (0..40).map(|i| if i < 10 { 0.0 } else { sigma }).collect(),
        };
        let mut r = Vec::new();
        shot_residuals(&m, &shot, &f, &mut r);
        assert_eq!(r.len(), 40);
        // 30 samples' shared offset of variance 1: 30 / (1 + 30).
        let chi2 = sum_sq(&r);
        assert!((chi2 - 30.0 / 31.0).abs() < 1e-9, "{chi2}");
        // The plateau before the motion does not share it.
        assert!(r[..10].iter().all(|&v| v == 0.0));
    }
}
