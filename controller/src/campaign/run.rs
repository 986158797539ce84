//! The closed loops of a campaign: one controller kind on every draw of a [`DrawSet`], in
//! parallel over the cores, through the exact in-process loop: the drivetrain's start-up
//! scenario ([`crate::mpc::closed_loop()`], [`run_controller_draws`]) or any model's loop
//! ([`crate::mpc::model_loop_at`], [`run_model_draws`]); and the energy-matched nominal MPC's
//! control weight ([`energy_matched_r`]). It compares controllers fairly: same draws, same
//! plant, same duration, same noise.

use super::kind::Kind;
use super::prior::DrawSet;
use super::record::{DrawResult, EstimateTrace, ROTATION_THRESHOLD};
use super::summary::summarise;
use crate::config::{Config, ConfigError};
use crate::model::{Cstr, Describe, Drivetrain, FromParameters, ModelKind};
use crate::mpc::{model_loop_at, ClosedLoopSpec, Disturbances, MpcSettings, Violation};
use crate::noise::NoiseSpec;
use crate::ocp::Setpoint;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Never stop early (for [`run_controller_draws`]).
pub fn never_stop() -> bool {
    false
}

/// Runs `controller` on every draw of `draws` (in parallel) with `disturbances`; draw `i` uses
/// the noise seed `disturbances.seed + i`, so every controller sees the same noise on a draw,
/// in whichever slice of the campaign it runs. A draw not yet started when `stop()` turns true
/// is skipped (an interrupted campaign): the result holds the finished draws, in index order.
#[allow(clippy::too_many_arguments)]
pub fn run_controller_draws(
    cfg: &Config,
    controller: Kind,
    duration: f64,
    control_hz: f64,
    draws: DrawSet,
    disturbances: &Disturbances,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<DrawResult>, ConfigError> {
    let results: Vec<Option<DrawResult>> = draws
        .angles
        .par_iter()
        .enumerate()
        .map(|(k, &rest_angle)| {
            if stop() {
                return Ok(None);
            }
            let i = draws.first + k;
            let spec = ClosedLoopSpec {
                duration,
                plant_hz: 1000.0,
                control_hz,
                rest_angle,
            };
            let d = Disturbances {
                seed: disturbances.seed.wrapping_add(i as u64),
                ..*disturbances
            };
            let r = controller.closed_loop(cfg, spec, &d, &draws.parameters(k))?;
            tick();
            let constrained = r.violation.is_some();
            Ok(Some(DrawResult {
                draw: i,
                rest_angle: Some(rest_angle),
                parameters: draws.named(k),
                cost: r.cost,
                energy: Some(r.energy),
                rotated: Some(r.final_angle > ROTATION_THRESHOLD),
                failed_cycles: r.failed_cycles,
                estimate: EstimateTrace::from_rows(&r.estimates),
                violation: r.violation,
                softened_cycles: constrained.then_some(r.softened_cycles),
                infeasible_cycles: constrained.then_some(r.infeasible_cycles),
                trajectory: None,
            }))
        })
        .collect::<Result<_, ConfigError>>()?;
    Ok(results.into_iter().flatten().collect())
}

/// How a campaign runs a model other than the drivetrain: `steps` control periods of the MPC's
/// interval (`period`, the model's time unit) from `[initial] state`, `plant_substeps` RK4
/// steps of the plant per period, with the plant's `noise` (draw `i` uses the seed
/// `noise.seed + i`), exactly the loop of [`crate::mpc::model_closed_loop`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelRun {
    /// The model.
    pub model: ModelKind,
    /// Control periods per closed loop.
    pub steps: usize,
    /// The control period (`[mpc] horizon / intervals`), in the model's time unit.
    pub period: f64,
    /// RK4 steps of the plant per control period.
    pub plant_substeps: usize,
    /// The plant's noise.
    pub noise: NoiseSpec,
}

impl ModelRun {
    /// `steps` periods of `plant_substeps` with `noise` for the model of `cfg`.
    pub fn new(cfg: &Config, steps: usize, plant_substeps: usize, noise: NoiseSpec) -> Self {
        Self {
            model: cfg.model,
            steps,
            period: cfg.mpc.horizon / cfg.mpc.intervals as f64,
            plant_substeps,
            noise,
        }
    }
}

