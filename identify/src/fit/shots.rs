//! The measured side of the cost: the trace cut into *shots*, one per slip,
//! and the breakaway readings of the static levels.
//!
//! A shot starts where the physics gives its state without any history: at
//! the end of a stick the mass is at rest at the plateau's position, and the
//! controller, settled there, is applying the static level it is about to
//! exceed. From there one slip is simulated to the next rest and compared
//! sample by sample with the log. No phase drift carries over from one slip
//! to the next (multiple shooting), and the dwell times, which the noise in
//! the controller's own reading decides as much as the friction does, are
//! not part of the cost at all.
//!
//! A start-up trace from a known state adds one shot from that state to the
//! first stick.

use crate::controller::Experiment;
use crate::friction::Direction;
use crate::trace::{Stick, Trace, TraceAnalysis};

/// Where a shot starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum ShotStart {
    /// At rest on a plateau at `x_m`, breaking away towards `direction`.
    Breakaway {
        x_m: f64,
        direction: Direction,
        entered_from: Option<Direction>,
    },
    /// The experiment's initial state, at the trace's time 0.
    Known,
}

/// One slip of the log, compared from `first` to `last` (exclusive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Shot {
    pub start: ShotStart,
    pub first: usize,
    pub last: usize,
    /// Measured midpoint crossing of the slip (trace time), and the level
    /// crossed: where the simulated slip is first aligned.
    pub mid_t_s: f64,
    pub mid_x_m: f64,
    /// The measured rest position the slip ends at.
    pub rest_x_m: f64,
    /// Estimated breakaway time on the trace's clock.
    pub departure_s: f64,
    /// The logged force's ramp over the end of the stick, `(t_ref, u_ref,
    /// slope)`: the force at any instant near the breakaway.
    pub force_ramp: Option<(f64, f64, f64)>,
    /// Spread of the logged force about that ramp (N): the noise in the
    /// controller's reading, passed on by its gains.
    pub force_noise_n: f64,
    /// The same spread from the median absolute deviation (N, scaled to a
    /// standard deviation): a stick's last samples can hold the first
    /// motion of the slip, which the logger's own noise hides from the
    /// stick's end, and a few such samples dominate a root mean square.
    pub force_noise_robust_n: f64,
    /// The first sample after the start's plateau (index into the trace):
    /// from it on, the whole window carries the start's error, the offset
    /// of the plateau's median from where the mass stood.
    pub moving_from: usize,
    /// The first sample of the rest the slip ends in (index into the trace):
    /// those samples share the error of the rest's logged position.
    pub rest_from: usize,
    /// The variance of the start's error (m²; 0 for a known start,
    /// [`start_variance_m2`]) and of the logged rest's mean
    /// ([`rest_variance_m2`]).
    pub start_var_m2: f64,
    pub rest_var_m2: f64,
}

impl Shot {
    /// The logged force at time `t_s` near the breakaway, along its ramp.
    pub(crate) fn force_at(&self, t_s: f64) -> Option<f64> {
        self.force_ramp.map(|(t0, u0, k)| u0 + k * (t_s - t0))
    }
}

impl Shot {
    /// The window's length, and where in it the motion and the rest begin
    /// (offsets from `first`, in order).
    pub(crate) fn parts(&self) -> (usize, usize, usize) {
        let n = self.last - self.first;
        let motion = self.moving_from.saturating_sub(self.first).min(n);
        let rest = self.rest_from.saturating_sub(self.first).clamp(motion, n);
        (n, motion, rest)
    }

    pub(crate) fn direction(&self) -> Option<Direction> {
        match self.start {
            ShotStart::Breakaway { direction, .. } => Some(direction),
            ShotStart::Known => None,
        }
    }
}

/// The breakaway readings of one static level.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Readings {
    /// `(plateau x, force at breakaway)` per stick.
    pub sticks: Vec<(f64, f64)>,
    /// Standard error of their mean (N).
    pub stderr_n: f64,
    /// How far short of the level the readings fall on average (N, a
    /// magnitude): see [`first_passage_bias_n`].
    pub bias_n: f64,
    /// The force's climb per controller period over the sticks that end in
    /// a shot, on average (N, a magnitude).
    pub climb_n: f64,
}

impl Readings {
    pub(crate) fn mean_n(&self) -> f64 {
        self.sticks.iter().map(|s| s.1).sum::<f64>() / self.sticks.len() as f64
    }

