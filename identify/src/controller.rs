//! Controllers of §3 (PD, eq. 3.1), §4 (PID, eq. 4.1-4.3) and §5 (PD +
//! nonlinear compensation, eq. 5.1-5.8), in the two implementations the
//! product needs:
//!
//! - [`Implementation::Continuous`]: the dissertation's simulations
//!   (Appendix A). Force from quantized x and v, quantized itself. We update
//!   it on a fine internal grid (`step_s`, default 0.1 ms) and hold it between
//!   updates; results converge as the step shrinks.
//! - [`Implementation::Sampled`]: the rig (Appendix B). Position read with the
//!   rig's resolution, filtered error, filtered finite-difference derivative,
//!   rectangular integral, saturation, output rounding, zero-order hold.
//!
//! Reference `x_d = 0` throughout, error `e = -x`.

use crate::error::{finite, Error, Result};

/// Which control law the rig runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    /// eq. 3.1.
    Pd,
    /// eq. 4.1-4.3.
    Pid,
    /// eq. 5.1, 5.4, 5.6-5.8, with the compensator's force levels
    /// `F~s+ > 0 > F~s-` (N).
    Compensated {
        fs_plus_tilde_n: f64,
        fs_minus_tilde_n: f64,
    },
}

impl Law {
    pub fn name(&self) -> &'static str {
        match self {
            Law::Pd => "pd",
            Law::Pid => "pid",
            Law::Compensated { .. } => "compensated",
        }
    }
}

/// How the D/A converts the computed force to an output level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rounding {
    /// Round to the nearest level (Appendix A's `Q`).
    Nearest,
    /// Truncate downwards, as the rig's `IFIX(VOLT + 2048)` does (Appendix B).
    Floor,
}

/// Resolutions of measurement and output. A resolution of 0 means none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantization {
    pub position_m: f64,
    /// Used by the continuous implementation only (the rig differentiates
    /// the quantized position).
    pub velocity_mps: f64,
    pub force_n: f64,
    pub force_rounding: Rounding,
}

impl Quantization {
    pub const NONE: Quantization = Quantization {
        position_m: 0.0,
        velocity_mps: 0.0,
        force_n: 0.0,
        force_rounding: Rounding::Nearest,
    };

    /// The rig of §3.2: 0.000245 m, 0.0037 N, truncating D/A.
    pub const RIG: Quantization = Quantization {
        position_m: 0.000245,
        velocity_mps: 0.0,
        force_n: 0.0037,
        force_rounding: Rounding::Floor,
    };

    /// The simulations of §4.2 and §5.4: 0.00025 m, 0.01 m/s, 0.005 N.
    pub const DISSERTATION: Quantization = Quantization {
        position_m: 0.00025,
        velocity_mps: 0.01,
        force_n: 0.005,
        force_rounding: Rounding::Nearest,
    };

    pub fn new(
        position_m: f64,
        velocity_mps: f64,
        force_n: f64,
        force_rounding: Rounding,
    ) -> Result<Self> {
        for (f, v) in [
            ("quantization.position_m", position_m),
            ("quantization.velocity_mps", velocity_mps),
            ("quantization.force_n", force_n),
        ] {
            finite(f, v)?;
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::param(f, "a resolution in [0, 1] (0 = none)", v));
            }
        }
        Ok(Quantization {
            position_m,
            velocity_mps,
            force_n,
            force_rounding,
        })
    }
}

/// Appendix A's `Q`: round to the nearest multiple of `res` (half away from
/// zero); `res = 0` leaves the value alone.
#[inline]
pub fn quantize_nearest(res: f64, value: f64) -> f64 {
    if res > 0.0 {
        res * round_half_away(value / res)
    } else {
        value
    }
}

#[inline]
pub(crate) fn quantize_output(res: f64, value: f64, rounding: Rounding) -> f64 {
    if res > 0.0 {
        match rounding {
            Rounding::Nearest => res * round_half_away(value / res),
            Rounding::Floor => res * floor(value / res),
        }
    } else {
        value
    }
}

