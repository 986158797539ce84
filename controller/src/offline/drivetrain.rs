//! `gpc ocp` on the drivetrain: the section V.B problem solved offline from computed torque
//! ([`solve_offline`]: Gauss-Newton SQP, decoupled or coupled, or section IV.B's
//! end-constrained SQP), or with `[[constraint]]` ([`solve_constrained_ocp`]), both policies
//! checked by Monte Carlo on the true model ([`OcpDoc`], [`ConstrainedOcpDoc`]).

use super::{write_json, Failure, OcpRun};
use crate::config::Config;
use crate::documents::gpc::{
    ConstrainedOcpDoc, ConstraintDoc, ConstraintNodeDoc, OcpDoc, OcpMcDoc, OcpSolveDoc,
    OcpSolverDoc,
};
use crate::model::{Drivetrain, Model};
use crate::ocp::{
    computed_torque, ChanceConstrained, ChanceConstraint, ChanceReport, ControlGrid,
    DecoupledShooting, GaussNewton, PolicyCheck, PolicyMonteCarlo, QpSolver, Ramp, SqpStatus,
    Trajectory,
};
use crate::prior::Prior;
use crate::propagate::{simulate, PiecewiseLinear, TimeGrid};
use crate::setup;
use std::path::Path;
use std::time::Instant;

/// What an [`OfflineSolver`] reports: what every solver has, its own keys of the JSON document,
/// and the parts of the summary line that are its own.
pub struct Solved {
    /// The optimum's cost.
    pub cost: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// Why the SQP stopped.
    pub status: SqpStatus,
    /// The solver's own keys of the JSON document.
    pub fields: OcpSolverDoc,
    /// The summary line before `K computed torque` (which problem this is).
    pub heading: String,
    /// The summary line after the status.
    pub tail: String,
    /// After the sample count in the Monte Carlo line (which cost it is).
    pub mc_label: &'static str,
}

