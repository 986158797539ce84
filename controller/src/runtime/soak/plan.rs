//! A checked soak: its durations, limits and the episodes' plants drawn from the prior.

use super::episodes::{episode_plant, SoakFiles};
use super::inject::MIN_CHAOS_EPISODE_S;
use super::{bad, positive, PUBLISH_HZ};
use crate::campaign::prior::{draw_parameters, draw_rest_angles};
use crate::config::Config;
use crate::model::ModelKind;
use crate::mpc::Mode;
use crate::runtime::launch::PlantDisturbance;
use anyhow::Result;
use std::path::PathBuf;

/// The limits of the checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakLimits {
    /// Deadline misses allowed, as a fraction of plant periods and of controller cycles.
    pub max_miss_fraction: f64,
    /// The drivetrain: largest angle error allowed after the settle time, rad; `None`: each
    /// episode's error judged against its in-process loop's (see [`SoakLimits::excess_allowed`]).
    pub max_angle_error: Option<f64>,
    /// The drivetrain: settle time of an episode, s.
    pub settle: f64,
    /// Largest deviation from the in-process closed loop: the drivetrain's angle in rad; any
    /// other model's states each as a fraction of its span over the in-process run.
    pub max_deviation: f64,
    /// Any model but the drivetrain: the largest ratio of an episode's setpoint cost to the
    /// in-process loop's.
    pub max_cost_ratio: f64,
    /// Largest growth of the controller's RSS after the first episode, KiB.
    pub max_rss_growth_kib: u64,
}

impl SoakLimits {
    /// The drivetrain without `--max-angle-error`: how far an episode's angle error after the
    /// settle time may exceed its in-process loop's: `max_deviation` (the two processes follow
    /// the exact loop), or 0.5 rad when the plant has noise or a mismatch that loop lacks.
    pub fn excess_allowed(&self, disturbed: bool) -> f64 {
        if disturbed {
            0.5
        } else {
            self.max_deviation
        }
    }
}

/// The true plant of one episode.
#[derive(Clone, Debug, PartialEq)]
pub enum EpisodePlant {
    /// The drivetrain's rest angle (plant-sim's `--rest-angle`).
    RestAngle(f64),
    /// Any other model's uncertain parameters by name (plant-sim's `--set NAME=VALUE`).
    Parameters(Vec<(String, f64)>),
}

impl EpisodePlant {
    /// The drivetrain's rest angle.
    pub fn rest_angle(&self) -> Option<f64> {
        match self {
            Self::RestAngle(a) => Some(*a),
            Self::Parameters(_) => None,
        }
    }

    /// plant-sim's `--set` values (`NAME=VALUE`, exact: Rust prints an f64 that reads back
    /// to itself).
    pub fn set_args(&self) -> Vec<String> {
        match self {
            Self::RestAngle(_) => Vec::new(),
            Self::Parameters(p) => p.iter().map(|(n, v)| format!("{n}={v}")).collect(),
        }
    }

    /// The model's parameter vector of this plant: the configured one with the drawn values.
    pub(super) fn truth(&self, cfg: &Config) -> Vec<f64> {
        let mut truth = cfg.parameter_vector();
        let names = cfg.model.parameter_names();
        if let Self::Parameters(p) = self {
            for (name, v) in p {
                if let Some(i) = names.iter().position(|n| n == name) {
                    truth[i] = *v;
                }
            }
        }
        truth
    }
}

/// A checked soak: its settings and the episodes' plants.
#[derive(Clone, Debug)]
pub struct SoakPlan {
    /// The configuration (of the controller and the plants).
    pub cfg: Config,
    /// Its file, passed on to the plants.
    pub config_path: Option<PathBuf>,
    /// The planning mode.
    pub mode: Mode,
    /// Plant time of one episode, in the model's time unit.
    pub episode: f64,
    /// Plant time between two published states (one control period), in the model's unit.
    pub state_period: f64,
    /// Seed of the plants' draws.
    pub seed: u64,
    /// The true plant of each episode.
    pub plants: Vec<EpisodePlant>,
    /// The limits of the checks.
    pub limits: SoakLimits,
    /// The plants' noise and mismatch.
    pub disturbance: PlantDisturbance,
    /// The plants' SCHED_FIFO priority and mlockall.
    pub rt_priority: Option<i32>,
    /// mlockall for the plants.
    pub mlockall: bool,
    /// The plants' `--slow-down` (`None`: real time).
    pub slow_down: Option<f64>,
    /// Faults injected on a seeded schedule (`--chaos`); `None`: a fault-free soak.
    pub chaos: Option<ChaosSettings>,
}

