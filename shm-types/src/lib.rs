//! The wire between controller and plant: `#[repr(C)]` zero-copy payloads, service names, limits.
//! No maths, no allocation in anything the real-time loops call.
//!
//! Every payload derives iceoryx2's [`ZeroCopySend`] with an explicit, versioned
//! `#[type_name("...")]`, so that two processes built from different commits refuse to talk
//! (iceoryx2 reports `IncompatibleTypes`) instead of misreading each other's bytes. Change the
//! version suffix whenever a layout changes.
//!
//! Any model travels: a [`Measurement`] carries the plant's state vector (up to [`MAX_STATES`])
//! and an [`InputPlan`] one piecewise-linear plan per input (up to [`MAX_INPUTS`]), each with
//! the [`ModelTag`] of its sender, so that a controller and a plant of different models refuse
//! each other.
//!
//! Services, for a channel prefix `C` (see [`ServiceNames`], which pairs each with its type):
//! - `C/state` ([`Measurement`]) and its event `C/state/event`: plant -> controller
//! - `C/command` ([`InputPlan`]) and its event `C/command/event`: controller -> plant
//! - `C/telemetry/plant` ([`PlantTelemetry`]) and `C/telemetry/controller`
//!   ([`ControllerTelemetry`]): four times a second, for monitors such as `controller demo`

#![warn(missing_docs)]

pub use iceoryx2::prelude::ZeroCopySend;

/// Most knots per input an [`InputPlan`] can carry.
pub const MAX_KNOTS: usize = 64;

/// Fewest knots a valid [`InputPlan`] carries (a piecewise-linear plan needs two).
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

/// Status flags of a [`Measurement`], a `u32` bit set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct StatusFlags(pub u32);

impl StatusFlags {
    /// No flag set.
    pub const NONE: Self = Self(0);
    /// The safe input (the plant's) is applied because of a watchdog condition
    /// ([`Self::PLAN_EXHAUSTED`] or [`Self::COMMAND_TIMEOUT`]).
    pub const WATCHDOG: Self = Self(1 << 0);
    /// The current plan ended before the plant time.
    pub const PLAN_EXHAUSTED: Self = Self(1 << 1);
    /// No valid command arrived within the watchdog timeout.
    pub const COMMAND_TIMEOUT: Self = Self(1 << 2);
    /// No command has been received yet (safe input, not a watchdog event).
    pub const NO_COMMAND_YET: Self = Self(1 << 3);
    /// At least one period was missed since the previous published state.
    pub const OVERRUN: Self = Self(1 << 4);
    /// The last received command was rejected.
    pub const COMMAND_REJECTED: Self = Self(1 << 5);
    /// An input of the plan was clipped to the plant's limits.
    pub const INPUT_CLIPPED: Self = Self(1 << 6);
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
        (Self::INPUT_CLIPPED, "input_clipped"),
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
    /// `watchdog|plan_exhausted`, or `-` when empty; bits without a name in hex
    /// (`watchdog|0x100`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.is_empty() {
            return f.write_str("-");
        }
        let mut first = true;
        let mut unnamed = self.0;
        for (flag, name) in Self::NAMES {
            if self.contains(flag) {
                if !first {
                    f.write_str("|")?;
                }
                f.write_str(name)?;
                first = false;
                unnamed &= !flag.0;
            }
        }
        if unnamed != 0 {
            if !first {
                f.write_str("|")?;
            }
            write!(f, "{unnamed:#x}")?;
        }
        Ok(())
    }
}

/// Most states a model on the wire can have.
pub const MAX_STATES: usize = 8;

/// Most inputs a model on the wire can have.
pub const MAX_INPUTS: usize = 4;

/// Longest model name a [`ModelTag`] carries, bytes.
pub const MAX_MODEL_NAME: usize = 24;

/// FNV-1a of `bytes`: the stable 64-bit identity of a model name.
pub const fn fnv1a(bytes: &[u8]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    hash
}

/// Which model a message belongs to: its name, identity and dimensions. A controller for one
/// model refuses a plant of another at start-up (and the plant the controller's plans), naming
/// both.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::ModelTag.v2")]
pub struct ModelTag {
    /// [`fnv1a`] of the name.
    pub id: u64,
    /// States of the model, `1..=MAX_STATES`.
    pub n_states: u32,
    /// Inputs of the model, `1..=MAX_INPUTS`.
    pub n_inputs: u32,
    /// The model's name, UTF-8, zero-padded.
    pub name: [u8; MAX_MODEL_NAME],
}

