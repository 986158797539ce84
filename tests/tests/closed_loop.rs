//! Closed loops of the real processes: plant-sim and `controller run` over iceoryx2, and the
//! `controller demo` launcher. Each test has its own channel, so they can run side by side.
//!
//! Nothing here asserts a wall-clock maximum: every wait is on a condition with a generous
//! timeout, and timing figures are only checked for being present and finite.

use controller::runtime::demo::DemoReport;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::path::PathBuf;
use std::time::Duration;
use system_tests::*;

/// The two-process loop must do what the same controller does in-process, without IPC, at the
/// same sampling instants (`controller::mpc::closed_loop`, an exact 100 Hz loop with no delay):
/// the recorded angle stays within this of the in-process one at every published state. A
/// command that arrives within the plant's 1 ms step makes the two identical (measured: 0 to
/// 5e-6 rad); the margin covers a late command or a dropped state on a shared machine, while a
/// wrong plan time, spacing or knot would be off by far more.
const AGREEMENT: f64 = 0.01;
/// Tracking of the demo at the nominal rest angle (the in-process loop: rms 0.10 rad).
const TRACKING_BOUND: f64 = 0.3;

const LONG: Duration = Duration::from_secs(120);
const STOP: Duration = Duration::from_secs(30);

/// One closed loop of `duration` plant seconds at rest angle `theta0` with the MPC `mode`;
/// checks counts, tracking, clean exits. Returns the controller's report.
fn closed_loop(test: &str, mode: &str, theta0: f64, duration: f64) -> ControllerRunReport {
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (cj, pj, pcsv) = (dir.join("c.json"), dir.join("p.json"), dir.join("p.csv"));

    let extra = ["--mode", mode, "--out", path_str(&cj)];
    let mut ctrl = start_controller("controller", &channel, &extra, &dir, LONG);
    let args = plant_args(&channel, duration, theta0, &pj, &pcsv);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut plant = Proc::spawn("plant-sim", &bin("plant-sim"), &args, &dir);
    let ps = plant.wait(LONG);
    assert!(ps.success(), "plant-sim: {ps}\n{}", plant.stderr());
    let cs = ctrl.terminate(STOP);
    assert!(cs.success(), "controller: {cs}\n{}", ctrl.stderr());
    plant.assert_no_panic();
    ctrl.assert_no_panic();

    let p = read_plant(&pj);
    let c = read_controller(&cj);
    // The plant ran its whole duration and published every 10th step (plus t = 0).
    // (overruns, watchdog_events and commands_rejected are read: the report has them.)
    let published = check_plant_run(&p, duration, theta0);

    // Message counts are consistent along the chain plant -> controller -> plant.
    let m = c.report.messages;
    let received = m.states_received;
    let sent = m.commands_sent;
    let applied = p.commands_received;
    assert!(
        received <= published,
        "received {received} > published {published}"
    );
    assert!(sent <= received, "sent {sent} > received {received}");
    assert!(applied <= sent, "applied {applied} > sent {sent}");
    assert_eq!(
        m.states_rejected + sent,
        received,
        "every received state is answered or rejected: {c:#?}"
    );
    // Latest-value semantics may drop a state when a process is preempted for > 10 ms; on a
    // shared 2-core machine that is rare, so most states must still be answered.
    assert!(
        applied * 10 >= published * 8,
        "only {applied} of {published} states answered: {p:#?}\n{c:#?}"
    );
    let (rt, cycle) = (p.round_trip_us, c.report.cycle_us);
    for (round_trip, cycle) in [
        (rt.p50, cycle.p50),
        (rt.p99, cycle.p99),
        (rt.max, cycle.max),
    ] {
        assert!(round_trip.is_finite());
        assert!(cycle > 0.0);
    }

    // The angle follows the in-process loop of the same controller.
    assert_eq!(&csv_header(&pcsv)[..3], &["t", "x0", "x1"]);
    let samples: Vec<PlantRecord> = read_rows(&pcsv);
    assert_eq!(samples.len() as u64, published);
    let Agreement {
        worst,
        at,
        compared,
    } = agreement_with_in_process(&samples, mode, theta0, duration);
    let worst = (worst, at);
    assert!(
        compared + 1 >= samples.len(),
        "{compared} of {}",
        samples.len()
    );
    eprintln!(
        "{mode}, theta0 = {theta0}: IPC vs in-process over {compared} states, max |d angle| = {:.2e} rad at t = {:.2} s",
        worst.0, worst.1
    );
    assert!(
        worst.0 < AGREEMENT,
        "theta0 = {theta0}: the IPC loop is {:.4} rad from the in-process loop at t = {:.2} s",
        worst.0,
        worst.1
    );
    // And the drivetrain has caught up with the ramp by the end (from rest at theta0, the ramp
    // starts at pi/2).
    let last = samples.last().unwrap();
    let (t_end, a_end) = (last.t, last.x0);
    let lag = (a_end - controller::runtime::reference::ramp(t_end).angle).abs();
    assert!(
        lag < 0.5,
        "theta0 = {theta0}: |angle - r1| = {lag} at {t_end} s"
    );
    let _ = std::fs::remove_dir_all(&dir);
    c
}

