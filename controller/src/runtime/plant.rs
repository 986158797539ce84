//! The plant's logic without the process around it: fixed-step RK4 of a model, the held plan,
//! the watchdog, the state messages and the plant's counters. [`super::plant_loop`] wraps it in
//! a paced loop with iceoryx2 ports; tests drive it directly, faster than real time.

use super::plan::Plan;
use crate::model::Model;
use serde::{Deserialize, Serialize};
use shm_types::{Command, CommandRejection, PlantState, SolverStatus, StatusFlags};

/// Why the plant refused a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantRejection {
    /// The command failed [`Command::validate`].
    Invalid(CommandRejection),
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
    /// Commands refused by [`Command::validate`].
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

/// Fixed-step RK4 of `x' = f(x, u(t), p)` over one step `h`, with `u` evaluated at the stage
/// times.
#[inline]
pub fn rk4_step<M: Model<2>>(
    model: &M,
    p: &[f64],
    x: [f64; 2],
    t: f64,
    h: f64,
    u: impl Fn(f64) -> f64,
) -> [f64; 2] {
    let add = |a: [f64; 2], b: [f64; 2], s: f64| [a[0] + s * b[0], a[1] + s * b[1]];
    let (u0, um, u1) = ([u(t)], [u(t + 0.5 * h)], [u(t + h)]);
    let k1 = model.f(&x, u0, p);
    let k2 = model.f(&add(x, k1, 0.5 * h), um, p);
    let k3 = model.f(&add(x, k2, 0.5 * h), um, p);
    let k4 = model.f(&add(x, k3, h), u1, p);
    [
        x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
    ]
}

/// Settings of a [`PlantCore`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantSettings {
    /// Integration step, seconds.
    pub step: f64,
    /// No valid command for this long (wall clock, ns) -> safe torque and the watchdog flag.
    pub command_timeout_ns: u64,
    /// The motor's torque limit: applied torques are clipped to `[-limit, limit]`.
    pub torque_limit: f64,
}

/// The simulated plant: state, time, held plan, watchdog.
#[derive(Clone, Debug)]
pub struct PlantCore<M: Model<2>> {
    model: M,
    params: Vec<f64>,
    settings: PlantSettings,
    x: [f64; 2],
    steps: u64,
    torque: f64,
    plan: Option<Plan>,
    held_seq: u64,
    held_run: u32,
    last_command_ns: u64,
    flags: StatusFlags,
    counters: PlantCounters,
    disturbance: f64,
}

impl<M: Model<2>> PlantCore<M> {
    /// A plant at state `x0` with true parameters `params`.
    pub fn new(model: M, params: Vec<f64>, x0: [f64; 2], settings: PlantSettings) -> Self {
        Self {
            model,
            params,
            settings,
            x: x0,
            steps: 0,
            torque: 0.0,
            plan: None,
            held_seq: 0,
            held_run: 0,
            last_command_ns: 0,
            flags: StatusFlags::NO_COMMAND_YET,
            counters: PlantCounters::default(),
            disturbance: 0.0,
        }
    }

    /// An external torque added to the applied one over the next steps (process noise): the
    /// motor's limit does not clip it.
    pub fn set_disturbance(&mut self, torque: f64) {
        self.disturbance = torque;
    }

    /// Plant time, seconds (steps times the step; missed wall-clock periods do not advance it).
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.settings.step
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// `[angle, speed]`.
    pub fn state(&self) -> [f64; 2] {
        self.x
    }

