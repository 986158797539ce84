//! Percentiles of one controller cycle (state in -> command out), in process, without IPC, and
//! where its time goes: the tail that criterion does not report, at the real-time default or for
//! the node counts of one, two and three uncertain parameters. `cycle-latency --help`.

use anyhow::Context;
use benches::{closed_loop_states, Replay};
use clap::Parser;
use controller::config::{Config, Phases, QpKind};
use controller::model::{Cstr, Describe, FromParameters, ModelKind};
use controller::mpc::{model_closed_loop, AnyMpc, Mode, MpcSettings, PhaseTimes};
use controller::ocp::Setpoint;
use controller::runtime::clock::monotonic_ns;
use controller::runtime::stats::{LatencyHistogram, Percentiles};
use controller::runtime::{ControllerCycle, CycleSettings, MpcPlanner};
use serde::Serialize;
use std::f64::consts::FRAC_PI_2;
use std::path::PathBuf;

/// Times the controller cycle (checks, warm-start shift, real-time Gauss-Newton iteration, QP,
/// command) along a recorded closed loop and prints p50 / p99 / p99.9 / max, with the median of
/// each phase.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Controller-cycle latency: percentiles and a per-phase breakdown, in process",
    after_help = "Pin it to one core of an idle machine (taskset -c 1) for figures worth \
                  comparing. Exit codes: 0 success, 2 bad input (a flag or config key), 1 other \
                  failure."
)]
struct Args {
    /// Cycles to time per configuration (after 200 warm-up cycles).
    #[arg(long, default_value_t = 20_000, value_name = "N")]
    cycles: u64,
    /// TOML configuration; default: the real-time default of `[mpc]`.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// QP solvers to time.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "clarabel,box",
        value_name = "LIST"
    )]
    qp: Vec<QpKind>,
    /// Real-time iterations to time: `whole` (linearise, condense and solve when the state
    /// arrives) and/or `split` (the state's feedback phase timed as the cycle, the preparation
    /// after each command timed apart).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "whole,split",
        value_name = "LIST"
    )]
    phases: Vec<Phases>,
    /// The scaling table instead of the default: the robust MPC over one uncertain parameter
    /// with 1, 5, 9, 15 and 25 nodes, over two (rest angle, damping) and three (and stiffness)
    /// on the tensor and the Smolyak grid.
    #[arg(long)]
    scaling: bool,
    /// With --scaling: an SVG plot of the cycle's p50 and p99 against the number of nodes.
    #[arg(long, value_name = "FILE", requires = "scaling")]
    plot: Option<PathBuf>,
    /// Print one JSON object per configuration instead of a table.
    #[arg(long)]
    json: bool,
    /// Also time each mode with one chance constraint on the speed, `speed <= V` with
    /// probability 0.95 and the default slack at every shooting node of every cycle: the moment
    /// method (Cantelli), and for the robust MPC also the quantile method, in the same run and
    /// on the same recorded states as the unconstrained one (Clarabel only: the box QP cannot
    /// impose them).
    #[arg(long, value_name = "V", conflicts_with = "scaling")]
    speed_limit: Option<f64>,
}

/// One configuration to time.
struct Case {
    name: String,
    mode: Mode,
    cfg: Config,
}

/// The medians of the phases, us.
#[derive(Clone, Copy, Debug, Serialize)]
struct PhaseMedians {
    shift: f64,
    estimate: f64,
    linearise: f64,
    condense: f64,
    qp: f64,
    update: f64,
}

/// What one configuration gave.
#[derive(Debug, Serialize)]
struct Timed {
    case: String,
    mode: &'static str,
    qp: &'static str,
    /// `whole` or `split`.
    phases: &'static str,
    nodes: usize,
    /// State in -> command out (split: the feedback phase).
    cycle_us: Percentiles,
    /// Split iterations: the preparation after each command (prediction, linearisation,
    /// condensing), outside the cycle; `null` for whole iterations.
    prepare_us: Option<Percentiles>,
    phases_p50_us: PhaseMedians,
    /// QP solver iterations per cycle: median and largest.
    qp_iterations_p50: u32,
    qp_iterations_max: u32,
    /// Constrained QPs whose warm start failed and were solved again from the cold start.
    qp_cold_restarts: u64,
}

const UNIFORM: &str = "distribution = \"uniform\"";

fn rest_angle() -> String {
    format!(
        "[[uncertain]]\nparameter = \"rest_angle\"\n{UNIFORM}\nlow = 0.7853981633974483\n\
         high = 2.356194490192345\n"
    )
}

fn damping() -> String {
    format!("[[uncertain]]\nparameter = \"damping\"\n{UNIFORM}\nlow = 0.3\nhigh = 0.7\n")
}

