//! Chapter 5: PD + robust nonlinear compensation (Tables 5.1-5.5), through
//! `identify::compensation`.

use crate::common::*;
use identify::compensation::{design, verify, Compensation, DesignOptions, VerificationOptions};
use identify::controller::{Experiment, Law, Quantization};
use identify::friction::FrictionModel;
use identify::simulate::{simulate, Record, SimOptions};

/// Table 5.1: m = 1, Kp = 20, Kd = 0.5, continuous, §5.4 quantization.
fn table_5_1() -> Experiment {
    experiment(
        1.0,
        Law::Pd,
        20.0,
        0.5,
        0.0,
        CONTINUOUS,
        None,
        Quantization::DISSERTATION,
        Some(0.3),
    )
}

fn models_5_2_to_5_4() -> Vec<(String, FrictionModel)> {
    vec![
        (
            "Table 5.2 coulomb".into(),
            FrictionModel::coulomb(4.2, -4.0, 0.5, 0.5, 0.01).unwrap(),
        ),
        (
            "Table 5.3 stiction".into(),
            FrictionModel::stiction(4.2, -4.0, 2.1, -2.0, 0.5, 0.5, 0.01).unwrap(),
        ),
        (
            "Table 5.4 exponential".into(),
            FrictionModel::exponential(4.2, -4.0, 2.1, -2.0, 0.1, -0.1, 0.5, 0.5, 0.01).unwrap(),
        ),
        // Not in the dissertation: the general family (a jump to 3.2 / -3.0 N
        // at breakaway, then a fall to the same kinetic levels), class U too.
        (
            "general, beside Tables 5.3-5.4".into(),
            FrictionModel::general(4.2, -4.0, 3.2, -3.0, 1.1, -1.0, 0.1, -0.1, 0.5, 0.5, 0.01)
                .unwrap(),
        ),
    ]
}

/// Widths (s) of the successive constant-sign force pulses while the mass
/// is inside the extended band and off the reference (|x| > q/2, where the
/// law applies F~s±), with whether each pulse began at a crossing of the
/// reference (a complete pulse) rather than at the band's edge.
fn pulses(comp: &Compensation, m: &FrictionModel, e: &Experiment) -> Vec<(f64, bool)> {
    let e = e.with_law(comp.law()).unwrap();
    let tr = simulate(m, &e, &SimOptions::new(10.0, Record::EveryPeriod).unwrap());
    let half_q = 0.5 * e.quantization.position_m;
    let mut out = Vec::new();
    let mut cur: Option<(f64, f64, f64, bool)> = None; // start, end, sign, complete
    let mut prev_x = tr.x_m[0];
    for i in 0..tr.len() {
        let x = tr.x_m[i];
        let inside = x <= comp.x_high_m && x >= comp.x_low_m && x.abs() > half_q;
        let s = tr.u_n[i].signum();
        if inside && cur.is_some_and(|c| c.2 == s) {
            cur.as_mut().unwrap().1 = tr.t_s[i];
        } else {
            if let Some(c) = cur.take() {
                out.push((c.1 - c.0, c.3));
            }
            if inside {
                // Complete when the previous sample was on the other side of
                // (or at) the reference.
                cur = Some((
                    tr.t_s[i],
                    tr.t_s[i],
                    s,
                    prev_x * x <= 0.0 || prev_x.abs() <= half_q,
                ));
            }
        }
        prev_x = x;
    }
    if let Some(c) = cur {
        out.push((c.1 - c.0, c.3));
    }
    out
}

#[test]
fn tables_5_2_to_5_4_converge_to_the_origin() {
    let comp = Compensation::from_levels(4.3, -4.1, 4.2, -4.0, 20.0).unwrap();
    assert!((comp.eps_m - 0.005).abs() < 1e-12 && (comp.x_high_m - 0.205).abs() < 1e-12);
    let opts = VerificationOptions {
        starts_m: vec![0.3],
        duration_s: 10.0,
        ..VerificationOptions::default()
    };
    let v = verify(&models_5_2_to_5_4(), &table_5_1(), &comp, &opts).unwrap();
    for r in &v.compensated {
        eprintln!(
            "{}: converged {} in {:?} s, final {:.6} m, max |u| {:.3} N, {} sticks",
            r.model_label,
            r.converged,
            r.settling_time_s,
            r.final_error_m,
            r.max_abs_force_n,
            r.sticks
        );
        // At rest within half a position quantum of 0 (where the law is pure
        // damping): the settle band of two quanta holds it.
        assert!(r.converged, "{r:?}");
        assert!(r.final_error_m.abs() <= 0.5 * 0.00025 + 1e-12, "{r:?}");
        // §5.4: "the control force always exceeds the friction force when the
        // velocity becomes zero, thus the mass continues moving": the only
        // held stick is the final rest at the reference.
        assert_eq!(r.sticks, 1, "{r:?}");
        // Chapter 5's simulations settle within a few seconds.
        assert!(r.settling_time_s.unwrap() < 5.0, "{r:?}");
    }
    assert!(v.all_converged && v.pid.is_none());
    // PD alone from 0.3 m rests inside [x_L, x_H] = [-0.21, 0.20], not at 0.
    assert!((v.pd_alone.x_low_m + 0.21).abs() < 1e-12 && (v.pd_alone.x_high_m - 0.2).abs() < 1e-12);
    for r in &v.pd_alone.runs {
        assert!(!r.converged && r.final_error_m.abs() > 0.01, "{r:?}");
        assert!(r.final_error_m >= -0.21 && r.final_error_m <= 0.2, "{r:?}");
    }
}