    /// The level the readings point to, their bias taken back (`sign` of
    /// the direction).
    pub(crate) fn level_n(&self, sign: f64) -> f64 {
        self.mean_n() + sign * self.bias_n
    }
}

/// The measured side of the cost, built once per fit.
#[derive(Debug, Clone)]
pub(crate) struct Measured {
    pub t: Vec<f64>,
    pub x: Vec<f64>,
    /// One-sigma error of a logged position: noise and the quantum's
    /// uniform error.
    pub sigma_x_m: f64,
    pub shots: Vec<Shot>,
    /// Positive: Fs+ (sticks at x < 0); negative: Fs-.
    pub readings: [Option<Readings>; 2],
    /// The noise of the controller's own reading, as the sticks' force
    /// ramps show it: what the shots' simulated quantizers are dithered by.
    pub noise: ControllerNoise,
}

/// The A/D noise the rig's controller acts on (SPEC §3), from the spread of
/// the logged force about each stick's ramp: the output noise itself, and
/// the reading noise that makes it through the law's gains and filters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct ControllerNoise {
    /// RMS noise of the position reading (m).
    pub reading_m: f64,
    /// RMS noise of the output sum before its quantizer (N).
    pub output_n: f64,
}

impl ControllerNoise {
    /// From the stick ramps' spreads of `shots` (the log's own rounding of
    /// the force taken out). A still reading flickers between quanta, so
    /// its variance is the noise's and the quantum's, `σ² + q²/12`
    /// (Sheppard): the part that is not the quantum's is the noise.
    fn of(shots: &[Shot], exp: &Experiment) -> ControllerNoise {
        let spreads: Vec<f64> = shots
            .iter()
            .filter(|s| s.force_ramp.is_some())
            .map(|s| s.force_noise_robust_n)
            .collect();
        if spreads.is_empty() {
            return ControllerNoise::default();
        }
        let qf = exp.quantization.force_n;
        let var = spreads.iter().map(|v| v * v).sum::<f64>() / spreads.len() as f64;
        let output_n = (var - qf * qf / 12.0).max(0.0).sqrt();
        let qx = exp.quantization.position_m;
        let gain = exp.controller.reading_noise_gain();
        let reading_var = (output_n / gain).powi(2) - qx * qx / 12.0;
        ControllerNoise {
            reading_m: reading_var.max(0.0).sqrt(),
            output_n,
        }
    }
}

/// Index of a direction in per-direction arrays.
pub(crate) fn ix(d: Direction) -> usize {
    usize::from(d == Direction::Negative)
}

/// Samples of the next stick kept in a shot's window: enough to weigh the
/// rest position (0.25 s, at least 3 samples), never the whole dwell, whose
/// length the controller's noise sets.
fn tail_samples(log_interval_s: f64) -> usize {
    ((0.25 / log_interval_s).ceil() as usize).max(3)
}

/// The first time after `from` at which the log crosses `level` going
/// `dir`, interpolated between samples.
fn crossing(t: &[f64], x: &[f64], from: usize, to: usize, level: f64, dir: f64) -> Option<f64> {
    (from..to.min(x.len() - 1)).find_map(|k| {
        let (a, b) = (dir * (x[k] - level), dir * (x[k + 1] - level));
        (a < 0.0 && b >= 0.0).then(|| t[k] + (t[k + 1] - t[k]) * (-a) / (b - a))
    })
}

/// The smallest slip (in rest tolerances) that becomes a shot. Small slips
/// carry what tells the classes apart near the end of a converging run
/// (Coulomb creeps off a stick, a class-U curve jumps), so the bar is low:
/// far enough for the slip's path to rise out of the position noise.
const SHOT_MIN_JUMP_TOLS: f64 = 4.0;

/// What the controller's filters may still remember of the motion that
/// ended in a stick when a shot starts from it (a fraction of it at the
/// stop).
const FILTER_MEMORY: f64 = 0.01;

