//! The chaos soak's faults: their kinds, the seeded schedule that draws them, and how each one
//! went, judged from the plant's per-state recording (what the plant held, and when).
//!
//! A fault's outcome rests on one observable: a *stall*, a stretch of published states after
//! which the plant's held command did not change (no fresh plan arrived). In a healthy loop
//! every state gets its answer within its period, so there is no stall; a frozen or killed
//! controller leaves one as long as the fault, and the plant's watchdog must hold the safe
//! input once the held plan is older than its deadline.

use crate::runtime::plant_loop::PlantRecord;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shm_types::StatusFlags;

/// One kind of injected fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL to `controller run`; the soak starts a new one.
    ControllerKill,
    /// SIGKILL to the episode's plant-sim; the soak starts the next episode's plant.
    PlantKill,
    /// SIGSTOP to the controller, SIGCONT after 20-1000 ms.
    ControllerFreeze,
    /// SIGSTOP to the plant, SIGCONT after 20-1000 ms.
    PlantFreeze,
    /// A busy thread pinned to the controller's CPU for 1-5 s.
    CpuHog,
    /// A process opens the plant's state service with another payload type.
    StrayWrongType,
    /// A process tries to publish states and commands beside the plant and the controller.
    StrayPublisher,
    /// A process subscribes to states and commands and never reads, for 1-5 s.
    StrayIdleSubscriber,
    /// The episode's recording path becomes unwritable (a directory takes its place) until
    /// the plant has tried to write it.
    RecordingUnwritable,
}

impl FaultKind {
    /// Every kind, in the order of the reports.
    pub const ALL: [Self; 9] = [
        Self::ControllerKill,
        Self::PlantKill,
        Self::ControllerFreeze,
        Self::PlantFreeze,
        Self::CpuHog,
        Self::StrayWrongType,
        Self::StrayPublisher,
        Self::StrayIdleSubscriber,
        Self::RecordingUnwritable,
    ];

    /// The name in the JSON and the progress lines.
    pub fn name(self) -> &'static str {
        match self {
            Self::ControllerKill => "controller-kill",
            Self::PlantKill => "plant-kill",
            Self::ControllerFreeze => "controller-freeze",
            Self::PlantFreeze => "plant-freeze",
            Self::CpuHog => "cpu-hog",
            Self::StrayWrongType => "stray-wrong-type",
            Self::StrayPublisher => "stray-publisher",
            Self::StrayIdleSubscriber => "stray-idle-subscriber",
            Self::RecordingUnwritable => "recording-unwritable",
        }
    }

    /// How long the fault lasts, drawn uniformly (s): freezes 0.02-1, the hog and the idle
    /// subscriber 1-5; the others are instants.
    fn length_range(self) -> Option<(f64, f64)> {
        match self {
            Self::ControllerFreeze | Self::PlantFreeze => Some((0.02, 1.0)),
            Self::CpuHog | Self::StrayIdleSubscriber => Some((1.0, 5.0)),
            _ => None,
        }
    }
}

/// One scheduled fault.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// Wall time from the soak's start, s.
    pub at_s: f64,
    /// What.
    pub kind: FaultKind,
    /// How long, s (0 for an instant).
    pub length_s: f64,
}

/// The faults of a chaos soak, drawn from a seed: a Poisson stream of `rate` faults per minute
/// of wall time, the kinds in a fresh shuffled round of all nine each nine faults (so every
/// kind comes as often), none before the previous one has ended and `SETTLE_S` passed.
#[derive(Clone, Debug)]
pub struct ChaosSchedule {
    rng: ChaCha8Rng,
    rate_per_min: f64,
    round: Vec<FaultKind>,
}

/// Wall time between the end of one fault and the earliest next one, s: the loop settles and
/// the outcome of the first is not mixed with the second's.
pub const SETTLE_S: f64 = 1.0;

