//! The controller process's loop: wait for a state, run the cycle, publish the command.
//!
//! The cycle ([`ControllerCycle::on_state`]) is timed from taking the state to the command in
//! shared memory, where the plant can take it; the command goes out before any bookkeeping.
//! Then, outside the cycle's time, the plant is woken (the command event), the sample for the
//! next command is loaned, and the histograms, the recording and the telemetry are updated.

use super::alloc_count::allocations;
use super::clock::{monotonic_ns, sleep_until_ns};
use super::cycle::{ControllerCycle, CycleCounters, StateIssue};
use super::planner::Planner;
use super::ports::{create_node, EventWaiter, LatestPublisher, LatestSubscriber, PortError, Wake};
use super::record::Recorder;
use super::signal::shutdown_requested;
use super::stats::{LatencyHistogram, Percentiles};
use crate::mpc::Mode;
use serde::{Deserialize, Serialize};
use shm_types::{ControllerTelemetry, InputPlan, Measurement, ServiceNames};

/// How the controller learns of a new state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WakeMode {
    /// Sleep on the state event service (default: leaves the CPU to others).
    Event,
    /// Spin on the subscriber (lowest latency, burns a core; collapses under CPU contention).
    BusyPoll,
}

/// Settings of [`serve`].
#[derive(Clone, Debug)]
pub struct ServeSettings {
    /// Channel prefix.
    pub channel: String,
    /// Event or busy-poll.
    pub wake: WakeMode,
    /// No state for this long (ns) counts one state timeout (the controller holds and waits).
    pub state_timeout_ns: u64,
    /// Rows to reserve for the per-cycle recording (0: no recording).
    pub record_capacity: usize,
    /// Stop after this many ns of wall time (`None`: until SIGTERM/SIGINT).
    pub max_runtime_ns: Option<u64>,
    /// Fault injection for tests of a slow controller: hold each command until this many ns
    /// after its state was received (0: off). The plant must never block on it.
    pub artificial_delay_ns: u64,
    /// With event wake-ups: wake this long (ns) before the next state is due (its publication
    /// time learnt from the last two) and poll for it from then until as long after it is due
    /// (0: sleep on the event alone).
    pub spin_ns: u64,
}

/// When the next state is due, from the plant's publication timestamps (`CLOCK_MONOTONIC`,
/// the same clock here) of the last two states taken.
#[derive(Clone, Copy, Debug, Default)]
struct Arrival {
    last: Option<(u64, u64)>,
    period_ns: Option<u64>,
}

impl Arrival {
    /// A state `seq` published at `ts` was taken.
    fn taken(&mut self, seq: u64, ts: u64) {
        if let Some((seq0, ts0)) = self.last.filter(|&(seq0, ts0)| seq > seq0 && ts > ts0) {
            self.period_ns = Some((ts - ts0) / (seq - seq0));
        }
        self.last = Some((seq, ts));
    }

    /// When the next state is due (ns), if a period is known.
    fn due_ns(&self) -> Option<u64> {
        Some(self.last?.1 + self.period_ns?)
    }
}

/// Telemetry is published this often (ns), after a cycle, outside its timing.
pub const TELEMETRY_PERIOD_NS: u64 = 250_000_000;

crate::record! {
    /// One row of the controller's per-cycle recording (`controller run --record`), one per
    /// answered state. The columns after `ess` are the cycle's share of the counters (states
    /// it found missed before it, whether its plan was late) and its allocations (NaN when the
    /// process does not count them), so that a soak can judge the plant runs it completed
    /// apart from one it interrupted.
    pub struct CycleRecord {
        /// Plant time of the state, s.
        plant_time: f64,
        /// The state's sequence number.
        state_seq: u64,
        /// State taken -> command published, microseconds.
        cycle_us: f64,
        /// The planner alone, microseconds.
        solve_us: f64,
        /// The command's solver status (`shm_types::SolverStatus` code).
        solver_status: u32,
        /// The first measured state (the drivetrain's angle, rad).
        x0: f64,
        /// The plant run id of the state.
        plant_run: u32,
        /// The published estimate (NaN unless the planner estimates).
        estimate: f64,
        /// Its 99% interval, lower end.
        estimate_low: f64,
        /// Upper end.
        estimate_high: f64,
        /// Effective sample size of the posterior.
        ess: f64,
        /// States found missed before this one.
        states_missed: u64,
        /// 1 if the plan was late.
        plan_late: u64,
        /// Allocations of the cycle proper (NaN: not counted).
        cycle_allocations: f64,
        /// Allocations of the publication (NaN: not counted).
        publish_allocations: f64,
        /// Notifying the command event after the cycle, microseconds.
        notify_us: f64,
        /// The plant publishing the state -> the controller taking it, microseconds (both on
        /// `CLOCK_MONOTONIC`: the round trip's part before `cycle_us`).
        wake_us: f64,
    }
}

