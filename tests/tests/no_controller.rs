//! A plant with no controller on its channel (a typo in `--channel`, a controller that did not
//! start) says so: one warning in words on stderr a second after its first state, and
//! `no_command_s` in `plant.json` says how long it held its safe input without any command.

use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(120);

const WARNING: &str = "no controller has answered on channel";

/// plant-sim for 2 s of plant time on `channel`, its report to `out`.
fn two_second_plant(channel: &str, out: &std::path::Path, dir: &std::path::Path) -> Proc {
    let args = [
        "--channel",
        channel,
        "--duration",
        "2",
        "--out",
        path_str(out),
    ];
    Proc::spawn("plant", &bin("plant-sim"), &args, dir)
}

#[test]
fn a_plant_alone_on_its_channel_warns_once_and_reports_the_time_without_commands() {
    let test = "plant-alone";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let out = dir.join("plant.json");
    let mut plant = two_second_plant(&channel, &out, &dir);
    let s = plant.wait(LONG);
    let err = plant.stderr();
    assert!(s.success(), "{s}\n{err}");
    assert_eq!(err.matches(WARNING).count(), 1, "{err}");
    assert!(
        err.contains(&format!("{channel:?}")) && err.contains("safe input"),
        "{err}"
    );
    let r = read_plant(&out);
    assert_eq!(r.commands_received, 0, "{r:#?}");
    assert!(
        (1.9..2.6).contains(&r.no_command_s),
        "no_command_s {} for a 2 s run alone",
        r.no_command_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_plant_with_a_controller_does_not_warn() {
    let test = "plant-answered";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let out = dir.join("plant.json");
    let mut ctrl = start_controller("controller", &channel, &[], &dir, LONG);
    let mut plant = two_second_plant(&channel, &out, &dir);
    let s = plant.wait(LONG);
    let err = plant.stderr();
    assert!(s.success(), "{s}\n{err}");
    let c = ctrl.terminate(LONG);
    assert!(c.success(), "{c}\n{}", ctrl.stderr());
    assert!(!err.contains(WARNING), "{err}");
    let r = read_plant(&out);
    assert!(r.commands_received > 0, "{r:#?}");
    assert!(
        r.no_command_s < 0.5,
        "no_command_s {} with a controller waiting",
        r.no_command_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}