/// How long a stick must last before a shot may start from it (s): long
/// enough for the slowest of the sampled controller's filters (first
/// order, `N` samples per time constant, SPEC §3) to forget the approach
/// down to [`FILTER_MEMORY`].
///
/// A shot starts with the controller at rest, its integral read from the
/// force at breakaway less `Kp e`. A stick shorter than that still carries
/// the approach's filtered derivative in the force, so the integral the
/// shot infers is off by it, and the slip comes to rest `ΔD / Kp` away
/// from where the rig's does. On val_08, a stop of 40 ms at the start-up's
/// overshoot (its derivative filter: 8 samples, 40 ms) put the true
/// model's rest 0.7 mm (3 quanta) off and cost it 457 in χ², of its 569
/// above the fit's.
pub(crate) fn settle_s(exp: &Experiment) -> f64 {
    match exp.controller.implementation {
        crate::controller::Implementation::Sampled {
            rate_hz,
            position_filter_samples,
            derivative_filter_samples,
        } => {
            let n = position_filter_samples.max(derivative_filter_samples);
            if n <= 0.0 {
                return 0.0;
            }
            let periods = (FILTER_MEMORY.ln() / (n / (1.0 + n)).ln()).ceil();
            periods / rate_hz
        }
        crate::controller::Implementation::Continuous { .. } => 0.0,
    }
}

/// The variance (m²) of a slip's start against where the mass stood: the
/// start is its plateau's median (`n` samples), which a noise below a
/// quantum leaves anywhere within the quantum, and the median's own
/// scatter under the logger's noise.
fn start_variance_m2(q: f64, noise_m: f64, n: usize) -> f64 {
    q * q / 12.0 + std::f64::consts::FRAC_PI_2 * noise_m * noise_m / n.max(1) as f64
}

/// The variance (m²) of a logged rest's mean against where the mass stood,
/// over where within its quantum it stands: the logger's noise smooths the
/// quantizer's staircase only in part, each harmonic of its sawtooth damped
/// by `exp(-2π² k² σ²/q²)`; without noise it is the uniform error's `q²/12`.
fn rest_variance_m2(q: f64, noise_m: f64) -> f64 {
    if q <= 0.0 {
        return 0.0;
    }
    let r = noise_m / q;
    // Σ 6/(π²k²) d_k² over the harmonics the noise leaves (all of them,
    // summing to 1, without noise).
    if r < 1e-3 {
        return q * q / 12.0;
    }
    let mut left = 0.0;
    for k in 1..=1000 {
        let k = f64::from(k);
        let d2 = (-4.0 * std::f64::consts::PI.powi(2) * k * k * r * r).exp();
        if d2 < 1e-12 {
            break;
        }
        left += 6.0 / (std::f64::consts::PI * k).powi(2) * d2;
    }
    q * q / 12.0 * left
}

