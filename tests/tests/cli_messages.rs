//! What the commands say: one OS error per failure, plain log lines when stderr is not a
//! terminal, the same wording for the same mistake in every command, and the soak's duration
//! that is not a whole number of episodes refused instead of rounded up.

use std::time::Duration;
use system_tests::*;

const T: Duration = Duration::from_secs(60);

fn stderr_of(program: &str, args: &[&str], code: i32) -> String {
    let (s, err) = run_to_end(&bin(program), args, T);
    assert_eq!(s.code(), Some(code), "{program} {args:?}: {s}\n{err}");
    assert!(!err.contains("panicked"), "{program} {args:?}:\n{err}");
    err
}

#[test]
fn a_missing_config_file_reports_the_os_error_once() {
    for (program, args) in [
        ("plant-sim", vec!["--config", "/nonexistent/gpc.toml"]),
        (
            "controller",
            vec!["run", "--config", "/nonexistent/gpc.toml"],
        ),
        (
            "gpc",
            vec![
                "propagate",
                "--config",
                "/nonexistent/gpc.toml",
                "--out",
                "/dev/null",
            ],
        ),
    ] {
        let err = stderr_of(program, &args, 2);
        assert_eq!(
            err.matches("No such file or directory").count(),
            1,
            "{program}:\n{err}"
        );
        assert!(err.contains("/nonexistent/gpc.toml"), "{program}:\n{err}");
    }
}

#[test]
fn every_command_words_a_bad_duration_alike() {
    for (program, args) in [
        (
            "controller",
            vec!["campaign", "--out", "/dev/null", "--duration", "-1"],
        ),
        (
            "controller",
            vec!["demo", "--out", "/dev/null", "--duration", "-1"],
        ),
        (
            "controller",
            vec!["soak", "--out", "/dev/null", "--duration", "-1"],
        ),
    ] {
        let err = stderr_of(program, &args, 2);
        assert!(
            err.contains("--duration must be a positive number"),
            "{program} {args:?}:\n{err}"
        );
    }
}

#[test]
fn a_soak_duration_that_is_not_whole_episodes_is_refused() {
    let err = stderr_of(
        "controller",
        &["soak", "--out", "/dev/null", "--duration", "5"],
        2,
    );
    assert!(err.contains("--duration 5"), "{err}");
    assert!(err.contains("--episode"), "{err}");
    let err = stderr_of(
        "controller",
        &["soak", "--out", "/dev/null", "--duration", "25"],
        2,
    );
    assert!(err.contains("whole number"), "{err}");
}

#[test]
fn campaign_shards_and_merges_reject_bad_input() {
    for shard in ["0/4", "5/4", "2", "x/y"] {
        let err = stderr_of(
            "controller",
            &["campaign", "--out", "/dev/null", "--shard", shard],
            2,
        );
        assert!(err.contains("--shard"), "{shard}:\n{err}");
    }
    let err = stderr_of("controller", &["campaign-merge", "--out", "/dev/null"], 2);
    assert!(err.contains("FILE"), "{err}");
    let err = stderr_of(
        "controller",
        &[
            "campaign-merge",
            "/nonexistent/a.json",
            "--out",
            "/dev/null",
        ],
        2,
    );
    assert!(err.contains("/nonexistent/a.json"), "{err}");
    let dir = scratch_dir("merge-not-json");
    let junk = dir.join("junk.json");
    std::fs::write(&junk, "{\"rows\": []}").unwrap();
    let err = stderr_of(
        "controller",
        &[
            "campaign-merge",
            junk.to_str().unwrap(),
            "--out",
            "/dev/null",
        ],
        2,
    );
    assert!(err.contains("not a campaign document"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A log file gets no terminal colour codes.
#[test]
fn log_lines_are_plain_text_when_stderr_is_a_file() {
    let dir = scratch_dir("plain-logs");
    let channel = unique_channel("plain-logs");
    let mut ctrl = start_controller(
        "controller",
        &channel,
        &["--state-timeout-ms", "100"],
        &dir,
        T,
    );
    // No plant: the controller warns that no state arrives.
    assert!(
        wait_for(T, || ctrl.stderr().contains("no plant state")),
        "no warning:\n{}",
        ctrl.stderr()
    );
    assert!(ctrl.terminate(T).success());
    let err = ctrl.stderr();
    assert!(err.contains("WARN"), "{err}");
    assert!(
        !err.contains('\u{1b}'),
        "ANSI escape codes in a log file:\n{err:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
