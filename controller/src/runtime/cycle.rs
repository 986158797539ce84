//! One controller cycle without the process around it: state checks, the planner call, the
//! fallback to the shifted previous plan, the command. No allocation, no blocking.

use super::clock::monotonic_ns;
use super::plan::shift_plan;
use super::planner::{PlanStatus, Planner};
use super::stats::LatencyHistogram;
use serde::{Deserialize, Serialize};
use shm_types::{
    InputPlan, Measurement, ModelTag, SolverStatus, StateRejection, MAX_KNOTS, MAX_PLAN_VALUES,
    MIN_KNOTS,
};

/// Settings of a [`ControllerCycle`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleSettings {
    /// A plan that takes longer than this (ns) is late: the shifted previous plan goes out.
    pub budget_ns: u64,
    /// A state older than this when received (ns since its timestamp) is stale and rejected.
    pub max_state_age_ns: u64,
    /// Identifies this controller run in its commands (non-zero).
    pub run_id: u32,
}

impl Default for CycleSettings {
    /// Budget 5 ms (half the default 10 ms state period), states older than 50 ms are stale.
    fn default() -> Self {
        Self {
            budget_ns: 5_000_000,
            max_state_age_ns: 50_000_000,
            run_id: 1,
        }
    }
}

/// Why a state was not answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateIssue {
    /// Failed [`Measurement::validate`].
    Invalid(StateRejection),
    /// The plant runs another model than the planner predicts with.
    WrongModel {
        /// The plant's model.
        plant: ModelTag,
        /// The planner's.
        controller: ModelTag,
    },
    /// Not newer than the last answered state of the same plant run.
    OutOfOrder {
        /// The state's sequence number.
        seq: u64,
        /// The last answered one.
        last: u64,
    },
    /// Older than [`CycleSettings::max_state_age_ns`].
    Stale {
        /// Its age, ns.
        age_ns: u64,
    },
    /// The planner failed and there was no previous plan left to shift.
    NoPlan,
}

impl std::fmt::Display for StateIssue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Invalid(r) => write!(f, "{r}"),
            Self::WrongModel { plant, controller } => write!(
                f,
                "the plant runs model {plant}, this controller model {controller}"
            ),
            Self::OutOfOrder { seq, last } => {
                write!(
                    f,
                    "state seq {seq} is not newer than the last answered {last}"
                )
            }
            Self::Stale { age_ns } => write!(f, "state is stale ({} us old)", age_ns / 1000),
            Self::NoPlan => f.write_str("planner failed and no previous plan is left to shift"),
        }
    }
}

/// The controller's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CycleCounters {
    /// States taken from the subscriber.
    pub states_received: u64,
    /// States skipped by the plant's sequence numbers (overwritten before they were taken).
    pub states_missed: u64,
    /// Rejected: non-finite values, sequence 0, or a plant of another model.
    pub states_rejected_invalid: u64,
    /// Rejected: not newer than the last answered state.
    pub states_rejected_order: u64,
    /// Rejected: too old.
    pub states_rejected_stale: u64,
    /// Commands produced (the loop counts publish failures separately).
    pub commands_sent: u64,
    /// Planner failures bridged by the shifted previous plan.
    pub plans_failed: u64,
    /// Plans over budget, bridged by the shifted previous plan.
    pub plans_late: u64,
    /// Planner failures with nothing left to bridge: no command went out.
    pub plans_unbridged: u64,
    /// Of the failed plans, those whose hard chance constraints were infeasible.
    pub plans_infeasible: u64,
    /// Plans that relax a soft chance constraint (status `softened`).
    pub plans_softened: u64,
    /// Plant restarts seen (a new plant run id).
    pub plant_restarts: u64,
    /// Constrained QPs whose warm start failed and were solved again from the cold start
    /// (`Planner::qp_cold_restarts`); the plan is unaffected, only its time.
    #[serde(default)]
    pub qp_cold_restarts: u64,
    /// Preparations done for the next state after a command went out
    /// ([`ControllerCycle::prepare_next`]; split real-time iterations only).
    #[serde(default)]
    pub plans_prepared: u64,
}

