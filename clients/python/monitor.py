#!/usr/bin/env python3
"""Watch a running plant / controller pair: their telemetry, printed, recorded or plotted.

Subscribes to ``C/telemetry/plant`` and ``C/telemetry/controller`` (published four times a
second by ``plant-sim`` or ``plant.py`` and by ``controller run``) and prints a status line
every ``--interval`` seconds: plant time, the plant's state vector by the names of its model's
states (drivetrain: angle against the reference r1 of eq (29), speed; cstr: C_a, C_b, T_R, T_K;
a model this monitor does not know: x0, x1, ...) and its applied inputs, the plant's counters
and round trip, the controller's counters and cycle times. Watching takes nothing from the loop:
telemetry services are separate from the control path.

    python monitor.py --channel lab                              # until Ctrl-C
    python monitor.py --channel lab --duration 20 --out tel.json --plot tel.png

``--plot FILE`` (png, svg, pdf: by the extension) needs matplotlib. Exit codes: 0 success,
2 bad input, 1 other failure.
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
        f"monitor.py: error: {e}; install the client's requirements: "
        "pip install -r clients/python/requirements.txt"
    )


def reference_angle(t):
    """r1(t) of eq (29): pi/8 t^2 + pi/2 for t < 2, pi/2 t after (its derivative is r2)."""
    return math.pi / 8.0 * t * t + math.pi / 2.0 if t < 2.0 else math.pi / 2.0 * t


def reference_speed(t):
    """r2(t) = r1'(t)."""
    return math.pi / 4.0 * t if t < 2.0 else math.pi / 2.0


def tag_dict(tag):
    """A ModelTag as ``{name, id, n_states, n_inputs, valid}``."""
    return {
        "name": tag.model_name(),
        "id": tag.id,
        "n_states": tag.n_states,
        "n_inputs": tag.n_inputs,
        "valid": tag.is_valid(),
    }


def as_dict(struct):
    """A ctypes structure's fields as a dict (arrays as lists, a ModelTag as :func:`tag_dict`).
    The state ``x`` and inputs ``u`` of a structure with a valid model tag are cut to the
    model's dimensions."""
    out = {}
    for name, _ in struct._fields_:
        v = getattr(struct, name)
        if isinstance(v, wire.ModelTag):
            out[name] = tag_dict(v)
        else:
            out[name] = list(v) if hasattr(v, "__len__") else v
    model = out.get("model")
    if isinstance(model, dict) and model["valid"]:
        if "x" in out:
            out["x"] = out["x"][: model["n_states"]]
        if "u" in out:
            out["u"] = out["u"][: model["n_inputs"]]
    return out


def model_info(model):
    """The ``wire.ModelInfo`` of a telemetry sample's model (a :func:`tag_dict`) when this
    monitor knows it (valid, same name, identity and dimensions), else None."""
    if not model or not model.get("valid"):
        return None
    info = wire.MODELS.get(model["name"])
    if info is None:
        return None
    t = info.tag
    if (t.id, t.n_states, t.n_inputs) != (model["id"], model["n_states"], model["n_inputs"]):
        return None
    return info


def names_of(plant):
    """``(state names, input names, time unit)`` of a plant telemetry sample: its model's when
    known, else ``x0, x1, ...``, ``u0, ...`` and no unit."""
    info = model_info(plant.get("model"))
    if info is not None:
        return info.states, info.inputs, info.time_unit
    return ([f"x{i}" for i in range(len(plant["x"]))],
            [f"u{i}" for i in range(len(plant["u"]))], "")


def _value(v):
    return f"{v:.4g}" if abs(v) >= 1e4 or (v != 0.0 and abs(v) < 1e-3) else f"{v:.3f}"


def status_line(plant, ctrl):
    """One line for the newest telemetry of each side (either may be None)."""
    parts = []
    if plant is not None:
        t = plant["plant_time"]
        states, inputs, unit = names_of(plant)
        x, u = plant["x"], plant["u"]
        info = model_info(plant.get("model"))
        if info is not None and info.name == "drivetrain":
            values = (f"angle {x[0]:8.3f} (r1 {reference_angle(t):8.3f})  speed {x[1]:6.3f}  "
                      f"torque {u[0]:6.3f}")
        else:
            named = [f"{n} {_value(v)}" for n, v in zip(states, x)]
            named += [f"{n} {_value(v)}" for n, v in zip(inputs, u)]
            model = plant.get("model") or {}
            label = model.get("name") if info is not None else f"model {model.get('name')!r}"
            values = f"{label}: " + "  ".join(named)
        parts.append(
            f"t {t:7.2f}{' ' + unit if unit else ''}  {values}  "
            f"states {plant['states_published']}  commands {plant['commands_received']}  "
            f"rejected {plant['commands_rejected']}  overruns {plant['overruns']}  "
            f"watchdog {plant['watchdog_events']}  round trip p50/p99 "
            f"{plant['round_trip_p50_us']:.0f}/{plant['round_trip_p99_us']:.0f} us  "
            f"[{wire.flag_names(plant['flags'])}]"
        )
    else:
        parts.append("plant: no telemetry yet")
    if ctrl is not None:
        parts.append(
            f"controller: received {ctrl['states_received']}  rejected "
            f"{ctrl['states_rejected']}  sent {ctrl['commands_sent']}  failed "
            f"{ctrl['plans_failed']}  late {ctrl['plans_late']}  cycle p50/p99/max "
            f"{ctrl['cycle_p50_us']:.0f}/{ctrl['cycle_p99_us']:.0f}/{ctrl['cycle_max_us']:.0f} us"
        )
    else:
        parts.append("controller: no telemetry yet")
    return " | ".join(parts)


