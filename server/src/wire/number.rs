//! Numbers of the CSV tables: the standard float parser, with a fast path
//! for the plain decimals loggers write.

/// A finite number, or what was wrong with the field.
pub(crate) fn parse_number(field: &str) -> Result<f64, String> {
    if field.is_empty() {
        return Err("expected a number, got an empty field".into());
    }
    match parse_f64(field) {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!(
            "expected a finite number, got {}",
            super::shown(field)
        )),
        Err(_) => Err(format!("expected a number, got {}", super::shown(field))),
    }
}

/// `str::parse::<f64>`, with a shortcut for the plain decimals loggers
/// write (`-0.010535`, `12.5e-3`): the float parse was the largest single
/// cost of an upload. When the digits fit in 2^53 and the decimal exponent
/// is within ±22, both the digits and the power of ten are exact `f64`s,
/// so one multiplication or division rounds once and gives the correctly
/// rounded value (Clinger's fast path), the same as the standard parser.
/// Anything else, valid or not, goes to the standard parser.
pub(crate) fn parse_f64(field: &str) -> Result<f64, std::num::ParseFloatError> {
    match parse_decimal_fast(field.as_bytes()) {
        Some(v) => Ok(v),
        None => field.parse::<f64>(),
    }
}

fn parse_decimal_fast(b: &[u8]) -> Option<f64> {
    const POW10: [f64; 23] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
        1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
    ];
    let mut i = 0;
    let negative = match b.first() {
        Some(b'-') => {
            i = 1;
            true
        }
        Some(b'+') => {
            i = 1;
            false
        }
        _ => false,
    };
    let mut mantissa: u64 = 0;
    let mut digits = 0usize;
    let mut fraction_digits = 0i32;
    let mut seen_point = false;
    while i < b.len() {
        match b[i] {
            c @ b'0'..=b'9' => {
                if mantissa >= 100_000_000_000_000_000 {
                    return None; // past 18 digits: leave it to the full parser
                }
                mantissa = mantissa * 10 + u64::from(c - b'0');
                digits += 1;
                if seen_point {
                    fraction_digits += 1;
                }
            }
            b'.' if !seen_point => seen_point = true,
            _ => break,
        }
        i += 1;
    }
    if digits == 0 {
        return None;
    }
    let mut exponent = 0i32;
    if i < b.len() {
        if !matches!(b[i], b'e' | b'E') {
            return None;
        }
        i += 1;
        let exp_negative = match b.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            if i - start >= 4 {
                return None;
            }
            exponent = exponent * 10 + i32::from(b[i] - b'0');
            i += 1;
        }
        if i == start || i != b.len() {
            return None;
        }
        if exp_negative {
            exponent = -exponent;
        }
    }
    if mantissa > 1 << 53 {
        return None;
    }
    let e = exponent - fraction_digits;
    let m = mantissa as f64;
    let v = if (0..=22).contains(&e) {
        m * POW10[e as usize]
    } else if (-22..0).contains(&e) {
        m / POW10[(-e) as usize]
    } else {
        return None;
    };
    Some(if negative { -v } else { v })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_shortcut_agrees_with_the_standard_parser() {
        let check = |t: &str| {
            let want = t.parse::<f64>();
            let got = parse_f64(t);
            match (&want, &got) {
                (Ok(a), Ok(b)) => assert_eq!(a.to_bits(), b.to_bits(), "{t:?}"),
                (Err(_), Err(_)) => {}
                _ => panic!("{t:?}: std {want:?}, shortcut {got:?}"),
            }
        };
        for t in [
            "0",
            "-0",
            "+0",
            "-0.0",
            "0.0000",
            "-0.010535",
            "0.5365",
            "1.",
            ".5",
            "-.5",
            "1e5",
            "1E+5",
            "1e-5",
            "2.5e-3",
            "-6.0",
            "123456789012345678",
            "1234567890123456789",
            "9007199254740993",
            "9007199254740992",
            "0.1",
            "0.3",
            "1e22",
            "1e23",
            "1e-22",
            "1e-23",
            "4.9e-324",
            "1.7976931348623157e308",
            "1e400",
            "1e-400",
            "00001.2500",
            "",
            "-",
            "+",
            ".",
            "e5",
            "1e",
            "1e+",
            "1.2.3",
            "1,2",
            " 1",
            "1 ",
            "--1",
            "0x10",
            "inf",
            "-inf",
            "NaN",
            "infinity",
            "1_0",
            "1e12345",
            "0e99999",
            "١",
        ] {
            check(t);
        }
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..200_000 {
            let digits = rng.gen_range(1..=19);
            let m: String = (0..digits)
                .map(|_| char::from(b'0' + rng.gen_range(0..10u8)))
                .collect();
            let point = rng.gen_range(0..=digits);
            let mut t = String::new();
            if rng.gen_bool(0.5) {
                t.push('-');
            }
            t.push_str(&m[..point]);
            t.push('.');
            t.push_str(&m[point..]);
            if rng.gen_bool(0.3) {
                t.push_str(&format!("e{}", rng.gen_range(-30..30)));
            }
            check(&t);
            check(&format!(
                "{}",
                rng.gen::<f64>() * 10f64.powi(rng.gen_range(-8..8))
            ));
        }
    }
}
