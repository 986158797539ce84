//! Piecewise-linear input plans (one curve per input, knot-major as on the wire): evaluation
//! and the shift that bridges a failed solve.

use shm_types::{InputPlan, MAX_INPUTS, MAX_KNOTS, MAX_PLAN_VALUES, MIN_KNOTS};

/// A plan held by the plant: knot `k` at `start + k * spacing`, input `j` of knot `k` at
/// `knots[k * inputs + j]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Plant time of the first knot.
    pub start: f64,
    /// Plant time between knots.
    pub spacing: f64,
    /// Knots in use (per input).
    pub len: usize,
    /// Inputs per knot.
    pub inputs: usize,
    /// Knot values, knot-major.
    pub knots: [f64; MAX_PLAN_VALUES],
}

impl Plan {
    /// The plan of a command that passed [`InputPlan::validate`].
    pub fn from_command(c: &InputPlan) -> Self {
        Self {
            start: c.plan_start,
            spacing: c.knot_spacing,
            len: (c.n_knots as usize).min(MAX_KNOTS),
            inputs: c.n_inputs().clamp(1, MAX_INPUTS),
            knots: c.knots,
        }
    }

    /// Plant time of the last knot.
    pub fn end(&self) -> f64 {
        self.start + self.spacing * (self.len.max(1) - 1) as f64
    }

    /// Whether the plan still holds at plant time `t` (it has two knots or more and `t` is not
    /// after its last knot).
    #[inline]
    pub fn covers(&self, t: f64) -> bool {
        self.len >= MIN_KNOTS && self.spacing > 0.0 && t <= self.end()
    }

    /// The inputs at plant time `t` into `out` (one per input): linear between knots, the
    /// first knot before the start and the last knot after the end.
    #[inline]
    pub fn eval_into(&self, t: f64, out: &mut [f64]) {
        let (k, w) = self.segment(t);
        let nu = self.inputs;
        for (j, u) in out.iter_mut().enumerate().take(nu) {
            let a = self.knots[k * nu + j];
            *u = if w > 0.0 {
                a * (1.0 - w) + self.knots[(k + 1) * nu + j] * w
            } else {
                a
            };
        }
    }

    /// Input `j` at `t`, `None` after the last knot (the plan is exhausted).
    pub fn eval(&self, t: f64, j: usize) -> Option<f64> {
        if !self.covers(t) || j >= self.inputs {
            return None;
        }
        let mut u = [0.0; MAX_INPUTS];
        self.eval_into(t, &mut u);
        Some(u[j])
    }

    /// The knot interval that holds `t` and the weight of its right knot, clamped to the plan.
    #[inline]
    fn segment(&self, t: f64) -> (usize, f64) {
        let last = self.len.max(1) - 1;
        let s = (t - self.start) / self.spacing;
        // NaN (a plan without spacing) reads as the start, as a time before it does.
        if s.is_nan() || s <= 0.0 || last == 0 {
            return (0, 0.0);
        }
        if s >= last as f64 {
            return (last, 0.0);
        }
        let k = (s.floor() as usize).min(last - 1);
        (k, s - k as f64)
    }
}

