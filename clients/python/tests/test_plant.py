"""The Python plant's logic: the drivetrain and the CSTR, RK4, knot-major plans, commands (of
this plant's model or another), clipping and the watchdog (the counterparts of the Rust tests of
controller::model and controller::runtime::plant), and plant.py's command line and runs."""

import json
import math
import os
import subprocess
import sys
import tempfile
import time
import unittest

import support

import gpc_wire as wire
import plant

MS = 1_000_000


def command(seq, start, knots, run_id=7, spacing=0.1, tag=None):
    """A plan of ``knots``: numbers (one input, the drivetrain's) or tuples (one value per
    input, knot-major on the wire)."""
    rows = [k if isinstance(k, tuple) else (k,) for k in knots]
    if tag is None:
        tag = wire.DRIVETRAIN_TAG if len(rows[0]) == 1 else wire.CSTR_TAG
    c = wire.InputPlan(seq=seq, run_id=run_id, plan_start=start, knot_spacing=spacing,
                       model=tag)
    c.set_plan(rows)
    return c


def core(theta0, step=1e-3):
    params = dict(plant.PAPER, rest_angle=theta0)
    return plant.PlantCore(plant.Drivetrain(params), (theta0, 0.0), step, 100 * MS, (-10.0,),
                           (10.0,), (0.0,))


def cstr_core(step=5e-4, **params):
    spec = plant.MODEL_SPECS["cstr"]
    model = plant.Cstr(dict(plant.CSTR_DEFAULTS, **params))
    return plant.PlantCore(model, plant.Cstr.INITIAL_STATE, step, 100 * MS, spec.input_min,
                           spec.input_max, spec.safe_input)


class DrivetrainModel(unittest.TestCase):
    def test_the_rest_angle_is_an_equilibrium_for_every_rest_angle(self):
        for theta0 in (math.pi / 4, 1.2, math.pi / 2, 2.3):
            m = plant.Drivetrain(dict(plant.PAPER, rest_angle=theta0))
            dx = m.f((theta0, 0.0), 0.0)
            self.assertEqual(dx[0], 0.0)
            self.assertAlmostEqual(dx[1], 0.0, places=14)

    def test_the_spring_torque_is_the_derivative_of_its_potential(self):
        m = plant.Drivetrain(dict(plant.PAPER, rest_angle=1.1, damping=0.0))

        def potential(theta):
            s = m.spring_length(math.cos(theta))
            return 0.5 * m.k * (s - m.s0) ** 2

        for theta in (0.3, 1.7, 2.9, 4.0):
            e = 1e-6
            dv = (potential(theta + e) - potential(theta - e)) / (2 * e)
            torque = -m.f((theta, 0.0), 0.0)[1] * m.j
            self.assertAlmostEqual(torque, dv, places=7)

    def test_a_torque_step_of_one_rotates_and_of_half_settles_at_the_low_end(self):
        # Scenario 2 rotates for every rest angle; scenario 1 does not at theta0 = pi/4.
        def final_angle(theta0, u):
            m = plant.Drivetrain(dict(plant.PAPER, rest_angle=theta0))
            x = (theta0, 0.0)
            for i in range(1000):
                x = m.rk4_step(x, i * 0.01, 0.01, lambda _t: u)
            return x[0]

        self.assertGreater(final_angle(math.pi / 4, 1.0), 2 * math.pi)
        self.assertLess(final_angle(math.pi / 4, 0.5), 2 * math.pi)

    def test_rk4_is_fourth_order(self):
        m = plant.Drivetrain(dict(plant.PAPER, rest_angle=1.0))

        def run(n):
            x, h = (1.0, 0.0), 2.0 / n
            for i in range(n):
                x = m.rk4_step(x, i * h, h, lambda t: math.sin(3 * t))
            return x[0]

        exact = run(6400)
        ratio = abs(run(50) - exact) / abs(run(100) - exact)
        self.assertLess(abs(ratio - 16.0), 1.5, ratio)


X0 = (0.8, 0.5, 134.14, 130.0)
U_STEADY = (18.83, -4495.7)


