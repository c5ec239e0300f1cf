//! The rig simulator: a [`Plant`] driven by the experiment's controller,
//! holding each force for one controller period.
//!
//! [`Simulator`] steps one controller period at a time so that callers
//! (fit, limit-cycle map, verification) can stop on their own conditions;
//! [`simulate`] is the convenience that records a whole [`Trajectory`].

use crate::controller::{
    quantize_nearest, quantize_output, Experiment, Implementation, InitialState, Law,
};
use crate::error::{Error, Result};
use crate::friction::{Direction, FrictionModel};
use crate::plant::{Mode, Plant, PlantState, Transition};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A located event of the motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    pub t_s: f64,
    pub x_m: f64,
    pub kind: EventKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    /// The velocity entered the zero band (the mass stops, or reverses when
    /// the force already exceeds the far static level).
    Stick { from: Direction },
    /// The mass broke free towards `to` under applied force `force_n`.
    Breakaway { to: Direction, force_n: f64 },
}

/// The running controller: filters, integrator and quantizers.
#[derive(Debug, Clone)]
pub struct ControllerState {
    law: Law,
    kp: f64,
    kd: f64,
    ki: f64,
    period: f64,
    sampled: bool,
    a_p: f64,
    a_d: f64,
    /// `a_d / period` (1/s): the derivative filter's gain on a difference,
    /// a product where a quotient would sit on every period's critical path.
    a_d_per_s: f64,
    pos_res: f64,
    vel_res: f64,
    force_res: f64,
    rounding: crate::controller::Rounding,
    limit: f64,
    /// Sampled: filtered error, filtered derivative, rectangular integral of
    /// the error. Continuous: `integ` holds `-y = ∫e`.
    e: f64,
    de: f64,
    integ: f64,
    started: bool,
    dither: Dither,
}

/// The rig's A/D noise as the controller's quantizers see it on average:
/// Gaussian noise of a fraction of a quantum or more before a quantizer
/// smooths its staircase into the line plus a ripple, each harmonic of the
/// sawtooth damped by `exp(-2π² k² σ² / q²)`. A fit that simulates the mean
/// behaviour of a noisy rig uses these instead of the hard quantizers: the
/// hard ones make the simulated path jump wherever a reading flips one
/// period earlier, a roughness of the cost (tens in chi-square on a long
/// log) that the rig, whose reading flickers anyway, does not have.
#[derive(Debug, Clone, Copy, Default)]
struct Dither {
    /// The ripple of the reading's and of the output's quantizer; `None`
    /// for a quantizer left hard.
    reading: Option<Ripple>,
    output: Option<Ripple>,
}

/// The sawtooth's harmonics that the noise leaves: `(-1)^k d_k / (πk)`
/// for `k = 1..=kept`, each damping `d_k` at least [`RIPPLE_FLOOR`].
#[derive(Debug, Clone, Copy, Default)]
struct Ripple {
    coef: [f64; HARMONICS],
    kept: usize,
    /// `1 / q`: a division is the slowest step of the quantizer's
    /// expectation.
    inv_q: f64,
}

const HARMONICS: usize = 4;

/// The damping below which a harmonic of the ripple is left out.
const RIPPLE_FLOOR: f64 = 1e-3;

/// Noise below this fraction of a quantum leaves the quantizer hard: the
/// few harmonics kept no longer describe its staircase.
pub const DITHER_MIN_QUANTA: f64 = 0.2;

fn damping(sd: f64, q: f64) -> Option<Ripple> {
    (q > 0.0 && sd >= DITHER_MIN_QUANTA * q).then(|| {
        let r = sd / q;
        let mut ripple = Ripple {
            inv_q: 1.0 / q,
            ..Ripple::default()
        };
        for i in 0..HARMONICS {
            let k = (i + 1) as f64;
            let d = (-2.0 * std::f64::consts::PI.powi(2) * k * k * r * r).exp();
            // A harmonic damped below RIPPLE_FLOOR moves the expectation
            // by less than a three-thousandth of a quantum; the dampings
            // fall with k.
            if d < RIPPLE_FLOOR {
                break;
            }
            let sign = if i % 2 == 0 { -1.0 } else { 1.0 };
            ripple.coef[i] = sign * d / (std::f64::consts::PI * k);
            ripple.kept = i + 1;
        }
        ripple
    })
}

/// `E[q round((y + n) / q)]` for `n ~ N(0, σ²)`, from the sawtooth's
/// Fourier series `round(t) - t = Σ (-1)^k sin(2πkt) / (πk)`.
///
/// Always inlined: it runs twice a controller period, and left to itself
/// the compiler calls it, whose saved registers cost a fifth of its work.
#[inline(always)]
fn expected_nearest(q: f64, y: f64, ripple: &Ripple) -> f64 {
    // With 0.45 quantum of noise or more no harmonic is left, and the
    // quantizer is the line.
    match ripple.kept {
        0 => return y,
        // The usual case (noise of 0.3-0.45 quantum keeps one harmonic)
        // needs no cosine for a recurrence.
        1 => return y + q * ripple.coef[0] * sin_turns(y * ripple.inv_q),
        _ => {}
    }
    let (s1, c1) = sin_cos_turns(y * ripple.inv_q);
    // sin(kθ) by the recurrence sin((k+1)θ) = 2 cos θ sin(kθ) - sin((k-1)θ).
    let (mut prev, mut cur) = (0.0, s1);
    let mut sum = 0.0;
    for &c in &ripple.coef[..ripple.kept] {
        sum += c * cur;
        (prev, cur) = (cur, 2.0 * c1 * cur - prev);
    }
    y + q * sum
}

