//! Naming the config key behind a TOML parse error.
//!
//! `toml` reports *where* in the text a deserialisation error happened (a byte span) but not the
//! key path. Users fix configs by key (`track.gates[2].yaw_deg`), so this module recovers the path
//! from the span with a line-oriented scan of the table headers above it. It understands what
//! bootfly's config files use — `[table]`, `[[array]]`, `[array.sub]` headers, `key = value` lines
//! and dotted keys — and returns `None` rather than guessing when the text is unusual.

use std::collections::HashMap;

use crate::SimError;

/// Converts a `toml` error on `src` to [`SimError::Parse`], naming the key under `prefix`
/// (e.g. `"track"`) when it can be recovered.
pub fn parse_error(src: &str, err: toml::de::Error, prefix: &str) -> SimError {
    let key = err
        .span()
        .and_then(|span| key_at(src, span.start, err.message()))
        .map(|k| if k.is_empty() { prefix.to_string() } else { format!("{prefix}.{k}") });
    SimError::Parse { key, message: err.to_string() }
}

/// The dotted key path (array elements as `name[i]`) of the entry at byte `offset` of `src`.
/// `message` is consulted for "missing field `x`" / "unknown field `x`", whose spans cover a whole
/// table rather than a `key = value` line.
fn key_at(src: &str, offset: usize, message: &str) -> Option<String> {
    let mut table = String::new();
    // number of elements seen so far of each array of tables, by its full (indexed) path
    let mut arrays: HashMap<String, usize> = HashMap::new();
    let mut line_start = 0;
    for line in src.split_inclusive('\n') {
        let line_end = line_start + line.len();
        let text = strip_comment(line).trim();
        if let Some(inner) = text.strip_prefix("[[").and_then(|t| t.strip_suffix("]]")) {
            table = header_path(inner, &arrays, true);
            let n = arrays.entry(table.clone()).or_insert(0);
            *n += 1;
            table = format!("{table}[{}]", *n - 1);
        } else if let Some(inner) = text.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
            table = header_path(inner, &arrays, false);
        }
        if offset < line_end || line_end == src.len() {
            // A missing/unknown field's name is in the message; otherwise the span points at a
            // `key = value` line (or into a multi-line value that starts on one).
            let field = backticked_field(message).or_else(|| {
                text.split_once('=').filter(|_| !text.starts_with('[')).map(|(k, _)| unquote_dotted(k.trim()))
            });
            // An unknown *table* is reported at its own header: `[typo]` is the key `typo`.
            let own_header = text.starts_with('[')
                && field.as_deref().is_some_and(|f| table.rsplit('.').next() == Some(f));
            return Some(match field {
                _ if own_header => table,
                Some(f) if table.is_empty() => f,
                Some(f) => format!("{table}.{f}"),
                None => table,
            });
        }
        line_start = line_end;
    }
    None
}

/// Full path of a header `a.b.c`, inserting the current index of every enclosing array of tables
/// (`[gates.geometry]` after the third `[[gates]]` is `gates[2].geometry`). For `[[x]]` headers the
/// last segment is the array itself and gets no index here.
fn header_path(inner: &str, arrays: &HashMap<String, usize>, is_array: bool) -> String {
    let segments: Vec<String> = inner.split('.').map(|s| unquote(s.trim())).collect();
    let mut path = String::new();
    for (i, seg) in segments.iter().enumerate() {
        if !path.is_empty() {
            path.push('.');
        }
        path.push_str(seg);
        let last = i + 1 == segments.len();
        if !(last && is_array)
            && let Some(n) = arrays.get(&path)
        {
            path = format!("{path}[{}]", n.saturating_sub(1));
        }
    }
    path
}

fn strip_comment(line: &str) -> &str {
    // Good enough for config files: a `#` inside a quoted string would end the line early, which
    // only matters if that line is also the one in error.
    line.split_once('#').map_or(line, |(a, _)| a)
}

fn unquote(s: &str) -> String {
    s.trim_matches(|c| c == '"' || c == '\'').to_string()
}

fn unquote_dotted(s: &str) -> String {
    s.split('.').map(|p| unquote(p.trim())).collect::<Vec<_>>().join(".")
}

fn backticked_field(message: &str) -> Option<String> {
    for marker in ["missing field `", "unknown field `"] {
        if let Some(rest) = message.split_once(marker).map(|(_, r)| r) {
            return rest.split_once('`').map(|(f, _)| f.to_string());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const SRC: &str = "name = \"x\"\n\n[world_box]\nmin = [0, 0]\n\n[[gates]]\nposition = [1, 2, 3]\n\n[[gates]]\nposition = [1, 2, 3]\n  yaw_deg = \"a\" # comment\n[gates.geometry]\ninner = 1\n";

    #[test]
    fn paths_from_offsets() {
        let at = |needle: &str| SRC.find(needle).unwrap();
        assert_eq!(key_at(SRC, at("\"x\""), "").as_deref(), Some("name"));
        assert_eq!(key_at(SRC, at("[0, 0]"), "").as_deref(), Some("world_box.min"));
        assert_eq!(key_at(SRC, at("\"a\""), "").as_deref(), Some("gates[1].yaw_deg"));
        assert_eq!(key_at(SRC, at("inner"), "").as_deref(), Some("gates[1].geometry.inner"));
        assert_eq!(
            key_at(SRC, at("[[gates]]"), "missing field `yaw_deg`").as_deref(),
            Some("gates[0].yaw_deg")
        );
        // A misspelt table is reported at its header, as the table's own key.
        assert_eq!(key_at(SRC, at("[world_box]"), "unknown field `world_box`").as_deref(), Some("world_box"));
        assert_eq!(
            key_at(SRC, at("[gates.geometry]"), "unknown field `geometry`").as_deref(),
            Some("gates[1].geometry")
        );
    }
}
