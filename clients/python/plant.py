#!/usr/bin/env python3
"""A drivetrain plant in Python under the Rust controller: the counterpart of ``plant-sim``.

Every period (100 Hz by default) it integrates the drivetrain of eqs (27)-(28) with fixed-step
RK4 (10 steps of 1 ms by default) under the newest valid command's piecewise-linear torque plan,
publishes a ``PlantState`` (sequence number, plant time, CLOCK_MONOTONIC timestamp, angle,
speed, torque, held command, status flags, run id) and notifies the state event, on which
``controller run`` sleeps. Without a plan, with an exhausted plan, or after ``--watchdog-ms``
without a valid command it applies the safe torque 0 and raises the watchdog flag, as
``plant-sim`` does. Four times a second it publishes ``PlantTelemetry`` for monitors.

A period's states are integrated at its end with the plan held then: the command answering a
state, which arrives within the period, drives the plant from that state's time on (the exact
100 Hz loop of the controller's in-process closed loop).

    python plant.py --channel lab --duration 10 --out plant.json      # beside:
    target/release/controller run --channel lab

Replace ``Drivetrain`` (or ``PlantCore.step``) with your own simulator: the wire stays the same.
Runs until ``--duration`` (plant time) ends or SIGINT/SIGTERM, then writes the summary JSON.
Exit codes: 0 success, 2 bad input, 1 other failure.
"""

import argparse
import json
import math
import signal
import sys
import time

try:
    import gpc_wire as wire
except ImportError as e:  # the iceoryx2 binding is missing
    sys.exit(
        f"plant.py: error: {e}; install the client's requirements: "
        "pip install -r clients/python/requirements.txt"
    )

PARAMETER_NAMES = ["inertia", "radius", "stiffness", "damping", "distance", "rest_angle"]
PAPER = {
    "inertia": 1.0,
    "radius": 1.0,
    "stiffness": 1.0,
    "damping": 0.5,
    "distance": 1.5,
    "rest_angle": math.pi / 2,
}
TELEMETRY_PERIOD_NS = 250_000_000
RING = 256


class Drivetrain:
    """The drivetrain of section V, as ``controller::model::Drivetrain``:
    ``J theta'' + T_k(theta) + T_b(theta, theta') = u`` with the spring length
    ``s(theta) = sqrt(r^2 + l^2 - 2 r l cos theta)``, the spring torque
    ``T_k = k (1 - s(theta0)/s(theta)) r l sin theta`` (derived from the spring's potential;
    eq (27a) as printed inverts the ratio) and the damper torque
    ``T_b = b (r l sin theta / s(theta))^2 theta'``."""

    def __init__(self, params):
        self.params = dict(params)
        p = self.params
        self.j, self.r, self.k = p["inertia"], p["radius"], p["stiffness"]
        self.b, self.l = p["damping"], p["distance"]
        self.rl = self.r * self.l
        self.s0 = self.spring_length(math.cos(p["rest_angle"]))

    def spring_length(self, cos_theta):
        r, l = self.r, self.l
        return math.sqrt(r * r + l * l - 2.0 * r * l * cos_theta)

    def f(self, x, u):
        """``[theta', theta'']`` at state ``x = (theta, theta')`` under torque ``u``."""
        theta, speed = x
        sin, cos = math.sin(theta), math.cos(theta)
        s = self.spring_length(cos)
        lever = self.rl * sin / s
        tk = self.k * (1.0 - self.s0 / s) * self.rl * sin
        tb = self.b * lever * lever * speed
        return (speed, (u - (tk + tb)) / self.j)

    def rk4_step(self, x, t, h, u):
        """One RK4 step of length ``h`` from ``x`` at ``t``; ``u(t)`` at the stage times."""
        u0, um, u1 = u(t), u(t + 0.5 * h), u(t + h)
        k1 = self.f(x, u0)
        k2 = self.f((x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]), um)
        k3 = self.f((x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]), um)
        k4 = self.f((x[0] + h * k3[0], x[1] + h * k3[1]), u1)
        return (
            x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        )