pub(crate) fn measure(trace: &Trace, exp: &Experiment, a: &TraceAnalysis) -> Measured {
    let (t, x) = (trace.t_s(), trace.x_m());
    let n = t.len();
    let q = exp.quantization.position_m;
    let sigma_x_m = a.noise_m.max(q / 12f64.sqrt()).max(1e-7);
    let tail = tail_samples(a.log_interval_s);
    // A window ends a few samples into the stick its slip comes to rest in.
    let window_end = |rest: &Stick| (rest.start_index + tail).min(rest.end_index + 1).min(n);
    let min_jump = SHOT_MIN_JUMP_TOLS * a.rest_tolerance_m;
    let settle = settle_s(exp);
    let rest_var_m2 = rest_variance_m2(q, a.noise_m);
    let mut shots = Vec::new();
    let sticks = &a.sticks;

    // A start-up from a known state: one shot to the first arrival.
    let mut from_stick = 0;
    if let Some(init) = exp.initial_state {
        if let Some(k) = sticks.iter().position(|s| s.start_index > 0) {
            let s = &sticks[k];
            let last = window_end(s);
            let mid_x = 0.5 * (init.x_m + s.x_m);
            let dir = (s.x_m - init.x_m).signum();
            shots.push(Shot {
                start: ShotStart::Known,
                first: 0,
                last,
                mid_t_s: crossing(t, x, 0, s.start_index, mid_x, dir).unwrap_or(0.0),
                mid_x_m: mid_x,
                rest_x_m: s.x_m,
                departure_s: 0.0,
                force_ramp: None,
                force_noise_n: 0.0,
                force_noise_robust_n: 0.0,
                moving_from: 0,
                rest_from: s.start_index,
                start_var_m2: 0.0,
                rest_var_m2,
            });
            from_stick = k;
        }
    }

    // The stick the last shot came to rest in, by index.
    let mut ended_at = (!shots.is_empty()).then_some(from_stick);
    for (j, w) in sticks[from_stick..].windows(2).enumerate() {
        let (s, next) = (&w[0], &w[1]);
        let here = from_stick + j;
        if s.dwell_s < settle {
            // Too short a stop to start from: the shot that came to rest
            // in it runs on through it, the controller's state and all, to
            // the next rest. (Left out, the start-up's overshoot on val_08
            // took the fastest slip of the trace with it, and the curve's
            // fit at speed went 0.5 → 4.2 % of Fs off.)
            if ended_at == Some(here) {
                if let Some(last) = shots.last_mut() {
                    last.last = window_end(next);
                    last.rest_x_m = next.x_m;
                    last.rest_from = next.start_index;
                    ended_at = Some(here + 1);
                }
            }
            continue;
        }
        let Some(force) = s.breakaway_force_n else {
            continue;
        };
        let jump = next.x_m - s.x_m;
        // A creep of a few rest tolerances is shaped by the noise in the
        // controller's reading, not by the slipping force.
        if jump.abs() < min_jump {
            continue;
        }
        let direction = if force > 0.0 {
            Direction::Positive
        } else {
            Direction::Negative
        };
        // A slip that moves against its breakaway force is not one.
        if jump * direction.sign() <= 0.0 {
            continue;
        }
        // The window opens well before the last sample read as at rest:
        // with a noisy log the rest tolerance spans a quantum or more, and
        // a slip that starts by creeping (a slow exponential drop) has been
        // moving for a good part of a second before it is seen to leave.
        let lead = (0.6f64).max(4.0 * a.log_interval_s);
        let first = (s.start_index..=s.end_index)
            .find(|&k| t[k] >= t[s.end_index] - lead)
            .unwrap_or(s.start_index);
        let last = window_end(next);
        let mid_x = s.x_m + 0.5 * jump;
        let Some(mid_t) = crossing(t, x, s.end_index, next.start_index, mid_x, jump.signum())
        else {
            continue;
        };
        let fr = ramp(t, trace.u_n(), first, s.end_index);
        ended_at = Some(here + 1);
        shots.push(Shot {
            start: ShotStart::Breakaway {
                x_m: s.x_m,
                direction,
                entered_from: s.entered_from,
            },
            first,
            last,
            mid_t_s: mid_t,
            mid_x_m: mid_x,
            rest_x_m: next.x_m,
            departure_s: s.end_s,
            force_ramp: fr.map(|r| r.0),
            force_noise_n: fr.map_or(0.0, |r| r.1),
            force_noise_robust_n: fr.map_or(0.0, |r| r.2),
            moving_from: s.end_index + 1,
            rest_from: next.start_index,
            start_var_m2: start_variance_m2(q, a.noise_m, s.end_index + 1 - s.start_index),
            rest_var_m2,
        });
    }

    let readings = [Direction::Positive, Direction::Negative].map(|d| {
        let mut r = readings(a, exp, d)?;
        // The kicks' spread per period, less the log's own rounding of the
        // force; and the ramp's climb per period, over the kicks' memory
        // (the derivative filter's time constant in periods).
        let mine: Vec<&Shot> = shots.iter().filter(|s| s.direction() == Some(d)).collect();
        if !mine.is_empty() {
            let qf = exp.quantization.force_n;
            let var = mine.iter().map(|s| s.force_noise_n.powi(2)).sum::<f64>() / mine.len() as f64;
            let sigma = (var - qf * qf / 12.0).max(0.0).sqrt();
            let period = exp.controller.implementation.period_s();
            let memory = match exp.controller.implementation {
                crate::controller::Implementation::Sampled {
                    derivative_filter_samples,
                    ..
                } => 1.0 + derivative_filter_samples,
                _ => 1.0,
            };
            let climb = mine
                .iter()
                .map(|s| match s.start {
                    ShotStart::Breakaway { x_m, .. } => {
                        (exp.controller.gains.ki * x_m * period).abs()
                    }
                    ShotStart::Known => 0.0,
                })
                .sum::<f64>()
                / mine.len() as f64;
            r.bias_n = first_passage_bias_n(sigma, climb * memory);
            r.climb_n = climb;
            // The bias is modelled, not measured: a quarter of it is left
            // as a systematic uncertainty of the level.
            r.stderr_n = r.stderr_n.hypot(0.25 * r.bias_n);
        }
        Some(r)
    });
    let noise = ControllerNoise::of(&shots, exp);
    Measured {
        t: t.to_vec(),
        x: x.to_vec(),
        sigma_x_m,
        shots,
        readings,
        noise,
    }
}

