//! The controller command line. (Also makes `cargo test --workspace` build the controller
//! binary, which the system tests in `tests/` start.)

use controller::campaign::{CampaignDoc, Kind};
use std::path::Path;
use std::process::Command;

/// A campaign's document, as its type.
fn campaign(path: &Path) -> CampaignDoc {
    controller::runtime::report::read_report(path).unwrap_or_else(|e| panic!("{e:#}"))
}

/// Targets declared `test = false` (no unit-test harness is built for them, which saves a
/// link per target in `cargo test`) must have no unit tests, or those would never run.
#[test]
fn targets_without_a_test_harness_have_no_unit_tests() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = vec![];
    for dir in [
        "controller/src/bin",
        "plant-sim/src",
        "benches/src",
        "tests/src",
    ] {
        let mut stack = vec![root.join(dir)];
        while let Some(d) = stack.pop() {
            for entry in std::fs::read_dir(&d).unwrap() {
                let p = entry.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|e| e == "rs") {
                    files.push(p);
                }
            }
        }
    }
    assert!(files.len() >= 10, "{files:?}");
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        assert!(
            !text.contains("#[test]") && !text.contains("#[cfg(test)]"),
            "{} has unit tests but its target is `test = false` in its Cargo.toml: they would \
             never run (remove `test = false`)",
            f.display()
        );
    }
}

