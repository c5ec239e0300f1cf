//! §4.3, Table 4.6: iteration maps of PID limit cycles
//! (`identify::limit_cycle::predict`).

use crate::common::*;
use identify::controller::{Law, Quantization};
use identify::friction::FrictionModel;
use identify::limit_cycle::{predict, LimitCyclePrediction, MapOptions};

const ALPHA: f64 = 0.001;

fn map(m: &FrictionModel) -> LimitCyclePrediction {
    predict(m, &table_4_6(1e-4), &MapOptions::default()).unwrap()
}

fn stiction(b: f64) -> FrictionModel {
    FrictionModel::stiction(4.0, -4.0, 2.0, -2.0, b, b, ALPHA).unwrap()
}

fn exponential(b: f64, v0: f64) -> FrictionModel {
    FrictionModel::exponential(4.0, -4.0, 2.0, -2.0, v0, -v0, b, b, ALPHA).unwrap()
}

fn report(name: &str, p: &LimitCyclePrediction) {
    eprintln!(
        "Table 4.6 {name}: fixed point {:.5} ± {:.5} m, slope {:.4}, simulated {:?}, a0 {:.5} a1 {:.5} a2 {:.5}, max residual {:.2e}",
        p.fixed_point_m, p.delta_m, p.slope, p.simulated_fixed_point_m, p.fit.a0, p.fit.a1, p.fit.a2, p.fit.max_residual_m
    );
}

/// Force resolution of a breakaway under Table 4.6 with the §4.2
/// quantization: half a quantum of each of output, Kp x and Kd v (N).
const DF_Q: f64 = 0.5 * (0.005 + 10.0 * 0.00025 + 10.0 * 0.01);

#[test]
fn coulomb_fixed_point_at_the_origin() {
    // Exact limit (alpha = 0, no quantization): the map is linear through
    // the origin (homogeneous dynamics between breakaways), so a0 = 0 up to
    // the integration error of the breakaway instant, O(step x velocity) =
    // 1e-4 s x 1e-2 m/s = 1e-6 m.
    let mut exact = table_4_6(1e-4);
    exact.quantization = Quantization::NONE;
    for b in [0.0, 1.0, 2.0] {
        let m = FrictionModel::coulomb(4.0, -4.0, b, b, 0.0).unwrap();
        let p = predict(&m, &exact, &MapOptions::default()).unwrap();
        report(&format!("coulomb b={b} exact limit"), &p);
        assert!(p.fit.a0.abs() < 1e-6, "b={b}: a0 {}", p.fit.a0);
        assert!(p.fixed_point_m <= p.delta_m + 1e-5, "b={b}: {p:?}");
        assert!(p.stable && p.slope > 0.0);
        assert_eq!(p.simulated_fixed_point_m, Some(0.0), "b={b}: {:?}", p.notes);
    }
    // Table 4.6 settings (alpha, §4.2 quantization): each of the two
    // breakaways per cycle is off by up to DF_Q, worth DF_Q/Kp of position,
    // so the intercept lies within 2 DF_Q/Kp of 0 and the fixed point within
    // that band divided by the contraction 1 - slope.
    let mut last = f64::INFINITY;
    for b in [0.0, 1.0, 2.0] {
        let m = FrictionModel::coulomb(4.0, -4.0, b, b, ALPHA).unwrap();
        let p = map(&m);
        report(&format!("coulomb b={b}"), &p);
        let band = 2.0 * DF_Q / 10.0;
        assert!(p.fit.a0.abs() <= band, "b={b}: a0 {}", p.fit.a0);
        assert!(p.stable, "b={b}");
        assert!(p.fixed_point_m <= band / (1.0 - p.slope), "b={b}: {p:?}");
        let sim = p.simulated_fixed_point_m.unwrap();
        assert!(sim <= band / (1.0 - p.slope), "b={b}: simulated {sim}");
        // More damping contracts faster: smaller slope.
        assert!(p.slope < last, "b={b}: slope {}", p.slope);
        last = p.slope;
    }
}

#[test]
fn stiction_stable_limit_cycle_shrinking_with_damping() {
    let mut prev = f64::INFINITY;
    for b in [0.0, 1.0, 2.0] {
        let p = map(&stiction(b));
        report(&format!("stiction b={b}"), &p);
        // Non-zero: the intercept is beyond twice the quantization band that
        // holds the Coulomb intercepts.
        assert!(
            p.fit.a0 > 2.0 * (2.0 * DF_Q / 10.0),
            "b={b}: a0 {}",
            p.fit.a0
        );
        assert!(p.fixed_point_m - p.delta_m > 0.0, "b={b}");
        assert!(
            p.stable && p.slope > 0.0 && p.slope < 1.0,
            "b={b}: slope {}",
            p.slope
        );
        // Inside the sampled span: no extrapolation.
        assert!(p.fixed_point_m >= 0.25 * 0.4 && p.fixed_point_m <= 1.1 * 0.4);
        // The simulated map's own fixed point agrees with the fit's within
        // its conservative band.
        let sim = p.simulated_fixed_point_m.unwrap();
        assert!(
            (sim - p.fixed_point_m).abs() <= p.delta_m,
            "b={b}: simulated {sim}"
        );
        // More viscous damping, smaller cycle (beyond both bands).
        assert!(p.fixed_point_m + p.delta_m < prev, "b={b}: not decreasing");
        prev = p.fixed_point_m - p.delta_m;
    }
}

