//! `gpc`: offline analysis — Table I, uncertainty propagation, the OCP of section V.B, and the
//! effective configuration.
//!
//! Exit codes: 0 success, 2 bad input (message on stderr naming the problem: a flag, a config
//! key, an output path that cannot be written), 1 other failure.

use clap::{Parser, Subcommand};
use controller::config::{Config, ConfigError, ReferenceKind};
use controller::documents::gpc::{
    BoundDoc, ConstrainedOcpDoc, ConstraintDoc, ConstraintNodeDoc, OcpDoc, OcpMcDoc, OcpSolverDoc,
    PlanDoc, PropagateDoc, SetpointMcDoc, SetpointOcpDoc, Table1Doc,
};
use controller::model::{Describe, Drivetrain, FromParameters, Model, ModelKind, Quantity};
use controller::mpc::{AnyMpc, Mode, MpcSettings};
use controller::ocp::{
    computed_torque, ChanceConstrained, GaussNewton, PolicyCheck, PolicyMonteCarlo, QpSolver, Ramp,
    Setpoint, Trajectory,
};
use controller::output::{check_outputs, OutputError};
use controller::paper::{table1, Table1Row};
use controller::pce::physical_draws;
use controller::plot::{draw_grid, draw_grid_in, Band, Panel, PlotError};
use controller::progress::Progress;
use controller::propagate::{
    monte_carlo, propagate, Coupling, Input, McDesign, McError, McSamples, PiecewiseLinear,
};
use controller::setup::{self, Uncertainty};
use plotters::style::{RGBColor, BLACK};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "gpc",
    version,
    about = "Offline gPC analysis: Table I, propagation, the robust OCP of section V.B, and the \
             effective configuration",
    after_help = "Exit codes: 0 success, 2 bad input, 1 other failure (`ocp`: the SQP stopped short \
                  of an optimum; its last iterate is written)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce Table I: both scenarios, PM and LS, decoupled and coupled, d in {2,4,10,20}, q in {3,5,11,21}.
    Table1 {
        /// Monte Carlo samples of the true surface (random for rmse, equispaced for ise).
        #[arg(long, default_value_t = 500, value_name = "N")]
        samples: usize,
        /// Seed of the random samples.
        #[arg(long, default_value_t = 1, value_name = "S")]
        seed: u64,
        /// Output JSON.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Propagate the configured uncertainty through the model's ODE under a constant input
    /// (`[input]`: the drivetrain's torque step, another model's `values`) over `[time]`.
    Propagate {
        /// TOML configuration (defaults: the paper's).
        #[arg(long, value_name = "F")]
        config: Option<PathBuf>,
        /// Monte Carlo samples for comparison.
        #[arg(long, value_name = "N")]
        mc: Option<usize>,
        /// Seed of the Monte Carlo samples.
        #[arg(long, default_value_t = 1, value_name = "S")]
        seed: u64,
        /// Output JSON.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// SVG figure like the paper's Fig. 3.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// Solve the robust OCP of section V.B and check both policies by Monte Carlo; for another
    /// model (a setpoint model), the robust and the nominal MPC's OCP from `[initial] state`,
    /// both open-loop plans checked by Monte Carlo over the prior.
    Ocp {
        /// TOML configuration (defaults: the paper's).
        #[arg(long, value_name = "F")]
        config: Option<PathBuf>,
        /// Monte Carlo samples of the check.
        #[arg(long, default_value_t = 2000, value_name = "N")]
        samples: usize,
        /// Seed of the Monte Carlo check.
        #[arg(long, default_value_t = 1, value_name = "S")]
        seed: u64,
        /// Output JSON.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// SVG of the paper's Figs. 4 and 5 side by side.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// Print the effective configuration as TOML: every section and key, defaults filled in
    /// (the paper's uncertain rest angle when `[[uncertain]]` is absent). `--config` reads the
    /// output back to the same configuration.
    Config {
        /// TOML configuration (defaults: the paper's).
        #[arg(long, value_name = "F")]
        config: Option<PathBuf>,
    },
}

/// A failure, split by exit code.
enum Failure {
    BadInput(String),
    Other(String),
}

impl Failure {
    /// As the error [`controller::exit`] maps to the exit code: 2 for bad input, 1 otherwise.
    fn into_error(self) -> anyhow::Error {
        match self {
            Failure::BadInput(m) => controller::runtime::BadInput(m).into(),
            Failure::Other(m) => anyhow::Error::msg(m),
        }
    }
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

impl From<OutputError> for Failure {
    fn from(e: OutputError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

/// The design of a Monte Carlo reference is the input's (as before the typed error: bad input).
impl From<McError> for Failure {
    fn from(e: McError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

impl From<PlotError> for Failure {
    fn from(e: PlotError) -> Self {
        Failure::Other(e.to_string())
    }
}

fn other(e: impl std::fmt::Display) -> Failure {
    Failure::Other(e.to_string())
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Table1 { samples, seed, out } => run_table1(samples, seed, &out),
        Command::Propagate {
            config,
            mc,
            seed,
            out,
            plot,
        } => run_propagate(config.as_deref(), mc, seed, &out, plot.as_deref()),
        Command::Ocp {
            config,
            samples,
            seed,
            out,
            plot,
        } => run_ocp(config.as_deref(), samples, seed, &out, plot.as_deref()),
        Command::Config { config } => run_config(config.as_deref()),
    };
    controller::exit::exit_on_error("gpc", result.map_err(Failure::into_error));
}

fn write_json<T: serde::Serialize>(path: &Path, doc: &T) -> Result<(), Failure> {
    let text = controller::documents::to_json(doc).map_err(other)?;
    std::fs::write(path, text)
        .map_err(|e| Failure::Other(format!("cannot write {}: {e}", path.display())))?;
    wrote(path);
    Ok(())
}

/// Says what a command wrote, a line per file, as the controller's commands do.
fn wrote(path: &Path) {
    println!("gpc: wrote {}", path.display());
}

fn run_config(config: Option<&Path>) -> Result<(), Failure> {
    let cfg = Config::load(config)?;
    let text = cfg.to_toml()?;
    // The same text whatever the source, so that the output read back prints itself.
    print!(
        "# The effective configuration: every key with its value (docs/configuration.md).\n\n{text}"
    );
    Ok(())
}

fn run_table1(samples: usize, seed: u64, out: &Path) -> Result<(), Failure> {
    if samples < 2 {
        return Err(Failure::BadInput("--samples: need at least 2".into()));
    }
    check_outputs([("--out", Some(out))])?;
    let progress = Progress::new(80, "table I", "rows");
    let rows = table1(samples, seed, &|| progress.inc());
    progress.finish();
    print_table1(&rows);
    let doc = Table1Doc {
        rows: rows.iter().map(Into::into).collect(),
    };
    write_json(out, &doc)
}

fn print_table1(rows: &[Table1Row]) {
    println!(
        "{:>3} {:>3} {:>10} {:>3} {:>3} {:>11} {:>11} {:>11} {:>7}",
        "sc", "m", "coupling", "d", "q", "rmse", "ise", "paper", "ise/pap"
    );
    for r in rows {
        println!(
            "{:>3} {:>3} {:>10} {:>3} {:>3} {:>11.3e} {:>11.3e} {:>11.3e} {:>7.3}",
            r.scenario,
            r.method,
            r.coupling,
            r.d,
            r.q,
            r.rmse,
            r.ise,
            r.paper,
            r.ise / r.paper
        );
    }
}

const GREY: RGBColor = RGBColor(90, 90, 90);
const BLUE: RGBColor = RGBColor(30, 90, 200);
const RED: RGBColor = RGBColor(200, 40, 40);
const GREEN: RGBColor = RGBColor(30, 150, 60);
const ORANGE: RGBColor = RGBColor(230, 120, 0);

fn run_propagate(
    config: Option<&Path>,
    mc: Option<usize>,
    seed: u64,
    out: &Path,
    plot: Option<&Path>,
) -> Result<(), Failure> {
    let cfg = Config::load(config)?;
    let unc = Uncertainty::from_config(&cfg)?;
    if mc == Some(0) {
        return Err(Failure::BadInput("--mc: need at least 1 sample".into()));
    }
    check_outputs([("--out", Some(out)), ("--plot", plot)])?;
    let run = PropagateRun {
        cfg: &cfg,
        unc: &unc,
        mc,
        seed,
        out,
        plot,
    };
    controller::with_model!(cfg.model, propagate_model, (&run))
}

/// What `gpc propagate` was asked: the loaded configuration and its uncertainty, the Monte
/// Carlo comparison (`--mc`, `--seed`) and the outputs.
struct PropagateRun<'a> {
    cfg: &'a Config,
    unc: &'a Uncertainty,
    mc: Option<usize>,
    seed: u64,
    out: &'a Path,
    plot: Option<&'a Path>,
}

/// `gpc propagate` on model `M`: the configured uncertainty through its ODE under the constant
/// input of `[input]` over `[time]`, decoupled or coupled (`[gpc] coupling`), optionally against
/// Monte Carlo; the JSON (states in the model's order), the SVG and the end-time summary.
fn propagate_model<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    run: &PropagateRun,
) -> Result<(), Failure>
where
    M: Describe<NX, NU> + FromParameters,
{
    let cfg = run.cfg;
    let model: M = setup::any_model(cfg);
    let initial = setup::initial_state::<NX>(cfg);
    let expansion = setup::Expansion::propagation(cfg);
    let colloc = setup::collocation(&model, initial, run.unc, expansion)?;
    let tg = setup::time_grid(cfg);
    let input: [f64; NU] = setup::constant_input(cfg);
    let traj = propagate(cfg.gpc.coupling, &model, &colloc, &input, tg);
    let mean: Vec<Vec<f64>> = (0..NX).map(|s| traj.mean_series(s)).collect();
    let std: Vec<Vec<f64>> = (0..NX).map(|s| traj.std_series(s)).collect();
    let mut doc = PropagateDoc {
        basis_size: colloc.basis_len(),
        coupling: cfg.gpc.coupling,
        input: input.to_vec(),
        inputs: names(&M::INPUTS),
        mc_mean: None,
        mc_std: None,
        mean: mean.clone(),
        model: M::NAME.into(),
        nodes: colloc.nodes(),
        states: names(&M::STATES),
        std: std.clone(),
        t: traj.t.clone(),
        time_unit: M::TIME_UNIT.into(),
        units: units(&M::STATES),
    };
    let samples = match run.mc {
        Some(n) => {
            let s = monte_carlo(
                &model,
                &model.nominal_parameters(),
                &run.unc.pairs(),
                initial,
                &input,
                tg,
                McDesign::Random { n, seed: run.seed },
            )?;
            doc.mc_mean = Some((0..NX).map(|k| s.mean_series(k)).collect());
            doc.mc_std = Some((0..NX).map(|k| s.std_series(k)).collect());
            Some(s)
        }
        None => None,
    };
    println!(
        "basis size p = {}, nodes q = {}, {} steps",
        colloc.basis_len(),
        colloc.nodes(),
        tg.steps,
    );
    print_end_moments::<M, NX, NU>(&traj, samples.as_ref());
    write_json(run.out, &doc)?;
    if let Some(path) = run.plot {
        plot_moments::<M, NX, NU>(path, &traj.t, &mean, &std, samples.as_ref())?;
        wrote(path);
    }
    Ok(())
}

/// The names of quantities (a model's states or inputs).
fn names(q: &[Quantity]) -> Vec<String> {
    q.iter().map(|q| q.name.to_string()).collect()
}

/// The units of quantities.
fn units(q: &[Quantity]) -> Vec<String> {
    q.iter().map(|q| q.unit.to_string()).collect()
}

/// The end-time mean and standard deviation of every state, and Monte Carlo's beside them.
fn print_end_moments<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    traj: &controller::propagate::CoeffTrajectory,
    mc: Option<&McSamples<NX>>,
) {
    let k = traj.t.len() - 1;
    println!("at t = {} {}:", traj.t[k], M::TIME_UNIT);
    for (s, q) in M::STATES.iter().enumerate() {
        let (m, sd) = (traj.mean(k, s), traj.std_dev(k, s));
        let name = format!("{} [{}]", q.name, q.unit);
        match mc {
            Some(mc) => println!(
                "  {name:<16} gPC mean {m:>12.6} std {sd:>11.4e}   Monte Carlo mean {:>12.6} std {:>11.4e}",
                mc.mean(k, s),
                mc.std_dev(k, s)
            ),
            None => println!("  {name:<16} gPC mean {m:>12.6} std {sd:>11.4e}"),
        }
    }
}

/// One panel per state of `M` (its name and unit) with the gPC mean and 99% band, and Monte
/// Carlo's band when given (the drivetrain: the paper's Fig. 3).
fn plot_moments<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    path: &Path,
    t: &[f64],
    mean: &[Vec<f64>],
    std: &[Vec<f64>],
    mc: Option<&McSamples<NX>>,
) -> Result<(), Failure> {
    let mc_moments = mc.map(|s| {
        (
            (0..NX).map(|k| s.mean_series(k)).collect::<Vec<_>>(),
            (0..NX).map(|k| s.std_series(k)).collect::<Vec<_>>(),
        )
    });
    let names: Vec<String> = M::STATES
        .iter()
        .map(|q| format!("{} [{}]", state_label::<M, NX, NU>(q.name), q.unit))
        .collect();
    let column: Vec<Panel> = (0..NX)
        .map(|s| {
            let mut series = vec![Band {
                label: "gPC mean, 99% band",
                mean: &mean[s],
                std: Some(&std[s]),
                filled: true,
                color: GREY,
            }];
            if let Some((m, sd)) = &mc_moments {
                series.push(Band {
                    label: "Monte Carlo 99% band",
                    mean: &m[s],
                    std: Some(&sd[s]),
                    filled: false,
                    color: BLACK,
                });
            }
            Panel {
                title: &names[s],
                y_label: &names[s],
                series,
            }
        })
        .collect();
    Ok(draw_grid_in(path, t, M::TIME_UNIT, &[column])?)
}

/// A state's name in the plots: the drivetrain's as the paper's Fig. 3 writes them, any other
/// model's as it names them.
fn state_label<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    name: &'static str,
) -> &'static str {
    match (M::NAME, name) {
        ("drivetrain", "angle") => "angle theta",
        ("drivetrain", "speed") => "speed theta'",
        _ => name,
    }
}