impl CycleCounters {
    /// Every rejected state.
    pub fn states_rejected(&self) -> u64 {
        self.states_rejected_invalid + self.states_rejected_order + self.states_rejected_stale
    }
}

/// The controller's per-state logic, generic over the planner.
pub struct ControllerCycle<P: Planner> {
    planner: P,
    settings: CycleSettings,
    model: ModelTag,
    cmd: InputPlan,
    scratch: [f64; MAX_PLAN_VALUES],
    have_plan: bool,
    next_seq: u64,
    last_state_seq: u64,
    plant_run: u32,
    reset_pending: bool,
    counters: CycleCounters,
    solve: LatencyHistogram,
    /// The plant time of the last state the planner planned from.
    last_planned: Option<(u64, f64)>,
    /// Plant time per state sequence number, from the last two planned states.
    sample_period: Option<f64>,
    prepare: LatencyHistogram,
}

impl<P: Planner> ControllerCycle<P> {
    /// Pre-allocates everything the cycle needs.
    pub fn new(planner: P, settings: CycleSettings) -> Self {
        let model = planner.model();
        Self {
            planner,
            settings,
            model,
            cmd: InputPlan {
                model,
                ..InputPlan::default()
            },
            scratch: [0.0; MAX_PLAN_VALUES],
            have_plan: false,
            next_seq: 1,
            last_state_seq: 0,
            plant_run: 0,
            reset_pending: false,
            counters: CycleCounters::default(),
            solve: LatencyHistogram::new(),
            last_planned: None,
            sample_period: None,
            prepare: LatencyHistogram::new(),
        }
    }

    /// The planner.
    pub fn planner(&self) -> &P {
        &self.planner
    }

    /// Counters so far.
    pub fn counters(&self) -> &CycleCounters {
        &self.counters
    }

    /// Planner times (ns) so far.
    pub fn solve_times(&self) -> &LatencyHistogram {
        &self.solve
    }

    /// Preparation times (ns) so far ([`ControllerCycle::prepare_next`]).
    pub fn prepare_times(&self) -> &LatencyHistogram {
        &self.prepare
    }

    /// After a command went out: the planner prepares for the next state, expected one sample
    /// period after the last planned one (the period learnt from the plant times and sequence
    /// numbers of the last two). Returns how long it took (ns), or `None` when nothing was
    /// prepared (no period known yet, or a planner with nothing to prepare). Outside the
    /// cycle's time; allocates nothing.
    pub fn prepare_next(&mut self) -> Option<u64> {
        let (_, t) = self.last_planned?;
        let period = self.sample_period?;
        let t0 = monotonic_ns();
        let prepared = self.planner.prepare(t + period);
        let ns = monotonic_ns().saturating_sub(t0);
        if !prepared {
            return None;
        }
        self.prepare.record_ns(ns);
        self.counters.plans_prepared += 1;
        Some(ns)
    }

    /// Learns the sample period from the state `seq` at plant time `t` about to be planned
    /// from and the one planned before it.
    fn learn_period(&mut self, seq: u64, t: f64) {
        if let Some((seq0, t0)) = self.last_planned.filter(|(seq0, _)| seq > *seq0) {
            let period = (t - t0) / (seq - seq0) as f64;
            if period.is_finite() && period > 0.0 {
                self.sample_period = Some(period);
            }
        }
        self.last_planned = Some((seq, t));
    }

    /// Plans once from state `x` at plant time 0 and forgets it again (the planner's reset):
    /// at start-up, so that the first answered state does not pay for the solver's first-use
    /// costs (its workspaces, cold caches). Counts nothing, publishes nothing.
    pub fn warm_up(&mut self, x: &[f64]) {
        let _ = self.planner.plan(0.0, x, &mut self.scratch[..]);
        self.planner.reset(0.0);
    }

    /// The model of the planner (and of the commands).
    pub fn model(&self) -> ModelTag {
        self.model
    }

    /// The last command produced.
    pub fn last_command(&self) -> Option<&InputPlan> {
        self.have_plan.then_some(&self.cmd)
    }

