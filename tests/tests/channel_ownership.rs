//! One plant and one controller per channel: a second plant-sim or `controller run` on a live
//! channel refuses to start (exit 2, naming the channel and the live process) and the running
//! pair goes on undisturbed; launchers refuse a taken channel too; two demos on their default
//! channels never meet. (A dead owner's channel is taken over: see `faults.rs`.)

use controller::runtime::demo::DemoReport;
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(120);

#[test]
fn a_second_plant_and_a_second_controller_on_a_live_channel_exit_2_and_the_pair_runs_on() {
    let test = "second-owner";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (cj, pj) = (dir.join("c.json"), dir.join("p.json"));
    let mut ctrl = start_controller(
        "controller",
        &channel,
        &["--out", cj.to_str().unwrap()],
        &dir,
        LONG,
    );
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--duration",
            "6",
            "--rest-angle",
            "1.5707963267948966",
            "--out",
            pj.to_str().unwrap(),
        ],
        &dir,
    );
    let mut watch = PlantWatch::new(&channel, "systest-second-owner");
    assert!(
        watch.until(LONG, |t| t.commands_received >= 50),
        "loop never closed: {}",
        plant.stderr()
    );

    let p2 = dir.join("p2.json");
    let (s, err) = run_to_end(
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--duration",
            "2",
            "--out",
            p2.to_str().unwrap(),
        ],
        LONG,
    );
    assert_eq!(s.code(), Some(2), "second plant: {s}\n{err}");
    assert!(err.contains(&format!("channel {channel:?}")), "{err}");
    assert!(err.contains(&format!("process {}", plant.pid())), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!p2.exists(), "the refused plant wrote an output");

    let (s, err) = run_to_end(&bin("controller"), &["run", "--channel", &channel], LONG);
    assert_eq!(s.code(), Some(2), "second controller: {s}\n{err}");
    assert!(err.contains(&format!("channel {channel:?}")), "{err}");
    assert!(err.contains(&format!("process {}", ctrl.pid())), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    // A launcher is refused too, before it starts anything.
    let d = dir.join("demo.json");
    let (s, err) = run_to_end(
        &bin("controller"),
        &[
            "demo",
            "--channel",
            &channel,
            "--duration",
            "2",
            "--out",
            d.to_str().unwrap(),
        ],
        LONG,
    );
    assert_eq!(s.code(), Some(2), "demo: {s}\n{err}");
    assert!(err.contains(&format!("process {}", plant.pid())), "{err}");

    // The first pair ran to the end undisturbed.
    let ps = plant.wait(LONG);
    assert!(ps.success(), "plant: {ps}\n{}", plant.stderr());
    let cs = ctrl.terminate(Duration::from_secs(30));
    assert!(cs.success(), "controller: {cs}\n{}", ctrl.stderr());
    plant.assert_no_panic();
    ctrl.assert_no_panic();
    let p = read_plant(&pj);
    let c = read_controller(&cj);
    assert_eq!(p.steps, 6000, "{p:#?}");
    assert_eq!(p.commands_rejected, 0, "{p:#?}");
    assert!(p.commands_received >= 480, "{p:#?}");
    assert_eq!(c.report.counters.plant_restarts, 0, "{c:#?}");
    assert_eq!(c.report.messages.states_rejected, 0, "{c:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two demos started at once without `--channel`: each on a channel of its own, both close
/// their loop.
#[test]
fn two_demos_at_once_on_their_default_channels_both_succeed() {
    let test = "two-demos";
    let dir = scratch_dir(test);
    let outs = [dir.join("a.json"), dir.join("b.json")];
    let mut demos: Vec<Proc> = outs
        .iter()
        .enumerate()
        .map(|(i, out)| {
            Proc::spawn_own_group(
                &format!("demo{i}"),
                &bin("controller"),
                &["demo", "--duration", "3", "--out", out.to_str().unwrap()],
                &dir,
            )
        })
        .collect();
    for d in &mut demos {
        let s = d.wait(LONG);
        assert!(s.success(), "{}: {s}\n{}", d.name, d.stderr());
        d.assert_no_panic();
        let own = format!("channel \"demo-{}\"", d.pid());
        assert!(d.stdout().contains(&own), "{}", d.stdout());
    }
    for out in &outs {
        let r: DemoReport = read(out);
        assert_eq!(r.messages.states_published, 301, "{r:#?}");
        assert!(r.messages.commands_applied >= 240, "{r:#?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