/// A chaos soak's schedule: its seed and rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChaosSettings {
    /// Seed of the schedule (`--chaos`).
    pub seed: u64,
    /// Faults per minute of wall time (`--chaos-rate`).
    pub rate_per_min: f64,
}

impl ChaosSettings {
    /// Checks the rate: positive, at most 60 a minute (a fault and its settling need about a
    /// second).
    pub fn new(seed: u64, rate_per_min: f64) -> Result<Self> {
        positive("--chaos-rate", rate_per_min)?;
        if rate_per_min > 60.0 {
            return Err(bad(format!(
                "--chaos-rate must be at most 60 faults a minute, got {rate_per_min}"
            )));
        }
        Ok(Self { seed, rate_per_min })
    }
}

/// The soak's durations as given: total and per episode, in the model's time unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakLength {
    /// Total plant time (`--duration`).
    pub duration: f64,
    /// One episode (`--episode`).
    pub episode: f64,
}

impl SoakLength {
    /// The number of episodes: the duration must be a whole number of episodes.
    fn episodes(&self) -> Result<usize> {
        let (duration, episode) = (self.duration, self.episode);
        let n = (duration / episode).round();
        if n < 1.0 || (n * episode - duration).abs() > 1e-9 * duration {
            return Err(bad(format!(
                "--duration {duration} s is not a whole number of --episode {episode} s \
                 episodes (the soak runs whole episodes): give a multiple of --episode, or \
                 --episode {duration} (and a --settle below it) for one episode"
            )));
        }
        if n > 1_000_000.0 {
            return Err(bad(format!(
                "--duration / --episode gives {n} episodes; at most 1000000"
            )));
        }
        Ok(n as usize)
    }
}

fn check_limits(l: &SoakLimits, episode: f64) -> Result<()> {
    if let Some(a) = l.max_angle_error {
        positive("--max-angle-error", a)?;
    }
    positive("--max-deviation", l.max_deviation)?;
    positive("--max-cost-ratio", l.max_cost_ratio)?;
    if !(l.max_miss_fraction.is_finite() && (0.0..=1.0).contains(&l.max_miss_fraction)) {
        return Err(bad(format!(
            "--max-miss-fraction must lie in [0, 1], got {}",
            l.max_miss_fraction
        )));
    }
    if !(l.settle.is_finite() && l.settle >= 0.0 && l.settle < episode) {
        return Err(bad(format!(
            "--settle must lie in [0, --episode = {episode}), got {}",
            l.settle
        )));
    }
    Ok(())
}

/// Plant time per published state: plant-sim's 10 ms state period at its default time scale
/// (the drivetrain in seconds; any other model one `[mpc]` control interval per state).
pub fn state_period(cfg: &Config) -> f64 {
    match cfg.model {
        ModelKind::Drivetrain => 1.0 / PUBLISH_HZ,
        _ => cfg.mpc.horizon / cfg.mpc.intervals as f64,
    }
}

/// The episodes' plants drawn from the configured prior with `seed`: the drivetrain's rest
/// angle (the configured one when it is not uncertain), or every uncertain parameter of any
/// other model (the configured plant in every episode when none is).
fn draw_plants(cfg: &Config, n: usize, seed: u64) -> Result<Vec<EpisodePlant>> {
    if cfg.model == ModelKind::Drivetrain {
        let angles = if cfg.uncertain.iter().any(|u| u.parameter == "rest_angle") {
            draw_rest_angles(cfg, n, seed)?
        } else {
            vec![cfg.plant.rest_angle; n]
        };
        return Ok(angles.into_iter().map(EpisodePlant::RestAngle).collect());
    }
    if cfg.uncertain.is_empty() {
        return Ok(vec![EpisodePlant::Parameters(Vec::new()); n]);
    }
    let draws = draw_parameters(cfg, n, seed)?;
    Ok(draws
        .values
        .iter()
        .map(|v| {
            let named = draws
                .names
                .iter()
                .map(|n| n.to_string())
                .zip(v.iter().copied());
            EpisodePlant::Parameters(named.collect())
        })
        .collect())
}

