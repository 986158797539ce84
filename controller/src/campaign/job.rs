//! A closed-loop campaign as a job: [`run`] runs a [`CampaignSpec`] (or its slice) scenario by
//! scenario, each selected controller kind on the slice's draws, and writes its document;
//! when interrupted it keeps the draws that finished and says how far it got.
//!
//! Why the slices add up: draw `i` has the same rest angle (the campaign's seeded sequence) and
//! the same noise seed (`noise seed + i`) in whichever slice runs it, every closed loop is
//! deterministic, and everything computed over several draws (summaries, the adaptive MPC's
//! criteria, the energy-matched nominal MPC's control weight) is computed from draws in index
//! order. The energy-matched weight is tuned on the first `tune_draws` draws against the robust
//! MPC's mean energy **on those same draws**, which every slice can compute (it runs the ones
//! outside its own range), so every slice tunes the same weight.

use super::document::{
    CampaignDoc, ControllerDraws, ControllerResult, Results, ScenarioDraws, ScenarioResult,
    Settings, SliceInfo,
};
use super::kind::Kind;
use super::prior::{draw_parameters, DrawSet, PriorDraws};
use super::record::DrawResult;
use super::run::{energy_matched_r, run_controller_draws, run_model_draws};
use super::shard::missing_ranges;
use super::spec::CampaignSpec;
use crate::config::{Config, ConfigError};
use crate::mpc::{closed_loop_with, ClosedLoopResult, ClosedLoopSpec, Mode};
use std::ops::Range;

/// What [`run`] needs besides the spec: a tick per finished closed loop and the interrupt flag.
pub struct Hooks<'a> {
    /// Called once per finished closed loop.
    pub tick: &'a (dyn Fn() + Sync),
    /// True once the run should stop (SIGINT): draws not yet started are skipped.
    pub stop: &'a (dyn Fn() -> bool + Sync),
}

/// Runs the campaign (or its slice). When `hooks.stop()` turns true, the draws that finished
/// are kept and the document is marked `interrupted`.
pub fn run(spec: &CampaignSpec, hooks: &Hooks) -> Result<CampaignDoc, ConfigError> {
    let all = draw_parameters(&spec.cfg, spec.draws, spec.seed)?;
    let mut scenarios = Vec::new();
    let mut complete = true;
    for (hz, bound, p) in spec.runs() {
        if (hooks.stop)() {
            complete = false;
            break;
        }
        let (s, done) = run_scenario(spec, &all, (hz, bound, p), hooks)?;
        complete &= done;
        scenarios.push(s);
    }
    let draws_run = (!complete).then(|| draws_run(spec, &scenarios));
    Ok(CampaignDoc {
        settings: settings(spec),
        shard: spec.shard.map(|s| {
            let r = s.range(spec.draws);
            SliceInfo {
                index: s.index,
                count: s.count,
                first: r.start,
                end: r.end,
            }
        }),
        interrupted: !complete,
        draws_run,
        scenarios,
    })
}

/// Every scenario of `spec` with the draws each selected controller finished in `done` (the
/// scenarios run, in `spec`'s order: a prefix of them).
fn draws_run(spec: &CampaignSpec, done: &[ScenarioResult]) -> Vec<ScenarioDraws> {
    spec.runs()
        .into_iter()
        .enumerate()
        .map(
            |(i, (control_hz, torque_bound, probability))| ScenarioDraws {
                control_hz,
                torque_bound,
                probability,
                draws: spec.range().len(),
                controllers: spec
                    .selection
                    .in_scenario(control_hz.is_some())
                    .map(|kind| ControllerDraws {
                        controller: kind.key().to_string(),
                        finished: done
                            .get(i)
                            .and_then(|s| s.get(kind))
                            .map_or(0, |c| c.draws.len()),
                    })
                    .collect(),
            },
        )
        .collect()
}

fn settings(spec: &CampaignSpec) -> Settings {
    let drivetrain = spec.model_run.is_none();
    Settings {
        draws: spec.draws,
        seed: spec.seed,
        duration_s: drivetrain.then_some(spec.duration),
        disturbances: drivetrain.then_some(spec.disturbances),
        controllers: spec.controllers.clone(),
        tune_draws: drivetrain.then_some(spec.tune_draws),
        tune_steps: drivetrain.then_some(spec.tune_steps),
        config: spec.cfg.clone(),
        model_loop: spec.model_run.clone(),
    }
}

/// The configuration with a scenario's torque bound.
pub fn with_bound(cfg: &Config, bound: f64) -> Config {
    let mut c = cfg.clone();
    c.mpc.torque_min = -bound;
    c.mpc.torque_max = bound;
    c
}

