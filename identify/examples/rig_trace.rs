//! Writes a synthetic rig trace (CSV `t,x,u` on stdout): the rig of Tables
//! 4.10/4.11 (sampled PID at 200 Hz, rig quantization) with a stiction slipping
//! force, logged on the cycle at the given rate. Used to make the example data:
//! `cargo run -p identify --example rig_trace -- 8 240 > examples/trace-rig-8hz.csv`
use identify::controller::*;
use identify::friction::FrictionModel;
use identify::synthetic::{rig_trace, LoggerOptions};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let log_hz: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8.0);
    let duration_s: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(240.0);
    let model =
        FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).expect("valid model");
    let exp = Experiment::table_4_10();
    let opts = LoggerOptions {
        noise_m: 5e-5,
        controller_noise_m: 7.5e-5,
        skip_s: 30.0,
        seed: 7,
        ..LoggerOptions::new(duration_s, log_hz)
    };
    let tr = rig_trace(&model, &exp, &opts).expect("valid logger options");
    println!("t,x,u");
    for i in 0..tr.len() {
        println!("{:.4},{:.6},{:.4}", tr.t_s()[i], tr.x_m()[i], tr.u_n()[i]);
    }
}
