//! Limit-cycle prediction under PID control by the iteration map of §4.3
//! (SPEC §5.5).
//!
//! The map sends `x_i`, the position of a stick on the `x > 0` side (a point
//! of the sticking band `S1`), to `x_{i+1}`, the position of the next stick on
//! that side. Inside the band only the integral moves, so the only point of
//! the band that matters is the moment of breakaway: every run starts there.
//! A fixed point of the map is the amplitude of a limit cycle; its slope says
//! whether the cycle is stable (contraction, |slope| < 1).
//!
//! As §4.3 did, the map is sampled on a span of `x_i` (by default
//! `[0.25, 1.1] x_H`, `x_H = -Fs-/Kp`), fitted by a quadratic
//! `x_{i+1} = a0 + a1 x + a2 x²`, and the fixed point of the fit is reported
//! with the conservative band `delta` obtained from the fits shifted by ± the
//! largest absolute residual. The fixed point of the simulated map itself is
//! found beside it, by bisection on `sim(x) - x` between map points that
//! bracket the identity.
//!
//! ## The start state of a run
//!
//! Each run starts with [`Simulator::at_rest`] at `x_i`, the mass having come
//! to rest from the positive direction (so the end state of a run, a stick
//! entered from `v > 0`, is again a start state: the map is a true Poincaré
//! map of the simulator), with the integral set so that the *first*
//! controller update breaks the mass away. With a quantized output, the force
//! of a slowly ramping integral leaves the breakaway level `Fs-` at the update
//! where its raw value first falls into the rounding cell of the first output
//! level beyond `Fs-` (for round-to-nearest, `L + q/2` with `L` the largest
//! multiple of `q` below `Fs-`; for floor, `L + q`). At that update the raw
//! force lies within one integral increment `Ki |e| T` below the cell's upper
//! edge; the run takes the middle of that window (the increment capped at one
//! quantum). Without output quantization the edge is `Fs-` itself, so the
//! start tends to "force exactly at `Fs-`" as the controller period shrinks.
//! The choice is checked by stepping a clone of the simulator once; if the
//! first update does not break away (a controller this module does not model
//! exactly), the force is lowered one quantum at a time and a note says so.

use rayon::prelude::*;

use crate::controller::{breakaway_threshold, quantize_nearest, Experiment, Implementation, Law};
use crate::error::{Error, Result};
use crate::friction::{Direction, FrictionModel};
use crate::plant::Mode;
use crate::simulate::{EventKind, Simulator};

/// Options of [`predict`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    /// Lower end of the span of `x_i`, as a fraction of `x_H = -Fs-/Kp`.
    pub x_min_frac: f64,
    /// Upper end of the span, as a fraction of `x_H`.
    pub x_max_frac: f64,
    /// Number of evenly spaced `x_i` (at least 4: three for the quadratic,
    /// one for its residual).
    pub points: usize,
    /// Longest simulated time of one run (s); a run that does not stick
    /// again at `x > 0` within it maps to 0.
    pub max_time_s: f64,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            x_min_frac: 0.25,
            x_max_frac: 1.1,
            points: 24,
            max_time_s: 120.0,
        }
    }
}

/// Least-squares quadratic `x_{i+1} = a0 + a1 x + a2 x²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadraticFit {
    pub a0: f64,
    pub a1: f64,
    pub a2: f64,
    /// Largest absolute residual over the fitted points (m).
    pub max_residual_m: f64,
}

impl QuadraticFit {
    /// The fitted map at `x`.
    pub fn eval(&self, x: f64) -> f64 {
        self.a0 + x * (self.a1 + x * self.a2)
    }
    /// Its slope at `x`.
    pub fn slope(&self, x: f64) -> f64 {
        self.a1 + 2.0 * self.a2 * x
    }
}

/// The result of [`predict`].
#[derive(Debug, Clone, PartialEq)]
pub struct LimitCyclePrediction {
    /// The simulated map, `(x_i, x_{i+1})`.
    pub map: Vec<(f64, f64)>,
    pub fit: QuadraticFit,
    /// Fixed point of the fitted quadratic (m): the limit-cycle amplitude on
    /// the `x > 0` side; 0 when the fit lies below the identity down to the
    /// origin (no limit cycle).
    pub fixed_point_m: f64,
    /// Conservative error of the fixed point: the largest distance to the
    /// fixed points of the fit shifted by ± its largest residual (§4.3).
    pub delta_m: f64,
    /// Slope of the fitted map at the fixed point.
    pub slope: f64,
    /// |slope| < 1 at the fixed point (contraction: a stable cycle, or stable
    /// convergence to the origin).
    pub stable: bool,
    /// Fixed point of the simulated map itself, by bisection between map
    /// points that bracket the identity (`Some(0.0)` when the simulated map
    /// stays below the identity down to a few position quanta; `None` when it
    /// could not be bracketed).
    pub simulated_fixed_point_m: Option<f64>,
    /// `x_H = -Fs-/Kp` (m).
    pub x_high_m: f64,
    pub notes: Vec<String>,
}