def eval_knots(start, spacing, knots, t):
    """The plan's torque at plant time ``t``: linear between knots, the first knot before the
    start, None after the last knot (the plan is exhausted)."""
    if len(knots) < 2 or not spacing > 0.0:
        return None
    s = (t - start) / spacing
    if s <= 0.0:
        return knots[0]
    last = len(knots) - 1
    if s > last:
        return None
    i = min(int(math.floor(s)), len(knots) - 2)
    w = s - i
    return knots[i] * (1.0 - w) + knots[i + 1] * w


class Plan:
    """A held plan: knots at ``start + i * spacing``."""

    def __init__(self, cmd):
        self.start = cmd.plan_start
        self.spacing = cmd.knot_spacing
        self.knots = cmd.plan()

    def eval(self, t):
        return eval_knots(self.start, self.spacing, self.knots, t)

    def eval_clamped(self, t):
        """Like ``eval`` but holds the last knot after the end."""
        u = self.eval(t)
        return self.knots[-1] if u is None else u


class PlantCore:
    """The plant's logic without the process around it, as ``controller::runtime::plant``:
    state, time, the held plan, the watchdog."""

    def __init__(self, model, x0, step, command_timeout_ns, torque_limit):
        self.model = model
        self.x = tuple(x0)
        self.h = step
        self.command_timeout_ns = command_timeout_ns
        self.limit = torque_limit
        self.steps = 0
        self.torque = 0.0
        self.plan = None
        self.held_seq = 0
        self.held_run = 0
        self.last_command_ns = 0
        self.flags = wire.NO_COMMAND_YET
        self.watchdog_events = 0

    def time(self):
        """Plant time: steps times the step (skipped periods do not advance it)."""
        return self.steps * self.h

    def accept(self, cmd, now_ns):
        """Takes a command received at ``now_ns`` if valid and newer than the held one (a new
        controller run id resets the order). Returns None, or ``(kind, reason)`` with kind
        ``invalid`` or ``not_newer``."""
        why = cmd.rejection()
        if why is not None:
            self.flags |= wire.COMMAND_REJECTED
            return ("invalid", why)
        if cmd.run_id == self.held_run and cmd.seq <= self.held_seq:
            self.flags |= wire.COMMAND_REJECTED
            return (
                "not_newer",
                f"command seq {cmd.seq} is not newer than the held seq {self.held_seq}",
            )
        self.plan = Plan(cmd)
        self.held_seq = cmd.seq
        self.held_run = cmd.run_id
        self.last_command_ns = now_ns
        self.flags &= ~wire.COMMAND_REJECTED
        if cmd.solver_status == wire.SOLVER_STATUS["softened"]:
            self.flags |= wire.CONSTRAINT_SOFTENED
        else:
            self.flags &= ~wire.CONSTRAINT_SOFTENED
        return None

    def step(self, now_ns):
        """Advances one step with the wall clock at ``now_ns`` for the command timeout."""
        t, h, lim = self.time(), self.h, self.limit
        flags = self.flags & ~(
            wire.WATCHDOG
            | wire.PLAN_EXHAUSTED
            | wire.COMMAND_TIMEOUT
            | wire.NO_COMMAND_YET
            | wire.TORQUE_CLIPPED
        )
        plan = self.plan
        if plan is None:
            flags |= wire.NO_COMMAND_YET
            usable = None
        elif now_ns - self.last_command_ns > self.command_timeout_ns:
            flags |= wire.WATCHDOG | wire.COMMAND_TIMEOUT
            usable = None
        elif plan.eval(t) is None:
            flags |= wire.WATCHDOG | wire.PLAN_EXHAUSTED
            usable = None
        else:
            usable = plan
        if flags & wire.WATCHDOG and not self.flags & wire.WATCHDOG:
            self.watchdog_events += 1
        if usable is None:
            self.torque = 0.0
            self.x = self.model.rk4_step(self.x, t, h, lambda _s: 0.0)
        else:
            u0 = usable.eval_clamped(t)
            if abs(u0) > lim:
                flags |= wire.TORQUE_CLIPPED
            self.torque = min(max(u0, -lim), lim)
            self.x = self.model.rk4_step(
                self.x, t, h, lambda s: min(max(usable.eval_clamped(s), -lim), lim)
            )
        self.steps += 1
        self.flags = flags
        return self.torque


