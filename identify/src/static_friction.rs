//! Static friction levels from the PD sticking-limit experiment of §3.2
//! (SPEC §5.1).
//!
//! Under PD control with `Kd = 0` the mass sticks anywhere in
//! `x_L <= x <= x_H`; at the edges the proportional force equals the static
//! level, so each row (one gain) gives `Fs+ = -Kp x_L` and `Fs- = -Kp x_H`
//! (eq. 3.4). [`estimate`] turns the rows into, per side:
//!
//! - classical summaries over **all** rows (mean, sample std, standard error,
//!   min, max), as the dissertation reports them (1.744 ± 0.033 N and
//!   -1.439 ± 0.033 N for Table 3.1);
//! - **outliers** by a robust rule (modified z-score of the levels, then of
//!   the residuals from the position trend when that trend is real), which a
//!   single mis-recorded row cannot hide from, since it moves neither the
//!   median nor the MAD;
//! - a **trend** test, level against sticking position, at `p < 0.01`. The
//!   strict level is deliberate: the position enters both the level
//!   (`-Kp x`) and the regressor, so an operator's error in `x` alone tilts the
//!   fit (negatively) and with ten rows often reaches `p ≈ 0.05`;
//! - the **level at x = 0**, where the compensator acts: the trend's
//!   intercept if the trend is significant, else the mean of the non-outlier
//!   rows;
//! - an upper (for `Fs-`: most negative) **bound**, a one-sided normal
//!   tolerance bound (99% content, 95% confidence by default) over the
//!   non-outlier rows, never inside their observed range. The compensator of
//!   Chapter 5 must exceed nearly every level it meets, and operators stop a
//!   little inside the true limit, so the mean alone would be too low.
//!
//! Choice recorded here (SPEC asks for one): the bound and the observed range
//! it must enclose are taken over the rows that are **not** outliers. A
//! flagged row is most likely a recording mistake (a misplaced decimal
//! point makes a tenfold level); letting it set the compensator's force
//! would saturate the rig. The flagged rows are listed, and `max_n`/`min_n`
//! still cover all rows, so the operator sees them and can re-measure.

use crate::error::{Error, Result};
use crate::stats::{self, LinearFit, RobustRule};

/// Largest gain accepted, as in [`crate::controller`]: larger ones are
/// almost surely a unit mistake.
const MAX_GAIN: f64 = 1e6;
/// Largest sticking position accepted (m): a rig is not a kilometre long.
const MAX_POSITION_M: f64 = 1e3;

/// One row of the sticking-limit experiment: a proportional gain (N/m) and
/// the two positions (m) where the mass stops being able to stay stuck.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StickingLimit {
    pub kp: f64,
    pub x_low_m: f64,
    pub x_high_m: f64,
}

impl StickingLimit {
    /// Validates one row (`row` is its 0-based index, for the error):
    /// finite values, `kp` in (0, 1e6] N/m, `x_low < 0 < x_high`, both within
    /// ±1000 m. Errors are [`Error::InvalidRow`] naming `kp`, `x_low` or
    /// `x_high`.
    pub fn new(row: usize, kp: f64, x_low_m: f64, x_high_m: f64) -> Result<Self> {
        let bad = |field: &'static str, message: String| Error::InvalidRow {
            row,
            field,
            message,
        };
        if !kp.is_finite() {
            return Err(bad(
                "kp",
                format!("expected a finite gain in N/m, got {kp}"),
            ));
        }
        if !(kp > 0.0 && kp <= MAX_GAIN) {
            return Err(bad(
                "kp",
                format!("expected a proportional gain in (0, 1e6] N/m, got {kp}"),
            ));
        }
        for (field, x, side) in [("x_low", x_low_m, "< 0"), ("x_high", x_high_m, "> 0")] {
            if !x.is_finite() {
                return Err(bad(
                    field,
                    format!("expected a finite position in m, got {x}"),
                ));
            }
            let ok = if side == "< 0" { x < 0.0 } else { x > 0.0 };
            if !ok {
                return Err(bad(
                    field,
                    format!(
                        "expected a sticking position {side} m (the band x_low < 0 < x_high \
                         brackets the reference), got {x}"
                    ),
                ));
            }
            if x.abs() > MAX_POSITION_M {
                return Err(bad(
                    field,
                    format!("expected a position within ±1000 m, got {x}"),
                ));
            }
        }
        Ok(StickingLimit {
            kp,
            x_low_m,
            x_high_m,
        })
    }

    /// eq. 3.4: `Fs+ = -Kp x_L` (N, positive).
    pub fn fs_plus_n(&self) -> f64 {
        -self.kp * self.x_low_m
    }

    /// eq. 3.4: `Fs- = -Kp x_H` (N, negative).
    pub fn fs_minus_n(&self) -> f64 {
        -self.kp * self.x_high_m
    }
}

