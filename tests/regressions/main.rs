//! Regressions: behaviour that was once wrong, each test named after what
//! it keeps right.
//!
//! The first three cases are the rig's Coulomb start-up transient (Table 4.10's PID
//! from rest at x = 0.3 m): it overshoots once without stopping, then sticks
//! five times ever nearer the target, the last stick 3 position quanta off
//! it and 108 s long. Found while fitting it: the analysis of a clean
//! simulated log disagreed with that of the noisy measured one, and the fit
//! chased the difference.
//!
//! Then: an `auto` fit whose evaluation budget binds came out different
//! from run to run, the threads' timing deciding which family the shared
//! cap cut (found by the service's chaos test, which re-runs killed fits).
//!
//! The last: an exponential drop as narrow as the fit allows, stopping
//! within one controller period, left the simulated state infinite and the
//! cost NaN (found by the search, which reached such a point on val_02).

use identify::controller::Experiment;
use identify::friction::FrictionModel;
use identify::simulate::{simulate, EventKind, Record, SimOptions};
use identify::synthetic::{rig_trace, LoggerOptions};
use identify::trace::{analyze, AnalysisOptions};

const Q_M: f64 = 0.000245;

fn coulomb(fs_plus_n: f64) -> FrictionModel {
    FrictionModel::coulomb(fs_plus_n, -1.439, 4.0, 3.0, 0.0).unwrap()
}

fn clean_log(model: &FrictionModel) -> identify::trace::Trace {
    rig_trace(
        model,
        &Experiment::table_4_10(),
        &LoggerOptions {
            seed: 1,
            ..LoggerOptions::new(240.0, 100.0)
        },
    )
    .unwrap()
}

/// How late a Coulomb departure from a stick at `x_m` is seen: its net
/// force starts at zero and grows with the integral ramp `r = Ki |x|`, so
/// the mass moves `r τ³ / 6m` and takes `(6 m d / r)^(1/3)` to clear the
/// analysis' fitting band (from d = 1.5 rest tolerances). The parabola
/// fit recovers part of it; this bounds the rest.
fn coulomb_departure_lag_s(x_m: f64, rest_tol_m: f64) -> f64 {
    let exp = Experiment::table_4_10();
    let ramp = exp.controller.gains.ki * x_m.abs();
    (6.0 * exp.mass_kg * 1.5 * rest_tol_m / ramp).cbrt()
}

/// How the fit reads a rig log: with the noise of the measured trace
/// (here 5e-5 m of sensor noise and the quantization's q/sqrt 12), which
/// widens the rest tolerance to about two quanta.
fn as_the_fit_reads() -> AnalysisOptions {
    AnalysisOptions {
        noise_m: Some(5e-5f64.hypot(Q_M / 12f64.sqrt())),
        ..AnalysisOptions::for_quantum(Q_M)
    }
}

/// The simulator's own sticks that end in a breakaway: (x, dwell).
fn true_sticks(model: &FrictionModel) -> Vec<(f64, f64)> {
    let tr = simulate(
        model,
        &Experiment::table_4_10(),
        &SimOptions::new(240.0, Record::EveryPeriod).unwrap(),
    );
    let mut out = Vec::new();
    for w in tr.events.windows(2) {
        if let (EventKind::Stick { .. }, EventKind::Breakaway { .. }) = (w[0].kind, w[1].kind) {
            out.push((w[0].x_m, w[1].t_s - w[0].t_s));
        }
    }
    out
}

/// A stick a few quanta off the target leaves it creeping: the slip that
/// ends it turns under the controller before it clears the noise band, so
/// its departure cannot be timed from a parabola. It once was, from two
/// samples near the slip's end: the line pointed back to the stick's start,
/// and a 108 s stick was read as a turn with no dwell.
#[test]
fn a_creeping_departure_keeps_its_stick_and_dwell() {
    let model = coulomb(1.744);
    let truth = true_sticks(&model);
    let a = analyze(&clean_log(&model), &AnalysisOptions::for_quantum(Q_M));
    for (x, dwell) in truth.iter().filter(|(_, d)| *d > 0.5) {
        // The log reads the nearest quantum; the arrival is read to a
        // logging interval, the departure late by up to its lag, and for
        // the slowest ramps later still: as the mass creeps, the
        // proportional term takes back Kp·q = 0.005 N per quantum of a ramp
        // of 0.03 N/s. One percent of the dwell covers it.
        let found = a
            .sticks
            .iter()
            .find(|s| (s.x_m - x).abs() <= Q_M)
            .unwrap_or_else(|| panic!("no stick found at x = {x} m"));
        let late = found.dwell_s - dwell;
        assert!(
            late >= -0.01
                && late <= 0.01 + coulomb_departure_lag_s(*x, a.rest_tolerance_m) + 0.01 * dwell,
            "stick at {x} m: dwell {} s read, {dwell} s true",
            found.dwell_s
        );
        assert!(found.breakaway_force_n.is_some(), "stick at {x} m unread");
    }
}