    /// Answers one state received at `recv_ns`: returns the command to publish, or why none.
    pub fn on_state(&mut self, s: &Measurement, recv_ns: u64) -> Result<&InputPlan, StateIssue> {
        self.counters.states_received += 1;
        if let Err(r) = s.validate() {
            self.counters.states_rejected_invalid += 1;
            return Err(StateIssue::Invalid(r));
        }
        if !s.model.matches(&self.model) {
            self.counters.states_rejected_invalid += 1;
            return Err(StateIssue::WrongModel {
                plant: s.model,
                controller: self.model,
            });
        }
        if s.run_id != self.plant_run {
            // The one place a plant restart is decided: a new plant run id. Its clock starts
            // again, so the old plan, and the planner's warm start, are in the old plant's time.
            if self.plant_run != 0 {
                self.counters.plant_restarts += 1;
                self.reset_pending = true;
            }
            self.plant_run = s.run_id;
            self.last_state_seq = 0;
            self.have_plan = false;
            self.last_planned = None;
            self.sample_period = None;
        }
        if s.seq <= self.last_state_seq {
            self.counters.states_rejected_order += 1;
            return Err(StateIssue::OutOfOrder {
                seq: s.seq,
                last: self.last_state_seq,
            });
        }
        let age_ns = recv_ns.saturating_sub(s.timestamp_ns);
        if age_ns > self.settings.max_state_age_ns {
            self.counters.states_rejected_stale += 1;
            return Err(StateIssue::Stale { age_ns });
        }
        // From 0 at a plant run's start: states it published before the first one taken count.
        // Saturating: a peer's sequence numbers can be anything (u64::MAX in two plant runs
        // overflowed the sum).
        self.counters.states_missed = self
            .counters
            .states_missed
            .saturating_add(s.seq - self.last_state_seq - 1);
        self.last_state_seq = s.seq;

        self.learn_period(s.seq, s.plant_time);
        let t0 = monotonic_ns();
        if self.reset_pending {
            // At the new run's first answered state, in its time.
            self.reset_pending = false;
            self.planner.reset(s.plant_time);
        }
        let out = self
            .planner
            .plan(s.plant_time, s.state(), &mut self.scratch[..]);
        let solve_ns = monotonic_ns().saturating_sub(t0);
        self.solve.record_ns(solve_ns);
        self.counters.qp_cold_restarts = self.planner.qp_cold_restarts();

        let n = out.n_knots;
        let values = n * self.model.n_inputs as usize;
        let failed = matches!(out.status, PlanStatus::Failed | PlanStatus::Infeasible);
        let valid = !failed
            && (MIN_KNOTS..=MAX_KNOTS).contains(&n)
            && out.knot_spacing.is_finite()
            && out.knot_spacing > 0.0
            && out.plan_start.is_finite()
            && self.scratch[..values].iter().all(|k| k.is_finite());
        let late = solve_ns > self.settings.budget_ns;

        let status = if valid && (!late || !self.have_plan) {
            if late {
                // Nothing to bridge with: the late plan is better than none.
                self.counters.plans_late += 1;
            }
            self.cmd.knots[..values].copy_from_slice(&self.scratch[..values]);
            self.cmd.n_knots = n as u32;
            self.cmd.knot_spacing = out.knot_spacing;
            self.cmd.plan_start = out.plan_start;
            match out.status {
                PlanStatus::MaxIterations => SolverStatus::MaxIterations,
                PlanStatus::Fallback => SolverStatus::Fallback,
                PlanStatus::Softened => {
                    self.counters.plans_softened += 1;
                    SolverStatus::Softened
                }
                _ => SolverStatus::Ok,
            }
        } else {
            let infeasible = out.status == PlanStatus::Infeasible;
            if late && valid {
                self.counters.plans_late += 1;
            } else {
                self.counters.plans_failed += 1;
                self.counters.plans_infeasible += u64::from(infeasible);
            }
            if !(self.have_plan && shift_plan(&mut self.cmd, s.plant_time)) {
                self.counters.plans_unbridged += 1;
                self.have_plan = false;
                return Err(StateIssue::NoPlan);
            }
            if late && valid {
                SolverStatus::LateShifted
            } else if infeasible {
                SolverStatus::InfeasibleShifted
            } else {
                SolverStatus::FailedShifted
            }
        };
        self.have_plan = true;
        self.cmd.seq = self.next_seq;
        self.next_seq += 1;
        self.cmd.answers_state_seq = s.seq;
        self.cmd.solver_status = status.to_u32();
        self.cmd.run_id = self.settings.run_id;
        self.cmd.solve_time_us = solve_ns as f64 / 1000.0;
        match self.planner.estimate() {
            Some(e) => {
                self.cmd.estimate = e.value;
                self.cmd.estimate_low = e.low;
                self.cmd.estimate_high = e.high;
                self.cmd.ess = e.ess;
            }
            None => {
                self.cmd.estimate = f64::NAN;
                self.cmd.estimate_low = f64::NAN;
                self.cmd.estimate_high = f64::NAN;
                self.cmd.ess = f64::NAN;
            }
        }
        self.counters.commands_sent += 1;
        Ok(&self.cmd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::runtime::planner::{FeedforwardPlanner, PlanOutcome};

    /// A planner that fails or dawdles on request.
    struct Scripted {
        fail: bool,
        sleep_ms: u64,
    }

    impl Planner for Scripted {
        fn model(&self) -> ModelTag {
            drivetrain()
        }
        fn plan(&mut self, t: f64, _x: &[f64], knots: &mut [f64]) -> PlanOutcome {
            if self.sleep_ms > 0 {
                std::thread::sleep(std::time::Duration::from_millis(self.sleep_ms));
            }
            if self.fail {
                return PlanOutcome::failed(t);
            }
            for (i, k) in knots[..5].iter_mut().enumerate() {
                *k = i as f64;
            }
            PlanOutcome {
                n_knots: 5,
                knot_spacing: 0.1,
                plan_start: t,
                status: PlanStatus::Ok,
            }
        }
        fn name(&self) -> &'static str {
            "scripted"
        }
    }

    fn drivetrain() -> ModelTag {
        ModelTag::new("drivetrain", 2, 1).unwrap()
    }

    /// The plan of a [`Scripted`] planner that neither fails nor dawdles.
    fn planned(t: f64, x: &[f64], knots: &mut [f64]) -> PlanOutcome {
        Scripted {
            fail: false,
            sleep_ms: 0,
        }
        .plan(t, x, knots)
    }

    /// A planner that remembers the times it was asked to prepare for.
    #[derive(Default)]
    struct Preparing {
        asked: Vec<f64>,
    }

    impl Planner for Preparing {
        fn model(&self) -> ModelTag {
            drivetrain()
        }
        fn plan(&mut self, t: f64, x: &[f64], knots: &mut [f64]) -> PlanOutcome {
            planned(t, x, knots)
        }
        fn prepare(&mut self, t_next: f64) -> bool {
            self.asked.push(t_next);
            true
        }
        fn name(&self) -> &'static str {
            "preparing"
        }
    }

