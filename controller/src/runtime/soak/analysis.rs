//! The soak's report from its recordings: every complete episode against the exact in-process
//! closed loop of the same plant, the totals and the checks.

use super::chaos::{outcome, ChaosReport, EpisodeView, FaultKind, FaultOutcome, PlantTiming};
use super::checks::RssFigures;
use super::checks::{account_states, held_command_regressions_across, Check, ControllerRun};
use super::checks::{checks, controller_runs, max_error_after, rss_figures, ControllerFigures};
use super::episodes::{Live, SoakFiles, CHAOS_WARM_UP_S};
use super::plan::{EpisodePlant, SoakPlan};
use super::report::{BoundCounts, Episode, SoakReport, Totals};
use super::{PLANT_HZ, PUBLISH_HZ};
use crate::mpc::{closed_loop, model_loop_at, ClosedLoopSpec, ModelLoopResult};
use crate::noise::NoiseSpec;
use crate::progress::Progress;
use crate::runtime::demo;
use crate::runtime::plant_loop::{PlantRecord, PlantReport, DEFAULT_WATCHDOG_MS};
use crate::runtime::record::read_records;
use crate::runtime::reference::ramp;
use crate::runtime::report::read_report;
use crate::runtime::round_trip::{join, RoundTripParts, RoundTripSample};
use crate::runtime::serve::{ControllerRunReport, CycleRecord};
use crate::runtime::tracking::tracking;
use anyhow::{Context, Result};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};

/// The soak's report from its recordings: every complete episode against the in-process
/// loop of its rest angle (in parallel), the totals and the twelve checks; with chaos, every
/// fault's outcome and the chaos checks.
pub fn analyse(plan: &SoakPlan, files: &SoakFiles, live: &Live) -> Result<SoakReport> {
    let generations = live.controller_starts.len().max(1);
    let (last_json, _) = files.controller_run(generations - 1);
    let ctrl_report: ControllerRunReport = read_report(&last_json)?;
    let rows = controller_rows(files, generations)?;
    let runs = controller_runs(&rows);
    let done: Vec<usize> = (0..live.ran).filter(|i| !live.killed.contains(i)).collect();
    let progress = Progress::new(done.len() as u64, "soak: in-process reference", "episodes");
    let analysed: Vec<(Episode, Vec<RoundTripSample>)> = done
        .par_iter()
        .map(|&i| {
            let e = episode(plan, files, i, &runs, live).map(|e| {
                let round_trips = episode_round_trips(files, i, &e, &rows);
                (e, round_trips)
            });
            progress.inc();
            e
        })
        .collect::<Result<_>>()?;
    progress.finish();
    let (episodes, round_trips): (Vec<Episode>, Vec<Vec<RoundTripSample>>) =
        analysed.into_iter().unzip();
    let round_trips: Vec<RoundTripSample> = round_trips.concat();
    let recorded = |e: &&Episode| !e.controller_recording_lost;
    let ctrl = ControllerFigures::of(
        episodes
            .iter()
            .filter(recorded)
            .filter_map(|e| runs.get(&e.run_id)),
    );
    let mut totals = totals(&episodes, &ctrl, ctrl_report.report.counters.plant_restarts);
    totals.plant_overruns_in_faults = live.chaos.iter().filter_map(|f| f.overruns).sum();
    let rss = controller_rss(live);
    let chaos = plan
        .chaos
        .map(|c| chaos_report(plan, files, live, c.seed, c.rate_per_min));
    let mut checks = checks(plan, &episodes, &totals, &ctrl, rss.as_ref(), live);
    if let Some(c) = &chaos {
        checks.extend(chaos_checks(c));
    }
    let worst = episodes
        .iter()
        .enumerate()
        .filter(|(_, e)| e.faults.is_empty())
        .max_by(|x, y| badness(x.1).total_cmp(&badness(y.1)))
        .map(|(i, _)| i + 1);
    Ok(SoakReport {
        duration_s: episodes.len() as f64 * plan.episode,
        wall_s: live.wall_s,
        episodes: episodes.len(),
        model: plan.cfg.model.name().to_string(),
        time_unit: plan.cfg.model.time_unit().to_string(),
        mode: plan.mode,
        seed: plan.seed,
        interrupted: live.interrupted,
        passed: checks.iter().all(|c| c.passed),
        checks,
        totals,
        cycle_us: ctrl_report.report.cycle_us,
        round_trip_parts: RoundTripParts::of(&round_trips),
        round_trips,
        round_trip_max_us: episodes
            .iter()
            .map(|e| e.round_trip_max_us)
            .fold(0.0, f64::max),
        rss,
        worst_episode: worst,
        episode: episodes,
        chaos,
        killed_episodes: live.killed.iter().map(|i| i + 1).collect(),
    })
}

