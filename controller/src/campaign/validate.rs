//! The flags of `controller campaign` checked into what it runs ([`CampaignFlags::spec`]): the
//! configuration, the drivetrain's or another model's flags (each refused on the other), the
//! scenarios, the controller list against the model and the constraints, the noise, and the
//! MPCs the selected controllers build (so that a bad configuration fails before any run, with
//! the configuration's message). The messages are the binary's (exit code 2).

use super::args::parse_scenario;
use super::kind::{Kind, Selection};
use super::prior::draw_parameters;
use super::run::ModelRun;
use super::shard::Shard;
use super::spec::CampaignSpec;
use crate::config::Config;
use crate::model::ModelKind;
use crate::mpc::{check_model_mpc, AnyMpc, Disturbances, Mode, MpcSettings};
use crate::noise::{NoiseSpec, BOTH_PROCESS_NOISES};
use crate::runtime::{bad, positive};
use anyhow::Result;
use std::path::PathBuf;

/// The flags of `controller campaign` as given (the binary's clap arguments without the
/// output paths); the documentation of each is the flag's `--help`.
#[derive(Clone, Debug, Default)]
pub struct CampaignFlags {
    /// `--config`.
    pub config: Option<PathBuf>,
    /// `--draws`.
    pub draws: usize,
    /// `--seed`.
    pub seed: u64,
    /// `--shard`.
    pub shard: Option<Shard>,
    /// `--duration` (the drivetrain's).
    pub duration: Option<f64>,
    /// `--steps` (another model's).
    pub steps: Option<usize>,
    /// `--plant-substeps` (another model's).
    pub plant_substeps: usize,
    /// Every `--scenario`, unparsed.
    pub scenarios: Vec<String>,
    /// `--controllers`, unparsed.
    pub controllers: Option<String>,
    /// `--angle-noise`.
    pub angle_noise: f64,
    /// `--speed-noise`.
    pub speed_noise: f64,
    /// `--process-noise` (`None`: not given).
    pub process_noise: Option<f64>,
    /// `--torque-noise` (`None`: not given): the same disturbance as `--process-noise`, by
    /// its standard deviation per plant step.
    pub torque_noise: Option<f64>,
    /// `--damping-factor`.
    pub damping_factor: f64,
    /// `--measurement-noise` (another model's).
    pub measurement_noise: Vec<f64>,
    /// `--input-noise` (another model's).
    pub input_noise: Vec<f64>,
    /// `--noise-seed`.
    pub noise_seed: u64,
    /// `--tune-draws`.
    pub tune_draws: usize,
    /// `--tune-steps`.
    pub tune_steps: usize,
    /// Every `--probability`.
    pub probabilities: Vec<f64>,
    /// Whether `--posterior-plot` was given (the drivetrain's).
    pub posterior_plot: bool,
    /// Whether `--calibration-plot` was given (it needs `[[constraint]]`).
    pub calibration_plot: bool,
}

impl CampaignFlags {
    /// The checked settings.
    pub fn spec(&self) -> Result<CampaignSpec> {
        let cfg = Config::load(self.config.as_deref())?;
        if self.draws == 0 || self.tune_draws == 0 {
            return Err(bad("--draws and --tune-draws must be at least 1"));
        }
        let model_run = self.model_run(&cfg)?;
        let duration = self.duration.unwrap_or(10.0);
        positive("--duration", duration)?;
        let scenarios = match (self.scenarios.is_empty(), &model_run) {
            (_, Some(_)) => vec![],
            (true, None) => vec![(100.0, 3.0), (20.0, 3.0), (100.0, 1.2)],
            (false, None) => self
                .scenarios
                .iter()
                .map(|s| parse_scenario(s).map_err(|e| bad(format!("--scenario {e}"))))
                .collect::<Result<Vec<_>>>()?,
        };
        let controllers = self.controllers(&cfg);
        let selection =
            Selection::parse(&controllers).map_err(|e| bad(format!("--controllers: {e}")))?;
        if model_run.is_some() {
            if let Some(k) = selection.iter().find(|k| k.drivetrain_only()) {
                return Err(bad(format!(
                    "--controllers: {} runs the drivetrain only, not model \"{}\"",
                    k.name(),
                    cfg.model.name()
                )));
            }
        }
        // The drivetrain's MPC settings, built once for the MPCs checked below.
        let settings = mpc_settings(&cfg, &selection, model_run.is_some())?;
        if selection.contains(Kind::Adaptive) {
            // Fail early with the config's message if the adaptive MPC cannot be built.
            check_mpc(settings.as_ref(), Mode::Adaptive)?;
        }
        self.check_constraints(&cfg, &selection)?;
        if model_run.is_none() && !cfg.constraint.is_empty() {
            // The constrained MPC needs the Clarabel QP: refuse the box QP now.
            check_mpc(settings.as_ref(), Mode::Robust)?;
        }
        if model_run.is_some() {
            // Fail early with the config's message if the model's MPC cannot be built.
            check_model_mpc(&cfg)?;
        }
        for &p in &self.probabilities {
            if !(p > 0.0 && p < 1.0) {
                return Err(bad(format!("--probability must lie in (0, 1), got {p}")));
            }
        }
        // The campaign draws the uncertain parameters: fail now without any.
        draw_parameters(&cfg, 0, self.seed)?;
        Ok(CampaignSpec {
            cfg,
            draws: self.draws,
            seed: self.seed,
            duration,
            scenarios,
            probabilities: self.probabilities.clone(),
            controllers,
            selection,
            disturbances: self.disturbances()?,
            tune_draws: self.tune_draws,
            tune_steps: self.tune_steps,
            shard: self.shard,
            model_run,
        })
    }