    /// The torque applied in the last step (at its start).
    pub fn torque(&self) -> f64 {
        self.torque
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
    /// published): `noise` is added to the measured `[angle, speed]` (the true state stays),
    /// `extra` to the status flags.
    pub fn measure(
        &mut self,
        timestamp_ns: u64,
        noise: [f64; 2],
        extra: StatusFlags,
        run_id: u32,
    ) -> PlantState {
        self.counters.states_published += 1;
        PlantState {
            seq: self.counters.states_published,
            plant_time: self.time(),
            timestamp_ns,
            angle: self.x[0] + noise[0],
            speed: self.x[1] + noise[1],
            torque: self.torque,
            command_seq: self.held_seq,
            flags: (self.flags | extra).0,
            run_id,
        }
    }

    /// The true parameters.
    pub fn params(&self) -> &[f64] {
        &self.params
    }

    /// Takes a command received at `now_ns` if it is valid and newer than the held one. A new
    /// `run_id` (a restarted controller) resets the sequence check.
    pub fn accept(&mut self, cmd: &Command, now_ns: u64) -> Result<(), PlantRejection> {
        if let Err(r) = cmd.validate() {
            self.flags.set(StatusFlags::COMMAND_REJECTED, true);
            self.counters.rejected_invalid += 1;
            return Err(PlantRejection::Invalid(r));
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

    /// Advances one step, with the wall clock at `now_ns` for the command timeout. Returns the
    /// torque applied at the step's start.
    pub fn step(&mut self, now_ns: u64) -> f64 {
        let t = self.time();
        let h = self.settings.step;
        let lim = self.settings.torque_limit;
        let mut flags = self.flags;
        for f in [
            StatusFlags::WATCHDOG,
            StatusFlags::PLAN_EXHAUSTED,
            StatusFlags::COMMAND_TIMEOUT,
            StatusFlags::NO_COMMAND_YET,
            StatusFlags::TORQUE_CLIPPED,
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
            Some(plan) if plan.eval(t).is_none() => {
                flags = flags | StatusFlags::WATCHDOG | StatusFlags::PLAN_EXHAUSTED;
                None
            }
            Some(plan) => Some(*plan),
        };
        if flags.contains(StatusFlags::WATCHDOG) && !self.flags.contains(StatusFlags::WATCHDOG) {
            self.counters.watchdog_events += 1;
        }
        let x = match usable {
            Some(plan) => {
                let u0 = plan.eval_clamped(t);
                if u0.abs() > lim {
                    flags.set(StatusFlags::TORQUE_CLIPPED, true);
                }
                self.torque = u0.clamp(-lim, lim);
                let w = self.disturbance;
                rk4_step(&self.model, &self.params, self.x, t, h, |s| {
                    plan.eval_clamped(s).clamp(-lim, lim) + w
                })
            }
            None => {
                self.torque = 0.0;
                let w = self.disturbance;
                rk4_step(&self.model, &self.params, self.x, t, h, |_| w)
            }
        };
        self.x = x;
        self.steps += 1;
        self.flags = flags;
        self.torque
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::Drivetrain;
    use crate::runtime::planner::{FeedforwardPlanner, Planner};
    use crate::runtime::reference::ramp;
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
                torque_limit: 10.0,
            },
        )
    }

    fn command(seq: u64, start: f64, knots: &[f64]) -> Command {
        let mut c = Command {
            seq,
            run_id: 7,
            plan_start: start,
            knot_spacing: 0.1,
            n_knots: knots.len() as u32,
            ..Default::default()
        };
        c.knots[..knots.len()].copy_from_slice(knots);
        c
    }

    #[test]
    fn rk4_is_fourth_order() {
        // x' = [x1, -x0] (u = 0 with a linear spring), exact solution cos / -sin.
        struct Osc;
        impl Model<2> for Osc {
            type Memo<T: crate::model::Real> = ();
            fn parameter_names(&self) -> &'static [&'static str] {
                &[]
            }
            fn nominal_parameters(&self) -> Vec<f64> {
                vec![]
            }
            fn f(&self, x: &[f64; 2], u: [f64; 1], _p: &[f64]) -> [f64; 2] {
                [x[1], -x[0] + u[0]]
            }
            fn df_dx(&self, _x: &[f64; 2], _u: [f64; 1], _p: &[f64]) -> [[f64; 2]; 2] {
                [[0.0, 1.0], [-1.0, 0.0]]
            }
            fn df_du(&self, _x: &[f64; 2], _u: [f64; 1], _p: &[f64]) -> [[f64; 1]; 2] {
                [[0.0], [1.0]]
            }
            fn rest_state(&self, _p: &[f64]) -> [f64; 2] {
                [0.0, 0.0]
            }
        }
        let err = |h: f64| {
            let mut x = [1.0, 0.0];
            let n = (1.0 / h).round() as usize;
            for i in 0..n {
                x = rk4_step(&Osc, &[], x, i as f64 * h, h, |_| 0.0);
            }
            (x[0] - 1f64.cos()).abs()
        };
        let ratio = err(0.02) / err(0.01);
        assert!((ratio - 16.0).abs() < 1.0, "ratio {ratio}");
    }

    #[test]
    fn at_rest_without_commands() {
        let mut p = plant(1.2);
        for _ in 0..100 {
            assert_eq!(p.step(0), 0.0);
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
        p.set_disturbance(0.3);
        let (model, params) = (p.model, p.params.clone());
        let mut x = p.state();
        for i in 0..200 {
            assert_eq!(
                p.step(0),
                0.0,
                "the applied torque excludes the disturbance"
            );
            x = rk4_step(&model, &params, x, i as f64 * 1e-3, 1e-3, |_| 0.3);
        }
        assert!(p.state()[1] > 0.01, "{:?}", p.state());
        assert!((p.state()[0] - x[0]).abs() < 1e-14 && (p.state()[1] - x[1]).abs() < 1e-14);
    }

    #[test]
    fn commands_are_applied_and_ordered() {
        let mut p = plant(FRAC_PI_2);
        assert_eq!(p.accept(&command(2, 0.0, &[1.0, 1.0, 1.0]), 0), Ok(()));
        assert_eq!(p.step(0), 1.0);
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
        assert_eq!(p.step(0), -1.0);
        // Torques beyond the motor limit are clipped and flagged.
        let mut strong = command(9, 0.0, &[50.0, 50.0, 50.0]);
        strong.run_id = 8;
        assert_eq!(p.accept(&strong, 0), Ok(()));
        assert_eq!(p.step(0), 10.0);
        assert!(p.flags().contains(StatusFlags::TORQUE_CLIPPED));
    }

    #[test]
    fn the_core_counts_states_and_commands() {
        let mut p = plant(FRAC_PI_2);
        let s = p.measure(5, [0.25, -0.5], StatusFlags::OVERRUN, 3);
        assert_eq!((s.seq, s.timestamp_ns, s.run_id), (1, 5, 3));
        assert_eq!((s.angle, s.speed), (FRAC_PI_2 + 0.25, -0.5));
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
            assert_eq!(p.step(0), 1.0);
        }
        assert_eq!(p.step(0), 0.0);
        assert!(p
            .flags()
            .contains(StatusFlags::WATCHDOG | StatusFlags::PLAN_EXHAUSTED));
        p.step(0);
        assert_eq!(p.watchdog_events(), 1, "one event per entry");
        // A fresh plan clears it; a command timeout sets it again.
        p.accept(&command(2, p.time(), &[1.0; 30]), 0).unwrap();
        assert_eq!(p.step(50 * MS), 1.0);
        assert!(p.flags().is_empty());
        assert_eq!(p.step(101 * MS), 0.0);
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
                    let out = planner.plan(p.time(), p.state(), &mut c.knots);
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