/// The nearest integer, ties to even: adding and taking back 1.5·2^52
/// leaves no fraction (where `round` is a call into libm without SSE4.1).
#[inline]
fn round_half_even(t: f64) -> f64 {
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    if t.abs() < 1e15 {
        (t + SHIFT) - SHIFT
    } else {
        t.round()
    }
}

/// Taylor coefficients of `sin y / y` in `z = y²`, to `z^7`.
const SIN_OVER_Y: [f64; 8] = [
    1.0,
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
];

/// `sin 2πt`, reduced exactly to within a quarter turn of zero by the
/// turn's symmetries (`sin 2π(1/2 - r) = sin 2πr`), without a branch, and
/// summed from its Taylor series to `y^15`: within 1e-11 there.
#[inline]
fn sin_turns(t: f64) -> f64 {
    const S: [f64; 8] = SIN_OVER_Y;
    let r = t - round_half_even(t);
    let a = r.abs();
    let y = (a.min(0.5 - a) * std::f64::consts::TAU).copysign(r);
    let z = y * y;
    let z2 = z * z;
    let z4 = z2 * z2;
    y * ((S[0] + S[1] * z)
        + (S[2] + S[3] * z) * z2
        + ((S[4] + S[5] * z) + (S[6] + S[7] * z) * z2) * z4)
}

/// `(sin 2πt, cos 2πt)`. The turn reduces exactly (`t - round(t)`), so
/// only an eighth of a turn either side is left to a Taylor series, within
/// 2e-14 there (a ripple of at most a sixth of a quantum needs no more): a
/// fraction of the cost of libm's `sin_cos`, on the path every dithered
/// quantizer takes.
#[inline]
fn sin_cos_turns(t: f64) -> (f64, f64) {
    // Taylor coefficients of sin y / y and cos y in z = y², to z^6 (the
    // first seven of SIN_OVER_Y) and z^7: within 2e-14 and 1e-15 for
    // |y| <= π/4. Summed in Estrin's scheme, whose short dependency chains
    // the multiplier overlaps.
    const S: [f64; 8] = SIN_OVER_Y;
    const C: [f64; 8] = [
        1.0,
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
    ];
    let r = t - round_half_even(t);
    let quarter = round_half_even(4.0 * r);
    let y = (r - 0.25 * quarter) * std::f64::consts::TAU;
    let z = y * y;
    let z2 = z * z;
    let z4 = z2 * z2;
    let s = y * ((S[0] + S[1] * z) + (S[2] + S[3] * z) * z2 + ((S[4] + S[5] * z) + S[6] * z2) * z4);
    let c = (C[0] + C[1] * z)
        + (C[2] + C[3] * z) * z2
        + ((C[4] + C[5] * z) + (C[6] + C[7] * z) * z2) * z4;
    // The quadrant is as good as random from one call to the next, so it
    // selects by index, not by a branch the predictor would miss.
    let turn = [s, c, -s, -c];
    let k = (quarter as i64 & 3) as usize;
    (turn[k], turn[(k + 1) & 3])
}

impl ControllerState {
    pub fn new(exp: &Experiment) -> Self {
        let c = &exp.controller;
        let (sampled, a_p, a_d) = match c.implementation {
            Implementation::Sampled {
                position_filter_samples,
                derivative_filter_samples,
                ..
            } => (
                true,
                1.0 / (1.0 + position_filter_samples),
                1.0 / (1.0 + derivative_filter_samples),
            ),
            Implementation::Continuous { .. } => (false, 1.0, 1.0),
        };
        let q = &exp.quantization;
        ControllerState {
            law: c.law,
            kp: c.gains.kp,
            kd: c.gains.kd,
            ki: if matches!(c.law, Law::Pid) {
                c.gains.ki
            } else {
                0.0
            },
            period: c.implementation.period_s(),
            sampled,
            a_p,
            a_d,
            a_d_per_s: a_d / c.implementation.period_s(),
            pos_res: q.position_m,
            vel_res: q.velocity_mps,
            force_res: q.force_n,
            rounding: q.force_rounding,
            limit: c.force_limit_n.unwrap_or(f64::INFINITY),
            e: 0.0,
            de: 0.0,
            integ: 0.0,
            started: false,
            dither: Dither::default(),
        }
    }