/// The outcome of one run of the map.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RunOutcome {
    x_next: f64,
    /// The run never stuck again at x > 0 within the time limit.
    timed_out: bool,
    /// The run came to rest at the reference (measured x = 0) and stays.
    at_origin: bool,
    /// The next stick at x > 0 was entered moving in the negative direction
    /// (the mass did not cross the origin).
    entered_negative: bool,
    /// Extra quanta the start force had to be lowered by.
    extra_quanta: u32,
}

/// Everything a run needs, precomputed once.
struct MapRunner<'a> {
    model: &'a FrictionModel,
    exp: &'a Experiment,
    max_steps: u64,
}

impl MapRunner<'_> {
    /// The force to hold the mass with so that the first update breaks away.
    fn start_force(&self, x: f64) -> f64 {
        let c = &self.exp.controller;
        let q = &self.exp.quantization;
        let (kd, ki) = (c.gains.kd, c.gains.ki);
        let period = c.implementation.period_s();
        let e = -quantize_nearest(q.position_m, x);
        // The derivative term at the first update: the continuous controller
        // differentiates the measured velocity (the mass rests at the band's
        // edge, v = +alpha); the sampled one a difference of equal readings.
        let de = match c.implementation {
            Implementation::Continuous { .. } => {
                -quantize_nearest(q.velocity_mps, self.model.alpha_mps())
            }
            Implementation::Sampled { .. } => 0.0,
        };
        let fs = self.model.fs_minus_n();
        let ramp = (ki * e * period).abs();
        let res = q.force_n;
        let (edge, _) = breakaway_threshold(res, q.force_rounding, fs, -1.0);
        let width = if res > 0.0 { ramp.min(res) } else { ramp };
        let u_first = edge - 0.5 * width;
        // u_first = u_set + Ki e T + Kd de (see ControllerState::update).
        u_first - ki * e * period - kd * de
    }

    fn simulator(&self, x: f64) -> (Simulator, u32) {
        let mut u = self.start_force(x);
        let step_down = if self.exp.quantization.force_n > 0.0 {
            self.exp.quantization.force_n
        } else {
            1e-6 * self.model.fs_minus_n().abs()
        };
        for extra in 0..8u32 {
            let sim = Simulator::at_rest(self.model, self.exp, x, u, Some(Direction::Positive));
            let mut probe = sim.clone();
            let s = probe.step(&mut |_| {});
            if !s.stuck {
                return (sim, extra);
            }
            u -= step_down;
        }
        let sim = Simulator::at_rest(self.model, self.exp, x, u, Some(Direction::Positive));
        (sim, 8)
    }

    fn run(&self, x: f64) -> RunOutcome {
        let (mut sim, extra_quanta) = self.simulator(x);
        let half_q = 0.5 * self.exp.quantization.position_m;
        // A stick at x > 0 seen in the last period, not yet confirmed held.
        let mut pending: Option<(f64, Direction)> = None;
        let mut left_start = false;
        for _ in 0..self.max_steps {
            let mut new_stick: Option<(f64, Direction)> = None;
            let s = sim.step(&mut |e| match e.kind {
                EventKind::Stick { from } => {
                    new_stick = (e.x_m > 0.0).then_some((e.x_m, from));
                }
                EventKind::Breakaway { .. } => {
                    left_start = true;
                    new_stick = None;
                }
            });
            // The force of this period is applied to the state at its start:
            // a stick seen in the previous period is confirmed when the mass
            // is held (static friction equals the applied force).
            if let Some((xs, from)) = pending {
                if s.stuck {
                    return RunOutcome {
                        x_next: xs,
                        timed_out: false,
                        at_origin: false,
                        entered_negative: from == Direction::Negative,
                        extra_quanta,
                    };
                }
                if sim.state().mode != Mode::Band {
                    pending = None;
                }
            }
            if left_start && s.stuck && half_q > 0.0 && s.x_m.abs() <= half_q {
                // Measured at the reference: the integral stops, the force
                // stays inside the static levels, the mass stays.
                return RunOutcome {
                    x_next: 0.0,
                    timed_out: false,
                    at_origin: true,
                    entered_negative: false,
                    extra_quanta,
                };
            }
            if let Some(ns) = new_stick {
                if sim.state().mode == Mode::Band {
                    pending = Some(ns);
                }
            }
        }
        RunOutcome {
            x_next: 0.0,
            timed_out: true,
            at_origin: false,
            entered_negative: false,
            extra_quanta,
        }
    }
}