/// Least-squares line through the logged force over samples `a..=b`, the
/// standard deviation of the samples about it, and the same from their
/// median absolute deviation.
fn ramp(t: &[f64], u: &[f64], a: usize, b: usize) -> Option<((f64, f64, f64), f64, f64)> {
    let n = (b + 1).saturating_sub(a);
    if n < 2 {
        return None;
    }
    let t0 = t[b];
    let (mut st, mut su, mut stt, mut stu) = (0.0, 0.0, 0.0, 0.0);
    for k in a..=b {
        let dt = t[k] - t0;
        st += dt;
        su += u[k];
        stt += dt * dt;
        stu += dt * u[k];
    }
    let nf = n as f64;
    let den = nf * stt - st * st;
    let slope = if den > 0.0 {
        (nf * stu - st * su) / den
    } else {
        0.0
    };
    let u0 = (su - slope * st) / nf;
    let res: Vec<f64> = (a..=b).map(|k| u[k] - u0 - slope * (t[k] - t0)).collect();
    let ss: f64 = res.iter().map(|r| r * r).sum();
    let sd = if n > 2 { (ss / (nf - 2.0)).sqrt() } else { 0.0 };
    let robust = if n > 2 {
        1.4826 * crate::stats::mad(&res)
    } else {
        0.0
    };
    Some(((t0, u0, slope), sd, robust))
}

/// How far below the level (in the push's sense) the smooth force ramp is,
/// on average, at the period that breaks the mass free, when the force
/// carries noise of `sigma_n` per period and the ramp climbs `step_n` per
/// period: the noise in the controller's reading kicks the force past the
/// level before the ramp gets there. The first passage of a ramp through
/// Gaussian kicks, summed exactly (no sampling).
pub(crate) fn first_passage_bias_n(sigma_n: f64, step_n: f64) -> f64 {
    if !(sigma_n > 0.0 && step_n > 0.0) {
        return 0.0;
    }
    let phi = |z: f64| 0.5 * statrs::function::erf::erfc(-z / std::f64::consts::SQRT_2);
    // From 8 sigma below the level to 8 sigma past it, averaged over where
    // the ramp's periods fall against the level; less the same mean without
    // the kicks (the first period past the level), which the breakaway
    // force of the model already carries.
    let steps = ((16.0 * sigma_n / step_n).ceil() as usize + 2).min(1_000_000);
    const PHASES: usize = 8;
    let mut total = 0.0;
    for ph in 0..PHASES {
        let offset = (ph as f64 + 0.5) / PHASES as f64;
        let (mut survive, mut mean, mut clean) = (1.0, 0.0, None);
        for j in 0..=steps {
            let below = 8.0 * sigma_n - (j as f64 + offset) * step_n;
            if below < 0.0 && clean.is_none() {
                clean = Some(below);
            }
            let p = 1.0 - phi(below / sigma_n);
            mean += survive * p * below;
            survive *= 1.0 - p;
        }
        total += mean - clean.unwrap_or(0.0);
    }
    total / PHASES as f64
}

