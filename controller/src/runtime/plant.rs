//! The plant's logic without the process around it: fixed-step RK4 of any model (the one
//! integrator of [`crate::propagate::rk4_step`], as the in-process closed loops use), the held
//! plan, the watchdog, the state messages and the plant's counters. [`super::plant_loop`] wraps
//! it in a paced loop with iceoryx2 ports; tests drive it directly, faster than real time.

use super::plan::Plan;
use super::planner::model_tag;
use crate::model::Describe;
use crate::propagate::{rk4_step, Input};
use serde::{Deserialize, Serialize};
use shm_types::{
    CommandRejection, InputPlan, Measurement, ModelTag, SolverStatus, StatusFlags, MAX_INPUTS,
    MAX_STATES,
};

/// Why the plant refused a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantRejection {
    /// The command failed [`InputPlan::validate`].
    Invalid(CommandRejection),
    /// The command's plan is for another model than the plant's.
    WrongModel {
        /// The controller's model.
        controller: ModelTag,
        /// The plant's.
        plant: ModelTag,
    },
    /// The sequence number is not newer than the held command's (same controller run).
    NotNewer {
        /// The refused command's sequence number.
        seq: u64,
        /// The held command's.
        held: u64,
    },
}

impl std::fmt::Display for PlantRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Invalid(r) => write!(f, "invalid command: {r}"),
            Self::WrongModel { controller, plant } => write!(
                f,
                "the controller plans for model {controller}, this plant runs model {plant}"
            ),
            Self::NotNewer { seq, held } => {
                write!(f, "command seq {seq} is not newer than the held seq {held}")
            }
        }
    }
}

/// The plant's counters, kept by [`PlantCore`] as the commands and states pass through it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlantCounters {
    /// States published ([`PlantCore::measure`]); the last one's seq.
    pub states_published: u64,
    /// Commands accepted.
    pub commands_received: u64,
    /// Commands refused by [`InputPlan::validate`] or for another model.
    pub rejected_invalid: u64,
    /// Commands refused as not newer than the held one.
    pub rejected_not_newer: u64,
    /// Accepted commands that answered an older state than the newest one published.
    pub late_commands: u64,
    /// Entries into the watchdog state.
    pub watchdog_events: u64,
}

impl PlantCounters {
    /// Every refused command.
    pub fn commands_rejected(&self) -> u64 {
        self.rejected_invalid + self.rejected_not_newer
    }
}

/// Settings of a [`PlantCore`] of a model with `NU` inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantSettings<const NU: usize = 1> {
    /// Integration step, in the model's time unit.
    pub step: f64,
    /// No valid command for this long (wall clock, ns) -> the safe input and the watchdog flag.
    pub command_timeout_ns: u64,
    /// The actuators' limits `(low, high)` per input: applied inputs are clipped to them.
    pub limits: [(f64, f64); NU],
    /// What the watchdog applies (and the plant before its first command).
    pub safe_input: [f64; NU],
}

impl<const NU: usize> PlantSettings<NU> {
    /// The safe input of `limits`: the middle of each input's range, which the controller's
    /// first plan also holds when `[mpc] initial_input` is not given (the drivetrain's torque
    /// 0 between its symmetric limits; the CSTR's middle feed and cooling).
    pub fn midpoint(limits: &[(f64, f64); NU]) -> [f64; NU] {
        limits.map(|(lo, hi)| 0.5 * (lo + hi))
    }
}

/// The input the plant applies over one step: the held plan clipped to the limits (or the safe
/// input), plus the disturbance, which the limits do not clip.
struct Applied<'a, const NU: usize> {
    plan: Option<&'a Plan>,
    limits: &'a [(f64, f64); NU],
    safe: [f64; NU],
    disturbance: [f64; NU],
}

impl<const NU: usize> Applied<'_, NU> {
    /// The clipped input at `t`, and whether the plan asked for more than the limits.
    fn clipped(&self, t: f64) -> ([f64; NU], bool) {
        let Some(plan) = self.plan else {
            return (self.safe, false);
        };
        let mut u = [0.0; NU];
        plan.eval_into(t, &mut u);
        let mut clipped = false;
        for (v, &(lo, hi)) in u.iter_mut().zip(self.limits) {
            clipped |= *v < lo || *v > hi;
            *v = v.clamp(lo, hi);
        }
        (u, clipped)
    }
}

