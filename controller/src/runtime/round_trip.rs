//! The parts of the plant's round trip, state by state: both processes' recordings joined by
//! the state's sequence number (both clocks are `CLOCK_MONOTONIC`, so the parts add up).
//!
//! A state's round trip (the plant publishing it -> the plant holding its command) is
//! `wake + cycle + delivery`: the controller taking the state off its subscriber (`wake_us` of
//! [`CycleRecord`]), the controller's cycle up to the command's publication (`cycle_us`), and
//! the command reaching the plant (`delivery`: the rest, the event notification and the
//! plant's own wake-up among it; `notify_us` is the controller's share of that).

use super::plant_loop::PlantRecord;
use super::serve::CycleRecord;
use super::stats::Percentiles;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// One answered state's round trip and its parts, microseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoundTripSample {
    /// The state's sequence number.
    pub state_seq: u64,
    /// The plant's round trip: the state published -> its command held.
    pub round_trip_us: f64,
    /// The state published -> the controller taking it.
    pub wake_us: f64,
    /// The state taken -> the command published (the controller's cycle).
    pub cycle_us: f64,
    /// The command published -> the plant holding it.
    pub delivery_us: f64,
    /// The controller's notification of the command event (part of the delivery).
    pub notify_us: f64,
}

/// The answered states of one plant run: every plant row with a round trip whose state the
/// controller recorded for that run (`plant_run`: the plant's `run_id`; `None` joins on the
/// sequence number alone, for a recording of one plant run).
pub fn join(
    plant: &[PlantRecord],
    cycles: &[CycleRecord],
    plant_run: Option<u32>,
) -> Vec<RoundTripSample> {
    let by_seq: HashMap<u64, &CycleRecord> = cycles
        .iter()
        .filter(|c| plant_run.is_none_or(|run| c.plant_run == run))
        .map(|c| (c.state_seq, c))
        .collect();
    plant
        .iter()
        .filter(|p| p.round_trip_us.is_finite())
        .filter_map(|p| {
            let c = by_seq.get(&p.state_seq)?;
            Some(RoundTripSample {
                state_seq: p.state_seq,
                round_trip_us: p.round_trip_us,
                wake_us: c.wake_us,
                cycle_us: c.cycle_us,
                delivery_us: p.round_trip_us - c.wake_us - c.cycle_us,
                notify_us: c.notify_us,
            })
        })
        .collect()
}

/// The distribution of each part over the joined states (`controller demo`'s
/// `round_trip_parts`), microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RoundTripParts {
    /// The round trip.
    pub round_trip_us: Percentiles,
    /// The state published -> the controller taking it.
    pub wake_us: Percentiles,
    /// The controller's cycle.
    pub cycle_us: Percentiles,
    /// The command published -> the plant holding it.
    pub delivery_us: Percentiles,
    /// The controller's notification, within the delivery.
    pub notify_us: Percentiles,
}

impl RoundTripParts {
    /// The percentiles of each part of `samples`.
    pub fn of(samples: &[RoundTripSample]) -> Self {
        let part = |f: fn(&RoundTripSample) -> f64| {
            Percentiles::of_values(samples.iter().map(f).collect())
        };
        Self {
            round_trip_us: part(|s| s.round_trip_us),
            wake_us: part(|s| s.wake_us),
            cycle_us: part(|s| s.cycle_us),
            delivery_us: part(|s| s.delivery_us),
            notify_us: part(|s| s.notify_us),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::record::Record;

    fn plant_row(state_seq: u64, round_trip_us: f64) -> PlantRecord {
        PlantRecord {
            state_seq,
            round_trip_us,
            ..PlantRecord::from_values(&[])
        }
    }

    fn cycle_row(state_seq: u64, run: u32, wake: f64, cycle: f64) -> CycleRecord {
        CycleRecord {
            state_seq,
            plant_run: run,
            wake_us: wake,
            cycle_us: cycle,
            notify_us: 1.0,
            ..CycleRecord::from_values(&[])
        }
    }

    #[test]
    fn the_parts_add_up_to_the_round_trip_of_each_answered_state() {
        let plant = [
            plant_row(1, 100.0),
            plant_row(2, f64::NAN), // never answered
            plant_row(3, 60.0),
            plant_row(4, 80.0), // answered, but not in the controller's recording
        ];
        let cycles = [
            cycle_row(1, 7, 30.0, 20.0),
            cycle_row(3, 7, 10.0, 15.0),
            cycle_row(3, 9, 99.0, 99.0), // another plant run's state 3
        ];
        let joined = join(&plant, &cycles, Some(7));
        assert_eq!(joined.len(), 2);
        assert_eq!((joined[0].state_seq, joined[0].delivery_us), (1, 50.0));
        assert_eq!((joined[1].state_seq, joined[1].delivery_us), (3, 35.0));
        for s in &joined {
            assert_eq!(s.wake_us + s.cycle_us + s.delivery_us, s.round_trip_us);
        }
        let parts = RoundTripParts::of(&joined);
        assert_eq!(parts.round_trip_us.count, 2);
        assert_eq!(parts.round_trip_us.max, 100.0);
        assert_eq!(parts.wake_us.p50, 10.0);
    }
}
