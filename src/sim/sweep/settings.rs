//! `--set KEY=VALUE` on the daemon's configuration and `--family-set` on a family: one dotted
//! TOML key replaced by a TOML value, then the whole checked as a file would be.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// `value` as TOML (`0.4`, `[0.0, 0.4]`, `"fast"`), or as a string when it is not TOML
/// (`highres_imu`).
fn parse_value(value: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()))
}

/// Whether `new` can replace `old`: the same TOML kind (a number for a number, an array for
/// an array, …), so a wrong type is named at the key the user typed, not at a line of the
/// re-serialised file.
fn same_kind(old: &toml::Value, new: &toml::Value) -> bool {
    use toml::Value::{Float, Integer};
    matches!((old, new), (Integer(_) | Float(_), Integer(_) | Float(_)))
        || std::mem::discriminant(old) == std::mem::discriminant(new)
}

fn kind_of(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::Integer(_) | toml::Value::Float(_) => "a number",
        toml::Value::String(_) => "a string",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
        toml::Value::Datetime(_) => "a date",
    }
}

/// A new value that does not fit its key's shape, though of its kind (an array of two for a
/// key of three numbers), said at the key with the shape: `message` is the reader's.
fn misfit(key: &str, old: &toml::Value, new: &toml::Value, message: &str) -> anyhow::Error {
    match (old, new) {
        (toml::Value::Array(a), toml::Value::Array(b))
            if a.len() != b.len() && message.starts_with("invalid length") =>
        {
            anyhow::anyhow!(
                "`{key}`: expected an array of {} values like its present value {old}, got {} values {new}",
                a.len(),
                b.len()
            )
        }
        _ => anyhow::anyhow!(
            "`{key}`: expected {} like its present value {old}, got {new}: {message}",
            kind_of(old)
        ),
    }
}

/// Replaces one key of `table`; the key must exist already, so a typo is an error. Returns
/// the key, the value it held and the new one.
fn set_one(
    table: &mut toml::Table,
    assignment: &str,
    what: &str,
) -> anyhow::Result<(String, toml::Value, toml::Value)> {
    let (key, value) = assignment.split_once('=').ok_or_else(|| {
        anyhow::anyhow!("`{assignment}`: expected KEY=VALUE, e.g. servos.max_joint_accel_rad_s2=10")
    })?;
    let key = key.trim();
    let mut parts = key.split('.').peekable();
    let mut here = table;
    while let Some(part) = parts.next() {
        let unknown = || anyhow::anyhow!("`{key}`: {what} has no key `{part}` there");
        if parts.peek().is_none() {
            let slot = here.get_mut(part).ok_or_else(unknown)?;
            let new = parse_value(value.trim());
            anyhow::ensure!(
                same_kind(slot, &new),
                "`{key}`: expected {} like its present value {slot}, got {new}",
                kind_of(slot)
            );
            let old = std::mem::replace(slot, new.clone());
            return Ok((key.to_string(), old, new));
        }
        here = here
            .get_mut(part)
            .and_then(toml::Value::as_table_mut)
            .ok_or_else(unknown)?;
    }
    anyhow::bail!("`{assignment}`: empty key")
}

