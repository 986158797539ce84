#!/usr/bin/env python3
"""A plant in Python under the Rust controller: the counterpart of ``plant-sim``, for the
drivetrain (the default) or do-mpc's CSTR (``--model cstr``).

Every period (100 Hz by default) it integrates its model with fixed-step RK4 (10 steps per
period by default) under the newest valid command's piecewise-linear plan, one curve per input
(read knot-major from the ``InputPlan``), publishes a ``Measurement`` (sequence number, plant
time, CLOCK_MONOTONIC timestamp, held command, status flags, run id, the model's tag, the state
vector and the applied inputs) and notifies the state event, on which ``controller run``
sleeps. Without a plan, with an exhausted plan, or after ``--watchdog-ms`` without a valid
command it applies the model's safe input (the drivetrain's torque 0) and raises the watchdog
flag, as ``plant-sim`` does. A plan of another model (its ``ModelTag`` is not this plant's) is
refused and counted like an invalid one. Four times a second it publishes ``PlantTelemetry``
for monitors.

Plant time is in the model's time unit: seconds for the drivetrain, hours for the CSTR.
``--time-scale`` is the plant time that passes per wall-clock second: 1 for the drivetrain; for
the CSTR 0.5 h per second, so that a 10 ms period is do-mpc's step of 0.005 h.

A period's states are integrated at its end with the plan held then: the command answering a
state, which arrives within the period, drives the plant from that state's time on (the exact
100 Hz loop of the controller's in-process closed loop).

    python plant.py --channel lab --duration 10 --out plant.json      # beside:
    target/release/controller run --channel lab

Replace ``Drivetrain`` / ``Cstr`` (or ``PlantCore.step``) with your own simulator: the wire stays
the same, with your model's tag (``gpc_wire.model_tag``). Runs until ``--duration`` (plant
time) ends or SIGINT/SIGTERM, then writes the summary JSON. Exit codes: 0 success, 2 bad
input, 1 other failure.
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
# After this long from the first state without an accepted command, the plant warns (once) that
# no controller answers on its channel (plant-sim's NO_COMMAND_WARNING_NS).
NO_COMMAND_WARNING_NS = 1_000_000_000


class Drivetrain:
    """The drivetrain of section V, as ``controller::model::Drivetrain``:
    ``J theta'' + T_k(theta) + T_b(theta, theta') = u`` with the spring length
    ``s(theta) = sqrt(r^2 + l^2 - 2 r l cos theta)``, the spring torque
    ``T_k = k (1 - s(theta0)/s(theta)) r l sin theta`` (derived from the spring's potential;
    eq (27a) as printed inverts the ratio) and the damper torque
    ``T_b = b (r l sin theta / s(theta))^2 theta'``. State ``(angle, speed)``, input
    ``(torque,)``, time in seconds."""

    NAME = "drivetrain"
    TAG = wire.DRIVETRAIN_TAG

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
        """``[theta', theta'']`` at state ``x = (theta, theta')`` under torque ``u`` (a number)."""
        theta, speed = x
        sin, cos = math.sin(theta), math.cos(theta)
        s = self.spring_length(cos)
        lever = self.rl * sin / s
        tk = self.k * (1.0 - self.s0 / s) * self.rl * sin
        tb = self.b * lever * lever * speed
        return (speed, (u - (tk + tb)) / self.j)

    def rk4_step(self, x, t, h, u):
        """One RK4 step of length ``h`` from ``x`` at ``t``; ``u(t)``, a number, at the stage
        times."""
        u0, um, u1 = u(t), u(t + 0.5 * h), u(t + h)
        k1 = self.f(x, u0)
        k2 = self.f((x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]), um)
        k3 = self.f((x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]), um)
        k4 = self.f((x[0] + h * k3[0], x[1] + h * k3[1]), u1)
        return (
            x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        )

    def step(self, x, t, h, u):
        """The plant's step: :meth:`rk4_step` with ``u(t)`` an input vector ``(torque,)``."""
        return self.rk4_step(x, t, h, lambda s: u(s)[0])

    def initial_state(self):
        """At rest at the rest angle."""
        return (self.params["rest_angle"], 0.0)


# do-mpc's CSTR (examples/CSTR/template_model.py), as controller::model::Cstr: the parameters in
# the order of its PARAMETER_NAMES, with their valid ranges (inclusive; min 5e-324 is "> 0").
_POS = (5e-324, math.inf)
_ANY = (-math.inf, math.inf)
CSTR_PARAMETERS = [
    # name, nominal, (min, max)
    ("alpha", 1.0, (5e-324, 10.0)),
    ("beta", 1.0, (5e-324, 10.0)),
    ("k0_ab", 1.287e12, _POS),
    ("k0_bc", 1.287e12, _POS),
    ("k0_ad", 9.043e9, _POS),
    ("e_a_ab", 9758.3, _POS),
    ("e_a_bc", 9758.3, _POS),
    ("e_a_ad", 8560.0, _POS),
    ("delta_h_ab", 4.2, _ANY),
    ("delta_h_bc", -11.0, _ANY),
    ("delta_h_ad", -41.85, _ANY),
    ("rho", 0.9342, _POS),
    ("cp", 3.01, _POS),
    ("cp_k", 2.0, _POS),
    ("a_r", 0.215, _POS),
    ("v_r", 10.01, _POS),
    ("m_k", 5.0, _POS),
    ("t_in", 130.0, (-273.15, math.inf)),
    ("k_w", 4032.0, _POS),
    ("c_a0", 5.1, _POS),
]
CSTR_DEFAULTS = {name: nominal for name, nominal, _ in CSTR_PARAMETERS}
ZERO_CELSIUS = 273.15


class Cstr:
    """do-mpc's continuous stirred-tank reactor (``examples/CSTR``), as
    ``controller::model::Cstr``: state ``x = (C_a, C_b, T_R, T_K)`` (mol/l, mol/l, degC, degC),
    input ``u = (F, Q_dot)`` (feed rate in 1/h, heat supplied to the jacket in kJ/h, negative
    when cooling), time in hours. With ``T = T_R + 273.15``::

        K1 = beta k0_ab exp(-E_A_ab / T)
        K2 = k0_bc exp(-E_A_bc / T)
        K3 = k0_ad exp(-alpha E_A_ad / T)
        C_a' = F (C_A0 - C_a) - K1 C_a - K3 C_a^2
        C_b' = -F C_b + K1 C_a - K2 C_b
        T_R' = (K1 C_a dH_ab + K2 C_b dH_bc + K3 C_a^2 dH_ad) / (-rho Cp) + F (T_in - T_R)
               + K_w A_R (T_K - T_R) / (rho Cp V_R)
        T_K' = (Q_dot + K_w A_R (T_R - T_K)) / (m_k Cp_k)
    """

    NAME = "cstr"
    TAG = wire.CSTR_TAG
    # do-mpc's x0, the Rust model's rest_state.
    INITIAL_STATE = (0.8, 0.5, 134.14, 130.0)

    def __init__(self, params):
        self.params = dict(params)
        p = self.params
        # The derived constants of controller::model::cstr, with the same operations.
        minus_rho_cp = -(p["rho"] * p["cp"])
        k_w_a_r = p["k_w"] * p["a_r"]
        jacket_capacity = p["m_k"] * p["cp_k"]
        self.k1_factor = p["beta"] * p["k0_ab"]
        self.e_a_ad_alpha = p["alpha"] * p["e_a_ad"]
        self.heat_ab = p["delta_h_ab"] / minus_rho_cp
        self.heat_bc = p["delta_h_bc"] / minus_rho_cp
        self.heat_ad = p["delta_h_ad"] / minus_rho_cp
        self.exchange_reactor = k_w_a_r / (-minus_rho_cp * p["v_r"])
        self.inv_jacket_capacity = 1.0 / jacket_capacity
        self.exchange_jacket = k_w_a_r / jacket_capacity

    def f(self, x, u):
        """``x'`` at state ``x`` under inputs ``u = (F, Q_dot)``, per hour."""
        p = self.params
        c_a, c_b, t_r, t_k = x
        feed, q_dot = u
        inv_t = 1.0 / (t_r + ZERO_CELSIUS)
        k1 = self.k1_factor * math.exp(-(p["e_a_ab"] * inv_t))
        k2 = p["k0_bc"] * math.exp(-(p["e_a_bc"] * inv_t))
        k3 = p["k0_ad"] * math.exp(-(self.e_a_ad_alpha * inv_t))
        r1, r2, r3 = k1 * c_a, k2 * c_b, k3 * (c_a * c_a)
        heat = self.heat_ab * r1 + self.heat_bc * r2 + self.heat_ad * r3
        return (
            (p["c_a0"] - c_a) * feed - r1 - r3,
            r1 - r2 - c_b * feed,
            heat + (p["t_in"] - t_r) * feed + self.exchange_reactor * (t_k - t_r),
            self.inv_jacket_capacity * q_dot + self.exchange_jacket * (t_r - t_k),
        )

    def step(self, x, t, h, u):
        """One RK4 step of length ``h`` (hours) from ``x`` at ``t``; ``u(t)`` the input vector at
        the stage times."""
        return rk4(self.f, x, t, h, u)

    def initial_state(self):
        """do-mpc's x0 (the CSTR has no input-free rest state)."""
        return self.INITIAL_STATE


def rk4(f, x, t, h, u):
    """One classical RK4 step of ``x' = f(x, u(t))`` of length ``h`` from ``x`` at ``t``."""
    u0, um, u1 = u(t), u(t + 0.5 * h), u(t + h)
    k1 = f(x, u0)
    k2 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1)), um)
    k3 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2)), um)
    k4 = f(tuple(xi + h * ki for xi, ki in zip(x, k3)), u1)
    return tuple(
        xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)
    )


