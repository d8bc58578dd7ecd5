//! A small dynamic value tree: what a scenario file (TOML, JSON) or a Python dict holds
//! before it is validated. It keeps key order, and unlike JSON it can hold NaN and ±inf,
//! so that validation (not the parser) reports them with the key that holds them.

use crate::error::{Error, Result};
use std::fmt;

/// A dynamically typed value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Absent / `None`; an optional key holding it counts as not given.
    Null,
    /// A boolean.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A float (may be NaN or infinite: validation rejects those).
    Float(f64),
    /// A string.
    Str(String),
    /// A list.
    List(Vec<Value>),
    /// A table, in the order the keys were written.
    Map(Vec<(String, Value)>),
}

/// Checks, in one pass over the bytes, that no array of a TOML text holds more than
/// `limit` items and no array of tables (`[[name]]`) more than `limit` tables. Strings
/// (basic, literal and their multi-line forms) and comments are skipped, so brackets and
/// commas inside them count for nothing; a table header (`[name]` at the start of a line,
/// outside any value) opens no array. The text is not otherwise checked: the parser does
/// that. The error names the line and column of the first item past the limit.
pub fn toml_lists_within_limit(text: &str, limit: usize) -> std::result::Result<(), String> {
    enum Frame {
        /// An array: the items seen so far, and whether the next token starts an item.
        Array {
            items: usize,
            expect: bool,
        },
        Inline,
    }
    let b = text.as_bytes();
    let at = |i: usize| {
        let line = b[..i].iter().filter(|&&c| c == b'\n').count() + 1;
        let col = i - b[..i]
            .iter()
            .rposition(|&c| c == b'\n')
            .map_or(0, |p| p + 1)
            + 1;
        (line, col)
    };
    let too_long = |i: usize, what: &str| {
        let (line, col) = at(i);
        format!(
            "{what} of more than {limit} items (no list of a scenario is longer: one item per \
             agent, at most {limit} agents) at line {line} column {col}"
        )
    };
    let mut stack: Vec<Frame> = Vec::new();
    let mut headers: std::collections::HashMap<&[u8], usize> = std::collections::HashMap::new();
    let mut line_start = true;
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        match c {
            b'\n' => {
                line_start = stack.is_empty();
                i += 1;
                continue;
            }
            b' ' | b'\t' | b'\r' => {
                i += 1;
                continue;
            }
            b'#' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            _ => {}
        }
        if line_start && c == b'[' {
            // a table header: its name runs to the closing bracket(s) on this line
            let aot = b.get(i + 1) == Some(&b'[');
            let start = i + if aot { 2 } else { 1 };
            let mut j = start;
            while j < b.len() && b[j] != b']' && b[j] != b'\n' {
                if b[j] == b'"' || b[j] == b'\'' {
                    j = skip_toml_string(b, j);
                } else {
                    j += 1;
                }
            }
            if aot {
                let name = b[start..j.min(b.len())].trim_ascii();
                let n = headers.entry(name).or_insert(0);
                *n += 1;
                if *n > limit {
                    return Err(too_long(i, "an array of tables"));
                }
            }
            while j < b.len() && b[j] != b'\n' && b[j] != b'#' {
                j += 1;
            }
            i = j;
            continue;
        }
        line_start = false;
        // a token inside an array that follows its `[` or a comma starts an item
        if !matches!(c, b']' | b',')
            && let Some(Frame::Array { items, expect }) = stack.last_mut()
            && *expect
        {
            *expect = false;
            *items += 1;
            if *items > limit {
                return Err(too_long(i, "a list"));
            }
        }
        match c {
            b'"' | b'\'' => {
                i = skip_toml_string(b, i);
                continue;
            }
            b'[' => stack.push(Frame::Array {
                items: 0,
                expect: true,
            }),
            b'{' => stack.push(Frame::Inline),
            b']' | b'}' => {
                stack.pop();
                if stack.is_empty() {
                    line_start = false;
                }
            }
            b',' => {
                if let Some(Frame::Array { expect, .. }) = stack.last_mut() {
                    *expect = true;
                }
            }
            _ => {}
        }
        i += 1;
    }
    Ok(())
}

/// The index just past the TOML string that starts at `i` (a `"` or `'`; triple quotes
/// open a multi-line string; backslash escapes in basic strings only). An unterminated
/// string runs to the end of its line (or of the text, multi-line): the parser reports it.
fn skip_toml_string(b: &[u8], i: usize) -> usize {
    let q = b[i];
    let triple = b.len() >= i + 3 && b[i + 1] == q && b[i + 2] == q;
    let mut j = i + if triple { 3 } else { 1 };
    while j < b.len() {
        let c = b[j];
        if c == b'\\' && q == b'"' {
            j += 2;
            continue;
        }
        if !triple && c == b'\n' {
            return j;
        }
        if c == q {
            if !triple {
                return j + 1;
            }
            if b.len() >= j + 3 && b[j + 1] == q && b[j + 2] == q {
                // up to two quotes may end the content right before the closing three
                let mut k = j + 3;
                while k < b.len() && b[k] == q && k < j + 5 {
                    k += 1;
                }
                return k;
            }
        }
        j += 1;
    }
    b.len()
}

