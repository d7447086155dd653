//! Node parameters from `--param KEY=VALUE` flags, into a node's typed parameter struct.

use serde::de::DeserializeOwned;

/// A node's parameters: deserialized from `--param` flags, then checked before the node
/// touches the network, so a bad value fails at once with a message that names it.
pub trait NodeParams: DeserializeOwned {
    /// Checks values that deserialize but make no sense (a negative rate, …).
    fn validate(&self) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Parses `KEY=VALUE` pairs into `P`. A VALUE is read as TOML (`30`, `0.5`, `true`, `[1, 2]`,
/// `"text"`, `{ border = 5 }`), and as a plain string when it is not valid TOML. A dotted KEY
/// (`post.border=5`) sets a field of a nested table, merged with the table's other keys. Unknown
/// keys are an error when `P` denies unknown fields, which every node's parameters do.
pub fn parse_params<P: DeserializeOwned>(pairs: &[String]) -> anyhow::Result<P> {
    let mut table = toml::Table::new();
    for pair in pairs {
        let Some((key, value)) = pair.split_once('=') else {
            anyhow::bail!("--param '{pair}': expected KEY=VALUE");
        };
        let key = key.trim();
        if key.is_empty() {
            anyhow::bail!("--param '{pair}': empty key");
        }
        let path: Vec<&str> = key.split('.').map(str::trim).collect();
        if path.iter().any(|p| p.is_empty()) {
            anyhow::bail!("--param '{pair}': empty part in key '{key}'");
        }
        insert_at(&mut table, &path, parse_value(value.trim()))
            .map_err(|e| anyhow::anyhow!("--param '{pair}': {e}"))?;
    }
    P::deserialize(table).map_err(|e| anyhow::anyhow!("parameters: {e}"))
}

/// Sets `path` in `table` to `value`, merging tables on the way (a table given whole, then a
/// dotted key into it, keep both).
fn insert_at(table: &mut toml::Table, path: &[&str], value: toml::Value) -> Result<(), String> {
    let (first, rest) = path.split_first().expect("a key has at least one part");
    if rest.is_empty() {
        match (table.get_mut(*first), value) {
            (Some(toml::Value::Table(old)), toml::Value::Table(new)) => old.extend(new),
            (_, value) => {
                table.insert((*first).to_owned(), value);
            }
        }
        return Ok(());
    }
    let inner = table.entry((*first).to_owned()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    match inner {
        toml::Value::Table(t) => insert_at(t, rest, value),
        other => Err(format!("'{first}' is {}, not a table", other.type_str())),
    }
}

fn parse_value(text: &str) -> toml::Value {
    let doc = format!("v = {text}");
    doc.parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_owned()))
}

/// Renders a TOML value as a `--param` VALUE that [`parse_params`] reads back to the same value.
pub fn param_value(value: &toml::Value) -> String {
    value.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields, default)]
    struct P {
        rate_hz: f64,
        name: String,
        on: bool,
        list: Vec<i64>,
    }

    impl Default for P {
        fn default() -> Self {
            Self { rate_hz: 1.0, name: "x".into(), on: false, list: vec![] }
        }
    }

    #[test]
    fn values_parse_as_toml_or_text_and_unknown_keys_fail() {
        let p: P =
            parse_params(&["rate_hz=30.5".into(), "name=cam one".into(), "on=true".into(), "list=[1, 2]".into()])
                .unwrap();
        assert_eq!(p, P { rate_hz: 30.5, name: "cam one".into(), on: true, list: vec![1, 2] });
        assert_eq!(parse_params::<P>(&[]).unwrap(), P::default());
        let err = parse_params::<P>(&["rate=3".into()]).unwrap_err().to_string();
        assert!(err.contains("unknown field `rate`"), "{err}");
        assert!(parse_params::<P>(&["rate_hz".into()]).is_err());
        let v = toml::Value::String("a b".into());
        let p: P = parse_params(&[format!("name={}", param_value(&v))]).unwrap();
        assert_eq!(p.name, "a b");
    }

    #[derive(Debug, serde::Deserialize, PartialEq, Default)]
    #[serde(deny_unknown_fields, default)]
    struct Outer {
        rate_hz: f64,
        inner: P,
    }

    #[test]
    fn dotted_keys_set_nested_fields_and_merge_with_a_table_given_whole() {
        let o: Outer = parse_params(&["inner.rate_hz=2.5".into(), "inner.on=true".into()]).unwrap();
        assert_eq!(o.inner, P { rate_hz: 2.5, on: true, ..P::default() });
        let o: Outer = parse_params(&["inner={ name = \"y\" }".into(), "inner.on=true".into()]).unwrap();
        assert_eq!((o.inner.name.as_str(), o.inner.on), ("y", true));
        // A table as the launcher writes it reads back whole.
        let mut t = toml::Table::new();
        t.insert("list".into(), toml::Value::Array(vec![3.into()]));
        let o: Outer = parse_params(&[format!("inner={}", param_value(&toml::Value::Table(t)))]).unwrap();
        assert_eq!(o.inner.list, vec![3]);
        let err = parse_params::<Outer>(&["inner.rate=1".into()]).unwrap_err().to_string();
        assert!(err.contains("unknown field `rate`"), "{err}");
        let err = parse_params::<Outer>(&["rate_hz=1".into(), "rate_hz.x=2".into()]).unwrap_err().to_string();
        assert!(err.contains("'rate_hz' is integer, not a table"), "{err}");
        assert!(parse_params::<Outer>(&["inner..on=true".into()]).unwrap_err().to_string().contains("empty part"));
    }
}
