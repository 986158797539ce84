//! The models the product knows by name: `[plant] model` of the configuration. Adding a model
//! is one variant here and its [`Describe`] implementation (see `docs/adding_a_model.md`).

use super::{Cstr, CstrParams, Describe, Drivetrain, DrivetrainParams, FromParameters};
use super::{Parameter, Quantity};
use serde::{Deserialize, Serialize};

/// A model by name.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// The paper's drivetrain (eqs 27-28), the default.
    #[default]
    Drivetrain,
    /// do-mpc's continuous stirred tank reactor (`examples/CSTR`).
    Cstr,
}

impl ModelKind {
    /// Every model, in the order the documentation lists them.
    pub const ALL: [Self; 2] = [Self::Drivetrain, Self::Cstr];

    /// The configuration spelling and the wire's model name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Drivetrain => Drivetrain::NAME,
            Self::Cstr => Cstr::NAME,
        }
    }

    /// Parses a name among [`ModelKind::ALL`].
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The model's parameters, in parameter-vector order.
    pub fn parameters(self) -> &'static [Parameter] {
        match self {
            Self::Drivetrain => Drivetrain::PARAMETERS,
            Self::Cstr => Cstr::PARAMETERS,
        }
    }

    /// The unit of the model's time.
    pub fn time_unit(self) -> &'static str {
        match self {
            Self::Drivetrain => Drivetrain::TIME_UNIT,
            Self::Cstr => Cstr::TIME_UNIT,
        }
    }

    /// The model's states.
    pub fn states(self) -> &'static [Quantity] {
        match self {
            Self::Drivetrain => &Drivetrain::STATES,
            Self::Cstr => &Cstr::STATES,
        }
    }

    /// The model's inputs.
    pub fn inputs(self) -> &'static [Quantity] {
        match self {
            Self::Drivetrain => &Drivetrain::INPUTS,
            Self::Cstr => &Cstr::INPUTS,
        }
    }

    /// The names of the states.
    pub fn state_names(self) -> Vec<&'static str> {
        self.states().iter().map(|q| q.name).collect()
    }

    /// The names of the parameters.
    pub fn parameter_names(self) -> Vec<&'static str> {
        self.parameters().iter().map(|p| p.name).collect()
    }

    /// The number of states and of inputs.
    pub fn dimensions(self) -> (usize, usize) {
        (self.states().len(), self.inputs().len())
    }
}

/// Calls the generic function `f::<M, NX, NU, NW, NG>(args...)` with the types of model
/// `kind` (a [`ModelKind`]): its model type, states, inputs and the local-control sizes
/// `NW = 2 NU`, `NG = NW + 1` that stable Rust cannot compute from `NU`. The one place where a
/// model's name becomes its types; adding a model adds one line here.
///
/// ```
/// use controller::model::{Describe, ModelKind};
/// fn states<M: Describe<NX, NU>, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
/// ) -> usize {
///     NX
/// }
/// assert_eq!(controller::with_model!(ModelKind::Cstr, states, ()), 4);
/// ```
#[macro_export]
macro_rules! with_model {
    ($kind:expr, $($f:ident)::+, ($($arg:expr),* $(,)?)) => {
        match $kind {
            $crate::model::ModelKind::Drivetrain => {
                $($f)::+::<$crate::model::Drivetrain, 2, 1, 2, 3>($($arg),*)
            }
            $crate::model::ModelKind::Cstr => {
                $($f)::+::<$crate::model::Cstr, 4, 2, 4, 5>($($arg),*)
            }
        }
    };
}

impl FromParameters for Drivetrain {
    fn from_parameters(p: &[f64]) -> Self {
        Self::new(DrivetrainParams {
            inertia: p[0],
            radius: p[1],
            stiffness: p[2],
            damping: p[3],
            distance: p[4],
            rest_angle: p[5],
        })
    }
}

impl FromParameters for Cstr {
    fn from_parameters(p: &[f64]) -> Self {
        Self::new(CstrParams {
            alpha: p[0],
            beta: p[1],
            k0_ab: p[2],
            k0_bc: p[3],
            k0_ad: p[4],
            e_a_ab: p[5],
            e_a_bc: p[6],
            e_a_ad: p[7],
            delta_h_ab: p[8],
            delta_h_bc: p[9],
            delta_h_ad: p[10],
            rho: p[11],
            cp: p[12],
            cp_k: p[13],
            a_r: p[14],
            v_r: p[15],
            m_k: p[16],
            t_in: p[17],
            k_w: p[18],
            c_a0: p[19],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_dimensions_are_the_models() {
        for k in ModelKind::ALL {
            assert_eq!(ModelKind::parse(k.name()), Some(k));
            assert!(!k.states().is_empty() && !k.inputs().is_empty());
        }
        assert_eq!(ModelKind::parse("pendulum"), None);
        assert_eq!(ModelKind::Drivetrain.dimensions(), (2, 1));
        assert_eq!(ModelKind::Cstr.dimensions(), (4, 2));
        assert_eq!(ModelKind::Cstr.inputs().len(), 2);
        assert_eq!(ModelKind::Cstr.state_names(), ["C_a", "C_b", "T_R", "T_K"]);
    }

    /// A model rebuilt from its parameter vector has that vector as its nominal one.
    #[test]
    fn models_round_trip_through_their_parameter_vectors() {
        use crate::model::Model;
        let p: Vec<f64> = (0..Cstr::PARAMETERS.len())
            .map(|i| 1.0 + i as f64)
            .collect();
        assert_eq!(Cstr::from_parameters(&p).nominal_parameters(), p);
        let p: Vec<f64> = (0..Drivetrain::PARAMETERS.len())
            .map(|i| 0.5 + i as f64)
            .collect();
        assert_eq!(Drivetrain::from_parameters(&p).nominal_parameters(), p);
    }
}
