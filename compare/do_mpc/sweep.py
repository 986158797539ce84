#!/usr/bin/env python3
"""Sweep configs/cstr.toml's settings on do-mpc's five plants against do-mpc's robust MPC.

Each argument is one variant: `;`-separated `section.key=value` overrides of configs/cstr.toml
(`mpc.*` or `constraint.*`, the value written as TOML; `DEL` removes the key), e.g.

    python3 compare/do_mpc/sweep.py '' 'mpc.rate_weights=[1e-5, 2.5e-10]' \\
        'constraint.tightening="gaussian"' 'mpc.iterations=3;constraint.method="nodes"'

For each variant: sum (C_b - 0.6)^2 per plant, its ratio to do-mpc's robust MPC (from the
recorded results), the largest T_R, the softened cycles and sum |dQ_dot| (chattering shows up
there). Only the standard library; runs `controller closed-loop`.
"""
import argparse
import json
import os
import re
import subprocess
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
PLANTS = [(1.0, 1.0), (0.95, 0.9), (0.95, 1.1), (1.05, 0.9), (1.05, 1.1)]
HEADERS = {"mpc": "[mpc]\n", "constraint": "[[constraint]]\n"}


def variant(base, spec):
    """`base` (TOML text) with the overrides of `spec` applied to its sections."""
    text = base
    for item in (s for s in spec.split(";") if s.strip()):
        key, _, value = item.partition("=")
        section, key = key.strip().split(".")
        header = HEADERS[section]
        start = text.index(header)
        nxt = text.find("\n[", start + len(header))
        end = len(text) if nxt < 0 else nxt + 1
        body = text[start:end]
        line = re.compile(r"^%s\s*=.*$" % re.escape(key), re.M)
        value = value.strip()
        if value == "DEL":
            body = line.sub("", body)
        elif line.search(body):
            body = line.sub(lambda _: f"{key} = {value}", body)
        else:
            body = body.replace(header, f"{header}{key} = {value}\n", 1)
        text = text[:start] + body + text[end:]
    return text


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("variants", nargs="*", default=[""])
    ap.add_argument("--binary", default=os.path.join(ROOT, "target", "release", "controller"))
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "cstr.toml"))
    ap.add_argument("--mode", default="robust", choices=["robust", "nominal"])
    ap.add_argument("--do-mpc", default=os.path.join(HERE, "results", "do_mpc_2026-12-18.json"))
    a = ap.parse_args()
    with open(a.do_mpc) as f:
        recorded = {(p["alpha"], p["beta"]): p["controllers"]["robust"]["cost_sum_sq_cb_dev"]
                    for p in json.load(f)["plants"]}
    base = open(a.config).read()
    with tempfile.TemporaryDirectory() as tmp:
        cfg, out = os.path.join(tmp, "variant.toml"), os.path.join(tmp, "run.json")
        for spec in a.variants:
            with open(cfg, "w") as f:
                f.write(variant(base, spec))
            rows = []
            for alpha, beta in PLANTS:
                subprocess.run([a.binary, "closed-loop", "--config", cfg, "--mode", a.mode,
                                "--set", f"alpha={alpha}", "--set", f"beta={beta}", "--out", out],
                               check=True, stdout=subprocess.DEVNULL)
                with open(out) as f:
                    run = json.load(f)["run"]
                x, u = run["x"], run["u"]
                cost = sum((s[1] - 0.6) ** 2 for s in x)
                rows.append((cost, cost / recorded[(alpha, beta)], max(s[2] for s in x),
                             run["softened_cycles"],
                             sum(abs(u[k + 1][1] - u[k][1]) for k in range(len(u) - 1))))
            print(f"{spec or '(configs/cstr.toml)'} [{a.mode}]")
            for name, i, spec_ in [("sum (C_b-0.6)^2", 0, ".5f"), ("/ do-mpc robust", 1, ".2f"),
                                   ("max T_R", 2, ".2f"), ("softened", 3, "d"),
                                   ("sum |dQ_dot|", 4, ".0f")]:
                print(f"  {name:16s}" + " ".join(f"{r[i]:>9{spec_}}" for r in rows))
            print(f"  worst ratio {max(r[1] for r in rows):.2f}, max T_R "
                  f"{max(r[2] for r in rows):.2f}", flush=True)


if __name__ == "__main__":
    main()
