//! SPEC §3: the simulator never misses a stick, and converges as the step
//! shrinks.

use crate::common::*;
use identify::controller::{Implementation, Law, Quantization};
use identify::friction::FrictionModel;
use identify::simulate::{simulate, EventKind, Record, SimOptions};

#[test]
fn a_stick_a_fixed_step_would_jump_over_is_caught() {
    // PD at 10 Hz (T = 0.1 s), Coulomb 4.2 / -4.0 N without damping, a zero
    // band of only ±1 mm/s. Kp = 20, Kd = 0, m = 1, x0 = 0.3.
    let (kp, t, alpha, fs_p, fs_m) = (20.0, 0.1, 0.001, 4.2, -4.0);
    let imp = Implementation::Sampled {
        rate_hz: 1.0 / t,
        position_filter_samples: 0.0,
        derivative_filter_samples: 0.0,
    };
    let e = experiment(
        1.0,
        Law::Pd,
        kp,
        0.0,
        0.0,
        imp,
        None,
        Quantization::NONE,
        Some(0.3),
    );
    let m = FrictionModel::coulomb(fs_p, fs_m, 0.0, 0.0, alpha).unwrap();
    let tr = simulate(&m, &e, &SimOptions::new(3.0, Record::EveryPeriod).unwrap());

    // Independent reference: over each period the force u = -Kp x_k is held
    // and the motion has constant acceleration; the stop (v back to -alpha)
    // is solved for in closed form.
    let (mut x, mut v, mut tt) = (0.3f64, 0.0f64, 0.0f64);
    let mut stick: Option<(f64, f64)> = None;
    let mut max_dv = 0.0f64;
    while stick.is_none() && tt < 3.0 {
        let u: f64 = -kp * x;
        if v == 0.0 || v.abs() <= alpha {
            // In the band: breaks away towards -x when u < Fs-, crossing
            // from 0 to -alpha under the net force first.
            let a = u - fs_m;
            assert!(a < 0.0);
            let t_exit = (-alpha - v) / a;
            assert!(t_exit < t);
            let a_slip = u - fs_m; // slipping negative: friction = Fs-
            let rest = t - t_exit;
            x += -alpha * rest + 0.5 * a_slip * rest * rest;
            v = -alpha + a_slip * rest;
        } else {
            let a = u - fs_m;
            let t_stop = if a > 0.0 {
                (-alpha - v) / a
            } else {
                f64::INFINITY
            };
            max_dv = max_dv.max((a * t).abs());
            if t_stop <= t {
                x += v * t_stop + 0.5 * a * t_stop * t_stop;
                stick = Some((tt + t_stop, x));
            } else {
                x += v * t + 0.5 * a * t * t;
                v += a * t;
            }
        }
        tt += t;
    }
    let (t_ref, x_ref) = stick.expect("reference must stick");
    // The premise: one period changes the velocity by far more than the
    // band's width 2 alpha, so a fixed step would step across it.
    assert!(max_dv > 50.0 * 2.0 * alpha, "max dv per step {max_dv}");

    let sticks: Vec<_> = tr
        .events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Stick { .. }))
        .collect();
    assert!(!sticks.is_empty(), "no stick located: {:?}", tr.events);
    let s = sticks[0];
    // Same instant and place as the closed form, to rounding.
    assert!(
        (s.t_s - t_ref).abs() < 1e-9 && (s.x_m - x_ref).abs() < 1e-9,
        "{s:?} vs ({t_ref}, {x_ref})"
    );
    // Inside the PD band, and held there for good.
    assert!(s.x_m < fs_m.abs() / kp && s.x_m > -fs_p / kp);
    let k = tr.t_s.iter().position(|&ts| ts > s.t_s).unwrap();
    assert!(tr.x_m[k..].iter().all(|&xx| xx == s.x_m) && tr.stuck[k..].iter().all(|&st| st));
    assert_eq!(sticks.len(), 1, "{:?}", tr.events);
}

#[test]
fn stick_positions_and_times_converge_as_the_step_shrinks() {
    // Table 4.3 (PID stiction, alpha = 0.01), continuous, no quantization
    // (rounding would make the results jump by quanta, not converge): the
    // first six sticks at steps 1e-3, 3e-4, 1e-4, 3e-5 s.
    let m = FrictionModel::stiction(1.744, -1.439, 0.872, -0.719, 0.5, 0.5, 0.01).unwrap();
    let runs: Vec<Vec<Dwell>> = [1e-3, 3e-4, 1e-4, 3e-5]
        .iter()
        .map(|&h| {
            let e = experiment(
                1.0,
                Law::Pid,
                20.0,
                0.5,
                40.0,
                Implementation::Continuous { step_s: h },
                None,
                Quantization::NONE,
                Some(0.15),
            );
            dwells(&simulate(
                &m,
                &e,
                &SimOptions::new(8.0, Record::EventsOnly).unwrap(),
            ))
        })
        .collect();
    for r in &runs {
        assert!(r.len() >= 6, "{r:?}");
    }
    let diff = |a: &[Dwell], b: &[Dwell]| {
        a[..6]
            .iter()
            .zip(&b[..6])
            .fold((0.0f64, 0.0f64), |(dx, dt), (p, q)| {
                (dx.max((p.x_m - q.x_m).abs()), dt.max((p.t_s - q.t_s).abs()))
            })
    };
    let d: Vec<(f64, f64)> = runs.windows(2).map(|w| diff(&w[0], &w[1])).collect();
    eprintln!("max differences of the first six sticks (x m, t s) between successive steps: {d:?}");
    for w in d.windows(2) {
        // The controller holds its force over a step: first-order in the step,
        // so each 3.3x refinement must shrink the differences (by at least
        // a factor 1.5, allowing for the non-asymptotic first pair).
        assert!(w[1].0 < w[0].0 / 1.5 && w[1].1 < w[0].1 / 1.5, "{d:?}");
    }
    // And at 1e-4 s (the default) the sticks are within 1 mm and 10 ms of the
    // 3e-5 s ones.
    assert!(d[2].0 < 1e-3 && d[2].1 < 1e-2, "{d:?}");
}