/// Where the output first passes a static level: `(threshold, level)`, the
/// controller's sum from which the quantized output lies beyond `fs_n`
/// (towards `sign`), and that first output level. The output is a multiple
/// of `res`, so the physics sees a static level only through the quantum it
/// falls in: every level between the same two outputs breaks away at the
/// same sum.
pub fn breakaway_threshold(res: f64, rounding: Rounding, fs_n: f64, sign: f64) -> (f64, f64) {
    if !(res > 0.0) {
        return (fs_n, fs_n);
    }
    // The first output level strictly beyond fs_n, as the quantizer
    // computes it (res * k): division rounds, so settle k by comparison.
    let mut k = (fs_n / res).floor();
    while sign * (res * k - fs_n) <= 0.0 {
        k += sign;
    }
    while sign * (res * (k - sign) - fs_n) > 0.0 {
        k -= sign;
    }
    let threshold = match (rounding, sign > 0.0) {
        (Rounding::Nearest, _) => res * (k - 0.5 * sign),
        // floor(s / res) >= k from s = res k on; floor(s / res) <= k below res (k + 1).
        (Rounding::Floor, true) => res * k,
        (Rounding::Floor, false) => res * (k + 1.0),
    };
    (threshold, res * k)
}

/// `x` truncated towards zero, through i64, where that is exact: below
/// 4e15 every f64 converts to i64 and back exactly through its integer
/// part (`None` above it, and for NaN).
#[inline]
fn trunc_exact(x: f64) -> Option<f64> {
    (x.abs() < 4.0e15).then_some(x as i64 as f64)
}

/// `f64::floor`, without the libm call that baseline x86-64 (no SSE4.1)
/// makes for it: quantizing is in every controller period.
#[inline]
fn floor(x: f64) -> f64 {
    let Some(t) = trunc_exact(x) else {
        return x.floor();
    };
    if t > x {
        t - 1.0
    } else if t == 0.0 {
        // Keep the sign of a zero, as `floor` does.
        0.0f64.copysign(x)
    } else {
        t
    }
}

/// `f64::round` (half away from zero), likewise.
#[inline]
fn round_half_away(x: f64) -> f64 {
    let Some(t) = trunc_exact(x) else {
        return x.round();
    };
    // x - t is exact: |x - t| < 1 and both have x's sign.
    let f = x - t;
    if f >= 0.5 {
        t + 1.0
    } else if f <= -0.5 {
        t - 1.0
    } else if t == 0.0 {
        // Keep the sign of the zero, as `round` does.
        0.0f64.copysign(x)
    } else {
        t
    }
}

/// Controller gains (SI: N/m, N·s/m, N/(m·s)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub kp: f64,
    pub kd: f64,
    pub ki: f64,
}

/// The implementation of the control law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Implementation {
    /// The dissertation's continuous-time simulation; `step_s` is the
    /// internal update interval of the force.
    Continuous { step_s: f64 },
    /// The rig's sampled controller. Filters are given as samples per time
    /// constant (`a = 1/(1+N)`, 0 = no filter).
    Sampled {
        rate_hz: f64,
        position_filter_samples: f64,
        derivative_filter_samples: f64,
    },
}

impl Implementation {
    pub const DEFAULT_CONTINUOUS_STEP_S: f64 = 1e-4;

    /// Interval between force updates (s).
    pub fn period_s(&self) -> f64 {
        match *self {
            Implementation::Continuous { step_s } => step_s,
            Implementation::Sampled { rate_hz, .. } => 1.0 / rate_hz,
        }
    }
}

/// Everything about the rig's controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    pub law: Law,
    pub gains: Gains,
    pub implementation: Implementation,
    /// Output saturation `|u| <= force_limit_n`; `None` = unlimited.
    pub force_limit_n: Option<f64>,
}

/// Largest gain accepted; larger ones are almost surely a unit mistake.
const MAX_GAIN: f64 = 1e6;