#[test]
fn closed_loop_tracks_at_the_low_end_of_the_support() {
    closed_loop("low", "robust", FRAC_PI_4 + 0.01, 6.0);
}

/// The adaptive MPC in the two-process loop: the same as in process, and the estimate it
/// published last has learnt the plant's rest angle.
#[test]
fn adaptive_closed_loop_learns_the_rest_angle() {
    let theta0 = FRAC_PI_4 + 0.1;
    let c = closed_loop("adaptive", "adaptive", theta0, 4.0);
    assert_eq!(c.report.planner, "adaptive-mpc");
    let e = c.report.last_estimate.expect("the last estimate");
    let (lo, hi) = (e.low, e.high);
    assert!(lo <= theta0 && theta0 <= hi, "{c:#?}");
    assert!(hi - lo < 0.2, "{c:#?}");
    assert!(e.ess < 512.0, "{c:#?}");
}

#[test]
fn closed_loop_tracks_at_the_high_end_of_the_support() {
    closed_loop("high", "robust", 3.0 * FRAC_PI_4 - 0.01, 6.0);
}

/// Both processes serve until SIGTERM, then write their JSON and exit 0.
#[test]
fn sigterm_mid_run_writes_the_json_and_exits_cleanly() {
    let test = "sigterm";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (cj, pj) = (dir.join("c.json"), dir.join("p.json"));
    let mut ctrl = start_controller(
        "controller",
        &channel,
        &["--out", path_str(&cj)],
        &dir,
        LONG,
    );
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &[
            "--channel",
            &channel,
            "--out",
            path_str(&pj),
            "--seed",
            "11",
        ],
        &dir,
    );
    // Wait until the loop is closed: the plant reports applied commands in its telemetry.
    let mut watch = PlantWatch::new(&channel, "systest-sigterm");
    let closed = watch.until(LONG, |t| t.commands_received >= 100);
    assert!(
        closed,
        "loop never closed: {:?}\n{}\n{}",
        watch.last,
        plant.stderr(),
        ctrl.stderr()
    );
    drop(watch);

    let ps = plant.terminate(STOP);
    let cs = ctrl.terminate(STOP);
    assert!(ps.success() && cs.success(), "plant {ps}, controller {cs}");
    plant.assert_no_panic();
    ctrl.assert_no_panic();
    let p = read_plant(&pj);
    let c = read_controller(&cj);
    assert!(p.commands_received >= 100);
    assert!(p.commands_received <= c.report.messages.commands_sent);
    assert!(c.report.messages.states_received <= p.states_published);
    // --seed draws from U(pi/4, 3pi/4).
    let theta0 = p.rest_angle;
    assert!((FRAC_PI_4..=3.0 * FRAC_PI_4).contains(&theta0), "{theta0}");
    assert!(p.final_angle.is_finite());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `controller demo` for 3 s of plant time with `args`, on its own channel in the test's
/// scratch directory, and checks it succeeded; returns the directory, `run.json` and `run.svg`.
fn run_demo(test: &str, args: &[&str]) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (out, svg) = (dir.join("run.json"), dir.join("run.svg"));
    let mut all = vec!["demo", "--duration", "3", "--channel", &channel];
    all.extend_from_slice(args);
    all.extend(["--out", path_str(&out), "--plot", path_str(&svg)]);
    let mut demo = Proc::spawn("demo", &bin("controller"), &all, &dir);
    let s = demo.wait(LONG);
    assert!(s.success(), "demo: {s}\n{}", demo.stderr());
    demo.assert_no_panic();
    (dir, out, svg)
}

