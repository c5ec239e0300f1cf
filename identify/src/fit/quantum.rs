//! The static levels against the output's quantum.
//!
//! The controller's output is a multiple of the D/A's quantum `q`, so the
//! rig breaks away at the same controller sum for every static level
//! between two outputs: a trace pins Fs to the quantum it falls in, not
//! within it. The search's cost takes the mean edge of that quantum (smooth
//! in Fs, so that it can be searched); it is the rig's exact edge only
//! where Fs is the quantum's centre. Off the centre the search's cost
//! credits a breakaway sum the rig cannot produce, and the curve's
//! parameters bend to use it. So a fit ends by moving each fitted level to
//! the centre of a quantum (the one it is in, or a neighbour) and settling
//! that direction's curve there; the best of them is the fit, and its cost
//! is then the rig's own.

use super::batch::Residuals;
use super::objective::{residuals, Shots};
use super::params::{Kind, Spec};
use super::search::Budget;
use super::shots::Measured;
use super::{marquardt, uncertainty};
use crate::controller::Experiment;
use crate::friction::Direction;

/// Levenberg-Marquardt iterations that settle a curve at a snapped level.
const SETTLE_ITERATIONS: usize = 3;

/// Centre of the quantum of width `q` that holds `fs_n`: every quantum
/// lies between two outputs `k q`, so the centres are the half-integers.
pub(crate) fn centre_n(q: f64, fs_n: f64) -> f64 {
    ((fs_n / q).floor() + 0.5) * q
}

/// Evaluations [`snap_levels`] needs at least (from the reserve): the
/// three centres of each direction, unsettled.
pub(crate) const RESERVE: u64 = 6;

/// `z` with each fitted static level moved to the centre of its quantum or
/// a neighbour's, whichever explains that direction's slips best once its
/// curve is settled there. Unchanged where the output is not quantized or
/// the levels are not fitted.
pub(crate) fn snap_levels(
    m: &Measured,
    exp: &Experiment,
    spec: &Spec,
    z: &[f64],
    budget: &Budget,
) -> Vec<f64> {
    let q = exp.quantization.force_n;
    let (searching, reporting) = (budget.search_stop(), budget.report_stop());
    let mut z = z.to_vec();
    if !(q > 0.0) {
        return z;
    }
    for d in [Direction::Positive, Direction::Negative] {
        let Some(i_fs) = spec.params.iter().position(|p| p.kind == Kind::Fs(d)) else {
            continue;
        };
        let p = &spec.params[i_fs];
        let others: Vec<usize> = (0..spec.len())
            .filter(|&i| i != i_fs && spec.params[i].kind.direction() == d)
            .collect();
        let embed = |zc: &[f64], zd: &[f64]| {
            let mut zz = zc.to_vec();
            for (j, &i) in others.iter().enumerate() {
                zz[i] = zd[j];
            }
            zz
        };
        let eval_at = |zz: &[f64], stop| {
            spec.model(zz)
                .ok()
                .and_then(|model| residuals(m, exp, &model, Shots::Breaking(d), stop))
        };
        // The curve's slopes at the search's point, once: a level moved by
        // a quantum or so barely changes them, so every centre settles on
        // them (a Jacobian an iteration at each centre took nine, each
        // costing twice the steps they served).
        let spend = || budget.spend();
        let zd_best: Vec<f64> = others.iter().map(|&i| z[i]).collect();
        let eval_here = |zd: &[f64]| eval_at(&embed(&z, zd), &searching);
        let slopes = (!others.is_empty() && !budget.exhausted())
            .then(|| uncertainty::central_jacobian(&Residuals::new(&spend, &eval_here), &zd_best))
            .flatten();
        let centre = centre_n(q, p.value(z[i_fs]));
        let mut best: Option<(f64, Vec<f64>)> = None;
        for k in [-1.0, 0.0, 1.0] {
            let c = centre + k * q;
            if !(p.lo.min(p.hi) < c && c < p.hi.max(p.lo)) {
                continue;
            }
            let mut zc = z.clone();
            zc[i_fs] = p.z(c);
            // Unsettled, out of the reserve.
            budget.report(1);
            let eval_unsettled = |zd: &[f64]| eval_at(&embed(&zc, zd), &reporting);
            let mut settle = marquardt::Descent::start(&Residuals::free(&eval_unsettled), &zd_best);
            let cost = settle.cost;
            if let Some(j) = slopes.as_ref().filter(|_| !budget.exhausted()) {
                let eval_c = |zd: &[f64]| eval_at(&embed(&zc, zd), &searching);
                settle.run_on(&Residuals::new(&spend, &eval_c), j, SETTLE_ITERATIONS);
                if settle.cost < cost {
                    zc = embed(&zc, &settle.z);
                }
            }
            let cost = cost.min(settle.cost);
            if best.as_ref().is_none_or(|b| cost < b.0) {
                best = Some((cost, zc));
            }
        }
        if let Some((_, zc)) = best {
            z = zc;
        }
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{breakaway_threshold, Rounding};

    #[test]
    fn a_centre_breaks_away_where_the_mean_edge_says() {
        let q = 0.0037;
        for fs in [0.8, 0.80104, 1.744, 2.0] {
            let c = centre_n(q, fs);
            assert!((c - fs).abs() <= 0.5 * q + 1e-12, "{fs} -> {c}");
            // The same quantum: the same exact threshold.
            let exact = breakaway_threshold(q, Rounding::Floor, fs, 1.0).0;
            assert_eq!(breakaway_threshold(q, Rounding::Floor, c, 1.0).0, exact);
            // The mean edge (Fs + q/2 under a floor) is exact at the centre.
            assert!((c + 0.5 * q - exact).abs() < 1e-12, "{fs}: {c} {exact}");
            let c_minus = centre_n(q, -fs);
            let exact = breakaway_threshold(q, Rounding::Floor, -fs, -1.0).0;
            assert!((c_minus + 0.5 * q - exact).abs() < 1e-12, "{}", -fs);
            let exact = breakaway_threshold(q, Rounding::Nearest, -fs, -1.0).0;
            assert!((c_minus - exact).abs() < 1e-12);
        }
    }
}
