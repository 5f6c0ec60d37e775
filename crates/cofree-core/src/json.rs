//! Serde helpers for the logged records.
//!
//! JSON has no NaN or infinity: `serde_json` writes a non-finite `f64` as `null`, which a
//! plain `f64` field then refuses to read back. The fields of the records that may hold one
//! (a clearance not measured this cycle, a time to contact that never comes) read `null`
//! back as NaN with [`f64_or_nan`], so a logged record always decodes into its type.

use serde::{Deserialize, Deserializer};

/// Deserializes a number, or `null` (a non-finite value as `serde_json` writes it) as NaN.
pub fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Deserialize)]
    struct R {
        #[serde(deserialize_with = "super::f64_or_nan")]
        x: f64,
    }

    #[test]
    fn null_reads_as_nan_and_numbers_as_themselves() {
        let r: R = serde_json::from_str(r#"{"x": null}"#).unwrap();
        assert!(r.x.is_nan());
        let r: R = serde_json::from_str(r#"{"x": -2.5}"#).unwrap();
        assert_eq!(r.x, -2.5);
        assert!(serde_json::from_str::<R>(r#"{"x": "a"}"#).is_err());
    }
}
