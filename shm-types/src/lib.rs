//! The wire between controller and plant: `#[repr(C)]` zero-copy payloads, service names, limits.
//! No maths, no allocation in anything the real-time loops call.
//!
//! Every payload derives iceoryx2's [`ZeroCopySend`] with an explicit, versioned
//! `#[type_name("...")]`, so that two processes built from different commits refuse to talk
//! (iceoryx2 reports `IncompatibleTypes`) instead of misreading each other's bytes. Change the
//! version suffix whenever a layout changes.
//!
//! Services, for a channel prefix `C` (see [`ServiceNames`]):
//! - `C/state` ([`PlantState`]) and its event `C/state/event`: plant -> controller
//! - `C/command` ([`Command`]) and its event `C/command/event`: controller -> plant
//! - `C/telemetry/plant` ([`PlantTelemetry`]) and `C/telemetry/controller`
//!   ([`ControllerTelemetry`]): four times a second, for monitors such as `controller demo`

#![warn(missing_docs)]

pub use iceoryx2::prelude::ZeroCopySend;

/// Most knots a [`Command`] can carry.
pub const MAX_KNOTS: usize = 64;

/// Fewest knots a valid [`Command`] carries (a piecewise-linear plan needs two).
pub const MIN_KNOTS: usize = 2;

/// Longest channel prefix accepted by [`ServiceNames::new`] (iceoryx2 service names are limited
/// to 255 bytes; the longest suffix is 21 bytes).
pub const MAX_CHANNEL_LEN: usize = 200;

/// The default channel prefix.
pub const DEFAULT_CHANNEL: &str = "drivetrain";

/// Publishers allowed per service: one. Each service has a single writer (the plant the states
/// and its telemetry, the controller the commands and its telemetry), so a second plant or
/// controller on a live channel cannot get a publisher; a dead writer's slot is freed by the
/// dead-node cleanup a new writer runs before it creates its publisher.
pub const MAX_PUBLISHERS: usize = 1;
/// Subscribers allowed per service (the peer, a monitor, a restarted peer).
pub const MAX_SUBSCRIBERS: usize = 4;
/// Nodes allowed per service.
pub const MAX_NODES: usize = 8;
/// Notifiers allowed per event service.
pub const MAX_NOTIFIERS: usize = 4;
/// Listeners allowed per event service.
pub const MAX_LISTENERS: usize = 4;

/// Status flags of a [`PlantState`], a `u32` bit set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct StatusFlags(pub u32);

impl StatusFlags {
    /// No flag set.
    pub const NONE: Self = Self(0);
    /// The safe torque (0) is applied because of a watchdog condition
    /// ([`Self::PLAN_EXHAUSTED`] or [`Self::COMMAND_TIMEOUT`]).
    pub const WATCHDOG: Self = Self(1 << 0);
    /// The current plan ended before the plant time.
    pub const PLAN_EXHAUSTED: Self = Self(1 << 1);
    /// No valid command arrived within the watchdog timeout.
    pub const COMMAND_TIMEOUT: Self = Self(1 << 2);
    /// No command has been received yet (safe torque, not a watchdog event).
    pub const NO_COMMAND_YET: Self = Self(1 << 3);
    /// At least one period was missed since the previous published state.
    pub const OVERRUN: Self = Self(1 << 4);
    /// The last received command was rejected.
    pub const COMMAND_REJECTED: Self = Self(1 << 5);
    /// The torque of the plan was clipped to the plant's limits.
    pub const TORQUE_CLIPPED: Self = Self(1 << 6);
    /// The held command's plan relaxes a soft chance constraint (its status is
    /// [`SolverStatus::Softened`]).
    pub const CONSTRAINT_SOFTENED: Self = Self(1 << 7);

