//! Assembles the maths objects a [`Config`] describes: the uncertainty, the expansion, the
//! collocation set and the section V.B optimal control problem.

use crate::config::{Config, ConfigError, OcpHessian};
use crate::model::{Drivetrain, FromParameters, Model};
use crate::ocp::{
    BoxQp, ClarabelQp, ControlGrid, CostWeights, CoupledShooting, DecoupledShooting,
    EndConstrainedSqp, GaussNewton, Ramp, Reference, SqpOptions,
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
            kinds: cfg.uncertain.iter().map(|u| u.basis).collect(),
        })
    }

    /// No uncertain parameter: the deterministic problem.
    pub fn none() -> Self {
        Self {
            indices: vec![],
            dists: vec![],
            kinds: vec![],
        }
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

/// Any model `M` at the configured nominal parameters (`[plant]`), as [`model`] is the
/// drivetrain.
pub fn any_model<M: FromParameters>(cfg: &Config) -> M {
    M::from_parameters(&cfg.parameter_vector())
}

/// The constant input of `gpc propagate` for the configured model, which has `NU` inputs
/// ([`Config::constant_input`], one value per input of a validated config).
pub fn constant_input<const NU: usize>(cfg: &Config) -> [f64; NU] {
    let u = cfg.constant_input();
    debug_assert_eq!(u.len(), NU, "the configured model has {NU} inputs");
    std::array::from_fn(|j| u.get(j).copied().unwrap_or(0.0))
}

/// The configured initial state (`[initial]`; at rest where not given).
pub fn initial(cfg: &Config) -> Initial<2> {
    Initial([cfg.initial.angle, cfg.initial.speed])
}

/// The configured initial state of a model with `NX` states: `[initial] state`, else (the
/// drivetrain) `angle` and `speed`; at rest where not given.
pub fn initial_state<const NX: usize>(cfg: &Config) -> Initial<NX> {
    if let Some(x) = &cfg.initial.state {
        return Initial(std::array::from_fn(|i| x.get(i).copied()));
    }
    let named = match cfg.model {
        crate::model::ModelKind::Drivetrain => [cfg.initial.angle, cfg.initial.speed],
        _ => [None, None],
    };
    Initial(std::array::from_fn(|i| named.get(i).copied().flatten()))
}

/// The integrator grid of `[time]`, in the model's time unit (for a model other than the
/// drivetrain, absent keys are filled from `[mpc]`: [`crate::config::TimeSpec::model_defaults`]).
pub fn time_grid(cfg: &Config) -> TimeGrid {
    TimeGrid::new(cfg.time.horizon, cfg.time.step)
}

/// How one problem expands its uncertainty: total degree, Gauss nodes per dimension, the
/// coefficient map and the collocation grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Expansion {
    /// Total degree `d`.
    pub degree: usize,
    /// Gauss nodes per uncertain dimension (tensor grid).
    pub nodes: usize,
    /// Eq. (9), (11) or (13).
    pub method: Method,
    /// Tensor or Smolyak.
    pub grid: GridKind,
}

impl Expansion {
    /// `[gpc]`: the expansion of `gpc propagate`.
    pub fn propagation(cfg: &Config) -> Self {
        let g = &cfg.gpc;
        Self {
            degree: g.degree,
            nodes: g.nodes,
            method: g.method,
            grid: g.grid,
        }
    }
}

/// A chaos expansion of `unc`.
pub fn chaos(unc: &Uncertainty, e: Expansion) -> Result<Chaos, ConfigError> {
    Chaos::with_grid(&unc.dists, &unc.kinds, e.degree, e.nodes, e.method, e.grid).map_err(|e| {
        ConfigError::Invalid {
            key: "uncertain".into(),
            message: e.to_string(),
        }
    })
}

/// The collocation set of `model` (at its nominal parameters, `unc` made random) from the
/// initial state `initial`, expanded by `e`.
pub fn collocation<M: Model<NX, NU>, const NX: usize, const NU: usize>(
    model: &M,
    initial: Initial<NX>,
    unc: &Uncertainty,
    e: Expansion,
) -> Result<Collocation<NX>, ConfigError> {
    let c = chaos(unc, e)?;
    Ok(Collocation::new(
        model,
        &model.nominal_parameters(),
        &unc.indices,
        &c,
        initial,
    ))
}

