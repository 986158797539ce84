#!/usr/bin/env python3
"""Our controllers on do-mpc's five CSTR plants, in the shape compare.py reads (--ours).

Runs `controller closed-loop` (the in-process closed loop of the gPC MPC against a CSTR plant of
the given true alpha, beta; 50 control periods of 0.005 h from do-mpc's x0) for each plant and
controller and writes one JSON. Only the standard library: no virtual environment needed.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

PLANTS = [(1.0, 1.0), (0.95, 0.9), (0.95, 1.1), (1.05, 0.9), (1.05, 1.1)]


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--binary", default=os.path.join(root, "target", "release", "controller"),
                    help="the controller binary (default: target/release/controller)")
    ap.add_argument("--config", action="append", default=None, metavar="NAME=FILE",
                    help="a controller: name and configuration (repeatable; default: "
                         "nominal and gpc on configs/cstr.toml)")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--out", default=os.path.join(here, "out", "gpc_mpc.json"))
    a = ap.parse_args()
    cstr = os.path.join(root, "configs", "cstr.toml")
    controllers = [("nominal", "nominal", cstr), ("gpc", "robust", cstr)]
    for spec in a.config or []:
        name, _, path = spec.partition("=")
        controllers.append((name, "robust", path))
    doc = {"tool": "gpc-mpc", "version": "0.1.0", "plants": []}
    with tempfile.TemporaryDirectory() as tmp:
        for alpha, beta in PLANTS:
            plant = {"alpha": alpha, "beta": beta, "controllers": {}}
            for name, mode, config in controllers:
                out = os.path.join(tmp, "run.json")
                cmd = [a.binary, "closed-loop", "--config", config, "--mode", mode,
                       "--set", f"alpha={alpha}", "--set", f"beta={beta}",
                       "--steps", str(a.steps), "--out", out]
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
                with open(out) as f:
                    run = json.load(f)["run"]
                plant["controllers"][name] = {
                    "t": run["t"], "x": run["x"], "u": run["u"], "solve_ms": run["solve_ms"],
                    "failed_cycles": run["failed_cycles"],
                    "softened_cycles": run["softened_cycles"],
                }
                print(f"alpha {alpha} beta {beta} {name}: done", file=sys.stderr)
            doc["plants"].append(plant)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(doc, f)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