/// The per-cycle rows of every controller run whose recording exists (a killed one's died
/// with it).
fn controller_rows(files: &SoakFiles, generations: usize) -> Result<Vec<CycleRecord>> {
    let mut rows = Vec::new();
    for g in 0..generations {
        let (_, csv) = files.controller_run(g);
        if g + 1 < generations && !csv.exists() {
            continue;
        }
        let mut r: Vec<CycleRecord> =
            read_records(&csv).with_context(|| format!("reading {}", csv.display()))?;
        rows.append(&mut r);
    }
    Ok(rows)
}

/// Episode `i`'s answered states, its plant recording joined with the controller's rows of
/// its plant run (none when either recording is lost).
fn episode_round_trips(
    files: &SoakFiles,
    i: usize,
    e: &Episode,
    cycles: &[CycleRecord],
) -> Vec<RoundTripSample> {
    if e.recording_lost || e.controller_recording_lost {
        return Vec::new();
    }
    let plant: Vec<PlantRecord> = read_records(&files.episode(i, "csv")).unwrap_or_default();
    join(&plant, cycles, Some(e.run_id))
}

/// The controller's RSS figures: over the whole soak, or with chaos kills over the last
/// controller run (the one that ran to the end), from the warm-up after its start.
fn controller_rss(live: &Live) -> Option<RssFigures> {
    let last_start = live.controller_starts.last().copied().unwrap_or(0.0);
    if last_start == 0.0 {
        return rss_figures(&live.rss, live.warm_up_s);
    }
    let warm = last_start + live.warm_up_s.max(CHAOS_WARM_UP_S);
    rss_figures(&live.rss, warm)
}

/// Every fault's outcome from the plant recordings of the episode it hit and the next one.
fn chaos_report(
    plan: &SoakPlan,
    files: &SoakFiles,
    live: &Live,
    seed: u64,
    rate_per_min: f64,
) -> ChaosReport {
    let slow = plan.slow_down.unwrap_or(1.0);
    let timing = PlantTiming {
        period: plan.state_period,
        wall_period_ms: 1e3 / PUBLISH_HZ * slow,
        // plant-sim's default watchdog, slowed like every wall period.
        watchdog_states: DEFAULT_WATCHDOG_MS * PUBLISH_HZ / 1e3,
        plant_periods_per_ms: PLANT_HZ / 1e3 / slow,
    };
    let mut views: BTreeMap<usize, Recorded> = BTreeMap::new();
    for f in &live.chaos {
        for i in [f.episode, f.episode + 1] {
            if i < live.ran && !views.contains_key(&i) {
                views.insert(i, Recorded::read(files, i, live.killed.contains(&i)));
            }
        }
    }
    let outcomes = live
        .chaos
        .iter()
        .map(|f| {
            let hit = views
                .get(&f.episode)
                .map_or(Recorded::MISSING, Recorded::view);
            let next = views.get(&(f.episode + 1)).map(Recorded::view);
            outcome(f, hit, next, &timing)
        })
        .collect();
    ChaosReport::new(seed, rate_per_min, outcomes)
}

/// An episode's plant outputs as far as they exist.
struct Recorded {
    rows: Option<Vec<PlantRecord>>,
    report: Option<PlantReport>,
}

impl Recorded {
    const MISSING: EpisodeView<'static> = EpisodeView {
        rows: None,
        recording_lost: false,
        commands: None,
        overruns: None,
        published: None,
    };

    fn read(files: &SoakFiles, i: usize, killed: bool) -> Self {
        if killed {
            return Self {
                rows: None,
                report: None,
            };
        }
        Self {
            rows: read_records(&files.episode(i, "csv")).ok(),
            report: read_report(&files.episode(i, "json")).ok(),
        }
    }

    fn view(&self) -> EpisodeView<'_> {
        EpisodeView {
            rows: self.rows.as_deref(),
            recording_lost: self
                .report
                .as_ref()
                .is_some_and(|r| r.recording_error.is_some()),
            commands: self.report.as_ref().map(|r| r.commands_received),
            overruns: self.report.as_ref().map(|r| r.overruns),
            published: self.report.as_ref().map(|r| r.states_published),
        }
    }
}

