//! The controllers a campaign compares, as one enum, [`Kind`]: its spellings (the
//! `--controllers` flag's, the JSON key, the label of the tables and figures), its colour in
//! the figures, what it needs besides itself, and what it runs (its configuration and planning
//! mode on a drawn plant). [`Selection`] is a set of kinds (the `--controllers` list).
//!
//! Adding a controller: a variant here, its arm in each `match` of this file; the document's
//! slots, the flag's list, the error messages and the figures follow from [`Kind::all`].

use crate::config::{Config, ConfigError};
use crate::model::DrivetrainParams;
use crate::mpc::{closed_loop_measured, ClosedLoopResult, ClosedLoopSpec, Disturbances, Mode};
use crate::ocp::ConstraintMethod;
use plotters::style::RGBColor;
use std::borrow::Cow;
use std::collections::BTreeMap;

/// Declares [`Kind`] and, from the same list of variants, [`KINDS`] and [`Kind::all`], so that
/// the list is written once.
macro_rules! kinds {
    ($(#[$meta:meta])* pub enum $name:ident { $($(#[$vmeta:meta])* $variant:ident,)+ }) => {
        $(#[$meta])*
        pub enum $name {
            $($(#[$vmeta])* $variant,)+
        }

        /// How many controller kinds there are.
        pub const KINDS: usize = [$($name::$variant),+].len();

        impl $name {
            /// Every kind, in the document's order.
            pub const fn all() -> [$name; KINDS] {
                [$($name::$variant),+]
            }
        }
    };
}

kinds! {
    /// A controller of a campaign. The variants are in the document's order (a scenario's keys,
    /// the tables' rows, the order in which a scenario runs them).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
    pub enum Kind {
        /// The gPC MPC against the prior ([`Mode::Robust`]).
        Robust,
        /// The nominal MPC ([`Mode::Nominal`]).
        Nominal,
        /// The nominal MPC whose control weight spends the robust MPC's energy.
        EnergyMatched,
        /// The adaptive gPC MPC ([`Mode::Adaptive`]).
        Adaptive,
        /// A nominal MPC given the plant's true parameters.
        Oracle,
        /// The robust MPC with every `[[constraint]]` imposed on the mean only.
        RobustMean,
        /// The robust MPC with every `[[constraint]]` imposed at every quadrature node.
        RobustNodes,
        /// The robust MPC with every `[[constraint]]` tightened to the expansion's sampled
        /// quantile.
        RobustQuantile,
        /// The robust MPC without the constraints (measured against them all the same).
        RobustUnconstrained,
    }
}

impl Kind {
    /// Its place in [`Kind::all`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The spelling of `--controllers` (and of the error messages).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Robust => "robust",
            Self::Nominal => "nominal",
            Self::EnergyMatched => "energy-matched",
            Self::Adaptive => "adaptive",
            Self::Oracle => "oracle",
            Self::RobustMean => "robust-mean",
            Self::RobustNodes => "robust-nodes",
            Self::RobustQuantile => "robust-quantile",
            Self::RobustUnconstrained => "robust-unconstrained",
        }
    }

    /// Its JSON key in a scenario (and in an interrupted run's `draws_run`).
    pub const fn key(self) -> &'static str {
        match self {
            Self::EnergyMatched => "nominal_energy_matched",
            Self::RobustMean => "robust_mean",
            Self::RobustNodes => "robust_nodes",
            Self::RobustQuantile => "robust_quantile",
            Self::RobustUnconstrained => "robust_unconstrained",
            other => other.name(),
        }
    }

    /// The kind of JSON key `key`.
    pub fn from_key(key: &str) -> Option<Self> {
        Self::all().into_iter().find(|k| k.key() == key)
    }

    /// Its label: the `mode` of its result in the document, its rows in the tables, its
    /// legend in the figures.
    pub const fn mode(self) -> &'static str {
        match self {
            Self::EnergyMatched => "nominal, energy-matched",
            other => other.name(),
        }
    }

    /// Its colour in the figures.
    pub const fn colour(self) -> RGBColor {
        match self {
            Self::Robust => RGBColor(20, 90, 200),
            Self::Nominal => RGBColor(200, 40, 40),
            Self::EnergyMatched => RGBColor(230, 140, 20),
            Self::Adaptive => RGBColor(30, 150, 60),
            Self::Oracle => RGBColor(120, 60, 160),
            Self::RobustMean => RGBColor(0, 170, 190),
            Self::RobustNodes => RGBColor(140, 90, 40),
            Self::RobustQuantile => RGBColor(200, 60, 160),
            Self::RobustUnconstrained => RGBColor(110, 110, 110),
        }
    }

    /// The kind whose draws this one needs besides its own: the energy-matched MPC is tuned to
    /// the robust MPC's energy, so the robust MPC runs whenever it does.
    pub const fn requires(self) -> Option<Kind> {
        match self {
            Self::EnergyMatched => Some(Self::Robust),
            _ => None,
        }
    }

    /// Whether it needs the drivetrain's start-up scenario (its energy, its posterior of the
    /// rest angle): another model's campaign refuses it.
    pub const fn drivetrain_only(self) -> bool {
        matches!(self, Self::EnergyMatched | Self::Adaptive)
    }

    /// Whether it runs only in a scenario with a control rate (the energy-matched weight is
    /// tuned per rate and bound).
    pub const fn rated_only(self) -> bool {
        matches!(self, Self::EnergyMatched)
    }

    /// Whether it compares ways of imposing `[[constraint]]`: a configuration without
    /// constraints refuses it.
    pub const fn needs_constraints(self) -> bool {
        matches!(
            self,
            Self::RobustMean | Self::RobustNodes | Self::RobustQuantile | Self::RobustUnconstrained
        )
    }

    /// The configuration and planning mode it runs, before the oracle learns the plant's true
    /// parameters (borrowed where it runs `cfg` as it is).
    fn planner(self, cfg: &Config) -> (Cow<'_, Config>, Mode) {
        let method = |m| Cow::Owned(cfg.with_constraint_method(m));
        match self {
            Self::Robust => (Cow::Borrowed(cfg), Mode::Robust),
            // The energy-matched weight is the caller's `[mpc] r_weight`.
            Self::Nominal | Self::EnergyMatched | Self::Oracle => {
                (Cow::Borrowed(cfg), Mode::Nominal)
            }
            Self::Adaptive => (Cow::Borrowed(cfg), Mode::Adaptive),
            Self::RobustMean => (method(ConstraintMethod::Mean), Mode::Robust),
            Self::RobustNodes => (method(ConstraintMethod::Nodes), Mode::Robust),
            Self::RobustQuantile => (method(ConstraintMethod::Quantile), Mode::Robust),
            Self::RobustUnconstrained => {
                let mut c = cfg.clone();
                c.constraint.clear();
                (Cow::Owned(c), Mode::Robust)
            }
        }
    }

    /// One closed loop of this controller on a plant with the true parameters `parameters`
    /// (`(index, value)`, after the spec's rest angle), measured against the configuration's
    /// constraints (whichever the controller imposes).
    pub fn closed_loop(
        self,
        cfg: &Config,
        spec: ClosedLoopSpec,
        disturbances: &Disturbances,
        parameters: &[(usize, f64)],
    ) -> Result<ClosedLoopResult, ConfigError> {
        let measure = cfg.chance_constraints();
        let (mut c, mode) = self.planner(cfg);
        if self == Self::Oracle {
            let c = c.to_mut();
            c.plant.rest_angle = spec.rest_angle;
            for &(i, v) in parameters {
                set_parameter(&mut c.plant, i, v);
            }
        }
        closed_loop_measured(&c, mode, spec, disturbances, parameters, &measure)
    }

    /// The configuration and planning mode this controller runs on a model's plant whose
    /// uncertain parameters took the values `drawn` (by name): the oracle's model knows them.
    /// The adaptive MPC is the drivetrain's.
    pub fn model_config(
        self,
        cfg: &Config,
        drawn: &BTreeMap<String, f64>,
    ) -> Result<(Config, Mode), ConfigError> {
        if self == Self::Adaptive {
            return Err(ConfigError::Invalid {
                key: "plant.model".into(),
                message: format!(
                    "the adaptive MPC runs the drivetrain only, not model \"{}\"",
                    cfg.model.name()
                ),
            });
        }
        let (c, mode) = self.planner(cfg);
        let mut c = c.into_owned();
        if self == Self::Oracle {
            for (name, v) in drawn {
                c.parameters.insert(name.clone(), *v);
            }
        }
        Ok((c, mode))
    }
}

