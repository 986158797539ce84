#!/usr/bin/env python3
"""Section V.B robust optimal control problem with CasADi + IPOPT.

The problem is the one `gpc ocp` solves (controller/src/setup.rs `offline_ocp` with
`Config::paper()`), rebuilt here from its definition:

- model, eqs. (27)-(28): J theta'' = u - T_k(theta) - T_b(theta, theta'), with
  T_k = k (1 - s(theta0)/s(theta)) r l sin(theta), T_b = b (r l sin theta)^2 / s(theta)^2 theta',
  s(theta)^2 = r^2 + l^2 - 2 r l cos(theta); J = 1, r = 1, k = 1, b = 0.5, l = 1.5;
- uncertain rest angle theta0 = pi/2 + xi pi/4, xi ~ U(-1, 1); every node starts at rest at its
  own theta0: x(0) = [theta0, 0];
- Legendre chaos of degree d = 7, q = 15 Gauss-Legendre nodes, coefficients by projection (eq. 9),
  decoupled propagation (one trajectory per node, eq. 17);
- controls: hat functions on N + 1 = 41 knots over T = 10 (spacing 0.25), eq. (20);
- RK4 with 25 substeps per interval (h = 0.01, 1000 steps), stage controls u(t), u(t + h/2),
  u(t + h) of the piecewise-linear plan;
- cost, eq. (25): sum over the 1001 integrator points of trapezoid weights times
  sum_s [eps Q_s (x~_0s - r_s)^2 + (eps Q_s + 1 - eps) sum_{i>=1} <Psi_i^2> x~_is^2]
  plus eps R U^T M U (M the hat-function mass matrix, eq. 23); eps = 0.4, Q = I, R = 1;
- reference, eq. (29): r1 = (pi/8 t^2 + pi/2) H(2 - t) + pi/2 t H(t - 2), r2 = r1', H(0) = 1/2;
- bounds -10 <= U <= 10; start: computed torque at the knots from the nominal parameters.

Single shooting in CasADi: one RK4 step of all 15 nodes is an SX Function, chained over the 1000
steps with `mapaccum` (an MX graph) (`--chain interval`: the 25 steps of a control interval
unrolled in one SX Function, chained over the 40 intervals); IPOPT with default options (exact
Hessian by AD), then with `hessian_approximation = limited-memory`.
"""

import argparse
import datetime as dt
import json
import os
import platform
import sys
import time

import casadi as ca
import numpy as np

# ---- the problem's data (controller/src/config.rs, model/drivetrain.rs, paper.rs) ----
J, RADIUS, STIFF, DAMP, DIST = 1.0, 1.0, 1.0, 0.5, 1.5
THETA0_LOW, THETA0_HIGH = np.pi / 2 - np.pi / 4, np.pi / 2 + np.pi / 4
T_HORIZON, N_INTERVALS, SUBSTEPS = 10.0, 40, 25
DEGREE, NODES = 7, 15
EPS, Q_DIAG, R_WEIGHT = 0.4, (1.0, 1.0), 1.0
U_MIN, U_MAX = -10.0, 10.0

OURS_K_START = 28.977066547870
OURS_K_OPT = 5.44581896542

RL = RADIUS * DIST
R2L2 = RADIUS**2 + DIST**2


def heaviside(x):
    return 1.0 if x > 0 else (0.0 if x < 0 else 0.5)


def ramp(t):
    """eq. (29): angle, speed, acceleration (controller/src/ocp/reference.rs)."""
    angle = (np.pi / 8 * t * t + np.pi / 2) * heaviside(2.0 - t) + np.pi / 2 * t * heaviside(t - 2.0)
    speed = np.pi / 4 * t * heaviside(2.0 - t) + np.pi / 2 * heaviside(t - 2.0)
    accel = np.pi / 4 * heaviside(2.0 - t)
    return angle, speed, accel


def rest_length(theta0):
    return np.sqrt(R2L2 - 2 * RL * np.cos(theta0))


