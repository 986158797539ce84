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
use std::time::Instant;

/// Real-time iterations at most when [`converged_plan`] repeats the cycle at t = 0.
pub const MAX_CYCLES: usize = 500;

/// A plan's largest change from one cycle to the next, each input relative to its bounds'
/// range, below which [`converged_plan`] stops.
pub const PLAN_TOLERANCE: f64 = 1e-9;

/// An open-loop plan of the configured MPC from `[initial] state` and how it was reached.
pub struct ConvergedPlan {
    /// The knots, input by input (`u[k * NU + j]`).
    pub u: Vec<f64>,
    /// Cycles run.
    pub cycles: usize,
    /// Whether the last cycle changed the plan by less than [`PLAN_TOLERANCE`].
    pub converged: bool,
    /// Whether the iteration ended in a two-cycle instead: every plan equal (to
    /// [`PLAN_TOLERANCE`]) to the one two cycles before, not to the last.
    pub two_cycle: bool,
    /// The last cycle's change, the largest over the knots relative to the input's range.
    pub last_change: f64,
    /// The last cycle's cost (eq. 25 of the plan's own prediction, with the slacks' penalty).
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

/// The configured MPC (`mode`) run to convergence on one state: the cycle at t = 0 from `x0`,
/// repeated (each a real-time Gauss-Newton iteration warm-started at the last plan) until the
/// plan changes by less than [`PLAN_TOLERANCE`] of each input's range (the SQP at its fixed
/// point: the OCP solved once), or returns to the plan of two cycles before (a two-cycle,
/// reported), at most [`MAX_CYCLES`] times.
pub fn converged_plan<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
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
    Ok(())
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
