//! `gpc ocp` on a setpoint model (any but the drivetrain): the robust and the nominal MPC's
//! OCP, each solved once from `[initial] state` ([`converged_plan`]), both open-loop plans
//! checked by Monte Carlo over the prior ([`check_plan`]; [`SetpointOcpDoc`]).

use super::{names, write_json, wrote, Failure, OcpRun};
use crate::documents::gpc::{BoundDoc, PlanDoc, SetpointMcDoc, SetpointOcpDoc};
use crate::model::{Describe, FromParameters};
use crate::mpc::{AnyMpc, Mode, MpcSettings};
use crate::ocp::{ChanceConstraint, Setpoint};
use crate::prior::Prior;
use crate::propagate::{simulate, PiecewiseLinear, TimeGrid};
use nalgebra::{DMatrix, DVector};
use std::collections::VecDeque;
use std::time::Instant;

/// Real-time iterations at most when [`converged_plan`] repeats the cycle at t = 0.
pub const MAX_CYCLES: usize = 500;

/// A plan's largest change from one cycle to the next, each input relative to its bounds'
/// range, below which [`converged_plan`] stops.
pub const PLAN_TOLERANCE: f64 = 1e-9;

/// The past cycles [`converged_plan`] extrapolates from once the iteration oscillates (the
/// depth of its Anderson acceleration).
pub const ANDERSON_DEPTH: usize = 5;

/// An open-loop plan of the configured MPC from `[initial] state` and how it was reached.
pub struct ConvergedPlan {
    /// The knots, input by input (`u[k * NU + j]`): the last linearisation point, whose full
    /// real-time iteration changed it by [`ConvergedPlan::last_change`].
    pub u: Vec<f64>,
    /// Cycles run (real-time iterations, each one QP).
    pub cycles: usize,
    /// Whether the last cycle's full step changed the plan by less than [`PLAN_TOLERANCE`]:
    /// the plan is a fixed point of the real-time iteration, a KKT point of the OCP.
    pub converged: bool,
    /// Whether the iteration ended in a two-cycle instead: its next plan returned (to
    /// [`PLAN_TOLERANCE`]) to the plan of two cycles before.
    pub two_cycle: bool,
    /// The last cycle's full step, the largest over the knots relative to the input's range.
    pub last_change: f64,
    /// The first cycle whose next plan was extrapolated (Anderson acceleration) rather than
    /// the full step (`None`: every step full).
    pub accelerated_from: Option<usize>,
    /// The last cycle's cost (eq. 25 of the plan's own prediction, with the slacks' penalty) at
    /// [`ConvergedPlan::u`].
    pub cost: f64,
    /// Whether the last cycle solved.
    pub solved: bool,
    /// Whether it relaxed a soft constraint.
    pub softened: bool,
    /// Wall time of all cycles, s.
    pub seconds: f64,
}

/// The largest change between two plans, each input relative to its range.
fn plan_change<const NU: usize>(a: &[f64], b: &[f64], range: &[f64; NU]) -> f64 {
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(i, (a, b))| (a - b).abs() / range[i % NU])
        .fold(0.0, f64::max)
}

/// Anderson acceleration of the fixed-point iteration `x -> x + r(x)` from its history `xs`,
/// `rs` (oldest first; the variables scaled to the inputs' ranges): the combination of the
/// last steps whose linearised residual is least, `x + r - (dX + dR) g` with
/// `g = argmin |r - dR g|` over the differences of consecutive points and residuals. With no
/// history, half the step.
fn anderson_step(xs: &VecDeque<Vec<f64>>, rs: &VecDeque<Vec<f64>>) -> Vec<f64> {
    let (x, r) = (xs.back().unwrap(), rs.back().unwrap());
    let (n, k) = (x.len(), xs.len() - 1);
    if k == 0 {
        return x.iter().zip(r).map(|(x, r)| x + 0.5 * r).collect();
    }
    let dr = DMatrix::from_fn(n, k, |i, j| rs[j + 1][i] - rs[j][i]);
    let mut a = dr.transpose() * &dr;
    let ridge = 1e-12 * (0..k).map(|j| a[(j, j)]).fold(0.0, f64::max);
    for j in 0..k {
        a[(j, j)] += ridge;
    }
    let b = dr.transpose() * DVector::from_column_slice(r);
    let Some(g) = a.cholesky().map(|c| c.solve(&b)) else {
        return x.iter().zip(r).map(|(x, r)| x + 0.5 * r).collect();
    };
    (0..n)
        .map(|i| {
            let back: f64 = (0..k)
                .map(|j| g[j] * (xs[j + 1][i] - xs[j][i] + rs[j + 1][i] - rs[j][i]))
                .sum();
            x[i] + r[i] - back
        })
        .collect()
}

