//! The `gpc` command line: its JSON outputs and exit codes.

use std::path::PathBuf;
use std::process::Command;

fn gpc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gpc"))
        .args(args)
        .output()
        .expect("gpc runs")
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gpc-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn json(path: &PathBuf) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn propagate_writes_moments_and_monte_carlo() {
    let out = temp("moments.json");
    let plot = temp("fig.svg");
    let o = gpc(&[
        "propagate",
        "--mc",
        "200",
        "--out",
        out.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(&out);
    let t = v["t"].as_array().unwrap();
    assert_eq!(t.len(), 1001);
    assert_eq!(v["basis_size"], 5);
    assert_eq!(v["nodes"], 5);
    for key in ["mean", "std", "mc_mean", "mc_std"] {
        assert_eq!(v[key].as_array().unwrap().len(), 2, "{key}");
        assert_eq!(v[key][0].as_array().unwrap().len(), 1001, "{key}");
    }
    // The initial angle is the mean rest angle pi/2, its spread that of U(pi/4, 3pi/4).
    assert!((v["mean"][0][0].as_f64().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let std0 = std::f64::consts::FRAC_PI_2 / 12f64.sqrt();
    assert!((v["std"][0][0].as_f64().unwrap() - std0).abs() < 1e-12);
    assert!(std::fs::read_to_string(&plot).unwrap().contains("<svg"));
}

#[test]
fn propagate_accepts_several_uncertain_parameters_of_any_family() {
    let cfg = temp("multi.toml");
    std::fs::write(
        &cfg,
        r#"
[[uncertain]]
parameter = "inertia"
distribution = "beta"
alpha = 2.0
beta = 3.0
low = 0.8
high = 1.2
[[uncertain]]
parameter = "damping"
distribution = "gamma"
shape = 3.0
scale = 0.1
loc = 0.2
basis = "arbitrary"
[[uncertain]]
parameter = "rest_angle"
distribution = "normal"
mean = 1.6
std = 0.1
[gpc]
degree = 3
nodes = 4
"#,
    )
    .unwrap();
    let out = temp("multi.json");
    let o = gpc(&[
        "propagate",
        "--config",
        cfg.to_str().unwrap(),
        "--mc",
        "300",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(&out);
    assert_eq!(v["basis_size"], 20); // C(3 + 3, 3)
    assert_eq!(v["nodes"], 64);
    // Monte Carlo of 300 samples agrees with the expansion's mean at the end within 5 standard errors.
    let k = 1000;
    let (m, mc, s) = (
        v["mean"][0][k].as_f64().unwrap(),
        v["mc_mean"][0][k].as_f64().unwrap(),
        v["mc_std"][0][k].as_f64().unwrap(),
    );
    assert!((m - mc).abs() < 5.0 * s / 300f64.sqrt(), "{m} vs {mc}");
}

#[test]
fn bad_input_exits_2_and_names_the_key() {
    let cases = [
        ("[plant]\nmass = 1.0\n", "mass"),
        ("[[uncertain]]\nparameter = \"colour\"\ndistribution = \"uniform\"\nlow = 0\nhigh = 1\n", "uncertain[0].parameter"),
        ("[[uncertain]]\nparameter = \"damping\"\ndistribution = \"uniform\"\nlow = 2\nhigh = 1\n", "low"),
        ("[[uncertain]]\nparameter = \"damping\"\ndistribution = \"normal\"\nmean = 1\nstd = -1\n", "std"),
        ("[gpc]\ndegree = 8\nnodes = 5\n", "gpc.nodes"),
        ("[time]\nhorizon = -10\n", "time.horizon"),
        ("[ocp]\nepsilon = 1.0\n", "ocp.epsilon"),
        ("[ocp]\ntorque_min = 5\ntorque_max = 10\n", "ocp.torque_min"),
        ("[ocp]\nintervals = 0\n", "ocp.intervals"),
        ("[plant]\nstiffness = inf\n", "plant.stiffness"),
        ("[ocp]\nreference = \"wavy\"\n", "ocp.reference"),
        ("[gpc]\ncoupling = \"coupled\"\n[ocp]\nreference = \"free\"\n", "ocp.reference"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let cfg = temp(&format!("bad{i}.toml"));
        std::fs::write(&cfg, text).unwrap();
        for cmd in ["propagate", "ocp"] {
            let out = temp("never.json");
            let o = gpc(&[
                cmd,
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ]);
            assert_eq!(o.status.code(), Some(2), "{cmd} {text}");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains(key), "{cmd}: {err} should name {key}");
        }
    }
    let o = gpc(&[
        "propagate",
        "--config",
        "/nonexistent/file.toml",
        "--out",
        "/tmp/x.json",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let o = gpc(&["frobnicate"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(gpc(&["--help"]).status.success());
}

#[test]
fn ocp_reports_both_policies_and_the_robust_one_always_rotates() {
    let out = temp("ocp.json");
    let o = gpc(&["ocp", "--samples", "500", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(&out);
    assert_eq!(v["u"].as_array().unwrap().len(), 41);
    let (k, k_ct) = (
        v["K"].as_f64().unwrap(),
        v["K_computed_torque"].as_f64().unwrap(),
    );
    assert!(k < 0.5 * k_ct, "{k} vs {k_ct}");
    assert_eq!(v["mc"]["samples"], 500);
    assert_eq!(v["mc"]["optimal"]["rotating"].as_f64().unwrap(), 1.0);
    assert!(v["mc"]["computed_torque"]["rotating"].as_f64().unwrap() < 1.0);
    assert!(v["iterations"].as_u64().unwrap() >= 1);
    assert!(v["solve_seconds"].as_f64().unwrap() > 0.0);
    for u in v["u"].as_array().unwrap() {
        let u = u.as_f64().unwrap();
        assert!((-10.0..=10.0).contains(&u));
    }
}

/// Section IV.B: the reference as a decision variable, the expected end state held at eq. (29)'s
/// value at T = 10.
#[test]
fn ocp_with_a_free_reference_meets_the_expected_end_state() {
    let cfg = temp("free.toml");
    std::fs::write(&cfg, "[ocp]\nreference = \"free\"\n").unwrap();
    let out = temp("free.json");
    let o = gpc(&[
        "ocp",
        "--config",
        cfg.to_str().unwrap(),
        "--samples",
        "500",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(&out);
    assert_eq!(v["reference"], "free");
    assert_eq!(v["status"], "Converged", "{v:#}");
    let end: Vec<f64> = v["end_state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let pi = std::f64::consts::PI;
    assert!((end[0] - 5.0 * pi).abs() < 1e-12 && (end[1] - pi / 2.0).abs() < 1e-12);
    assert!(v["end_state_violation"].as_f64().unwrap() < 1e-8);
    assert!(v["K"].as_f64().unwrap() < v["K_computed_torque"].as_f64().unwrap());
    assert_eq!(v["mc"]["optimal"]["rotating"].as_f64().unwrap(), 1.0);
}

#[test]
fn table1_writes_eighty_rows_with_the_published_values() {
    let out = temp("table1.json");
    let o = gpc(&[
        "table1",
        "--samples",
        "100",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = json(&out)["rows"].as_array().unwrap().clone();
    assert_eq!(rows.len(), 80);
    for r in &rows {
        for key in [
            "scenario", "method", "coupling", "d", "q", "rmse", "ise", "paper",
        ] {
            assert!(!r[key].is_null(), "{key} missing in {r}");
        }
        assert!(r["d"].as_u64() < r["q"].as_u64());
    }
    assert_eq!(
        gpc(&["table1", "--samples", "1", "--out", "/tmp/x.json"])
            .status
            .code(),
        Some(2)
    );
}