    /// Makes the quantizers the expectations of a rig whose position
    /// reading carries A/D noise of `reading_sd_m` (m) and whose output sum
    /// carries the noise that reaches it, `output_sd_n` (N): see
    /// [`Dither`]. A quantizer whose noise is below
    /// [`DITHER_MIN_QUANTA`] of its quantum stays hard; zero noise on both
    /// restores the hard quantizers.
    pub fn set_dither(&mut self, reading_sd_m: f64, output_sd_n: f64) -> Result<()> {
        for (name, v) in [("reading_sd_m", reading_sd_m), ("output_sd_n", output_sd_n)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(crate::Error::param(name, ">= 0 and finite", v));
            }
        }
        self.dither = Dither {
            reading: damping(reading_sd_m, self.pos_res),
            output: damping(output_sd_n, self.force_res),
        };
        Ok(())
    }

    /// The position the controller reads at `x_m`.
    #[inline]
    pub fn reading_m(&self, x_m: f64) -> f64 {
        match &self.dither.reading {
            Some(d) => expected_nearest(self.pos_res, x_m, d),
            None => quantize_nearest(self.pos_res, x_m),
        }
    }

    /// Sets the state of a controller that has been holding the mass at rest
    /// at `x_m` with output `u_n`: the integrator is recovered from the force
    /// (`u = Kp e + Ki ∫e` at rest), the filters from the reading.
    pub fn set_at_rest(&mut self, x_m: f64, u_n: f64) {
        let e = -self.reading_m(x_m);
        self.e = e;
        self.de = 0.0;
        self.integ = if self.ki > 0.0 {
            (u_n - self.kp * e) / self.ki
        } else {
            0.0
        };
        self.started = true;
    }

    /// The integral of the error `∫e dt` (= `-y` of eq. 4.2).
    pub fn integral(&self) -> f64 {
        self.integ
    }

    /// Moves the force the integral contributes by `force_n` (N): the
    /// integral by `force_n / Ki` (nothing without an integral action).
    pub fn shift_integral_force(&mut self, force_n: f64) {
        if self.ki != 0.0 {
            self.integ += force_n / self.ki;
        }
    }

    /// Computes the force for the next period from the true state.
    #[inline]
    pub fn update(&mut self, x_m: f64, v_mps: f64) -> f64 {
        let x_meas = self.reading_m(x_m);
        let (e, de) = if self.sampled {
            let raw = -x_meas;
            if self.started {
                let e = self.a_p * raw + (1.0 - self.a_p) * self.e;
                let de = self.a_d_per_s * (e - self.e) + (1.0 - self.a_d) * self.de;
                self.integ += e * self.period;
                (e, de)
            } else {
                // The first sample runs the same update from the state the
                // program sets before the clock starts (e = x_d - x_meas(0),
                // de = 0, I = 0; App. B, RUNLSF, SPEC §3): the filters keep
                // e and de (written out, so no filter rounding enters), and
                // the integral already takes its first rectangle,
                // I_0 = e_0 T, so u_0 = Kp e_0 + Ki e_0 T.
                self.started = true;
                self.integ += raw * self.period;
                (raw, 0.0)
            }
        } else {
            if self.started {
                // y' = x: the integral advances with the reading held over the
                // last period (rectangular, converges as the step shrinks).
                self.integ += self.e * self.period;
            }
            self.started = true;
            (-x_meas, -quantize_nearest(self.vel_res, v_mps))
        };
        self.e = e;
        self.de = de;
        self.output(e, de, self.integ)
    }

    /// The force for filtered error `e`, derivative `de` and integral `integ`.
    #[inline]
    fn output(&self, e: f64, de: f64, integ: f64) -> f64 {
        let u = match self.law {
            Law::Pd => self.kp * e + self.kd * de,
            Law::Pid => self.kp * e + self.kd * de + self.ki * integ,
            Law::Compensated {
                fs_plus_tilde_n,
                fs_minus_tilde_n,
            } => {
                // eq. 5.6 with x~_H = -F~s-/Kp, x~_L = -F~s+/Kp (Appendix B's
                // RUNLSF): inside the extended band the proportional part is the
                // constant level, and zero within half a quantum of x = 0.
                let x_est = -e;
                let x_hi = -fs_minus_tilde_n / self.kp;
                let x_lo = -fs_plus_tilde_n / self.kp;
                let half_q = 0.5 * self.pos_res;
                if x_est < x_lo || x_est > x_hi {
                    self.kp * e + self.kd * de
                } else if x_est > half_q {
                    fs_minus_tilde_n + self.kd * de
                } else if x_est < -half_q {
                    fs_plus_tilde_n + self.kd * de
                } else {
                    self.kd * de
                }
            }
        };
        let u = u.clamp(-self.limit, self.limit);
        match &self.dither.output {
            Some(d) => {
                // floor(t) = round(t - 1/2) wherever it matters.
                let shift = match self.rounding {
                    crate::controller::Rounding::Nearest => 0.0,
                    crate::controller::Rounding::Floor => 0.5 * self.force_res,
                };
                expected_nearest(self.force_res, u - shift, d)
            }
            _ => quantize_output(self.force_res, u, self.rounding),
        }
    }

    /// Bounds `(lo, hi)` (N) of every output over the next `n` periods
    /// while the mass is held at `x_m` (moving at `v_mps` within the Karnopp
    /// band), from the controller's state: the
    /// filtered error moves monotonically from its value to the reading's,
    /// so the derivative stays within the larger of its own size and that
    /// gap per period, and the integral within `n` periods' worth of the
    /// error's range; a quantizer, hard or dithered, moves the sum by at
    /// most a quantum. `None` before the first period and under the
    /// compensated law, whose output has branches of its own.
    fn held_output_bounds(&self, x_m: f64, v_mps: f64, n: u64) -> Option<(f64, f64)> {
        if !self.started || matches!(self.law, Law::Compensated { .. }) {
            return None;
        }
        let raw = -self.reading_m(x_m);
        let (e_lo, e_hi) = (self.e.min(raw), self.e.max(raw));
        let mut de = self.de.abs().max((self.e - raw).abs() / self.period);
        if !self.sampled {
            de = de.max(quantize_nearest(self.vel_res, v_mps).abs());
        }
        let span_s = n as f64 * self.period;
        let i_lo = self.integ + (span_s * e_lo).min(0.0);
        let i_hi = self.integ + (span_s * e_hi).max(0.0);
        let lo = self.kp * e_lo - self.kd * de + self.ki * i_lo;
        let hi = self.kp * e_hi + self.kd * de + self.ki * i_hi;
        let pad = self.force_res + 1e-9 * (lo.abs() + hi.abs());
        Some((
            lo.clamp(-self.limit, self.limit) - pad,
            hi.clamp(-self.limit, self.limit) + pad,
        ))
    }

    /// With the mass held still at `x_m`, is the controller settled, so that
    /// every further update keeps `e` and `de` and only the integral grows by
    /// `e·T`? Then the output is a closed-form function of the step count.
    fn settled_at(&self, x_m: f64, v_mps: f64) -> bool {
        if !self.started {
            return false;
        }
        let raw = -self.reading_m(x_m);
        if self.sampled {
            let e = self.a_p * raw + (1.0 - self.a_p) * self.e;
            let de = self.a_d_per_s * (e - self.e) + (1.0 - self.a_d) * self.de;
            e == self.e && de == 0.0 && self.de == 0.0
        } else {
            // The continuous law's derivative is the measured velocity, held
            // in the band (zero, or the Karnopp band's edge).
            raw == self.e && -quantize_nearest(self.vel_res, v_mps) == self.de
        }
    }
}

