//! Dev probe: val_03's rig and truth, logged by stickslip's own synthetic
//! logger with a given controller noise; CSV t,x,u on stdout.
//! `cargo run --release -p identify --example noise_probe -- CTRL_NOISE_Q LOG_NOISE_Q SEED`
use identify::controller::*;
use identify::friction::FrictionModel;
use identify::synthetic::{rig_trace, LoggerOptions};

fn main() {
    let a: Vec<f64> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let q = 0.000245;
    let model = FrictionModel::general(0.8, -0.7, 0.65, -0.6, 0.15, -0.12, 0.1, -0.08, 0.4, 0.3, 0.0)
        .unwrap();
    let c = ControllerConfig::new(
        Law::Pid,
        Gains { kp: 12.0, kd: 0.4, ki: 18.0 },
        Implementation::Sampled { rate_hz: 200.0, position_filter_samples: 2.0, derivative_filter_samples: 6.0 },
        Some(7.6),
    )
    .unwrap();
    let exp = Experiment::new(0.6, c, Quantization::RIG, Some(InitialState { x_m: 0.05, v_mps: 0.0 })).unwrap();
    let opts = LoggerOptions {
        noise_m: a[1] * q,
        controller_noise_m: a[0] * q,
        skip_s: 30.0,
        seed: a[2] as u64,
        ..LoggerOptions::new(150.0, 100.0)
    };
    let tr = rig_trace(&model, &exp, &opts).unwrap();
    println!("t,x,u");
    for i in 0..tr.len() {
        println!("{:.4},{:.6},{:.4}", tr.t_s()[i] - 30.0, tr.x_m()[i], tr.u_n()[i]);
    }
}
