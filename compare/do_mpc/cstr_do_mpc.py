#!/usr/bin/env python3
"""Closed-loop runs of do-mpc on its own CSTR benchmark (nominal and robust multi-stage MPC).

The model, MPC and simulator are written here against do-mpc's public API from a
written specification of do-mpc's CSTR example (same equations, constants, bounds,
costs, scaling and scenario values); none of do-mpc's example files are used.

Output: one JSON file (default out/do_mpc.json), schema described in README.md and
in the `doc` dict at the end of main().
"""
import os

# Single-threaded numerics; must be set before numpy/casadi are imported.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import datetime
import json
import platform
import sys
import time
import warnings

# do-mpc 5.1.2 warns at import that its optional extras (ONNX, OPC UA, PyTorch) are absent,
# and casadi 3.8 warns once that do-mpc calls a numpy function on a casadi value (legacy
# casadi 3.7 behaviour is used, which is what do-mpc expects). Neither affects these runs.
warnings.filterwarnings("ignore", message=".*feature.*not available.*")
warnings.filterwarnings("ignore", message=".*requires PyTorch.*")
warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")

import numpy as np
import casadi
import do_mpc

# ---------------------------------------------------------------------------
# Benchmark constants (do-mpc's CSTR example values)
# ---------------------------------------------------------------------------
K0_AB = 1.287e12      # 1/h
K0_BC = 1.287e12      # 1/h
K0_AD = 9.043e9       # l/(mol h)
E_AB = 9758.3         # K (activation energy / R)
E_BC = 9758.3         # K
E_AD = 8560.0         # K
DH_AB = 4.2           # kJ/mol A
DH_BC = -11.0         # kJ/mol B
DH_AD = -41.85        # kJ/mol A
RHO = 0.9342          # kg/l
CP = 3.01             # kJ/(kg K)
CP_K = 2.0            # kJ/(kg K)
A_R = 0.215           # m^2
V_R = 10.01           # l
M_K = 5.0             # kg
T_IN = 130.0          # degC
K_W = 4032.0          # kJ/(h m^2 K)
C_A0 = 5.1            # mol/l

T_STEP = 0.005        # h
N_HORIZON = 20
CB_REF = 0.6
TR_MAX = 140.0
X0 = [0.8, 0.5, 134.14, 130.0]   # C_a, C_b, T_R, T_K

ALPHA_SCEN = [1.0, 1.05, 0.95]   # first entry is do-mpc's nominal scenario
BETA_SCEN = [1.0, 1.1, 0.9]

PLANTS_ALL = [(1.0, 1.0), (0.95, 0.9), (0.95, 1.1), (1.05, 0.9), (1.05, 1.1)]
PLANTS_NOMINAL = [(1.0, 1.0)]

STATE_NAMES = ["C_a", "C_b", "T_R", "T_K"]
INPUT_NAMES = ["F", "Q_dot"]


def build_model():
    model = do_mpc.model.Model("continuous")
    C_a = model.set_variable("_x", "C_a")
    C_b = model.set_variable("_x", "C_b")
    T_R = model.set_variable("_x", "T_R")
    T_K = model.set_variable("_x", "T_K")
    F = model.set_variable("_u", "F")
    Q_dot = model.set_variable("_u", "Q_dot")
    alpha = model.set_variable("_p", "alpha")
    beta = model.set_variable("_p", "beta")

    tk = T_R + 273.15
    K1 = beta * K0_AB * casadi.exp(-E_AB / tk)
    K2 = K0_BC * casadi.exp(-E_BC / tk)
    K3 = K0_AD * casadi.exp(-alpha * E_AD / tk)

    model.set_rhs("C_a", F * (C_A0 - C_a) - K1 * C_a - K3 * C_a ** 2)
    model.set_rhs("C_b", -F * C_b + K1 * C_a - K2 * C_b)
    model.set_rhs(
        "T_R",
        (K1 * C_a * DH_AB + K2 * C_b * DH_BC + K3 * C_a ** 2 * DH_AD) / (-RHO * CP)
        + F * (T_IN - T_R)
        + (K_W * A_R) * (T_K - T_R) / (RHO * CP * V_R),
    )
    model.set_rhs("T_K", (Q_dot + K_W * A_R * (T_R - T_K)) / (M_K * CP_K))
    model.setup()
    return model


