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
/// `"text"`), and as a plain string when it is not valid TOML. Unknown keys are an error when
/// `P` denies unknown fields, which every node's parameters do.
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
        table.insert(key.to_owned(), parse_value(value.trim()));
    }
    P::deserialize(table).map_err(|e| anyhow::anyhow!("parameters: {e}"))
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
}