def cstr_rhs_by_hand(x, u, alpha=1.0, beta=1.0):
    """The right-hand side of controller/src/model/cstr.rs's module doc, written out with
    do-mpc's constants (independently of plant.Cstr and its derived constants)."""
    c_a, c_b, t_r, t_k = x
    feed, q_dot = u
    t = t_r + 273.15
    k1 = beta * 1.287e12 * math.exp(-9758.3 / t)
    k2 = 1.287e12 * math.exp(-9758.3 / t)
    k3 = 9.043e9 * math.exp(-alpha * 8560.0 / t)
    rho, cp, cp_k, a_r, v_r, m_k, k_w = 0.9342, 3.01, 2.0, 0.215, 10.01, 5.0, 4032.0
    return (
        feed * (5.1 - c_a) - k1 * c_a - k3 * c_a ** 2,
        -feed * c_b + k1 * c_a - k2 * c_b,
        (k1 * c_a * 4.2 + k2 * c_b * -11.0 + k3 * c_a ** 2 * -41.85) / (-rho * cp)
        + feed * (130.0 - t_r) + k_w * a_r * (t_k - t_r) / (rho * cp * v_r),
        (q_dot + k_w * a_r * (t_r - t_k)) / (m_k * cp_k),
    )


class CstrModel(unittest.TestCase):
    def test_the_right_hand_side_at_do_mpcs_x0(self):
        m = plant.Cstr(plant.CSTR_DEFAULTS)
        got = m.f(X0, U_STEADY)
        want = cstr_rhs_by_hand(X0, U_STEADY)
        for i, (g, w) in enumerate(zip(got, want)):
            self.assertAlmostEqual(g, w, delta=1e-12 * max(1.0, abs(w)), msg=f"x'[{i}]")
        # The jacket's by hand: (-4495.7 + 4032 * 0.215 * (134.14 - 130)) / (5 * 2).
        self.assertAlmostEqual(got[3], -90.68168, places=9)
        # The rates at T = 407.29 K: K1 = K2 = 1.287e12 exp(-9758.3 / 407.29) = 50.6146 1/h,
        # K3 = 9.043e9 exp(-8560 / 407.29) = 6.74156 l/(mol h); so
        # C_a' = 18.83 * 4.3 - 50.6146 * 0.8 - 6.74156 * 0.64 = 36.163.
        self.assertAlmostEqual(got[0], 36.1627, places=3)
        self.assertAlmostEqual(got[1], 5.7694, places=3)
        self.assertAlmostEqual(got[2], -102.725, places=2)

    def test_alpha_and_beta_act_on_k3_and_k1(self):
        x, u = (1.2, 0.3, 120.0, 110.0), (40.0, -2000.0)
        for alpha, beta in [(0.95, 0.9), (1.05, 1.1), (2.0, 0.5)]:
            m = plant.Cstr(dict(plant.CSTR_DEFAULTS, alpha=alpha, beta=beta))
            for g, w in zip(m.f(x, u), cstr_rhs_by_hand(x, u, alpha, beta)):
                self.assertAlmostEqual(g, w, delta=1e-12 * max(1.0, abs(w)))

    def test_rk4_matches_the_exact_solution_without_reactions(self):
        # With (almost) no reaction the concentrations decay to the feed exactly:
        # C_a(t) = C_a0 + (C_a(0) - C_a0) e^{-F t}, C_b(t) = C_b(0) e^{-F t}.
        m = plant.Cstr(dict(plant.CSTR_DEFAULTS, k0_ab=5e-324, k0_bc=5e-324, k0_ad=5e-324))
        x, h, feed = X0, 5e-4, 18.83
        for i in range(200):  # 0.1 h
            x = m.step(x, i * h, h, lambda _t: (feed, -4495.7))
        decay = math.exp(-feed * 0.1)
        # RK4's global error here is about t F (h F)^4 / 120 |C_a - C_A0| ~ 1e-10.
        self.assertAlmostEqual(x[0], 5.1 + (0.8 - 5.1) * decay, delta=1e-9)
        self.assertAlmostEqual(x[1], 0.5 * decay, delta=1e-9)
        self.assertGreater(abs(x[0] - 0.8), 3.0, "the concentration moved")

    def test_rk4_is_fourth_order_on_the_cstr(self):
        m = plant.Cstr(plant.CSTR_DEFAULTS)

        def run(n):
            x, h = X0, 0.05 / n
            for i in range(n):
                x = m.step(x, i * h, h,
                           lambda t: (18.83 + 200.0 * t, -4495.7 * (1.0 + math.sin(60.0 * t))))
            return x

        exact = run(6400)
        coarse, fine = run(100), run(200)
        for i in range(4):
            ratio = abs(coarse[i] - exact[i]) / abs(fine[i] - exact[i])
            self.assertLess(abs(ratio - 16.0), 1.5, (i, ratio))

    def test_the_plant_under_a_plan_clips_to_do_mpcs_bounds(self):
        p = cstr_core()
        self.assertEqual(p.tag.model_name(), "cstr")
        # No plan yet: the safe input, the midpoint of the bounds.
        self.assertEqual(p.step(0), (52.5, -4250.0))
        self.assertTrue(p.flags & wire.NO_COMMAND_YET)
        self.assertIsNone(p.accept(command(1, 0.0, [U_STEADY] * 21, spacing=0.005), 0))
        x = p.x
        self.assertEqual(p.step(0), U_STEADY)
        self.assertEqual(p.flags, 0)
        self.assertEqual(p.x, rk4_cstr(x, p.time() - p.h, p.h, U_STEADY))
        self.assertIsNone(p.accept(command(2, 0.0, [(150.0, 500.0)] * 21, spacing=0.005), 0))
        self.assertEqual(p.step(0), (100.0, 0.0))
        self.assertTrue(p.flags & wire.INPUT_CLIPPED)
        self.assertIsNone(p.accept(command(3, 0.0, [(2.0, -9000.0)] * 21, spacing=0.005), 0))
        self.assertEqual(p.step(0), (5.0, -8500.0))
        self.assertTrue(p.flags & wire.INPUT_CLIPPED)

    def test_constant_steady_inputs_keep_the_reactor_near_do_mpcs_operation(self):
        # 0.5 h (100 do-mpc steps) under do-mpc's steady inputs: the state stays finite and in
        # the operating range.
        p = cstr_core()
        p.accept(command(1, 0.0, [U_STEADY] * 2, spacing=1.0), 0)
        for _ in range(1000):
            p.step(0)
        self.assertAlmostEqual(p.time(), 0.5, places=12)
        c_a, c_b, t_r, t_k = p.x
        self.assertTrue(0.0 < c_a < 5.1 and 0.0 < c_b < 2.0, p.x)
        self.assertTrue(50.0 < t_k < t_r < 150.0, p.x)


