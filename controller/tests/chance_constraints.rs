//! Chance constraints (`[[constraint]]`) against independent truths: Monte Carlo of the gPC
//! surrogate and of the true ODE, the unconstrained MPC, the true plant in closed loop, closed
//! forms; and the fallbacks of the real-time path (infeasible hard constraints, softened plans,
//! the box QP's refusal).

use controller::config::{Config, QpKind};
use controller::model::REST_ANGLE;
use controller::model::{Drivetrain, Model};
use controller::mpc::{
    closed_loop, closed_loop_with, mpc_shooting, AnyMpc, ClosedLoopSpec, Disturbances, Mode,
    MpcSettings,
};
use controller::ocp::{
    computed_torque, ChanceConstraint, ConstrainedState, ConstraintMethod, ConstraintRows, Ramp,
    Shooting, Tightening,
};
use controller::pce::{GridKind, Method};
use controller::propagate::{simulate, PiecewiseLinear};
use controller::setup::{self, Uncertainty};
use rand::SeedableRng;
use rayon::prelude::*;

const SPEED_LIMIT: &str = "[[constraint]]\nstate = \"speed\"\nupper = 1.95\nprobability = 0.95\n\
                           from = 2.5\nuntil = 4.0\n";

fn spec(duration: f64, rest_angle: f64) -> ClosedLoopSpec {
    ClosedLoopSpec {
        duration,
        plant_hz: 1000.0,
        control_hz: 100.0,
        rest_angle,
    }
}

fn cfg(toml: &str) -> Config {
    Config::from_toml(toml).unwrap_or_else(|e| panic!("{e}\n{toml}"))
}

/// Mean and standard deviation of a sample.
fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
    )
}