impl ChaosSchedule {
    /// The schedule of `seed` at `rate_per_min` (> 0).
    pub fn new(seed: u64, rate_per_min: f64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            rate_per_min,
            round: Vec::new(),
        }
    }

    /// The next fault, no earlier than `free_at_s` (the end of the previous one plus
    /// [`SETTLE_S`], or the soak's warm-up).
    pub fn next_after(&mut self, free_at_s: f64) -> Fault {
        if self.round.is_empty() {
            self.round = FaultKind::ALL.to_vec();
            // Fisher-Yates, then taken from the back.
            for i in (1..self.round.len()).rev() {
                let j = self.rng.random_range(0..=i);
                self.round.swap(i, j);
            }
        }
        let kind = self.round.pop().unwrap_or(FaultKind::ControllerFreeze);
        let u: f64 = self.rng.random();
        let gap = -(1.0 - u).ln() * 60.0 / self.rate_per_min;
        let length_s = kind
            .length_range()
            .map_or(0.0, |(lo, hi)| lo + (hi - lo) * self.rng.random::<f64>());
        Fault {
            at_s: free_at_s + gap,
            kind,
            length_s,
        }
    }
}

/// What the soak did for one fault, as it happened (the live part's log).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Injected {
    /// The fault as scheduled (`at_s`: when it was injected).
    pub kind: Option<FaultKind>,
    /// Wall time of the injection from the soak's start, s.
    pub at_s: f64,
    /// How long it lasted as applied (SIGSTOP to SIGCONT, the hog's run...), s.
    pub length_s: f64,
    /// The episode it hit (index from 0).
    pub episode: usize,
    /// Wall time of that episode's plant start, s.
    pub episode_start_s: f64,
    /// A controller kill: wall time until the new controller subscribed, ms; a plant kill:
    /// until the next plant started, ms.
    pub restart_ms: Option<f64>,
    /// A stray's attempt was refused (wrong type, publisher over the limit).
    pub refused: Option<bool>,
    /// The hog's CPU time over its wall time.
    pub cpu_share: Option<f64>,
    /// The idle subscriber received samples it never read (it was connected, and the
    /// publishers overwrote instead of blocking).
    pub samples_waiting: Option<bool>,
    /// A plant freeze or the hog: the plant periods skipped while it lasted (from the plant's
    /// counters, read before and after).
    pub overruns: Option<u64>,
    /// What the soak saw, in words.
    pub note: String,
}

/// How the plant publishes, for reading its recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantTiming {
    /// Plant time between published states, in the model's unit.
    pub period: f64,
    /// Wall time between published states, ms.
    pub wall_period_ms: f64,
    /// The watchdog's deadline in published states (its wall deadline over the wall period).
    pub watchdog_states: f64,
    /// Plant integration periods per wall millisecond (each one a skipped period when the
    /// plant is stopped).
    pub plant_periods_per_ms: f64,
}

impl PlantTiming {
    /// Plant time `dt` as wall milliseconds.
    fn wall_ms(&self, dt: f64) -> f64 {
        dt / self.period * self.wall_period_ms
    }
}

/// A stretch of published states without a fresh command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stall {
    /// Plant time of the last state with a fresh command before it.
    pub last_fresh: f64,
    /// Plant time of the first state with a fresh command after it (`None`: the recording
    /// ended first).
    pub next_fresh: Option<f64>,
    /// Published states in it (each without an answer).
    pub states: u64,
    /// States in it past the watchdog's deadline that the plant did not mark as under the
    /// watchdog's safe input (must be 0).
    pub unsafe_states: u64,
}

impl Stall {
    /// Plant time from the last fresh command to the next, less the one period of a healthy
    /// loop (`None` if no fresh command came).
    pub fn outage(&self, period: f64) -> Option<f64> {
        self.next_fresh
            .map(|t| (t - self.last_fresh - period).max(0.0))
    }
}

