//! Fits of traces that stickslip's own simulator did not make.
//!
//! `data/` holds twelve PID traces from an independent rig simulator (RK4
//! at 10 kHz with located stick events, the App. B controller at 200 Hz
//! with noise in both the controller's and the logger's reading, a logger
//! with its own clock), with their true models (SPEC §7). A modelling or
//! analysis choice that is wrong in the same way in stickslip's simulator
//! and in its cost cannot show on stickslip's own traces; it shows here.
//!
//! Each case is fitted by the real binary with the CLI's defaults, as a lab
//! would, and scored with the limits a lab holds it to: Fs within 2 % with a
//! PD table (5 % without), `F_o` within 5 %, the slipping-force curve over
//! the velocities the trace reaches within 3 % of Fs (RMS), coulomb against
//! class U right. Over the set, at least 90 % of the intervals marked
//! identifiable contain the truth (95 % intervals: about 1 in 20 may miss).
//! And the search finds the best point of its own cost: the truth never
//! scores a chi-square lower than the fit's by more than the 95 % interval
//! threshold.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use serde_json::Value;

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/validation/data")
}

fn stickslip(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_stickslip"))
        .args(args)
        .output()
        .expect("the stickslip binary runs");
    assert!(
        out.status.success(),
        "stickslip {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON document")
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut v = v;
    for p in path {
        v = &v[*p];
    }
    v.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {v}"))
}

/// The slipping force of one direction of a model document at velocity
/// `v` (score-validation's `curve`).
fn curve(model: &Value, side: &str, v: f64) -> f64 {
    let p = &model[side];
    let alpha = model["alpha_mps"].as_f64().unwrap_or(0.0);
    let w = if side == "slip_plus" {
        v - alpha
    } else {
        v + alpha
    };
    let (f0, df, v0, b) = (
        num(p, &["f0_n"]),
        num(p, &["df_n"]),
        num(p, &["v0_mps"]),
        num(p, &["b_nspm"]),
    );
    let drop = if df == 0.0 || v0 == 0.0 {
        0.0
    } else {
        df * (1.0 - (-w / v0).exp())
    };
    f0 - drop + b * w
}

#[derive(Debug, Clone)]
struct Score {
    case: String,
    pd_table: bool,
    fs_err: f64,
    fo_err: f64,
    curve_err: f64,
    family: String,
    family_ok: bool,
    covered: usize,
    intervals: usize,
    fit_chi2: f64,
    truth_chi2: f64,
    /// The 95 % threshold of the fit's own cost.
    threshold: f64,
}

impl Score {
    fn within_limits(&self) -> bool {
        let tol_fs = if self.pd_table { 0.02 } else { 0.05 };
        self.fs_err <= tol_fs && self.fo_err <= 0.05 && self.curve_err <= 0.03 && self.family_ok
    }
}

