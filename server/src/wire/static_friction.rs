//! Static-friction estimate document (docs/formats.md). The contract fields (`rows`,
//! per side `mean_n` .. `trend{slope_n_per_m, p_value, significant}`) keep
//! their names; the extra fields explain how the numbers were made.
//! Nothing is rounded: full `f64`.

use identify::static_friction::{LevelEstimate, StaticFrictionEstimate, Trend};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Static-friction estimate (docs/formats.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StaticFrictionDto {
    pub rows: usize,
    pub fs_plus: LevelEstimateDto,
    pub fs_minus: LevelEstimateDto,
}

/// The level against the sticking position (`x_low` for Fs+, `x_high` for Fs-).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PositionTrendDto {
    /// N/m.
    pub slope_n_per_m: f64,
    pub p_value: f64,
    pub significant: bool,
    /// The level at x = 0 (N).
    pub intercept_n: f64,
    /// The significance level `p_value` is compared with (0.01).
    #[serde(default = "default_significance")]
    pub significance: f64,
    /// Deprecated: `significance` under its old name (it is not the model's
    /// `alpha_mps`); removed in the next release.
    pub alpha: f64,
    /// What the level was regressed on.
    pub against: String,
}

/// The significance of documents stored before `significance` had its own
/// name: every estimate the service and the CLI make uses the default.
fn default_significance() -> f64 {
    identify::static_friction::EstimateOptions::default().trend_alpha
}

/// The level against `kp` (reported, not used).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GainTrendDto {
    /// N per (N/m), i.e. metres.
    pub slope_m: f64,
    pub p_value: f64,
    pub significant: bool,
    /// The level at kp = 0 (N).
    pub intercept_n: f64,
    /// The significance level `p_value` is compared with (0.01).
    #[serde(default = "default_significance")]
    pub significance: f64,
    /// Deprecated: `significance` under its old name; removed in the next release.
    pub alpha: f64,
    /// What the level was regressed on.
    pub against: String,
}

/// One static level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LevelEstimateDto {
    pub mean_n: f64,
    pub std_n: f64,
    pub stderr_n: f64,
    pub min_n: f64,
    pub max_n: f64,
    /// The level at x = 0 (the position trend's intercept when significant).
    pub level_n: f64,
    /// Upper bound of Fs+ (most negative bound of Fs-).
    pub bound_n: f64,
    pub bound_method: String,
    pub bound_content: f64,
    pub bound_confidence: f64,
    pub bound_factor_k: f64,
    /// 0-based data-row indices of the outliers.
    pub outliers: Vec<usize>,
    /// Their CSV lines (the header is line 1).
    pub outlier_lines: Vec<usize>,
    pub outlier_method: String,
    /// Null with fewer than 4 usable rows or no spread in position.
    pub trend: Option<PositionTrendDto>,
    pub gain_trend: Option<GainTrendDto>,
    /// The level of every row (N), in row order.
    pub levels_n: Vec<f64>,
}

impl From<&StaticFrictionEstimate> for StaticFrictionDto {
    fn from(e: &StaticFrictionEstimate) -> Self {
        StaticFrictionDto {
            rows: e.rows,
            fs_plus: (&e.fs_plus).into(),
            fs_minus: (&e.fs_minus).into(),
        }
    }
}

impl From<&Trend> for PositionTrendDto {
    fn from(t: &Trend) -> Self {
        PositionTrendDto {
            slope_n_per_m: t.slope_n_per_m,
            p_value: t.p_value,
            significant: t.significant,
            intercept_n: t.intercept_n,
            significance: t.alpha,
            alpha: t.alpha,
            against: t.against.to_string(),
        }
    }
}

impl From<&Trend> for GainTrendDto {
    fn from(t: &Trend) -> Self {
        GainTrendDto {
            slope_m: t.slope_n_per_m,
            p_value: t.p_value,
            significant: t.significant,
            intercept_n: t.intercept_n,
            significance: t.alpha,
            alpha: t.alpha,
            against: t.against.to_string(),
        }
    }
}

impl From<&LevelEstimate> for LevelEstimateDto {
    fn from(l: &LevelEstimate) -> Self {
        LevelEstimateDto {
            mean_n: l.mean_n,
            std_n: l.std_n,
            stderr_n: l.stderr_n,
            min_n: l.min_n,
            max_n: l.max_n,
            level_n: l.level_n,
            bound_n: l.bound_n,
            bound_method: l.bound_method.clone(),
            bound_content: l.bound_content,
            bound_confidence: l.bound_confidence,
            bound_factor_k: l.bound_factor_k,
            outliers: l.outliers.clone(),
            outlier_lines: l.outliers.iter().map(|i| i + 2).collect(),
            outlier_method: l.outlier_method.clone(),
            trend: l.trend.as_ref().map(Into::into),
            gain_trend: l.gain_trend.as_ref().map(Into::into),
            levels_n: l.levels_n.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::parse_sticking_limits_csv;
    use identify::static_friction::{estimate, EstimateOptions};

    #[test]
    fn table_3_1_in_the_spec_shape() {
        let rows =
            parse_sticking_limits_csv(include_str!("../../../examples/table-3-1.csv")).unwrap();
        let est = estimate(&rows, &EstimateOptions::default()).unwrap();
        let v = serde_json::to_value(StaticFrictionDto::from(&est)).unwrap();
        assert_eq!(v["rows"], 10);
        for side in ["fs_plus", "fs_minus"] {
            let s = &v[side];
            for f in [
                "mean_n", "std_n", "stderr_n", "min_n", "max_n", "level_n", "bound_n",
            ] {
                assert!(s[f].is_f64(), "{side}.{f}: {}", s[f]);
            }
            assert!(s["bound_method"].is_string());
            assert_eq!(s["outliers"], serde_json::json!([]));
            let t = &s["trend"];
            assert!(t["slope_n_per_m"].is_f64() && t["p_value"].is_f64());
            assert_eq!(t["significant"], false);
            assert!(s["gain_trend"]["slope_m"].is_f64());
        }
        let p = &v["fs_plus"];
        assert!((p["mean_n"].as_f64().unwrap() - 1.7444).abs() < 1e-6);
        assert!((p["bound_n"].as_f64().unwrap() - 1.875).abs() < 1e-3);
        assert_eq!(
            p["bound_method"],
            "one-sided normal tolerance bound, 99% content, 95% confidence"
        );
        assert!((v["fs_minus"]["mean_n"].as_f64().unwrap() + 1.4395).abs() < 1e-6);
    }
}
