//! Numbers that JSON may hold as `null`: JSON has no NaN or infinity, so `serde_json` writes a
//! non-finite number as `null`; these read such a `null` back as NaN (`deserialize_with`), for
//! every report and document of the crate.

use serde::{Deserialize, Deserializer};

/// A number: `null` reads as NaN.
pub fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// An optional number (with `#[serde(default)]`): present and `null` reads as `Some(NaN)`.
pub fn some_f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    f64_or_nan(d).map(Some)
}

/// A list of numbers, each `null` read as NaN.
pub fn vec_f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v = Vec::<Option<f64>>::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

/// An array of exactly `N` numbers, each `null` read as NaN.
pub fn array_f64_or_nan<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<[f64; N], D::Error> {
    let v = vec_f64_or_nan(d)?;
    let n = v.len();
    v.try_into().map_err(|_| {
        serde::de::Error::invalid_length(n, &format!("an array of {N} numbers").as_str())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct Doc {
        #[serde(deserialize_with = "f64_or_nan")]
        x: f64,
        #[serde(default, deserialize_with = "some_f64_or_nan")]
        y: Option<f64>,
        #[serde(deserialize_with = "vec_f64_or_nan")]
        v: Vec<f64>,
        #[serde(deserialize_with = "array_f64_or_nan")]
        a: [f64; 2],
    }

    #[test]
    fn null_reads_as_nan_and_numbers_as_themselves() {
        let d: Doc =
            serde_json::from_str(r#"{"x": null, "v": [1.5, null], "a": [null, 2]}"#).unwrap();
        assert!(d.x.is_nan() && d.y.is_none());
        assert_eq!(d.v[0], 1.5);
        assert!(d.v[1].is_nan() && d.a[0].is_nan());
        assert_eq!(d.a[1], 2.0);
        let d: Doc = serde_json::from_str(r#"{"x": 3, "y": null, "v": [], "a": [0, 1]}"#).unwrap();
        assert_eq!(d.x, 3.0);
        assert!(d.y.unwrap().is_nan());
        // A serialised NaN round-trips as NaN.
        let text = serde_json::to_string(&f64::NAN).unwrap();
        assert_eq!(text, "null");
    }

    #[test]
    fn an_array_of_the_wrong_length_is_refused_naming_the_length() {
        let e = serde_json::from_str::<Doc>(r#"{"x": 1, "v": [], "a": [1, 2, 3]}"#)
            .err()
            .unwrap();
        assert!(e.to_string().contains("an array of 2 numbers"), "{e}");
    }
}