/// A least-squares line of a level against one regressor, with the
/// two-sided t-test of its slope (`n - 2` degrees of freedom).
#[derive(Debug, Clone, PartialEq)]
pub struct Trend {
    /// Slope of the level against the regressor. For the position trend it is
    /// in N/m; for [`LevelEstimate::gain_trend`] the regressor is `kp`, so the
    /// slope is in N per (N/m), i.e. metres.
    pub slope_n_per_m: f64,
    /// The fitted level at regressor 0 (N): for the position trend, the level
    /// at `x = 0`.
    pub intercept_n: f64,
    pub p_value: f64,
    /// `p_value < alpha`.
    pub significant: bool,
    pub alpha: f64,
    /// What the level was regressed on.
    pub against: &'static str,
}

/// The estimate of one static level (`Fs+` or `Fs-`).
#[derive(Debug, Clone, PartialEq)]
pub struct LevelEstimate {
    /// The level of every row (N), in row order.
    pub levels_n: Vec<f64>,
    /// Over all rows.
    pub mean_n: f64,
    /// Sample standard deviation over all rows (divisor `n - 1`).
    pub std_n: f64,
    /// `std_n / sqrt(n)`.
    pub stderr_n: f64,
    pub min_n: f64,
    pub max_n: f64,
    /// The level at `x = 0`: the position trend's intercept when that trend
    /// is significant, else the mean of the rows that are not outliers.
    pub level_n: f64,
    /// Upper bound of `Fs+` (most negative bound of `Fs-`), over the
    /// non-outlier rows, never inside their observed range.
    pub bound_n: f64,
    /// How `bound_n` was computed, in words (for the report).
    pub bound_method: String,
    pub bound_content: f64,
    pub bound_confidence: f64,
    /// The tolerance factor `k` of the bound actually reported.
    pub bound_factor_k: f64,
    /// 0-based indices of the rows flagged as outliers.
    pub outliers: Vec<usize>,
    /// The outlier rule, in words.
    pub outlier_method: String,
    /// Level against sticking position (`x_low` for `Fs+`, `x_high` for
    /// `Fs-`) over the non-outlier rows; `None` with fewer than 4 such rows
    /// or no spread in position.
    pub trend: Option<Trend>,
    /// Level against `kp` over the same rows (reported, not used: with
    /// `x = -Fs/Kp` it carries nearly the same information as the position
    /// trend).
    pub gain_trend: Option<Trend>,
}

impl LevelEstimate {
    /// The standard uncertainty of `level_n` as the rig's true limit (N):
    /// its standard error, and the operator's inset. An operator stops a
    /// little inside the limit, so the limit lies anywhere between the
    /// level and its bound, beyond which nearly no level is met; as a
    /// uniform error over that span, its root mean square from the level is
    /// `|bound - level| / √3`.
    pub fn standard_uncertainty_n(&self) -> f64 {
        let inset = (self.bound_n - self.level_n).abs();
        (self.stderr_n.powi(2) + inset * inset / 3.0).sqrt()
    }
}

/// Both static levels, from `rows` sticking-limit rows.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticFrictionEstimate {
    pub rows: usize,
    pub fs_plus: LevelEstimate,
    pub fs_minus: LevelEstimate,
}

/// Settings of [`estimate`]; the defaults are SPEC §5.1's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateOptions {
    /// Fraction of levels the bound covers (0.99).
    pub bound_content: f64,
    /// Confidence of the bound (0.95).
    pub bound_confidence: f64,
    /// Significance level of the trend test (0.01).
    pub trend_alpha: f64,
    /// Modified z-score above which a row is an outlier (3.5, Iglewicz &
    /// Hoaglin).
    pub outlier_threshold: f64,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        EstimateOptions {
            bound_content: 0.99,
            bound_confidence: 0.95,
            trend_alpha: 0.01,
            outlier_threshold: 3.5,
        }
    }
}

