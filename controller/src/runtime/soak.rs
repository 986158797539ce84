//! Checks of a recorded closed-loop soak: pure functions over the controller's per-cycle
//! recording and the plant's per-state recordings, so that each check is testable on its own.

use serde::Serialize;

/// How the controller answered one plant run's states, from its per-cycle recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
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

/// One plant run as the controller saw it, from the rows of its per-cycle recording (see
/// [`super::serve::CYCLE_COLUMNS`]) with that run's id.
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

/// Splits a controller recording (`header`, `rows`) by plant run id.
pub fn controller_runs(
    header: &[String],
    rows: &[Vec<f64>],
) -> Result<std::collections::HashMap<u32, ControllerRun>, String> {
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("the controller recording has no column {name}"))
    };
    let (seq, run, missed, late) = (
        col("state_seq")?,
        col("plant_run")?,
        col("states_missed")?,
        col("plan_late")?,
    );
    let (cycle_allocs, publish_allocs) = (col("cycle_allocations")?, col("publish_allocations")?);
    let mut by_run: std::collections::HashMap<u32, ControllerRun> = Default::default();
    for r in rows {
        let e = by_run.entry(r[run] as u32).or_default();
        e.answered.push(r[seq] as u64);
        e.missed += r[missed] as u64;
        e.late += r[late] as u64;
        // NaN (not counted) wins over any count, so that a missing count cannot pass.
        e.cycle_allocations_max = if r[cycle_allocs].is_nan() || e.cycle_allocations_max.is_nan() {
            f64::NAN
        } else {
            e.cycle_allocations_max.max(r[cycle_allocs])
        };
        e.publish_over_one += u64::from(r[publish_allocs] > 1.0);
    }
    Ok(by_run)
}

/// How many times the command a plant held went back to an older one (seq decreasing): an
/// out-of-order or duplicate command applied. Seq 0 (no command yet) is skipped.
pub fn held_command_regressions(held: impl IntoIterator<Item = u64>) -> u64 {
    let mut last = 0;
    let mut regressions = 0;
    for seq in held.into_iter().filter(|&s| s != 0) {
        if seq < last {
            regressions += 1;
        } else {
            last = seq;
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Check {
    /// Short name.
    pub name: &'static str,
    /// Whether it held.
    pub passed: bool,
    /// The measured value.
    pub value: f64,
    /// The limit it was held to.
    pub limit: f64,
    /// What it means.
    pub detail: String,
}

impl Check {
    /// A check that `value <= limit`.
    pub fn at_most(name: &'static str, value: f64, limit: f64, detail: impl Into<String>) -> Self {
        Self {
            name,
            passed: value <= limit,
            value,
            limit,
            detail: detail.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let header: Vec<String> = [
            "state_seq",
            "plant_run",
            "states_missed",
            "plan_late",
            "cycle_allocations",
            "publish_allocations",
        ]
        .map(String::from)
        .to_vec();
        let rows = vec![
            vec![1.0, 7.0, 0.0, 0.0, 1.0, 40.0],
            vec![3.0, 7.0, 1.0, 1.0, 1.0, 1.0],
            vec![1.0, 9.0, 0.0, 0.0, 2.0, 3.0],
            vec![2.0, 9.0, 0.0, 0.0, 1.0, 1.0],
        ];
        let runs = controller_runs(&header, &rows).unwrap();
        let a = &runs[&7];
        assert_eq!(a.answered, vec![1, 3]);
        assert_eq!((a.missed, a.late, a.cycles()), (1, 1, 2));
        assert_eq!((a.cycle_allocations_max, a.publish_over_one), (1.0, 1));
        assert_eq!(runs[&9].cycle_allocations_max, 2.0);
        let mut uncounted = rows.clone();
        uncounted[3][4] = f64::NAN;
        assert!(controller_runs(&header, &uncounted).unwrap()[&9]
            .cycle_allocations_max
            .is_nan());
        assert!(controller_runs(&header[..2], &rows).is_err());
    }

    #[test]
    fn held_commands_must_not_go_back() {
        assert_eq!(held_command_regressions([0, 0, 3, 3, 4, 7, 7]), 0);
        assert_eq!(held_command_regressions([0, 3, 2, 4, 1, 5]), 2);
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

    #[test]
    fn checks_compare_with_their_limit() {
        assert!(Check::at_most("x", 1.0, 1.0, "").passed);
        assert!(!Check::at_most("x", 1.5, 1.0, "").passed);
        assert!(!Check::at_most("x", f64::NAN, 1.0, "").passed);
    }
}
