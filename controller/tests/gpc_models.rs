//! `gpc propagate` on any model: the CSTR's gPC moments against Monte Carlo, decoupled and
//! coupled, the drivetrain's numbers as before, and the `[input]` keys of each model refused
//! with exit 2 naming the key.

use controller::documents::gpc::PropagateDoc;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gpc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gpc"))
        .args(args)
        .output()
        .expect("gpc runs")
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gpc-models-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(path: &Path) -> PropagateDoc {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn cstr_toml() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml")).unwrap()
}

/// `configs/cstr.toml` with `extra` appended, written to a file named `name`.
fn cstr_with(name: &str, extra: &str) -> PathBuf {
    let path = temp(name);
    std::fs::write(&path, format!("{}\n{extra}\n", cstr_toml())).unwrap();
    path
}

/// Runs `gpc propagate` and returns its JSON; panics with stderr on failure.
fn propagate(config: Option<&Path>, mc: usize, out: &str) -> PropagateDoc {
    let out = temp(out);
    let mc = mc.to_string();
    let mut args = vec!["propagate", "--mc", &mc, "--out", s(&out)];
    if let Some(c) = config {
        args.extend(["--config", s(c)]);
    }
    let o = gpc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    json(&out)
}

/// The series `key` of the document (`mean`, `std`, `mc_mean`, `mc_std`).
fn series<'a>(v: &'a PropagateDoc, key: &str) -> &'a [Vec<f64>] {
    match key {
        "mean" => &v.mean,
        "std" => &v.std,
        "mc_mean" => v.mc_mean.as_deref().expect("mc_mean"),
        "mc_std" => v.mc_std.as_deref().expect("mc_std"),
        _ => panic!("no series {key}"),
    }
}

fn at(v: &PropagateDoc, key: &str, s: usize, k: usize) -> f64 {
    series(v, key)[s][k]
}

/// The CSTR of `configs/cstr.toml` (alpha, beta uniform, 5 x 5 Gauss nodes, degree 4) under
/// its default constant input, `[mpc] initial_input` = (F 5 1/h, Q_dot 0 kJ/h), over its
/// default grid, one MPC horizon (0.1 h) in steps of 0.001 h: at the end the gPC mean of every
/// state lies within 4 Monte Carlo standard errors of the 20000-sample mean (sigma / sqrt(n),
/// sigma the sample std), and the gPC std within 3% of the sample std. The relative standard
/// error of a sample std is sqrt((kappa - 1) / (4 n)); the states are smooth monotone
/// functions of two bounded uniforms, platykurtic (kappa < 3), so below 0.5% at n = 20000:
/// 3% is more than 5 of them and leaves the degree-4 truncation its share (measured: 0.4%).
/// Decoupled and coupled alike; the JSON names the model and its states in order.
#[test]
fn cstr_propagation_agrees_with_monte_carlo_decoupled_and_coupled() {
    let n = 20000usize;
    for coupling in ["decoupled", "coupled"] {
        let config = cstr_with(
            &format!("cstr-{coupling}.toml"),
            &format!("[gpc]\ncoupling = \"{coupling}\""),
        );
        let v = propagate(Some(&config), n, &format!("cstr-{coupling}.json"));
        assert_eq!(v.model, "cstr");
        assert_eq!(serde_json::to_value(v.coupling).unwrap(), coupling);
        assert_eq!(v.states, ["C_a", "C_b", "T_R", "T_K"]);
        assert_eq!(v.input, [5.0, 0.0]);
        assert_eq!(v.time_unit, "h");
        let t = &v.t;
        assert_eq!(t.len(), 101, "0.1 h in steps of 0.001 h");
        assert!((t[100] - 0.1).abs() < 1e-12);
        assert_eq!(v.basis_size, 15);
        assert_eq!(v.nodes, 25);
        for key in ["mean", "std", "mc_mean", "mc_std"] {
            assert_eq!(series(&v, key).len(), 4, "{key}");
        }
        // The initial state is do-mpc's x0 for every parameter value.
        let x0 = [0.8, 0.5, 134.14, 130.0];
        for (s, &x) in x0.iter().enumerate() {
            assert!((at(&v, "mean", s, 0) - x).abs() < 1e-12, "state {s}");
            assert!(at(&v, "std", s, 0) < 1e-9, "state {s}");
        }
        let k = 100;
        for s in 0..4 {
            let (m, mc) = (at(&v, "mean", s, k), at(&v, "mc_mean", s, k));
            let (sd, mc_sd) = (at(&v, "std", s, k), at(&v, "mc_std", s, k));
            let se = mc_sd / (n as f64).sqrt();
            assert!(mc_sd > 0.0, "{coupling} state {s}: no spread");
            assert!(
                (m - mc).abs() < 4.0 * se,
                "{coupling} state {s}: gPC mean {m} vs Monte Carlo {mc} (se {se})"
            );
            assert!(
                (sd - mc_sd).abs() < 0.03 * mc_sd,
                "{coupling} state {s}: gPC std {sd} vs Monte Carlo {mc_sd}"
            );
        }
    }
}

