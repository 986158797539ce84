//! The real-time paths allocate nothing after start-up, checked with a counting global allocator
//! armed on the test's own thread only: the controller cycle (with the feed-forward planner),
//! the plant step and command check, and the iceoryx2 receive / wait paths allocate nothing.
//!
//! One exception, upstream: iceoryx2 0.10's `Publisher::loan_uninit` allocates one small `Rc`
//! (48 bytes, `ChunkMutSharedState::new`) per loaned sample, so each published sample costs one
//! malloc/free pair inside iceoryx2 (a glibc tcache hit: no lock, no system call). The test pins
//! that at no more than one allocation per published sample, so any allocation of our own in the
//! loop still fails it.

use controller::config::Config;
use controller::model::Drivetrain;
use controller::runtime::clock::monotonic_ns;
use controller::runtime::plant::{PlantCore, PlantSettings};
use controller::runtime::ports::{create_node, EventWaiter, LatestPublisher, LatestSubscriber};
use controller::runtime::{ControllerCycle, CycleSettings, FeedforwardPlanner};
use shm_types::{Command, PlantState, ServiceNames};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    let before = ALLOCS.load(Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCS.load(Ordering::Relaxed) - before
}

#[test]
fn the_real_time_paths_do_not_allocate() {
    let cfg = Config::paper();
    let mut cycle = ControllerCycle::new(
        FeedforwardPlanner::from_config(&cfg),
        CycleSettings::default(),
    );
    let mut plant = PlantCore::new(
        Drivetrain::new(cfg.plant),
        cfg.plant.to_vec(),
        [1.0, 0.0],
        PlantSettings {
            step: 1e-3,
            command_timeout_ns: 100_000_000,
            torque_limit: 10.0,
        },
    );
    let names = ServiceNames::new(&format!("systest/noalloc-{}", std::process::id())).unwrap();
    let node = create_node("systest-noalloc").unwrap();
    let mut state_pub =
        LatestPublisher::<PlantState>::create(&node, &names.state, Some(&names.state_event))
            .unwrap();
    let mut state_sub = LatestSubscriber::<PlantState>::create(&node, &names.state).unwrap();
    let state_wait = EventWaiter::create(&node, &names.state_event).unwrap();
    let mut cmd_pub =
        LatestPublisher::<Command>::create(&node, &names.command, Some(&names.command_event))
            .unwrap();
    let mut cmd_sub = LatestSubscriber::<Command>::create(&node, &names.command).unwrap();

    let mut seq = 0u64;
    let mut one_round = || {
        for _ in 0..10 {
            plant.step(monotonic_ns());
        }
        seq += 1;
        let x = plant.state();
        let s = PlantState {
            seq,
            plant_time: plant.time(),
            timestamp_ns: monotonic_ns(),
            angle: x[0],
            speed: x[1],
            torque: plant.torque(),
            run_id: 1,
            ..Default::default()
        };
        assert!(state_pub.send(&s));
        state_wait.wait_ns(1_000_000);
        let got = state_sub.take_latest().expect("state");
        let cmd = *cycle.on_state(&got, monotonic_ns()).expect("command");
        assert!(cmd_pub.send(&cmd));
        let c = cmd_sub.take_latest().expect("command");
        plant.accept(&c, monotonic_ns()).expect("accepted");
    };
    // Warm-up (first-use initialisation, if any), then the counted rounds.
    for _ in 0..10 {
        one_round();
    }
    let rounds = 500;
    let n = allocations(|| {
        for _ in 0..rounds {
            one_round();
        }
    });
    // Two samples are published per round (a state and a command).
    assert!(n <= 2 * rounds, "{n} allocations in {rounds} rounds");
    assert_eq!(cycle.counters().commands_sent, 510);

    // Without the publishers: nothing at all.
    let s = PlantState {
        seq: 10_000,
        run_id: 1,
        angle: 1.0,
        timestamp_ns: monotonic_ns(),
        ..Default::default()
    };
    let cmd = *cycle.on_state(&s, monotonic_ns()).expect("command");
    let n = allocations(|| {
        for i in 0..1000u64 {
            let mut s = s;
            s.seq += i + 1;
            s.timestamp_ns = monotonic_ns();
            let mut c = *cycle.on_state(&s, monotonic_ns()).expect("command");
            c.seq = cmd.seq + 10 + i;
            plant.accept(&c, monotonic_ns()).expect("accepted");
            plant.step(monotonic_ns());
            let _ = state_sub.take_latest();
            let _ = cmd_sub.take_latest();
            state_wait.drain();
        }
    });
    assert_eq!(
        n, 0,
        "{n} allocations in the controller cycle and the plant step"
    );
}