/// Sets parameter `index` (in [`crate::model::PARAMETER_NAMES`] order) of `p`.
fn set_parameter(p: &mut DrivetrainParams, index: usize, v: f64) {
    match index {
        0 => p.inertia = v,
        1 => p.radius = v,
        2 => p.stiffness = v,
        3 => p.damping = v,
        4 => p.distance = v,
        _ => p.rest_angle = v,
    }
}

/// A controller list that does not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ListError {
    /// A name outside [`Kind::all`]'s.
    #[error("unknown controller {0:?} ({list})", list = names().join(" | "))]
    Unknown(String),
    /// An empty list.
    #[error("name at least one controller")]
    Empty,
}

/// Every kind's name, in order.
fn names() -> Vec<&'static str> {
    Kind::all().map(Kind::name).to_vec()
}

/// Serde of a kind as its label ([`Kind::mode`]): the campaign document's `mode`.
pub mod as_mode {
    use super::Kind;
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    /// The label.
    pub fn serialize<S: Serializer>(kind: &Kind, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(kind.mode())
    }

    /// The kind of a label.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Kind, D::Error> {
        let label = String::deserialize(d)?;
        Kind::all()
            .into_iter()
            .find(|k| k.mode() == label)
            .ok_or_else(|| D::Error::custom(format!("unknown controller mode {label:?}")))
    }
}