def rk4_cstr(x, t, h, u):
    """One RK4 step of the hand-written right-hand side."""
    return plant.rk4(lambda y, v: plant.Cstr(plant.CSTR_DEFAULTS).f(y, v), x, t, h,
                     lambda _t: u)


class Plans(unittest.TestCase):
    def test_evaluation_is_piecewise_linear(self):
        p = plant.Plan(command(1, 1.0, [0.0, 1.0, -1.0], spacing=0.5))
        self.assertEqual(p.eval(0.0), (0.0,))  # before the start: the first knot
        self.assertEqual(p.eval(1.25), (0.5,))
        self.assertEqual(p.eval(1.5), (1.0,))
        self.assertEqual(p.eval(1.75), (0.0,))
        self.assertEqual(p.eval(2.0), (-1.0,))  # the last knot is still in the plan
        self.assertIsNone(p.eval(2.0001))  # exhausted
        self.assertEqual(p.eval_clamped(5.0), (-1.0,))
        self.assertIsNone(plant.eval_knots(0.0, 1.0, [(1.0,)], 0.0))

    def test_two_inputs_are_read_knot_major(self):
        # On the wire: knots[k * 2 + j] is input j at knot k.
        c = command(1, 0.0, [(10.0, -100.0), (20.0, -300.0), (40.0, -200.0)], spacing=0.01)
        self.assertEqual(c.plan(), [10.0, -100.0, 20.0, -300.0, 40.0, -200.0])
        p = plant.Plan(c)
        self.assertEqual(p.knots, [(10.0, -100.0), (20.0, -300.0), (40.0, -200.0)])
        self.assertEqual(p.eval(0.0), (10.0, -100.0))
        f, q = p.eval(0.005)
        self.assertAlmostEqual(f, 15.0, places=12)
        self.assertAlmostEqual(q, -200.0, places=12)
        f, q = p.eval(0.015)
        self.assertAlmostEqual(f, 30.0, places=12)
        self.assertAlmostEqual(q, -250.0, places=12)
        self.assertIsNone(p.eval(0.0201))

    def test_command_validation_is_the_rust_one(self):
        self.assertIsNone(command(1, 0.5, [1.0] * 21).rejection())
        cases = [
            (lambda c: setattr(c, "seq", 0), "sequence number 0"),
            (lambda c: setattr(c, "n_knots", 1), "n_knots = 1"),
            (lambda c: setattr(c, "n_knots", 65), "n_knots = 65"),
            (lambda c: setattr(c, "knot_spacing", 0.0), "knot_spacing"),
            (lambda c: setattr(c, "knot_spacing", math.nan), "knot_spacing"),
            (lambda c: setattr(c, "plan_start", -math.inf), "plan_start"),
            (lambda c: c.knots.__setitem__(7, math.nan), "knot value 7"),
            (lambda c: setattr(c.model, "n_inputs", 0), "model tag is invalid"),
            (lambda c: setattr(c, "solver_status", 99), "solver_status 99"),
        ]
        for change, why in cases:
            c = command(1, 0.5, [1.0] * 21)
            change(c)
            self.assertIn(why, c.rejection() or "")
        c = command(1, 0.5, [1.0] * 21)
        c.knots[40] = math.nan  # beyond n_knots: ignored
        self.assertIsNone(c.rejection())