/// Every stall of a recording, in order.
pub fn stalls(rows: &[PlantRecord], t: &PlantTiming) -> Vec<Stall> {
    let mut out = Vec::new();
    let mut last_fresh: Option<f64> = None;
    let mut prev_seq = 0u64;
    let mut open: Option<Stall> = None;
    for r in rows {
        let fresh = r.command_seq != 0 && r.command_seq != prev_seq;
        prev_seq = r.command_seq;
        if fresh {
            if let Some(mut s) = open.take() {
                s.next_fresh = Some(r.t);
                out.push(s);
            }
            last_fresh = Some(r.t);
            continue;
        }
        let Some(from) = last_fresh else { continue };
        let s = open.get_or_insert(Stall {
            last_fresh: from,
            next_fresh: None,
            states: 0,
            unsafe_states: 0,
        });
        s.states += 1;
        // The held plan came within a period before `from`; the watchdog is due one deadline
        // after it (plant times are sums of periods: a margin for their rounding).
        let held = (r.t - from) / t.period;
        let due = held > t.watchdog_states + 1.0 + 1e-6;
        if due && !StatusFlags(r.flags).contains(StatusFlags::WATCHDOG) {
            s.unsafe_states += 1;
        }
    }
    out.extend(open);
    out
}

/// The longest stall that overlaps plant times `[from, to]`.
fn longest_in(stalls: &[Stall], from: f64, to: f64) -> Option<Stall> {
    stalls
        .iter()
        .filter(|s| s.last_fresh <= to && s.next_fresh.is_none_or(|n| n >= from))
        .max_by_key(|s| s.states)
        .copied()
}

/// How one fault went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaultOutcome {
    /// What.
    pub kind: FaultKind,
    /// Wall time of the injection from the soak's start, s.
    pub at_s: f64,
    /// How long it lasted, ms.
    pub length_ms: f64,
    /// The episode it hit (from 1).
    pub episode: usize,
    /// The system noticed it (see the kind's `detected_by`).
    pub detected: bool,
    /// The plant was back under fresh plans (or, for a stray or the recording, the loop
    /// went on undisturbed and the next recording was written).
    pub recovered: bool,
    /// Wall time from the fault's end (a kill's instant, a freeze's SIGCONT) until the plant
    /// held a fresh plan again, ms; for the hog and the strays the longest stall while they
    /// lasted; `null` where it does not apply.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub recovery_ms: f64,
    /// States the plant published without a fresh answer in the fault's stall (the plant's
    /// recording counts them).
    pub states_lost: u64,
    /// Stalled states past the watchdog's deadline without the safe input (must be 0).
    pub unsafe_states: u64,
    /// The plant's count for the episode it hit: states published without an applied command
    /// answering them (`null`: no report; a healthy episode loses its last one, answered after
    /// the plant ended).
    #[serde(default)]
    pub commands_lost: Option<u64>,
    /// How it was detected and recovered, in words.
    pub how: String,
}

/// One episode's plant as the outcome needs it.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeView<'a> {
    /// Its per-state recording (`None`: not written, or the plant was killed).
    pub rows: Option<&'a [PlantRecord]>,
    /// Its report said the recording could not be written.
    pub recording_lost: bool,
    /// Commands it applied (`None`: no report).
    pub commands: Option<u64>,
    /// Plant periods it skipped (`None`: no report).
    pub overruns: Option<u64>,
    /// States it published (`None`: no report).
    pub published: Option<u64>,
}

