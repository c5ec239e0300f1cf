//! A twin of a rig trace made by stickslip's own simulator: the same rig, a
//! given model, both noises of SPEC §3. Fitting the twin tells a bias of the
//! cost (present on the twin too) from a difference of physics between
//! stickslip and whatever made the original (absent on the twin).
//!
//! `cargo run --release -p identify --example twin -- MASS KP KD KI RATE NP ND LIMIT QX QF FLOOR(0|1) X0|none DURATION LOG_HZ NOISE_Q CTRL_NOISE_Q SEED FS+ FS- F0+ DF+ V0+ B+ F0- DF- V0- B-`
use identify::controller::*;
use identify::friction::{Direction, Family, FrictionModel, SlipCurve};
use identify::synthetic::{rig_trace, LoggerOptions};

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let f = |i: usize| -> f64 { a[i].parse().unwrap_or_else(|_| panic!("arg {i}: {}", a[i])) };
    let c = ControllerConfig::new(
        Law::Pid,
        Gains {
            kp: f(1),
            kd: f(2),
            ki: f(3),
        },
        Implementation::Sampled {
            rate_hz: f(4),
            position_filter_samples: f(5),
            derivative_filter_samples: f(6),
        },
        Some(f(7)),
    )
    .unwrap();
    let rounding = if f(10) > 0.5 {
        Rounding::Floor
    } else {
        Rounding::Nearest
    };
    let q = Quantization::new(f(8), 0.0, f(9), rounding).unwrap();
    let init = (a[11] != "none").then(|| InitialState {
        x_m: f(11),
        v_mps: 0.0,
    });
    let start = init.unwrap_or(InitialState {
        x_m: 0.1,
        v_mps: 0.0,
    });
    let exp = Experiment::new(f(0), c, q, Some(start)).unwrap();
    let (duration, log_hz) = (f(12), f(13));
    let model = FrictionModel::new(
        Family::General,
        f(17),
        f(18),
        0.0,
        SlipCurve::new(Direction::Positive, f(19), f(20), f(21), f(22)).unwrap(),
        SlipCurve::new(Direction::Negative, f(23), f(24), f(25), f(26)).unwrap(),
    )
    .unwrap();
    let opts = LoggerOptions {
        noise_m: f(14) * f(8),
        controller_noise_m: f(15) * f(8),
        skip_s: if init.is_some() { 0.0 } else { 30.0 },
        seed: f(16) as u64,
        ..LoggerOptions::new(duration, log_hz)
    };
    let tr = rig_trace(&model, &exp, &opts).unwrap();
    println!("t,x,u");
    for i in 0..tr.len() {
        println!("{:.4},{:.6},{:.4}", tr.t_s()[i], tr.x_m()[i], tr.u_n()[i]);
    }
}
