//! The Rust controller closing the loop over the Python plant (`clients/python/plant.py`, on
//! the official iceoryx2 Python binding), with the Python monitor watching.
//!
//! Needs a Python with the client's requirements: `$GPC_PYTHON`, or `.venv/bin/python` at the
//! top of the repository (`.ci/run` creates it:
//! `python3 -m venv .venv && .venv/bin/pip install -r clients/python/requirements.txt`).
//! Without either the test says so and passes, unless `GPC_REQUIRE_PYTHON=1` (as in
//! `.ci/run`); a `$GPC_PYTHON` that does not work, or a broken `.venv`, is a failure.

use std::f64::consts::FRAC_PI_4;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;
use system_tests::*;

/// The recorded angle stays this close to the exact in-process loop of the same controller at
/// every state, as for plant-sim (`closed_loop.rs`): the Python plant integrates each period
/// under the plan that answered the period's first state, which is that loop exactly; the
/// margin covers a command that misses its period on a loaded machine.
const AGREEMENT: f64 = 0.01;
const LONG: Duration = Duration::from_secs(120);
const STOP: Duration = Duration::from_secs(30);

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The Python to use (`None`: there is none to try), or panics with why the one there does not
/// work.
fn python() -> Result<PathBuf, String> {
    let path = match std::env::var_os("GPC_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => {
            let venv = repo().join(".venv/bin/python");
            if !venv.is_file() {
                return Err(format!(
                    "no Python at {} and GPC_PYTHON is not set; create it with `python3 -m venv \
                     .venv && .venv/bin/pip install -r clients/python/requirements.txt`",
                    venv.display()
                ));
            }
            venv
        }
    };
    let probe = std::process::Command::new(&path)
        .args(["-c", "import iceoryx2"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", path.display()));
    let stderr = String::from_utf8_lossy(&probe.stderr);
    assert!(
        probe.status.success(),
        "{} cannot import iceoryx2 (pip install -r clients/python/requirements.txt): {}",
        path.display(),
        stderr.lines().last().unwrap_or_default()
    );
    Ok(path)
}

/// The Python, or `None` after telling the user the test is skipped (on the terminal: the
/// harness does not capture a direct write to stderr). Panics if `GPC_REQUIRE_PYTHON=1`.
fn python_or_skip(test: &str) -> Option<PathBuf> {
    match python() {
        Ok(p) => Some(p),
        Err(why) => {
            assert!(
                std::env::var("GPC_REQUIRE_PYTHON").as_deref() != Ok("1"),
                "GPC_REQUIRE_PYTHON=1 but {why}"
            );
            let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
            None
        }
    }
}

#[test]
fn rust_controller_closes_the_loop_over_the_python_plant() {
    let test = "python-plant";
    let Some(py) = python_or_skip(test) else {
        return;
    };
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let (theta0, duration): (f64, f64) = (FRAC_PI_4 + 0.2, 10.0);
    let (cj, ccsv) = (dir.join("c.json"), dir.join("c.csv"));
    let (pj, pcsv, mj) = (dir.join("p.json"), dir.join("p.csv"), dir.join("m.json"));
    let client = repo().join("clients/python");

    let extra = [
        "--out",
        path_str(&cj),
        "--record",
        path_str(&ccsv),
        "--record-rows",
        "5000",
    ];
    let mut ctrl = start_controller("controller", &channel, &extra, &dir, LONG);
    let mut args = vec![path_str(&client.join("plant.py")).to_string()];
    args.extend(plant_args(&channel, duration, theta0, &pj, &pcsv));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut plant = Proc::spawn("plant.py", &py, &args, &dir);
    // The monitor watches the pair for a while.
    let mut monitor = Proc::spawn(
        "monitor.py",
        &py,
        &[
            path_str(&client.join("monitor.py")),
            "--channel",
            &channel,
            "--duration",
            "4",
            "--quiet",
            "--out",
            path_str(&mj),
        ],
        &dir,
    );
    let ms = monitor.wait(LONG);
    assert!(ms.success(), "monitor.py: {ms}\n{}", monitor.stderr());
    let ps = plant.wait(LONG);
    assert!(ps.success(), "plant.py: {ps}\n{}", plant.stderr());
    let cs = ctrl.terminate(STOP);
    assert!(cs.success(), "controller: {cs}\n{}", ctrl.stderr());
    ctrl.assert_no_panic();
    for p in [&plant, &monitor] {
        assert!(
            !p.stderr().contains("Traceback"),
            "{}:\n{}",
            p.name,
            p.stderr()
        );
    }

    // The Python plant's JSON reads as plant-sim's report.
    let p = read_plant(&pj);
    let c = read_controller(&cj);
    // The plant ran its whole duration: 1 kHz RK4 steps, a state every 10th (plus t = 0).
    let published = check_plant_run(&p, duration, theta0);

    // The controller answered the Python plant's states, and the plant applied the answers.
    let m = c.report.messages;
    let received = m.states_received;
    let sent = m.commands_sent;
    let applied = p.commands_received;
    assert!(received <= published && sent <= received && applied <= sent);
    assert_eq!(
        m.states_rejected, 0,
        "the controller refused Python states: {c:#?}"
    );
    assert!(
        applied * 10 >= published * 8,
        "only {applied} of {published} states answered: {p:#?}\n{c:#?}"
    );
    assert_eq!(c.report.counters.plant_restarts, 0, "{c:#?}");
    // The controller saw the plant's run id and strictly increasing sequence numbers.
    let rows: Vec<CycleRecord> = read_rows(&ccsv);
    assert_eq!(rows.len() as u64, sent);
    assert!(rows.iter().all(|r| r.plant_run == p.run_id));
    assert!(rows.windows(2).all(|w| w[1].state_seq > w[0].state_seq));

    // The angle follows the in-process loop of the same controller at every state ...
    // (the Python plant's recording reads as plant-sim's).
    assert_eq!(&csv_header(&pcsv)[..3], &["t", "angle", "speed"]);
    let prows: Vec<PlantRecord> = read_rows(&pcsv);
    assert_eq!(prows.len() as u64, published);
    // Its per-state round trips join the controller's rows: the command reached the Python
    // plant after the controller published it (one CLOCK_MONOTONIC in both languages).
    let joined = controller::runtime::round_trip::join(&prows, &rows, Some(p.run_id));
    assert!(
        joined.len() as u64 * 10 >= applied * 9,
        "{} of {applied} joined",
        joined.len()
    );
    assert!(joined
        .iter()
        .all(|s| s.delivery_us >= 0.0 && s.wake_us >= 0.0));
    let Agreement {
        worst,
        at,
        compared,
    } = agreement_with_in_process(&prows, "robust", theta0, duration);
    let worst = (worst, at);
    assert!(compared + 1 >= prows.len(), "{compared} of {}", prows.len());
    eprintln!(
        "Python plant vs in-process over {compared} states: max |d angle| = {:.2e} rad at t = {:.2} s",
        worst.0, worst.1
    );
    assert!(
        worst.0 < AGREEMENT,
        "the Python plant is {:.4} rad from the in-process loop at t = {:.2} s",
        worst.0,
        worst.1
    );
    // ... tracks the ramp: r1(10) = 5 pi, far beyond the rest angle.
    let final_angle = p.final_angle;
    let r1 = controller::runtime::reference::ramp(duration).angle;
    assert!(
        (final_angle - r1).abs() < 0.5,
        "final angle {final_angle}, r1(T) = {r1}"
    );
    assert!(final_angle > theta0 + 4.0 * std::f64::consts::PI);

    // The monitor saw both sides' telemetry, live.
    let m = read_json(&mj);
    let (mp, mc) = (
        m["plant"].as_array().expect("plant samples"),
        m["controller"].as_array().expect("controller samples"),
    );
    assert!(
        mp.len() >= 4 && mc.len() >= 4,
        "{} / {} samples",
        mp.len(),
        mc.len()
    );
    let last_states = mp.last().unwrap()["states_published"].as_u64().unwrap();
    assert!(last_states > 0 && last_states <= published);
    assert!(mp
        .windows(2)
        .all(|w| w[1]["plant_time"].as_f64() >= w[0]["plant_time"].as_f64()));
    assert!(mc.last().unwrap()["commands_sent"].as_u64().unwrap() > 0);
    let _ = std::fs::remove_dir_all(&dir);
}
