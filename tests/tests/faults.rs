//! Faults with real processes: a killed controller, a killed plant, both killed, a slow
//! controller.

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
    let mut ctrl = start_controller("controller", &channel, &[], &dir, LONG);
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
    let p = read_plant(&pj);
    // The plant kept its rate through the outage: every step ran.
    assert_eq!(p.steps, 12_000);
    assert!(p.watchdog_events >= 1);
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
    let out = ["--out", cj.to_str().unwrap()];
    let mut ctrl = start_controller("controller", &channel, &out, &dir, LONG);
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
    let p = read_plant(&pj);
    let c = read_controller(&cj);
    // The new plant's 301 states were answered (latest-value semantics may drop the odd one).
    assert!(p.commands_received >= 240, "{p:#?}");
    assert_eq!(p.commands_rejected, 0, "{p:#?}");
    assert!(c.report.counters.plant_restarts >= 1, "{c:#?}");
    assert!(c.report.state_timeouts >= 1, "{c:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGKILL both processes mid-run, leaving their shared memory behind: a new pair on the same
/// channel starts (the stale resources are cleaned up at node creation) and closes the loop.
#[test]
fn after_both_are_killed_a_new_pair_starts_despite_stale_shared_memory() {
    let test = "kill-both";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let plant_args = |duration: &'static str, out: &str| {
        [
            "--channel",
            channel.as_str(),
            "--duration",
            duration,
            "--seed",
            "11",
            "--out",
            out,
        ]
        .map(String::from)
    };
    let mut ctrl = start_controller("controller1", &channel, &[], &dir, LONG);
    let a1 = plant_args("60", "/dev/null");
    let a1: Vec<&str> = a1.iter().map(String::as_str).collect();
    let mut plant = Proc::spawn("plant1", &bin("plant-sim"), &a1, &dir);
    {
        let mut watch = PlantWatch::new(&channel, "systest-kill-both");
        assert!(
            watch.until(LONG, |t| t.commands_received >= 100),
            "loop never closed: {}",
            plant.stderr()
        );
    }
    plant.signal(libc::SIGKILL);
    ctrl.signal(libc::SIGKILL);
    assert!(!plant.wait(LONG).success());
    assert!(!ctrl.wait(LONG).success());

    let cj = dir.join("c2.json");
    let out = ["--out", cj.to_str().unwrap()];
    let mut ctrl2 = start_controller("controller2", &channel, &out, &dir, LONG);
    let pj = dir.join("p2.json");
    let a2 = plant_args("3", pj.to_str().unwrap());
    let a2: Vec<&str> = a2.iter().map(String::as_str).collect();
    let mut plant2 = Proc::spawn("plant2", &bin("plant-sim"), &a2, &dir);
    let ps = plant2.wait(LONG);
    assert!(ps.success(), "plant2: {ps}\n{}", plant2.stderr());
    let cs = ctrl2.terminate(Duration::from_secs(30));
    assert!(cs.success(), "controller2: {cs}\n{}", ctrl2.stderr());
    plant2.assert_no_panic();
    ctrl2.assert_no_panic();
    let p = read_plant(&pj);
    assert_eq!(p.steps, 3000, "{p:#?}");
    assert!(p.commands_received >= 240, "{p:#?}");
    assert_eq!(p.watchdog_events, 0, "{p:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A controller that holds every command 15 ms, longer than the 10 ms state period: the plant
/// never blocks (every step runs), counts the late commands, and always holds the newest one
/// (the held command never goes back); the controller counts the states it skipped.
#[test]
fn a_slow_controller_never_blocks_the_plant_and_the_newest_command_wins() {
    let test = "slow-controller";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (cj, pj, pcsv) = (dir.join("c.json"), dir.join("p.json"), dir.join("p.csv"));
    let extra = ["--artificial-delay-ms", "15", "--out", cj.to_str().unwrap()];
    let mut ctrl = start_controller("controller", &channel, &extra, &dir, LONG);
    let plant_started = std::time::Instant::now();
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--duration",
            "3",
            "--rest-angle",
            "1.5707963267948966",
            "--out",
            pj.to_str().unwrap(),
            "--record",
            pcsv.to_str().unwrap(),
        ],
        &dir,
    );
    let ps = plant.wait(LONG);
    // The plant's wall time, not its 3 s of plant time: on a loaded host its steps overrun.
    let plant_wall = plant_started.elapsed();
    assert!(ps.success(), "plant: {ps}\n{}", plant.stderr());
    let cs = ctrl.terminate(Duration::from_secs(30));
    assert!(cs.success(), "controller: {cs}\n{}", ctrl.stderr());
    plant.assert_no_panic();
    ctrl.assert_no_panic();
    let p = read_plant(&pj);
    let c = read_controller(&cj);
    assert_eq!(p.steps, 3000, "the plant blocked: {p:#?}");
    let received = p.commands_received;
    // At most one command per 15 ms of the plant's wall time, at least a few dozen in 3 s.
    let most = (plant_wall.as_secs_f64() / 0.015).ceil() as u64 + 1;
    assert!(
        (30..=most).contains(&received),
        "{received} commands in {plant_wall:?}: {p:#?}"
    );
    // Every command answers a state older than the newest one published: held 15 ms against a
    // 10 ms state period, a command can reach the plant before the next state only where the
    // plant fell 5 ms behind, and that skips periods, which the plant counts as overruns.
    assert!(received - p.late_commands <= 2 + p.overruns, "{p:#?}");
    assert_eq!(p.commands_rejected, 0, "{p:#?}");
    assert_eq!(p.watchdog_events, 0, "{p:#?}");
    assert!(c.report.messages.states_missed >= 50, "{c:#?}");
    let rows: Vec<PlantRecord> = read_rows(&pcsv);
    let held: Vec<u64> = rows.iter().map(|r| r.command_seq).collect();
    assert_eq!(
        controller::runtime::soak::held_command_regressions(held.iter().copied()),
        0
    );
    assert!(held.last().copied().unwrap_or(0) >= received, "{held:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