/// The moment method's estimate of P(speed <= bound) at a shooting node against 10^5 Monte
/// Carlo samples of the gPC surrogate (the degree-3 expansion evaluated at random rest angles)
/// and of the true ODE (RK4 of the drivetrain at those rest angles under the same plan), at the
/// real-time default's OCP linearised at the computed torque from a measured state. The bounds
/// lie 0.5, 1, 1.5 and 2 standard deviations above the mean. Printed for the README.
#[test]
fn the_moment_estimate_of_the_probability_agrees_with_monte_carlo() {
    let config = Config::paper();
    let mut s = mpc_shooting(&config, Mode::Robust).unwrap();
    let x0 = [1.0, 0.0];
    s.set_initial_state(x0);
    s.set_time_offset(0.0);
    let grid = s.grid();
    let model = setup::model(&config);
    let u: Vec<f64> = computed_torque(&grid, &model.nominal_parameters(), 0.0)
        .into_iter()
        .map(|v| v.clamp(-3.0, 3.0))
        .collect();
    let unc = Uncertainty::from_config(&config).unwrap();
    let m = &config.mpc;
    let chaos = setup::chaos(
        &unc,
        setup::Expansion {
            degree: m.degree,
            nodes: m.nodes,
            method: Method::Projection,
            grid: GridKind::Tensor,
        },
    )
    .unwrap();
    let dist = unc.dists[0];
    let n = 100_000;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let xi: Vec<f64> = (0..n).map(|_| dist.sample_standard(&mut rng)).collect();
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: grid.spacing(),
        knots: &u,
    };
    let tg = s.time_grid();
    let per = tg.steps / grid.intervals;
    // The true speeds at every shooting node, per sample.
    let runs: Vec<Vec<[f64; 2]>> = xi
        .par_iter()
        .map(|&x| {
            let mut p = model.nominal_parameters();
            p[REST_ANGLE] = dist.to_physical(x);
            simulate(&model, &p, x0, &input, tg)
        })
        .collect();
    for (node, state) in [(10, ConstrainedState::SPEED), (20, ConstrainedState::SPEED)] {
        let probe = ChanceConstraint {
            state,
            upper: Some(0.0),
            lower: None,
            probability: 0.9,
            method: ConstraintMethod::Moment,
            tightening: Tightening::Cantelli,
            from: f64::NEG_INFINITY,
            until: f64::INFINITY,
            samples: 0,
            slack_weight: None,
        };
        let c = s.collocation();
        let mut rows = ConstraintRows::new(&[probe], grid, (2, 1), c.nodes(), c.basis_len());
        s.linearise(&u);
        rows.build(s.local_blocks(), s.collocation(), grid, &Ramp, 0.0);
        let g = rows.groups().iter().position(|g| g.node == node).unwrap();
        let (mean, std) = rows.moments_of(g);
        // The surrogate's coefficients at the node: eq. (15) on the node values.
        let colloc = s.collocation();
        let coef: Vec<f64> = (0..colloc.basis_len())
            .map(|i| {
                (0..colloc.nodes())
                    .map(|j| {
                        let mut pj = model.nominal_parameters();
                        pj[REST_ANGLE] = colloc.params[j][REST_ANGLE];
                        colloc.map[(i, j)] * simulate(&model, &pj, x0, &input, tg)[node * per][1]
                    })
                    .sum()
            })
            .collect();
        let surrogate: Vec<f64> = xi
            .iter()
            .map(|&x| chaos.basis.evaluate(&coef, &[x]))
            .collect();
        let ode: Vec<f64> = runs.iter().map(|r| r[node * per][1]).collect();
        let (ms, ss) = mean_std(&surrogate);
        let (mo, so) = mean_std(&ode);
        let se = std / (n as f64).sqrt();
        println!(
            "node {node} (t = {:.1} s), speed: gPC mean {mean:.5} std {std:.5}; surrogate MC {ms:.5} \
             / {ss:.5}; ODE MC {mo:.5} / {so:.5}",
            grid.knot_time(node)
        );
        // The surrogate's moments are eq. (6)'s exactly: within 4 standard errors.
        assert!((ms - mean).abs() < 4.0 * se, "{ms} vs {mean}");
        assert!((ss - std).abs() < 4.0 * se * 1.5, "{ss} vs {std}");
        // The true ODE's: the same within 4 standard errors and the truncation of degree 3.
        assert!((mo - mean).abs() < 4.0 * se + 1e-3, "{mo} vs {mean}");
        assert!((so - std).abs() < 6.0 * se + 1e-3, "{so} vs {std}");
        for lambda in [0.5, 1.0, 1.5, 2.0] {
            let b = mean + lambda * std;
            let frac = |v: &[f64]| v.iter().filter(|&&x| x <= b).count() as f64 / n as f64;
            let (ps, po) = (frac(&surrogate), frac(&ode));
            let cantelli = Tightening::Cantelli.probability(lambda);
            let gauss = Tightening::Gaussian.probability(lambda);
            println!(
                "  bound mean + {lambda} std = {b:.4}: P(holds) Cantelli >= {cantelli:.4}, \
                 Gaussian {gauss:.4}; Monte Carlo surrogate {ps:.4}, ODE {po:.4}"
            );
            // A proportion's standard error is at most 0.5 / sqrt(n) = 0.0016.
            let pse = 0.5 / (n as f64).sqrt();
            // The surrogate's probability is the ODE's: the expansion resolves the tail.
            assert!((ps - po).abs() < 0.01, "{ps} vs {po}");
            // Cantelli's bound holds for every distribution with these moments: below both.
            assert!(cantelli <= ps + 3.0 * pse && cantelli <= po + 3.0 * pse);
        }
    }
}