fn stiffness() -> String {
    format!("[[uncertain]]\nparameter = \"stiffness\"\n{UNIFORM}\nlow = 0.8\nhigh = 1.2\n")
}

/// The scaling table's configurations, on top of `base`'s `[mpc]` settings other than the
/// grid, degree and nodes.
fn scaling_cases(base: &Config) -> anyhow::Result<Vec<Case>> {
    let mut cases = Vec::new();
    let mut add = |name: String, uncertain: String, degree: usize, nodes: usize, grid: &str| {
        let toml =
            format!("{uncertain}[mpc]\ndegree = {degree}\nnodes = {nodes}\ngrid = \"{grid}\"\n");
        let mut cfg = Config::from_toml(&toml).context("a scaling configuration")?;
        let mpc = cfg.mpc.clone();
        cfg.mpc = base.mpc.clone();
        (cfg.mpc.degree, cfg.mpc.nodes, cfg.mpc.grid) = (mpc.degree, mpc.nodes, mpc.grid);
        cases.push(Case {
            name,
            mode: Mode::Robust,
            cfg,
        });
        anyhow::Ok(())
    };
    for q in [1, 5, 9, 15, 25] {
        add(
            format!("1 param, q = {q}"),
            rest_angle(),
            3.min(q - 1),
            q,
            "tensor",
        )?;
    }
    let two = rest_angle() + &damping();
    add("2 params, tensor".into(), two.clone(), 3, 5, "tensor")?;
    add("2 params, Smolyak".into(), two, 3, 5, "smolyak")?;
    let three = rest_angle() + &damping() + &stiffness();
    add("3 params, tensor".into(), three.clone(), 3, 5, "tensor")?;
    add("3 params, Smolyak".into(), three, 3, 5, "smolyak")?;
    Ok(cases)
}

fn default_cases(base: &Config, speed_limit: Option<f64>) -> anyhow::Result<Vec<Case>> {
    let mut cases = Vec::new();
    for mode in [Mode::Robust, Mode::Nominal] {
        cases.push(Case {
            name: mode.name().into(),
            mode,
            cfg: base.clone(),
        });
        let Some(v) = speed_limit else {
            continue;
        };
        // The moment method (a cone per shooting node), and for the robust MPC the quantile
        // method (a linear row per node; the nominal MPC's single point makes it the mean row).
        let methods: &[&str] = match mode {
            Mode::Nominal => &["moment"],
            _ => &["moment", "quantile"],
        };
        for method in methods {
            let limit = format!(
                "[[constraint]]\nstate = \"speed\"\nupper = {v:?}\nmethod = \"{method}\"\n"
            );
            let mut cfg = base.clone();
            cfg.constraint.extend(
                Config::from_toml(&limit)
                    .context("--speed-limit")?
                    .constraint,
            );
            // Validated as it is timed: with Clarabel (the box QP's cases skip it).
            cfg.mpc.qp = QpKind::Clarabel;
            cfg.validate().context("--speed-limit")?;
            let suffix = if *method == "moment" {
                ""
            } else {
                ", quantile"
            };
            cases.push(Case {
                name: format!("{}, speed<={v}{suffix}", mode.name()),
                mode,
                cfg,
            });
        }
    }
    Ok(cases)
}

fn main() {
    let args = Args::parse();
    controller::exit::exit_on_error("cycle-latency", run(&args));
}

