//! Parameter recovery over many noise seeds: what `tests/recovery` asserts
//! on one seed, measured on a range of them, with the fit's default options.
//!
//! `cargo run --release -p identify --example recovery_sweep -- FAMILY HZ LEVELS FIRST LAST [LOGGER_NOISE_M CONTROLLER_NOISE_M [mirror]]`
//! - FAMILY: `stiction`, `exponential` (on the cycle, from 30 s) or `coulomb`
//!   (the start-up transient from rest at x = 0.3 m, from the known state);
//! - HZ: the logging rate (100 or 8);
//! - LEVELS: `fitted`, or `pd` for the static levels fixed at the truth's
//!   (Table 3.1's);
//! - FIRST, LAST: the logger's noise seeds;
//! - optional, after them: LOGGER_NOISE_M and CONTROLLER_NOISE_M (one
//!   sigma, m; default 5e-5 and 7.5e-5, 0.2 and 0.3 quantum), and
//!   `mirror`, which swaps the two directions' curves (each one's shape
//!   on the other side), to tell a bias that follows the direction from
//!   one that follows the curve's parameters.
//!
//! A line per seed: the family chosen, the errors of Fs and of F_o (the
//! slipping force as the speed goes to zero), the RMS error of the slipping
//! curve over the speeds reached (as a fraction of Fs), and the parameters
//! whose reported interval misses the truth while they are called
//! identifiable; beside the truth's chi-square and the candidates', the
//! rise of chi-square that bounds an interval.
//!
//! With `SWEEP_GROUPS=1` in the environment, a third line per seed says
//! where the truth's chi-square and the fit's part: their difference summed
//! over each kind of residual group (slips and breakaway readings, per
//! direction), then the groups that differ most, each with its time and the
//! rest position each model's simulation ends at against the logged one.
use std::sync::atomic::AtomicBool;

use identify::controller::Experiment;
use identify::fit::{
    fit, Evaluation, FamilyChoice, FitControl, FitOptions, Objective, StaticLevels,
};
use identify::friction::{Direction, FrictionModel};
use identify::simulate::{simulate, Record, SimOptions};
use identify::synthetic::{rig_trace, LoggerOptions};

