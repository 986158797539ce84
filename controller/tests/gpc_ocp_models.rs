//! `gpc ocp` on a setpoint model: the CSTR's robust and nominal MPC plans from do-mpc's x0,
//! each checked by Monte Carlo over the prior, and those Monte Carlo numbers against a
//! simulation of this test's own.

use controller::config::Config;
use controller::documents::gpc::{PlanDoc, SetpointOcpDoc};
use controller::model::{Cstr, FromParameters, Model};
use controller::propagate::{simulate, PiecewiseLinear, TimeGrid};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::process::Command;

const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gpc-ocp-models-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// One trajectory of the CSTR of `cstr.toml` at (alpha, beta) under the plan `u` (knots 0.005
/// h apart), on the OCP's grid: 20 intervals of 5 RK4 steps.
fn run(model: &Cstr, alpha: f64, beta: f64, u: &[f64]) -> Vec<[f64; 4]> {
    let mut p = model.nominal_parameters();
    p[0] = alpha;
    p[1] = beta;
    model.prepare(&mut p);
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: 0.005,
        knots: u,
    };
    simulate(
        model,
        &p,
        [0.8, 0.5, 134.14, 130.0],
        &input,
        TimeGrid::new(0.1, 0.001),
    )
}

/// `gpc ocp --config configs/cstr.toml`: both plans inside the input bounds with finite costs;
/// the nominal one converged; the robust plan (T_R <= 140 as a chance constraint) breaks the
/// bound on no more of the 2000 prior draws than the nominal plan, which breaks it on some
/// (the constraint matters here). The Monte Carlo numbers against this test's own: the nominal
/// plan's setpoint cost at the nominal parameters recomputed (eps q (C_b - 0.6)^2 by the
/// trapezoid rule: to 1e-9), and below the MPC's own cost of that plan, which adds the
/// input-rate terms (within 10%); and its fraction of draws over 140 degC against 4000 draws
/// of another generator, within 4 standard errors of the difference of two proportions.
#[test]
fn cstr_ocp_robust_plan_breaks_t_r_no_more_often_than_the_nominal_plan() {
    let out = temp("cstr-ocp.json");
    let plot = temp("cstr-ocp.svg");
    let o = Command::new(env!("CARGO_BIN_EXE_gpc"))
        .args([
            "ocp",
            "--config",
            CONFIG,
            "--samples",
            "2000",
            "--seed",
            "3",
        ])
        .args([
            "--out",
            out.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(std::fs::read_to_string(&plot).unwrap().contains("<svg"));
    let v: SetpointOcpDoc = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v.model, "cstr");
    assert_eq!(v.mc.samples, 2000);
    let doc = |plan: &str| -> &PlanDoc {
        match plan {
            "robust" => &v.robust,
            "nominal" => &v.nominal,
            _ => panic!("no plan {plan}"),
        }
    };
    let violated = |plan: &str| {
        let c = &doc(plan).constraints[0];
        assert_eq!(c.state, "T_R");
        assert_eq!(c.side, "upper");
        assert_eq!(c.bound, 140.0);
        c.mc_sample_fraction_violated
    };
    for plan in ["robust", "nominal"] {
        let p = doc(plan);
        let u = &p.u;
        assert_eq!(u.len(), 21 * 2, "{plan}");
        for (k, u) in u.iter().enumerate() {
            let (lo, hi) = [(5.0, 100.0), (-8500.0, 0.0)][k % 2];
            assert!((lo..=hi).contains(u), "{plan} knot {k}: {u}");
        }
        for (key, x) in [
            ("cost", p.cost),
            ("mc_cost_mean", p.mc_cost_mean),
            ("mc_cost_std", p.mc_cost_std),
            ("nominal_parameters_cost", p.nominal_parameters_cost),
        ] {
            assert!(x.is_finite() && x >= 0.0, "{plan} {key}: {x}");
        }
        assert!(p.solved, "{plan}");
    }
    assert!(v.nominal.converged);
    let (robust, nominal) = (violated("robust"), violated("nominal"));
    assert!(robust <= nominal, "robust {robust} vs nominal {nominal}");
    assert!(
        nominal > 0.02,
        "the nominal plan keeps T_R below 140 anyway: {nominal}"
    );

    // This test's own simulation of the nominal plan.
    let cfg = Config::load(Some(std::path::Path::new(CONFIG))).unwrap();
    let model = Cstr::from_parameters(&cfg.parameter_vector());
    let u = v.nominal.u.clone();
    let x = run(&model, 1.0, 1.0, &u);
    let stage = |x: &[f64; 4]| 0.5 * 400.0 * (x[1] - 0.6).powi(2);
    let n = x.len();
    let cost = 0.001
        * (x[1..n - 1].iter().map(stage).sum::<f64>() + 0.5 * (stage(&x[0]) + stage(&x[n - 1])));
    let reported = v.nominal.nominal_parameters_cost;
    assert!(
        (cost - reported).abs() < 1e-9 * cost,
        "{cost} vs {reported}"
    );
    let planned = v.nominal.cost;
    assert!(
        cost <= planned && cost > 0.9 * planned,
        "{cost} vs {planned}"
    );
    let mut rng = rand::rngs::StdRng::seed_from_u64(12345);
    let draws = 4000;
    let over = (0..draws)
        .filter(|_| {
            let (alpha, beta) = (rng.random_range(0.95..=1.05), rng.random_range(0.9..=1.1));
            run(&model, alpha, beta, &u)[1..]
                .iter()
                .any(|x| x[2] > 140.0)
        })
        .count() as f64
        / draws as f64;
    let se = (over * (1.0 - over) * (1.0 / draws as f64 + 1.0 / 2000.0)).sqrt();
    assert!(
        (over - nominal).abs() < 4.0 * se,
        "nominal plan over 140 degC: gpc {nominal} vs this test {over} (se {se})"
    );
}

/// Bad input on a setpoint model exits 2 naming the flag or key, before any solve.
#[test]
fn cstr_ocp_bad_input_exits_2_naming_it() {
    let bad = temp("torque.toml");
    let text = std::fs::read_to_string(CONFIG).unwrap();
    std::fs::write(&bad, format!("{text}\n[input]\ntorque = 1.0\n")).unwrap();
    let out = temp("never.json");
    for (args, key) in [
        (vec!["--config", CONFIG, "--samples", "0"], "--samples"),
        (vec!["--config", bad.to_str().unwrap()], "input.torque"),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_gpc"))
            .arg("ocp")
            .args(&args)
            .args(["--out", out.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(key), "{err} should name {key}");
    }
    assert!(!out.exists());
}

/// The largest change between two plans of the CSTR, each input relative to its range.
fn plan_change(a: &[f64], b: &[f64]) -> f64 {
    let range = [95.0, 8500.0];
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(i, (a, b))| (a - b).abs() / range[i % 2])
        .fold(0.0, f64::max)
}

/// `gpc ocp --config configs/cstr.toml` converges for both plans, the robust one (whose full
/// real-time iteration oscillates: a two-cycle with full steps only) too, and each plan is a
/// fixed point of the MPC's full-step real-time iteration, a KKT point of its OCP. Checked on
/// the solver's own MPC ([`converge`], which `gpc ocp` runs: the same plans as its JSON): one
/// more cycle at t = 0 from do-mpc's x0 at the plan changes it by less than 1e-9 of an input's
/// range (the two-cycle's steps were 1.6e-2), at the same cost.
#[test]
fn cstr_ocp_plans_are_fixed_points_of_the_real_time_iteration() {
    use controller::mpc::{AnyMpc, Mode, MpcSettings};
    use controller::ocp::Setpoint;
    use controller::offline::setpoint::converge;
    let out = temp("cstr-fixed-point.json");
    let o = Command::new(env!("CARGO_BIN_EXE_gpc"))
        .args(["ocp", "--config", CONFIG, "--samples", "50"])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let v: SetpointOcpDoc = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let cfg = Config::load(Some(std::path::Path::new(CONFIG))).unwrap();
    let settings = MpcSettings::<Cstr, Setpoint<4>, 4, 2>::for_model(&cfg).unwrap();
    let x0 = [0.8, 0.5, 134.14, 130.0];
    let build =
        |mode| AnyMpc::<Cstr, Setpoint<4>, 4, 2, 4, 5>::from_settings(&settings, mode).unwrap();
    for (mode, p) in [(Mode::Robust, &v.robust), (Mode::Nominal, &v.nominal)] {
        assert!(p.converged && !p.two_cycle && p.solved, "{mode:?}");
        assert!(p.last_change < 1e-9, "{mode:?}: {}", p.last_change);
        let mut mpc = build(mode);
        let plan = converge(&mut mpc, settings.problem.bounds, x0);
        assert!(plan.converged, "{mode:?}");
        assert_eq!(plan.cycles, p.cycles, "{mode:?}");
        assert!(
            plan_change(&plan.u, &p.u) < 1e-12,
            "{mode:?}: not the JSON's plan"
        );
        mpc.set_plan(&plan.u);
        let outcome = mpc.cycle(0.0, x0);
        assert!(outcome.solved, "{mode:?}");
        let change = plan_change(mpc.plan(), &plan.u);
        assert!(
            change < 1e-9,
            "{mode:?}: one more cycle moves the plan by {change}"
        );
        assert!(
            (outcome.cost - p.cost).abs() <= 1e-12 * p.cost,
            "{mode:?}: {} vs {}",
            outcome.cost,
            p.cost
        );
    }
    // The robust iteration oscillates (a two-cycle with full steps only), the nominal does not.
    assert!(v.robust.accelerated_from.is_some());
    assert!(v.nominal.accelerated_from.is_none());
}