def computed_torque():
    """controller/src/ocp/computed_torque.rs: eq. (28) solved for u along the ramp, nominal p."""
    s0 = rest_length(np.pi / 2)
    spacing = T_HORIZON / N_INTERVALS
    u = []
    for k in range(N_INTERVALS + 1):
        th, w, a = ramp(k * spacing)
        s = np.sqrt(R2L2 - 2 * RL * np.cos(th))
        rl_sin = RL * np.sin(th)
        tk = STIFF * (1 - s0 / s) * rl_sin
        tb = DAMP * rl_sin**2 / s**2 * w
        u.append(J * a + tk + tb)
    return np.array(u)


def chaos():
    """Gauss-Legendre nodes of U(-1, 1), orthonormal Legendre basis, projection map A (p x q)."""
    xi, w = np.polynomial.legendre.leggauss(NODES)
    w = w / 2.0  # probability weights
    psi = np.stack(
        [np.sqrt(2 * i + 1) * np.polynomial.legendre.Legendre.basis(i)(xi) for i in range(DEGREE + 1)],
        axis=1,
    )  # q x p, <Psi_i^2> = 1
    a = psi.T * w  # eq. (9): D^-1 Psi^T W with D = I
    theta0 = (THETA0_LOW + THETA0_HIGH) / 2 + xi * (THETA0_HIGH - THETA0_LOW) / 2
    return theta0, a


def rhs(th, om, u, s0):
    """eq. (28) for every node (elementwise), s0 the nodes' rest lengths."""
    s2 = R2L2 - 2 * RL * np.cos(th) if isinstance(th, np.ndarray) else R2L2 - 2 * RL * ca.cos(th)
    sin = np.sin(th) if isinstance(th, np.ndarray) else ca.sin(th)
    sq = np.sqrt(s2) if isinstance(s2, np.ndarray) else ca.sqrt(s2)
    rl_sin = RL * sin
    tk = STIFF * (1 - s0 / sq) * rl_sin
    tb = DAMP * rl_sin * rl_sin / s2 * om
    return om, (u - tk - tb) / J


def rk4(th, om, u3, h, s0):
    k1 = rhs(th, om, u3[0], s0)
    k2 = rhs(th + h / 2 * k1[0], om + h / 2 * k1[1], u3[1], s0)
    k3 = rhs(th + h / 2 * k2[0], om + h / 2 * k2[1], u3[1], s0)
    k4 = rhs(th + h * k3[0], om + h * k3[1], u3[2], s0)
    return (
        th + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        om + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
    )


def grids():
    """Stage-control matrix (knots -> 3 x steps), references and trapezoid weights."""
    steps = N_INTERVALS * SUBSTEPS
    h = T_HORIZON / N_INTERVALS / SUBSTEPS
    stage = np.zeros((N_INTERVALS + 1, 3 * steps))  # u3 for step k in columns 3k..3k+2
    for a in range(N_INTERVALS):
        for sub in range(SUBSTEPS):
            k = a * SUBSTEPS + sub
            for m, frac in enumerate(((sub) / SUBSTEPS, (sub + 0.5) / SUBSTEPS, (sub + 1.0) / SUBSTEPS)):
                stage[a, 3 * k + m] = 1.0 - frac
                stage[a + 1, 3 * k + m] = frac
    ref = np.array([ramp(k * h)[:2] for k in range(steps + 1)]).T  # 2 x (steps + 1)
    c = np.full(steps + 1, h)
    c[0] = c[-1] = 0.5 * h
    return steps, h, stage, ref, c


def mass_matrix():
    n = N_INTERVALS + 1
    d = T_HORIZON / N_INTERVALS / 6.0
    m = np.diag([2 * d if k in (0, n - 1) else 4 * d for k in range(n)])
    m += np.diag([d] * (n - 1), 1) + np.diag([d] * (n - 1), -1)
    return m


def point_cost(th, om, r, a, lib):
    """eq. (25)'s integrand at one point from the node values (th, om: q each)."""
    total = 0
    for s, (v, q_s) in enumerate(zip((th, om), Q_DIAG)):
        coeffs = lib.mtimes(a, v) if lib is ca else a @ v
        mean_term = EPS * q_s * (coeffs[0] - r[s]) ** 2
        var = lib.sumsqr(coeffs[1:]) if lib is ca else float(np.sum(coeffs[1:] ** 2))
        total = total + mean_term + (EPS * q_s + 1 - EPS) * var
    return total


