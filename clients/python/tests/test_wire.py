"""The Python wire against the Rust one: layouts, type names, constants, service settings, model
tags and validation (mirrored from the tests of shm-types), and a real Rust plant-sim on
services the Python side created."""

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
        self.assertEqual(sorted(types), sorted(t.__name__ for t in wire.STRUCTURES))
        for t in wire.STRUCTURES:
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


class ModelTags(unittest.TestCase):
    """As shm-types' model_tags_name_their_model_and_refuse_what_the_wire_cannot_carry."""

    def test_fnv1a_has_the_published_values(self):
        # FNV-1a 64 of the empty string is its offset basis; of "a" the published value.
        self.assertEqual(wire.fnv1a(b""), 0xCBF29CE484222325)
        self.assertEqual(wire.fnv1a(b"a"), 0xAF63DC4C8601EC8C)
        self.assertEqual(wire.fnv1a(b"foobar"), 0x85944171F73967E8)
        self.assertEqual(wire.fnv1a("cstr"), wire.fnv1a(b"cstr"))

    def test_tags_of_the_known_models(self):
        cstr, drivetrain = wire.CSTR_TAG, wire.DRIVETRAIN_TAG
        self.assertEqual(cstr.model_name(), "cstr")
        self.assertEqual(str(cstr), '"cstr" (4 states, 2 inputs)')
        self.assertEqual((drivetrain.n_states, drivetrain.n_inputs), (2, 1))
        self.assertEqual(drivetrain.id, wire.fnv1a(b"drivetrain"))
        self.assertEqual(bytes(drivetrain.name), b"drivetrain" + b"\0" * 14)
        self.assertTrue(cstr.is_valid() and drivetrain.is_valid())
        self.assertTrue(cstr.matches(cstr) and not cstr.matches(drivetrain))
        self.assertEqual(wire.state_names(cstr), ["C_a", "C_b", "T_R", "T_K"])
        self.assertEqual(wire.input_names(cstr), ["F", "Q_dot"])
        self.assertEqual(wire.state_names(drivetrain), ["angle", "speed"])
        other = wire.model_tag("mass_spring", 3, 1)
        self.assertIsNone(wire.known_model(other))
        self.assertEqual(wire.state_names(other), ["x0", "x1", "x2"])
        self.assertEqual(wire.input_names(other), ["u0"])
        # A known name with other dimensions is not the known model.
        self.assertIsNone(wire.known_model(wire.model_tag("cstr", 3, 2)))

    def test_what_the_wire_cannot_carry_is_refused(self):
        for name, ns, ni in [("", 2, 1), ("x" * (wire.MAX_MODEL_NAME + 1), 2, 1),
                             ("m", wire.MAX_STATES + 1, 1), ("m", 0, 1), ("m", 2, 0),
                             ("m", 2, wire.MAX_INPUTS + 1)]:
            with self.subTest(name=name, ns=ns, ni=ni), self.assertRaises(ValueError):
                wire.model_tag(name, ns, ni)
        self.assertTrue(wire.model_tag("x" * wire.MAX_MODEL_NAME, 2, 1).is_valid())
        # A tag whose identity is not its name's (a corrupted or hand-made one) is invalid.
        forged = wire.model_tag("cstr", 4, 2)
        forged.name[0] = ord("x")
        self.assertFalse(forged.is_valid())
        self.assertFalse(wire.ModelTag().is_valid())
        self.assertEqual(wire.ModelTag().model_name(), "")
        bad_utf8 = wire.ModelTag(n_states=1, n_inputs=1)
        bad_utf8.name[0] = 0xFF
        self.assertEqual(bad_utf8.model_name(), "?")


def good_command():
    """shm-types' good_command: a CSTR plan of 21 knots of 1.0."""
    c = wire.InputPlan(seq=1, answers_state_seq=1, plan_start=0.5, knot_spacing=0.1,
                       n_knots=21, model=wire.CSTR_TAG)
    for i in range(42):
        c.knots[i] = 1.0
    return c


