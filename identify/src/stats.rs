//! Small statistics toolbox for the estimators of `identify`: location and
//! scale (classical and robust), ordinary least squares with a t-test on the
//! slope, and the exact one-sided normal tolerance factor.
//!
//! The tolerance factor needs quantiles of the **noncentral** t distribution,
//! which `statrs` does not have. The crates that do (small single-author
//! statistics collections) were weighed against a self-contained
//! implementation here: the CDF is one smooth one-dimensional integral
//! (see [`noncentral_t_cdf`]), evaluated by adaptive Gauss–Kronrod, which
//! is short, auditable and tested against published tolerance factors.
//! `statrs` supplies the central pieces (normal CDF/quantile, Student t,
//! `ln Γ`).

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
use statrs::function::erf::erfc;
use statrs::function::gamma::ln_gamma;

use crate::error::{Error, Result};

/// Arithmetic mean; `NaN` for an empty slice.
pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Sample standard deviation (divisor `n - 1`); `NaN` for fewer than 2 values.
pub fn sample_std(xs: &[f64]) -> f64 {
    if xs.len() < 2 {
        return f64::NAN;
    }
    let m = mean(xs);
    let ss: f64 = xs.iter().map(|x| (x - m) * (x - m)).sum();
    (ss / (xs.len() - 1) as f64).sqrt()
}

/// Median (mean of the two middle values for an even count); `NaN` if empty.
pub fn median(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Median absolute deviation from the median (unscaled).
pub fn mad(xs: &[f64]) -> f64 {
    let m = median(xs);
    let dev: Vec<f64> = xs.iter().map(|x| (x - m).abs()).collect();
    median(&dev)
}

/// Robust scores and the rule that produced them.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustScores {
    /// One score per value, comparable to a standard normal deviate.
    pub scores: Vec<f64>,
    /// Which scale was used (for the report).
    pub rule: RobustRule,
}

/// The scale behind [`RobustScores`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustRule {
    /// Iglewicz–Hoaglin modified z-score `0.6745 (x - median) / MAD`.
    Mad,
    /// More than half of the values coincide (MAD = 0): the mean absolute
    /// deviation from the median, scaled by `sqrt(pi/2)` to estimate a
    /// normal sigma, `(x - median) / (1.2533 * MeanAD)`.
    MeanAbsoluteDeviation,
    /// All values are equal: every score is 0.
    Constant,
}

/// Modified z-scores (Iglewicz & Hoaglin 1993). A single wild value cannot
/// inflate the median or the MAD, so, unlike the classical z-score, it
/// cannot hide itself. When the MAD is 0 (ties in more than half of the
/// values, e.g. a coarse position resolution), falls back to the scaled
/// mean absolute deviation, which is 0 only when all values are equal.
pub fn modified_z_scores(xs: &[f64]) -> RobustScores {
    /// `Φ⁻¹(0.75)`: makes the MAD a consistent estimate of a normal sigma.
    const MAD_TO_Z: f64 = 0.6745;
    /// `sqrt(pi/2)`: makes the mean absolute deviation estimate sigma.
    const MEANAD_TO_SIGMA: f64 = 1.253_314_137_315_500_3;
    let med = median(xs);
    let m = mad(xs);
    // Differences at the level of float rounding are no spread: without this
    // floor, values equal up to an ulp would get huge scores.
    let floor = 1e-9 * xs.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
    if m > floor {
        return RobustScores {
            scores: xs.iter().map(|x| MAD_TO_Z * (x - med) / m).collect(),
            rule: RobustRule::Mad,
        };
    }
    let mean_ad = xs.iter().map(|x| (x - med).abs()).sum::<f64>() / xs.len() as f64;
    if mean_ad > floor {
        RobustScores {
            scores: xs
                .iter()
                .map(|x| (x - med) / (MEANAD_TO_SIGMA * mean_ad))
                .collect(),
            rule: RobustRule::MeanAbsoluteDeviation,
        }
    } else {
        RobustScores {
            scores: vec![0.0; xs.len()],
            rule: RobustRule::Constant,
        }
    }
}