impl EstimateOptions {
    fn validate(&self) -> Result<()> {
        let unit = |field: &'static str, v: f64| {
            if v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(Error::param(field, "a fraction in (0, 1)", v))
            }
        };
        unit("bound_content", self.bound_content)?;
        unit("bound_confidence", self.bound_confidence)?;
        unit("trend_alpha", self.trend_alpha)?;
        if !(self.outlier_threshold > 0.0 && self.outlier_threshold.is_finite()) {
            return Err(Error::param(
                "outlier_threshold",
                "a finite score > 0",
                self.outlier_threshold,
            ));
        }
        Ok(())
    }
}

/// Fewest rows for any estimate: a standard deviation and a bound need a
/// spread, and the outlier rule needs a majority to define "typical".
pub const MIN_ROWS: usize = 3;
/// Fewest non-outlier rows for a trend test (2 residual degrees of freedom).
pub const MIN_TREND_ROWS: usize = 4;

/// Estimates `Fs+` and `Fs-` from sticking-limit rows (see the module docs
/// for the method). Needs at least [`MIN_ROWS`] rows.
pub fn estimate(
    rows: &[StickingLimit],
    options: &EstimateOptions,
) -> Result<StaticFrictionEstimate> {
    options.validate()?;
    if rows.len() < MIN_ROWS {
        return Err(Error::InsufficientData(format!(
            "static friction needs at least {MIN_ROWS} sticking-limit rows (one per proportional \
             gain), got {}",
            rows.len()
        )));
    }
    // Re-validate: the rows' fields are public.
    for (i, r) in rows.iter().enumerate() {
        StickingLimit::new(i, r.kp, r.x_low_m, r.x_high_m)?;
    }
    let kp: Vec<f64> = rows.iter().map(|r| r.kp).collect();
    let plus = Side {
        sign: 1.0,
        levels: rows.iter().map(StickingLimit::fs_plus_n).collect(),
        positions: rows.iter().map(|r| r.x_low_m).collect(),
        against: "sticking position x_low_m",
    };
    let minus = Side {
        sign: -1.0,
        levels: rows.iter().map(StickingLimit::fs_minus_n).collect(),
        positions: rows.iter().map(|r| r.x_high_m).collect(),
        against: "sticking position x_high_m",
    };
    Ok(StaticFrictionEstimate {
        rows: rows.len(),
        fs_plus: estimate_level(&plus, &kp, options)?,
        fs_minus: estimate_level(&minus, &kp, options)?,
    })
}

/// The data of one side: `sign` is +1 for `Fs+` (bound above), -1 for `Fs-`
/// (bound below).
struct Side {
    sign: f64,
    levels: Vec<f64>,
    positions: Vec<f64>,
    against: &'static str,
}

fn subset(xs: &[f64], keep: &[usize]) -> Vec<f64> {
    keep.iter().map(|&i| xs[i]).collect()
}

/// Indices whose robust score exceeds the threshold, and the rule used.
fn flag(values: &[f64], threshold: f64) -> (Vec<usize>, RobustRule) {
    let s = stats::modified_z_scores(values);
    let out = s
        .scores
        .iter()
        .enumerate()
        .filter(|(_, z)| z.abs() > threshold)
        .map(|(i, _)| i)
        .collect();
    (out, s.rule)
}

/// Fits `y` against `x` over `keep` when there are enough rows and a spread
/// in `x`.
fn fit_over(x: &[f64], y: &[f64], keep: &[usize]) -> Option<LinearFit> {
    if keep.len() < MIN_TREND_ROWS {
        return None;
    }
    stats::linear_fit(&subset(x, keep), &subset(y, keep)).ok()
}

fn trend_of(fit: &LinearFit, alpha: f64, against: &'static str) -> Trend {
    Trend {
        slope_n_per_m: fit.slope,
        intercept_n: fit.intercept,
        p_value: fit.p_value,
        significant: fit.p_value < alpha,
        alpha,
        against,
    }
}

