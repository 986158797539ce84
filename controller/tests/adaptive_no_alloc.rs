//! The adaptive MPC's cycle allocates nothing after start-up: the posterior update (a Kalman
//! filter per grid point), the regeneration of the basis, Gauss rule and projection map, their
//! installation in the OCP, the real-time iteration with the box QP, and the reset on a plant
//! restart. Checked with the controller process's own counting allocator
//! (`runtime::alloc_count`, per thread), as `tests/tests/no_alloc.rs` does for the rest.

use controller::config::{Config, QpKind};
use controller::mpc::{closed_loop, AnyMpc, ClosedLoopSpec, Mode};
use controller::runtime::alloc_count::{self, CountingAllocator};

#[global_allocator]
static A: CountingAllocator = CountingAllocator;

/// Allocations made by `f` on this thread (the library's per-thread counter).
fn allocations(f: impl FnOnce()) -> u64 {
    let count = || alloc_count::allocations().expect("the counting allocator is installed");
    let before = count();
    f();
    count() - before
}

#[test]
fn the_adaptive_cycle_allocates_nothing() {
    // The counter counts: an allocation on this thread is seen.
    assert!(allocations(|| drop(std::hint::black_box(vec![0u8; 64]))) > 0);
    let mut cfg = Config::paper();
    cfg.mpc.qp = QpKind::Box;
    let spec = ClosedLoopSpec {
        duration: 3.0,
        plant_hz: 1000.0,
        control_hz: 100.0,
        rest_angle: 1.0,
    };
    let states = closed_loop(&cfg, Mode::Adaptive, spec).unwrap().samples;
    let mut mpc = AnyMpc::from_config(&cfg, Mode::Adaptive).unwrap();
    // Warm up: the first cycles (the filters start, the QP's working set forms).
    for [t, a, s] in &states[..20] {
        mpc.cycle(*t, [*a, *s]);
    }
    let n = allocations(|| {
        for [t, a, s] in &states[20..] {
            mpc.cycle(*t, [*a, *s]);
        }
        // A plant restart: the clock goes back, posterior and basis return to the prior.
        mpc.reset(0.0);
        mpc.cycle(0.0, [cfg.plant.rest_angle, 0.0]);
        mpc.cycle(0.01, [cfg.plant.rest_angle, 0.0]);
        let e = mpc.estimate();
        assert!(e.is_some());
    });
    assert_eq!(n, 0, "allocations in {} adaptive cycles", states.len() - 18);
    let e = mpc.estimate().unwrap();
    assert!(e.ess > 1.0);
}
