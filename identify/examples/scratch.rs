use identify::controller::*;
use identify::friction::*;
use identify::simulate::*;
fn main() {
    let which = std::env::args().nth(1).unwrap_or("rig".into());
    let (model, exp) = match which.as_str() {
        "rig" => (
            FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.01).unwrap(),
            Experiment::new(
                1.375,
                ControllerConfig::new(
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
                .unwrap(),
                Quantization::RIG,
                Some(InitialState {
                    x_m: 0.3,
                    v_mps: 0.0,
                }),
            )
            .unwrap(),
        ),
        "rig0" => (
            FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.0).unwrap(),
            Experiment::new(
                1.375,
                ControllerConfig::new(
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
                .unwrap(),
                Quantization::RIG,
                Some(InitialState {
                    x_m: 0.3,
                    v_mps: 0.0,
                }),
            )
            .unwrap(),
        ),
        "stic" => (
            FrictionModel::stiction(1.744, -1.439, 0.872, -0.719, 0.5, 0.5, 0.01).unwrap(),
            Experiment::new(
                1.0,
                ControllerConfig::new(
                    Law::Pid,
                    Gains {
                        kp: 20.0,
                        kd: 0.5,
                        ki: 40.0,
                    },
                    Implementation::Continuous { step_s: 1e-4 },
                    None,
                )
                .unwrap(),
                Quantization::DISSERTATION,
                Some(InitialState {
                    x_m: 0.15,
                    v_mps: 0.0,
                }),
            )
            .unwrap(),
        ),
        "coul" => (
            FrictionModel::coulomb(1.744, -1.439, 0.5, 0.5, 0.01).unwrap(),
            Experiment::new(
                1.0,
                ControllerConfig::new(
                    Law::Pid,
                    Gains {
                        kp: 20.0,
                        kd: 0.5,
                        ki: 40.0,
                    },
                    Implementation::Continuous { step_s: 1e-4 },
                    None,
                )
                .unwrap(),
                Quantization::DISSERTATION,
                Some(InitialState {
                    x_m: 0.15,
                    v_mps: 0.0,
                }),
            )
            .unwrap(),
        ),
        _ => panic!(),
    };
    let dur: f64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(60.0);
    let tr = simulate(
        &model,
        &exp,
        &SimOptions::new(dur, Record::EveryPeriod).unwrap(),
    );
    let sticks = tr.sticks();
    for (s, b) in sticks.iter().rev().take(12).rev() {
        println!(
            "stick t={:.3} x={:.5} dwell={:?} force={:?}",
            s.t_s,
            s.x_m,
            b.map(|b| b.t_s - s.t_s),
            b.map(|b| match b.kind {
                EventKind::Breakaway { force_n, .. } => force_n,
                _ => 0.0,
            })
        );
    }
    println!("n sticks {} samples {}", sticks.len(), tr.len());
}
