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

use super::params::{Kind, Spec, Z_SATURATED};
use super::ParamEstimate;
use crate::friction::FrictionModel;

/// Step of the central differences in `z`.
const H: f64 = 2e-3;

/// The Jacobian of `res` at `z` (rows: residuals), by central differences;
/// `None` where a residual vector changes length (a shot lost).
pub(crate) fn jacobian(
    res: &dyn Fn(&[f64]) -> Option<Vec<f64>>,
    z: &[f64],
    n: usize,
) -> Option<DMatrix<f64>> {
    let k = z.len();
    let mut j = DMatrix::zeros(n, k);
    for c in 0..k {
        let mut zp = z.to_vec();
        let mut zm = z.to_vec();
        zp[c] += H;
        zm[c] -= H;
        let (rp, rm) = (res(&zp)?, res(&zm)?);
        if rp.len() != n || rm.len() != n {
            return None;
        }
        for r in 0..n {
            j[(r, c)] = (rp[r] - rm[r]) / (2.0 * H);
        }
    }
    Some(j)
}

/// Levenberg-Marquardt steps from `z` on the residuals: the search's
/// simplex stops where its costs agree to a tolerance; this finds the
/// bottom of the valley it was in. Returns the point, its cost, and the
/// evaluations spent.
pub(crate) fn polish(
    res: &dyn Fn(&[f64]) -> Option<Vec<f64>>,
    z0: &[f64],
    iterations: usize,
) -> (Vec<f64>, f64, u64) {
    let cost = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let Some(mut r) = res(z0) else {
        return (z0.to_vec(), f64::INFINITY, 1);
    };
    let mut z = z0.to_vec();
    let mut c = cost(&r);
    let mut evals = 1u64;
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let Some(j) = jacobian(res, &z, r.len()) else {
            break;
        };
        evals += 2 * z.len() as u64;
        let jt = j.transpose();
        let jtj = &jt * &j;
        let g = &jt * DVector::from_column_slice(&r);
        let mut improved = false;
        for _ in 0..6 {
            let mut a = jtj.clone();
            for i in 0..z.len() {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-&g)) else {
                lambda *= 10.0;
                continue;
            };
            let zn: Vec<f64> = z
                .iter()
                .zip(step.iter())
                .map(|(a, b)| (a + b.clamp(-2.0, 2.0)).clamp(-Z_SATURATED, Z_SATURATED))
                .collect();
            evals += 1;
            if let Some(rn) = res(&zn) {
                let cn = cost(&rn);
                if cn < c {
                    let gain = c - cn;
                    (z, r, c) = (zn, rn, cn);
                    lambda = (lambda * 0.3).max(1e-7);
                    improved = gain > 1e-4 * c.max(1.0);
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (z, c, evals)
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
    j: Option<&DMatrix<f64>>,
    s2: f64,
    r: &[f64],
    clusters: &[usize],
) -> Vec<ParamEstimate> {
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
                        Some(var.sqrt())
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
                            (!on_free).then(|| (cov[(i, i)] * s2).max(0.0).sqrt())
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
            let (mut lower, mut upper, mut identifiable, mut note) = match sd[i] {
                Some(s) if s.is_finite() => {
                    let (za, zb) = (z[i] - 1.96 * s, z[i] + 1.96 * s);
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
                _ => {
                    let (a, b) = (
                        spec.reported(p, p.lo, model),
                        spec.reported(p, p.hi, model),
                    );
                    (
                        a.min(b),
                        a.max(b),
                        false,
                        Some("the trace does not pin this parameter down: the cost is flat along it (or along a combination with others)".to_string()),
                    )
                }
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
    fn polish_solves_a_linear_least_squares_problem() {
        // r = A z - y, minimum at z = (1, -2).
        let res = |z: &[f64]| Some(vec![z[0] - 1.0, z[1] + 2.0, z[0] + z[1] + 1.0]);
        let (z, c, _) = polish(&res, &[0.0, 0.0], 20);
        assert!(
            (z[0] - 1.0).abs() < 1e-4 && (z[1] + 2.0).abs() < 1e-4,
            "{z:?}"
        );
        assert!(c < 1e-8);
        let j = jacobian(&res, &z, 3).unwrap();
        assert!((j[(2, 0)] - 1.0).abs() < 1e-9 && (j[(1, 0)]).abs() < 1e-9);
    }
}
