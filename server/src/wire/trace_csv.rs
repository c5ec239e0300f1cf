//! Trace CSV (docs/formats.md): header `t,x,u` (s, m, N) in any order, time strictly
//! increasing, any logging rate. Produces the columns; `identify`'s
//! `Trace::new` validates the physics again.

use super::table::for_each_record;
use super::WireError;

/// Columns of a trace, in SI units.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TraceColumns {
    pub t_s: Vec<f64>,
    pub x_m: Vec<f64>,
    pub u_n: Vec<f64>,
}

/// The column names, in the order of [`TraceColumns`].
pub const COLUMNS: [&str; 3] = ["t", "x", "u"];

/// Columns a trace may also have, not read: what `stickslip simulate` writes
/// besides `t,x,u` (so its output reads back as a trace), and a logger's
/// sample counter and reference (docs/formats.md lists them).
pub const IGNORED_COLUMNS: [&str; 4] = ["v", "friction", "sample", "x_ref"];

/// Default largest trace: 1e6 rows is ~8 minutes at 2 kHz (the fastest
/// logging of the dissertation) and 24 MB of columns.
pub const DEFAULT_MAX_TRACE_ROWS: usize = 1_000_000;

/// Parses a trace with at most [`DEFAULT_MAX_TRACE_ROWS`] rows.
pub fn parse_trace_csv(text: &str) -> Result<TraceColumns, WireError> {
    parse_trace_csv_limited(text, DEFAULT_MAX_TRACE_ROWS)
}

/// Parses a trace with at most `max_rows` data rows: at least 2 rows, finite
/// values, time strictly increasing (an equal or earlier time names its row).
pub fn parse_trace_csv_limited(text: &str, max_rows: usize) -> Result<TraceColumns, WireError> {
    let mut c = TraceColumns::default();
    let rows = for_each_record(
        text,
        &COLUMNS,
        &IGNORED_COLUMNS,
        max_rows,
        |line, row, v| {
            if let Some(&prev) = c.t_s.last() {
                // Values are finite here (checked by the table reader).
                if v[0] <= prev {
                    let how = if v[0] == prev {
                        "equal to"
                    } else {
                        "earlier than"
                    };
                    return Err(WireError::csv_at(
                    line,
                    row,
                    Some("t"),
                    format!(
                        "expected time strictly increasing, got t = {} s, {how} the previous row's {} s",
                        v[0], prev
                    ),
                ));
                }
            }
            c.t_s.push(v[0]);
            c.x_m.push(v[1]);
            c.u_n.push(v[2]);
            Ok(())
        },
    )?;
    if rows < 2 {
        return Err(WireError::csv(
            None,
            None,
            format!("a trace needs at least 2 data rows, got {rows}"),
        ));
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> WireError {
        parse_trace_csv(text).unwrap_err()
    }

    #[test]
    fn reads_columns_in_any_order() {
        let c = parse_trace_csv("u, t ,x\n1.5,0.0,0.3\n1.4,0.005,0.29\n1.3,0.01,0.28\n").unwrap();
        assert_eq!(c.t_s, vec![0.0, 0.005, 0.01]);
        assert_eq!(c.x_m, vec![0.3, 0.29, 0.28]);
        assert_eq!(c.u_n, vec![1.5, 1.4, 1.3]);
    }

    #[test]
    fn shape_errors() {
        assert!(err("").to_string().contains("empty"));
        assert!(err("t,x,u\n").to_string().contains("no data rows"));
        let e = err("t,x,u\n0,0.1,1\n");
        assert!(e.to_string().contains("at least 2 data rows, got 1"), "{e}");
        let e = err("t,x\n0,1\n1,2\n");
        assert_eq!(e.column(), Some("u"));
        let e = err("t,x,u,w\n0,1,2,3\n");
        assert_eq!(e.column(), Some("w"));
        assert!(e.to_string().contains("ignored: v, friction"), "{e}");
        let e = err("t,x,u\n0,0.1,1\n0.1,nan,1\n");
        assert_eq!(
            e.to_string(),
            "line 3 (data row 2), column x: expected a finite number, got \"nan\""
        );
    }

    #[test]
    fn header_case_and_ignored_columns() {
        let c = parse_trace_csv("T,X,U,friction\n0,0.1,1,x\n0.1,0.2,2,y\n").unwrap();
        assert_eq!(
            (c.t_s, c.x_m, c.u_n),
            (vec![0.0, 0.1], vec![0.1, 0.2], vec![1.0, 2.0])
        );
        let c = parse_trace_csv("t,x,v,u,friction\n0,0.1,0,1,1\n0.1,0.2,0,2,2\n").unwrap();
        assert_eq!(c.u_n, vec![1.0, 2.0]);
    }

    #[test]
    fn spreadsheet_exports_are_named() {
        let e = err("t;x;u\n0;0,1;1\n");
        assert_eq!(e.line(), Some(1));
        assert!(
            e.to_string()
                .contains("the header has one column \"t;x;u\": the separator must be a comma"),
            "{e}"
        );
        let e = err("t,x,u\n0,125,-0,0105,0,5\n");
        assert_eq!(e.line(), Some(2));
        assert!(e.to_string().contains("decimal comma"), "{e}");
        let e = err("# rig 1\nt,x,u\n0,1,2\n");
        assert!(e.to_string().contains("comment"), "{e}");
        let e = err("t,x,u\n0,1,2\n# pause\n1,1,2\n");
        assert_eq!(e.line(), Some(3));
        assert!(e.to_string().contains("comment"), "{e}");
        let e = err("t,x,u\n0,\"0,5\",2\n1,1,2\n");
        assert!(e.to_string().contains("`0.5`"), "{e}");
    }

    #[test]
    fn time_must_strictly_increase() {
        let e = err("t,x,u\n0,0.1,1\n0.1,0.1,1\n0.05,0.1,1\n");
        assert_eq!((e.line(), e.column()), (Some(4), Some("t")));
        assert!(e.to_string().contains("earlier than"), "{e}");
        let e = err("t,x,u\n0,0.1,1\n0,0.1,1\n");
        assert_eq!(e.line(), Some(3));
        assert!(e.to_string().contains("equal to"), "{e}");
    }

    #[test]
    fn row_limit() {
        let text = "t,x,u\n0,0,0\n1,0,0\n2,0,0\n";
        assert_eq!(parse_trace_csv_limited(text, 3).unwrap().t_s.len(), 3);
        let e = parse_trace_csv_limited(text, 2).unwrap_err();
        assert_eq!(e.line(), Some(4));
        assert!(e.to_string().contains("at most 2"), "{e}");
    }
}
