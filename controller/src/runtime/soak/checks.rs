//! The soak's checks: how the controller answered each plant run, the resident memory, and
//! the twelve [`Check`]s over the complete episodes.

use super::episodes::Live;
use super::plan::{SoakLimits, SoakPlan};
use super::report::{Episode, Totals};
use crate::campaign::record::ROTATION_THRESHOLD;
use crate::config::{Config, QpKind};
use crate::model::ModelKind;
use crate::nan_serde::f64_or_nan;
use crate::runtime::serve::CycleRecord;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// How the controller answered one plant run's states, from its per-cycle recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeqAccount {
    /// States the plant published in this run.
    pub published: u64,
    /// States the controller answered (a command went out).
    pub answered: u64,
    /// States skipped before the first answered one and between two answered ones: the
    /// controller counts these as missed.
    pub gaps: u64,
    /// States after the last answered one (never seen, never counted).
    pub tail_unaccounted: u64,
    /// Answered states whose seq was not above the previous answered one (a duplicate or an
    /// out-of-order answer: must be 0).
    pub not_increasing: u64,
}

impl SeqAccount {
    /// Every published state was answered or counted as missed.
    pub fn complete(&self) -> bool {
        self.tail_unaccounted == 0
            && self.not_increasing == 0
            && self.answered + self.gaps == self.published
    }
}

/// Accounts the states of one plant run: `answered` are the state seqs of that run in the order
/// the controller answered them, `published` how many states the plant published (seqs
/// `1..=published`).
pub fn account_states(answered: impl IntoIterator<Item = u64>, published: u64) -> SeqAccount {
    let mut acc = SeqAccount {
        published,
        ..SeqAccount::default()
    };
    let mut last: Option<u64> = None;
    for seq in answered {
        match last {
            None => acc.gaps += seq.saturating_sub(1),
            Some(prev) if seq <= prev => {
                acc.not_increasing += 1;
                continue;
            }
            Some(prev) => acc.gaps += seq - prev - 1,
        }
        acc.answered += 1;
        last = Some(seq);
    }
    acc.tail_unaccounted = match last {
        Some(l) => published.saturating_sub(l),
        None => published,
    };
    acc
}

/// One plant run as the controller saw it, from the rows of its per-cycle recording
/// ([`CycleRecord`]) with that run's id.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ControllerRun {
    /// The answered state seqs, in the order answered.
    pub answered: Vec<u64>,
    /// States the controller counted as missed (its own counter, per cycle).
    pub missed: u64,
    /// Plans over budget.
    pub late: u64,
    /// The most allocations of one cycle proper (NaN if not counted).
    pub cycle_allocations_max: f64,
    /// Publications that allocated more than one (iceoryx2's loan).
    pub publish_over_one: u64,
}

impl ControllerRun {
    /// Cycles answered in this run.
    pub fn cycles(&self) -> u64 {
        self.answered.len() as u64
    }
}

/// Splits a controller recording by plant run id.
pub fn controller_runs(rows: &[CycleRecord]) -> HashMap<u32, ControllerRun> {
    let mut by_run: HashMap<u32, ControllerRun> = HashMap::new();
    for r in rows {
        let e = by_run.entry(r.plant_run).or_default();
        e.answered.push(r.state_seq);
        e.missed += r.states_missed;
        e.late += r.plan_late;
        // NaN (not counted) wins over any count, so that a missing count cannot pass.
        e.cycle_allocations_max =
            if r.cycle_allocations.is_nan() || e.cycle_allocations_max.is_nan() {
                f64::NAN
            } else {
                e.cycle_allocations_max.max(r.cycle_allocations)
            };
        e.publish_over_one += u64::from(r.publish_allocations > 1.0);
    }
    by_run
}

/// How many times the command a plant held went back to an older one (seq decreasing): an
/// out-of-order or duplicate command applied. Seq 0 (no command yet) is skipped.
pub fn held_command_regressions(held: impl IntoIterator<Item = u64>) -> u64 {
    held_command_regressions_across(held, 0)
}

