//! `controller campaign`: the closed-loop Monte Carlo campaign: the robust MPC against the
//! nominal MPC, a nominal MPC whose control weight is tuned to spend the same energy, the
//! adaptive MPC and an oracle (a nominal MPC given the true rest angle), optionally with
//! measurement and process noise and a damping mismatch.

use anyhow::{Context, Result};
use clap::Args;
use controller::config::Config;
use controller::mpc::campaign::{
    adaptive_criteria, draw_rest_angles, energy_matched_r, run_controller_draws, summarise,
    AdaptiveCriteria, CampaignSummary, Controller as Kind, DrawResult, ESTIMATE_TIMES,
};
use controller::mpc::{closed_loop_with, ClosedLoopSpec, Disturbances, Mode};
use controller::plot::{draw_histograms, Histogram};
use controller::runtime::BadInput;
use controller::setup::Uncertainty;
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use plotters::style::RGBColor;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// TOML configuration; default: the paper's (the real-time default of `[mpc]`).
    #[arg(long, value_name = "F")]
    config: Option<PathBuf>,
    /// Rest angles drawn from the configured prior.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    draws: usize,
    /// Seed of the draws.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    duration: f64,
    /// Scenarios as `CONTROL_HZ:TORQUE_BOUND`; repeat the flag for several.
    #[arg(long = "scenario", value_name = "HZ:BOUND", default_values_t = ["100:3".to_string(), "20:3".to_string(), "100:1.2".to_string()])]
    scenarios: Vec<String>,
    /// Controllers, comma-separated: robust, nominal, energy-matched, adaptive, oracle.
    #[arg(
        long,
        default_value = "robust,nominal,energy-matched",
        value_name = "LIST"
    )]
    controllers: String,
    /// Measurement noise standard deviation of the angle the controllers see, rad.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    angle_noise: f64,
    /// Measurement noise standard deviation of the speed, rad/s.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    speed_noise: f64,
    /// Process noise on the plant: standard deviation of the speed's random walk per sqrt(s).
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    process_noise: f64,
    /// The plant's damping is the configured one times this (a parameter no controller treats
    /// as uncertain).
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    damping_factor: f64,
    /// Seed of the noise (draw i uses seed + i, the same for every controller).
    #[arg(long, default_value_t = 1, value_name = "S")]
    noise_seed: u64,
    /// Draws used to tune the energy-matched nominal MPC's control weight.
    #[arg(long, default_value_t = 100, value_name = "N")]
    tune_draws: usize,
    /// Bisection steps of that tuning.
    #[arg(long, default_value_t = 10, value_name = "N")]
    tune_steps: usize,
    /// Where to write the campaign JSON.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// SVG histograms of the tracking cost, one panel per scenario.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// SVG of the adaptive MPC: coverage of the 99% interval over time (first scenario) and the
    /// posterior over time of one run at `--posterior-angle`.
    #[arg(long, value_name = "FILE")]
    posterior_plot: Option<PathBuf>,
    /// The rest angle of the run whose posterior `--posterior-plot` draws.
    #[arg(long, default_value_t = 0.85, value_name = "RAD")]
    posterior_angle: f64,
}

#[derive(Serialize)]
struct Controller {
    mode: &'static str,
    r_weight: f64,
    summary: CampaignSummary,
    draws: Vec<DrawResult>,
}

#[derive(Serialize)]
struct Scenario {
    control_hz: f64,
    torque_bound: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    robust: Option<Controller>,
    #[serde(skip_serializing_if = "Option::is_none")]
    nominal: Option<Controller>,
    #[serde(skip_serializing_if = "Option::is_none")]
    nominal_energy_matched: Option<Controller>,
    #[serde(skip_serializing_if = "Option::is_none")]
    adaptive: Option<Controller>,
    #[serde(skip_serializing_if = "Option::is_none")]
    oracle: Option<Controller>,
    /// The adaptive MPC's criteria (with adaptive, oracle, nominal and robust all run).
    #[serde(skip_serializing_if = "Option::is_none")]
    criteria: Option<AdaptiveCriteria>,
}

