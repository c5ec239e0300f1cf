//! §4.2 (Tables 4.1-4.4) and §4.4 (Tables 4.10-4.11): PID time responses.

use crate::common::*;
use identify::controller::{Experiment, Law, Quantization};
use identify::friction::FrictionModel;
use identify::simulate::{simulate, Record, SimOptions};

/// Table 4.1: m = 1, Kp = 20, Kd = 0.5, Ki = 40, continuous, x0 = 0.15.
fn table_4_1(q: Quantization) -> Experiment {
    experiment(
        1.0,
        Law::Pid,
        20.0,
        0.5,
        40.0,
        CONTINUOUS,
        None,
        q,
        Some(0.15),
    )
}

fn run(m: &FrictionModel, e: &Experiment, secs: f64) -> Vec<Dwell> {
    dwells(&simulate(
        m,
        e,
        &SimOptions::new(secs, Record::EventsOnly).unwrap(),
    ))
}

/// The force resolution of a stick position, §4.2 quantization: output
/// quantum + Kp x position quantum + Kd x velocity quantum (N).
const DF_Q: f64 = 0.005 + 20.0 * 0.00025 + 0.5 * 0.01;

#[test]
fn coulomb_exact_limit_converges_to_the_origin() {
    // alpha = 0, no quantization: piecewise linear and homogeneous between
    // breakaways (the Coulomb level cancels against the breakaway force), so
    // each jump scales the amplitude by the same ratio r < 1.
    let m = FrictionModel::coulomb(1.744, -1.439, 0.5, 0.5, 0.0).unwrap();
    let d = run(&m, &table_4_1(Quantization::NONE), 400.0);
    assert!(d.len() >= 7, "{d:?}");
    let ratios: Vec<f64> = d.windows(2).map(|w| w[1].x_m / w[0].x_m).collect();
    for (k, r) in ratios.iter().enumerate() {
        // Alternating sides, shrinking.
        assert!(*r < 0.0 && r.abs() < 1.0, "jump {k}: ratio {r} ({d:?})");
        // Same ratio every jump: 1e-3 relative covers the O(step) error of the
        // breakaway instant (step 1e-4 s against dwells of seconds).
        assert!(
            (r - ratios[0]).abs() <= 1e-3 * ratios[0].abs(),
            "ratios {ratios:?}"
        );
    }
    // Ever longer dwell times (the integral needs longer to build up).
    for w in d.windows(2) {
        if let (Some(a), Some(b)) = (w[0].dwell_s, w[1].dwell_s) {
            assert!(b > a, "dwells not increasing: {d:?}");
        }
    }
}

#[test]
fn coulomb_quantized_leaves_a_residual_cycle_of_a_few_millimetres() {
    let m = FrictionModel::coulomb(1.744, -1.439, 0.5, 0.5, 0.01).unwrap();
    let d = run(&m, &table_4_1(Quantization::DISSERTATION), 400.0);
    assert!(d.len() >= 12, "{d:?}");
    // First jumps: across the origin, shrinking, dwelling ever longer.
    for w in d[..5].windows(2) {
        assert!(
            w[0].x_m * w[1].x_m < 0.0 && w[1].x_m.abs() < w[0].x_m.abs(),
            "{d:?}"
        );
        assert!(w[1].dwell_s.unwrap() > w[0].dwell_s.unwrap(), "{d:?}");
    }
    // The residual: crossing the zero band (2 alpha) under a force that grows
    // at Ki |x| takes sqrt(4 alpha m / (Ki |x|)), so breakaway overshoots the
    // static level by dF = sqrt(4 alpha m Ki |x|), worth dF/Kp of amplitude.
    // Balancing that against the contraction (1 - r) |x| of the exact map
    // (r = 0.388, measured in the exact limit above) gives the scale
    // x_alpha = 4 alpha m Ki / (Kp (1 - r))² ≈ 1.1 cm, an upper estimate.
    let r = 0.388;
    let x_alpha = 4.0 * 0.01 * 1.0 * 40.0 / (20.0f64 * (1.0 - r)).powi(2);
    let tail = &d[d.len() - 6..];
    for s in tail {
        // Still cycling (not at rest at 0): above the force resolution.
        assert!(s.x_m.abs() > DF_Q / 20.0, "{tail:?}");
        assert!(
            s.x_m.abs() < x_alpha,
            "residual {} above x_alpha {x_alpha}",
            s.x_m
        );
    }
    for w in tail.windows(2) {
        assert!(w[0].x_m * w[1].x_m < 0.0, "{tail:?}");
    }
}

/// A stable limit cycle sticking twice per period: the last cycles have the
/// same amplitude and period within the quantization's resolution.
fn assert_limit_cycle(name: &str, m: &FrictionModel) -> (f64, f64) {
    let d = run(m, &table_4_1(Quantization::DISSERTATION), 60.0);
    let c = cycles(&d);
    assert!(c.len() >= 10, "{name}: {d:?}");
    // Sticks alternate sides: two per period.
    for w in d.windows(2) {
        assert!(
            w[0].x_m * w[1].x_m < 0.0,
            "{name}: two sticks on one side: {d:?}"
        );
    }
    let last: Vec<(f64, f64)> = c[c.len() - 5..c.len() - 1]
        .iter()
        .map(|&(a, p)| (a, p.unwrap()))
        .collect();
    let (a0, p0) = last[0];
    // An error dF in a breakaway force moves the next stick by about dF/Kp;
    // two breakaways per cycle: amplitude tolerance 2 DF_Q / Kp = 1.5 mm.
    let da = 2.0 * DF_Q / 20.0;
    // A force error dF delays a breakaway by dF / (Ki |x|) under the
    // integral's ramp (|x| ≥ 0.05 m on this cycle); two per period.
    let dp = 2.0 * DF_Q / (40.0 * 0.05);
    for &(a, p) in &last {
        assert!((a - a0).abs() <= da, "{name}: amplitudes {last:?}");
        assert!((p - p0).abs() <= dp, "{name}: periods {last:?}");
    }
    // It is a cycle, not a decay: the amplitude is far above the tolerance.
    assert!(a0 > 20.0 * da, "{name}: amplitude {a0}");
    (a0, p0)
}