fn run_ocp(
    config: Option<&Path>,
    samples: usize,
    seed: u64,
    out: &Path,
    plot: Option<&Path>,
) -> Result<(), Failure> {
    let cfg = Config::load(config)?;
    if samples == 0 {
        return Err(Failure::BadInput("--samples: need at least 1".into()));
    }
    check_outputs([("--out", Some(out)), ("--plot", plot)])?;
    if cfg.model != ModelKind::Drivetrain {
        let run = SetpointRun {
            cfg: &cfg,
            samples,
            seed,
            out,
            plot,
        };
        return controller::with_model!(cfg.model, setpoint_ocp, (&run));
    }
    if !cfg.constraint.is_empty() {
        if cfg.ocp.reference == ReferenceKind::Free {
            return Err(Failure::BadInput(
                "invalid config: constraint: [[constraint]] is implemented for ocp.reference = \
                 \"ramp\" only"
                    .into(),
            ));
        }
        if cfg.gpc.coupling != Coupling::Decoupled {
            return Err(Failure::BadInput(
                "invalid config: constraint: [[constraint]] is implemented for gpc.coupling = \
                 \"decoupled\" only"
                    .into(),
            ));
        }
        return solve_constrained_ocp(&cfg, setup::offline_ocp(&cfg)?, samples, seed, out, plot);
    }
    if cfg.ocp.reference == ReferenceKind::Free {
        return solve_offline(
            &cfg,
            setup::offline_free_ocp(&cfg)?,
            samples,
            seed,
            out,
            plot,
        );
    }
    match cfg.gpc.coupling {
        Coupling::Decoupled => {
            solve_offline(&cfg, setup::offline_ocp(&cfg)?, samples, seed, out, plot)
        }
        Coupling::Coupled => solve_offline(
            &cfg,
            setup::offline_coupled_ocp(&cfg)?,
            samples,
            seed,
            out,
            plot,
        ),
    }
}