#[test]
fn exponential_stable_limit_cycle_larger_than_stiction() {
    let st: Vec<LimitCyclePrediction> =
        [0.0, 1.0, 2.0].iter().map(|&b| map(&stiction(b))).collect();
    for v0 in [0.05, 0.1] {
        let mut prev = f64::INFINITY;
        for (k, b) in [0.0, 1.0, 2.0].into_iter().enumerate() {
            let p = map(&exponential(b, v0));
            report(&format!("exponential b={b} v0={v0}"), &p);
            assert!(
                p.stable && p.slope > 0.0 && p.slope < 1.0,
                "b={b} v0={v0}: slope {}",
                p.slope
            );
            let sim = p.simulated_fixed_point_m.unwrap();
            assert!(
                (sim - p.fixed_point_m).abs() <= p.delta_m,
                "b={b} v0={v0}: simulated {sim}"
            );
            // §4.3: "at larger amplitudes than those for stiction".
            let s = &st[k];
            assert!(
                p.fixed_point_m - p.delta_m > s.fixed_point_m + s.delta_m,
                "b={b} v0={v0}: exponential {} ± {} vs stiction {} ± {}",
                p.fixed_point_m,
                p.delta_m,
                s.fixed_point_m,
                s.delta_m
            );
            assert!(
                p.fixed_point_m < prev,
                "b={b} v0={v0}: not decreasing with b"
            );
            prev = p.fixed_point_m;
        }
    }
}

#[test]
fn map_converges_as_the_step_shrinks() {
    // The fixed point at the default step 1e-4 s agrees with 3e-5 s well
    // inside delta: the step is not what sets the answer.
    let m = stiction(0.0);
    let fine = predict(&m, &table_4_6(3e-5), &MapOptions::default()).unwrap();
    let base = map(&m);
    let coarse = predict(&m, &table_4_6(3e-4), &MapOptions::default()).unwrap();
    let d1 = (base.fixed_point_m - fine.fixed_point_m).abs();
    let d0 = (coarse.fixed_point_m - fine.fixed_point_m).abs();
    eprintln!(
        "stiction b=0 fixed point: step 3e-4 {:.5}, 1e-4 {:.5}, 3e-5 {:.5}",
        coarse.fixed_point_m, base.fixed_point_m, fine.fixed_point_m
    );
    assert!(d1 <= 0.25 * base.delta_m, "{d1} vs delta {}", base.delta_m);
    assert!(d0 <= base.delta_m, "{d0}");
}

#[test]
fn predict_rejects_a_non_pid_law() {
    let e = experiment(
        1.0,
        Law::Pd,
        10.0,
        10.0,
        0.0,
        CONTINUOUS,
        None,
        Quantization::DISSERTATION,
        None,
    );
    let err = predict(&stiction(0.0), &e, &MapOptions::default()).unwrap_err();
    assert!(err.to_string().contains("controller.law"), "{err}");
    let err = predict(
        &stiction(0.0),
        &table_4_6(1e-4),
        &MapOptions {
            points: 3,
            ..MapOptions::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("points"), "{err}");
}

#[test]
fn map_on_the_rig_sampled_controller() {
    // Any experiment must work: the rig's sampled PID with Table 4.11.
    let e = experiment(
        1.375,
        Law::Pid,
        20.0,
        0.5,
        40.0,
        RIG_200HZ,
        Some(7.6),
        Quantization::RIG,
        None,
    );
    let m = FrictionModel::stiction(1.744, -1.439, 1.69, -1.39, 20.0, 3.0, 0.01).unwrap();
    let p = predict(
        &m,
        &e,
        &MapOptions {
            points: 12,
            max_time_s: 300.0,
            ..MapOptions::default()
        },
    )
    .unwrap();
    report("rig Table 4.11 (sampled 200 Hz)", &p);
    assert_eq!(p.map.len(), 12);
    assert!((p.x_high_m - 1.439 / 20.0).abs() < 1e-12);
    // The time response of the same rig settles into a cycle whose sticks at
    // x > 0 are the simulated map's fixed point, within 4 position quanta
    // (the bisection stops at half a quantum; the stick positions of the
    // cycle scatter by a few quanta).
    let mut rig = e;
    rig.initial_state = Some(identify::controller::InitialState {
        x_m: 0.3,
        v_mps: 0.0,
    });
    let tr = identify::simulate::simulate(
        &m,
        &rig,
        &identify::simulate::SimOptions::new(150.0, identify::simulate::Record::EventsOnly)
            .unwrap(),
    );
    let x_plus = dwells(&tr).iter().rev().find(|s| s.x_m > 0.0).unwrap().x_m;
    let sim = p.simulated_fixed_point_m.unwrap();
    assert!(
        (sim - x_plus).abs() <= 4.0 * 0.000245,
        "simulated fixed point {sim} vs cycle {x_plus}: {:?}",
        p.notes
    );
    assert!(p.stable && (p.fixed_point_m - sim).abs() <= p.delta_m + 4.0 * 0.000245);
}
