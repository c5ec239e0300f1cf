//! Wire formats of docs/formats.md: the CSV and JSON that rigs, scripts and the
//! HTTP API exchange. Only the server knows them; `identify` has no serde.
//!
//! Every parser validates twice: first the shape (columns, numbers, JSON
//! fields), here, then the physics, by the constructors of `identify`, whose
//! errors are mapped back to the line, column or field they came from. A
//! [`WireError`] displays as one sentence that names where the problem is
//! and what was expected, so the CLI and the API can pass it on as is.

pub mod analysis;
pub mod evaluation;
pub mod experiment;
pub mod fit;
pub mod model;
pub mod rig;
pub mod static_friction;
pub mod sticking_limits;
pub mod trace_csv;
pub mod uncertainty;
pub mod warning;

mod number;
mod table;
mod table_hints;

pub use experiment::{parse_experiment_json, ResolvedExperiment};
pub use model::{model_to_json, parse_model_json};
pub use sticking_limits::parse_sticking_limits_csv;
pub use trace_csv::{
    parse_trace_csv, parse_trace_csv_limited, TraceColumns, DEFAULT_MAX_TRACE_ROWS,
};

use thiserror::Error;

/// A problem with uploaded data.
///
/// `line` is the 1-based line of the text (for CSV: the header is line 1,
/// so data row `r` (1-based) is line `r + 1` when there are no blank lines);
/// `column` is the CSV column, or the JSON path of the field (`controller.kp`).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WireError {
    /// The CSV text is malformed or a value in it is unusable.
    #[error("{}", describe(*line, *row, column.as_deref(), "column", message))]
    Csv {
        line: Option<usize>,
        /// 1-based data row (the header is not a data row).
        row: Option<usize>,
        column: Option<String>,
        message: String,
    },
    /// The JSON text is malformed or does not have the expected fields.
    #[error("{}", describe(*line, None, column.as_deref(), "field", message))]
    Json {
        line: Option<usize>,
        column: Option<String>,
        message: String,
    },
    /// The values were read but are outside their physical domain
    /// (reported by `identify`).
    #[error("{}", describe(*line, *row, column.as_deref(), if row.is_some() { "column" } else { "field" }, message))]
    Invalid {
        line: Option<usize>,
        row: Option<usize>,
        column: Option<String>,
        message: String,
    },
}

impl WireError {
    /// The 1-based line of the problem, when known.
    pub fn line(&self) -> Option<usize> {
        match self {
            WireError::Csv { line, .. }
            | WireError::Json { line, .. }
            | WireError::Invalid { line, .. } => *line,
        }
    }

    /// The CSV column or JSON field path of the problem, when known.
    pub fn column(&self) -> Option<&str> {
        match self {
            WireError::Csv { column, .. }
            | WireError::Json { column, .. }
            | WireError::Invalid { column, .. } => column.as_deref(),
        }
    }

    /// What is wrong, without the location.
    pub fn message(&self) -> &str {
        match self {
            WireError::Csv { message, .. }
            | WireError::Json { message, .. }
            | WireError::Invalid { message, .. } => message,
        }
    }

    pub(crate) fn csv(
        line: Option<usize>,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        WireError::Csv {
            line,
            row: line.and_then(|l| l.checked_sub(1)).filter(|&r| r > 0),
            column: column.map(str::to_owned),
            message: message.into(),
        }
    }

    /// A CSV error at a data record whose 1-based line and data row are known.
    pub(crate) fn csv_at(
        line: usize,
        row: usize,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        WireError::Csv {
            line: Some(line),
            row: Some(row),
            column: column.map(str::to_owned),
            message: message.into(),
        }
    }
}

