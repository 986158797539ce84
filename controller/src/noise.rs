//! The one noise model of a simulated plant, shared by `plant-sim` and the in-process closed
//! loops: seeded Gaussian measurement noise on each state the controller sees, and a Gaussian
//! disturbance on each input, drawn every plant step and added to the applied input (the
//! actuator's limits do not clip it; for the drivetrain it is a torque disturbance).
//!
//! Draws come from one ChaCha8 stream in a fixed order (the measured states in state order,
//! the inputs in input order), and only for entries whose standard deviation is positive, so
//! that switching one noise off leaves the others' draws as they were.

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// The drivetrain's process noise given as the speed's random walk, `q` rad/s per sqrt(s)
/// (the campaign's, plant-sim's, the demo's and the soak's `--process-noise`), as the standard
/// deviation of the torque disturbance held over each plant step `h` of a plant of inertia
/// `inertia` (their `--torque-noise`, N m): `inertia q / sqrt(h)`, whose speed increment over
/// a step has the random walk's standard deviation `q sqrt(h)`.
pub fn process_noise_torque(inertia: f64, q: f64, h: f64) -> f64 {
    inertia * q / h.sqrt()
}

/// The refusal of `--process-noise` with `--torque-noise` (every command that takes both):
/// they set the one torque disturbance in two parameterisations.
pub const BOTH_PROCESS_NOISES: &str =
    "--process-noise and --torque-noise set the same torque disturbance (as the speed's random \
     walk per sqrt(s), or as its standard deviation per plant step, N m): give one of them";

/// Standard deviations of the noise, per state and per input, in the model's units; missing
/// trailing entries are 0 (off). All off by default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NoiseSpec {
    /// Measurement noise added to each published state, in state order.
    #[serde(default)]
    pub measurement: Vec<f64>,
    /// Disturbance added to each applied input every plant step, in input order.
    #[serde(default)]
    pub input: Vec<f64>,
    /// Seed of the stream.
    #[serde(default)]
    pub seed: u64,
}

impl NoiseSpec {
    /// Whether every standard deviation is 0.
    pub fn is_off(&self) -> bool {
        self.measurement
            .iter()
            .chain(&self.input)
            .all(|s| *s == 0.0)
    }

    /// Checks the lengths against a model with `states` and `inputs` names and every value
    /// for a finite standard deviation >= 0; the message names the state or input.
    pub fn check(&self, states: &[&str], inputs: &[&str]) -> Result<(), String> {
        let lists = [
            ("measurement noise", &self.measurement, states),
            ("input noise", &self.input, inputs),
        ];
        for (what, values, names) in lists {
            if values.len() > names.len() {
                return Err(format!(
                    "{what}: {} values for {} ({})",
                    values.len(),
                    names.len(),
                    names.join(", ")
                ));
            }
            for (v, name) in values.iter().zip(names) {
                if !(v.is_finite() && *v >= 0.0) {
                    return Err(format!(
                        "{what} of {name} must be a finite standard deviation >= 0, got {v}"
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The seeded stream of a [`NoiseSpec`] for a model with `NX` states and `NU` inputs.
#[derive(Clone, Debug)]
pub struct NoiseSource<const NX: usize, const NU: usize> {
    measurement: [f64; NX],
    input: [f64; NU],
    rng: rand_chacha::ChaCha8Rng,
}

impl<const NX: usize, const NU: usize> NoiseSource<NX, NU> {
    /// The stream of `spec` (entries beyond the model's sizes are ignored; check them with
    /// [`NoiseSpec::check`] first).
    pub fn new(spec: &NoiseSpec) -> Self {
        let pick = |values: &[f64], i: usize| values.get(i).copied().unwrap_or(0.0);
        Self {
            measurement: std::array::from_fn(|i| pick(&spec.measurement, i)),
            input: std::array::from_fn(|i| pick(&spec.input, i)),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed),
        }
    }

    fn gauss(&mut self, std: f64) -> f64 {
        if std > 0.0 {
            std * self.rng.sample::<f64, _>(rand_distr::StandardNormal)
        } else {
            0.0
        }
    }

    /// The noise to add to one measurement of the state.
    pub fn measurement(&mut self) -> [f64; NX] {
        let std = self.measurement;
        std.map(|s| self.gauss(s))
    }

    /// The disturbance to add to the inputs over one plant step.
    pub fn input(&mut self) -> [f64; NU] {
        let std = self.input;
        std.map(|s| self.gauss(s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(measurement: &[f64], input: &[f64]) -> NoiseSpec {
        NoiseSpec {
            measurement: measurement.to_vec(),
            input: input.to_vec(),
            seed: 7,
        }
    }

    #[test]
    fn draws_have_the_given_spread_and_zero_entries_stay_zero() {
        let mut n = NoiseSource::<3, 1>::new(&spec(&[0.5, 0.0], &[2.0]));
        let (mut s0, mut s2, mut su) = (0.0, 0.0, 0.0);
        let count = 20_000;
        for _ in 0..count {
            let m = n.measurement();
            assert_eq!((m[1], m[2]), (0.0, 0.0));
            s0 += m[0] * m[0];
            s2 += m[2] * m[2];
            su += n.input()[0].powi(2);
        }
        let std0 = (s0 / count as f64).sqrt();
        let stdu = (su / count as f64).sqrt();
        // 20000 draws: the sample standard deviation is within 3% of the truth (about 6 sigma).
        assert!((std0 - 0.5).abs() < 0.015, "{std0}");
        assert!((stdu - 2.0).abs() < 0.06, "{stdu}");
        assert_eq!(s2, 0.0);
    }

    #[test]
    fn switching_one_noise_off_keeps_the_others_draws() {
        let mut both = NoiseSource::<2, 1>::new(&spec(&[0.1, 0.2], &[0.0]));
        let mut one = NoiseSource::<2, 1>::new(&spec(&[0.1, 0.2], &[]));
        for _ in 0..10 {
            assert_eq!(both.measurement(), one.measurement());
            assert_eq!(both.input(), [0.0]);
            assert_eq!(one.input(), [0.0]);
        }
        // Same seed, same stream; another seed, another.
        let a = NoiseSource::<1, 1>::new(&spec(&[1.0], &[])).measurement();
        let mut other = spec(&[1.0], &[]);
        other.seed = 8;
        assert_ne!(a, NoiseSource::<1, 1>::new(&other).measurement());
    }

    #[test]
    fn checks_name_the_offending_entry() {
        let names = (["angle", "speed"], ["torque"]);
        assert!(spec(&[0.1], &[0.3]).check(&names.0, &names.1).is_ok());
        let e = spec(&[0.1, -1.0], &[])
            .check(&names.0, &names.1)
            .unwrap_err();
        assert!(e.contains("speed"), "{e}");
        let e = spec(&[], &[f64::NAN])
            .check(&names.0, &names.1)
            .unwrap_err();
        assert!(e.contains("torque"), "{e}");
        let e = spec(&[0.0; 3], &[]).check(&names.0, &names.1).unwrap_err();
        assert!(e.contains("3 values for 2"), "{e}");
        assert!(NoiseSpec::default().is_off() && !spec(&[0.1], &[]).is_off());
    }
}