impl ControllerConfig {
    /// The RMS of the output sum per unit RMS of white noise on the
    /// position reading (N/m): `Kp e + Kd de` through the sampled law's
    /// filters (the integral's slow walk left out, as a stick's force ramp
    /// takes it up); `Kp` for the continuous law, whose derivative is read
    /// from the velocity.
    pub fn reading_noise_gain(&self) -> f64 {
        let Gains { kp, kd, .. } = self.gains;
        match self.implementation {
            Implementation::Continuous { .. } => kp,
            Implementation::Sampled {
                rate_hz,
                position_filter_samples,
                derivative_filter_samples,
            } => {
                let (a_p, a_d) = (
                    1.0 / (1.0 + position_filter_samples),
                    1.0 / (1.0 + derivative_filter_samples),
                );
                // The impulse response of one reading, summed in squares
                // until it has died away.
                let (mut e, mut de, mut sum) = (0.0_f64, 0.0_f64, 0.0);
                for k in 0..100_000 {
                    let raw = if k == 0 { 1.0 } else { 0.0 };
                    let e1 = a_p * raw + (1.0 - a_p) * e;
                    de = a_d * (e1 - e) * rate_hz + (1.0 - a_d) * de;
                    e = e1;
                    let y = kp * e + kd * de;
                    sum += y * y;
                    if k > 10 && y.abs() < 1e-12 * sum.sqrt() {
                        break;
                    }
                }
                sum.sqrt()
            }
        }
    }

    pub fn new(
        law: Law,
        gains: Gains,
        implementation: Implementation,
        force_limit_n: Option<f64>,
    ) -> Result<Self> {
        let Gains { kp, kd, ki } = gains;
        finite("controller.kp", kp)?;
        finite("controller.kd", kd)?;
        finite("controller.ki", ki)?;
        if !(kp > 0.0 && kp <= MAX_GAIN) {
            return Err(Error::param("controller.kp", "a gain in (0, 1e6] N/m", kp));
        }
        if !(0.0..=MAX_GAIN).contains(&kd) {
            return Err(Error::param(
                "controller.kd",
                "a gain in [0, 1e6] N·s/m",
                kd,
            ));
        }
        if !(0.0..=MAX_GAIN).contains(&ki) {
            return Err(Error::param(
                "controller.ki",
                "a gain in [0, 1e6] N/(m·s)",
                ki,
            ));
        }
        match law {
            Law::Pid if ki == 0.0 => {
                return Err(Error::param("controller.ki", "> 0 for a pid law", ki));
            }
            Law::Compensated {
                fs_plus_tilde_n,
                fs_minus_tilde_n,
            } => {
                finite("controller.fs_plus_tilde_n", fs_plus_tilde_n)?;
                finite("controller.fs_minus_tilde_n", fs_minus_tilde_n)?;
                if !(fs_plus_tilde_n > 0.0) {
                    return Err(Error::param(
                        "controller.fs_plus_tilde_n",
                        "> 0",
                        fs_plus_tilde_n,
                    ));
                }
                if !(fs_minus_tilde_n < 0.0) {
                    return Err(Error::param(
                        "controller.fs_minus_tilde_n",
                        "< 0",
                        fs_minus_tilde_n,
                    ));
                }
            }
            _ => {}
        }
        match implementation {
            Implementation::Continuous { step_s } => {
                finite("controller.step_s", step_s)?;
                if !(1e-7..=0.1).contains(&step_s) {
                    return Err(Error::param(
                        "controller.step_s",
                        "an update interval in [1e-7, 0.1] s",
                        step_s,
                    ));
                }
            }
            Implementation::Sampled {
                rate_hz,
                position_filter_samples,
                derivative_filter_samples,
            } => {
                finite("controller.rate_hz", rate_hz)?;
                if !(1.0..=1e6).contains(&rate_hz) {
                    return Err(Error::param(
                        "controller.rate_hz",
                        "a rate in [1, 1e6] Hz",
                        rate_hz,
                    ));
                }
                for (f, n) in [
                    (
                        "controller.position_filter_samples",
                        position_filter_samples,
                    ),
                    (
                        "controller.derivative_filter_samples",
                        derivative_filter_samples,
                    ),
                ] {
                    finite(f, n)?;
                    if !(0.0..=1e6).contains(&n) {
                        return Err(Error::param(
                            f,
                            "samples per time constant in [0, 1e6] (0 = no filter)",
                            n,
                        ));
                    }
                }
            }
        }
        if let Some(lim) = force_limit_n {
            finite("controller.force_limit_n", lim)?;
            if !(lim > 0.0) {
                return Err(Error::param(
                    "controller.force_limit_n",
                    "> 0 (omit for no limit)",
                    lim,
                ));
            }
        }
        Ok(ControllerConfig {
            law,
            gains,
            implementation,
            force_limit_n,
        })
    }
}

