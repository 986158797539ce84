//! Bad input on the wire and at start-up, with real processes: the test plays the peer.
//!
//! - States with NaN or infinite values and a sequence number that goes backwards, sent to a
//!   real `controller run`: rejected, counted, logged with a reason; valid states around them
//!   are still answered.
//! - Commands with an empty plan, a non-finite knot and a sequence number that goes backwards,
//!   sent to a real `plant-sim`: rejected, counted, logged; the plant keeps its rate and applies
//!   the valid commands.
//! - A service held with an incompatible payload type version: both binaries exit 2 and name
//!   the problem.
//! - A peer of another model (a CSTR's state to the drivetrain's controller, a CSTR
//!   controller's plan to the drivetrain's plant): refused at start-up, exit 2, both named.

use controller::model::{Cstr, Drivetrain};
use controller::runtime::clock::monotonic_ns;
use controller::runtime::planner::model_tag;
use controller::runtime::ports::{create_node, LatestPublisher, LatestSubscriber};
use iceoryx2::prelude::*;
use shm_types::{ControllerTelemetry, InputPlan, Measurement, ServiceNames};
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(60);

fn state(seq: u64, t: f64, angle: f64, speed: f64) -> Measurement {
    let mut s = Measurement {
        seq,
        plant_time: t,
        timestamp_ns: monotonic_ns(),
        run_id: 4242,
        model: model_tag::<Drivetrain, 2, 1>(),
        ..Measurement::default()
    };
    s.x[..2].copy_from_slice(&[angle, speed]);
    s
}