/// The held commands' seqs of a restarted controller begin again at 1: a drop to one of its
/// first seqs is a restart, not a regression.
const RESTARTED_SEQ_MAX: u64 = 100;

/// [`held_command_regressions`] over a plant run in which the controller restarted `restarts`
/// times: each restart may take the held seq back once, to one of a new run's first seqs.
pub fn held_command_regressions_across(held: impl IntoIterator<Item = u64>, restarts: u64) -> u64 {
    let (mut last, mut resets, mut regressions) = (0, restarts, 0);
    for seq in held.into_iter().filter(|&s| s != 0) {
        if seq >= last {
            last = seq;
        } else if resets > 0 && seq <= RESTARTED_SEQ_MAX {
            resets -= 1;
            last = seq;
        } else {
            regressions += 1;
        }
    }
    regressions
}

/// Largest `|angle - reference(t)|` over the samples `(t, angle)` with `t >= settle`; 0 if none.
pub fn max_error_after(
    samples: impl IntoIterator<Item = (f64, f64)>,
    settle: f64,
    reference: impl Fn(f64) -> f64,
) -> f64 {
    samples
        .into_iter()
        .filter(|(t, _)| *t >= settle)
        .map(|(t, a)| (a - reference(t)).abs())
        .fold(0.0, f64::max)
}

/// Resident memory over a soak.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RssFigures {
    /// RSS at the end of the warm-up, KiB.
    pub after_warm_up_kib: u64,
    /// The last sample, KiB.
    pub end_kib: u64,
    /// The largest sample after the warm-up, KiB.
    pub max_kib: u64,
    /// `max_kib - after_warm_up_kib`.
    pub growth_kib: u64,
    /// Samples taken after the warm-up.
    pub samples: usize,
}

/// RSS figures from samples `(time, KiB)`: the first sample at or after `warm_up` is the
/// baseline.
pub fn rss_figures(samples: &[(f64, u64)], warm_up: f64) -> Option<RssFigures> {
    let after: Vec<u64> = samples
        .iter()
        .filter(|(t, _)| *t >= warm_up)
        .map(|s| s.1)
        .collect();
    let (&base, &end) = (after.first()?, after.last()?);
    let max = after.iter().copied().max().unwrap_or(base);
    Some(RssFigures {
        after_warm_up_kib: base,
        end_kib: end,
        max_kib: max,
        growth_kib: max.saturating_sub(base),
        samples: after.len(),
    })
}

/// One named check of a soak with its measured value and limit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// Short name.
    pub name: String,
    /// Whether it held.
    pub passed: bool,
    /// The measured value (`null` in JSON when not a number).
    #[serde(deserialize_with = "f64_or_nan")]
    pub value: f64,
    /// The limit it was held to (`null` in JSON when infinite: not checked).
    #[serde(deserialize_with = "f64_or_nan")]
    pub limit: f64,
    /// What it means.
    pub detail: String,
}

impl Check {
    /// A check that `value <= limit`.
    pub fn at_most(name: &str, value: f64, limit: f64, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            passed: value <= limit,
            value,
            limit,
            detail: detail.into(),
        }
    }

    /// A check that is not judged (it passes): `value` for the record, why in `detail`.
    pub fn not_judged(name: &str, value: f64, limit: f64, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            passed: true,
            value,
            limit,
            detail: detail.into(),
        }
    }
}

/// The controller's figures over the plant runs of the complete episodes (an interrupted
/// episode's cycles, misses and allocations left out).
pub(super) struct ControllerFigures {
    pub(super) cycles: u64,
    pub(super) missed: u64,
    pub(super) late: u64,
    pub(super) cycle_allocations_max: f64,
    pub(super) publish_over_one: u64,
}

impl ControllerFigures {
    pub(super) fn of<'a>(runs: impl Iterator<Item = &'a ControllerRun>) -> Self {
        let mut f = Self {
            cycles: 0,
            missed: 0,
            late: 0,
            cycle_allocations_max: 0.0,
            publish_over_one: 0,
        };
        for r in runs {
            f.cycles += r.cycles();
            f.missed += r.missed;
            f.late += r.late;
            f.cycle_allocations_max = if r.cycle_allocations_max.is_nan() {
                f64::NAN
            } else {
                f.cycle_allocations_max.max(r.cycle_allocations_max)
            };
            f.publish_over_one += r.publish_over_one;
        }
        f
    }
}

