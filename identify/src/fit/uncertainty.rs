//! What the trace pins down: a Gauss-Newton polish of the best point, then
//! the covariance of the parameters from the Jacobian of the residuals, as
//! 95 % intervals with an honest "not identifiable" where the trace leaves
//! a parameter (or a combination of them) free.
//!
//! The residuals of a shooting cost are smooth in the parameters (every
//! stick and band crossing is located, and the slide of each shot is
//! optimal, so its own derivative vanishes), so finite differences of them
//! are meaningful, unlike those of a cost made of event counts.

use nalgebra::{DMatrix, DVector};

use rayon::prelude::*;

use super::batch::Residuals;
use super::params::{Kind, Spec, Z_SATURATED};
use super::ParamEstimate;
use crate::friction::FrictionModel;

/// Step of the central differences in `z`. The cost is smooth only down to
/// the scale of the controller's quantization: a slip whose reading
/// crosses a position quantum one period earlier kicks the force by
/// `Kp q` and the derivative's share, so below a few per cent in `z` the
/// cost is rough, and a finer step measures that roughness instead of the
/// valley (on val_07 a step of 2e-3 left Levenberg-Marquardt stuck 250
/// above the truth's chi-square; 2.5e-2 reaches below it).
const H: f64 = 2.5e-2;

/// The Jacobian of `res` at `z` (rows: residuals), by central differences;
/// `None` where a residual vector changes length (a shot lost) or an
/// evaluation was refused. The columns run side by side.
pub(crate) fn jacobian(res: &Residuals, z: &[f64], n: usize) -> Option<DMatrix<f64>> {
    if z.is_empty() {
        return Some(DMatrix::zeros(n, 0));
    }
    central_jacobian(res, z).filter(|j| j.nrows() == n)
}

/// [`jacobian`] of whatever length the residuals have at `z`'s neighbours
/// (the same at all of them); `None` without parameters.
pub(crate) fn central_jacobian(res: &Residuals, z: &[f64]) -> Option<DMatrix<f64>> {
    let k = z.len();
    let points: Vec<Vec<f64>> = (0..k)
        .flat_map(|c| {
            [H, -H].map(|h| {
                let mut zc = z.to_vec();
                zc[c] += h;
                zc
            })
        })
        .collect();
    let rs = res.at_each(&points);
    let n = rs.first()?.as_ref()?.len();
    let mut j = DMatrix::zeros(n, k);
    for (c, pair) in rs.chunks(2).enumerate() {
        let (Some(rp), Some(rm)) = (&pair[0], &pair[1]) else {
            return None;
        };
        if rp.len() != n || rm.len() != n {
            return None;
        }
        for r in 0..n {
            j[(r, c)] = (rp[r] - rm[r]) / (2.0 * H);
        }
    }
    Some(j)
}

/// The Jacobian of `res` at `z` by forward differences from the residuals
/// there, `r0`: one evaluation a parameter, first order in the step.
/// `None` where a residual vector changes length.
pub(crate) fn forward_jacobian(res: &Residuals, z: &[f64], r0: &[f64]) -> Option<DMatrix<f64>> {
    let (n, k) = (r0.len(), z.len());
    let points: Vec<Vec<f64>> = (0..k)
        .map(|c| {
            let mut zc = z.to_vec();
            zc[c] += H;
            zc
        })
        .collect();
    let rs = res.at_each(&points);
    let mut j = DMatrix::zeros(n, k);
    for (c, rp) in rs.into_iter().enumerate() {
        let rp = rp?;
        if rp.len() != n {
            return None;
        }
        for r in 0..n {
            j[(r, c)] = (rp[r] - r0[r]) / H;
        }
    }
    Some(j)
}

/// What the intervals are computed from, at the best point.
#[derive(Clone, Copy)]
pub(crate) struct AtBest<'a> {
    /// The Jacobian of the residuals (rows: residuals).
    pub j: Option<&'a DMatrix<f64>>,
    /// The cost's scale, at least 1.
    pub s2: f64,
    pub r: &'a [f64],
    /// The residual count of each cluster (shot or reading), in order.
    pub clusters: &'a [usize],
    /// Per parameter, the variance (in `z`) that the cost's own modelling
    /// assumptions carry: see [`systematic_variance`].
    pub systematic: Option<&'a [f64]>,
    /// Per parameter, the `z` bounds [`walk_valley`] found (`None` within:
    /// the valley reaches a bound), widening the linear interval.
    pub walked: Option<&'a [Option<(f64, f64)>]>,
}