/// An uploaded CSV body as text: it must be UTF-8. The error names the line
/// and, past the header, the column of the first byte that is not.
pub fn csv_text(body: &[u8]) -> Result<&str, WireError> {
    let e = match std::str::from_utf8(body) {
        Ok(text) => return Ok(text),
        Err(e) => e,
    };
    let at = e.valid_up_to();
    let before = &body[..at];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let field = table::field_index(&before[line_start..]);
    let header_line = table::header_line(body);
    let column = match header_line {
        Some((n, names)) if line > n => names.get(field).cloned(),
        _ => None,
    };
    Err(WireError::csv(
        Some(line),
        column.as_deref(),
        format!(
            "the text is not valid UTF-8 (byte {} of the line); send the table as UTF-8",
            at - line_start + 1
        ),
    ))
}

/// Cuts a value echoed in an error message to a few hundred bytes, so that
/// an error about a huge field stays a short sentence.
pub fn shown(value: &str) -> String {
    const MAX: usize = 200;
    if value.len() <= MAX {
        return format!("{value:?}");
    }
    let mut end = MAX;
    while !value.is_char_boundary(end) {
        end -= 1;
    }
    format!("{:?}... ({} bytes)", &value[..end], value.len())
}

/// "line 3 (data row 2), column x_low: expected ..." with the parts known.
fn describe(
    line: Option<usize>,
    row: Option<usize>,
    column: Option<&str>,
    what: &str,
    message: &str,
) -> String {
    let mut at = String::new();
    if let Some(l) = line {
        at.push_str(&format!("line {l}"));
        if let Some(r) = row {
            at.push_str(&format!(" (data row {r})"));
        }
    } else if let Some(r) = row {
        at.push_str(&format!("data row {r}"));
    }
    if let Some(c) = column {
        if !at.is_empty() {
            at.push_str(", ");
        }
        at.push_str(&format!("{what} {c}"));
    }
    if at.is_empty() {
        message.to_owned()
    } else {
        format!("{at}: {message}")
    }
}

/// Maps the core's errors to the wire. `InvalidRow { row }` is 0-based
/// and refers to a CSV whose header is line 1, so row 0 is line 2.
impl From<identify::Error> for WireError {
    fn from(e: identify::Error) -> Self {
        match e {
            identify::Error::InvalidRow {
                row,
                field,
                message,
            } => WireError::Invalid {
                line: Some(row + 2),
                row: Some(row + 1),
                column: Some(field.to_owned()),
                message,
            },
            identify::Error::InvalidParameter {
                field,
                expected,
                got,
            } => WireError::Invalid {
                line: None,
                row: None,
                column: Some(field.to_owned()),
                message: format!("expected {expected}, got {got}"),
            },
            other => WireError::Invalid {
                line: None,
                row: None,
                column: None,
                message: other.to_string(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_is_one_sentence_with_the_location() {
        let e = WireError::csv_at(3, 2, Some("x_low"), "expected a number, got \"abc\"");
        assert_eq!(
            e.to_string(),
            "line 3 (data row 2), column x_low: expected a number, got \"abc\""
        );
        let e = WireError::csv(Some(1), None, "empty header");
        assert_eq!(e.to_string(), "line 1: empty header");
        let e = WireError::Json {
            line: Some(4),
            column: Some("controller.kp".into()),
            message: "invalid type".into(),
        };
        assert_eq!(e.to_string(), "line 4, field controller.kp: invalid type");
    }

    #[test]
    fn core_errors_map_to_lines_and_fields() {
        let e: WireError = identify::Error::InvalidRow {
            row: 0,
            field: "kp",
            message: "expected a gain".into(),
        }
        .into();
        assert_eq!((e.line(), e.column()), (Some(2), Some("kp")));
        assert_eq!(
            e.to_string(),
            "line 2 (data row 1), column kp: expected a gain"
        );
        let e: WireError = identify::Error::InvalidParameter {
            field: "mass_kg",
            expected: "> 0",
            got: "-1".into(),
        }
        .into();
        assert_eq!(e.to_string(), "field mass_kg: expected > 0, got -1");
        let e: WireError = identify::Error::InsufficientData("need 3 rows".into()).into();
        assert_eq!(e.to_string(), "insufficient data: need 3 rows");
    }
}
