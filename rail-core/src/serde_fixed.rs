//! serde forms for the configuration types (feature `serde`), without allocation:
//! const-generic arrays (serde's own impls stop at 32 elements and are not generic) and
//! `f32` values that read back bit for bit through a reader that parses via `f64`.

use core::fmt::{self, Write};
use core::marker::PhantomData;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::ser::{SerializeTuple, Serializer};
use serde::{Deserialize, Serialize};

/// Whether the shortest decimal text of `x` still reads back as `x` when a reader parses
/// it to `f64` and then rounds to `f32`, as serde_json and toml do. An exhaustive check
/// over every finite `f32` finds two values where that double rounding lands on the
/// neighbour (`±7.038531e-26`); the check stays general rather than listing them.
pub fn survives_f64(x: f32) -> bool {
    let mut text = Text { buf: [0; 32], len: 0 };
    if write!(text, "{x:e}").is_err() {
        return false;
    }
    let s = text.buf.get(..text.len).and_then(|b| core::str::from_utf8(b).ok()).unwrap_or("");
    s.parse::<f64>().is_ok_and(|d| (d as f32).to_bits() == x.to_bits())
}

/// A fixed text buffer for [`survives_f64`] (32 bytes hold any `f32` in exponent form).
struct Text {
    buf: [u8; 32],
    len: usize,
}

impl Write for Text {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let end = self.len + s.len();
        let dst = self.buf.get_mut(self.len..end).ok_or(fmt::Error)?;
        dst.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// Serialise an `f32` so that it reads back bit for bit: finite values the shortest
/// text would not survive ([`survives_f64`]) are written as their exact `f64`.
pub fn float<S: Serializer>(x: &f32, s: S) -> Result<S::Ok, S::Error> {
    if x.is_finite() && !survives_f64(*x) {
        s.serialize_f64(f64::from(*x))
    } else {
        s.serialize_f32(*x)
    }
}

/// Floats and (nested) arrays of floats, serialised with the lossless [`float`] form.
pub trait Floats {
    /// Serialise `self`.
    fn serialize_floats<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error>;
}

impl Floats for f32 {
    fn serialize_floats<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        float(self, s)
    }
}

impl<T: Floats, const M: usize> Floats for [T; M] {
    fn serialize_floats<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(M)?;
        for x in self {
            t.serialize_element(&AsFloats(x))?;
        }
        t.end()
    }
}

struct AsFloats<'a, T>(&'a T);

impl<T: Floats> Serialize for AsFloats<'_, T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize_floats(s)
    }
}

/// `#[serde(serialize_with)]` for an array of floats (or of arrays of floats).
pub fn floats<S: Serializer, T: Floats>(x: &T, s: S) -> Result<S::Ok, S::Error> {
    x.serialize_floats(s)
}

/// `#[serde(serialize_with)]` for an array of any length of serialisable values.
pub fn array<S: Serializer, T: Serialize, const K: usize>(a: &[T; K], s: S) -> Result<S::Ok, S::Error> {
    let mut t = s.serialize_tuple(K)?;
    for x in a {
        t.serialize_element(x)?;
    }
    t.end()
}

/// `#[serde(deserialize_with)]` for an array of exactly `K` values; a shorter or longer
/// sequence is an error that says how long it was and how long it must be.
pub fn de_array<'de, D, T, const K: usize>(d: D) -> Result<[T; K], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de> + Copy + Default,
{
    d.deserialize_tuple(K, ArrayVisitor::<T, K>(PhantomData))
}

/// [`de_array`] for an array of arrays (`[[T; M]; K]` with both lengths generic).
pub fn de_array2<'de, D, T, const M: usize, const K: usize>(d: D) -> Result<[[T; M]; K], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de> + Copy + Default,
{
    let rows: [Row<T, M>; K] = d.deserialize_tuple(K, ArrayVisitor::<Row<T, M>, K>(PhantomData))?;
    Ok(rows.map(|r| r.0))
}

/// One row of [`de_array2`].
#[derive(Clone, Copy)]
struct Row<T, const M: usize>([T; M]);

impl<T: Copy + Default, const M: usize> Default for Row<T, M> {
    fn default() -> Self {
        Self([T::default(); M])
    }
}

impl<'de, T: Deserialize<'de> + Copy + Default, const M: usize> Deserialize<'de> for Row<T, M> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        de_array(d).map(Row)
    }
}

struct ArrayVisitor<T, const K: usize>(PhantomData<T>);

impl<'de, T: Deserialize<'de> + Copy + Default, const K: usize> Visitor<'de> for ArrayVisitor<T, K> {
    type Value = [T; K];

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "an array of {K} elements")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[T; K], A::Error> {
        let mut out = [T::default(); K];
        for (i, slot) in out.iter_mut().enumerate() {
            *slot = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(i, &self))?;
        }
        let mut extra = 0;
        while seq.next_element::<de::IgnoredAny>()?.is_some() {
            extra += 1;
        }
        if extra > 0 {
            return Err(de::Error::invalid_length(K + extra, &self));
        }
        Ok(out)
    }
}

/// serde form of the Noisy-OR weights: a table keyed by [`Cue::name`](crate::Cue::name)
/// (`{ curvature = 0.3, ttc = 0.4, ood = 0.3 }`), so a file says which weight is which;
/// a missing cue keeps its default weight.
pub mod cue_weights {
    use crate::cue::Cue;
    use core::fmt;
    use serde::de::{self, MapAccess, Visitor};
    use serde::ser::SerializeStruct;
    use serde::{Deserializer, Serializer};

    const NAMES: [&str; 3] = [Cue::Curvature.name(), Cue::Ttc.name(), Cue::Ood.name()];

    /// Write the weights as a table.
    pub fn serialize<S: Serializer>(w: &[f32; 3], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_struct("Weights", 3)?;
        for (name, x) in NAMES.iter().zip(w) {
            t.serialize_field(name, &super::AsFloats(x))?;
        }
        t.end()
    }

    /// Read the table; missing cues take `crate::RailConfig`'s default weights.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 3], D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = [f32; 3];
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a table of weights `curvature`, `ttc`, `ood`")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<[f32; 3], A::Error> {
                let mut w = crate::config::DEFAULT_WEIGHTS;
                while let Some(key) = map.next_key::<Key>()? {
                    if let Some(slot) = w.get_mut(key.0) {
                        *slot = map.next_value()?;
                    }
                }
                Ok(w)
            }
        }
        d.deserialize_struct("Weights", &NAMES, V)
    }

    /// A cue's index, from its name.
    struct Key(usize);

    impl<'de> serde::Deserialize<'de> for Key {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct K;
            impl Visitor<'_> for K {
                type Value = Key;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a cue name")
                }
                fn visit_str<E: de::Error>(self, v: &str) -> Result<Key, E> {
                    NAMES.iter().position(|n| *n == v).map(Key).ok_or_else(|| E::unknown_field(v, &NAMES))
                }
            }
            d.deserialize_identifier(K)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_double_rounding_values_are_caught() {
        assert!(survives_f64(0.1));
        assert!(survives_f64(f32::MAX));
        assert!(survives_f64(f32::from_bits(1)));
        assert!(!survives_f64(f32::from_bits(0x15ae_43fd)));
        assert!(!survives_f64(f32::from_bits(0x95ae_43fd)));
    }
}