def percentiles_us(samples_ns):
    """p50 / p99 / p999 / max / count in microseconds (NaN without samples)."""
    if not samples_ns:
        nan = float("nan")
        return {"p50": nan, "p99": nan, "p999": nan, "max": nan, "count": 0}
    s = sorted(samples_ns)

    def q(p):
        return s[min(len(s) - 1, int(math.ceil(p * len(s))) - 1)] / 1000.0

    return {"p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": s[-1] / 1000.0,
            "count": len(s)}


def load_plant_config(path):
    """``[plant]`` and ``[initial]`` of a controller configuration file (the other sections are
    the controller's). Raises ValueError naming a bad key."""
    import tomllib

    with open(path, "rb") as f:
        doc = tomllib.load(f)
    params = dict(PAPER)
    for key, value in doc.get("plant", {}).items():
        if key not in PAPER:
            raise ValueError(f"{path}: plant.{key}: unknown key (one of {', '.join(PAPER)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{path}: plant.{key}: must be a number")
        params[key] = float(value)
    initial = {}
    for key, value in doc.get("initial", {}).items():
        if key not in ("angle", "speed"):
            raise ValueError(f"{path}: initial.{key}: unknown key (angle, speed)")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{path}: initial.{key}: must be a number")
        initial[key] = float(value)
    return params, initial


def check_params(params):
    """The checks of the Rust configuration for ``[plant]``."""
    for key in PARAMETER_NAMES:
        if not math.isfinite(params[key]):
            raise ValueError(f"plant.{key}: must be finite, got {params[key]}")
    for key in ("inertia", "radius", "distance"):
        if params[key] <= 0.0:
            raise ValueError(f"plant.{key}: must be > 0, got {params[key]}")
    for key in ("stiffness", "damping"):
        if params[key] < 0.0:
            raise ValueError(f"plant.{key}: must be >= 0, got {params[key]}")
    if abs(params["radius"] - params["distance"]) < 1e-9:
        raise ValueError("plant.distance: must differ from plant.radius")


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="plant.py",
        description="Drivetrain plant in Python: RK4, PlantState out and torque plans in over "
        "iceoryx2 shared memory, under the Rust `controller run`.",
        epilog="Exit codes: 0 success, 2 bad input, 1 other failure.",
    )
    p.add_argument("--channel", default=wire.DEFAULT_CHANNEL, metavar="NAME",
                   help="prefix of the iceoryx2 service names (default: %(default)s)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="plant time to run, seconds, rounded to whole periods "
                   "(default: until SIGINT/SIGTERM)")
    p.add_argument("--out", metavar="FILE", help="summary JSON (default: stdout)")
    p.add_argument("--record", metavar="FILE",
                   help="record every published state as CSV (t,angle,speed,torque,flags,"
                   "command_seq)")
    p.add_argument("--config", metavar="F",
                   help="TOML configuration of the controller: its [plant] and [initial] set "
                   "this plant (default: the paper's)")
    p.add_argument("--rest-angle", type=float, metavar="A",
                   help="the true rest angle, rad (default: [plant] rest_angle, pi/2)")
    p.add_argument("--publish-hz", type=float, default=100.0, metavar="HZ",
                   help="states per second (default: %(default)s)")
    p.add_argument("--substeps", type=int, default=10, metavar="N",
                   help="RK4 steps per period (default: %(default)s, 1 ms at 100 Hz)")
    p.add_argument("--watchdog-ms", type=float, default=100.0, metavar="MS",
                   help="safe torque and watchdog flag after this long without a valid "
                   "command (default: %(default)s)")
    p.add_argument("--torque-limit", type=float, default=10.0, metavar="L",
                   help="applied torques are clipped to [-L, L] (default: %(default)s)")
    a = p.parse_args(argv)
    try:
        wire.validate_channel(a.channel)
        if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0.0):
            raise ValueError(f"--duration must be a positive number of seconds, got {a.duration}")
        if not (math.isfinite(a.publish_hz) and 0.0 < a.publish_hz <= 1000.0):
            raise ValueError(f"--publish-hz must lie in (0, 1000], got {a.publish_hz}")
        if not 1 <= a.substeps <= 1000:
            raise ValueError(f"--substeps must lie in 1..=1000, got {a.substeps}")
        if not (math.isfinite(a.watchdog_ms) and a.watchdog_ms > 0.0):
            raise ValueError(f"--watchdog-ms must be > 0, got {a.watchdog_ms}")
        if not (math.isfinite(a.torque_limit) and a.torque_limit > 0.0):
            raise ValueError(f"--torque-limit must be > 0, got {a.torque_limit}")
        if a.rest_angle is not None and not math.isfinite(a.rest_angle):
            raise ValueError(f"--rest-angle must be finite, got {a.rest_angle}")
        params, initial = dict(PAPER), {}
        if a.config is not None:
            params, initial = load_plant_config(a.config)
        if a.rest_angle is not None:
            params["rest_angle"] = a.rest_angle
        check_params(params)
        for path in (a.out, a.record):
            if path is not None:
                with open(path, "a"):
                    pass
    except (ValueError, OSError) as e:
        p.error(str(e))
    return a, params, initial


