//! plant-sim's noise and model-mismatch options, with the real process: measurement noise
//! reaches the published states only (seeded, reproducible), process noise moves the true
//! state, `--scale` changes the true parameters.

use controller::runtime::ports::{create_node, LatestSubscriber};
use shm_types::{Measurement, ServiceNames};
use std::collections::HashMap;
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(60);
const REST: f64 = 1.2;

/// Runs plant-sim for 2 s without a controller; returns the published angles by seq, the
/// recorded (true) angles and the summary JSON.
fn run(test: &str, extra: &[&str]) -> (HashMap<u64, f64>, Vec<f64>, PlantReport) {
    let dir = scratch_dir(test);
    let channel = unique_channel(test);
    let names = ServiceNames::new(&channel).unwrap();
    let node = create_node(&format!("systest-{test}")).unwrap();
    let mut states = LatestSubscriber::<Measurement>::create(&node, &names.state).unwrap();
    let (pj, csv) = (dir.join("p.json"), dir.join("p.csv"));
    let rest = REST.to_string();
    let mut args = vec![
        "--channel",
        channel.as_str(),
        "--duration",
        "2",
        "--rest-angle",
        rest.as_str(),
        "--out",
        pj.to_str().unwrap(),
        "--record",
        csv.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut plant = Proc::spawn("plant-sim", &bin("plant-sim"), &args, &dir);
    let mut seen = HashMap::new();
    let done = wait_for(LONG, || {
        while let Some(s) = states.take_latest() {
            seen.insert(s.seq, s.x[0]);
        }
        plant.exited().is_some()
    });
    assert!(done, "plant-sim did not finish: {}", plant.stderr());
    plant.assert_no_panic();
    let p = read_plant(&pj);
    let rows: Vec<PlantRecord> = read_rows(&csv);
    let truth = rows.iter().map(|r| r.x0).collect();
    let _ = std::fs::remove_dir_all(&dir);
    (seen, truth, p)
}

#[test]
fn measurement_noise_is_seeded_and_reaches_the_published_states_only() {
    let noise = ["--angle-noise", "0.01", "--noise-seed", "3"];
    let (a, truth, p) = run("noise-a", &noise);
    assert!(a.len() >= 100, "only {} states seen", a.len());
    // No controller: the true plant stays at rest.
    assert!(truth.iter().all(|x| (x - REST).abs() < 1e-12));
    let dev: Vec<f64> = a.values().map(|x| x - REST).collect();
    let n = dev.len() as f64;
    let mean = dev.iter().sum::<f64>() / n;
    let std = (dev.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(mean.abs() < 0.004, "mean {mean}");
    assert!((0.007..0.013).contains(&std), "std {std}");
    assert_eq!(p.noise.measurement, [0.01, 0.0]);
    // The same seed gives the same noise on every state both runs saw.
    let (b, _, _) = run("noise-b", &noise);
    let common: Vec<u64> = a.keys().filter(|k| b.contains_key(k)).copied().collect();
    assert!(common.len() >= 50, "{}", common.len());
    for k in common {
        assert_eq!(a[&k], b[&k], "seq {k}");
    }
}

#[test]
fn process_noise_moves_the_true_state_and_scale_changes_the_plant() {
    let (_, truth, p) = run(
        "process-noise",
        &["--torque-noise", "0.5", "--scale", "damping=1.2"],
    );
    let moved = truth.iter().map(|x| (x - REST).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-4, "the true state did not move: {moved}");
    assert!((p.parameters["damping"] - 0.6).abs() < 1e-12, "{p:#?}");
    assert_eq!(p.parameters["inertia"], 1.0);
    assert_eq!(p.noise.input, [0.5]);
}

/// `--process-noise Q` (the campaign's: the speed's random walk, rad/s per sqrt(s)) is recorded
/// as the torque disturbance it is, `J Q / sqrt(h)` of the true inertia and the plant step.
#[test]
fn process_noise_is_recorded_as_the_equivalent_torque_noise() {
    let (_, truth, p) = run(
        "process-noise-q",
        &["--process-noise", "0.05", "--scale", "inertia=2"],
    );
    let moved = truth.iter().map(|x| (x - REST).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-5, "the true state did not move: {moved}");
    assert_eq!(p.parameters["inertia"], 2.0);
    let sd = controller::noise::process_noise_torque(2.0, 0.05, 1.0 / 1000.0);
    assert_eq!(p.noise.input, [sd]);
}