/// One scenario (at the constraints' probability `p`, if given): every kind the selection
/// needs, in the document's order; the flag is false when an interruption left draws undone.
fn run_scenario(
    spec: &CampaignSpec,
    all: &PriorDraws,
    (rate, bound, p): (Option<f64>, Option<f64>, Option<f64>),
    hooks: &Hooks,
) -> Result<(ScenarioResult, bool), ConfigError> {
    let sel = spec.selection;
    let mut c = match bound {
        Some(b) => with_bound(&spec.cfg, b),
        None => spec.cfg.clone(),
    };
    if let Some(p) = p {
        c = c.with_constraint_probability(p);
    }
    let hz = rate.unwrap_or(f64::NAN);
    let mine = DrawSet::slice(all, spec.range());
    let run = |cfg: &Config, kind: Kind| -> Result<ControllerResult, ConfigError> {
        if let Some(m) = &spec.model_run {
            let draws = run_model_draws(cfg, kind, m, mine, hooks.tick, hooks.stop)?;
            return Ok(ControllerResult::new(kind, None, draws, true));
        }
        let draws = run_controller_draws(
            cfg,
            kind,
            spec.duration,
            hz,
            mine,
            &spec.disturbances,
            hooks.tick,
            hooks.stop,
        )?;
        let r_weight = Some(cfg.mpc.r_weight);
        Ok(ControllerResult::new(kind, r_weight, draws, false))
    };
    let mut ran = Results::default();
    for kind in sel.with_required().iter() {
        *ran.slot_mut(kind) = match kind {
            // Tuned on the robust MPC's energy, which ran before it (`Kind::requires`); only in
            // a scenario with a control rate, and not when the tuning was interrupted.
            Kind::EnergyMatched => match (ran.get(Kind::Robust), rate.is_some()) {
                (Some(robust), true) => {
                    match energy_matched_weight(spec, all, &c, hz, robust, hooks)? {
                        Some(r) => {
                            let mut tuned = c.clone();
                            tuned.mpc.r_weight = r;
                            Some(run(&tuned, kind)?)
                        }
                        None => None,
                    }
                }
                _ => None,
            },
            _ => Some(run(&c, kind)?),
        };
    }
    let complete = ran.iter().all(|(_, c)| c.draws.len() == mine.len())
        && (!sel.contains(Kind::EnergyMatched) || ran.get(Kind::EnergyMatched).is_some());
    // Only the selected kinds with a finished draw (the robust MPC run for the tuning alone
    // is left out).
    let mut results = Results::default();
    for kind in sel.iter() {
        *results.slot_mut(kind) = ran.slot_mut(kind).take().filter(|c| !c.draws.is_empty());
    }
    let mut s = ScenarioResult {
        control_hz: rate,
        torque_bound: bound,
        probability: p,
        results,
        criteria: None,
    };
    s.criteria = s.criteria_of(&spec.cfg)?;
    Ok((s, complete))
}

/// The energy-matched nominal MPC's control weight: bisection on the tuning draws (without
/// disturbances: R is a property of the controller) towards the robust MPC's mean energy on
/// those draws (with the campaign's disturbances). `None` if interrupted.
fn energy_matched_weight(
    spec: &CampaignSpec,
    all: &PriorDraws,
    cfg: &Config,
    hz: f64,
    robust: &ControllerResult,
    hooks: &Hooks,
) -> Result<Option<f64>, ConfigError> {
    let tune = spec.tune_range();
    let Some(target) = robust_energy_on(spec, all, cfg, hz, tune.clone(), &robust.draws, hooks)?
    else {
        return Ok(None);
    };
    energy_matched_r(
        cfg,
        target,
        spec.duration,
        hz,
        DrawSet::slice(all, tune),
        spec.tune_steps,
        hooks.tick,
        hooks.stop,
    )
}

/// The robust MPC's mean energy on the draws `tune`: from `have` where this slice ran them,
/// otherwise run here; summed in index order (the same number in every slice). `None` if
/// interrupted.
fn robust_energy_on(
    spec: &CampaignSpec,
    all: &PriorDraws,
    cfg: &Config,
    hz: f64,
    tune: Range<usize>,
    have: &[DrawResult],
    hooks: &Hooks,
) -> Result<Option<f64>, ConfigError> {
    let mut energy: Vec<Option<f64>> = vec![None; tune.len()];
    for d in have.iter().filter(|d| tune.contains(&d.draw)) {
        energy[d.draw - tune.start] = d.energy;
    }
    for gap in missing_ranges(&energy) {
        let range = tune.start + gap.start..tune.start + gap.end;
        let extra = run_controller_draws(
            cfg,
            Kind::Robust,
            spec.duration,
            hz,
            DrawSet::slice(all, range),
            &spec.disturbances,
            hooks.tick,
            hooks.stop,
        )?;
        for d in extra {
            energy[d.draw - tune.start] = d.energy;
        }
    }
    let values: Option<Vec<f64>> = energy.into_iter().collect();
    Ok(values.map(|v| v.iter().sum::<f64>() / v.len().max(1) as f64))
}

/// The adaptive MPC's closed loop on a plant of rest angle `angle` in the drivetrain's
/// `scenario` of `spec` (its rate and bound), with the campaign's disturbances: the run whose
/// posterior over time the posterior figure draws.
pub fn posterior_run(
    spec: &CampaignSpec,
    scenario: &ScenarioResult,
    angle: f64,
) -> Result<ClosedLoopResult, ConfigError> {
    let c = with_bound(&spec.cfg, scenario.torque_bound.unwrap_or(f64::NAN));
    let run_spec = ClosedLoopSpec {
        duration: spec.duration,
        plant_hz: 1000.0,
        control_hz: scenario.control_hz.unwrap_or(f64::NAN),
        rest_angle: angle,
    };
    closed_loop_with(&c, Mode::Adaptive, run_spec, &spec.disturbances)
}
