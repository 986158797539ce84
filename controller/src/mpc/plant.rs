//! The one simulated plant of the in-process loops ([`super::closed_loop()`], the drivetrain's
//! start-up scenario, and [`super::run_model_loop`], any model): the model at its true
//! parameters integrated by [`rk4_step`] under the controller's plan, the noise of
//! [`crate::noise`]: a measurement is the state plus [`NoiseSource::measurement`], and every
//! plant step adds [`NoiseSource::input`] to the applied input (held over the step; the
//! actuator's limits do not clip it).

use crate::model::Model;
use crate::noise::{NoiseSource, NoiseSpec};
use crate::propagate::{rk4_step, Input};

/// An input signal with a constant disturbance added to each input.
struct Disturbed<'a, I: ?Sized, const NU: usize> {
    input: &'a I,
    disturbance: [f64; NU],
}

impl<I: Input<NU> + ?Sized, const NU: usize> Input<NU> for Disturbed<'_, I, NU> {
    fn value(&self, t: f64) -> [f64; NU] {
        let mut u = self.input.value(t);
        for (u, w) in u.iter_mut().zip(self.disturbance) {
            *u += w;
        }
        u
    }
}

/// A simulated plant: model `M` at parameters `p`, its state, and its noise.
pub(crate) struct SimulatedPlant<'a, M, const NX: usize, const NU: usize> {
    model: &'a M,
    p: &'a [f64],
    x: [f64; NX],
    noise: NoiseSource<NX, NU>,
}

impl<'a, M: Model<NX, NU>, const NX: usize, const NU: usize> SimulatedPlant<'a, M, NX, NU> {
    /// The plant `model` at parameters `p` in state `x0`, with the noise of `noise`.
    pub(crate) fn new(model: &'a M, p: &'a [f64], x0: [f64; NX], noise: &NoiseSpec) -> Self {
        Self {
            model,
            p,
            x: x0,
            noise: NoiseSource::new(noise),
        }
    }

    /// The true state.
    pub(crate) fn state(&self) -> [f64; NX] {
        self.x
    }

    /// A measurement of the state (draws the measurement noise).
    pub(crate) fn measure(&mut self) -> [f64; NX] {
        let n = self.noise.measurement();
        std::array::from_fn(|i| self.x[i] + n[i])
    }

    /// One RK4 step of `h` from `t` under `input` plus this step's input disturbance (drawn
    /// here). Without disturbance the step is `rk4_step` under `input` itself.
    pub(crate) fn step<I: Input<NU> + ?Sized>(&mut self, t: f64, h: f64, input: &I) {
        let w = self.noise.input();
        self.x = if w.iter().all(|w| *w == 0.0) {
            rk4_step(self.model, &self.x, t, h, input, self.p)
        } else {
            let disturbed = Disturbed {
                input,
                disturbance: w,
            };
            rk4_step(self.model, &self.x, t, h, &disturbed, self.p)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Drivetrain;

    /// A torque disturbance held over a step is the same step under the shifted torque.
    #[test]
    fn the_input_disturbance_enters_the_applied_input() {
        let m = Drivetrain::new(Default::default());
        let p = m.nominal_parameters();
        let x0 = [1.0, 0.5];
        let spec = NoiseSpec {
            measurement: vec![],
            input: vec![0.3],
            seed: 9,
        };
        let w = NoiseSource::<2, 1>::new(&spec).input()[0];
        let mut plant = SimulatedPlant::new(&m, &p, x0, &spec);
        plant.step(0.0, 1e-3, &[0.2]);
        assert_eq!(plant.state(), rk4_step(&m, &x0, 0.0, 1e-3, &[0.2 + w], &p));
        let mut quiet = SimulatedPlant::new(&m, &p, x0, &NoiseSpec::default());
        quiet.step(0.0, 1e-3, &[0.2]);
        assert_eq!(quiet.state(), rk4_step(&m, &x0, 0.0, 1e-3, &[0.2], &p));
        assert_eq!(quiet.measure(), quiet.state());
    }
}