/// 95 % intervals of `spec`'s parameters at `z`, from the Jacobian `j` of
/// the residuals there and the cost's scale `s2 = max(1, chi2/dof)` (a
/// model that does not explain the trace to its noise gets wider intervals,
/// not falsely narrow ones).
///
/// The residuals of one shot are not independent: a misfit the model
/// cannot remove runs through a whole slip, and slips differ from one
/// another by what the noise did to each. So the variance of each parameter
/// is the larger of the model-based one and the cluster-robust (sandwich)
/// one over the shots, `B⁻¹ (Σ_c g_c g_cᵀ) B⁻¹` with `B = JᵀJ` and `g_c`
/// the score `J_cᵀ r_c` of cluster `c` (`clusters`: the residual count of
/// each, in order).
pub(crate) fn estimates(
    spec: &Spec,
    z: &[f64],
    model: &FrictionModel,
    at: &AtBest,
) -> Vec<ParamEstimate> {
    let AtBest {
        j,
        s2,
        r,
        clusters,
        systematic,
        walked,
    } = *at;
    let sys = |i: usize| systematic.map_or(0.0, |v| v[i]);
    let crit = critical_value(clusters.len());
    let k = spec.len();
    let vals = spec.values(z);
    let robust: Option<Vec<f64>> = j.and_then(|j| {
        if j.nrows() != r.len() || clusters.iter().sum::<usize>() != r.len() || clusters.len() < 3 {
            return None;
        }
        let b = j.transpose() * j;
        let binv = svd_of(&b)?
            .pseudo_inverse(1e-10 * b.max().abs().max(f64::MIN_POSITIVE))
            .ok()?;
        let mut meat = DMatrix::<f64>::zeros(k, k);
        let mut at = 0;
        for &n in clusters {
            let jc = j.rows(at, n);
            let rc = DVector::from_column_slice(&r[at..at + n]);
            let g = jc.transpose() * rc;
            meat += &g * g.transpose();
            at += n;
        }
        let gcount = clusters.len() as f64;
        let cov = &binv * meat * &binv * (gcount / (gcount - 1.0));
        Some((0..k).map(|i| cov[(i, i)].max(0.0)).collect())
    });
    // The covariance in z by the SVD's pseudo-inverse: directions whose
    // singular value is below 1e-8 of the largest are unconstrained.
    let sd: Vec<Option<f64>> = match j.and_then(|j| svd_of(&(j.transpose() * j))) {
        Some(svd) => {
            let smax = svd.singular_values.max();
            let free = svd
                .singular_values
                .iter()
                .any(|&s| s <= 1e-10 * smax.max(f64::MIN_POSITIVE));
            match svd
                .clone()
                .pseudo_inverse(1e-10 * smax.max(f64::MIN_POSITIVE))
            {
                Ok(cov) if !free => (0..k)
                    .map(|i| {
                        let model_based = (cov[(i, i)] * s2).max(0.0);
                        let var = robust
                            .as_ref()
                            .map_or(model_based, |v| v[i].max(model_based));
                        Some((var + sys(i)).sqrt())
                    })
                    .collect(),
                Ok(cov) => {
                    // A flat direction: the parameters that load on it are free.
                    let v = svd.v_t.as_ref().expect("asked for V");
                    (0..k)
                        .map(|i| {
                            let on_free = svd
                                .singular_values
                                .iter()
                                .enumerate()
                                .any(|(r, &s)| s <= 1e-10 * smax && v[(r, i)].abs() > 0.1);
                            (!on_free).then(|| ((cov[(i, i)] * s2).max(0.0) + sys(i)).sqrt())
                        })
                        .collect()
                }
                Err(_) => vec![None; k],
            }
        }
        None => vec![None; k],
    };
    spec.params
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let value = spec.reported(p, vals[i], model);
            let walk = walked.map(|w| w[i]);
            // The whole allowed range, flagged, with why.
            let unpinned = |why: &str| {
                let (a, b) = (spec.reported(p, p.lo, model), spec.reported(p, p.hi, model));
                (a.min(b), a.max(b), false, Some(why.to_string()))
            };
            let (mut lower, mut upper, mut identifiable, mut note) = match (sd[i], walk) {
                (_, Some(None)) => unpinned("the trace does not pin this parameter down: the cost stays within its interval threshold along a valley out to the parameter's bound"),
                (Some(s), walk) if s.is_finite() => {
                    let (mut za, mut zb) = (z[i] - crit * s, z[i] + crit * s);
                    if let Some(Some((lo, hi))) = walk {
                        za = za.min(lo);
                        zb = zb.max(hi);
                    }
                    let (a, b) = (
                        spec.reported(p, p.value(za), model),
                        spec.reported(p, p.value(zb), model),
                    );
                    let saturated = za < -Z_SATURATED || zb > Z_SATURATED;
                    // Too wide to act on: over half the allowed range, or
                    // a factor of 4 on a parameter that spans decades.
                    let wide = if p.log {
                        p.value(zb) > 4.0 * p.value(za)
                    } else {
                        (p.value(zb) - p.value(za)).abs() > 0.5 * (p.hi - p.lo).abs()
                    };
                    let ok = !saturated && !wide;
                    (
                        a.min(b),
                        a.max(b),
                        ok,
                        (!ok).then(|| "the trace does not pin this parameter down: its 95 % interval spans much of the allowed range".to_string()),
                    )
                }
                (_, _) => unpinned("the trace does not pin this parameter down: the cost is flat along it (or along a combination with others)"),
            };
            if let Kind::V0(d) = p.kind {
                let drop = (model.slip(d).df_n / model.static_level_n(d)).abs();
                if drop < 0.02 {
                    identifiable = false;
                    note = Some(format!(
                        "the drop is {:.1} % of the static level: its velocity scale cannot be seen",
                        drop * 100.0
                    ));
                }
            }
            lower = lower.min(value);
            upper = upper.max(value);
            ParamEstimate {
                name: p.name.to_string(),
                value,
                lower,
                upper,
                identifiable,
                note,
            }
        })
        .collect()
}

