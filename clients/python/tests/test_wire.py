"""The Python wire against the Rust one: layouts, type names, constants, service settings, and
a real Rust plant-sim on services the Python side created."""

import ctypes
import json
import math
import os
import subprocess
import tempfile
import time
import unittest

import support  # noqa: F401  (puts the client on the path)

import gpc_wire as wire


def rust_layout():
    out = support.run([support.rust_binary("wire-layout")])
    if out.returncode != 0:
        raise AssertionError(f"wire-layout failed: {out.stderr}")
    return json.loads(out.stdout)


class LayoutMatchesRust(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rust = rust_layout()

    def test_every_payload_has_the_rust_type_name_size_alignment_and_fields(self):
        types = self.rust["types"]
        self.assertEqual(sorted(types), sorted(t.__name__ for t in wire.PAYLOADS))
        for t in wire.PAYLOADS:
            r = types[t.__name__]
            with self.subTest(t.__name__):
                self.assertEqual(t.type_name(), r["type_name"])
                self.assertEqual(ctypes.sizeof(t), r["size"])
                self.assertEqual(ctypes.alignment(t), r["align"])
                ours = [
                    {"name": n, "offset": getattr(t, n).offset, "size": getattr(t, n).size}
                    for n, _ in t._fields_
                ]
                self.assertEqual(ours, r["fields"])

    def test_constants_flags_and_statuses(self):
        c = self.rust["constants"]
        for name, value in c.items():
            self.assertEqual(getattr(wire, name), value, name)
        self.assertEqual(wire.STATUS_FLAGS, self.rust["status_flags"])
        self.assertEqual(wire.SOLVER_STATUS, self.rust["solver_status"])

    def test_service_names_are_built_like_the_rust_ones(self):
        n = wire.ServiceNames("lab/rig-1")
        for field, suffix in self.rust["service_suffixes"].items():
            self.assertEqual(getattr(n, field), f"lab/rig-1/{suffix}", field)


class Channels(unittest.TestCase):
    def test_the_rust_channel_rule(self):
        wire.ServiceNames(wire.DEFAULT_CHANNEL)
        wire.ServiceNames("x" * wire.MAX_CHANNEL_LEN)
        for bad in ["", "a b", "/x", "x/", "a//b", "ü", "x" * (wire.MAX_CHANNEL_LEN + 1)]:
            with self.subTest(bad=bad), self.assertRaises(ValueError):
                wire.ServiceNames(bad)


class Services(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rust = rust_layout()
        cls.node = wire.create_node("python-wire-test")

    def test_services_are_created_with_the_rust_settings(self):
        names = wire.ServiceNames(support.unique_channel("settings"))
        for t, name in [
            (wire.PlantState, names.state),
            (wire.Command, names.command),
            (wire.PlantTelemetry, names.plant_telemetry),
            (wire.ControllerTelemetry, names.controller_telemetry),
        ]:
            with self.subTest(t.__name__):
                sc = wire.latest_value_service(self.node, name, t).static_config
                self.assertEqual(sc.history_size, 0)
                self.assertEqual(sc.subscriber_max_buffer_size, 1)
                self.assertEqual(sc.subscriber_max_borrowed_samples, 1)
                self.assertTrue(sc.has_safe_overflow)
                self.assertEqual(sc.max_publishers, wire.MAX_PUBLISHERS)
                self.assertEqual(sc.max_subscribers, wire.MAX_SUBSCRIBERS)
                self.assertEqual(sc.max_nodes, wire.MAX_NODES)
                # The binding shows the stored type details only in their text form.
                payload = str(sc.message_type_details.payload)
                r = self.rust["types"][t.__name__]
                self.assertIn(f'data: "{r["type_name"]}" }}', payload)
                self.assertIn(f"size: {r['size']}, alignment: {r['align']} }}", payload)
                header = str(sc.message_type_details.user_header)
                self.assertIn('data: "()" }, size: 0, alignment: 1 }', header)
        ev = wire.event_service(self.node, names.state_event).static_config
        self.assertEqual(ev.max_notifiers, wire.MAX_NOTIFIERS)
        self.assertEqual(ev.max_listeners, wire.MAX_LISTENERS)
        self.assertEqual(ev.max_nodes, wire.MAX_NODES)

    def test_latest_value_round_trip_in_python(self):
        names = wire.ServiceNames(support.unique_channel("roundtrip"))
        sub = wire.LatestSubscriber(self.node, names.command, wire.Command)
        pub = wire.LatestPublisher(self.node, names.command, wire.Command, names.command_event)
        self.assertEqual(pub.subscriber_count(), 1)
        self.assertEqual(sub.publisher_count(), 1)
        self.assertIsNone(sub.take_latest())
        for seq in (1, 2, 3):
            c = wire.Command(seq=seq, n_knots=3, knot_spacing=0.1, estimate=math.nan)
            c.knots[2] = 0.25 * seq
            self.assertTrue(pub.send(c))
        got = sub.take_latest()  # the newest wins
        self.assertEqual((got.seq, got.n_knots, got.knots[2]), (3, 3, 0.75))
        self.assertTrue(math.isnan(got.estimate))
        self.assertIsNone(sub.take_latest())


class RustPlantOnPythonServices(unittest.TestCase):
    """plant-sim opens services the Python side created (so their settings and types match),
    Python answers its states with a constant plan, and the plant applies it."""

    def test_plant_sim_reads_python_commands_and_python_reads_its_states(self):
        plant_sim = support.rust_binary("plant-sim")
        node = wire.create_node("python-as-controller")
        names = wire.ServiceNames(support.unique_channel("plant-sim"))
        states = wire.LatestSubscriber(node, names.state, wire.PlantState)
        telemetry = wire.LatestSubscriber(node, names.plant_telemetry, wire.PlantTelemetry)
        commands = wire.LatestPublisher(node, names.command, wire.Command, names.command_event)
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "plant.json")
            proc = subprocess.Popen(
                [plant_sim, "--channel", names.channel, "--duration", "2", "--rest-angle",
                 "1.0", "--out", out],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            )
            seen, tel, seq = [], None, 0
            deadline = time.monotonic() + 120
            while proc.poll() is None and time.monotonic() < deadline:
                s = states.take_latest()
                if s is not None:
                    seen.append(s)
                    seq += 1
                    c = wire.Command(seq=seq, answers_state_seq=s.seq, plan_start=s.plant_time,
                                     knot_spacing=0.1, n_knots=21, run_id=77,
                                     estimate=math.nan, estimate_low=math.nan,
                                     estimate_high=math.nan, ess=math.nan)
                    for i in range(21):
                        c.knots[i] = 2.0
                    commands.send(c)
                t = telemetry.take_latest()
                if t is not None:
                    tel = t
                time.sleep(0.0005)
            if proc.poll() is None:
                proc.kill()
            err = proc.communicate()[1]
            self.assertEqual(proc.returncode, 0, err)
            with open(out) as f:
                report = json.load(f)
        # Python read Rust's states: consecutive fields in the right places.
        self.assertGreater(len(seen), 50, err)
        self.assertTrue(all(b.seq > a.seq for a, b in zip(seen, seen[1:])))
        self.assertTrue(all(s.run_id == seen[0].run_id != 0 for s in seen))
        self.assertEqual(seen[0].run_id, report["run_id"])
        for s in seen:
            self.assertAlmostEqual(s.plant_time, (s.seq - 1) * 0.01, places=9)
        now = wire.monotonic_ns()
        self.assertTrue(all(0 < now - s.timestamp_ns < 300e9 for s in seen))
        self.assertAlmostEqual(seen[0].angle, 1.0, places=12, msg="at rest at --rest-angle")
        # Rust read Python's commands: applied, none rejected, the plan's torque in the states.
        self.assertEqual(report["commands_rejected"], 0, report)
        self.assertGreater(report["commands_received"], len(seen) // 2, report)
        # Held states apply the plan (2.0) or, after a preemption of this test for more than the
        # 100 ms watchdog, the safe torque 0.
        held = [s for s in seen if s.command_seq > 0]
        torques = [s.torque for s in held]
        self.assertTrue(set(torques) <= {0.0, 2.0}, torques)
        self.assertGreater(torques.count(2.0), len(seen) // 2, torques)
        self.assertGreater(report["final_angle"], 1.0 + 1.0, report)
        self.assertIsNotNone(tel, "no plant telemetry")
        self.assertGreater(tel.steps, 0)
        self.assertLessEqual(tel.commands_received, report["commands_received"])


if __name__ == "__main__":
    unittest.main()
