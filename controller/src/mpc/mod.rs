//! Receding-horizon control: a truncated gPC OCP re-solved every cycle from the measured state,
//! warm-started by shifting the previous plan, one (or a few) real-time Gauss-Newton iterations
//! per cycle.

use crate::config::{AdaptiveSpec, Config, ConfigError, Phases, QpKind};
pub use crate::estimate::Estimate;
use crate::estimate::{EstimatorSettings, GridPosterior, NoiseModel};
use crate::model::{Describe, Drivetrain, FromParameters, Model};
use crate::ocp::{
    BoxQp, ChanceConstrained, ChanceConstraint, ClarabelQp, ConstraintMethod, ControlGrid,
    DecoupledShooting, GaussNewton, QpSolver, Ramp, Reference, Setpoint, Shooting, SqpOptions,
};
use crate::pce::{BasisRegenerator, Chaos, Distribution, GridKind, Method};
use crate::propagate::{Initial, PiecewiseLinear};
use crate::setup::{self, Expansion, ProblemSettings, Uncertainty};

mod closed_loop;
pub mod confidence;
mod model_loop;
mod plant;
mod split;
pub(crate) use closed_loop::closed_loop_measured;
pub use closed_loop::{
    closed_loop, closed_loop_with, closed_loop_with_parameters, oracle_closed_loop,
    ClosedLoopResult, ClosedLoopSpec, Disturbances, Violation, POSTERIOR_SNAPSHOTS,
};
pub use model_loop::{
    model_closed_loop, model_loop_at, parameters_with, run_model_loop, ModelLoopResult,
    ModelLoopSpec,
};

/// Which uncertainty the controller plans against: `--mode` of `controller run` and `soak`,
/// and the `mode` of their JSON reports (the clap and serde spellings are the same).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The robust gPC MPC over the configured uncertainty (eq. 26).
    Robust,
    /// A deterministic MPC at the nominal parameters (the baseline).
    Nominal,
    /// The gPC MPC over the *posterior* of the uncertain parameter, learnt online from the
    /// measured states (`[adaptive]`): a grid posterior updated from every measured state, the
    /// basis, Gauss rule and map regenerated for it in place; the estimate and its 99% interval
    /// go out in every command.
    Adaptive,
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Mode {
    /// Parses `robust` | `nominal` | `adaptive`.
    pub fn parse(s: &str) -> Result<Self, UnknownMode> {
        <Self as clap::ValueEnum>::from_str(s, false).map_err(|_| UnknownMode(s.to_string()))
    }

    /// The config spelling.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Robust => "robust",
            Self::Nominal => "nominal",
            Self::Adaptive => "adaptive",
        }
    }
}

/// A planning mode not among [`Mode`]'s.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown mode \"{0}\" (robust | nominal | adaptive)")]
pub struct UnknownMode(pub String);

/// Outcome of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleOutcome {
    /// Whether every iteration of this cycle succeeded; if not, the plan is the shifted
    /// previous one.
    pub solved: bool,
    /// Gauss-Newton iterations done.
    pub iterations: u32,
    /// QP solver iterations in total.
    pub qp_iterations: u32,
    /// Predicted cost at the linearisation point.
    pub cost: f64,
    /// Where the cycle's time went.
    pub phases: PhaseTimes,
    /// Constraint groups (constraint, side, shooting node) whose slack was active in the last
    /// iteration: the plan relaxes a soft constraint there (0 without constraints).
    pub softened: u32,
    /// The largest slack of the last iteration, in the constrained state's units.
    pub max_slack: f64,
    /// The cycle failed because its hard constraints could not hold within the torque bounds
    /// (the QP was infeasible): the plan is the shifted previous one.
    pub infeasible: bool,
}

impl CycleOutcome {
    /// Counts a constrained real-time iteration's step (or its failure); whether it solved.
    fn count_chance_step(
        &mut self,
        result: Result<crate::ocp::ChanceStep, crate::ocp::ChanceFailure>,
    ) -> bool {
        match result {
            Ok(step) => {
                self.iterations += 1;
                self.qp_iterations += step.qp_iterations;
                (self.softened, self.max_slack) = (step.softened, step.max_slack);
                if self.cost.is_nan() {
                    self.cost = step.cost;
                }
                true
            }
            Err(failure) => {
                self.solved = false;
                self.infeasible = failure.is_infeasible();
                false
            }
        }
    }

    /// A cycle that has done nothing yet but what `phases` holds: solved until an iteration
    /// fails.
    fn started(phases: PhaseTimes) -> Self {
        Self {
            solved: true,
            iterations: 0,
            qp_iterations: 0,
            cost: f64::NAN,
            phases,
            softened: 0,
            max_slack: 0.0,
            infeasible: false,
        }
    }
}

/// Where one cycle's time went, ns (`iterations` real-time iterations summed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct PhaseTimes {
    /// Re-timing the previous plan to the measured time (the warm start) and setting the
    /// measured state.
    pub shift_ns: u64,
    /// The adaptive MPC's posterior update and basis regeneration (0 otherwise).
    pub estimate_ns: u64,
    /// The forward pass: every node with its local sensitivities, the intervals' quadratic
    /// models.
    pub linearise_ns: u64,
    /// The backward sweep into the knots' Hessian and gradient.
    pub condense_ns: u64,
    /// The chance constraints' rows: node-state sensitivities, linearised moments, screening
    /// (0 without constraints).
    pub constraints_ns: u64,
    /// The QP.
    pub qp_ns: u64,
    /// Taking the step and checking the new plan.
    pub update_ns: u64,
}