/// A bound that never binds (a speed limit of 1000 rad/s; a window after the run) gives exactly
/// the unconstrained plan in every cycle and the same closed loop to the last bit: every step is
/// solved by the unconstrained QP on the same data.
#[test]
fn a_bound_that_never_binds_gives_exactly_the_unconstrained_plan() {
    // The unconstrained MPC on the QP the constrained one uses (the default with constraints).
    let mut free = Config::paper();
    free.mpc.qp = QpKind::Clarabel;
    let states = closed_loop(&free, Mode::Robust, spec(4.0, 1.0))
        .unwrap()
        .samples;
    for toml in [
        "[[constraint]]\nstate = \"speed\"\nupper = 1000.0\n",
        "[[constraint]]\nstate = \"angle_error\"\nlower = -1e3\nmethod = \"nodes\"\n",
        "[[constraint]]\nstate = \"speed\"\nupper = 0.5\nfrom = 50.0\n",
    ] {
        let c = cfg(toml);
        for mode in [Mode::Robust, Mode::Nominal] {
            let (mut a, mut b) = (
                AnyMpc::from_config(&free, mode).unwrap(),
                AnyMpc::from_config(&c, mode).unwrap(),
            );
            for [t, x, v] in &states {
                let (oa, ob) = (a.cycle(*t, [*x, *v]), b.cycle(*t, [*x, *v]));
                assert!(oa.solved && ob.solved);
                assert_eq!(a.plan(), b.plan(), "{toml} {mode:?} at t = {t}");
                assert_eq!(ob.softened, 0);
            }
        }
        for mode in [Mode::Robust, Mode::Nominal] {
            let (x, y) = (
                closed_loop(&free, mode, spec(10.0, 0.9)).unwrap(),
                closed_loop(&c, mode, spec(10.0, 0.9)).unwrap(),
            );
            assert_eq!(x.cost.to_bits(), y.cost.to_bits(), "{toml} {mode:?}");
            let v = y.violation.expect("measured against the constraint");
            assert!(!v.any && v.violating_steps == 0, "{v:?}");
        }
    }
}

/// The speed limit of `configs/speed_limit.toml` in closed loop on the true plant (rest angle
/// 0.9, from rest, measurement noise): the unconstrained robust MPC exceeds it while catching up,
/// the constrained one keeps every plant step in the window below it, at a tracking price.
#[test]
fn the_speed_limit_holds_where_the_unconstrained_mpc_breaks_it() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/speed_limit.toml"
    ))
    .unwrap();
    let limited = cfg(&text);
    assert_eq!(
        limited.chance_constraints(),
        cfg(SPEED_LIMIT).chance_constraints(),
        "the test's copy is the file's constraint"
    );
    let noise = Disturbances {
        seed: 5,
        angle_noise: 1e-3,
        speed_noise: 1e-2,
        ..Disturbances::default()
    };
    let mut free = limited.clone();
    free.constraint.clear();
    let s = spec(6.0, 0.9);
    let c = closed_loop_with(&limited, Mode::Robust, s, &noise).unwrap();
    let u =
        controller::mpc::closed_loop_with_parameters(&free, Mode::Robust, s, &noise, &[]).unwrap();
    let vc = c.violation.expect("constrained run measured");
    assert!(!vc.any, "constrained: {vc:?}");
    assert_eq!(vc.steps, 1500, "plant steps in [2.5, 4) at 1 kHz");
    assert_eq!(c.failed_cycles, 0);
    // The same plant without the constraint, measured against it by hand: it breaks the limit.
    let mut peak = f64::NEG_INFINITY;
    for [t, _, v] in &u.samples {
        if (2.5..4.0).contains(t) {
            peak = peak.max(*v);
        }
    }
    assert!(peak > 2.0, "unconstrained peak speed {peak}");
    assert!(
        c.cost > u.cost,
        "the constraint costs tracking: {} vs {}",
        c.cost,
        u.cost
    );
}

