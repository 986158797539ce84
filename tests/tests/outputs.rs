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

/// Two demos given the same `--out` at once (each on a channel of its own): one runs to the
/// end and writes its summary, the other exits 2 at once naming the path and the running one's
/// pid, before it starts a child. A plant-sim on the `--out` of a running plant-sim (another
/// channel) is refused the same way. No lock file is left behind.
#[test]
fn a_second_job_on_the_output_of_a_running_one_exits_2_naming_the_path_and_its_pid() {
    let test = "output-owned";
    let dir = scratch_dir(test);
    let out = dir.join("run.json");
    let mut demos: Vec<Proc> = (0..2)
        .map(|i| {
            Proc::spawn_own_group(
                &format!("demo{i}"),
                &bin("controller"),
                &["demo", "--duration", "3", "--out", s(&out)],
                &dir,
            )
        })
        .collect();
    let statuses: Vec<_> = demos.iter_mut().map(|d| d.wait(T)).collect();
    for d in &demos {
        d.assert_no_panic();
    }
    let refused: Vec<usize> = (0..2).filter(|&i| statuses[i].code() == Some(2)).collect();
    assert_eq!(
        refused.len(),
        1,
        "exactly one demo is refused: {statuses:?}\n{}\n{}",
        demos[0].stderr(),
        demos[1].stderr()
    );
    let (lost, won) = (&demos[refused[0]], &demos[1 - refused[0]]);
    assert!(
        statuses[1 - refused[0]].success(),
        "the first demo completes: {}",
        won.stderr()
    );
    let err = lost.stderr();
    assert!(err.contains(&format!("--out {}", out.display())), "{err}");
    assert!(
        err.contains(&format!("process {} holds its lock", won.pid())),
        "{err}"
    );
    assert!(
        !lost.stdout().contains("plant-sim pid"),
        "the refused demo started its children:\n{}",
        lost.stdout()
    );
    assert!(won.stdout().contains("plant-sim pid"), "{}", won.stdout());
    let r: controller::runtime::demo::DemoReport = read(&out);
    assert_eq!(r.messages.states_published, 301, "{r:#?}");
    assert!(!dir.join("run.json.lock").exists(), "the lock file is left");

    // plant-sim: the same output path on another channel.
    let pj = dir.join("plant.json");
    let channel = unique_channel(test);
    let mut plant = Proc::spawn(
        "plant-sim",
        &bin("plant-sim"),
        &["--channel", &channel, "--duration", "30", "--out", s(&pj)],
        &dir,
    );
    let mut watch = PlantWatch::new(&channel, "systest-output-owned");
    assert!(
        watch.until(T, |t| t.states_published > 0),
        "the plant never ran: {}",
        plant.stderr()
    );
    let other = unique_channel("output-owned-2");
    let (st, err) = run_to_end(
        &bin("plant-sim"),
        &["--channel", &other, "--duration", "1", "--out", s(&pj)],
        T,
    );
    assert_eq!(st.code(), Some(2), "{st}\n{err}");
    assert!(err.contains(&format!("--out {}", pj.display())), "{err}");
    assert!(err.contains(&format!("process {}", plant.pid())), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let ps = plant.terminate(T);
    assert!(ps.success(), "{ps}\n{}", plant.stderr());
    let p = read_plant(&pj);
    assert!(p.interrupted, "the first plant's own report: {p:#?}");
    assert!(
        !dir.join("plant.json.lock").exists(),
        "the lock file is left"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