/// Least squares for a quadratic through `(x, y)` (normal equations on
/// centred, scaled abscissae).
fn fit_quadratic(points: &[(f64, f64)]) -> QuadraticFit {
    let n = points.len() as f64;
    let xm = points.iter().map(|p| p.0).sum::<f64>() / n;
    let sc = points
        .iter()
        .map(|p| (p.0 - xm).abs())
        .fold(0.0, f64::max)
        .max(1e-300);
    // Columns 1, z, z² with z = (x - xm)/sc.
    let mut ata = [[0.0f64; 3]; 3];
    let mut aty = [0.0f64; 3];
    for &(x, y) in points {
        let z = (x - xm) / sc;
        let r = [1.0, z, z * z];
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += r[i] * r[j];
            }
            aty[i] += r[i] * y;
        }
    }
    let c = solve3(ata, aty);
    // Back to x: y = c0 + c1 z + c2 z², z = (x - xm)/sc.
    let (c0, c1, c2) = (c[0], c[1] / sc, c[2] / (sc * sc));
    let a2 = c2;
    let a1 = c1 - 2.0 * c2 * xm;
    let a0 = c0 - c1 * xm + c2 * xm * xm;
    let mut fit = QuadraticFit {
        a0,
        a1,
        a2,
        max_residual_m: 0.0,
    };
    fit.max_residual_m = points
        .iter()
        .map(|&(x, y)| (y - fit.eval(x)).abs())
        .fold(0.0, f64::max);
    fit
}

