//! Builders for the dissertation's parameter sets (SPEC §4).
#![allow(dead_code)]

use identify::controller::{
    ControllerConfig, Experiment, Gains, Implementation, InitialState, Law, Quantization,
};

/// The continuous implementation of §4.2/§5.4 with the default step.
pub const CONTINUOUS: Implementation = Implementation::Continuous {
    step_s: Implementation::DEFAULT_CONTINUOUS_STEP_S,
};

/// The rig's sampled controller (§3.2, Appendix B): 200 Hz, no filters.
pub const RIG_200HZ: Implementation = Implementation::Sampled {
    rate_hz: 200.0,
    position_filter_samples: 0.0,
    derivative_filter_samples: 0.0,
};

#[allow(clippy::too_many_arguments)]
pub fn experiment(
    mass: f64,
    law: Law,
    kp: f64,
    kd: f64,
    ki: f64,
    implementation: Implementation,
    limit: Option<f64>,
    quantization: Quantization,
    x0: Option<f64>,
) -> Experiment {
    Experiment::new(
        mass,
        ControllerConfig::new(law, Gains { kp, kd, ki }, implementation, limit).unwrap(),
        quantization,
        x0.map(|x_m| InitialState { x_m, v_mps: 0.0 }),
    )
    .unwrap()
}

/// Table 4.6: m = 1, Kp = 10, Kd = 10, Ki = 100, continuous, §4.2 quantization.
pub fn table_4_6(step_s: f64) -> Experiment {
    experiment(
        1.0,
        Law::Pid,
        10.0,
        10.0,
        100.0,
        Implementation::Continuous { step_s },
        None,
        Quantization::DISSERTATION,
        None,
    )
}

/// A stick that dwells: start time, position, dwell (None if the run ends
/// stuck).
#[derive(Debug, Clone, Copy)]
pub struct Dwell {
    pub t_s: f64,
    pub x_m: f64,
    pub dwell_s: Option<f64>,
}

/// The sticks of a trajectory with a positive dwell.
pub fn dwells(traj: &identify::simulate::Trajectory) -> Vec<Dwell> {
    traj.sticks()
        .iter()
        .filter(|(s, b)| b.is_none_or(|b| b.t_s > s.t_s))
        .map(|(s, b)| Dwell {
            t_s: s.t_s,
            x_m: s.x_m,
            dwell_s: b.map(|b| b.t_s - s.t_s),
        })
        .collect()
}

/// Peak-to-peak amplitudes and periods of the cycles of a stick sequence:
/// for each stick at x > 0 followed by one at x < 0, (x+ - x-, time to the
/// next stick at x > 0).
pub fn cycles(d: &[Dwell]) -> Vec<(f64, Option<f64>)> {
    let mut out = Vec::new();
    for i in 0..d.len().saturating_sub(1) {
        if d[i].x_m > 0.0 && d[i + 1].x_m < 0.0 {
            let next_plus = d[i + 1..]
                .iter()
                .find(|s| s.x_m > 0.0)
                .map(|s| s.t_s - d[i].t_s);
            out.push((d[i].x_m - d[i + 1].x_m, next_plus));
        }
    }
    out
}