/// Ordinary least-squares line `y = intercept + slope * x` with the
/// classical inference on the slope.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearFit {
    pub slope: f64,
    pub intercept: f64,
    /// Standard error of the slope, `s / sqrt(Sxx)`.
    pub slope_stderr: f64,
    /// Residual standard deviation `sqrt(SSE / (n - 2))`.
    pub residual_std: f64,
    /// Two-sided p-value of `slope = 0` (Student t, `n - 2` dof).
    pub p_value: f64,
    /// `y - fitted`, one per point.
    pub residuals: Vec<f64>,
    pub n: usize,
    /// Mean of `x` and `Sxx = Σ (x - x̄)²`, for predictions and leverages.
    pub x_mean: f64,
    pub sxx: f64,
}

impl LinearFit {
    /// Leverage-like factor of a prediction at `x0`:
    /// `h0 = 1/n + (x0 - x̄)² / Sxx`, so that the standard error of the
    /// fitted line at `x0` is `s * sqrt(h0)`.
    pub fn leverage(&self, x0: f64) -> f64 {
        1.0 / self.n as f64 + (x0 - self.x_mean).powi(2) / self.sxx
    }
}

/// Fits `y` against `x` by least squares. Needs at least 3 points (one
/// degree of freedom for the residual) and some spread in `x`.
pub fn linear_fit(x: &[f64], y: &[f64]) -> Result<LinearFit> {
    let n = x.len();
    if n != y.len() {
        return Err(Error::InsufficientData(format!(
            "a linear fit needs as many x as y values, got {} and {}",
            n,
            y.len()
        )));
    }
    if n < 3 {
        return Err(Error::InsufficientData(format!(
            "a linear fit with a test on its slope needs at least 3 points, got {n}"
        )));
    }
    let xm = mean(x);
    let ym = mean(y);
    let sxx: f64 = x.iter().map(|xi| (xi - xm).powi(2)).sum();
    // A spread below rounding noise of x itself is no spread.
    let scale = x.iter().fold(0.0_f64, |a, xi| a.max(xi.abs()));
    if sxx.is_nan() || sxx <= (1e-12 * scale).powi(2) * n as f64 {
        return Err(Error::InsufficientData(
            "a linear fit needs at least two distinct x values".into(),
        ));
    }
    let sxy: f64 = x.iter().zip(y).map(|(xi, yi)| (xi - xm) * (yi - ym)).sum();
    let slope = sxy / sxx;
    let intercept = ym - slope * xm;
    let residuals: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(xi, yi)| yi - (intercept + slope * xi))
        .collect();
    let dof = (n - 2) as f64;
    let sse: f64 = residuals.iter().map(|r| r * r).sum();
    let residual_std = (sse / dof).sqrt();
    let slope_stderr = residual_std / sxx.sqrt();
    let p_value = if slope_stderr > 0.0 {
        let t = slope / slope_stderr;
        // statrs' parameters are valid for any dof >= 1: unwrap is safe.
        let dist = StudentsT::new(0.0, 1.0, dof).expect("dof >= 1");
        (2.0 * dist.sf(t.abs())).min(1.0)
    } else if slope == 0.0 {
        1.0
    } else {
        // A perfect non-flat line: no doubt about the slope.
        0.0
    };
    Ok(LinearFit {
        slope,
        intercept,
        slope_stderr,
        residual_std,
        p_value,
        residuals,
        n,
        x_mean: xm,
        sxx,
    })
}

/// Standard normal CDF, accurate in both tails.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Standard normal quantile.
pub fn normal_quantile(p: f64) -> f64 {
    Normal::new(0.0, 1.0)
        .expect("standard normal")
        .inverse_cdf(p)
}

/// CDF of the noncentral t distribution with `dof` degrees of freedom and
/// noncentrality `delta`, `T = (Z + delta) / sqrt(V / dof)`, `V ~ χ²(dof)`.
///
/// Conditioning on `V` gives `P(T <= t) = E[Φ(t sqrt(V/dof) - delta)]`.
/// With `u = sqrt(V)` (a chi variable, whose density
/// `u^(dof-1) exp(-u²/2) / (2^(dof/2-1) Γ(dof/2))` is bounded for
/// `dof >= 1`, unlike the χ² density at 0 for `dof = 1`) the integrand is
/// smooth and concentrated around `u ≈ sqrt(dof - 1/2)` with spread `≈ 0.7`,
/// so integrating over that centre ± 14 (or from 0) loses less than 1e-40
/// of the mass. Adaptive Gauss–Kronrod (7/15) to 1e-14 absolute.
pub fn noncentral_t_cdf(t: f64, dof: f64, delta: f64) -> f64 {
    noncentral_t_cdf_pdf(t, dof, delta).0
}

