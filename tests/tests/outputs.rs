//! Output paths are checked before any work: every command with an output that cannot be
//! written exits 2, names the path, and leaves no work product (no other output written, no
//! process started); a missing parent directory is created.

use std::path::{Path, PathBuf};
use std::time::Duration;
use system_tests::*;

const T: Duration = Duration::from_secs(120);

/// A scratch directory with a plain file in it, and a path under that file (its "directory"
/// cannot be created: the check fails for any user, root included).
fn setup(test: &str) -> (PathBuf, String) {
    let dir = scratch_dir(test);
    let file = dir.join("a-plain-file");
    std::fs::write(&file, "").unwrap();
    let bad = file.join("out.json").to_str().unwrap().to_string();
    (dir, bad)
}

/// Runs `program args`, expects exit 2 with `bad` named on stderr, and that none of `absent`
/// exists afterwards.
fn refused(program: &str, args: &[&str], bad: &str, absent: &[&Path]) {
    let (s, err) = run_to_end(&bin(program), args, T);
    assert_eq!(s.code(), Some(2), "{program} {args:?}: {s}\n{err}");
    assert!(
        err.contains(bad),
        "{program} {args:?}: stderr does not name {bad}:\n{err}"
    );
    assert!(!err.contains("panicked"), "{program} {args:?}:\n{err}");
    for p in absent {
        assert!(
            !p.exists(),
            "{program} {args:?} wrote {} before failing",
            p.display()
        );
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn gpc_checks_its_outputs_first() {
    let (dir, bad) = setup("out-gpc");
    let good = dir.join("good.json");
    refused("gpc", &["table1", "--out", &bad], &bad, &[]);
    refused("gpc", &["propagate", "--out", &bad], &bad, &[]);
    refused(
        "gpc",
        &[
            "propagate",
            "--mc",
            "100",
            "--out",
            s(&good),
            "--plot",
            &bad,
        ],
        &bad,
        &[&good],
    );
    refused("gpc", &["ocp", "--out", &bad], &bad, &[]);
    refused(
        "gpc",
        &["ocp", "--out", s(&good), "--plot", &bad],
        &bad,
        &[&good],
    );
    // A missing parent directory is created.
    let nested = dir.join("made/by/gpc/m.json");
    let (st, err) = run_to_end(&bin("gpc"), &["propagate", "--out", s(&nested)], T);
    assert!(st.success(), "{st}\n{err}");
    assert!(nested.is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plant_sim_and_controller_run_check_their_outputs_first() {
    let (dir, bad) = setup("out-processes");
    let channel = unique_channel("out-processes");
    let good = dir.join("good.json");
    let args = |out: &str, record: &str| {
        [
            "--channel",
            channel.as_str(),
            "--duration",
            "1",
            "--out",
            out,
            "--record",
            record,
        ]
        .map(String::from)
    };
    let a = args(&bad, s(&dir.join("p.csv")));
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    refused("plant-sim", &a, &bad, &[&dir.join("p.csv")]);
    let a = args(s(&good), &bad);
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    refused("plant-sim", &a, &bad, &[&good]);
    // `controller run` serves until SIGTERM: it would run forever if it did not check first.
    refused(
        "controller",
        &["run", "--channel", &channel, "--out", &bad],
        &bad,
        &[],
    );
    refused(
        "controller",
        &[
            "run",
            "--channel",
            &channel,
            "--out",
            s(&good),
            "--record",
            &bad,
        ],
        &bad,
        &[&good],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_and_soak_check_their_outputs_before_starting_anything() {
    let (dir, bad) = setup("out-launchers");
    let run = dir.join("run.json");
    let side = ["run.plant.json", "run.plant.csv", "run.controller.json"].map(|f| dir.join(f));
    let mut absent: Vec<&Path> = side.iter().map(PathBuf::as_path).collect();
    refused(
        "controller",
        &["demo", "--duration", "2", "--out", &bad],
        &bad,
        &absent,
    );
    absent.push(&run);
    refused(
        "controller",
        &["demo", "--duration", "2", "--out", s(&run), "--plot", &bad],
        &bad,
        &absent,
    );
    let soak = dir.join("soak.json");
    let episodes = dir.join("soak.episodes");
    refused(
        "controller",
        &["soak", "--duration", "10", "--out", &bad],
        &bad,
        &[],
    );
    refused(
        "controller",
        &[
            "soak",
            "--duration",
            "10",
            "--out",
            s(&soak),
            "--plot",
            &bad,
        ],
        &bad,
        &[&soak, &episodes, &dir.join("soak.controller.json")],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn campaign_and_its_merge_check_their_outputs_first() {
    let (dir, bad) = setup("out-campaign");
    let good = dir.join("c.json");
    let quick = ["--draws", "50", "--duration", "10", "--scenario", "100:3"];
    for (flag, out) in [
        ("--out", bad.as_str()),
        ("--plot", bad.as_str()),
        ("--posterior-plot", bad.as_str()),
    ] {
        let mut args = vec!["campaign"];
        args.extend_from_slice(&quick);
        if flag != "--out" {
            args.extend(["--out", s(&good)]);
        }
        args.extend([flag, out]);
        refused("controller", &args, &bad, &[&good]);
    }
    let merged = dir.join("m.json");
    refused(
        "controller",
        &["campaign-merge", s(&good), "--out", &bad],
        &bad,
        &[],
    );
    refused(
        "controller",
        &[
            "campaign-merge",
            s(&good),
            "--out",
            s(&merged),
            "--plot",
            &bad,
        ],
        &bad,
        &[&merged],
    );
    let _ = std::fs::remove_dir_all(&dir);
}
