//! The demo's status line from the two processes' telemetry.
//!
//! Plant and controller publish their telemetry four times a second each, at unrelated
//! instants. Counts from the newest sample of each can disagree (the plant's newer sample has
//! received commands that the controller's older one had not yet counted as sent). So the plant
//! samples are kept for a few seconds and the line pairs the controller's newest sample with the
//! newest plant sample whose plant time is not after the controller's last answered state: every
//! command that plant sample had received answered an earlier state, so the controller had sent
//! it before it published its sample, and received <= sent always holds.

use crate::model::ModelKind;
use shm_types::{ControllerTelemetry, PlantTelemetry};
use std::collections::VecDeque;

/// Plant telemetry samples kept (four seconds at 4 Hz).
const KEEP: usize = 16;

/// The parameter estimate shown in the line (adaptive mode).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShownEstimate {
    /// Posterior mean.
    pub mean: f64,
    /// 99% interval.
    pub low: f64,
    /// Its upper end.
    pub high: f64,
}

/// The recent telemetry of both processes.
#[derive(Clone, Debug, Default)]
pub struct StatusSnapshots {
    plant: VecDeque<PlantTelemetry>,
    controller: Option<ControllerTelemetry>,
}

impl StatusSnapshots {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A new plant sample.
    pub fn push_plant(&mut self, t: PlantTelemetry) {
        if self.plant.len() == KEEP {
            self.plant.pop_front();
        }
        self.plant.push_back(t);
    }

    /// A new controller sample.
    pub fn set_controller(&mut self, t: ControllerTelemetry) {
        self.controller = Some(t);
    }

    /// The newest consistent pair: the controller's newest sample and the newest plant sample
    /// not after its last answered state. `None` until both exist and such a plant sample does.
    pub fn pair(&self) -> Option<(&PlantTelemetry, &ControllerTelemetry)> {
        let c = self.controller.as_ref()?;
        let p = self
            .plant
            .iter()
            .rev()
            .find(|p| p.plant_time <= c.plant_time)?;
        Some((p, c))
    }
}

/// The plant's part of the status line in the model's names and units: the drivetrain's time,
/// angle and its error against the reference `r1`; any other model's time and every state.
fn plant_part(p: &PlantTelemetry, model: ModelKind, r1: Option<f64>) -> String {
    match (model, r1) {
        (ModelKind::Drivetrain, Some(r1)) => format!(
            "t={:6.2} s  angle={:7.3} rad  err={:+7.3}",
            p.plant_time,
            p.x[0],
            p.x[0] - r1
        ),
        _ => {
            let mut part = format!("t={:8.4} {}", p.plant_time, model.time_unit());
            for (q, v) in model.states().iter().zip(p.x) {
                part += &format!("  {}={:.4} {}", q.name, v, q.unit);
            }
            part
        }
    }
}

/// The status line: the plant's part (the drivetrain's angle and its error
/// against the reference `r1`, another model's states), the cycle percentiles, commands sent /
/// received / lost, the plant's skipped periods, the controller's late, softened and failed
/// plans, watchdog events, and the estimate when there is one.
pub fn status_line(
    p: &PlantTelemetry,
    c: &ControllerTelemetry,
    model: ModelKind,
    r1: Option<f64>,
    estimate: Option<ShownEstimate>,
) -> String {
    let mut line = format!(
        "{}  cycle p50/p99={:6.1}/{:6.1} us  \
         cmds sent/recv/lost={}/{}/{}  periods skipped={}  \
         plans late/softened/failed={}/{}/{}  watchdog={}",
        plant_part(p, model, r1),
        c.cycle_p50_us,
        c.cycle_p99_us,
        c.commands_sent,
        p.commands_received,
        p.states_published.saturating_sub(p.commands_received),
        p.overruns,
        c.plans_late,
        c.plans_softened,
        c.plans_failed,
        p.watchdog_events,
    );
    if let Some(e) = estimate.filter(|e| e.mean.is_finite()) {
        line += &format!("  estimate={:.3} [{:.3}, {:.3}]", e.mean, e.low, e.high);
    }
    line
}

/// Plans a monitor may see before it judges the share softened.
const SOFTENED_AFTER: u64 = 50;
/// The share of softened plans above which a monitor warns.
pub const SOFTENED_WARN_FRACTION: f64 = 0.05;