impl PhaseTimes {
    /// Adds a real-time iteration's times.
    fn add(&mut self, times: crate::ocp::IterationTimes) {
        self.linearise_ns += times.linearise_ns;
        self.condense_ns += times.condense_ns;
        self.qp_ns += times.qp_ns;
        self.update_ns += times.update_ns;
    }

    /// Adds a constrained real-time iteration's times.
    fn add_chance(&mut self, times: crate::ocp::ChanceTimes) {
        self.linearise_ns += times.linearise_ns;
        self.condense_ns += times.condense_ns;
        self.constraints_ns += times.constraints_ns;
        self.qp_ns += times.qp_ns;
        self.update_ns += times.update_ns;
    }

    /// The sum of the phases.
    pub fn total_ns(&self) -> u64 {
        self.shift_ns
            + self.estimate_ns
            + self.linearise_ns
            + self.condense_ns
            + self.constraints_ns
            + self.qp_ns
            + self.update_ns
    }
}

/// The nominal MPC's expansion: a single point (degree 0, one node).
const DETERMINISTIC: Expansion = Expansion {
    degree: 0,
    nodes: 1,
    method: Method::Projection,
    grid: GridKind::Tensor,
};

/// The shooting problem of the controller: the drivetrain's by default; any model `M` with
/// `NX` states and `NU` inputs tracking `R` (`NW = 2 NU`, `NG = NW + 1`, see
/// [`DecoupledShooting::with_inputs`]).
pub type MpcShooting<
    M = Drivetrain,
    R = Ramp,
    const NX: usize = 2,
    const NU: usize = 1,
    const NW: usize = 2,
    const NG: usize = 3,
> = DecoupledShooting<M, R, NX, NU, NW, NG>;

/// How the controller's first plan (and the plan after a reset) is made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FirstPlan<const NU: usize> {
    /// The drivetrain's computed torque of the ramp at the nominal parameters (eq. 28 solved
    /// for the torque), clipped to the bounds.
    ComputedTorque,
    /// Every knot at these inputs, clipped to the bounds.
    Hold([f64; NU]),
}

/// A receding-horizon gPC controller generic over its QP solver `Q`; the drivetrain's by
/// default, any model `M` of `NX` states and `NU` inputs tracking `R` otherwise (the const
/// parameters as in [`MpcShooting`]). The plan holds the knots input by input
/// (`plan[k * NU + j]`, input `j` at knot `k`).
pub struct Mpc<
    Q,
    M = Drivetrain,
    R = Ramp,
    const NX: usize = 2,
    const NU: usize = 1,
    const NW: usize = 2,
    const NG: usize = 3,
> {
    sqp: GaussNewton<MpcShooting<M, R, NX, NU, NW, NG>, Q>,
    plan: Vec<f64>,
    scratch: Vec<f64>,
    plan_start: Option<f64>,
    iterations: usize,
    bounds: [(f64, f64); NU],
    first: FirstPlan<NU>,
    nominal: Vec<f64>,
    adaptive: Option<Box<Adaptation<M, NX, NU>>>,
    chance: Option<Box<ChanceConstrained>>,
    qp_kind: Option<QpKind>,
    split: split::Split<NX>,
}

/// The adaptive part of an [`Mpc`]: the posterior of the uncertain parameter and the in-place
/// regeneration of the OCP's basis for it.
pub struct Adaptation<M = Drivetrain, const NX: usize = 2, const NU: usize = 1> {
    posterior: GridPosterior<M, NX, NU>,
    regen: BasisRegenerator,
    dist: Distribution,
    index: usize,
    every: usize,
    since: usize,
    values: Vec<f64>,
    regenerations: u64,
    refused: u64,
}

impl<M: Model<NX, NU> + Copy, const NX: usize, const NU: usize> Adaptation<M, NX, NU> {
    /// The estimator and regenerator of `[adaptive]` for the single uncertain parameter of
    /// `settings`, sized for its OCP.
    pub fn new<R>(settings: &MpcSettings<M, R, NX, NU>) -> Result<Self, ConfigError> {
        let unc = &settings.uncertainty;
        if unc.indices.len() != 1 {
            return Err(ConfigError::Invalid {
                key: "uncertain".into(),
                message: format!(
                    "the adaptive MPC estimates exactly one uncertain parameter, {} configured",
                    unc.indices.len()
                ),
            });
        }
        let e = settings.problem.expansion;
        if e.grid != GridKind::Tensor {
            return Err(ConfigError::Invalid {
                key: "mpc.grid".into(),
                message: "the adaptive MPC regenerates a one-dimensional Gauss rule of mpc.nodes \
                          nodes: use grid = \"tensor\" (in one dimension the Smolyak grid is the \
                          (degree + 1)-node Gauss rule, i.e. nodes = degree + 1)"
                    .into(),
            });
        }
        let a: &AdaptiveSpec = &settings.adaptive;
        if NX != 2 {
            return Err(ConfigError::Invalid {
                key: "adaptive".into(),
                message: format!(
                    "the adaptive MPC's noise model has two states (angle, speed); this model \
                     has {NX}: use mode robust or nominal"
                ),
            });
        }
        let per_state = |pair: [f64; 2]| std::array::from_fn(|s| pair[s.min(1)]);
        let estimator = EstimatorSettings {
            grid_points: a.grid_points,
            noise: NoiseModel {
                measurement_std: per_state([a.angle_noise, a.speed_noise]),
                process_std: per_state([a.angle_process, a.speed_process]),
            },
            min_std: a.min_std,
            forgetting: a.forgetting,
            max_step: a.max_step,
            max_gap: 1.0,
        };
        let model = settings.model;
        let (index, dist) = (unc.indices[0], unc.dists[0]);
        let posterior =
            GridPosterior::new(model, &model.nominal_parameters(), index, dist, estimator)
                .map_err(|e| ConfigError::Invalid {
                    key: "adaptive".into(),
                    message: e.to_string(),
                })?;
        Ok(Self {
            regen: BasisRegenerator::new(a.grid_points, e.degree, e.nodes),
            posterior,
            dist,
            index,
            every: a.every,
            since: 0,
            values: vec![0.0; e.nodes],
            regenerations: 0,
            refused: 0,
        })
    }

