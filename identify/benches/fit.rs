//! One cost evaluation (every shot of the trace simulated from its measured
//! start, aligned and compared with the log) and a whole `auto` fit of a
//! 240 s rig trace logged at 100 Hz.
use criterion::{criterion_group, criterion_main, Criterion};
use identify::controller::*;
use identify::fit::{fit, FamilyChoice, FitControl, FitOptions, FitProgress, Objective};
use identify::friction::FrictionModel;
use identify::synthetic::{rig_trace, LoggerOptions};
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
        b.iter(|| {
            let cancel = AtomicBool::new(false);
            let quiet = |_: &FitProgress| {};
            let opts = FitOptions {
                family: FamilyChoice::Auto,
                ..FitOptions::default()
            };
            black_box(
                fit(
                    &trace,
                    &exp,
                    &opts,
                    &FitControl {
                        cancel: &cancel,
                        progress: &quiet,
                    },
                )
                .unwrap()
                .cost,
            )
        })
    });
    g.finish();
}

criterion_group!(fit_benches, benches);
criterion_main!(fit_benches);