/// The typed settings of one shooting problem, `[ocp]` (section V.B) or `[mpc]` (the real-time
/// one): the two sections spell the same problem with different defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProblemSettings<const NX: usize = 2, const NU: usize = 1> {
    /// The expansion of the uncertainty.
    pub expansion: Expansion,
    /// Horizon and control intervals.
    pub grid: ControlGrid,
    /// RK4 substeps per control interval.
    pub substeps: usize,
    /// `epsilon`, `Q`, `R` of eq. (3).
    pub weights: CostWeights<NX, NU>,
    /// `(min, max)` of each input (the drivetrain: `(torque_min, torque_max)`).
    pub bounds: [(f64, f64); NU],
}

impl ProblemSettings {
    /// `[ocp]` over `[time] horizon`, with `[gpc] method` and `grid`.
    pub fn offline(cfg: &Config) -> Self {
        let o = &cfg.ocp;
        Self {
            expansion: Expansion {
                degree: o.degree,
                nodes: o.nodes,
                method: cfg.gpc.method,
                grid: cfg.gpc.grid,
            },
            grid: ControlGrid {
                horizon: cfg.time.horizon,
                intervals: o.intervals,
            },
            substeps: o.substeps,
            weights: weights(o.epsilon, &o.q_weights, o.r_weight),
            bounds: [(o.torque_min, o.torque_max)],
        }
    }

    /// `[mpc]` of the drivetrain, by projection (eq. 9): [`ProblemSettings::for_model`], whose
    /// per-input and per-state keys, where absent, give the paper's weights of `r_weight` and
    /// the bounds `torque_min`, `torque_max`.
    pub fn real_time(cfg: &Config) -> Self {
        Self::for_model(cfg)
    }

    /// The decoupled shooting problem of these settings over `colloc`, tracking the ramp.
    pub fn decoupled(
        &self,
        model: Drivetrain,
        colloc: Collocation<2>,
    ) -> DecoupledShooting<Drivetrain, Ramp, 2> {
        self.shooting(model, Ramp, colloc)
    }
}

impl<const NX: usize, const NU: usize> ProblemSettings<NX, NU> {
    /// `[mpc]` of a validated `cfg` for a model of `NX` states and `NU` inputs, by projection:
    /// the per-state and per-input arrays (`q_weights`, `variance_weights`, `r_weights`,
    /// `rate_weights`, `input_min`, `input_max`), where absent the drivetrain's scalars
    /// (`r_weight`, `torque_min`, `torque_max`) for every input, the paper's variance weights
    /// and 0 for every rate.
    pub fn for_model(cfg: &Config) -> Self {
        let m = &cfg.mpc;
        let array = |v: &Option<Vec<f64>>, default: f64| -> [f64; NU] {
            std::array::from_fn(|j| v.as_ref().map_or(default, |v| v[j]))
        };
        let (lo, hi) = (
            array(&m.input_min, m.torque_min),
            array(&m.input_max, m.torque_max),
        );
        Self {
            expansion: Expansion {
                degree: m.degree,
                nodes: m.nodes,
                method: Method::Projection,
                grid: m.grid,
            },
            grid: ControlGrid {
                horizon: m.horizon,
                intervals: m.intervals,
            },
            substeps: m.substeps,
            weights: CostWeights {
                epsilon: m.epsilon,
                q: std::array::from_fn(|s| m.q_weights[s]),
                variance: m
                    .variance_weights
                    .as_ref()
                    .map(|v| std::array::from_fn(|s| v[s])),
                r: array(&m.r_weights, m.r_weight),
                rate: array(&m.rate_weights, 0.0),
            },
            bounds: std::array::from_fn(|j| (lo[j], hi[j])),
        }
    }

    /// The decoupled shooting problem of these settings for `model` over `colloc`, tracking
    /// `reference`.
    pub fn shooting<M, R, const NW: usize, const NG: usize>(
        &self,
        model: M,
        reference: R,
        colloc: Collocation<NX>,
    ) -> DecoupledShooting<M, R, NX, NU, NW, NG>
    where
        M: Model<NX, NU>,
        R: Reference<NX>,
    {
        let (grid, substeps) = (self.grid, self.substeps);
        DecoupledShooting::with_inputs(model, reference, colloc, grid, substeps, self.weights)
    }
}

/// The weights of a validated config: `q_weights` has two entries.
fn weights(epsilon: f64, q: &[f64], r: f64) -> CostWeights<2> {
    CostWeights::single_input(epsilon, [q[0], q[1]], r)
}