def cost_numpy(u, theta0, a):
    """The cost in plain numpy (independent of the CasADi graph) as a cross-check."""
    steps, h, stage, ref, c = grids()
    s0 = rest_length(theta0)
    th, om = theta0.copy(), np.zeros_like(theta0)
    u3 = (u @ stage).reshape(steps, 3)
    k_val = c[0] * point_cost(th, om, ref[:, 0], a, np)
    for k in range(steps):
        th, om = rk4(th, om, u3[k], h, s0)
        k_val += c[k + 1] * point_cost(th, om, ref[:, k + 1], a, np)
    return k_val + EPS * R_WEIGHT * u @ mass_matrix() @ u


def build(theta0, a, chain="step"):
    """The NLP in the knots U, single shooting.

    chain = "step": one RK4 step of all nodes (with the weighted running cost at its end point)
    is an SX Function, chained over the 1000 steps with mapaccum (MX).
    chain = "interval": the 25 steps of one control interval unrolled in one SX Function (its
    two knots as inputs), chained over the 40 intervals with mapaccum (MX).
    """
    steps, h, stage, ref, c = grids()
    q = len(theta0)
    s0, a_dm = ca.DM(rest_length(theta0)), ca.DM(a)
    x = ca.SX.sym("x", 2 * q)
    u = ca.MX.sym("U", N_INTERVALS + 1)
    x0 = ca.DM(np.concatenate([theta0, np.zeros(q)]))
    if chain == "step":
        u3 = ca.SX.sym("u3", 3)
        r = ca.SX.sym("r", 2)
        w = ca.SX.sym("w")
        th1, om1 = rk4(x[:q], x[q:], [u3[0], u3[1], u3[2]], h, s0)
        step = ca.Function("rk4_step", [x, u3, r, w],
                           [ca.vertcat(th1, om1), w * point_cost(th1, om1, r, a_dm, ca)])
        u_stages = ca.reshape(ca.mtimes(ca.DM(stage).T, u), 3, steps)
        _, point_costs = step.mapaccum("rk4_chain", steps)(
            x0, u_stages, ca.DM(ref[:, 1:]), ca.DM(c[1:]).T)
    elif chain == "interval":
        ul, ur = ca.SX.sym("ul"), ca.SX.sym("ur")
        r = ca.SX.sym("r", 2, SUBSTEPS)
        w = ca.SX.sym("w", SUBSTEPS)
        th, om, cost = x[:q], x[q:], 0
        for sub in range(SUBSTEPS):
            fracs = (sub / SUBSTEPS, (sub + 0.5) / SUBSTEPS, (sub + 1.0) / SUBSTEPS)
            th, om = rk4(th, om, [(1 - f) * ul + f * ur for f in fracs], h, s0)
            cost = cost + w[sub] * point_cost(th, om, r[:, sub], a_dm, ca)
        interval = ca.Function("rk4_interval", [x, ul, ur, r, w], [ca.vertcat(th, om), cost])
        _, point_costs = interval.mapaccum("rk4_chain", N_INTERVALS)(
            x0, u[:-1].T, u[1:].T, ca.DM(ref[:, 1:]),
            ca.DM(c[1:].reshape(N_INTERVALS, SUBSTEPS).T))
    else:
        raise ValueError(chain)
    k0 = c[0] * point_cost(theta0, np.zeros(q), ref[:, 0], a, np)  # independent of U
    control = EPS * R_WEIGHT * ca.mtimes([u.T, ca.DM(mass_matrix()), u])
    return u, k0 + ca.sum2(point_costs) + control