impl Value {
    /// Short name of the type, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Null => "null",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "string",
            Value::List(_) => "list",
            Value::Map(_) => "table",
        }
    }

    /// Compact rendering (truncated) for error messages.
    pub fn brief(&self) -> String {
        let s = self.to_string();
        if s.chars().count() > 80 {
            let cut: String = s.chars().take(77).collect();
            format!("{cut}...")
        } else {
            s
        }
    }

    /// Look a key up in a map (None for absent or non-maps).
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Map(items) => items.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// Parse TOML text. An array (or array of tables) of more items than any list of a
    /// scenario may hold is refused by `toml_lists_within_limit` before the text is
    /// parsed: the TOML parser reads the whole document first.
    pub fn from_toml_str(text: &str) -> Result<Value> {
        toml_lists_within_limit(text, super::limits::MAX_AGENTS).map_err(|message| {
            Error::Parse {
                format: "toml",
                message,
            }
        })?;
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::Parse {
            format: "toml",
            message: e.to_string().trim().to_string(),
        })?;
        Ok(Self::from_toml(&toml::Value::Table(table)))
    }

    fn from_toml(v: &toml::Value) -> Value {
        match v {
            toml::Value::String(s) => Value::Str(s.clone()),
            toml::Value::Integer(i) => Value::Int(*i),
            toml::Value::Float(f) => Value::Float(*f),
            toml::Value::Boolean(b) => Value::Bool(*b),
            toml::Value::Datetime(d) => Value::Str(d.to_string()),
            toml::Value::Array(a) => Value::List(a.iter().map(Self::from_toml).collect()),
            toml::Value::Table(t) => Value::Map(
                t.iter()
                    .map(|(k, v)| (k.clone(), Self::from_toml(v)))
                    .collect(),
            ),
        }
    }

    /// Parse JSON text. A leading byte-order mark is skipped (as the TOML parser does), and
    /// a key written twice in one object is an error naming it (as in TOML), not the last
    /// one silently winning.
    pub fn from_json_str(text: &str) -> Result<Value> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let v: JsonValue = serde_json::from_str(text).map_err(|e| Error::Parse {
            format: "json",
            message: e.to_string(),
        })?;
        Ok(v.0)
    }

    fn to_json(&self) -> serde_json::Value {
        match self {
            Value::Null => serde_json::Value::Null,
            Value::Bool(b) => serde_json::Value::Bool(*b),
            Value::Int(i) => serde_json::Value::from(*i),
            // Validated scenarios hold only finite floats.
            Value::Float(f) => serde_json::Number::from_f64(*f)
                .map(serde_json::Value::Number)
                .unwrap_or(serde_json::Value::Null),
            Value::Str(s) => serde_json::Value::String(s.clone()),
            Value::List(a) => serde_json::Value::Array(a.iter().map(Self::to_json).collect()),
            Value::Map(m) => {
                let mut o = serde_json::Map::new();
                for (k, v) in m {
                    o.insert(k.clone(), v.to_json());
                }
                serde_json::Value::Object(o)
            }
        }
    }

    /// JSON text (pretty-printed).
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(&self.to_json()).unwrap_or_default() + "\n"
    }

    fn to_toml(&self) -> Option<toml::Value> {
        Some(match self {
            Value::Null => return None,
            Value::Bool(b) => toml::Value::Boolean(*b),
            Value::Int(i) => toml::Value::Integer(*i),
            Value::Float(f) => toml::Value::Float(*f),
            Value::Str(s) => toml::Value::String(s.clone()),
            Value::List(a) => toml::Value::Array(a.iter().filter_map(Self::to_toml).collect()),
            Value::Map(m) => {
                let mut t = toml::Table::new();
                for (k, v) in m {
                    if let Some(v) = v.to_toml() {
                        t.insert(k.clone(), v);
                    }
                }
                toml::Value::Table(t)
            }
        })
    }

    /// TOML text (the value must be a table).
    pub fn to_toml_string(&self) -> String {
        match self.to_toml() {
            Some(toml::Value::Table(t)) => toml::to_string(&t).unwrap_or_default(),
            _ => String::new(),
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Null => write!(f, "None"),
            Value::Bool(b) => write!(f, "{}", if *b { "True" } else { "False" }),
            Value::Int(i) => write!(f, "{i}"),
            Value::Float(x) => {
                if x.is_nan() {
                    write!(f, "nan")
                } else if x.is_infinite() {
                    write!(f, "{}", if *x > 0.0 { "inf" } else { "-inf" })
                } else {
                    write!(f, "{x:?}")
                }
            }
            Value::Str(s) => write!(f, "{s:?}"),
            Value::List(a) => {
                write!(f, "[")?;
                for (i, v) in a.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    write!(f, "{v}")?;
                }
                write!(f, "]")
            }
            Value::Map(m) => {
                write!(f, "{{")?;
                for (i, (k, v)) in m.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    write!(f, "{k:?}: {v}")?;
                }
                write!(f, "}}")
            }
        }
    }
}