/// The offline OCP of section V.B (`[ocp]`), decoupled, with the box active-set QP: the problem
/// is box-constrained, and that QP solves it exactly, and fastest.
pub type OfflineOcp = GaussNewton<DecoupledShooting<Drivetrain, Ramp, 2>, BoxQp>;

/// The offline OCP of section V.B with the coupled propagation (eqs 18-19).
pub type OfflineCoupledOcp = GaussNewton<CoupledShooting<Drivetrain, Ramp, 2>, ClarabelQp>;

/// The section V.B problem's settings, model and collocation set.
fn ocp_parts(cfg: &Config) -> Result<(ProblemSettings, Drivetrain, Collocation<2>), ConfigError> {
    let settings = ProblemSettings::offline(cfg);
    let model = model(cfg);
    let unc = Uncertainty::from_config(cfg)?;
    let colloc = collocation(&model, initial(cfg), &unc, settings.expansion)?;
    Ok((settings, model, colloc))
}

/// The coupled variant of [`offline_ocp`].
pub fn offline_coupled_ocp(cfg: &Config) -> Result<OfflineCoupledOcp, ConfigError> {
    let (p, model, colloc) = ocp_parts(cfg)?;
    let shooting = CoupledShooting::new(model, Ramp, colloc, p.grid, p.substeps, p.weights);
    Ok(GaussNewton::new(
        shooting,
        ClarabelQp::new(p.grid.knots()),
        p.bounds[0].0,
        p.bounds[0].1,
        offline_options(cfg, OFFLINE_ITERATIONS),
    ))
}

/// The expansion of the section V.B problem: `[ocp]`'s degree and nodes, `[gpc]`'s method and
/// grid, the uncertainty.
pub fn offline_chaos(cfg: &Config) -> Result<Chaos, ConfigError> {
    chaos(
        &Uncertainty::from_config(cfg)?,
        ProblemSettings::offline(cfg).expansion,
    )
}

/// Builds the section V.B problem from `[ocp]`, `[gpc] method` and the uncertainty.
pub fn offline_ocp(cfg: &Config) -> Result<OfflineOcp, ConfigError> {
    let (p, model, colloc) = ocp_parts(cfg)?;
    let shooting = p.decoupled(model, colloc);
    Ok(GaussNewton::new(
        shooting,
        BoxQp::new(p.grid.knots()),
        p.bounds[0].0,
        p.bounds[0].1,
        offline_options(cfg, OFFLINE_ITERATIONS),
    ))
}

/// Section IV.B (`[ocp] reference = "free"`): the decoupled problem with the reference as a
/// decision variable and the expected end state held at eq. (29)'s value at the horizon.
pub type OfflineFreeOcp = EndConstrainedSqp<DecoupledShooting<Drivetrain, Ramp, 2>, 2>;

/// Builds the section IV.B variant of [`offline_ocp`].
pub fn offline_free_ocp(cfg: &Config) -> Result<OfflineFreeOcp, ConfigError> {
    let (p, model, colloc) = ocp_parts(cfg)?;
    let t = p.grid.horizon;
    Ok(EndConstrainedSqp::new(
        p.decoupled(model, colloc),
        [Ramp::angle(t), Ramp::speed(t)],
        p.bounds[0].0,
        p.bounds[0].1,
        // Without the mean-tracking residuals, the variance residuals dominate and do not vanish
        // at the optimum: Gauss-Newton converges linearly here (about 0.93 per iteration on
        // section V.B), hence more iterations than the default.
        offline_options(cfg, 400),
    ))
}

/// The offline SQP's default iteration limit: with `[ocp] hessian = "gauss-newton"`, which
/// converges linearly where the residuals do not vanish at the optimum, section V.B converges
/// in 35, the shipped two- and three-parameter problems in 102 and 195 (secant-corrected: 18,
/// 23, 21).
pub const OFFLINE_ITERATIONS: usize = 400;

/// The offline SQP's settings: `[ocp] max_iterations`, else `limit`, and `[ocp] hessian`.
pub fn offline_options(cfg: &Config, limit: usize) -> SqpOptions {
    SqpOptions {
        max_iterations: cfg.ocp.max_iterations.unwrap_or(limit),
        secant: cfg.ocp.hessian == OcpHessian::Secant,
        ..SqpOptions::default()
    }
}