/// The first overshoot turns at x = -0.210 m without resting (-0.208 m
/// before the first sample integrated, SPEC §3: its standing Ki e_0 T =
/// -0.06 N drives the overshoot about 0.06 N / Kp = 3 mm further, less what
/// the damping takes): the force
/// there (2.8 N) already exceeds Fs+. Quantization makes the turn a plateau
/// of three or four samples, and once its apparent dwell crossed three
/// logging intervals it was read as a breakaway at 2.8 N: a 60 % reading of
/// Fs+ that came and went as Fs+ moved by 2 %. A turn is told now by its
/// arrival and departure, each timed from its parabola, meeting.
#[test]
fn a_turn_is_never_read_as_a_breakaway() {
    for scale in [0.96, 0.98, 1.0, 1.02, 1.04] {
        let model = coulomb(1.744 * scale);
        let a = analyze(&clean_log(&model), &as_the_fit_reads());
        let turn = a
            .sticks
            .iter()
            .find(|s| (s.x_m + 0.210).abs() < 0.002)
            .expect("the overshoot's turn is a plateau of the log");
        assert_eq!(
            turn.breakaway_force_n, None,
            "Fs+ x {scale}: the turn at {} m read as a breakaway",
            turn.x_m
        );
        // What is read is a breakaway: the static level, late by at most
        // the force ramp over the departure's lag, and a force quantum.
        let ki = Experiment::table_4_10().controller.gains.ki;
        for s in a.sticks.iter().filter(|s| s.breakaway_force_n.is_some()) {
            let f = s.breakaway_force_n.unwrap();
            let fs = if f > 0.0 {
                model.fs_plus_n()
            } else {
                model.fs_minus_n()
            };
            let lag_n = ki * s.x_m.abs() * coulomb_departure_lag_s(s.x_m, a.rest_tolerance_m);
            let late = (f - fs) * fs.signum();
            assert!(
                late > -0.0037 && late < lag_n + 0.0037,
                "Fs+ x {scale}: stick at {} m read {f} N against {fs} N",
                s.x_m
            );
        }
    }
}

/// The same start-up logged with sensor noise (5e-5 m), seed after seed:
/// the analysis finds the simulator's sticks and no others. Noise once
/// made two kinds of extra stick in the creeping tail: a plateau the mass
/// creeps through (a quantum per tenth of a second) lasting past the fixed
/// 0.2 s a pass-through was allowed, and the creep out of a stick cut off
/// from it by a flicker. Either shifts every per-side mean the fit compares.
#[test]
fn noise_adds_no_stick_to_a_creeping_tail() {
    let model = coulomb(1.744);
    let truth = true_sticks(&model);
    for seed in 11..=20 {
        let log = rig_trace(
            &model,
            &Experiment::table_4_10(),
            &LoggerOptions {
                // The logger's noise only: the sticks are compared with
                // the noise-free simulator's own.
                noise_m: 5e-5,
                seed,
                ..LoggerOptions::new(240.0, 100.0)
            },
        )
        .unwrap();
        let a = analyze(&log, &as_the_fit_reads());
        let read: Vec<(f64, f64)> = a
            .sticks
            .iter()
            .filter(|s| s.breakaway_force_n.is_some())
            .map(|s| (s.x_m, s.dwell_s))
            .collect();
        let want: Vec<f64> = truth
            .iter()
            .filter(|(_, d)| *d > 0.5)
            .map(|(x, _)| *x)
            .collect();
        assert_eq!(
            read.len(),
            want.len(),
            "seed {seed}: sticks read at {read:?}, true ones at {want:?}"
        );
        for ((x, _), w) in read.iter().zip(&want) {
            assert!(
                (x - w).abs() <= Q_M,
                "seed {seed}: stick at {x} m, true one at {w} m"
            );
        }
    }
}