class ModelSpec:
    """A model plant.py runs: its class, default parameters and their check, and the plant's
    defaults (time scale, input bounds, safe input)."""

    def __init__(self, cls, defaults, check, time_scale, input_min, input_max, safe_input):
        self.cls = cls
        self.name = cls.NAME
        self.info = wire.MODELS[cls.NAME]
        self.defaults = defaults
        self.check = check
        self.time_scale = time_scale
        self.input_min = input_min
        self.input_max = input_max
        self.safe_input = safe_input


def check_drivetrain_params(params):
    """The checks of the Rust configuration for the drivetrain's ``[plant]``."""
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


check_params = check_drivetrain_params  # the name of earlier versions


def check_cstr_params(params):
    """The ranges of ``controller::model::Cstr``'s parameters (inclusive, finite)."""
    for key, _, (low, high) in CSTR_PARAMETERS:
        v = params[key]
        if not (math.isfinite(v) and low <= v <= high):
            parts = []
            if low == 5e-324:
                parts.append("> 0")
            elif low != -math.inf:
                parts.append(f">= {low}")
            if high != math.inf:
                parts.append(f"<= {high}")
            rng = " and ".join(parts) or "any value"
            raise ValueError(f"plant.{key}: must be finite and {rng}, got {v}")


# The CSTR's bounds are do-mpc's (configs/cstr.toml's input_min / input_max); its safe input is
# their midpoint, the controller's default first plan.
MODEL_SPECS = {
    "drivetrain": ModelSpec(Drivetrain, PAPER, check_drivetrain_params, 1.0, None, None, (0.0,)),
    "cstr": ModelSpec(Cstr, CSTR_DEFAULTS, check_cstr_params, 0.5, (5.0, -8500.0),
                      (100.0, 0.0), (52.5, -4250.0)),
}