    /// Regenerates the basis, Gauss rule and map for the current posterior and installs them in
    /// the OCP. A refused regeneration (a measure with too few support points) keeps the previous
    /// ones. Allocates nothing.
    /// The posterior observes `x` at `t` under `applied`; every `[adaptive] every`
    /// observations the OCP's basis is regenerated for it.
    fn observe<R: Reference<NX>, const NW: usize, const NG: usize>(
        &mut self,
        t: f64,
        x: [f64; NX],
        applied: &PiecewiseLinear<'_>,
        shooting: &mut MpcShooting<M, R, NX, NU, NW, NG>,
    ) {
        self.posterior.observe(t, x, applied);
        self.since += 1;
        if self.since >= self.every {
            self.since = 0;
            self.regenerate(shooting);
        }
    }

    fn regenerate<R: Reference<NX>, const NW: usize, const NG: usize>(
        &mut self,
        shooting: &mut MpcShooting<M, R, NX, NU, NW, NG>,
    ) -> bool {
        if self
            .regen
            .regenerate(self.posterior.grid(), self.posterior.weights())
            .is_err()
        {
            self.refused += 1;
            return false;
        }
        for (v, &xi) in self.values.iter_mut().zip(self.regen.nodes()) {
            *v = self.dist.to_physical(xi);
        }
        let ok = shooting.set_nodes(self.index, &self.values, self.regen.map(), self.regen.psi());
        if ok {
            self.regenerations += 1;
        } else {
            self.refused += 1;
        }
        ok
    }

    /// The posterior.
    pub fn posterior(&self) -> &GridPosterior<M, NX, NU> {
        &self.posterior
    }

    /// The current Gauss nodes of the OCP, in the parameter's physical units.
    pub fn nodes(&self) -> &[f64] {
        &self.values
    }

    /// Regenerations done and refused.
    pub fn regenerations(&self) -> (u64, u64) {
        (self.regenerations, self.refused)
    }
}

/// The typed settings of the receding-horizon controller, taken once from a [`Config`]: the
/// model, the uncertainty, the `[mpc]` problem, the real-time iteration and QP, the chance
/// constraints and `[adaptive]`.
#[derive(Clone, Debug)]
pub struct MpcSettings<M = Drivetrain, R = Ramp, const NX: usize = 2, const NU: usize = 1> {
    /// The model at the configured nominal parameters.
    pub model: M,
    /// What the cost tracks (eq. 25's `r`).
    pub reference: R,
    /// The initial state the OCP is built from (`[initial]`; each cycle then sets the
    /// measured one).
    pub initial: Initial<NX>,
    /// How the first plan is made.
    pub first_plan: FirstPlan<NU>,
    /// The configured uncertainty (robust and adaptive planning).
    pub uncertainty: Uncertainty,
    /// The `[mpc]` shooting problem.
    pub problem: ProblemSettings<NX, NU>,
    /// Gauss-Newton iterations per cycle.
    pub iterations: usize,
    /// Halvings of a real-time iteration's step allowed when its cost rises
    /// ([`crate::ocp::SqpOptions::rti_backtracking`]).
    pub backtracking: usize,
    /// Each input's scale for the QP ([`GaussNewton::set_scale`]; `None`: unscaled).
    pub input_scale: Option<[f64; NU]>,
    /// The real-time QP solver.
    pub qp: QpKind,
    /// Whole or split real-time iterations (`[mpc] phases`).
    pub phases: Phases,
    /// `[[constraint]]`.
    pub constraints: Vec<ChanceConstraint>,
    /// `[adaptive]`.
    pub adaptive: AdaptiveSpec,
}

impl MpcSettings {
    /// The settings of a validated `cfg`.
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        Ok(Self {
            model: setup::model(cfg),
            reference: Ramp,
            initial: setup::initial(cfg),
            first_plan: FirstPlan::ComputedTorque,
            uncertainty: Uncertainty::from_config(cfg)?,
            problem: ProblemSettings::real_time(cfg),
            iterations: cfg.mpc.iterations,
            backtracking: cfg.mpc.backtracking,
            input_scale: None,
            qp: cfg.mpc.qp,
            phases: cfg.mpc.phases,
            constraints: cfg.chance_constraints(),
            adaptive: cfg.adaptive.clone(),
        })
    }
}