def build_mpc(model, robust):
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = N_HORIZON
    mpc.settings.n_robust = 1 if robust else 0
    mpc.settings.open_loop = False
    mpc.settings.t_step = T_STEP
    mpc.settings.state_discretization = "collocation"
    mpc.settings.collocation_type = "radau"
    mpc.settings.collocation_deg = 2
    mpc.settings.collocation_ni = 1
    mpc.settings.store_full_solution = True
    # IPOPT with its default linear solver MUMPS (the example's MA27 line is commented out
    # there too), output suppressed as in do-mpc's MPCSettings.supress_ipopt_output().
    mpc.settings.nlpsol_opts = {
        "ipopt.linear_solver": "mumps",
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": 0,
        "record_time": True,  # only so that IPOPT's t_wall_total is in solver_stats
    }

    # Scaling as in do-mpc's CSTR example (template_mpc.py):
    #   states T_R and T_K by 100, inputs Q_dot by 2000 and F by 100.
    # (do-mpc divides the decision variables by these factors inside the NLP.)
    mpc.scaling["_x", "T_R"] = 100
    mpc.scaling["_x", "T_K"] = 100
    mpc.scaling["_u", "Q_dot"] = 2000
    mpc.scaling["_u", "F"] = 100

    x = model.x
    cost = (x["C_b"] - CB_REF) ** 2
    mpc.set_objective(mterm=cost, lterm=cost)
    mpc.set_rterm(F=0.1, Q_dot=1e-3)

    mpc.bounds["lower", "_x", "C_a"] = 0.1
    mpc.bounds["lower", "_x", "C_b"] = 0.1
    mpc.bounds["lower", "_x", "T_R"] = 50.0
    mpc.bounds["lower", "_x", "T_K"] = 50.0
    mpc.bounds["upper", "_x", "C_a"] = 2.0
    mpc.bounds["upper", "_x", "C_b"] = 2.0
    mpc.bounds["upper", "_x", "T_K"] = 140.0
    mpc.bounds["lower", "_u", "F"] = 5.0
    mpc.bounds["lower", "_u", "Q_dot"] = -8500.0
    mpc.bounds["upper", "_u", "F"] = 100.0
    mpc.bounds["upper", "_u", "Q_dot"] = 0.0

    # T_R <= 140 as a soft constraint (slack penalised by 1e2), not a hard bound.
    mpc.set_nl_cons("T_R", x["T_R"], ub=TR_MAX, soft_constraint=True, penalty_term_cons=1e2)

    if robust:
        # 3 x 3 = 9 scenarios (Cartesian product), branching only in the first stage (n_robust=1).
        mpc.set_uncertainty_values(alpha=np.array(ALPHA_SCEN), beta=np.array(BETA_SCEN))
    else:
        mpc.set_uncertainty_values(alpha=np.array([1.0]), beta=np.array([1.0]))
    mpc.setup()
    return mpc


def build_simulator(model, alpha, beta):
    sim = do_mpc.simulator.Simulator(model)
    sim.settings.integration_tool = "cvodes"
    sim.settings.abstol = 1e-10
    sim.settings.reltol = 1e-10
    sim.settings.t_step = T_STEP
    p_num = sim.get_p_template()
    p_num["alpha"] = alpha
    p_num["beta"] = beta
    sim.set_p_fun(lambda t_now: p_num)
    sim.setup()
    return sim


def closed_loop(model, alpha, beta, robust, n_steps):
    t_setup = time.perf_counter()
    mpc = build_mpc(model, robust)
    sim = build_simulator(model, alpha, beta)
    setup_s = time.perf_counter() - t_setup
    x0 = np.array(X0, dtype=float).reshape(-1, 1)
    mpc.x0 = x0
    sim.x0 = x0
    # u0 is left at do-mpc's default (zeros), as in the example; the guess is x0/u0 at all nodes.
    mpc.set_initial_guess()

    xs, us, solve_ms, ipopt_ms, iters, success = [], [], [], [], [], []
    x = x0
    for _ in range(n_steps):
        t0 = time.perf_counter()
        u = mpc.make_step(x)
        solve_ms.append((time.perf_counter() - t0) * 1e3)
        stats = mpc.solver_stats
        success.append(bool(stats.get("success", False)))
        ipopt_ms.append(float(stats.get("t_wall_total", float("nan"))) * 1e3)
        iters.append(int(stats.get("iter_count", -1)))
        x = sim.make_step(u)  # full state measured (no estimator)
        us.append([float(v) for v in np.asarray(u).ravel()])
        xs.append([float(v) for v in np.asarray(x).ravel()])

    X = np.array(xs)
    cb_dev = X[:, 1] - CB_REF
    tr = X[:, 2]
    summary = {
        # sum over k = 1..N of (C_b(k*t_step) - 0.6)^2: the state AFTER each of the N steps
        # (x0 itself is not included).
        "cost_sum_sq_cb_dev": float(np.sum(cb_dev ** 2)),
        "cost_samples": "after_each_step",
        "max_T_R": float(np.max(tr)),
        "steps_T_R_gt_140": int(np.sum(tr > TR_MAX)),
        "max_T_R_violation": float(max(0.0, np.max(tr) - TR_MAX)),
        "final_C_b": float(X[-1, 1]),
        "final_T_R": float(X[-1, 2]),
        "solve_ms_p50": float(np.median(solve_ms)),
        "solve_ms_max": float(np.max(solve_ms)),
        "solve_ms_mean": float(np.mean(solve_ms)),
        "ipopt_ms_p50": float(np.median(ipopt_ms)),
        "ipopt_iter_p50": float(np.median(iters)),
        "n_solver_fail": int(sum(1 for s in success if not s)),
        "n_steps": n_steps,
        "setup_s": setup_s,
        "n_scenarios": 9 if robust else 1,
        "n_robust": 1 if robust else 0,
    }
    traj = {
        "t": [float((k + 1) * T_STEP) for k in range(n_steps)],
        "x": xs,
        "u": us,
        "solve_ms": solve_ms,
        "ipopt_ms": ipopt_ms,
        "ipopt_iter": iters,
        "success": success,
    }
    return summary, traj


