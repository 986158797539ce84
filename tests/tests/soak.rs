//! The closed-loop soak: `controller soak` runs both processes over several episodes and checks
//! its own recordings. Alone in its test binary, and one soak at a time, so that no other test
//! loads the machine (the checks against the in-process loop measure the command's latency).

use controller::runtime::soak::SoakReport;
use std::f64::consts::{FRAC_PI_4, PI};
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(600);

/// Held by each test for its whole run: the tests of this binary run one after the other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `controller soak` with `args` on a channel and in a scratch folder of its own, its
/// deadline checks unjudged (asserted as counts: the host decides them); returns its report,
/// asserted to pass every other check and to exit 0, and the folder.
fn passing_soak(test: &str, args: &[&str]) -> (SoakReport, std::path::PathBuf) {
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let out = dir.join("soak.json");
    let mut all = vec!["soak", "--channel", &channel];
    all.extend_from_slice(args);
    all.extend(["--max-miss-fraction", HOST_TIMING_UNJUDGED]);
    all.extend(["--out", out.to_str().unwrap()]);
    let (s, err) = run_to_end(&bin("controller"), &all, LONG);
    let r: SoakReport = read(&out);
    assert_soak_checks_pass_but_host_timing(&r);
    assert!(s.success(), "{s}\n{err}");
    (r, dir)
}

