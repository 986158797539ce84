//! Shared pieces of the benchmarks: recorded closed-loop states to feed the controller cycle.

use controller::config::Config;
use controller::mpc::{closed_loop, ClosedLoopSpec, Mode};
use shm_types::PlantState;

/// The states a 100 Hz controller measures along an in-process closed loop of the robust MPC
/// (`duration` seconds from rest at `rest_angle`), as wire messages with increasing sequence
/// numbers: realistic inputs for one controller cycle, warm start included.
pub fn closed_loop_states(cfg: &Config, rest_angle: f64, duration: f64) -> Vec<PlantState> {
    let spec = ClosedLoopSpec {
        duration,
        plant_hz: 1000.0,
        control_hz: 100.0,
        rest_angle,
    };
    let run = closed_loop(cfg, Mode::Robust, spec).expect("the default config is valid");
    run.samples
        .iter()
        .enumerate()
        .map(|(i, &[t, angle, speed])| PlantState {
            seq: i as u64 + 1,
            plant_time: t,
            angle,
            speed,
            run_id: 1,
            ..Default::default()
        })
        .collect()
}

/// Replays `states` into a cycle forever: after the last one, the sequence numbers go on and a
/// new plant run id starts the clock again (the controller resets its warm start, as it would).
pub struct Replay {
    states: Vec<PlantState>,
    next: usize,
    lap: u64,
}

impl Replay {
    /// Replays `states` (non-empty).
    pub fn new(states: Vec<PlantState>) -> Self {
        assert!(!states.is_empty());
        Self {
            states,
            next: 0,
            lap: 0,
        }
    }

    /// The next state, stamped `now_ns`.
    pub fn next_state(&mut self, now_ns: u64) -> PlantState {
        let mut s = self.states[self.next];
        s.run_id = 1 + self.lap as u32;
        s.timestamp_ns = now_ns;
        self.next += 1;
        if self.next == self.states.len() {
            self.next = 0;
            self.lap += 1;
        }
        s
    }
}