    /// Every flag with its name, for printing.
    pub const NAMES: [(Self, &'static str); 8] = [
        (Self::WATCHDOG, "watchdog"),
        (Self::PLAN_EXHAUSTED, "plan_exhausted"),
        (Self::COMMAND_TIMEOUT, "command_timeout"),
        (Self::NO_COMMAND_YET, "no_command_yet"),
        (Self::OVERRUN, "overrun"),
        (Self::COMMAND_REJECTED, "command_rejected"),
        (Self::TORQUE_CLIPPED, "torque_clipped"),
        (Self::CONSTRAINT_SOFTENED, "constraint_softened"),
    ];

    /// Whether every bit of `other` is set.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// `self` with the bits of `other` set.
    pub const fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }

    /// Sets or clears the bits of `other`.
    pub fn set(&mut self, other: Self, on: bool) {
        if on {
            self.0 |= other.0;
        } else {
            self.0 &= !other.0;
        }
    }

    /// Whether no bit is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
}

impl std::ops::BitOr for StatusFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        self.with(rhs)
    }
}

impl std::fmt::Display for StatusFlags {
    /// `watchdog|plan_exhausted`, or `-` when empty.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.is_empty() {
            return f.write_str("-");
        }
        let mut first = true;
        for (flag, name) in Self::NAMES {
            if self.contains(flag) {
                if !first {
                    f.write_str("|")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        Ok(())
    }
}

/// One measurement of the plant, published at the plant's publish rate.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::PlantState.v1")]
pub struct PlantState {
    /// Sequence number, strictly increasing from 1 within one plant run.
    pub seq: u64,
    /// Plant (simulation) time, seconds since the plant started.
    pub plant_time: f64,
    /// `CLOCK_MONOTONIC` at publication, nanoseconds (same clock in every process of a host).
    pub timestamp_ns: u64,
    /// Angle `theta`, rad.
    pub angle: f64,
    /// Speed `theta'`, rad/s.
    pub speed: f64,
    /// Torque applied at `plant_time`.
    pub torque: f64,
    /// Sequence number of the command whose plan is applied (0: none).
    pub command_seq: u64,
    /// [`StatusFlags`] bits.
    pub flags: u32,
    /// Identifies one run of the plant process (non-zero); a change tells the controller that
    /// the plant restarted and its sequence numbers start again.
    pub run_id: u32,
}

impl Default for PlantState {
    fn default() -> Self {
        Self {
            seq: 0,
            plant_time: 0.0,
            timestamp_ns: 0,
            angle: 0.0,
            speed: 0.0,
            torque: 0.0,
            command_seq: 0,
            flags: 0,
            run_id: 0,
        }
    }
}

/// Why a [`PlantState`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateRejection {
    /// `seq` is 0.
    ZeroSequence,
    /// A field is NaN or infinite; the name says which.
    NonFinite(&'static str),
}

impl std::fmt::Display for StateRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ZeroSequence => f.write_str("state sequence number 0"),
            Self::NonFinite(field) => write!(f, "state field {field} is not finite"),
        }
    }
}

impl PlantState {
    /// The flags as a [`StatusFlags`].
    pub fn status(&self) -> StatusFlags {
        StatusFlags(self.flags)
    }

    /// `[angle, speed]`.
    pub fn x(&self) -> [f64; 2] {
        [self.angle, self.speed]
    }

    /// Checks what can be checked without history: finite values and a non-zero sequence number.
    pub fn validate(&self) -> Result<(), StateRejection> {
        if self.seq == 0 {
            return Err(StateRejection::ZeroSequence);
        }
        for (name, v) in [
            ("plant_time", self.plant_time),
            ("angle", self.angle),
            ("speed", self.speed),
            ("torque", self.torque),
        ] {
            if !v.is_finite() {
                return Err(StateRejection::NonFinite(name));
            }
        }
        Ok(())
    }
}

/// How the plan of a [`Command`] came about; travels as `u32`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum SolverStatus {
    /// Solved (or, for a non-iterative planner, computed) within the budget.
    Ok = 0,
    /// The iteration limit was hit; the plan is the last iterate.
    MaxIterations = 1,
    /// The planner failed; the plan is the previous one, shifted.
    FailedShifted = 2,
    /// The planner took longer than the budget; the plan is the previous one, shifted.
    LateShifted = 3,
    /// A fallback law produced the plan.
    Fallback = 4,
    /// Solved within the budget, but a soft chance constraint could not hold: its slack is
    /// active, the plan relaxes the constraint.
    Softened = 5,
    /// The hard chance constraints could not hold within the torque bounds (the QP was
    /// infeasible); the plan is the previous one, shifted.
    InfeasibleShifted = 6,
}