/// One minute of plant time in six episodes: every check passes (the host's deadline misses are
/// asserted as the run's counts) and the figures add up.
#[test]
fn a_one_minute_soak_passes_its_checks() {
    let _alone = alone();
    let args = ["--duration", "60", "--episode", "10", "--seed", "3"];
    let (r, dir) = passing_soak("soak", &args);
    assert_eq!(r.episodes, 6);
    assert_eq!(r.checks.len(), 12, "{r:#?}");
    // 1001 states per 10 s episode (t = 0 included), all answered or counted.
    let t = r.totals;
    assert_eq!(t.states_published, 6 * 1001);
    assert_eq!(t.states_answered + t.states_missed, 6 * 1001);
    assert_eq!(t.states_unaccounted, 0);
    // The controller saw each new plant run (five restarts after the first).
    assert_eq!(t.plant_restarts_seen, 5);
    assert_eq!(t.plant_steps, 60_000);
    assert!(r.rss.expect("RSS figures").samples >= 100, "{r:#?}");
    // Rest angles drawn from the prior: distinct, inside its support.
    assert_eq!(r.model, "drivetrain");
    let angles: Vec<f64> = r.episode.iter().map(|e| e.rest_angle.unwrap()).collect();
    for a in &angles {
        assert!((FRAC_PI_4..=3.0 * FRAC_PI_4).contains(a), "{angles:?}");
    }
    assert!(angles.windows(2).all(|w| w[0] != w[1]), "{angles:?}");
    for e in &r.episode {
        assert!(e.final_angle.unwrap() > 2.0 * PI, "{e:#?}");
        assert!(e.parameters.is_empty() && e.bound_violations.is_none());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The CSTR (`configs/cstr.toml`): four episodes of do-mpc's 50 control periods, each plant's
/// alpha and beta drawn from the prior; the runtime checks as for the drivetrain, the control
/// judged against the in-process loop of the same plant. Ten times slower than real time: at
/// real time a control period is 10 ms of wall clock, so that one stall of this shared host
/// (seen: 5-24 ms) costs the plan a whole period and the match to the in-process loop (0.17-0.24
/// of a state's span against the limit 0.15 when both cores are busy); slowed, the same plant
/// steps and plans are compared with a period of 100 ms.
#[test]
fn a_cstr_soak_draws_its_plants_and_passes_its_checks() {
    let _alone = alone();
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
    let args = [
        "--config",
        config,
        "--duration",
        "1.0",
        "--seed",
        "4",
        "--slow-down",
        "10",
    ];
    let (r, dir) = passing_soak("soak-cstr", &args);
    assert_eq!((r.model.as_str(), r.time_unit.as_str()), ("cstr", "h"));
    assert_eq!(r.episodes, 4, "0.25 h episodes by default");
    let names: Vec<&str> = r.checks.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(r.checks.len(), 12, "{names:?}");
    assert!(names.contains(&"setpoint_cost_as_in_process"), "{names:?}");
    assert!(names.contains(&"bounds_as_in_process"), "{names:?}");
    // 51 states per episode (t = 0 included), the controller saw each new plant.
    assert_eq!(r.totals.states_published, 4 * 51);
    assert_eq!(r.totals.states_unaccounted, 0);
    assert_eq!(r.totals.plant_restarts_seen, 3);
    let mut drawn = Vec::new();
    for e in &r.episode {
        let (alpha, beta) = (e.parameters["alpha"], e.parameters["beta"]);
        assert!(
            (0.95..=1.05).contains(&alpha) && (0.9..=1.1).contains(&beta),
            "{e:#?}"
        );
        drawn.push((alpha, beta));
        assert!(e.rest_angle.is_none() && e.final_angle.is_none(), "{e:#?}");
        assert_eq!(e.final_state.len(), 4, "{e:#?}");
        // C_b reaches its setpoint's neighbourhood in both loops.
        assert!((e.final_state[1] - 0.6).abs() < 0.05, "{e:#?}");
        assert!(e.cost > 0.0 && e.cost_in_process > 0.0, "{e:#?}");
        assert!(e.bound_violations.is_some(), "{e:#?}");
    }
    assert!(drawn.windows(2).all(|w| w[0] != w[1]), "{drawn:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A limit the run cannot meet fails its check, the summary and the exit code.
#[test]
fn a_failing_check_fails_the_soak() {
    let _alone = alone();
    let test = "soak-fail";
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let out = dir.join("soak.json");
    let (s, err) = run_to_end(
        &bin("controller"),
        &[
            "soak",
            "--channel",
            &channel,
            "--duration",
            "2",
            "--episode",
            "2",
            "--settle",
            "1",
            "--max-angle-error",
            "1e-6",
            "--out",
            out.to_str().unwrap(),
        ],
        LONG,
    );
    assert_eq!(s.code(), Some(1), "{s}\n{err}");
    assert!(err.contains("checks failed"), "{err}");
    let r: SoakReport = read(&out);
    assert!(!r.passed);
    let tracking = r
        .checks
        .iter()
        .find(|c| c.name == "tracking_error_after_settle")
        .expect("tracking check");
    assert!(!tracking.passed, "{tracking:#?}");
    assert!(tracking.value > 1e-6);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A chaos soak of ten episodes at a fault a second: one fault an episode, the first nine one
/// of each kind (the schedule shuffles all nine kinds in each round). Every fault is detected
/// and recovered from, the plant holds its safe input past the watchdog's deadline, every state
/// of the episodes with a surviving controller recording is answered or counted, the killed
/// processes leave no lock behind, and the report says which episode a plant kill cut.
#[test]
fn a_chaos_soak_detects_and_recovers_from_every_kind_of_fault() {
    use controller::runtime::soak::FaultKind;
    let _alone = alone();
    let args = [
        "--duration",
        "100",
        "--episode",
        "10",
        "--chaos",
        "2",
        "--chaos-rate",
        "60",
    ];
    let (r, dir) = passing_soak("soak-chaos", &args);
    let chaos = r.chaos.as_ref().expect("the chaos report");
    assert!(chaos.faults.len() >= 9, "{chaos:#?}");
    for k in &chaos.kinds {
        assert!(k.injected >= 1, "{:?} never injected: {chaos:#?}", k.kind);
        assert_eq!(
            (k.detected, k.recovered),
            (k.injected, k.injected),
            "{k:#?}"
        );
    }
    // One fault an episode.
    let mut hit: Vec<usize> = chaos.faults.iter().map(|f| f.episode).collect();
    hit.dedup();
    assert_eq!(hit.len(), chaos.faults.len(), "{chaos:#?}");
    let kills = |kind| chaos.faults.iter().filter(|f| f.kind == kind).count();
    assert_eq!(
        r.killed_episodes.len(),
        kills(FaultKind::PlantKill),
        "{r:#?}"
    );
    assert_eq!(r.episodes + r.killed_episodes.len(), 10);
    for f in chaos
        .faults
        .iter()
        .filter(|f| f.kind == FaultKind::ControllerKill)
    {
        assert!(f.recovery_ms.is_finite() && f.states_lost > 0, "{f:#?}");
    }
    let lost = r.episode.iter().filter(|e| e.recording_lost).count();
    assert_eq!(lost, kills(FaultKind::RecordingUnwritable), "{r:#?}");
    assert_eq!(r.totals.states_unaccounted, 0, "{:#?}", r.totals);
    // The restarted controller wrote its own files; nothing is left locked.
    assert!(dir.join("soak.controller.2.json").exists());
    let locks: Vec<_> = walk(&dir)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "lock"))
        .collect();
    assert!(locks.is_empty(), "{locks:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every file under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
