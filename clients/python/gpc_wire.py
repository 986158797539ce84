"""The wire between the gPC controller and a plant of any model, for the iceoryx2 Python binding.

The payloads of the Rust crate `shm-types` (wire v2), declared as ctypes structures with the same
field order, sizes and iceoryx2 type names (`gpc_mpc::Measurement.v2`, ...), and the services of
one channel opened with the same settings as the Rust processes, so that a Python process and
`plant-sim` / `controller run` meet on the same services:

- ``C/state`` (:class:`Measurement`) and its event ``C/state/event``: plant -> controller
- ``C/command`` (:class:`InputPlan`) and its event ``C/command/event``: controller -> plant
- ``C/telemetry/plant`` (:class:`PlantTelemetry`) and ``C/telemetry/controller``
  (:class:`ControllerTelemetry`): four times a second, for monitors

Any model travels: a :class:`Measurement` carries the plant's state vector (up to
``MAX_STATES``) and the applied inputs (up to ``MAX_INPUTS``), an :class:`InputPlan` one
piecewise-linear plan per input, knot-major (input ``j`` at knot ``k`` is
``knots[k * n_inputs + j]``), and each the :class:`ModelTag` of its sender (name, FNV-1a 64 of
the name, dimensions), so that a controller and a plant of different models refuse each other.
``MODELS`` names the states and inputs of the models this repository knows (``drivetrain``,
``cstr``).

Every publish-subscribe service is latest-value (history 0, subscriber buffer 1, one borrowed
sample, safe overflow): a publisher never blocks and a subscriber sees the newest sample. After
each state or command the sender notifies the event service, on which the Rust receiver sleeps.
(The Python clients here poll their subscribers instead: the binding's ``Listener.timed_wait``
oversleeps by several milliseconds, too coarse for a 10 ms period.)
``tests/test_wire.py`` checks all of this against the Rust layout (`wire-layout`).
"""

import ctypes
import math
import os
import re
import time

import iceoryx2 as iox2

# Constants of shm-types.
MAX_KNOTS = 64
MIN_KNOTS = 2
MAX_STATES = 8
MAX_INPUTS = 4
MAX_PLAN_VALUES = MAX_KNOTS * MAX_INPUTS
MAX_MODEL_NAME = 24
MAX_CHANNEL_LEN = 200
DEFAULT_CHANNEL = "drivetrain"
MAX_PUBLISHERS = 1
MAX_SUBSCRIBERS = 4
MAX_NODES = 8
MAX_NOTIFIERS = 4
MAX_LISTENERS = 4

# Status flags of a Measurement (a u32 bit set).
WATCHDOG = 1 << 0  # the plant's safe input is applied: PLAN_EXHAUSTED or COMMAND_TIMEOUT
PLAN_EXHAUSTED = 1 << 1  # the held plan ended before the plant time
COMMAND_TIMEOUT = 1 << 2  # no valid command within the watchdog timeout
NO_COMMAND_YET = 1 << 3  # no command received yet (safe input, not a watchdog event)
OVERRUN = 1 << 4  # a period was missed since the previous state
COMMAND_REJECTED = 1 << 5  # the last received command was rejected
INPUT_CLIPPED = 1 << 6  # an input of the plan was clipped to the plant's limits
CONSTRAINT_SOFTENED = 1 << 7  # the held command's plan relaxes a soft chance constraint
STATUS_FLAGS = {
    "watchdog": WATCHDOG,
    "plan_exhausted": PLAN_EXHAUSTED,
    "command_timeout": COMMAND_TIMEOUT,
    "no_command_yet": NO_COMMAND_YET,
    "overrun": OVERRUN,
    "command_rejected": COMMAND_REJECTED,
    "input_clipped": INPUT_CLIPPED,
    "constraint_softened": CONSTRAINT_SOFTENED,
}

# How the plan of an InputPlan came about (InputPlan.solver_status).
SOLVER_STATUS = {
    "ok": 0,
    "max_iterations": 1,
    "failed_shifted": 2,
    "late_shifted": 3,
    "fallback": 4,
    "softened": 5,  # solved, but a soft chance constraint's slack is active
    "infeasible_shifted": 6,  # hard chance constraints infeasible: the previous plan, shifted
}


def flag_names(flags):
    """``watchdog|plan_exhausted``, or ``-`` when no flag is set."""
    names = [n for n, bit in STATUS_FLAGS.items() if flags & bit]
    return "|".join(names) if names else "-"