/// The CDF of [`noncentral_t_cdf`] and the density `dP(T <= t)/dt`
/// `= E[φ(t u/sqrt(dof) - delta) u/sqrt(dof)]`, integrated on the same
/// nodes in one adaptive pass (the panels are refined on the CDF's error
/// estimate; the density only steers Newton steps in
/// [`noncentral_t_quantile`], whose accuracy is set by the CDF).
pub fn noncentral_t_cdf_pdf(t: f64, dof: f64, delta: f64) -> (f64, f64) {
    if dof.is_nan() || dof <= 0.0 || t.is_nan() || delta.is_nan() {
        return (f64::NAN, f64::NAN);
    }
    if t == f64::INFINITY {
        return (1.0, 0.0);
    }
    if t == f64::NEG_INFINITY {
        return (0.0, 0.0);
    }
    const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
    let ln_norm = (dof / 2.0 - 1.0) * std::f64::consts::LN_2 + ln_gamma(dof / 2.0);
    let density = |u: f64| {
        if u <= 0.0 {
            return if dof == 1.0 { (-ln_norm).exp() } else { 0.0 };
        }
        ((dof - 1.0) * u.ln() - 0.5 * u * u - ln_norm).exp()
    };
    let inv_sqrt_dof = 1.0 / dof.sqrt();
    let f = |u: f64| {
        let d = density(u);
        let s = u * inv_sqrt_dof;
        let z = t * s - delta;
        [
            normal_cdf(z) * d,
            INV_SQRT_2PI * (-0.5 * z * z).exp() * s * d,
        ]
    };
    let centre = (dof - 0.5).max(0.0).sqrt();
    let lo = (centre - 14.0).max(0.0);
    let hi = centre + 14.0;
    let [cdf, pdf] = gauss_kronrod_adaptive(&f, lo, hi, 1e-14, 500);
    (cdf.clamp(0.0, 1.0), pdf.max(0.0))
}

/// Quantile `t` with `P(T <= t) = p` of the noncentral t distribution.
///
/// Safeguarded Newton iteration from the normal approximation of
/// `Z + delta - t sqrt(V/dof)` (Johnson & Welch 1940): each step uses the
/// CDF and the density from one quadrature pass, and keeps a bracket
/// `F(lo) < p <= F(hi)` of the points seen; a step that leaves the bracket
/// (or any step before a bracket exists and the density is not usable) is
/// replaced by bisection or by doubling outwards, so the monotone CDF
/// guarantees convergence. Stops when the step, or the bracket, is below a
/// relative 1e-12 (as the former pure bisection did; typically 4–6 CDF
/// evaluations instead of ~45).
pub fn noncentral_t_quantile(p: f64, dof: f64, delta: f64) -> Result<f64> {
    if !(p > 0.0 && p < 1.0) {
        return Err(Error::param("p", "a probability in (0, 1)", p));
    }
    if !(dof > 0.0 && dof.is_finite()) {
        return Err(Error::param("dof", "degrees of freedom > 0", dof));
    }
    if !delta.is_finite() {
        return Err(Error::param("delta", "a finite noncentrality", delta));
    }
    let tol = |x: f64| 1e-12 * (1.0 + x.abs());
    // Start: Φ((t - δ) / sqrt(1 + t²/(2ν))) = p, solved for t.
    let z = normal_quantile(p);
    let a = 1.0 - z * z / (2.0 * dof);
    let disc = 1.0 + delta * delta / (2.0 * dof) - z * z / (2.0 * dof);
    let mut x = if a > 0.1 && disc > 0.0 {
        (delta + z * disc.sqrt()) / a
    } else {
        delta
    };
    if !x.is_finite() {
        x = delta;
    }
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut spread = 1.0 + delta.abs();
    for _ in 0..400 {
        let (f, d) = noncentral_t_cdf_pdf(x, dof, delta);
        if f < p {
            lo = x;
        } else {
            hi = x;
        }
        let bracketed = lo.is_finite() && hi.is_finite();
        if bracketed && hi - lo <= tol(0.5 * (lo + hi)) {
            return Ok(0.5 * (lo + hi));
        }
        let newton = x - (f - p) / d;
        let next = if newton.is_finite() && newton > lo && newton < hi {
            newton
        } else if bracketed {
            0.5 * (lo + hi)
        } else {
            // No bracket on one side yet: step outwards, doubling.
            let n = if lo.is_finite() {
                lo + spread
            } else {
                hi - spread
            };
            spread *= 2.0;
            if spread > 1e12 {
                return Err(Error::Optimizer(format!(
                    "noncentral t quantile: no {} bracket",
                    if lo.is_finite() { "upper" } else { "lower" }
                )));
            }
            n
        };
        if (next - x).abs() <= tol(x) {
            return Ok(next);
        }
        x = next;
    }
    Ok(0.5 * (lo + hi))
}