/// The two-sided 95 % critical value of an interval whose variance comes
/// from `g` independent clusters (shots and readings): Student's t with
/// `g - 1` degrees of freedom, since a cluster-robust variance from few
/// clusters is itself uncertain (Cameron and Miller 2015, §VI); the
/// normal's 1.96 as `g` grows.
pub(crate) fn critical_value(g: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    if g < 2 {
        return 1.96;
    }
    StudentsT::new(0.0, 1.0, (g - 1) as f64)
        .map_or(1.96, |t| t.inverse_cdf(0.975))
        .max(1.96)
}

/// Probes a valley walk takes per side at most: doublings out, then
/// bisections.
const WALK_DOUBLINGS: usize = 6;
const WALK_BISECTIONS: usize = 3;
/// Probes per side at most, each of two evaluations.
pub(crate) const WALK_PROBES: usize = WALK_DOUBLINGS + WALK_BISECTIONS;

/// Where the cost rises by `threshold` along each parameter's valley: the
/// `z` bounds per parameter, `None` where the valley reaches a bound first.
///
/// The Jacobian's intervals assume the cost is quadratic out to them; along
/// the curved valleys in which a slipping curve's drop, its velocity scale
/// and its viscous slope trade, it is not, and the cost can stay low many
/// linear half-widths out. So each side is walked: from the linear bound,
/// along the direction in which the other parameters follow (the
/// covariance's column), each probe's other parameters corrected by a
/// Gauss-Newton step on the best point's Jacobian, doubling out while the
/// cost stays under the threshold, then bisecting. The correction is not a
/// full refit, so the cost found is an upper bound of the profile's and
/// the walk never ends short of where the profile would.
pub(crate) fn walk_valley(
    res: &(dyn Fn(&[f64]) -> Option<Vec<f64>> + Sync),
    z: &[f64],
    cost0: f64,
    j: &DMatrix<f64>,
    threshold: f64,
) -> Option<Vec<Option<(f64, f64)>>> {
    let k = z.len();
    let b = j.transpose() * j;
    let cov = svd_of(&b)?
        .pseudo_inverse(1e-10 * b.max().abs().max(f64::MIN_POSITIVE))
        .ok()?;
    let cost = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    // Each parameter's two sides are walks of their own, run side by side.
    let walk = |i: usize| -> Option<(f64, f64)> {
        let cii = cov[(i, i)];
        if !(cii > 0.0 && cii.is_finite()) {
            return None;
        }
        let others: Vec<usize> = (0..k).filter(|&c| c != i).collect();
        let jo = j.select_columns(&others);
        let bo = jo.transpose() * &jo;
        let bo_inv = svd_of(&bo).and_then(|s| {
            s.pseudo_inverse(1e-10 * bo.max().abs().max(f64::MIN_POSITIVE))
                .ok()
        })?;
        let project = &bo_inv * jo.transpose();
        let dir: Vec<f64> = (0..k).map(|c| cov[(c, i)] / cii).collect();
        // The rise above the best cost at a distance t along the valley.
        let rise = |t: f64| -> Option<f64> {
            let mut zt: Vec<f64> = (0..k).map(|c| z[c] + t * dir[c]).collect();
            if zt[i].abs() >= Z_SATURATED {
                return None;
            }
            let r = res(&zt)?;
            let mut best = cost(&r);
            let step = &project * DVector::from_column_slice(&r);
            for (n, &c) in others.iter().enumerate() {
                zt[c] = (zt[c] - step[n]).clamp(-Z_SATURATED, Z_SATURATED);
            }
            if let Some(rc) = res(&zt) {
                best = best.min(cost(&rc));
            }
            Some(best - cost0)
        };
        let linear = (threshold * cii).sqrt();
        // Out once the rise reaches the threshold (to rounding: a quadratic
        // reaches it exactly at the linear bound).
        let out_at = threshold * (1.0 - 1e-9);
        let side = |sign: f64| -> Option<f64> {
            let (mut inside, mut t) = (0.0, linear);
            let mut outside = None;
            for _ in 0..WALK_DOUBLINGS {
                match rise(sign * t) {
                    None => return None,
                    Some(d) if d >= out_at => {
                        outside = Some(t);
                        break;
                    }
                    Some(_) => {
                        inside = t;
                        t *= 2.0;
                    }
                }
            }
            let mut hi = outside?;
            if inside == 0.0 {
                // Steeper than the quadratic: keep the linear bound.
                return Some(linear);
            }
            for _ in 0..WALK_BISECTIONS {
                let mid = 0.5 * (inside + hi);
                match rise(sign * mid) {
                    Some(d) if d < out_at => inside = mid,
                    Some(_) => hi = mid,
                    None => return None,
                }
            }
            Some(hi)
        };
        match rayon::join(|| side(-1.0), || side(1.0)) {
            (Some(lo), Some(hi)) => Some((z[i] - lo, z[i] + hi)),
            _ => None,
        }
    };
    Some((0..k).into_par_iter().map(walk).collect())
}