/// One period skipped by [`Simulator::skip_stuck`]: the mass held still.
pub struct HeldPeriod<'c> {
    pub t0_s: f64,
    pub t1_s: f64,
    controller: &'c ControllerState,
}

impl HeldPeriod<'_> {
    /// The force applied over the period, as [`Simulator::step`] gives it.
    #[inline]
    pub fn u_n(&self) -> f64 {
        let c = self.controller;
        c.output(c.e, c.de, c.integ)
    }
}

/// One recorded sample (at the start of a controller period, with the force
/// applied over it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub x_m: f64,
    pub v_mps: f64,
    pub u_n: f64,
    pub friction_n: f64,
    pub stuck: bool,
}

/// The A/D noise of the controller's own position reading (SPEC §3):
/// Gaussian, added to the true position before the reading is quantized,
/// one draw per controller sample, from a seeded generator.
#[derive(Debug, Clone)]
struct ReadingNoise {
    rng: ChaCha8Rng,
    normal: Normal<f64>,
}

/// Steps plant and controller one period at a time.
#[derive(Debug, Clone)]
pub struct Simulator {
    plant: Plant,
    controller: ControllerState,
    state: PlantState,
    t_s: f64,
    period: f64,
    step: u64,
    noise: Option<ReadingNoise>,
}

impl Simulator {
    /// Starts from the experiment's initial state (at rest at 0 if none).
    pub fn new(model: &FrictionModel, exp: &Experiment) -> Self {
        let init = exp.initial_state.unwrap_or(InitialState {
            x_m: 0.0,
            v_mps: 0.0,
        });
        Self::from_state(model, exp, init.x_m, init.v_mps)
    }

    /// Starts from position and velocity with a fresh controller.
    pub fn from_state(model: &FrictionModel, exp: &Experiment, x_m: f64, v_mps: f64) -> Self {
        let period = exp.controller.implementation.period_s();
        let plant = Plant::new(model, exp.mass_kg, period);
        let state = plant.state(x_m, v_mps);
        Simulator {
            plant,
            controller: ControllerState::new(exp),
            state,
            t_s: 0.0,
            period,
            step: 0,
            noise: None,
        }
    }

    /// Makes the controller read the position through Gaussian A/D noise of
    /// `rms_m` (m, one sigma), added before the reading is quantized, drawn
    /// once per controller sample from a ChaCha8 generator seeded with
    /// `seed` (SPEC §3: a real rig acts on its noisy reading). `rms_m = 0`
    /// turns it off. Only the controller's reading is noisy: the plant and
    /// the recorded samples keep the true position.
    pub fn set_controller_noise(&mut self, rms_m: f64, seed: u64) -> Result<()> {
        if !(rms_m >= 0.0 && rms_m.is_finite()) {
            return Err(Error::param("controller_noise_m", ">= 0", rms_m));
        }
        self.noise = if rms_m > 0.0 {
            Some(ReadingNoise {
                rng: ChaCha8Rng::seed_from_u64(seed),
                normal: Normal::new(0.0, rms_m).expect("sigma is positive and finite"),
            })
        } else {
            None
        };
        Ok(())
    }

    /// Whether the controller reads the position through noise.
    pub fn has_controller_noise(&self) -> bool {
        self.noise.is_some()
    }

    /// Starts at rest at `x_m` under a controller that is applying `u_n`
    /// (a measured stick plateau), the mass having arrived from `entered_from`.
    pub fn at_rest(
        model: &FrictionModel,
        exp: &Experiment,
        x_m: f64,
        u_n: f64,
        entered_from: Option<Direction>,
    ) -> Self {
        let mut sim = Self::from_state(model, exp, x_m, 0.0);
        sim.state = sim.plant.at_rest(x_m, entered_from);
        sim.controller.set_at_rest(x_m, u_n);
        sim
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }
    pub fn state(&self) -> &PlantState {
        &self.state
    }
    pub fn period_s(&self) -> f64 {
        self.period
    }
    /// The running controller, to set its state (a shot started mid-trace).
    pub fn controller_mut(&mut self) -> &mut ControllerState {
        &mut self.controller
    }
    pub fn controller(&self) -> &ControllerState {
        &self.controller
    }

    /// Advances one controller period; events go to `on_event`. Returns the
    /// sample at the start of the period (state before, force applied).
    #[inline]
    pub fn step(&mut self, on_event: &mut impl FnMut(Event)) -> Sample {
        self.step_applying(|u| u, on_event)
    }