/// The last parameter estimate a controller published (adaptive planners only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PublishedEstimate {
    /// Posterior mean.
    pub estimate: f64,
    /// 99% credible interval.
    pub low: f64,
    /// Its upper end.
    pub high: f64,
    /// Effective sample size of the posterior.
    pub ess: f64,
}

/// Message counts of a controller run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerMessages {
    /// States taken from the subscriber.
    pub states_received: u64,
    /// States the plant published that were never taken (overwritten by newer ones).
    pub states_missed: u64,
    /// States rejected (non-finite, out of order, stale).
    pub states_rejected: u64,
    /// Commands published.
    pub commands_sent: u64,
    /// Failed loans / sends.
    pub send_errors: u64,
}

/// Heap allocations inside answered cycles, counted by
/// [`super::alloc_count::CountingAllocator`] when the process installs it: the cycle proper
/// (checks, planner, command) and the publication (iceoryx2) apart.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CycleAllocations {
    /// Cycles measured.
    pub cycles: u64,
    /// Allocations of the cycle proper, over all cycles.
    pub cycle_total: u64,
    /// The most in one cycle proper.
    pub cycle_max: u64,
    /// Allocations while publishing, over all cycles (iceoryx2 loans one small `Rc` per sample).
    pub publish_total: u64,
    /// The most in one publication.
    pub publish_max: u64,
    /// Publications that allocated more than that one loan (iceoryx2 updates its connections
    /// when a peer connects or leaves).
    pub publish_over_one: u64,
}

impl CycleAllocations {
    fn record(&mut self, cycle: u64, publish: u64) {
        self.cycles += 1;
        self.cycle_total += cycle;
        self.cycle_max = self.cycle_max.max(cycle);
        self.publish_total += publish;
        self.publish_max = self.publish_max.max(publish);
        self.publish_over_one += u64::from(publish > 1);
    }
}

/// The figures of a controller run, as [`serve`] measured them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    /// Planner name.
    pub planner: String,
    /// Event or busy-poll.
    pub wake: WakeMode,
    /// State received -> command published (in shared memory, visible to the plant),
    /// microseconds.
    pub cycle_us: Percentiles,
    /// The planner call alone, microseconds.
    pub solve_us: Percentiles,
    /// Publishing the command alone (writing it into the shared-memory sample loaned after
    /// the previous cycle, and sending it), microseconds; part of `cycle_us`.
    pub publish_us: Percentiles,
    /// Notifying the command's event service (waking the plant), after the cycle,
    /// microseconds.
    #[serde(default)]
    pub notify_us: Percentiles,
    /// Preparing the next cycle after the command went out (split real-time iterations:
    /// prediction, linearisation, condensing), microseconds; not part of `cycle_us`.
    #[serde(default)]
    pub prepare_us: Percentiles,
    /// The plant publishing a state -> the controller taking it (the wake-up and the
    /// subscriber), microseconds, both on `CLOCK_MONOTONIC`: the part of the plant's round trip
    /// before `cycle_us`.
    #[serde(default)]
    pub wake_us: Percentiles,
    /// Message counts.
    pub messages: ControllerMessages,
    /// Cycles over budget (bridged by the shifted previous plan).
    pub deadline_misses: u64,
    /// All cycle counters.
    pub counters: CycleCounters,
    /// Periods without any state for the state timeout.
    pub state_timeouts: u64,
    /// Recording rows dropped for lack of room.
    pub record_dropped: u64,
    /// Allocations in the cycle (`null` when the process does not count them).
    pub cycle_allocations: Option<CycleAllocations>,
    /// The last published parameter estimate (`null` unless the planner estimates).
    pub last_estimate: Option<PublishedEstimate>,
    /// CPU time the controller process used (user + system), seconds.
    #[serde(default)]
    pub cpu_s: f64,
    /// Wall time of the loop, seconds (`cpu_s / wall_s`: the share of one core).
    #[serde(default)]
    pub wall_s: f64,
}

