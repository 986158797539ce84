//! In-process closed loop of the drivetrain's start-up scenario, faster than real time and
//! without IPC: the plant ([`super::plant`], the same simulated plant and noise model as
//! [`super::run_model_loop`]) integrated at its own rate, the controller run at its sampling
//! period, each plan applied as the plant would.

use super::plant::SimulatedPlant;
use super::{AnyMpc, Mode};
use crate::config::{Config, ConfigError};
use crate::model::{Drivetrain, Model};
use crate::model::{DAMPING, INERTIA, REST_ANGLE};
use crate::noise::{process_noise_torque, NoiseSpec};
use crate::ocp::{ChanceConstraint, Ramp, Reference};
use crate::propagate::PiecewiseLinear;

/// Settings of an in-process closed loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedLoopSpec {
    /// Simulated seconds.
    pub duration: f64,
    /// Plant integration rate, Hz.
    pub plant_hz: f64,
    /// Controller sampling rate, Hz.
    pub control_hz: f64,
    /// The plant's true rest angle.
    pub rest_angle: f64,
}

/// Disturbances of an in-process closed loop, all off by default: seeded measurement noise on
/// the states the controller sees, process noise on the plant, and a plant damping that differs
/// from the controller's model (a parameter the controller does not treat as uncertain).
///
/// The noise is the plant's [`NoiseSpec`] ([`Disturbances::noise_spec`]): the measurement
/// noise as it is, the process noise as a torque disturbance drawn every plant step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Disturbances {
    /// Seed of the noise.
    pub seed: u64,
    /// Measurement noise standard deviation of the angle, rad.
    pub angle_noise: f64,
    /// Measurement noise standard deviation of the speed, rad/s.
    pub speed_noise: f64,
    /// Process noise on the plant's acceleration: standard deviation of the speed's random walk
    /// per square-root second (white-noise torque over the inertia). Applied as a torque
    /// disturbance of standard deviation `J process_noise / sqrt(h)` held over each plant step
    /// `h` (`J` the plant's true inertia): its speed increment over a step has the standard
    /// deviation `process_noise sqrt(h)` of the random walk's. `torque_noise` is the same
    /// disturbance given by its standard deviation instead (at most one of them is nonzero).
    pub process_noise: f64,
    /// Process noise as plant-sim's `--torque-noise`: the standard deviation of the torque
    /// disturbance held over each plant step, N m (0: `process_noise` sets it). Written only
    /// when nonzero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub torque_noise: f64,
    /// The plant's damping is the configured one times this factor (1: no mismatch).
    pub damping_factor: f64,
}

impl Disturbances {
    /// The plant's noise model of these disturbances for a plant of inertia `inertia` stepped
    /// every `h` seconds: measurement noise `[angle_noise, speed_noise]`, the torque
    /// disturbance `inertia * process_noise / sqrt(h)` per plant step (or `torque_noise` when
    /// that is positive), the same seed. The
    /// draws come in the order the loop made them before the noise model was shared (angle,
    /// speed at each controller cycle, then the process noise at every plant step); the noise
    /// model draws only for a positive standard deviation, where the loop drew both measurement
    /// draws at every cycle. So a loop without noise, or with measurement noise on both states
    /// and no process noise, is unchanged bit for bit; with measurement noise on one state
    /// only, the draws differ; with process noise, the torque disturbance replaces the speed's
    /// jump after each step (the same draws, a slightly different trajectory).
    pub fn noise_spec(&self, inertia: f64, h: f64) -> NoiseSpec {
        NoiseSpec {
            measurement: vec![self.angle_noise, self.speed_noise],
            input: vec![if self.torque_noise > 0.0 {
                self.torque_noise
            } else {
                process_noise_torque(inertia, self.process_noise, h)
            }],
            seed: self.seed,
        }
    }
}

/// Whether `v` is 0 (a disturbance left out of the JSON).
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for Disturbances {
    fn default() -> Self {
        Self {
            seed: 0,
            angle_noise: 0.0,
            speed_noise: 0.0,
            process_noise: 0.0,
            torque_noise: 0.0,
            damping_factor: 1.0,
        }
    }
}

/// The true plant state against the configured chance constraints over the plant steps inside
/// their windows: a step violates when any constraint whose window holds it is violated.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Violation {
    /// Whether any plant step violated a constraint.
    pub any: bool,
    /// Violating steps over the steps inside the windows.
    pub time_fraction: f64,
    /// The largest excess over a bound, in the constrained state's units (0 without violation).
    pub max_excess: f64,
    /// Plant steps inside the windows.
    pub steps: usize,
    /// Of them, the violating ones.
    pub violating_steps: usize,
}