/// What an [`OfflineSolver`] reports: what every solver has, its own keys of the JSON document,
/// and the parts of the summary line that are its own.
struct Solved {
    cost: f64,
    iterations: usize,
    status: controller::ocp::SqpStatus,
    /// The solver's own keys of the JSON document.
    fields: OcpSolverDoc,
    /// The summary line before `K computed torque` (which problem this is).
    heading: String,
    /// The summary line after the status.
    tail: String,
    /// After the sample count in the Monte Carlo line (which cost it is).
    mc_label: &'static str,
}

/// An offline OCP that [`solve_offline`] solves from computed torque: the Gauss-Newton SQP of
/// section V.B (decoupled or coupled) or the end-constrained SQP of section IV.B
/// (`[ocp] reference = "free"`).
trait OfflineSolver {
    type Shooting: Trajectory;
    fn shooting(&mut self) -> &mut Self::Shooting;
    /// Solves in place from `u`.
    fn solve(&mut self, u: &mut [f64]) -> Solved;
}

impl<S: Trajectory, Q: QpSolver> OfflineSolver for GaussNewton<S, Q> {
    type Shooting = S;

    fn shooting(&mut self) -> &mut S {
        &mut self.shooting
    }

    fn solve(&mut self, u: &mut [f64]) -> Solved {
        let report = GaussNewton::solve(self, u);
        Solved {
            cost: report.cost,
            iterations: report.iterations,
            status: report.status,
            fields: OcpSolverDoc::GaussNewton {
                projected_gradient: report.projected_gradient,
                qp_iterations: report.qp_iterations,
            },
            heading: String::new(),
            tail: String::new(),
            mc_label: "",
        }
    }
}

impl OfflineSolver for setup::OfflineFreeOcp {
    type Shooting = controller::ocp::DecoupledShooting<Drivetrain, Ramp, 2>;

    fn shooting(&mut self) -> &mut Self::Shooting {
        &mut self.shooting
    }

    fn solve(&mut self, u: &mut [f64]) -> Solved {
        let report = setup::OfflineFreeOcp::solve(self, u);
        Solved {
            cost: report.cost,
            iterations: report.iterations,
            status: report.status,
            fields: OcpSolverDoc::FreeReference {
                end_state: self.target,
                end_state_violation: report.violation,
                kkt: report.kkt,
                multipliers: report.multipliers,
                reference: "free".into(),
            },
            heading: format!(
                "section IV.B (free reference, end state {:?}): ",
                self.target
            ),
            tail: format!(", end-state violation {:.1e}", report.violation),
            mc_label: ", ramp-tracking K",
        }
    }
}

