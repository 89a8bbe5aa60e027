//! Lossless text forms of `f32`, including the non-finite values JSON cannot hold.
//!
//! Finite values are written in Rust's shortest round-trip form (`0.1`, `-0.0`, `1e-8`),
//! so they read back bit for bit. NaN, `+inf` and `-inf` are written as the strings
//! `"NaN"`, `"inf"` and `"-inf"` in JSON and as the bare words in CSV. A NaN's sign and
//! payload are not kept: every NaN reads back as the canonical quiet NaN, and replay
//! compares NaNs as a class.

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// An `f32` that serialises losslessly to JSON (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct F32(pub f32);

impl Serialize for F32 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let x = self.0;
        if x.is_finite() {
            ser_f32(&x, s)
        } else {
            s.serialize_str(non_finite_name(x))
        }
    }
}

/// The shortest text of `x` reads back as `x` when parsed straight to `f32`, but
/// serde_json and toml parse it to `f64` first and then round to `f32`. An exhaustive
/// check over every finite `f32` found exactly two values where that double rounding
/// lands on the neighbour, `±7.038531e-26` (bits `0x15ae43fd`, `0x95ae43fd`); they are
/// written as the exact `f64` of `x` instead (more digits, same value), which rounds
/// back exactly. The check stays general rather than listing them.
pub fn survives_f64(x: f32) -> bool {
    format!("{x}").parse::<f64>().is_ok_and(|d| (d as f32).to_bits() == x.to_bits())
}

/// Serialise a finite `f32` so that a reader going through `f64` gets it back bit for
/// bit (see [`survives_f64`]); for `#[serde(serialize_with)]`.
pub fn ser_f32<S: Serializer>(x: &f32, s: S) -> Result<S::Ok, S::Error> {
    if !x.is_finite() || survives_f64(*x) {
        s.serialize_f32(*x)
    } else {
        s.serialize_f64(f64::from(*x))
    }
}

/// [`ser_f32`] for an optional value.
pub fn ser_opt_f32<S: Serializer>(x: &Option<f32>, s: S) -> Result<S::Ok, S::Error> {
    match x {
        Some(v) => s.serialize_some(&F32(*v)),
        None => s.serialize_none(),
    }
}

/// [`ser_f32`] for an optional triple.
pub fn ser_opt_f32x3<S: Serializer>(x: &Option<[f32; 3]>, s: S) -> Result<S::Ok, S::Error> {
    match x {
        Some(v) => s.serialize_some(&v.map(F32)),
        None => s.serialize_none(),
    }
}

/// [`ser_f32`] for a sequence.
pub fn ser_f32_seq<S: Serializer>(x: &[f32], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(x.iter().map(|v| F32(*v)))
}

/// [`ser_f32`] for a sequence of sequences.
pub fn ser_f32_seq2<S: Serializer>(x: &[Vec<f32>], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(x.iter().map(|r| r.iter().map(|v| F32(*v)).collect::<Vec<_>>()))
}

/// The text of a non-finite value (`x` must be non-finite).
pub(crate) fn non_finite_name(x: f32) -> &'static str {
    if x.is_nan() {
        "NaN"
    } else if x > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

/// Shortest round-trip text of any `f32` (`NaN`, `inf`, `-inf` for the non-finite ones).
pub fn format_f32(x: f32) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        non_finite_name(x).to_string()
    }
}

/// Parse what [`format_f32`] writes (and any decimal Rust's parser accepts), rounding
/// the decimal straight to `f32`.
pub fn parse_f32(s: &str) -> Option<f32> {
    match s.trim() {
        "NaN" | "nan" => Some(f32::NAN),
        t => t.parse::<f32>().ok(),
    }
}

struct F32Visitor;