impl SolverStatus {
    /// Every status, for printing and tests.
    pub const ALL: [Self; 7] = [
        Self::Ok,
        Self::MaxIterations,
        Self::FailedShifted,
        Self::LateShifted,
        Self::Fallback,
        Self::Softened,
        Self::InfeasibleShifted,
    ];

    /// The wire value.
    pub const fn to_u32(self) -> u32 {
        self as u32
    }

    /// Parses a wire value.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Ok),
            1 => Some(Self::MaxIterations),
            2 => Some(Self::FailedShifted),
            3 => Some(Self::LateShifted),
            4 => Some(Self::Fallback),
            5 => Some(Self::Softened),
            6 => Some(Self::InfeasibleShifted),
            _ => None,
        }
    }

    /// Short lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::MaxIterations => "max_iterations",
            Self::FailedShifted => "failed_shifted",
            Self::LateShifted => "late_shifted",
            Self::Fallback => "fallback",
            Self::Softened => "softened",
            Self::InfeasibleShifted => "infeasible_shifted",
        }
    }
}

/// A torque plan from the controller: piecewise linear through `knots[..n_knots]`, the first at
/// `plan_start` (plant time), spaced `knot_spacing` seconds apart. The plan ends at its last knot.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::Command.v1")]
pub struct Command {
    /// Sequence number, strictly increasing from 1 within one controller run.
    pub seq: u64,
    /// The [`PlantState::seq`] this command answers.
    pub answers_state_seq: u64,
    /// Plant time of the first knot, seconds.
    pub plan_start: f64,
    /// Seconds between knots, > 0.
    pub knot_spacing: f64,
    /// Knots in use, `MIN_KNOTS..=MAX_KNOTS`.
    pub n_knots: u32,
    /// [`SolverStatus`] as `u32`.
    pub solver_status: u32,
    /// Identifies one run of the controller process (non-zero); a change tells the plant that
    /// the controller restarted and its sequence numbers start again.
    pub run_id: u32,
    /// Explicit padding, zero.
    pub reserved: u32,
    /// Time the planner took, microseconds.
    pub solve_time_us: f64,
    /// Estimate of the uncertain parameter (adaptive mode); NaN when unused.
    pub estimate: f64,
    /// Lower end of the estimate's credible interval; NaN when unused.
    pub estimate_low: f64,
    /// Upper end of the estimate's credible interval; NaN when unused.
    pub estimate_high: f64,
    /// Effective sample size behind the estimate; NaN when unused.
    pub ess: f64,
    /// Torque knot values, N m; entries from `n_knots` on are ignored.
    pub knots: [f64; MAX_KNOTS],
}

impl Default for Command {
    fn default() -> Self {
        Self {
            seq: 0,
            answers_state_seq: 0,
            plan_start: 0.0,
            knot_spacing: 0.0,
            n_knots: 0,
            solver_status: SolverStatus::Ok.to_u32(),
            run_id: 0,
            reserved: 0,
            solve_time_us: 0.0,
            estimate: f64::NAN,
            estimate_low: f64::NAN,
            estimate_high: f64::NAN,
            ess: f64::NAN,
            knots: [0.0; MAX_KNOTS],
        }
    }
}

/// Why a [`Command`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandRejection {
    /// `seq` is 0.
    ZeroSequence,
    /// `n_knots` is below [`MIN_KNOTS`] or above [`MAX_KNOTS`].
    KnotCount(u32),
    /// `knot_spacing` is not a finite positive number.
    KnotSpacing,
    /// `plan_start` is not finite.
    PlanStart,
    /// The knot at this index is not finite.
    NonFiniteKnot(u32),
    /// `solver_status` is not a known [`SolverStatus`].
    UnknownStatus(u32),
}