/// The state the experiment starts from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialState {
    pub x_m: f64,
    pub v_mps: f64,
}

/// What a rig ran with: SPEC §6's experiment metadata.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Experiment {
    pub mass_kg: f64,
    pub controller: ControllerConfig,
    pub quantization: Quantization,
    /// `None`: the trace starts on the cycle from an unknown state.
    pub initial_state: Option<InitialState>,
}

impl Experiment {
    pub fn new(
        mass_kg: f64,
        controller: ControllerConfig,
        quantization: Quantization,
        initial_state: Option<InitialState>,
    ) -> Result<Self> {
        finite("mass_kg", mass_kg)?;
        if !(mass_kg > 0.0 && mass_kg <= 1e5) {
            return Err(Error::param("mass_kg", "a mass in (0, 1e5] kg", mass_kg));
        }
        if let Some(s) = initial_state {
            finite("initial_state.x_m", s.x_m)?;
            finite("initial_state.v_mps", s.v_mps)?;
            if s.x_m.abs() > 1e3 {
                return Err(Error::param(
                    "initial_state.x_m",
                    "a position within ±1000 m",
                    s.x_m,
                ));
            }
            if s.v_mps.abs() > 1e3 {
                return Err(Error::param(
                    "initial_state.v_mps",
                    "a velocity within ±1000 m/s",
                    s.v_mps,
                ));
            }
        }
        Ok(Experiment {
            mass_kg,
            controller,
            quantization,
            initial_state,
        })
    }

    /// The same experiment with another law (for verification runs).
    pub fn with_law(&self, law: Law) -> Result<Self> {
        let c = ControllerConfig::new(
            law,
            self.controller.gains,
            self.controller.implementation,
            self.controller.force_limit_n,
        )?;
        Experiment::new(self.mass_kg, c, self.quantization, self.initial_state)
    }

    /// The same experiment from another initial state.
    pub fn with_initial_state(&self, s: Option<InitialState>) -> Result<Self> {
        Experiment::new(self.mass_kg, self.controller, self.quantization, s)
    }
}

impl Experiment {
    /// The rig of Tables 4.10 and 3.2 under its PID controller: m = 1.375 kg,
    /// Kp = 20, Kd = 0.5, Ki = 40, sampled at 200 Hz without filters, ±7.6 N,
    /// the rig's quantization and truncating D/A, from rest at x = 0.3 m.
    pub fn table_4_10() -> Experiment {
        let c = ControllerConfig::new(
            Law::Pid,
            Gains {
                kp: 20.0,
                kd: 0.5,
                ki: 40.0,
            },
            Implementation::Sampled {
                rate_hz: 200.0,
                position_filter_samples: 0.0,
                derivative_filter_samples: 0.0,
            },
            Some(7.6),
        )
        .expect("Table 4.10's controller is valid");
        Experiment::new(
            1.375,
            c,
            Quantization::RIG,
            Some(InitialState {
                x_m: 0.3,
                v_mps: 0.0,
            }),
        )
        .expect("Table 4.10's experiment is valid")
    }
}