/// Allocations one cycle may make upstream (see the README): Clarabel's timer map once per QP
/// solve (the box QP none).
fn upstream_allocations_per_cycle(cfg: &Config) -> u64 {
    u64::from(cfg.mpc.qp != QpKind::Box) * cfg.mpc.iterations as u64
}

/// The twelve checks over the complete episodes. The controller's own figures (missed states,
/// late plans, allocations) are those of the complete episodes' plant runs, from its per-cycle
/// recording, so that an interrupted episode can fail none of them.
pub(super) fn checks(
    plan: &SoakPlan,
    episodes: &[Episode],
    t: &Totals,
    ctrl: &ControllerFigures,
    rss: Option<&RssFigures>,
    live: &Live,
) -> Vec<Check> {
    let l = &plan.limits;
    // The control is judged on the episodes no chaos fault hit.
    let calm: Vec<Episode> = episodes
        .iter()
        .filter(|e| e.faults.is_empty())
        .cloned()
        .collect();
    let max_of = |f: &dyn Fn(&Episode) -> f64| calm.iter().map(f).fold(0.0, f64::max);
    let cycles = ctrl.cycles.max(1);
    let regressions: u64 = episodes.iter().map(|e| e.held_command_regressions).sum();
    let rejected: u64 = episodes.iter().map(|e| e.commands_rejected).sum();
    let faults = live.chaos.len() as f64;
    let [tracking, bounds_or_rotation] = control_checks(plan, &calm);
    vec![
        Check::at_most(
            "every_state_answered_or_counted",
            t.states_unaccounted as f64,
            0.0,
            "states neither answered nor counted as missed (after the last answer of a plant \
             run, or answered twice / out of order)",
        ),
        Check::at_most(
            "missed_count_matches",
            (ctrl.missed as f64 - t.states_missed as f64).abs(),
            0.0,
            format!(
                "the controller's own missed count ({}) against the gaps in its answers ({})",
                ctrl.missed, t.states_missed
            ),
        ),
        Check::at_most(
            "no_out_of_order_command_applied",
            regressions as f64,
            0.0,
            "times the plant's held command went back to an older one",
        ),
        Check::at_most(
            "no_command_rejected",
            rejected as f64,
            0.0,
            "commands the plant rejected (invalid or not newer)",
        ),
        plant_misses(t, l.max_miss_fraction),
        Check::at_most(
            "controller_deadline_misses",
            t.plans_late as f64 / cycles as f64,
            l.max_miss_fraction,
            format!("plans over budget / cycles ({} of {cycles})", t.plans_late),
        ),
        tracking,
        bounds_or_rotation,
        matches_in_process(plan, max_of(&|e| e.deviation_from_in_process)),
        Check::at_most(
            "no_allocation_in_cycle",
            ctrl.cycle_allocations_max,
            upstream_allocations_per_cycle(&plan.cfg) as f64,
            format!(
                "most heap allocations in one cycle (state checks, planner, command) of the \
                 controller process, counting allocator, over {} cycles; the limit is \
                 Clarabel's one per QP solve",
                ctrl.cycles
            ),
        ),
        Check::at_most(
            "publish_allocations",
            ctrl.publish_over_one as f64,
            2.0 * (episodes.len() as f64 + faults),
            "publications that allocated more than iceoryx2's one loan per sample; allowed: \
             two per plant run and per chaos fault (iceoryx2 updates its connections when a \
             port connects and when it leaves)",
        ),
        rss_flat(l, rss, live.interrupted),
    ]
}