impl<const NU: usize> Input<NU> for Applied<'_, NU> {
    fn value(&self, t: f64) -> [f64; NU] {
        let (mut u, _) = self.clipped(t);
        for (v, w) in u.iter_mut().zip(self.disturbance) {
            *v += w;
        }
        u
    }
}

/// The simulated plant of model `M`: state, time, held plan, watchdog.
#[derive(Clone, Debug)]
pub struct PlantCore<M, const NX: usize = 2, const NU: usize = 1> {
    model: M,
    tag: ModelTag,
    params: Vec<f64>,
    settings: PlantSettings<NU>,
    x: [f64; NX],
    steps: u64,
    input: [f64; NU],
    plan: Option<Plan>,
    held_seq: u64,
    held_run: u32,
    last_command_ns: u64,
    flags: StatusFlags,
    counters: PlantCounters,
    disturbance: [f64; NU],
}

impl<M: Describe<NX, NU>, const NX: usize, const NU: usize> PlantCore<M, NX, NU> {
    /// A plant at state `x0` with true parameters `params` (prepared here for the model).
    pub fn new(model: M, params: Vec<f64>, x0: [f64; NX], settings: PlantSettings<NU>) -> Self {
        let mut prepared = params;
        model.prepare(&mut prepared);
        Self {
            model,
            tag: model_tag::<M, NX, NU>(),
            params: prepared,
            settings,
            x: x0,
            steps: 0,
            input: settings.safe_input,
            plan: None,
            held_seq: 0,
            held_run: 0,
            last_command_ns: 0,
            flags: StatusFlags::NO_COMMAND_YET,
            counters: PlantCounters::default(),
            disturbance: [0.0; NU],
        }
    }

    /// An external input added to the applied one over the next steps (process noise; a
    /// drivetrain's torque disturbance): the limits do not clip it.
    pub fn set_disturbance(&mut self, disturbance: [f64; NU]) {
        self.disturbance = disturbance;
    }

    /// The plant's model on the wire.
    pub fn model_tag(&self) -> ModelTag {
        self.tag
    }