/// Gaussian elimination with partial pivoting for a 3x3 system.
#[allow(clippy::needless_range_loop)]
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> [f64; 3] {
    for col in 0..3 {
        let piv = (col..3)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        b.swap(col, piv);
        let d = a[col][col];
        if d == 0.0 {
            continue;
        }
        for row in col + 1..3 {
            let f = a[row][col] / d;
            for k in col..3 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let mut s = b[row];
        for k in row + 1..3 {
            s -= a[row][k] * x[k];
        }
        x[row] = if a[row][row] != 0.0 {
            s / a[row][row]
        } else {
            0.0
        };
    }
    x
}

/// Fixed point of the map `x -> max(a0 + offset + a1 x + a2 x², 0)` found as
/// §4.3 does, by iterating from `guess` until successive iterates differ by
/// less than `tol`, falling back on the quadratic's roots when the iteration
/// does not contract. Returns (fixed point, converged by iteration).
fn quadratic_fixed_point(fit: &QuadraticFit, offset: f64, guess: f64, span: (f64, f64)) -> f64 {
    let f = |x: f64| (fit.eval(x) + offset).max(0.0);
    let mut x = guess;
    for _ in 0..1_000_000 {
        let next = f(x);
        if !next.is_finite() {
            break;
        }
        if (next - x).abs() < 1e-12 {
            return next;
        }
        x = next;
        if x > 1e3 * span.1.max(1.0) {
            break;
        }
    }
    // No contraction from the guess: the root of f(x) = x nearest the span.
    let (a, b, c) = (fit.a2, fit.a1 - 1.0, fit.a0 + offset);
    let mut roots = Vec::new();
    if a.abs() < 1e-300 {
        if b != 0.0 {
            roots.push(-c / b);
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            let q = -0.5 * (b + b.signum() * sq);
            roots.push(q / a);
            if q != 0.0 {
                roots.push(c / q);
            }
        }
    }
    let mid = 0.5 * (span.0 + span.1);
    roots
        .into_iter()
        .filter(|r| r.is_finite() && *r >= 0.0)
        .min_by(|p, q| (p - mid).abs().total_cmp(&(q - mid).abs()))
        .unwrap_or(0.0)
}

/// Predicts the PID limit cycle of `model` under `exp`'s controller by the
/// iteration map of §4.3 (see the module docs).
///
/// `exp.controller.law` must be [`Law::Pid`]; its implementation, rate,
/// quantization, filters and limits are used as they are.
pub fn predict(
    model: &FrictionModel,
    exp: &Experiment,
    options: &MapOptions,
) -> Result<LimitCyclePrediction> {
    if !matches!(exp.controller.law, Law::Pid) {
        return Err(Error::param(
            "controller.law",
            "pid (the iteration map is a PID property)",
            exp.controller.law.name(),
        ));
    }
    if !(options.x_min_frac.is_finite() && options.x_min_frac > 0.0) {
        return Err(Error::param("x_min_frac", "> 0", options.x_min_frac));
    }
    if !(options.x_max_frac.is_finite() && options.x_max_frac > options.x_min_frac) {
        return Err(Error::param(
            "x_max_frac",
            "a fraction above x_min_frac",
            options.x_max_frac,
        ));
    }
    if options.points < 4 {
        return Err(Error::param("points", ">= 4", options.points));
    }
    if !(options.max_time_s.is_finite() && options.max_time_s > 0.0 && options.max_time_s <= 1e5) {
        return Err(Error::param(
            "max_time_s",
            "a duration in (0, 1e5] s",
            options.max_time_s,
        ));
    }
    let kp = exp.controller.gains.kp;
    let x_high = -model.fs_minus_n() / kp;
    if let Some(lim) = exp.controller.force_limit_n {
        if lim <= model.fs_minus_n().abs() {
            return Err(Error::param(
                "controller.force_limit_n",
                "a limit above |Fs-| (otherwise the mass can never break away towards x < 0)",
                lim,
            ));
        }
    }
    let period = exp.controller.implementation.period_s();
    let runner = MapRunner {
        model,
        exp,
        max_steps: (options.max_time_s / period).ceil() as u64,
    };
    let (lo, hi) = (options.x_min_frac * x_high, options.x_max_frac * x_high);
    let xs: Vec<f64> = (0..options.points)
        .map(|i| lo + (hi - lo) * i as f64 / (options.points - 1) as f64)
        .collect();
    let outcomes: Vec<RunOutcome> = xs.par_iter().map(|&x| runner.run(x)).collect();

    let mut notes = Vec::new();
    let count = |f: &dyn Fn(&RunOutcome) -> bool| outcomes.iter().filter(|o| f(o)).count();
    let n_timeout = count(&|o| o.timed_out);
    if n_timeout > 0 {
        notes.push(format!(
            "{n_timeout} of {} runs did not stick again at x > 0 within {} s: mapped to 0",
            outcomes.len(),
            options.max_time_s
        ));
    }
    let n_origin = count(&|o| o.at_origin);
    if n_origin > 0 {
        notes.push(format!(
            "{n_origin} runs came to rest at the reference (measured x = 0): mapped to 0"
        ));
    }
    let n_neg = count(&|o| o.entered_negative);
    if n_neg > 0 {
        notes.push(format!(
            "{n_neg} runs stopped at x > 0 without crossing the origin"
        ));
    }
    let n_extra = count(&|o| o.extra_quanta > 0);
    if n_extra > 0 {
        notes.push(format!(
            "{n_extra} runs needed a start force below the computed breakaway level to break away at the first update"
        ));
    }
    let map: Vec<(f64, f64)> = xs
        .iter()
        .zip(&outcomes)
        .map(|(&x, o)| (x, o.x_next))
        .collect();

    let fit = fit_quadratic(&map);
    let span = (lo, hi);
    let guess = 0.5 * (lo + hi);
    let fixed_point = quadratic_fixed_point(&fit, 0.0, guess, span);
    let fp_hi = quadratic_fixed_point(&fit, fit.max_residual_m, guess, span);
    let fp_lo = quadratic_fixed_point(&fit, -fit.max_residual_m, guess, span);
    let delta = (fp_hi - fixed_point).abs().max((fixed_point - fp_lo).abs());
    let slope = fit.slope(fixed_point);
    let stable = slope.abs() < 1.0;
    if fixed_point == 0.0 {
        notes.push(
            "the fitted map lies below the identity down to the origin: no limit cycle (fixed point at 0)"
                .into(),
        );
    } else if fixed_point < lo || fixed_point > hi {
        notes.push(format!(
            "the fixed point {fixed_point:.6} m lies outside the fitted span [{lo:.4}, {hi:.4}] m: extrapolated"
        ));
    }
    if !stable {
        notes.push(format!(
            "slope {slope:.4} at the fixed point: not a contraction (unstable)"
        ));
    }

    let simulated_fixed_point_m = simulated_fixed_point(&runner, &map, exp, &mut notes);

    Ok(LimitCyclePrediction {
        map,
        fit,
        fixed_point_m: fixed_point,
        delta_m: delta,
        slope,
        stable,
        simulated_fixed_point_m,
        x_high_m: x_high,
        notes,
    })
}

/// Fixed point of the simulated map: bisection on `g(x) = sim(x) - x`
/// between adjacent map points where `g` changes sign (preferring a
/// crossing where `g` goes from positive to negative, which is stable). When the map lies below the identity over the whole span, the
/// search continues towards the origin by halving x down to a few position
/// quanta; above it, upwards by 1.5x up to three times the span's end.
fn simulated_fixed_point(
    runner: &MapRunner,
    map: &[(f64, f64)],
    exp: &Experiment,
    notes: &mut Vec<String>,
) -> Option<f64> {
    let g = |x: f64| runner.run(x).x_next - x;
    let q = exp.quantization.position_m;
    let x_max = map.last().map_or(0.0, |p| p.0);
    let tol = if q > 0.0 { 0.5 * q } else { 1e-6 * x_max };
    // Prefer a crossing from + to - (stable); else any crossing.
    let gs: Vec<(f64, f64)> = map.iter().map(|&(x, y)| (x, y - x)).collect();
    let mut bracket = gs
        .windows(2)
        .find(|w| w[0].1 > 0.0 && w[1].1 <= 0.0)
        .map(|w| (w[0], w[1]))
        .or_else(|| {
            gs.windows(2)
                .find(|w| (w[0].1 > 0.0) != (w[1].1 > 0.0))
                .map(|w| (w[0], w[1]))
        });
    if bracket.is_none() {
        if gs.iter().all(|p| p.1 <= 0.0) {
            // Below the identity: look towards the origin.
            let floor = if q > 0.0 { 4.0 * q } else { 1e-4 * x_max };
            let mut hi = gs[0];
            let mut x = 0.5 * hi.0;
            while x >= floor {
                let gx = g(x);
                if gx > 0.0 {
                    bracket = Some(((x, gx), hi));
                    break;
                }
                hi = (x, gx);
                x *= 0.5;
            }
            if bracket.is_none() {
                notes.push(format!(
                    "the simulated map stays below the identity down to x = {:.6} m: its fixed point is the origin",
                    hi.0
                ));
                return Some(0.0);
            }
        } else if gs.iter().all(|p| p.1 > 0.0) {
            let mut lo = gs[gs.len() - 1];
            let mut x = 1.5 * lo.0;
            while x <= 3.0 * x_max {
                let gx = g(x);
                if gx <= 0.0 {
                    bracket = Some((lo, (x, gx)));
                    break;
                }
                lo = (x, gx);
                x *= 1.5;
            }
            if bracket.is_none() {
                notes.push(
                    "the simulated map stays above the identity up to three times the span: no fixed point found"
                        .into(),
                );
                return None;
            }
        }
    }
    let ((mut a, ga), (mut b, _)) = bracket?;
    let a_pos = ga > 0.0;
    for _ in 0..60 {
        if (b - a).abs() <= tol {
            break;
        }
        let m = 0.5 * (a + b);
        if (g(m) > 0.0) == a_pos {
            a = m;
        } else {
            b = m;
        }
    }
    Some(0.5 * (a + b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_fit_recovers_coefficients() {
        let pts: Vec<(f64, f64)> = (0..10)
            .map(|i| {
                let x = 0.1 + 0.03 * i as f64;
                (x, 0.02 + 0.8 * x - 0.3 * x * x)
            })
            .collect();
        let f = fit_quadratic(&pts);
        assert!((f.a0 - 0.02).abs() < 1e-10, "{f:?}");
        assert!((f.a1 - 0.8).abs() < 1e-9, "{f:?}");
        assert!((f.a2 + 0.3).abs() < 1e-8, "{f:?}");
        assert!(f.max_residual_m < 1e-10);
        // Fixed point: 0.02 - 0.2 x - 0.3 x² = 0 -> x = (sqrt(0.064) - 0.2)/0.6.
        let fp = quadratic_fixed_point(&f, 0.0, 0.2, (0.1, 0.37));
        assert!((f.eval(fp) - fp).abs() < 1e-10);
        assert!((fp - (0.064f64.sqrt() - 0.2) / 0.6).abs() < 1e-9, "{fp}");
    }

    #[test]
    fn fixed_point_at_origin_when_below_identity() {
        let f = QuadraticFit {
            a0: -0.001,
            a1: 0.9,
            a2: 0.0,
            max_residual_m: 0.0,
        };
        assert_eq!(quadratic_fixed_point(&f, 0.0, 0.2, (0.1, 0.4)), 0.0);
        // Shifted up by 0.002, the fixed point is 0.001/0.1 = 0.01.
        let fp = quadratic_fixed_point(&f, 0.002, 0.2, (0.1, 0.4));
        assert!((fp - 0.01).abs() < 1e-9, "{fp}");
    }
}