/// Which controllers a campaign runs.
#[derive(Clone, Copy, Debug, Default)]
struct Selection {
    robust: bool,
    nominal: bool,
    energy_matched: bool,
    adaptive: bool,
    oracle: bool,
}

fn parse_controllers(list: &str) -> Result<Selection> {
    let mut s = Selection::default();
    for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        match name {
            "robust" => s.robust = true,
            "nominal" => s.nominal = true,
            "energy-matched" => s.energy_matched = true,
            "adaptive" => s.adaptive = true,
            "oracle" => s.oracle = true,
            other => {
                return Err(bad(format!(
                    "--controllers: unknown controller {other:?} \
                     (robust | nominal | energy-matched | adaptive | oracle)"
                )))
            }
        }
    }
    if !(s.robust || s.nominal || s.energy_matched || s.adaptive || s.oracle) {
        return Err(bad("--controllers: name at least one controller"));
    }
    Ok(s)
}

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

fn parse_scenario(s: &str) -> Result<(f64, f64)> {
    let (hz, bound) = s.split_once(':').ok_or_else(|| {
        bad(format!(
            "--scenario {s:?}: expected CONTROL_HZ:TORQUE_BOUND"
        ))
    })?;
    let parse = |v: &str, what: &str| -> Result<f64> {
        match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
            _ => Err(bad(format!(
                "--scenario {s:?}: {what} must be a positive number"
            ))),
        }
    };
    let hz = parse(hz, "the control rate")?;
    if hz > 1000.0 {
        return Err(bad(format!(
            "--scenario {s:?}: the control rate cannot exceed the plant's 1000 Hz"
        )));
    }
    Ok((hz, parse(bound, "the torque bound")?))
}

impl CampaignArgs {
    fn disturbances(&self) -> Result<Disturbances> {
        for (flag, v) in [
            ("--angle-noise", self.angle_noise),
            ("--speed-noise", self.speed_noise),
            ("--process-noise", self.process_noise),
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
            process_noise: self.process_noise,
            damping_factor: self.damping_factor,
        })
    }

    fn check(&self) -> Result<(Config, Vec<(f64, f64)>)> {
        let cfg = Config::load(self.config.as_deref())?;
        if self.draws == 0 || self.tune_draws == 0 {
            return Err(bad("--draws and --tune-draws must be at least 1"));
        }
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(bad(format!(
                "--duration must be positive, got {}",
                self.duration
            )));
        }
        let scenarios = self
            .scenarios
            .iter()
            .map(|s| parse_scenario(s))
            .collect::<Result<Vec<_>>>()?;
        Ok((cfg, scenarios))
    }
}