/// What `controller run` writes (`controller.json`): the planning mode, then the figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerRunReport {
    /// `robust`, `nominal` or `adaptive`.
    pub mode: Mode,
    /// The run's figures (their keys at the top level of the document).
    #[serde(flatten)]
    pub report: ControllerReport,
}

/// The controller's ports.
struct ControllerPorts {
    commands: LatestPublisher<InputPlan>,
    states: LatestSubscriber<Measurement>,
    waiter: EventWaiter,
    telemetry: LatestPublisher<ControllerTelemetry>,
    // Declared last: dropped after its ports.
    _node: iceoryx2::prelude::Node<super::ports::Ipc>,
}

impl ControllerPorts {
    fn create(channel: &str) -> Result<Self, PortError> {
        let names = ServiceNames::new(channel).map_err(|e| PortError {
            message: e.to_string(),
            bad_input: false,
        })?;
        let node = create_node("controller")?;
        // The command publisher first: a second controller on a live channel is refused
        // before it creates any port that the running pair would see.
        let mut commands = LatestPublisher::create_sole(&node, &names.command, "controller")?;
        // The first cycle's sample, loaned at start-up.
        commands.prepare();
        Ok(Self {
            commands,
            states: LatestSubscriber::create(&node, &names.state)?,
            waiter: EventWaiter::create(&node, names.state.event_name())?,
            telemetry: LatestPublisher::create(&node, &names.controller_telemetry)?,
            _node: node,
        })
    }

    /// The newest state, waiting for one as `wake` says (up to 50 ms with events; with a spin
    /// window around the state's due time `due`, polling inside it).
    fn next_state(
        &mut self,
        wake: WakeMode,
        spin_ns: u64,
        due: Option<u64>,
    ) -> Option<Measurement> {
        match wake {
            WakeMode::Event => {
                // Take a state that is already there first; sleep only if none is.
                if let Some(s) = self.states.take_latest() {
                    return Some(s);
                }
                if let Some(due) = due.filter(|_| spin_ns > 0) {
                    if let Some(s) = self.spin_window(due, spin_ns) {
                        return Some(s);
                    }
                }
                match self.waiter.wait_ns(50_000_000) {
                    Wake::Notified => self.states.take_latest(),
                    Wake::Error => {
                        // Do not spin on a failing ppoll.
                        sleep_until_ns(monotonic_ns() + 1_000_000);
                        None
                    }
                    Wake::Timeout | Wake::Interrupted => None,
                }
            }
            WakeMode::BusyPoll => {
                let s = self.states.take_latest();
                if s.is_none() {
                    std::hint::spin_loop();
                }
                s
            }
        }
    }

    /// Sleeps on the state event until `spin_ns` before `due`, then polls the subscriber until
    /// `spin_ns` after it; the state if one came. A state due long ago (a plant that stopped)
    /// gets no window. A notification without a state (the last state's, when the window took
    /// that state before the plant notified) does not end the sleep: leaving on it would sleep
    /// on the event past the window, every other state.
    fn spin_window(&mut self, due: u64, spin_ns: u64) -> Option<Measurement> {
        let (open, close) = (due.saturating_sub(spin_ns), due + spin_ns);
        loop {
            let now = monotonic_ns();
            if now >= close {
                return None;
            }
            if now >= open || self.waiter.wait_ns(open - now) != Wake::Notified {
                break;
            }
            if let Some(s) = self.states.take_latest() {
                return Some(s);
            }
        }
        while monotonic_ns() < close {
            if let Some(s) = self.states.take_latest() {
                self.waiter.drain();
                return Some(s);
            }
            std::hint::spin_loop();
        }
        None
    }
}