/// Solves `ocp` from computed torque, checks both policies by Monte Carlo, writes the JSON and
/// plot.
fn solve_offline<O: OfflineSolver>(
    cfg: &Config,
    mut ocp: O,
    samples: usize,
    seed: u64,
    out: &Path,
    plot: Option<&Path>,
) -> Result<(), Failure> {
    let (model, u_ct, k_ct) = computed_torque_start(cfg, ocp.shooting());
    let (grid, tg) = (
        ocp.shooting().control_grid(),
        ocp.shooting().integrator_grid(),
    );
    let mut u = u_ct.clone();
    let start = Instant::now();
    let report = ocp.solve(&mut u);
    let seconds = start.elapsed().as_secs_f64();
    let params = ocp_samples(cfg, &model, samples, seed)?;
    let check = policy_check(cfg, &model, &params, grid, tg);
    let (mc_ct, mc_opt) = (check.run(&u_ct), check.run(&u));
    let doc = OcpDoc {
        k: report.cost,
        k_computed_torque: k_ct,
        iterations: report.iterations,
        mc: mc_doc(samples, &mc_ct, &mc_opt),
        solve_seconds: seconds,
        status: format!("{:?}", report.status),
        u: u.clone(),
        u_computed_torque: u_ct.clone(),
        solver: report.fields.clone(),
    };
    write_json(out, &doc)?;
    println!(
        "{}K computed torque {k_ct:.4} -> optimal {:.4} in {} iterations, {:.1} ms ({:?}){}\nMonte Carlo ({samples}{}): computed torque K {:.4}, rotating {:.1}%; optimal K {:.4}, rotating {:.1}%",
        report.heading, report.cost, report.iterations, seconds * 1e3, report.status, report.tail,
        report.mc_label, mc_ct.k, 100.0 * mc_ct.rotating, mc_opt.k, 100.0 * mc_opt.rotating
    );
    if let Some(path) = plot {
        plot_ocp(path, ocp.shooting(), &model, &params, cfg, [&u_ct, &u])?;
        wrote(path);
    }
    unless_optimal(&report.status, report.iterations, out)
}

/// The model, the computed-torque knots on the shooting grid (the start of every solve) and their
/// cost.
fn computed_torque_start<S: Trajectory>(
    cfg: &Config,
    shooting: &mut S,
) -> (Drivetrain, Vec<f64>, f64) {
    let model = setup::model(cfg);
    let u_ct = computed_torque(&shooting.control_grid(), &model.nominal_parameters(), 0.0);
    let k_ct = shooting.evaluate(&u_ct, false);
    (model, u_ct, k_ct)
}

/// A solve that stopped short of an optimum fails (exit 1) once its results are written.
fn unless_optimal(
    status: &controller::ocp::SqpStatus,
    iterations: usize,
    out: &Path,
) -> Result<(), Failure> {
    if status.is_optimal() {
        return Ok(());
    }
    Err(Failure::Other(format!(
        "the SQP did not converge: it stopped with status {status:?} after {iterations} \
         iterations ([ocp] max_iterations raises the limit); its last iterate is in {}",
        out.display()
    )))
}

/// `samples` seeded draws of the uncertain parameters.
fn ocp_samples(
    cfg: &Config,
    model: &Drivetrain,
    samples: usize,
    seed: u64,
) -> Result<Vec<Vec<f64>>, Failure> {
    let unc = Uncertainty::from_config(cfg)?;
    Ok(sample_parameters(model, &unc, samples, seed))
}

/// The Monte Carlo check of a policy on the true model: eq. (25) with the ramp reference and the
/// `[ocp]` weights, and the fraction that rotates.
fn policy_check<'a>(
    cfg: &Config,
    model: &'a Drivetrain,
    params: &'a [Vec<f64>],
    grid: controller::ocp::ControlGrid,
    tg: controller::propagate::TimeGrid,
) -> PolicyCheck<'a, Drivetrain, Ramp, 2> {
    let weights = setup::ProblemSettings::offline(cfg).weights;
    PolicyCheck {
        model,
        params,
        initial: setup::initial(cfg),
        reference: &Ramp,
        weights,
        grid,
        tg,
        threshold: 2.0 * std::f64::consts::PI,
    }
}

/// `[[constraint]]` on the section V.B problem: solves from computed torque with the chance
/// constraints at the shooting nodes (SQP, constrained QPs, L1 merit), checks both policies by
/// Monte Carlo on the true model (the fraction of samples satisfying each constraint at each
/// shooting node of its window), writes the JSON and the plot with the bounds.
fn solve_constrained_ocp(
    cfg: &Config,
    mut ocp: setup::OfflineOcp,
    samples: usize,
    seed: u64,
    out: &Path,
    plot: Option<&Path>,
) -> Result<(), Failure> {
    let (model, u_ct, k_ct) = computed_torque_start(cfg, &mut ocp.shooting);
    let (grid, tg) = (ocp.shooting.control_grid(), ocp.shooting.integrator_grid());
    let constraints = cfg.chance_constraints();
    let chaos = setup::offline_chaos(cfg)?;
    let mut chance = ChanceConstrained::new(&constraints, &ocp.shooting, &chaos)
        .map_err(|e| Failure::Other(e.to_string()))?;
    let mut u = u_ct.clone();
    let start = Instant::now();
    let options = setup::offline_options(cfg, 200);
    let report = chance.solve(&mut ocp, &mut u, &Ramp, options);
    let seconds = start.elapsed().as_secs_f64();
    let params = ocp_samples(cfg, &model, samples, seed)?;
    let check = policy_check(cfg, &model, &params, grid, tg);
    let (mc_ct, mc_opt) = (check.run(&u_ct), check.run(&u));
    // The gPC moments and the Monte Carlo fraction satisfied at every shooting node.
    let rows = chance.rows();
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: grid.spacing(),
        knots: &u,
    };
    let runs: Vec<Vec<[f64; 2]>> = params
        .iter()
        .map(|p| {
            controller::propagate::simulate(
                &model,
                p,
                setup::initial(cfg).state(&model, p),
                &input,
                tg,
            )
        })
        .collect();
    let per_step = tg.steps / grid.intervals;
    let mut per_constraint: Vec<ConstraintDoc> = Vec::new();
    for (ci, c) in constraints.iter().enumerate() {
        let mut nodes = Vec::new();
        let (mut worst_mc, mut worst_value) = (1.0f64, f64::NEG_INFINITY);
        for (gi, g) in rows.groups().iter().enumerate() {
            if g.constraint != ci || !rows.is_active(gi) {
                continue;
            }
            let t = grid.knot_time(g.node);
            let bound = if g.upper { c.upper } else { c.lower }.unwrap_or(f64::NAN);
            let holds = runs
                .iter()
                .filter(|x| {
                    let v = c.state.value(x[g.node * per_step], t, &Ramp);
                    if g.upper {
                        v <= bound
                    } else {
                        v >= bound
                    }
                })
                .count() as f64
                / runs.len() as f64;
            let (mean, std) = rows.moments_of(gi);
            worst_mc = worst_mc.min(holds);
            worst_value = worst_value.max(rows.value(gi));
            nodes.push(ConstraintNodeDoc {
                bound,
                mc_fraction_satisfied: holds,
                mean,
                side: if g.upper { "upper" } else { "lower" }.into(),
                slack: chance.qp().slack_of(gi),
                std,
                t,
                value: rows.value(gi),
            });
        }
        per_constraint.push(ConstraintDoc {
            largest_value: worst_value,
            mc_lowest_fraction_satisfied: worst_mc,
            method: c.method.name().into(),
            nodes,
            probability: c.probability,
            state: c.state.name(),
        });
    }
    let doc = ConstrainedOcpDoc {
        k: report.cost,
        k_computed_torque: k_ct,
        constraints: per_constraint,
        iterations: report.iterations,
        max_slack: report.max_slack,
        max_violation: report.max_violation,
        mc: mc_doc(samples, &mc_ct, &mc_opt),
        predicted_decrease: report.predicted_decrease,
        qp_error: report.qp_error.as_ref().map(|e| e.to_string()),
        qp_iterations: report.qp_iterations,
        solve_seconds: seconds,
        status: format!("{:?}", report.status),
        u: u.clone(),
        u_computed_torque: u_ct.clone(),
    };
    write_json(out, &doc)?;
    println!(
        "chance-constrained: K computed torque {k_ct:.4} -> optimal {:.4} in {} iterations, {:.1} ms ({:?}), largest constraint value {:.2e}, largest slack {:.2e}\nMonte Carlo ({samples}): computed torque K {:.4}, rotating {:.1}%; optimal K {:.4}, rotating {:.1}%",
        report.cost, report.iterations, seconds * 1e3, report.status, report.max_violation,
        report.max_slack, mc_ct.k, 100.0 * mc_ct.rotating, mc_opt.k, 100.0 * mc_opt.rotating
    );
    for c in &doc.constraints {
        // The probability as the JSON writes it (`1.0`, not `1`).
        println!(
            "constraint on {} ({}, p = {}): lowest Monte Carlo fraction satisfied at a shooting node {:.4}",
            c.state,
            c.method,
            serde_json::Value::from(c.probability),
            c.mc_lowest_fraction_satisfied
        );
    }
    if let Some(path) = plot {
        plot_ocp(path, &ocp.shooting, &model, &params, cfg, [&u_ct, &u])?;
        wrote(path);
    }
    unless_optimal(&report.status, report.iterations, out)
}