impl Violation {
    /// Counts the drivetrain's plant step `x` at time `t` against `constraints` (error states
    /// against the ramp).
    pub fn count(&mut self, constraints: &[ChanceConstraint], x: [f64; 2], t: f64) {
        self.count_against(constraints, x, t, &Ramp)
    }

    /// Counts step `x` of any model at time `t` against `constraints`, error states against
    /// `reference`.
    pub fn count_against<R: Reference<NX>, const NX: usize>(
        &mut self,
        constraints: &[ChanceConstraint],
        x: [f64; NX],
        t: f64,
        reference: &R,
    ) {
        let mut inside = false;
        let mut excess = 0.0f64;
        for c in constraints.iter().filter(|c| c.active_at(t)) {
            inside = true;
            excess = excess.max(c.excess(c.state.value(x, t, reference)));
        }
        if inside {
            self.steps += 1;
            if excess > 0.0 {
                self.violating_steps += 1;
                self.any = true;
                self.max_excess = self.max_excess.max(excess);
            }
        }
        self.time_fraction = self.violating_steps as f64 / self.steps.max(1) as f64;
    }
}

/// Times (s) at which [`ClosedLoopResult::posteriors`] records the adaptive MPC's posterior.
pub const POSTERIOR_SNAPSHOTS: [f64; 9] = [0.0, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0];

/// What a closed loop did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ClosedLoopResult {
    /// Root mean square angle error against eq. (29).
    pub rms_angle: f64,
    /// Root mean square speed error.
    pub rms_speed: f64,
    /// `int (angle - r1)^2 + (speed - r2)^2 dt`.
    pub cost: f64,
    /// `int u^2 dt` of the planned torque (without the process noise's disturbance).
    pub energy: f64,
    /// Final angle.
    pub final_angle: f64,
    /// Cycles whose solve failed (the shifted plan was applied).
    pub failed_cycles: usize,
    /// Controller cycles.
    pub cycles: usize,
    /// Cycles whose plan relaxed a soft chance constraint (a slack was active).
    pub softened_cycles: usize,
    /// Cycles whose hard constraints were infeasible (counted in `failed_cycles` too).
    pub infeasible_cycles: usize,
    /// With `[[constraint]]`: the true state against the constraints (`None` without).
    pub violation: Option<Violation>,
    /// `[t, angle, speed]` at every controller cycle (the state the controller measured).
    #[serde(skip)]
    pub samples: Vec<[f64; 3]>,
    /// Adaptive MPC: `[t, mean, low99, high99, ess]` of the estimate after every cycle.
    #[serde(skip)]
    pub estimates: Vec<[f64; 5]>,
    /// Adaptive MPC: the posterior weights on its grid at [`super::POSTERIOR_SNAPSHOTS`] (and at the
    /// end), as `(t, weights)`; the grid in physical units is [`ClosedLoopResult::posterior_grid`].
    #[serde(skip)]
    pub posteriors: Vec<(f64, Vec<f64>)>,
    /// The posterior grid in the parameter's physical units (adaptive MPC only).
    #[serde(skip)]
    pub posterior_grid: Vec<f64>,
}

/// Runs the loop from rest at the true rest angle, without disturbances.
pub fn closed_loop(
    cfg: &Config,
    mode: Mode,
    spec: ClosedLoopSpec,
) -> Result<ClosedLoopResult, ConfigError> {
    closed_loop_with(cfg, mode, spec, &Disturbances::default())
}

/// The oracle: a nominal MPC given the plant's true rest angle, in the loop of [`closed_loop_with`].
pub fn oracle_closed_loop(
    cfg: &Config,
    spec: ClosedLoopSpec,
    disturbances: &Disturbances,
) -> Result<ClosedLoopResult, ConfigError> {
    let mut c = cfg.clone();
    c.plant.rest_angle = spec.rest_angle;
    closed_loop_with(&c, Mode::Nominal, spec, disturbances)
}

/// Runs the loop from rest at the true rest angle with the given disturbances.
pub fn closed_loop_with(
    cfg: &Config,
    mode: Mode,
    spec: ClosedLoopSpec,
    disturbances: &Disturbances,
) -> Result<ClosedLoopResult, ConfigError> {
    closed_loop_with_parameters(cfg, mode, spec, disturbances, &[])
}

/// [`closed_loop_with`] on a plant whose parameters `(index, value)` (indices into the
/// drivetrain's parameter vector, e.g. the drawn values of every uncertain parameter) replace the
/// configured ones, after the spec's rest angle (and before the damping factor).
pub fn closed_loop_with_parameters(
    cfg: &Config,
    mode: Mode,
    spec: ClosedLoopSpec,
    disturbances: &Disturbances,
    parameters: &[(usize, f64)],
) -> Result<ClosedLoopResult, ConfigError> {
    let measure = cfg.chance_constraints();
    closed_loop_measured(cfg, mode, spec, disturbances, parameters, &measure)
}