/// One direction's truth, as magnitudes (N, m/s, N·s/m): its static level,
/// the exponential's drop, velocity scale and viscous slope, and stiction's
/// slipping level.
struct Side {
    fs_n: f64,
    df_n: f64,
    v0_mps: f64,
    b_nspm: f64,
    stiction_f0_n: f64,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.into());
    let family = arg(0, "stiction");
    let log_hz: f64 = arg(1, "100").parse().expect("HZ is a number");
    let pd = arg(2, "fitted") == "pd";
    let first: u64 = arg(3, "11").parse().expect("FIRST is a whole number");
    let last: u64 = arg(4, "18").parse().expect("LAST is a whole number");
    let logger_noise_m: f64 = arg(5, "5e-5").parse().expect("LOGGER_NOISE_M is a number");
    let controller_noise_m: f64 = arg(6, "7.5e-5")
        .parse()
        .expect("CONTROLLER_NOISE_M is a number");
    let mirror = match arg(7, "").as_str() {
        "" => false,
        "mirror" => true,
        other => panic!("the eighth argument is `mirror` or nothing, not {other}"),
    };
    let (mut plus, mut minus) = (
        Side {
            fs_n: 1.744,
            df_n: 0.35,
            v0_mps: 0.02,
            b_nspm: 4.0,
            stiction_f0_n: 1.45,
        },
        Side {
            fs_n: 1.439,
            df_n: 0.3,
            v0_mps: 0.03,
            b_nspm: 3.0,
            stiction_f0_n: 1.2,
        },
    );
    if mirror {
        std::mem::swap(&mut plus, &mut minus);
    }
    let (p, m) = (&plus, &minus);
    let truth = match family.as_str() {
        "stiction" => FrictionModel::stiction(
            p.fs_n,
            -m.fs_n,
            p.stiction_f0_n,
            -m.stiction_f0_n,
            p.b_nspm,
            m.b_nspm,
            0.0,
        ),
        "exponential" => FrictionModel::exponential(
            p.fs_n, -m.fs_n, p.df_n, -m.df_n, p.v0_mps, -m.v0_mps, p.b_nspm, m.b_nspm, 0.0,
        ),
        "coulomb" => FrictionModel::coulomb(p.fs_n, -m.fs_n, p.b_nspm, m.b_nspm, 0.0),
        other => panic!("FAMILY is stiction, exponential or coulomb, not {other}"),
    }
    .expect("valid model");
    let exp = Experiment::table_4_10();
    let start_up = family == "coulomb";
    let skip_s = if start_up { 0.0 } else { 30.0 };
    let exp_fit = if start_up {
        exp
    } else {
        exp.with_initial_state(None).expect("valid experiment")
    };
    // The largest slip speeds the true motion reaches, per direction.
    let motion = simulate(
        &truth,
        &exp,
        &SimOptions::new(skip_s + 240.0, Record::EveryPeriod).expect("valid options"),
    );
    let (mut vp, mut vm) = (0.0f64, 0.0f64);
    for (t, v) in motion.t_s.iter().zip(&motion.v_mps) {
        if *t >= skip_s {
            vp = vp.max(*v);
            vm = vm.min(*v);
        }
    }
    for seed in first..=last {
        let trace = rig_trace(
            &truth,
            &exp,
            &LoggerOptions {
                noise_m: logger_noise_m,
                controller_noise_m,
                skip_s,
                seed,
                ..LoggerOptions::new(240.0, log_hz)
            },
        )
        .expect("valid logger options");
        let options = FitOptions {
            family: FamilyChoice::Auto,
            static_levels: if pd {
                StaticLevels::Fixed {
                    fs_plus_n: plus.fs_n,
                    fs_minus_n: -minus.fs_n,
                    uncertainty_n: [0.0; 2],
                }
            } else {
                StaticLevels::Fitted
            },
            seed: 3,
            ..FitOptions::default()
        };
        let cancel = AtomicBool::new(false);
        let control = FitControl::cancelled_by(&cancel);
        let rep = match fit(&trace, &exp_fit, &options, &control) {
            Ok(r) => r,
            Err(e) => {
                println!("seed {seed}: fit failed: {e}");
                continue;
            }
        };
        let m = &rep.model;
        let pct = |a: f64, b: f64| 100.0 * (a / b - 1.0);
        let f_o = |d: Direction| {
            let v = d.sign() * 1e-9;
            pct(m.slipping_force(v), truth.slipping_force(v))
        };
        let curve = |d: Direction, vmax: f64| {
            100.0 * truth.slipping_rms_difference_n(m, d, vmax) / truth.static_level_n(d).abs()
        };
        let misses: Vec<String> = rep
            .parameters
            .iter()
            .filter(|p| {
                let t = truth.parameter(&p.name).unwrap_or(f64::NAN);
                p.identifiable && !(p.lower <= t && t <= p.upper)
            })
            .map(|p| format!("{} [{:.3}, {:.3}]", p.name, p.lower, p.upper))
            .collect();
        // Which kind a failure is: the truth scoring below the fit means
        // the search missed it; above, the cost prefers the wrong model.
        let truth_chi2 = Objective::new(&trace, &exp_fit)
            .map(|o| o.chi2(&truth).0)
            .unwrap_or(f64::NAN);
        let candidates: Vec<String> = rep
            .candidates
            .iter()
            .map(|c| format!("{} {:.1}", c.family.name(), c.cost))
            .collect();
        println!(
            "seed {seed}: chi2 truth {truth_chi2:.1}, candidates {}; interval threshold {:.1}",
            candidates.join(", "),
            rep.goodness.interval_delta_chi2
        );
        println!(
            "seed {seed}: {} Fs {:+.2} % / {:+.2} %, F_o {:+.2} % / {:+.2} %, curve {:.2} % / {:.2} %, intervals missing the truth: {}",
            rep.family.name(),
            pct(m.fs_plus_n(), truth.fs_plus_n()),
            pct(m.fs_minus_n(), truth.fs_minus_n()),
            f_o(Direction::Positive),
            f_o(Direction::Negative),
            curve(Direction::Positive, vp),
            curve(Direction::Negative, vm),
            if misses.is_empty() {
                "none".to_string()
            } else {
                misses.join(", ")
            }
        );
        if std::env::var_os("SWEEP_GROUPS").is_some() {
            if let Ok(o) = Objective::new(&trace, &exp_fit) {
                println!(
                    "seed {seed}: truth - fit, {}",
                    groups(&o.evaluate(&truth), &o.evaluate(m))
                );
            }
        }
    }
}

/// Where two models' chi-squares on one trace part (`a` minus `b`): summed
/// per kind of residual group, then the five groups that differ most.
fn groups(a: &Evaluation, b: &Evaluation) -> String {
    let mut kinds: Vec<(String, f64)> = Vec::new();
    let mut each: Vec<(f64, String)> = Vec::new();
    for (ga, gb) in a.groups.iter().zip(&b.groups) {
        let kind = format!("{:?}", ga.kind);
        let d = ga.chi2 - gb.chi2;
        match kinds.iter_mut().find(|(k, _)| *k == kind) {
            Some((_, sum)) => *sum += d,
            None => kinds.push((kind.clone(), d)),
        }
        let rest = match (ga.rest_error_m, gb.rest_error_m) {
            (Some(ra), Some(rb)) => format!(", rest {:+.1e} / {:+.1e} m", ra, rb),
            _ => String::new(),
        };
        each.push((d, format!("{kind} at {:.1} s {d:+.1}{rest}", ga.t_start_s)));
    }
    each.sort_by(|x, y| y.0.abs().total_cmp(&x.0.abs()));
    format!(
        "per kind: {}; most: {}",
        kinds
            .iter()
            .map(|(k, d)| format!("{k} {d:+.1}"))
            .collect::<Vec<_>>()
            .join(", "),
        each.iter()
            .take(5)
            .map(|(_, l)| l.as_str())
            .collect::<Vec<_>>()
            .join("; ")
    )
}