impl Default for ModelTag {
    fn default() -> Self {
        Self {
            id: 0,
            n_states: 0,
            n_inputs: 0,
            name: [0; MAX_MODEL_NAME],
        }
    }
}

impl ModelTag {
    /// The tag of model `name` with `n_states` states and `n_inputs` inputs; `None` if the
    /// name is empty, too long or has a zero byte (the padding, which would cut it short), or
    /// a dimension is 0 or above its maximum.
    pub const fn new(name: &str, n_states: usize, n_inputs: usize) -> Option<Self> {
        let bytes = name.as_bytes();
        if bytes.is_empty() || bytes.len() > MAX_MODEL_NAME {
            return None;
        }
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i] == 0 {
                return None;
            }
            i += 1;
        }
        if n_states == 0 || n_states > MAX_STATES || n_inputs == 0 || n_inputs > MAX_INPUTS {
            return None;
        }
        let mut padded = [0u8; MAX_MODEL_NAME];
        let mut i = 0;
        while i < bytes.len() {
            padded[i] = bytes[i];
            i += 1;
        }
        Some(Self {
            id: fnv1a(bytes),
            n_states: n_states as u32,
            n_inputs: n_inputs as u32,
            name: padded,
        })
    }

    /// The name (up to the first zero byte; `"?"` if it is not UTF-8).
    pub fn name(&self) -> &str {
        let len = self
            .name
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(MAX_MODEL_NAME);
        std::str::from_utf8(&self.name[..len]).unwrap_or("?")
    }

    /// Whether `other` is the same model (identity and dimensions).
    pub fn matches(&self, other: &Self) -> bool {
        self.id == other.id && self.n_states == other.n_states && self.n_inputs == other.n_inputs
    }

    /// Whether the dimensions are within the wire's limits and the identity is the name's.
    pub fn is_valid(&self) -> bool {
        let states = self.n_states as usize;
        let inputs = self.n_inputs as usize;
        (1..=MAX_STATES).contains(&states)
            && (1..=MAX_INPUTS).contains(&inputs)
            && self.id == fnv1a(self.name().as_bytes())
    }
}

impl std::fmt::Display for ModelTag {
    /// `cstr (4 states, 2 inputs)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "\"{}\" ({} states, {} inputs)",
            self.name(),
            self.n_states,
            self.n_inputs
        )
    }
}

/// One measurement of the plant, published at the plant's publish rate: the state vector of its
/// model and the inputs applied.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::Measurement.v2")]
pub struct Measurement {
    /// Sequence number, strictly increasing from 1 within one plant run.
    pub seq: u64,
    /// Plant time in the model's time unit since the plant started.
    pub plant_time: f64,
    /// `CLOCK_MONOTONIC` at publication, nanoseconds (same clock in every process of a host).
    pub timestamp_ns: u64,
    /// Sequence number of the command whose plan is applied (0: none).
    pub command_seq: u64,
    /// [`StatusFlags`] bits.
    pub flags: u32,
    /// Identifies one run of the plant process (non-zero); a change tells the controller that
    /// the plant restarted and its sequence numbers start again.
    pub run_id: u32,
    /// The plant's model; `x` and `u` hold `model.n_states` and `model.n_inputs` values.
    pub model: ModelTag,
    /// The measured state, in the model's state order; entries from `n_states` on are zero.
    pub x: [f64; MAX_STATES],
    /// The inputs applied at `plant_time`; entries from `n_inputs` on are zero.
    pub u: [f64; MAX_INPUTS],
}

impl Default for Measurement {
    fn default() -> Self {
        Self {
            seq: 0,
            plant_time: 0.0,
            timestamp_ns: 0,
            command_seq: 0,
            flags: 0,
            run_id: 0,
            model: ModelTag::default(),
            x: [0.0; MAX_STATES],
            u: [0.0; MAX_INPUTS],
        }
    }
}

/// Why a [`Measurement`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateRejection {
    /// `seq` is 0.
    ZeroSequence,
    /// The model tag's dimensions are out of range or its identity is not its name's.
    BadModel,
    /// `plant_time` is NaN or infinite.
    NonFiniteTime,
    /// State `i` is NaN or infinite.
    NonFiniteState(u32),
    /// Input `i` is NaN or infinite.
    NonFiniteInput(u32),
}

