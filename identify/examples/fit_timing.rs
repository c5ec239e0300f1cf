use identify::controller::*;
use identify::fit::{
    fit, FamilyChoice, FitControl, FitOptions, FitProgress, Objective, StaticLevels,
};
use identify::friction::FrictionModel;
use identify::synthetic::{rig_trace, LoggerOptions};
use std::sync::atomic::AtomicBool;
fn env<T: std::str::FromStr>(k: &str, d: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(d)
}
fn main() {
    let truth = match env("TRUTH", 0u32) {
        0 => FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap(),
        1 => FrictionModel::exponential(1.744, -1.439, 0.35, -0.3, 0.02, -0.03, 4.0, 3.0, 0.0)
            .unwrap(),
        _ => FrictionModel::coulomb(1.744, -1.439, 4.0, 3.0, 0.0).unwrap(),
    };
    let on_cycle = env("STARTUP", 0u32) == 0;
    let log = LoggerOptions {
        duration_s: 240.0,
        log_hz: env("HZ", 100.0),
        noise_m: 5e-5,
        skip_s: if on_cycle { 30.0 } else { 0.0 },
        seed: 11,
    };
    let trace = rig_trace(&truth, &Experiment::table_4_10(), &log).unwrap();
    let exp = if on_cycle {
        Experiment::table_4_10().with_initial_state(None).unwrap()
    } else {
        Experiment::table_4_10()
    };
    let a = identify::trace::analyze(
        &trace,
        &identify::trace::AnalysisOptions::for_quantum(0.000245),
    );
    eprintln!(
        "breakaway fs+ {:?} ({} sd {:.4}) fs- {:?} ({} sd {:.4}) noise {:.2e} sticks {}",
        a.fs_plus_breakaway_n(),
        a.minus.breakaway_count,
        a.minus.std_breakaway_n,
        a.fs_minus_breakaway_n(),
        a.plus.breakaway_count,
        a.plus.std_breakaway_n,
        a.noise_m,
        a.sticks.len()
    );
    let obj = Objective::new(&trace, &exp, 0.0).unwrap();
    eprintln!("truth cost {:?}", obj.chi2(&truth));
    if env("RES", 0u32) == 1 {
        for (l, v) in obj.residuals(&truth) {
            if v.abs() > 1.0 {
                eprintln!("    {l}: {v:.2}");
            }
        }
        for s in &a.sticks {
            eprintln!(
                "  stick {:.2}-{:.2} x {:.5} F {:?}",
                s.start_s, s.end_s, s.x_m, s.breakaway_force_n
            );
        }
    }
    let reps: u32 = env("REPS", 20);
    let t0 = std::time::Instant::now();
    for _ in 0..reps {
        std::hint::black_box(obj.chi2(&truth));
    }
    eprintln!("evaluate: {:?} each", t0.elapsed() / reps);
    if env("LINE", 0u32) == 1 {
        let fit =
            FrictionModel::stiction(1.7505, -1.4284, 1.5711, -1.2674, 0.9321, 1.0308, 0.0).unwrap();
        line(&obj, &fit, &truth);
        return;
    }
    if env("SLIPS", 0u32) == 1 {
        let clean = rig_trace(
            &truth,
            &Experiment::table_4_10(),
            &LoggerOptions {
                noise_m: 0.0,
                ..log
            },
        )
        .unwrap();
        let opts = identify::trace::AnalysisOptions {
            noise_m: Some(a.noise_m),
            ..identify::trace::AnalysisOptions::for_quantum(0.000245)
        };
        let b = identify::trace::analyze(&clean, &opts);
        let a2 = identify::trace::analyze(&trace, &opts);
        for (n, an) in [("meas", &a2), ("clean", &b)] {
            for s in &an.sticks {
                eprintln!(
                    "{n} stick {:.3}-{:.3} x {:.5} F {:?}",
                    s.start_s, s.end_s, s.x_m, s.breakaway_force_n
                );
            }
            for s in &an.slips {
                eprintln!(
                    "{n} slip from {:?} t {:.3} dur {:.3} jump {:.4} ft {:?}",
                    s.from_side, s.start_s, s.duration_s, s.jump_m, s.fraction_times_s
                );
            }
        }
    }
    if std::env::var("ONLY_A").is_ok() {
        return;
    }
    let cancel = AtomicBool::new(false);
    let quiet = |_: &FitProgress| {};
    let levels = if env("PD", 0u32) == 1 {
        StaticLevels::Fixed {
            fs_plus_n: 1.744,
            fs_minus_n: -1.439,
        }
    } else {
        StaticLevels::Fitted
    };
    let opts = FitOptions {
        family: FamilyChoice::Auto,
        static_levels: levels,
        seed: env("SEED", 3u64),
        starts: env("STARTS", 2usize),
        max_evaluations: env("EVALS", 3000u64),
        ..FitOptions::default()
    };
    let t0 = std::time::Instant::now();
    let r = fit(
        &trace,
        &exp,
        &opts,
        &FitControl {
            cancel: &cancel,
            progress: &quiet,
        },
    )
    .unwrap();
    eprintln!(
        "total {:?} evals {} family {:?} cost {:.2}",
        t0.elapsed(),
        r.evaluations,
        r.family,
        r.cost
    );
    for c in &r.candidates {
        eprintln!(
            "  {:?} cost {:.2} evals {} aic {:.1} {:?}",
            c.family, c.cost, c.evaluations, c.aic, c.stop_reason
        );
    }
    for (l, v) in obj.residuals(&r.model) {
        if v.abs() > 1.5 {
            eprintln!("    fit {l}: {v:.2}");
        }
    }
    for p in &r.parameters {
        eprintln!(
            "  {} = {:.4} [{:.4}, {:.4}] {}",
            p.name, p.value, p.lower, p.upper, p.identifiable
        );
    }
}
pub fn line(obj: &Objective, a: &FrictionModel, b: &FrictionModel) {
    let n: u32 = env("N", 20);
    for i in 0..=n {
        let f = i as f64 / n as f64;
        let l = |x: f64, y: f64| x + f * (y - x);
        let m = FrictionModel::stiction(
            l(a.fs_plus_n(), b.fs_plus_n()),
            l(a.fs_minus_n(), b.fs_minus_n()),
            l(a.slip_plus().f0_n, b.slip_plus().f0_n),
            l(a.slip_minus().f0_n, b.slip_minus().f0_n),
            l(a.slip_plus().b_nspm, b.slip_plus().b_nspm),
            l(a.slip_minus().b_nspm, b.slip_minus().b_nspm),
            0.0,
        )
        .unwrap();
        let r = obj.residuals(&m);
        let big: Vec<String> = r
            .iter()
            .filter(|(_, v)| v.abs() > 2.0)
            .map(|(l, v)| format!("{l}={v:.1}"))
            .collect();
        eprintln!("  f={f:.2} cost {:.2} | {}", obj.chi2(&m).0, big.join(", "));
    }
}