class Validation(unittest.TestCase):
    """As shm-types' state_validation, command_validation and plan_accessors."""

    def test_measurement_validation(self):
        s = wire.Measurement(seq=3, model=wire.CSTR_TAG)
        s.x[:4] = [0.8, 0.5, 134.14, 130.0]
        self.assertIsNone(s.rejection())
        self.assertEqual(s.state(), [0.8, 0.5, 134.14, 130.0])
        self.assertEqual(len(s.inputs()), 2)
        s.x[6] = math.nan  # entries past the model's count are not looked at
        self.assertIsNone(s.rejection())
        s.x[2] = math.nan
        self.assertEqual(s.rejection(), "state x[2] is not finite")
        s.x[2] = 0.0
        s.u[1] = math.inf
        self.assertEqual(s.rejection(), "state's applied input u[1] is not finite")
        s.u[1] = 0.0
        s.plant_time = math.nan
        self.assertEqual(s.rejection(), "state field plant_time is not finite")
        s.plant_time = 0.0
        s.model.n_states = 9
        self.assertEqual(s.rejection(), "state's model tag is invalid")
        self.assertEqual(s.state(), [])
        s.model = wire.CSTR_TAG
        s.seq = 0
        self.assertEqual(s.rejection(), "state sequence number 0")

    def test_command_validation_in_the_rust_order(self):
        self.assertIsNone(good_command().rejection())
        cases = [
            (lambda c: setattr(c, "seq", 0), "command sequence number 0"),
            (lambda c: setattr(c.model, "n_inputs", 0), "command's model tag is invalid"),
            (lambda c: setattr(c.model, "id", c.model.id ^ 1), "command's model tag is invalid"),
            (lambda c: setattr(c, "n_knots", 0), "n_knots = 0 outside 2..=64"),
            (lambda c: setattr(c, "n_knots", 1), "n_knots = 1 outside 2..=64"),
            (lambda c: setattr(c, "n_knots", 65), "n_knots = 65 outside 2..=64"),
            (lambda c: setattr(c, "knot_spacing", 0.0), "knot_spacing is not a finite positive"),
            (lambda c: setattr(c, "knot_spacing", math.nan), "knot_spacing is not a finite"),
            (lambda c: setattr(c, "plan_start", -math.inf), "plan_start is not finite"),
            (lambda c: c.knots.__setitem__(41, math.nan), "knot value 41 is not finite"),
            (lambda c: setattr(c, "solver_status", 99), "unknown solver_status 99"),
            # The order: a bad tag is named before a bad knot count, a bad count before the
            # knots.
            (lambda c: (setattr(c.model, "n_states", 0), setattr(c, "n_knots", 1)),
             "command's model tag is invalid"),
            (lambda c: (setattr(c, "n_knots", 65), c.knots.__setitem__(0, math.nan)),
             "n_knots = 65"),
        ]
        for change, why in cases:
            with self.subTest(why=why):
                c = good_command()
                change(c)
                self.assertIn(why, c.rejection() or "")
        # Values beyond n_knots * n_inputs are ignored.
        c = good_command()
        c.knots[42] = math.nan
        self.assertIsNone(c.rejection())
        c.n_knots = wire.MAX_KNOTS
        for i in range(wire.MAX_PLAN_VALUES):
            c.knots[i] = 0.0
        self.assertIsNone(c.rejection())
        # The drivetrain's plan of one input: knot k is knots[k].
        d = wire.InputPlan(seq=1, plan_start=0.0, knot_spacing=0.1, model=wire.DRIVETRAIN_TAG)
        d.set_plan([(1.0,), (2.0,), (3.0,)])
        d.knots[3] = math.nan
        self.assertIsNone(d.rejection())
        d.knots[2] = math.nan
        self.assertEqual(d.rejection(), "knot value 2 is not finite")

    def test_plan_accessors_are_knot_major(self):
        c = good_command()
        c.knots[2 * 3 + 1] = 7.0
        self.assertEqual(len(c.plan()), 42)
        self.assertEqual(c.knot(3), [1.0, 7.0])
        self.assertEqual(c.knot(21), [])
        self.assertEqual(c.input_knots(1)[3], 7.0)
        self.assertEqual(c.input_knots(0), [1.0] * 21)
        self.assertEqual(c.input_knots(2), [])
        self.assertAlmostEqual(c.plan_end(), 2.5, places=12)
        c.set_plan([(10.0 * k, -float(k)) for k in range(5)])
        self.assertEqual(c.n_knots, 5)
        self.assertEqual(c.plan()[:6], [0.0, -0.0, 10.0, -1.0, 20.0, -2.0])
        with self.assertRaises(ValueError):
            c.set_plan([(1.0,), (2.0,)])  # one value per knot for a two-input model
        c.n_knots = 1000
        self.assertEqual(c.plan(), [])
        self.assertEqual(c.knot(0), [])

    def test_flags_are_single_distinct_bits_and_print_as_rust(self):
        bits = list(wire.STATUS_FLAGS.values())
        self.assertTrue(all(b and b & (b - 1) == 0 for b in bits))
        self.assertEqual(len(set(bits)), len(bits))
        self.assertEqual(wire.flag_names(wire.WATCHDOG | wire.PLAN_EXHAUSTED),
                         "watchdog|plan_exhausted")
        self.assertEqual(wire.flag_names(wire.INPUT_CLIPPED), "input_clipped")
        self.assertEqual(wire.flag_names(0), "-")
        self.assertFalse(hasattr(wire, "TORQUE_CLIPPED"))