/// The tracking cost of a model's closed loop: `sum_k sum_s w_s (x_s(t_k) - r_s)^2` over the
/// states after each control period `k = 1..steps`, with `r` the `[mpc] setpoint`s and
/// `w_s = q_s / max(q)` the `[mpc] q_weights` scaled so that the largest is 1 (equal weights
/// where none is positive). For the CSTR (`q = [0, 400, 0, 0]`, `C_b = 0.6`) it is
/// `sum_k (C_b(t_k) - 0.6)^2`, do-mpc's stage cost summed over the run.
pub fn tracking_cost(x: &[Vec<f64>], setpoint: &[f64], q: &[f64]) -> f64 {
    let top = q.iter().copied().fold(0.0f64, f64::max);
    let w = |s: usize| {
        if top > 0.0 {
            q.get(s).copied().unwrap_or(0.0) / top
        } else {
            1.0
        }
    };
    x.iter()
        .map(|x| {
            x.iter()
                .zip(setpoint)
                .enumerate()
                .map(|(s, (v, r))| w(s) * (v - r) * (v - r))
                .sum::<f64>()
        })
        .sum()
}

/// Runs `controller` on every draw of `draws` (in parallel) on the plant of the configured
/// model (any but the drivetrain's start-up scenario, which is [`run_controller_draws`]'s) for
/// `run`; each plant has the configured parameters with the draw's values, each record the
/// tracking cost ([`tracking_cost`]), the constraints of `cfg` measured on the true state after
/// every control period (whichever constraints the controller imposed) and the trajectories. A
/// draw not yet started when `stop()` turns true is skipped.
pub fn run_model_draws(
    cfg: &Config,
    controller: Kind,
    run: &ModelRun,
    draws: DrawSet,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<DrawResult>, ConfigError> {
    let job = ModelDraws {
        cfg,
        controller,
        run,
        draws,
        tick,
        stop,
    };
    match cfg.model {
        ModelKind::Drivetrain => model_draws::<Drivetrain, 2, 1, 2, 3>(job),
        ModelKind::Cstr => model_draws::<Cstr, 4, 2, 4, 5>(job),
    }
}

/// What [`run_model_draws`] was asked, as it passes it on to the model's `model_draws`.
#[derive(Clone, Copy)]
struct ModelDraws<'a> {
    cfg: &'a Config,
    controller: Kind,
    run: &'a ModelRun,
    draws: DrawSet<'a>,
    tick: &'a (dyn Fn() + Sync),
    stop: &'a (dyn Fn() -> bool + Sync),
}

fn model_draws<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    job: ModelDraws,
) -> Result<Vec<DrawResult>, ConfigError>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let ModelDraws {
        cfg,
        controller,
        run,
        draws,
        tick,
        stop,
    } = job;
    let measure = cfg.chance_constraints();
    let reference = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?.reference;
    let results: Vec<Option<DrawResult>> = (0..draws.len())
        .into_par_iter()
        .map(|k| {
            if stop() {
                return Ok(None);
            }
            let i = draws.first + k;
            let named = draws.named(k);
            let mut truth = cfg.parameter_vector();
            for (index, v) in draws.parameters(k) {
                truth[index] = v;
            }
            let (c, mode) = controller.model_config(cfg, &named)?;
            let noise = NoiseSpec {
                seed: run.noise.seed.wrapping_add(i as u64),
                ..run.noise.clone()
            };
            let r = model_loop_at::<M, NX, NU, NW, NG>(
                &c,
                mode,
                &truth,
                run.steps,
                run.plant_substeps,
                &noise,
            )?;
            tick();
            let violation = (!measure.is_empty()).then(|| {
                let mut v = Violation::default();
                for (t, x) in r.t.iter().zip(&r.x) {
                    let x: [f64; NX] = std::array::from_fn(|s| x[s]);
                    v.count_against(&measure, x, *t, &reference);
                }
                v
            });
            let constrained = violation.is_some();
            Ok(Some(DrawResult {
                draw: i,
                rest_angle: None,
                parameters: named,
                cost: tracking_cost(&r.x, &reference.0, &cfg.mpc.q_weights),
                energy: None,
                rotated: None,
                failed_cycles: r.failed_cycles,
                estimate: None,
                violation,
                softened_cycles: constrained.then_some(r.softened_cycles),
                infeasible_cycles: constrained.then_some(r.infeasible_cycles),
                trajectory: Some(Box::new(r)),
            }))
        })
        .collect::<Result<_, ConfigError>>()?;
    Ok(results.into_iter().flatten().collect())
}