/// A [`Value`] read straight from JSON: objects keep the order their keys were written in,
/// and a repeated key is an error.
struct JsonValue(Value);

impl<'de> serde::Deserialize<'de> for JsonValue {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(JsonVisitor).map(JsonValue)
    }
}

struct JsonVisitor;

impl<'de> serde::de::Visitor<'de> for JsonVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_unit<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_bool<E>(self, b: bool) -> std::result::Result<Value, E> {
        Ok(Value::Bool(b))
    }
    fn visit_i64<E>(self, i: i64) -> std::result::Result<Value, E> {
        Ok(Value::Int(i))
    }
    fn visit_u64<E>(self, u: u64) -> std::result::Result<Value, E> {
        // integers past i64 are floats, as serde_json's own Number::as_i64 reads them
        Ok(i64::try_from(u).map_or(Value::Float(u as f64), Value::Int))
    }
    fn visit_f64<E>(self, f: f64) -> std::result::Result<Value, E> {
        Ok(Value::Float(f))
    }
    fn visit_str<E>(self, s: &str) -> std::result::Result<Value, E> {
        Ok(Value::Str(s.to_string()))
    }
    fn visit_string<E>(self, s: String) -> std::result::Result<Value, E> {
        Ok(Value::Str(s))
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Value, A::Error> {
        let mut v = Vec::new();
        while let Some(JsonValue(x)) = seq.next_element()? {
            // no list of a scenario is longer (one item per agent): an oversized one stops
            // the parse here instead of after the whole text is read and validated
            if v.len() == super::limits::MAX_AGENTS {
                return Err(serde::de::Error::custom(format!(
                    "a list of more than {} items (no list of a scenario is longer: one item \
                     per agent, at most {} agents)",
                    super::limits::MAX_AGENTS,
                    super::limits::MAX_AGENTS
                )));
            }
            v.push(x);
        }
        Ok(Value::List(v))
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut map: A,
    ) -> std::result::Result<Value, A::Error> {
        let mut items: Vec<(String, Value)> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        while let Some(k) = map.next_key::<String>()? {
            if !seen.insert(k.clone()) {
                return Err(serde::de::Error::custom(format!("duplicate key {k:?}")));
            }
            let JsonValue(v) = map.next_value()?;
            items.push((k, v));
        }
        Ok(Value::Map(items))
    }
}

#[cfg(test)]
mod tests {
    use super::toml_lists_within_limit as check;

    #[test]
    fn arrays_up_to_the_limit_pass_and_one_more_item_is_refused() {
        assert!(check("a = [1, 2, 3]", 3).is_ok());
        assert!(check("a = [1, 2, 3,]", 3).is_ok());
        assert!(check("a = [\n  1,\n  2,\n  3, # three\n]\n", 3).is_ok());
        let e = check("a = [1, 2, 3, 4]", 3).unwrap_err();
        assert!(
            e.contains("more than 3 items") && e.ends_with("line 1 column 15"),
            "{e}"
        );
        // nested: each array counts its own items
        assert!(check("s = [[1, 2], [3, 4], [5, 6]]", 3).is_ok());
        assert!(check("s = [[1, 2], [3, 4], [5, 6], [7, 8]]", 3).is_err());
        assert!(check("t = { s = [1, 2, 3, 4] }", 3).is_err());
        assert!(check("a = []\nb = [ ]", 0).is_ok());
    }

    #[test]
    fn strings_comments_and_headers_hold_no_items() {
        let ok = [
            "a = [\"x,y,z,w\", 'p,q,[r', \"\"\"m,\n[n],o\"\"\"]",
            "a = ['''1,2,3,4''', \"esc \\\" , , ,\"]",
            "# [1, 2, 3, 4, 5]\na = 1",
            "[formation]\n[formation.x]\n[[a]]\n[[a]]\n",
            "[\"a,b,c,d\"]\nx = 1",
        ];
        for t in ok {
            assert!(check(t, 3).is_ok(), "{t:?}: {:?}", check(t, 3));
        }
    }

    #[test]
    fn arrays_of_tables_count_their_tables() {
        let three = "[[f.shape]]\nx = 1\n".repeat(3);
        assert!(check(&three, 3).is_ok());
        let four = "[[f.shape]]\nx = 1\n".repeat(4);
        let e = check(&four, 3).unwrap_err();
        assert!(
            e.starts_with("an array of tables") && e.contains("line 7"),
            "{e}"
        );
    }
}