    /// [`Simulator::step`], the controller updated as ever, but the plant
    /// given `applied(u)` for this period instead of the controller's `u`:
    /// a shot that starts mid-trace applies the mean breakaway force of
    /// its first period, which no controller state reproduces smoothly.
    #[inline]
    pub fn step_applying(
        &mut self,
        applied: impl FnOnce(f64) -> f64,
        on_event: &mut impl FnMut(Event),
    ) -> Sample {
        let x_read = match &mut self.noise {
            None => self.state.x_m,
            Some(n) => self.state.x_m + n.normal.sample(&mut n.rng),
        };
        let u = applied(self.controller.update(x_read, self.state.v_mps));
        let sample = Sample {
            t_s: self.t_s,
            x_m: self.state.x_m,
            v_mps: self.state.v_mps,
            u_n: u,
            friction_n: self.plant.friction_n(&self.state, u),
            stuck: self.is_stuck(u),
        };
        let t0 = self.t_s;
        self.plant
            .advance(&mut self.state, u, self.period, &mut |tr| {
                on_event(match tr {
                    Transition::EnterBand { dt_s, x_m, from } => Event {
                        t_s: t0 + dt_s,
                        x_m,
                        kind: EventKind::Stick { from },
                    },
                    Transition::LeaveBand { dt_s, x_m, to, u_n } => Event {
                        t_s: t0 + dt_s,
                        x_m,
                        kind: EventKind::Breakaway { to, force_n: u_n },
                    },
                })
            });
        self.step += 1;
        // Multiply rather than accumulate, so time does not drift over long
        // runs; through i64, whose conversion is one instruction where
        // u64's takes several (the count stays far below 2^63).
        self.t_s = self.step as i64 as f64 * self.period;
        sample
    }

    /// While the mass is held and the controller has settled, nothing
    /// changes from one period to the next but the integral: run those
    /// periods in a tight loop (the integral and a test that the force still
    /// holds the mass; nothing of the plant), up to `max_steps` and stopping
    /// before the period that breaks the mass free. Each skipped period goes
    /// to `on_period`, which can ask for its force. Bit for bit the same as
    /// [`Simulator::step`] over those periods, with no events (none
    /// happen). Returns the number of periods skipped: 0 if the mass is not
    /// held at rest or the controller is still settling, and always 0 when
    /// the controller reads through noise (its reading is not constant).
    ///
    /// On the rig's limit cycles the mass is stuck for most of each cycle,
    /// which is where a fit spends its simulator time.
    #[inline]
    pub fn skip_stuck(&mut self, max_steps: u64, on_period: &mut impl FnMut(&HeldPeriod)) -> u64 {
        // In the band under a holding force the plant keeps x and v (v may
        // sit at the Karnopp band's edge), so the controller sees the same
        // reading every period.
        if self.noise.is_some()
            || self.state.mode != Mode::Band
            || !self.controller.settled_at(self.state.x_m, self.state.v_mps)
        {
            return 0;
        }
        let (lo, hi) = self.plant.static_levels_n();
        let c = &mut self.controller;
        let (e, de) = (c.e, c.de);
        // Far enough inside the band that no clamp or rounding of the PID
        // sum can carry the force out of it (quantizing moves it by at most
        // one quantum); nearer the edges the exact output decides.
        let margin = 2.0 * c.force_res + 1e-9 * (lo.abs() + hi.abs());
        let (safe_lo, safe_hi) = (lo + margin, hi.min(c.limit) - margin);
        let pid = matches!(c.law, Law::Pid);
        let mut done = 0;
        while done < max_steps {
            // The same operations, in the same order, as `update`.
            let integ = c.integ + e * c.period;
            let sum = c.kp * e + c.kd * de + c.ki * integ;
            let surely_held = pid && sum > safe_lo && sum < safe_hi && sum > -c.limit;
            if !surely_held {
                let u = c.output(e, de, integ);
                if u != u.clamp(lo, hi) {
                    break;
                }
            }
            c.integ = integ;
            let t0 = self.t_s;
            self.step += 1;
            self.t_s = self.step as i64 as f64 * self.period;
            on_period(&HeldPeriod {
                t0_s: t0,
                t1_s: self.t_s,
                controller: c,
            });
            done += 1;
        }
        done
    }

    /// Whether the mass, held now, surely stays held over the next `n`
    /// periods: every output the controller can give over them lies
    /// strictly between the static levels (see
    /// `ControllerState::held_output_bounds`), so the plant keeps its
    /// position and velocity through all of them. Where it cannot tell, or
    /// the reading is noisy, false.
    pub fn stays_stuck_for(&self, n: u64) -> bool {
        if self.noise.is_some() || self.state.mode != Mode::Band {
            return false;
        }
        let (fs_lo, fs_hi) = self.plant.static_levels_n();
        self.controller
            .held_output_bounds(self.state.x_m, self.state.v_mps, n)
            .is_some_and(|(lo, hi)| lo > fs_lo && hi < fs_hi)
    }

    /// Held in the band by the static levels under force `u`.
    fn is_stuck(&self, u: f64) -> bool {
        self.state.mode == Mode::Band && self.plant.friction_n(&self.state, u) == u
    }
}

/// What [`simulate`] records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    /// Every controller period.
    EveryPeriod,
    /// At most one sample per interval (s), on the controller's grid.
    Every(f64),
    /// Events only.
    EventsOnly,
}

/// Options of [`simulate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    pub duration_s: f64,
    pub record: Record,
}

impl SimOptions {
    pub fn new(duration_s: f64, record: Record) -> Result<Self> {
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= 1e6) {
            return Err(Error::param(
                "duration_s",
                "a duration in (0, 1e6] s",
                duration_s,
            ));
        }
        if let Record::Every(dt) = record {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(Error::param("record_every_s", "> 0", dt));
            }
        }
        Ok(SimOptions { duration_s, record })
    }
}

/// A simulated run: samples as columns, plus the located events.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    pub t_s: Vec<f64>,
    pub x_m: Vec<f64>,
    pub v_mps: Vec<f64>,
    pub u_n: Vec<f64>,
    pub friction_n: Vec<f64>,
    pub stuck: Vec<bool>,
    pub events: Vec<Event>,
}