/// How `f` went, from the episode it hit (`hit`) and the next one (`next`, for a plant kill
/// and the recording).
pub fn outcome(
    f: &Injected,
    hit: EpisodeView,
    next: Option<EpisodeView>,
    t: &PlantTiming,
) -> FaultOutcome {
    let kind = f.kind.unwrap_or(FaultKind::ControllerFreeze);
    let mut o = FaultOutcome {
        kind,
        at_s: f.at_s,
        length_ms: f.length_s * 1e3,
        episode: f.episode + 1,
        detected: false,
        recovered: false,
        recovery_ms: f64::NAN,
        states_lost: 0,
        unsafe_states: 0,
        commands_lost: hit
            .published
            .zip(hit.commands)
            .map(|(p, c)| p.saturating_sub(c)),
        how: String::new(),
    };
    let all = hit.rows.map(|r| stalls(r, t)).unwrap_or_default();
    // The fault's plant-time window: the episode's plant clock started with its process
    // (start-up and the plant's first period give some slack).
    let plant_t = |wall_s: f64| (wall_s - f.episode_start_s) * 1e3 / t.wall_period_ms * t.period;
    let slack = 500.0 / t.wall_period_ms * t.period;
    let extra = f.restart_ms.unwrap_or(0.0) * 1e-3;
    let (from, to) = (
        plant_t(f.at_s) - slack,
        plant_t(f.at_s + f.length_s + extra) + slack,
    );
    let stall = longest_in(&all, from, to);
    if let Some(s) = stall {
        o.states_lost = s.states;
        o.unsafe_states = s.unsafe_states;
    }
    match kind {
        FaultKind::ControllerKill | FaultKind::ControllerFreeze => {
            stalled_outcome(&mut o, stall, f, t, hit.rows.is_some())
        }
        FaultKind::PlantKill => plant_kill_outcome(&mut o, f, next, t),
        FaultKind::PlantFreeze => {
            // A stopped plant skips its periods (never caught up): its clock stops with it, so
            // the freeze shows in its count of skipped periods, not as a stall.
            let frozen = (f.length_s * 1e3 * t.plant_periods_per_ms * 0.8) as u64;
            let flagged = hit.rows.is_some_and(|rows| {
                rows.iter().any(|r| {
                    (from..=to).contains(&r.t)
                        && StatusFlags(r.flags).contains(StatusFlags::OVERRUN)
                })
            });
            // The plant's counters over the freeze, else its whole episode's.
            let skipped = f.overruns.or(hit.overruns);
            let counted = skipped.is_some_and(|n| n >= frozen);
            undisturbed_outcome(&mut o, stall, f, t, hit.rows.is_some());
            o.detected = flagged && counted;
            o.how = format!(
                "the plant {} a state after skipped periods and counted {} skipped periods \
                 (the freeze: {frozen} or more); {}",
                if flagged { "flagged" } else { "did not flag" },
                skipped.map_or("no".into(), |n| n.to_string()),
                o.how
            );
        }
        FaultKind::CpuHog
        | FaultKind::StrayIdleSubscriber
        | FaultKind::StrayWrongType
        | FaultKind::StrayPublisher => undisturbed_outcome(&mut o, stall, f, t, hit.rows.is_some()),
        FaultKind::RecordingUnwritable => {
            o.detected = hit.recording_lost;
            o.recovered = next.is_none_or(|n| n.rows.is_some());
            o.how =
                format!(
                "the plant {} the lost recording in its report; the next episode's recording {}",
                if o.detected { "reported" } else { "did not report" },
                match next {
                    None => "was not due (the last episode)",
                    Some(n) if n.rows.is_some() => "was written",
                    Some(_) => "is missing",
                }
            );
        }
    }
    o
}

/// A kill or a freeze of a process in the loop: the plant must have stalled (detected), and
/// must hold a fresh plan again (recovered), the safe input past the watchdog's deadline.
fn stalled_outcome(
    o: &mut FaultOutcome,
    stall: Option<Stall>,
    f: &Injected,
    t: &PlantTiming,
    recorded: bool,
) {
    if !recorded {
        o.how = "the episode's recording is missing".into();
        return;
    }
    let Some(s) = stall else {
        o.how = "no stall in the plant's recording around the fault".into();
        return;
    };
    o.detected = true;
    let outage = s.outage(t.period);
    o.recovered = outage.is_some();
    // A freeze's own length is not recovery; a kill's restart is.
    let own = match o.kind {
        FaultKind::ControllerKill => 0.0,
        _ => f.length_s * 1e3,
    };
    o.recovery_ms = outage.map_or(f64::NAN, |d| (t.wall_ms(d) - own).max(0.0));
    let watchdog = if s.states as f64 > t.watchdog_states + 1.0 {
        if s.unsafe_states == 0 {
            ", the watchdog's safe input held past its deadline"
        } else {
            ", and the plant did NOT hold the safe input past the watchdog's deadline"
        }
    } else {
        ""
    };
    o.how = format!(
        "the plant stalled for {} states{watchdog}; {}",
        s.states,
        if o.recovered {
            "a fresh plan came after it"
        } else {
            "no fresh plan came before the episode ended"
        }
    );
}

