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

/// Replaces one key of `table`; the key must exist already, so a typo is an error.
fn set_one(table: &mut toml::Table, assignment: &str, what: &str) -> anyhow::Result<()> {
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
            *slot = parse_value(value.trim());
            return Ok(());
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
        set_one(&mut table, a, what)?;
    }
    let origin = format!("{what} with {}", assignments.join(", "));
    parse(&toml::to_string(&table)?, &origin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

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
    }
}
