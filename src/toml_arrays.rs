//! A TOML array longer than the fixed-size array it fills (`[f64; 3]`) is cut to its first
//! values by serde without a word: `bandwidth_rad_s = [10, 10, 2, 7]` would fly with the
//! `7` dropped. [`dropped_values`] finds such an array by comparing the input with what was
//! made of it, so that every reader of a file (the configuration, a sweep family) refuses it
//! by the same rule.

use serde::Serialize;

/// An array of the input that was cut when it was read.
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    /// The dotted key (`observer.bandwidth_rad_s`; an element of an array of tables as
    /// `vehicle.rotor[2].position_m`).
    pub key: String,
    /// How many values the key holds.
    pub kept: usize,
    /// The array as given.
    pub given: toml::value::Array,
}

impl Dropped {
    /// What the key expects, for an error message.
    pub fn expected(&self) -> String {
        format!("an array of {} values", self.kept)
    }

    /// What was given, for an error message.
    pub fn got(&self) -> String {
        format!(
            "{} values {}",
            self.given.len(),
            toml::Value::Array(self.given.clone())
        )
    }
}

/// The first array of the TOML `input` that `parsed` (what was read from it) holds fewer
/// values of; `None` when nothing was dropped or the input is not a TOML table.
pub fn dropped_values(input: &str, parsed: &impl Serialize) -> Option<Dropped> {
    let input = toml::from_str::<toml::Table>(input).ok()?;
    let parsed = toml::Value::try_from(parsed).ok()?;
    walk("", &toml::Value::Table(input), &parsed)
}

fn walk(key: &str, input: &toml::Value, parsed: &toml::Value) -> Option<Dropped> {
    match (input, parsed) {
        (toml::Value::Table(a), toml::Value::Table(b)) => a.iter().find_map(|(k, v)| {
            let key = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            b.get(k).and_then(|p| walk(&key, v, p))
        }),
        (toml::Value::Array(a), toml::Value::Array(b)) if b.len() < a.len() => Some(Dropped {
            key: key.to_string(),
            kept: b.len(),
            given: a.clone(),
        }),
        (toml::Value::Array(a), toml::Value::Array(b)) => a
            .iter()
            .zip(b)
            .enumerate()
            .find_map(|(i, (x, y))| walk(&format!("{key}[{i}]"), x, y)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, serde::Deserialize)]
    struct Shape {
        fixed: [f64; 3],
        free: Vec<f64>,
        inner: Inner,
    }

    #[derive(Serialize, serde::Deserialize)]
    struct Inner {
        pair: [[u32; 2]; 2],
    }

    fn check(text: &str) -> Option<Dropped> {
        let parsed: Shape = toml::from_str(text).expect("serde reads it");
        dropped_values(text, &parsed)
    }

    #[test]
    fn a_cut_array_is_named_and_a_free_one_is_not() {
        let whole = "fixed = [1, 2, 3]\nfree = [1, 2, 3, 4]\n[inner]\npair = [[1, 2], [3, 4]]\n";
        assert_eq!(check(whole), None);
        let cut = check("fixed = [1, 2, 3, 4]\nfree = []\n[inner]\npair = [[1, 2], [3, 4]]\n")
            .expect("the fourth value was dropped");
        assert_eq!(
            (cut.key.as_str(), cut.kept, cut.given.len()),
            ("fixed", 3, 4)
        );
        assert_eq!(cut.got(), "4 values [1, 2, 3, 4]");
        let nested = check("fixed = [1, 2, 3]\nfree = []\n[inner]\npair = [[1, 2], [3, 4, 5]]\n")
            .expect("the inner pair lost its 5");
        assert_eq!((nested.key.as_str(), nested.kept), ("inner.pair[1]", 2));
        let outer =
            check("fixed = [1, 2, 3]\nfree = []\n[inner]\npair = [[1, 2], [3, 4], [5, 6]]\n")
                .expect("the third pair was dropped");
        assert_eq!(outer.expected(), "an array of 2 values");
    }
}