/// A plant kill: the controller must serve the next episode's plant (a new run id).
fn plant_kill_outcome(
    o: &mut FaultOutcome,
    f: &Injected,
    next: Option<EpisodeView>,
    t: &PlantTiming,
) {
    let Some(n) = next else {
        o.how = "the last episode: no plant after it to serve".into();
        o.detected = true;
        o.recovered = true;
        return;
    };
    let served = n.commands.unwrap_or(0) > 0;
    o.detected = served;
    o.recovered = served;
    let first = n.rows.and_then(|rows| {
        rows.iter()
            .find(|r| r.command_seq != 0)
            .map(|r| t.wall_ms(r.t))
    });
    o.recovery_ms = match (f.restart_ms, first) {
        (Some(restart), Some(first)) => restart + first,
        _ => f64::NAN,
    };
    o.how = if served {
        "the controller served the next plant run".into()
    } else {
        "the controller did not serve the next plant run".into()
    };
}

/// A fault the loop must ride through: the hog, the strays. Detected by the soak (the hog got
/// the CPU, the stray was refused or its samples waited unread); recovered if the plant never
/// fell back to the watchdog meanwhile.
fn undisturbed_outcome(
    o: &mut FaultOutcome,
    stall: Option<Stall>,
    f: &Injected,
    t: &PlantTiming,
    recorded: bool,
) {
    o.detected = match o.kind {
        FaultKind::CpuHog => f.cpu_share.is_some_and(|s| s > 0.3),
        FaultKind::StrayIdleSubscriber => f.samples_waiting == Some(true),
        _ => f.refused == Some(true),
    };
    let longest = stall.map_or(0, |s| s.states);
    o.recovered = recorded && (longest as f64) <= t.watchdog_states;
    o.recovery_ms = stall
        .and_then(|s| s.outage(t.period))
        .map_or(0.0, |d| t.wall_ms(d));
    o.how = format!(
        "{}; longest stall {longest} states{}",
        f.note,
        if recorded {
            ""
        } else {
            " (the recording is missing)"
        }
    );
}

/// The faults of one kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KindSummary {
    /// What.
    pub kind: FaultKind,
    /// Faults injected.
    pub injected: usize,
    /// Of them, detected.
    pub detected: usize,
    /// Of them, recovered.
    pub recovered: usize,
    /// Recovery times, ms, over those that have one.
    pub recovery_ms: RecoveryMs,
    /// States published without a fresh answer in the faults' stalls.
    pub states_lost: u64,
    /// The plant's commands lost over the episodes the faults hit (see
    /// [`FaultOutcome::commands_lost`]).
    pub commands_lost: u64,
}

/// Recovery times of one kind, ms (`null` in JSON where none has one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecoveryMs {
    /// Median.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub p50: f64,
    /// 99th percentile (nearest rank).
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub p99: f64,
    /// Largest.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub max: f64,
    /// How many had one.
    pub count: u64,
}

/// The chaos part of `soak.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChaosReport {
    /// The schedule's seed.
    pub seed: u64,
    /// Faults per minute of wall time asked for.
    pub rate_per_min: f64,
    /// Per kind, in [`FaultKind::ALL`]'s order (kinds not drawn have 0 injected).
    pub kinds: Vec<KindSummary>,
    /// Every fault, in order.
    pub faults: Vec<FaultOutcome>,
}