class PlantLogic(unittest.TestCase):
    def test_at_rest_without_commands(self):
        p = core(1.2)
        for _ in range(100):
            self.assertEqual(p.step(0), (0.0,))
        self.assertTrue(p.flags & wire.NO_COMMAND_YET)
        self.assertFalse(p.flags & wire.WATCHDOG)
        self.assertEqual(p.watchdog_events, 0)
        self.assertAlmostEqual(p.x[0], 1.2, places=12)
        self.assertAlmostEqual(p.time(), 0.1, places=12)

    def test_commands_are_applied_and_ordered(self):
        p = core(math.pi / 2)
        self.assertIsNone(p.accept(command(2, 0.0, [1.0, 1.0, 1.0]), 0))
        self.assertEqual(p.step(0), (1.0,))
        self.assertEqual(p.flags, 0)
        kind, _ = p.accept(command(2, 0.0, [2.0, 2.0]), 0)
        self.assertEqual(kind, "not_newer")
        self.assertTrue(p.flags & wire.COMMAND_REJECTED)
        self.assertEqual(p.accept(command(3, 0.0, [2.0, math.nan]), 0)[0], "invalid")
        self.assertEqual(p.held_seq, 2)
        # A restarted controller (new run id) starts again at seq 1.
        self.assertIsNone(p.accept(command(1, 0.0, [-1.0] * 3, run_id=8), 0))
        self.assertEqual(p.step(0), (-1.0,))
        self.assertFalse(p.flags & wire.COMMAND_REJECTED)
        # Torques beyond the limit are clipped and flagged.
        self.assertIsNone(p.accept(command(9, 0.0, [50.0] * 3, run_id=8), 0))
        self.assertEqual(p.step(0), (10.0,))
        self.assertTrue(p.flags & wire.INPUT_CLIPPED)

    def test_a_plan_of_another_model_is_refused(self):
        p = core(math.pi / 2)
        self.assertIsNone(p.accept(command(1, 0.0, [1.0] * 3), 0))
        kind, why = p.accept(command(2, 0.0, [(20.0, -4000.0)] * 3), 0)
        self.assertEqual(kind, "other_model")
        self.assertIn('"cstr" (4 states, 2 inputs)', why)
        self.assertIn('"drivetrain" (2 states, 1 inputs)', why)
        self.assertTrue(p.flags & wire.COMMAND_REJECTED)
        self.assertEqual(p.held_seq, 1)
        self.assertEqual(p.step(0), (1.0,))
        # A tag of the same name with other dimensions is another model too.
        self.assertEqual(p.accept(command(3, 0.0, [1.0] * 3, tag=wire.model_tag(
            "drivetrain", 3, 1)), 0)[0], "other_model")
        # And a CSTR plant refuses the drivetrain's plans.
        c = cstr_core()
        self.assertEqual(c.accept(command(1, 0.0, [1.0] * 3), 0)[0], "other_model")
        self.assertIsNone(c.plan)

    def test_watchdog_on_exhausted_plan_and_on_timeout(self):
        p = core(math.pi / 2)
        p.accept(command(1, 0.0, [1.0, 1.0]), 0)
        for _ in range(101):  # the plan covers [0, 0.1]: 101 steps start inside it
            self.assertEqual(p.step(0), (1.0,))
        self.assertEqual(p.step(0), (0.0,))
        self.assertEqual(p.flags & (wire.WATCHDOG | wire.PLAN_EXHAUSTED),
                         wire.WATCHDOG | wire.PLAN_EXHAUSTED)
        p.step(0)
        self.assertEqual(p.watchdog_events, 1, "one event per entry")
        p.accept(command(2, p.time(), [1.0] * 30), 0)
        self.assertEqual(p.step(50 * MS), (1.0,))
        self.assertEqual(p.flags, 0)
        self.assertEqual(p.step(101 * MS), (0.0,))
        self.assertEqual(p.flags & (wire.WATCHDOG | wire.COMMAND_TIMEOUT),
                         wire.WATCHDOG | wire.COMMAND_TIMEOUT)
        self.assertEqual(p.watchdog_events, 2)