    /// The noise and mismatch of the drivetrain's plant, each `>= 0`; the process noise as
    /// `--process-noise` or `--torque-noise`, not both.
    fn disturbances(&self) -> Result<Disturbances> {
        if self.process_noise.is_some() && self.torque_noise.is_some() {
            return Err(bad(BOTH_PROCESS_NOISES));
        }
        for (flag, v) in [
            ("--angle-noise", self.angle_noise),
            ("--speed-noise", self.speed_noise),
            ("--process-noise", self.process_noise.unwrap_or(0.0)),
            ("--torque-noise", self.torque_noise.unwrap_or(0.0)),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!("{flag} must be >= 0, got {v}")));
            }
        }
        if !(self.damping_factor.is_finite() && self.damping_factor >= 0.0) {
            return Err(bad(format!(
                "--damping-factor must be >= 0, got {}",
                self.damping_factor
            )));
        }
        Ok(Disturbances {
            seed: self.noise_seed,
            angle_noise: self.angle_noise,
            speed_noise: self.speed_noise,
            process_noise: self.process_noise.unwrap_or(0.0),
            torque_noise: self.torque_noise.unwrap_or(0.0),
            damping_factor: self.damping_factor,
        })
    }

    /// The controller list: the one given, or the configured model's default.
    fn controllers(&self, cfg: &Config) -> String {
        match (&self.controllers, cfg.model, cfg.constraint.is_empty()) {
            (Some(list), _, _) => list.clone(),
            (None, ModelKind::Drivetrain, _) => "robust,nominal,energy-matched".into(),
            (None, _, false) => "robust,robust-unconstrained,nominal".into(),
            (None, _, true) => "robust,nominal".into(),
        }
    }

    /// Another model's loop (`None` for the drivetrain), refusing the drivetrain's flags.
    fn model_run(&self, cfg: &Config) -> Result<Option<ModelRun>> {
        if cfg.model == ModelKind::Drivetrain {
            for (on, flag) in [
                (self.steps.is_some(), "--steps"),
                (!self.measurement_noise.is_empty(), "--measurement-noise"),
                (!self.input_noise.is_empty(), "--input-noise"),
            ] {
                if on {
                    return Err(bad(format!(
                        "{flag} is for a model other than the drivetrain (its runs last \
                         --duration, its noise is --angle-noise, --speed-noise, --process-noise \
                         or --torque-noise)"
                    )));
                }
            }
            return Ok(None);
        }
        let name = cfg.model.name();
        let drivetrain_only = [
            (self.duration.is_some(), "--duration"),
            (!self.scenarios.is_empty(), "--scenario"),
            (self.angle_noise != 0.0, "--angle-noise"),
            (self.speed_noise != 0.0, "--speed-noise"),
            (self.process_noise.unwrap_or(0.0) != 0.0, "--process-noise"),
            (self.torque_noise.unwrap_or(0.0) != 0.0, "--torque-noise"),
            (self.damping_factor != 1.0, "--scale damping"),
            (self.posterior_plot, "--posterior-plot"),
        ];
        for (on, flag) in drivetrain_only {
            if on {
                return Err(bad(format!(
                    "{flag} is the drivetrain's; model \"{name}\" runs --steps control periods \
                     with --measurement-noise and --input-noise"
                )));
            }
        }
        let steps = self.steps.unwrap_or(50);
        if steps == 0 || self.plant_substeps == 0 {
            return Err(bad("--steps and --plant-substeps must be at least 1"));
        }
        let noise = NoiseSpec {
            measurement: self.measurement_noise.clone(),
            input: self.input_noise.clone(),
            seed: self.noise_seed,
        };
        let inputs: Vec<&str> = cfg.model.inputs().iter().map(|q| q.name).collect();
        noise
            .check(&cfg.model.state_names(), &inputs)
            .map_err(|e| bad(format!("--measurement-noise/--input-noise: {e}")))?;
        Ok(Some(ModelRun::new(cfg, steps, self.plant_substeps, noise)))
    }

    /// Without `[[constraint]]`: refuses the controllers and flags that compare or measure
    /// ways of imposing them.
    fn check_constraints(&self, cfg: &Config, selection: &Selection) -> Result<()> {
        if !cfg.constraint.is_empty() {
            return Ok(());
        }
        if let Some(k) = selection.iter().find(|k| k.needs_constraints()) {
            return Err(bad(format!(
                "--controllers: {} compares ways of imposing [[constraint]]: the \
                 configuration has none",
                k.name()
            )));
        }
        if !self.probabilities.is_empty() {
            return Err(bad(
                "--probability sets the probability of [[constraint]]: the configuration \
                 has none",
            ));
        }
        if self.calibration_plot {
            return Err(bad(
                "--calibration-plot needs [[constraint]] in the configuration",
            ));
        }
        Ok(())
    }
}

/// The drivetrain's MPC settings when the selection builds an MPC to check the configuration
/// (the adaptive MPC, or the robust MPC with constraints), so that both checks share them.
fn mpc_settings(cfg: &Config, selection: &Selection, model: bool) -> Result<Option<MpcSettings>> {
    let needed = selection.contains(Kind::Adaptive) || !cfg.constraint.is_empty();
    Ok(match needed && !model {
        true => Some(MpcSettings::from_config(cfg)?),
        false => None,
    })
}

/// Builds the drivetrain's MPC of `mode` from `settings` (always there when called: see
/// [`mpc_settings`]), for its configuration errors only.
fn check_mpc(settings: Option<&MpcSettings>, mode: Mode) -> Result<()> {
    let settings = settings.expect("the settings of a checked MPC");
    <AnyMpc>::from_settings(settings, mode)?;
    Ok(())
}