/// Drops the knots of `cmd` that lie wholly before plant time `t` (keeping the interval that
/// contains `t`), moving `plan_start` accordingly. Returns `false`, leaving `cmd` untouched, if
/// fewer than [`MIN_KNOTS`] knots would remain. No padding: a plan that is shifted again and again
/// runs out, and the plant's watchdog takes over.
pub fn shift_plan(cmd: &mut InputPlan, t: f64) -> bool {
    let n = (cmd.n_knots as usize).min(MAX_KNOTS);
    let nu = cmd.n_inputs().clamp(1, MAX_INPUTS);
    if n < MIN_KNOTS || cmd.knot_spacing.is_nan() || cmd.knot_spacing <= 0.0 || !t.is_finite() {
        return false;
    }
    let s = (t - cmd.plan_start) / cmd.knot_spacing;
    // Compared before the cast: a time far past the plan (s beyond usize) saturated `drop` to
    // usize::MAX, and `drop + MIN_KNOTS` wrapped around to a slice index out of range.
    if s > (n - MIN_KNOTS + 1) as f64 {
        return false;
    }
    let drop = if s > 0.0 { s.floor() as usize } else { 0 };
    if drop == 0 {
        return true;
    }
    if n < drop + MIN_KNOTS {
        return false;
    }
    cmd.knots.copy_within(drop * nu..n * nu, 0);
    cmd.n_knots = (n - drop) as u32;
    cmd.plan_start += drop as f64 * cmd.knot_spacing;
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::ModelTag;

    /// A one-input command with these knots, 0.5 apart from t = 1.
    fn cmd(knots: &[f64]) -> InputPlan {
        cmd_of(1, knots)
    }

    fn cmd_of(inputs: usize, values: &[f64]) -> InputPlan {
        let mut c = InputPlan {
            seq: 1,
            plan_start: 1.0,
            knot_spacing: 0.5,
            n_knots: (values.len() / inputs) as u32,
            model: ModelTag::new("m", 2, inputs).unwrap(),
            ..Default::default()
        };
        c.knots[..values.len()].copy_from_slice(values);
        c
    }

    #[test]
    fn evaluation_is_piecewise_linear() {
        let p = Plan::from_command(&cmd(&[0.0, 1.0, -1.0]));
        assert_eq!(p.eval(0.0, 0), Some(0.0), "before the start: first knot");
        assert_eq!(p.eval(1.0, 0), Some(0.0));
        assert_eq!(p.eval(1.25, 0), Some(0.5));
        assert_eq!(p.eval(1.5, 0), Some(1.0));
        assert_eq!(p.eval(1.75, 0), Some(0.0));
        assert_eq!(
            p.eval(2.0, 0),
            Some(-1.0),
            "the last knot is still in the plan"
        );
        assert_eq!(p.eval(2.0001, 0), None, "exhausted");
        assert!(!p.covers(2.0001) && p.covers(2.0));
        let mut u = [0.0];
        p.eval_into(5.0, &mut u);
        assert_eq!(u, [-1.0], "held at the last knot");
        assert_eq!(p.end(), 2.0);
        assert_eq!(p.eval(1.0, 1), None, "one input only");
    }

    #[test]
    fn inputs_are_interpolated_each_on_its_own_curve() {
        // Two inputs, knot-major: input 0 goes 0, 2, 4; input 1 goes 10, 0, -10.
        let p = Plan::from_command(&cmd_of(2, &[0.0, 10.0, 2.0, 0.0, 4.0, -10.0]));
        assert_eq!((p.len, p.inputs), (3, 2));
        let mut u = [f64::NAN; 2];
        p.eval_into(1.25, &mut u);
        assert_eq!(u, [1.0, 5.0]);
        p.eval_into(1.75, &mut u);
        assert_eq!(u, [3.0, -5.0]);
        assert_eq!(p.eval(2.0, 1), Some(-10.0));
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
            assert_eq!(after.eval(t, 0), before.eval(t, 0));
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
        // Found by the fuzz tests: a state's plant time far past the plan (a huge one from the
        // wire) panicked here with a slice index out of range instead of refusing the shift.
        for t in [1e245, 1e19, f64::MAX] {
            let mut far = cmd(&[0.0, 1.0, 2.0]);
            assert!(!shift_plan(&mut far, t), "t = {t}");
            assert_eq!(
                Plan::from_command(&far),
                Plan::from_command(&cmd(&[0.0, 1.0, 2.0]))
            );
        }
        let mut tiny = cmd(&[0.0, 1.0, 2.0]);
        tiny.knot_spacing = 5e-324;
        assert!(!shift_plan(&mut tiny, 2.0));
    }

    #[test]
    fn shifting_moves_every_input() {
        let mut c = cmd_of(2, &[0.0, 10.0, 2.0, 0.0, 4.0, -10.0]);
        assert!(shift_plan(&mut c, 1.6));
        assert_eq!(c.n_knots, 2);
        assert_eq!(c.plan(), &[2.0, 0.0, 4.0, -10.0]);
    }
}
