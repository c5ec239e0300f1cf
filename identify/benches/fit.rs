//! One cost evaluation (every shot of the trace simulated from its measured
//! start, aligned and compared with the log) and a whole `auto` fit: of a
//! 240 s stickslip rig trace logged at 100 Hz, and of the validation set's
//! val_01, a 120 s trace at 100 Hz from the independent rig simulator (the
//! case issue 8's speed goal names: about 1 s a whole fit).
use criterion::{criterion_group, criterion_main, Criterion};
use identify::controller::*;
use identify::fit::{fit, FamilyChoice, FitControl, FitOptions, Objective};
use identify::friction::FrictionModel;
use identify::synthetic::{rig_trace, LoggerOptions};
use identify::trace::Trace;
use std::hint::black_box;
use std::sync::atomic::AtomicBool;

fn rig(initial: bool) -> Experiment {
    let exp = Experiment::table_4_10();
    if initial {
        exp
    } else {
        exp.with_initial_state(None).unwrap()
    }
}

/// val_01 of `tests/validation/data` and its rig (`val_01.meta.json`,
/// written out: `identify` parses no formats).
fn val_01() -> (Trace, Experiment) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/validation/data/val_01.csv"
    );
    let text = std::fs::read_to_string(path).expect("the validation data are in the repo");
    let (mut t, mut x, mut u) = (Vec::new(), Vec::new(), Vec::new());
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|f| f.parse().unwrap()).collect();
        t.push(v[0]);
        x.push(v[1]);
        u.push(v[2]);
    }
    let controller = ControllerConfig::new(
        Law::Pid,
        Gains {
            kp: 18.0,
            kd: 0.8,
            ki: 25.0,
        },
        Implementation::Sampled {
            rate_hz: 200.0,
            position_filter_samples: 1.0,
            derivative_filter_samples: 5.0,
        },
        Some(7.6),
    )
    .unwrap();
    let q = Quantization::new(0.000245, 0.0, 0.0037, Rounding::Floor).unwrap();
    let exp = Experiment::new(0.8, controller, q, None).unwrap();
    (Trace::new(t, x, u).unwrap(), exp)
}

fn auto_fit(trace: &Trace, exp: &Experiment) -> f64 {
    let cancel = AtomicBool::new(false);
    let opts = FitOptions {
        family: FamilyChoice::Auto,
        seed: 1,
        ..FitOptions::default()
    };
    let control = FitControl::cancelled_by(&cancel);
    fit(trace, exp, &opts, &control).unwrap().cost
}

fn benches(c: &mut Criterion) {
    let truth = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
    let log = LoggerOptions {
        noise_m: 5e-5,
        controller_noise_m: 7.5e-5,
        skip_s: 30.0,
        seed: 11,
        ..LoggerOptions::new(240.0, 100.0)
    };
    let trace = rig_trace(&truth, &rig(true), &log).unwrap();
    let exp = rig(false);
    // One cost evaluation: every shot simulated and aligned, every
    // residual of the path and the readings.
    let objective = Objective::new(&trace, &exp).unwrap();
    c.bench_function("cost_evaluation_240s_100hz", |b| {
        b.iter(|| black_box(objective.chi2(black_box(&truth))))
    });
    let mut g = c.benchmark_group("fit");
    g.sample_size(10);
    g.bench_function("auto_240s_100hz", |b| {
        b.iter(|| black_box(auto_fit(&trace, &exp)))
    });
    let (val, val_exp) = val_01();
    let val_objective = Objective::new(&val, &val_exp).unwrap();
    let stiction = FrictionModel::stiction(1.6, -1.8, 0.9, -1.0, 1.5, 0.6, 0.0).unwrap();
    g.bench_function("cost_evaluation_val_01", |b| {
        b.iter(|| black_box(val_objective.chi2(black_box(&stiction))))
    });
    // The exponential candidate the fit of val_01 settles on: its drop is
    // a few mm/s wide, so every slipping period takes the integrator's
    // steps (the slip's series, or RK4 where the series does not hold).
    let exponential = FrictionModel::exponential(
        1.567, -1.793, 0.676, -0.793, 0.0045, -0.00105, 1.54, 0.577, 0.0,
    )
    .unwrap();
    g.bench_function("cost_evaluation_val_01_exponential", |b| {
        b.iter(|| black_box(val_objective.chi2(black_box(&exponential))))
    });
    g.bench_function("auto_val_01", |b| {
        b.iter(|| black_box(auto_fit(&val, &val_exp)))
    });
    g.finish();
}

criterion_group!(fit_benches, benches);
criterion_main!(fit_benches);