impl std::fmt::Display for StateRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ZeroSequence => f.write_str("state sequence number 0"),
            Self::BadModel => f.write_str("state's model tag is invalid"),
            Self::NonFiniteTime => f.write_str("state field plant_time is not finite"),
            Self::NonFiniteState(i) => write!(f, "state x[{i}] is not finite"),
            Self::NonFiniteInput(i) => write!(f, "state's applied input u[{i}] is not finite"),
        }
    }
}

impl Measurement {
    /// The flags as a [`StatusFlags`].
    pub fn status(&self) -> StatusFlags {
        StatusFlags(self.flags)
    }

    /// The states in use (empty if the tag's count is out of range).
    pub fn state(&self) -> &[f64] {
        self.x.get(..self.model.n_states as usize).unwrap_or(&[])
    }

    /// The applied inputs in use (empty if the tag's count is out of range).
    pub fn inputs(&self) -> &[f64] {
        self.u.get(..self.model.n_inputs as usize).unwrap_or(&[])
    }

    /// Checks what can be checked without history: a non-zero sequence number, a valid model
    /// tag and finite values.
    pub fn validate(&self) -> Result<(), StateRejection> {
        if self.seq == 0 {
            return Err(StateRejection::ZeroSequence);
        }
        if !self.model.is_valid() {
            return Err(StateRejection::BadModel);
        }
        if !self.plant_time.is_finite() {
            return Err(StateRejection::NonFiniteTime);
        }
        if let Some(i) = self.state().iter().position(|v| !v.is_finite()) {
            return Err(StateRejection::NonFiniteState(i as u32));
        }
        if let Some(i) = self.inputs().iter().position(|v| !v.is_finite()) {
            return Err(StateRejection::NonFiniteInput(i as u32));
        }
        Ok(())
    }
}

/// How the plan of an [`InputPlan`] came about; travels as `u32`.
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
    /// The hard chance constraints could not hold within the input bounds (the QP was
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

/// Most knot values an [`InputPlan`] carries: [`MAX_KNOTS`] per input for [`MAX_INPUTS`] inputs.
pub const MAX_PLAN_VALUES: usize = MAX_KNOTS * MAX_INPUTS;

/// A plan from the controller, one piecewise-linear curve per input of the model: knot `k`
/// of input `j` is `knots[k * n_inputs + j]` (knot-major), at plant time
/// `plan_start + k * knot_spacing`, `k < n_knots`. The plan ends at its last knot.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::InputPlan.v2")]
pub struct InputPlan {
    /// Sequence number, strictly increasing from 1 within one controller run.
    pub seq: u64,
    /// The [`Measurement::seq`] this command answers.
    pub answers_state_seq: u64,
    /// Plant time of the first knot, in the model's time unit.
    pub plan_start: f64,
    /// Plant time between knots, > 0.
    pub knot_spacing: f64,
    /// Knots per input in use, `MIN_KNOTS..=MAX_KNOTS`.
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
    /// The controller's model; the plan has `model.n_inputs` inputs.
    pub model: ModelTag,
    /// Knot values, knot-major; entries from `n_knots * n_inputs` on are ignored.
    pub knots: [f64; MAX_PLAN_VALUES],
}

impl Default for InputPlan {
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
            model: ModelTag::default(),
            knots: [0.0; MAX_PLAN_VALUES],
        }
    }
}

/// Why an [`InputPlan`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandRejection {
    /// `seq` is 0.
    ZeroSequence,
    /// The model tag's dimensions are out of range or its identity is not its name's.
    BadModel,
    /// `n_knots` is below [`MIN_KNOTS`] or above [`MAX_KNOTS`].
    KnotCount(u32),
    /// `knot_spacing` is not a finite positive number.
    KnotSpacing,
    /// `plan_start` is not finite.
    PlanStart,
    /// The knot value at this index of `knots` is not finite.
    NonFiniteKnot(u32),
    /// `solver_status` is not a known [`SolverStatus`].
    UnknownStatus(u32),
}

impl std::fmt::Display for CommandRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ZeroSequence => f.write_str("command sequence number 0"),
            Self::BadModel => f.write_str("command's model tag is invalid"),
            Self::KnotCount(n) => write!(f, "n_knots = {n} outside {MIN_KNOTS}..={MAX_KNOTS}"),
            Self::KnotSpacing => f.write_str("knot_spacing is not a finite positive number"),
            Self::PlanStart => f.write_str("plan_start is not finite"),
            Self::NonFiniteKnot(i) => write!(f, "knot value {i} is not finite"),
            Self::UnknownStatus(s) => write!(f, "unknown solver_status {s}"),
        }
    }
}