    #[test]
    fn the_next_state_is_prepared_for_one_learnt_sample_period_ahead() {
        let mut c = ControllerCycle::new(Preparing::default(), settings());
        c.on_state(&state(1, 0.5, 0), 1000).unwrap();
        // One state: no period known yet.
        assert_eq!(c.prepare_next(), None);
        c.on_state(&state(2, 0.51, 0), 1000).unwrap();
        assert!(c.prepare_next().is_some());
        // Two states missed in between: the period per sequence number stays 10 ms.
        c.on_state(&state(5, 0.54, 0), 1000).unwrap();
        assert!(c.prepare_next().is_some());
        let asked = &c.planner().asked;
        assert_eq!(asked.len(), 2);
        assert!((asked[0] - 0.52).abs() < 1e-12 && (asked[1] - 0.55).abs() < 1e-12);
        assert_eq!(c.counters().plans_prepared, 2);
        assert_eq!(c.prepare_times().percentiles().count, 2);
        // A new plant run restarts its clock: its period is learnt again.
        let mut s = state(1, 0.0, 0);
        s.run_id = 4;
        c.on_state(&s, 1000).unwrap();
        assert_eq!(c.prepare_next(), None);
    }

    fn state(seq: u64, t: f64, ts: u64) -> Measurement {
        let mut s = Measurement {
            seq,
            plant_time: t,
            timestamp_ns: ts,
            run_id: 3,
            model: drivetrain(),
            ..Default::default()
        };
        s.x[0] = 1.0;
        s
    }

