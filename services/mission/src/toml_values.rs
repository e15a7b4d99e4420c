//! Where things sit in a TOML text, for messages, and the non-finite floats TOML allows.

/// Where something sits in the text, for messages: the line of the `n`-th occurrence of
/// `[[table]]`, or of `key`.
pub(crate) fn line_of_nth(text: &str, needle: &str, n: usize) -> usize {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with(needle))
        .nth(n)
        .map(|(i, _)| i + 1)
        .unwrap_or(0)
}

/// A float of a TOML text that is not finite: `nan`, `inf` (TOML has both) or a literal
/// too large for f64.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NonFinite {
    /// 1-based line of the value.
    pub line: usize,
    /// Dotted path of its key (`[[array]]` entries and array items by index).
    pub key: String,
    /// The value as written.
    pub text: String,
}

/// Finds the first float of a TOML text that is not finite. Scenario and planning files
/// are refused on one: no quantity of theirs is meaningful as NaN or infinity, and a NaN
/// would pass every range check written as `!(x > a)`. A text that does not parse yields
/// `None` (the typed parse reports it with its line).
#[must_use]
pub fn first_non_finite(text: &str) -> Option<NonFinite> {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &toml::Spanned<DeValue<'_>>, key: &str, text: &str) -> Option<NonFinite> {
        match v.get_ref() {
            DeValue::Float(f) => {
                let raw = f.as_str();
                let finite = raw
                    .replace('_', "")
                    .parse::<f64>()
                    .is_ok_and(f64::is_finite);
                (!finite).then(|| NonFinite {
                    line: text.as_bytes()[..v.span().start.min(text.len())]
                        .iter()
                        .filter(|&&b| b == b'\n')
                        .count()
                        + 1,
                    key: key.to_owned(),
                    text: raw.to_owned(),
                })
            }
            DeValue::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, x)| walk(x, &format!("{key}[{i}]"), text)),
            DeValue::Table(t) => table(t, key, text),
            _ => None,
        }
    }
    fn table(t: &DeTable<'_>, key: &str, text: &str) -> Option<NonFinite> {
        t.iter().find_map(|(k, v)| {
            let k = if key.is_empty() {
                k.get_ref().to_string()
            } else {
                format!("{key}.{}", k.get_ref())
            };
            walk(v, &k, text)
        })
    }
    let doc = DeTable::parse(text).ok()?;
    table(doc.get_ref(), "", text)
}