/// The configured MPC (`mode`) run to convergence on one state: the cycle at t = 0 from `x0`,
/// repeated (each a real-time Gauss-Newton iteration linearised at the last plan, the input in
/// force its first knot) until its full step changes the plan by less than [`PLAN_TOLERANCE`]
/// of each input's range, at most [`MAX_CYCLES`] times (or until a cycle fails). The plan is
/// then a fixed point of the real-time iteration: its QP's step vanishes, so it satisfies the
/// OCP's KKT conditions (with the chance constraints' rows and slacks).
///
/// The full step is taken while the iteration does not oscillate. Once a step returns more
/// than halfway to the plan of two cycles before (as in a two-cycle, where the full
/// iteration's Jacobian has an eigenvalue below -1 at the fixed point), every next plan is
/// Anderson's extrapolation from the last [`ANDERSON_DEPTH`] cycles' plans and full steps
/// (`anderson_step`), within the bounds; the history starts again when the step grows
/// tenfold. The stop is on the full step at the linearisation point whichever way that point
/// was reached, so the fixed points are the full iteration's.
pub fn converged_plan<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    mode: Mode,
    x0: [f64; NX],
) -> Result<ConvergedPlan, Failure>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let mut mpc = AnyMpc::<M, Setpoint<NX>, NX, NU, NW, NG>::from_settings(settings, mode)?;
    Ok(converge(&mut mpc, settings.problem.bounds, x0))
}

/// [`converged_plan`] on a given MPC (inputs within `bounds`): `mpc` keeps the state of its
/// last cycle (the full step's plan, the QP's warm start), so that one more cycle from the
/// returned plan ([`crate::mpc::Mpc::set_plan`]) repeats the last one.
pub fn converge<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    mpc: &mut AnyMpc<M, Setpoint<NX>, NX, NU, NW, NG>,
    bounds: [(f64, f64); NU],
    x0: [f64; NX],
) -> ConvergedPlan
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let range: [f64; NU] = bounds.map(|(lo, hi)| hi - lo);
    let start = Instant::now();
    let mut plan = ConvergedPlan {
        u: mpc.plan().to_vec(),
        cycles: 0,
        converged: false,
        two_cycle: false,
        last_change: f64::NAN,
        accelerated_from: None,
        cost: f64::NAN,
        solved: false,
        softened: false,
        seconds: 0.0,
    };
    let n = plan.u.len();
    // The linearisation point before the current one, the next one, and the history of the
    // points and full steps scaled to the ranges.
    let mut before = plan.u.clone();
    let mut next = plan.u.clone();
    let (mut xs, mut rs) = (VecDeque::new(), VecDeque::new());
    let mut least = f64::INFINITY;
    while plan.cycles < MAX_CYCLES {
        let outcome = mpc.cycle(0.0, x0);
        plan.cycles += 1;
        plan.cost = outcome.cost;
        plan.solved = outcome.solved;
        plan.softened = outcome.softened > 0;
        if !plan.solved {
            // The plan stays as it was: no step to judge it by.
            break;
        }
        let full = mpc.plan();
        plan.last_change = plan_change(full, &plan.u, &range);
        if plan.last_change < PLAN_TOLERANCE {
            plan.converged = true;
            break;
        }
        if plan.accelerated_from.is_none()
            && plan.cycles > 1
            && plan_change(full, &before, &range) < 0.5 * plan.last_change
        {
            plan.accelerated_from = Some(plan.cycles);
        }
        if plan.last_change > 10.0 * least {
            xs.clear();
            rs.clear();
            least = f64::INFINITY;
        }
        least = least.min(plan.last_change);
        xs.push_back((0..n).map(|i| plan.u[i] / range[i % NU]).collect());
        rs.push_back(
            (0..n)
                .map(|i| (full[i] - plan.u[i]) / range[i % NU])
                .collect(),
        );
        if xs.len() > ANDERSON_DEPTH + 1 {
            xs.pop_front();
            rs.pop_front();
        }
        if plan.accelerated_from.is_some() {
            for (i, x) in anderson_step(&xs, &rs).into_iter().enumerate() {
                let (lo, hi) = bounds[i % NU];
                next[i] = (x * range[i % NU]).clamp(lo, hi);
            }
        } else {
            next.copy_from_slice(full);
        }
        if plan_change(&next, &before, &range) < PLAN_TOLERANCE {
            plan.two_cycle = true;
            break;
        }
        before.copy_from_slice(&plan.u);
        plan.u.copy_from_slice(&next);
        mpc.set_plan(&next);
    }
    plan.seconds = start.elapsed().as_secs_f64();
    plan
}