#[test]
fn help_and_bad_flags() {
    let exe = env!("CARGO_BIN_EXE_controller");
    let help = Command::new(exe).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("demo"));
    let bad = Command::new(exe)
        .args(["run", "--mode", "fancy"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn campaign_rejects_bad_flags_and_writes_its_json() {
    let exe = env!("CARGO_BIN_EXE_controller");
    let out = std::env::temp_dir().join(format!("campaign-{}.json", std::process::id()));
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["--draws", "0"], "--draws"),
        (vec!["--scenario", "100"], "--scenario"),
        (vec!["--scenario", "2000:3"], "1000 Hz"),
        (vec!["--scenario", "100:-1"], "torque bound"),
        (vec!["--duration", "nan"], "--duration"),
    ] {
        let r = Command::new(exe)
            .arg("campaign")
            .args(&args)
            .args(["--out", o])
            .output()
            .unwrap();
        assert_eq!(r.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let r = Command::new(exe)
        .args([
            "campaign",
            "--draws",
            "4",
            "--tune-draws",
            "2",
            "--tune-steps",
            "3",
        ])
        .args(["--duration", "6", "--scenario", "50:3", "--out", o])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = campaign(&out);
    let s = &v.scenarios[0];
    assert_eq!(s.control_hz, Some(50.0));
    let of = |c: &str| s.controller(c).unwrap_or_else(|| panic!("no {c}"));
    for c in ["robust", "nominal", "nominal_energy_matched"] {
        assert_eq!(of(c).draws.len(), 4, "{c}");
        assert_eq!(of(c).summary.draws, 4);
        assert!(of(c).summary.cost_median > 0.0);
    }
    // Every controller saw the same rest angles.
    let angles =
        |c: &str| -> Vec<f64> { of(c).draws.iter().filter_map(|d| d.rest_angle).collect() };
    assert_eq!(angles("robust"), angles("nominal"));
    assert_eq!(angles("robust"), angles("nominal_energy_matched"));
    let _ = std::fs::remove_file(&out);
}

#[test]
fn campaign_runs_the_adaptive_mpc_and_the_oracle_with_noise() {
    let exe = env!("CARGO_BIN_EXE_controller");
    let out = std::env::temp_dir().join(format!("campaign-adaptive-{}.json", std::process::id()));
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["--controllers", "robust,magic"], "--controllers"),
        (vec!["--angle-noise=-1"], "--angle-noise"),
        (vec!["--damping-factor", "nan"], "--damping-factor"),
        (vec!["--scale", "damping=nan"], "--scale damping"),
        (vec!["--scale", "stiffness=1.2"], "scales `damping` only"),
        (vec!["--scale", "damping"], "KEY=FACTOR"),
    ] {
        let r = Command::new(exe)
            .arg("campaign")
            .args(&args)
            .args(["--out", o])
            .output()
            .unwrap();
        assert_eq!(r.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let r = Command::new(exe)
        .args([
            "campaign",
            "--draws",
            "3",
            "--duration",
            "3",
            "--scenario",
            "50:3",
        ])
        .args(["--controllers", "robust,nominal,adaptive,oracle"])
        .args([
            "--angle-noise",
            "0.001",
            "--speed-noise",
            "0.01",
            "--out",
            o,
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = campaign(&out);
    let s = &v.scenarios[0];
    for c in ["robust", "nominal", "adaptive", "oracle"] {
        let draws = &s.controller(c).unwrap_or_else(|| panic!("no {c}")).draws;
        assert_eq!(draws.len(), 3, "{c}");
    }
    assert!(s.get(Kind::EnergyMatched).is_none());
    let est = s.get(Kind::Adaptive).unwrap().draws[0].estimate;
    assert_eq!(est.expect("an estimate").mean.len(), 11);
    let c = s.criteria.as_ref().expect("the criteria");
    assert!(c.median_ratio_to_oracle > 0.0);
    assert_eq!(c.coverage.len(), 11);
    assert_eq!(v.settings.disturbances.unwrap().speed_noise, 0.01);
    let table = String::from_utf8_lossy(&r.stdout);
    assert!(table.contains("adaptive / oracle"), "{table}");
    let _ = std::fs::remove_file(&out);
}

/// `--process-noise Q` and `--torque-noise SD` are one torque disturbance: refused together
/// (naming both), and the torque noise of the plant's inertia and step, `J Q / sqrt(h)`, gives
/// the process noise's costs.
#[test]
fn campaign_takes_the_process_noise_as_either_flag_but_not_both() {
    let exe = env!("CARGO_BIN_EXE_controller");
    let out = |tag: &str| {
        std::env::temp_dir().join(format!("campaign-noise-{tag}-{}.json", std::process::id()))
    };
    let (a, b) = (out("q"), out("sd"));
    let both = Command::new(exe)
        .args([
            "campaign",
            "--process-noise",
            "0.05",
            "--torque-noise",
            "0.1",
        ])
        .args(["--out", a.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(both.status.code(), Some(2));
    let err = String::from_utf8_lossy(&both.stderr);
    assert!(
        err.contains("--process-noise") && err.contains("--torque-noise"),
        "{err}"
    );
    assert!(!a.exists());
    let q = 0.05;
    let inertia = controller::config::Config::paper().plant.inertia;
    let sd = controller::noise::process_noise_torque(inertia, q, 1.0 / 1000.0);
    let run = |path: &Path, noise: [String; 2]| {
        let r = Command::new(exe)
            .args(["campaign", "--draws", "2", "--duration", "2"])
            .args(["--scenario", "100:3", "--controllers", "nominal"])
            .args(&noise)
            .args(["--out", path.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        campaign(path)
    };
    let by_q = run(&a, ["--process-noise".into(), q.to_string()]);
    let by_sd = run(&b, ["--torque-noise".into(), sd.to_string()]);
    let costs = |v: &CampaignDoc| -> Vec<f64> {
        let s = &v.scenarios[0];
        s.controller("nominal")
            .unwrap()
            .draws
            .iter()
            .map(|d| d.cost)
            .collect()
    };
    assert_eq!(costs(&by_q).len(), 2);
    assert_eq!(costs(&by_q), costs(&by_sd));
    let quiet = by_q.settings.disturbances.unwrap();
    assert_eq!((quiet.process_noise, quiet.torque_noise), (q, 0.0));
    let d = by_sd.settings.disturbances.unwrap();
    assert_eq!((d.process_noise, d.torque_noise), (0.0, sd));
    // The process noise's document has no torque-noise key (as before the flag).
    let text = std::fs::read_to_string(&a).unwrap();
    assert!(!text.contains("torque_noise"), "{text}");
    let _ = std::fs::remove_file(&a);
    let _ = std::fs::remove_file(&b);
}
