"""monitor.py without a running pair: the status line, the reference, the plot, bad input."""

import math
import os
import subprocess
import sys
import tempfile
import unittest

import support

import gpc_wire as wire
import monitor


def fake_samples(n=12):
    plant, ctrl = [], []
    for i in range(n):
        t = 0.25 * i
        p = monitor.as_dict(wire.PlantTelemetry(
            plant_time=t, angle=monitor.reference_angle(t) - 0.05, speed=1.0, torque=0.5,
            steps=250 * i, states_published=25 * i + 1, commands_received=25 * i,
            round_trip_p50_us=300.0, round_trip_p99_us=600.0, flags=wire.OVERRUN))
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
        self.assertIn("no telemetry yet", monitor.status_line(None, None))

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