    /// Plant time in the model's unit (steps times the step; missed wall-clock periods do not
    /// advance it).
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.settings.step
    }

    /// The step, limits, safe input and watchdog timeout.
    pub fn settings(&self) -> &PlantSettings<NU> {
        &self.settings
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The true state.
    pub fn state(&self) -> [f64; NX] {
        self.x
    }

    /// The inputs applied in the last step (at its start, clipped, without the disturbance).
    pub fn input(&self) -> [f64; NU] {
        self.input
    }

    /// Current status flags.
    pub fn flags(&self) -> StatusFlags {
        self.flags
    }

    /// Sequence number of the held command (0: none).
    pub fn held_seq(&self) -> u64 {
        self.held_seq
    }

    /// Entries into the watchdog state.
    pub fn watchdog_events(&self) -> u64 {
        self.counters.watchdog_events
    }

    /// Counters so far.
    pub fn counters(&self) -> &PlantCounters {
        &self.counters
    }

    /// The state message of the current state, with the next sequence number (counted as
    /// published): `noise` is added to the measured state (the true state stays), `extra` to
    /// the status flags.
    pub fn measure(
        &mut self,
        timestamp_ns: u64,
        noise: [f64; NX],
        extra: StatusFlags,
        run_id: u32,
    ) -> Measurement {
        self.counters.states_published += 1;
        let mut x = [0.0; MAX_STATES];
        for ((m, v), n) in x.iter_mut().zip(self.x).zip(noise) {
            *m = v + n;
        }
        let mut u = [0.0; MAX_INPUTS];
        u[..NU].copy_from_slice(&self.input);
        Measurement {
            seq: self.counters.states_published,
            plant_time: self.time(),
            timestamp_ns,
            command_seq: self.held_seq,
            flags: (self.flags | extra).0,
            run_id,
            model: self.tag,
            x,
            u,
        }
    }

    /// The true parameters (prepared for the model).
    pub fn params(&self) -> &[f64] {
        &self.params
    }

    /// Takes a command received at `now_ns` if it is valid, for this plant's model and newer
    /// than the held one. A new `run_id` (a restarted controller) resets the sequence check.
    pub fn accept(&mut self, cmd: &InputPlan, now_ns: u64) -> Result<(), PlantRejection> {
        let refused = match cmd.validate() {
            Err(r) => Some(PlantRejection::Invalid(r)),
            Ok(()) if !cmd.model.matches(&self.tag) => Some(PlantRejection::WrongModel {
                controller: cmd.model,
                plant: self.tag,
            }),
            Ok(()) => None,
        };
        if let Some(r) = refused {
            self.flags.set(StatusFlags::COMMAND_REJECTED, true);
            self.counters.rejected_invalid += 1;
            return Err(r);
        }
        if cmd.run_id == self.held_run && cmd.seq <= self.held_seq {
            self.flags.set(StatusFlags::COMMAND_REJECTED, true);
            self.counters.rejected_not_newer += 1;
            return Err(PlantRejection::NotNewer {
                seq: cmd.seq,
                held: self.held_seq,
            });
        }
        self.plan = Some(Plan::from_command(cmd));
        self.held_seq = cmd.seq;
        self.held_run = cmd.run_id;
        self.last_command_ns = now_ns;
        self.flags.set(StatusFlags::COMMAND_REJECTED, false);
        let softened = cmd.status() == Some(SolverStatus::Softened);
        self.flags.set(StatusFlags::CONSTRAINT_SOFTENED, softened);
        self.counters.commands_received += 1;
        if cmd.answers_state_seq < self.counters.states_published {
            self.counters.late_commands += 1;
        }
        Ok(())
    }

    /// The flags of a step at plant time `t` and wall clock `now_ns` (the watchdog's), and the
    /// plan to apply, if one is usable.
    fn watch(&self, t: f64, now_ns: u64) -> (StatusFlags, Option<&Plan>) {
        let mut flags = self.flags;
        for f in [
            StatusFlags::WATCHDOG,
            StatusFlags::PLAN_EXHAUSTED,
            StatusFlags::COMMAND_TIMEOUT,
            StatusFlags::NO_COMMAND_YET,
            StatusFlags::INPUT_CLIPPED,
        ] {
            flags.set(f, false);
        }
        let usable = match &self.plan {
            None => {
                flags.set(StatusFlags::NO_COMMAND_YET, true);
                None
            }
            Some(_)
                if now_ns.saturating_sub(self.last_command_ns)
                    > self.settings.command_timeout_ns =>
            {
                flags = flags | StatusFlags::WATCHDOG | StatusFlags::COMMAND_TIMEOUT;
                None
            }
            Some(plan) if !plan.covers(t) => {
                flags = flags | StatusFlags::WATCHDOG | StatusFlags::PLAN_EXHAUSTED;
                None
            }
            Some(plan) => Some(plan),
        };
        (flags, usable)
    }

    /// Advances one step, with the wall clock at `now_ns` for the command timeout. Returns the
    /// inputs applied at the step's start.
    pub fn step(&mut self, now_ns: u64) -> [f64; NU] {
        let t = self.time();
        let (mut flags, plan) = self.watch(t, now_ns);
        let entered =
            flags.contains(StatusFlags::WATCHDOG) && !self.flags.contains(StatusFlags::WATCHDOG);
        let applied = Applied {
            plan,
            limits: &self.settings.limits,
            safe: self.settings.safe_input,
            disturbance: self.disturbance,
        };
        let (u0, clipped) = applied.clipped(t);
        let x = rk4_step(
            &self.model,
            &self.x,
            t,
            self.settings.step,
            &applied,
            &self.params,
        );
        flags.set(StatusFlags::INPUT_CLIPPED, clipped);
        self.counters.watchdog_events += u64::from(entered);
        self.input = u0;
        self.x = x;
        self.steps += 1;
        self.flags = flags;
        self.input
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::Drivetrain;
    use crate::runtime::planner::{FeedforwardPlanner, Planner};
    use crate::runtime::reference::ramp;
    use shm_types::ModelTag;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    const MS: u64 = 1_000_000;

    fn plant(theta0: f64) -> PlantCore<Drivetrain> {
        let mut cfg = Config::paper();
        cfg.plant.rest_angle = theta0;
        let model = Drivetrain::new(Config::paper().plant);
        PlantCore::new(
            model,
            cfg.plant.to_vec(),
            [theta0, 0.0],
            PlantSettings {
                step: 1e-3,
                command_timeout_ns: 100 * MS,
                limits: [(-10.0, 10.0)],
                safe_input: [0.0],
            },
        )
    }

    fn command(seq: u64, start: f64, knots: &[f64]) -> InputPlan {
        let mut c = InputPlan {
            seq,
            run_id: 7,
            model: model_tag::<Drivetrain, 2, 1>(),
            plan_start: start,
            knot_spacing: 0.1,
            n_knots: knots.len() as u32,
            ..Default::default()
        };
        c.knots[..knots.len()].copy_from_slice(knots);
        c
    }

    #[test]
    fn at_rest_without_commands() {
        let mut p = plant(1.2);
        for _ in 0..100 {
            assert_eq!(p.step(0), [0.0]);
        }
        assert!(p.flags().contains(StatusFlags::NO_COMMAND_YET));
        assert!(!p.flags().contains(StatusFlags::WATCHDOG));
        assert_eq!(p.watchdog_events(), 0);
        assert!((p.state()[0] - 1.2).abs() < 1e-12 && p.state()[1].abs() < 1e-12);
        assert!((p.time() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_disturbance_acts_as_an_added_torque() {
        let mut p = plant(1.2);
        p.set_disturbance([0.3]);
        let (model, params) = (p.model, p.params.clone());
        let mut x = p.state();
        for i in 0..200 {
            assert_eq!(
                p.step(0),
                [0.0],
                "the applied torque excludes the disturbance"
            );
            x = rk4_step(&model, &x, i as f64 * 1e-3, 1e-3, &[0.3], &params);
        }
        assert!(p.state()[1] > 0.01, "{:?}", p.state());
        assert!((p.state()[0] - x[0]).abs() < 1e-14 && (p.state()[1] - x[1]).abs() < 1e-14);
    }

    #[test]
    fn commands_are_applied_and_ordered() {
        let mut p = plant(FRAC_PI_2);
        assert_eq!(p.accept(&command(2, 0.0, &[1.0, 1.0, 1.0]), 0), Ok(()));
        assert_eq!(p.step(0), [1.0]);
        assert!(p.flags().is_empty(), "{}", p.flags());
        // Older or duplicate sequence numbers of the same run are refused and flagged.
        assert_eq!(
            p.accept(&command(2, 0.0, &[2.0, 2.0]), 0),
            Err(PlantRejection::NotNewer { seq: 2, held: 2 })
        );
        assert!(p.flags().contains(StatusFlags::COMMAND_REJECTED));
        let mut bad = command(3, 0.0, &[2.0, f64::NAN]);
        assert!(matches!(p.accept(&bad, 0), Err(PlantRejection::Invalid(_))));
        bad.n_knots = 0;
        assert!(matches!(p.accept(&bad, 0), Err(PlantRejection::Invalid(_))));
        assert_eq!(p.held_seq(), 2);
        // A restarted controller (new run id) starts again at seq 1.
        let mut restarted = command(1, 0.0, &[-1.0, -1.0, -1.0]);
        restarted.run_id = 8;
        assert_eq!(p.accept(&restarted, 0), Ok(()));
        assert_eq!(p.step(0), [-1.0]);
        // Torques beyond the motor limit are clipped and flagged.
        let mut strong = command(9, 0.0, &[50.0, 50.0, 50.0]);
        strong.run_id = 8;
        assert_eq!(p.accept(&strong, 0), Ok(()));
        assert_eq!(p.step(0), [10.0]);
        assert!(p.flags().contains(StatusFlags::INPUT_CLIPPED));
        // A plan for another model is refused, naming both.
        let mut other = command(10, 0.0, &[1.0, 1.0, 1.0, 1.0]);
        other.run_id = 8;
        other.model = ModelTag::new("cstr", 4, 2).unwrap();
        let e = p.accept(&other, 0).unwrap_err();
        assert!(matches!(e, PlantRejection::WrongModel { .. }));
        assert!(e.to_string().contains("\"cstr\"") && e.to_string().contains("\"drivetrain\""));
        assert_eq!(p.held_seq(), 9);
    }

    #[test]
    fn the_core_counts_states_and_commands() {
        let mut p = plant(FRAC_PI_2);
        let s = p.measure(5, [0.25, -0.5], StatusFlags::OVERRUN, 3);
        assert_eq!((s.seq, s.timestamp_ns, s.run_id), (1, 5, 3));
        assert_eq!(s.state(), &[FRAC_PI_2 + 0.25, -0.5]);
        assert_eq!(s.validate(), Ok(()));
        assert!(StatusFlags(s.flags).contains(StatusFlags::OVERRUN | StatusFlags::NO_COMMAND_YET));
        p.measure(6, [0.0; 2], StatusFlags::NONE, 3);
        let mut c = command(1, 0.0, &[1.0, 1.0]);
        c.answers_state_seq = 2;
        p.accept(&c, 0).unwrap();
        let mut late = command(2, 0.0, &[1.0, 1.0]);
        late.answers_state_seq = 1;
        p.accept(&late, 0).unwrap();
        assert!(p.accept(&late, 0).is_err());
        assert!(p.accept(&command(3, 0.0, &[f64::NAN, 1.0]), 0).is_err());
        let k = *p.counters();
        assert_eq!(
            (k.states_published, k.commands_received, k.late_commands),
            (2, 2, 1)
        );
        assert_eq!(
            (
                k.rejected_invalid,
                k.rejected_not_newer,
                k.commands_rejected()
            ),
            (1, 1, 2)
        );
        assert_eq!(p.measure(7, [0.0; 2], StatusFlags::NONE, 3).command_seq, 2);
    }

    #[test]
    fn watchdog_on_exhausted_plan_and_on_timeout() {
        let mut p = plant(FRAC_PI_2);
        p.accept(&command(1, 0.0, &[1.0, 1.0]), 0).unwrap();
        // The plan covers [0, 0.1]: 101 steps start inside it.
        for _ in 0..101 {
            assert_eq!(p.step(0), [1.0]);
        }
        assert_eq!(p.step(0), [0.0]);
        assert!(p
            .flags()
            .contains(StatusFlags::WATCHDOG | StatusFlags::PLAN_EXHAUSTED));
        p.step(0);
        assert_eq!(p.watchdog_events(), 1, "one event per entry");
        // A fresh plan clears it; a command timeout sets it again.
        p.accept(&command(2, p.time(), &[1.0; 30]), 0).unwrap();
        assert_eq!(p.step(50 * MS), [1.0]);
        assert!(p.flags().is_empty());
        assert_eq!(p.step(101 * MS), [0.0]);
        assert!(p
            .flags()
            .contains(StatusFlags::WATCHDOG | StatusFlags::COMMAND_TIMEOUT));
        assert_eq!(p.watchdog_events(), 2);
    }

    /// The closed loop in-process: plant at 1 kHz, a new feed-forward plan every 10 ms (as the
    /// controller would send), across the rest-angle support. Also fixes the bound the system
    /// tests check: after the first second the angle stays within 0.15 rad of the reference.
    #[test]
    fn feedforward_tracks_the_reference_across_the_support() {
        let cfg = Config::paper();
        for theta0 in [FRAC_PI_4 + 0.01, FRAC_PI_2, 3.0 * FRAC_PI_4 - 0.01] {
            let mut p = plant(theta0);
            let mut planner = FeedforwardPlanner::from_config(&cfg);
            let mut worst: f64 = 0.0;
            for k in 0..10_000u64 {
                if k % 10 == 0 {
                    let mut c = command(k + 1, 0.0, &[0.0, 0.0]);
                    let out = planner.plan(p.time(), &p.state(), &mut c.knots);
                    c.n_knots = out.n_knots as u32;
                    c.knot_spacing = out.knot_spacing;
                    c.plan_start = out.plan_start;
                    p.accept(&c, k * MS).unwrap();
                }
                p.step(k * MS);
                if p.time() > 1.0 {
                    worst = worst.max((p.state()[0] - ramp(p.time()).angle).abs());
                }
            }
            assert!(worst < 0.15, "theta0 = {theta0}: worst error {worst}");
            assert_eq!(p.watchdog_events(), 0);
        }
    }
}