/// `stickslip evaluate --json` of a model document on a case's trace.
fn evaluate(case: &str, model: &Value) -> Value {
    let file = |suffix: &str| data().join(format!("{case}{suffix}"));
    // One file per call: the tests run side by side, on the same cases.
    static CALLS: AtomicUsize = AtomicUsize::new(0);
    let model_file = std::env::temp_dir().join(format!(
        "stickslip-validation-{}-{case}-{}.json",
        std::process::id(),
        CALLS.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::write(&model_file, model.to_string()).unwrap();
    let e = stickslip(&[
        "evaluate",
        "--trace",
        file(".csv").to_str().unwrap(),
        "--meta",
        file(".meta.json").to_str().unwrap(),
        "--model",
        model_file.to_str().unwrap(),
        "--json",
    ]);
    let _ = std::fs::remove_file(&model_file);
    e
}

fn score(case: &str) -> Score {
    let d = data();
    let file = |suffix: &str| d.join(format!("{case}{suffix}"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (trace, meta, pd) = (s(&file(".csv")), s(&file(".meta.json")), file(".pd.csv"));
    let mut args = vec![
        "fit", "--trace", &trace, "--meta", &meta, "--seed", "1", "--json",
    ];
    let pd_s = s(&pd);
    let pd_table = pd.exists();
    if pd_table {
        args.extend(["--sticking-limits", &pd_s]);
    }
    let out = stickslip(&args);
    let truth_doc: Value =
        serde_json::from_str(&std::fs::read_to_string(file(".truth.json")).unwrap()).unwrap();
    let (m, t) = (&out["model"], &truth_doc["model"]);
    let rel = |a: f64, b: f64| (a / b - 1.0).abs();
    let fs_err = rel(num(m, &["fs_plus_n"]), num(t, &["fs_plus_n"]))
        .max(rel(num(m, &["fs_minus_n"]), num(t, &["fs_minus_n"])));
    let fo_err = rel(
        num(m, &["slip_plus", "f0_n"]),
        num(t, &["slip_plus", "f0_n"]),
    )
    .max(rel(
        num(m, &["slip_minus", "f0_n"]),
        num(t, &["slip_minus", "f0_n"]),
    ));
    let lo = truth_doc["v_range_mps"][0].as_f64().unwrap();
    let hi = truth_doc["v_range_mps"][1].as_f64().unwrap();
    let mut curve_err: f64 = 0.0;
    for (side, a, b, fs) in [
        ("slip_plus", 1e-4, hi, num(t, &["fs_plus_n"])),
        ("slip_minus", lo, -1e-4, -num(t, &["fs_minus_n"])),
    ] {
        let sq: f64 = (0..200)
            .map(|k| {
                let v = a + (b - a) * k as f64 / 199.0;
                let fitted = curve(m, side, v);
                let mut tt = t.clone();
                tt["alpha_mps"] = 0.0.into();
                (fitted - curve(&tt, side, v)).powi(2)
            })
            .sum();
        curve_err = curve_err.max((sq / 200.0).sqrt() / fs);
    }
    let family = m["family"].as_str().unwrap().to_string();
    let family_ok = (family == "coulomb") == (truth_doc["class"] == "coulomb");
    let (mut covered, mut intervals) = (0, 0);
    if family == t["family"].as_str().unwrap() {
        for (name, u) in out["uncertainty"].as_object().unwrap() {
            if u["identifiable"] != true || u["lower"].is_null() {
                continue;
            }
            let tv = match name.rsplit_once('.') {
                Some((obj, key)) => num(t, &[obj, key]),
                None => num(t, &[name.as_str()]),
            };
            intervals += 1;
            covered +=
                usize::from(num(u, &["lower"]) - 1e-12 <= tv && tv <= num(u, &["upper"]) + 1e-12);
        }
    }
    // The truth's cost on the fit's own objective (its curves at the fit's
    // levels where those are fixed).
    // With the static levels fixed from the sticking limits, the search's
    // own space holds the truth's curves at those levels, not the truth's
    // levels: that is the point to compare with.
    let mut truth_in_space = t.clone();
    if pd_table {
        for (level, side) in [("fs_plus_n", "slip_plus"), ("fs_minus_n", "slip_minus")] {
            truth_in_space[level] = m[level].clone();
            if matches!(t["family"].as_str(), Some("coulomb" | "exponential")) {
                truth_in_space[side]["f0_n"] = m[level].clone();
            }
        }
    }
    let e = evaluate(case, &truth_in_space);
    let fit_chi2 = num(&out, &["goodness", "chi2"]);
    Score {
        case: case.to_string(),
        pd_table,
        fs_err,
        fo_err,
        curve_err,
        family,
        family_ok,
        covered,
        intervals,
        fit_chi2,
        truth_chi2: num(&e, &["chi2"]),
        threshold: num(&out, &["goodness", "interval_delta_chi2"]),
    }
}

const CASES: [&str; 12] = [
    "val_01", "val_02", "val_03", "val_04", "val_05", "val_06", "val_07", "val_08", "val_09",
    "val_10", "val_11", "val_12",
];

/// Every case fitted once, the first time any test asks.
fn scores() -> &'static [Score] {
    static S: OnceLock<Vec<Score>> = OnceLock::new();
    S.get_or_init(|| {
        let s: Vec<Score> = CASES.iter().map(|c| score(c)).collect();
        for r in &s {
            eprintln!(
                "{} within limits {:5}: Fs {:5.2} %, F_o {:5.2} %, curve {:5.2} %, {} (class ok {}), intervals {}/{}, chi2 fit {:.1} truth {:.1}",
                r.case,
                r.within_limits(),
                100.0 * r.fs_err,
                100.0 * r.fo_err,
                100.0 * r.curve_err,
                r.family,
                r.family_ok,
                r.covered,
                r.intervals,
                r.fit_chi2,
                r.truth_chi2
            );
        }
        s
    })
}

fn case(name: &str) -> &'static Score {
    scores().iter().find(|s| s.case == name).unwrap()
}

fn assert_within_limits(name: &str) {
    let s = case(name);
    assert!(s.within_limits(), "{s:#?}");
}

#[test]
fn the_search_finds_the_best_point_of_its_own_cost_on_every_case() {
    for s in scores() {
        assert!(
            s.truth_chi2 >= s.fit_chi2 - s.threshold,
            "{}: the truth scores chi2 {:.1}, the fit {:.1} (threshold {:.1}): the search missed a better point",
            s.case,
            s.truth_chi2,
            s.fit_chi2,
            s.threshold
        );
    }
}

/// val_08's start-up overshoots and stops for 40 ms, less than its
/// derivative filter (8 samples) takes to forget the approach. A shot
/// started from that stop, with the controller taken for settled, put the
/// true model's rest 3 quanta off (chi-square 3.9 per residual on that slip,
/// 457 of the truth's 569 above the fit's). The start-up's shot runs on
/// through such a stop now.
#[test]
fn a_stop_too_short_to_settle_the_controller_starts_no_shot() {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(data().join("val_08.truth.json")).unwrap())
            .unwrap();
    let e = evaluate("val_08", &truth["model"]);
    // The true model's chi-square per residual, shot by shot (the slips
    // and the start-up): 0.3-1.2 on val_08's settled shots.
    let worst = e["groups"]
        .as_array()
        .expect("an evaluation has its groups")
        .iter()
        .filter(|g| {
            g["kind"]
                .as_str()
                .is_some_and(|k| k.starts_with("slip") || k == "start_up")
        })
        .map(|g| (num(g, &["chi2"]) / num(g, &["count"]), g["label"].clone()))
        .fold((0.0, Value::Null), |a, b| if b.0 > a.0 { b } else { a });
    assert!(!worst.1.is_null(), "val_08's evaluation has no shots");
    assert!(worst.0 < 2.0, "{worst:?}");
}

/// A model at the fit's own bound (`v0 = 1e-4`, the narrowest drop it
/// allows) that stops from a speed of ten `v0` within one period, in
/// val_02's start-up: its simulation went infinite and its chi-square
/// came out as null, a point the search then could neither score nor
/// leave behind.
#[test]
fn the_narrowest_drop_the_fit_allows_is_simulated_to_a_finite_cost() {
    let model = serde_json::json!({
        "family": "exponential",
        "fs_plus_n": 1.893, "fs_minus_n": -1.258, "alpha_mps": 0.0,
        "slip_plus": {"f0_n": 1.893, "df_n": 0.00095, "v0_mps": 0.0001, "b_nspm": 1.622},
        "slip_minus": {"f0_n": -1.258, "df_n": -0.733, "v0_mps": -1.931, "b_nspm": 1.964}
    });
    let e = evaluate("val_02", &model);
    assert!(
        e["chi2"].as_f64().is_some_and(f64::is_finite),
        "{}",
        e["chi2"]
    );
    for g in e["groups"]
        .as_array()
        .expect("an evaluation has its groups")
    {
        assert!(g["chi2"].as_f64().is_some_and(f64::is_finite), "{g}");
    }
}

#[test]
fn ninety_percent_of_the_identifiable_intervals_contain_the_truth() {
    let covered: usize = scores().iter().map(|s| s.covered).sum();
    let total: usize = scores().iter().map(|s| s.intervals).sum();
    assert!(total >= 20, "only {total} intervals counted");
    assert!(
        covered as f64 >= 0.9 * total as f64,
        "{covered} of {total} intervals contain the truth"
    );
}

macro_rules! within_limits {
    ($($name:ident),*) => {$(
        #[test]
        fn $name() {
            assert_within_limits(stringify!($name));
        }
    )*};
}

within_limits!(
    val_01, val_02, val_03, val_04, val_05, val_06, val_07, val_08, val_09, val_10, val_11, val_12
);
