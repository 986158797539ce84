//! Piecewise-linear torque plans: evaluation and the shift that bridges a failed solve.

use shm_types::{Command, MAX_KNOTS, MIN_KNOTS};

/// A plan held by the plant: knots at `start + i * spacing`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Plant time of the first knot.
    pub start: f64,
    /// Seconds between knots.
    pub spacing: f64,
    /// Knots in use.
    pub len: usize,
    /// Knot values.
    pub knots: [f64; MAX_KNOTS],
}

impl Plan {
    /// The plan of a command that passed [`Command::validate`].
    pub fn from_command(c: &Command) -> Self {
        let len = (c.n_knots as usize).min(MAX_KNOTS);
        Self {
            start: c.plan_start,
            spacing: c.knot_spacing,
            len,
            knots: c.knots,
        }
    }

    /// Plant time of the last knot.
    pub fn end(&self) -> f64 {
        self.start + self.spacing * (self.len.max(1) - 1) as f64
    }

    /// The torque at plant time `t`: linear between knots, the first knot before the start,
    /// `None` after the last knot (the plan is exhausted).
    #[inline]
    pub fn eval(&self, t: f64) -> Option<f64> {
        eval_knots(
            self.start,
            self.spacing,
            &self.knots[..self.len.min(MAX_KNOTS)],
            t,
        )
    }

    /// Like [`Plan::eval`] but holds the last knot after the end.
    #[inline]
    pub fn eval_clamped(&self, t: f64) -> f64 {
        let knots = &self.knots[..self.len.min(MAX_KNOTS)];
        match eval_knots(self.start, self.spacing, knots, t) {
            Some(u) => u,
            None => knots.last().copied().unwrap_or(0.0),
        }
    }
}

/// Evaluates knots at `start + i * spacing` at `t` (see [`Plan::eval`]).
#[inline]
pub fn eval_knots(start: f64, spacing: f64, knots: &[f64], t: f64) -> Option<f64> {
    let first = *knots.first()?;
    if knots.len() < 2 || spacing.is_nan() || spacing <= 0.0 {
        return None;
    }
    let s = (t - start) / spacing;
    if s <= 0.0 {
        return Some(first);
    }
    let last = (knots.len() - 1) as f64;
    if s > last {
        return None;
    }
    let i = (s.floor() as usize).min(knots.len() - 2);
    let w = s - i as f64;
    Some(knots[i] * (1.0 - w) + knots[i + 1] * w)
}

/// Drops the knots of `cmd` that lie wholly before plant time `t` (keeping the interval that
/// contains `t`), moving `plan_start` accordingly. Returns `false`, leaving `cmd` untouched, if
/// fewer than [`MIN_KNOTS`] knots would remain. No padding: a plan that is shifted again and again
/// runs out, and the plant's watchdog takes over.
pub fn shift_plan(cmd: &mut Command, t: f64) -> bool {
    let n = (cmd.n_knots as usize).min(MAX_KNOTS);
    if n < MIN_KNOTS || cmd.knot_spacing.is_nan() || cmd.knot_spacing <= 0.0 || !t.is_finite() {
        return false;
    }
    let s = (t - cmd.plan_start) / cmd.knot_spacing;
    let drop = if s > 0.0 { s.floor() as usize } else { 0 };
    if drop == 0 {
        return true;
    }
    if n < drop + MIN_KNOTS {
        return false;
    }
    cmd.knots.copy_within(drop..n, 0);
    cmd.n_knots = (n - drop) as u32;
    cmd.plan_start += drop as f64 * cmd.knot_spacing;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(knots: &[f64]) -> Command {
        let mut c = Command {
            seq: 1,
            plan_start: 1.0,
            knot_spacing: 0.5,
            n_knots: knots.len() as u32,
            ..Default::default()
        };
        c.knots[..knots.len()].copy_from_slice(knots);
        c
    }

    #[test]
    fn evaluation_is_piecewise_linear() {
        let p = Plan::from_command(&cmd(&[0.0, 1.0, -1.0]));
        assert_eq!(p.eval(0.0), Some(0.0), "before the start: first knot");
        assert_eq!(p.eval(1.0), Some(0.0));
        assert_eq!(p.eval(1.25), Some(0.5));
        assert_eq!(p.eval(1.5), Some(1.0));
        assert_eq!(p.eval(1.75), Some(0.0));
        assert_eq!(
            p.eval(2.0),
            Some(-1.0),
            "the last knot is still in the plan"
        );
        assert_eq!(p.eval(2.0001), None, "exhausted");
        assert_eq!(p.eval_clamped(5.0), -1.0);
        assert_eq!(p.end(), 2.0);
        assert_eq!(eval_knots(0.0, 1.0, &[1.0], 0.0), None);
        assert_eq!(eval_knots(0.0, 1.0, &[], 0.0), None);
    }

    #[test]
    fn shifting_drops_past_knots() {
        let mut c = cmd(&[0.0, 1.0, 2.0, 3.0, 4.0]);
        let before = Plan::from_command(&c);
        assert!(shift_plan(&mut c, 2.2));
        assert_eq!(c.n_knots, 3);
        assert_eq!(c.plan_start, 2.0);
        assert_eq!(&c.knots[..3], &[2.0, 3.0, 4.0]);
        // The shifted plan agrees with the original from t on.
        let after = Plan::from_command(&c);
        for t in [2.2, 2.5, 2.9, 3.0] {
            assert_eq!(after.eval(t), before.eval(t));
        }
        // Shifting to a time before the start changes nothing.
        let mut d = cmd(&[0.0, 1.0]);
        assert!(shift_plan(&mut d, 0.0));
        assert_eq!(
            Plan::from_command(&d),
            Plan::from_command(&cmd(&[0.0, 1.0]))
        );
        // Not enough left: refused, untouched.
        let mut e = cmd(&[0.0, 1.0, 2.0]);
        assert!(!shift_plan(&mut e, 2.1));
        assert_eq!(
            Plan::from_command(&e),
            Plan::from_command(&cmd(&[0.0, 1.0, 2.0]))
        );
        assert!(!shift_plan(&mut e, f64::NAN));
    }
}