impl std::fmt::Display for CommandRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ZeroSequence => f.write_str("command sequence number 0"),
            Self::KnotCount(n) => write!(f, "n_knots = {n} outside {MIN_KNOTS}..={MAX_KNOTS}"),
            Self::KnotSpacing => f.write_str("knot_spacing is not a finite positive number"),
            Self::PlanStart => f.write_str("plan_start is not finite"),
            Self::NonFiniteKnot(i) => write!(f, "knot {i} is not finite"),
            Self::UnknownStatus(s) => write!(f, "unknown solver_status {s}"),
        }
    }
}

impl Command {
    /// The knots in use (empty if `n_knots` is out of range).
    pub fn plan(&self) -> &[f64] {
        let n = self.n_knots as usize;
        if n <= MAX_KNOTS {
            &self.knots[..n]
        } else {
            &[]
        }
    }

    /// The plant time of the last knot.
    pub fn plan_end(&self) -> f64 {
        self.plan_start + self.knot_spacing * (self.n_knots.max(1) - 1) as f64
    }

    /// The solver status, if known.
    pub fn status(&self) -> Option<SolverStatus> {
        SolverStatus::from_u32(self.solver_status)
    }

    /// Checks the sequence number, the knot count, the spacing, the start time, the knots in use
    /// and the status. The estimate fields are free (NaN when unused).
    pub fn validate(&self) -> Result<(), CommandRejection> {
        if self.seq == 0 {
            return Err(CommandRejection::ZeroSequence);
        }
        if (self.n_knots as usize) < MIN_KNOTS || self.n_knots as usize > MAX_KNOTS {
            return Err(CommandRejection::KnotCount(self.n_knots));
        }
        if !(self.knot_spacing.is_finite() && self.knot_spacing > 0.0) {
            return Err(CommandRejection::KnotSpacing);
        }
        if !self.plan_start.is_finite() {
            return Err(CommandRejection::PlanStart);
        }
        if let Some(i) = self.plan().iter().position(|k| !k.is_finite()) {
            return Err(CommandRejection::NonFiniteKnot(i as u32));
        }
        if self.status().is_none() {
            return Err(CommandRejection::UnknownStatus(self.solver_status));
        }
        Ok(())
    }
}

/// The plant's counters, published four times a second for monitors.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::PlantTelemetry.v1")]
pub struct PlantTelemetry {
    /// Plant time, seconds.
    pub plant_time: f64,
    /// Angle, rad.
    pub angle: f64,
    /// Speed, rad/s.
    pub speed: f64,
    /// Torque applied.
    pub torque: f64,
    /// Integration steps taken.
    pub steps: u64,
    /// States published.
    pub states_published: u64,
    /// Valid commands received and applied.
    pub commands_received: u64,
    /// Commands rejected (invalid or not newer).
    pub commands_rejected: u64,
    /// Missed periods.
    pub overruns: u64,
    /// Entries into the watchdog state.
    pub watchdog_events: u64,
    /// Round trip (state published -> answering command held), p50, microseconds.
    pub round_trip_p50_us: f64,
    /// Round trip p99, microseconds.
    pub round_trip_p99_us: f64,
    /// Current [`StatusFlags`] bits.
    pub flags: u32,
    /// Explicit padding, zero.
    pub reserved: u32,
}

/// The controller's counters, published four times a second for monitors.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::ControllerTelemetry.v1")]
pub struct ControllerTelemetry {
    /// Plant time of the last state answered.
    pub plant_time: f64,
    /// States received (valid or not).
    pub states_received: u64,
    /// States rejected (non-finite, stale, out of order).
    pub states_rejected: u64,
    /// Commands published.
    pub commands_sent: u64,
    /// Plans that failed and were bridged by the shifted previous plan.
    pub plans_failed: u64,
    /// Plans over the time budget, bridged by the shifted previous plan.
    pub plans_late: u64,
    /// Cycle time (state received -> command published) p50, microseconds.
    pub cycle_p50_us: f64,
    /// Cycle time p99, microseconds.
    pub cycle_p99_us: f64,
    /// Cycle time max, microseconds.
    pub cycle_max_us: f64,
}