fn run(args: &Args) -> anyhow::Result<()> {
    if args.cycles == 0 {
        return Err(controller::runtime::BadInput("--cycles must be at least 1".into()).into());
    }
    if let Some(path) = &args.plot {
        controller::output::check_output("--plot", path)?;
    }
    let base = Config::load(args.config.as_deref())?;
    if base.model != ModelKind::Drivetrain && (args.scaling || args.speed_limit.is_some()) {
        return Err(controller::runtime::BadInput(
            "--scaling and --speed-limit are the drivetrain's cases: not with [plant] model".into(),
        )
        .into());
    }
    let cases = if args.scaling {
        scaling_cases(&base)?
    } else {
        default_cases(&base, args.speed_limit)?
    };
    if !args.json {
        println!(
            "controller cycle, {} cycles each (us); phases: medians",
            args.cycles
        );
        println!(
            "{:<28} {:>5} {:<9} {:<6} {:>8} {:>8} {:>8} {:>8} | {:>6} {:>6} {:>8} {:>8} {:>7} {:>6} | {:>5} {:>4} | {:>8} {:>8}",
            "case",
            "nodes",
            "qp",
            "phases",
            "p50",
            "p99",
            "p99.9",
            "max",
            "shift",
            "estim",
            "linear",
            "condense",
            "qp",
            "update",
            "iters",
            "cold",
            "prep p50",
            "prep p99"
        );
    }
    let mut results = Vec::new();
    for (&qp, case, &phases) in args
        .qp
        .iter()
        .flat_map(|qp| cases.iter().map(move |c| (qp, c)))
        .flat_map(|(qp, c)| args.phases.iter().map(move |p| (qp, c, p)))
    {
        // The box QP cannot impose constraints.
        let constrained = !case.cfg.constraint.is_empty();
        if constrained && qp == QpKind::Box {
            continue;
        }
        let mut cfg = case.cfg.clone();
        cfg.mpc.qp = qp;
        cfg.mpc.phases = phases;
        let t = match cfg.model {
            ModelKind::Drivetrain => time_cycles(&cfg, case, qp, args.cycles)?,
            ModelKind::Cstr => time_model_cycles::<Cstr, 4, 2, 4, 5>(&cfg, case, qp, args.cycles)?,
        };
        if args.json {
            println!("{}", serde_json::to_string(&t)?);
        } else {
            let (c, p) = (&t.cycle_us, &t.phases_p50_us);
            let prep = |f: fn(&Percentiles) -> f64| {
                t.prepare_us
                    .as_ref()
                    .map_or("-".into(), |q| format!("{:.1}", f(q)))
            };
            println!(
                "{:<28} {:>5} {:<9} {:<6} {:>8.1} {:>8.1} {:>8.1} {:>8.1} | {:>6.1} {:>6.1} {:>8.1} {:>8.1} {:>7.1} {:>6.1} | {:>5} {:>4} | {:>8} {:>8}",
                t.case, t.nodes, t.qp, t.phases, c.p50, c.p99, c.p999, c.max, p.shift,
                p.estimate, p.linearise, p.condense, p.qp, p.update, t.qp_iterations_p50,
                t.qp_cold_restarts, prep(|q| q.p50), prep(|q| q.p99)
            );
        }
        results.push(t);
    }
    if args.scaling && !args.json {
        print_slopes(&results);
    }
    if let Some(path) = &args.plot {
        plot(&results, path)?;
    }
    Ok(())
}

/// The marginal cost of a node: the slope of p50 from 5 to 25 nodes, one parameter.
fn print_slopes(results: &[Timed]) {
    for qp in ["clarabel", "box"] {
        let at = |q: usize| {
            results
                .iter()
                .find(|t| t.qp == qp && t.case == format!("1 param, q = {q}"))
                .map(|t| t.cycle_us.p50)
        };
        if let (Some(a), Some(b)) = (at(5), at(25)) {
            println!(
                "{qp}: p50 slope from 5 to 25 nodes {:.2} us per node",
                (b - a) / 20.0
            );
        }
    }
}

fn time_cycles(cfg: &Config, case: &Case, qp: QpKind, cycles: u64) -> anyhow::Result<Timed> {
    // The states of the unconstrained closed loop, whatever the case's constraints.
    let mut free = cfg.clone();
    free.constraint.clear();
    let mut replay = Replay::new(closed_loop_states(&free, FRAC_PI_2, 10.0));
    let settings = CycleSettings {
        budget_ns: u64::MAX,
        max_state_age_ns: u64::MAX,
        run_id: 1,
    };
    let planner = MpcPlanner::from_config(cfg, case.mode)?;
    let nodes = planner.mpc().nodes();
    let mut cycle = ControllerCycle::new(planner, settings);
    let mut samples = Samples::new(cycles);
    for i in 0..cycles + 200 {
        let t0 = monotonic_ns();
        let s = replay.next_state(t0);
        let ok = cycle.on_state(&s, t0).is_ok();
        let dt = monotonic_ns() - t0;
        anyhow::ensure!(ok, "cycle {i} of {} produced no command", case.name);
        if i >= 200 {
            let outcome = cycle.planner().last_outcome();
            let p = outcome.map(|o| o.phases).unwrap_or_default();
            samples.record(dt, &p, outcome.map_or(0, |o| o.qp_iterations));
        }
        let prepared = cycle.prepare_next();
        if let Some(ns) = prepared.filter(|_| i >= 200) {
            samples.prepare.record_ns(ns);
        }
    }
    let cold = cycle.counters().qp_cold_restarts;
    Ok(samples.timed(case.name.clone(), case, qp, nodes, cold))
}

/// The timed cycles' latencies, phases and QP iterations, sized for the run.
struct Samples {
    hist: LatencyHistogram,
    phases: [LatencyHistogram; 6],
    iterations: Vec<u32>,
    /// Split iterations' preparations, ns.
    prepare: LatencyHistogram,
}

impl Samples {
    fn new(cycles: u64) -> Self {
        Self {
            hist: LatencyHistogram::new(),
            phases: std::array::from_fn(|_| LatencyHistogram::new()),
            iterations: Vec::with_capacity(cycles as usize),
            prepare: LatencyHistogram::new(),
        }
    }