impl<M, const NX: usize, const NU: usize> MpcSettings<M, Setpoint<NX>, NX, NU>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    /// The settings of a validated `cfg` for its model `M` (`[plant] model`), tracking the
    /// `[mpc] setpoint`s: the model at the configured parameters, `[initial] state` (else the
    /// model's rest state), the first plan held at `[mpc] initial_input` (else the bounds'
    /// midpoints).
    pub fn for_model(cfg: &Config) -> Result<Self, ConfigError> {
        if cfg.model.name() != M::NAME {
            return Err(ConfigError::Invalid {
                key: "plant.model".into(),
                message: format!(
                    "the configuration is for model \"{}\", not \"{}\"",
                    cfg.model.name(),
                    M::NAME
                ),
            });
        }
        let m = &cfg.mpc;
        let setpoint = std::array::from_fn(|s| {
            let name = M::STATES[s].name;
            m.setpoint
                .as_ref()
                .and_then(|sp| sp.get(name))
                .copied()
                .unwrap_or(0.0)
        });
        let problem = ProblemSettings::for_model(cfg);
        let hold = std::array::from_fn(|j| match &m.initial_input {
            Some(u) => u[j],
            None => 0.5 * (problem.bounds[j].0 + problem.bounds[j].1),
        });
        let initial = match &cfg.initial.state {
            Some(x) => Initial(std::array::from_fn(|s| Some(x[s]))),
            None => Initial::rest(),
        };
        Ok(Self {
            model: M::from_parameters(&cfg.parameter_vector()),
            reference: Setpoint(setpoint),
            initial,
            first_plan: FirstPlan::Hold(hold),
            uncertainty: Uncertainty::from_config(cfg)?,
            problem,
            iterations: m.iterations,
            backtracking: m.backtracking,
            // Half the range of each input's bounds, as do-mpc's example scales its inputs.
            input_scale: Some(std::array::from_fn(|j| {
                0.5 * (problem.bounds[j].1 - problem.bounds[j].0)
            })),
            qp: m.qp,
            phases: m.phases,
            constraints: cfg.chance_constraints(),
            adaptive: cfg.adaptive.clone(),
        })
    }
}

impl<M, R, const NX: usize, const NU: usize> MpcSettings<M, R, NX, NU>
where
    M: Model<NX, NU> + Copy,
    R: Reference<NX> + Copy,
{
    /// The real-time QP can impose the constraints: the box QP (`[mpc] qp = "box"`) has box
    /// bounds only and refuses `[[constraint]]` (an error naming `mpc.qp`). A file with
    /// constraints and no `qp` key gets Clarabel ([`Config::from_toml`]); a [`Config`] built
    /// in code keeps whatever `mpc.qp` it was given.
    pub fn check_qp(&self) -> Result<(), ConfigError> {
        if !self.constraints.is_empty() && self.qp == QpKind::Box {
            return Err(ConfigError::Invalid {
                key: "mpc.qp".into(),
                message: "the box QP cannot impose [[constraint]] (it has box bounds only): set \
                          qp = \"clarabel\" (the default with constraints: remove the key) or \
                          remove the constraints"
                    .into(),
            });
        }
        Ok(())
    }

    /// The truncated OCP: the configured uncertainty (robust, adaptive) or none (nominal), the
    /// measured state as a deterministic initial state, the ramp in plant time.
    pub fn shooting<const NW: usize, const NG: usize>(
        &self,
        mode: Mode,
    ) -> Result<MpcShooting<M, R, NX, NU, NW, NG>, ConfigError> {
        let colloc = match mode {
            Mode::Robust | Mode::Adaptive => setup::collocation(
                &self.model,
                self.initial,
                &self.uncertainty,
                self.problem.expansion,
            )?,
            Mode::Nominal => setup::collocation(
                &self.model,
                Initial::rest(),
                &Uncertainty::none(),
                DETERMINISTIC,
            )?,
        };
        Ok(self.problem.shooting(self.model, self.reference, colloc))
    }

    /// The expansion of `mode`'s OCP: the prior's, or a single point for the nominal MPC.
    pub fn chaos(&self, mode: Mode) -> Result<Chaos, ConfigError> {
        match mode {
            Mode::Robust | Mode::Adaptive => {
                setup::chaos(&self.uncertainty, self.problem.expansion)
            }
            Mode::Nominal => setup::chaos(&Uncertainty::none(), DETERMINISTIC),
        }
    }

    /// The chance constraints of `mode`'s controller, refused where the mode cannot keep them:
    /// the adaptive MPC regenerates its basis for the posterior, while the `quantile`
    /// method's germ samples are drawn once from the prior.
    fn chance_constrained<const NW: usize, const NG: usize>(
        &self,
        mode: Mode,
        shooting: &MpcShooting<M, R, NX, NU, NW, NG>,
    ) -> Result<Option<Box<ChanceConstrained>>, ConfigError> {
        if self.constraints.is_empty() {
            return Ok(None);
        }
        let quantile = self
            .constraints
            .iter()
            .any(|c| c.method == ConstraintMethod::Quantile);
        if quantile && mode == Mode::Adaptive {
            return Err(ConfigError::Invalid {
                key: "constraint.method".into(),
                message: "\"quantile\" reads its quantiles from samples of the prior; the \
                          adaptive MPC replaces the prior by its posterior (use \"moment\")"
                    .into(),
            });
        }
        let chaos = self.chaos(mode)?;
        ChanceConstrained::new(&self.constraints, shooting, &chaos)
            .map(|c| Some(Box::new(c)))
            .map_err(|e| ConfigError::Invalid {
                key: "constraint".into(),
                message: e.to_string(),
            })
    }

    /// The QP solver of [`MpcSettings::qp`] for `n` knots.
    fn qp_solver(&self, n: usize) -> Box<dyn QpSolver> {
        match self.qp {
            QpKind::Box => Box::new(BoxQp::new(n)),
            QpKind::Clarabel => Box::new(ClarabelQp::new(n)),
        }
    }
}

