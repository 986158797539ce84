//! Faults with real processes (issue 5, first case): the controller is killed mid-run.

use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(120);

/// SIGKILL the controller mid-run: the plant keeps running, bridges with the last plan, then
/// applies the safe torque and counts a watchdog event; a restarted controller (same channel,
/// the dead node's resources cleaned up at its start-up) closes the loop again.
#[test]
fn a_killed_controller_trips_the_watchdog_and_a_restarted_one_takes_over() {
    let test = "kill-controller";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let pj = dir.join("p.json");
    let ctrl_args = ["run", "--channel", channel.as_str()];
    let mut ctrl = Proc::spawn("controller", &bin("controller"), &ctrl_args, &dir);
    assert!(wait_for_controller(&channel, LONG), "{}", ctrl.stderr());
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--duration",
            "12",
            "--rest-angle",
            "1.5707963267948966",
            "--out",
            pj.to_str().unwrap(),
        ],
        &dir,
    );
    let mut watch = PlantWatch::new(&channel, "systest-faults");
    assert!(
        watch.until(LONG, |t| t.commands_received >= 100),
        "loop never closed"
    );
    ctrl.signal(libc::SIGKILL);
    let killed = ctrl.wait(LONG);
    assert!(!killed.success());
    assert!(
        watch.until(LONG, |t| t.watchdog_events >= 1),
        "no watchdog after the kill"
    );
    let (received_at_trip, time_at_trip) = (watch.last.commands_received, watch.last.plant_time);

    let mut ctrl2 = Proc::spawn("controller2", &bin("controller"), &ctrl_args, &dir);
    assert!(
        watch.until(LONG, |t| t.commands_received >= received_at_trip + 100),
        "a restarted controller never closed the loop again: {:?}\n{}",
        watch.last,
        ctrl2.stderr()
    );
    assert!(watch.last.plant_time > time_at_trip);
    let ps = plant.wait(LONG);
    assert!(ps.success(), "plant: {ps}\n{}", plant.stderr());
    let cs = ctrl2.terminate(Duration::from_secs(30));
    assert!(cs.success(), "controller2: {cs}\n{}", ctrl2.stderr());
    plant.assert_no_panic();
    ctrl2.assert_no_panic();
    let p = read_json(&pj);
    // The plant kept its rate through the outage: every step ran.
    assert_eq!(u(&p, &["steps"]), 12_000);
    assert!(u(&p, &["watchdog_events"]) >= 1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGKILL the plant mid-run: the controller notices the silence (a state timeout), keeps
/// serving, and answers a new plant on the same channel (a new plant run: its clock restarts)
/// without a restart of its own.
#[test]
fn a_killed_plant_is_noticed_and_a_new_plant_is_served_without_a_controller_restart() {
    let test = "kill-plant";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (cj, pj) = (dir.join("c.json"), dir.join("p2.json"));
    let mut ctrl = Proc::spawn(
        "controller",
        &bin("controller"),
        &["run", "--channel", &channel, "--out", cj.to_str().unwrap()],
        &dir,
    );
    assert!(wait_for_controller(&channel, LONG), "{}", ctrl.stderr());
    let plant_args = |duration: &'static str, out: Option<&str>| {
        let mut a = vec![
            "--channel",
            channel.as_str(),
            "--duration",
            duration,
            "--seed",
            "5",
        ];
        if let Some(o) = out {
            a.extend(["--out", o]);
        }
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let args1 = plant_args("60", None);
    let args1: Vec<&str> = args1.iter().map(String::as_str).collect();
    let mut plant1 = Proc::spawn("plant1", &bin("plant-sim"), &args1, &dir);
    let mut watch = PlantWatch::new(&channel, "systest-faults-plant");
    let closed = watch.until(LONG, |t| t.commands_received >= 100);
    assert!(closed, "loop never closed: {}", plant1.stderr());
    plant1.signal(libc::SIGKILL);
    assert!(!plant1.wait(LONG).success());
    drop(watch);
    // Longer than the controller's 500 ms state timeout.
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        ctrl.exited().is_none(),
        "the controller died with the plant"
    );

    let out2 = pj.to_str().unwrap().to_string();
    let args2 = plant_args("3", Some(&out2));
    let args2: Vec<&str> = args2.iter().map(String::as_str).collect();
    let mut plant2 = Proc::spawn("plant2", &bin("plant-sim"), &args2, &dir);
    let ps = plant2.wait(LONG);
    assert!(ps.success(), "plant2: {ps}\n{}", plant2.stderr());
    let cs = ctrl.terminate(Duration::from_secs(30));
    assert!(cs.success(), "controller: {cs}\n{}", ctrl.stderr());
    ctrl.assert_no_panic();
    plant2.assert_no_panic();
    let p = read_json(&pj);
    let c = read_json(&cj);
    // The new plant's 301 states were answered (latest-value semantics may drop the odd one).
    assert!(u(&p, &["commands_received"]) >= 240, "{p:#}");
    assert_eq!(u(&p, &["commands_rejected"]), 0, "{p:#}");
    assert!(u(&c, &["counters", "plant_restarts"]) >= 1, "{c:#}");
    assert!(u(&c, &["state_timeouts"]) >= 1, "{c:#}");
    let _ = std::fs::remove_dir_all(&dir);
}
