//! What a plant model tells the product around the maths: its name (the identity a controller
//! and a plant check against each other), its states and inputs with their units, and its
//! parameters with their nominal values and valid ranges. The maths needs only [`Model`]; the
//! configuration, the wire and the reports need this too.

use super::Model;

/// A named quantity: a state or an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Quantity {
    /// The name the configuration and the reports use (`angle`, `C_b`, ...).
    pub name: &'static str,
    /// Its unit, for the status line and the plots (`rad`, `mol/l`, ...).
    pub unit: &'static str,
}

/// A model parameter: its configuration key, unit, nominal value and the closed range of
/// values for which the model is valid (a plant is never built, nor a value drawn, outside it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Parameter {
    /// The `[plant]` key and the name in `[[uncertain]] parameter`.
    pub name: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// The model's default value.
    pub nominal: f64,
    /// The smallest valid value.
    pub min: f64,
    /// The largest valid value.
    pub max: f64,
}

impl Parameter {
    /// Whether `v` is a valid value (finite and within `[min, max]`).
    pub fn accepts(&self, v: f64) -> bool {
        v.is_finite() && v >= self.min && v <= self.max
    }
}

/// A plant model as the product sees it: [`Model`] plus its description. The parameter
/// vector of [`Model`] is in the order of [`Describe::PARAMETERS`].
pub trait Describe<const NX: usize, const NU: usize = 1>: Model<NX, NU> {
    /// The model's identity (`[plant] model`, the wire's model check).
    const NAME: &'static str;
    /// The unit of the model's time (`s`; the CSTR's `h`): plant time, horizons and control
    /// periods are in it.
    const TIME_UNIT: &'static str = "s";
    /// The states, in state-vector order.
    const STATES: [Quantity; NX];
    /// The inputs, in input-vector order.
    const INPUTS: [Quantity; NU];
    /// The parameters, in parameter-vector order.
    const PARAMETERS: &'static [Parameter];

    /// Index of a state by name.
    fn state_index(name: &str) -> Option<usize> {
        Self::STATES.iter().position(|q| q.name == name)
    }

    /// Index of an input by name.
    fn input_index(name: &str) -> Option<usize> {
        Self::INPUTS.iter().position(|q| q.name == name)
    }
}

/// A model built from its parameter vector (in [`Describe::PARAMETERS`] order): how the
/// configuration makes the controller's model and the plant's.
pub trait FromParameters {
    /// The model at nominal parameters `p`.
    fn from_parameters(p: &[f64]) -> Self;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_ranges_are_closed_and_refuse_non_finite_values() {
        let p = Parameter {
            name: "damping",
            unit: "N m s",
            nominal: 0.5,
            min: 0.0,
            max: 1e6,
        };
        assert!(p.accepts(0.0) && p.accepts(1e6) && p.accepts(0.5));
        assert!(!p.accepts(-1e-12) && !p.accepts(f64::NAN) && !p.accepts(f64::INFINITY));
    }
}