#[cfg(test)]
mod threshold_tests {
    use super::*;

    #[test]
    fn the_threshold_is_the_first_output_beyond_the_level() {
        let q = 0.0037;
        // 0.8 N lies between levels 216 q and 217 q.
        let (th, level) = breakaway_threshold(q, Rounding::Floor, 0.8, 1.0);
        assert!((level - 217.0 * q).abs() < 1e-12 && (th - level).abs() < 1e-12);
        let (th, level) = breakaway_threshold(q, Rounding::Nearest, 0.8, 1.0);
        assert!((level - 217.0 * q).abs() < 1e-12 && (th - 216.5 * q).abs() < 1e-12);
        // -0.7 N lies between -190 q and -189 q: the output must reach
        // -190 q, which a floor reaches from any sum below -189 q.
        let (th, level) = breakaway_threshold(q, Rounding::Floor, -0.7, -1.0);
        assert!((level + 190.0 * q).abs() < 1e-12 && (th + 189.0 * q).abs() < 1e-12);
        let (th, _) = breakaway_threshold(q, Rounding::Nearest, -0.7, -1.0);
        assert!((th + 189.5 * q).abs() < 1e-12);
        // A level on an output: the output must pass it, not reach it.
        let (_, level) = breakaway_threshold(0.5, Rounding::Floor, 1.0, 1.0);
        assert_eq!(level, 1.5);
        let (_, level) = breakaway_threshold(0.5, Rounding::Floor, -1.0, -1.0);
        assert_eq!(level, -1.5);
        assert_eq!(
            breakaway_threshold(0.0, Rounding::Floor, 1.2, 1.0),
            (1.2, 1.2)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reading_noise_gain_is_the_laws_impulse_response() {
        let gains = Gains {
            kp: 20.0,
            kd: 0.5,
            ki: 40.0,
        };
        let unfiltered = Implementation::Sampled {
            rate_hz: 200.0,
            position_filter_samples: 0.0,
            derivative_filter_samples: 0.0,
        };
        let c = ControllerConfig::new(Law::Pid, gains, unfiltered, None).unwrap();
        // One reading: Kp + Kd/T now, -Kd/T a period later.
        let expect = ((20.0f64 + 100.0).powi(2) + 100.0f64.powi(2)).sqrt();
        assert!((c.reading_noise_gain() - expect).abs() < 1e-9);
        // Filters only take noise out.
        let filtered = Implementation::Sampled {
            rate_hz: 200.0,
            position_filter_samples: 2.0,
            derivative_filter_samples: 8.0,
        };
        let f = ControllerConfig::new(Law::Pid, gains, filtered, None).unwrap();
        assert!(f.reading_noise_gain() < c.reading_noise_gain());
        assert!(f.reading_noise_gain() > 0.0);
        let cont = ControllerConfig::new(
            Law::Pid,
            gains,
            Implementation::Continuous { step_s: 1e-4 },
            None,
        )
        .unwrap();
        assert_eq!(cont.reading_noise_gain(), 20.0);
    }

    #[test]
    fn fast_floor_and_round_match_std_bit_for_bit() {
        let mut v = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            1.0,
            -1.0,
            3.999999999999999,
            -3.999999999999999,
            1e15,
            -1e15,
            4.1e15,
            -4.1e15,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e-300,
            -1e-300,
        ];
        // A quantizer's typical arguments: forces and positions over a quantum.
        let mut s = 0.123_456_789_f64;
        for _ in 0..100_000 {
            s = (s * 9301.0 + 0.49297).fract();
            v.push((s - 0.5) * 4000.0);
        }
        for x in v {
            assert_eq!(floor(x).to_bits(), x.floor().to_bits(), "floor({x})");
            assert_eq!(
                round_half_away(x).to_bits(),
                x.round().to_bits(),
                "round({x})"
            );
        }
        assert!(floor(f64::NAN).is_nan() && round_half_away(f64::NAN).is_nan());
    }
}
