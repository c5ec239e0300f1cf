//! What a CSV table that does not read probably is: a spreadsheet's export
//! with `;` separators and decimal commas, a logger's `#` comment lines. The
//! reader's own message says what it found; these say what to change.

/// A sentence for a header that cannot be the table's, or `None` when the
/// ordinary column-by-column message says it best.
pub(crate) fn header_hint(names: &[&str], expected: &[&str]) -> Option<String> {
    let want = expected.join(",");
    let first = names.first().copied().unwrap_or_default();
    if first.starts_with('#') {
        return Some(format!(
            "the first line is a comment ({}): the file takes no comment lines; it must start with the header {want}",
            super::shown(&names.join(","))
        ));
    }
    if names.len() == 1 {
        for (sep, what) in [(';', "`;`"), ('\t', "a tab"), ('|', "`|`")] {
            if first.contains(sep) {
                return Some(format!(
                    "the header has one column {}: the separator must be a comma, not {what} (expected {want})",
                    super::shown(first)
                ));
            }
        }
    }
    None
}

/// A sentence for a data row whose field count is not the header's.
pub(crate) fn field_count_hint(fields: &[&str], width: usize) -> Option<String> {
    let first = fields.first().map(|f| f.trim()).unwrap_or_default();
    if first.starts_with('#') {
        return Some("a comment line (`#`): the file takes no comment lines; remove it".into());
    }
    if fields.iter().any(|f| f.contains(';')) {
        return Some("the separator must be a comma, not `;`".into());
    }
    if fields.len() > width && fields.iter().all(|f| looks_numeric(f)) {
        return Some(format!(
            "a decimal comma? Numbers take a point (`{}.{}`, not `{},{}`), and commas separate the fields",
            first,
            fields.get(1).map(|f| f.trim()).unwrap_or("5"),
            first,
            fields.get(1).map(|f| f.trim()).unwrap_or("5"),
        ));
    }
    None
}

/// A sentence for a field that is not a number.
pub(crate) fn number_hint(field: &str) -> Option<String> {
    if field.contains(';') {
        return Some("the separator must be a comma, not `;`".into());
    }
    if let Some((a, b)) = field.split_once(',') {
        if looks_numeric(a) && looks_numeric(b) {
            return Some(format!("a decimal comma? Numbers take a point (`{a}.{b}`)"));
        }
    }
    None
}

fn looks_numeric(f: &str) -> bool {
    let f = f.trim();
    !f.is_empty()
        && f.bytes()
            .all(|b| b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.' | b'e' | b'E'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn semicolons_comments_and_decimal_commas_are_named() {
        let h = header_hint(&["t;x;u"], &["t", "x", "u"]).unwrap();
        assert!(
            h.contains("one column \"t;x;u\": the separator must be a comma"),
            "{h}"
        );
        let h = header_hint(&["# rig 1", " 2026"], &["t", "x", "u"]).unwrap();
        assert!(h.contains("comment"), "{h}");
        assert_eq!(header_hint(&["t", "x", "w"], &["t", "x", "u"]), None);
        let h = field_count_hint(&["0", "125", "-0", "0105", "0", "5365"], 3).unwrap();
        assert!(h.contains("decimal comma") && h.contains("`0.125`"), "{h}");
        assert!(field_count_hint(&["# pause"], 3)
            .unwrap()
            .contains("comment"));
        assert_eq!(field_count_hint(&["0", "1"], 3), None);
        assert!(number_hint("0,5").unwrap().contains("`0.5`"));
        assert_eq!(number_hint("abc"), None);
    }
}