impl std::str::FromStr for Kind {
    type Err = ListError;

    /// One of the [`Kind::name`]s.
    fn from_str(s: &str) -> Result<Self, ListError> {
        Self::all()
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| ListError::Unknown(s.into()))
    }
}

/// Which controllers a campaign runs: a set of kinds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Selection([bool; KINDS]);

impl Selection {
    /// Parses a comma-separated list of [`Kind::name`]s (blanks around a name and empty names
    /// ignored; at least one).
    pub fn parse(list: &str) -> Result<Self, ListError> {
        let mut s = Self::default();
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            s.insert(name.parse()?);
        }
        if s == Self::default() {
            return Err(ListError::Empty);
        }
        Ok(s)
    }

    /// Adds `kind`.
    pub fn insert(&mut self, kind: Kind) {
        self.0[kind.index()] = true;
    }

    /// Whether `kind` is selected.
    pub fn contains(&self, kind: Kind) -> bool {
        self.0[kind.index()]
    }

    /// The selected kinds, in the document's order.
    pub fn iter(&self) -> impl Iterator<Item = Kind> + '_ {
        Kind::all().into_iter().filter(|k| self.contains(*k))
    }

    /// The selected kinds that run in a scenario with (`rated`: the drivetrain's) or without a
    /// control rate, in the document's order.
    pub fn in_scenario(&self, rated: bool) -> impl Iterator<Item = Kind> + '_ {
        self.iter().filter(move |k| rated || !k.rated_only())
    }

    /// The selected kinds and those they require ([`Kind::requires`]): what a scenario runs.
    pub fn with_required(&self) -> Self {
        let mut s = *self;
        for k in self.iter() {
            if let Some(r) = k.requires() {
                s.insert(r);
            }
        }
        s
    }

    /// Closed loops per draw of a scenario: each kind it runs once.
    pub fn runs_per_draw(&self) -> usize {
        self.with_required().iter().count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The spellings: the flag's names parse back; every key is distinct; energy-matched
    /// brings the robust MPC.
    #[test]
    fn campaign_kinds_spell_and_parse() {
        for k in Kind::all() {
            assert_eq!(k.name().parse::<Kind>(), Ok(k));
            assert_eq!(Kind::from_key(k.key()), Some(k));
            assert_eq!(Kind::all()[k.index()], k);
        }
        assert_eq!("oracle".parse::<Kind>(), Ok(Kind::Oracle));
        assert!("magic".parse::<Kind>().is_err());
        let s = Selection::parse("energy-matched, oracle").unwrap();
        assert_eq!(s.runs_per_draw(), 3);
        assert!(!s.contains(Kind::Robust) && s.with_required().contains(Kind::Robust));
        let rated: Vec<Kind> = s.in_scenario(false).collect();
        assert_eq!(rated, [Kind::Oracle]);
        assert_eq!(
            Selection::parse("magic").unwrap_err().to_string(),
            "unknown controller \"magic\" (robust | nominal | energy-matched | adaptive | oracle \
             | robust-mean | robust-nodes | robust-quantile | robust-unconstrained)"
        );
    }
}