/// A hard constraint that cannot hold (speed below -50 rad/s from 2.5 s on): the cycles whose
/// horizon reaches the window fail without a panic, the controller cycle publishes the shifted
/// previous plan with the status `infeasible_shifted` and counts it; a soft one instead softens
/// the plan (status `softened`), and the plant flags the command it holds.
#[test]
fn infeasible_hard_constraints_fall_back_and_soft_ones_soften() {
    use controller::runtime::plant::{PlantCore, PlantSettings};
    use controller::runtime::{ControllerCycle, CycleSettings, MpcPlanner};
    use shm_types::{SolverStatus, StatusFlags};
    for (weight, want) in [
        ("0", SolverStatus::InfeasibleShifted),
        ("1e4", SolverStatus::Softened),
    ] {
        let c = cfg(&format!(
            "[[constraint]]\nstate = \"speed\"\nupper = -50.0\nfrom = 2.5\nslack_weight = {weight}\n"
        ));
        let planner = MpcPlanner::from_config(&c, Mode::Robust).unwrap();
        // No budget and no state age: the statuses must not depend on the machine's load.
        let settings = CycleSettings {
            budget_ns: u64::MAX / 4,
            max_state_age_ns: u64::MAX / 4,
            ..CycleSettings::default()
        };
        let mut cycle = ControllerCycle::new(planner, settings);
        let mut plant = PlantCore::new(
            Drivetrain::new(c.plant),
            c.plant.to_vec(),
            [1.0, 0.0],
            PlantSettings {
                step: 1e-3,
                command_timeout_ns: u64::MAX / 4,
                limits: [(-10.0, 10.0)],
                safe_input: [0.0],
            },
        );
        let mut statuses = Vec::new();
        for _ in 1..=60u64 {
            let now = controller::runtime::clock::monotonic_ns();
            let s = plant.measure(now, [0.0; 2], StatusFlags::NONE, 1);
            let cmd = *cycle
                .on_state(&s, s.timestamp_ns)
                .expect("a command, shifted or not");
            statuses.push(cmd.status().unwrap());
            plant.accept(&cmd, s.timestamp_ns).unwrap();
            assert_eq!(
                plant.flags().contains(StatusFlags::CONSTRAINT_SOFTENED),
                cmd.status() == Some(SolverStatus::Softened)
            );
            for _ in 0..10 {
                plant.step(controller::runtime::clock::monotonic_ns());
            }
        }
        // Horizons end before 2.5 s until t = 0.5 s: solved; from then on the window is in reach.
        assert!(
            statuses[..50].iter().all(|s| *s == SolverStatus::Ok),
            "{statuses:?}"
        );
        assert!(statuses[50..].iter().all(|s| *s == want), "{statuses:?}");
        let k = cycle.counters();
        if want == SolverStatus::InfeasibleShifted {
            assert_eq!(
                (k.plans_failed, k.plans_infeasible, k.plans_softened),
                (10, 10, 0)
            );
            let o = cycle.planner().last_outcome().unwrap();
            assert!(o.infeasible && !o.solved);
        } else {
            assert_eq!(
                (k.plans_failed, k.plans_infeasible, k.plans_softened),
                (0, 0, 10)
            );
            let o = cycle.planner().last_outcome().unwrap();
            assert!(o.softened > 0 && o.max_slack > 40.0, "{o:?}");
        }
    }
}

