//! The adaptive MPC's cycle allocates nothing after start-up: the posterior update (a Kalman
//! filter per grid point), the regeneration of the basis, Gauss rule and projection map, their
//! installation in the OCP, the real-time iteration with the box QP, and the reset on a plant
//! restart. Checked with a counting global allocator armed on this test's thread only (as
//! `tests/tests/no_alloc.rs` does for the rest of the controller).

use controller::config::Config;
use controller::mpc::{closed_loop, AnyMpc, ClosedLoopSpec, Mode};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count_one() {
    if ARMED.with(|a| a.get()) {
        ALLOCS.with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations(f: impl FnOnce()) -> u64 {
    let before = ALLOCS.with(|n| n.get());
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCS.with(|n| n.get()) - before
}

#[test]
fn the_adaptive_cycle_allocates_nothing() {
    // The counter counts: an allocation on this thread is seen.
    assert!(allocations(|| drop(std::hint::black_box(vec![0u8; 64]))) > 0);
    let mut cfg = Config::paper();
    cfg.mpc.qp = "box".into();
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
        mpc.cycle(0.0, [cfg.plant.rest_angle, 0.0]);
        mpc.cycle(0.01, [cfg.plant.rest_angle, 0.0]);
        let e = mpc.estimate();
        assert!(e.is_some());
    });
    assert_eq!(n, 0, "allocations in {} adaptive cycles", states.len() - 18);
    let e = mpc.estimate().unwrap();
    assert!(e.ess > 1.0);
}
