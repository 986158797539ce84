//! The controller process's loop: wait for a state, run the cycle, publish the command.

use super::alloc_count::allocations;
use super::clock::{monotonic_ns, sleep_until_ns};
use super::cycle::{ControllerCycle, CycleCounters};
use super::planner::Planner;
use super::ports::{create_node, EventWaiter, LatestPublisher, LatestSubscriber, PortError, Wake};
use super::record::Recorder;
use super::signal::shutdown_requested;
use super::stats::{LatencyHistogram, Percentiles};
use serde::Serialize;
use shm_types::{Command, ControllerTelemetry, PlantState, ServiceNames};

/// How the controller learns of a new state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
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
}

/// Telemetry is published this often (ns), after a cycle, outside its timing.
pub const TELEMETRY_PERIOD_NS: u64 = 250_000_000;

/// Columns of the per-cycle recording.
pub const RECORD_COLUMNS: usize = 15;

/// Column names of the per-cycle recording. The last four are the cycle's share of the
/// counters (states it found missed before it, whether its plan was late) and its allocations
/// (NaN when the process does not count them), so that a soak can judge the plant runs it
/// completed apart from one it interrupted.
pub const CYCLE_COLUMNS: [&str; RECORD_COLUMNS] = [
    "plant_time",
    "state_seq",
    "cycle_us",
    "solve_us",
    "solver_status",
    "angle",
    "plant_run",
    "estimate",
    "estimate_low",
    "estimate_high",
    "ess",
    "states_missed",
    "plan_late",
    "cycle_allocations",
    "publish_allocations",
];

/// The last parameter estimate a controller published (adaptive planners only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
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

/// What `controller run` writes.
#[derive(Clone, Debug, Serialize)]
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
    pub notify_us: Percentiles,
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
}

