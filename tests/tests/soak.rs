//! The closed-loop soak: `controller soak` runs both processes over several episodes and checks
//! its own recordings. Alone in its test binary, so that no other test loads the machine.

use controller::runtime::soak::SoakReport;
use std::f64::consts::{FRAC_PI_4, PI};
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(600);

/// One minute of plant time in six episodes: every check passes and the figures add up.
#[test]
fn a_one_minute_soak_passes_every_check() {
    let test = "soak";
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
            "60",
            "--episode",
            "10",
            "--seed",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
        LONG,
    );
    let r: SoakReport = read(&out);
    assert!(s.success(), "soak failed: {s}\n{err}\n{r:#?}");
    assert!(r.passed, "{r:#?}");
    assert_eq!(r.episodes, 6);
    assert_eq!(r.checks.len(), 12, "{r:#?}");
    for c in &r.checks {
        assert!(c.passed, "{c:#?}");
    }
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
    let angles: Vec<f64> = r.episode.iter().map(|e| e.rest_angle).collect();
    for a in &angles {
        assert!((FRAC_PI_4..=3.0 * FRAC_PI_4).contains(a), "{angles:?}");
    }
    assert!(angles.windows(2).all(|w| w[0] != w[1]), "{angles:?}");
    for e in &r.episode {
        assert!(e.final_angle > 2.0 * PI, "{e:#?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A limit the run cannot meet fails its check, the summary and the exit code.
#[test]
fn a_failing_check_fails_the_soak() {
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