/// The controller with the QP solver chosen at run time (`[mpc] qp`), behind one trait object:
/// the drivetrain's by default, any model's with the const parameters of [`Mpc`].
pub type AnyMpc<
    M = Drivetrain,
    R = Ramp,
    const NX: usize = 2,
    const NU: usize = 1,
    const NW: usize = 2,
    const NG: usize = 3,
> = Mpc<Box<dyn QpSolver>, M, R, NX, NU, NW, NG>;

impl AnyMpc {
    /// Builds the configured controller.
    ///
    /// ```
    /// use controller::config::Config;
    /// use controller::mpc::{AnyMpc, Mode};
    ///
    /// // The paper's drivetrain start-up, robust over the uncertain rest angle.
    /// let cfg = Config::paper();
    /// let mut mpc = AnyMpc::from_config(&cfg, Mode::Robust)?;
    /// // One real-time iteration at t = 0 from the state (angle, speed) = (0, 0).
    /// let outcome = mpc.cycle(0.0, [0.0, 0.0]);
    /// assert!(outcome.solved);
    /// let torque = mpc.plan()[0];
    /// assert!(torque.is_finite() && torque > 0.0, "the start-up drives forward: {torque}");
    /// # Ok::<(), controller::config::ConfigError>(())
    /// ```
    pub fn from_config(cfg: &Config, mode: Mode) -> Result<Self, ConfigError> {
        Self::from_settings(&MpcSettings::from_config(cfg)?, mode)
    }
}

impl<M, R, const NX: usize, const NU: usize, const NW: usize, const NG: usize>
    AnyMpc<M, R, NX, NU, NW, NG>
where
    M: Model<NX, NU> + Copy,
    R: Reference<NX> + Copy,
{
    /// Builds the controller of `settings` for `mode`.
    pub fn from_settings(
        settings: &MpcSettings<M, R, NX, NU>,
        mode: Mode,
    ) -> Result<Self, ConfigError> {
        let shooting = settings.shooting(mode)?;
        let n = shooting.controls();
        let adaptive = match mode {
            Mode::Adaptive => Some(Box::new(Adaptation::new(settings)?)),
            _ => None,
        };
        settings.check_qp()?;
        let chance = settings.chance_constrained(mode, &shooting)?;
        let qp = settings.qp_solver(n);
        let mut mpc = Mpc::with_plan(
            shooting,
            qp,
            settings.problem.bounds,
            settings.first_plan,
            settings.iterations,
        )
        .with_adaptation(adaptive)
        .with_constraints(chance)
        .with_phases(settings.phases);
        mpc.qp_kind = Some(settings.qp);
        mpc.sqp.options.rti_backtracking = settings.backtracking;
        if let Some(scale) = settings.input_scale {
            let n = mpc.plan.len();
            mpc.sqp.set_scale((0..n).map(|k| scale[k % NU]).collect());
            mpc.sqp.prime(&mpc.plan);
        }
        Ok(mpc)
    }
}

/// Builds the robust and the nominal MPC of the configured model ([`MpcSettings::for_model`])
/// to report a configuration they refuse (e.g. the box QP with `[[constraint]]`) before any
/// closed loop runs.
pub fn check_model_mpc(cfg: &Config) -> Result<(), ConfigError> {
    fn build<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
        cfg: &Config,
    ) -> Result<(), ConfigError>
    where
        M: Describe<NX, NU> + FromParameters + Copy,
    {
        let settings = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?;
        for mode in [Mode::Robust, Mode::Nominal] {
            AnyMpc::<M, Setpoint<NX>, NX, NU, NW, NG>::from_settings(&settings, mode)?;
        }
        Ok(())
    }
    match cfg.model {
        crate::model::ModelKind::Drivetrain => build::<Drivetrain, 2, 1, 2, 3>(cfg),
        crate::model::ModelKind::Cstr => build::<crate::model::Cstr, 4, 2, 4, 5>(cfg),
    }
}

/// The truncated OCP of `[mpc]` for `mode` ([`MpcSettings::shooting`]).
pub fn mpc_shooting(cfg: &Config, mode: Mode) -> Result<MpcShooting, ConfigError> {
    MpcSettings::from_config(cfg)?.shooting(mode)
}

impl<Q: QpSolver> Mpc<Q> {
    /// A drivetrain controller whose first plan is the computed torque of the nominal model,
    /// within `torque_bounds`, doing `iterations` real-time Gauss-Newton iterations per cycle.
    pub fn new(shooting: MpcShooting, qp: Q, torque_bounds: (f64, f64), iterations: usize) -> Self {
        Self::with_plan(
            shooting,
            qp,
            [torque_bounds],
            FirstPlan::ComputedTorque,
            iterations,
        )
    }
}

impl<Q, M, R, const NX: usize, const NU: usize, const NW: usize, const NG: usize>
    Mpc<Q, M, R, NX, NU, NW, NG>