/// [`closed_loop_with_parameters`] measured against `measure` (the configuration's own
/// constraints, or those of another controller's configuration: a controller run without them
/// is measured against them all the same).
pub(crate) fn closed_loop_measured(
    cfg: &Config,
    mode: Mode,
    spec: ClosedLoopSpec,
    disturbances: &Disturbances,
    parameters: &[(usize, f64)],
    measure: &[ChanceConstraint],
) -> Result<ClosedLoopResult, ConfigError> {
    let d = *disturbances;
    let mut mpc = AnyMpc::from_config(cfg, mode)?;
    let plant = Drivetrain::new(cfg.plant);
    let mut p = plant.nominal_parameters();
    p[REST_ANGLE] = spec.rest_angle;
    for &(i, v) in parameters {
        p[i] = v;
    }
    p[DAMPING] *= d.damping_factor;
    let constraints = measure;
    let mut violation = (!constraints.is_empty()).then(Violation::default);
    let (mut softened, mut infeasible) = (0, 0);
    let posterior_grid: Vec<f64> = mpc
        .adaptation()
        .map(|a| {
            let post = a.posterior();
            post.grid()
                .iter()
                .map(|&xi| post.distribution().to_physical(xi))
                .collect()
        })
        .unwrap_or_default();
    let mut estimates = Vec::new();
    let mut posteriors = Vec::new();
    let mut snapshot = 0;
    let h = 1.0 / spec.plant_hz;
    let noise = d.noise_spec(p[INERTIA], h);
    let mut sim = SimulatedPlant::new(&plant, &p, plant.rest_state(&p), &noise);
    let steps = (spec.duration * spec.plant_hz).round() as usize;
    let per_cycle = ((spec.plant_hz / spec.control_hz).round() as usize).max(1);
    let spacing = mpc.spacing();
    let mut plan = mpc.plan().to_vec();
    let mut plan_start = 0.0;
    let (mut cost, mut energy, mut e_angle, mut e_speed) = (0.0, 0.0, 0.0, 0.0);
    let (mut failed, mut cycles) = (0, 0);
    let mut samples = Vec::with_capacity(steps / per_cycle + 1);
    for k in 0..steps {
        let t = k as f64 * h;
        if k % per_cycle == 0 {
            let y = sim.measure();
            let outcome = mpc.step(t, y);
            samples.push([t, y[0], y[1]]);
            if let Some(e) = mpc.estimate() {
                estimates.push([t, e.mean, e.low99, e.high99, e.ess]);
                let due = POSTERIOR_SNAPSHOTS
                    .get(snapshot)
                    .is_some_and(|s| t + 1e-9 >= *s);
                if due || k + per_cycle >= steps {
                    if let Some(a) = mpc.adaptation() {
                        posteriors.push((t, a.posterior().weights().to_vec()));
                    }
                    while POSTERIOR_SNAPSHOTS
                        .get(snapshot)
                        .is_some_and(|s| t + 1e-9 >= *s)
                    {
                        snapshot += 1;
                    }
                }
            }
            cycles += 1;
            if !outcome.solved {
                failed += 1;
            }
            softened += usize::from(outcome.solved && outcome.softened > 0);
            infeasible += usize::from(outcome.infeasible);
            plan.copy_from_slice(mpc.plan());
            plan_start = t;
            // Split iterations: the next cycle's preparation, once the plan is out.
            mpc.prepare(t + per_cycle as f64 * h);
        }
        let input = PiecewiseLinear {
            start: plan_start,
            spacing,
            knots: &plan,
        };
        let u = input.scalar(t);
        let x = sim.state();
        let (da, ds) = (x[0] - Ramp::angle(t), x[1] - Ramp::speed(t));
        cost += (da * da + ds * ds) * h;
        energy += u * u * h;
        e_angle += da * da;
        e_speed += ds * ds;
        if let Some(v) = violation.as_mut() {
            v.count(constraints, x, t);
        }
        sim.step(t, h, &input);
    }
    let n = steps.max(1) as f64;
    Ok(ClosedLoopResult {
        rms_angle: (e_angle / n).sqrt(),
        rms_speed: (e_speed / n).sqrt(),
        cost,
        energy,
        final_angle: sim.state()[0],
        failed_cycles: failed,
        cycles,
        softened_cycles: softened,
        infeasible_cycles: infeasible,
        violation,
        samples,
        estimates,
        posteriors,
        posterior_grid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn run(mode: Mode, rest_angle: f64) -> ClosedLoopResult {
        let spec = ClosedLoopSpec {
            duration: 10.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle,
        };
        closed_loop(&Config::paper(), mode, spec).unwrap()
    }

    #[test]
    fn robust_mpc_tracks_the_ramp_across_the_support() {
        for theta0 in [PI / 4.0 + 0.01, PI / 2.0, 3.0 * PI / 4.0 - 0.01] {
            let r = run(Mode::Robust, theta0);
            assert_eq!(r.failed_cycles, 0, "theta0 = {theta0}: {r:?}");
            // The ramp reaches 5 pi at t = 10: the drivetrain must have followed it.
            assert!(
                (r.final_angle - Ramp::angle(10.0)).abs() < 0.5,
                "theta0 = {theta0}: {r:?}"
            );
            assert!(r.rms_angle < 0.5, "theta0 = {theta0}: {r:?}");
        }
    }

    #[test]
    fn adaptive_mpc_learns_the_rest_angle_and_tracks_like_the_oracle() {
        let cfg = Config::paper();
        let theta0 = 0.85;
        let spec = ClosedLoopSpec {
            duration: 6.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle: theta0,
        };
        let d = Disturbances {
            seed: 11,
            angle_noise: 1e-3,
            speed_noise: 1e-2,
            ..Disturbances::default()
        };
        let a = closed_loop_with(&cfg, Mode::Adaptive, spec, &d).unwrap();
        let o = oracle_closed_loop(&cfg, spec, &d).unwrap();
        let n = closed_loop_with(&cfg, Mode::Nominal, spec, &d).unwrap();
        assert_eq!(a.failed_cycles, 0, "{a:?}");
        assert_eq!(a.estimates.len(), a.cycles);
        let last = a.estimates.last().unwrap();
        assert!(last[2] <= theta0 && theta0 <= last[3], "{last:?}");
        assert!((last[1] - theta0).abs() < 0.02, "{last:?}");
        // The oracle knows the rest angle from the start; the adaptive MPC learns it within the
        // first second.
        assert!(
            a.cost < 1.1 * o.cost,
            "adaptive {} oracle {}",
            a.cost,
            o.cost
        );
        assert!(
            a.cost < 0.8 * n.cost,
            "adaptive {} nominal {}",
            a.cost,
            n.cost
        );
        assert_eq!(a.posterior_grid.len(), cfg.adaptive.grid_points);
        assert!(a.posteriors.len() >= 8, "{}", a.posteriors.len());
    }

    /// A step counts inside any constraint's window, and violates when any constraint holding it
    /// is broken; error states subtract the reference at the step's plant time.
    #[test]
    fn violations_are_counted_per_plant_step() {
        use crate::ocp::{ConstrainedState, ConstraintMethod, Tightening};
        let c = |state, upper, lower, from, until| ChanceConstraint {
            state,
            upper,
            lower,
            probability: 0.9,
            method: ConstraintMethod::Moment,
            tightening: Tightening::Cantelli,
            from,
            until,
            samples: 0,
            slack_weight: None,
        };
        let cs = [
            c(ConstrainedState::SPEED, Some(2.0), None, 1.0, 2.0),
            c(ConstrainedState::ANGLE_ERROR, None, Some(-0.5), 1.5, 3.0),
        ];
        let mut v = Violation::default();
        v.count(&cs, [0.0, 5.0], 0.5); // outside both windows
        v.count(&cs, [Ramp::angle(1.2), 2.5], 1.2); // speed 0.5 over
        v.count(&cs, [Ramp::angle(1.7) - 0.75, 1.0], 1.7); // angle error 0.25 under
        v.count(&cs, [Ramp::angle(2.5), 9.0], 2.5); // speed outside its window
        assert_eq!((v.steps, v.violating_steps), (3, 2));
        assert!(v.any);
        assert!((v.max_excess - 0.5).abs() < 1e-12);
        assert!((v.time_fraction - 2.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn disturbances_off_reproduce_the_plain_loop_and_mismatch_changes_it() {
        let cfg = Config::paper();
        let spec = ClosedLoopSpec {
            duration: 2.0,
            plant_hz: 1000.0,
            control_hz: 50.0,
            rest_angle: 1.3,
        };
        let plain = closed_loop(&cfg, Mode::Nominal, spec).unwrap();
        let off = closed_loop_with(&cfg, Mode::Nominal, spec, &Disturbances::default()).unwrap();
        assert_eq!(plain.cost, off.cost);
        let mismatch = Disturbances {
            damping_factor: 1.2,
            ..Disturbances::default()
        };
        let m = closed_loop_with(&cfg, Mode::Nominal, spec, &mismatch).unwrap();
        assert_ne!(m.cost, plain.cost);
        let noisy = Disturbances {
            seed: 4,
            speed_noise: 0.01,
            process_noise: 0.05,
            ..Disturbances::default()
        };
        let a = closed_loop_with(&cfg, Mode::Nominal, spec, &noisy).unwrap();
        let b = closed_loop_with(&cfg, Mode::Nominal, spec, &noisy).unwrap();
        assert_eq!(a.cost, b.cost, "seeded");
        assert_ne!(a.cost, plain.cost);
    }
}