/// The nominal MPC imposes the constraint on its single prediction: with the true rest angle
/// equal to the nominal one it keeps the plant within a limit that it breaks unconstrained (up to
/// what happens between its shooting nodes); with another rest angle its prediction is wrong and
/// the plant breaks the limit anyway, which the robust MPC does not.
#[test]
fn the_nominal_mpc_constrains_its_one_prediction() {
    let limit = "[[constraint]]\nstate = \"speed\"\nupper = 1.75\nfrom = 2.5\nuntil = 4.0\n";
    let c = cfg(limit);
    let free = Config::paper();
    let nominal = std::f64::consts::FRAC_PI_2;
    let excess = |cfg: &Config, mode, theta0| {
        let r = closed_loop(cfg, mode, spec(5.0, theta0)).unwrap();
        let v = controller::mpc::closed_loop_with_parameters(
            cfg,
            mode,
            spec(5.0, theta0),
            &Disturbances::default(),
            &[],
        )
        .unwrap();
        assert_eq!(r.cost, v.cost);
        r.violation.map(|v| v.max_excess)
    };
    let mut measured = c.clone();
    measured.constraint[0].slack_weight = Some(1e4);
    let constrained = excess(&c, Mode::Nominal, nominal).unwrap();
    let unconstrained = {
        // The free nominal MPC measured against the limit: its samples at 100 Hz.
        let r = closed_loop(&free, Mode::Nominal, spec(5.0, nominal)).unwrap();
        r.samples
            .iter()
            .filter(|s| (2.5..4.0).contains(&s[0]))
            .fold(0.0f64, |m, s| m.max(s[2] - 1.75))
    };
    assert!(
        unconstrained > 0.05,
        "free nominal exceeds 1.75 by {unconstrained}"
    );
    assert!(
        constrained < 0.02,
        "constrained nominal exceeds it by {constrained}"
    );
    let low = 0.9;
    let nominal_low = excess(&c, Mode::Nominal, low).unwrap();
    let robust_low = excess(&c, Mode::Robust, low).unwrap();
    assert!(nominal_low > 0.05, "nominal at {low}: {nominal_low}");
    assert_eq!(robust_low, 0.0, "robust at {low}");
}

/// The box QP cannot impose constraints: a file that asks for both is refused by the loader
/// (the error names `mpc.qp`), so by every command with exit code 2 (`controller run`,
/// `controller campaign`, `gpc config`); a `Config` built in code with both is refused when its
/// MPC is built.
#[test]
fn the_box_qp_refuses_constraints() {
    let text = format!("[mpc]\nqp = \"box\"\n{SPEED_LIMIT}");
    let e = Config::from_toml(&text).expect_err("refused");
    assert!(e.to_string().contains("mpc.qp"), "{e}");
    assert!(e.to_string().contains("box bounds only"), "{e}");
    let mut c = cfg(SPEED_LIMIT);
    c.mpc.qp = QpKind::Box;
    let e = AnyMpc::from_config(&c, Mode::Robust)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("mpc.qp"), "{e}");
    assert!(e.to_string().contains("box bounds only"), "{e}");
    // Without the key, a file with constraints gets Clarabel, which imposes them.
    let default = cfg(SPEED_LIMIT);
    assert_eq!(default.mpc.qp, QpKind::Clarabel);
    AnyMpc::from_config(&default, Mode::Robust).expect("the default QP takes constraints");
    let dir = std::env::temp_dir().join(format!("gpc-chance-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("box.toml");
    std::fs::write(&path, format!("[mpc]\nqp = \"box\"\n{SPEED_LIMIT}")).unwrap();
    for args in [
        vec!["run", "--channel", "chance-box-refused", "--config"],
        vec![
            "campaign",
            "--draws",
            "1",
            "--out",
            "unused.json",
            "--config",
        ],
        vec!["gpc", "config", "--config"],
    ] {
        let (program, mut a) = match args[0] {
            "gpc" => (env!("CARGO_BIN_EXE_gpc"), args[1..].to_vec()),
            _ => (env!("CARGO_BIN_EXE_controller"), args.clone()),
        };
        a.push(path.to_str().unwrap());
        let o = std::process::Command::new(program)
            .args(&a)
            .current_dir(&dir)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains("mpc.qp"), "{a:?}: {err}");
        assert!(err.contains("box bounds only"), "{a:?}: {err}");
        assert!(!dir.join("unused.json").exists());
    }
}

