//! The shared reader of the numeric CSV tables of docs/formats.md: a header naming
//! the expected columns (any order, any case) and perhaps some of the
//! format's ignored ones, then rows of finite numbers.

use super::number::{parse_f64, parse_number};
use super::table_hints::{field_count_hint, header_hint, number_hint};
use super::WireError;

/// Reads `text` as a CSV table with the columns `expected` (in any order and
/// case; names trimmed; a UTF-8 BOM tolerated), plus any of `ignored`, whose
/// fields are not read, and calls `each(line, row, values)` for every data
/// record, with `values` in the order of `expected`, `line` the 1-based line
/// of the record and `row` its 1-based data row. At most `max_rows` data
/// rows are read; at least one must be there.
pub(crate) fn for_each_record(
    text: &str,
    expected: &[&str],
    ignored: &[&str],
    max_rows: usize,
    mut each: impl FnMut(usize, usize, &[f64]) -> Result<(), WireError>,
) -> Result<usize, WireError> {
    // Fast path for the common file (no quotes, `\n` or `\r\n` line ends,
    // every row well formed): split lines and fields by hand. Anything
    // else, or any problem at all, goes to the `csv` reader below, which
    // finds and names it. Rows reach `each` only once the whole file has
    // parsed, so the fallback never repeats a call.
    if let Some(parsed) = parse_plain(text, expected, ignored, max_rows) {
        let width = expected.len();
        for (i, line) in parsed.lines.iter().enumerate() {
            each(*line, i + 1, &parsed.values[i * width..(i + 1) * width])?;
        }
        return Ok(parsed.lines.len());
    }
    for_each_record_csv(text, expected, ignored, max_rows, each)
}

/// Whether `name` is one of the format's ignored columns.
fn is_ignored(ignored: &[&str], name: &str) -> bool {
    ignored.iter().any(|i| i.eq_ignore_ascii_case(name))
}

/// The position in `expected` of a header name, regardless of case.
fn expected_position(expected: &[&str], name: &str) -> Option<usize> {
    expected.iter().position(|e| e.eq_ignore_ascii_case(name))
}

/// What [`parse_plain`] read: the line of each data row, and the values
/// row after row in the order of `expected`.
struct Plain {
    lines: Vec<usize>,
    values: Vec<f64>,
}

/// Reads the table the way the `csv` reader (`flexible`, default CRLF
/// terminator, fields trimmed) would, when that is simple: `None` if the
/// text has a quote or a lone `\r`, or if anything is wrong with it (a bad
/// header, field count or number, no rows, too many rows).
fn parse_plain(text: &str, expected: &[&str], ignored: &[&str], max_rows: usize) -> Option<Plain> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let bytes = text.as_bytes();
    if bytes.contains(&b'"') {
        return None;
    }
    let width = expected.len();
    let mut index: Vec<usize> = Vec::new();
    // Per column of the file: whether it is an ignored one (not parsed).
    let mut skip: Vec<bool> = Vec::new();
    let mut lines = Vec::new();
    let mut values = Vec::with_capacity(width * (bytes.len() / 16 + 1));
    let mut row = Vec::new();
    let mut header_seen = false;
    for (i, line) in text.split('\n').enumerate() {
        let line = line.strip_suffix('\r').unwrap_or(line);
        if line.is_empty() {
            continue; // the csv reader skips empty lines too
        }
        if line.as_bytes().contains(&b'\r') {
            return None; // a lone CR ends a record for the csv reader
        }
        if !header_seen {
            header_seen = true;
            let names: Vec<&str> = line.split(',').map(str::trim).collect();
            // Column of the file holding each value of a row (in `expected` order).
            index = vec![usize::MAX; width];
            skip = vec![false; names.len()];
            for (pos, name) in names.iter().enumerate() {
                match expected_position(expected, name) {
                    Some(j) if index[j] != usize::MAX => return None,
                    Some(j) => index[j] = pos,
                    None if is_ignored(ignored, name) => skip[pos] = true,
                    None => return None,
                }
            }
            if index.contains(&usize::MAX) {
                return None;
            }
            row = vec![0.0; names.len()];
            continue;
        }
        if lines.len() >= max_rows {
            return None;
        }
        let mut fields = 0;
        for (pos, field) in line.split(',').enumerate() {
            if pos >= skip.len() {
                return None;
            }
            if skip[pos] {
                fields += 1;
                continue;
            }
            let field = field.trim();
            if field.is_empty() {
                return None;
            }
            match parse_f64(field) {
                Ok(v) if v.is_finite() => row[pos] = v,
                _ => return None,
            }
            fields += 1;
        }
        if fields != skip.len() {
            return None;
        }
        values.extend(index.iter().map(|&pos| row[pos]));
        lines.push(i + 1);
    }
    if lines.is_empty() {
        return None;
    }
    Some(Plain { lines, values })
}

