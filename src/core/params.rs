//! The daemon's MAVLink parameters (interfaces.md), all REAL32, with their ranges.

use crate::numfmt::compact;

/// One parameter's identity and allowed range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    pub name: &'static str,
    pub min: f32,
    pub max: f32,
    /// Only whole numbers allowed (AADC_ENABLE is 0 or 1).
    pub integer: bool,
}

/// Every parameter in list order; the index is the MAVLink `param_index`.
pub const PARAMS: [ParamSpec; 11] = [
    ParamSpec {
        name: "AADC_ENABLE",
        min: 0.0,
        max: 1.0,
        integer: true,
    },
    ParamSpec {
        name: "AADC_ESO_W_R",
        min: 0.5,
        max: 200.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_ESO_W_P",
        min: 0.5,
        max: 200.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_ESO_W_Y",
        min: 0.5,
        max: 200.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_W1",
        min: 0.001,
        max: 1000.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_W2",
        min: 0.0,
        max: 1000.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_D_S",
        min: -0.3,
        max: 0.3,
        integer: false,
    },
    ParamSpec {
        name: "AADC_LOAD_KG",
        min: 0.0,
        max: 2.0,
        integer: false,
    },
    // The hover calibration's corrections (`core::calibration`): the thrust-constant scale
    // the propeller wrench is multiplied by, and the static roll/pitch torque added to the
    // arm's model torque.
    ParamSpec {
        name: "AADC_KF_SCALE",
        min: 0.5,
        max: 2.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_TAU_OFS_R",
        min: -2.0,
        max: 2.0,
        integer: false,
    },
    ParamSpec {
        name: "AADC_TAU_OFS_P",
        min: -2.0,
        max: 2.0,
        integer: false,
    },
];

/// Index of a parameter by name.
pub fn index_of(name: &str) -> Option<usize> {
    PARAMS.iter().position(|p| p.name == name)
}

/// Why a PARAM_SET was refused. The text goes into a STATUSTEXT as it is (it starts with the
/// parameter's name) and always fits its 50 characters: values are written compactly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("{name} {} out of range [{}, {}]", compact(*value), compact(*min), compact(*max))]
    OutOfRange {
        name: &'static str,
        value: f32,
        min: f32,
        max: f32,
    },
    #[error("{name} must be 0 or 1, got {}", compact(*value))]
    NotWhole { name: &'static str, value: f32 },
    #[error("unknown parameter {0}")]
    Unknown(String),
}

/// The current values, in [`PARAMS`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValues {
    values: [f32; PARAMS.len()],
}

impl ParamValues {
    /// Values as given; each is checked like a PARAM_SET.
    pub fn new(values: [f32; PARAMS.len()]) -> Result<Self, ParamError> {
        for (spec, &v) in PARAMS.iter().zip(&values) {
            check(spec, v)?;
        }
        Ok(Self { values })
    }

    pub fn get(&self, index: usize) -> Option<f32> {
        self.values.get(index).copied()
    }

    pub fn by_name(&self, name: &str) -> Option<f32> {
        index_of(name).map(|i| self.values[i])
    }

    /// Sets one parameter after the range check; on refusal nothing changes.
    pub fn set(&mut self, name: &str, value: f32) -> Result<usize, ParamError> {
        let index = index_of(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        check(&PARAMS[index], value)?;
        self.values[index] = value;
        Ok(index)
    }

    pub fn enabled(&self) -> bool {
        self.values[0] >= 0.5
    }
    pub fn eso_bandwidth(&self) -> [f64; 3] {
        [1, 2, 3].map(|i| f64::from(self.values[i]))
    }
    pub fn w1(&self) -> f64 {
        f64::from(self.values[4])
    }
    pub fn w2(&self) -> f64 {
        f64::from(self.values[5])
    }
    pub fn d_s(&self) -> f64 {
        f64::from(self.values[6])
    }
    pub fn load_kg(&self) -> f64 {
        f64::from(self.values[7])
    }
    /// The thrust-constant scale in force (1: the configured rotor model).
    pub fn kf_scale(&self) -> f64 {
        f64::from(self.values[8])
    }
    /// The static roll/pitch torque offset in force, N·m.
    pub fn tau_offset_nm(&self) -> [f64; 2] {
        [9, 10].map(|i| f64::from(self.values[i]))
    }
}

fn check(spec: &ParamSpec, value: f32) -> Result<(), ParamError> {
    if !(value.is_finite() && value >= spec.min && value <= spec.max) {
        return Err(ParamError::OutOfRange {
            name: spec.name,
            value,
            min: spec.min,
            max: spec.max,
        });
    }
    if spec.integer && value.fract() != 0.0 {
        return Err(ParamError::NotWhole {
            name: spec.name,
            value,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defaults() -> ParamValues {
        ParamValues::new([0.0, 8.0, 8.0, 2.0, 3.0, 1.0, 0.0, 0.4, 1.0, 0.0, 0.0]).unwrap()
    }

    #[test]
    fn in_range_values_are_taken_and_out_of_range_refused_unchanged() {
        let mut p = defaults();
        assert_eq!(p.set("AADC_ENABLE", 1.0), Ok(0));
        assert!(p.enabled());
        assert!(matches!(
            p.set("AADC_ENABLE", 0.5),
            Err(ParamError::NotWhole { .. })
        ));
        assert!(matches!(
            p.set("AADC_ESO_W_P", 500.0),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.set("AADC_LOAD_KG", f32::NAN),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.set("AADC_NOPE", 1.0),
            Err(ParamError::Unknown(_))
        ));
        assert_eq!(p.eso_bandwidth(), [8.0, 8.0, 2.0]);
        assert_eq!(p.load_kg() as f32, 0.4);
    }

    #[test]
    fn refusal_texts_fit_a_statustext_with_the_reason() {
        let e = defaults().set("AADC_LOAD_KG", -123456.7).unwrap_err();
        assert!(e.to_string().len() <= 50, "{e}");
        let e = defaults().set("AADC_W1", 3.4e12).unwrap_err().to_string();
        assert_eq!(e, "AADC_W1 3.4e12 out of range [0.001, 1000]");
        let worst = [f32::MAX, f32::MIN_POSITIVE, 1e-45, 0.000_123_456_79, 0.5];
        for spec in PARAMS {
            for value in worst.iter().flat_map(|v| [*v, -*v]).chain([f32::NAN]) {
                if let Err(e) = defaults().set(spec.name, value) {
                    let text = e.to_string();
                    assert!(
                        text.len() <= 50 && (text.contains("range") || text.contains("0 or 1")),
                        "{text}"
                    );
                }
            }
        }
    }

    #[test]
    fn names_fit_sixteen_characters() {
        assert!(PARAMS.iter().all(|p| p.name.len() <= 16));
    }
}