/// Runs the controller until shutdown. Everything is allocated before the loop; the loop
/// allocates nothing (log lines for rejected states are rate-limited and only in fault paths).
pub fn serve<P: Planner>(
    mut cycle: ControllerCycle<P>,
    settings: &ServeSettings,
) -> Result<(ControllerReport, Recorder<RECORD_COLUMNS>), PortError> {
    let names = ServiceNames::new(&settings.channel).map_err(|e| PortError {
        message: e.to_string(),
        bad_input: false,
    })?;
    let node = create_node("controller")?;
    // The command publisher first: a second controller on a live channel is refused before it
    // creates any port that the running pair would see.
    let mut commands = LatestPublisher::<Command>::create_sole(
        &node,
        &names.command,
        Some(&names.command_event),
        "controller",
    )?;
    let mut states = LatestSubscriber::<PlantState>::create(&node, &names.state)?;
    let waiter = EventWaiter::create(&node, &names.state_event)?;
    let mut telemetry =
        LatestPublisher::<ControllerTelemetry>::create(&node, &names.controller_telemetry, None)?;
    let mut recorder = Recorder::new(CYCLE_COLUMNS, settings.record_capacity);
    let mut cycle_hist = LatencyHistogram::new();
    let mut publish_hist = LatencyHistogram::new();
    let mut notify_hist = LatencyHistogram::new();
    // The first cycle's sample, loaned at start-up.
    commands.prepare();

    let start_ns = monotonic_ns();
    let mut last_state_ns = start_ns;
    let mut in_timeout = false;
    let mut state_timeouts = 0u64;
    let mut next_telemetry_ns = start_ns + TELEMETRY_PERIOD_NS;
    let mut last_plant_time = 0.0;
    let mut logged = 0u32;
    let mut allocs = CycleAllocations::default();
    tracing::info!(
        planner = cycle.planner().name(),
        channel = %settings.channel,
        "controller ready"
    );

    while !shutdown_requested() {
        let now = monotonic_ns();
        if let Some(max) = settings.max_runtime_ns {
            if now.saturating_sub(start_ns) > max {
                break;
            }
        }
        let got = match settings.wake {
            WakeMode::Event => {
                // Take a state that is already there first; sleep only if none is.
                match states.take_latest() {
                    Some(s) => Some(s),
                    None => match waiter.wait_ns(50_000_000) {
                        Wake::Notified => states.take_latest(),
                        Wake::Error => {
                            // Do not spin on a failing ppoll.
                            sleep_until_ns(monotonic_ns() + 1_000_000);
                            None
                        }
                        Wake::Timeout | Wake::Interrupted => None,
                    },
                }
            }
            WakeMode::BusyPoll => {
                let s = states.take_latest();
                if s.is_none() {
                    std::hint::spin_loop();
                }
                s
            }
        };
        let now = monotonic_ns();
        match got {
            Some(state) => {
                let recv_ns = now;
                last_state_ns = recv_ns;
                in_timeout = false;
                let allocs_before = allocations();
                let (missed_before, late_before) = {
                    let k = cycle.counters();
                    (k.states_missed, k.plans_late)
                };
                match cycle.on_state(&state, recv_ns) {
                    Ok(cmd) => {
                        if settings.artificial_delay_ns > 0 {
                            sleep_until_ns(recv_ns + settings.artificial_delay_ns);
                        }
                        let allocs_planned = allocations();
                        // The command goes out before any bookkeeping: the cycle ends when it
                        // is in shared memory, where the plant can take it.
                        let before_send = monotonic_ns();
                        commands.publish(cmd);
                        let published = monotonic_ns();
                        // Then the plant is woken, and the sample for the next cycle loaned,
                        // both outside the cycle's time (their allocations count as the
                        // publication's).
                        commands.notify();
                        let notified = monotonic_ns();
                        commands.prepare();
                        let allocs_sent = allocations();
                        let (status, solve) = (cmd.solver_status, cmd.solve_time_us);
                        let est = [cmd.estimate, cmd.estimate_low, cmd.estimate_high, cmd.ess];
                        publish_hist.record_ns(published.saturating_sub(before_send));
                        notify_hist.record_ns(notified.saturating_sub(published));
                        let dt = published.saturating_sub(recv_ns);
                        cycle_hist.record_ns(dt);
                        last_plant_time = state.plant_time;
                        let k = cycle.counters();
                        let allocs_of = |from: Option<u64>, to: Option<u64>| match (from, to) {
                            (Some(a), Some(b)) => (b - a) as f64,
                            _ => f64::NAN,
                        };
                        recorder.push([
                            state.plant_time,
                            state.seq as f64,
                            dt as f64 / 1000.0,
                            solve,
                            status as f64,
                            state.angle,
                            state.run_id as f64,
                            est[0],
                            est[1],
                            est[2],
                            est[3],
                            (k.states_missed - missed_before) as f64,
                            (k.plans_late - late_before) as f64,
                            allocs_of(allocs_before, allocs_planned),
                            allocs_of(allocs_planned, allocs_sent),
                        ]);
                        if let (Some(a0), Some(a1), Some(a2)) =
                            (allocs_before, allocs_planned, allocs_sent)
                        {
                            allocs.record(a1 - a0, a2 - a1);
                        }
                    }
                    Err(issue) => {
                        if logged < 20 {
                            logged += 1;
                            tracing::warn!(seq = state.seq, "state not answered: {issue}");
                        }
                    }
                }
            }
            None => {
                if !in_timeout && now.saturating_sub(last_state_ns) > settings.state_timeout_ns {
                    in_timeout = true;
                    state_timeouts += 1;
                    tracing::warn!(
                        "no plant state for {} ms: holding",
                        settings.state_timeout_ns / 1_000_000
                    );
                }
            }
        }
        if now >= next_telemetry_ns {
            next_telemetry_ns = now + TELEMETRY_PERIOD_NS;
            let k = cycle.counters();
            telemetry.send(&ControllerTelemetry {
                plant_time: last_plant_time,
                states_received: k.states_received,
                states_rejected: k.states_rejected(),
                commands_sent: k.commands_sent,
                plans_failed: k.plans_failed,
                plans_late: k.plans_late,
                cycle_p50_us: cycle_hist.quantile_us(0.5),
                cycle_p99_us: cycle_hist.quantile_us(0.99),
                cycle_max_us: cycle_hist.percentiles().max,
            });
        }
    }

    let k = *cycle.counters();
    let report = ControllerReport {
        planner: cycle.planner().name().to_string(),
        wake: settings.wake,
        cycle_us: cycle_hist.percentiles(),
        solve_us: cycle.solve_times().percentiles(),
        publish_us: publish_hist.percentiles(),
        notify_us: notify_hist.percentiles(),
        messages: ControllerMessages {
            states_received: k.states_received,
            states_missed: k.states_missed,
            states_rejected: k.states_rejected(),
            commands_sent: k.commands_sent - commands.send_errors.min(k.commands_sent),
            send_errors: commands.send_errors,
        },
        deadline_misses: k.plans_late,
        counters: k,
        state_timeouts,
        record_dropped: recorder.dropped(),
        cycle_allocations: allocations().map(|_| allocs),
        last_estimate: cycle
            .last_command()
            .filter(|c| c.estimate.is_finite())
            .map(|c| PublishedEstimate {
                estimate: c.estimate,
                low: c.estimate_low,
                high: c.estimate_high,
                ess: c.ess,
            }),
    };
    Ok((report, recorder))
}