/// Offline (`gpc ocp`'s solver) on the real-time default's 2 s horizon from rest at 1.0: the
/// constrained optimum holds every group (soft and hard alike), the unconstrained optimum
/// breaks them, and the constraint costs: K rises.
#[test]
fn the_offline_optimum_holds_its_constraints() {
    use controller::ocp::{ChanceConstrained, ClarabelQp, GaussNewton, SqpOptions};
    for weight in ["1e4", "0"] {
        let c = cfg(&format!(
            "[[constraint]]\nstate = \"speed\"\nupper = 1.2\nprobability = 0.9\nslack_weight = {weight}\n"
        ));
        let mut s = mpc_shooting(&c, Mode::Robust).unwrap();
        s.set_initial_state([1.0, 0.0]);
        let grid = s.grid();
        let n = grid.knots();
        let mut sqp = GaussNewton::new(s, ClarabelQp::new(n), -3.0, 3.0, SqpOptions::default());
        let mut free_u = vec![0.5; n];
        let free = sqp.solve(&mut free_u);
        assert!(free.status.is_optimal(), "{free:?}");
        let chaos = MpcSettings::from_config(&c)
            .unwrap()
            .chaos(Mode::Robust)
            .unwrap();
        let mut chance =
            ChanceConstrained::new(&c.chance_constraints(), &sqp.shooting, &chaos).unwrap();
        let mut u = vec![0.5; n];
        let report = chance.solve(
            &mut sqp,
            &mut u,
            &Ramp,
            SqpOptions {
                max_iterations: 200,
                ..SqpOptions::default()
            },
        );
        assert!(report.status.is_optimal(), "{report:?}");
        assert!(report.max_violation < 1e-6, "{report:?}");
        assert!(report.cost > free.cost, "{} vs {}", report.cost, free.cost);
        // The unconstrained optimum breaks the constraint.
        sqp.shooting.linearise(&free_u);
        chance.build_rows(&sqp, &Ramp, 0.0);
        assert!(
            chance.rows().max_violation() > 0.05,
            "{}",
            chance.rows().max_violation()
        );
    }
}

/// Controller cycles at or after `from` whose measured angle error leaves `[-half, half]`.
fn outside_band(samples: &[[f64; 3]], from: f64, half: f64) -> usize {
    use controller::ocp::Reference;
    samples
        .iter()
        .filter(|s| s[0] >= from && (s[1] - Ramp.value(s[0])[0]).abs() > half)
        .count()
}

/// A two-sided band on the angle error over an open window (the first constraint a user
/// writes from the docs), and the same band as two one-sided tables, by the moment and the
/// quantile method: the tightened band is
/// empty at the far end of the horizon, where the predicted spread is widest. Against the
/// unconstrained robust MPC of the same plant (rest angle 0.9, 10 s, the exact in-process
/// loop), the constrained controller must leave the band no more often and cost at most 1.5x
/// its tracking cost and energy: a constraint that the plant keeps must not make it worse.
#[test]
fn a_two_sided_band_over_an_open_window_does_no_worse_than_no_constraint() {
    const BAND: &str = "[[constraint]]\nstate = \"angle_error\"\nlower = -0.3\nupper = 0.3\n\
                        probability = 0.9\nfrom = 3.0\n";
    const SIDES: &str = "[[constraint]]\nstate = \"angle_error\"\nlower = -0.3\n\
                         probability = 0.95\nfrom = 3.0\n\n[[constraint]]\n\
                         state = \"angle_error\"\nupper = 0.3\nprobability = 0.95\nfrom = 3.0\n";
    let run = |toml: &str| closed_loop(&cfg(toml), Mode::Robust, spec(10.0, 0.9)).unwrap();
    let free = run("[mpc]\nqp = \"clarabel\"\n");
    let free_out = outside_band(&free.samples, 3.0, 0.3);
    let cases = [("band", BAND), ("two sides", SIDES)]
        .into_iter()
        .flat_map(|(name, toml)| {
            ["moment", "quantile"].map(|method| {
                let tables = toml.replace(
                    "from = 3.0\n",
                    &format!("from = 3.0\nmethod = \"{method}\"\n"),
                );
                (format!("{name}, {method}"), tables)
            })
        });
    for (name, toml) in cases {
        let r = run(&toml);
        let out = outside_band(&r.samples, 3.0, 0.3);
        eprintln!(
            "{name}: cost {:.3} (free {:.3}), energy {:.3} (free {:.3}), cycles outside the \
             band {out} (free {free_out}), softened {} of {}",
            r.cost, free.cost, r.energy, free.energy, r.softened_cycles, r.cycles
        );
        assert!(
            out <= free_out,
            "{name}: {out} cycles outside against {free_out}"
        );
        assert!(
            r.cost <= 1.5 * free.cost,
            "{name}: cost {} against {}",
            r.cost,
            free.cost
        );
        assert!(
            r.energy <= 1.5 * free.energy,
            "{name}: energy {} against {}",
            r.energy,
            free.energy
        );
    }
}