/// The same trace, options and seed give the same fit, even where the
/// evaluation budget cuts the searches short: each family searches on a cap
/// of its own, so the timing of the threads the families run on does not
/// decide which of them stops where. Nor does the number of threads: the
/// points a search evaluates side by side (a Jacobian's columns, a grid's
/// points) are granted their evaluations in order before any runs, so the
/// cap cuts the same ones on one thread as on two.
#[test]
fn an_auto_fit_cut_by_its_budget_is_the_same_every_run() {
    use identify::fit::{fit, FamilyChoice, FitControl, FitOptions, StopReason};
    use std::sync::atomic::AtomicBool;
    let truth = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
    let log = LoggerOptions {
        noise_m: 5e-5,
        controller_noise_m: 7.5e-5,
        skip_s: 30.0,
        seed: 3,
        ..LoggerOptions::new(60.0, 100.0)
    };
    let trace = rig_trace(&truth, &Experiment::table_4_10(), &log).unwrap();
    let exp = Experiment::table_4_10().with_initial_state(None).unwrap();
    let opts = FitOptions {
        family: FamilyChoice::Auto,
        seed: 5,
        max_evaluations: 300,
        ..FitOptions::default()
    };
    let cancel = AtomicBool::new(false);
    let control = FitControl::cancelled_by(&cancel);
    let first = fit(&trace, &exp, &opts, &control).unwrap();
    assert_eq!(
        first.stop_reason,
        StopReason::MaxEvaluations,
        "the cap binds"
    );
    assert!(first.evaluations <= 300, "{}", first.evaluations);
    let alone = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for one_thread in [false, false, true, false] {
        let again = if one_thread {
            alone.install(|| fit(&trace, &exp, &opts, &control).unwrap())
        } else {
            fit(&trace, &exp, &opts, &control).unwrap()
        };
        assert_eq!(again.model, first.model, "on one thread: {one_thread}");
        assert_eq!(again.cost, first.cost);
        assert_eq!(again.evaluations, first.evaluations);
        assert_eq!(again.candidates, first.candidates);
    }
}

/// Every exponential model within the fit's own ranges (drops from 0.01 %
/// to 90 % of the level, `v0` from the fit's 1e-4 bound to 1 m/s, viscous
/// slopes up to 20 N·s/m) is scored finitely on a start-up and on a limit cycle. A
/// drop of `v0 = 1e-4` that stops within a period from many `v0` read its
/// exponential past `w = 0`, where it is unbounded.
#[test]
fn every_model_within_the_fits_ranges_is_scored_finitely() {
    use rand::{Rng, SeedableRng};
    let truth = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
    let start_up = Experiment::table_4_10();
    let on_cycle = Experiment::table_4_10().with_initial_state(None).unwrap();
    let log = |skip_s: f64| LoggerOptions {
        noise_m: 5e-5,
        controller_noise_m: 7.5e-5,
        skip_s,
        seed: 11,
        ..LoggerOptions::new(30.0, 100.0)
    };
    let cases = [
        (rig_trace(&truth, &start_up, &log(0.0)).unwrap(), start_up),
        (rig_trace(&truth, &start_up, &log(30.0)).unwrap(), on_cycle),
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    // Log-uniform drops and speeds: the step that failed was on a small drop
    // (1 mN) over the narrowest speed, whose slope did not shorten it.
    let mut side = |fs: f64| {
        let df = 0.9 * fs * 10f64.powf(rng.gen_range(-4.0..0.0));
        let v0 = 10f64.powf(rng.gen_range(-4.0..0.0));
        (df, v0, rng.gen_range(0.0..20.0))
    };
    for k in 0..200 {
        let (fp, fm) = (1.744, -1.439);
        let (dp, vp, bp) = side(fp);
        let (dm, vm, bm) = side(-fm);
        let model = FrictionModel::exponential(fp, fm, dp, -dm, vp, -vm, bp, bm, 0.0).unwrap();
        for (trace, exp) in &cases {
            let e = identify::fit::evaluate(trace, exp, &model).unwrap();
            assert!(e.chi2.is_finite(), "model {k}: {model:?} scores {}", e.chi2);
        }
    }
}