    fn settings() -> CycleSettings {
        CycleSettings {
            budget_ns: 2_000_000,
            max_state_age_ns: 50_000_000,
            run_id: 9,
        }
    }

    #[test]
    fn answers_states_in_order() {
        let mut c = ControllerCycle::new(
            FeedforwardPlanner::from_config(&Config::paper()),
            settings(),
        );
        let cmd = *c.on_state(&state(1, 0.0, 0), 1000).unwrap();
        assert_eq!(
            (cmd.seq, cmd.answers_state_seq, cmd.n_knots, cmd.run_id),
            (1, 1, 21, 9)
        );
        assert_eq!(cmd.status(), Some(SolverStatus::Ok));
        assert_eq!(cmd.validate(), Ok(()));
        assert!(cmd.estimate.is_nan());
        let cmd = *c.on_state(&state(4, 0.03, 0), 1000).unwrap();
        assert_eq!((cmd.seq, cmd.answers_state_seq), (2, 4));
        assert_eq!(c.counters().states_missed, 2);
        // A run whose first states were overwritten before the controller took one.
        let mut late = ControllerCycle::new(
            FeedforwardPlanner::from_config(&Config::paper()),
            settings(),
        );
        late.on_state(&state(3, 0.02, 0), 1000).unwrap();
        assert_eq!(late.counters().states_missed, 2);
        // Backwards, duplicate, stale, non-finite: rejected and counted.
        assert!(matches!(
            c.on_state(&state(4, 0.03, 0), 1000),
            Err(StateIssue::OutOfOrder { .. })
        ));
        assert!(matches!(
            c.on_state(&state(5, 0.04, 0), 60_000_000),
            Err(StateIssue::Stale { .. })
        ));
        let mut nan = state(6, 0.05, 0);
        nan.x[1] = f64::NAN;
        assert!(matches!(c.on_state(&nan, 0), Err(StateIssue::Invalid(_))));
        // A plant of another model: refused, naming both.
        let mut cstr = state(6, 0.05, 0);
        cstr.model = ModelTag::new("cstr", 4, 2).unwrap();
        let err = c.on_state(&cstr, 0).unwrap_err();
        assert!(matches!(err, StateIssue::WrongModel { .. }));
        let text = err.to_string();
        assert!(
            text.contains("\"cstr\"") && text.contains("\"drivetrain\""),
            "{text}"
        );
        let k = c.counters();
        assert_eq!(
            (
                k.states_rejected_order,
                k.states_rejected_stale,
                k.states_rejected_invalid
            ),
            (1, 1, 2)
        );
        assert_eq!(k.states_received, 6);
        assert_eq!(k.commands_sent, 2);
        // A restarted plant (new run id) starts again at seq 1.
        let mut s = state(1, 0.0, 0);
        s.run_id = 4;
        assert!(c.on_state(&s, 0).is_ok());
        assert_eq!(c.counters().plant_restarts, 1);
    }

    /// Sequence numbers of any size (a corrupt or hostile peer, the fuzz tests): the missed
    /// count saturates instead of overflowing (a panic in a debug build, a count that went
    /// back in a release build) and the cycle goes on answering.
    #[test]
    fn huge_sequence_numbers_saturate_the_missed_count() {
        let mut c = ControllerCycle::new(
            FeedforwardPlanner::from_config(&Config::paper()),
            settings(),
        );
        c.on_state(&state(u64::MAX, 0.0, 0), 0).unwrap();
        let mut restarted = state(u64::MAX, 0.0, 0);
        restarted.run_id = 4;
        c.on_state(&restarted, 0).unwrap();
        assert_eq!(c.counters().states_missed, u64::MAX);
        assert_eq!(c.counters().commands_sent, 2);
    }

    /// Records the resets it is given.
    struct Resets(Vec<f64>);