/// The iceoryx2 service names of one channel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    /// The channel prefix.
    pub channel: String,
    /// [`PlantState`] publish-subscribe service.
    pub state: String,
    /// Event service notified after each state.
    pub state_event: String,
    /// [`Command`] publish-subscribe service.
    pub command: String,
    /// Event service notified after each command.
    pub command_event: String,
    /// [`PlantTelemetry`] service.
    pub plant_telemetry: String,
    /// [`ControllerTelemetry`] service.
    pub controller_telemetry: String,
}

/// Why a channel name was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelError(pub String);

impl std::fmt::Display for ChannelError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ChannelError {}

impl ServiceNames {
    /// The names for `channel`: 1 to [`MAX_CHANNEL_LEN`] characters of `[A-Za-z0-9_.-/]`, not
    /// starting or ending with `/`.
    pub fn new(channel: &str) -> Result<Self, ChannelError> {
        validate_channel(channel)?;
        let n = |suffix: &str| format!("{channel}/{suffix}");
        Ok(Self {
            channel: channel.to_string(),
            state: n("state"),
            state_event: n("state/event"),
            command: n("command"),
            command_event: n("command/event"),
            plant_telemetry: n("telemetry/plant"),
            controller_telemetry: n("telemetry/controller"),
        })
    }
}