/// Exact factor `k` of the one-sided normal tolerance bound `x̄ + k s`
/// that covers a fraction `content` of the population with confidence
/// `confidence`, from `n` observations:
/// `k = t'_{confidence}(n - 1, z_content sqrt(n)) / sqrt(n)`.
///
/// Published values (content 0.99, confidence 0.95): n = 5 → 5.741,
/// n = 10 → 3.981, n = 20 → 3.295.
pub fn one_sided_tolerance_factor(n: usize, content: f64, confidence: f64) -> Result<f64> {
    regression_tolerance_factor(n as f64 - 1.0, 1.0 / n as f64, content, confidence)
}

/// The same bound for a prediction whose standard error is `s sqrt(h)`
/// with `dof` residual degrees of freedom (`h = 1/n`, `dof = n - 1` is the
/// plain case; `h = LinearFit::leverage(x0)`, `dof = n - 2` is the bound of
/// the level at `x0` of a fitted line, Wallis 1951):
/// `k = sqrt(h) * t'_{confidence}(dof, z_content / sqrt(h))`.
pub fn regression_tolerance_factor(dof: f64, h: f64, content: f64, confidence: f64) -> Result<f64> {
    if !(content > 0.0 && content < 1.0) {
        return Err(Error::param(
            "bound_content",
            "a fraction in (0, 1)",
            content,
        ));
    }
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(Error::param(
            "bound_confidence",
            "a probability in (0, 1)",
            confidence,
        ));
    }
    if dof.is_nan() || dof < 1.0 {
        return Err(Error::InsufficientData(format!(
            "a tolerance bound needs at least 1 degree of freedom for the scatter, got {dof}"
        )));
    }
    if !(h > 0.0 && h.is_finite()) {
        return Err(Error::param("h", "a positive leverage", h));
    }
    let key = [
        dof.to_bits(),
        h.to_bits(),
        content.to_bits(),
        confidence.to_bits(),
    ];
    if let Some(k) = tolerance_cache::get(&key) {
        return Ok(k);
    }
    let delta = normal_quantile(content) / h.sqrt();
    let k = h.sqrt() * noncentral_t_quantile(confidence, dof, delta)?;
    tolerance_cache::put(key, k);
    Ok(k)
}

/// Process-wide memo of [`regression_tolerance_factor`], keyed by the bits
/// of its inputs: the factor is a pure function of them, and the same few
/// (n, content, confidence) come back with every upload of a table. A
/// memo, not state: a hit returns exactly what the computation would.
mod tolerance_cache {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};

    type Key = [u64; 4];
    /// Beyond this many entries the memo starts afresh (leverages of
    /// trend bounds vary with the data, so keys are not a small set).
    const MAX_ENTRIES: usize = 4096;

    fn map() -> &'static Mutex<HashMap<Key, f64>> {
        static MAP: OnceLock<Mutex<HashMap<Key, f64>>> = OnceLock::new();
        MAP.get_or_init(Default::default)
    }

    pub(super) fn get(key: &Key) -> Option<f64> {
        map().lock().ok()?.get(key).copied()
    }

    pub(super) fn put(key: Key, k: f64) {
        if let Ok(mut m) = map().lock() {
            if m.len() >= MAX_ENTRIES {
                m.clear();
            }
            m.insert(key, k);
        }
    }
}

/// Globally adaptive Gauss–Kronrod (G7/K15) quadrature of `f` on `[a, b]`,
/// QUADPACK-style: the panel with the largest error estimate (|K15 - G7|) is
/// halved until the summed estimate is below `abs_tol` or `max_panels`
/// panels exist. (Halving the tolerance per panel instead can recurse
/// forever once the target falls below rounding noise.)
pub fn adaptive_gauss_kronrod(
    f: &dyn Fn(f64) -> f64,
    a: f64,
    b: f64,
    abs_tol: f64,
    max_panels: usize,
) -> f64 {
    gauss_kronrod_adaptive(&|x| [f(x)], a, b, abs_tol, max_panels)[0]
}