pub fn campaign(a: CampaignArgs) -> Result<()> {
    let (cfg, scenarios) = a.check()?;
    let sel = parse_controllers(&a.controllers)?;
    let dist = a.disturbances()?;
    if sel.adaptive {
        // Fail early with the config's message if the adaptive MPC cannot be built.
        controller::mpc::AnyMpc::from_config(&cfg, Mode::Adaptive)?;
    }
    let angles = draw_rest_angles(&cfg, a.draws, a.seed)?;
    let tune = &angles[..a.tune_draws.min(a.draws)];
    let runs = [
        sel.robust || sel.energy_matched,
        sel.nominal,
        sel.adaptive,
        sel.oracle,
    ]
    .iter()
    .filter(|b| **b)
    .count()
        + usize::from(sel.energy_matched);
    let tuning = if sel.energy_matched {
        a.tune_steps * tune.len()
    } else {
        0
    };
    let per_scenario = (runs * a.draws + tuning) as u64;
    let bar = ProgressBar::new(per_scenario * scenarios.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} loops, eta {eta}")
            .expect("valid template"),
    );
    let tick = || bar.inc(1);
    let mut out = Vec::new();
    for &(hz, bound) in &scenarios {
        bar.set_message(format!("{hz} Hz, +-{bound}"));
        let mut c = cfg.clone();
        c.mpc.torque_min = -bound;
        c.mpc.torque_max = bound;
        let run = |cfg: &Config, kind: Kind| -> Result<Controller> {
            let draws = run_controller_draws(cfg, kind, a.duration, hz, &angles, &dist, &tick)?;
            Ok(Controller {
                mode: kind.name(),
                r_weight: cfg.mpc.r_weight,
                summary: summarise(&draws),
                draws,
            })
        };
        let robust = if sel.robust || sel.energy_matched {
            Some(run(&c, Kind::Robust)?)
        } else {
            None
        };
        let nominal = sel.nominal.then(|| run(&c, Kind::Nominal)).transpose()?;
        let nominal_energy_matched = match (&robust, sel.energy_matched) {
            (Some(robust), true) => {
                // Tuned without disturbances, as before: R is a property of the controller.
                let r = energy_matched_r(
                    &c,
                    robust.summary.energy_mean,
                    a.duration,
                    hz,
                    tune,
                    a.tune_steps,
                    &tick,
                )?;
                let mut tuned = c.clone();
                tuned.mpc.r_weight = r;
                let mut m = run(&tuned, Kind::Nominal)?;
                m.mode = "nominal, energy-matched";
                Some(m)
            }
            _ => None,
        };
        let adaptive = sel.adaptive.then(|| run(&c, Kind::Adaptive)).transpose()?;
        let oracle = sel.oracle.then(|| run(&c, Kind::Oracle)).transpose()?;
        let criteria = match (&adaptive, &oracle, &nominal, &robust) {
            (Some(ad), Some(or), Some(no), Some(ro)) => Some(adaptive_criteria(
                &ad.draws,
                &or.draws,
                &no.draws,
                &ro.draws,
                support(&cfg)?,
            )),
            _ => None,
        };
        out.push(Scenario {
            control_hz: hz,
            torque_bound: bound,
            robust: if sel.robust { robust } else { None },
            nominal,
            nominal_energy_matched,
            adaptive,
            oracle,
            criteria,
        });
    }
    bar.finish_and_clear();
    print_table(&out);
    print_criteria(&out);
    let doc = serde_json::json!({
        "draws": a.draws, "seed": a.seed, "duration_s": a.duration,
        "disturbances": dist, "controllers": a.controllers, "scenarios": out,
    });
    std::fs::write(&a.out, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("campaign: wrote {}", a.out.display());
    if let Some(path) = &a.plot {
        plot(path, &out).map_err(anyhow::Error::msg)?;
        eprintln!("campaign: wrote {}", path.display());
    }
    if let (Some(path), Some(first)) = (&a.posterior_plot, out.first()) {
        let mut c = cfg.clone();
        c.mpc.torque_min = -first.torque_bound;
        c.mpc.torque_max = first.torque_bound;
        let spec = ClosedLoopSpec {
            duration: a.duration,
            plant_hz: 1000.0,
            control_hz: first.control_hz,
            rest_angle: a.posterior_angle,
        };
        let run = closed_loop_with(&c, Mode::Adaptive, spec, &dist)?;
        posterior_plot(path, first, &run, a.posterior_angle).map_err(anyhow::Error::msg)?;
        eprintln!("campaign: wrote {}", path.display());
    }
    Ok(())
}

/// The support of the configured rest-angle prior (bounded priors; otherwise its 0.1% and
/// 99.9% points are not needed here: the mean +- 3 std).
fn support(cfg: &Config) -> Result<(f64, f64)> {
    let unc = Uncertainty::from_config(cfg)?;
    let d = unc
        .dists
        .first()
        .ok_or_else(|| bad("no uncertain parameter"))?;
    let (lo, hi) = d.standard_support();
    if lo.is_finite() && hi.is_finite() {
        Ok((d.to_physical(lo), d.to_physical(hi)))
    } else {
        let (m, s) = (d.mean(), d.variance().sqrt());
        Ok((m - 3.0 * s, m + 3.0 * s))
    }
}