impl<'de> Visitor<'de> for F32Visitor {
    type Value = F32;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a number or one of \"NaN\", \"inf\", \"-inf\"")
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<F32, E> {
        Ok(F32(v as f32))
    }
    fn visit_f32<E: de::Error>(self, v: f32) -> Result<F32, E> {
        Ok(F32(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<F32, E> {
        Ok(F32(v as f32))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<F32, E> {
        Ok(F32(v as f32))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<F32, E> {
        match v {
            "NaN" => Ok(F32(f32::NAN)),
            "inf" => Ok(F32(f32::INFINITY)),
            "-inf" => Ok(F32(f32::NEG_INFINITY)),
            _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
        }
    }
}

impl<'de> Deserialize<'de> for F32 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<F32, D::Error> {
        d.deserialize_any(F32Visitor)
    }
}

/// Same value, with every NaN equal to every other NaN and `0.0 != -0.0`.
#[inline]
pub fn same_bits(a: f32, b: f32) -> bool {
    (a.is_nan() && b.is_nan()) || a.to_bits() == b.to_bits()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_forms() {
        assert_eq!(format_f32(0.1), "0.1");
        assert_eq!(format_f32(-0.0), "-0");
        assert_eq!(format_f32(f32::NAN), "NaN");
        assert_eq!(format_f32(f32::NEG_INFINITY), "-inf");
        assert_eq!(parse_f32("-inf"), Some(f32::NEG_INFINITY));
        assert!(parse_f32("NaN").unwrap().is_nan());
        assert_eq!(parse_f32("x"), None);
    }

    /// Every `f32` bit pattern survives the JSON writer and reader bit for bit (NaN as
    /// a class), and counts the values whose shortest text double-rounds through `f64`
    /// (so [`ser_f32`] writes them long). Roughly half an hour on one core:
    /// `cargo test --release -p rail-std --lib exhaustive -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn exhaustive_json_round_trip() {
        let (mut bad, mut long) = (0u64, 0u64);
        for bits in 0..=u32::MAX {
            if bits % (1 << 28) == 0 {
                eprintln!("at {bits:#010x}: {long} written long, {bad} bad");
            }
            let x = f32::from_bits(bits);
            long += u64::from(x.is_finite() && !survives_f64(x));
            let s = serde_json::to_string(&F32(x)).unwrap();
            let back = serde_json::from_str::<F32>(&s).unwrap().0;
            if !same_bits(x, back) {
                bad += 1;
                eprintln!("{bits:#010x} {x:e} -> {s} -> {back:e}");
            }
        }
        eprintln!("{long} values written long");
        assert_eq!(bad, 0);
    }

    #[test]
    fn values_that_double_round_through_f64_still_round_trip() {
        let x = f32::from_bits(0x15ae_43fd);
        assert!(!survives_f64(x), "the known double-rounding case");
        let s = serde_json::to_string(&F32(x)).unwrap();
        assert_eq!(serde_json::from_str::<F32>(&s).unwrap().0.to_bits(), 0x15ae_43fd, "{s}");
        #[derive(serde::Serialize, serde::Deserialize)]
        struct T {
            #[serde(serialize_with = "ser_f32")]
            v: f32,
        }
        let t = toml::to_string(&T { v: x }).unwrap();
        assert_eq!(toml::from_str::<T>(&t).unwrap().v.to_bits(), 0x15ae_43fd, "{t}");
        // Ordinary values keep their short form.
        assert_eq!(serde_json::to_string(&F32(0.1)).unwrap(), "0.1");
    }

    #[test]
    fn json_round_trip_is_bit_exact() {
        // A deterministic sweep over bit patterns, non-finite ones included.
        let mut x: u32 = 0x1234_5678;
        for _ in 0..200_000 {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let v = f32::from_bits(x);
            let s = serde_json::to_string(&F32(v)).unwrap();
            let back: F32 = serde_json::from_str(&s).unwrap();
            assert!(same_bits(v, back.0), "{v:e} -> {s} -> {:e}", back.0);
            assert!(same_bits(v, parse_f32(&format_f32(v)).unwrap()));
        }
        for v in [0.0, -0.0, f32::MIN_POSITIVE, f32::MAX, f32::MIN, 1e-45, f32::INFINITY] {
            let s = serde_json::to_string(&F32(v)).unwrap();
            assert!(same_bits(v, serde_json::from_str::<F32>(&s).unwrap().0), "{s}");
        }
    }
}