class Stop:
    """Set by SIGINT / SIGTERM."""

    requested = False

    @classmethod
    def handler(cls, _signum, _frame):
        cls.requested = True


def run(a, params, initial):
    model = Drivetrain(params)
    period_ns = int(round(1e9 / a.publish_hz))
    h = 1.0 / (a.publish_hz * a.substeps)
    x0 = (initial.get("angle", params["rest_angle"]), initial.get("speed", 0.0))
    core = PlantCore(model, x0, h, int(a.watchdog_ms * 1e6), a.torque_limit)
    periods_total = None
    if a.duration is not None:
        periods_total = max(1, int(round(a.duration * a.publish_hz)))

    names = wire.ServiceNames(a.channel)
    node = wire.create_node("python-plant")
    states = wire.LatestPublisher(node, names.state, wire.PlantState, names.state_event)
    commands = wire.LatestSubscriber(node, names.command, wire.Command)
    telemetry = wire.LatestPublisher(node, names.plant_telemetry, wire.PlantTelemetry)

    run_id = wire.new_run_id()
    ring = [(0, 0)] * RING
    round_trips = []
    counts = {"received": 0, "invalid": 0, "not_newer": 0, "late": 0, "overruns": 0}
    rows = []
    seq = 0
    logged = 0

    def publish(extra_flags):
        nonlocal seq
        seq += 1
        ts = wire.monotonic_ns()
        flags = core.flags | extra_flags
        s = wire.PlantState(
            seq=seq,
            plant_time=core.time(),
            timestamp_ns=ts,
            angle=core.x[0],
            speed=core.x[1],
            torque=core.torque,
            command_seq=core.held_seq,
            flags=flags,
            run_id=run_id,
        )
        ring[seq % RING] = (seq, ts)
        states.send(s)
        if a.record is not None:
            rows.append((s.plant_time, s.angle, s.speed, s.torque, flags, s.command_seq))

    def take_commands():
        nonlocal logged
        cmd = commands.take_latest()
        if cmd is None:
            return
        now = wire.monotonic_ns()
        rejected = core.accept(cmd, now)
        if rejected is None:
            counts["received"] += 1
            s, ts = ring[cmd.answers_state_seq % RING]
            if s == cmd.answers_state_seq and s != 0:
                round_trips.append(now - ts)
            if cmd.answers_state_seq < seq:
                counts["late"] += 1
        else:
            counts[rejected[0]] += 1
            if logged < 20:
                logged += 1
                print(f"plant.py: warning: command {cmd.seq} rejected: {rejected[1]}",
                      file=sys.stderr)

    def send_telemetry():
        recent = sorted(round_trips[-1000:])

        def q(p):
            if not recent:
                return float("nan")
            return recent[min(len(recent) - 1, int(math.ceil(p * len(recent))) - 1)] / 1000.0

        telemetry.send(wire.PlantTelemetry(
            plant_time=core.time(),
            angle=core.x[0],
            speed=core.x[1],
            torque=core.torque,
            steps=core.steps,
            states_published=seq,
            commands_received=counts["received"],
            commands_rejected=counts["invalid"] + counts["not_newer"],
            overruns=counts["overruns"],
            watchdog_events=core.watchdog_events,
            round_trip_p50_us=q(0.5),
            round_trip_p99_us=q(0.99),
            flags=core.flags,
            reserved=0,
        ))

    print(f"plant.py: running on channel {a.channel}, rest angle {params['rest_angle']}, "
          f"{a.publish_hz} Hz x {a.substeps} RK4 steps", file=sys.stderr)
    publish(0)  # the state at t = 0, so that a waiting controller answers at once
    deadline = wire.monotonic_ns() + period_ns
    next_telemetry = deadline - period_ns + TELEMETRY_PERIOD_NS
    overrun_pending = False
    periods = 0
    poll_ns = 1_000_000
    while not Stop.requested and (periods_total is None or periods < periods_total):
        # Until the deadline: hold every command soon after it arrives (polled each ms).
        while not Stop.requested:
            take_commands()
            now = wire.monotonic_ns()
            if now >= deadline:
                break
            time.sleep(min(poll_ns, deadline - now) / 1e9)
        if Stop.requested:
            break
        now = wire.monotonic_ns()
        for _ in range(a.substeps):
            core.step(now)
        periods += 1
        publish(wire.OVERRUN if overrun_pending else 0)
        overrun_pending = False
        done = wire.monotonic_ns()
        deadline += period_ns
        if done > deadline:  # missed periods are skipped, not caught up
            missed = -(-(done - deadline) // period_ns)
            deadline += missed * period_ns
            counts["overruns"] += missed
            overrun_pending = True
        if done >= next_telemetry:
            next_telemetry = done + TELEMETRY_PERIOD_NS
            send_telemetry()
    send_telemetry()
    # Release the ports before the file output.
    del states, commands, telemetry, node

    report = {
        "rest_angle": params["rest_angle"],
        "run_id": run_id,
        "steps": core.steps,
        "states_published": seq,
        "commands_received": counts["received"],
        "commands_rejected": counts["invalid"] + counts["not_newer"],
        "overruns": counts["overruns"],
        "watchdog_events": core.watchdog_events,
        "final_angle": core.x[0],
        "final_speed": core.x[1],
        "plant_time": core.time(),
        "round_trip_us": percentiles_us(round_trips),
        "late_commands": counts["late"],
        "rejected_invalid": counts["invalid"],
        "rejected_not_newer": counts["not_newer"],
        "interrupted": Stop.requested,
        "parameters": params,
    }
    if a.record is not None:
        with open(a.record, "w") as f:
            f.write("t,angle,speed,torque,flags,command_seq\n")
            for r in rows:
                f.write(",".join(repr(float(v)) for v in r) + "\n")
    text = json.dumps(report, indent=2)
    if a.out is None:
        print(text)
    else:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    print(f"plant.py: done: {core.steps} steps, {seq} states, {counts['received']} commands",
          file=sys.stderr)


def main(argv=None):
    a, params, initial = parse_args(argv)
    signal.signal(signal.SIGINT, Stop.handler)
    signal.signal(signal.SIGTERM, Stop.handler)
    try:
        run(a, params, initial)
    except Exception as e:  # iceoryx2 and file errors: a sentence, not a traceback
        reason = f"{type(e).__name__}: {e}"
        print(f"plant.py: error: {reason}", file=sys.stderr)
        if "Incompatible" in reason or "DoesNotSupport" in reason:
            print("plant.py: the service exists with another payload type version or settings: "
                  "is another build of plant-sim / controller running on this channel?",
                  file=sys.stderr)
            return 2
        if "Publisher" in reason and ("Exceeds" in reason or "MaxSupported" in reason):
            print(f"plant.py: channel {a.channel!r} already has a live plant (one state "
                  "publisher per channel); stop it or choose another --channel",
                  file=sys.stderr)
            return 2
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