/// The general reader (quotes, lone `\r`, and every error message).
fn for_each_record_csv(
    text: &str,
    expected: &[&str],
    ignored: &[&str],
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
        .from_reader(text.as_bytes());
    // Names and fields are trimmed here rather than by `csv::Trim::All`,
    // which rebuilds every record (7x the cost of the parse itself).
    // `str::trim` is the same Unicode trim that `Trim::All` applies.
    let headers = reader
        .headers()
        .map_err(|e| csv_error(&e, "cannot read the header"))?
        .clone();
    // The csv reader's own line count is one short per earlier `\r\n`
    // (it counts the `\n` of a CRLF only as the next record starts), so
    // lines are counted here from byte offsets.
    let mut lines = LineCounter::new(text.as_bytes());
    let header_line = headers
        .position()
        .map(|p| lines.line_at(p.byte()))
        .unwrap_or(1);
    let names: Vec<&str> = headers.iter().map(str::trim).collect();
    if let Some(hint) = header_hint(&names, expected) {
        let column = names.first().copied().filter(|n| !n.is_empty());
        return Err(WireError::csv(Some(header_line), column, hint));
    }
    let also = if ignored.is_empty() {
        String::new()
    } else {
        format!("; also accepted and ignored: {}", ignored.join(", "))
    };
    // Column position in the file of each expected column.
    let mut index = vec![None; expected.len()];
    for (pos, &name) in names.iter().enumerate() {
        match expected_position(expected, name) {
            Some(j) if index[j].is_some() => {
                return Err(WireError::csv(
                    Some(header_line),
                    Some(name),
                    format!("column {name:?} appears twice in the header: expected exactly {want}"),
                ))
            }
            Some(j) => index[j] = Some(pos),
            None if is_ignored(ignored, name) => {}
            None => {
                let shown = if name.is_empty() {
                    "an empty name".to_owned()
                } else {
                    format!("{name:?}")
                };
                return Err(WireError::csv(
                    Some(header_line),
                    Some(name),
                    format!("unexpected column {shown} in the header: expected the columns {want} (in any order{also})"),
                ));
            }
        }
    }
    if let Some(j) = index.iter().position(Option::is_none) {
        return Err(WireError::csv(
            Some(header_line),
            Some(expected[j]),
            format!(
                "missing column {} in the header {:?}: expected the columns {want} (in any order{also})",
                expected[j],
                names.join(",")
            ),
        ));
    }
    let index: Vec<usize> = index
        .into_iter()
        .map(|i| i.expect("checked above"))
        .collect();
    // The csv reader takes an unterminated quote as a field running to the
    // end of the file, and the error it leads to would not say where the
    // quote opened; say it here.
    if let Some((line, field)) = unterminated_quote(text.as_bytes()) {
        let column = (line > header_line)
            .then(|| names.get(field).copied())
            .flatten();
        return Err(WireError::csv(
            Some(line),
            column,
            "a quoted field is never closed: a `\"` opens it and no `\"` ends it",
        ));
    }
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
            .map(|p| lines.line_at(p.byte()))
            .unwrap_or(rows + 1);
        if rows > max_rows {
            return Err(WireError::csv_at(
                line,
                rows,
                None,
                format!("too many data rows: at most {max_rows} are accepted"),
            ));
        }
        if record.len() != names.len() {
            let fields: Vec<&str> = record.iter().collect();
            let mut message = format!(
                "expected {} fields ({}), got {}",
                names.len(),
                names.join(","),
                record.len()
            );
            if let Some(hint) = field_count_hint(&fields, names.len()) {
                message = format!("{message}: {hint}");
            }
            return Err(WireError::csv_at(line, rows, None, message));
        }
        for (j, &pos) in index.iter().enumerate() {
            let field = record[pos].trim();
            values[j] = parse_number(field).map_err(|m| {
                let m = match number_hint(field) {
                    Some(hint) => format!("{m}: {hint}"),
                    None => m,
                };
                WireError::csv_at(line, rows, Some(expected[j]), m)
            })?;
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

/// The 0-based field a byte of a line is in: the commas before it outside
/// quotes.
pub(crate) fn field_index(line_before: &[u8]) -> usize {
    let mut quoted = false;
    let mut commas = 0;
    for &b in line_before {
        match b {
            b'"' => quoted = !quoted,
            b',' if !quoted => commas += 1,
            _ => {}
        }
    }
    commas
}

/// The 1-based line of the header (the first non-blank line) and its
/// column names, trimmed (read lossily: for naming columns in errors).
pub(crate) fn header_line(body: &[u8]) -> Option<(usize, Vec<String>)> {
    let body = body.strip_prefix("\u{feff}".as_bytes()).unwrap_or(body);
    body.split(|&b| b == b'\n')
        .enumerate()
        .find(|(_, l)| l.iter().any(|b| !b.is_ascii_whitespace()))
        .map(|(i, l)| {
            let names = String::from_utf8_lossy(l)
                .split(',')
                .map(|n| n.trim().trim_matches('"').to_string())
                .collect();
            (i + 1, names)
        })
}

/// Where a quote that never closes opens: its 1-based line and 0-based
/// field, or `None` when every quote closes.
fn unterminated_quote(text: &[u8]) -> Option<(usize, usize)> {
    let mut quoted = false;
    let (mut line, mut field) = (1usize, 0usize);
    let mut open_at = (1, 0);
    for &b in text {
        match b {
            b'"' => {
                if !quoted {
                    open_at = (line, field);
                }
                quoted = !quoted;
            }
            b',' if !quoted => field += 1,
            b'\n' => {
                line += 1;
                if !quoted {
                    field = 0;
                }
            }
            _ => {}
        }
    }
    quoted.then_some(open_at)
}

/// 1-based line numbers of increasing byte offsets, counted incrementally.
struct LineCounter<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> LineCounter<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        LineCounter {
            bytes,
            pos: 0,
            line: 1,
        }
    }

    /// The line of the first byte at or after `byte` that is not part of a
    /// line end (a record's position can sit on the terminator before it).
    fn line_at(&mut self, byte: u64) -> usize {
        let mut start = (byte as usize).min(self.bytes.len());
        while start < self.bytes.len() && matches!(self.bytes[start], b'\r' | b'\n') {
            start += 1;
        }
        if start >= self.pos {
            self.line += self.bytes[self.pos..start]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            self.pos = start;
        }
        self.line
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

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(
        text: &str,
        f: impl Fn(
            &str,
            &[&str],
            &[&str],
            usize,
            &mut Vec<(usize, usize, Vec<f64>)>,
        ) -> Result<usize, WireError>,
    ) -> Result<Vec<(usize, usize, Vec<f64>)>, String> {
        let mut out = Vec::new();
        f(text, &["t", "x", "u"], &["v"], 5, &mut out).map_err(|e| e.to_string())?;
        Ok(out)
    }

    #[test]
    fn plain_path_reads_exactly_what_the_csv_reader_reads() {
        type Rows = Vec<(usize, usize, Vec<f64>)>;
        let fast = |t: &str, e: &[&str], i: &[&str], m: usize, out: &mut Rows| {
            for_each_record(t, e, i, m, |l, r, v| {
                out.push((l, r, v.to_vec()));
                Ok(())
            })
        };
        let slow = |t: &str, e: &[&str], i: &[&str], m: usize, out: &mut Rows| {
            for_each_record_csv(t, e, i, m, |l, r, v| {
                out.push((l, r, v.to_vec()));
                Ok(())
            })
        };
        for text in [
            "t,x,u\n0,1,2\n0.5,1e-3,-2\n",
            "\u{feff}t,x,u\r\n0,1,2\r\n\r\n1,2,3",
            "\n\n u , t ,x\n\n 1 , 2 ,3 \n\t4,5,6\t\n",
            "x,u,t\n1,2,3\n4,5,6\n7,8,9\n10,11,12\n13,14,15\n",
            "T,X,U\n0,1,2\n",
            "t,v,x,u\n0,anything,1,2\n1,,2,3\n",
        ] {
            assert!(
                parse_plain(text, &["t", "x", "u"], &["v"], 5).is_some(),
                "{text:?}"
            );
            assert_eq!(rows(text, fast), rows(text, slow), "{text:?}");
        }
        // Everything else takes the csv reader, errors included.
        for text in [
            "t,x,u\n\"0\",1,2\n",
            "t,x,u\r0,1,2\r",
            "t,x,u\n0,1\n",
            "t,x,u\n0,1,2,3\n",
            "t,x,u\n0,,2\n",
            "t,x,u\n0,nan,2\n",
            "t,x,u\n0,a,2\n",
            "t,x\n0,1\n",
            "t,x,u,u\n0,1,2,3\n",
            "t,x,x\n0,1,2\n",
            "t,x,u\n",
            "t,x,u\n   \n",
            "x,u,t\n1,2,3\n4,5,6\n7,8,9\n10,11,12\n13,14,15\n16,17,18\n",
            "",
            "t;x;u\n0;1;2\n",
            "# log\nt,x,u\n0,1,2\n",
            "t,x,u\n0,125,1,2\n",
            "t,x,u,w\n0,1,2,3\n",
        ] {
            assert!(
                parse_plain(text, &["t", "x", "u"], &["v"], 5).is_none(),
                "{text:?}"
            );
            assert_eq!(rows(text, fast), rows(text, slow), "{text:?}");
        }
    }
}