#[test]
fn the_controller_rejects_bad_states_and_keeps_answering_good_ones() {
    let test = "bad-states";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let cj = dir.join("c.json");
    let out = ["--out", cj.to_str().unwrap()];
    let mut ctrl = start_controller("controller", &channel, &out, &dir, LONG);
    let names = ServiceNames::new(&channel).unwrap();
    let node = create_node("systest-bad-states").unwrap();
    let mut states = LatestPublisher::<Measurement>::create(&node, &names.state).unwrap();
    let mut commands = LatestSubscriber::<InputPlan>::create(&node, &names.command).unwrap();
    let mut telemetry =
        LatestSubscriber::<ControllerTelemetry>::create(&node, &names.controller_telemetry)
            .unwrap();
    let mut answered = 0u64;
    let mut rejected = 0u64;
    let mut expect_answer = |states: &mut LatestPublisher<Measurement>, s: Measurement| {
        states.send(&s);
        assert!(
            wait_for(LONG, || {
                if let Some(c) = commands.take_latest() {
                    answered = c.answers_state_seq;
                }
                answered == s.seq
            }),
            "state {} was not answered: {}",
            s.seq,
            ctrl.stderr()
        );
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    expect_answer(&mut states, state(1, 0.0, half_pi, 0.0));
    let mut expect_rejection = |states: &mut LatestPublisher<Measurement>, s: Measurement| {
        let before = rejected;
        states.send(&s);
        assert!(
            wait_for(LONG, || {
                if let Some(t) = telemetry.take_latest() {
                    rejected = t.states_rejected;
                }
                rejected > before
            }),
            "state {s:?} was not rejected"
        );
    };
    expect_rejection(&mut states, state(2, 0.01, f64::NAN, 0.0));
    expect_rejection(&mut states, state(3, 0.01, half_pi, f64::INFINITY));
    expect_answer(&mut states, state(4, 0.02, half_pi, 0.01));
    // Backwards: seq 2 after the answered 4.
    expect_rejection(&mut states, state(2, 0.03, half_pi, 0.02));
    expect_answer(&mut states, state(5, 0.04, half_pi, 0.03));
    drop((states, commands, telemetry, node));

    let cs = ctrl.terminate(Duration::from_secs(30));
    assert!(cs.success(), "{cs}\n{}", ctrl.stderr());
    ctrl.assert_no_panic();
    let c = read_controller(&cj);
    let k = c.report.counters;
    assert_eq!(k.states_rejected_invalid, 2, "{c:#?}");
    assert_eq!(k.states_rejected_order, 1, "{c:#?}");
    assert_eq!(k.commands_sent, 3, "{c:#?}");
    let err = ctrl.stderr();
    for reason in [
        "state x[0] is not finite",
        "state x[1] is not finite",
        "state seq 2 is not newer than the last answered 4",
    ] {
        assert!(err.contains(reason), "no log line {reason:?} in\n{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn command(seq: u64, plan_start: f64, knots: &[f64]) -> InputPlan {
    let mut c = InputPlan {
        seq,
        answers_state_seq: 1,
        plan_start,
        knot_spacing: 0.1,
        n_knots: knots.len() as u32,
        run_id: 99,
        model: model_tag::<Drivetrain, 2, 1>(),
        ..InputPlan::default()
    };
    c.knots[..knots.len()].copy_from_slice(knots);
    c
}

#[test]
fn the_plant_rejects_bad_commands_keeps_its_rate_and_applies_good_ones() {
    let test = "bad-commands";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let pj = dir.join("p.json");
    let mut watch = PlantWatch::new(&channel, "systest-bad-commands-watch");
    let names = ServiceNames::new(&channel).unwrap();
    let node = create_node("systest-bad-commands").unwrap();
    let mut commands = LatestPublisher::<InputPlan>::create(&node, &names.command).unwrap();
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--duration",
            "6",
            "--out",
            pj.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(
        watch.until(LONG, |t| t.steps > 0),
        "no plant telemetry: {}",
        plant.stderr()
    );
    let good = [0.5; 10];
    let t = watch.last.plant_time;
    let mut send_and_wait = |c: InputPlan, accepted: u64, rejected: u64| {
        commands.send(&c);
        assert!(
            watch.until(LONG, |t| t.commands_received >= accepted
                && t.commands_rejected >= rejected),
            "command {c:?}: telemetry {:?}",
            watch.last
        );
    };
    send_and_wait(command(10, t, &good), 1, 0);
    send_and_wait(command(11, t, &[]), 1, 1);
    let mut nan = good;
    nan[3] = f64::NAN;
    send_and_wait(command(12, t, &nan), 1, 2);
    // Backwards: seq 5 after the held 10.
    send_and_wait(command(5, t, &good), 1, 3);
    send_and_wait(command(13, t, &good), 2, 3);
    let ps = plant.wait(LONG);
    assert!(ps.success(), "{ps}\n{}", plant.stderr());
    plant.assert_no_panic();
    let p = read_plant(&pj);
    assert_eq!(p.steps, 6000, "{p:#?}");
    assert_eq!(p.commands_received, 2, "{p:#?}");
    assert_eq!(p.rejected_invalid, 2, "{p:#?}");
    assert_eq!(p.rejected_not_newer, 1, "{p:#?}");
    let err = plant.stderr();
    for reason in [
        "invalid command",
        "command seq 5 is not newer than the held seq 10",
    ] {
        assert!(err.contains(reason), "no log line {reason:?} in\n{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The state payload as an older build would have declared it.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[repr(C)]
#[type_name("gpc_mpc::PlantState.v0")]
struct OldPlantState {
    seq: u64,
    angle: f64,
}

#[test]
fn a_service_held_by_an_incompatible_type_version_is_a_start_up_error() {
    let test = "incompatible";
    let channel = unique_channel(test);
    let names = ServiceNames::new(&channel).unwrap();
    let node = create_node("systest-incompatible").unwrap();
    let service = node
        .service_builder(&ServiceName::new(&names.state.name).unwrap())
        .publish_subscribe::<OldPlantState>()
        .create()
        .unwrap();
    let _old_publisher = service.publisher_builder().create().unwrap();
    for (program, args) in [
        (
            "plant-sim",
            vec!["--channel", channel.as_str(), "--duration", "1"],
        ),
        ("controller", vec!["run", "--channel", channel.as_str()]),
    ] {
        let (s, err) = run_to_end(&bin(program), &args, LONG);
        assert_eq!(s.code(), Some(2), "{program}: {s}\n{err}");
        assert!(
            err.contains("another payload type version"),
            "{program} does not name the problem:\n{err}"
        );
        assert!(!err.contains("panicked"), "{program}:\n{err}");
    }
}

/// A CSTR plant's state reaches the drivetrain's controller: it exits 2 at once, naming both
/// models, and sends nothing.
#[test]
fn the_controller_refuses_a_plant_of_another_model() {
    let test = "other-model-plant";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let mut ctrl = start_controller("controller", &channel, &[], &dir, LONG);
    let names = ServiceNames::new(&channel).unwrap();
    let node = create_node("systest-other-model-plant").unwrap();
    let mut states = LatestPublisher::<Measurement>::create(&node, &names.state).unwrap();
    let mut commands = LatestSubscriber::<InputPlan>::create(&node, &names.command).unwrap();
    let mut s = Measurement {
        seq: 1,
        timestamp_ns: monotonic_ns(),
        run_id: 7,
        model: model_tag::<Cstr, 4, 2>(),
        ..Measurement::default()
    };
    s.x[..4].copy_from_slice(&[0.8, 0.5, 134.14, 130.0]);
    states.send(&s);
    assert!(
        wait_for(LONG, || ctrl.exited().is_some()),
        "the controller kept running"
    );
    let status = ctrl.wait(LONG);
    assert_eq!(status.code(), Some(2), "{status}\n{}", ctrl.stderr());
    let err = ctrl.stderr();
    assert!(
        err.contains("\"cstr\" (4 states, 2 inputs)")
            && err.contains("\"drivetrain\" (2 states, 1 inputs)"),
        "{err}"
    );
    assert!(commands.take_latest().is_none(), "a command went out");
    ctrl.assert_no_panic();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A CSTR controller's plan reaches the drivetrain's plant-sim before any plan of its own
/// model: it exits 2, naming both models.
#[test]
fn the_plant_refuses_a_controller_of_another_model() {
    let test = "other-model-controller";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let mut watch = PlantWatch::new(&channel, "systest-other-model-watch");
    let names = ServiceNames::new(&channel).unwrap();
    let node = create_node("systest-other-model-controller").unwrap();
    let mut commands = LatestPublisher::<InputPlan>::create(&node, &names.command).unwrap();
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &["--channel", &channel, "--duration", "30"],
        &dir,
    );
    assert!(
        watch.until(LONG, |t| t.steps > 0),
        "no plant telemetry: {}",
        plant.stderr()
    );
    let mut c = command(1, watch.last.plant_time, &[5.0, -100.0, 5.0, -100.0]);
    c.model = model_tag::<Cstr, 4, 2>();
    c.n_knots = 2;
    commands.send(&c);
    let status = plant.wait(LONG);
    assert_eq!(status.code(), Some(2), "{status}\n{}", plant.stderr());
    let err = plant.stderr();
    assert!(
        err.contains("\"cstr\"") && err.contains("\"drivetrain\""),
        "{err}"
    );
    plant.assert_no_panic();
    let _ = std::fs::remove_dir_all(&dir);
}
