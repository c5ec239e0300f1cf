//! Sticking limits CSV (docs/formats.md): header `kp,x_low,x_high` (N/m, m, m), one
//! row per trial of the PD sticking-limit experiment, `x_low < 0 < x_high`.

use identify::static_friction::StickingLimit;

use super::table::for_each_record;
use super::WireError;

/// The columns, in the order [`StickingLimit::new`] takes them.
pub const COLUMNS: [&str; 3] = ["kp", "x_low", "x_high"];

/// Columns a table may also have, not read: what a lab notes beside each
/// trial (docs/formats.md lists them).
pub const IGNORED_COLUMNS: [&str; 4] = ["trial", "date", "operator", "note"];

/// Most rows accepted: one per gain setting; thousands are surely not a
/// sticking-limit table.
pub const MAX_ROWS: usize = 10_000;

/// Parses and validates a sticking-limits table. Errors name the line,
/// the data row and the column, and say what was expected.
pub fn parse_sticking_limits_csv(text: &str) -> Result<Vec<StickingLimit>, WireError> {
    let mut rows = Vec::new();
    for_each_record(
        text,
        &COLUMNS,
        &IGNORED_COLUMNS,
        MAX_ROWS,
        |line, row, v| {
            let limit = StickingLimit::new(row - 1, v[0], v[1], v[2]).map_err(|e| match e {
                identify::Error::InvalidRow { field, message, .. } => {
                    WireError::csv_at(line, row, Some(field), message)
                }
                other => WireError::from(other),
            })?;
            rows.push(limit);
            Ok(())
        },
    )?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = include_str!("../../../examples/table-3-1.csv");

    fn err(text: &str) -> WireError {
        parse_sticking_limits_csv(text).unwrap_err()
    }

    #[test]
    fn reads_table_3_1() {
        let rows = parse_sticking_limits_csv(TABLE).unwrap();
        assert_eq!(rows.len(), 10);
        assert_eq!(rows[0].kp, 8.0);
        assert_eq!(rows[0].x_low_m, -0.221);
        assert_eq!(rows[9].x_high_m, 0.0355);
    }

    #[test]
    fn columns_in_any_order_whitespace_and_bom() {
        let rows = parse_sticking_limits_csv(
            "\u{feff} x_high , kp,x_low\r\n 0.1 , 10 ,-0.2\r\n\n0.2,20,-0.1\n",
        )
        .unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (rows[0].kp, rows[0].x_low_m, rows[0].x_high_m),
            (10.0, -0.2, 0.1)
        );
        assert_eq!(rows[1].kp, 20.0);
    }

    #[test]
    fn empty_and_header_only() {
        assert!(err("").to_string().contains("empty"), "{}", err(""));
        assert!(err(" \n\n").to_string().contains("empty"));
        let e = err("kp,x_low,x_high\n");
        assert!(e.to_string().contains("no data rows"), "{e}");
    }

    #[test]
    fn missing_extra_and_duplicate_columns() {
        let e = err("kp,x_low\n10,-0.1\n");
        assert_eq!(e.column(), Some("x_high"));
        assert!(e.to_string().contains("missing column x_high"), "{e}");
        let e = err("kp,x_low,x_high,gain\n10,-0.1,0.1,a\n");
        assert_eq!(e.column(), Some("gain"));
        assert!(e.to_string().contains("unexpected column \"gain\""), "{e}");
        // A lab's notes beside the trials are read past, in any case.
        let rows =
            parse_sticking_limits_csv("KP,x_low,X_High,Note\n10,-0.1,0.1,\"odd, retried\"\n")
                .unwrap();
        assert_eq!(rows.len(), 1);
        let e = err("kp,x_low,kp\n10,-0.1,0.1\n");
        assert!(e.to_string().contains("twice"), "{e}");
    }

    #[test]
    fn bad_values_name_line_row_and_column() {
        let e = err("kp,x_low,x_high\n10,-0.1,0.1\n12,abc,0.1\n");
        assert_eq!(
            e.to_string(),
            "line 3 (data row 2), column x_low: expected a number, got \"abc\""
        );
        let e = err("kp,x_low,x_high\n10,NaN,0.1\n");
        assert_eq!(
            e.to_string(),
            "line 2 (data row 1), column x_low: expected a finite number, got \"NaN\""
        );
        let e = err("kp,x_low,x_high\n10,-0.1,inf\n");
        assert_eq!(e.column(), Some("x_high"));
        let e = err("kp,x_low,x_high\n10,-0.1,\n");
        assert!(e.to_string().contains("empty field"), "{e}");
        let e = err("kp,x_low,x_high\n10,-0.1\n");
        assert!(e.to_string().contains("expected 3 fields"), "{e}");
    }

    #[test]
    fn physics_errors_name_line_row_and_column() {
        let e = err("kp,x_low,x_high\n10,-0.1,0.1\n10,0.05,0.1\n");
        assert_eq!((e.line(), e.column()), (Some(3), Some("x_low")));
        let s = e.to_string();
        assert!(
            s.starts_with("line 3 (data row 2), column x_low: expected a sticking position < 0"),
            "{s}"
        );
        let e = err("kp,x_low,x_high\n10,-0.1,0\n");
        assert_eq!(e.column(), Some("x_high"));
        let e = err("kp,x_low,x_high\n1e9,-0.1,0.1\n");
        assert_eq!(e.column(), Some("kp"));
        assert!(e.to_string().contains("(0, 1e6] N/m"), "{e}");
        let e = err("kp,x_low,x_high\n-5,-0.1,0.1\n");
        assert_eq!(e.column(), Some("kp"));
    }
}