/// A warning in words when more than [`SOFTENED_WARN_FRACTION`] of the plans sent so far (at
/// least 50) relaxed a soft chance constraint: the tightened bounds cannot be met from the
/// states the plant is in, and the controller trades them against its cost every cycle.
pub fn softened_warning(c: &ControllerTelemetry) -> Option<String> {
    let sent = c.commands_sent;
    let share = c.plans_softened as f64 / sent.max(1) as f64;
    (sent >= SOFTENED_AFTER && share > SOFTENED_WARN_FRACTION).then(|| {
        format!(
            "warning: the chance constraints were softened in {:.0}% of the {sent} plans so far \
             ({} plans): their tightened bounds cannot be met from the plant's states, so every \
             such plan trades the bound against the cost (see docs/configuration.md, \
             \"When a constraint is softened\"); the run goes on",
            100.0 * share,
            c.plans_softened
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(t: f64, received: u64) -> PlantTelemetry {
        PlantTelemetry {
            plant_time: t,
            states_published: (t * 100.0) as u64 + 1,
            commands_received: received,
            ..PlantTelemetry::default()
        }
    }

    #[test]
    fn the_pair_never_shows_more_received_than_sent() {
        let mut s = StatusSnapshots::new();
        assert!(s.pair().is_none());
        s.push_plant(plant(1.00, 100));
        s.push_plant(plant(1.25, 125));
        // The controller's sample is older than the newest plant sample.
        s.set_controller(ControllerTelemetry {
            plant_time: 1.12,
            commands_sent: 113,
            ..ControllerTelemetry::default()
        });
        let (p, c) = s.pair().unwrap();
        assert_eq!(p.plant_time, 1.00);
        assert!(p.commands_received <= c.commands_sent);
        // Before the controller answered anything there is no consistent pair.
        let mut early = StatusSnapshots::new();
        early.push_plant(plant(0.25, 0));
        early.set_controller(ControllerTelemetry::default());
        assert!(early.pair().is_none());
    }

    #[test]
    fn old_samples_are_dropped_and_the_line_shows_the_estimate() {
        let mut s = StatusSnapshots::new();
        for k in 0..40 {
            s.push_plant(plant(k as f64 * 0.25, k));
        }
        assert_eq!(s.plant.len(), KEEP);
        let c = ControllerTelemetry {
            plant_time: 9.0,
            commands_sent: 900,
            ..ControllerTelemetry::default()
        };
        let line = status_line(
            &plant(9.0, 36),
            &c,
            ModelKind::Drivetrain,
            Some(8.5),
            Some(ShownEstimate {
                mean: 0.9021,
                low: 0.876,
                high: 0.928,
            }),
        );
        assert!(line.contains("estimate=0.902 [0.876, 0.928]"), "{line}");
        assert!(line.contains("sent/recv/lost=900/36/865"), "{line}");
        assert!(
            line.contains("periods skipped=0  plans late/softened/failed=0/0/0"),
            "{line}"
        );
        let drivetrain = status_line(&plant(9.0, 36), &c, ModelKind::Drivetrain, Some(8.5), None);
        assert!(!drivetrain.contains("estimate"));
        assert!(drivetrain.starts_with("t=  9.00 s  angle="), "{drivetrain}");
    }

    /// Skipped plant periods and the controller's late, softened and failed plans are named
    /// apart, and a share of softened plans above 5% (after 50 plans) is warned about.
    #[test]
    fn plan_outcomes_are_named_and_softening_is_warned_about() {
        let mut p = plant(2.0, 150);
        p.overruns = 3;
        let mut c = ControllerTelemetry {
            plant_time: 2.0,
            commands_sent: 200,
            plans_late: 4,
            plans_softened: 10,
            plans_failed: 1,
            ..ControllerTelemetry::default()
        };
        let line = status_line(&p, &c, ModelKind::Drivetrain, Some(1.0), None);
        assert!(
            line.contains("periods skipped=3  plans late/softened/failed=4/10/1"),
            "{line}"
        );
        assert!(softened_warning(&c).is_none(), "10 of 200 is 5%");
        c.plans_softened = 11;
        let w = softened_warning(&c).expect("11 of 200");
        assert!(
            w.contains("softened in 6% of the 200 plans so far (11 plans)"),
            "{w}"
        );
        c.commands_sent = 40;
        assert!(softened_warning(&c).is_none(), "too few plans to judge");
    }

    #[test]
    fn another_models_line_names_its_states_and_units() {
        let mut p = plant(0.05, 10);
        p.x[..4].copy_from_slice(&[0.8, 0.5, 134.14, 130.0]);
        let line = status_line(
            &p,
            &ControllerTelemetry::default(),
            ModelKind::Cstr,
            None,
            None,
        );
        assert!(
            line.starts_with("t=  0.0500 h  C_a=0.8000 mol/l  C_b=0.5000 mol/l"),
            "{line}"
        );
        assert!(line.contains("T_R=134.1400 degC"), "{line}");
    }

    /// Counts of any size from the wire (the fuzz tests' telemetry): the line shows each as it
    /// is (no sum of two counts that could overflow: a panic in a debug build, a wrapped sum in
    /// a release build).
    #[test]
    fn huge_counts_saturate() {
        let p = PlantTelemetry {
            overruns: u64::MAX - 1,
            ..plant(1.0, 1)
        };
        let c = ControllerTelemetry {
            plant_time: 2.0,
            plans_late: 5,
            ..ControllerTelemetry::default()
        };
        let line = status_line(&p, &c, ModelKind::Drivetrain, Some(1.0), None);
        let parts = format!(
            "periods skipped={}  plans late/softened/failed=5/0/0",
            u64::MAX - 1
        );
        assert!(line.contains(&parts), "{line}");
    }
}
