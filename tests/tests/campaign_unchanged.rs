//! The drivetrain's campaign is unchanged by the campaign on any model: three small campaigns
//! (the speed limit's constrained controllers at two probabilities; the paper's configuration
//! with every unconstrained controller and measurement noise on both states; two uncertain
//! parameters) write, byte for byte, the JSON and print the tables that the binary of commit
//! bbc8a2a (before the change) wrote and printed (`tests/data/campaign_bbc8a2a/`).

use std::path::{Path, PathBuf};
use std::process::Command;
use system_tests::*;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `controller campaign` with `args` (a `--config` relative to the repository) and
/// compares its JSON and stdout with the recorded `name.json` and `name.out`.
fn unchanged(name: &str, args: &[&str]) {
    let dir = scratch_dir(&format!("campaign-unchanged-{name}"));
    let out = dir.join(format!("{name}.json"));
    let args: Vec<String> = args
        .iter()
        .map(|a| match a.strip_prefix("configs/") {
            Some(file) => repo().join("configs").join(file).display().to_string(),
            None => a.to_string(),
        })
        .collect();
    let run = Command::new(bin("controller"))
        .arg("campaign")
        .args(&args)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run controller campaign");
    assert!(
        run.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let data = repo().join("tests/data/campaign_bbc8a2a");
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{p:?}: {e}"));
    let want = read(&data.join(format!("{name}.json")));
    let got = read(&out);
    assert!(
        json_before_intervals(&got) == json_before_intervals(&want),
        "{name}: the campaign JSON differs from bbc8a2a's"
    );
    let want = read(&data.join(format!("{name}.out")));
    assert_eq!(
        without_bracketed(&String::from_utf8_lossy(&run.stdout)),
        want,
        "{name}: the tables"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The keys added after bbc8a2a (the only ones): the violation rates' confidence intervals,
/// the configuration's `[mpc] phases` (its default, `whole`, is bbc8a2a's iteration) and
/// `[ocp] hessian` (the offline SQP's, which no campaign runs).
const ADDED_KEYS: [&str; 4] = ["draws_interval", "time_interval", "phases", "hessian"];

/// `text` (a campaign JSON) without [`ADDED_KEYS`], pretty-printed: every key and number that
/// bbc8a2a wrote must be unchanged, the additions aside.
fn json_before_intervals(text: &str) -> String {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                ADDED_KEYS.iter().for_each(|k| {
                    map.remove(*k);
                });
                map.values_mut().for_each(strip);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_str(text).expect("campaign JSON");
    strip(&mut v);
    serde_json::to_string_pretty(&v).expect("JSON")
}

/// The tables without what was added after bbc8a2a: each ` [..]` (the intervals and the
/// `[95% CI]` of their headers; bbc8a2a's tables have no brackets).
fn without_bracketed(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find(" [") {
        out.push_str(&rest[..start]);
        match rest[start..].find(']') {
            Some(end) => rest = &rest[start + end + 1..],
            None => {
                rest = &rest[start..];
                break;
            }
        }
    }
    out.push_str(rest);
    out
}

#[test]
fn the_speed_limit_campaign_is_unchanged() {
    unchanged(
        "speed_limit",
        &[
            "--config",
            "configs/speed_limit.toml",
            "--draws",
            "4",
            "--duration",
            "4",
            "--scenario",
            "50:3",
            "--controllers",
            "robust,nominal,robust-mean,robust-nodes,robust-unconstrained",
            "--probability",
            "0.9",
            "--probability",
            "0.99",
        ],
    );
}

#[test]
fn the_paper_campaign_with_measurement_noise_is_unchanged() {
    unchanged(
        "paper_noise",
        &[
            "--draws",
            "4",
            "--duration",
            "2",
            "--scenario",
            "50:3",
            "--scenario",
            "20:1.2",
            "--controllers",
            "robust,nominal,energy-matched,adaptive,oracle",
            "--tune-draws",
            "2",
            "--tune-steps",
            "3",
            "--angle-noise",
            "0.001",
            "--speed-noise",
            "0.01",
        ],
    );
}

#[test]
fn the_two_parameter_campaign_is_unchanged() {
    unchanged(
        "two",
        &[
            "--config",
            "configs/two_parameters.toml",
            "--draws",
            "3",
            "--duration",
            "2",
            "--scenario",
            "50:3",
            "--controllers",
            "robust,nominal,oracle",
        ],
    );
}
