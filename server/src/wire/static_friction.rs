//! Static-friction estimate JSON (SPEC §6). The contract fields (`rows`,
//! per side `mean_n` .. `trend{slope_n_per_m, p_value, significant}`) keep
//! their names; the extra fields explain how the numbers were made.
//! Nothing is rounded: full `f64`.

use identify::static_friction::{LevelEstimate, StaticFrictionEstimate, Trend};
use serde_json::{json, Value};

/// `{ "rows", "fs_plus": {...}, "fs_minus": {...} }`. `outliers` are 0-based
/// data-row indices (`outlier_lines` the CSV lines, header = line 1).
pub fn static_friction_to_json(e: &StaticFrictionEstimate) -> Value {
    json!({
        "rows": e.rows,
        "fs_plus": level_to_json(&e.fs_plus),
        "fs_minus": level_to_json(&e.fs_minus),
    })
}

fn trend_to_json(t: &Trend, slope_name: &str) -> Value {
    let mut v = json!({
        "p_value": t.p_value,
        "significant": t.significant,
        "intercept_n": t.intercept_n,
        "alpha": t.alpha,
        "against": t.against,
    });
    v[slope_name] = json!(t.slope_n_per_m);
    v
}

fn level_to_json(l: &LevelEstimate) -> Value {
    json!({
        "mean_n": l.mean_n,
        "std_n": l.std_n,
        "stderr_n": l.stderr_n,
        "min_n": l.min_n,
        "max_n": l.max_n,
        "level_n": l.level_n,
        "bound_n": l.bound_n,
        "bound_method": l.bound_method,
        "bound_content": l.bound_content,
        "bound_confidence": l.bound_confidence,
        "bound_factor_k": l.bound_factor_k,
        "outliers": l.outliers,
        "outlier_lines": l.outliers.iter().map(|i| i + 2).collect::<Vec<_>>(),
        "outlier_method": l.outlier_method,
        "trend": l.trend.as_ref().map(|t| trend_to_json(t, "slope_n_per_m")),
        // Level against kp: the slope is N per (N/m), i.e. metres.
        "gain_trend": l.gain_trend.as_ref().map(|t| trend_to_json(t, "slope_m")),
        "levels_n": l.levels_n,
    })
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
        let v = static_friction_to_json(&estimate(&rows, &EstimateOptions::default()).unwrap());
        assert_eq!(v["rows"], 10);
        for side in ["fs_plus", "fs_minus"] {
            let s = &v[side];
            for f in [
                "mean_n", "std_n", "stderr_n", "min_n", "max_n", "level_n", "bound_n",
            ] {
                assert!(s[f].is_f64(), "{side}.{f}: {}", s[f]);
            }
            assert!(s["bound_method"].is_string());
            assert_eq!(s["outliers"], json!([]));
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