impl InputPlan {
    /// Inputs per knot (the model tag's count).
    pub fn n_inputs(&self) -> usize {
        self.model.n_inputs as usize
    }

    /// The knot values in use, knot-major (empty if a count is out of range).
    pub fn plan(&self) -> &[f64] {
        let n = self.n_knots as usize;
        let nu = self.n_inputs();
        if n <= MAX_KNOTS && (1..=MAX_INPUTS).contains(&nu) {
            &self.knots[..n * nu]
        } else {
            &[]
        }
    }

    /// Knot `k`'s values, one per input (empty if out of range, for any `k`).
    pub fn knot(&self, k: usize) -> &[f64] {
        let nu = self.n_inputs();
        let plan = self.plan();
        if k >= plan.len() {
            return &[];
        }
        // `k < plan.len() <= MAX_PLAN_VALUES`: no product here wraps around.
        plan.get(k * nu..(k + 1) * nu).unwrap_or(&[])
    }

    /// The plant time of the last knot.
    pub fn plan_end(&self) -> f64 {
        self.plan_start + self.knot_spacing * (self.n_knots.max(1) - 1) as f64
    }

    /// The solver status, if known.
    pub fn status(&self) -> Option<SolverStatus> {
        SolverStatus::from_u32(self.solver_status)
    }

    /// Checks the sequence number, the model tag, the knot count, the spacing, the start time,
    /// the knots in use and the status. The estimate fields are free (NaN when unused).
    pub fn validate(&self) -> Result<(), CommandRejection> {
        if self.seq == 0 {
            return Err(CommandRejection::ZeroSequence);
        }
        if !self.model.is_valid() {
            return Err(CommandRejection::BadModel);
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
#[type_name("gpc_mpc::PlantTelemetry.v2")]
pub struct PlantTelemetry {
    /// Plant time, in the model's time unit.
    pub plant_time: f64,
    /// Integration steps taken.
    pub steps: u64,
    /// States published.
    pub states_published: u64,
    /// Valid commands received and applied.
    pub commands_received: u64,
    /// Commands rejected (invalid, not newer, or of another model).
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
    /// The plant's model.
    pub model: ModelTag,
    /// The true state (no measurement noise).
    pub x: [f64; MAX_STATES],
    /// The inputs applied.
    pub u: [f64; MAX_INPUTS],
}

/// The controller's counters, published four times a second for monitors.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::ControllerTelemetry.v3")]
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
    /// Plans that relaxed a soft chance constraint (solver status `softened`).
    pub plans_softened: u64,
    /// Of the failed plans, those whose hard chance constraints were infeasible.
    pub plans_infeasible: u64,
}

/// One iceoryx2 service of a channel, paired with its payload type `T` once, here: a port
/// opened on a `Topic<T>` can only carry `T`.
#[derive(Debug)]
pub struct Topic<T> {
    /// The publish-subscribe service's name.
    pub name: String,
    /// The event service notified after each sample, if the receiver sleeps on one.
    pub event: Option<String>,
    payload: std::marker::PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        Self {
            name: self.name.clone(),
            event: self.event.clone(),
            payload: std::marker::PhantomData,
        }
    }
}

impl<T> PartialEq for Topic<T> {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name && self.event == other.event
    }
}

impl<T> Eq for Topic<T> {}

impl<T> Topic<T> {
    fn new(channel: &str, suffix: &str, event: bool) -> Self {
        Self {
            name: format!("{channel}/{suffix}"),
            event: event.then(|| format!("{channel}/{suffix}/event")),
            payload: std::marker::PhantomData,
        }
    }

    /// The event service's name, or the service's own name for a topic without one (never
    /// the case for [`ServiceNames::state`] and [`ServiceNames::command`]).
    pub fn event_name(&self) -> &str {
        self.event.as_deref().unwrap_or(&self.name)
    }
}