/// An offline OCP that [`solve_offline`] solves from computed torque: the Gauss-Newton SQP of
/// section V.B (decoupled or coupled) or the end-constrained SQP of section IV.B
/// (`[ocp] reference = "free"`).
pub trait OfflineSolver {
    /// The discretised problem.
    type Shooting: Trajectory;
    /// The discretised problem.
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
    type Shooting = DecoupledShooting<Drivetrain, Ramp, 2>;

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
pub fn solve_offline<O: OfflineSolver>(run: &OcpRun, mut ocp: O) -> Result<(), Failure> {
    let (cfg, samples) = (run.cfg, run.samples);
    let (model, u_ct, k_ct) = computed_torque_start(cfg, ocp.shooting());
    let (grid, tg) = (
        ocp.shooting().control_grid(),
        ocp.shooting().integrator_grid(),
    );
    let mut u = u_ct.clone();
    let start = Instant::now();
    let report = ocp.solve(&mut u);
    let seconds = start.elapsed().as_secs_f64();
    let params = ocp_samples(cfg, &model, samples, run.seed)?;
    let check = policy_check(cfg, &model, &params, grid, tg);
    let (mc_ct, mc_opt) = (check.run(&u_ct), check.run(&u));
    let doc = OcpDoc {
        k: report.cost,
        k_computed_torque: k_ct,
        iterations: report.iterations,
        mc: mc_doc(samples, &mc_ct, &mc_opt),
        solve: OcpSolveDoc {
            solve_seconds: seconds,
            status: format!("{:?}", report.status),
            u: u.clone(),
            u_computed_torque: u_ct.clone(),
        },
        solver: report.fields.clone(),
    };
    write_json(run.out, &doc)?;
    println!(
        "{}K computed torque {k_ct:.4} -> optimal {:.4} in {} iterations, {:.1} ms ({:?}){}\nMonte Carlo ({samples}{}): computed torque K {:.4}, rotating {:.1}%; optimal K {:.4}, rotating {:.1}%",
        report.heading, report.cost, report.iterations, seconds * 1e3, report.status, report.tail,
        report.mc_label, mc_ct.k, 100.0 * mc_ct.rotating, mc_opt.k, 100.0 * mc_opt.rotating
    );
    if let Some(path) = run.plot {
        crate::plot::gpc::ocp(path, ocp.shooting(), &model, &params, cfg, [&u_ct, &u])?;
        super::wrote(path);
    }
    unless_optimal(&report.status, report.iterations, run.out)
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
fn unless_optimal(status: &SqpStatus, iterations: usize, out: &Path) -> Result<(), Failure> {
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
    Ok(Prior::from_config(cfg)?.parameter_vectors(&model.nominal_parameters(), samples, seed))
}

/// The Monte Carlo check of a policy on the true model: eq. (25) with the ramp reference and the
/// `[ocp]` weights, and the fraction that rotates.
fn policy_check<'a>(
    cfg: &Config,
    model: &'a Drivetrain,
    params: &'a [Vec<f64>],
    grid: ControlGrid,
    tg: TimeGrid,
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

/// `[[constraint]]` on the section V.B problem: solves from computed torque with the chance
/// constraints at the shooting nodes (SQP, constrained QPs, L1 merit), checks both policies by
/// Monte Carlo on the true model (the fraction of samples satisfying each constraint at each
/// shooting node of its window), writes the JSON and the plot with the bounds.
pub fn solve_constrained_ocp(run: &OcpRun, mut ocp: setup::OfflineOcp) -> Result<(), Failure> {
    let (cfg, samples) = (run.cfg, run.samples);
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
    let params = ocp_samples(cfg, &model, samples, run.seed)?;
    let check = policy_check(cfg, &model, &params, grid, tg);
    let (mc_ct, mc_opt) = (check.run(&u_ct), check.run(&u));
    let runs = simulate_all(cfg, &model, &params, grid, tg, &u);
    let doc = ConstrainedOcpDoc {
        k: report.cost,
        k_computed_torque: k_ct,
        constraints: constraint_docs(&constraints, &chance, &runs, grid, tg),
        iterations: report.iterations,
        max_slack: report.max_slack,
        max_violation: report.max_violation,
        mc: mc_doc(samples, &mc_ct, &mc_opt),
        predicted_decrease: report.predicted_decrease,
        qp_error: report.qp_error.as_ref().map(|e| e.to_string()),
        qp_iterations: report.qp_iterations,
        solve: OcpSolveDoc {
            solve_seconds: seconds,
            status: format!("{:?}", report.status),
            u: u.clone(),
            u_computed_torque: u_ct.clone(),
        },
    };
    write_json(run.out, &doc)?;
    print_constrained(&report, &doc, seconds, samples, [&mc_ct, &mc_opt]);
    if let Some(path) = run.plot {
        crate::plot::gpc::ocp(path, &ocp.shooting, &model, &params, cfg, [&u_ct, &u])?;
        super::wrote(path);
    }
    unless_optimal(&report.status, report.iterations, run.out)
}

/// The open-loop trajectories of the knots `u` on the true model at every parameter vector.
fn simulate_all(
    cfg: &Config,
    model: &Drivetrain,
    params: &[Vec<f64>],
    grid: ControlGrid,
    tg: TimeGrid,
    u: &[f64],
) -> Vec<Vec<[f64; 2]>> {
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: grid.spacing(),
        knots: u,
    };
    params
        .iter()
        .map(|p| simulate(model, p, setup::initial(cfg).state(model, p), &input, tg))
        .collect()
}

/// Every chance constraint's gPC moments and Monte Carlo fraction satisfied at each of its
/// active shooting nodes (`runs`: the optimum's Monte Carlo trajectories).
fn constraint_docs(
    constraints: &[ChanceConstraint],
    chance: &ChanceConstrained,
    runs: &[Vec<[f64; 2]>],
    grid: ControlGrid,
    tg: TimeGrid,
) -> Vec<ConstraintDoc> {
    let rows = chance.rows();
    let per_step = tg.steps / grid.intervals;
    let mut per_constraint = Vec::new();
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
    per_constraint
}

/// The summary of a chance-constrained solve: the solve, both policies' Monte Carlo checks and
/// a line per constraint.
fn print_constrained(
    report: &ChanceReport,
    doc: &ConstrainedOcpDoc,
    seconds: f64,
    samples: usize,
    [mc_ct, mc_opt]: [&PolicyMonteCarlo; 2],
) {
    println!(
        "chance-constrained: K computed torque {:.4} -> optimal {:.4} in {} iterations, {:.1} ms ({:?}), largest constraint value {:.2e}, largest slack {:.2e}\nMonte Carlo ({samples}): computed torque K {:.4}, rotating {:.1}%; optimal K {:.4}, rotating {:.1}%",
        doc.k_computed_torque, report.cost, report.iterations, seconds * 1e3, report.status, report.max_violation,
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
}
