//! Human-readable rendering of decoded messages: YAML-like, as `ros2 topic echo` prints them,
//! with long arrays (image pixels) summarized rather than dumped.

use serde_json::Value;

/// Arrays longer than this are summarized.
pub const MAX_ARRAY: usize = 16;

/// Replaces every array longer than [`MAX_ARRAY`] with a one-line summary; an image's pixels
/// are summarized in their own units (depth in metres, with the count of missing pixels).
pub fn summarize(value: Value) -> Value {
    match value {
        Value::Object(mut map) if map.contains_key("encoding") && map.contains_key("step") => {
            let encoding = map.get("encoding").and_then(Value::as_str).unwrap_or_default().to_owned();
            if let Some(Value::Array(data)) = map.get("data") {
                let bytes: Vec<u8> = data.iter().filter_map(Value::as_u64).map(|b| b as u8).collect();
                map.insert("data".into(), Value::String(image_summary(&encoding, &bytes)));
            }
            Value::Object(map.into_iter().map(|(k, v)| (k, summarize(v))).collect())
        }
        Value::Array(items) if items.len() > MAX_ARRAY => Value::String(summary(&items)),
        Value::Array(items) => Value::Array(items.into_iter().map(summarize).collect()),
        Value::Object(map) => Value::Object(map.into_iter().map(|(k, v)| (k, summarize(v))).collect()),
        other => other,
    }
}

/// A one-line account of an image's pixels.
pub fn image_summary(encoding: &str, data: &[u8]) -> String {
    let depth: Option<Vec<f32>> = match encoding {
        "32FC1" => Some(data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
        "16UC1" => Some(data.chunks_exact(2).map(|b| f32::from(u16::from_le_bytes([b[0], b[1]])) / 1000.0).collect()),
        _ => None,
    };
    match depth {
        Some(d) => {
            let valid: Vec<f32> = d.iter().copied().filter(|v| v.is_finite() && *v > 0.0).collect();
            let missing = d.len() - valid.len();
            if valid.is_empty() {
                format!("<{} bytes, {} px, all depth missing>", data.len(), d.len())
            } else {
                let min = valid.iter().copied().fold(f32::INFINITY, f32::min);
                let max = valid.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                format!("<{} bytes, {} px, depth {min:.3}..{max:.3} m, {missing} missing>", data.len(), d.len())
            }
        }
        None => {
            let mean = data.iter().map(|&b| f64::from(b)).sum::<f64>() / data.len().max(1) as f64;
            format!("<{} bytes, mean byte {mean:.1}>", data.len())
        }
    }
}

fn summary(items: &[Value]) -> String {
    let numbers: Vec<f64> = items.iter().filter_map(Value::as_f64).collect();
    if numbers.len() == items.len() {
        let min = numbers.iter().copied().fold(f64::INFINITY, f64::min);
        let max = numbers.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mean = numbers.iter().sum::<f64>() / numbers.len() as f64;
        format!("<{} values: min {min}, max {max}, mean {mean:.3}>", items.len())
    } else {
        format!("<{} items>", items.len())
    }
}

/// Renders a value as YAML-like text.
pub fn to_yaml(value: &Value) -> String {
    let mut out = String::new();
    write_value(&mut out, value, 0, false);
    out
}

fn scalar(value: &Value) -> Option<String> {
    match value {
        Value::Null => Some("null".into()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(n.to_string()),
        Value::String(s) if s.is_empty() || s.contains([':', '#', '\n']) || s.starts_with(['<', '[', '{', ' ']) => {
            Some(if s.starts_with('<') { s.clone() } else { format!("'{}'", s.replace('\'', "''")) })
        }
        Value::String(s) => Some(s.clone()),
        Value::Array(items) if items.is_empty() => Some("[]".into()),
        Value::Array(items) if items.iter().all(|v| !v.is_object() && !v.is_array()) => {
            Some(format!("[{}]", items.iter().filter_map(scalar).collect::<Vec<_>>().join(", ")))
        }
        Value::Object(map) if map.is_empty() => Some("{}".into()),
        _ => None,
    }
}

fn write_value(out: &mut String, value: &Value, indent: usize, in_list: bool) {
    let pad = "  ".repeat(indent);
    match value {
        Value::Object(map) => {
            for (i, (key, v)) in map.iter().enumerate() {
                // The first key of a list item follows its "- " on the same line.
                let lead = if in_list && i == 0 { String::new() } else { pad.clone() };
                match scalar(v) {
                    Some(s) => out.push_str(&format!("{lead}{key}: {s}\n")),
                    None => {
                        out.push_str(&format!("{lead}{key}:\n"));
                        write_value(out, v, indent + 1, false);
                    }
                }
            }
        }
        Value::Array(items) => {
            for item in items {
                match scalar(item) {
                    Some(s) => out.push_str(&format!("{pad}- {s}\n")),
                    None => {
                        out.push_str(&format!("{pad}- "));
                        write_value(out, item, indent + 1, true);
                    }
                }
            }
        }
        other => out.push_str(&format!("{pad}{}\n", scalar(other).unwrap_or_default())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn images_are_summarized_and_nesting_is_readable() {
        let msg = json!({
            "header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "cam"},
            "data": (0..300).map(|i| i % 256).collect::<Vec<_>>(),
            "points": [{"positions": [1.0, 2.0]}, {"positions": [3.0]}],
            "encoding": "rgb8",
        });
        let text = to_yaml(&summarize(msg));
        assert!(text.contains("data: <300 values: min 0, max 255"), "{text}");
        assert!(text.contains("header:\n  stamp:\n    sec: 1\n    nanosec: 2\n  frame_id: cam\n"), "{text}");
        assert!(text.contains("points:\n  - positions: [1.0, 2.0]\n  - positions: [3.0]\n"), "{text}");
        assert!(!text.contains("299"), "pixels dumped: {text}");
    }

    #[test]
    fn depth_images_are_summarized_in_metres() {
        let mut data = Vec::new();
        for d in [0.5f32, 0.0, f32::NAN, 1.25] {
            data.extend(d.to_le_bytes());
        }
        let msg = json!({"height": 2, "width": 2, "encoding": "32FC1", "is_bigendian": 0, "step": 8, "data": data});
        let text = to_yaml(&summarize(msg));
        assert!(text.contains("data: <16 bytes, 4 px, depth 0.500..1.250 m, 2 missing>"), "{text}");
        assert!(text.starts_with("height: 2\n"), "field order lost: {text}");
    }
}