where
    Q: QpSolver,
    M: Model<NX, NU> + Copy,
    R: Reference<NX> + Copy,
{
    /// A controller of any model whose first plan is `first` within `bounds` (per input),
    /// doing `iterations` real-time Gauss-Newton iterations per cycle.
    pub fn with_plan(
        shooting: MpcShooting<M, R, NX, NU, NW, NG>,
        qp: Q,
        bounds: [(f64, f64); NU],
        first: FirstPlan<NU>,
        iterations: usize,
    ) -> Self {
        let grid = shooting.grid();
        let nominal = shooting.model().nominal_parameters();
        let n = shooting.controls();
        let mut plan = vec![0.0; n];
        fill_first_plan(&mut plan, first, &grid, &nominal, &bounds, 0.0);
        let options = SqpOptions {
            max_iterations: iterations,
            ..SqpOptions::default()
        };
        let mut sqp = GaussNewton::new(shooting, qp, 0.0, 0.0, options);
        for (k, (lo, hi)) in sqp.lower.iter_mut().zip(sqp.upper.iter_mut()).enumerate() {
            (*lo, *hi) = bounds[k % NU];
        }
        // The QP solver set up on the first plan's problem (from rest at the nodes).
        sqp.prime(&plan);
        Self {
            sqp,
            scratch: vec![0.0; n],
            plan,
            plan_start: None,
            iterations,
            bounds,
            first,
            nominal,
            adaptive: None,
            chance: None,
            qp_kind: None,
            split: split::Split::new(n),
        }
    }

    /// The QP solver chosen by `[mpc] qp`, for a controller built from [`MpcSettings`] (`None`
    /// for one built by [`Mpc::new`] with a solver of its own).
    pub fn qp(&self) -> Option<QpKind> {
        self.qp_kind
    }

    /// The OCP's number of gPC nodes.
    pub fn nodes(&self) -> usize {
        self.sqp.shooting.collocation().nodes()
    }

    /// Imposes chance constraints (or none, with `None`) in every real-time iteration.
    pub fn with_constraints(mut self, chance: Option<Box<ChanceConstrained>>) -> Self {
        self.chance = chance;
        self
    }

    /// The chance constraints, if any.
    pub fn constraints(&self) -> Option<&ChanceConstrained> {
        self.chance.as_deref()
    }

    /// Makes the controller adaptive (or not, with `None`): the OCP's basis is regenerated at
    /// once for the posterior (the prior at start-up).
    pub fn with_adaptation(mut self, adaptation: Option<Box<Adaptation<M, NX, NU>>>) -> Self {
        self.adaptive = adaptation;
        if let Some(a) = self.adaptive.as_deref_mut() {
            a.regenerate(&mut self.sqp.shooting);
        }
        self
    }

    /// The adaptive part, if any.
    pub fn adaptation(&self) -> Option<&Adaptation<M, NX, NU>> {
        self.adaptive.as_deref()
    }

    /// The current estimate of an adaptive controller.
    pub fn estimate(&self) -> Option<Estimate> {
        self.adaptation().map(|a| a.posterior.estimate())
    }

    /// Forgets the warm start: the next plan starts again from the computed torque at `t` (and
    /// a constrained QP from its cold start); an
    /// adaptive controller's posterior returns to the prior (and its basis with it). For a
    /// plant restart (a new plant run whose clock starts again), which the controller cycle
    /// decides and passes down (`runtime::Planner::reset`). Allocates nothing.
    pub fn reset(&mut self, t: f64) {
        let grid = self.sqp.shooting.grid();
        fill_first_plan(
            &mut self.plan,
            self.first,
            &grid,
            &self.nominal,
            &self.bounds,
            t,
        );
        self.plan_start = None;
        self.split.forget(&self.plan);
        if let Some(chance) = self.chance.as_deref_mut() {
            chance.forget_warm_start();
        }
        if let Some(a) = self.adaptive.as_deref_mut() {
            a.posterior.reset();
            a.since = 0;
            a.regenerate(&mut self.sqp.shooting);
        }
    }

    /// The current plan's knots (input by input: `plan()[k * NU + j]`), starting at the time
    /// of the last cycle.
    pub fn plan(&self) -> &[f64] {
        &self.plan
    }

    /// Replaces the plan, the next cycle's warm start (and the input in force when it starts),
    /// with `plan` (knots as [`Mpc::plan`]'s, within the bounds): for an offline solve that
    /// relaxes the real-time iteration's step ([`crate::offline::setpoint::converged_plan`]).
    pub fn set_plan(&mut self, plan: &[f64]) {
        self.plan.copy_from_slice(plan);
        self.split.forget(&self.plan);
    }

    /// Knot spacing.
    pub fn spacing(&self) -> f64 {
        self.sqp.shooting.grid().spacing()
    }

    /// Re-times the previous plan to start at `t`: linear interpolation, the last knot held,
    /// input by input.
    fn shift_plan(&mut self, t: f64) {
        let Some(start) = self.plan_start else { return };
        let n = self.plan.len() / NU;
        let spacing = self.spacing();
        for k in 0..n {
            let s = ((t - start) / spacing + k as f64).clamp(0.0, (n - 1) as f64);
            let a = (s.floor() as usize).min(n - 2);
            let w = s - a as f64;
            for j in 0..NU {
                let (left, right) = (self.plan[a * NU + j], self.plan[(a + 1) * NU + j]);
                self.scratch[k * NU + j] = (1.0 - w) * left + w * right;
            }
        }
        self.plan.copy_from_slice(&self.scratch);
    }

    /// One cycle at plant time `t` from the measured state `x`: shift the warm start, then
    /// real-time Gauss-Newton iterations. A failed iteration keeps the shifted plan. Allocates
    /// nothing (Clarabel's own solve aside, see the README).
    pub fn cycle(&mut self, t: f64, x: [f64; NX]) -> CycleOutcome {
        let mut phases = PhaseTimes::default();
        let clock = std::time::Instant::now();
        if let Some(a) = self.adaptive.as_deref_mut() {
            // The torque applied since the last cycle is the last plan, from its start.
            let applied = PiecewiseLinear {
                start: self.plan_start.unwrap_or(t),
                spacing: self.sqp.shooting.grid().spacing(),
                knots: &self.plan,
            };
            a.observe(t, x, &applied, &mut self.sqp.shooting);
        }
        phases.estimate_ns = clock.elapsed().as_nanos() as u64;
        self.whole_iterations(t, x, phases)
    }

    /// The cycle after the posterior's update: the warm start shifted to `t`, the measured
    /// state set, then the configured real-time iterations.
    fn whole_iterations(&mut self, t: f64, x: [f64; NX], phases: PhaseTimes) -> CycleOutcome {
        let clock = std::time::Instant::now();
        self.set_up(t, x);
        let mut outcome = CycleOutcome::started(phases);
        outcome.phases.shift_ns = clock.elapsed().as_nanos() as u64;
        for _ in 0..self.iterations {
            if !self.iterate(&mut outcome, t) {
                break;
            }
        }
        self.accept_plan(&mut outcome);
        outcome
    }

    /// The warm start shifted to `t` (into the scratch plan too) and the measured (or
    /// predicted) state `x` set as every node's initial state.
    fn set_up(&mut self, t: f64, x: [f64; NX]) {
        self.shift_plan(t);
        self.plan_start = Some(t);
        let shooting = &mut self.sqp.shooting;
        shooting.set_initial_state(x);
        shooting.set_time_offset(t);
        // The input in force at t (the shifted plan's first knot) anchors the rate penalty's
        // first change, as do-mpc's rterm weighs u_0 - u_prev (no effect without rate weights).
        shooting.set_previous_input(Some(&self.plan[..NU]));
        self.scratch.copy_from_slice(&self.plan);
    }

    /// One real-time iteration on the scratch plan (with the chance constraints, if any),
    /// counted into `outcome`; `false` when it failed.
    fn iterate(&mut self, outcome: &mut CycleOutcome, t: f64) -> bool {
        if let Some(chance) = self.chance.as_deref_mut() {
            let reference = *self.sqp.shooting.reference();
            let result =
                chance.real_time_iteration(&mut self.sqp, &mut self.scratch, &reference, t);
            outcome.phases.add_chance(chance.times());
            return outcome.count_chance_step(result);
        }
        let result = self.sqp.real_time_iteration(&mut self.scratch);
        outcome.phases.add(self.sqp.iteration_times());
        match result {
            Ok((cost, qp)) => {
                outcome.iterations += 1;
                outcome.qp_iterations += qp;
                if outcome.cost.is_nan() {
                    outcome.cost = cost;
                }
                true
            }
            Err(_) => {
                outcome.solved = false;
                false
            }
        }
    }

    /// The scratch plan becomes the plan if the cycle solved and it is finite (else the
    /// shifted plan stays, and the cycle counts as failed).
    fn accept_plan(&mut self, outcome: &mut CycleOutcome) {
        let clock = std::time::Instant::now();
        if outcome.solved && self.scratch.iter().all(|u| u.is_finite()) {
            self.plan.copy_from_slice(&self.scratch);
        } else {
            outcome.solved = false;
        }
        outcome.phases.update_ns += clock.elapsed().as_nanos() as u64;
    }
}