/// The variance per parameter (in `z`) that the cost's assumptions carry.
/// Each entry of `shifted` holds the residuals at the fitted point with one
/// assumption moved by its own standard uncertainty; the parameters would
/// have moved by the Gauss-Newton step `-(JᵀJ)⁻¹ Jᵀ (r_k - r)` to follow
/// it. A misfit of the model does not average out over shots the way the
/// noise does, so this part does not shrink with the trace's length: it is
/// what keeps an interval honest on a rig whose logger or quantizer the
/// cost models only on average.
pub(crate) fn systematic_variance(
    j: &DMatrix<f64>,
    r: &[f64],
    shifted: &[Option<Vec<f64>>],
) -> Option<Vec<f64>> {
    let mut var = vec![0.0; j.ncols()];
    for dz in gauss_newton_steps(j, r, shifted)?.iter().flatten() {
        for (v, x) in var.iter_mut().zip(dz.iter()) {
            *v += x * x;
        }
    }
    Some(var)
}

/// Per entry of `shifted` (residuals of the same parameters under changed
/// data or assumptions), the Gauss-Newton step `-(JᵀJ)⁻¹ Jᵀ (r_k - r)` by
/// which the parameters would follow the change; `None` for an entry that
/// is missing or of another length.
pub(crate) fn gauss_newton_steps(
    j: &DMatrix<f64>,
    r: &[f64],
    shifted: &[Option<Vec<f64>>],
) -> Option<Vec<Option<Vec<f64>>>> {
    if j.nrows() != r.len() {
        return None;
    }
    let b = j.transpose() * j;
    let binv = svd_of(&b)?
        .pseudo_inverse(1e-10 * b.max().abs().max(f64::MIN_POSITIVE))
        .ok()?;
    Some(
        shifted
            .iter()
            .map(|rk| {
                let rk = rk.as_ref().filter(|rk| rk.len() == r.len())?;
                let d = DVector::from_iterator(r.len(), rk.iter().zip(r).map(|(a, b)| a - b));
                Some((-(&binv * (j.transpose() * d))).iter().copied().collect())
            })
            .collect(),
    )
}