    /// One cycle of `dt` ns with its phases and QP iterations.
    fn record(&mut self, dt: u64, phases: &PhaseTimes, qp_iterations: u32) {
        self.hist.record_ns(dt);
        self.iterations.push(qp_iterations);
        for (h, ns) in self.phases.iter_mut().zip(phase_list(phases)) {
            h.record_ns(ns);
        }
    }

    /// The report of the case named `name`.
    fn timed(mut self, name: String, case: &Case, qp: QpKind, nodes: usize, cold: u64) -> Timed {
        let m = |k: usize| self.phases[k].quantile_us(0.5);
        let phases_p50_us = PhaseMedians {
            shift: m(0),
            estimate: m(1),
            linearise: m(2),
            condense: m(3),
            qp: m(4),
            update: m(5),
        };
        self.iterations.sort_unstable();
        let prepare = self.prepare.percentiles();
        Timed {
            case: name,
            mode: case.mode.name(),
            qp: qp.name(),
            phases: if prepare.count > 0 { "split" } else { "whole" },
            nodes,
            cycle_us: self.hist.percentiles(),
            prepare_us: (prepare.count > 0).then_some(prepare),
            phases_p50_us,
            qp_iterations_p50: self
                .iterations
                .get(self.iterations.len() / 2)
                .copied()
                .unwrap_or(0),
            qp_iterations_max: self.iterations.last().copied().unwrap_or(0),
            qp_cold_restarts: cold,
        }
    }
}

/// [`time_cycles`] for a model other than the drivetrain, whose wire the controller cycle does
/// not carry yet: the MPC's own cycle (shift, real-time iteration, QP, plan update) along the
/// states of the model's closed loop from `[initial]` (50 control periods, replayed in turn,
/// the clock running on), timed alone.
fn time_model_cycles<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    case: &Case,
    qp: QpKind,
    cycles: u64,
) -> anyhow::Result<Timed>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let states = model_closed_loop::<M, NX, NU, NW, NG>(cfg, case.mode, &[], 50, 20)?.x;
    let settings = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?;
    let mut mpc = AnyMpc::<M, Setpoint<NX>, NX, NU, NW, NG>::from_settings(&settings, case.mode)?;
    let period = settings.problem.grid.spacing();
    let mut samples = Samples::new(cycles);
    for i in 0..cycles + 200 {
        let x: [f64; NX] = std::array::from_fn(|s| states[i as usize % states.len()][s]);
        let t0 = monotonic_ns();
        let outcome = mpc.step(i as f64 * period, x);
        let dt = monotonic_ns() - t0;
        anyhow::ensure!(outcome.solved, "cycle {i} of {} failed", case.name);
        if i >= 200 {
            samples.record(dt, &outcome.phases, outcome.qp_iterations);
        }
        let t0 = monotonic_ns();
        let prepared = mpc.prepare((i + 1) as f64 * period).is_some();
        if prepared && i >= 200 {
            samples.prepare.record_ns(monotonic_ns() - t0);
        }
    }
    let cold = mpc.constraints().map_or(0, |c| c.qp().warm_failures());
    let name = format!("{} {}", M::NAME, case.name);
    Ok(samples.timed(name, case, qp, mpc.nodes(), cold))
}

fn phase_list(p: &PhaseTimes) -> [u64; 6] {
    [
        p.shift_ns,
        p.estimate_ns,
        p.linearise_ns,
        p.condense_ns,
        p.qp_ns,
        p.update_ns,
    ]
}

/// p50 and p99 against nodes, one series per grid and QP.
fn plot(results: &[Timed], path: &std::path::Path) -> anyhow::Result<()> {
    use benches::{scaling_plot, ScalingSeries};
    let mut series: Vec<ScalingSeries> = Vec::new();
    for qp in ["clarabel", "box"] {
        for (label, pick) in [
            ("1 param", "1 param"),
            ("2 params, tensor", "2 params, tensor"),
            ("2 params, Smolyak", "2 params, Smolyak"),
            ("3 params, tensor", "3 params, tensor"),
            ("3 params, Smolyak", "3 params, Smolyak"),
        ] {
            let points: Vec<(f64, f64, f64)> = results
                .iter()
                .filter(|t| t.qp == qp && t.case.starts_with(pick))
                .map(|t| (t.nodes as f64, t.cycle_us.p50, t.cycle_us.p99))
                .collect();
            if !points.is_empty() {
                series.push(ScalingSeries {
                    label: format!("{label}, {qp}"),
                    points,
                });
            }
        }
    }
    scaling_plot(&series, path).with_context(|| format!("writing the plot {}", path.display()))
}
