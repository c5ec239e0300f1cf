//! Numbers as a person reads them in the CLI's CSV output: without the noise
//! of the arithmetic that made them (`k * 0.005` is `9.995000000000001`, a
//! difference of quantized readings `0.0030399999999999997`).

/// `v` with the fewest significant digits (at most 15) that stay within a
/// part in 10^12 of it. The noise of a difference is relative to its
/// operands, not to the result (0.3 - 0.2937 leaves an error of 10 units in
/// the last place of 0.0063), and a part in 10^12 is far below what the
/// simulator's own integration error lets a number mean.
pub(crate) fn clean(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return if v == 0.0 { "0".into() } else { format!("{v}") };
    }
    let tolerance = 1e-12 * v.abs();
    for digits in 1..=15 {
        let e = format!("{:.*e}", digits - 1, v);
        let Ok(back) = e.parse::<f64>() else { break };
        if (back - v).abs() <= tolerance {
            let exponent = v.abs().log10().floor() as i32;
            let decimals = digits as i32 - 1 - exponent;
            if (0..=20).contains(&decimals) {
                return trim(format!("{:.*}", decimals as usize, back));
            }
            if decimals < 0 && exponent < 16 {
                return format!("{back}");
            }
            return e;
        }
    }
    format!("{v}")
}

/// `v` on the grid of `quantum` (a sample time, a quantized force) when it is
/// a grid point up to arithmetic noise, with the quantum's decimals; else
/// [`clean`].
pub(crate) fn on_grid(v: f64, quantum: f64) -> String {
    if quantum > 0.0 && quantum.is_finite() && v.is_finite() {
        let k = (v / quantum).round();
        let shown = format!("{quantum}");
        if (v - k * quantum).abs() <= 1e-6 * quantum && k.abs() < 1e15 && !shown.contains('e') {
            let decimals = shown.split_once('.').map_or(0, |(_, d)| d.len());
            return trim(format!("{:.*}", decimals, k * quantum));
        }
    }
    clean(v)
}

fn trim(s: String) -> String {
    let t = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        &s
    };
    if t == "-0" {
        "0".into()
    } else {
        t.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_goes_and_values_stay() {
        assert_eq!(clean(0.0030399999999999997), "0.00304");
        assert_eq!(clean(-0.00626399999999999), "-0.006264");
        assert_eq!(clean(9.995000000000001), "9.995");
        for v in [0.2999727984440693, -1.4105884167627105, 123456.789012345] {
            let back: f64 = clean(v).parse().unwrap();
            assert!((back - v).abs() <= 1e-12 * v.abs(), "{v} {back}");
        }
        assert_eq!(clean(0.0), "0");
        assert_eq!(clean(1e-9), "0.000000001");
        assert_eq!(clean(2.5e30), "2.5e30");
        assert_eq!(on_grid(1999.0 * 0.005, 0.005), "9.995");
        assert_eq!(on_grid(314.0 * 0.0037, 0.0037), "1.1618");
        assert_eq!(on_grid(-0.0, 0.0037), "0");
        assert_eq!(on_grid(0.0012, 0.0037), "0.0012");
        for k in 0..20_000 {
            let v = k as f64 * 0.005;
            assert_eq!(
                on_grid(v, 0.005).parse::<f64>().unwrap(),
                (k as f64 * 5.0) / 1000.0
            );
        }
    }
}
