"""monitor.py without a running pair: the status line (by the model's state names), the
reference, the plot, bad input."""

import math
import os
import subprocess
import sys
import tempfile
import unittest

import support

import gpc_wire as wire
import monitor


def fake_samples(n=12, tag=wire.DRIVETRAIN_TAG):
    plant, ctrl = [], []
    for i in range(n):
        t = 0.25 * i
        tel = wire.PlantTelemetry(
            plant_time=t, steps=250 * i, states_published=25 * i + 1, commands_received=25 * i,
            round_trip_p50_us=300.0, round_trip_p99_us=600.0, flags=wire.OVERRUN, model=tag)
        if tag.model_name() == "drivetrain":
            tel.x[:2] = [monitor.reference_angle(t) - 0.05, 1.0]
            tel.u[0] = 0.5
        else:
            for j in range(tag.n_states):
                tel.x[j] = [0.8, 0.5, 134.14, 130.0][j] if j < 4 else float(j)
            for j in range(tag.n_inputs):
                tel.u[j] = [18.83, -4495.7][j] if j < 2 else float(j)
        p = monitor.as_dict(tel)
        c = monitor.as_dict(wire.ControllerTelemetry(
            plant_time=t, states_received=25 * i, commands_sent=25 * i, cycle_p50_us=250.0,
            cycle_p99_us=400.0, cycle_max_us=900.0))
        plant.append(p)
        ctrl.append(c)
    return {"channel": "fake", "plant": plant, "controller": ctrl}


class Monitor(unittest.TestCase):
    def test_the_reference_is_eq_29(self):
        self.assertEqual(monitor.reference_angle(0.0), math.pi / 2)
        self.assertAlmostEqual(monitor.reference_angle(2.0), math.pi, places=12)
        self.assertAlmostEqual(monitor.reference_angle(1.999999), math.pi, places=5)
        self.assertEqual(monitor.reference_angle(4.0), 2 * math.pi)
        self.assertAlmostEqual(monitor.reference_speed(2.0), math.pi / 2)
        self.assertAlmostEqual(monitor.reference_speed(1.0), math.pi / 4)

    def test_status_line(self):
        s = fake_samples()
        line = monitor.status_line(s["plant"][4], s["controller"][4])
        self.assertIn("t    1.00 s", line)
        self.assertIn("states 101", line)
        self.assertIn("[overrun]", line)
        self.assertIn("sent 100", line)
        self.assertIn("angle    1.913 (r1    1.963)", line)  # r1(1) = pi / 8 + pi / 2
        self.assertIn("speed  1.000  torque  0.500", line)
        self.assertIn("no telemetry yet", monitor.status_line(None, None))

    def test_the_state_is_named_by_the_model(self):
        s = fake_samples(tag=wire.CSTR_TAG)
        self.assertEqual(s["plant"][0]["x"], [0.8, 0.5, 134.14, 130.0])  # cut to n_states
        self.assertEqual(s["plant"][0]["u"], [18.83, -4495.7])
        self.assertEqual(s["plant"][0]["model"]["name"], "cstr")
        line = monitor.status_line(s["plant"][4], None)
        self.assertIn("t    1.00 h  cstr: C_a 0.800  C_b 0.500  T_R 134.140  T_K 130.000  "
                      "F 18.830  Q_dot -4495.700  states 101", line)
        # A model the monitor does not know: x0, x1, ... and u0, ...
        s = fake_samples(tag=wire.model_tag("mass_spring", 3, 1))
        line = monitor.status_line(s["plant"][4], None)
        self.assertIn("model 'mass_spring': x0 0.800  x1 0.500  x2 134.140  u0 18.830", line)
        self.assertNotIn("x3", line)
        # An invalid tag: every entry, unnamed.
        tel = monitor.as_dict(wire.PlantTelemetry(plant_time=1.0))
        self.assertEqual(len(tel["x"]), wire.MAX_STATES)
        self.assertIn("x7 0.000", monitor.status_line(tel, None))

    def test_plot_writes_the_figure(self):
        if not support.have("matplotlib"):
            message = "matplotlib is not installed (pip install -r requirements-plot.txt)"
            if os.environ.get("GPC_REQUIRE_PLOT") == "1":
                self.fail(message)
            self.skipTest(message)
        with tempfile.TemporaryDirectory() as d:
            for ext, magic in [("png", b"\x89PNG"), ("svg", b"<?xml")]:
                path = os.path.join(d, f"tel.{ext}")
                monitor.plot(fake_samples(), path)
                with open(path, "rb") as f:
                    self.assertTrue(f.read(5).startswith(magic), ext)
            for name, samples in [
                ("cstr", fake_samples(tag=wire.CSTR_TAG)),
                ("other", fake_samples(tag=wire.model_tag("m", 3, 2))),
                ("empty", {"channel": "fake", "plant": [], "controller": []}),
            ]:
                path = os.path.join(d, f"{name}.svg")
                monitor.plot(samples, path)
                with open(path, "rb") as f:
                    self.assertTrue(f.read(5).startswith(b"<?xml"), name)

    def test_bad_input_exits_2(self):
        script = os.path.join(support.CLIENT, "monitor.py")
        with tempfile.TemporaryDirectory() as d:
            for args, needle in [
                (["--duration", "0"], "--duration"),
                (["--interval", "-1"], "--interval"),
                (["--channel", "/x"], "--channel"),
                (["--out", os.path.join(d, "no", "dir.json")], "dir.json"),
            ]:
                with self.subTest(args=args):
                    r = subprocess.run([sys.executable, script, *args], capture_output=True,
                                       text=True, timeout=60)
                    self.assertEqual(r.returncode, 2, r.stderr)
                    self.assertIn(needle, r.stderr)

    def test_without_a_pair_it_waits_and_records_nothing(self):
        script = os.path.join(support.CLIENT, "monitor.py")
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "m.json")
            r = subprocess.run([sys.executable, script, "--channel",
                                support.unique_channel("idle"), "--duration", "0.6",
                                "--interval", "0.2", "--out", out],
                               capture_output=True, text=True, timeout=60)
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("plant: no telemetry yet", r.stdout)
            import json
            with open(out) as f:
                m = json.load(f)
            self.assertEqual((m["plant"], m["controller"]), ([], []))


if __name__ == "__main__":
    unittest.main()