/// `controller demo` starts both processes and writes its summary JSON and a plot.
#[test]
fn demo_writes_the_summary_and_the_plot() {
    let rest_angle = FRAC_PI_2.to_string();
    let (dir, out, svg) = run_demo("demo", &["--rest-angle", &rest_angle]);
    let doc = read_json(&out);
    let keys: Vec<&str> = doc
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    let mut want = vec![
        "model",
        "duration_s",
        "time_unit",
        "rest_angle",
        "parameters",
        "mode",
        "tracking",
        "cycle_us",
        "round_trip_us",
        "round_trip_parts",
        "messages",
        "deadline_misses",
        "plant_periods_skipped",
        "plans",
        "watchdog_events",
    ];
    let mut got = keys.clone();
    got.sort_unstable();
    want.sort_unstable();
    assert_eq!(got, want, "{doc:#}");
    let r: DemoReport = read(&out);
    assert_eq!(r.mode, controller::mpc::Mode::Robust);
    assert_eq!(r.duration_s, 3.0);
    assert_eq!(
        (r.model.as_str(), r.time_unit.as_str()),
        ("drivetrain", "s")
    );
    let t = r.tracking.expect("the drivetrain's tracking");
    for v in [t.rms_angle, t.rms_speed, t.cost, t.final_angle] {
        assert!(v.is_finite());
    }
    let c = r.cycle_us;
    for v in [c.p50, c.p99, c.p999, c.max] {
        assert!(v > 0.0);
    }
    let rt = r.round_trip_us;
    for v in [rt.p50, rt.p99, rt.max] {
        assert!(v > 0.0);
    }
    round_trip_parts_agree(&dir, &r);
    let m = r.messages;
    assert_eq!(m.states_published, 301);
    assert!(m.states_received <= m.states_published);
    assert!(m.commands_sent <= m.states_received);
    assert!(m.commands_applied <= m.commands_sent);
    assert_eq!(m.lost, m.states_published - m.commands_applied);
    // The misses named apart add up; the box-bounded MPC has no constraint to soften.
    assert_eq!(r.deadline_misses, r.plant_periods_skipped + r.plans.late);
    assert_eq!((r.plans.softened, r.plans.infeasible), (0, 0));
    // Starting at the nominal rest angle, the loop tracks well.
    assert!(t.rms_angle < TRACKING_BOUND);
    let svg_text = std::fs::read_to_string(&svg).expect("svg written");
    assert!(svg_text.starts_with("<svg") && svg_text.contains("angle"));
    assert!(svg_text.contains("round trip (state published -&gt; command held)"));
    // Without a constraint: no bounds, no error panel.
    assert!(!svg_text.contains("tracking error") && !svg_text.contains("upper bound"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The round trip's parts of the demo in `dir` (`run.*.csv` beside `run.json`): the plant's
/// per-state round trips are the ones its histogram counted (`round_trip_us`, to its 3
/// significant digits), every joined state's command reached the plant after the controller
/// published it (both clocks `CLOCK_MONOTONIC`), and the summary's parts are those rows'.
fn round_trip_parts_agree(dir: &std::path::Path, r: &DemoReport) {
    use controller::runtime::round_trip::{join, RoundTripParts};
    let plant: Vec<PlantRecord> = read_rows(&dir.join("run.plant.csv"));
    let cycles: Vec<CycleRecord> = read_rows(&dir.join("run.controller.csv"));
    let answered: Vec<f64> = plant.iter().map(|p| p.round_trip_us).collect();
    let rows = controller::runtime::stats::Percentiles::of_values(answered);
    assert_eq!(
        rows.count, r.round_trip_us.count,
        "{rows:?} {:?}",
        r.round_trip_us
    );
    for (a, b) in [
        (rows.p50, r.round_trip_us.p50),
        (rows.max, r.round_trip_us.max),
    ] {
        assert!(
            (a - b).abs() <= 2e-3 * b + 0.01,
            "rows {a} us, histogram {b} us"
        );
    }
    let joined = join(&plant, &cycles, None);
    assert!(
        joined.len() as u64 * 10 >= rows.count * 9,
        "{} joined",
        joined.len()
    );
    for s in &joined {
        assert!(s.wake_us >= 0.0 && s.cycle_us > 0.0, "{s:?}");
        assert!(s.delivery_us >= 0.0, "held before it was published: {s:?}");
    }
    assert_eq!(r.round_trip_parts, RoundTripParts::of(&joined));
}

/// With a `[[constraint]]` the demo's figure draws its bound over its window and adds the
/// tracking-error panel.
#[test]
fn the_demo_figure_shows_a_constraint_and_the_errors() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/speed_limit.toml");
    let (dir, _, svg) = run_demo("demo-constraint", &["--config", config]);
    let svg_text = std::fs::read_to_string(&svg).expect("svg written");
    assert!(
        svg_text.contains("tracking error: state - reference"),
        "no error panel"
    );
    assert!(svg_text.contains("upper bound"), "no bound drawn");
    let _ = std::fs::remove_dir_all(&dir);
}