/// [`adaptive_gauss_kronrod`] of several integrands sharing their nodes:
/// the panels are refined on the error estimate of the first component.
fn gauss_kronrod_adaptive<const N: usize>(
    f: &dyn Fn(f64) -> [f64; N],
    a: f64,
    b: f64,
    abs_tol: f64,
    max_panels: usize,
) -> [f64; N] {
    // QUADPACK's constants, verbatim (more digits than f64 keeps).
    #[allow(clippy::excessive_precision)]
    fn panel<const N: usize>(f: &dyn Fn(f64) -> [f64; N], a: f64, b: f64) -> ([f64; N], f64) {
        // Nodes and weights of QUADPACK's qk15.
        const XGK: [f64; 8] = [
            0.991_455_371_120_812_639_206_854_697_526_329,
            0.949_107_912_342_758_524_526_189_684_047_851,
            0.864_864_423_359_769_072_789_712_788_640_926,
            0.741_531_185_599_394_439_863_864_773_280_788,
            0.586_087_235_467_691_130_294_144_845_693_013,
            0.405_845_151_377_397_166_906_606_412_076_961,
            0.207_784_955_007_898_467_600_689_403_773_245,
            0.0,
        ];
        const WGK: [f64; 8] = [
            0.022_935_322_010_529_224_963_732_008_058_970,
            0.063_092_092_629_978_553_290_700_663_189_204,
            0.104_790_010_322_250_183_839_876_322_541_518,
            0.140_653_259_715_525_918_745_189_590_510_238,
            0.169_004_726_639_267_902_826_583_426_598_550,
            0.190_350_578_064_785_409_913_256_402_421_014,
            0.204_432_940_075_298_892_414_161_999_234_649,
            0.209_482_141_084_727_828_012_999_174_891_714,
        ];
        // Gauss weights of the nodes XGK[1], XGK[3], XGK[5], XGK[7].
        const WG: [f64; 4] = [
            0.129_484_966_168_869_693_270_611_432_679_082,
            0.279_705_391_489_276_667_901_467_771_423_780,
            0.381_830_050_505_118_944_950_369_775_488_975,
            0.417_959_183_673_469_387_755_102_040_816_327,
        ];
        let c = 0.5 * (a + b);
        let h = 0.5 * (b - a);
        let fc = f(c);
        let mut k = [0.0; N];
        let mut g = 0.0;
        for i in 0..N {
            k[i] = WGK[7] * fc[i];
        }
        g += WG[3] * fc[0];
        for j in 0..7 {
            let dx = h * XGK[j];
            let (l, r) = (f(c - dx), f(c + dx));
            for i in 0..N {
                k[i] += WGK[j] * (l[i] + r[i]);
            }
            if j % 2 == 1 {
                g += WG[j / 2] * (l[0] + r[0]);
            }
        }
        let err = (k[0] - g).abs() * h;
        for v in &mut k {
            *v *= h;
        }
        (k, err)
    }
    // Start from a few panels so that a narrow peak cannot slip between nodes.
    const START: usize = 8;
    let w = (b - a) / START as f64;
    // (left, right, integrals, error)
    let mut panels: Vec<(f64, f64, [f64; N], f64)> = (0..START)
        .map(|i| {
            let (l, r) = (a + i as f64 * w, a + (i + 1) as f64 * w);
            let (k, e) = panel(f, l, r);
            (l, r, k, e)
        })
        .collect();
    while panels.len() < max_panels.max(START) {
        let total_err: f64 = panels.iter().map(|p| p.3).sum();
        if total_err <= abs_tol {
            break;
        }
        let (worst, _) = panels
            .iter()
            .enumerate()
            .max_by(|x, y| x.1 .3.total_cmp(&y.1 .3))
            .expect("at least one panel");
        let (l, r, _, _) = panels.swap_remove(worst);
        let m = 0.5 * (l + r);
        if !(m > l && m < r) {
            break; // cannot split any further in f64
        }
        let (k1, e1) = panel(f, l, m);
        let (k2, e2) = panel(f, m, r);
        panels.push((l, m, k1, e1));
        panels.push((m, r, k2, e2));
    }
    let mut total = [0.0; N];
    for p in &panels {
        for (t, v) in total.iter_mut().zip(p.2) {
            *t += v;
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kronrod_rule_is_exact_for_polynomials() {
        // K15 integrates degree 22 exactly; a typo in a node or weight would not.
        for deg in [0, 1, 2, 7, 13, 20, 22] {
            let f = move |x: f64| x.powi(deg);
            let got = adaptive_gauss_kronrod(&f, 0.0, 1.0, 1e-15, 0);
            let want = 1.0 / (deg as f64 + 1.0);
            assert!((got - want).abs() < 1e-13, "deg {deg}: {got} vs {want}");
        }
        let got = adaptive_gauss_kronrod(&|x: f64| (-x * x).exp(), -10.0, 10.0, 1e-14, 200);
        assert!((got - std::f64::consts::PI.sqrt()).abs() < 1e-12, "{got}");
    }

    #[test]
    fn noncentral_t_reduces_to_student_t() {
        for dof in [1.0, 2.0, 5.0, 30.0] {
            let st = StudentsT::new(0.0, 1.0, dof).unwrap();
            for t in [-3.0, -0.5, 0.0, 1.0, 2.5] {
                let got = noncentral_t_cdf(t, dof, 0.0);
                assert!(
                    (got - st.cdf(t)).abs() < 1e-10,
                    "dof {dof} t {t}: {got} vs {}",
                    st.cdf(t)
                );
            }
        }
    }

    #[test]
    fn noncentral_t_known_values() {
        // At t = 0 the CDF is Φ(-delta) exactly.
        assert!((noncentral_t_cdf(0.0, 9.0, 7.357) - normal_cdf(-7.357)).abs() < 1e-15);
        // Reflection: F(t; ν, δ) = 1 - F(-t; ν, -δ).
        let a = noncentral_t_cdf(1.3, 4.0, 0.8);
        let b = noncentral_t_cdf(-1.3, 4.0, -0.8);
        assert!((a + b - 1.0).abs() < 1e-12);
        // Quantile inverts the CDF.
        let q = noncentral_t_quantile(0.95, 9.0, 7.357).unwrap();
        assert!((noncentral_t_cdf(q, 9.0, 7.357) - 0.95).abs() < 1e-12);
    }

    #[test]
    fn tolerance_factors_match_published_tables() {
        for (n, want) in [(5, 5.741), (10, 3.981), (20, 3.295)] {
            let k = one_sided_tolerance_factor(n, 0.99, 0.95).unwrap();
            assert!((k - want).abs() < 0.002, "n = {n}: k = {k}, table {want}");
        }
        // Other tabulated values (Natrella 1963, one-sided): 95% / 95%.
        let k = one_sided_tolerance_factor(10, 0.95, 0.95).unwrap();
        assert!((k - 2.911).abs() < 0.002, "{k}");
        // Large n tends to z_p.
        let k = one_sided_tolerance_factor(100_000, 0.99, 0.95).unwrap();
        assert!((k - normal_quantile(0.99)).abs() < 0.02, "{k}");
    }

    #[test]
    fn tolerance_factor_rejects_bad_input() {
        assert!(one_sided_tolerance_factor(1, 0.99, 0.95).is_err());
        assert!(one_sided_tolerance_factor(10, 1.0, 0.95).is_err());
        assert!(one_sided_tolerance_factor(10, 0.99, 0.0).is_err());
    }

    #[test]
    fn robust_scores_fall_back_when_mad_is_zero() {
        let s = modified_z_scores(&[1.0, 2.0, 3.0, 4.0, 100.0]);
        assert_eq!(s.rule, RobustRule::Mad);
        assert!(s.scores[4] > 3.5 && s.scores[0].abs() < 3.5);
        let s = modified_z_scores(&[1.0, 1.0, 1.0, 1.0, 5.0]);
        assert_eq!(s.rule, RobustRule::MeanAbsoluteDeviation);
        assert!(s.scores[4] > 3.5, "{:?}", s.scores);
        let s = modified_z_scores(&[2.0, 2.0, 2.0]);
        assert_eq!(s.rule, RobustRule::Constant);
    }

    #[test]
    fn linear_fit_recovers_a_line() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0];
        let y = [1.0, 3.1, 4.9, 7.0, 9.0];
        let f = linear_fit(&x, &y).unwrap();
        assert!((f.slope - 1.99).abs() < 1e-12 && (f.intercept - 1.02).abs() < 1e-12);
        assert!(f.p_value < 1e-4);
        assert!(linear_fit(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_err());
        assert!(linear_fit(&[1.0, 2.0], &[1.0, 2.0]).is_err());
    }
}