/// One constraint bound's Monte Carlo check: the fraction of samples that break it at some
/// integrator step inside its window, and of all (sample, step) pairs there.
pub struct BoundCheck {
    /// The constrained quantity's name.
    pub state: String,
    /// `upper` or `lower`.
    pub side: &'static str,
    /// The bound.
    pub bound: f64,
    /// Fraction of samples that break it.
    pub sample_fraction: f64,
    /// Fraction of (sample, step) pairs that break it.
    pub step_fraction: f64,
    /// The worst value over all samples and steps (largest for an upper bound, smallest for a
    /// lower one).
    pub worst: f64,
}

/// An open-loop plan checked by Monte Carlo over the prior: the setpoint cost of every sample
/// and the bounds' violations.
pub struct PlanCheck {
    /// The setpoint cost of every sample.
    pub costs: Vec<f64>,
    /// The setpoint cost at the configured (nominal) parameters.
    pub nominal_cost: f64,
    /// Every bound's check.
    pub bounds: Vec<BoundCheck>,
}

impl PlanCheck {
    /// The mean setpoint cost.
    pub fn cost_mean(&self) -> f64 {
        self.costs.iter().sum::<f64>() / self.costs.len() as f64
    }

    /// The setpoint cost's sample standard deviation.
    pub fn cost_std(&self) -> f64 {
        let (m, n) = (self.cost_mean(), self.costs.len() as f64);
        let ss: f64 = self.costs.iter().map(|c| (c - m).powi(2)).sum();
        (ss / (n - 1.0).max(1.0)).sqrt()
    }
}

/// The setpoint cost of one trajectory on `tg`: eq. (25)'s tracking term of one deterministic
/// trajectory, `eps int_0^T sum_s q_s (x_s - r_s)^2 dt` with `[mpc] epsilon`, `q_weights` and
/// the setpoints (states without one: 0), by the trapezoid rule on the integrator's grid as
/// the OCP integrates it (without the input and rate terms, which do not depend on the draw).
pub fn setpoint_cost<const NX: usize>(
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
pub fn simulate_plan<M, const NX: usize, const NU: usize>(
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    params: &[Vec<f64>],
    x0: [f64; NX],
    u: &[f64],
    tg: TimeGrid,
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
            simulate(model, &p, x0, &input, tg)
        })
        .collect()
}

/// Simulates `u` (knots of spacing `spacing`) on model `model` at every parameter vector of
/// `params` from `x0` over `tg`, and checks the trajectories ([`PlanCheck`]).
pub fn check_plan<M, const NX: usize, const NU: usize>(
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    params: &[Vec<f64>],
    x0: [f64; NX],
    u: &[f64],
    tg: TimeGrid,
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
            bounds.push(bound_check(
                c,
                side,
                bound,
                &runs,
                &times,
                &settings.reference,
            ));
        }
    }
    PlanCheck {
        costs,
        nominal_cost,
        bounds,
    }
}