impl Trajectory {
    fn push(&mut self, s: &Sample) {
        self.t_s.push(s.t_s);
        self.x_m.push(s.x_m);
        self.v_mps.push(s.v_mps);
        self.u_n.push(s.u_n);
        self.friction_n.push(s.friction_n);
        self.stuck.push(s.stuck);
    }
    pub fn len(&self) -> usize {
        self.t_s.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
    /// Events with a positive dwell: (stick event, breakaway event) pairs.
    pub fn sticks(&self) -> Vec<(Event, Option<Event>)> {
        sticks_of(&self.events)
    }
}

/// [`Trajectory::sticks`] of a run's `events`.
pub fn sticks_of(events: &[Event]) -> Vec<(Event, Option<Event>)> {
    let mut out = Vec::new();
    let mut open: Option<Event> = None;
    for e in events {
        match e.kind {
            EventKind::Stick { .. } => open = Some(*e),
            EventKind::Breakaway { .. } => {
                if let Some(s) = open.take() {
                    if e.t_s > s.t_s {
                        out.push((s, Some(*e)));
                    }
                }
            }
        }
    }
    if let Some(s) = open {
        out.push((s, None));
    }
    out
}

/// Simulates `model` under the experiment's controller from its initial state.
pub fn simulate(model: &FrictionModel, exp: &Experiment, options: &SimOptions) -> Trajectory {
    let mut sim = Simulator::new(model, exp);
    run(&mut sim, options)
}

/// Runs an already-positioned simulator for `options.duration_s` more.
pub fn run(sim: &mut Simulator, options: &SimOptions) -> Trajectory {
    run_until(sim, options, &mut |_| false)
}

/// [`run`], ended early where `done`, asked with the events so far after
/// each period that adds one, says the run has shown what it was for.
pub fn run_until(
    sim: &mut Simulator,
    options: &SimOptions,
    done: &mut dyn FnMut(&[Event]) -> bool,
) -> Trajectory {
    let period = sim.period_s();
    let n = (options.duration_s / period).round().max(1.0) as u64;
    let mut traj = Trajectory::default();
    let every = match options.record {
        Record::EveryPeriod => Some(1u64),
        Record::Every(dt) => Some(((dt / period).round() as u64).max(1)),
        Record::EventsOnly => None,
    };
    if let Some(k) = every {
        let cap = (n / k + 2) as usize;
        traj.t_s.reserve(cap);
        traj.x_m.reserve(cap);
        traj.v_mps.reserve(cap);
        traj.u_n.reserve(cap);
        traj.friction_n.reserve(cap);
        traj.stuck.reserve(cap);
    }
    let mut events = Vec::new();
    let (mut i, mut held) = (0u64, false);
    while i < n {
        if held {
            // Held: the tight loop, recording the same samples `step` would.
            let (x_m, v_mps) = (sim.state().x_m, sim.state().v_mps);
            let skipped = sim.skip_stuck(n - i, &mut |p| {
                if every.is_some_and(|k| i % k == 0) {
                    let u_n = p.u_n();
                    traj.push(&Sample {
                        t_s: p.t0_s,
                        x_m,
                        v_mps,
                        u_n,
                        friction_n: u_n,
                        stuck: true,
                    });
                }
                i += 1;
            });
            held = false;
            if skipped > 0 {
                continue;
            }
        }
        let before = events.len();
        let s = sim.step(&mut |e| events.push(e));
        if every.is_some_and(|k| i % k == 0) {
            traj.push(&s);
        }
        held = s.stuck;
        i += 1;
        if events.len() > before && done(&events) {
            break;
        }
    }
    traj.events = events;
    traj
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `E[q round((y + n) / q)]` exactly: each level `j q` weighed by the
    /// Gaussian's mass between its rounding edges.
    fn gaussian_expectation(q: f64, y: f64, sd: f64) -> f64 {
        let phi = |x: f64| 0.5 * statrs::function::erf::erfc(-x / std::f64::consts::SQRT_2);
        let centre = (y / q).round() as i64;
        (centre - 20..=centre + 20)
            .map(|j| {
                let (lo, hi) = ((j as f64 - 0.5) * q, (j as f64 + 0.5) * q);
                j as f64 * q * (phi((hi - y) / sd) - phi((lo - y) / sd))
            })
            .sum()
    }

    #[test]
    fn sin_cos_in_turns_agrees_with_the_library() {
        for i in -20_000..20_000 {
            let t = i as f64 * 0.000_731 + 0.1;
            let (s, c) = sin_cos_turns(t);
            let (ws, wc) = (std::f64::consts::TAU * t).sin_cos();
            // The library's argument 2πt carries its own rounding, about
            // 2π|t| ulp of the angle.
            let tol = 2e-14 + 4e-16 * std::f64::consts::TAU * t.abs();
            assert!(
                (s - ws).abs() < tol && (c - wc).abs() < tol,
                "{t}: {s} {ws} {c} {wc}"
            );
        }
        assert_eq!(sin_cos_turns(0.0), (0.0, 1.0));
        assert_eq!(sin_cos_turns(0.25).0, 1.0);
        assert_eq!(sin_cos_turns(-0.5).1, -1.0);
    }

    #[test]
    fn the_sine_of_a_turn_is_the_sine() {
        for k in -4000..=4000 {
            let t = k as f64 * 0.000_731 + 1e-3;
            let want = (std::f64::consts::TAU * t).sin();
            assert!((sin_turns(t) - want).abs() <= 1e-11, "t {t}");
        }
        assert_eq!(sin_turns(0.0), 0.0);
        assert_eq!(sin_turns(0.5), 0.0);
    }

    #[test]
    fn a_dithered_quantizer_is_the_gaussian_expectation_of_the_hard_one() {
        let q = 2.45e-4;
        for r in [0.2, 0.3, 0.5] {
            let damp = damping(r * q, q).expect("above the dither floor");
            for k in 0..40 {
                let y = -3.0 * q + k as f64 * 0.1537 * q;
                let (got, want) = (
                    expected_nearest(q, y, &damp),
                    gaussian_expectation(q, y, r * q),
                );
                // The harmonics left out (damped below RIPPLE_FLOOR, and
                // past the fourth) are each below RIPPLE_FLOOR / π of a
                // quantum.
                assert!(
                    (got - want).abs() < 2.0 * RIPPLE_FLOOR / std::f64::consts::PI * q,
                    "r {r} y {y}: {got} vs {want}"
                );
            }
        }
        assert!(
            damping(0.1 * q, q).is_none(),
            "below the floor the quantizer stays hard"
        );
    }

    /// Wherever `stays_stuck_for(n)` says so, stepping the next `n` periods
    /// keeps the mass where it is: checked along a limit cycle of the rig
    /// with filters (so the controller is rarely settled), with hard and
    /// with dithered quantizers, at horizons short and long.
    #[test]
    fn a_mass_said_to_stay_stuck_stays_stuck() {
        let c = crate::controller::ControllerConfig::new(
            Law::Pid,
            crate::controller::Gains {
                kp: 18.0,
                kd: 0.8,
                ki: 25.0,
            },
            Implementation::Sampled {
                rate_hz: 200.0,
                position_filter_samples: 1.0,
                derivative_filter_samples: 5.0,
            },
            Some(7.6),
        )
        .unwrap();
        let exp = Experiment::new(
            0.8,
            c,
            crate::controller::Quantization::RIG,
            Experiment::table_4_10().initial_state,
        )
        .unwrap();
        let model = FrictionModel::stiction(1.6, -1.8, 0.9, -1.0, 1.5, 0.6, 0.0).unwrap();
        let (mut said, mut held_then_broke) = (0, 0);
        for (reading, output) in [(0.0, 0.0), (0.5, 0.6)] {
            let mut sim = Simulator::new(&model, &exp);
            sim.controller_mut()
                .set_dither(
                    reading * exp.quantization.position_m,
                    output * exp.quantization.force_n,
                )
                .unwrap();
            for k in 0..40_000u64 {
                let n = [5, 60, 400][(k % 3) as usize];
                if k % 7 == 0 && sim.stays_stuck_for(n) {
                    said += 1;
                    let mut probe = sim.clone();
                    let held = *probe.state();
                    let moved = (0..n).any(|_| {
                        probe.step(&mut |_| {});
                        let s = probe.state();
                        s.x_m != held.x_m || s.v_mps != held.v_mps
                    });
                    if moved {
                        held_then_broke += 1;
                    }
                }
                sim.step(&mut |_| {});
            }
        }
        assert!(said > 100, "the bound is tight enough to be used: {said}");
        assert_eq!(held_then_broke, 0, "of {said}");
    }

    #[test]
    fn a_run_until_ends_where_it_is_told_and_is_the_whole_run_so_far() {
        let exp = Experiment::table_4_10();
        let model = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
        let options = SimOptions::new(120.0, Record::EveryPeriod).unwrap();
        let whole = run(&mut Simulator::new(&model, &exp), &options);
        assert!(whole.events.len() > 8, "{} events", whole.events.len());
        let part = run_until(&mut Simulator::new(&model, &exp), &options, &mut |e| {
            e.len() >= 6
        });
        assert_eq!(part.events.len(), 6);
        assert_eq!(part.events[..], whole.events[..6]);
        let n = part.len();
        assert!(n < whole.len(), "{n} of {}", whole.len());
        assert_eq!(part.x_m[..], whole.x_m[..n]);
        assert_eq!(part.u_n[..], whole.u_n[..n]);
    }

    #[test]
    fn a_controller_without_noise_keeps_its_hard_quantizers() {
        let exp = Experiment::table_4_10();
        let mut c = ControllerState::new(&exp);
        let q = exp.quantization.position_m;
        assert_eq!(c.reading_m(0.3 * q), 0.0);
        c.set_dither(0.0, 0.0).unwrap();
        assert_eq!(c.reading_m(0.3 * q), 0.0);
        c.set_dither(0.5 * q, 0.0).unwrap();
        assert!((c.reading_m(0.3 * q) - 0.3 * q).abs() < 0.01 * q);
        assert!(c.set_dither(-1.0, 0.0).is_err());
        assert!(c.set_dither(0.0, f64::NAN).is_err());
    }
    use crate::controller::Experiment;

    /// Per-period forces of a run, stepping every period or skipping sticks.
    fn forces(model: &FrictionModel, exp: &Experiment, skip: bool, n: u64) -> (Vec<f64>, u64) {
        let mut sim = Simulator::new(model, exp);
        let mut u = Vec::with_capacity(n as usize);
        let (mut held, mut skipped) = (false, 0);
        while (u.len() as u64) < n {
            if skip && held {
                let k = sim.skip_stuck(n - u.len() as u64, &mut |p| u.push(p.u_n()));
                skipped += k;
                if k > 0 {
                    continue;
                }
            }
            let s = sim.step(&mut |_| {});
            held = s.stuck;
            u.push(s.u_n);
        }
        (u, skipped)
    }

    /// SPEC §3: the sampled controller's first sample already integrates,
    /// `u_0 = Kp e_0 + Ki e_0 T` (RUNLSF computes `IEN = IEO + EN*PER`
    /// before `VOLT`): for Kp = 25, Ki = 35, x0 = 0.2 m at 200 Hz the
    /// standing offset is `Ki e_0 T = -0.035 N`.
    #[test]
    fn the_first_sample_integrates() {
        use crate::controller::{ControllerConfig, Gains, Quantization, Rounding};
        let sampled = Implementation::Sampled {
            rate_hz: 200.0,
            position_filter_samples: 0.0,
            derivative_filter_samples: 0.0,
        };
        let (kp, ki, t) = (25.0, 35.0, 0.005);
        let exact = Quantization::NONE;
        let exp = |q: Quantization| {
            Experiment::new(
                1.375,
                ControllerConfig::new(Law::Pid, Gains { kp, kd: 0.5, ki }, sampled, None).unwrap(),
                q,
                Some(InitialState {
                    x_m: 0.2,
                    v_mps: 0.0,
                }),
            )
            .unwrap()
        };
        let model = FrictionModel::coulomb(1.744, -1.439, 4.0, 3.0, 0.0).unwrap();
        let mut sim = Simulator::new(&model, &exp(exact));
        let s = sim.step(&mut |_| {});
        let e0 = -0.2;
        assert_eq!(s.u_n, kp * e0 + ki * (e0 * t));
        assert!((s.u_n - (-5.0 - 0.035)).abs() < 1e-12, "{}", s.u_n);
        assert_eq!(sim.controller().integral(), e0 * t);
        // The rig's quantized reading and truncating D/A: the reading's
        // error integrates, then the output is floored.
        let rig = exp(Quantization::RIG);
        let mut sim = Simulator::new(&model, &rig);
        let s = sim.step(&mut |_| {});
        let e0 = -quantize_nearest(Quantization::RIG.position_m, 0.2);
        let want = quantize_output(
            Quantization::RIG.force_n,
            kp * e0 + 0.5 * 0.0 + ki * (e0 * t),
            Rounding::Floor,
        );
        assert_eq!(s.u_n, want);
    }

    /// With controller noise the reading flickers, so nothing is skipped;
    /// `simulate` then steps every period and still records what stepping
    /// records, draw for draw.
    #[test]
    fn a_noisy_reading_is_never_skipped() {
        let exp = Experiment::table_4_10();
        let model = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
        let mut sim = Simulator::new(&model, &exp);
        sim.set_controller_noise(1e-4, 3).unwrap();
        assert!(sim.has_controller_noise());
        let mut stepped = sim.clone();
        let (mut held_tried, mut i) = (0, 0);
        while i < 20_000 {
            let s = sim.step(&mut |_| {});
            if s.stuck {
                held_tried += 1;
                assert_eq!(sim.skip_stuck(1000, &mut |_| {}), 0);
            }
            let r = stepped.step(&mut |_| {});
            assert_eq!(s, r);
            i += 1;
        }
        assert!(held_tried > 1000, "the mass should stick: {held_tried}");
        assert!(sim.set_controller_noise(-1.0, 0).is_err());
        sim.set_controller_noise(0.0, 0).unwrap();
        assert!(!sim.has_controller_noise());
    }

    /// `simulate` (which skips held periods) records what stepping records.
    #[test]
    fn simulate_records_what_stepping_records() {
        let exp = Experiment::table_4_10();
        let model = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
        let opts = SimOptions::new(120.0, Record::EveryPeriod).unwrap();
        let fast = simulate(&model, &exp, &opts);
        let mut sim = Simulator::new(&model, &exp);
        let mut slow = Trajectory::default();
        let mut events = Vec::new();
        for _ in 0..fast.len() {
            let s = sim.step(&mut |e| events.push(e));
            slow.push(&s);
        }
        slow.events = events;
        assert_eq!(fast, slow);
    }

    /// Skipping through a stick is the same motion as stepping through it,
    /// bit for bit: one changed rounding at a quantum edge would shift a
    /// breakaway and, on a limit cycle, everything after it.
    #[test]
    fn skipping_sticks_reproduces_stepping() {
        let exp = Experiment::table_4_10();
        let n = (240.0 / exp.controller.implementation.period_s()) as u64;
        for model in [
            FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap(),
            // A Karnopp band: held at the band's edge velocity.
            FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.01).unwrap(),
            FrictionModel::coulomb(1.744, -1.439, 4.0, 3.0, 0.0).unwrap(),
            FrictionModel::exponential(1.744, -1.439, 0.35, -0.3, 0.02, -0.03, 4.0, 3.0, 0.0)
                .unwrap(),
        ] {
            let (a, _) = forces(&model, &exp, false, n);
            let (b, skipped) = forces(&model, &exp, true, n);
            assert!(
                skipped > n / 2,
                "{model:?}: only {skipped} of {n} periods skipped"
            );
            assert_eq!(a, b, "{model:?}: skipping changed the forces");
        }
        // The dissertation's continuous implementation (Table 4.6), whose
        // derivative is the quantized velocity, held at the Karnopp edge.
        let cont = Experiment::new(
            1.0,
            crate::controller::ControllerConfig::new(
                Law::Pid,
                crate::controller::Gains {
                    kp: 10.0,
                    kd: 10.0,
                    ki: 100.0,
                },
                Implementation::Continuous { step_s: 1e-3 },
                None,
            )
            .unwrap(),
            crate::controller::Quantization::DISSERTATION,
            Some(InitialState {
                x_m: 0.3,
                v_mps: 0.0,
            }),
        )
        .unwrap();
        let n = 20_000;
        for alpha in [0.0, 0.01] {
            let model = FrictionModel::stiction(1.0, -1.0, 0.8, -0.8, 0.0, 0.0, alpha).unwrap();
            let (a, _) = forces(&model, &cont, false, n);
            let (b, skipped) = forces(&model, &cont, true, n);
            assert!(skipped > 0, "continuous, alpha {alpha}: nothing skipped");
            assert_eq!(
                a, b,
                "continuous, alpha {alpha}: skipping changed the forces"
            );
        }
    }
}