class NoCommand(unittest.TestCase):
    """plant-sim's no_command_s and its one warning, on a clock given here."""

    def test_the_silence_until_the_first_command_is_counted_and_warned_of_once(self):
        s = plant.Silence("lab")
        self.assertIsNone(s.warning(5))  # no state published yet
        s.state_published(1_000)
        s.state_published(9_000)  # only the first state counts
        self.assertIsNone(s.warning(1_000 + plant.NO_COMMAND_WARNING_NS - 1))
        w = s.warning(1_000 + plant.NO_COMMAND_WARNING_NS)
        self.assertIn("no controller has answered on channel 'lab' within 1 s", w)
        self.assertIsNone(s.warning(1_000 + 5 * plant.NO_COMMAND_WARNING_NS))
        # No command at all: the whole run.
        self.assertAlmostEqual(s.no_command_s(3_000_001_000), 3.0, places=12)
        s.command_accepted(2_500_001_000)
        s.command_accepted(2_900_001_000)  # only the first command counts
        self.assertAlmostEqual(s.no_command_s(3_000_001_000), 2.5, places=12)

    def test_a_command_within_the_second_means_no_warning(self):
        s = plant.Silence("lab")
        s.state_published(10)
        s.command_accepted(10 + plant.NO_COMMAND_WARNING_NS // 2)
        self.assertIsNone(s.warning(10 + 10 * plant.NO_COMMAND_WARNING_NS))
        self.assertAlmostEqual(s.no_command_s(10**12), 0.5, places=12)
        self.assertEqual(plant.Silence("lab").no_command_s(10**12), 0.0)


class CommandLine(unittest.TestCase):
    def run_plant(self, *args, timeout=60):
        return subprocess.run([sys.executable, os.path.join(support.CLIENT, "plant.py"), *args],
                              capture_output=True, text=True, timeout=timeout)

    def test_bad_input_exits_2_naming_the_flag_or_key(self):
        with tempfile.TemporaryDirectory() as d:
            def toml(name, text):
                path = os.path.join(d, name)
                with open(path, "w") as f:
                    f.write(text)
                return path

            cfg = toml("c.toml", "[plant]\nmass = 2.0\n")
            neg = toml("n.toml", "[plant]\ninertia = -1.0\n[mpc]\nqp = \"box\"\n")
            cstr = toml("cstr.toml", "[plant]\nmodel = \"cstr\"\nalpha = 1.0\n"
                        "[initial]\nstate = [0.8, 0.5, 134.14, 130.0]\n")
            cstr_bad = toml("cb.toml", "[plant]\nmodel = \"cstr\"\ninertia = 1.0\n")
            cstr_x0 = toml("cx.toml", "[plant]\nmodel = \"cstr\"\n[initial]\nstate = [1, 2]\n")
            cstr_angle = toml("ca.toml", "[plant]\nmodel = \"cstr\"\n[initial]\nangle = 1.0\n")
            unknown = toml("u.toml", "[plant]\nmodel = \"reactor9\"\n")
            for args, needle in [
                (["--duration", "-1"], "--duration"),
                (["--duration", "nan"], "--duration"),
                (["--channel", "a b"], "--channel"),
                (["--substeps", "0"], "--substeps"),
                (["--publish-hz", "0"], "--publish-hz"),
                (["--rest-angle", "inf"], "--rest-angle"),
                (["--config", cfg], "plant.mass"),
                (["--config", neg], "plant.inertia"),
                (["--config", os.path.join(d, "missing.toml")], "missing.toml"),
                (["--out", os.path.join(d, "no", "such", "dir.json")], "dir.json"),
                (["--frobnicate"], "--frobnicate"),
                (["--model", "reactor9"], "--model"),
                (["--config", unknown], "plant.model"),
                (["--config", cstr, "--model", "drivetrain"], "--model"),
                (["--config", cstr_bad], "plant.inertia"),
                (["--config", cstr_x0], "initial.state"),
                (["--config", cstr_angle], "initial.angle"),
                (["--model", "cstr", "--rest-angle", "1.0"], "--rest-angle"),
                (["--model", "cstr", "--torque-limit", "5"], "--torque-limit"),
                (["--model", "cstr", "--set", "gamma=1"], "--set gamma"),
                (["--model", "cstr", "--set", "alpha"], "KEY=VALUE"),
                (["--model", "cstr", "--set", "alpha=x"], "--set alpha"),
                (["--model", "cstr", "--set", "alpha=0"], "plant.alpha"),
                (["--model", "cstr", "--set", "beta=11"], "plant.beta"),
                (["--model", "cstr", "--set", "t_in=-300"], "plant.t_in"),
                (["--set", "alpha=1"], "--set alpha"),  # not the drivetrain's
                (["--set", "inertia=0"], "plant.inertia"),
                (["--time-scale", "0"], "--time-scale"),
                (["--model", "cstr", "--time-scale", "inf"], "--time-scale"),
                (["--model", "cstr", "--input-min", "1"], "--input-min"),
                (["--model", "cstr", "--input-max", "1,nan"], "--input-max"),
                (["--model", "cstr", "--input-min=200,0"], "--input-min"),
                (["--model", "cstr", "--safe-input", "1,-100"], "--safe-input"),
                (["--safe-input", "11"], "--safe-input"),
            ]:
                with self.subTest(args=args):
                    r = self.run_plant(*args)
                    self.assertEqual(r.returncode, 2, r.stderr)
                    self.assertIn(needle, r.stderr)
                    self.assertNotIn("Traceback", r.stderr)

    def test_help(self):
        r = self.run_plant("--help")
        self.assertEqual(r.returncode, 0)
        self.assertIn("--duration", r.stdout)
        self.assertIn("--model", r.stdout)
        self.assertIn("0.5 h/s", " ".join(r.stdout.split()))

    def run_alone(self, d, *args):
        """plant.py without a controller on a channel of its own; its JSON and CSV rows."""
        out, rec = os.path.join(d, "p.json"), os.path.join(d, "p.csv")
        r = self.run_plant("--channel", support.unique_channel("alone"), "--out", out,
                           "--record", rec, *args, timeout=120)
        self.assertEqual(r.returncode, 0, r.stderr)
        with open(out) as f:
            report = json.load(f)
        with open(rec) as f:
            lines = f.read().splitlines()
        return report, lines[0].split(","), [[float(v) for v in ln.split(",")] for ln in lines[1:]]

    def test_the_drivetrain_alone_rests_and_writes_plant_sims_keys(self):
        with tempfile.TemporaryDirectory() as d:
            report, header, rows = self.run_alone(d, "--duration", "0.2", "--rest-angle", "1.1")
        for key in ["rest_angle", "run_id", "steps", "states_published", "commands_received",
                    "commands_rejected", "overruns", "watchdog_events", "final_angle",
                    "final_speed", "plant_time", "round_trip_us", "late_commands",
                    "rejected_invalid", "rejected_not_newer", "interrupted", "parameters",
                    "no_command_s"]:
            self.assertIn(key, report)
        self.assertEqual(report["model"], "drivetrain")
        self.assertEqual(sorted(report["parameters"]), sorted(plant.PAPER))
        self.assertEqual((report["steps"], report["states_published"]), (200, 21))
        self.assertAlmostEqual(report["final_angle"], 1.1, places=12)
        self.assertEqual(report["final_state"], [report["final_angle"], report["final_speed"]])
        self.assertEqual(report["time_scale"], 1.0)
        # plant-sim's v1 columns by name, then its v2 columns by position, then each state's
        # seq and round trip (never answered here: NaN).
        self.assertEqual(header[:6], ["t", "angle", "speed", "torque", "flags", "command_seq"])
        self.assertEqual(header[6:], [f"x{i}" for i in range(8)] + [f"u{j}" for j in range(4)]
                         + ["state_seq", "round_trip_us"])
        self.assertEqual([r[18] for r in rows], [float(k) for k in range(1, 22)])
        self.assertTrue(all(math.isnan(r[19]) for r in rows))
        self.assertEqual(len(rows), 21)
        self.assertAlmostEqual(rows[-1][0], 0.2, places=12)
        self.assertTrue(all(int(r[4]) & wire.NO_COMMAND_YET and r[3] == 0.0 for r in rows))
        self.assertTrue(all(r[6:8] == r[1:3] and r[8:14] == [0.0] * 6 and r[14] == r[3]
                            for r in rows))
        self.assertEqual(report["final_input"], [0.0])

    def test_a_plant_without_controller_warns_once_and_reports_the_silence(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "p.json")
            r = self.run_plant("--channel", support.unique_channel("silent"), "--duration",
                               "1.5", "--out", out, timeout=120)
            self.assertEqual(r.returncode, 0, r.stderr)
            with open(out) as f:
                report = json.load(f)
        self.assertEqual(r.stderr.count("no controller has answered"), 1, r.stderr)
        self.assertEqual(report["commands_received"], 0)
        # No command the whole run: at least the 1.5 s it paced.
        self.assertGreaterEqual(report["no_command_s"], 1.5 - 0.01)

    def test_the_cstr_alone_runs_in_hours_under_its_safe_input(self):
        with tempfile.TemporaryDirectory() as d:
            report, header, rows = self.run_alone(
                d, "--model", "cstr", "--duration", "0.05", "--set", "alpha=0.95",
                "--set", "beta=1.1")
        self.assertEqual(report["model"], "cstr")
        self.assertEqual(report["time_scale"], 0.5)
        # 0.05 h at 0.5 h per s: 10 periods of 0.005 h, 10 RK4 steps of 5e-4 h each.
        self.assertEqual((report["steps"], report["states_published"]), (100, 11))
        self.assertAlmostEqual(report["plant_time"], 0.05, places=12)
        self.assertNotIn("final_angle", report)
        self.assertEqual((report["parameters"]["alpha"], report["parameters"]["beta"]),
                         (0.95, 1.1))
        self.assertEqual(header[:9], ["t", "C_a", "C_b", "T_R", "T_K", "F", "Q_dot", "flags",
                                      "command_seq"])
        self.assertEqual(len(header), 9 + 8 + 4 + 2)
        self.assertTrue(all(r[9:13] == r[1:5] and r[17:19] == r[5:7] for r in rows))
        self.assertEqual(report["final_input"], [52.5, -4250.0])
        self.assertEqual(len(rows), 11)
        self.assertEqual(rows[0][1:5], [0.8, 0.5, 134.14, 130.0])
        self.assertAlmostEqual(rows[5][0], 0.025, places=12)
        # No controller: the safe input all along, and the same integration as in-process.
        self.assertTrue(all(r[5:7] == [52.5, -4250.0] for r in rows[1:]))
        m = plant.Cstr(dict(plant.CSTR_DEFAULTS, alpha=0.95, beta=1.1))
        x = plant.Cstr.INITIAL_STATE
        for i in range(100):
            x = m.step(x, i * 5e-4, 5e-4, lambda _t: (52.5, -4250.0))
        self.assertEqual(report["final_state"], list(x))
        self.assertEqual(rows[-1][1:5], list(x))


class PythonControllerOverPlantPy(unittest.TestCase):
    """plant.py as a process, answered by a controller written here in Python over iceoryx2:
    Measurements read, InputPlans applied knot-major, plans of another model refused."""

    def close_the_loop(self, model_args, tag, knots, duration):
        node = wire.create_node("python-test-controller")
        names = wire.ServiceNames(support.unique_channel("py-loop"))
        states = wire.LatestSubscriber(node, names.state, wire.Measurement)
        commands = wire.LatestPublisher(node, names.command, wire.InputPlan,
                                        names.command_event)
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "p.json")
            proc = subprocess.Popen(
                [sys.executable, os.path.join(support.CLIENT, "plant.py"), "--channel",
                 names.channel, "--duration", str(duration), "--out", out, *model_args],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            seen, seq = [], 0
            deadline = time.monotonic() + 120
            while proc.poll() is None and time.monotonic() < deadline:
                s = states.take_latest()
                if s is not None:
                    seen.append(s)
                    seq += 1
                    c = wire.InputPlan(seq=seq, answers_state_seq=s.seq, plan_start=s.plant_time,
                                       knot_spacing=0.005, run_id=99, model=tag,
                                       estimate=math.nan, estimate_low=math.nan,
                                       estimate_high=math.nan, ess=math.nan)
                    c.set_plan(knots)
                    commands.send(c)
                time.sleep(0.0005)
            if proc.poll() is None:
                proc.kill()
            err = proc.communicate()[1]
            self.assertEqual(proc.returncode, 0, err)
            with open(out) as f:
                report = json.load(f)
        del states, commands, node
        return seen, report, err

    def test_a_cstr_plant_applies_the_plans_inputs(self):
        # Each input ramps over the plan: F from 18 to 38, Q_dot from -4000 to -6000.
        knots = [(18.0 + k, -4000.0 - 100.0 * k) for k in range(21)]
        seen, report, err = self.close_the_loop(["--model", "cstr"], wire.CSTR_TAG, knots, 0.5)
        self.assertGreater(len(seen), 20, err)
        self.assertTrue(all(s.rejection() is None for s in seen))
        self.assertTrue(all(s.model.matches(wire.CSTR_TAG) for s in seen))
        self.assertEqual(seen[0].state(), [0.8, 0.5, 134.14, 130.0])
        self.assertEqual(report["commands_rejected"], 0, report)
        self.assertGreater(report["commands_received"], len(seen) // 2, report)
        # A held plan starts at the state it answers and drives the period after it; a state
        # carries the inputs of the period's last step, 0.0045 h into the plan: 0.9 of the way
        # from knot 0 to knot 1 of each input (F 18.9, Q_dot -4090). An answer that reaches
        # the plant after that step (this test preempted on a loaded host) leaves the previous
        # plan k periods further on (F 18.9 + k, Q_dot -4090 - 100 k); after a preemption past
        # the 100 ms watchdog, the safe input (52.5, -4250).
        held = [s.inputs() for s in seen if s.command_seq > 0]

        def periods_into_the_plan(u):
            k = round(u[0] - 18.9)
            on_plan = abs(u[0] - 18.9 - k) < 1e-9 and abs(u[1] + 4090.0 + 100.0 * k) < 1e-6
            return k if on_plan and k >= 0 else None

        planned = [u for u in held if periods_into_the_plan(u) == 0]
        bridged = [u for u in held if (periods_into_the_plan(u) or 0) > 0]
        safe = [u for u in held if u == [52.5, -4250.0]]
        self.assertEqual(len(planned) + len(bridged) + len(safe), len(held), held)
        self.assertGreater(len(planned), len(seen) // 2, held)
        self.assertTrue(all(math.isfinite(v) for v in report["final_state"]))

    def test_a_drivetrain_plant_refuses_a_cstr_controller(self):
        seen, report, err = self.close_the_loop(
            ["--rest-angle", "1.0"], wire.CSTR_TAG, [(20.0, -4000.0)] * 21, 0.3)
        self.assertGreater(len(seen), 5, err)
        self.assertEqual(report["commands_received"], 0, report)
        self.assertGreater(report["rejected_other_model"], 0, report)
        self.assertEqual(report["commands_rejected"], report["rejected_other_model"])
        # As plant-sim's report: refusals for another model are among the invalid ones.
        self.assertEqual(report["rejected_invalid"], report["rejected_other_model"])
        self.assertTrue(seen[-1].flags & wire.COMMAND_REJECTED)
        self.assertTrue(all(s.u[0] == 0.0 for s in seen))
        self.assertAlmostEqual(report["final_angle"], 1.0, places=12)
        self.assertIn('"cstr" (4 states, 2 inputs)', err)
        self.assertIn('"drivetrain" (2 states, 1 inputs)', err)
        self.assertEqual(err.count("another model"), 1, err)


if __name__ == "__main__":
    unittest.main()