/// What `gpc ocp` was asked for a setpoint model: the loaded configuration, the Monte Carlo
/// check (`--samples`, `--seed`) and the outputs.
struct SetpointRun<'a> {
    cfg: &'a Config,
    samples: usize,
    seed: u64,
    out: &'a Path,
    plot: Option<&'a Path>,
}

/// Real-time iterations at most when [`converged_plan`] repeats the cycle at t = 0.
const MAX_CYCLES: usize = 500;

/// A plan's largest change from one cycle to the next, each input relative to its bounds'
/// range, below which [`converged_plan`] stops.
const PLAN_TOLERANCE: f64 = 1e-9;

/// An open-loop plan of the configured MPC from `[initial] state` and how it was reached.
struct ConvergedPlan {
    /// The knots, input by input (`u[k * NU + j]`).
    u: Vec<f64>,
    /// Cycles run.
    cycles: usize,
    /// Whether the last cycle changed the plan by less than [`PLAN_TOLERANCE`].
    converged: bool,
    /// Whether the iteration ended in a two-cycle instead: every plan equal (to
    /// [`PLAN_TOLERANCE`]) to the one two cycles before, not to the last.
    two_cycle: bool,
    /// The last cycle's change, the largest over the knots relative to the input's range.
    last_change: f64,
    /// The last cycle's cost (eq. 25 of the plan's own prediction, with the slacks' penalty).
    cost: f64,
    /// Whether the last cycle solved, and whether it relaxed a soft constraint.
    solved: bool,
    softened: bool,
    /// Wall time of all cycles, s.
    seconds: f64,
}

/// The largest change between two plans, each input relative to its range.
fn plan_change<const NU: usize>(a: &[f64], b: &[f64], range: &[f64; NU]) -> f64 {
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(i, (a, b))| (a - b).abs() / range[i % NU])
        .fold(0.0, f64::max)
}

/// The configured MPC (`mode`) run to convergence on one state: the cycle at t = 0 from `x0`,
/// repeated (each a real-time Gauss-Newton iteration warm-started at the last plan) until the
/// plan changes by less than [`PLAN_TOLERANCE`] of each input's range (the SQP at its fixed
/// point: the OCP solved once), or returns to the plan of two cycles before (a two-cycle,
/// reported), at most [`MAX_CYCLES`] times.
fn converged_plan<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    mode: Mode,
    x0: [f64; NX],
) -> Result<ConvergedPlan, Failure>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let mut mpc = AnyMpc::<M, Setpoint<NX>, NX, NU, NW, NG>::from_settings(settings, mode)?;
    let range: [f64; NU] = settings.problem.bounds.map(|(lo, hi)| hi - lo);
    let start = Instant::now();
    let mut plan = ConvergedPlan {
        u: mpc.plan().to_vec(),
        cycles: 0,
        converged: false,
        two_cycle: false,
        last_change: f64::NAN,
        cost: f64::NAN,
        solved: false,
        softened: false,
        seconds: 0.0,
    };
    let mut before = plan.u.clone();
    while plan.cycles < MAX_CYCLES && !plan.converged && !plan.two_cycle {
        let outcome = mpc.cycle(0.0, x0);
        plan.cycles += 1;
        plan.last_change = plan_change(mpc.plan(), &plan.u, &range);
        plan.converged = plan.last_change < PLAN_TOLERANCE;
        plan.two_cycle = !plan.converged
            && plan.cycles > 2
            && plan_change(mpc.plan(), &before, &range) < PLAN_TOLERANCE;
        before.copy_from_slice(&plan.u);
        plan.u.copy_from_slice(mpc.plan());
        plan.cost = outcome.cost;
        plan.solved = outcome.solved;
        plan.softened = outcome.softened > 0;
    }
    plan.seconds = start.elapsed().as_secs_f64();
    if !plan.converged {
        eprintln!(
            "warning: the {} plan did not converge in {} cycles ({}): it still changes by {:.2e} \
             of an input's range",
            mode.name(),
            plan.cycles,
            if plan.two_cycle {
                "a two-cycle"
            } else {
                "the most allowed"
            },
            plan.last_change
        );
    }
    Ok(plan)
}

/// One constraint bound's Monte Carlo check: the fraction of samples that break it at some
/// integrator step inside its window, and of all (sample, step) pairs there.
struct BoundCheck {
    state: String,
    side: &'static str,
    bound: f64,
    sample_fraction: f64,
    step_fraction: f64,
    /// The worst value over all samples and steps (largest for an upper bound, smallest for a
    /// lower one).
    worst: f64,
}

/// An open-loop plan checked by Monte Carlo over the prior: the setpoint cost of every sample
/// and the bounds' violations.
struct PlanCheck {
    costs: Vec<f64>,
    /// The setpoint cost at the configured (nominal) parameters.
    nominal_cost: f64,
    bounds: Vec<BoundCheck>,
}