    impl Planner for Resets {
        fn model(&self) -> ModelTag {
            drivetrain()
        }
        fn plan(&mut self, t: f64, x: &[f64], knots: &mut [f64]) -> PlanOutcome {
            planned(t, x, knots)
        }
        fn name(&self) -> &'static str {
            "resets"
        }
        fn reset(&mut self, t: f64) {
            self.0.push(t);
        }
    }

    #[test]
    fn a_new_plant_run_resets_the_planner_once_in_the_new_runs_time() {
        let mut c = ControllerCycle::new(Resets(Vec::new()), settings());
        c.on_state(&state(1, 5.0, 0), 0).unwrap();
        c.on_state(&state(2, 5.01, 0), 0).unwrap();
        // The first plant run is no restart.
        assert!(c.planner().0.is_empty());
        let restarted = |seq: u64, t: f64, ts: u64| Measurement {
            run_id: 4,
            ..state(seq, t, ts)
        };
        // The new run's first state is stale: the reset waits for the first one answered.
        assert!(matches!(
            c.on_state(&restarted(1, 0.0, 0), 60_000_000),
            Err(StateIssue::Stale { .. })
        ));
        assert!(c.planner().0.is_empty());
        c.on_state(&restarted(2, 0.01, 0), 0).unwrap();
        c.on_state(&restarted(3, 0.02, 0), 0).unwrap();
        assert_eq!(c.planner().0, [0.01]);
        assert_eq!(c.counters().plant_restarts, 1);
    }

    /// Counts a cold restart of its QP every other plan.
    struct ColdEveryOther(u64);

    impl Planner for ColdEveryOther {
        fn model(&self) -> ModelTag {
            drivetrain()
        }
        fn plan(&mut self, t: f64, x: &[f64], knots: &mut [f64]) -> PlanOutcome {
            self.0 += 1;
            Resets(Vec::new()).plan(t, x, knots)
        }
        fn name(&self) -> &'static str {
            "cold"
        }
        fn qp_cold_restarts(&self) -> u64 {
            self.0 / 2
        }
    }

    /// The counters carry the planner's own count of cold QP restarts, also through a boxed
    /// planner (as `controller run` holds it).
    #[test]
    fn the_counters_report_the_planners_cold_restarts() {
        let boxed: Box<dyn Planner> = Box::new(ColdEveryOther(0));
        let mut c = ControllerCycle::new(boxed, settings());
        for seq in 1..=5 {
            c.on_state(&state(seq, 0.01 * seq as f64, 0), 0).unwrap();
        }
        assert_eq!(c.counters().qp_cold_restarts, 2);
    }

    #[test]
    fn failed_plans_are_bridged_by_the_shifted_previous_plan() {
        let mut c = ControllerCycle::new(
            Scripted {
                fail: true,
                sleep_ms: 0,
            },
            settings(),
        );
        // Nothing to bridge with yet.
        assert_eq!(c.on_state(&state(1, 0.0, 0), 0), Err(StateIssue::NoPlan));
        c.planner.fail = false;
        let first = *c.on_state(&state(2, 1.0, 0), 0).unwrap();
        assert_eq!(first.plan(), &[0.0, 1.0, 2.0, 3.0, 4.0]);
        c.planner.fail = true;
        let shifted = *c.on_state(&state(3, 1.25, 0), 0).unwrap();
        assert_eq!(shifted.status(), Some(SolverStatus::FailedShifted));
        assert_eq!(shifted.plan(), &[2.0, 3.0, 4.0]);
        assert!((shifted.plan_start - 1.2).abs() < 1e-12);
        assert_eq!(shifted.seq, first.seq + 1);
        // Shifted until it runs out.
        assert!(c.on_state(&state(4, 1.31, 0), 0).is_ok());
        assert_eq!(c.on_state(&state(5, 1.45, 0), 0), Err(StateIssue::NoPlan));
        let k = c.counters();
        assert_eq!(
            (k.plans_failed, k.plans_unbridged, k.commands_sent),
            (4, 2, 3)
        );
    }

    #[test]
    fn late_plans_are_bridged_too() {
        let mut c = ControllerCycle::new(
            Scripted {
                fail: false,
                sleep_ms: 0,
            },
            settings(),
        );
        c.on_state(&state(1, 0.0, 0), 0).unwrap();
        c.planner.sleep_ms = 5;
        let cmd = *c.on_state(&state(2, 0.1, 0), 0).unwrap();
        assert_eq!(cmd.status(), Some(SolverStatus::LateShifted));
        assert_eq!(cmd.plan(), &[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(c.counters().plans_late, 1);
        assert!(cmd.solve_time_us >= 5000.0);
    }
}