/// The Monte Carlo check of one bound (`side` of constraint `c`) on the trajectories `runs`
/// over the integrator's `times`.
fn bound_check<const NX: usize>(
    c: &ChanceConstraint,
    side: &'static str,
    bound: f64,
    runs: &[Vec<[f64; NX]>],
    times: &[f64],
    reference: &Setpoint<NX>,
) -> BoundCheck {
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
    for x in runs {
        let mut broke = false;
        for &k in &steps {
            let v = c.state.value(x[k], times[k], reference);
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
    BoundCheck {
        state: c.state.name(),
        side,
        bound,
        sample_fraction: samples as f64 / runs.len() as f64,
        step_fraction: pairs as f64 / (runs.len() * steps.len()).max(1) as f64,
        worst,
    }
}

/// The document of one plan and its check.
pub fn plan_doc(plan: &ConvergedPlan, check: &PlanCheck) -> PlanDoc {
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
        accelerated_from: plan.accelerated_from,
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
pub fn setpoint_ocp<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    run: &OcpRun,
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
    let params = Prior::from_config(cfg)?.parameter_vectors(&nominal, run.samples, run.seed);
    let grid = settings.problem.grid;
    let steps = grid.intervals * settings.problem.substeps;
    let tg = TimeGrid::new(grid.horizon, grid.horizon / steps as f64);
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
    print_plan("robust", &robust, &checks[0]);
    print_plan("nominal", &nominal_plan, &checks[1]);
    if let Some(path) = run.plot {
        let plans = [&robust.u[..], &nominal_plan.u[..]];
        let runs = plans.map(|u| simulate_plan(&settings, &params, x0, u, tg));
        crate::plot::gpc::setpoint_plans(path, &settings, plans, &runs, tg)?;
        wrote(path);
    }
    unless_converged([("robust", &robust), ("nominal", &nominal_plan)], run.out)
}

/// A plan that did not converge fails the flow (exit 1) once the results are written, as the
/// drivetrain's SQP that stops short of an optimum does.
fn unless_converged(
    plans: [(&str, &ConvergedPlan); 2],
    out: &std::path::Path,
) -> Result<(), Failure> {
    let short: Vec<String> = plans
        .iter()
        .filter(|(_, p)| !p.converged)
        .map(|(name, p)| {
            format!(
                "the {name} plan after {} cycles ({}: its last step {:.2e} of an input's range)",
                p.cycles,
                if p.two_cycle {
                    "a two-cycle"
                } else if !p.solved {
                    "its last cycle failed"
                } else {
                    "the most allowed"
                },
                p.last_change
            )
        })
        .collect();
    if short.is_empty() {
        return Ok(());
    }
    Err(Failure::Other(format!(
        "the OCP did not converge: {}; the last plans are in {}",
        short.join(", "),
        out.display()
    )))
}

/// The summary line of one plan (`name`) and its check.
fn print_plan(name: &str, plan: &ConvergedPlan, check: &PlanCheck) {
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
        match (plan.converged, plan.two_cycle, plan.accelerated_from) {
            (true, _, None) => String::new(),
            (true, _, Some(from)) => format!(" (Anderson-accelerated from cycle {from})"),
            (false, true, _) => format!(" (a two-cycle of amplitude {:.1e})", plan.last_change),
            (false, false, _) => format!(" (not converged: {:.1e})", plan.last_change),
        },
        plan.cost,
        check.cost_mean(),
        check.cost_std(),
        violations.concat()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(converged: bool, two_cycle: bool) -> ConvergedPlan {
        ConvergedPlan {
            u: vec![0.0; 4],
            cycles: 48,
            converged,
            two_cycle,
            last_change: if converged { 1e-10 } else { 1.6e-2 },
            accelerated_from: None,
            cost: 1.0,
            solved: true,
            softened: false,
            seconds: 0.0,
        }
    }

    /// A plan that does not converge fails the flow (exit 1, [`Failure::Other`]) naming it and
    /// how it ended; converged plans pass.
    #[test]
    fn an_unconverged_plan_fails_the_flow() {
        let out = std::path::Path::new("/tmp/plans.json");
        let (good, cycle) = (plan(true, false), plan(false, true));
        assert!(unless_converged([("robust", &good), ("nominal", &good)], out).is_ok());
        match unless_converged([("robust", &cycle), ("nominal", &good)], out) {
            Err(Failure::Other(m)) => {
                assert!(m.contains("robust plan after 48 cycles"), "{m}");
                assert!(
                    m.contains("two-cycle") && m.contains("/tmp/plans.json"),
                    "{m}"
                );
                assert!(!m.contains("nominal"), "{m}");
            }
            other => panic!("{:?}", other.map(|_| ())),
        }
    }

    /// Anderson's step from one point is half the full step; from two points of a linear map
    /// `x -> -2 x` (a two-cycle's eigenvalue below -1) it lands on the fixed point 0.
    #[test]
    fn anderson_step_solves_a_linear_oscillation() {
        let f = |x: f64| -2.0 * x;
        let x = [1.0, 0.7];
        let xs: VecDeque<Vec<f64>> = x.iter().map(|&x| vec![x, 2.0 * x]).collect();
        let rs: VecDeque<Vec<f64>> = xs
            .iter()
            .map(|x| x.iter().map(|&x| f(x) - x).collect())
            .collect();
        let one = anderson_step(
            &xs.range(1..).cloned().collect(),
            &rs.range(1..).cloned().collect(),
        );
        assert!(
            (one[0] - (0.7 + 0.5 * (f(0.7) - 0.7))).abs() < 1e-15,
            "{one:?}"
        );
        let two = anderson_step(&xs, &rs);
        assert!(two.iter().all(|x| x.abs() < 1e-10), "{two:?}");
    }
}