#[test]
fn force_pulses_narrow_with_each_crossing() {
    let comp = Compensation::from_levels(4.3, -4.1, 4.2, -4.0, 20.0).unwrap();
    for (name, m) in models_5_2_to_5_4() {
        let p = pulses(&comp, &m, &table_5_1());
        eprintln!("{name}: pulses {p:?}");
        let complete: Vec<f64> = p.iter().filter(|p| p.1).map(|p| p.0).collect();
        // Coulomb barely overshoots (one crossing, §5.4); the others cross
        // several times.
        let need = if name.contains("coulomb") { 1 } else { 3 };
        assert!(complete.len() >= need, "{name}: {p:?}");
        // Each complete pulse narrower than the one before, by more than the
        // 1e-4 s controller step that resolves the widths.
        for w in complete.windows(2) {
            assert!(
                w[1] < w[0] - 1e-4,
                "{name}: pulses do not narrow: {complete:?}"
            );
        }
        // The entry pulse (from the band's edge) is followed by a narrower
        // complete pulse for Coulomb, which has no other.
        if name.contains("coulomb") {
            assert!(!p[0].1 && complete[0] < p[0].0, "{name}: {p:?}");
        }
    }
}

#[test]
fn table_5_5_rig_compensation_converges() {
    // The rig: sampled 200 Hz, rig resolutions with a truncating D/A, ±7.6 N;
    // levels ±2.0 N over the Table 3.1 bounds (about 1.875 / -1.57 N).
    let rig = experiment(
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
    let comp = Compensation::from_levels(2.0, -2.0, 1.744, -1.439, 20.0).unwrap();
    assert!((comp.x_high_m - 0.1).abs() < 1e-12 && (comp.x_low_m + 0.1).abs() < 1e-12);
    let models = vec![
        (
            "Table 4.11".to_string(),
            FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.01).unwrap(),
        ),
        // Edges of the static-level uncertainty (±2 standard deviations) and
        // the exact limit of the zero band.
        (
            "high levels".to_string(),
            FrictionModel::stiction(1.81, -1.505, 1.75, -1.45, 20.0, 3.0, 0.01).unwrap(),
        ),
        (
            "low levels".to_string(),
            FrictionModel::stiction(1.678, -1.373, 1.62, -1.32, 20.0, 3.0, 0.01).unwrap(),
        ),
        (
            "alpha 0".to_string(),
            FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.0).unwrap(),
        ),
    ];
    let v = verify(&models, &rig, &comp, &VerificationOptions::default()).unwrap();
    for r in &v.compensated {
        eprintln!(
            "Table 5.5 {} from {}: converged {} in {:?} s, final {:.6} m",
            r.model_label, r.x0_m, r.converged, r.settling_time_s, r.final_error_m
        );
        assert!(r.converged, "{r:?}");
        // Within the 2-quantum settle band; the law switches off within half
        // a quantum of the reading, and the reading is off by half a quantum.
        assert!(r.final_error_m.abs() <= 0.000245 + 1e-12, "{r:?}");
    }
    assert!(v.all_converged && v.worst_settling_time_s.unwrap() < 20.0);
    // PD alone: steady-state error inside the band, and PID: a limit cycle
    // (Table 4.11's is about 1 cm peak to peak) on the class-U models.
    assert!(v.pd_alone.worst_final_error_m <= v.pd_alone.x_high_m.max(-v.pd_alone.x_low_m));
    let pid = v.pid.as_ref().unwrap();
    for r in &pid.runs {
        eprintln!("Table 5.5 PID {}: {}", r.model_label, r.description);
    }
    assert!(pid.runs[0].limit_cycle, "{:?}", pid.runs[0]);
    let pp = pid.runs[0].peak_to_peak_m.unwrap();
    assert!((0.005..=0.015).contains(&pp), "{pp}");
}

#[test]
fn design_from_the_table_3_1_bounds() {
    // Bounds of Table 3.1 (SPEC §5.1: about 1.875 / -1.57 N), the rig's
    // 0.0037 N D/A: levels above the bounds, on the D/A's grid; a run on the
    // rig with them converges like Table 5.5's ±2.0 N.
    let c = design(
        1.875,
        -1.57,
        1.744,
        -1.439,
        20.0,
        0.0037,
        &DesignOptions::default(),
    )
    .unwrap();
    eprintln!("design: {c:?}");
    assert!(c.fs_plus_n > 1.875 && c.fs_minus_n < -1.57);
    assert!(
        c.fs_plus_n < 2.0 && c.fs_minus_n > -2.0,
        "tighter than Table 5.5's hand choice"
    );
    let rig = experiment(
        1.375,
        Law::Pd,
        20.0,
        0.5,
        0.0,
        RIG_200HZ,
        Some(7.6),
        Quantization::RIG,
        Some(0.3),
    );
    // The worst case the bounds allow: static levels at the bounds.
    let m = FrictionModel::stiction(1.875, -1.57, 1.8, -1.5, 20.0, 3.0, 0.01).unwrap();
    let v = verify(
        &[("at the bounds".into(), m)],
        &rig,
        &c,
        &VerificationOptions::default(),
    )
    .unwrap();
    assert!(v.all_converged, "{:?}", v.compensated);
}