impl SoakPlan {
    /// Checks the durations and limits (a [`BadInput`](crate::runtime::BadInput) naming the flag) and draws the
    /// episodes' plants from the configured prior with `seed`. `plan.config_path`,
    /// `rt_priority`, `mlockall` and `disturbance` are left at their defaults for the caller
    /// to set.
    pub fn new(
        cfg: Config,
        mode: Mode,
        length: SoakLength,
        seed: u64,
        limits: SoakLimits,
    ) -> Result<Self> {
        positive("--duration", length.duration)?;
        positive("--episode", length.episode)?;
        check_limits(&limits, length.episode)?;
        let period = state_period(&cfg);
        let periods = length.episode / period;
        if periods.round() < 1.0 || (periods - periods.round()).abs() > 1e-9 * periods {
            return Err(bad(format!(
                "--episode must be a whole number of state periods ({period} {}), got {}",
                cfg.model.time_unit(),
                length.episode
            )));
        }
        let n = length.episodes()?;
        let plants = draw_plants(&cfg, n, seed)?;
        Ok(Self {
            cfg,
            config_path: None,
            mode,
            episode: length.episode,
            state_period: period,
            seed,
            plants,
            limits,
            disturbance: PlantDisturbance::default(),
            rt_priority: None,
            mlockall: false,
            slow_down: None,
            chaos: None,
        })
    }

    /// plant-sim's flags (noise, mismatch), checked as plant-sim checks them, so that a bad one
    /// is refused (exit 2, naming it) before any process starts or any file is written; the
    /// drawn parameters lie inside their ranges by construction.
    pub fn check_plant_flags(&self, channel: &str, files: &SoakFiles) -> Result<()> {
        let Some(first) = self.plants.first() else {
            return Ok(());
        };
        let set = first.set_args();
        let paths = [files.episode(0, "json"), files.episode(0, "csv")];
        episode_plant(self, channel, first, &set, [&paths[0], &paths[1]]).check(&self.cfg)
    }

    /// Wall time of one episode, s: its states at plant-sim's 100 a second, slowed down.
    pub fn episode_wall_s(&self) -> f64 {
        self.episode / self.state_period / PUBLISH_HZ * self.slow_down.unwrap_or(1.0)
    }

    /// Sets the chaos schedule, refused (naming the flags) when an episode is too short in
    /// wall time for a fault and the loop's recovery.
    pub fn with_chaos(mut self, chaos: Option<ChaosSettings>) -> Result<Self> {
        let wall = self.episode_wall_s();
        if chaos.is_some() && wall < MIN_CHAOS_EPISODE_S {
            return Err(bad(format!(
                "--chaos needs episodes of at least {MIN_CHAOS_EPISODE_S} s of wall time for \
                 a fault and the loop's recovery; these take {wall} s: give a longer \
                 --episode or a --slow-down"
            )));
        }
        self.chaos = chaos;
        Ok(self)
    }

    /// Published states per episode (t = 0 included).
    pub(super) fn states_per_episode(&self) -> usize {
        (self.episode / self.state_period).round() as usize + 1
    }

    /// Rows the controller's recording needs: every state of every episode, and a margin.
    pub fn record_rows(&self) -> usize {
        self.states_per_episode() * self.plants.len() + 1024
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn another_models_episodes_draw_every_uncertain_parameter() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
        let cfg = Config::load(Some(Path::new(path))).unwrap();
        let plants = draw_plants(&cfg, 5, 3).unwrap();
        let again = draw_plants(&cfg, 5, 3).unwrap();
        assert_eq!(plants, again, "the seed fixes the draws");
        let mut seen = Vec::new();
        for p in &plants {
            let EpisodePlant::Parameters(v) = p else {
                panic!("{p:?}")
            };
            let names: Vec<&str> = v.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["alpha", "beta"]);
            assert!((0.95..=1.05).contains(&v[0].1) && (0.9..=1.1).contains(&v[1].1));
            // plant-sim's --set reads back the exact value.
            for (arg, (_, x)) in p.set_args().iter().zip(v) {
                let back: f64 = arg.split_once('=').unwrap().1.parse().unwrap();
                assert_eq!(back.to_bits(), x.to_bits());
            }
            let truth = p.truth(&cfg);
            assert_eq!((truth[0], truth[1]), (v[0].1, v[1].1));
            seen.push(v[0].1);
        }
        assert!(seen.windows(2).all(|w| w[0] != w[1]), "{seen:?}");
        // Without an uncertain parameter every episode runs the configured plant.
        let mut fixed = cfg.clone();
        fixed.uncertain.clear();
        let same = draw_plants(&fixed, 3, 3).unwrap();
        assert!(same.iter().all(|p| p.set_args().is_empty()));
        assert_eq!(same[0].truth(&fixed), fixed.parameter_vector());
        // The drivetrain draws its rest angle only, as before.
        let d = draw_plants(&Config::paper(), 2, 3).unwrap();
        assert!(d
            .iter()
            .all(|p| p.rest_angle().is_some() && p.set_args().is_empty()));
    }
}