/// The quantile method against Cantelli's moment method on the speed limit at p = 0.8, over
/// twelve plants at the prior's twelve quantile midpoints of the rest angle (no noise, 6 s,
/// the exact in-process loop): both keep the fraction of violating plant steps in the window
/// within 1 - p, the quantile method at least a quarter of it (calibrated, not only safe), and
/// it pays less than half of Cantelli's price over the unconstrained MPC's median cost, where
/// Cantelli's `kappa = 2` for every distribution makes it brake for spreads the expansion
/// never reaches.
#[test]
fn the_quantile_method_keeps_the_limit_for_less_than_cantelli() {
    let prior = controller::paper::paper_rest_angle();
    let angles: Vec<f64> = (0..12)
        .map(|k| prior.to_physical(2.0 * (k as f64 + 0.5) / 12.0 - 1.0))
        .collect();
    let limit = |method: &str| {
        let c = SPEED_LIMIT.replace("0.95", "0.8");
        cfg(&format!("{c}method = \"{method}\"\n"))
    };
    let run = |c: &Config| -> (f64, Vec<f64>) {
        let runs: Vec<_> = angles
            .par_iter()
            .map(|&a| closed_loop(c, Mode::Robust, spec(6.0, a)).unwrap())
            .collect();
        // The free run has no constraints to measure (0 / 0).
        let (steps, bad) = runs.iter().fold((0, 0), |(s, b), r| {
            let v = r.violation.unwrap_or_default();
            (s + v.steps, b + v.violating_steps)
        });
        (
            bad as f64 / steps as f64,
            runs.iter().map(|r| r.cost).collect(),
        )
    };
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        0.5 * (v[5] + v[6])
    };
    let (moment, moment_cost) = run(&limit("moment"));
    let (quantile, quantile_cost) = run(&limit("quantile"));
    let mut free = limit("moment");
    free.constraint.clear();
    let free_cost = median(run(&free).1);
    let (mc, qc) = (median(moment_cost), median(quantile_cost));
    eprintln!(
        "violating steps: moment {moment:.4}, quantile {quantile:.4}; median cost: free \
         {free_cost:.4}, moment {mc:.4}, quantile {qc:.4}"
    );
    assert!(moment <= 0.2 && quantile <= 0.2, "{moment}, {quantile}");
    // Calibrated, not only safe: at least a quarter of what p allows (Cantelli: none).
    assert!(quantile >= 0.25 * 0.2, "quantile {quantile}");
    assert!(
        qc - free_cost < 0.5 * (mc - free_cost),
        "price of safety: quantile {} against moment {}",
        qc - free_cost,
        mc - free_cost
    );
}

/// The adaptive MPC replaces the prior by its posterior, so the quantile method's samples of
/// the prior would tighten for the wrong distribution: the controller refuses to build, naming
/// the key.
#[test]
fn the_adaptive_mpc_refuses_the_quantile_method() {
    let c = cfg(&format!("{SPEED_LIMIT}method = \"quantile\"\n"));
    let e = AnyMpc::from_config(&c, Mode::Adaptive)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("constraint.method"), "{e}");
    assert!(AnyMpc::from_config(&c, Mode::Robust).is_ok());
    assert!(AnyMpc::from_config(&c, Mode::Nominal).is_ok());
}
