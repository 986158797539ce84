//! Repeats exactly what the `rti_default` benchmark times, for instruction-count profiling
//! (`valgrind --tool=callgrind`), and prints the cost, gradient and Hessian of the first
//! evaluation so that two builds can be compared number by number.
//!
//! `cargo run --release -p controller --example rti_profile -- [iterations] [clarabel|box|sens|vb]
//! [config.toml]`: the configuration file (default: the paper's) sets the MPC's gPC grid, e.g.
//! `[mpc] nodes = 25` to profile the scaling cases of `cycle-latency --scaling`.

use controller::config::Config;
use controller::model::{Drivetrain, Model};
use controller::mpc::{mpc_shooting, Mode};
use controller::ocp::{computed_torque, BoxQp, ClarabelQp, GaussNewton, QpSolver, Shooting};
use controller::ocp::{SqpOptions, SqpStatus};
use controller::setup;

fn run<Q: QpSolver>(cfg: &Config, qp: Q, n: usize, sens_only: bool) {
    let shooting = mpc_shooting(cfg, Mode::Robust).unwrap();
    let mut sqp = GaussNewton::new(shooting, qp, -3.0, 3.0, SqpOptions::default());
    let u0: Vec<f64> = computed_torque(
        &sqp.shooting.grid(),
        &Drivetrain::default().nominal_parameters(),
        0.0,
    )
    .into_iter()
    .map(|u| u.clamp(-3.0, 3.0))
    .collect();
    sqp.shooting.set_initial_state([1.6, 0.1]);
    let cost = sqp.shooting.evaluate(&u0, true);
    println!("cost {cost:.17e}");
    println!("grad {:?}", sqp.shooting.gradient());
    println!("hess {:?}", sqp.shooting.hessian());
    let mut last = 0.0;
    let start = std::time::Instant::now();
    for _ in 0..n {
        if sens_only {
            last = sqp.shooting.evaluate(std::hint::black_box(&u0), true);
        } else {
            let mut u = u0.clone();
            last = sqp.real_time_iteration(&mut u).unwrap().0;
        }
    }
    let per = start.elapsed().as_secs_f64() / n.max(1) as f64;
    eprintln!(
        "{n} iterations: {:.1} us each (wall clock, mean)",
        per * 1e6
    );
    let mut u = u0.clone();
    sqp.real_time_iteration(&mut u).unwrap();
    println!("step {u:?}");
    println!("last {last:.17e}");
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let kind = args.next().unwrap_or_else(|| "clarabel".into());
    let cfg = Config::load(args.next().as_deref().map(std::path::Path::new)).unwrap();
    match kind.as_str() {
        "box" => run(&cfg, BoxQp::new(21), n, false),
        "sens" => run(&cfg, ClarabelQp::new(21), n, true),
        "vb" => {
            let mut ocp = setup::offline_ocp(&cfg).unwrap();
            let u0 = computed_torque(
                &ocp.shooting.grid(),
                &Drivetrain::default().nominal_parameters(),
                0.0,
            );
            for _ in 0..n.max(1) {
                let mut u = u0.clone();
                let r = ocp.solve(&mut u);
                assert!(matches!(
                    r.status,
                    SqpStatus::Converged | SqpStatus::SmallStep
                ));
                println!("vb {:.17e} iterations {}", r.cost, r.iterations);
            }
        }
        _ => run(&cfg, ClarabelQp::new(21), n, false),
    }
}