class Services(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rust = rust_layout()
        cls.node = wire.create_node("python-wire-test")

    def test_services_are_created_with_the_rust_settings(self):
        names = wire.ServiceNames(support.unique_channel("settings"))
        for t, name in [
            (wire.Measurement, names.state),
            (wire.InputPlan, names.command),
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
        sub = wire.LatestSubscriber(self.node, names.command, wire.InputPlan)
        pub = wire.LatestPublisher(self.node, names.command, wire.InputPlan, names.command_event)
        self.assertEqual(pub.subscriber_count(), 1)
        self.assertEqual(sub.publisher_count(), 1)
        self.assertIsNone(sub.take_latest())
        for seq in (1, 2, 3):
            c = wire.InputPlan(seq=seq, knot_spacing=0.1, estimate=math.nan, model=wire.CSTR_TAG)
            c.set_plan([(1.0, -1.0), (2.0, -2.0), (0.25 * seq, -0.5 * seq)])
            self.assertTrue(pub.send(c))
        got = sub.take_latest()  # the newest wins
        self.assertEqual((got.seq, got.n_knots, got.knot(2)), (3, 3, [0.75, -1.5]))
        self.assertTrue(got.model.matches(wire.CSTR_TAG))
        self.assertEqual(got.model.model_name(), "cstr")
        self.assertIsNone(got.rejection())
        self.assertTrue(math.isnan(got.estimate))
        self.assertIsNone(sub.take_latest())


class RustPlantOnPythonServices(unittest.TestCase):
    """plant-sim opens services the Python side created (so their settings and types match),
    Python answers its states with a constant plan, and the plant applies it."""

    def test_plant_sim_reads_python_commands_and_python_reads_its_states(self):
        plant_sim = support.rust_binary("plant-sim")
        node = wire.create_node("python-as-controller")
        names = wire.ServiceNames(support.unique_channel("plant-sim"))
        states = wire.LatestSubscriber(node, names.state, wire.Measurement)
        telemetry = wire.LatestSubscriber(node, names.plant_telemetry, wire.PlantTelemetry)
        commands = wire.LatestPublisher(node, names.command, wire.InputPlan,
                                        names.command_event)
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
                    c = wire.InputPlan(seq=seq, answers_state_seq=s.seq,
                                       plan_start=s.plant_time, knot_spacing=0.1, run_id=77,
                                       estimate=math.nan, estimate_low=math.nan,
                                       estimate_high=math.nan, ess=math.nan,
                                       model=wire.DRIVETRAIN_TAG)
                    c.set_plan([(2.0,)] * 21)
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
        self.assertTrue(all(s.rejection() is None for s in seen))
        self.assertTrue(all(s.model.matches(wire.DRIVETRAIN_TAG) for s in seen))
        self.assertEqual(seen[0].run_id, report["run_id"])
        for s in seen:
            self.assertAlmostEqual(s.plant_time, (s.seq - 1) * 0.01, places=9)
        now = wire.monotonic_ns()
        self.assertTrue(all(0 < now - s.timestamp_ns < 300e9 for s in seen))
        self.assertAlmostEqual(seen[0].x[0], 1.0, places=12, msg="at rest at --rest-angle")
        self.assertEqual(list(seen[0].x[2:]) + list(seen[0].u[1:]), [0.0] * 9)
        # Rust read Python's commands: applied, none rejected, the plan's torque in the states.
        self.assertEqual(report["commands_rejected"], 0, report)
        self.assertGreater(report["commands_received"], len(seen) // 2, report)
        # Held states apply the plan (2.0) or, after a preemption of this test for more than the
        # 100 ms watchdog, the safe torque 0.
        held = [s for s in seen if s.command_seq > 0]
        torques = [s.u[0] for s in held]
        self.assertTrue(set(torques) <= {0.0, 2.0}, torques)
        self.assertGreater(torques.count(2.0), len(seen) // 2, torques)
        self.assertGreater(report["final_angle"], 1.0 + 1.0, report)
        self.assertIsNotNone(tel, "no plant telemetry")
        self.assertGreater(tel.steps, 0)
        self.assertLessEqual(tel.commands_received, report["commands_received"])

    def test_plant_sim_refuses_a_controller_of_another_model(self):
        """A CSTR plan on a drivetrain plant-sim's channel: plant-sim exits 2 at start-up,
        naming both models."""
        plant_sim = support.rust_binary("plant-sim")
        node = wire.create_node("python-as-cstr-controller")
        names = wire.ServiceNames(support.unique_channel("plant-sim-model"))
        states = wire.LatestSubscriber(node, names.state, wire.Measurement)
        commands = wire.LatestPublisher(node, names.command, wire.InputPlan,
                                        names.command_event)
        proc = subprocess.Popen(
            [plant_sim, "--channel", names.channel, "--duration", "5"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
        seq = 0
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            s = states.take_latest()
            if s is not None:
                seq += 1
                c = wire.InputPlan(seq=seq, answers_state_seq=s.seq, plan_start=s.plant_time,
                                   knot_spacing=0.005, run_id=78, model=wire.CSTR_TAG)
                c.set_plan([(18.83, -4495.7)] * 21)
                commands.send(c)
            time.sleep(0.0005)
        if proc.poll() is None:
            proc.kill()
        err = proc.communicate()[1]
        self.assertGreater(seq, 0, err)
        self.assertEqual(proc.returncode, 2, err)
        self.assertIn("cstr", err)
        self.assertIn("drivetrain", err)


if __name__ == "__main__":
    unittest.main()
