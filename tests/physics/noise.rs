//! SPEC §3: the controller acts on its own noisy position reading. Where the
//! force ramps slowly the noise decides what happens; where it ramps fast it
//! hardly matters.

use identify::controller::{Experiment, Quantization};
use identify::friction::FrictionModel;
use identify::simulate::{EventKind, Simulator};

const Q: f64 = Quantization::RIG.position_m;
/// The rig's output quantum (N).
const DU: f64 = Quantization::RIG.force_n;
/// 0.4 quantum RMS, inside §7's 0.3-0.8.
const NOISE_M: f64 = 0.4 * Q;

fn model() -> FrictionModel {
    FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap()
}

/// Forces applied over `n` periods at rest at `x_m` from force `u_n`, with
/// the controller's noise of `noise_m` (0: none), and the final integral.
fn held(x_m: f64, u_n: f64, noise_m: f64, seed: u64, n: usize) -> (Vec<f64>, f64) {
    let exp = Experiment::table_4_10();
    let mut sim = Simulator::at_rest(&model(), &exp, x_m, u_n, None);
    sim.set_controller_noise(noise_m, seed).unwrap();
    let u: Vec<f64> = (0..n)
        .map(|_| {
            let s = sim.step(&mut |_| {});
            assert!(s.stuck, "the mass should stay stuck");
            s.u_n
        })
        .collect();
    (u, sim.controller().integral())
}

/// At rest on a quantum edge (x = q/2) the clean reading is steady (one
/// quantum off), so the integral ramps at -q per second and the force
/// changes by at most a quantum a period. The noisy reading flickers between
/// 0 and q: the derivative kicks by Kd q / T (about 7 output quanta) and the
/// integral walks at about half the rate, differently for every seed.
#[test]
fn on_a_quantum_edge_the_noise_decides_the_integral() {
    let exp = Experiment::table_4_10();
    let t = exp.controller.implementation.period_s();
    let kd = exp.controller.gains.kd;
    let n = 4000; // 20 s
    let (clean, i_clean) = held(0.5 * Q, 0.0, 0.0, 0, n);
    let max_jump = |u: &[f64]| {
        u.windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        max_jump(&clean) <= DU * (1.0 + 1e-9),
        "{}",
        max_jump(&clean)
    );
    // Clean: the integral moves by exactly -q a second.
    let moved_clean = -Q * t * n as f64;
    let (_, i0_clean) = held(0.5 * Q, 0.0, 0.0, 0, 0);
    assert!(
        (i_clean - i0_clean - moved_clean).abs() < 1e-9 * Q,
        "{i_clean} {i0_clean}"
    );
    let mut integrals = Vec::new();
    for seed in 1..=4 {
        let (noisy, i_noisy) = held(0.5 * Q, 0.0, NOISE_M, seed, n);
        assert!(
            max_jump(&noisy) > 0.8 * kd * Q / t,
            "seed {seed}: no derivative kick ({})",
            max_jump(&noisy)
        );
        // The clean ramp has moved the integral by -q·20 s = -4.9e-3 m·s;
        // the noisy one by about half of it.
        let (_, i0) = held(0.5 * Q, 0.0, NOISE_M, seed, 0);
        let moved = i_noisy - i0;
        assert!(
            moved > 0.7 * moved_clean && moved < 0.3 * moved_clean,
            "seed {seed}: integral moved {moved}, clean {moved_clean}"
        );
        // The applied force differs from the clean run's by many quanta.
        let last = noisy.len() - 1;
        assert!(
            (noisy[last] - clean[last]).abs() > 10.0 * DU,
            "seed {seed}: {} against {}",
            noisy[last],
            clean[last]
        );
        integrals.push(moved);
    }
    // A random walk: every seed ends somewhere else.
    integrals.sort_by(f64::total_cmp);
    assert!(integrals.windows(2).all(|w| w[1] > w[0]), "{integrals:?}");
}

/// Time and force of the first breakaway from rest at `x_m` under force 0.
fn breakaway(x_m: f64, noise_m: f64, seed: u64) -> (f64, f64) {
    let exp = Experiment::table_4_10();
    let mut sim = Simulator::at_rest(&model(), &exp, x_m, 0.0, None);
    sim.set_controller_noise(noise_m, seed).unwrap();
    let mut got = None;
    while got.is_none() {
        sim.step(&mut |e| {
            if let EventKind::Breakaway { force_n, .. } = e.kind {
                got.get_or_insert((e.t_s, force_n));
            }
        });
        assert!(sim.time_s() < 10.0, "no breakaway");
    }
    got.unwrap()
}

/// At rest 2 cm out, mid-quantum, the integral ramps the force at
/// Ki |x| = 0.8 N/s, about one output quantum a period, to the breakaway
/// 1.8 s later. The noise flickers the reading only when a draw exceeds half
/// a quantum (1.25 sigma), and the flicker does not last: the force is kicked
/// by at most Kp q + 2 Kd q / T = 0.054 N (a reading one quantum off, and a
/// difference of two quanta when it flicks from one side to the other),
/// worth 0.07 s of the ramp. So the breakaway is nearly the clean one: a kick
/// can only bring it forward by that much.
#[test]
fn on_a_fast_ramp_the_noise_hardly_moves_the_breakaway() {
    let exp = Experiment::table_4_10();
    let g = exp.controller.gains;
    let t = exp.controller.implementation.period_s();
    let x = (0.02 / Q).round() * Q;
    let (t_clean, f_clean) = breakaway(x, 0.0, 0);
    assert!(t_clean > 1.5 && f_clean < -1.439, "{t_clean} {f_clean}");
    let kick = g.kp * Q + 2.0 * g.kd * Q / t;
    let ramp = g.ki * x;
    for seed in 1..=6 {
        let (t_noisy, f_noisy) = breakaway(x, NOISE_M, seed);
        assert!(
            (f_noisy - f_clean).abs() <= kick + 2.0 * DU,
            "seed {seed}: breakaway at {f_noisy} N, clean {f_clean} N"
        );
        assert!(
            (t_noisy - t_clean).abs() <= kick / ramp + 2.0 * t,
            "seed {seed}: breakaway at {t_noisy} s, clean {t_clean} s"
        );
    }
}
