//! How soon a fit answers its cancel flag and its deadline, on a trace long
//! enough that one evaluation takes a noticeable time (issue 9's "a fit that
//! never ends": the flags were looked at only between evaluations).
//!
//! `cargo run --release -p identify --example stop_latency -- [DURATION_S] [AFTER_S]`
//!
//! Logs Table 4.10's rig on the cycle for `DURATION_S` (default 20 000 s, at
//! 10 Hz), times one evaluation of the true model, then:
//! - a stiction fit cancelled `AFTER_S` (default 1 s) after it began: the
//!   time from the cancel to its return;
//! - a stiction fit with a time budget of `AFTER_S`: the time from its
//!   deadline to its return (the reports of its best point run after it).
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use identify::controller::Experiment;
use identify::fit::{fit, FamilyChoice, FitControl, FitOptions, Objective};
use identify::friction::{Family, FrictionModel};
use identify::synthetic::{rig_trace, LoggerOptions};

fn main() {
    let arg = |i: usize, d: &str| std::env::args().nth(i).unwrap_or_else(|| d.to_string());
    let duration_s: f64 = arg(1, "20000").parse().expect("DURATION_S is a number");
    let after_s: f64 = arg(2, "1").parse().expect("AFTER_S is a number");
    let truth = FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).expect("valid");
    let exp = Experiment::table_4_10();
    let trace = rig_trace(
        &truth,
        &exp,
        &LoggerOptions {
            noise_m: 5e-5,
            controller_noise_m: 7.5e-5,
            skip_s: 30.0,
            seed: 11,
            ..LoggerOptions::new(duration_s, 10.0)
        },
    )
    .expect("valid logger options");
    let exp_fit = exp.with_initial_state(None).expect("valid experiment");
    let obj = Objective::new(&trace, &exp_fit).expect("a trace that cycles");
    let t0 = Instant::now();
    let _ = obj.chi2(&truth);
    let one = t0.elapsed().as_secs_f64();
    println!(
        "trace {duration_s} s, {} rows; one evaluation {one:.3} s",
        trace.len()
    );
    let options = FitOptions {
        family: FamilyChoice::One(Family::Stiction),
        ..FitOptions::default()
    };
    let cancel = AtomicBool::new(false);
    let control = FitControl::cancelled_by(&cancel);
    let (outcome, latency) = std::thread::scope(|s| {
        let canceller = s.spawn(|| {
            std::thread::sleep(Duration::from_secs_f64(after_s));
            cancel.store(true, Ordering::SeqCst);
            Instant::now()
        });
        let r = fit(&trace, &exp_fit, &options, &control);
        let back = Instant::now();
        let at = canceller.join().expect("the canceller ran");
        (
            r.err().map(|e| e.to_string()),
            back.saturating_duration_since(at),
        )
    });
    println!(
        "cancelled {after_s} s in: returned {:.3} s after the cancel ({outcome:?})",
        latency.as_secs_f64()
    );

    let cancel = AtomicBool::new(false);
    let control = FitControl::cancelled_by(&cancel);
    let t0 = Instant::now();
    let deadline = t0 + Duration::from_secs_f64(after_s);
    let r = fit(
        &trace,
        &exp_fit,
        &FitOptions {
            time_budget_s: Some(after_s),
            ..options.clone()
        },
        &control,
    );
    let late = Instant::now().saturating_duration_since(deadline);
    println!(
        "time budget {after_s} s: returned {:.3} s after its deadline ({} evaluations, {:?})",
        late.as_secs_f64(),
        r.as_ref().map_or(0, |r| r.evaluations),
        r.as_ref().map(|r| r.stop_reason)
    );
}