/// The two checks of the control itself: the drivetrain's ramp tracking after the settle time
/// and its rotation; any other model's setpoint cost and `[[constraint]]` bounds against the
/// in-process loop of the same plant.
/// Skipped plant periods over periods, less those a chaos plant freeze or CPU hog caused.
fn plant_misses(t: &Totals, limit: f64) -> Check {
    let own = t.plant_overruns.saturating_sub(t.plant_overruns_in_faults);
    let detail = if t.plant_overruns_in_faults == 0 {
        format!(
            "skipped plant periods / periods ({own} of {})",
            t.plant_steps
        )
    } else {
        format!(
            "skipped plant periods / periods ({own} of {}), besides the {} skipped during \
             chaos plant freezes and CPU hogs",
            t.plant_steps, t.plant_overruns_in_faults
        )
    };
    Check::at_most(
        "plant_deadline_misses",
        own as f64 / t.plant_steps.max(1) as f64,
        limit,
        detail,
    )
}

pub(super) fn control_checks(plan: &SoakPlan, episodes: &[Episode]) -> [Check; 2] {
    if plan.cfg.model == ModelKind::Drivetrain {
        return drivetrain_checks(plan, episodes);
    }
    let l = &plan.limits;
    let ratio = episodes
        .iter()
        .map(|e| e.cost / e.cost_in_process.max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max);
    let counts = episodes.iter().filter_map(|e| e.bound_violations);
    let (two, one) = counts.fold((0, 0), |(a, b), c| (a + c.two_processes, b + c.in_process));
    let bounds = Check::at_most(
        "bounds_as_in_process",
        two as f64,
        (one + episodes.len() as u64) as f64,
        format!(
            "published states outside a [[constraint]] bound, against the in-process loop's \
             {one} at the same times and one per episode"
        ),
    );
    let cost = Check::at_most(
        "setpoint_cost_as_in_process",
        ratio,
        l.max_cost_ratio,
        "largest ratio of an episode's sum (x - setpoint)^2 to the in-process loop's of the same \
         plant",
    );
    if plan.disturbance.is_none() {
        [cost, bounds]
    } else {
        let not_judged = |c: Check| Check::not_judged(&c.name, c.value, f64::INFINITY, NOISY);
        [not_judged(cost), not_judged(bounds)]
    }
}

/// The drivetrain's tracking after the settle time and its rotation. With `--max-angle-error`
/// the error is judged against that fixed limit; without it, against the design's own: an
/// episode's error beyond that of the in-process loop of the same rest angle (a speed limit, say,
/// slows the catch-up in both), by at most `--max-deviation` (the plant's noise or mismatch: 0.5
/// rad). An episode must rotate where its in-process loop does.
fn drivetrain_checks(plan: &SoakPlan, episodes: &[Episode]) -> [Check; 2] {
    let l = &plan.limits;
    let largest = |f: &dyn Fn(&Episode) -> f64| episodes.iter().map(f).fold(0.0, f64::max);
    let error = |e: &Episode| e.max_error_after_settle.unwrap_or(f64::NAN);
    let tracking = match l.max_angle_error {
        Some(limit) => Check::at_most(
            "tracking_error_after_settle",
            largest(&error),
            limit,
            format!(
                "largest |angle - r1| after {} s in any episode, rad",
                l.settle
            ),
        ),
        None => Check::at_most(
            "tracking_error_after_settle",
            largest(&|e| error(e) - e.max_error_after_settle_in_process.unwrap_or(f64::NAN)),
            l.excess_allowed(!plan.disturbance.is_none()),
            format!(
                "largest excess of an episode's |angle - r1| after {} s over the in-process \
                 loop's of the same rest angle, rad",
                l.settle
            ),
        ),
    };
    let rotates = |a: Option<f64>| a.is_some_and(|a| a > ROTATION_THRESHOLD);
    let not_rotated = episodes
        .iter()
        .filter(|e| !rotates(e.final_angle) && rotates(e.final_angle_in_process))
        .count();
    let rotation = Check::at_most(
        "every_episode_rotates",
        not_rotated as f64,
        0.0,
        "episodes whose final angle stays below 2 pi where the in-process loop's passes it",
    );
    [tracking, rotation]
}

/// Why a check against the exact in-process loop is not judged.
const NOISY: &str =
    "not checked: the plant has noise or a mismatch that the in-process loop does not";

