//! §3.2, Table 3.2: PD control of the rig comes to rest inside the sticking
//! band `[x_L, x_H]`, not at the reference, with a force still applied.

use crate::common::*;
use identify::controller::{Law, Quantization};
use identify::friction::FrictionModel;
use identify::simulate::{simulate, Record, SimOptions};

/// Table 3.2 on the rig: m = 1.375, Kp = 20, Kd = 0.5, sampled at 200 Hz with
/// the rig's resolutions, truncating D/A and ±7.6 N, from x0 = 0.3 m.
fn table_3_2() -> identify::controller::Experiment {
    experiment(
        1.375,
        Law::Pd,
        20.0,
        0.5,
        0.0,
        RIG_200HZ,
        Some(7.6),
        Quantization::RIG,
        Some(0.3),
    )
}

/// The force after one second for a Table 4.11-style stiction model with
/// negative-direction damping `b_minus` (the only slipping parameters that act:
/// from x0 = 0.3 the mass only ever moves towards x < 0 under PD).
fn force_after_1s(f_minus: f64, b_minus: f64) -> (f64, f64, bool) {
    let m = FrictionModel::stiction(1.744, -1.439, 1.69, f_minus, 20.0, b_minus, 0.01).unwrap();
    let tr = simulate(
        &m,
        &table_3_2(),
        &SimOptions::new(3.0, Record::EveryPeriod).unwrap(),
    );
    let i = tr.t_s.iter().position(|&t| t >= 1.0).unwrap();
    // Held from 1 s to the end: at rest for good.
    let held = tr.stuck[i..].iter().all(|&s| s) && tr.x_m[i..].iter().all(|&x| x == tr.x_m[i]);
    (tr.x_m[i], tr.u_n[i], held)
}

#[test]
fn pd_rests_inside_the_band_not_at_the_origin() {
    let (x_l, x_h) = (-1.744 / 20.0, 1.439 / 20.0);
    // Plausible slipping forces for the braked rig: Table 4.11's kinetic
    // levels (1.69 / -1.39 N, a drop "so small as to be almost Coulomb") down
    // to a 15 % drop, and negative-side damping from 1.5 to Table 4.11's 3.0
    // N·s/m. Every one must rest inside the band, away from 0.
    for f_minus in [-1.39, -1.25] {
        for b_minus in [1.5, 2.0, 2.5, 3.0] {
            let (x, u, held) = force_after_1s(f_minus, b_minus);
            assert!(held, "F-={f_minus} b-={b_minus}: not at rest after 1 s");
            assert!(
                x > x_l && x < x_h,
                "F-={f_minus} b-={b_minus}: x = {x} outside [{x_l}, {x_h}]"
            );
            // Not at the reference: further than 4 position quanta from it.
            assert!(
                x.abs() > 4.0 * 0.000245,
                "F-={f_minus} b-={b_minus}: x = {x}"
            );
            // The force still applied is the proportional force of the
            // reading (Kd term zero at rest), within the static levels.
            assert!(
                (u + 20.0 * x).abs() <= 20.0 * 0.000245 + 0.0037 + 1e-9,
                "u = {u}, x = {x}"
            );
            assert!(u > -1.439 && u < 1.744, "u = {u}");
        }
    }
}

#[test]
fn pd_force_after_one_second_is_about_one_newton() {
    // The force left after 1 s is set by how far the mass overshoots the
    // origin, i.e. by the damping on the negative side. Over the plausible
    // range b- in [1.5, 3] N·s/m (F- = -1.39 N) it spans about 1.18 N down
    // to 0.19 N, decreasing with b-; the dissertation's "about 1.0 N" (read
    // off Figure 3.4, ±0.2 N) must fall inside the span, and it does for
    // b- ≈ 1.75-2. Table 4.11's own b- = 3.0 (fitted to the PID cycle with
    // alpha = 0.01, which it absorbs) gives only ≈ 0.2 N.
    let us: Vec<f64> = [1.5, 1.75, 2.0, 2.5, 3.0]
        .iter()
        .map(|&b| force_after_1s(-1.39, b).1)
        .collect();
    for w in us.windows(2) {
        assert!(w[1] < w[0], "force not decreasing with b-: {us:?}");
    }
    assert!(us[0] > 1.0 && us[4] < 1.0, "{us:?}");
    // At b- = 1.75-2 the force is 1.0 N within the reading tolerance.
    assert!(us[1..3].iter().any(|u| (u - 1.0).abs() <= 0.2), "{us:?}");
}
