//! The `gpc` command line: its JSON outputs and exit codes.

use controller::documents::gpc::{OcpDoc, OcpSolverDoc, PropagateDoc, Table1Doc};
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

/// The document at `path`, read back as its type.
fn json<T: serde::de::DeserializeOwned>(path: &PathBuf) -> T {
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
    let v: PropagateDoc = json(&out);
    let t = &v.t;
    assert_eq!(t.len(), 1001);
    assert_eq!(v.basis_size, 5);
    assert_eq!(v.nodes, 5);
    let series = [
        ("mean", Some(&v.mean)),
        ("std", Some(&v.std)),
        ("mc_mean", v.mc_mean.as_ref()),
        ("mc_std", v.mc_std.as_ref()),
    ];
    for (key, s) in series {
        let s = s.unwrap_or_else(|| panic!("{key} missing"));
        assert_eq!(s.len(), 2, "{key}");
        assert_eq!(s[0].len(), 1001, "{key}");
    }
    // The initial angle is the mean rest angle pi/2, its spread that of U(pi/4, 3pi/4).
    assert!((v.mean[0][0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let std0 = std::f64::consts::FRAC_PI_2 / 12f64.sqrt();
    assert!((v.std[0][0] - std0).abs() < 1e-12);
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
    let v: PropagateDoc = json(&out);
    assert_eq!(v.basis_size, 20); // C(3 + 3, 3)
    assert_eq!(v.nodes, 64);
    // Monte Carlo of 300 samples agrees with the expansion's mean at the end within 5 standard errors.
    let k = 1000;
    let (m, mc, s) = (
        v.mean[0][k],
        v.mc_mean.as_ref().unwrap()[0][k],
        v.mc_std.as_ref().unwrap()[0][k],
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
    let v: OcpDoc = json(&out);
    assert_eq!(v.solve.u.len(), 41);
    let (k, k_ct) = (v.k, v.k_computed_torque);
    assert!(k < 0.5 * k_ct, "{k} vs {k_ct}");
    assert_eq!(v.mc.samples, 500);
    assert_eq!(v.mc.optimal.rotating, 1.0);
    assert!(v.mc.computed_torque.rotating < 1.0);
    assert!(v.iterations >= 1);
    assert!(v.solve.solve_seconds > 0.0);
    for &u in &v.solve.u {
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
    let v: OcpDoc = json(&out);
    let OcpSolverDoc::FreeReference {
        reference,
        end_state: end,
        end_state_violation,
        ..
    } = &v.solver
    else {
        panic!("not the free reference's document: {v:#?}");
    };
    assert_eq!(reference, "free");
    assert_eq!(v.solve.status, "Converged", "{v:#?}");
    let pi = std::f64::consts::PI;
    assert!((end[0] - 5.0 * pi).abs() < 1e-12 && (end[1] - pi / 2.0).abs() < 1e-12);
    assert!(*end_state_violation < 1e-8);
    assert!(v.k < v.k_computed_torque);
    assert_eq!(v.mc.optimal.rotating, 1.0);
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
    let rows = json::<Table1Doc>(&out).rows;
    assert_eq!(rows.len(), 80);
    for r in &rows {
        // Every key is present (the type requires "scenario", "method", "coupling", "d", "q")
        // and no number is null (read as NaN).
        for (key, x) in [("rmse", r.rmse), ("ise", r.ise), ("paper", r.paper)] {
            assert!(!x.is_nan(), "{key} missing in {r:?}");
        }
        assert!(r.d < r.q);
    }
    assert_eq!(
        gpc(&["table1", "--samples", "1", "--out", "/tmp/x.json"])
            .status
            .code(),
        Some(2)
    );
}