def plot(samples, path):
    """Each state and each applied input of the plant (named by its model; the drivetrain's
    angle and speed against the reference) and the controller's cycle times over plant time,
    from the recorded telemetry; written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plant = samples["plant"]
    ctrl = samples["controller"]
    if plant:
        states, inputs, unit = names_of(plant[-1])
        info = model_info(plant[-1].get("model"))
    else:
        states, inputs, unit, info = [], [], "", None
    units = (info.state_units + info.input_units) if info is not None else [""] * (
        len(states) + len(inputs))
    drivetrain = info is not None and info.name == "drivetrain"
    rows = len(states) + len(inputs) + 1
    fig, ax = plt.subplots(rows, 1, figsize=(8, 2.25 * rows), sharex=True, squeeze=False)
    ax = ax[:, 0]
    t = [s["plant_time"] for s in plant]
    for i, name in enumerate(states):
        ax[i].plot(t, [s["x"][i] if i < len(s["x"]) else math.nan for s in plant], ".-",
                   label=name)
        ax[i].set_ylabel(units[i])
    if drivetrain:
        ax[0].plot(t, [reference_angle(x) for x in t], "r-", lw=0.8, label="r1, eq (29)")
        ax[1].plot(t, [reference_speed(x) for x in t], "r-", lw=0.8, label="r2")
    for j, name in enumerate(inputs):
        k = len(states) + j
        ax[k].plot(t, [s["u"][j] if j < len(s["u"]) else math.nan for s in plant], ".-",
                   label=name)
        ax[k].set_ylabel(units[k])
    tc = [s["plant_time"] for s in ctrl]
    ax[-1].plot(tc, [s["cycle_p50_us"] for s in ctrl], ".-", label="cycle p50")
    ax[-1].plot(tc, [s["cycle_p99_us"] for s in ctrl], ".-", label="cycle p99")
    ax[-1].set_ylabel("us")
    ax[-1].set_xlabel(f"plant time [{unit}]" if unit else "plant time")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="best", fontsize="small")
    model = f" ({info.name})" if info is not None else ""
    fig.suptitle(f"channel {samples['channel']}{model}: telemetry")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="monitor.py",
        description="Print (and record, plot) the telemetry of a running plant / controller "
        "pair.",
        epilog="Exit codes: 0 success, 2 bad input, 1 other failure.",
    )
    p.add_argument("--channel", default=wire.DEFAULT_CHANNEL, metavar="NAME",
                   help="prefix of the iceoryx2 service names (default: %(default)s)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this many seconds (default: until Ctrl-C / SIGTERM)")
    p.add_argument("--interval", type=float, default=1.0, metavar="S",
                   help="seconds between status lines (default: %(default)s)")
    p.add_argument("--out", metavar="FILE",
                   help="write every telemetry sample received as JSON")
    p.add_argument("--plot", metavar="FILE",
                   help="plot the telemetry to FILE at the end (needs matplotlib)")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    a = p.parse_args(argv)
    try:
        wire.validate_channel(a.channel)
        if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0.0):
            raise ValueError(f"--duration must be a positive number of seconds, got {a.duration}")
        if not (math.isfinite(a.interval) and a.interval > 0.0):
            raise ValueError(f"--interval must be a positive number of seconds, got {a.interval}")
        if a.plot is not None:
            try:
                import matplotlib  # noqa: F401
            except ImportError:
                raise ValueError("--plot needs matplotlib: pip install matplotlib") from None
        for path in (a.out, a.plot):
            if path is not None:
                with open(path, "a"):
                    pass
    except (ValueError, OSError) as e:
        p.error(str(e))
    return a


class Stop:
    """Set by SIGINT / SIGTERM."""

    requested = False

    @classmethod
    def handler(cls, _signum, _frame):
        cls.requested = True


def run(a):
    names = wire.ServiceNames(a.channel)
    node = wire.create_node("python-monitor")
    plant_sub = wire.LatestSubscriber(node, names.plant_telemetry, wire.PlantTelemetry)
    ctrl_sub = wire.LatestSubscriber(node, names.controller_telemetry, wire.ControllerTelemetry)
    samples = {"channel": a.channel, "plant": [], "controller": []}
    plant = ctrl = None
    start = time.monotonic()
    next_line = start + a.interval
    while not Stop.requested:
        now = time.monotonic()
        if a.duration is not None and now - start >= a.duration:
            break
        p = plant_sub.take_latest()
        if p is not None:
            plant = as_dict(p)
            samples["plant"].append(plant)
        c = ctrl_sub.take_latest()
        if c is not None:
            ctrl = as_dict(c)
            samples["controller"].append(ctrl)
        if now >= next_line:
            next_line += a.interval
            if not a.quiet:
                print(status_line(plant, ctrl), flush=True)
        time.sleep(0.05)
    del plant_sub, ctrl_sub, node
    if a.out is not None:
        with open(a.out, "w") as f:
            json.dump(samples, f, indent=1)
            f.write("\n")
    if a.plot is not None:
        plot(samples, a.plot)
    print(f"monitor.py: {len(samples['plant'])} plant and {len(samples['controller'])} "
          "controller telemetry samples", file=sys.stderr)


def main(argv=None):
    a = parse_args(argv)
    signal.signal(signal.SIGINT, Stop.handler)
    signal.signal(signal.SIGTERM, Stop.handler)
    try:
        run(a)
    except Exception as e:  # iceoryx2, file and plot errors: a sentence, not a traceback
        reason = f"{type(e).__name__}: {e}"
        print(f"monitor.py: error: {reason}", file=sys.stderr)
        return 2 if ("Incompatible" in reason or "DoesNotSupport" in reason) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
