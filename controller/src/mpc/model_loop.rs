//! In-process closed loop of any model (`[plant] model`), faster than real time and without
//! IPC: the controller's MPC cycle at every control period on the measured state, the plant
//! ([`super::plant`]: RK4 under the plan the cycle returned, with its own (true) parameters and
//! the noise of a [`NoiseSpec`]). The drivetrain's start-up scenario with its ramp metrics is
//! [`super::closed_loop()`].

use super::plant::SimulatedPlant;
use super::{AnyMpc, Mode, MpcSettings};
use crate::config::{Config, ConfigError};
use crate::model::{Describe, FromParameters};
use crate::noise::NoiseSpec;
use crate::ocp::Setpoint;
use crate::propagate::PiecewiseLinear;
use std::time::Instant;

/// Settings of a closed loop of any model, in the model's time unit.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelLoopSpec {
    /// Control periods to run.
    pub steps: usize,
    /// The control period.
    pub period: f64,
    /// RK4 steps of the plant per control period.
    pub plant_substeps: usize,
    /// The plant's noise: measurement noise on the state each cycle sees, a disturbance on
    /// each input drawn every plant step (RK4 substep). Off by default.
    pub noise: NoiseSpec,
}

/// A closed loop's trajectories, one entry per control period (the state *after* it, as
/// do-mpc's closed-loop results list it).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ModelLoopResult {
    /// End time of each period.
    pub t: Vec<f64>,
    /// The true state at the end of each period.
    pub x: Vec<Vec<f64>>,
    /// The inputs applied at the start of each period (the plan's first knot, without the
    /// input disturbance).
    pub u: Vec<Vec<f64>>,
    /// Wall time of each controller cycle, ms.
    pub solve_ms: Vec<f64>,
    /// Cycles whose plan failed (the shifted previous plan was applied).
    pub failed_cycles: usize,
    /// Cycles whose plan relaxed a soft constraint.
    pub softened_cycles: usize,
    /// Cycles whose hard constraints were infeasible (counted in `failed_cycles` too).
    #[serde(skip)]
    pub infeasible_cycles: usize,
}

/// Runs `mpc` against a plant of the same model at parameters `truth` from `x0`.
pub fn run_model_loop<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    mpc: &mut AnyMpc<M, Setpoint<NX>, NX, NU, NW, NG>,
    plant: &M,
    truth: &[f64],
    x0: [f64; NX],
    spec: &ModelLoopSpec,
) -> ModelLoopResult
where
    M: Describe<NX, NU> + Copy,
{
    let mut truth = truth.to_vec();
    plant.prepare(&mut truth);
    let h = spec.period / spec.plant_substeps as f64;
    let mut sim = SimulatedPlant::new(plant, &truth, x0, &spec.noise);
    let mut out = ModelLoopResult {
        t: Vec::with_capacity(spec.steps),
        x: Vec::with_capacity(spec.steps),
        u: Vec::with_capacity(spec.steps),
        solve_ms: Vec::with_capacity(spec.steps),
        failed_cycles: 0,
        softened_cycles: 0,
        infeasible_cycles: 0,
    };
    let mut plan = mpc.plan().to_vec();
    for k in 0..spec.steps {
        let t = k as f64 * spec.period;
        let y = sim.measure();
        let clock = Instant::now();
        let outcome = mpc.step(t, y);
        out.solve_ms.push(clock.elapsed().as_secs_f64() * 1e3);
        out.failed_cycles += usize::from(!outcome.solved);
        out.softened_cycles += usize::from(outcome.solved && outcome.softened > 0);
        out.infeasible_cycles += usize::from(outcome.infeasible);
        plan.copy_from_slice(mpc.plan());
        // Split iterations: the next cycle's preparation, once the plan is out.
        mpc.prepare(t + spec.period);
        let input = PiecewiseLinear {
            start: t,
            spacing: mpc.spacing(),
            knots: &plan,
        };
        out.u.push(plan[..NU].to_vec());
        for s in 0..spec.plant_substeps {
            sim.step(t + s as f64 * h, h, &input);
        }
        out.t.push(t + spec.period);
        out.x.push(sim.state().to_vec());
    }
    out
}

/// The model's parameter vector at the configured values with `set` (name, value) replacing
/// some; an error names a value outside its range or a name that is not a parameter.
pub fn parameters_with<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    cfg: &Config,
    set: &[(String, f64)],
) -> Result<Vec<f64>, ConfigError> {
    let mut truth = cfg.parameter_vector();
    for (name, v) in set {
        let index = M::PARAMETERS.iter().position(|p| p.name == name);
        match index {
            Some(i) if M::PARAMETERS[i].accepts(*v) => truth[i] = *v,
            Some(i) => {
                let p = &M::PARAMETERS[i];
                return Err(ConfigError::Invalid {
                    key: format!("--set {name}"),
                    message: format!("must lie in [{}, {}], got {v}", p.min, p.max),
                });
            }
            None => {
                return Err(ConfigError::Invalid {
                    key: format!("--set {name}"),
                    message: format!("not a parameter of model \"{}\"", M::NAME),
                })
            }
        }
    }
    Ok(truth)
}

/// The configured controller of model `M` (`mode`) against a plant of `M` at the parameter
/// vector `truth`, from `[initial] state` (else the model's rest state at `truth`), one control
/// period per MPC interval, `steps` periods of `plant_substeps` RK4 steps with `noise`.
pub fn model_loop_at<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    mode: Mode,
    truth: &[f64],
    steps: usize,
    plant_substeps: usize,
    noise: &NoiseSpec,
) -> Result<ModelLoopResult, ConfigError>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let settings = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?;
    let mut mpc = AnyMpc::<M, Setpoint<NX>, NX, NU, NW, NG>::from_settings(&settings, mode)?;
    let plant = M::from_parameters(truth);
    let x0 = settings.initial.state(&plant, truth);
    let spec = ModelLoopSpec {
        steps,
        period: settings.problem.grid.spacing(),
        plant_substeps,
        noise: noise.clone(),
    };
    Ok(run_model_loop(&mut mpc, &plant, truth, x0, &spec))
}

/// The configured controller of model `M` (`mode`) against a plant of `M` whose parameters are
/// the configured ones with `set` (name, value) replacing some, from `[initial] state` (else
/// the model's rest state), one control period per MPC interval, without noise.
pub fn model_closed_loop<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    mode: Mode,
    set: &[(String, f64)],
    steps: usize,
    plant_substeps: usize,
) -> Result<ModelLoopResult, ConfigError>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    // The MPC first: its errors (the configuration's model) come before those of `set`.
    MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?;
    let truth = parameters_with::<M, NX, NU>(cfg, set)?;
    model_loop_at::<M, NX, NU, NW, NG>(
        cfg,
        mode,
        &truth,
        steps,
        plant_substeps,
        &NoiseSpec::default(),
    )
}