impl PlanCheck {
    fn cost_mean(&self) -> f64 {
        self.costs.iter().sum::<f64>() / self.costs.len() as f64
    }

    fn cost_std(&self) -> f64 {
        let (m, n) = (self.cost_mean(), self.costs.len() as f64);
        let ss: f64 = self.costs.iter().map(|c| (c - m).powi(2)).sum();
        (ss / (n - 1.0).max(1.0)).sqrt()
    }
}

/// The setpoint cost of one trajectory on `tg`: eq. (25)'s tracking term of one deterministic
/// trajectory, `eps int_0^T sum_s q_s (x_s - r_s)^2 dt` with `[mpc] epsilon`, `q_weights` and
/// the setpoints (states without one: 0), by the trapezoid rule on the integrator's grid as
/// the OCP integrates it (without the input and rate terms, which do not depend on the draw).
fn setpoint_cost<const NX: usize>(
    x: &[[f64; NX]],
    eps: f64,
    q: &[f64; NX],
    r: &[f64; NX],
    h: f64,
) -> f64 {
    let at =
        |x: &[f64; NX]| -> f64 { eps * (0..NX).map(|s| q[s] * (x[s] - r[s]).powi(2)).sum::<f64>() };
    let n = x.len();
    let inner: f64 = x[1..n - 1].iter().map(at).sum();
    h * (inner + 0.5 * (at(&x[0]) + at(&x[n - 1])))
}

/// The open-loop trajectories of plan `u` (the MPC's knots) on the model at every parameter
/// vector of `params` from `x0` over `tg`, in parallel.
fn simulate_plan<M, const NX: usize, const NU: usize>(
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    params: &[Vec<f64>],
    x0: [f64; NX],
    u: &[f64],
    tg: controller::propagate::TimeGrid,
) -> Vec<Vec<[f64; NX]>>
where
    M: Describe<NX, NU> + Copy,
{
    use rayon::prelude::*;
    let model = &settings.model;
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: settings.problem.grid.spacing(),
        knots: u,
    };
    params
        .par_iter()
        .map(|p| {
            let mut p = p.clone();
            model.prepare(&mut p);
            controller::propagate::simulate(model, &p, x0, &input, tg)
        })
        .collect()
}

/// Simulates `u` (knots of spacing `spacing`) on model `model` at every parameter vector of
/// `params` from `x0` over `tg`, and checks the trajectories ([`PlanCheck`]).
fn check_plan<M, const NX: usize, const NU: usize>(
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    params: &[Vec<f64>],
    x0: [f64; NX],
    u: &[f64],
    tg: controller::propagate::TimeGrid,
) -> PlanCheck
where
    M: Describe<NX, NU> + Copy,
{
    let runs = simulate_plan(settings, params, x0, u, tg);
    let w = &settings.problem.weights;
    let (eps, q, r) = (w.epsilon, w.q, settings.reference.0);
    let costs = runs
        .iter()
        .map(|x| setpoint_cost(x, eps, &q, &r, tg.h))
        .collect();
    let nominal = [settings.model.nominal_parameters()];
    let nominal_run = &simulate_plan(settings, &nominal, x0, u, tg)[0];
    let nominal_cost = setpoint_cost(nominal_run, eps, &q, &r, tg.h);
    let times = tg.times();
    let mut bounds = Vec::new();
    for c in &settings.constraints {
        for (bound, side) in [(c.upper, "upper"), (c.lower, "lower")] {
            let Some(bound) = bound else { continue };
            let breaks = |v: f64| {
                if side == "upper" {
                    v > bound
                } else {
                    v < bound
                }
            };
            // The steps after the start (the initial state is given) inside the window.
            let steps: Vec<usize> = (1..times.len())
                .filter(|&k| c.active_at(times[k]))
                .collect();
            let (mut samples, mut pairs) = (0usize, 0usize);
            let mut worst = if side == "upper" {
                f64::NEG_INFINITY
            } else {
                f64::INFINITY
            };
            for x in &runs {
                let mut broke = false;
                for &k in &steps {
                    let v = c.state.value(x[k], times[k], &settings.reference);
                    worst = if side == "upper" {
                        worst.max(v)
                    } else {
                        worst.min(v)
                    };
                    if breaks(v) {
                        pairs += 1;
                        broke = true;
                    }
                }
                samples += usize::from(broke);
            }
            bounds.push(BoundCheck {
                state: c.state.name(),
                side,
                bound,
                sample_fraction: samples as f64 / runs.len() as f64,
                step_fraction: pairs as f64 / (runs.len() * steps.len()).max(1) as f64,
                worst,
            });
        }
    }
    PlanCheck {
        costs,
        nominal_cost,
        bounds,
    }
}

/// The document of one plan and its check.
fn plan_doc(plan: &ConvergedPlan, check: &PlanCheck) -> PlanDoc {
    let bounds = check
        .bounds
        .iter()
        .map(|b| BoundDoc {
            bound: b.bound,
            mc_sample_fraction_violated: b.sample_fraction,
            mc_step_fraction_violated: b.step_fraction,
            mc_worst: b.worst,
            side: b.side.into(),
            state: b.state.clone(),
        })
        .collect();
    PlanDoc {
        constraints: bounds,
        converged: plan.converged,
        cost: plan.cost,
        cycles: plan.cycles,
        last_change: plan.last_change,
        mc_cost_mean: check.cost_mean(),
        mc_cost_std: check.cost_std(),
        nominal_parameters_cost: check.nominal_cost,
        softened: plan.softened,
        solve_seconds: plan.seconds,
        solved: plan.solved,
        two_cycle: plan.two_cycle,
        u: plan.u.clone(),
    }
}

