//! One controller cycle at the real-time default, state in -> command out (checks,
//! shifted warm start, one Gauss-Newton iteration with its QP, the command), for the robust and
//! the nominal MPC with either QP solver. The parts (sensitivities, QP) are in `ocp.rs`.
//! The adaptive MPC's cycle (posterior update on the grid, basis, Gauss rule and map
//! regenerated for it every cycle, then the same iteration) against the robust one.

use benches::{closed_loop_states, Replay};
use controller::config::{Config, QpKind};
use controller::mpc::Mode;
use controller::runtime::clock::monotonic_ns;
use controller::runtime::{ControllerCycle, CycleSettings, MpcPlanner};
use criterion::{criterion_group, criterion_main, Criterion};
use std::f64::consts::FRAC_PI_2;

fn cycle(c: &mut Criterion) {
    let mut g = c.benchmark_group("controller_cycle");
    for qp in [QpKind::Clarabel, QpKind::Box] {
        for mode in [Mode::Robust, Mode::Nominal, Mode::Adaptive] {
            let mut cfg = Config::paper();
            cfg.mpc.qp = qp;
            let mut replay = Replay::new(closed_loop_states(&cfg, FRAC_PI_2, 10.0));
            let planner = MpcPlanner::from_config(&cfg, mode).expect("valid config");
            let settings = CycleSettings {
                budget_ns: u64::MAX,
                max_state_age_ns: u64::MAX,
                run_id: 1,
            };
            let mut cycle = ControllerCycle::new(planner, settings);
            g.bench_function(format!("{}_{}", mode.name(), qp.name()), |b| {
                b.iter(|| {
                    let now = monotonic_ns();
                    let s = replay.next_state(now);
                    cycle
                        .on_state(&s, now)
                        .map(|c| c.knots[0])
                        .unwrap_or(f64::NAN)
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, cycle);
criterion_main!(benches);
