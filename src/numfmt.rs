//! Compact number text for messages with little room (a STATUSTEXT carries 50 characters)
//! and for error messages a person reads.
//!
//! Rust's `Display` writes every digit of a large float (`1e30` becomes 31 digits), which
//! pushes the reason out of a STATUSTEXT and buries it in a config error. Short values are
//! written as usual; long ones rounded to three significant digits, in exponent form when
//! very large or very small, so any value takes at most [`MAX_LEN`] characters.

use std::fmt::{Display, LowerExp};

/// The longest text [`compact`] returns (`-1.23e-300`).
pub const MAX_LEN: usize = 10;

/// `v` as text of at most [`MAX_LEN`] characters: as `Display` writes it in its own type
/// when that is short (`0.4`, `-123456.7`, `NaN`), otherwise rounded to three significant
/// digits (`0.3`, `3.4e12`, `1e-300`).
pub fn compact<T: Copy + Into<f64> + Display + LowerExp>(v: T) -> String {
    let plain = format!("{v}");
    let x: f64 = v.into();
    if plain.len() <= MAX_LEN || !x.is_finite() {
        return plain;
    }
    let rounded: f64 = format!("{x:.2e}").parse().unwrap_or(x);
    if (1e-4..1e6).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::{MAX_LEN, compact};

    #[test]
    fn short_values_read_as_usual_and_long_ones_rounded() {
        assert_eq!(compact(0.4_f32), "0.4");
        assert_eq!(compact(-123456.7_f32), "-123456.7");
        assert_eq!(compact(0.0_f64), "0");
        assert_eq!(compact(1000.0_f64), "1000");
        assert_eq!(compact(0.1_f64 + 0.2), "0.3");
        assert_eq!(compact(3.4e12_f32), "3.4e12");
        assert_eq!(compact(1e30_f64), "1e30");
        assert_eq!(compact(1e-300_f64), "1e-300");
        assert_eq!(compact(8.54858e-6_f64), "8.55e-6");
        assert_eq!(compact(-f32::MAX), "-3.4e38");
        assert_eq!(compact(f64::NAN), "NaN");
        assert_eq!(compact(f64::NEG_INFINITY), "-inf");
    }

    #[test]
    fn no_value_takes_more_than_max_len_characters() {
        let f32s = [
            f32::MAX,
            f32::MIN_POSITIVE,
            1.0e-45,
            0.000_123_456_79,
            999999.94,
        ];
        for v in f32s.iter().flat_map(|v| [*v, -*v]) {
            assert!(compact(v).len() <= MAX_LEN, "{v}: {}", compact(v));
        }
        let f64s = [
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            1.23456789e-300,
            0.1 + 0.2,
        ];
        for v in f64s.iter().flat_map(|v| [*v, -*v]) {
            assert!(compact(v).len() <= MAX_LEN, "{v}: {}", compact(v));
        }
    }
}