/// `gpc ocp` on a setpoint model `M` (any but the drivetrain): the configured robust MPC's OCP
/// and the nominal MPC's, each solved once from `[initial] state` over the `[mpc]` horizon
/// ([`converged_plan`]), both open-loop plans checked by Monte Carlo over the prior
/// ([`check_plan`]); the JSON, the summary and the plot.
fn setpoint_ocp<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    run: &SetpointRun,
) -> Result<(), Failure>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let cfg = run.cfg;
    let settings = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?;
    let nominal = settings.model.nominal_parameters();
    let x0 = settings.initial.state(&settings.model, &nominal);
    let robust = converged_plan::<M, NX, NU, NW, NG>(&settings, Mode::Robust, x0)?;
    let nominal_plan = converged_plan::<M, NX, NU, NW, NG>(&settings, Mode::Nominal, x0)?;
    let unc = Uncertainty::from_config(cfg)?;
    let params = sample_parameters(&settings.model, &unc, run.samples, run.seed);
    let grid = settings.problem.grid;
    let steps = grid.intervals * settings.problem.substeps;
    let tg = controller::propagate::TimeGrid::new(grid.horizon, grid.horizon / steps as f64);
    let checks = [&robust, &nominal_plan].map(|p| check_plan(&settings, &params, x0, &p.u, tg));
    let doc = SetpointOcpDoc {
        horizon: grid.horizon,
        inputs: names(&M::INPUTS),
        intervals: grid.intervals,
        mc: SetpointMcDoc {
            samples: run.samples,
            seed: run.seed,
            steps: tg.steps,
        },
        model: M::NAME.into(),
        nominal: plan_doc(&nominal_plan, &checks[1]),
        q_weights: settings.problem.weights.q.to_vec(),
        robust: plan_doc(&robust, &checks[0]),
        setpoint: settings.reference.0.to_vec(),
        spacing: grid.spacing(),
        states: names(&M::STATES),
        time_unit: M::TIME_UNIT.into(),
        x0: x0.to_vec(),
    };
    write_json(run.out, &doc)?;
    println!(
        "{}: the robust and the nominal MPC's OCP from x0 over {} {} ({} intervals); Monte Carlo \
         of both open-loop plans over {} prior draws",
        M::NAME,
        grid.horizon,
        M::TIME_UNIT,
        grid.intervals,
        run.samples
    );
    for (name, plan, check) in [
        ("robust", &robust, &checks[0]),
        ("nominal", &nominal_plan, &checks[1]),
    ] {
        let violations: Vec<String> = check
            .bounds
            .iter()
            .map(|b| {
                format!(
                    ", {} {} {}: {:.1}% of draws, {:.2}% of steps",
                    b.state,
                    if b.side == "upper" { "<=" } else { ">=" },
                    b.bound,
                    100.0 * b.sample_fraction,
                    100.0 * b.step_fraction
                )
            })
            .collect();
        println!(
            "  {name:<8} {} cycles{}, cost {:.4e}; Monte Carlo setpoint cost {:.4e} +- {:.2e}{}",
            plan.cycles,
            match (plan.converged, plan.two_cycle) {
                (true, _) => String::new(),
                (false, true) => format!(" (a two-cycle of amplitude {:.1e})", plan.last_change),
                (false, false) => " (not converged)".into(),
            },
            plan.cost,
            check.cost_mean(),
            check.cost_std(),
            violations.concat()
        );
    }
    if let Some(path) = run.plot {
        plot_setpoint_plans(
            path,
            &settings,
            &params,
            x0,
            [&robust.u, &nominal_plan.u],
            tg,
        )?;
        wrote(path);
    }
    Ok(())
}

/// The two plans' Monte Carlo state bands (mean and 99%) per state, with the setpoint and the
/// constraint bounds, and their inputs: one column per plan.
fn plot_setpoint_plans<M, const NX: usize, const NU: usize>(
    path: &Path,
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    params: &[Vec<f64>],
    x0: [f64; NX],
    plans: [&[f64]; 2],
    tg: controller::propagate::TimeGrid,
) -> Result<(), Failure>
where
    M: Describe<NX, NU> + Copy,
{
    let t = tg.times();
    struct Column {
        mean: Vec<Vec<f64>>,
        std: Vec<Vec<f64>>,
        inputs: Vec<Vec<f64>>,
    }
    let columns: Vec<Column> = plans
        .iter()
        .map(|u| {
            let input = PiecewiseLinear {
                start: 0.0,
                spacing: settings.problem.grid.spacing(),
                knots: u,
            };
            let states = simulate_plan(settings, params, x0, u, tg);
            let mc = McSamples {
                t: t.clone(),
                xi: vec![],
                states,
            };
            let values: Vec<[f64; NU]> = t.iter().map(|&t| input.value(t)).collect();
            Column {
                mean: (0..NX).map(|s| mc.mean_series(s)).collect(),
                std: (0..NX).map(|s| mc.std_series(s)).collect(),
                inputs: (0..NU)
                    .map(|j| values.iter().map(|v| v[j]).collect())
                    .collect(),
            }
        })
        .collect();
    let setpoints: Vec<Vec<f64>> = (0..NX)
        .map(|s| vec![settings.reference.0[s]; t.len()])
        .collect();
    let bounds: Vec<(usize, String, Vec<f64>)> = settings
        .constraints
        .iter()
        .flat_map(|c| {
            let t = &t;
            [(c.upper, "upper"), (c.lower, "lower")]
                .into_iter()
                .filter_map(move |(b, side)| {
                    let b = b?;
                    let values = t
                        .iter()
                        .map(|&t| if c.active_at(t) { b } else { f64::NAN })
                        .collect();
                    Some((
                        c.state.component(),
                        format!("{side} bound on {}", c.state.name()),
                        values,
                    ))
                })
        })
        .collect();
    let labels: Vec<Vec<String>> = ["robust gPC plan", "nominal plan"]
        .iter()
        .map(|plan| {
            M::STATES
                .iter()
                .map(|q| format!("{plan}: {} [{}]", q.name, q.unit))
                .chain(
                    M::INPUTS
                        .iter()
                        .map(|q| format!("{plan}: {} [{}]", q.name, q.unit)),
                )
                .collect()
        })
        .collect();
    let units: Vec<&str> = M::STATES.iter().chain(&M::INPUTS).map(|q| q.unit).collect();
    let grid: Vec<Vec<Panel>> = columns
        .iter()
        .zip(&labels)
        .map(|(c, labels)| {
            let mut panels: Vec<Panel> = (0..NX)
                .map(|s| {
                    let mut series = vec![Band {
                        label: "Monte Carlo mean, 99% band",
                        mean: &c.mean[s],
                        std: Some(&c.std[s]),
                        filled: true,
                        color: GREY,
                    }];
                    if settings.problem.weights.q[s] > 0.0 {
                        series.push(Band {
                            label: "setpoint",
                            mean: &setpoints[s],
                            std: None,
                            filled: false,
                            color: RED,
                        });
                    }
                    series.extend(bounds.iter().filter(|b| b.0 == s).map(|b| Band {
                        label: &b.1,
                        mean: &b.2,
                        std: None,
                        filled: false,
                        color: ORANGE,
                    }));
                    Panel {
                        title: &labels[s],
                        y_label: units[s],
                        series,
                    }
                })
                .collect();
            panels.extend((0..NU).map(|j| Panel {
                title: &labels[NX + j],
                y_label: units[NX + j],
                series: vec![Band {
                    label: "u(t)",
                    mean: &c.inputs[j],
                    std: None,
                    filled: false,
                    color: GREEN,
                }],
            }));
            panels
        })
        .collect();
    Ok(draw_grid_in(path, &t, M::TIME_UNIT, &grid)?)
}