#[test]
fn stiction_settles_into_a_stable_limit_cycle() {
    let m = FrictionModel::stiction(1.744, -1.439, 0.872, -0.719, 0.5, 0.5, 0.01).unwrap();
    let (a, p) = assert_limit_cycle("stiction", &m);
    eprintln!("Table 4.3: limit cycle {a:.5} m peak to peak, period {p:.3} s");
}

#[test]
fn exponential_settles_into_a_stable_limit_cycle() {
    let m = FrictionModel::exponential(1.744, -1.439, 0.872, -0.719, 0.1, -0.1, 0.5, 0.5, 0.01)
        .unwrap();
    let (a, p) = assert_limit_cycle("exponential", &m);
    eprintln!("Table 4.4: limit cycle {a:.5} m peak to peak, period {p:.3} s");
}

/// The general family (eq. 4.9 with every parameter free): a jump at
/// breakaway to a level between Table 4.3's kinetic level and Fs, then a
/// Stribeck fall to about Table 4.3's kinetic level. It is in class U, so
/// under Table 4.1's PID it settles into a limit cycle like stiction and
/// exponential.
#[test]
fn general_settles_into_a_stable_limit_cycle() {
    let m = FrictionModel::general(
        1.744, -1.439, 1.3, -1.07, 0.43, -0.35, 0.1, -0.1, 0.5, 0.5, 0.01,
    )
    .unwrap();
    assert!(m.in_class_u());
    let (a, p) = assert_limit_cycle("general", &m);
    eprintln!("general: limit cycle {a:.5} m peak to peak, period {p:.3} s");
}

/// Tables 4.10 + 4.11 on the rig: sampled 200 Hz, rig resolutions, floor
/// rounding, ±7.6 N, x0 = 0.3.
fn rig_cycle(alpha: f64, secs: f64) -> (f64, f64, f64, f64) {
    let exp = experiment(
        1.375,
        Law::Pid,
        20.0,
        0.5,
        40.0,
        RIG_200HZ,
        Some(7.6),
        Quantization::RIG,
        Some(0.3),
    );
    let m = FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, alpha).unwrap();
    let d = run(&m, &exp, secs);
    let c = cycles(&d);
    assert!(c.len() >= 3, "alpha {alpha}: {d:?}");
    // The last complete cycle, and the dwells at x > 0 and x < 0 in it.
    let (pp, period) = c
        .iter()
        .rev()
        .find(|c| c.1.is_some())
        .map(|&(a, p)| (a, p.unwrap()))
        .unwrap();
    let closed: Vec<&Dwell> = d.iter().filter(|s| s.dwell_s.is_some()).collect();
    let last_plus = closed
        .iter()
        .rev()
        .find(|s| s.x_m > 0.0)
        .unwrap()
        .dwell_s
        .unwrap();
    let last_minus = closed
        .iter()
        .rev()
        .find(|s| s.x_m < 0.0)
        .unwrap()
        .dwell_s
        .unwrap();
    // Steady: the previous cycle has the same amplitude within 4 position
    // quanta plus the breakaway-force resolution (Kp q + force quantum)/Kp.
    let prev = c[c.len() - 2].0;
    let tol = 4.0 * 0.000245 + (20.0 * 0.000245 + 0.0037) / 20.0;
    assert!((pp - prev).abs() <= tol, "alpha {alpha}: cycles {c:?}");
    (pp, period, last_plus, last_minus)
}

#[test]
fn rig_limit_cycle_of_table_4_11() {
    let (pp, period, plus, minus) = rig_cycle(0.01, 150.0);
    eprintln!("Table 4.11 (alpha 0.01): {pp:.5} m p-p, period {period:.2} s, dwell x>0 {plus:.2} s, x<0 {minus:.2} s");
    // "approximately 1 cm" read off Figure 4.9: ±50 % for reading a trace
    // logged at 8 Hz whose stick levels are a few quanta apart.
    assert!((0.005..=0.015).contains(&pp), "peak to peak {pp}");
    // Sticks longer at x > 0 than at x < 0 (by more than the 5 ms sample).
    assert!(plus > minus + 0.005, "dwell x>0 {plus}, x<0 {minus}");

    let (pp0, period0, plus0, minus0) = rig_cycle(0.0, 450.0);
    eprintln!("Table 4.11 (alpha 0): {pp0:.5} m p-p, period {period0:.2} s, dwell x>0 {plus0:.2} s, x<0 {minus0:.2} s");
    // alpha = 0: much smaller (under half) and slower (over twice the period).
    assert!(pp0 < 0.5 * pp, "{pp0} vs {pp}");
    assert!(period0 > 2.0 * period, "{period0} vs {period}");
}
