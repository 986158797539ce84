"""The Python plant's logic without IPC: the drivetrain, RK4, plans, commands and the watchdog
(the counterparts of the Rust tests of controller::model and controller::runtime::plant)."""

import math
import os
import subprocess
import sys
import tempfile
import unittest

import support

import gpc_wire as wire
import plant

MS = 1_000_000


def command(seq, start, knots, run_id=7, spacing=0.1):
    c = wire.Command(seq=seq, run_id=run_id, plan_start=start, knot_spacing=spacing,
                     n_knots=len(knots))
    for i, k in enumerate(knots):
        c.knots[i] = k
    return c


def core(theta0, step=1e-3):
    params = dict(plant.PAPER, rest_angle=theta0)
    return plant.PlantCore(plant.Drivetrain(params), (theta0, 0.0), step, 100 * MS, 10.0)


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


class Plans(unittest.TestCase):
    def test_evaluation_is_piecewise_linear(self):
        p = plant.Plan(command(1, 1.0, [0.0, 1.0, -1.0], spacing=0.5))
        self.assertEqual(p.eval(0.0), 0.0)  # before the start: the first knot
        self.assertEqual(p.eval(1.25), 0.5)
        self.assertEqual(p.eval(1.5), 1.0)
        self.assertEqual(p.eval(1.75), 0.0)
        self.assertEqual(p.eval(2.0), -1.0)  # the last knot is still in the plan
        self.assertIsNone(p.eval(2.0001))  # exhausted
        self.assertEqual(p.eval_clamped(5.0), -1.0)
        self.assertIsNone(plant.eval_knots(0.0, 1.0, [1.0], 0.0))

    def test_command_validation_is_the_rust_one(self):
        self.assertIsNone(command(1, 0.5, [1.0] * 21).rejection())
        cases = [
            (lambda c: setattr(c, "seq", 0), "sequence number 0"),
            (lambda c: setattr(c, "n_knots", 1), "n_knots = 1"),
            (lambda c: setattr(c, "n_knots", 65), "n_knots = 65"),
            (lambda c: setattr(c, "knot_spacing", 0.0), "knot_spacing"),
            (lambda c: setattr(c, "knot_spacing", math.nan), "knot_spacing"),
            (lambda c: setattr(c, "plan_start", -math.inf), "plan_start"),
            (lambda c: c.knots.__setitem__(7, math.nan), "knot 7"),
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
            self.assertEqual(p.step(0), 0.0)
        self.assertTrue(p.flags & wire.NO_COMMAND_YET)
        self.assertFalse(p.flags & wire.WATCHDOG)
        self.assertEqual(p.watchdog_events, 0)
        self.assertAlmostEqual(p.x[0], 1.2, places=12)
        self.assertAlmostEqual(p.time(), 0.1, places=12)

    def test_commands_are_applied_and_ordered(self):
        p = core(math.pi / 2)
        self.assertIsNone(p.accept(command(2, 0.0, [1.0, 1.0, 1.0]), 0))
        self.assertEqual(p.step(0), 1.0)
        self.assertEqual(p.flags, 0)
        kind, _ = p.accept(command(2, 0.0, [2.0, 2.0]), 0)
        self.assertEqual(kind, "not_newer")
        self.assertTrue(p.flags & wire.COMMAND_REJECTED)
        self.assertEqual(p.accept(command(3, 0.0, [2.0, math.nan]), 0)[0], "invalid")
        self.assertEqual(p.held_seq, 2)
        # A restarted controller (new run id) starts again at seq 1.
        self.assertIsNone(p.accept(command(1, 0.0, [-1.0] * 3, run_id=8), 0))
        self.assertEqual(p.step(0), -1.0)
        self.assertFalse(p.flags & wire.COMMAND_REJECTED)
        # Torques beyond the limit are clipped and flagged.
        self.assertIsNone(p.accept(command(9, 0.0, [50.0] * 3, run_id=8), 0))
        self.assertEqual(p.step(0), 10.0)
        self.assertTrue(p.flags & wire.TORQUE_CLIPPED)

    def test_watchdog_on_exhausted_plan_and_on_timeout(self):
        p = core(math.pi / 2)
        p.accept(command(1, 0.0, [1.0, 1.0]), 0)
        for _ in range(101):  # the plan covers [0, 0.1]: 101 steps start inside it
            self.assertEqual(p.step(0), 1.0)
        self.assertEqual(p.step(0), 0.0)
        self.assertEqual(p.flags & (wire.WATCHDOG | wire.PLAN_EXHAUSTED),
                         wire.WATCHDOG | wire.PLAN_EXHAUSTED)
        p.step(0)
        self.assertEqual(p.watchdog_events, 1, "one event per entry")
        p.accept(command(2, p.time(), [1.0] * 30), 0)
        self.assertEqual(p.step(50 * MS), 1.0)
        self.assertEqual(p.flags, 0)
        self.assertEqual(p.step(101 * MS), 0.0)
        self.assertEqual(p.flags & (wire.WATCHDOG | wire.COMMAND_TIMEOUT),
                         wire.WATCHDOG | wire.COMMAND_TIMEOUT)
        self.assertEqual(p.watchdog_events, 2)


class CommandLine(unittest.TestCase):
    def run_plant(self, *args):
        return subprocess.run([sys.executable, os.path.join(support.CLIENT, "plant.py"), *args],
                              capture_output=True, text=True, timeout=60)

    def test_bad_input_exits_2_naming_the_flag_or_key(self):
        with tempfile.TemporaryDirectory() as d:
            cfg = os.path.join(d, "c.toml")
            with open(cfg, "w") as f:
                f.write("[plant]\nmass = 2.0\n")
            neg = os.path.join(d, "n.toml")
            with open(neg, "w") as f:
                f.write("[plant]\ninertia = -1.0\n[mpc]\nqp = \"box\"\n")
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


if __name__ == "__main__":
    unittest.main()
