//! The real-time paths allocate nothing after start-up, checked with a counting global allocator
//! armed on the test's own thread only: the controller cycle (with the feed-forward planner),
//! the plant step and command check, the gPC MPC cycle, and the iceoryx2 receive / wait paths
//! allocate nothing.
//!
//! One exception, upstream: iceoryx2 0.10's `Publisher::loan_uninit` allocates one small `Rc`
//! (48 bytes, `ChunkMutSharedState::new`) per loaned sample, so each published sample costs one
//! malloc/free pair inside iceoryx2 (a glibc tcache hit: no lock, no system call). The test pins
//! that at no more than one allocation per published sample, so any allocation of our own in the
//! loop still fails it.

use controller::config::{Config, Phases, QpKind};
use controller::model::Describe;
use controller::model::Drivetrain;
use controller::runtime::clock::monotonic_ns;
use controller::runtime::plant::{PlantCore, PlantSettings};
use controller::runtime::ports::{create_node, EventWaiter, LatestPublisher, LatestSubscriber};
use controller::runtime::{ControllerCycle, CycleSettings, FeedforwardPlanner};
use shm_types::{InputPlan, Measurement, ServiceNames};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // Per thread, so that tests running side by side do not count each other.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

/// Set `TRACE_ALLOC=1` to print a backtrace of every counted allocation.
static TRACE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn count_one() {
    if ARMED.with(|a| a.get()) {
        ALLOCS.with(|n| n.set(n.get() + 1));
        if TRACE.load(std::sync::atomic::Ordering::Relaxed) {
            ARMED.with(|a| a.set(false));
            eprintln!("{}", std::backtrace::Backtrace::force_capture());
            ARMED.with(|a| a.set(true));
        }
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

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    let trace = std::env::var_os("TRACE_ALLOC").is_some();
    TRACE.store(trace, std::sync::atomic::Ordering::Relaxed);
    let before = ALLOCS.with(|n| n.get());
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCS.with(|n| n.get()) - before
}

/// The plant's current state as the message it would publish.
fn measured<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    plant: &PlantCore<M, NX, NU>,
    seq: u64,
    run_id: u32,
) -> Measurement {
    let mut s = Measurement {
        seq,
        plant_time: plant.time(),
        timestamp_ns: monotonic_ns(),
        run_id,
        model: plant.model_tag(),
        ..Default::default()
    };
    s.x[..NX].copy_from_slice(&plant.state());
    s.u[..NU].copy_from_slice(&plant.input());
    s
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
            limits: [(-10.0, 10.0)],
            safe_input: [0.0],
        },
    );
    let names = ServiceNames::new(&format!("systest/noalloc-{}", std::process::id())).unwrap();
    let node = create_node("systest-noalloc").unwrap();
    let mut state_pub = LatestPublisher::<Measurement>::create(&node, &names.state).unwrap();
    let mut state_sub = LatestSubscriber::<Measurement>::create(&node, &names.state).unwrap();
    let state_wait = EventWaiter::create(&node, names.state.event_name()).unwrap();
    let mut cmd_pub = LatestPublisher::<InputPlan>::create(&node, &names.command).unwrap();
    let mut cmd_sub = LatestSubscriber::<InputPlan>::create(&node, &names.command).unwrap();

    let mut seq = 0u64;
    let mut one_round = || {
        for _ in 0..10 {
            plant.step(monotonic_ns());
        }
        seq += 1;
        let s = measured(&plant, seq, 1);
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
    let s = Measurement {
        seq: 10_000,
        ..measured(&plant, 0, 1)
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

/// The paper's plant at rest, with a 1 ms step and no command timeout.
fn resting_plant(cfg: &Config) -> PlantCore<Drivetrain> {
    PlantCore::new(
        Drivetrain::new(cfg.plant),
        cfg.plant.to_vec(),
        [cfg.plant.rest_angle, 0.0],
        PlantSettings {
            step: 1e-3,
            command_timeout_ns: u64::MAX / 4,
            limits: [(-10.0, 10.0)],
            safe_input: [0.0],
        },
    )
}

/// The receding-horizon gPC MPC cycle (the real-time default, robust and nominal, with either QP
/// solver; whole and split iterations, the split ones' preparation and the adaptive MPC's
/// too), driven through the controller cycle along a closed loop, allocates nothing of its own
/// once started, a plant restart (clock reset, warm start rebuilt) included; at the paper's 5
/// nodes and at 9, where the running cost's products take the low-rank form
/// (`controller::ocp::GramForm`). Run with `TRACE_ALLOC=1` to see a backtrace of each counted
/// allocation.
#[test]
fn the_mpc_cycle_does_not_allocate() {
    use controller::mpc::Mode;
    use controller::runtime::MpcPlanner;
    let cases = [
        (5, QpKind::Clarabel, Phases::Whole),
        (5, QpKind::Box, Phases::Whole),
        (9, QpKind::Box, Phases::Whole),
        (5, QpKind::Clarabel, Phases::Split),
        (5, QpKind::Box, Phases::Split),
        (9, QpKind::Box, Phases::Split),
    ];
    for (nodes, qp, phases) in cases {
        let modes = match phases {
            Phases::Whole => &[Mode::Robust, Mode::Nominal][..],
            Phases::Split => &[Mode::Robust, Mode::Nominal, Mode::Adaptive][..],
        };
        for &mode in modes {
            let mut cfg = Config::paper();
            cfg.mpc.qp = qp;
            cfg.mpc.nodes = nodes;
            cfg.mpc.phases = phases;
            let planner = MpcPlanner::from_config(&cfg, mode).unwrap();
            let mut cycle = ControllerCycle::new(planner, CycleSettings::default());
            let new_plant = || resting_plant(&cfg);
            let mut plant = new_plant();
            let mut seq = 0u64;
            let mut round = |plant: &mut PlantCore<Drivetrain>, run_id: u32| {
                for _ in 0..10 {
                    plant.step(monotonic_ns());
                }
                seq += 1;
                let s = measured(plant, seq, run_id);
                let c = *cycle.on_state(&s, monotonic_ns()).expect("command");
                plant.accept(&c, monotonic_ns()).expect("accepted");
                // Split iterations: the next state's preparation, as the loop runs it.
                cycle.prepare_next();
            };
            for _ in 0..5 {
                round(&mut plant, 1);
            }
            let mut restarted = new_plant();
            let n = allocations(|| {
                for _ in 0..100 {
                    round(&mut plant, 1);
                }
                // A new plant run: its clock starts again at 0.
                for _ in 0..20 {
                    round(&mut restarted, 2);
                }
            });
            // Clarabel 0.11 re-creates the map of one nested internal timer in every solve
            // (`Timers::reset_timer("solve")` clears its children): one small allocation per QP,
            // upstream, and pinned here at that. The box active-set QP allocates nothing.
            let qp_solves = 120 * cfg.mpc.iterations as u64;
            let allowed = if qp == QpKind::Clarabel { qp_solves } else { 0 };
            assert!(
                n <= allowed,
                "{qp} {mode:?} {phases:?} {nodes} nodes: {n} allocations in 120 MPC cycles \
                 ({qp_solves} QP solves)"
            );
            let counters = cycle.counters();
            // After every state but each plant run's first (no period known yet): 104 + 19.
            let prepared = if phases == Phases::Split { 123 } else { 0 };
            assert_eq!(counters.plans_prepared, prepared, "{mode:?} {phases:?}");
            assert_eq!(
                counters.plans_failed, 0,
                "{qp} {mode:?} {nodes}: {counters:?}"
            );
            assert_eq!(counters.plant_restarts, 1);
        }
    }
}

/// The MPC cycle with a chance constraint (the speed limit of `cycle-latency --speed-limit`,
/// at every shooting node, soft; moment + Cantelli, and the quantile method; whole and split
/// iterations, the split ones' preparation with its rows too) keeps the same rule: nothing of its own, at most Clarabel's one timer map per QP solve (when a cycle's
/// constraint cannot bind, the unconstrained Clarabel QP gives the step). The rows (the
/// quantile's back-offs among them) and the dense interior-point method that solves the
/// constrained QP allocate nothing at all, build after build and solve after solve.
#[test]
fn the_constrained_mpc_cycle_does_not_allocate() {
    for method in ["moment", "quantile"] {
        constrained_cycle_does_not_allocate(&format!(
            "[[constraint]]\nstate = \"speed\"\nupper = 1.5\nmethod = \"{method}\"\n"
        ));
    }
}

fn constrained_cycle_does_not_allocate(limit: &str) {
    use controller::mpc::{mpc_shooting, Mode, MpcSettings};
    use controller::ocp::{ConeQp, ConeSolver, ConstraintRows, Ramp, Shooting};
    use controller::runtime::MpcPlanner;
    let mut cfg = Config::paper();
    cfg.constraint = Config::from_toml(limit).unwrap().constraint;
    cfg.mpc.qp = QpKind::Clarabel;
    let runs = [Phases::Whole, Phases::Split]
        .into_iter()
        .flat_map(|p| [Mode::Robust, Mode::Nominal].map(|m| (p, m)));
    for (phases, mode) in runs {
        cfg.mpc.phases = phases;
        let planner = MpcPlanner::from_config(&cfg, mode).unwrap();
        let mut cycle = ControllerCycle::new(planner, CycleSettings::default());
        let mut plant = resting_plant(&cfg);
        let mut seq = 0u64;
        let mut round = |plant: &mut PlantCore<Drivetrain>| {
            for _ in 0..10 {
                plant.step(monotonic_ns());
            }
            seq += 1;
            let s = measured(plant, seq, 1);
            let c = *cycle.on_state(&s, monotonic_ns()).expect("command");
            plant.accept(&c, monotonic_ns()).expect("accepted");
            // Split iterations: the next state's preparation (its rows among it).
            cycle.prepare_next();
        };
        for _ in 0..5 {
            round(&mut plant);
        }
        let n = allocations(|| {
            for _ in 0..150 {
                round(&mut plant);
            }
        });
        let qp_solves = 150 * cfg.mpc.iterations as u64;
        assert!(
            n <= qp_solves,
            "{limit} {mode:?} {phases:?}: {n} allocations in 150 cycles"
        );
        let counters = cycle.counters();
        assert_eq!(counters.plans_failed, 0, "{mode:?} {phases:?}");
        let prepared = if phases == Phases::Split { 154 } else { 0 };
        assert_eq!(counters.plans_prepared, prepared, "{mode:?} {phases:?}");
    }
    // The dense method alone, on the rows of the default robust MPC at a plan that brakes late.
    let mut s = mpc_shooting(&cfg, Mode::Robust).unwrap();
    s.set_initial_state([1.6, 0.1]);
    let n_knots = s.grid().knots();
    let u: Vec<f64> = (0..n_knots).map(|k| 2.0 - 0.1 * k as f64).collect();
    let constraints = cfg.chance_constraints();
    let c = s.collocation();
    let chaos = MpcSettings::from_config(&cfg)
        .unwrap()
        .chaos(Mode::Robust)
        .unwrap();
    let mut rows = ConstraintRows::new(&constraints, s.grid(), (2, 1), c.nodes(), c.basis_len())
        .with_germ(&chaos);
    s.linearise(&u);
    rows.build(s.local_blocks(), s.collocation(), s.grid(), &Ramp, 0.0);
    let n = allocations(|| {
        for _ in 0..20 {
            rows.build(s.local_blocks(), s.collocation(), s.grid(), &Ramp, 0.0);
        }
    });
    assert_eq!(n, 0, "{limit}: {n} allocations in 20 builds of the rows");
    s.condense();
    let (h, g) = (s.hessian().to_vec(), s.gradient().to_vec());
    let lo: Vec<f64> = u.iter().map(|u| -3.0 - u).collect();
    let hi: Vec<f64> = u.iter().map(|u| 3.0 - u).collect();
    let mut qp = ConeQp::with_solver(&rows, ConeSolver::Dense).unwrap();
    let mut d = vec![0.0; n_knots];
    qp.solve(&h, &g, &lo, &hi, &rows, &mut d).unwrap();
    let n = allocations(|| {
        for _ in 0..50 {
            let info = qp.solve(&h, &g, &lo, &hi, &rows, &mut d).unwrap();
            assert_eq!(info.solver, ConeSolver::Dense);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 50 dense solves");
}

/// do-mpc's CSTR (four states, two inputs) through the same path: its gPC MPC with the chance
/// constraint of `configs/cstr.toml` in the controller cycle, against the plant core of the same
/// model, allocates nothing of its own (Clarabel's one timer map per QP solve aside, as above).
#[test]
fn the_cstr_mpc_cycle_does_not_allocate() {
    use controller::model::{Cstr, FromParameters};
    use controller::mpc::Mode;
    use controller::ocp::Setpoint;
    use controller::runtime::MpcPlanner;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
    let cfg = Config::load(Some(std::path::Path::new(path))).unwrap();
    for mode in [Mode::Robust, Mode::Nominal] {
        let planner = MpcPlanner::<Cstr, Setpoint<4>, 4, 2, 4, 5>::for_model(&cfg, mode).unwrap();
        let mut cycle = ControllerCycle::new(planner, CycleSettings::default());
        let p = cfg.parameter_vector();
        let limits = [(5.0, 100.0), (-8500.0, 0.0)];
        let mut plant = PlantCore::new(
            Cstr::from_parameters(&p),
            p,
            [0.8, 0.5, 134.14, 130.0],
            PlantSettings {
                step: 0.005 / 10.0,
                command_timeout_ns: u64::MAX / 4,
                limits,
                safe_input: PlantSettings::midpoint(&limits),
            },
        );
        let mut seq = 0u64;
        let mut round = |plant: &mut PlantCore<Cstr, 4, 2>| {
            seq += 1;
            let s = measured(plant, seq, 1);
            let c = *cycle.on_state(&s, monotonic_ns()).expect("command");
            plant.accept(&c, monotonic_ns()).expect("accepted");
            for _ in 0..10 {
                plant.step(monotonic_ns());
            }
        };
        for _ in 0..5 {
            round(&mut plant);
        }
        let n = allocations(|| {
            for _ in 0..45 {
                round(&mut plant);
            }
        });
        let qp_solves = 45 * cfg.mpc.iterations as u64;
        assert!(n <= qp_solves, "{mode:?}: {n} allocations in 45 cycles");
        assert_eq!(cycle.counters().plans_failed, 0, "{mode:?}");
        // The loop did what the in-process one does: C_b near its setpoint at the end.
        let c_b = plant.state()[1];
        assert!((c_b - 0.6).abs() < 0.05, "{mode:?}: C_b = {c_b}");
    }
}