/// The SVD of `m`, or `None` where it has no meaning or does not converge:
/// nalgebra's iteration never ends on a matrix with a NaN or an infinity
/// (a Jacobian taken where the cost blows up), so those are refused first,
/// and the sweeps are capped.
fn svd_of(m: &DMatrix<f64>) -> Option<nalgebra::SVD<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    m.clone().try_svd(true, true, f64::EPSILON, 10_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn few_clusters_widen_the_critical_value_to_students() {
        assert!(
            (critical_value(6) - 2.5706).abs() < 1e-3,
            "{}",
            critical_value(6)
        );
        assert!((critical_value(1000) - 1.9623).abs() < 1e-3);
        assert_eq!(critical_value(1), 1.96);
    }

    #[test]
    fn the_jacobian_of_linear_residuals_is_their_matrix() {
        let res = |z: &[f64]| Some(vec![z[0] - 1.0, z[1] + 2.0, z[0] + z[1] + 1.0]);
        let j = jacobian(&Residuals::free(&res), &[1.0, -2.0], 3).unwrap();
        assert!((j[(2, 0)] - 1.0).abs() < 1e-9 && (j[(1, 0)]).abs() < 1e-9);
    }

    #[test]
    fn a_curved_valley_is_walked_out_to_where_the_cost_rises() {
        // A banana: r = (10 (z1 - z0²), z0 / 10 ... ) keeps the cost low far
        // along z1 = z0², where the quadratic at the minimum says it rises.
        let res = |z: &[f64]| Some(vec![10.0 * (z[1] - z[0] * z[0]), 0.1 * z[0], 0.1 * z[1]]);
        let z = [0.0, 0.0];
        let j = jacobian(&Residuals::free(&res), &z, 3).unwrap();
        let w = walk_valley(&res, &z, 0.0, &j, 3.84).unwrap();
        // Linear: |z0| < sqrt(3.84) / 0.1 ~ 19.6, past the bound of z: the
        // walk reaches it.
        assert!(w[0].is_none(), "{w:?}");
        // z1 is pinned by its own residual and the valley: finite.
        let (lo1, hi1) = w[1].expect("z1 is bounded");
        assert!(lo1 < 0.0 && hi1 > 0.0);
    }

    #[test]
    fn a_quadratic_cost_keeps_its_linear_interval() {
        let res = |z: &[f64]| Some(vec![z[0] - 1.0, 2.0 * (z[1] + 0.5)]);
        let z = [1.0, -0.5];
        let j = jacobian(&Residuals::free(&res), &z, 2).unwrap();
        let w = walk_valley(&res, &z, 0.0, &j, 3.84).unwrap();
        let (lo, hi) = w[0].unwrap();
        assert!((hi - z[0] - 3.84f64.sqrt()).abs() < 1e-6, "{hi}");
        assert!((z[0] - lo - 3.84f64.sqrt()).abs() < 1e-6, "{lo}");
        let (lo, hi) = w[1].unwrap();
        assert!((hi - lo - 3.84f64.sqrt()).abs() < 1e-6, "{lo} {hi}");
    }

    #[test]
    fn an_assumption_moves_the_parameters_by_the_refit_it_would_take() {
        // r = z - y: shifting the data y by 0.3 in the first residual moves
        // the least-squares z[0] by 0.3 / 2 (two residuals load on it).
        let j = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        let r = [0.0, 0.0, 0.0];
        let shifted = [Some(vec![0.3, 0.0, 0.0]), None, Some(vec![0.0])];
        let v = systematic_variance(&j, &r, &shifted).unwrap();
        assert!((v[0] - 0.15f64.powi(2)).abs() < 1e-12, "{v:?}");
        assert!(v[1].abs() < 1e-12, "{v:?}");
    }
}