/// The control weight `R` of a nominal MPC that spends `energy` (mean `int u^2 dt` over
/// `draws`): bisection on `log R` over `[1e-3, 1e3]`, `steps` halvings. The energy falls as `R`
/// grows, so the bracket is kept on the right side of the target. `None` when `stop()` turned
/// true before the bisection ended.
#[allow(clippy::too_many_arguments)]
pub fn energy_matched_r(
    cfg: &Config,
    energy: f64,
    duration: f64,
    control_hz: f64,
    draws: DrawSet,
    steps: usize,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Option<f64>, ConfigError> {
    let (mut lo, mut hi) = (1e-3f64.ln(), 1e3f64.ln());
    let none = Disturbances::default();
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        let mut c = cfg.clone();
        c.mpc.r_weight = mid.exp();
        let runs = run_controller_draws(
            &c,
            Kind::Nominal,
            duration,
            control_hz,
            draws,
            &none,
            tick,
            stop,
        )?;
        if runs.len() < draws.len() {
            return Ok(None);
        }
        if summarise(&runs).energy_mean.unwrap_or(f64::NAN) > energy {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some((0.5 * (lo + hi)).exp()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::prior::{draw_parameters, draw_rest_angles, PriorDraws};
    use crate::campaign::summary::adaptive_criteria;
    use crate::model::REST_ANGLE;
    use crate::mpc::Mode;

    /// The plant of the in-process loop takes every drawn value: a robust draw's result is the
    /// closed loop of a plant with both drawn parameters, which differs from a plant with the
    /// drawn rest angle alone; its record names both; the oracle knows both.
    #[test]
    fn the_plant_takes_every_drawn_parameter() {
        let two = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/two_parameters.toml"
        ))))
        .unwrap();
        let draws = draw_parameters(&two, 2, 3).unwrap();
        let tick = || {};
        let none = Disturbances::default();
        let run = |kind| {
            run_controller_draws(
                &two,
                kind,
                2.0,
                50.0,
                DrawSet::all(&draws),
                &none,
                &tick,
                &never_stop,
            )
            .unwrap()
        };
        let (robust, oracle) = (run(Kind::Robust), run(Kind::Oracle));
        let damping = crate::model::PARAMETER_NAMES
            .iter()
            .position(|n| *n == "damping")
            .unwrap();
        for ((r, o), v) in robust.iter().zip(&oracle).zip(&draws.values) {
            let names: Vec<&str> = r.parameters.keys().map(String::as_str).collect();
            assert_eq!(names, ["damping", "rest_angle"]);
            assert_eq!(
                (r.parameters["rest_angle"], r.parameters["damping"]),
                (v[0], v[1])
            );
            assert_eq!(r.rest_angle, Some(v[0]));
            let spec = ClosedLoopSpec {
                duration: 2.0,
                plant_hz: 1000.0,
                control_hz: 50.0,
                rest_angle: v[0],
            };
            let pairs = [(REST_ANGLE, v[0]), (damping, v[1])];
            let both =
                crate::mpc::closed_loop_with_parameters(&two, Mode::Robust, spec, &none, &pairs)
                    .unwrap();
            let rest_only = crate::mpc::closed_loop_with(&two, Mode::Robust, spec, &none).unwrap();
            assert_eq!(r.cost, both.cost);
            assert_ne!(
                r.cost, rest_only.cost,
                "the drawn damping reaches the plant"
            );
            // The oracle: a nominal MPC whose model has both true values.
            let mut truth = two.clone();
            truth.plant.rest_angle = v[0];
            truth.plant.damping = v[1];
            let nominal = crate::mpc::closed_loop_with(&truth, Mode::Nominal, spec, &none).unwrap();
            assert_eq!(o.cost, nominal.cost);
        }
    }

    #[test]
    fn the_energy_matched_nominal_spends_the_target_energy() {
        let cfg = Config::paper();
        let angles = [0.9, 1.6, 2.2];
        let none = |_: ()| {};
        let tick = || none(());
        let draws = PriorDraws::rest_angles(&angles);
        let run = |c: &Config, kind| {
            let set = DrawSet::all(&draws);
            let quiet = Disturbances::default();
            run_controller_draws(c, kind, 6.0, 50.0, set, &quiet, &tick, &never_stop).unwrap()
        };
        let robust = summarise(&run(&cfg, Kind::Robust));
        assert_eq!(robust.fail_fraction, Some(0.0));
        let robust_energy = robust.energy_mean.unwrap();
        let r = energy_matched_r(
            &cfg,
            robust_energy,
            6.0,
            50.0,
            DrawSet::all(&draws),
            12,
            &tick,
            &never_stop,
        )
        .unwrap()
        .expect("not stopped");
        let mut c = cfg.clone();
        c.mpc.r_weight = r;
        let tuned = summarise(&run(&c, Kind::Nominal)).energy_mean.unwrap();
        assert!(
            (tuned - robust_energy).abs() < 0.02 * robust_energy,
            "R = {r}: {tuned} vs {robust_energy}",
        );
    }

    #[test]
    fn a_small_adaptive_campaign_with_noise() {
        let cfg = Config::paper();
        let angles = draw_rest_angles(&cfg, 4, 3).unwrap();
        let d = Disturbances {
            seed: 2,
            angle_noise: 1e-3,
            speed_noise: 1e-2,
            ..Disturbances::default()
        };
        let tick = || {};
        let draws = PriorDraws::rest_angles(&angles);
        let set = DrawSet::all(&draws);
        let run =
            |k| run_controller_draws(&cfg, k, 4.0, 50.0, set, &d, &tick, &never_stop).unwrap();
        let (a, o) = (run(Kind::Adaptive), run(Kind::Oracle));
        assert!(a
            .iter()
            .all(|r| r.estimate.is_some() && r.failed_cycles == 0));
        assert!(o.iter().all(|r| r.estimate.is_none()));
        for (x, y) in a.iter().zip(&o) {
            assert_eq!(x.rest_angle, y.rest_angle);
            assert!(x.cost < 1.25 * y.cost, "{x:?} {y:?}");
        }
        let c = adaptive_criteria(
            &a,
            &o,
            &o,
            &o,
            (
                std::f64::consts::FRAC_PI_4,
                3.0 * std::f64::consts::FRAC_PI_4,
            ),
        );
        assert!(c.coverage[3] == 1.0, "{:?}", c.coverage);
        assert_eq!("oracle".parse::<Kind>(), Ok(Kind::Oracle));
        assert!("magic".parse::<Kind>().is_err());
    }

    fn cstr() -> Config {
        Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/cstr.toml"
        ))))
        .unwrap()
    }

    /// The CSTR's draws: both uncertain parameters, by name, inside their supports; a model's
    /// records agree with their own trajectories: the tracking cost is `sum (C_b - 0.6)^2` over
    /// the states after each period, the violation the steps with T_R > 140 (recomputed here
    /// from the trajectory, not by the campaign's counter).
    #[test]
    fn a_cstr_campaign_draws_every_parameter_and_counts_violations_from_its_trajectories() {
        let cfg = cstr();
        let many = draw_parameters(&cfg, 200, 11).unwrap();
        assert_eq!(many.names, ["alpha", "beta"]);
        assert_eq!(many, draw_parameters(&cfg, 200, 11).unwrap());
        for (k, (lo, hi)) in [(0.95, 1.05), (0.9, 1.1)].into_iter().enumerate() {
            let v: Vec<f64> = many.values.iter().map(|x| x[k]).collect();
            assert!(v.iter().all(|x| (lo..=hi).contains(x)), "{k}");
            // Uniform: the mean within 4 standard errors of the midpoint.
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let se = (hi - lo) / 12f64.sqrt() / (v.len() as f64).sqrt();
            assert!((mean - 0.5 * (lo + hi)).abs() < 4.0 * se, "{k}: {mean}");
        }
        // Two drawn plants and the hot corner of the box, where the nominal MPC runs over 140.
        let mut draws = draw_parameters(&cfg, 2, 11).unwrap();
        draws.values.extend([vec![0.95, 0.9], vec![0.96, 1.1]]);
        draws.rest_angles.extend([0.0, 0.0]);
        let run = ModelRun::new(&cfg, 30, 20, NoiseSpec::default());
        assert!((run.period - 0.005).abs() < 1e-15);
        let tick = || {};
        let mut violating_draws = 0;
        for kind in [Kind::Nominal, Kind::RobustUnconstrained] {
            let out = run_model_draws(&cfg, kind, &run, DrawSet::all(&draws), &tick, &never_stop)
                .unwrap();
            assert_eq!(out.len(), 4);
            for (d, v) in out.iter().zip(&draws.values) {
                let (alpha, beta) = (d.parameters["alpha"], d.parameters["beta"]);
                assert_eq!((alpha, beta), (v[0], v[1]));
                assert!((0.95..=1.05).contains(&alpha) && (0.9..=1.1).contains(&beta));
                assert!(d.rest_angle.is_none() && d.rotated.is_none() && d.energy.is_none());
                let r = d.trajectory.as_ref().expect("the model's trajectories");
                assert_eq!(r.x.len(), 30);
                let cost: f64 = r.x.iter().map(|x| (x[1] - 0.6).powi(2)).sum();
                assert!(
                    (d.cost - cost).abs() <= 1e-12 * cost,
                    "{} vs {cost}",
                    d.cost
                );
                let over: Vec<f64> =
                    r.x.iter()
                        .map(|x| x[2] - 140.0)
                        .filter(|e| *e > 0.0)
                        .collect();
                let v = d.violation.expect("measured against T_R <= 140");
                assert_eq!((v.steps, v.violating_steps), (30, over.len()));
                assert_eq!(v.any, !over.is_empty());
                assert_eq!(v.max_excess, over.iter().copied().fold(0.0, f64::max));
                assert!((v.time_fraction - over.len() as f64 / 30.0).abs() < 1e-15);
                violating_draws += usize::from(v.any);
            }
        }
        // The unconstrained robust MPC and the nominal one run hot on some plants.
        assert!(
            violating_draws > 0,
            "no draw violated: the check checks nothing"
        );
        // The oracle's model knows the drawn parameters; the adaptive MPC is refused.
        let one = DrawSet::slice(&draws, 0..1);
        let o = run_model_draws(&cfg, Kind::Oracle, &run, one, &tick, &never_stop).unwrap();
        let mut truth = cfg.clone();
        truth.parameters.insert("alpha".into(), draws.values[0][0]);
        truth.parameters.insert("beta".into(), draws.values[0][1]);
        let direct = crate::mpc::model_loop_at::<Cstr, 4, 2, 4, 5>(
            &truth,
            Mode::Nominal,
            &truth.parameter_vector(),
            30,
            20,
            &NoiseSpec::default(),
        )
        .unwrap();
        let oracle = o[0].trajectory.as_deref().unwrap();
        // The same loop (the wall times aside).
        assert_eq!((&oracle.x, &oracle.u), (&direct.x, &direct.u));
        let e = run_model_draws(&cfg, Kind::Adaptive, &run, one, &tick, &never_stop);
        assert!(e.unwrap_err().to_string().contains("drivetrain only"));
    }

    /// The weights of the tracking cost are the q weights over the largest.
    #[test]
    fn tracking_cost_of_known_states() {
        let x = vec![vec![1.0, 0.5], vec![0.0, 0.8]];
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        close(tracking_cost(&x, &[0.0, 0.6], &[0.0, 400.0]), 0.01 + 0.04);
        close(
            tracking_cost(&x, &[0.0, 0.6], &[2.0, 4.0]),
            0.5 + 0.01 + 0.04,
        );
        close(tracking_cost(&x, &[0.0, 0.0], &[0.0, 0.0]), 1.25 + 0.64);
    }
}