/// Checks a channel prefix (see [`ServiceNames::new`]).
pub fn validate_channel(channel: &str) -> Result<(), ChannelError> {
    if channel.is_empty() {
        return Err(ChannelError("--channel must not be empty".into()));
    }
    if channel.len() > MAX_CHANNEL_LEN {
        return Err(ChannelError(format!(
            "--channel is {} characters long, at most {MAX_CHANNEL_LEN} allowed",
            channel.len()
        )));
    }
    if let Some(c) = channel
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/')))
    {
        return Err(ChannelError(format!(
            "--channel \"{channel}\" contains '{c}'; allowed are letters, digits and _ - . /"
        )));
    }
    if channel.starts_with('/') || channel.ends_with('/') || channel.contains("//") {
        return Err(ChannelError(format!(
            "--channel \"{channel}\" must not start or end with '/' or contain \"//\""
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good_command() -> Command {
        let mut c = Command {
            seq: 1,
            answers_state_seq: 1,
            plan_start: 0.5,
            knot_spacing: 0.1,
            n_knots: 21,
            ..Default::default()
        };
        c.knots[..21].fill(1.0);
        c
    }

    #[test]
    fn type_names_are_versioned() {
        unsafe {
            assert_eq!(PlantState::type_name(), "gpc_mpc::PlantState.v1");
            assert_eq!(Command::type_name(), "gpc_mpc::Command.v1");
            assert!(PlantTelemetry::type_name().ends_with(".v1"));
            assert!(ControllerTelemetry::type_name().ends_with(".v1"));
        }
    }

    #[test]
    fn layouts_have_no_hidden_padding() {
        assert_eq!(std::mem::size_of::<PlantState>(), 8 * 8);
        assert_eq!(
            std::mem::size_of::<Command>(),
            8 * 4 + 4 * 4 + 8 * 5 + 8 * MAX_KNOTS
        );
        assert_eq!(std::mem::align_of::<Command>(), 8);
    }

    #[test]
    fn default_command_marks_the_estimate_unused() {
        let c = Command::default();
        assert!(c.estimate.is_nan() && c.estimate_low.is_nan());
        assert!(c.estimate_high.is_nan() && c.ess.is_nan());
    }

    #[test]
    fn state_validation() {
        let mut s = PlantState {
            seq: 3,
            angle: 1.0,
            ..Default::default()
        };
        assert_eq!(s.validate(), Ok(()));
        s.speed = f64::NAN;
        assert_eq!(s.validate(), Err(StateRejection::NonFinite("speed")));
        s.speed = 0.0;
        s.angle = f64::INFINITY;
        assert_eq!(s.validate(), Err(StateRejection::NonFinite("angle")));
        s.angle = 0.0;
        s.seq = 0;
        assert_eq!(s.validate(), Err(StateRejection::ZeroSequence));
        assert!(StateRejection::NonFinite("angle")
            .to_string()
            .contains("angle"));
    }

    #[test]
    fn command_validation() {
        assert_eq!(good_command().validate(), Ok(()));
        let check = |f: &dyn Fn(&mut Command), want: CommandRejection| {
            let mut c = good_command();
            f(&mut c);
            assert_eq!(c.validate(), Err(want));
        };
        check(&|c| c.seq = 0, CommandRejection::ZeroSequence);
        check(&|c| c.n_knots = 0, CommandRejection::KnotCount(0));
        check(&|c| c.n_knots = 1, CommandRejection::KnotCount(1));
        check(&|c| c.n_knots = 65, CommandRejection::KnotCount(65));
        check(&|c| c.knot_spacing = 0.0, CommandRejection::KnotSpacing);
        check(
            &|c| c.knot_spacing = f64::NAN,
            CommandRejection::KnotSpacing,
        );
        check(
            &|c| c.plan_start = f64::NEG_INFINITY,
            CommandRejection::PlanStart,
        );
        check(
            &|c| c.knots[7] = f64::NAN,
            CommandRejection::NonFiniteKnot(7),
        );
        check(
            &|c| c.solver_status = 99,
            CommandRejection::UnknownStatus(99),
        );
        // Knots beyond n_knots are ignored.
        let mut c = good_command();
        c.knots[40] = f64::NAN;
        assert_eq!(c.validate(), Ok(()));
        c.n_knots = MAX_KNOTS as u32;
        c.knots.fill(0.0);
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn plan_accessors() {
        let c = good_command();
        assert_eq!(c.plan().len(), 21);
        assert!((c.plan_end() - 2.5).abs() < 1e-12);
        let mut bad = c;
        bad.n_knots = 1000;
        assert!(bad.plan().is_empty());
    }

    #[test]
    fn solver_status_round_trips() {
        for s in SolverStatus::ALL {
            assert_eq!(SolverStatus::from_u32(s.to_u32()), Some(s));
            assert!(!s.name().is_empty());
        }
        assert_eq!(SolverStatus::from_u32(SolverStatus::ALL.len() as u32), None);
    }

    #[test]
    fn flags() {
        let mut f = StatusFlags::WATCHDOG | StatusFlags::PLAN_EXHAUSTED;
        assert!(f.contains(StatusFlags::WATCHDOG));
        assert!(!f.contains(StatusFlags::COMMAND_TIMEOUT));
        assert_eq!(f.to_string(), "watchdog|plan_exhausted");
        f.set(StatusFlags::WATCHDOG, false);
        assert_eq!(f, StatusFlags::PLAN_EXHAUSTED);
        assert_eq!(StatusFlags::NONE.to_string(), "-");
        // Every flag is a distinct single bit.
        let all = StatusFlags::NAMES.iter().fold(0u32, |acc, (f, _)| {
            assert_eq!(f.0.count_ones(), 1);
            assert_eq!(acc & f.0, 0);
            acc | f.0
        });
        assert_eq!(all.count_ones() as usize, StatusFlags::NAMES.len());
    }

    #[test]
    fn service_names() {
        let n = ServiceNames::new("test/loop-1").unwrap();
        assert_eq!(n.state, "test/loop-1/state");
        assert_eq!(n.command, "test/loop-1/command");
        assert_eq!(n.state_event, "test/loop-1/state/event");
        assert_eq!(n.command_event, "test/loop-1/command/event");
        assert_ne!(n.plant_telemetry, n.controller_telemetry);
        assert!(ServiceNames::new(DEFAULT_CHANNEL).is_ok());
        for bad in ["", "a b", "/x", "x/", "a//b", "ü"] {
            assert!(ServiceNames::new(bad).is_err(), "{bad:?}");
        }
        assert!(ServiceNames::new(&"x".repeat(MAX_CHANNEL_LEN + 1)).is_err());
        assert!(ServiceNames::new(&"x".repeat(MAX_CHANNEL_LEN)).is_ok());
    }
}