/// The clock and allocation counter readings of one answered cycle.
struct CycleMarks {
    received_ns: u64,
    published_ns: u64,
    notified_ns: u64,
    /// Time spent publishing alone.
    publish_ns: u64,
    /// Allocation counts before the cycle, after the plan, after the publication.
    allocations: [Option<u64>; 3],
    /// Counters before the cycle: states missed, plans late.
    missed_before: u64,
    late_before: u64,
}

/// The loop's figures besides the cycle's own.
struct Bookkeeping {
    recorder: Recorder<CycleRecord>,
    cycle_hist: LatencyHistogram,
    wake_hist: LatencyHistogram,
    publish_hist: LatencyHistogram,
    notify_hist: LatencyHistogram,
    allocs: CycleAllocations,
    state_timeouts: u64,
    last_plant_time: f64,
    logged: u32,
}

impl Bookkeeping {
    /// Records an answered cycle (after its command went out).
    fn answered(
        &mut self,
        state: &Measurement,
        cmd: &InputPlan,
        k: &CycleCounters,
        m: &CycleMarks,
    ) {
        let cycle_ns = m.published_ns.saturating_sub(m.received_ns);
        let wake_ns = m.received_ns.saturating_sub(state.timestamp_ns);
        self.wake_hist.record_ns(wake_ns);
        let notify_ns = m.notified_ns.saturating_sub(m.published_ns);
        self.cycle_hist.record_ns(cycle_ns);
        self.publish_hist.record_ns(m.publish_ns);
        self.notify_hist.record_ns(notify_ns);
        self.last_plant_time = state.plant_time;
        let [a0, a1, a2] = m.allocations;
        let between = |from: Option<u64>, to: Option<u64>| match (from, to) {
            (Some(a), Some(b)) => (b - a) as f64,
            _ => f64::NAN,
        };
        self.recorder.push(CycleRecord {
            plant_time: state.plant_time,
            state_seq: state.seq,
            cycle_us: cycle_ns as f64 / 1000.0,
            solve_us: cmd.solve_time_us,
            solver_status: cmd.solver_status,
            x0: state.x[0],
            plant_run: state.run_id,
            estimate: cmd.estimate,
            estimate_low: cmd.estimate_low,
            estimate_high: cmd.estimate_high,
            ess: cmd.ess,
            states_missed: k.states_missed - m.missed_before,
            plan_late: k.plans_late - m.late_before,
            cycle_allocations: between(a0, a1),
            publish_allocations: between(a1, a2),
            notify_us: notify_ns as f64 / 1000.0,
            wake_us: wake_ns as f64 / 1000.0,
        });
        if let (Some(a0), Some(a1), Some(a2)) = (a0, a1, a2) {
            self.allocs.record(a1 - a0, a2 - a1);
        }
    }
}

/// Answers one state: the cycle, the command out, the plant woken; then the bookkeeping. A
/// plant of another model than the planner's is the one issue returned: nothing can control it.
fn answer<P: Planner>(
    cycle: &mut ControllerCycle<P>,
    ports: &mut ControllerPorts,
    books: &mut Bookkeeping,
    state: &Measurement,
    settings: &ServeSettings,
) -> Result<(), StateIssue> {
    let received_ns = monotonic_ns();
    let allocations_before = allocations();
    let (missed_before, late_before) = {
        let k = cycle.counters();
        (k.states_missed, k.plans_late)
    };
    let cmd = match cycle.on_state(state, received_ns) {
        Ok(cmd) => cmd,
        Err(issue @ StateIssue::WrongModel { .. }) => return Err(issue),
        Err(issue) => {
            if books.logged < 20 {
                books.logged += 1;
                tracing::warn!(seq = state.seq, "state not answered: {issue}");
            }
            return Ok(());
        }
    };
    if settings.artificial_delay_ns > 0 {
        sleep_until_ns(received_ns + settings.artificial_delay_ns);
    }
    let allocations_planned = allocations();
    let before_publish = monotonic_ns();
    ports.commands.publish(cmd);
    let published_ns = monotonic_ns();
    // Off the cycle's time: wake the plant, loan the next command's sample (their
    // allocations count as the publication's).
    ports.commands.notify();
    let notified_ns = monotonic_ns();
    ports.commands.prepare();
    let marks = CycleMarks {
        received_ns,
        published_ns,
        notified_ns,
        publish_ns: published_ns.saturating_sub(before_publish),
        allocations: [allocations_before, allocations_planned, allocations()],
        missed_before,
        late_before,
    };
    if let Some(cmd) = cycle.last_command() {
        books.answered(state, cmd, cycle.counters(), &marks);
    }
    // The next cycle's preparation, while the plant integrates.
    cycle.prepare_next();
    Ok(())
}

