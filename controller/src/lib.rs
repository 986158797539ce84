//! # controller — robust stochastic MPC with generalized polynomial chaos
//!
//! Reference implementation of *Polynomial Chaos reformulation in Nonlinear Stochastic Optimal
//! Control with application on a drivetrain subject to bifurcation phenomena* (Lefebvre, De Belie,
//! Crevecoeur, 2018). Equation numbers in the docs refer to that paper.
//!
//! Layers, each depending only on the ones above it in this list:
//! - [`pce`]: orthogonal bases, Gauss rules, multi-index sets, coefficient maps (eqs 4-14), moments (eq 6)
//! - [`model`]: the [`model::Model`] trait and the drivetrain (eqs 27-28)
//! - [`propagate`]: decoupled (eq 17) and coupled (eqs 18-19) propagation, Monte Carlo reference
//! - [`ocp`]: control parameterisation (eq 20), stochastic cost (eq 25), Gauss-Newton SQP (eq 26)
//! - [`estimate`]: online Bayesian estimation of the uncertain parameter (grid posterior)
//! - [`mpc`]: receding horizon with warm start (robust, nominal, adaptive)
//! - [`campaign`]: the closed-loop Monte Carlo campaign over the priors' draws, its slices and
//!   their merge
//! - [`runtime`]: the process side (iceoryx2 ports, cycle timing)
//!
//! [`offline`] holds the flows of `gpc` (Table I, propagation, the offline OCPs).
//!
//! [`prior`] is the one home of the seeded draws from the configured priors.
//!
//! [`noise`] is the one noise model of a simulated plant (plant-sim and the in-process loops).
//!
//! [`config`] is the TOML schema shared by every command; [`documents`] types the JSON
//! documents the binaries write; [`output`] checks every output path
//! before a command starts working, [`plot`] draws the figures, [`progress`] reports long runs,
//! [`exit`] maps the binaries' errors to their messages and exit codes.

// Numerical kernels index several arrays in step; ranges read more clearly than zips there.
#![allow(clippy::needless_range_loop)]

pub mod campaign;
pub mod config;
pub mod documents;
pub mod estimate;
pub mod exit;
pub mod mathx;
pub mod model;
pub mod mpc;
pub mod nan_serde;
pub mod noise;
pub mod ocp;
pub mod offline;
pub mod output;
pub mod paper;
pub mod pce;
pub mod plot;
pub mod prior;
pub mod progress;
pub mod propagate;
pub mod runtime;
pub mod setup;