impl ChaosReport {
    /// The report of `faults`.
    pub fn new(seed: u64, rate_per_min: f64, faults: Vec<FaultOutcome>) -> Self {
        let kinds = FaultKind::ALL
            .iter()
            .map(|&kind| summary(kind, &faults))
            .collect();
        Self {
            seed,
            rate_per_min,
            kinds,
            faults,
        }
    }

    /// Recovery p99 after controller kills and freezes, ms (NaN if none).
    pub fn controller_recovery_p99_ms(&self) -> f64 {
        let mut v: Vec<f64> = self
            .faults
            .iter()
            .filter(|f| {
                matches!(
                    f.kind,
                    FaultKind::ControllerKill | FaultKind::ControllerFreeze
                )
            })
            .map(|f| f.recovery_ms)
            .filter(|r| r.is_finite())
            .collect();
        quantile(&mut v, 0.99)
    }
}

fn summary(kind: FaultKind, faults: &[FaultOutcome]) -> KindSummary {
    let of: Vec<&FaultOutcome> = faults.iter().filter(|f| f.kind == kind).collect();
    let mut r: Vec<f64> = of
        .iter()
        .map(|f| f.recovery_ms)
        .filter(|r| r.is_finite())
        .collect();
    let recovery_ms = RecoveryMs {
        p50: quantile(&mut r, 0.5),
        p99: quantile(&mut r, 0.99),
        max: r.iter().copied().fold(f64::NAN, f64::max),
        count: r.len() as u64,
    };
    KindSummary {
        kind,
        injected: of.len(),
        detected: of.iter().filter(|f| f.detected).count(),
        recovered: of.iter().filter(|f| f.recovered).count(),
        recovery_ms,
        states_lost: of.iter().map(|f| f.states_lost).sum(),
        commands_lost: of.iter().filter_map(|f| f.commands_lost).sum(),
    }
}