FNV_OFFSET_BASIS = 0xCBF29CE484222325
FNV_PRIME = 0x00000100000001B3


def fnv1a(data):
    """FNV-1a 64 of ``data`` (bytes, or a str taken as UTF-8): the identity of a model name, as
    ``shm_types::fnv1a``."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    h = FNV_OFFSET_BASIS
    for b in data:
        h ^= b
        h = (h * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


class ModelTag(ctypes.Structure):
    """Which model a message belongs to: the FNV-1a 64 of its name, its dimensions and its
    name (UTF-8, zero-padded). Build one with :func:`model_tag`."""

    _fields_ = [
        ("id", ctypes.c_uint64),  # fnv1a(name)
        ("n_states", ctypes.c_uint32),  # 1..=MAX_STATES
        ("n_inputs", ctypes.c_uint32),  # 1..=MAX_INPUTS
        ("name", ctypes.c_uint8 * MAX_MODEL_NAME),  # UTF-8, zero-padded
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::ModelTag.v2"

    def name_bytes(self):
        """The name's bytes up to the first zero byte."""
        raw = bytes(self.name)
        end = raw.find(0)
        return raw if end < 0 else raw[:end]

    def model_name(self):
        """The name (``"?"`` if it is not UTF-8), as ``ModelTag::name``."""
        try:
            return self.name_bytes().decode("utf-8")
        except UnicodeDecodeError:
            return "?"

    def is_valid(self):
        """Dimensions within the wire's limits and the identity the name's
        (``ModelTag::is_valid``)."""
        return (
            1 <= self.n_states <= MAX_STATES
            and 1 <= self.n_inputs <= MAX_INPUTS
            and self.id == fnv1a(self.model_name())
        )

    def matches(self, other):
        """Whether ``other`` is the same model: identity and dimensions (``ModelTag::matches``)."""
        return (
            self.id == other.id
            and self.n_states == other.n_states
            and self.n_inputs == other.n_inputs
        )

    def __str__(self):
        """``"cstr" (4 states, 2 inputs)``, as the Rust ``Display``."""
        return f'"{self.model_name()}" ({self.n_states} states, {self.n_inputs} inputs)'


def model_tag(name, n_states, n_inputs):
    """The tag of model ``name`` with ``n_states`` states and ``n_inputs`` inputs (as
    ``ModelTag::new``); ValueError if the name is empty or longer than ``MAX_MODEL_NAME``
    bytes, or a dimension is 0 or above its maximum."""
    raw = name.encode("utf-8")
    if not raw or len(raw) > MAX_MODEL_NAME:
        raise ValueError(
            f"model name {name!r} must be 1 to {MAX_MODEL_NAME} bytes of UTF-8, is {len(raw)}"
        )
    if not (1 <= n_states <= MAX_STATES and 1 <= n_inputs <= MAX_INPUTS):
        raise ValueError(
            f"model {name!r}: {n_states} states and {n_inputs} inputs; the wire carries "
            f"1..={MAX_STATES} states and 1..={MAX_INPUTS} inputs"
        )
    tag = ModelTag(id=fnv1a(raw), n_states=n_states, n_inputs=n_inputs)
    ctypes.memmove(tag.name, raw, len(raw))
    return tag


class ModelInfo:
    """What a client needs to print a known model: its tag, the names and units of its states
    and inputs, its time unit."""

    def __init__(self, name, states, inputs, time_unit):
        self.name = name
        self.states = [s for s, _ in states]
        self.state_units = [u for _, u in states]
        self.inputs = [i for i, _ in inputs]
        self.input_units = [u for _, u in inputs]
        self.time_unit = time_unit
        self.tag = model_tag(name, len(states), len(inputs))


# The models of controller::model (their Describe), by name.
MODELS = {
    m.name: m
    for m in [
        ModelInfo("drivetrain", [("angle", "rad"), ("speed", "rad/s")], [("torque", "N m")], "s"),
        ModelInfo(
            "cstr",
            [("C_a", "mol/l"), ("C_b", "mol/l"), ("T_R", "degC"), ("T_K", "degC")],
            [("F", "1/h"), ("Q_dot", "kJ/h")],
            "h",
        ),
    ]
}
DRIVETRAIN_TAG = MODELS["drivetrain"].tag
CSTR_TAG = MODELS["cstr"].tag