fn send_telemetry<P: Planner>(
    cycle: &ControllerCycle<P>,
    ports: &mut ControllerPorts,
    books: &Bookkeeping,
) {
    let k = cycle.counters();
    ports.telemetry.send(&ControllerTelemetry {
        plant_time: books.last_plant_time,
        states_received: k.states_received,
        states_rejected: k.states_rejected(),
        commands_sent: k.commands_sent,
        plans_failed: k.plans_failed,
        plans_late: k.plans_late,
        cycle_p50_us: books.cycle_hist.quantile_us(0.5),
        cycle_p99_us: books.cycle_hist.quantile_us(0.99),
        cycle_max_us: books.cycle_hist.percentiles().max,
        plans_softened: k.plans_softened,
        plans_infeasible: k.plans_infeasible,
    });
}

fn report<P: Planner>(
    cycle: &ControllerCycle<P>,
    ports: &ControllerPorts,
    books: &Bookkeeping,
    wake: WakeMode,
    wall_s: f64,
) -> ControllerReport {
    let k = *cycle.counters();
    let send_errors = ports.commands.send_errors;
    ControllerReport {
        planner: cycle.planner().name().to_string(),
        wake,
        cycle_us: books.cycle_hist.percentiles(),
        solve_us: cycle.solve_times().percentiles(),
        publish_us: books.publish_hist.percentiles(),
        notify_us: books.notify_hist.percentiles(),
        prepare_us: cycle.prepare_times().percentiles(),
        wake_us: books.wake_hist.percentiles(),
        messages: ControllerMessages {
            states_received: k.states_received,
            states_missed: k.states_missed,
            states_rejected: k.states_rejected(),
            commands_sent: k.commands_sent - send_errors.min(k.commands_sent),
            send_errors,
        },
        deadline_misses: k.plans_late,
        counters: k,
        state_timeouts: books.state_timeouts,
        record_dropped: books.recorder.dropped(),
        cycle_allocations: allocations().map(|_| books.allocs),
        last_estimate: cycle
            .last_command()
            .filter(|c| c.estimate.is_finite())
            .map(|c| PublishedEstimate {
                estimate: c.estimate,
                low: c.estimate_low,
                high: c.estimate_high,
                ess: c.ess,
            }),
        cpu_s: super::clock::cpu_seconds(),
        wall_s,
    }
}

