//! The example configurations in `configs/` and `gpc config`.
//!
//! Every file passes `gpc config --config F`, whose output reads back to the same configuration
//! and prints itself again; each is also used the way its comment and the README use it (with
//! fast flags), so that an example that stops working fails here.

use controller::campaign::DrawResult;
use controller::campaign::{CampaignDoc, Kind};
use controller::config::{Config, QpKind};
use controller::mpc::{closed_loop_with, AnyMpc, ClosedLoopSpec, Disturbances, Mode};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The files this test knows; a new file in `configs/` must be added here (and used below).
const FILES: [&str; 9] = [
    "adaptive.toml",
    "clarabel_qp.toml",
    "coupled.toml",
    "cstr.toml",
    "free_reference.toml",
    "paper.toml",
    "speed_limit.toml",
    "three_parameters.toml",
    "two_parameters.toml",
];

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn config_path(name: &str) -> PathBuf {
    configs_dir().join(name)
}

fn load(name: &str) -> Config {
    Config::load(Some(&config_path(name))).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn run(exe: &str, args: &[&str]) -> Output {
    Command::new(exe)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{exe}: {e}"))
}

fn gpc(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_gpc"), args)
}

/// `gpc ocp --config cfg --samples 20 --out out`.
fn gpc_ocp(cfg: &Path, out: &Path) -> Output {
    gpc(&[
        "ocp",
        "--config",
        s(cfg),
        "--samples",
        "20",
        "--out",
        s(out),
    ])
}

fn stdout_of(o: &Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what}: {}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).expect("utf-8")
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gpc-configs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A campaign's document, as its type.
fn campaign(path: &Path) -> CampaignDoc {
    controller::runtime::report::read_report(path).unwrap_or_else(|e| panic!("{e:#}"))
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `gpc config --config F` succeeds, its output is the loaded configuration, and that output
/// read back prints the identical text.
fn effective(path: Option<&Path>) -> String {
    let mut args = vec!["config"];
    if let Some(p) = path {
        args.extend(["--config", s(p)]);
    }
    let text = stdout_of(&gpc(&args), &format!("gpc {args:?}"));
    let loaded = Config::load(path).unwrap();
    let parsed = Config::from_toml(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(
        parsed, loaded,
        "{path:?}: the printed configuration differs\n{text}"
    );
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let again = temp(&format!("again-{n}.toml"));
    std::fs::write(&again, &text).unwrap();
    let text2 = stdout_of(
        &gpc(&["config", "--config", s(&again)]),
        "gpc config (again)",
    );
    assert_eq!(text2, text, "{path:?}: the output does not print itself");
    text
}

#[test]
fn every_example_is_known_and_round_trips_through_gpc_config() {
    let mut found: Vec<String> = std::fs::read_dir(configs_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    assert_eq!(
        found, FILES,
        "configs/ holds other files than this test uses"
    );
    for name in FILES {
        effective(Some(&config_path(name)));
    }
}

#[test]
fn gpc_config_without_a_file_is_the_paper_and_paper_toml_writes_out_exactly_that() {
    let defaults = effective(None);
    assert_eq!(Config::from_toml(&defaults).unwrap(), Config::paper());
    // pi/4 and 3 pi/4 of the paper's uncertain rest angle survive the text exactly.
    let u = &Config::from_toml(&defaults).unwrap().uncertain;
    assert_eq!(u.len(), 1);
    assert_eq!(u[0].low, Some(std::f64::consts::FRAC_PI_4));
    assert_eq!(u[0].high, Some(3.0 * std::f64::consts::FRAC_PI_4));
    assert_eq!(effective(Some(&config_path("paper.toml"))), defaults);
    // A bad file: exit 2 naming the key, nothing on stdout.
    let bad = temp("bad.toml");
    std::fs::write(&bad, "[mpc]\nnodes = 0\n").unwrap();
    let o = gpc(&["config", "--config", s(&bad)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("mpc.nodes"));
    assert!(o.stdout.is_empty());
    let o = gpc(&["config", "--config", s(&temp("missing.toml"))]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn paper_toml_propagates_like_no_config() {
    let (a, b) = (temp("paper-a.json"), temp("paper-b.json"));
    let cfg = config_path("paper.toml");
    stdout_of(
        &gpc(&["propagate", "--config", s(&cfg), "--out", s(&a)]),
        "propagate",
    );
    stdout_of(&gpc(&["propagate", "--out", s(&b)]), "propagate");
    assert_eq!(json(&a), json(&b));
}

#[test]
fn free_reference_solves_section_iv_b() {
    let out = temp("free.json");
    let cfg = config_path("free_reference.toml");
    stdout_of(&gpc_ocp(&cfg, &out), "gpc ocp");
    let v = json(&out);
    assert_eq!(v["reference"], "free");
    assert!(v["end_state_violation"].as_f64().unwrap() < 1e-6, "{v}");
    assert!(v["K"].as_f64().unwrap() < v["K_computed_torque"].as_f64().unwrap());
}

#[test]
fn two_parameters_propagate_and_control_over_both() {
    let cfg = load("two_parameters.toml");
    let names: Vec<&str> = cfg.uncertain.iter().map(|u| u.parameter.as_str()).collect();
    assert_eq!(names, ["rest_angle", "damping"]);
    assert_eq!((cfg.mpc.degree, cfg.mpc.nodes), (3, 5));

    let out = temp("two.json");
    let path = config_path("two_parameters.toml");
    stdout_of(
        &gpc(&[
            "propagate",
            "--config",
            s(&path),
            "--mc",
            "100",
            "--out",
            s(&out),
        ]),
        "gpc propagate",
    );
    let v = json(&out);
    assert_eq!(v["basis_size"], 15, "C(2 + 4, 2)");
    assert_eq!(v["nodes"], 25, "5 x 5");
    // At t = 0 the angle's spread is the rest angle's alone: U(pi/4, 3 pi/4).
    let std0 = std::f64::consts::FRAC_PI_2 / 12f64.sqrt();
    assert!((v["std"][0][0].as_f64().unwrap() - std0).abs() < 1e-12);

    // The robust MPC plans over the 25 nodes of both parameters.
    let mut mpc = AnyMpc::from_config(&cfg, Mode::Robust).unwrap();
    let outcome = mpc.cycle(0.0, [1.2, 0.0]);
    assert!(outcome.solved, "{outcome:?}");
    assert_eq!(mpc.plan().len(), cfg.mpc.intervals + 1);
    assert!(mpc
        .plan()
        .iter()
        .all(|u| (cfg.mpc.torque_min..=cfg.mpc.torque_max).contains(u)));
}

#[test]
fn adaptive_widens_the_posterior_as_its_comment_says() {
    let cfg = load("adaptive.toml");
    assert_eq!(cfg.adaptive.speed_process, 0.05);
    let noisy = Disturbances {
        seed: 3,
        angle_noise: 0.001,
        speed_noise: 0.01,
        ..Disturbances::default()
    };
    let spec = ClosedLoopSpec {
        duration: 3.0,
        plant_hz: 1000.0,
        control_hz: 100.0,
        rest_angle: 0.9,
    };
    let width = |cfg: &Config| {
        let r = closed_loop_with(cfg, Mode::Adaptive, spec, &noisy).unwrap();
        let last = r.estimates.last().copied().expect("estimates");
        assert!(last[2] <= 0.9 && 0.9 <= last[3], "truth outside {last:?}");
        assert!(
            r.final_angle > r.samples[0][1] + 3.0,
            "the loop does not rotate"
        );
        last[3] - last[2]
    };
    let (wide, sharp) = (width(&cfg), width(&Config::paper()));
    assert!(
        wide > 1.5 * sharp,
        "99% width {wide} against the default's {sharp}"
    );

    // The README's campaign with it.
    let out = temp("adaptive-campaign.json");
    let o = run(
        env!("CARGO_BIN_EXE_controller"),
        &[
            "campaign",
            "--config",
            s(&config_path("adaptive.toml")),
            "--draws",
            "1",
            "--duration",
            "2",
            "--scenario",
            "100:3",
            "--controllers",
            "adaptive",
            "--angle-noise",
            "0.001",
            "--speed-noise",
            "0.01",
            "--out",
            s(&out),
        ],
    );
    stdout_of(&o, "controller campaign");
    let doc = campaign(&out);
    let draws = &doc.scenarios[0]
        .get(Kind::Adaptive)
        .expect("adaptive")
        .draws;
    assert_eq!(draws.len(), 1);
    assert!(draws[0].estimate.is_some(), "{:?}", draws[0]);
}

#[test]
fn clarabel_qp_builds_the_clarabel_solver_and_tracks() {
    let cfg = load("clarabel_qp.toml");
    assert_eq!(
        AnyMpc::from_config(&cfg, Mode::Robust).unwrap().qp(),
        Some(QpKind::Clarabel)
    );
    assert_eq!(
        AnyMpc::from_config(&Config::paper(), Mode::Robust)
            .unwrap()
            .qp(),
        Some(QpKind::Box)
    );
    let out = temp("clarabel-campaign.json");
    let o = run(
        env!("CARGO_BIN_EXE_controller"),
        &[
            "campaign",
            "--config",
            s(&config_path("clarabel_qp.toml")),
            "--draws",
            "2",
            "--duration",
            "6",
            "--scenario",
            "100:3",
            "--controllers",
            "robust",
            "--out",
            s(&out),
        ],
    );
    stdout_of(&o, "controller campaign");
    let doc = campaign(&out);
    for d in &doc.scenarios[0].get(Kind::Robust).expect("robust").draws {
        assert_eq!(d.rotated, Some(true), "{d:?}");
        assert_eq!(d.failed_cycles, 0, "{d:?}");
    }
}

#[test]
fn coupled_propagates_with_the_coupled_method() {
    let cfg = load("coupled.toml");
    assert_eq!(cfg.gpc.coupling, controller::propagate::Coupling::Coupled);
    controller::setup::offline_coupled_ocp(&cfg).unwrap();
    let out = temp("coupled.json");
    stdout_of(
        &gpc(&[
            "propagate",
            "--config",
            s(&config_path("coupled.toml")),
            "--out",
            s(&out),
        ]),
        "gpc propagate",
    );
    let v = json(&out);
    assert_eq!(v["t"].as_array().unwrap().len(), 1001);
    // p = q (degree 4 on 5 nodes): the coupled moments equal the decoupled ones (footnote 2),
    // and they move: scenario 2 rotates.
    let dec = temp("decoupled.json");
    stdout_of(&gpc(&["propagate", "--out", s(&dec)]), "gpc propagate");
    let d = json(&dec);
    let last = |v: &serde_json::Value| v["mean"][0].as_array().unwrap().last().unwrap().as_f64();
    let (c_end, d_end) = (last(&v).unwrap(), last(&d).unwrap());
    assert!((c_end - d_end).abs() < 1e-6, "{c_end} vs {d_end}");
    assert!(c_end > 2.0 * std::f64::consts::PI, "{c_end}");
}

/// The campaign draws both uncertain parameters of `two_parameters.toml` and every draw's
/// record carries them.
/// Two draws of a `duration`-second robust campaign at 50 Hz, +-3 on config `name`.
fn robust_campaign_draws(name: &str, duration: u32, out: &str) -> Vec<DrawResult> {
    let out = temp(out);
    let duration = duration.to_string();
    let o = run(
        env!("CARGO_BIN_EXE_controller"),
        &[
            "campaign",
            "--config",
            s(&config_path(name)),
            "--draws",
            "2",
            "--duration",
            &duration,
            "--scenario",
            "50:3",
            "--controllers",
            "robust",
            "--out",
            s(&out),
        ],
    );
    stdout_of(&o, "controller campaign");
    let mut doc = campaign(&out);
    let draws = doc.scenarios[0]
        .results
        .slot_mut(Kind::Robust)
        .take()
        .expect("the robust draws")
        .draws;
    assert_eq!(draws.len(), 2);
    draws
}

#[test]
fn two_parameters_campaign_draws_both() {
    let draws = robust_campaign_draws("two_parameters.toml", 2, "two-campaign.json");
    for d in &draws {
        let p = &d.parameters;
        assert_eq!(p.len(), 2, "{d:?}");
        assert_eq!(Some(p["rest_angle"]), d.rest_angle);
        let damping = p["damping"];
        assert!((0.3..=0.7).contains(&damping), "{damping}");
        assert!(d.violation.is_none(), "no constraints, no violation: {d:?}");
    }
    assert_ne!(
        draws[0].parameters["damping"],
        draws[1].parameters["damping"]
    );
}

/// `three_parameters.toml` as its comment says: 20 basis functions on 4 x 4 x 4 nodes, offline
/// and in the robust MPC, and a campaign that draws all three parameters of the plant.
#[test]
fn three_parameters_propagate_control_and_campaign_over_all_three() {
    let cfg = load("three_parameters.toml");
    let names: Vec<&str> = cfg.uncertain.iter().map(|u| u.parameter.as_str()).collect();
    assert_eq!(names, ["rest_angle", "damping", "stiffness"]);

    let out = temp("three.json");
    let path = config_path("three_parameters.toml");
    stdout_of(
        &gpc(&["propagate", "--config", s(&path), "--out", s(&out)]),
        "gpc propagate",
    );
    let v = json(&out);
    assert_eq!(v["basis_size"], 20, "C(3 + 3, 3)");
    assert_eq!(v["nodes"], 64, "4 x 4 x 4");

    let mut mpc = AnyMpc::from_config(&cfg, Mode::Robust).unwrap();
    assert_eq!(mpc.nodes(), 64);
    let outcome = mpc.cycle(0.0, [1.2, 0.0]);
    assert!(outcome.solved, "{outcome:?}");
    assert!(mpc
        .plan()
        .iter()
        .all(|u| (cfg.mpc.torque_min..=cfg.mpc.torque_max).contains(u)));

    let draws = robust_campaign_draws("three_parameters.toml", 1, "three-campaign.json");
    for d in &draws {
        let p = &d.parameters;
        assert_eq!(p.len(), 3, "{d:?}");
        let stiffness = p["stiffness"];
        assert!((0.8..=1.2).contains(&stiffness), "{stiffness}");
    }
}

/// `speed_limit.toml` as its comment and the README use it: offline, the chance-constrained
/// optimum holds the limit at every shooting node of the window, by its moments and by Monte
/// Carlo on the true model (at least the target probability per node), and its plot is written;
/// the campaign with every constraint controller at two probabilities records the violations
/// per draw and per controller (summaries consistent with the draws) and draws the calibration
/// plot.
#[test]
fn speed_limit_holds_offline_and_its_campaign_records_violations() {
    let path = config_path("speed_limit.toml");
    let cfg = load("speed_limit.toml");
    assert_eq!(cfg.constraint.len(), 1);
    let (ocp, plot) = (temp("limit-ocp.json"), temp("limit-ocp.svg"));
    stdout_of(
        &gpc(&[
            "ocp",
            "--config",
            s(&path),
            "--samples",
            "300",
            "--out",
            s(&ocp),
            "--plot",
            s(&plot),
        ]),
        "gpc ocp",
    );
    let v = json(&ocp);
    let c = &v["constraints"][0];
    assert_eq!(c["state"], "speed");
    assert!(c["largest_value"].as_f64().unwrap() <= 1e-6, "{c}");
    let nodes = c["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 6, "shooting nodes at 2.5, 2.75, ..., 3.75 s");
    for n in nodes {
        assert!(n["mc_fraction_satisfied"].as_f64().unwrap() >= 0.95, "{n}");
        let (m, sd) = (n["mean"].as_f64().unwrap(), n["std"].as_f64().unwrap());
        assert!(m + 19f64.sqrt() * sd <= 1.95 + 1e-6, "{n}");
    }
    assert!(std::fs::metadata(&plot).unwrap().len() > 1000);

    let (out, cal) = (temp("limit-campaign.json"), temp("limit-calibration.svg"));
    let o = run(
        env!("CARGO_BIN_EXE_controller"),
        &[
            "campaign",
            "--config",
            s(&path),
            "--draws",
            "3",
            "--duration",
            "4.5",
            "--scenario",
            "100:3",
            "--controllers",
            "robust,robust-mean,robust-nodes,nominal,robust-unconstrained",
            "--probability",
            "0.9",
            "--probability",
            "0.95",
            "--angle-noise",
            "0.001",
            "--speed-noise",
            "0.01",
            "--out",
            s(&out),
            "--calibration-plot",
            s(&cal),
        ],
    );
    let table = stdout_of(&o, "controller campaign");
    assert!(table.contains("plant steps violating"), "{table}");
    let doc = campaign(&out);
    let scenarios = &doc.scenarios;
    assert_eq!(scenarios.len(), 2);
    for (sc, p) in scenarios.iter().zip([0.9, 0.95]) {
        assert_eq!(sc.probability, Some(p));
        for key in [
            "robust",
            "robust_mean",
            "robust_nodes",
            "nominal",
            "robust_unconstrained",
        ] {
            let c = sc.controller(key).unwrap_or_else(|| panic!("{key}"));
            let draws = &c.draws;
            assert_eq!(draws.len(), 3);
            let (mut any, mut steps, mut bad, mut worst) = (0, 0u64, 0u64, 0.0f64);
            for d in draws {
                let w = d.violation.unwrap_or_else(|| panic!("{key}: {d:?}"));
                for v in [w.time_fraction, w.max_excess] {
                    assert!(v.is_finite(), "{key}: {d:?}");
                }
                any += usize::from(w.any);
                steps += w.steps as u64;
                bad += w.violating_steps as u64;
                worst = worst.max(w.max_excess);
                assert_eq!(w.steps, 1500, "plant steps in [2.5, 4) at 1 kHz");
                assert!(d.softened_cycles.is_some() && d.infeasible_cycles.is_some());
            }
            let sum = c.violation.expect("the violation summary");
            assert_eq!(sum.draws_fraction, any as f64 / 3.0);
            assert_eq!(sum.time_fraction, bad as f64 / steps as f64);
            assert_eq!(sum.max_excess, worst);
        }
    }
    assert!(std::fs::metadata(&cal).unwrap().len() > 1000);
}

/// `cstr.toml` as its comment uses it: `controller closed-loop` runs do-mpc's example. The
/// nominal MPC on the nominal plant brings C_b to its setpoint 0.6 and holds T_R below do-mpc's
/// 140 degC limit (do-mpc's own nominal MPC: C_b 0.6000, T_R at most 139.99); the robust gPC
/// MPC on a corner plant completes every cycle.
#[test]
fn cstr_runs_do_mpcs_example_in_closed_loop() {
    let run_of = |mode: &str, set: &[&str]| -> serde_json::Value {
        let out = temp(&format!("cstr-{mode}.json"));
        let config = config_path("cstr.toml");
        let mut args = vec!["closed-loop", "--config", s(&config)];
        args.extend(["--mode", mode, "--out", s(&out)]);
        for v in set {
            args.extend(["--set", v]);
        }
        stdout_of(
            &run(env!("CARGO_BIN_EXE_controller"), &args),
            "controller closed-loop",
        );
        json(&out)["run"].clone()
    };
    let nominal = run_of("nominal", &[]);
    let states: Vec<Vec<f64>> = serde_json::from_value(nominal["x"].clone()).unwrap();
    assert_eq!(states.len(), 50);
    let last = states.last().unwrap();
    assert!((last[1] - 0.6).abs() < 0.01, "C_b at the end: {last:?}");
    let hottest = states.iter().map(|x| x[2]).fold(f64::MIN, f64::max);
    assert!(hottest < 140.0, "T_R reached {hottest}");
    assert_eq!(nominal["failed_cycles"], 0);
    let corner = run_of("robust", &["alpha=0.95", "beta=0.9"]);
    assert_eq!(corner["failed_cycles"], 0);
    assert_eq!(corner["x"].as_array().unwrap().len(), 50);
}

/// Every shipped drivetrain example's offline OCP converges (the two- and three-parameter
/// problems need about 100 and 200 Gauss-Newton iterations, within the default limit).
#[test]
fn the_multi_parameter_ocps_converge() {
    for name in ["two_parameters.toml", "three_parameters.toml"] {
        let out = temp(&format!("converge-{name}.json"));
        let path = config_path(name);
        stdout_of(&gpc_ocp(&path, &out), "gpc ocp");
        let v = json(&out);
        assert_eq!(v["status"], "Converged", "{name}: {v}");
    }
}

/// A solve that stops at `[ocp] max_iterations` writes its last iterate, says so and exits 1.
#[test]
fn an_ocp_stopped_at_its_iteration_limit_exits_1() {
    let (cfg, out) = (temp("limit-10.toml"), temp("limit-10.json"));
    std::fs::write(&cfg, "[ocp]\nmax_iterations = 10\n").unwrap();
    let o = gpc_ocp(&cfg, &out);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("did not converge") && err.contains("max_iterations"),
        "{err}"
    );
    let v = json(&out);
    assert_eq!(
        (v["status"].as_str(), v["iterations"].as_u64()),
        (Some("MaxIterations"), Some(10))
    );
    std::fs::write(&cfg, "[ocp]\nmax_iterations = 0\n").unwrap();
    let o = gpc(&["ocp", "--config", s(&cfg), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("ocp.max_iterations"));
}