def eval_knots(start, spacing, knots, t):
    """The plan's inputs at plant time ``t``, from ``knots``, one sequence of input values per
    knot: linear between knots, the first knot before the start, None after the last knot (the
    plan is exhausted)."""
    if len(knots) < 2 or not spacing > 0.0:
        return None
    s = (t - start) / spacing
    if s <= 0.0:
        return tuple(knots[0])
    last = len(knots) - 1
    if s > last:
        return None
    i = min(int(math.floor(s)), len(knots) - 2)
    w = s - i
    return tuple(a * (1.0 - w) + b * w for a, b in zip(knots[i], knots[i + 1]))


class Plan:
    """A held plan: knot ``k`` (a tuple, one value per input) at ``start + k * spacing``, read
    knot-major from the command (``InputPlan.knot``)."""

    def __init__(self, cmd):
        self.start = cmd.plan_start
        self.spacing = cmd.knot_spacing
        self.knots = [tuple(cmd.knot(k)) for k in range(cmd.n_knots)]

    def eval(self, t):
        return eval_knots(self.start, self.spacing, self.knots, t)

    def eval_clamped(self, t):
        """Like ``eval`` but holds the last knot after the end."""
        u = self.eval(t)
        return self.knots[-1] if u is None else u


class PlantCore:
    """The plant's logic without the process around it, as ``controller::runtime::plant``:
    state, time, the held plan, the watchdog, for any model (``model.TAG``, ``model.step``).
    Applied inputs are clipped to ``[input_min, input_max]``; ``safe_input`` is applied without
    a usable plan."""

    def __init__(self, model, x0, step, command_timeout_ns, input_min, input_max, safe_input):
        self.model = model
        self.tag = model.TAG
        self.x = tuple(x0)
        self.h = step
        self.command_timeout_ns = command_timeout_ns
        self.input_min = tuple(input_min)
        self.input_max = tuple(input_max)
        self.safe_input = tuple(safe_input)
        self.steps = 0
        self.u = tuple(safe_input)
        self.plan = None
        self.held_seq = 0
        self.held_run = 0
        self.last_command_ns = 0
        self.flags = wire.NO_COMMAND_YET
        self.watchdog_events = 0

    def time(self):
        """Plant time: steps times the step (skipped periods do not advance it)."""
        return self.steps * self.h

    def clip(self, u):
        return tuple(min(max(v, lo), hi) for v, lo, hi in zip(u, self.input_min, self.input_max))

    def accept(self, cmd, now_ns):
        """Takes a command received at ``now_ns`` if valid, of this plant's model and newer than
        the held one (a new controller run id resets the order). Returns None, or
        ``(kind, reason)`` with kind ``invalid``, ``other_model`` or ``not_newer``."""
        why = cmd.rejection()
        if why is not None:
            self.flags |= wire.COMMAND_REJECTED
            return ("invalid", why)
        if not cmd.model.matches(self.tag):
            self.flags |= wire.COMMAND_REJECTED
            return (
                "other_model",
                f"the command's model {cmd.model} is not this plant's model {self.tag}",
            )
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
        """Advances one step with the wall clock at ``now_ns`` for the command timeout. Returns
        the inputs applied at the step's start (a tuple)."""
        t, h = self.time(), self.h
        flags = self.flags & ~(
            wire.WATCHDOG
            | wire.PLAN_EXHAUSTED
            | wire.COMMAND_TIMEOUT
            | wire.NO_COMMAND_YET
            | wire.INPUT_CLIPPED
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
            safe = self.safe_input
            self.u = safe
            self.x = self.model.step(self.x, t, h, lambda _s: safe)
        else:
            u0 = usable.eval_clamped(t)
            if any(v < lo or v > hi for v, lo, hi in zip(u0, self.input_min, self.input_max)):
                flags |= wire.INPUT_CLIPPED
            self.u = self.clip(u0)
            self.x = self.model.step(self.x, t, h, lambda s: self.clip(usable.eval_clamped(s)))
        self.steps += 1
        self.flags = flags
        return self.u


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


def _number(where, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: must be a number")
    return float(value)


def load_plant_config(path, model=None):
    """``[plant]`` and ``[initial]`` of a controller configuration file (the other sections are
    the controller's): the model (``[plant] model``, default drivetrain; it must be ``model``
    if given), its parameters and the initial state (a dict: the drivetrain's ``angle`` /
    ``speed``, any model's ``state``). Returns ``(model name, params, initial)``. Raises
    ValueError naming a bad key."""
    import tomllib

    with open(path, "rb") as f:
        doc = tomllib.load(f)
    plant = dict(doc.get("plant", {}))
    name = plant.pop("model", "drivetrain")
    if name not in MODEL_SPECS:
        raise ValueError(f"{path}: plant.model: unknown model {name!r} "
                         f"(one of {', '.join(MODEL_SPECS)})")
    if model is not None and name != model:
        raise ValueError(f"{path}: plant.model is {name!r} but --model is {model!r}")
    spec = MODEL_SPECS[name]
    params = dict(spec.defaults)
    for key, value in plant.items():
        if key not in spec.defaults:
            raise ValueError(f"{path}: plant.{key}: unknown key of the {name} model (one of "
                             f"model, {', '.join(spec.defaults)})")
        params[key] = _number(f"{path}: plant.{key}", value)
    initial = {}
    allowed = ("angle", "speed", "state") if name == "drivetrain" else ("state",)
    for key, value in doc.get("initial", {}).items():
        if key not in allowed:
            raise ValueError(f"{path}: initial.{key}: unknown key ({', '.join(allowed)})")
        if key == "state":
            n = spec.info.tag.n_states
            if not isinstance(value, list) or len(value) != n:
                raise ValueError(f"{path}: initial.state: must be a list of {n} numbers "
                                 f"({', '.join(spec.info.states)})")
            initial["state"] = [_number(f"{path}: initial.state", v) for v in value]
        else:
            initial[key] = _number(f"{path}: initial.{key}", value)
    return name, params, initial


def parse_vector(flag, text, n):
    """``n`` comma-separated finite numbers."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{flag} must be {n} comma-separated numbers, got {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{flag} must be {n} comma-separated finite numbers, got {text!r}")
    return tuple(values)


class Setup:
    """What ``parse_args`` decided: the model, its parameters, initial state, time scale, input
    bounds and safe input."""

    def __init__(self, spec, params, x0, time_scale, input_min, input_max, safe_input):
        self.spec = spec
        self.params = params
        self.x0 = tuple(x0)
        self.time_scale = time_scale
        self.input_min = tuple(input_min)
        self.input_max = tuple(input_max)
        self.safe_input = tuple(safe_input)


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="plant.py",
        description="A plant in Python (the drivetrain, or do-mpc's CSTR with --model cstr): "
        "RK4, Measurement out and InputPlan in over iceoryx2 shared memory, under the Rust "
        "`controller run`. Plant time is in the model's time unit: seconds for the drivetrain, "
        "hours for the CSTR.",
        epilog="Exit codes: 0 success, 2 bad input, 1 other failure.",
    )
    p.add_argument("--model", choices=sorted(MODEL_SPECS), metavar="NAME",
                   help="the plant's model: drivetrain or cstr (default: the --config's "
                   "[plant] model, else drivetrain); plans of another model are refused")
    p.add_argument("--channel", default=wire.DEFAULT_CHANNEL, metavar="NAME",
                   help="prefix of the iceoryx2 service names (default: %(default)s)")
    p.add_argument("--duration", type=float, metavar="T",
                   help="plant time to run, in the model's time unit (drivetrain: s, cstr: h), "
                   "rounded to whole periods (default: until SIGINT/SIGTERM)")
    p.add_argument("--time-scale", type=float, metavar="R",
                   help="plant time per wall-clock second, in the model's time unit: the "
                   "drivetrain runs in real time (default 1.0 s/s); the CSTR by default at "
                   "0.5 h/s, i.e. 0.005 h (do-mpc's step) per 10 ms controller period")
    p.add_argument("--out", metavar="FILE", help="summary JSON (default: stdout)")
    p.add_argument("--record", metavar="FILE",
                   help="record every published state as CSV: t, the states and the inputs "
                   "by name (drivetrain: angle,speed,torque), flags, command_seq, then the "
                   "same by position, x0..x7 and u0..u3 (zero-padded)")
    p.add_argument("--config", metavar="F",
                   help="TOML configuration of the controller: its [plant] (model and "
                   "parameters) and [initial] set this plant (default: the paper's drivetrain, "
                   "do-mpc's CSTR)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a [plant] parameter of the model, after --config (repeatable): "
                   "e.g. --set alpha=0.95 --set beta=0.9 for the CSTR")
    p.add_argument("--rest-angle", type=float, metavar="A",
                   help="drivetrain: the true rest angle, rad (default: [plant] rest_angle, "
                   "pi/2)")
    p.add_argument("--publish-hz", type=float, default=100.0, metavar="HZ",
                   help="states per wall-clock second (default: %(default)s)")
    p.add_argument("--substeps", type=int, default=10, metavar="N",
                   help="RK4 steps per period (default: %(default)s, 1 ms at 100 Hz)")
    p.add_argument("--watchdog-ms", type=float, default=100.0, metavar="MS",
                   help="safe input and watchdog flag after this many wall-clock ms without a "
                   "valid command (default: %(default)s)")
    p.add_argument("--torque-limit", type=float, metavar="L",
                   help="drivetrain: applied torques are clipped to [-L, L] (default: 10)")
    p.add_argument("--input-min", metavar="V,..",
                   help="lower bounds of the applied inputs, one per input (default: "
                   "drivetrain -L; cstr 5,-8500, do-mpc's; write --input-min=-1,.. when the "
                   "first is negative)")
    p.add_argument("--input-max", metavar="V,..",
                   help="upper bounds of the applied inputs (default: drivetrain L; cstr "
                   "100,0)")
    p.add_argument("--safe-input", metavar="V,..",
                   help="inputs applied without a usable plan (default: drivetrain 0; cstr "
                   "52.5,-4250, the bounds' midpoint)")
    a = p.parse_args(argv)
    try:
        setup = resolve(a)
        for path in (a.out, a.record):
            if path is not None:
                with open(path, "a"):
                    pass
    except (ValueError, OSError) as e:
        p.error(str(e))
    return a, setup


def resolve(a):
    """Checks the flags and turns them and the configuration into a :class:`Setup`; ValueError
    names the bad flag or key."""
    wire.validate_channel(a.channel)
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0.0):
        raise ValueError(f"--duration must be a positive plant time, got {a.duration}")
    if not (math.isfinite(a.publish_hz) and 0.0 < a.publish_hz <= 1000.0):
        raise ValueError(f"--publish-hz must lie in (0, 1000], got {a.publish_hz}")
    if not 1 <= a.substeps <= 1000:
        raise ValueError(f"--substeps must lie in 1..=1000, got {a.substeps}")
    if not (math.isfinite(a.watchdog_ms) and a.watchdog_ms > 0.0):
        raise ValueError(f"--watchdog-ms must be > 0, got {a.watchdog_ms}")
    if a.time_scale is not None and not (math.isfinite(a.time_scale) and a.time_scale > 0.0):
        raise ValueError(f"--time-scale must be a positive number, got {a.time_scale}")
    if a.torque_limit is not None and not (math.isfinite(a.torque_limit)
                                           and a.torque_limit > 0.0):
        raise ValueError(f"--torque-limit must be > 0, got {a.torque_limit}")
    if a.rest_angle is not None and not math.isfinite(a.rest_angle):
        raise ValueError(f"--rest-angle must be finite, got {a.rest_angle}")
    if a.config is not None:
        name, params, initial = load_plant_config(a.config, a.model)
    else:
        name = a.model or "drivetrain"
        params, initial = dict(MODEL_SPECS[name].defaults), {}
    spec = MODEL_SPECS[name]
    drivetrain = name == "drivetrain"
    if not drivetrain:
        for flag, value in (("--rest-angle", a.rest_angle), ("--torque-limit", a.torque_limit)):
            if value is not None:
                raise ValueError(f"{flag} is the drivetrain's; the plant's model is {name}")
    for item in a.set:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        if key not in spec.defaults:
            raise ValueError(f"--set {key}: unknown parameter of the {name} model (one of "
                             f"{', '.join(spec.defaults)})")
        try:
            params[key] = float(value)
        except ValueError:
            raise ValueError(f"--set {key}: {value!r} is not a number") from None
    if a.rest_angle is not None:
        params["rest_angle"] = a.rest_angle
    spec.check(params)
    model = spec.cls(params)
    n_states, n_inputs = spec.info.tag.n_states, spec.info.tag.n_inputs
    if "state" in initial:
        x0 = tuple(initial["state"])
    else:
        x0 = model.initial_state()
        if drivetrain:
            x0 = (initial.get("angle", x0[0]), initial.get("speed", x0[1]))
    if len(x0) != n_states or not all(math.isfinite(v) for v in x0):
        raise ValueError(f"initial.state: must be {n_states} finite numbers, got {list(x0)}")
    time_scale = spec.time_scale if a.time_scale is None else a.time_scale
    if drivetrain:
        lim = 10.0 if a.torque_limit is None else a.torque_limit
        lo, hi = (-lim,), (lim,)
    else:
        lo, hi = spec.input_min, spec.input_max
    if a.input_min is not None:
        lo = parse_vector("--input-min", a.input_min, n_inputs)
    if a.input_max is not None:
        hi = parse_vector("--input-max", a.input_max, n_inputs)
    if any(low > high for low, high in zip(lo, hi)):
        raise ValueError(f"--input-min {list(lo)} must not exceed --input-max {list(hi)}")
    safe = spec.safe_input
    if a.safe_input is not None:
        safe = parse_vector("--safe-input", a.safe_input, n_inputs)
    if any(not low <= v <= high for v, low, high in zip(safe, lo, hi)):
        raise ValueError(f"--safe-input {list(safe)} must lie within the input bounds "
                         f"{list(lo)} .. {list(hi)}")
    return Setup(spec, params, x0, time_scale, lo, hi, safe)


class Silence:
    """How long the plant went without hearing a controller, as plant-sim counts it: the
    report's ``no_command_s`` (wall seconds from the first state to the first accepted command,
    the whole run when none was accepted) and one warning ``NO_COMMAND_WARNING_NS`` after the
    first state if no command was accepted by then."""

    def __init__(self, channel):
        self.channel = channel
        self.first_state_ns = 0
        self.first_command_ns = 0
        self.warned = False

    def state_published(self, now_ns):
        if self.first_state_ns == 0:
            self.first_state_ns = now_ns

    def command_accepted(self, now_ns):
        if self.first_command_ns == 0:
            self.first_command_ns = now_ns

    def warning(self, now_ns):
        """The warning's text, once, when it is due; otherwise None."""
        if (self.warned or self.first_command_ns != 0 or self.first_state_ns == 0
                or now_ns < self.first_state_ns + NO_COMMAND_WARNING_NS):
            return None
        self.warned = True
        return (f"plant.py: warning: no controller has answered on channel {self.channel!r} "
                f"within {NO_COMMAND_WARNING_NS // 1_000_000_000} s: the plant holds the safe "
                "input")

    def no_command_s(self, end_ns):
        if self.first_state_ns == 0:
            return 0.0
        until = self.first_command_ns if self.first_command_ns != 0 else end_ns
        return max(0, until - self.first_state_ns) * 1e-9


class Stop:
    """Set by SIGINT / SIGTERM."""

    requested = False

    @classmethod
    def handler(cls, _signum, _frame):
        cls.requested = True


def record_columns(info):
    """The ``--record`` CSV's columns: ``t``, the states and inputs by their names
    (drivetrain: ``angle,speed,torque``, plant-sim's v1 columns), ``flags``, ``command_seq``,
    then the same values by position, ``x0..x7`` and ``u0..u3`` zero-padded (plant-sim's v2
    columns), so that the recording reads as plant-sim's either way; then ``state_seq`` and
    ``round_trip_us`` (the state published -> its command held, NaN when never answered)."""
    return ["t", *info.states, *info.inputs, "flags", "command_seq",
            *(f"x{i}" for i in range(wire.MAX_STATES)),
            *(f"u{j}" for j in range(wire.MAX_INPUTS)), "state_seq", "round_trip_us"]


def padded(values, n):
    """``values`` followed by zeros up to ``n`` entries."""
    return list(values) + [0.0] * (n - len(values))


def run(a, setup):
    spec, params = setup.spec, setup.params
    model = spec.cls(params)
    tag = model.TAG
    info = spec.info
    period_ns = int(round(1e9 / a.publish_hz))
    h = setup.time_scale / (a.publish_hz * a.substeps)
    core = PlantCore(model, setup.x0, h, int(a.watchdog_ms * 1e6), setup.input_min,
                     setup.input_max, setup.safe_input)
    periods_total = None
    if a.duration is not None:
        periods_total = max(1, int(round(a.duration * a.publish_hz / setup.time_scale)))

    names = wire.ServiceNames(a.channel)
    node = wire.create_node("python-plant")
    states = wire.LatestPublisher(node, names.state, wire.Measurement, names.state_event)
    commands = wire.LatestSubscriber(node, names.command, wire.InputPlan)
    telemetry = wire.LatestPublisher(node, names.plant_telemetry, wire.PlantTelemetry)

    run_id = wire.new_run_id()
    ring = [(0, 0, None)] * RING
    round_trips = []
    counts = {"received": 0, "invalid": 0, "other_model": 0, "not_newer": 0, "late": 0,
              "overruns": 0}
    rows = []
    seq = 0
    logged = 0
    other_models = set()
    silence = Silence(a.channel)

    def publish(extra_flags):
        nonlocal seq
        seq += 1
        ts = wire.monotonic_ns()
        flags = core.flags | extra_flags
        s = wire.Measurement(
            seq=seq,
            plant_time=core.time(),
            timestamp_ns=ts,
            command_seq=core.held_seq,
            flags=flags,
            run_id=run_id,
            model=tag,
        )
        s.x[:] = padded(core.x, wire.MAX_STATES)
        s.u[:] = padded(core.u, wire.MAX_INPUTS)
        states.send(s)
        row = None
        if a.record is not None:
            row = len(rows)
            rows.append([s.plant_time, *core.x, *core.u, flags, s.command_seq, *s.x, *s.u, seq,
                         float("nan")])
        ring[seq % RING] = (seq, ts, row)

    def take_commands():
        nonlocal logged
        cmd = commands.take_latest()
        if cmd is None:
            return
        now = wire.monotonic_ns()
        rejected = core.accept(cmd, now)
        if rejected is None:
            counts["received"] += 1
            silence.command_accepted(now)
            s, ts, row = ring[cmd.answers_state_seq % RING]
            if s == cmd.answers_state_seq and s != 0:
                round_trips.append(now - ts)
                if row is not None:
                    rows[row][-1] = (now - ts) / 1e3
            if cmd.answers_state_seq < seq:
                counts["late"] += 1
        else:
            counts[rejected[0]] += 1
            if rejected[0] == "other_model" and str(cmd.model) not in other_models:
                other_models.add(str(cmd.model))
                print(f"plant.py: warning: a controller of another model answers on channel "
                      f"{a.channel}: its plans are for {cmd.model}, this plant runs {tag}; "
                      "every such plan is refused (the safe input stays applied)",
                      file=sys.stderr)
            elif logged < 20:
                logged += 1
                print(f"plant.py: warning: command {cmd.seq} rejected: {rejected[1]}",
                      file=sys.stderr)

    def send_telemetry():
        recent = sorted(round_trips[-1000:])

        def q(p):
            if not recent:
                return float("nan")
            return recent[min(len(recent) - 1, int(math.ceil(p * len(recent))) - 1)] / 1000.0

        t = wire.PlantTelemetry(
            plant_time=core.time(),
            steps=core.steps,
            states_published=seq,
            commands_received=counts["received"],
            commands_rejected=counts["invalid"] + counts["other_model"] + counts["not_newer"],
            overruns=counts["overruns"],
            watchdog_events=core.watchdog_events,
            round_trip_p50_us=q(0.5),
            round_trip_p99_us=q(0.99),
            flags=core.flags,
            reserved=0,
            model=tag,
        )
        t.x[:] = padded(core.x, wire.MAX_STATES)
        t.u[:] = padded(core.u, wire.MAX_INPUTS)
        telemetry.send(t)

    if spec.name == "drivetrain":
        what = f"rest angle {params['rest_angle']}"
    else:
        what = f"x0 {list(setup.x0)}, alpha {params['alpha']}, beta {params['beta']}"
    print(f"plant.py: running {tag} on channel {a.channel}, {what}, {a.publish_hz} Hz x "
          f"{a.substeps} RK4 steps, {setup.time_scale} {info.time_unit} of plant time per "
          "wall-clock second", file=sys.stderr)
    publish(0)  # the state at t = 0, so that a waiting controller answers at once
    silence.state_published(wire.monotonic_ns())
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
        warning = silence.warning(done)
        if warning is not None:
            print(warning, file=sys.stderr)
    end_ns = wire.monotonic_ns()
    send_telemetry()
    # Release the ports before the file output.
    del states, commands, telemetry, node

    report = {}
    if spec.name == "drivetrain":
        report["rest_angle"] = params["rest_angle"]
    report.update({
        "run_id": run_id,
        "steps": core.steps,
        "states_published": seq,
        "commands_received": counts["received"],
        "commands_rejected": counts["invalid"] + counts["other_model"] + counts["not_newer"],
        "overruns": counts["overruns"],
        "watchdog_events": core.watchdog_events,
    })
    if spec.name == "drivetrain":
        report["final_angle"] = core.x[0]
        report["final_speed"] = core.x[1]
    report.update({
        "plant_time": core.time(),
        "round_trip_us": percentiles_us(round_trips),
        "late_commands": counts["late"],
        "rejected_invalid": counts["invalid"] + counts["other_model"],
        "rejected_not_newer": counts["not_newer"],
        "interrupted": Stop.requested,
        "parameters": params,
        "model": spec.name,
        "final_state": list(core.x),
        "final_input": list(core.u),
        "rejected_other_model": counts["other_model"],
        "time_scale": setup.time_scale,
        "no_command_s": silence.no_command_s(end_ns),
    })
    if a.record is not None:
        with open(a.record, "w") as f:
            f.write(",".join(record_columns(info)) + "\n")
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
    a, setup = parse_args(argv)
    signal.signal(signal.SIGINT, Stop.handler)
    signal.signal(signal.SIGTERM, Stop.handler)
    try:
        run(a, setup)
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