/// The `q` quantile by the nearest rank (NaN if empty).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = (q * v.len() as f64).ceil().max(1.0) as usize;
    v[rank.min(v.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::record::Record;

    const TIMING: PlantTiming = PlantTiming {
        period: 0.01,
        wall_period_ms: 10.0,
        watchdog_states: 10.0,
        plant_periods_per_ms: 1.0,
    };

    fn row(t: f64, command_seq: u64, flags: StatusFlags) -> PlantRecord {
        PlantRecord {
            t,
            command_seq,
            flags: flags.0,
            ..PlantRecord::from_values(&[])
        }
    }

    /// A healthy loop from 0, each state answered, with commands `seq` from `first`.
    fn rows(n: usize, held: impl Fn(usize) -> (u64, StatusFlags)) -> Vec<PlantRecord> {
        (0..n)
            .map(|k| {
                let (seq, flags) = held(k);
                row(k as f64 * 0.01, seq, flags)
            })
            .collect()
    }

    #[test]
    fn the_schedule_is_seeded_and_draws_every_kind_as_often() {
        let draw = |seed| {
            let mut s = ChaosSchedule::new(seed, 3.0);
            let mut free = 5.0;
            (0..900)
                .map(|_| {
                    let f = s.next_after(free);
                    free = f.at_s + f.length_s + SETTLE_S;
                    f
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = (draw(7), draw(7));
        assert_eq!(a, b);
        assert_ne!(a, draw(8));
        for kind in FaultKind::ALL {
            assert_eq!(a.iter().filter(|f| f.kind == kind).count(), 100, "{kind:?}");
        }
        // Poisson gaps of mean 20 s at 3 a minute (plus the faults' lengths and the settling).
        let mut gaps = Vec::new();
        for w in a.windows(2) {
            gaps.push(w[1].at_s - (w[0].at_s + w[0].length_s + SETTLE_S));
        }
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        assert!((mean - 20.0).abs() < 2.0, "mean gap {mean}");
        assert!(gaps.iter().all(|&g| g >= 0.0));
        for f in &a {
            match f.kind.length_range() {
                Some((lo, hi)) => assert!((lo..=hi).contains(&f.length_s), "{f:?}"),
                None => assert_eq!(f.length_s, 0.0),
            }
        }
    }

    #[test]
    fn a_healthy_loop_has_no_stall_and_a_late_answer_one_state() {
        let healthy = rows(100, |k| (k as u64 + 1, StatusFlags::NONE));
        assert!(stalls(&healthy, &TIMING).is_empty());
        let late = rows(100, |k| {
            (if k == 51 { 51 } else { k as u64 + 1 }, StatusFlags::NONE)
        });
        let s = stalls(&late, &TIMING);
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].states, 1);
        assert!((s[0].outage(0.01).unwrap() - 0.01).abs() < 1e-12);
    }

    /// A 300 ms controller outage from state 100 (command 100 held until state 131), the
    /// watchdog set from state 111 on, then a restarted controller's commands from 1.
    fn killed(watchdog_from: usize) -> Vec<PlantRecord> {
        rows(200, |k| {
            let seq = match k {
                0..=100 => k as u64 + 1,
                101..=130 => 101,
                _ => k as u64 - 130,
            };
            let dog = (101..=130).contains(&k) && k >= watchdog_from;
            (
                seq,
                if dog {
                    StatusFlags::WATCHDOG
                } else {
                    StatusFlags::NONE
                },
            )
        })
    }

    fn injected(kind: FaultKind, at_s: f64, length_s: f64) -> Injected {
        Injected {
            kind: Some(kind),
            at_s,
            length_s,
            episode: 0,
            episode_start_s: 0.0,
            ..Injected::default()
        }
    }

    fn view(rows: &[PlantRecord]) -> EpisodeView<'_> {
        EpisodeView {
            rows: Some(rows),
            recording_lost: false,
            commands: Some(rows.len() as u64),
            overruns: Some(0),
            published: Some(rows.len() as u64),
        }
    }

    #[test]
    fn a_killed_controller_is_a_stall_under_the_watchdog_until_the_new_one_answers() {
        let r = killed(111);
        let mut f = injected(FaultKind::ControllerKill, 1.005, 0.0);
        f.restart_ms = Some(250.0);
        let o = outcome(&f, view(&r), None, &TIMING);
        assert!(o.detected && o.recovered, "{o:?}");
        assert_eq!(o.states_lost, 30);
        assert_eq!(o.unsafe_states, 0);
        // From state 100's command to state 131's, less the healthy period: 300 ms.
        assert!((o.recovery_ms - 300.0).abs() < 1e-9, "{}", o.recovery_ms);
        // Without the safe input past the deadline (states 112 on), the states are counted.
        let late_dog = outcome(&f, view(&killed(125)), None, &TIMING);
        assert_eq!(late_dog.unsafe_states, 13);
    }

    #[test]
    fn a_freeze_recovers_after_its_own_length_and_a_missed_stall_is_not_detected() {
        let r = killed(111);
        let o = outcome(
            &injected(FaultKind::ControllerFreeze, 1.005, 0.25),
            view(&r),
            None,
            &TIMING,
        );
        assert!((o.recovery_ms - 50.0).abs() < 1e-9, "{o:?}");
        // A stall far from the fault's window is not this fault's.
        let o = outcome(
            &injected(FaultKind::ControllerFreeze, 0.2, 0.05),
            view(&r[..90]),
            None,
            &TIMING,
        );
        assert!(!o.detected && !o.recovered, "{o:?}");
    }

    #[test]
    fn a_plant_freeze_is_detected_by_its_skipped_periods() {
        // The state after the freeze is flagged; the plant counted 250 skipped periods.
        let r = rows(300, |k| {
            let flags = if k == 150 {
                StatusFlags::OVERRUN
            } else {
                StatusFlags::NONE
            };
            (k as u64 + 1, flags)
        });
        let f = injected(FaultKind::PlantFreeze, 1.5, 0.25);
        let counted = EpisodeView {
            overruns: Some(250),
            ..view(&r)
        };
        let o = outcome(&f, counted, None, &TIMING);
        assert!(o.detected && o.recovered, "{o:?}");
        let uncounted = EpisodeView {
            overruns: Some(100),
            ..view(&r)
        };
        assert!(!outcome(&f, uncounted, None, &TIMING).detected);
        let unflagged = rows(300, |k| (k as u64 + 1, StatusFlags::NONE));
        let o = outcome(
            &f,
            EpisodeView {
                overruns: Some(250),
                ..view(&unflagged)
            },
            None,
            &TIMING,
        );
        assert!(!o.detected);
    }

    #[test]
    fn a_plant_kill_is_recovered_when_the_next_plant_is_served() {
        let next = rows(50, |k| {
            (if k < 3 { 0 } else { k as u64 }, StatusFlags::NONE)
        });
        let mut f = injected(FaultKind::PlantKill, 3.0, 0.0);
        f.restart_ms = Some(40.0);
        let dead = EpisodeView {
            rows: None,
            recording_lost: false,
            commands: None,
            overruns: None,
            published: None,
        };
        let o = outcome(&f, dead, Some(view(&next)), &TIMING);
        assert!(o.detected && o.recovered);
        assert!((o.recovery_ms - 70.0).abs() < 1e-9, "{}", o.recovery_ms);
        let unserved = EpisodeView {
            commands: Some(0),
            ..view(&next)
        };
        let o = outcome(&f, dead, Some(unserved), &TIMING);
        assert!(!o.detected && !o.recovered);
    }

    #[test]
    fn a_stray_is_detected_by_its_refusal_and_recovered_without_a_watchdog_stall() {
        let healthy = rows(300, |k| (k as u64 + 1, StatusFlags::NONE));
        let mut f = injected(FaultKind::StrayPublisher, 1.0, 0.0);
        f.refused = Some(true);
        let o = outcome(&f, view(&healthy), None, &TIMING);
        assert!(o.detected && o.recovered && o.recovery_ms == 0.0, "{o:?}");
        f.refused = Some(false);
        assert!(!outcome(&f, view(&healthy), None, &TIMING).detected);
        let mut hog = injected(FaultKind::CpuHog, 0.9, 0.5);
        hog.cpu_share = Some(0.5);
        let o = outcome(&hog, view(&killed(111)), None, &TIMING);
        assert!(
            o.detected && !o.recovered,
            "a 30-state stall under the hog: {o:?}"
        );
    }

    #[test]
    fn the_summary_counts_per_kind_and_the_controller_p99() {
        let o = |kind, recovery_ms, ok| FaultOutcome {
            kind,
            at_s: 0.0,
            length_ms: 0.0,
            episode: 1,
            detected: ok,
            recovered: ok,
            recovery_ms,
            states_lost: 2,
            unsafe_states: 0,
            commands_lost: Some(1),
            how: String::new(),
        };
        let r = ChaosReport::new(
            1,
            3.0,
            vec![
                o(FaultKind::ControllerKill, 120.0, true),
                o(FaultKind::ControllerFreeze, 30.0, true),
                o(FaultKind::ControllerKill, f64::NAN, false),
                o(FaultKind::StrayPublisher, 0.0, true),
            ],
        );
        let kill = &r.kinds[0];
        assert_eq!((kill.injected, kill.detected, kill.recovered), (2, 1, 1));
        assert_eq!((kill.states_lost, kill.recovery_ms.count), (4, 1));
        assert_eq!(kill.commands_lost, 2);
        assert_eq!(r.kinds.iter().map(|k| k.injected).sum::<usize>(), 4);
        assert_eq!(r.controller_recovery_p99_ms(), 120.0);
        // A kind without recovery times reads back from its nulls.
        let json = serde_json::to_string(&r).unwrap();
        let back: ChaosReport = serde_json::from_str(&json).unwrap();
        assert!(back.kinds[1].recovery_ms.p50.is_nan());
        assert_eq!(back.kinds[0].recovery_ms, kill.recovery_ms);
        assert!(back.faults[2].recovery_ms.is_nan());
    }
}