/// The chaos checks: every fault detected and recovered, the safe input within the watchdog's
/// deadline, the recovery after a controller fault.
fn chaos_checks(c: &ChaosReport) -> Vec<Check> {
    let count = |f: &dyn Fn(&FaultOutcome) -> bool| c.faults.iter().filter(|o| f(o)).count();
    let unsafe_states: u64 = c.faults.iter().map(|o| o.unsafe_states).sum();
    vec![
        Check::at_most(
            "every_fault_detected",
            count(&|o| !o.detected) as f64,
            0.0,
            format!("faults not detected, of {} injected", c.faults.len()),
        ),
        Check::at_most(
            "every_fault_recovered",
            count(&|o| !o.recovered) as f64,
            0.0,
            format!("faults not recovered from, of {} injected", c.faults.len()),
        ),
        Check::at_most(
            "safe_input_within_watchdog_deadline",
            unsafe_states as f64,
            0.0,
            "stalled states past the watchdog's deadline without its safe input",
        ),
        recovery_check(c.controller_recovery_p99_ms()),
    ]
}

fn recovery_check(p99: f64) -> Check {
    const NAME: &str = "controller_fault_recovery_p99_ms";
    const DETAIL: &str = "p99 of the wall time from a controller kill, or a freeze's end, \
                          until the plant held a fresh plan, ms";
    if p99.is_nan() {
        Check::not_judged(
            NAME,
            p99,
            CONTROLLER_RECOVERY_P99_MS,
            "not judged: no controller fault with a recovery",
        )
    } else {
        Check::at_most(NAME, p99, CONTROLLER_RECOVERY_P99_MS, DETAIL)
    }
}

/// The recovery allowed after a controller kill or freeze (p99): the watchdog's 100 ms and
/// a restart.
pub const CONTROLLER_RECOVERY_P99_MS: f64 = 150.0;

/// How far an episode is from its goal: the drivetrain's largest angle error after the settle
/// time, any other model's cost over the in-process loop's.
fn badness(e: &Episode) -> f64 {
    e.max_error_after_settle
        .unwrap_or(e.cost / e.cost_in_process.max(f64::MIN_POSITIVE))
}

fn totals(episodes: &[Episode], ctrl: &ControllerFigures, restarts: u64) -> Totals {
    let sum = |f: &dyn Fn(&Episode) -> u64| episodes.iter().map(f).sum::<u64>();
    // Only the episodes with a surviving controller recording are accounted against it.
    let recorded = |f: &dyn Fn(&Episode) -> u64| {
        episodes
            .iter()
            .filter(|e| !e.controller_recording_lost)
            .map(f)
            .sum::<u64>()
    };
    Totals {
        states_published: sum(&|e| e.states.published),
        states_answered: recorded(&|e| e.states.answered),
        states_missed: recorded(&|e| e.states.gaps),
        states_unaccounted: recorded(&|e| e.states.tail_unaccounted + e.states.not_increasing),
        states_accounted_by_plant_only: sum(&|e| {
            if e.controller_recording_lost {
                e.states.published
            } else {
                0
            }
        }),
        commands_applied: sum(&|e| e.commands_applied),
        commands_lost: sum(&|e| e.states.published.saturating_sub(e.commands_applied)),
        plant_steps: sum(&|e| e.steps),
        plant_overruns: sum(&|e| e.overruns),
        plant_overruns_in_faults: 0,
        plans_late: ctrl.late,
        watchdog_events: sum(&|e| e.watchdog_events),
        plant_restarts_seen: restarts,
    }
}

/// How an episode's control went, against the exact in-process loop of the same plant.
struct ControlFit {
    cost: f64,
    cost_in_process: f64,
    deviation: f64,
    /// The drivetrain's angle errors.
    angle_errors: Option<AngleErrors>,
    bound_violations: Option<BoundCounts>,
}

impl ControlFit {
    /// An episode without a recording.
    fn unknown() -> Self {
        Self {
            cost: f64::NAN,
            cost_in_process: f64::NAN,
            deviation: f64::NAN,
            angle_errors: None,
            bound_violations: None,
        }
    }
}

