//! Bad flags and bad configuration exit with code 2 and a message naming the problem.

use std::time::Duration;
use system_tests::*;

const T: Duration = Duration::from_secs(60);

fn expect_2(program: &str, args: &[&str], needle: &str) {
    let (s, err) = run_to_end(&bin(program), args, T);
    assert_eq!(s.code(), Some(2), "{program} {args:?}: {s}\n{err}");
    assert!(
        err.contains(needle),
        "{program} {args:?}: stderr does not mention {needle:?}:\n{err}"
    );
}

#[test]
fn plant_sim_rejects_bad_flags() {
    expect_2("plant-sim", &["--rate-hz", "-5"], "--rate-hz");
    expect_2("plant-sim", &["--rate-hz", "nan"], "--rate-hz");
    expect_2("plant-sim", &["--publish-hz", "300"], "--publish-hz");
    expect_2("plant-sim", &["--publish-hz", "2000"], "--publish-hz");
    expect_2("plant-sim", &["--duration", "0"], "--duration");
    expect_2("plant-sim", &["--watchdog-ms", "-1"], "--watchdog-ms");
    expect_2("plant-sim", &["--rest-angle", "1", "--seed", "2"], "--seed");
    expect_2("plant-sim", &["--no-such-flag"], "--no-such-flag");
    expect_2("plant-sim", &["--channel", "a b"], "--channel");
    expect_2("plant-sim", &["--angle-noise", "-1"], "--angle-noise");
    expect_2("plant-sim", &["--torque-noise", "inf"], "--torque-noise");
    expect_2("plant-sim", &["--process-noise", "-1"], "--process-noise");
    // The same torque disturbance in two parameterisations: refused together, naming both.
    for needle in ["--process-noise and --torque-noise", "give one of them"] {
        let both = ["--torque-noise", "0.1", "--process-noise", "0.05"];
        expect_2("plant-sim", &both, needle);
    }
    expect_2("plant-sim", &["--scale", "damping"], "KEY=FACTOR");
    expect_2("plant-sim", &["--scale", "friction=2"], "friction");
    expect_2("plant-sim", &["--scale", "damping=0"], "FACTOR");
    expect_2(
        "plant-sim",
        &["--config", "/nonexistent/gpc.toml"],
        "/nonexistent/gpc.toml",
    );
}

#[test]
fn bad_config_names_the_key() {
    let dir = scratch_dir("badcfg");
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[mpc]\ntorque_min = 5\ntorque_max = 4\n").unwrap();
    let c = cfg.to_str().unwrap();
    expect_2("plant-sim", &["--config", c], "mpc.torque_min");
    expect_2("controller", &["run", "--config", c], "mpc.torque_min");
    let det = dir.join("det.toml");
    std::fs::write(&det, "uncertain = []\n").unwrap();
    expect_2(
        "plant-sim",
        &["--config", det.to_str().unwrap(), "--seed", "1"],
        "rest_angle",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn controller_rejects_bad_flags() {
    expect_2("controller", &["run", "--mode", "fancy"], "fancy");
    expect_2("controller", &["run", "--channel", "/x"], "--channel");
    expect_2("controller", &["run", "--budget-us", "0"], "--budget-us");
    expect_2("controller", &["run", "--spin-us", "-1"], "--spin-us");
    expect_2("controller", &["run", "--spin-us", "5000"], "--spin-us");
    expect_2("plant-sim", &["--spin-us", "nan"], "--spin-us");
    expect_2("controller", &["demo"], "--out");
    expect_2(
        "controller",
        &["demo", "--out", "x.json", "--duration", "-1"],
        "--duration",
    );
    expect_2("controller", &["frobnicate"], "frobnicate");
    expect_2(
        "controller",
        &["run", "--artificial-delay-ms", "-3"],
        "--artificial-delay-ms",
    );
    expect_2("controller", &["soak"], "--out");
    let soak = |flags: &[&'static str]| {
        let mut a = vec!["soak", "--out", "/tmp/never-written.json"];
        a.extend_from_slice(flags);
        a
    };
    expect_2("controller", &soak(&["--episode", "0"]), "--episode");
    expect_2("controller", &soak(&["--episode", "0.0005"]), "--episode");
    expect_2("controller", &soak(&["--settle", "20"]), "--settle");
    expect_2(
        "controller",
        &soak(&["--max-miss-fraction", "2"]),
        "--max-miss-fraction",
    );
    expect_2("controller", &soak(&["--duration", "nan"]), "--duration");
    expect_2(
        "controller",
        &soak(&["--max-cost-ratio", "0"]),
        "--max-cost-ratio",
    );
    // Any other model: episodes of whole control periods (0.005 h), no drivetrain flags.
    const CSTR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
    expect_2(
        "controller",
        &soak(&["--config", CSTR, "--episode", "0.0123"]),
        "--episode",
    );
    expect_2(
        "controller",
        &soak(&["--config", CSTR, "--settle", "0.1"]),
        "--settle",
    );
    expect_2(
        "controller",
        &soak(&["--config", CSTR, "--angle-noise", "0.01"]),
        "--angle-noise",
    );
}

#[test]
fn help_exits_0() {
    for (p, args) in [
        ("plant-sim", vec!["--help"]),
        ("controller", vec!["--help"]),
        ("controller", vec!["run", "--help"]),
        ("controller", vec!["demo", "--help"]),
        ("controller", vec!["soak", "--help"]),
        ("controller", vec!["campaign", "--help"]),
        ("controller", vec!["campaign-merge", "--help"]),
    ] {
        let (s, err) = run_to_end(&bin(p), &args, T);
        assert!(s.success(), "{p} {args:?}: {s}\n{err}");
    }
}

/// The flags a demo passes on to plant-sim are checked with plant-sim's own checks before
/// anything starts: exit 2 naming the flag, and nothing written (not even the controller's
/// outputs, as when plant-sim refused them after the controller had started).
#[test]
fn demo_checks_the_plants_flags_before_starting_anything() {
    let dir = scratch_dir("demo-plant-flags");
    let out = dir.join("x.json");
    let out = out.to_str().unwrap();
    for (args, needle) in [
        (&["--scale", "dampnig=1.2"][..], "dampnig"),
        (&["--scale", "damping=0"][..], "FACTOR"),
        (&["--set", "alpha=1"][..], "alpha"),
        (&["--set", "damping=-0.5"][..], "damping"),
        (&["--angle-noise", "-1"][..], "--angle-noise"),
    ] {
        let mut a = vec!["demo", "--duration", "5", "--out", out];
        a.extend_from_slice(args);
        expect_2("controller", &a, needle);
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert!(left.is_empty(), "demo {args:?} wrote {left:?}");
    }
    // Another model's: the CSTR's parameters by name, and the drivetrain's noise refused.
    let cstr = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
    for (args, needle) in [
        (&["--set", "alpah=1"][..], "alpah"),
        (&["--angle-noise", "0.1"][..], "--angle-noise"),
    ] {
        let mut a = vec!["demo", "--config", cstr, "--out", out];
        a.extend_from_slice(args);
        expect_2("controller", &a, needle);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "demo {args:?}");
    }
    // The soak checks them as well, before its episodes folder exists.
    for (args, needle) in [
        (&["--scale", "dampnig=1.2"][..], "dampnig"),
        (&["--torque-noise", "-1"][..], "--torque-noise"),
    ] {
        let mut a = vec!["soak", "--duration", "10", "--out", out];
        a.extend_from_slice(args);
        expect_2("controller", &a, needle);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "soak {args:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
