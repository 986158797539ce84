#!/usr/bin/env python3
"""Watch a running plant / controller pair: their telemetry, printed, recorded or plotted.

Subscribes to ``C/telemetry/plant`` and ``C/telemetry/controller`` (published four times a
second by ``plant-sim`` or ``plant.py`` and by ``controller run``) and prints a status line
every ``--interval`` seconds: plant time, angle against the reference r1 of eq (29), speed,
torque, the plant's counters and round trip, the controller's counters and cycle times.
Watching takes nothing from the loop: telemetry services are separate from the control path.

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


def as_dict(struct):
    """A ctypes structure's fields as a dict (arrays as lists)."""
    out = {}
    for name, _ in struct._fields_:
        v = getattr(struct, name)
        out[name] = list(v) if hasattr(v, "__len__") else v
    return out


def status_line(plant, ctrl):
    """One line for the newest telemetry of each side (either may be None)."""
    parts = []
    if plant is not None:
        t = plant["plant_time"]
        parts.append(
            f"t {t:7.2f} s  angle {plant['angle']:8.3f} (r1 {reference_angle(t):8.3f})  "
            f"speed {plant['speed']:6.3f}  torque {plant['torque']:6.3f}  "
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
    """Angle and speed against the reference, torque, and the controller's cycle times over
    plant time, from the recorded telemetry; written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plant = samples["plant"]
    ctrl = samples["controller"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    t = [s["plant_time"] for s in plant]
    ax[0].plot(t, [s["angle"] for s in plant], ".-", label="angle")
    ax[0].plot(t, [reference_angle(x) for x in t], "r-", lw=0.8, label="r1, eq (29)")
    ax[0].set_ylabel("rad")
    ax[1].plot(t, [s["speed"] for s in plant], ".-", label="speed")
    ax[1].plot(t, [reference_speed(x) for x in t], "r-", lw=0.8, label="r2")
    ax[1].set_ylabel("rad/s")
    ax[2].plot(t, [s["torque"] for s in plant], ".-", label="torque")
    ax[2].set_ylabel("N m")
    tc = [s["plant_time"] for s in ctrl]
    ax[3].plot(tc, [s["cycle_p50_us"] for s in ctrl], ".-", label="cycle p50")
    ax[3].plot(tc, [s["cycle_p99_us"] for s in ctrl], ".-", label="cycle p99")
    ax[3].set_ylabel("us")
    ax[3].set_xlabel("plant time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize="small")
    fig.suptitle(f"channel {samples['channel']}: telemetry")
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