def pin_one_core():
    note = "not pinned"
    if hasattr(os, "sched_setaffinity"):
        try:
            avail = os.sched_getaffinity(0)
            core = 1 if 1 in avail else min(avail)
            os.sched_setaffinity(0, {core})
            note = "pinned to core %d" % core
        except OSError as e:  # pragma: no cover
            note = "not pinned (%s)" % e
    return note


def main(argv=None):
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=50, help="closed-loop steps per run (default 50)")
    ap.add_argument("--plants", choices=["nominal", "all"], default="all",
                    help="'nominal': only alpha=beta=1; 'all': nominal and the four corners (default)")
    ap.add_argument("--out", default=os.path.join(here, "out", "do_mpc.json"), help="output JSON path")
    ap.add_argument("--controllers", default="nominal,robust",
                    help="comma-separated subset of nominal,robust (default both)")
    args = ap.parse_args(argv)

    pin_note = pin_one_core()
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    for c in controllers:
        if c not in ("nominal", "robust"):
            ap.error("unknown controller %r" % c)
    plants = PLANTS_ALL if args.plants == "all" else PLANTS_NOMINAL

    print("do-mpc %s, casadi %s, numpy %s, python %s; %s; OMP_NUM_THREADS=%s"
          % (do_mpc.__version__, casadi.__version__, np.__version__, platform.python_version(),
             pin_note, os.environ.get("OMP_NUM_THREADS")), flush=True)

    model = build_model()
    t_start = time.perf_counter()
    out_plants = []
    for alpha, beta in plants:
        entry = {"alpha": alpha, "beta": beta, "controllers": {}}
        for ctrl in controllers:
            t_run = time.perf_counter()
            summary, traj = closed_loop(model, alpha, beta, ctrl == "robust", args.steps)
            entry["controllers"][ctrl] = dict(summary, **traj)
            print("plant alpha=%.2f beta=%.2f  %-7s  sum(Cb-0.6)^2=%.5f  maxT_R=%.3f  T_R>140: %2d  "
                  "solve p50 %.1f ms max %.1f ms  fails %d  [%.1f s, total %.1f s]"
                  % (alpha, beta, ctrl, summary["cost_sum_sq_cb_dev"], summary["max_T_R"],
                     summary["steps_T_R_gt_140"], summary["solve_ms_p50"], summary["solve_ms_max"],
                     summary["n_solver_fail"], time.perf_counter() - t_run,
                     time.perf_counter() - t_start), flush=True)
        out_plants.append(entry)

    doc = {
        "tool": "do-mpc",
        "version": do_mpc.__version__,
        "versions": {"do-mpc": do_mpc.__version__, "casadi": casadi.__version__,
                     "numpy": np.__version__, "python": platform.python_version()},
        "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "pinning": pin_note,
                    "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
        "setup": {
            "t_step_h": T_STEP, "n_horizon": N_HORIZON, "n_steps": args.steps,
            "x0": X0, "state_names": STATE_NAMES, "input_names": INPUT_NAMES,
            "discretization": "collocation radau deg 2 ni 1", "linear_solver": "mumps",
            "scaling": {"T_R": 100, "T_K": 100, "Q_dot": 2000, "F": 100},
            "cost": "lterm = mterm = (C_b-0.6)^2; rterm F 0.1, Q_dot 1e-3",
            "soft_constraint": "T_R <= 140, penalty 1e2",
            "robust_scenarios": {"alpha": ALPHA_SCEN, "beta": BETA_SCEN, "n_robust": 1},
            "nominal_scenarios": {"alpha": [1.0], "beta": [1.0], "n_robust": 0},
            "simulator": "cvodes abstol=reltol=1e-10",
            "cost_samples": "after_each_step",
            "t_meaning": "t[k] = (k+1)*t_step is the time of x[k], the state after step k; "
                         "u[k] is the input applied on [k*t_step, (k+1)*t_step]",
            "solve_ms_meaning": "wall time of mpc.make_step (time.perf_counter); "
                                "ipopt_ms is IPOPT's own t_wall_total",
        },
        "total_run_s": time.perf_counter() - t_start,
        "plants": out_plants,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(doc, f, indent=1)
    print("wrote %s (total %.1f s)" % (args.out, doc["total_run_s"]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