fn print_criteria(scenarios: &[Scenario]) {
    for s in scenarios {
        let Some(c) = &s.criteria else { continue };
        println!();
        println!("Adaptive MPC, {} Hz, +-{}:", s.control_hz, s.torque_bound);
        println!("| criterion | target | measured | holds |");
        println!("|---|---|---|---|");
        let row = |name: &str, target: &str, v: f64, ok: bool| {
            println!(
                "| {name} | {target} | {v:.3} | {} |",
                if ok { "yes" } else { "**no**" }
            )
        };
        row(
            "median cost, adaptive / oracle",
            "<= 1.1",
            c.median_ratio_to_oracle,
            c.median_ratio_to_oracle <= 1.1,
        );
        row(
            &format!(
                "median cost at the low 10% end ({} draws), adaptive / nominal",
                c.end_draws.0
            ),
            "<= 0.7",
            c.low_end_ratio_to_nominal,
            c.low_end_ratio_to_nominal <= 0.7,
        );
        row(
            &format!(
                "median cost at the high 10% end ({} draws), adaptive / nominal",
                c.end_draws.1
            ),
            "<= 0.7",
            c.high_end_ratio_to_nominal,
            c.high_end_ratio_to_nominal <= 0.7,
        );
        row(
            &format!(
                "worst per-draw cost, adaptive / robust (rest angle {:.3}; {} draws above 1.05)",
                c.worst_ratio_rest_angle, c.draws_worse_than_robust_by_5_percent
            ),
            "<= 1.05",
            c.worst_ratio_to_robust,
            c.worst_ratio_to_robust <= 1.05,
        );
        row(
            "99% interval coverage at t = 5 s",
            ">= 0.97",
            c.coverage[5],
            c.coverage[5] >= 0.97,
        );
        println!();
        println!(
            "| t (s) | {} |",
            (0..ESTIMATE_TIMES)
                .map(|k| k.to_string())
                .collect::<Vec<_>>()
                .join(" | ")
        );
        println!("|---|{}", "---|".repeat(ESTIMATE_TIMES));
        let line = |name: &str, v: &[f64], digits: usize| {
            println!(
                "| {name} | {} |",
                v.iter()
                    .map(|x| format!("{x:.digits$}"))
                    .collect::<Vec<_>>()
                    .join(" | ")
            )
        };
        line("coverage of the 99% interval", &c.coverage, 3);
        line("median width of the 99% interval (rad)", &c.width_median, 4);
        line("median ESS", &c.ess_median, 1);
    }
}

fn print_table(scenarios: &[Scenario]) {
    println!("| rate, bound | controller | R | cost median | cost mean | cost p90 | cost max | energy mean | fail to rotate |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for s in scenarios {
        for (name, c) in [
            ("robust", &s.robust),
            ("nominal", &s.nominal),
            ("nominal, energy-matched", &s.nominal_energy_matched),
            ("adaptive", &s.adaptive),
            ("oracle", &s.oracle),
        ] {
            let Some(c) = c else { continue };
            let m = &c.summary;
            println!(
                "| {} Hz, +-{} | {name} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} | {:.3} | {:.1}% |",
                s.control_hz,
                s.torque_bound,
                c.r_weight,
                m.cost_median,
                m.cost_mean,
                m.cost_p90,
                m.cost_max,
                m.energy_mean,
                100.0 * m.fail_fraction
            );
        }
    }
}

/// The tracking costs of one controller (index into the plot's names and colours).
type CostSet = (usize, Vec<f64>);

fn plot(path: &std::path::Path, scenarios: &[Scenario]) -> Result<(), String> {
    let colours = [
        RGBColor(20, 90, 200),
        RGBColor(200, 40, 40),
        RGBColor(230, 140, 20),
        RGBColor(30, 150, 60),
        RGBColor(120, 60, 160),
    ];
    let names = [
        "robust",
        "nominal",
        "nominal, energy-matched",
        "adaptive",
        "oracle",
    ];
    let data: Vec<(String, Vec<CostSet>)> = scenarios
        .iter()
        .map(|s| {
            let sets = [
                &s.robust,
                &s.nominal,
                &s.nominal_energy_matched,
                &s.adaptive,
                &s.oracle,
            ]
            .iter()
            .enumerate()
            .filter_map(|(i, c)| {
                c.as_ref()
                    .map(|c| (i, c.draws.iter().map(|d| d.cost).collect::<Vec<_>>()))
            })
            .collect();
            (
                format!(
                    "tracking cost, {} Hz, torque +-{}",
                    s.control_hz, s.torque_bound
                ),
                sets,
            )
        })
        .collect();
    let panels: Vec<(&str, Vec<Histogram>)> = data
        .iter()
        .map(|(title, sets)| {
            (
                title.as_str(),
                sets.iter()
                    .map(|(i, v)| Histogram {
                        label: names[*i],
                        color: colours[*i],
                        values: v,
                    })
                    .collect(),
            )
        })
        .collect();
    draw_histograms(path, "int |x - r|^2 dt", 40, true, &panels)
}

