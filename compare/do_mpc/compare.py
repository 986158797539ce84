#!/usr/bin/env python3
"""Tabulate and plot closed-loop CSTR results: do-mpc's JSON and, optionally, ours.

Both files have the shape written by cstr_do_mpc.py:
  {"tool": ..., "version": ..., "plants": [{"alpha", "beta",
     "controllers": {NAME: {"cost_sum_sq_cb_dev", "max_T_R", "steps_T_R_gt_140",
                            "solve_ms_p50", "solve_ms_max", "t", "x", "u", "solve_ms", ...}}}]}
Summary fields that are missing are recomputed from the trajectories where possible
(x after each step, solve_ms per step). Plants are matched by (alpha, beta).
"""
import argparse
import json
import math
import os
import statistics

CB_REF = 0.6
TR_MAX = 140.0


def load(path):
    with open(path) as f:
        return json.load(f)


def summary(ctrl):
    """Summary numbers of one controller entry, recomputed from trajectories if absent."""
    xs = ctrl.get("x") or []
    ms = ctrl.get("solve_ms") or []
    s = {}
    s["cost"] = ctrl.get("cost_sum_sq_cb_dev",
                         sum((x[1] - CB_REF) ** 2 for x in xs) if xs else math.nan)
    s["max_T_R"] = ctrl.get("max_T_R", max((x[2] for x in xs), default=math.nan))
    s["n_viol"] = ctrl.get("steps_T_R_gt_140", sum(1 for x in xs if x[2] > TR_MAX) if xs else None)
    s["p50"] = ctrl.get("solve_ms_p50", statistics.median(ms) if ms else math.nan)
    s["max_ms"] = ctrl.get("solve_ms_max", max(ms) if ms else math.nan)
    s["final_C_b"] = ctrl.get("final_C_b", xs[-1][1] if xs else math.nan)
    s["n_steps"] = ctrl.get("n_steps", len(xs))
    return s


def plant_key(p):
    return (round(float(p["alpha"]), 6), round(float(p["beta"]), 6))


def fmt(v, spec):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)


def table(docs):
    keys = []
    for d in docs:
        for p in d["plants"]:
            if plant_key(p) not in keys:
                keys.append(plant_key(p))
    lines = []
    for key in keys:
        lines.append("")
        lines.append("### plant alpha = %.2f, beta = %.2f" % key)
        lines.append("")
        lines.append("| tool | controller | steps | sum (C_b-0.6)^2 | final C_b | max T_R [degC] "
                     "| steps T_R > 140 | solve p50 [ms] | solve max [ms] |")
        lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for d in docs:
            for p in d["plants"]:
                if plant_key(p) != key:
                    continue
                for name, ctrl in p["controllers"].items():
                    s = summary(ctrl)
                    lines.append("| %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
                        d.get("tool", "?"), name, s["n_steps"], fmt(s["cost"], ".5f"),
                        fmt(s["final_C_b"], ".4f"), fmt(s["max_T_R"], ".3f"),
                        s["n_viol"] if s["n_viol"] is not None else "-",
                        fmt(s["p50"], ".1f"), fmt(s["max_ms"], ".1f")))
    return "\n".join(lines)


def figure(docs, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = []
    for d in docs:
        for p in d["plants"]:
            if plant_key(p) not in keys:
                keys.append(plant_key(p))
    n = len(keys)
    fig, axes = plt.subplots(2, n, figsize=(max(3.6 * n + 0.8, 7.5), 6.5), sharex=True, squeeze=False)
    styles = ["-", "--", ":", "-."]
    colors = ["C0", "C1", "C2", "C4", "C3", "C5", "C6", "C7"]
    label_idx = {}
    for j, key in enumerate(keys):
        ax_cb, ax_tr = axes[0][j], axes[1][j]
        for di, d in enumerate(docs):
            tool = d.get("tool", "?")
            for p in d["plants"]:
                if plant_key(p) != key:
                    continue
                for name, ctrl in p["controllers"].items():
                    xs = ctrl.get("x") or []
                    if not xs:
                        continue
                    t = list(ctrl.get("t") or [(k + 1) * 0.005 for k in range(len(xs))])
                    x0 = ctrl.get("x0") or d.get("setup", {}).get("x0")
                    if x0 is not None and t and t[0] > 0:  # draw from the initial state at t = 0
                        t, xs = [0.0] + t, [list(x0)] + list(xs)
                    label = "%s %s" % (tool, name)
                    ci = label_idx.setdefault(label, len(label_idx))
                    kw = dict(color=colors[ci % len(colors)], ls=styles[di % len(styles)],
                              lw=1.3, label=label if j == 0 else None)
                    ax_cb.plot(t, [x[1] for x in xs], **kw)
                    ax_tr.plot(t, [x[2] for x in xs], **kw)
        ax_cb.axhline(CB_REF, color="k", lw=0.7, ls=":")
        ax_tr.axhline(TR_MAX, color="k", lw=1.0, ls="-.")
        ax_tr.annotate("140 degC", xy=(0.01, TR_MAX), xycoords=("axes fraction", "data"),
                       xytext=(0, 2), textcoords="offset points", fontsize=8)
        ax_cb.set_title("alpha = %.2f, beta = %.2f" % key, fontsize=10)
        ax_tr.set_xlabel("t [h]")
        ax_cb.grid(alpha=0.3)
        ax_tr.grid(alpha=0.3)
    axes[0][0].set_ylabel("C_b [mol/l]")
    axes[1][0].set_ylabel("T_R [degC]")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3 if n < 3 else 6), fontsize=9,
                   frameon=False)
    fig.suptitle("CSTR closed loop: C_b (ref 0.6) and T_R (soft limit 140 degC)", fontsize=11)
    fig.tight_layout(rect=(0, 0.09, 1, 0.95))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path)  # format from the extension (default .svg)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("do_mpc_json", help="JSON written by cstr_do_mpc.py")
    ap.add_argument("--ours", help="JSON of the same shape written by our controller (tool gpc-mpc)")
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--fig", default=os.path.join(here, "out", "compare.svg"), help="SVG figure path")
    ap.add_argument("--no-fig", action="store_true", help="only print the table")
    args = ap.parse_args(argv)

    docs = [load(args.do_mpc_json)]
    if args.ours:
        docs.append(load(args.ours))
    head = ", ".join("%s %s" % (d.get("tool", "?"), d.get("version", "")) for d in docs)
    print("Results: " + head)
    print("sum (C_b-0.6)^2 over the state after each step; solve = wall time of one controller step")
    print(table(docs))
    if not args.no_fig:
        figure(docs, args.fig)
        print("\nfigure: %s" % args.fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
