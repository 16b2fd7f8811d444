//! How report numbers are serialised so that every value reads back.
//!
//! JSON has no infinity or NaN (serde_json writes them as `null`, which
//! then reads back as "no value" or not at all). Every floating-point
//! field of a report that may be non-finite (`alpha_pT` is infinite when
//! an action's pool holds fewer than `p T` transitions, and so is the
//! margin `2 C alpha_pT`) is written through this module: a finite number
//! as a JSON number (bit for bit, with serde_json's `float_roundtrip`), and
//! a non-finite one as one of the strings `"Infinity"`, `"-Infinity"` and
//! `"NaN"` (the spellings of JavaScript and of Python's `float()`). `null`
//! stays the encoding of an absent `Option`. Readers accept exactly these
//! forms, so a file holds the same value as the report that wrote it.
//!
//! Use it with `#[serde(with = "crate::float_encoding")]` on an `f64`,
//! `#[serde(default, with = "crate::float_encoding::option")]` on an
//! `Option<f64>` and `#[serde(with = "crate::float_encoding::vec")]` on a
//! `Vec<f64>`.

use serde::de::{self, Deserializer, Visitor};
use serde::ser::{SerializeSeq, Serializer};
use serde::{Deserialize, Serialize};

/// The string written for positive infinity.
pub const INFINITY: &str = "Infinity";
/// The string written for negative infinity.
pub const NEG_INFINITY: &str = "-Infinity";
/// The string written for NaN.
pub const NAN: &str = "NaN";

/// Serialise one `f64`: a number when finite, else its string.
pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else if v.is_nan() {
        s.serialize_str(NAN)
    } else if *v > 0.0 {
        s.serialize_str(INFINITY)
    } else {
        s.serialize_str(NEG_INFINITY)
    }
}

/// Read one `f64` written by [`serialize`].
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    d.deserialize_any(FloatVisitor)
}

struct FloatVisitor;

impl<'de> Visitor<'de> for FloatVisitor {
    type Value = f64;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "a number, or \"{INFINITY}\", \"{NEG_INFINITY}\" or \"{NAN}\""
        )
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
        Ok(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
        match v {
            INFINITY => Ok(f64::INFINITY),
            NEG_INFINITY => Ok(f64::NEG_INFINITY),
            NAN => Ok(f64::NAN),
            _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
        }
    }
}

/// A float through [`serialize`] and [`deserialize`], for containers.
#[derive(Serialize, Deserialize)]
#[serde(transparent)]
struct Encoded(#[serde(with = "self")] f64);

/// `Option<f64>`: `None` as `null`, a value as [`serialize`] writes it.
pub mod option {
    use super::*;

    /// Write `None` as `null`, a value as the module's `serialize` does.
    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => s.serialize_some(&Encoded(*x)),
            None => s.serialize_none(),
        }
    }

    /// Read what [`serialize`] writes.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Ok(Option::<Encoded>::deserialize(d)?.map(|e| e.0))
    }
}

/// `Vec<f64>`: each element as [`serialize`] writes it.
pub mod vec {
    use super::*;

    /// Write each element as the module's `serialize` does.
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(v.len()))?;
        for x in v {
            seq.serialize_element(&Encoded(*x))?;
        }
        seq.end()
    }

    /// Read what [`serialize`] writes.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Encoded>::deserialize(d)?
            .into_iter()
            .map(|e| e.0)
            .collect())
    }
}

/// An `f64` that files written before this encoding existed held as `null`
/// when it was infinite (the margin `2 C alpha_pT`, which is never NaN or
/// negative): `null` reads as positive infinity, anything else as
/// [`deserialize`] reads it. Written as [`serialize`] writes it.
pub mod null_is_infinity {
    use super::*;

    pub use super::serialize;

    /// Read `null` as positive infinity, anything else as the module's
    /// `deserialize` does.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<Encoded>::deserialize(d)?.map_or(f64::INFINITY, |e| e.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Serialize, Deserialize)]
    struct Numbers {
        #[serde(with = "crate::float_encoding")]
        x: f64,
        #[serde(default, with = "crate::float_encoding::option")]
        y: Option<f64>,
        #[serde(with = "crate::float_encoding::vec")]
        z: Vec<f64>,
    }

    #[test]
    fn non_finite_values_are_strings_and_read_back() {
        let n = Numbers {
            x: f64::INFINITY,
            y: Some(f64::NEG_INFINITY),
            z: vec![f64::NAN, 1.5, -0.0, f64::MIN_POSITIVE],
        };
        let text = serde_json::to_string(&n).unwrap();
        assert_eq!(
            text,
            r#"{"x":"Infinity","y":"-Infinity","z":["NaN",1.5,-0.0,2.2250738585072014e-308]}"#
        );
        let back: Numbers = serde_json::from_str(&text).unwrap();
        assert_eq!(back.x, f64::INFINITY);
        assert_eq!(back.y, Some(f64::NEG_INFINITY));
        assert!(back.z[0].is_nan());
        assert_eq!(back.z[1..], n.z[1..]);
        assert!(back.z[2].is_sign_negative());
        let absent: Numbers = serde_json::from_str(r#"{"x":1,"z":[]}"#).unwrap();
        assert_eq!((absent.x, absent.y), (1.0, None));
        let err = serde_json::from_str::<Numbers>(r#"{"x":"inf","z":[]}"#).unwrap_err();
        assert!(err.to_string().contains("\"Infinity\""), "{err}");
        assert!(serde_json::from_str::<Numbers>(r#"{"x":null,"z":[]}"#).is_err());
    }
}