/// Both policies' Monte Carlo checks as the OCP documents hold them.
fn mc_doc(
    samples: usize,
    computed_torque: &PolicyMonteCarlo,
    optimal: &PolicyMonteCarlo,
) -> OcpMcDoc {
    OcpMcDoc {
        computed_torque: computed_torque.into(),
        optimal: optimal.into(),
        samples,
    }
}

/// `n` seeded draws of the uncertain parameters of `model` (the others nominal).
fn sample_parameters<M: Model<NX, NU>, const NX: usize, const NU: usize>(
    model: &M,
    unc: &Uncertainty,
    n: usize,
    seed: u64,
) -> Vec<Vec<f64>> {
    physical_draws(&unc.dists, n, seed)
        .into_iter()
        .map(|draw| {
            let mut p = model.nominal_parameters();
            for (&i, v) in unc.indices.iter().zip(draw) {
                p[i] = v;
            }
            p
        })
        .collect()
}

fn plot_ocp<S: Trajectory>(
    path: &Path,
    shooting: &S,
    model: &Drivetrain,
    params: &[Vec<f64>],
    cfg: &Config,
    policies: [&[f64]; 2],
) -> Result<(), Failure> {
    let tg = shooting.integrator_grid();
    let t = tg.times();
    let reference = [
        t.iter().map(|&t| Ramp::angle(t)).collect::<Vec<_>>(),
        t.iter().map(|&t| Ramp::speed(t)).collect(),
    ];
    let spacing = shooting.control_grid().spacing();
    // With the free reference, eq. (29) is drawn for comparison only.
    let reference_label = if cfg.ocp.reference == ReferenceKind::Free {
        "eq. (29) ramp (for comparison)"
    } else {
        "reference"
    };
    struct Column {
        mean: [Vec<f64>; 2],
        std: [Vec<f64>; 2],
        mc_mean: [Vec<f64>; 2],
        mc_std: [Vec<f64>; 2],
        nominal: [Vec<f64>; 2],
        torque: Vec<f64>,
    }
    let columns: Vec<Column> = policies
        .iter()
        .map(|u| {
            let traj = shooting.coefficients(u);
            let input = PiecewiseLinear {
                start: 0.0,
                spacing,
                knots: u,
            };
            let runs: Vec<Vec<[f64; 2]>> = params
                .iter()
                .map(|p| {
                    controller::propagate::simulate(
                        model,
                        p,
                        setup::initial(cfg).state(model, p),
                        &input,
                        tg,
                    )
                })
                .collect();
            let mc = McSamples {
                t: t.clone(),
                xi: vec![],
                states: runs,
            };
            let nominal_p = model.nominal_parameters();
            let nom = controller::propagate::simulate(
                model,
                &nominal_p,
                setup::initial(cfg).state(model, &nominal_p),
                &input,
                tg,
            );
            Column {
                mean: [traj.mean_series(0), traj.mean_series(1)],
                std: [traj.std_series(0), traj.std_series(1)],
                mc_mean: [mc.mean_series(0), mc.mean_series(1)],
                mc_std: [mc.std_series(0), mc.std_series(1)],
                nominal: [
                    nom.iter().map(|x| x[0]).collect(),
                    nom.iter().map(|x| x[1]).collect(),
                ],
                torque: t.iter().map(|&t| input.scalar(t)).collect(),
            }
        })
        .collect();
    // The chance constraints' bounds (NaN outside their windows), on their state's panel.
    let bounds: Vec<(usize, String, Vec<f64>)> = cfg
        .chance_constraints()
        .iter()
        .flat_map(|c| {
            let sides = [(c.upper, "upper"), (c.lower, "lower")];
            let t = &t;
            sides.into_iter().filter_map(move |(b, side)| {
                let b = b?;
                let s = c.state.component();
                let values = t
                    .iter()
                    .map(|&t| {
                        if !c.active_at(t) {
                            f64::NAN
                        } else if c.state.is_error() {
                            b + [Ramp::angle(t), Ramp::speed(t)][s]
                        } else {
                            b
                        }
                    })
                    .collect();
                let label = format!(
                    "{side} bound on {} ({}, p = {})",
                    c.state.name(),
                    c.method.name(),
                    c.probability
                );
                Some((s, label, values))
            })
        })
        .collect();
    let optimum = if !cfg.constraint.is_empty() {
        [
            "chance-constrained gPC optimum: angle",
            "chance-constrained gPC optimum: speed",
            "chance-constrained gPC optimum: torque",
        ]
    } else if cfg.ocp.reference == ReferenceKind::Free {
        [
            "free-reference optimum (IV.B): angle",
            "free-reference optimum (IV.B): speed",
            "free-reference optimum (IV.B): torque",
        ]
    } else {
        [
            "robust gPC optimum: angle",
            "robust gPC optimum: speed",
            "robust gPC optimum: torque",
        ]
    };
    let titles = [
        [
            "computed torque: angle",
            "computed torque: speed",
            "computed torque: torque",
        ],
        optimum,
    ];
    let grid: Vec<Vec<Panel>> = columns
        .iter()
        .zip(titles)
        .map(|(c, title)| {
            let mut panels: Vec<Panel> = (0..2)
                .map(|s| Panel {
                    title: title[s],
                    y_label: if s == 0 { "rad" } else { "rad/s" },
                    series: vec![
                        Band {
                            label: "gPC mean, 99% band",
                            mean: &c.mean[s],
                            std: Some(&c.std[s]),
                            filled: true,
                            color: GREY,
                        },
                        Band {
                            label: "Monte Carlo 99% band",
                            mean: &c.mc_mean[s],
                            std: Some(&c.mc_std[s]),
                            filled: false,
                            color: BLACK,
                        },
                        Band {
                            label: reference_label,
                            mean: &reference[s],
                            std: None,
                            filled: false,
                            color: RED,
                        },
                        Band {
                            label: "nominal theta0 = pi/2",
                            mean: &c.nominal[s],
                            std: None,
                            filled: false,
                            color: BLUE,
                        },
                    ]
                    .into_iter()
                    .chain(bounds.iter().filter(|b| b.0 == s).map(|b| Band {
                        label: &b.1,
                        mean: &b.2,
                        std: None,
                        filled: false,
                        color: ORANGE,
                    }))
                    .collect(),
                })
                .collect();
            panels.push(Panel {
                title: title[2],
                y_label: "N m",
                series: vec![Band {
                    label: "u(t)",
                    mean: &c.torque,
                    std: None,
                    filled: false,
                    color: GREEN,
                }],
            });
            panels
        })
        .collect();
    Ok(draw_grid(path, &t, &grid)?)
}