fn rule_name(rule: RobustRule) -> &'static str {
    match rule {
        RobustRule::Mad => "MAD",
        RobustRule::MeanAbsoluteDeviation => {
            "MAD = 0, fell back to 1.2533 x mean absolute deviation"
        }
        RobustRule::Constant => "all values equal, none flagged",
    }
}

/// Formats a fraction as a percentage without float noise (0.99 → "99").
fn percent(x: f64) -> String {
    format!("{}", (x * 100.0 * 1e6).round() / 1e6)
}

fn estimate_level(side: &Side, kp: &[f64], o: &EstimateOptions) -> Result<LevelEstimate> {
    let y = &side.levels;
    let n = y.len();
    let all: Vec<usize> = (0..n).collect();
    let complement = |out: &[usize]| -> Vec<usize> {
        all.iter().copied().filter(|i| !out.contains(i)).collect()
    };

    // 1. Outliers among the levels themselves.
    let (mut outliers, level_rule) = flag(y, o.outlier_threshold);
    let mut outlier_method = format!(
        "modified z-score 0.6745 (level - median) / MAD beyond ±{} (Iglewicz-Hoaglin; {})",
        o.outlier_threshold,
        rule_name(level_rule)
    );
    let mut keep = complement(&outliers);
    let mut fit = fit_over(&side.positions, y, &keep);

    // 2. A real position dependence spreads the levels, and can make rows at
    //    the extreme positions look wild (or hide a wild one): re-flag from
    //    the residuals from the trend, and refit without those rows.
    if let Some(f) = fit.as_ref().filter(|f| f.p_value < o.trend_alpha) {
        let residuals: Vec<f64> = side
            .positions
            .iter()
            .zip(y)
            .map(|(x, yi)| yi - (f.intercept + f.slope * x))
            .collect();
        let (res_out, res_rule) = flag(&residuals, o.outlier_threshold);
        outlier_method = format!(
            "modified z-score 0.6745 (residual - median) / MAD beyond ±{} of the residuals from \
             the significant position trend (Iglewicz-Hoaglin; {}; first pass on the levels)",
            o.outlier_threshold,
            rule_name(res_rule)
        );
        let res_keep = complement(&res_out);
        if res_keep.len() >= MIN_TREND_ROWS {
            outliers = res_out;
            keep = res_keep;
            fit = fit_over(&side.positions, y, &keep);
        }
    }
    let trend = fit
        .as_ref()
        .map(|f| trend_of(f, o.trend_alpha, side.against));
    let gain_trend =
        fit_over(kp, y, &keep).map(|f| trend_of(&f, o.trend_alpha, "proportional gain kp"));

    let kept = subset(y, &keep);
    let m = kept.len();
    let kept_mean = stats::mean(&kept);
    let kept_std = if m >= 2 {
        stats::sample_std(&kept)
    } else {
        0.0
    };
    let significant_fit = fit.as_ref().filter(|f| f.p_value < o.trend_alpha);
    let level_n = match significant_fit {
        Some(f) => f.intercept,
        None => kept_mean,
    };

    // 3. Bound of the levels: mean ± k s over the non-outlier rows.
    if m < 2 {
        return Err(Error::InsufficientData(format!(
            "a tolerance bound needs at least 2 rows that are not outliers, got {m}"
        )));
    }
    let s = side.sign;
    let k = stats::one_sided_tolerance_factor(m, o.bound_content, o.bound_confidence)?;
    let mut bound_n = kept_mean + s * k * kept_std;
    let mut bound_factor_k = k;
    let mut bound_method = format!(
        "one-sided normal tolerance bound, {}% content, {}% confidence",
        percent(o.bound_content),
        percent(o.bound_confidence)
    );
    // With a real trend the level at x = 0 is a prediction of the line:
    // bound it too (Wallis' regression tolerance bound, leverage of x = 0)
    // and report the more conservative of the two, since the compensator
    // meets levels from x = 0 out to the edges of the band.
    if let Some(f) = significant_fit {
        let h0 = f.leverage(0.0);
        let kr = stats::regression_tolerance_factor(
            (m - 2) as f64,
            h0,
            o.bound_content,
            o.bound_confidence,
        )?;
        let reg = f.intercept + s * kr * f.residual_std;
        if s * (reg - bound_n) > 0.0 {
            bound_n = reg;
            bound_factor_k = kr;
            bound_method.push_str(" of the level at x = 0 from the significant position trend");
        } else {
            bound_method.push_str(" (exceeds the trend's bound at x = 0)");
        }
    }
    // Never inside the observed range of the rows it stands for.
    let edge = if s > 0.0 {
        kept.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    } else {
        kept.iter().copied().fold(f64::INFINITY, f64::min)
    };
    if s * (edge - bound_n) > 0.0 {
        bound_n = edge;
        bound_method.push_str(if s > 0.0 {
            ", raised to the largest observed level"
        } else {
            ", lowered to the most negative observed level"
        });
    }
    if !outliers.is_empty() {
        bound_method.push_str(", outlier rows excluded");
    }

    let std_n = stats::sample_std(y);
    Ok(LevelEstimate {
        levels_n: y.clone(),
        mean_n: stats::mean(y),
        std_n,
        stderr_n: std_n / (n as f64).sqrt(),
        min_n: y.iter().copied().fold(f64::INFINITY, f64::min),
        max_n: y.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        level_n,
        bound_n,
        bound_method,
        bound_content: o.bound_content,
        bound_confidence: o.bound_confidence,
        bound_factor_k,
        outliers,
        outlier_method,
        trend,
        gain_trend,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_levels_standard_uncertainty_spans_it_to_its_bound() {
        let rows = table_3_1();
        let e = estimate(&rows, &EstimateOptions::default()).unwrap();
        for l in [&e.fs_plus, &e.fs_minus] {
            let u = l.standard_uncertainty_n();
            let inset = (l.bound_n - l.level_n).abs() / 3f64.sqrt();
            assert!(u >= inset && u >= l.stderr_n, "{u} {inset} {}", l.stderr_n);
            assert!(u <= inset + l.stderr_n + 1e-15);
        }
    }

    /// The repository's copy of Table 3.1 (`kp,x_low,x_high`).
    fn table_3_1() -> Vec<StickingLimit> {
        include_str!("../../examples/table-3-1.csv")
            .lines()
            .skip(1)
            .filter(|l| !l.trim().is_empty())
            .enumerate()
            .map(|(i, l)| {
                let v: Vec<f64> = l.split(',').map(|s| s.trim().parse().unwrap()).collect();
                StickingLimit::new(i, v[0], v[1], v[2]).unwrap()
            })
            .collect()
    }

    fn close(got: f64, want: f64, tol: f64, what: &str) {
        assert!(
            (got - want).abs() <= tol,
            "{what}: got {got}, want {want} ± {tol}"
        );
    }

    #[test]
    fn table_3_1_matches_the_dissertation_and_spec() {
        let rows = table_3_1();
        assert_eq!(rows.len(), 10);
        let e = estimate(&rows, &EstimateOptions::default()).unwrap();
        assert_eq!(e.rows, 10);
        let p = &e.fs_plus;
        let m = &e.fs_minus;
        // §3.2: 1.744 ± 0.033 N and -1.439 ± 0.033 N (3-decimal data).
        close(p.mean_n, 1.744, 0.0005, "Fs+ mean");
        close(p.std_n, 0.033, 0.0005, "Fs+ std");
        close(m.mean_n, -1.439, 0.0005, "Fs- mean");
        close(m.std_n, 0.033, 0.0005, "Fs- std");
        // Rows reproduce the table's levels.
        let fsp = [
            1.768, 1.791, 1.705, 1.761, 1.750, 1.765, 1.710, 1.713, 1.776, 1.705,
        ];
        let fsm = [
            -1.483, -1.479, -1.431, -1.372, -1.449, -1.442, -1.416, -1.435, -1.468, -1.420,
        ];
        for i in 0..10 {
            close(p.levels_n[i], fsp[i], 0.0005, "Fs+ row");
            close(m.levels_n[i], fsm[i], 0.0005, "Fs- row");
        }
        // SPEC §6's example.
        close(p.stderr_n, 0.0104, 0.0001, "Fs+ stderr");
        close(p.min_n, 1.705, 0.0005, "Fs+ min");
        close(p.max_n, 1.791, 0.0005, "Fs+ max");
        close(p.bound_factor_k, 3.981, 0.002, "k for n = 10");
        close(p.bound_n, 1.875, 0.001, "Fs+ bound");
        close(
            p.bound_n,
            p.mean_n + p.bound_factor_k * p.std_n,
            1e-12,
            "Fs+ bound formula",
        );
        close(
            m.bound_n,
            m.mean_n - m.bound_factor_k * m.std_n,
            1e-12,
            "Fs- bound formula",
        );
        assert!(m.bound_n < m.min_n);
        assert_eq!(
            p.bound_method,
            "one-sided normal tolerance bound, 99% content, 95% confidence"
        );
        let t = p.trend.as_ref().unwrap();
        close(t.slope_n_per_m, -0.26, 0.01, "Fs+ trend slope");
        close(t.p_value, 0.17, 0.01, "Fs+ trend p");
        assert!(!t.significant);
        assert_eq!(t.alpha, 0.01);
        assert_eq!(t.against, "sticking position x_low_m");
        assert!(!m.trend.as_ref().unwrap().significant);
        assert_eq!(
            m.trend.as_ref().unwrap().against,
            "sticking position x_high_m"
        );
        assert!(p.gain_trend.is_some() && m.gain_trend.is_some());
        assert!(p.outliers.is_empty() && m.outliers.is_empty());
        // No trend, no outliers: the level at x = 0 is the mean.
        close(p.level_n, p.mean_n, 1e-12, "Fs+ level");
        close(m.level_n, m.mean_n, 1e-12, "Fs- level");
    }

    #[test]
    fn a_mis_recorded_row_is_flagged_and_excluded() {
        let mut rows = table_3_1();
        rows[3].x_low_m *= 10.0; // a slipped decimal point: Fs+ = 17.6 N
        let e = estimate(&rows, &EstimateOptions::default()).unwrap();
        let p = &e.fs_plus;
        assert_eq!(p.outliers, vec![3], "{}", p.outlier_method);
        assert!(e.fs_minus.outliers.is_empty());
        // The level and bound ignore the flagged row, the summaries do not.
        let clean: Vec<f64> = (0..10).filter(|&i| i != 3).map(|i| p.levels_n[i]).collect();
        close(
            p.level_n,
            stats::mean(&clean),
            1e-12,
            "level without the outlier",
        );
        assert!(p.level_n < 1.8);
        assert!(p.bound_n < 2.0, "bound {}", p.bound_n);
        assert!(p.max_n > 17.0 && p.mean_n > 3.0);
        assert!(p.bound_method.contains("outlier rows excluded"));
        // The trend is fitted without the row, so it cannot fake a slope.
        assert!(!p.trend.as_ref().unwrap().significant);
    }

    #[test]
    fn a_real_position_dependence_is_found() {
        // Fs+ = 1.5 - 2.0 x_low (N), tiny scatter: strongly significant.
        let kps = [8.0, 10.0, 12.0, 14.0, 16.0, 20.0, 25.0, 30.0, 35.0, 40.0];
        let noise = [
            0.003, -0.002, 0.001, -0.003, 0.002, 0.0, -0.001, 0.002, -0.002, 0.001,
        ];
        let rows: Vec<StickingLimit> = kps
            .iter()
            .zip(noise)
            .enumerate()
            .map(|(i, (&kp, e))| {
                // Solve fs = -kp x = 1.5 - 2 x  =>  x = -1.5 / (kp - 2); then add scatter to x.
                let x_low = -1.5 / (kp - 2.0) + e / kp;
                StickingLimit::new(i, kp, x_low, 1.4 / kp).unwrap()
            })
            .collect();
        let e = estimate(&rows, &EstimateOptions::default()).unwrap();
        let p = &e.fs_plus;
        let t = p.trend.as_ref().unwrap();
        assert!(t.significant && t.p_value < 1e-6, "p = {}", t.p_value);
        close(t.slope_n_per_m, -2.0, 0.05, "slope");
        close(p.level_n, t.intercept_n, 0.0, "level = intercept");
        close(p.level_n, 1.5, 0.01, "intercept");
        assert!(p.outliers.is_empty(), "{:?}", p.outliers);
        assert!(p.bound_n >= p.max_n);
        assert!(p.bound_method.contains("one-sided normal tolerance bound"));
        // Fs- is constant here: no trend, level = mean.
        let m = &e.fs_minus;
        close(m.level_n, -1.4, 1e-9, "Fs- level");
        assert!(
            m.bound_n <= m.min_n && m.bound_n > -1.4 - 1e-9,
            "bound {}",
            m.bound_n
        );
    }

    #[test]
    fn bad_rows_name_row_and_field() {
        let cases = [
            (StickingLimit::new(2, f64::NAN, -0.1, 0.1), "kp"),
            (StickingLimit::new(2, 0.0, -0.1, 0.1), "kp"),
            (StickingLimit::new(2, 2e6, -0.1, 0.1), "kp"),
            (StickingLimit::new(2, 10.0, 0.1, 0.1), "x_low"),
            (StickingLimit::new(2, 10.0, f64::INFINITY, 0.1), "x_low"),
            (StickingLimit::new(2, 10.0, -0.1, -0.1), "x_high"),
            (StickingLimit::new(2, 10.0, -0.1, 0.0), "x_high"),
            (StickingLimit::new(2, 10.0, -0.1, 5e3), "x_high"),
        ];
        for (r, want) in cases {
            match r.unwrap_err() {
                Error::InvalidRow {
                    row,
                    field,
                    message,
                } => {
                    assert_eq!((row, field), (2, want), "{message}");
                    assert!(message.starts_with("expected"), "{message}");
                }
                other => panic!("unexpected {other:?}"),
            }
        }
        let e = StickingLimit::new(4, 10.0, 0.2, 0.1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("row 4") && e.contains("x_low") && e.contains("< 0"),
            "{e}"
        );
    }

    #[test]
    fn too_few_rows_and_bad_options_are_errors() {
        let rows = table_3_1();
        let e = estimate(&rows[..2], &EstimateOptions::default()).unwrap_err();
        assert!(matches!(e, Error::InsufficientData(_)));
        assert!(e.to_string().contains("at least 3"), "{e}");
        // Three rows: an estimate, but no trend.
        let e = estimate(&rows[..3], &EstimateOptions::default()).unwrap();
        assert!(e.fs_plus.trend.is_none() && e.fs_plus.gain_trend.is_none());
        close(
            e.fs_plus.bound_factor_k,
            10.553,
            0.002,
            "k for n = 3 (tables: 10.553)",
        );
        let bad = EstimateOptions {
            bound_content: 1.0,
            ..EstimateOptions::default()
        };
        assert!(estimate(&rows, &bad)
            .unwrap_err()
            .to_string()
            .contains("bound_content"));
        let bad = EstimateOptions {
            outlier_threshold: -1.0,
            ..EstimateOptions::default()
        };
        assert!(estimate(&rows, &bad)
            .unwrap_err()
            .to_string()
            .contains("outlier_threshold"));
        // Hand-built rows are validated too.
        let mut bad_rows = rows.clone();
        bad_rows[5].x_high_m = -0.01;
        let e = estimate(&bad_rows, &EstimateOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                Error::InvalidRow {
                    row: 5,
                    field: "x_high",
                    ..
                }
            ),
            "{e:?}"
        );
    }

    #[test]
    fn identical_levels_use_the_fallback_rule() {
        // More than half the rows agree exactly (coarse resolution): MAD = 0.
        let x = [-0.1, -0.1, -0.1, -0.1, -0.1, -0.3];
        let rows: Vec<StickingLimit> = x
            .iter()
            .enumerate()
            .map(|(i, &xl)| StickingLimit::new(i, 10.0, xl, 0.1).unwrap())
            .collect();
        let e = estimate(&rows, &EstimateOptions::default()).unwrap();
        assert_eq!(e.fs_plus.outliers, vec![5]);
        assert!(
            e.fs_plus.outlier_method.contains("mean absolute deviation"),
            "{}",
            e.fs_plus.outlier_method
        );
        close(e.fs_plus.level_n, 1.0, 1e-12, "level");
        assert!(e.fs_minus.outliers.is_empty());
        assert!(e.fs_minus.outlier_method.contains("all values equal"));
    }
}
