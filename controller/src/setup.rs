//! Assembles the maths objects a [`Config`] describes: the uncertainty, the expansion, the
//! collocation set and the section V.B optimal control problem.

use crate::config::{Config, ConfigError};
use crate::model::{Drivetrain, Model};
use crate::ocp::{
    BoxQp, ClarabelQp, ControlGrid, CostWeights, CoupledShooting, DecoupledShooting,
    EndConstrainedSqp, GaussNewton, Ramp, SqpOptions,
};
use crate::pce::{BasisKind, Chaos, Distribution, GridKind, Method};
use crate::propagate::{Collocation, Initial, TimeGrid};

/// The uncertain parameters: indices into the drivetrain's parameter vector, distributions, and
/// the kind of basis for each.
#[derive(Clone, Debug)]
pub struct Uncertainty {
    /// Parameter indices.
    pub indices: Vec<usize>,
    /// Distributions.
    pub dists: Vec<Distribution>,
    /// Basis per dimension.
    pub kinds: Vec<BasisKind>,
}

impl Uncertainty {
    /// From the `[[uncertain]]` entries.
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        let pairs = cfg.uncertain_parameters()?;
        Ok(Self {
            indices: pairs.iter().map(|(i, _)| *i).collect(),
            dists: pairs.iter().map(|(_, d)| *d).collect(),
            kinds: cfg
                .uncertain
                .iter()
                .map(|u| {
                    if u.basis == "arbitrary" {
                        BasisKind::Arbitrary
                    } else {
                        BasisKind::Askey
                    }
                })
                .collect(),
        })
    }

    /// `(index, distribution)` pairs, as Monte Carlo takes them.
    pub fn pairs(&self) -> Vec<(usize, Distribution)> {
        self.indices
            .iter()
            .copied()
            .zip(self.dists.iter().copied())
            .collect()
    }
}

/// The drivetrain with the configured nominal parameters.
pub fn model(cfg: &Config) -> Drivetrain {
    Drivetrain::new(cfg.plant)
}

/// The configured initial state (`[initial]`; at rest where not given).
pub fn initial(cfg: &Config) -> Initial<2> {
    Initial([cfg.initial.angle, cfg.initial.speed])
}

/// The integrator grid of `[time]`.
pub fn time_grid(cfg: &Config) -> TimeGrid {
    TimeGrid::new(cfg.time.horizon, cfg.time.step)
}

/// An expansion of the configured uncertainty on the chosen grid.
pub fn chaos(
    unc: &Uncertainty,
    degree: usize,
    nodes: usize,
    method: Method,
    grid: GridKind,
) -> Result<Chaos, ConfigError> {
    Chaos::with_grid(&unc.dists, &unc.kinds, degree, nodes, method, grid).map_err(|message| {
        ConfigError::Invalid {
            key: "uncertain".into(),
            message,
        }
    })
}

/// The collocation set of the given degree, nodes, method and grid.
pub fn collocation(
    cfg: &Config,
    unc: &Uncertainty,
    degree: usize,
    nodes: usize,
    method: Method,
    grid: GridKind,
) -> Result<Collocation<2>, ConfigError> {
    let m = model(cfg);
    let c = chaos(unc, degree, nodes, method, grid)?;
    Ok(Collocation::new(
        &m,
        &m.nominal_parameters(),
        &unc.indices,
        &c,
        initial(cfg),
    ))
}

/// The method of `[gpc]`.
pub fn method(cfg: &Config) -> Method {
    Method::parse(&cfg.gpc.method).expect("validated with the config")
}

/// The offline OCP of section V.B (`[ocp]`), decoupled, with the box active-set QP: the problem
/// is box-constrained, and that QP solves it exactly, and fastest.
pub type OfflineOcp = GaussNewton<DecoupledShooting<Drivetrain, Ramp, 2>, BoxQp>;

/// The offline OCP of section V.B with the coupled propagation (eqs 18-19).
pub type OfflineCoupledOcp = GaussNewton<CoupledShooting<Drivetrain, Ramp, 2>, ClarabelQp>;

/// The pieces of the section V.B problem: collocation set, control grid, weights.
fn ocp_parts(cfg: &Config) -> Result<(Collocation<2>, ControlGrid, CostWeights<2>), ConfigError> {
    let unc = Uncertainty::from_config(cfg)?;
    let o = &cfg.ocp;
    let colloc = collocation(cfg, &unc, o.degree, o.nodes, method(cfg), cfg.gpc.grid)?;
    let grid = ControlGrid {
        horizon: cfg.time.horizon,
        intervals: o.intervals,
    };
    let weights = CostWeights {
        epsilon: o.epsilon,
        q: [o.q_weights[0], o.q_weights[1]],
        r: o.r_weight,
    };
    Ok((colloc, grid, weights))
}

/// The coupled variant of [`offline_ocp`].
pub fn offline_coupled_ocp(cfg: &Config) -> Result<OfflineCoupledOcp, ConfigError> {
    let (colloc, grid, weights) = ocp_parts(cfg)?;
    let o = &cfg.ocp;
    let shooting = CoupledShooting::new(model(cfg), Ramp, colloc, grid, o.substeps, weights);
    Ok(GaussNewton::new(
        shooting,
        ClarabelQp::new(grid.knots()),
        o.torque_min,
        o.torque_max,
        SqpOptions::default(),
    ))
}

/// Builds the section V.B problem from `[ocp]`, `[gpc] method` and the uncertainty.
pub fn offline_ocp(cfg: &Config) -> Result<OfflineOcp, ConfigError> {
    let (colloc, grid, weights) = ocp_parts(cfg)?;
    let o = &cfg.ocp;
    let shooting = DecoupledShooting::new(model(cfg), Ramp, colloc, grid, o.substeps, weights);
    Ok(GaussNewton::new(
        shooting,
        BoxQp::new(grid.knots()),
        o.torque_min,
        o.torque_max,
        SqpOptions::default(),
    ))
}

/// Section IV.B (`[ocp] reference = "free"`): the decoupled problem with the reference as a
/// decision variable and the expected end state held at eq. (29)'s value at the horizon.
pub type OfflineFreeOcp = EndConstrainedSqp<DecoupledShooting<Drivetrain, Ramp, 2>, 2>;

/// Builds the section IV.B variant of [`offline_ocp`].
pub fn offline_free_ocp(cfg: &Config) -> Result<OfflineFreeOcp, ConfigError> {
    let (colloc, grid, weights) = ocp_parts(cfg)?;
    let o = &cfg.ocp;
    let shooting = DecoupledShooting::new(model(cfg), Ramp, colloc, grid, o.substeps, weights);
    let t = grid.horizon;
    Ok(EndConstrainedSqp::new(
        shooting,
        [Ramp::angle(t), Ramp::speed(t)],
        o.torque_min,
        o.torque_max,
        // Without the mean-tracking residuals, the variance residuals dominate and do not vanish
        // at the optimum: Gauss-Newton converges linearly here (about 0.93 per iteration on
        // section V.B), hence more iterations than the default.
        SqpOptions {
            max_iterations: 400,
            ..SqpOptions::default()
        },
    ))
}