/// The first plan on the shooting grid from plant time `t` (see [`FirstPlan`]), clipped to
/// the bounds, written in place (no allocation: a plant restart resets the warm start inside
/// the cycle).
fn fill_first_plan<const NU: usize>(
    plan: &mut [f64],
    first: FirstPlan<NU>,
    grid: &ControlGrid,
    nominal: &[f64],
    bounds: &[(f64, f64); NU],
    t: f64,
) {
    for (i, u) in plan.iter_mut().enumerate() {
        let (k, j) = (i / NU, i % NU);
        let value = match first {
            FirstPlan::Hold(hold) => hold[j],
            FirstPlan::ComputedTorque => {
                let tk = t + grid.knot_time(k);
                Drivetrain::inverse_dynamics(
                    Ramp::angle(tk),
                    Ramp::speed(tk),
                    Ramp::acceleration(tk),
                    nominal,
                )
            }
        };
        *u = value.clamp(bounds[j].0, bounds[j].1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::REST_ANGLE;
    use crate::ocp::{Ramp, Shooting};
    use crate::paper::paper_rest_angle;
    use nalgebra::DMatrix;

    /// The OCP updated in place by `set_nodes` equals one built from scratch on the same nodes,
    /// map and orthonormal norms: cost, gradient and Gauss-Newton Hessian.
    #[test]
    fn regenerated_ocp_equals_a_freshly_built_one() {
        let cfg = Config::paper();
        let m = &cfg.mpc;
        let mut updated = mpc_shooting(&cfg, Mode::Robust).unwrap();
        use crate::ocp::CostWeights;
        use crate::propagate::Collocation;
        let g = 300;
        let grid: Vec<f64> = (0..g)
            .map(|i| -1.0 + (i as f64 + 0.5) * 2.0 / g as f64)
            .collect();
        let w: Vec<f64> = grid
            .iter()
            .map(|x| (-0.5 * ((x + 0.6) / 0.08f64).powi(2)).exp())
            .collect();
        let mut regen = BasisRegenerator::new(g, m.degree, m.nodes);
        regen.regenerate(&grid, &w).unwrap();
        let dist = paper_rest_angle();
        let values: Vec<f64> = regen.nodes().iter().map(|&x| dist.to_physical(x)).collect();
        assert!(updated.set_nodes(REST_ANGLE, &values, regen.map(), regen.psi()));
        let model = setup::model(&cfg);
        let (p, q) = (m.degree + 1, m.nodes);
        let params: Vec<Vec<f64>> = values
            .iter()
            .map(|&v| {
                let mut pv = model.nominal_parameters();
                pv[REST_ANGLE] = v;
                model.prepare(&mut pv);
                pv
            })
            .collect();
        let colloc = Collocation {
            x0: params.iter().map(|pv| model.rest_state(pv)).collect(),
            params,
            map: DMatrix::from_fn(p, q, |i, j| regen.map()[i * q + j]),
            psi: DMatrix::from_fn(q, p, |j, i| regen.psi()[j * p + i]),
            norms: vec![1.0; p],
        };
        let grid_c = ControlGrid {
            horizon: m.horizon,
            intervals: m.intervals,
        };
        let weights =
            CostWeights::single_input(m.epsilon, [m.q_weights[0], m.q_weights[1]], m.r_weight);
        let mut fresh = DecoupledShooting::new(model, Ramp, colloc, grid_c, m.substeps, weights);
        let x0 = [0.9, 0.3];
        updated.set_initial_state(x0);
        fresh.set_initial_state(x0);
        let u: Vec<f64> = (0..grid_c.knots()).map(|k| 0.5 + 0.1 * k as f64).collect();
        let (a, b) = (updated.evaluate(&u, true), fresh.evaluate(&u, true));
        assert!((a - b).abs() <= 1e-12 * b.abs(), "{a} {b}");
        for (x, y) in updated.gradient().iter().zip(fresh.gradient()) {
            assert!((x - y).abs() <= 1e-11 * (1.0 + y.abs()));
        }
        for (x, y) in updated.hessian().iter().zip(fresh.hessian()) {
            assert!((x - y).abs() <= 1e-11 * (1.0 + y.abs()));
        }
    }

    #[test]
    fn adaptive_mpc_estimates_and_a_restart_returns_to_the_prior() {
        let cfg = Config::paper();
        let mut mpc = AnyMpc::from_config(&cfg, Mode::Adaptive).unwrap();
        let prior = mpc.estimate().unwrap();
        assert!(AnyMpc::from_config(&cfg, Mode::Robust)
            .unwrap()
            .estimate()
            .is_none());
        // Feed the states of a plant at rest angle 1.1 under the MPC's own plans.
        let spec = ClosedLoopSpec {
            duration: 2.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle: 1.1,
        };
        let run = closed_loop(&cfg, Mode::Adaptive, spec).unwrap();
        let last = run.estimates.last().unwrap();
        assert!((last[1] - 1.1).abs() < 0.02, "{last:?}");
        for [t, a, s] in &run.samples[..50] {
            mpc.cycle(*t, [*a, *s]);
        }
        let learnt = mpc.estimate().unwrap();
        assert!(learnt.std < 0.2 * prior.std, "{learnt:?}");
        // The OCP's Gauss nodes follow the posterior: all of them near the truth (the prior's
        // Legendre nodes spread over 1.42 rad), the middle one closest.
        let nodes = mpc.adaptation().unwrap().nodes().to_vec();
        assert!(nodes.iter().all(|v| (v - 1.1).abs() < 0.2), "{nodes:?}");
        assert!((nodes[2] - 1.1).abs() < 0.05, "{nodes:?}");
        // The plant restarts: the clock goes back, the posterior returns to the prior.
        mpc.reset(0.0);
        mpc.cycle(0.0, [cfg.plant.rest_angle, 0.0]);
        assert_eq!(mpc.estimate().unwrap(), prior);
        assert_eq!(Mode::parse("adaptive"), Ok(Mode::Adaptive));
        assert_eq!(Mode::Adaptive.name(), "adaptive");
    }

    #[test]
    fn adaptive_mode_needs_one_uncertain_parameter() {
        let cfg = Config::from_toml("uncertain = []").unwrap();
        let e = AnyMpc::from_config(&cfg, Mode::Adaptive).err().unwrap();
        assert!(e.to_string().contains("uncertain"), "{e}");
    }

    /// The real-time core was rewritten (local sensitivities, the cost as a quadratic form in
    /// the node values, condensing by backward recursion, one vectorised drivetrain kernel); the
    /// closed loop it drives must not change. Tracking costs of the previous implementation
    /// (forward sensitivities to every knot, per-coefficient residual rows), printed to 16 digits
    /// by the same in-process loop before the rewrite: 10 s, 1 kHz plant, 100 Hz control.
    #[test]
    fn closed_loop_costs_equal_those_before_the_rewrite() {
        use std::f64::consts::FRAC_PI_4;
        let before = [
            (FRAC_PI_4 + 0.01, 3.220988873052083, 3.443958499272133),
            (2.0 * FRAC_PI_4, 0.3430381711053765, 0.3712376666875096),
            (3.0 * FRAC_PI_4 - 0.01, 2.039841087935635, 1.940212520396096),
        ];
        let cfg = Config::paper();
        for (rest_angle, robust, nominal) in before {
            let spec = ClosedLoopSpec {
                duration: 10.0,
                plant_hz: 1000.0,
                control_hz: 100.0,
                rest_angle,
            };
            for (mode, want) in [(Mode::Robust, robust), (Mode::Nominal, nominal)] {
                let got = closed_loop(&cfg, mode, spec).unwrap().cost;
                assert!(
                    (got - want).abs() <= 1e-6 * want,
                    "{mode:?} at {rest_angle}: {got} vs {want} before"
                );
            }
        }
    }
}