fn matches_in_process(plan: &SoakPlan, deviation: f64) -> Check {
    const NAME: &str = "matches_in_process_loop";
    if plan.disturbance.is_none() {
        let detail = if plan.cfg.model == ModelKind::Drivetrain {
            "largest angle gap to the exact in-process closed loop of the same rest angle, rad"
        } else {
            "largest gap of a state to the exact in-process closed loop of the same plant, as a \
             fraction of that state's span in the in-process run"
        };
        Check::at_most(NAME, deviation, plan.limits.max_deviation, detail)
    } else {
        Check::not_judged(NAME, deviation, f64::INFINITY, NOISY)
    }
}

fn rss_flat(l: &SoakLimits, rss: Option<&RssFigures>, interrupted: bool) -> Check {
    const NAME: &str = "rss_flat_after_warm_up";
    match (rss, interrupted) {
        (None, true) => Check::not_judged(
            NAME,
            f64::NAN,
            l.max_rss_growth_kib as f64,
            "not judged: interrupted before a sample after the first episode",
        ),
        _ => Check::at_most(
            NAME,
            rss.map_or(f64::NAN, |r| r.growth_kib as f64),
            l.max_rss_growth_kib as f64,
            "growth of the controller's resident memory after the first episode, KiB",
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc::Mode;
    use crate::runtime::record::{read_records, Record};
    use crate::runtime::soak::plan::SoakLength;

    #[test]
    fn a_complete_run_with_gaps_is_complete() {
        let a = account_states([1, 2, 4, 5, 8, 9, 10], 10);
        assert_eq!(a.answered, 7);
        assert_eq!(a.gaps, 3);
        assert!(a.complete(), "{a:?}");
    }

    #[test]
    fn missing_tail_and_duplicates_are_found() {
        // The first two are missed (counted), then a duplicate, a backwards one and a gap.
        let a = account_states([3, 4, 4, 2, 6], 8);
        assert_eq!(a.not_increasing, 2);
        assert_eq!(a.gaps, 3);
        assert_eq!(a.tail_unaccounted, 2);
        assert!(!a.complete());
        let none = account_states([], 5);
        assert_eq!(none.tail_unaccounted, 5);
        assert!(!none.complete());
    }

    #[test]
    fn a_recording_splits_by_plant_run() {
        let row =
            |seq: u64, run: u32, missed: u64, late: u64, cycle: f64, publish: f64| CycleRecord {
                state_seq: seq,
                plant_run: run,
                states_missed: missed,
                plan_late: late,
                cycle_allocations: cycle,
                publish_allocations: publish,
                ..CycleRecord::from_values(&[])
            };
        let rows = vec![
            row(1, 7, 0, 0, 1.0, 40.0),
            row(3, 7, 1, 1, 1.0, 1.0),
            row(1, 9, 0, 0, 2.0, 3.0),
            row(2, 9, 0, 0, 1.0, 1.0),
        ];
        let runs = controller_runs(&rows);
        let a = &runs[&7];
        assert_eq!(a.answered, vec![1, 3]);
        assert_eq!((a.missed, a.late, a.cycles()), (1, 1, 2));
        assert_eq!((a.cycle_allocations_max, a.publish_over_one), (1.0, 1));
        assert_eq!(runs[&9].cycle_allocations_max, 2.0);
        let mut uncounted = rows.clone();
        uncounted[3].cycle_allocations = f64::NAN;
        assert!(controller_runs(&uncounted)[&9]
            .cycle_allocations_max
            .is_nan());
        // A recording without the columns the soak needs does not read.
        let path = std::env::temp_dir().join(format!("soak-rows-{}.csv", std::process::id()));
        std::fs::write(&path, "state_seq,plant_run\n1,7\n").unwrap();
        assert!(read_records::<CycleRecord>(&path).is_err());
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn held_commands_must_not_go_back() {
        assert_eq!(held_command_regressions([0, 0, 3, 3, 4, 7, 7]), 0);
        assert_eq!(held_command_regressions([0, 3, 2, 4, 1, 5]), 2);
        // A restarted controller's seqs start again: once per restart, and only from 1 on.
        let restarted = [0, 500, 501, 1, 2, 3, 502];
        assert_eq!(held_command_regressions(restarted), 3);
        assert_eq!(held_command_regressions_across(restarted, 1), 0);
        assert_eq!(
            held_command_regressions_across([900, 901, 1, 2, 1, 3], 1),
            1
        );
        assert_eq!(held_command_regressions_across([900, 901, 400, 902], 1), 1);
    }

    #[test]
    fn error_after_settle_ignores_the_transient() {
        let s = [(0.0, 5.0), (1.0, 1.2), (2.0, 2.1), (3.0, 2.95)];
        let e = max_error_after(s, 1.0, |t| t);
        assert!((e - 0.2).abs() < 1e-12, "{e}");
        assert_eq!(max_error_after(s, 10.0, |t| t), 0.0);
    }

    #[test]
    fn rss_growth_is_from_the_warm_up_baseline() {
        let s = [
            (0.0, 100),
            (5.0, 900),
            (10.0, 1000),
            (20.0, 1010),
            (30.0, 1004),
        ];
        let r = rss_figures(&s, 10.0).unwrap();
        assert_eq!(r.after_warm_up_kib, 1000);
        assert_eq!(r.max_kib, 1010);
        assert_eq!(r.growth_kib, 10);
        assert_eq!(r.end_kib, 1004);
        assert_eq!(r.samples, 3);
        assert!(rss_figures(&s, 40.0).is_none());
    }

    /// Without `--max-angle-error` the drivetrain's tracking is judged against the in-process
    /// loop's of the same rest angle (a design that lags is not a runtime failure); with it,
    /// against the fixed limit.
    #[test]
    fn the_drivetrains_tracking_is_judged_against_its_in_process_loop() {
        let limits = SoakLimits {
            max_miss_fraction: 0.05,
            max_angle_error: None,
            settle: 5.0,
            max_deviation: 0.05,
            max_cost_ratio: 1.25,
            max_rss_growth_kib: 1024,
        };
        let length = SoakLength {
            duration: 20.0,
            episode: 10.0,
        };
        let mut plan = SoakPlan::new(Config::paper(), Mode::Robust, length, 1, limits).unwrap();
        let episode = |error: f64, in_process: f64, angle: f64, angle_in_process: f64| Episode {
            max_error_after_settle: Some(error),
            max_error_after_settle_in_process: Some(in_process),
            final_angle: Some(angle),
            final_angle_in_process: Some(angle_in_process),
            ..Episode::default()
        };
        // A lagging design (0.6 rad, as under a speed limit) followed to 0.01 rad passes.
        let lagging = [episode(0.61, 0.60, 7.0, 7.0), episode(0.2, 0.2, 7.0, 7.0)];
        let [tracking, rotation] = control_checks(&plan, &lagging);
        assert!(
            tracking.passed && rotation.passed,
            "{tracking:?} {rotation:?}"
        );
        assert!((tracking.value - 0.01).abs() < 1e-12, "{tracking:?}");
        // 0.1 rad beyond the loop's own error fails; so does a plant that stops where the
        // loop rotates, but not one that stops where the loop stops too.
        let worse = [episode(0.7, 0.6, 5.0, 7.0), episode(0.2, 0.2, 5.0, 5.0)];
        let [tracking, rotation] = control_checks(&plan, &worse);
        assert!(
            !tracking.passed && !rotation.passed,
            "{tracking:?} {rotation:?}"
        );
        assert_eq!(rotation.value, 1.0);
        // The fixed limit judges the error itself; noise allows 0.5 rad beyond the loop's.
        plan.limits.max_angle_error = Some(0.5);
        assert!(!control_checks(&plan, &lagging)[0].passed);
        plan.limits.max_angle_error = None;
        plan.disturbance.angle_noise = Some(0.01);
        assert!(control_checks(&plan, &worse)[0].passed);
    }

    #[test]
    fn checks_compare_with_their_limit() {
        assert!(Check::at_most("x", 1.0, 1.0, "").passed);
        assert!(!Check::at_most("x", 1.5, 1.0, "").passed);
        assert!(!Check::at_most("x", f64::NAN, 1.0, "").passed);
    }
}