/// Breakaway readings of the level of direction `d` (from sticks on the
/// other side of the reference), with the standard error of their mean.
fn readings(a: &TraceAnalysis, exp: &Experiment, d: Direction) -> Option<Readings> {
    // A stop too short for the controller to settle reads the approach's
    // derivative along with the level (see [`settle_s`]): such readings
    // count only where the trace has no other.
    let settle = settle_s(exp);
    let towards = |settled: bool| -> Vec<(f64, f64)> {
        a.sticks
            .iter()
            .filter(|s| !settled || s.dwell_s >= settle)
            .filter_map(|s: &Stick| {
                let f = s.breakaway_force_n?;
                (f * d.sign() > 0.0).then_some((s.x_m, f))
            })
            .collect()
    };
    let mut sticks = towards(true);
    if sticks.is_empty() {
        sticks = towards(false);
    }
    if sticks.is_empty() {
        return None;
    }
    let n = sticks.len() as f64;
    let mean = sticks.iter().map(|s| s.1).sum::<f64>() / n;
    let var = if sticks.len() > 1 {
        sticks.iter().map(|s| (s.1 - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    // A reading is read off a ramp known to a force quantum and to a
    // logging interval's worth of the ramp: below that the spread means
    // nothing.
    let mean_x = sticks.iter().map(|s| s.0.abs()).sum::<f64>() / n;
    let ramp = exp.controller.gains.ki.abs() * mean_x * a.log_interval_s;
    let floor = exp.quantization.force_n.max(1e-4).hypot(ramp) / 12f64.sqrt();
    Some(Readings {
        sticks,
        stderr_n: var.sqrt().max(floor) / n.sqrt(),
        bias_n: 0.0,
        climb_n: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::friction::FrictionModel;
    use crate::synthetic::{rig_trace, LoggerOptions};
    use crate::trace::{analyze, AnalysisOptions};

    #[test]
    fn a_rest_logged_without_noise_is_a_quantum_s_uniform_error_and_noise_smooths_it() {
        let q = 2.5e-4;
        let uniform = q * q / 12.0;
        assert!((rest_variance_m2(q, 0.0) - uniform).abs() < 0.01 * uniform);
        // 0.2 quantum of noise leaves the first harmonic damped to 0.45:
        // an eighth of the variance.
        let at_02 = rest_variance_m2(q, 0.2 * q) / uniform;
        assert!((at_02 - 0.125).abs() < 0.005, "{at_02}");
        assert!(rest_variance_m2(q, 0.5 * q) < 1e-3 * uniform);
        // A start's median keeps the quantum's error, and its own scatter
        // falls with the plateau's length.
        assert_eq!(start_variance_m2(q, 0.0, 50), uniform);
        assert!(start_variance_m2(q, 1e-4, 10) > start_variance_m2(q, 1e-4, 100));
    }

    #[test]
    fn kicks_bring_a_breakaway_forward_by_about_their_spread() {
        assert_eq!(first_passage_bias_n(0.0, 0.001), 0.0);
        // A ramp as fast as the kicks are large: barely any head start.
        assert!(first_passage_bias_n(0.01, 0.05).abs() < 0.01);
        // A slow ramp through kicks of 0.01 N: the maximum of many tries,
        // about sqrt(2 ln n) sigma (n = 100 tries within a sigma: ~2.5-3).
        let b = first_passage_bias_n(0.01, 0.0001);
        assert!(b > 0.02 && b < 0.035, "{b}");
    }

    #[test]
    fn a_stick_settles_the_controller_once_its_slowest_filter_forgets() {
        // Eight samples per time constant: (8/9)^40 = 0.9 % < 1 % < (8/9)^39.
        let mut exp = Experiment::table_4_10();
        exp.controller.implementation = crate::controller::Implementation::Sampled {
            rate_hz: 200.0,
            position_filter_samples: 2.0,
            derivative_filter_samples: 8.0,
        };
        assert!(
            (settle_s(&exp) - 40.0 / 200.0).abs() < 1e-12,
            "{}",
            settle_s(&exp)
        );
        exp.controller.implementation = crate::controller::Implementation::Sampled {
            rate_hz: 200.0,
            position_filter_samples: 0.0,
            derivative_filter_samples: 0.0,
        };
        assert_eq!(settle_s(&exp), 0.0);
    }

    #[test]
    fn a_limit_cycle_gives_one_shot_per_slip_in_both_directions() {
        let exp = Experiment::table_4_10();
        let truth = FrictionModel::stiction(1.744, -1.439, 1.2, -1.0, 2.0, 3.0, 0.0).unwrap();
        let opts = LoggerOptions {
            noise_m: 1e-4,
            controller_noise_m: 1e-4,
            skip_s: 30.0,
            seed: 3,
            ..LoggerOptions::new(60.0, 100.0)
        };
        let trace = rig_trace(&truth, &exp, &opts).unwrap();
        let exp = exp.with_initial_state(None).unwrap();
        let a = analyze(
            &trace,
            &AnalysisOptions::for_quantum(exp.quantization.position_m),
        );
        let m = measure(&trace, &exp, &a);
        let plus = m
            .shots
            .iter()
            .filter(|s| s.direction() == Some(Direction::Positive))
            .count();
        let minus = m
            .shots
            .iter()
            .filter(|s| s.direction() == Some(Direction::Negative))
            .count();
        assert!(plus >= 3 && minus >= 3, "{plus} / {minus} shots");
        assert!(plus.abs_diff(minus) <= 1);
        for s in &m.shots {
            assert!(s.first < s.last && s.last <= m.t.len());
            assert!(m.t[s.first] <= s.mid_t_s && s.mid_t_s <= m.t[s.last - 1]);
        }
        // The controller's noise (0.4 quantum, no derivative filter) kicks
        // the force by about 0.025 N a flicker: the readings, their bias
        // taken back, are within 2 % of the level.
        let fs_plus = m.readings[0].as_ref().unwrap().level_n(1.0);
        assert!((fs_plus / 1.744 - 1.0).abs() < 0.02, "{fs_plus}");
    }
}