def solve_row(label, theta0, a, u_start, opts, repeats, chain):
    t = time.perf_counter()
    u, k_expr = build(theta0, a, chain)
    solver = ca.nlpsol("vb_" + label.replace("-", "_"), "ipopt", {"x": u, "f": k_expr}, opts)
    t_build = time.perf_counter() - t
    lbx, ubx = np.full(u.shape[0], U_MIN), np.full(u.shape[0], U_MAX)
    solves = []
    for _ in range(repeats):
        t = time.perf_counter()
        sol = solver(x0=u_start, lbx=lbx, ubx=ubx)
        solves.append(time.perf_counter() - t)
    stats = solver.stats()
    k_start = float(ca.Function("k", [u], [k_expr])(u_start))
    return {
        "hessian": label,
        "K_start": k_start,
        "K": float(sol["f"]),
        "iterations": int(stats["iter_count"]),
        "status": stats["return_status"],
        "success": bool(stats["success"]),
        "build_s": t_build,
        "solve_s": solves,
        "build_plus_first_solve_s": t_build + solves[0],
        # CasADi's own timers of the last solve: IPOPT's time and the callbacks' (f, grad, Hessian).
        "casadi_timers_last_solve": {k: v for k, v in stats.items()
                                     if k.startswith(("t_wall_", "n_call_"))},
        "U": np.array(sol["x"]).ravel().tolist(),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chain", choices=("step", "interval"), default="step",
                    help="mapaccum over single RK4 steps (default) or over unrolled intervals")
    ap.add_argument("--out", default=None, help="JSON result (default results/vb_ipopt-DATE.json)")
    args = ap.parse_args()

    theta0, a = chaos()
    u_start = computed_torque()
    k_np = cost_numpy(u_start, theta0, a)
    print(f"K at computed torque (numpy cross-check): {k_np:.12f}  ours {OURS_K_START:.12f}  "
          f"rel {abs(k_np - OURS_K_START) / OURS_K_START:.1e}")

    rows = []
    for label, extra in (("exact", {}), ("limited-memory", {"ipopt.hessian_approximation": "limited-memory"})):
        opts = {"ipopt.print_level": 0, "print_time": False, **extra}
        row = solve_row(label, theta0, a, u_start, opts, args.repeats, args.chain)
        row["rel_err_K_start"] = abs(row["K_start"] - OURS_K_START) / OURS_K_START
        row["rel_err_K"] = abs(row["K"] - OURS_K_OPT) / OURS_K_OPT
        rows.append(row)
        print(f"[{label}] K start {row['K_start']:.12f} (rel {row['rel_err_K_start']:.1e}), "
              f"K opt {row['K']:.11f} (rel {row['rel_err_K']:.1e}), {row['iterations']} iterations, "
              f"{row['status']}")
        print(f"[{label}] build {row['build_s']:.3f} s; solves " +
              ", ".join(f"{s:.3f}" for s in row["solve_s"]) + " s")
        tm = row["casadi_timers_last_solve"]
        print(f"[{label}] last solve: " + ", ".join(
            f"{k[7:]} {tm[k]:.3f} s ({tm.get('n_call_' + k[7:], '?')} calls)"
            for k in sorted(tm) if k.startswith("t_wall_")))

    now = dt.datetime.now(dt.timezone.utc)
    result = {
        "date": now.isoformat(timespec="seconds"),
        "problem": "section V.B (T=10, N=40, d=7, q=15, projection, decoupled, eps=0.4, Q=I, R=1, "
                   "bounds +-10, RK4 1000 steps)",
        "chain": args.chain,
        "formulation": ("single shooting; RK4 step of all 15 nodes as an SX Function, mapaccum over "
                        "1000 steps (MX)" if args.chain == "step" else
                        "single shooting; 25 RK4 steps of all 15 nodes unrolled per control interval "
                        "as an SX Function, mapaccum over 40 intervals (MX)")
                       + "; IPOPT defaults (tol 1e-8), second row hessian_approximation=limited-memory",
        "versions": {
            "python": platform.python_version(),
            "casadi": ca.__version__,
            "numpy": np.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
        },
        "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "ours": {"K_start": OURS_K_START, "K": OURS_K_OPT},
        "K_start_numpy": k_np,
        "rows": rows,
    }
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                                   f"vb_ipopt-{args.chain}-{now.strftime('%Y-%m-%d')}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {out}")
    ok = all(r["rel_err_K_start"] < 1e-8 and r["rel_err_K"] < 1e-6 for r in rows)
    print("check:", "PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
