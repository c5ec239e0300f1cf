//! Synthetic rig traces: what a lab's logger would record from a simulated
//! rig. Used for parameter-recovery tests, benchmarks and the example data;
//! deterministic for a given seed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::controller::{quantize_nearest, Experiment};
use crate::error::{Error, Result};
use crate::friction::FrictionModel;
use crate::simulate::Simulator;
use crate::trace::Trace;

/// How the synthetic logger records, and how noisy the rig's reading is.
///
/// Build it with [`LoggerOptions::new`] and set what differs:
/// `LoggerOptions { noise_m: 1e-4, ..LoggerOptions::new(120.0, 200.0) }`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggerOptions {
    pub duration_s: f64,
    pub log_hz: f64,
    /// The logger's Gaussian sensor noise, added before its quantization
    /// (m, one sigma).
    pub noise_m: f64,
    /// The controller's own A/D noise (m, one sigma): the rig acts on a
    /// noisy reading (SPEC §3). Independent of the logger's: its own size
    /// and its own draws (a generator seeded from `seed` apart from the
    /// logger's).
    pub controller_noise_m: f64,
    /// Record from this time on (a trace that starts on the cycle).
    pub skip_s: f64,
    pub seed: u64,
}

impl LoggerOptions {
    /// `duration_s` of logging at `log_hz`, from t = 0, without either
    /// noise, seed 0.
    pub fn new(duration_s: f64, log_hz: f64) -> Self {
        LoggerOptions {
            duration_s,
            log_hz,
            noise_m: 0.0,
            controller_noise_m: 0.0,
            skip_s: 0.0,
            seed: 0,
        }
    }
}

/// Mixed into the seed of the controller's noise, so that its draws are
/// independent of the logger's.
const CONTROLLER_NOISE_STREAM: u64 = 0x9e37_79b9_7f4a_7c15;

/// Simulates the rig, its controller reading the position through
/// `controller_noise_m` of noise, and logs `t, x, u` at `log_hz` with the
/// experiment's position quantization and the logger's own `noise_m`. The
/// logged force is the one being applied (already quantized by the D/A).
pub fn rig_trace(model: &FrictionModel, exp: &Experiment, opts: &LoggerOptions) -> Result<Trace> {
    if !(opts.log_hz > 0.0 && opts.log_hz.is_finite()) {
        return Err(Error::param("log_hz", "> 0", opts.log_hz));
    }
    if !(opts.noise_m >= 0.0 && opts.noise_m.is_finite()) {
        return Err(Error::param("noise_m", ">= 0", opts.noise_m));
    }
    if !(opts.duration_s > 0.0 && opts.skip_s >= 0.0) {
        return Err(Error::param(
            "duration_s",
            "> 0 with skip_s >= 0",
            opts.duration_s,
        ));
    }
    let mut sim = Simulator::new(model, exp);
    sim.set_controller_noise(opts.controller_noise_m, opts.seed ^ CONTROLLER_NOISE_STREAM)?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let normal = Normal::new(0.0, opts.noise_m.max(f64::MIN_POSITIVE)).expect("sigma is positive");
    let q = exp.quantization.position_m;
    let dt_log = 1.0 / opts.log_hz;
    let n = (opts.duration_s * opts.log_hz).floor() as usize;
    let (mut t, mut x, mut u) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let mut k = 0usize;
    while k < n {
        let s = sim.step(&mut |_| {});
        let (t1, x1) = (sim.time_s(), sim.state().x_m);
        loop {
            let tk = opts.skip_s + k as f64 * dt_log;
            if k >= n || tk >= t1 {
                break;
            }
            if tk >= s.t_s {
                let f = (tk - s.t_s) / (t1 - s.t_s);
                let xi = s.x_m + f * (x1 - s.x_m);
                let noise = if opts.noise_m > 0.0 {
                    normal.sample(&mut rng)
                } else {
                    0.0
                };
                t.push(tk - opts.skip_s);
                x.push(quantize_nearest(q, xi + noise));
                u.push(s.u_n);
            }
            k += 1;
        }
    }
    Trace::new(t, x, u)
}
