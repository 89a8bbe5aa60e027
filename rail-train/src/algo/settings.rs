//! An algorithm's settings from a TOML file and `key=value` overrides, through serde.
//!
//! The run builds the algorithm's config from its shared settings
//! ([`crate::algo::Algorithm::base_config`]), serialises it, replaces the keys the user
//! named (dotted keys reach into nested tables: `priority.exponent`), and deserialises
//! the result, so every field of every config can be set without a flag per field. A key
//! the config does not have is refused with the list of those it has; a value of the
//! wrong type is refused by serde with the field's name. With no overrides the base
//! config is used as it is (no serde round trip at all).

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};
use std::path::Path;

/// Overrides by key (dotted for nested fields), applied in key order.
pub type Overrides = Map<String, Value>;

/// `base` with `overrides` laid over it; `algo` names the learner in errors.
pub fn overlay<C: Serialize + DeserializeOwned + Clone>(
    base: &C,
    overrides: &Overrides,
    algo: &str,
) -> Result<C, String> {
    if overrides.is_empty() {
        return Ok(base.clone());
    }
    let base_v = serde_json::to_value(base).map_err(|e| format!("{algo} config: {e}"))?;
    let mut v = base_v.clone();
    for (key, value) in overrides {
        set(&mut v, key, value, algo)?;
    }
    serde_json::from_value(v).map_err(|e| {
        // Name the setting that does not fit: the first one that fails on its own.
        for (key, value) in overrides {
            let mut one = base_v.clone();
            if set(&mut one, key, value, algo).is_ok() {
                if let Err(e) = serde_json::from_value::<C>(one) {
                    return format!("{algo} setting `{key}` = {value}: {e}");
                }
            }
        }
        format!("{algo} settings: {e}")
    })
}

/// Put `value` at the dotted `key` of `v`, which must exist.
fn set(v: &mut Value, key: &str, value: &Value, algo: &str) -> Result<(), String> {
    let mut slot = v;
    for part in key.split('.') {
        let Value::Object(m) = slot else {
            return Err(format!("{algo} setting `{key}`: `{part}` is not inside a table"));
        };
        let known: Vec<String> = m.keys().cloned().collect();
        slot = m.get_mut(part).ok_or_else(|| format!("unknown {algo} setting `{key}`; known: {}", known.join(", ")))?;
    }
    *slot = value.clone();
    Ok(())
}

/// One `key=value` override; the value is read as a TOML value (`3e-4`, `true`,
/// `[64, 64]`, `"text"`), and as a plain string when it is not one.
pub fn parse_set(kv: &str) -> Result<(String, Value), String> {
    let (k, v) = kv.split_once('=').ok_or_else(|| format!("`{kv}`: expected key=value"))?;
    let (k, v) = (k.trim(), v.trim());
    if k.is_empty() {
        return Err(format!("`{kv}`: empty key"));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {v}")) {
        Ok(mut t) => serde_json::to_value(t.remove("v")).map_err(|e| format!("`{kv}`: {e}"))?,
        Err(_) => Value::String(v.to_string()),
    };
    Ok((k.to_string(), value))
}

/// The overrides in a TOML file: its top-level keys (tables nest as dotted keys do).
pub fn read_toml(path: &Path) -> Result<Overrides, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let t: toml::Table = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Overrides::new();
    flatten("", &serde_json::to_value(t).map_err(|e| format!("{}: {e}", path.display()))?, &mut out);
    Ok(out)
}

/// A TOML table's leaves as dotted keys, so a file can set one field of a nested table
/// without restating the others.
fn flatten(prefix: &str, v: &Value, out: &mut Overrides) {
    match v {
        Value::Object(m) if !m.is_empty() => {
            for (k, v) in m {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, v, out);
            }
        }
        _ => {
            out.insert(prefix.to_string(), v.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    struct Inner {
        a: f32,
        b: bool,
    }

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    struct Cfg {
        lr: f32,
        hidden: Vec<usize>,
        inner: Inner,
        target: Option<f32>,
    }

    fn base() -> Cfg {
        Cfg { lr: 1e-3, hidden: vec![8], inner: Inner { a: 0.5, b: false }, target: None }
    }

    fn set(pairs: &[&str]) -> Overrides {
        pairs.iter().map(|p| parse_set(p).unwrap()).collect()
    }

    #[test]
    fn overrides_reach_every_field_and_nested_ones() {
        let c = overlay(&base(), &set(&["lr=3e-4", "hidden=[64, 64]", "inner.b=true", "target=-2.0"]), "x").unwrap();
        assert_eq!(c, Cfg { lr: 3e-4, hidden: vec![64, 64], inner: Inner { a: 0.5, b: true }, target: Some(-2.0) });
        assert_eq!(overlay(&base(), &Overrides::new(), "x").unwrap(), base());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_by_name() {
        let e = overlay(&base(), &set(&["lrr=1"]), "sac").unwrap_err();
        assert!(e.contains("unknown sac setting `lrr`") && e.contains("hidden, inner, lr, target"), "{e}");
        let e = overlay(&base(), &set(&["inner.c=1"]), "sac").unwrap_err();
        assert!(e.contains("`inner.c`") && e.contains("known: a, b"), "{e}");
        let e = overlay(&base(), &set(&["lr=fast"]), "sac").unwrap_err();
        assert!(e.contains("sac setting `lr` = \"fast\"") && e.contains("string"), "{e}");
        // Among several, the one that does not fit is named.
        let e = overlay(&base(), &set(&["hidden=[8]", "lr=fast"]), "sac").unwrap_err();
        assert!(e.contains("`lr`") && !e.contains("`hidden`"), "{e}");
        assert!(parse_set("lr").unwrap_err().contains("key=value"));
        assert_eq!(parse_set("name = abc").unwrap(), ("name".into(), Value::String("abc".into())));
    }

    #[test]
    fn a_toml_file_sets_nested_fields_alone() {
        let dir = std::env::temp_dir().join(format!("rail-settings-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.toml");
        std::fs::write(&p, "lr = 0.25\n[inner]\nb = true\n").unwrap();
        let o = read_toml(&p).unwrap();
        assert_eq!(o.keys().collect::<Vec<_>>(), ["inner.b", "lr"]);
        let c = overlay(&base(), &o, "x").unwrap();
        assert_eq!(c, Cfg { lr: 0.25, inner: Inner { a: 0.5, b: true }, ..base() });
        std::fs::write(&p, "lr = \n").unwrap();
        assert!(read_toml(&p).unwrap_err().contains("a.toml"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
