//! `controller campaign`: the closed-loop Monte Carlo campaign, robust MPC against the nominal
//! MPC and against a nominal MPC whose control weight is tuned to spend the same energy.

use anyhow::{Context, Result};
use clap::Args;
use controller::config::Config;
use controller::mpc::campaign::{
    draw_rest_angles, energy_matched_r, run_draws, summarise, CampaignSummary, DrawResult,
};
use controller::mpc::Mode;
use controller::plot::{draw_histograms, Histogram};
use controller::runtime::BadInput;
use indicatif::{ProgressBar, ProgressStyle};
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
    robust: Controller,
    nominal: Controller,
    nominal_energy_matched: Controller,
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
    let angles = draw_rest_angles(&cfg, a.draws, a.seed)?;
    let tune = &angles[..a.tune_draws.min(a.draws)];
    let per_scenario = (2 * a.draws + (a.tune_steps + 1) * tune.len()) as u64;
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
        let run = |cfg: &Config, mode: Mode| -> Result<Controller> {
            let draws = run_draws(cfg, mode, a.duration, hz, &angles, &tick)?;
            Ok(Controller {
                mode: mode.name(),
                r_weight: cfg.mpc.r_weight,
                summary: summarise(&draws),
                draws,
            })
        };
        let robust = run(&c, Mode::Robust)?;
        let nominal = run(&c, Mode::Nominal)?;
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
        let nominal_energy_matched = run(&tuned, Mode::Nominal)?;
        out.push(Scenario {
            control_hz: hz,
            torque_bound: bound,
            robust,
            nominal,
            nominal_energy_matched,
        });
    }
    bar.finish_and_clear();
    print_table(&out);
    let doc = serde_json::json!({
        "draws": a.draws, "seed": a.seed, "duration_s": a.duration, "scenarios": out,
    });
    std::fs::write(&a.out, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("campaign: wrote {}", a.out.display());
    if let Some(path) = &a.plot {
        plot(path, &out).map_err(anyhow::Error::msg)?;
        eprintln!("campaign: wrote {}", path.display());
    }
    Ok(())
}

fn print_table(scenarios: &[Scenario]) {
    println!("| rate, bound | controller | R | cost median | cost mean | cost p90 | cost max | energy mean | fail to rotate |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for s in scenarios {
        for (name, c) in [
            ("robust", &s.robust),
            ("nominal", &s.nominal),
            ("nominal, energy-matched", &s.nominal_energy_matched),
        ] {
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

fn plot(path: &std::path::Path, scenarios: &[Scenario]) -> Result<(), String> {
    let costs = |c: &Controller| c.draws.iter().map(|d| d.cost).collect::<Vec<_>>();
    let data: Vec<(String, [Vec<f64>; 3])> = scenarios
        .iter()
        .map(|s| {
            (
                format!(
                    "tracking cost, {} Hz, torque +-{}",
                    s.control_hz, s.torque_bound
                ),
                [
                    costs(&s.robust),
                    costs(&s.nominal),
                    costs(&s.nominal_energy_matched),
                ],
            )
        })
        .collect();
    let colours = [
        RGBColor(20, 90, 200),
        RGBColor(200, 40, 40),
        RGBColor(230, 140, 20),
    ];
    let names = ["robust", "nominal", "nominal, energy-matched"];
    let panels: Vec<(&str, Vec<Histogram>)> = data
        .iter()
        .map(|(title, sets)| {
            (
                title.as_str(),
                sets.iter()
                    .zip(names)
                    .zip(colours)
                    .map(|((v, label), color)| Histogram {
                        label,
                        color,
                        values: v,
                    })
                    .collect(),
            )
        })
        .collect();
    draw_histograms(path, "int |x - r|^2 dt", 40, true, &panels)
}
