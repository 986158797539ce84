"""The wire between the gPC controller and the drivetrain plant, for the iceoryx2 Python binding.

The payloads of the Rust crate `shm-types`, declared as ctypes structures with the same field
order, sizes and iceoryx2 type names (`gpc_mpc::PlantState.v1`, ...), and the services of one
channel opened with the same settings as the Rust processes, so that a Python process and
`plant-sim` / `controller run` meet on the same services:

- ``C/state`` (:class:`PlantState`) and its event ``C/state/event``: plant -> controller
- ``C/command`` (:class:`Command`) and its event ``C/command/event``: controller -> plant
- ``C/telemetry/plant`` (:class:`PlantTelemetry`) and ``C/telemetry/controller``
  (:class:`ControllerTelemetry`): four times a second, for monitors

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
MAX_CHANNEL_LEN = 200
DEFAULT_CHANNEL = "drivetrain"
MAX_PUBLISHERS = 1
MAX_SUBSCRIBERS = 4
MAX_NODES = 8
MAX_NOTIFIERS = 4
MAX_LISTENERS = 4

# Status flags of a PlantState (a u32 bit set).
WATCHDOG = 1 << 0  # the safe torque is applied: PLAN_EXHAUSTED or COMMAND_TIMEOUT
PLAN_EXHAUSTED = 1 << 1  # the held plan ended before the plant time
COMMAND_TIMEOUT = 1 << 2  # no valid command within the watchdog timeout
NO_COMMAND_YET = 1 << 3  # no command received yet (safe torque, not a watchdog event)
OVERRUN = 1 << 4  # a period was missed since the previous state
COMMAND_REJECTED = 1 << 5  # the last received command was rejected
TORQUE_CLIPPED = 1 << 6  # the plan's torque was clipped to the plant's limit
CONSTRAINT_SOFTENED = 1 << 7  # the held command's plan relaxes a soft chance constraint
STATUS_FLAGS = {
    "watchdog": WATCHDOG,
    "plan_exhausted": PLAN_EXHAUSTED,
    "command_timeout": COMMAND_TIMEOUT,
    "no_command_yet": NO_COMMAND_YET,
    "overrun": OVERRUN,
    "command_rejected": COMMAND_REJECTED,
    "torque_clipped": TORQUE_CLIPPED,
    "constraint_softened": CONSTRAINT_SOFTENED,
}

# How the plan of a Command came about (Command.solver_status).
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


class PlantState(ctypes.Structure):
    """One measurement of the plant, published at the plant's publish rate (100 Hz)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),  # strictly increasing from 1 within one plant run
        ("plant_time", ctypes.c_double),  # s since the plant started
        ("timestamp_ns", ctypes.c_uint64),  # CLOCK_MONOTONIC at publication
        ("angle", ctypes.c_double),  # rad
        ("speed", ctypes.c_double),  # rad/s
        ("torque", ctypes.c_double),  # N m, applied at plant_time
        ("command_seq", ctypes.c_uint64),  # seq of the command whose plan is applied (0: none)
        ("flags", ctypes.c_uint32),  # status flags
        ("run_id", ctypes.c_uint32),  # identifies one plant run (non-zero)
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::PlantState.v1"


class Command(ctypes.Structure):
    """A torque plan: piecewise linear through ``knots[:n_knots]``, the first at ``plan_start``
    (plant time), ``knot_spacing`` seconds apart; the plan ends at its last knot."""

    _fields_ = [
        ("seq", ctypes.c_uint64),  # strictly increasing from 1 within one controller run
        ("answers_state_seq", ctypes.c_uint64),  # the PlantState.seq this command answers
        ("plan_start", ctypes.c_double),  # plant time of the first knot, s
        ("knot_spacing", ctypes.c_double),  # s, > 0
        ("n_knots", ctypes.c_uint32),  # MIN_KNOTS..=MAX_KNOTS
        ("solver_status", ctypes.c_uint32),  # SOLVER_STATUS
        ("run_id", ctypes.c_uint32),  # identifies one controller run (non-zero)
        ("reserved", ctypes.c_uint32),  # padding, zero
        ("solve_time_us", ctypes.c_double),
        ("estimate", ctypes.c_double),  # adaptive mode's estimate; NaN when unused
        ("estimate_low", ctypes.c_double),  # its 99% interval; NaN when unused
        ("estimate_high", ctypes.c_double),
        ("ess", ctypes.c_double),  # effective sample size; NaN when unused
        ("knots", ctypes.c_double * MAX_KNOTS),  # N m; entries from n_knots on are ignored
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::Command.v1"

    def plan(self):
        """The knots in use (empty if ``n_knots`` is out of range)."""
        n = self.n_knots
        return list(self.knots[:n]) if n <= MAX_KNOTS else []

    def rejection(self):
        """Why the command is invalid (as the Rust ``Command::validate``), or None."""
        if self.seq == 0:
            return "command sequence number 0"
        if not MIN_KNOTS <= self.n_knots <= MAX_KNOTS:
            return f"n_knots = {self.n_knots} outside {MIN_KNOTS}..={MAX_KNOTS}"
        if not (math.isfinite(self.knot_spacing) and self.knot_spacing > 0.0):
            return "knot_spacing is not a finite positive number"
        if not math.isfinite(self.plan_start):
            return "plan_start is not finite"
        for i, k in enumerate(self.knots[: self.n_knots]):
            if not math.isfinite(k):
                return f"knot {i} is not finite"
        if self.solver_status not in SOLVER_STATUS.values():
            return f"unknown solver_status {self.solver_status}"
        return None


class PlantTelemetry(ctypes.Structure):
    """The plant's counters, four times a second."""

    _fields_ = [
        ("plant_time", ctypes.c_double),
        ("angle", ctypes.c_double),
        ("speed", ctypes.c_double),
        ("torque", ctypes.c_double),
        ("steps", ctypes.c_uint64),
        ("states_published", ctypes.c_uint64),
        ("commands_received", ctypes.c_uint64),
        ("commands_rejected", ctypes.c_uint64),
        ("overruns", ctypes.c_uint64),
        ("watchdog_events", ctypes.c_uint64),
        ("round_trip_p50_us", ctypes.c_double),
        ("round_trip_p99_us", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::PlantTelemetry.v1"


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
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name, the same as the Rust type's."""
        return "gpc_mpc::ControllerTelemetry.v1"


PAYLOADS = [PlantState, Command, PlantTelemetry, ControllerTelemetry]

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