def known_model(tag):
    """The :class:`ModelInfo` of a valid tag of a known model (same name and dimensions), or
    None."""
    if not tag.is_valid():
        return None
    info = MODELS.get(tag.model_name())
    return info if info is not None and info.tag.matches(tag) else None


def state_names(tag):
    """Names of the tag's states: the model's own when it is known, else ``x0``, ``x1``, ..."""
    info = known_model(tag)
    if info is not None:
        return list(info.states)
    return [f"x{i}" for i in range(min(tag.n_states, MAX_STATES))]


def input_names(tag):
    """Names of the tag's inputs: the model's own when it is known, else ``u0``, ``u1``, ..."""
    info = known_model(tag)
    if info is not None:
        return list(info.inputs)
    return [f"u{i}" for i in range(min(tag.n_inputs, MAX_INPUTS))]


def _first_non_finite(values):
    for i, v in enumerate(values):
        if not math.isfinite(v):
            return i
    return None


class Measurement(ctypes.Structure):
    """One measurement of the plant, published at the plant's publish rate: the state vector of
    its model and the inputs applied."""

    _fields_ = [
        ("seq", ctypes.c_uint64),  # strictly increasing from 1 within one plant run
        ("plant_time", ctypes.c_double),  # in the model's time unit since the plant started
        ("timestamp_ns", ctypes.c_uint64),  # CLOCK_MONOTONIC at publication
        ("command_seq", ctypes.c_uint64),  # seq of the command whose plan is applied (0: none)
        ("flags", ctypes.c_uint32),  # status flags
        ("run_id", ctypes.c_uint32),  # identifies one plant run (non-zero)
        ("model", ModelTag),  # the plant's model; x and u hold n_states and n_inputs values
        ("x", ctypes.c_double * MAX_STATES),  # the state; entries from n_states on are zero
        ("u", ctypes.c_double * MAX_INPUTS),  # inputs applied; entries from n_inputs on zero
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::Measurement.v2"

    def state(self):
        """The states in use (empty if the tag's count is out of range)."""
        n = self.model.n_states
        return list(self.x[:n]) if n <= MAX_STATES else []

    def inputs(self):
        """The applied inputs in use (empty if the tag's count is out of range)."""
        n = self.model.n_inputs
        return list(self.u[:n]) if n <= MAX_INPUTS else []

    def rejection(self):
        """Why the measurement is invalid (as the Rust ``Measurement::validate``, with its
        messages), or None."""
        if self.seq == 0:
            return "state sequence number 0"
        if not self.model.is_valid():
            return "state's model tag is invalid"
        if not math.isfinite(self.plant_time):
            return "state field plant_time is not finite"
        i = _first_non_finite(self.state())
        if i is not None:
            return f"state x[{i}] is not finite"
        i = _first_non_finite(self.inputs())
        if i is not None:
            return f"state's applied input u[{i}] is not finite"
        return None


class InputPlan(ctypes.Structure):
    """A plan from the controller, one piecewise-linear curve per input of its model: knot ``k``
    of input ``j`` is ``knots[k * n_inputs + j]`` (knot-major), at plant time
    ``plan_start + k * knot_spacing``, ``k < n_knots``. The plan ends at its last knot."""

    _fields_ = [
        ("seq", ctypes.c_uint64),  # strictly increasing from 1 within one controller run
        ("answers_state_seq", ctypes.c_uint64),  # the Measurement.seq this command answers
        ("plan_start", ctypes.c_double),  # plant time of the first knot, model time unit
        ("knot_spacing", ctypes.c_double),  # model time unit, > 0
        ("n_knots", ctypes.c_uint32),  # knots per input, MIN_KNOTS..=MAX_KNOTS
        ("solver_status", ctypes.c_uint32),  # SOLVER_STATUS
        ("run_id", ctypes.c_uint32),  # identifies one controller run (non-zero)
        ("reserved", ctypes.c_uint32),  # padding, zero
        ("solve_time_us", ctypes.c_double),
        ("estimate", ctypes.c_double),  # adaptive mode's estimate; NaN when unused
        ("estimate_low", ctypes.c_double),  # its credible interval; NaN when unused
        ("estimate_high", ctypes.c_double),
        ("ess", ctypes.c_double),  # effective sample size; NaN when unused
        ("model", ModelTag),  # the controller's model; the plan has model.n_inputs inputs
        # Knot-major; entries from n_knots * n_inputs on are ignored.
        ("knots", ctypes.c_double * MAX_PLAN_VALUES),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::InputPlan.v2"

    def n_inputs(self):
        """Inputs per knot (the model tag's count)."""
        return self.model.n_inputs

    def plan(self):
        """The knot values in use, knot-major (empty if a count is out of range)."""
        n, nu = self.n_knots, self.n_inputs()
        if n <= MAX_KNOTS and 1 <= nu <= MAX_INPUTS:
            return list(self.knots[: n * nu])
        return []

    def knot(self, k):
        """Knot ``k``'s values, one per input (empty if out of range)."""
        nu = self.n_inputs()
        values = self.plan()
        if k < 0 or (k + 1) * nu > len(values):
            return []
        return values[k * nu:(k + 1) * nu]

    def input_knots(self, j):
        """The knots of input ``j``: ``knots[k * n_inputs + j]`` for ``k < n_knots`` (empty if
        out of range)."""
        nu = self.n_inputs()
        if not 0 <= j < nu:
            return []
        return self.plan()[j::nu]

    def plan_end(self):
        """The plant time of the last knot."""
        return self.plan_start + self.knot_spacing * (max(self.n_knots, 1) - 1)

    def set_plan(self, knots):
        """Writes ``knots``, a list of per-knot sequences (one value per input of the model tag),
        knot-major, and sets ``n_knots``."""
        nu = self.n_inputs()
        if not 1 <= nu <= MAX_INPUTS:
            raise ValueError(f"set_plan: the model tag has {nu} inputs")
        if len(knots) > MAX_KNOTS:
            raise ValueError(f"set_plan: {len(knots)} knots, at most {MAX_KNOTS}")
        for k, values in enumerate(knots):
            if len(values) != nu:
                raise ValueError(f"set_plan: knot {k} has {len(values)} values, not {nu}")
            for j, v in enumerate(values):
                self.knots[k * nu + j] = v
        self.n_knots = len(knots)

    def rejection(self):
        """Why the command is invalid (as the Rust ``InputPlan::validate``, in its order and with
        its messages), or None."""
        if self.seq == 0:
            return "command sequence number 0"
        if not self.model.is_valid():
            return "command's model tag is invalid"
        if not MIN_KNOTS <= self.n_knots <= MAX_KNOTS:
            return f"n_knots = {self.n_knots} outside {MIN_KNOTS}..={MAX_KNOTS}"
        if not (math.isfinite(self.knot_spacing) and self.knot_spacing > 0.0):
            return "knot_spacing is not a finite positive number"
        if not math.isfinite(self.plan_start):
            return "plan_start is not finite"
        i = _first_non_finite(self.plan())
        if i is not None:
            return f"knot value {i} is not finite"
        if self.solver_status not in SOLVER_STATUS.values():
            return f"unknown solver_status {self.solver_status}"
        return None


class PlantTelemetry(ctypes.Structure):
    """The plant's counters, its model, true state and applied inputs, four times a second."""

    _fields_ = [
        ("plant_time", ctypes.c_double),  # model time unit
        ("steps", ctypes.c_uint64),
        ("states_published", ctypes.c_uint64),
        ("commands_received", ctypes.c_uint64),
        ("commands_rejected", ctypes.c_uint64),  # invalid, not newer, or of another model
        ("overruns", ctypes.c_uint64),
        ("watchdog_events", ctypes.c_uint64),
        ("round_trip_p50_us", ctypes.c_double),
        ("round_trip_p99_us", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("model", ModelTag),
        ("x", ctypes.c_double * MAX_STATES),  # the true state (no measurement noise)
        ("u", ctypes.c_double * MAX_INPUTS),  # the inputs applied
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::PlantTelemetry.v2"


class ControllerTelemetry(ctypes.Structure):
    """The controller's counters, four times a second."""

    _fields_ = [
        ("plant_time", ctypes.c_double),  # of the last state answered
        ("states_received", ctypes.c_uint64),
        ("states_rejected", ctypes.c_uint64),
        ("commands_sent", ctypes.c_uint64),
        ("plans_failed", ctypes.c_uint64),
        ("plans_late", ctypes.c_uint64),
        ("cycle_p50_us", ctypes.c_double),
        ("cycle_p99_us", ctypes.c_double),
        ("cycle_max_us", ctypes.c_double),
        ("plans_softened", ctypes.c_uint64),
        ("plans_infeasible", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::ControllerTelemetry.v3"


# The payloads of the services, and every wire structure (the payloads and the ModelTag inside
# them) that wire-layout describes.
PAYLOADS = [Measurement, InputPlan, PlantTelemetry, ControllerTelemetry]
STRUCTURES = [ModelTag, *PAYLOADS]

_CHANNEL_CHARS = re.compile(r"^[A-Za-z0-9_.\-/]+$")


class ServiceNames:
    """The iceoryx2 service names of one channel, as ``shm_types::ServiceNames``."""

    def __init__(self, channel):
        validate_channel(channel)
        self.channel = channel
        self.state = f"{channel}/state"
        self.state_event = f"{channel}/state/event"
        self.command = f"{channel}/command"
        self.command_event = f"{channel}/command/event"
        self.plant_telemetry = f"{channel}/telemetry/plant"
        self.controller_telemetry = f"{channel}/telemetry/controller"


def validate_channel(channel):
    """Raises ValueError unless ``channel`` is 1 to 200 characters of ``[A-Za-z0-9_.-/]``, not
    starting or ending with ``/`` and without ``//`` (the rule of the Rust processes)."""
    if not channel:
        raise ValueError("--channel must not be empty")
    if len(channel) > MAX_CHANNEL_LEN:
        raise ValueError(
            f"--channel is {len(channel)} characters long, at most {MAX_CHANNEL_LEN} allowed"
        )
    if not _CHANNEL_CHARS.match(channel):
        raise ValueError(
            f'--channel "{channel}" contains characters other than letters, digits and _ - . /'
        )
    if channel.startswith("/") or channel.endswith("/") or "//" in channel:
        raise ValueError(f'--channel "{channel}" must not start or end with "/" or contain "//"')


def monotonic_ns():
    """CLOCK_MONOTONIC in nanoseconds: the clock of the wire's timestamps in every process."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def new_run_id():
    """A non-zero u32 identifying one run of this process (from the pid and the clock)."""
    t = monotonic_ns()
    mixed = (t ^ (t >> 29) ^ (os.getpid() << 7)) & 0xFFFFFFFF
    return max(mixed, 1)


def create_node(name):
    """This process's iceoryx2 node. iceoryx2's own signal handling is off, so that Python's
    SIGINT / SIGTERM handlers work; its log is kept to errors unless IOX2_LOG_LEVEL says more.
    Creating a node also cleans up what dead nodes left behind."""
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def latest_value_service(node, name, payload):
    """Opens (or creates) a latest-value publish-subscribe service, with the settings of the Rust
    processes (``controller::runtime::ports::latest_value_service``)."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(True)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
    )


def event_service(node, name):
    """Opens (or creates) an event service with the settings of the Rust processes."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(MAX_NOTIFIERS)
        .max_listeners(MAX_LISTENERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
    )


class LatestPublisher:
    """A publisher on a latest-value service plus, optionally, the notifier of its event."""

    def __init__(self, node, name, payload, event=None):
        self.payload = payload
        self.service = latest_value_service(node, name, payload)
        self.publisher = self.service.publisher_builder().create()
        self.notifier = (
            event_service(node, event).notifier_builder().create() if event else None
        )
        self.send_errors = 0

    def send(self, value):
        """Sends a copy of ``value`` and notifies; never blocks. Returns whether it was sent."""
        ok = True
        try:
            self.publisher.send_copy(value)
        except (iox2.LoanError, iox2.SendError):
            self.send_errors += 1
            ok = False
        if self.notifier is not None:
            try:
                self.notifier.notify()
            except iox2.NotifierNotifyError:
                pass
        return ok

    def subscriber_count(self):
        """Subscribers connected (including dead ones not yet cleaned up)."""
        return self.service.dynamic_config.number_of_subscribers


class LatestSubscriber:
    """A subscriber that hands out copies of the newest sample."""

    def __init__(self, node, name, payload):
        self.payload = payload
        self.service = latest_value_service(node, name, payload)
        self.subscriber = self.service.subscriber_builder().buffer_size(1).create()

    def take_latest(self):
        """Drains the subscriber; returns a copy of the newest sample, or None. Never blocks.
        Each sample is released at once (the services allow one borrowed sample)."""
        latest = None
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return latest
            value = self.payload()
            ctypes.memmove(ctypes.byref(value), sample.payload_ptr, ctypes.sizeof(value))
            sample.delete()
            latest = value

    def publisher_count(self):
        """Publishers connected (including dead ones not yet cleaned up)."""
        return self.service.dynamic_config.number_of_publishers