/// The services of one channel, each with its payload type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    /// The channel prefix.
    pub channel: String,
    /// `C/state` with the event `C/state/event`: plant -> controller.
    pub state: Topic<Measurement>,
    /// `C/command` with the event `C/command/event`: controller -> plant.
    pub command: Topic<InputPlan>,
    /// `C/telemetry/plant`, for monitors.
    pub plant_telemetry: Topic<PlantTelemetry>,
    /// `C/telemetry/controller`, for monitors.
    pub controller_telemetry: Topic<ControllerTelemetry>,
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
        Ok(Self {
            channel: channel.to_string(),
            state: Topic::new(channel, "state", true),
            command: Topic::new(channel, "command", true),
            plant_telemetry: Topic::new(channel, "telemetry/plant", false),
            controller_telemetry: Topic::new(channel, "telemetry/controller", false),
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

    const CSTR: ModelTag = match ModelTag::new("cstr", 4, 2) {
        Some(t) => t,
        None => panic!(),
    };

    fn good_command() -> InputPlan {
        let mut c = InputPlan {
            seq: 1,
            answers_state_seq: 1,
            plan_start: 0.5,
            knot_spacing: 0.1,
            n_knots: 21,
            model: CSTR,
            ..Default::default()
        };
        c.knots[..42].fill(1.0);
        c
    }

    #[test]
    fn type_names_are_versioned() {
        unsafe {
            assert_eq!(Measurement::type_name(), "gpc_mpc::Measurement.v2");
            assert_eq!(InputPlan::type_name(), "gpc_mpc::InputPlan.v2");
            assert!(PlantTelemetry::type_name().ends_with(".v2"));
            assert!(ControllerTelemetry::type_name().ends_with(".v3"));
        }
    }

    #[test]
    fn layouts_have_no_hidden_padding() {
        assert_eq!(std::mem::size_of::<ModelTag>(), 8 + 4 + 4 + MAX_MODEL_NAME);
        assert_eq!(
            std::mem::size_of::<Measurement>(),
            8 * 4 + 4 * 2 + 40 + 8 * (MAX_STATES + MAX_INPUTS)
        );
        assert_eq!(
            std::mem::size_of::<InputPlan>(),
            8 * 4 + 4 * 4 + 8 * 5 + 40 + 8 * MAX_PLAN_VALUES
        );
        assert_eq!(std::mem::align_of::<InputPlan>(), 8);
        assert_eq!(
            std::mem::size_of::<PlantTelemetry>(),
            8 * 9 + 4 * 2 + 40 + 8 * (MAX_STATES + MAX_INPUTS)
        );
    }

    #[test]
    fn model_tags_name_their_model_and_refuse_what_the_wire_cannot_carry() {
        assert_eq!(CSTR.name(), "cstr");
        assert_eq!(CSTR.to_string(), "\"cstr\" (4 states, 2 inputs)");
        assert!(CSTR.is_valid());
        // FNV-1a of the empty string is its offset basis; of "a" the published value.
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        let drivetrain = ModelTag::new("drivetrain", 2, 1).unwrap();
        assert!(!CSTR.matches(&drivetrain) && CSTR.matches(&CSTR));
        assert!(ModelTag::new("", 2, 1).is_none());
        assert!(ModelTag::new(&"x".repeat(MAX_MODEL_NAME + 1), 2, 1).is_none());
        assert!(ModelTag::new(&"x".repeat(MAX_MODEL_NAME), 2, 1).is_some());
        assert!(ModelTag::new("m", MAX_STATES + 1, 1).is_none());
        assert!(ModelTag::new("m", 2, 0).is_none());
        assert!(ModelTag::new("m", 2, MAX_INPUTS + 1).is_none());
        // A tag whose identity is not its name's (a corrupted or hand-made one) is invalid.
        let mut forged = CSTR;
        forged.name[0] = b'x';
        assert!(!forged.is_valid());
        // Found by the fuzz tests: a name with a zero byte made a tag that was not valid (its
        // name read up to the zero byte, whose identity was not the tag's).
        for name in ["\0", "a\0b", "cstr\0"] {
            assert!(ModelTag::new(name, 2, 1).is_none(), "{name:?}");
        }
        assert!(!ModelTag::default().is_valid());
    }

    #[test]
    fn default_command_marks_the_estimate_unused() {
        let c = InputPlan::default();
        assert!(c.estimate.is_nan() && c.estimate_low.is_nan());
        assert!(c.estimate_high.is_nan() && c.ess.is_nan());
    }

    #[test]
    fn state_validation() {
        let mut s = Measurement {
            seq: 3,
            model: CSTR,
            ..Default::default()
        };
        s.x[..4].copy_from_slice(&[0.8, 0.5, 134.14, 130.0]);
        assert_eq!(s.validate(), Ok(()));
        assert_eq!(s.state(), &[0.8, 0.5, 134.14, 130.0]);
        assert_eq!(s.inputs().len(), 2);
        // Entries past the model's count are not looked at.
        s.x[6] = f64::NAN;
        assert_eq!(s.validate(), Ok(()));
        s.x[2] = f64::NAN;
        assert_eq!(s.validate(), Err(StateRejection::NonFiniteState(2)));
        s.x[2] = 0.0;
        s.u[1] = f64::INFINITY;
        assert_eq!(s.validate(), Err(StateRejection::NonFiniteInput(1)));
        s.u[1] = 0.0;
        s.plant_time = f64::NAN;
        assert_eq!(s.validate(), Err(StateRejection::NonFiniteTime));
        s.plant_time = 0.0;
        s.model.n_states = 9;
        assert_eq!(s.validate(), Err(StateRejection::BadModel));
        assert!(s.state().is_empty());
        s.model = CSTR;
        s.seq = 0;
        assert_eq!(s.validate(), Err(StateRejection::ZeroSequence));
        assert!(StateRejection::NonFiniteState(3)
            .to_string()
            .contains("x[3]"));
    }

    #[test]
    fn command_validation() {
        assert_eq!(good_command().validate(), Ok(()));
        let check = |f: &dyn Fn(&mut InputPlan), want: CommandRejection| {
            let mut c = good_command();
            f(&mut c);
            assert_eq!(c.validate(), Err(want));
        };
        check(&|c| c.seq = 0, CommandRejection::ZeroSequence);
        check(&|c| c.model.n_inputs = 0, CommandRejection::BadModel);
        check(&|c| c.model.id ^= 1, CommandRejection::BadModel);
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
            &|c| c.knots[41] = f64::NAN,
            CommandRejection::NonFiniteKnot(41),
        );
        check(
            &|c| c.solver_status = 99,
            CommandRejection::UnknownStatus(99),
        );
        // Values beyond n_knots * n_inputs are ignored.
        let mut c = good_command();
        c.knots[42] = f64::NAN;
        assert_eq!(c.validate(), Ok(()));
        c.n_knots = MAX_KNOTS as u32;
        c.knots.fill(0.0);
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn plan_accessors() {
        let mut c = good_command();
        c.knots[2 * 3 + 1] = 7.0;
        assert_eq!(c.plan().len(), 42);
        assert_eq!(c.knot(3), &[1.0, 7.0]);
        assert!(c.knot(21).is_empty());
        assert!((c.plan_end() - 2.5).abs() < 1e-12);
        let mut bad = c;
        bad.n_knots = 1000;
        assert!(bad.plan().is_empty());
        // Found by the fuzz tests: an index whose product with the input count wrapped around
        // read another knot's values (knot(usize::MAX / 3 + 1) of three inputs was knot 0).
        let mut three = good_command();
        three.model = ModelTag::new("m", 2, 3).unwrap();
        three.n_knots = 2;
        for k in [usize::MAX / 3 + 1, usize::MAX / 2 + 1, usize::MAX] {
            assert!(three.knot(k).is_empty(), "knot({k})");
        }
        assert_eq!(three.knot(1).len(), 3);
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
        // Found by the fuzz tests: bits without a name printed nothing at all.
        assert_eq!(StatusFlags(1 << 8).to_string(), "0x100");
        assert_eq!(
            (StatusFlags::WATCHDOG | StatusFlags(1 << 31)).to_string(),
            "watchdog|0x80000000"
        );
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
        assert_eq!(n.state.name, "test/loop-1/state");
        assert_eq!(n.command.name, "test/loop-1/command");
        assert_eq!(n.state.event_name(), "test/loop-1/state/event");
        assert_eq!(n.command.event_name(), "test/loop-1/command/event");
        assert_ne!(n.plant_telemetry.name, n.controller_telemetry.name);
        assert_eq!(n.plant_telemetry.event, None);
        assert!(ServiceNames::new(DEFAULT_CHANNEL).is_ok());
        for bad in ["", "a b", "/x", "x/", "a//b", "ü"] {
            assert!(ServiceNames::new(bad).is_err(), "{bad:?}");
        }
        assert!(ServiceNames::new(&"x".repeat(MAX_CHANNEL_LEN + 1)).is_err());
        assert!(ServiceNames::new(&"x".repeat(MAX_CHANNEL_LEN)).is_ok());
    }
}