/// Runs the controller until shutdown. Everything is allocated before the loop; the loop
/// allocates nothing (log lines for rejected states are rate-limited and only in fault paths).
/// A state from a plant of another model ends the run with a [`PortError`] that is the user's
/// to fix (exit code 2), naming both models: the controller predicts with its configured model
/// and cannot control another.
pub fn serve<P: Planner>(
    mut cycle: ControllerCycle<P>,
    settings: &ServeSettings,
) -> Result<(ControllerReport, Recorder<CycleRecord>), PortError> {
    let mut ports = ControllerPorts::create(&settings.channel)?;
    let mut books = Bookkeeping {
        recorder: Recorder::new(settings.record_capacity),
        cycle_hist: LatencyHistogram::new(),
        wake_hist: LatencyHistogram::new(),
        publish_hist: LatencyHistogram::new(),
        notify_hist: LatencyHistogram::new(),
        allocs: CycleAllocations::default(),
        state_timeouts: 0,
        last_plant_time: 0.0,
        logged: 0,
    };
    let start_ns = monotonic_ns();
    let mut last_state_ns = start_ns;
    let mut in_timeout = false;
    let mut next_telemetry_ns = start_ns + TELEMETRY_PERIOD_NS;
    let mut arrival = Arrival::default();
    tracing::info!(
        planner = cycle.planner().name(),
        channel = %settings.channel,
        "controller ready"
    );
    super::announce(format_args!(
        "controller: {} ready on channel '{}', waiting for a plant's states (plant-sim --channel {}); Ctrl-C stops",
        cycle.planner().name(),
        settings.channel,
        settings.channel
    ));

    while !shutdown_requested() {
        let now = monotonic_ns();
        if settings
            .max_runtime_ns
            .is_some_and(|max| now.saturating_sub(start_ns) > max)
        {
            break;
        }
        match ports.next_state(settings.wake, settings.spin_ns, arrival.due_ns()) {
            Some(state) => {
                last_state_ns = monotonic_ns();
                arrival.taken(state.seq, state.timestamp_ns);
                in_timeout = false;
                if let Err(issue) = answer(&mut cycle, &mut ports, &mut books, &state, settings) {
                    return Err(PortError {
                        message: format!(
                            "channel {:?}: {issue}; start a plant of this model, or the \
                             controller with the plant's configuration",
                            settings.channel
                        ),
                        bad_input: true,
                    });
                }
            }
            None => {
                let now = monotonic_ns();
                if !in_timeout && now.saturating_sub(last_state_ns) > settings.state_timeout_ns {
                    in_timeout = true;
                    books.state_timeouts += 1;
                    tracing::warn!(
                        "no plant state for {} ms: holding",
                        settings.state_timeout_ns / 1_000_000
                    );
                }
            }
        }
        let now = monotonic_ns();
        if now >= next_telemetry_ns {
            next_telemetry_ns = now + TELEMETRY_PERIOD_NS;
            send_telemetry(&cycle, &mut ports, &books);
        }
    }
    let wall_s = monotonic_ns().saturating_sub(start_ns) as f64 * 1e-9;
    let report = report(&cycle, &ports, &books, settings.wake, wall_s);
    Ok((report, books.recorder))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A notification without a state (the last state's, when the window took that state
    /// before the plant notified) does not close the spin window: the next state, published
    /// inside the window, is taken there (before the fix, the window ended on the notification
    /// at once and the state waited for an event wake-up).
    #[test]
    fn a_stale_notification_does_not_close_the_spin_window() {
        let channel = format!("spin-window-test-{}", std::process::id());
        let mut ports = ControllerPorts::create(&channel).expect("controller ports");
        let (spin_ns, due) = (20_000_000, monotonic_ns() + 50_000_000);
        let (ready_tx, ready) = std::sync::mpsc::channel();
        let plant_channel = channel.clone();
        let plant = std::thread::spawn(move || {
            let names = ServiceNames::new(&plant_channel).expect("names");
            let node = create_node("spin-window-plant").expect("node");
            let mut states = LatestPublisher::create(&node, &names.state).expect("publisher");
            states.notify();
            ready_tx.send(()).expect("ready");
            sleep_until_ns(due);
            let state = Measurement {
                seq: 7,
                ..Measurement::default()
            };
            assert!(states.publish(&state) && states.notify());
            // Keep the ports until the window has closed.
            sleep_until_ns(due + 2 * spin_ns);
        });
        ready.recv().expect("the plant's ports");
        let taken = ports.spin_window(due, spin_ns);
        assert_eq!(
            taken.map(|s| s.seq),
            Some(7),
            "the state published in the window"
        );
        plant.join().expect("plant thread");
    }

    #[test]
    fn the_next_state_is_due_one_learnt_period_after_the_last() {
        let mut a = Arrival::default();
        assert_eq!(a.due_ns(), None);
        a.taken(1, 1_000_000);
        assert_eq!(a.due_ns(), None, "one state: no period yet");
        a.taken(2, 11_000_000);
        assert_eq!(a.due_ns(), Some(21_000_000));
        // Two states overwritten in between: still 10 ms per sequence number.
        a.taken(5, 41_000_000);
        assert_eq!(a.due_ns(), Some(51_000_000));
        // A new plant run restarts its numbers: the old period stands until a new one is seen.
        a.taken(1, 60_000_000);
        assert_eq!(a.due_ns(), Some(70_000_000));
    }
}