/// `[input] values` and `[time]` given: the input is held (a cooled reactor ends colder than
/// the uncooled default) and the grid is the one given.
#[test]
fn cstr_takes_its_inputs_and_time_grid_from_the_config() {
    let config = cstr_with(
        "cstr-cooled.toml",
        "[input]\nvalues = [20.0, -4000.0]\n[time]\nhorizon = 0.05\nstep = 0.0005",
    );
    let cooled = propagate(Some(&config), 100, "cstr-cooled.json");
    assert_eq!(cooled.input, [20.0, -4000.0]);
    let t = &cooled.t;
    assert_eq!(t.len(), 101);
    assert!((t[100] - 0.05).abs() < 1e-12);
    let config = cstr_with("cstr-short.toml", "[time]\nhorizon = 0.05\nstep = 0.0005");
    let uncooled = propagate(Some(&config), 100, "cstr-short.json");
    assert!(at(&cooled, "mean", 2, 100) < at(&uncooled, "mean", 2, 100) - 1.0);
}

/// The drivetrain's numbers as before `gpc propagate` ran any model: the end-time moments of
/// the paper's default and of `configs/coupled.toml`, and the Monte Carlo mean, as commit
/// fcc36ff's binary wrote them (bit for bit on the machine that measured them; 1e-12 relative
/// leaves another platform's libm its last bits).
#[test]
fn the_drivetrains_propagation_is_unchanged() {
    let v = propagate(None, 300, "paper.json");
    assert_eq!(v.model, "drivetrain");
    assert_eq!(v.states, ["angle", "speed"]);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
    let k = 1000;
    assert!(close(at(&v, "mean", 0, k), 25.95351595022465));
    assert!(close(at(&v, "mean", 1, k), 3.57898897686979));
    assert!(close(at(&v, "std", 0, k), 1.2629312526886498));
    assert!(close(at(&v, "std", 1, k), 0.06097131474274582));
    let coupled = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/coupled.toml");
    let v = propagate(Some(Path::new(coupled)), 300, "coupled.json");
    assert_eq!(serde_json::to_value(v.coupling).unwrap(), "coupled");
    assert!(close(at(&v, "mean", 0, k), 25.953515950224602));
    assert!(close(at(&v, "mean", 1, k), 3.5789889768697853));
    assert!(close(at(&v, "mc_mean", 0, k), 25.953380950023035));
}

/// Exit 2 naming the key: the drivetrain's `torque` for the CSTR, `values` of the wrong
/// length, non-finite or outside `[mpc]`'s bounds, `values` for the drivetrain.
#[test]
fn bad_inputs_exit_2_naming_the_key() {
    let cases = [
        (
            cstr_with("bad0.toml", "[input]\ntorque = 1.0"),
            "input.torque",
        ),
        (
            cstr_with("bad1.toml", "[input]\nvalues = [5.0]"),
            "input.values",
        ),
        (
            cstr_with("bad2.toml", "[input]\nvalues = [5.0, 0.0, 1.0]"),
            "input.values",
        ),
        (
            cstr_with("bad3.toml", "[input]\nvalues = [5.0, nan]"),
            "input.values[1]",
        ),
        (
            cstr_with("bad4.toml", "[input]\nvalues = [200.0, 0.0]"),
            "input.values[0]",
        ),
        (
            cstr_with("bad5.toml", "[time]\nhorizon = -1.0"),
            "time.horizon",
        ),
        (
            {
                let p = temp("bad6.toml");
                std::fs::write(&p, "[input]\nvalues = [1.0]\n").unwrap();
                p
            },
            "input.values",
        ),
    ];
    for (config, key) in cases {
        let out = temp("never.json");
        let o = gpc(&["propagate", "--config", s(&config), "--out", s(&out)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{key}: {err}");
        assert!(err.contains(key), "{err} should name {key}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let out = temp("never.json");
    let o = gpc(&[
        "propagate",
        "--config",
        s(&cstr_with("ok.toml", "")),
        "--mc",
        "0",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--mc"));
}