/// Left: coverage of the 99% interval over time; right: the posterior density of one run at
/// t = 0, 1, ..., with the true rest angle.
fn posterior_plot(
    path: &std::path::Path,
    scenario: &Scenario,
    run: &controller::mpc::ClosedLoopResult,
    truth: f64,
) -> Result<(), String> {
    let e = |e: Box<dyn std::error::Error>| e.to_string();
    let root = SVGBackend::new(path, (1200, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| x.to_string())?;
    let (left, right) = root.split_horizontally(500);
    let coverage = scenario
        .criteria
        .as_ref()
        .map(|c| c.coverage.clone())
        .or_else(|| {
            scenario.adaptive.as_ref().map(|a| {
                (0..ESTIMATE_TIMES)
                    .map(|k| {
                        let v: Vec<f64> = a
                            .draws
                            .iter()
                            .filter_map(|d| d.estimate)
                            .zip(&a.draws)
                            .map(|(t, d)| {
                                f64::from(u8::from(
                                    t.low99[k] <= d.rest_angle && d.rest_angle <= t.high99[k],
                                ))
                            })
                            .collect();
                        v.iter().sum::<f64>() / v.len().max(1) as f64
                    })
                    .collect()
            })
        });
    (|| -> Result<(), Box<dyn std::error::Error>> {
        let mut chart = ChartBuilder::on(&left)
            .caption(
                "coverage of the 99% credible interval over the draws",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..10.0, 0.8..1.0)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc("fraction containing the true rest angle")
            .draw()?;
        if let Some(c) = &coverage {
            chart
                .draw_series(LineSeries::new(
                    c.iter().enumerate().map(|(k, v)| (k as f64, v.max(0.8))),
                    BLUE.stroke_width(2),
                ))?
                .label("adaptive MPC")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
            chart.draw_series(
                c.iter()
                    .enumerate()
                    .map(|(k, v)| Circle::new((k as f64, v.max(0.8)), 3, BLUE.filled())),
            )?;
        }
        chart
            .draw_series(LineSeries::new(vec![(0.0, 0.97), (10.0, 0.97)], RED))?
            .label("target 0.97")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.99), (10.0, 0.99)],
                BLACK.mix(0.4),
            ))?
            .label("nominal 0.99")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()?;
        let grid = &run.posterior_grid;
        let cell = if grid.len() > 1 {
            grid[1] - grid[0]
        } else {
            1.0
        };
        let peak = run
            .posteriors
            .iter()
            .flat_map(|(_, w)| w.iter())
            .fold(0.0f64, |m, v| m.max(*v))
            / cell;
        let (lo, hi) = (
            grid.first().copied().unwrap_or(0.0),
            grid.last().copied().unwrap_or(1.0),
        );
        let mut chart = ChartBuilder::on(&right)
            .caption(
                format!("posterior of the rest angle over time, one run (true {truth:.3} rad)"),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, (1e-3f64..peak.max(1.0) * 1.5).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("rest angle (rad)")
            .y_desc("posterior density (log)")
            .draw()?;
        let n = run.posteriors.len().max(2) as f64;
        for (i, (t, w)) in run.posteriors.iter().enumerate() {
            let f = i as f64 / (n - 1.0);
            let colour = RGBColor((30.0 + 200.0 * f) as u8, 60, (220.0 - 180.0 * f) as u8);
            chart
                .draw_series(LineSeries::new(
                    grid.iter().zip(w).map(|(x, v)| (*x, (v / cell).max(1e-3))),
                    colour.stroke_width(if i == 0 { 2 } else { 1 }),
                ))?
                .label(format!("t = {t:.2} s"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart.draw_series(LineSeries::new(
            vec![(truth, 1e-3), (truth, peak.max(1.0) * 1.5)],
            BLACK.stroke_width(2),
        ))?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()?;
        root.present()?;
        Ok(())
    })()
    .map_err(e)
}