/// The drivetrain's tracking of its ramp, by the two processes and by the in-process loop.
#[derive(Clone, Copy)]
struct AngleErrors {
    rms: f64,
    after_settle: f64,
    after_settle_in_process: f64,
    final_in_process: f64,
}

/// The drivetrain's episode at rest angle `rest_angle`: its ramp tracking, and its angle against
/// the in-process closed loop ([`closed_loop`]) at equal times.
fn drivetrain_fit(plan: &SoakPlan, rest_angle: f64, rows: &[PlantRecord]) -> Result<ControlFit> {
    let samples = demo::plant_samples(rows);
    let track = tracking(&samples);
    let reference = closed_loop(
        &plan.cfg,
        plan.mode,
        ClosedLoopSpec {
            duration: plan.episode,
            plant_hz: PLANT_HZ,
            control_hz: PUBLISH_HZ,
            rest_angle,
        },
    )?;
    // Both loops sample at the state period: compare at equal times.
    let deviation = samples
        .iter()
        .filter_map(|&(t, angle, _)| {
            let k = (t * PUBLISH_HZ).round() as usize;
            reference.samples.get(k).map(|s| (s[1] - angle).abs())
        })
        .fold(0.0, f64::max);
    let (settle, ramp_angle) = (plan.limits.settle, |t| ramp(t).angle);
    let in_process = reference.samples.iter().map(|s| (s[0], s[1]));
    let errors = AngleErrors {
        rms: track.rms_angle,
        after_settle: max_error_after(samples.iter().map(|s| (s.0, s.1)), settle, ramp_angle),
        after_settle_in_process: max_error_after(in_process, settle, ramp_angle),
        final_in_process: reference.samples.last().map_or(f64::NAN, |s| s[1]),
    };
    Ok(ControlFit {
        cost: track.cost,
        cost_in_process: reference.cost,
        deviation,
        angle_errors: Some(errors),
        bound_violations: None,
    })
}

/// The in-process loop of any model at `truth`, one state per control period from t = 0 (the
/// initial state first), as the plant publishes them.
fn in_process_states(plan: &SoakPlan, truth: &[f64], x0: &[f64]) -> Result<Vec<Vec<f64>>> {
    let steps = plan.states_per_episode() - 1;
    let substeps = (PLANT_HZ / PUBLISH_HZ).round() as usize;
    let (cfg, noise) = (&plan.cfg, NoiseSpec::default());
    let run: ModelLoopResult = crate::with_model!(
        cfg.model,
        model_loop_at,
        (cfg, plan.mode, truth, steps, substeps, &noise)
    )?;
    Ok(std::iter::once(x0.to_vec()).chain(run.x).collect())
}

/// Largest gap of `recorded` to `reference` over states and equal times, each state's as a
/// fraction of its span over `reference` (a state that does not move: of its magnitude, at
/// least 1e-9).
fn relative_deviation<S: AsRef<[f64]>>(recorded: &[S], reference: &[Vec<f64>]) -> f64 {
    let nx = reference.first().map_or(0, Vec::len);
    (0..nx)
        .map(|i| {
            let (lo, hi) = reference
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(x[i]), h.max(x[i]))
                });
            let scale = (hi - lo).max(1e-6 * hi.abs().max(lo.abs())).max(1e-9);
            let gap = recorded
                .iter()
                .zip(reference)
                .map(|(r, x)| (r.as_ref()[i] - x[i]).abs())
                .fold(0.0, f64::max);
            gap / scale
        })
        .fold(0.0, f64::max)
}

/// Any other model's episode: its setpoint cost and `[[constraint]]` bounds against those of
/// the in-process loop of the same plant, and its states' relative gap to it.
fn model_fit(plan: &SoakPlan, truth: &EpisodePlant, rows: &[PlantRecord]) -> Result<ControlFit> {
    let recorded = demo::recorded_states(rows);
    let nx = plan.cfg.model.state_names().len();
    let x0 = recorded.first().map_or(&[][..], |x| &x[..nx]);
    let reference = in_process_states(plan, &truth.truth(&plan.cfg), x0)?;
    let cost = |t: Vec<demo::SetpointTracking>| t.iter().map(|s| s.sum_squared).sum();
    let violations = |b: Vec<demo::BoundCheck>| b.iter().map(|b| b.violating as u64).sum();
    // The recording's states at the reference's times (the same count when none was lost).
    let n = recorded.len().min(reference.len());
    Ok(ControlFit {
        cost: cost(demo::setpoint_tracking(&plan.cfg, &recorded)),
        cost_in_process: cost(demo::setpoint_tracking(&plan.cfg, &reference)),
        deviation: relative_deviation(&recorded[..n], &reference[..n]),
        angle_errors: None,
        bound_violations: Some(BoundCounts {
            two_processes: violations(demo::bound_checks(&plan.cfg, &recorded)),
            in_process: violations(demo::bound_checks(&plan.cfg, &reference)),
        }),
    })
}

