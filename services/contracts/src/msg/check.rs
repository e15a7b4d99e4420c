//! What a received sample must satisfy before a process acts on it ([`Message::check`]).
//!
//! Every rop message is plain bytes (`Pod`), so any bytes a publisher sends are a value of
//! the type: a NaN or an infinity in a float, a count larger than the array it counts, a
//! code no variant has. A process that acted on such a sample would corrupt its state (a
//! NaN command poisons the adaptive autopilot's network weights for good) or panic (a map
//! whose `rows × cols` is larger than the map). So every flight process takes its inputs
//! through `rop_bus::bus::Subscriber::take_before`, which refuses a sample that fails its
//! type's check, counts it and logs the first (then the 10th, 100th, ...): the sample is
//! treated as never received. The checks are of what the type itself defines (finite
//! numbers, counts within the arrays, known codes); ranges that depend on the scenario
//! stay with the process that knows them (e.g. the world database's map sizes).
//!
//! [`Message::check`]: super::Message::check

use std::fmt::Display;

/// Why a received sample is refused: the field and what is wrong with its value.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value}: {problem}")]
pub struct Defect {
    /// Field path, e.g. `pos_ned_m[1]` or `points[3].north_m`.
    pub field: String,
    /// The value found, as text.
    pub value: String,
    /// What is wrong with it.
    pub problem: String,
}

/// The problem text of a float that must be finite.
pub const NOT_FINITE: &str = "not a finite number";

impl Defect {
    /// A defect of `field`.
    pub fn new(field: impl Display, value: impl Display, problem: impl Display) -> Self {
        Self {
            field: field.to_string(),
            value: value.to_string(),
            problem: problem.to_string(),
        }
    }

    /// The same defect inside element `i` of the array field `array` (`points[3].t_s`).
    pub fn within(self, array: &str, i: usize) -> Self {
        Self {
            field: format!("{array}[{i}].{}", self.field),
            ..self
        }
    }

    /// The same defect inside the struct field `parent` (`obstacle.height_m`).
    pub fn inside(self, parent: &str) -> Self {
        Self {
            field: format!("{parent}.{}", self.field),
            ..self
        }
    }
}

/// `v` must be a finite number.
pub fn finite(field: &str, v: f64) -> Result<(), Defect> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Defect::new(field, v, NOT_FINITE))
    }
}

/// Every element of `v` must be a finite number (named `field[i]`).
pub fn all_finite(field: &str, v: &[f64]) -> Result<(), Defect> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Defect::new(format_args!("{field}[{i}]"), v[i], NOT_FINITE)),
    }
}

/// A float or an array of floats that must be finite.
pub trait Floats {
    /// [`finite`] or [`all_finite`].
    fn all_finite(&self, field: &str) -> Result<(), Defect>;
}

impl Floats for f64 {
    fn all_finite(&self, field: &str) -> Result<(), Defect> {
        finite(field, *self)
    }
}

impl<const N: usize> Floats for [f64; N] {
    fn all_finite(&self, field: &str) -> Result<(), Defect> {
        all_finite(field, self)
    }
}

/// `finite_fields!(self; a, b, ...)`: every listed field (a float or an array of floats)
/// must be finite; a defect is named by the field's own identifier, so names cannot drift.
macro_rules! finite_fields {
    ($s:expr; $($f:ident),+ $(,)?) => {
        $( $crate::msg::check::Floats::all_finite(&$s.$f, stringify!($f))?; )+
    };
}
pub(crate) use finite_fields;

/// `v` is finite, or NaN where the type lets NaN mean "not known"; never infinite.
pub fn finite_or_unknown(field: &str, v: f64) -> Result<(), Defect> {
    if v.is_finite() || v.is_nan() {
        Ok(())
    } else {
        Err(Defect::new(
            field,
            v,
            "infinite (NaN is the only non-finite value allowed: not known)",
        ))
    }
}

/// `v` is a code of the wire enum (`decoded` is its `from_u32`).
pub fn known<E>(field: &str, v: u32, decoded: Option<E>) -> Result<(), Defect> {
    match decoded {
        Some(_) => Ok(()),
        None => Err(Defect::new(field, v, "no such code")),
    }
}

/// A 0/1 flag.
pub fn flag(field: &str, v: u32) -> Result<(), Defect> {
    if v <= 1 {
        Ok(())
    } else {
        Err(Defect::new(field, v, "must be 0 or 1"))
    }
}

/// A count of used array elements: at most the array's length `max`.
pub fn count(field: &str, v: u64, max: usize) -> Result<(), Defect> {
    if v <= max as u64 {
        Ok(())
    } else {
        Err(Defect::new(
            field,
            v,
            format_args!("more than the {max} elements the message holds"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defects_name_the_field_the_value_and_the_problem() {
        assert_eq!(finite("x", 1.0), Ok(()));
        assert_eq!(
            finite("x", f64::NAN).unwrap_err().to_string(),
            "x = NaN: not a finite number"
        );
        assert_eq!(
            all_finite("pos", &[0.0, f64::NEG_INFINITY, f64::NAN])
                .unwrap_err()
                .to_string(),
            "pos[1] = -inf: not a finite number"
        );
        assert_eq!(finite_or_unknown("agl", f64::NAN), Ok(()));
        assert!(finite_or_unknown("agl", f64::INFINITY).is_err());
        assert_eq!(
            count("n", 300, 256).unwrap_err().to_string(),
            "n = 300: more than the 256 elements the message holds"
        );
        assert_eq!(count("n", 256, 256), Ok(()));
        assert_eq!(flag("valid", 1), Ok(()));
        assert!(flag("valid", 2).is_err());
        assert_eq!(
            finite("t_s", f64::NAN)
                .unwrap_err()
                .within("points", 3)
                .inside("seg")
                .field,
            "seg.points[3].t_s"
        );
    }
}