/// `base` with every assignment applied, read back through `parse` (which checks it).
pub fn apply<T: Serialize + DeserializeOwned>(
    base: &T,
    assignments: &[String],
    what: &str,
    parse: impl Fn(&str, &str) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let text = toml::to_string(base)?;
    if assignments.is_empty() {
        return parse(&text, what);
    }
    let mut table: toml::Table = toml::from_str(&text)?;
    for a in assignments {
        let (key, old, new) = set_one(&mut table, a, what)?;
        // Read back at once, so that a value the reader cannot take is named at this key,
        // not at a line of the re-serialised text.
        if let Err(e) = toml::Value::Table(table.clone()).try_into::<T>() {
            return Err(misfit(&key, &old, &new, e.message()));
        }
    }
    // The parser names its input ("family …", "configuration file …"): here the changes.
    let origin = format!("with {}", assignments.join(", "));
    parse(&toml::to_string(&table)?, &origin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::sim::sweep::family::Family;

    fn config(sets: &[&str]) -> anyhow::Result<Config> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        apply(&Config::default(), &sets, "the configuration", |t, o| {
            Ok(Config::from_toml_str(t, o)?)
        })
    }

    #[test]
    fn sets_keys_and_rejects_typos() {
        let c = config(&[
            "servos.max_joint_accel_rad_s2 = 10",
            "solver.w1=[2.0, 2.0, 2.0]",
        ])
        .unwrap();
        assert_eq!(c.servos.max_joint_accel_rad_s2, 10.0);
        assert_eq!(c.solver.w1, [2.0; 3]);
        assert_eq!(config(&[]).unwrap(), Config::default());
        let err = |sets: &[&str]| config(sets).unwrap_err().to_string();
        assert!(err(&["servos.max_joint_accel = 10"]).contains("no key `max_joint_accel`"));
        assert!(err(&["servo.x = 1"]).contains("no key `servo`"));
        assert!(err(&["servos.max_joint_accel_rad_s2"]).contains("KEY=VALUE"));
        // Checked as a file is: a value out of range names the key.
        let bad = err(&["servos.max_joint_accel_rad_s2 = -1"]);
        assert!(bad.contains("max_joint_accel_rad_s2"), "{bad}");
        // A value of the wrong kind is named at the key, with the kind it needs.
        let bad = err(&["observer.bandwidth_rad_s = \"x\""]);
        assert!(
            bad.starts_with("`observer.bandwidth_rad_s`: expected an array like its present value"),
            "{bad}"
        );
        let bad = err(&["servos.max_joint_accel_rad_s2 = [1, 2]"]);
        assert!(bad.contains("expected a number"), "{bad}");
        // An integer for a float is a number all the same.
        assert_eq!(
            config(&["observer.bandwidth_rad_s = [10, 10, 2]"])
                .unwrap()
                .observer
                .bandwidth_rad_s,
            [10.0, 10.0, 2.0]
        );
    }

    #[test]
    fn an_array_of_the_wrong_length_is_named_at_the_key_with_its_shape() {
        let err = |sets: &[&str]| format!("{:#}", config(sets).unwrap_err());
        // Too short: the reader refuses it; said at the key, not at a line of the file.
        let short = err(&["observer.bandwidth_rad_s=[1, 2]"]);
        assert_eq!(
            short,
            "`observer.bandwidth_rad_s`: expected an array of 3 values like its present value \
             [8.0, 8.0, 2.0], got 2 values [1, 2]"
        );
        // Too long, likewise (a file's reader would cut it; it refuses that too).
        let long = err(&["observer.bandwidth_rad_s=[1, 2, 3, 4]"]);
        assert_eq!(
            long,
            "`observer.bandwidth_rad_s`: expected an array of 3 values like its present value \
             [8.0, 8.0, 2.0], got 4 values [1, 2, 3, 4]"
        );
        // A list of any length stays one.
        let family = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            apply(&Family::default(), &sets, "the family", Family::from_toml)
        };
        assert_eq!(
            family(&["payload_kg=[0.1, 0.2, 0.3, 0.4]"])
                .unwrap()
                .payload_kg,
            [0.1, 0.2, 0.3, 0.4]
        );
        let drop = family(&["drop_at_s=[1, 2, 3]"]).unwrap_err().to_string();
        assert!(
            drop.starts_with("`drop_at_s`: expected an array of 2 values like its present value"),
            "{drop}"
        );
        let kind = family(&["drop_at_s=[1, \"x\"]"]).unwrap_err().to_string();
        assert!(
            kind.starts_with("`drop_at_s`: expected an array like its present value [5.0, 25.0]"),
            "{kind}"
        );
    }
}
