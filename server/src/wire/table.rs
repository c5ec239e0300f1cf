//! The shared reader of the numeric CSV tables of SPEC §6: a header naming
//! exactly the expected columns (any order), then rows of finite numbers.

use super::WireError;

/// Reads `text` as a CSV table with exactly the columns `expected` (in any
/// order; names trimmed; a UTF-8 BOM tolerated) and calls `each(line, row,
/// values)` for every data record, with `values` in the order of `expected`,
/// `line` the 1-based line of the record and `row` its 1-based data row.
/// At most `max_rows` data rows are read; at least one must be there.
pub(crate) fn for_each_record(
    text: &str,
    expected: &[&str],
    max_rows: usize,
    mut each: impl FnMut(usize, usize, &[f64]) -> Result<(), WireError>,
) -> Result<usize, WireError> {
    let want = expected.join(",");
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim().is_empty() {
        return Err(WireError::csv(
            None,
            None,
            format!("the file is empty: expected a header line {want} and data rows"),
        ));
    }
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = reader
        .headers()
        .map_err(|e| csv_error(&e, "cannot read the header"))?
        .clone();
    let header_line = headers.position().map(|p| p.line() as usize).unwrap_or(1);
    // Column position in the file of each expected column.
    let mut index = vec![None; expected.len()];
    for (pos, name) in headers.iter().enumerate() {
        match expected.iter().position(|e| *e == name) {
            Some(j) if index[j].is_some() => {
                return Err(WireError::csv(
                    Some(header_line),
                    Some(name),
                    format!("column {name:?} appears twice in the header: expected exactly {want}"),
                ))
            }
            Some(j) => index[j] = Some(pos),
            None => {
                let shown = if name.is_empty() {
                    "an empty name".to_owned()
                } else {
                    format!("{name:?}")
                };
                return Err(WireError::csv(
                    Some(header_line),
                    Some(name),
                    format!("unexpected column {shown} in the header: expected exactly the columns {want} (in any order)"),
                ));
            }
        }
    }
    if let Some(j) = index.iter().position(Option::is_none) {
        return Err(WireError::csv(
            Some(header_line),
            Some(expected[j]),
            format!(
                "missing column {} in the header {:?}: expected exactly the columns {want} (in any order)",
                expected[j],
                headers.iter().collect::<Vec<_>>().join(",")
            ),
        ));
    }
    let index: Vec<usize> = index
        .into_iter()
        .map(|i| i.expect("checked above"))
        .collect();
    let mut values = vec![0.0; expected.len()];
    let mut rows = 0usize;
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_error(&e, "malformed CSV")),
        }
        rows += 1;
        let line = record
            .position()
            .map(|p| p.line() as usize)
            .unwrap_or(rows + 1);
        if rows > max_rows {
            return Err(WireError::csv_at(
                line,
                rows,
                None,
                format!("too many data rows: at most {max_rows} are accepted"),
            ));
        }
        if record.len() != expected.len() {
            return Err(WireError::csv_at(
                line,
                rows,
                None,
                format!(
                    "expected {} fields ({want}), got {}",
                    expected.len(),
                    record.len()
                ),
            ));
        }
        for (j, &pos) in index.iter().enumerate() {
            let field = &record[pos];
            values[j] = parse_number(field)
                .map_err(|m| WireError::csv_at(line, rows, Some(expected[j]), m))?;
        }
        each(line, rows, &values)?;
    }
    if rows == 0 {
        return Err(WireError::csv(
            Some(header_line),
            None,
            "the file has a header but no data rows",
        ));
    }
    Ok(rows)
}

/// A finite number, or what was wrong with the field.
fn parse_number(field: &str) -> Result<f64, String> {
    if field.is_empty() {
        return Err("expected a number, got an empty field".into());
    }
    match field.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("expected a finite number, got {field:?}")),
        Err(_) => Err(format!("expected a number, got {field:?}")),
    }
}

fn csv_error(e: &csv::Error, what: &str) -> WireError {
    let line = e.position().map(|p| p.line() as usize);
    let detail = match e.kind() {
        csv::ErrorKind::Utf8 { .. } => "the text is not valid UTF-8".to_owned(),
        _ => e.to_string(),
    };
    WireError::csv(line, None, format!("{what}: {detail}"))
}