/// One episode from its recordings, with the in-process closed loop of the same plant.
fn episode(
    plan: &SoakPlan,
    files: &SoakFiles,
    i: usize,
    runs: &HashMap<u32, ControllerRun>,
    live: &Live,
) -> Result<Episode> {
    let p: PlantReport = read_report(&files.episode(i, "json"))?;
    let csv = files.episode(i, "csv");
    let recording_lost = p.recording_error.is_some();
    let rows: Vec<PlantRecord> = if recording_lost {
        Vec::new()
    } else {
        read_records(&csv).with_context(|| format!("reading {}", csv.display()))?
    };
    let answered = runs.get(&p.run_id).map(|r| r.answered.as_slice());
    let states = account_states(answered.into_iter().flatten().copied(), p.states_published);
    let truth = &plan.plants[i];
    let fit = if recording_lost {
        ControlFit::unknown()
    } else {
        match truth {
            EpisodePlant::RestAngle(a) => drivetrain_fit(plan, *a, &rows)?,
            EpisodePlant::Parameters(_) => model_fit(plan, truth, &rows)?,
        }
    };
    let faults: Vec<FaultKind> = live
        .chaos
        .iter()
        .filter(|f| f.episode == i)
        .filter_map(|f| f.kind)
        .collect();
    let restarts = faults
        .iter()
        .filter(|k| **k == FaultKind::ControllerKill)
        .count() as u64;
    // The controller that served (part of) it was killed if a kill came after its start.
    let start = live.episode_starts.get(i).copied().unwrap_or(0.0);
    let last_controller_start = live.controller_starts.last().copied().unwrap_or(0.0);
    let drivetrain = truth.rest_angle().is_some();
    let parameters = match truth {
        EpisodePlant::Parameters(v) => v.iter().cloned().collect(),
        EpisodePlant::RestAngle(_) => BTreeMap::new(),
    };
    Ok(Episode {
        rest_angle: truth.rest_angle(),
        parameters,
        run_id: p.run_id,
        cost: fit.cost,
        cost_in_process: fit.cost_in_process,
        rms_angle: fit.angle_errors.map(|e| e.rms),
        max_error_after_settle: fit.angle_errors.map(|e| e.after_settle),
        max_error_after_settle_in_process: fit.angle_errors.map(|e| e.after_settle_in_process),
        deviation_from_in_process: fit.deviation,
        final_angle: drivetrain.then_some(p.final_angle),
        final_angle_in_process: fit.angle_errors.map(|e| e.final_in_process),
        final_state: if drivetrain {
            Vec::new()
        } else {
            p.final_state.clone()
        },
        bound_violations: fit.bound_violations,
        states,
        commands_applied: p.commands_received,
        commands_rejected: p.commands_rejected,
        held_command_regressions: held_command_regressions_across(
            rows.iter().map(|r| r.command_seq),
            restarts,
        ),
        late_commands: p.late_commands,
        overruns: p.overruns,
        steps: p.steps,
        watchdog_events: p.watchdog_events,
        round_trip_max_us: p.round_trip_us.max,
        faults,
        controller_restarts: restarts,
        controller_recording_lost: start < last_controller_start,
        recording_lost,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_relative_deviation_is_of_each_states_span() {
        let reference = vec![vec![0.0, 100.0], vec![1.0, 100.0], vec![2.0, 100.0]];
        // State 0 spans 2: a gap of 0.1 is 5%; state 1 does not move: its scale is 1e-4.
        let recorded = [[0.0, 100.0], [1.1, 100.0], [2.0, 100.0]];
        let d = relative_deviation(&recorded, &reference);
        assert!((d - 0.05).abs() < 1e-12, "{d}");
        let moved = [[0.0, 100.0], [1.0, 100.00001], [2.0, 100.0]];
        let d = relative_deviation(&moved, &reference);
        assert!((d - 0.1).abs() < 1e-6, "{d}");
    }
}
