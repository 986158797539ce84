//! `controller campaign`: the closed-loop Monte Carlo campaign: the robust MPC against the
//! nominal MPC, a nominal MPC whose control weight is tuned to spend the same energy, the
//! adaptive MPC and an oracle (a nominal MPC given the true rest angle), optionally with
//! measurement and process noise and a damping mismatch; one slice of it with `--shard K/N`.
//! On a model other than the drivetrain (`[plant] model`), every uncertain parameter drawn, the
//! robust MPC with and without `[[constraint]]`, the nominal MPC and the oracle over the model's
//! closed loop of `--steps` control periods.
//! `controller campaign-merge`: joins the slices' JSON into the document one run gives.
//! The campaign itself (its checks, its run, its merge) is `controller::campaign`; this file
//! parses the flags, prints the tables and writes the figures of `controller::plot::campaign`.

use super::bad;
use anyhow::{Context, Result};
use clap::Args;
use controller::campaign::job::{self, posterior_run};
use controller::campaign::record::ESTIMATE_TIMES;
use controller::campaign::{
    merge, CampaignDoc, CampaignFlags, Hooks, ScenarioDraws, ScenarioResult, Shard,
};
use controller::mpc::confidence::Interval;
use controller::output::{check_outputs, lock_output};
use controller::plot::campaign::{calibration_plot, plot_costs, posterior_plot};
use controller::progress::Progress;
use controller::runtime::signal::{install_shutdown_handler, shutdown_requested};
use controller::runtime::Interrupted;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// TOML configuration; default: the paper's (the real-time default of `[mpc]`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Draws of the uncertain parameters, each from its configured prior.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    draws: usize,
    /// Seed of the draws.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Run only the K-th of N disjoint slices of the draws (draw i keeps its rest angle and
    /// noise seed); `controller campaign-merge` joins the N documents into the one a single run
    /// writes.
    #[arg(long, value_name = "K/N")]
    shard: Option<Shard>,
    /// Simulated seconds per run (the drivetrain; default 10).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Another model: control periods per run (default 50: do-mpc's CSTR run).
    #[arg(long, value_name = "N")]
    steps: Option<usize>,
    /// Another model: RK4 steps of the plant per control period.
    #[arg(long, default_value_t = 50, value_name = "N")]
    plant_substeps: usize,
    /// Scenarios as `CONTROL_HZ:TORQUE_BOUND` (the drivetrain); repeat the flag for several.
    /// Default: 100:3, 20:3 and 100:1.2.
    #[arg(long = "scenario", value_name = "HZ:BOUND")]
    scenarios: Vec<String>,
    /// Controllers, comma-separated: robust, nominal, energy-matched, adaptive, oracle, and
    /// with `[[constraint]]` in the config robust-mean, robust-nodes, robust-quantile (the
    /// robust MPC with the constraints on the mean, at every node or tightened to the
    /// expansion's sampled quantile) and robust-unconstrained (without them).
    /// Default: robust,nominal,energy-matched for the drivetrain; for another model
    /// robust,robust-unconstrained,nominal (robust,nominal without constraints). Another model
    /// runs neither energy-matched nor adaptive.
    #[arg(long, value_name = "LIST")]
    controllers: Option<String>,
    /// Measurement noise standard deviation of the angle the controllers see, rad.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    angle_noise: f64,
    /// Measurement noise standard deviation of the speed, rad/s.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    speed_noise: f64,
    /// Process noise on the plant: standard deviation of the speed's random walk, rad/s per
    /// sqrt(s), applied as a torque disturbance of standard deviation J*Q/sqrt(h) per plant
    /// step h (J the plant's true inertia); as plant-sim's, the demo's and the soak's
    /// `--process-noise`. Default 0. Not with --torque-noise.
    #[arg(long, value_name = "Q")]
    process_noise: Option<f64>,
    /// Process noise on the plant as plant-sim's `--torque-noise`: standard deviation of the
    /// torque disturbance drawn every plant step, N m. Default 0. Not with --process-noise.
    #[arg(long, value_name = "STD")]
    torque_noise: Option<f64>,
    /// Model mismatch unknown to the controllers, as plant-sim's and the demo's `--scale`:
    /// `--scale damping=FACTOR` makes the plant's damping the configured one times FACTOR (a
    /// parameter no controller treats as uncertain; the campaign's plant scales `damping` only).
    #[arg(long = "scale", value_name = "KEY=FACTOR")]
    scale: Vec<String>,
    /// The old spelling of `--scale damping=FACTOR`.
    #[arg(long, value_name = "FACTOR", hide = true, conflicts_with = "scale")]
    damping_factor: Option<f64>,
    /// Another model: measurement noise standard deviation of each state, comma-separated in
    /// state order (missing trailing ones 0).
    #[arg(long, value_name = "STD,..", value_delimiter = ',')]
    measurement_noise: Vec<f64>,
    /// Another model: standard deviation of the disturbance added to each input every plant
    /// step, comma-separated in input order.
    #[arg(long, value_name = "STD,..", value_delimiter = ',')]
    input_noise: Vec<f64>,
    /// Seed of the noise (draw i uses seed + i, the same for every controller).
    #[arg(long, default_value_t = 1, value_name = "S")]
    noise_seed: u64,
    /// The first N draws, on which the energy-matched nominal MPC's control weight is tuned
    /// (to the robust MPC's mean energy on those draws).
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
    /// Run every scenario with every `[[constraint]]`'s probability set to P (repeat the flag
    /// for several: each is a scenario of its own); default: the configured probabilities.
    #[arg(long = "probability", value_name = "P")]
    probabilities: Vec<f64>,
    /// SVG calibration plot (with `[[constraint]]`): the target probability against the
    /// achieved fraction of plant steps that satisfy the constraints, and the tracking cost
    /// against the probability, per controller and scenario.
    #[arg(long, value_name = "FILE")]
    calibration_plot: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The slices' JSON documents (`controller campaign --shard K/N --out ...`), in any order.
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Where to write the merged JSON.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// SVG histograms of the tracking cost, one panel per scenario.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

impl CampaignArgs {
    /// The flags for the library's checks (the output paths aside).
    fn flags(&self) -> Result<CampaignFlags> {
        Ok(CampaignFlags {
            config: self.config.clone(),
            draws: self.draws,
            seed: self.seed,
            shard: self.shard,
            duration: self.duration,
            steps: self.steps,
            plant_substeps: self.plant_substeps,
            scenarios: self.scenarios.clone(),
            controllers: self.controllers.clone(),
            angle_noise: self.angle_noise,
            speed_noise: self.speed_noise,
            process_noise: self.process_noise,
            torque_noise: self.torque_noise,
            damping_factor: self.damping_factor()?,
            measurement_noise: self.measurement_noise.clone(),
            input_noise: self.input_noise.clone(),
            noise_seed: self.noise_seed,
            tune_draws: self.tune_draws,
            tune_steps: self.tune_steps,
            probabilities: self.probabilities.clone(),
            posterior_plot: self.posterior_plot.is_some(),
            calibration_plot: self.calibration_plot.is_some(),
        })
    }

    /// The plant's damping factor: `--scale damping=F`, or the old `--damping-factor F`
    /// (checked by the library, in its own name), else 1.
    fn damping_factor(&self) -> Result<f64> {
        if let Some(f) = self.damping_factor {
            return Ok(f);
        }
        let mut factor = 1.0;
        for entry in &self.scale {
            let (key, value) = entry
                .split_once('=')
                .ok_or_else(|| bad(format!("--scale {entry}: expected KEY=FACTOR")))?;
            if key.trim() != "damping" {
                return Err(bad(format!(
                    "--scale {entry}: the campaign's plant scales `damping` only"
                )));
            }
            factor = value
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|f| f.is_finite() && *f >= 0.0)
                .ok_or_else(|| {
                    bad(format!(
                        "--scale damping must be a number >= 0, got {value}"
                    ))
                })?;
        }
        Ok(factor)
    }
}

pub fn campaign(a: CampaignArgs) -> Result<()> {
    let spec = a.flags()?.spec()?;
    check_outputs([
        ("--out", Some(a.out.as_path())),
        ("--plot", a.plot.as_deref()),
        ("--posterior-plot", a.posterior_plot.as_deref()),
        ("--calibration-plot", a.calibration_plot.as_deref()),
    ])?;
    let _lock = lock_output("--out", &a.out)?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
    if let Some(s) = spec.shard {
        let r = spec.range();
        eprintln!(
            "campaign: slice {}/{} of {} draws: draws {}..{}",
            s.index, s.count, spec.draws, r.start, r.end
        );
    }
    let progress = Progress::new(spec.loops(), "campaign", "closed loops");
    let tick = || progress.inc();
    let doc = job::run(
        &spec,
        &Hooks {
            tick: &tick,
            stop: &shutdown_requested,
        },
    )?;
    let loops_done = progress.position();
    progress.finish();
    print_table(&doc.scenarios);
    if let Some(ran) = &doc.draws_run {
        println!();
        println!("{}", interrupted_note(ran));
    }
    print_criteria(&doc.scenarios);
    std::fs::write(&a.out, doc.to_json())
        .with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(ran) = &doc.draws_run {
        eprintln!(
            "campaign: interrupted after {loops_done} of {} closed loops: {}",
            spec.loops(),
            finished_draws(ran)
        );
        eprintln!(
            "campaign: interrupted: wrote the draws finished so far to {} (marked \
             \"interrupted\"); no plots",
            a.out.display()
        );
        return Err(Interrupted("campaign interrupted".into()).into());
    }
    eprintln!("campaign: wrote {}", a.out.display());
    if let Some(path) = &a.plot {
        plot_costs(path, &doc.scenarios)?;
        eprintln!("campaign: wrote {}", path.display());
    }
    if let Some(path) = &a.calibration_plot {
        calibration_plot(path, &doc.scenarios, &spec.cfg)?;
        eprintln!("campaign: wrote {}", path.display());
    }
    let first = doc.scenarios.first();
    if let (Some(path), Some(first), None) = (&a.posterior_plot, first, &spec.model_run) {
        let run = posterior_run(&spec, first, a.posterior_angle)?;
        posterior_plot(path, first, &run, a.posterior_angle)?;
        eprintln!("campaign: wrote {}", path.display());
    }
    Ok(())
}

pub fn campaign_merge(a: MergeArgs) -> Result<()> {
    check_outputs([
        ("--out", Some(a.out.as_path())),
        ("--plot", a.plot.as_deref()),
    ])?;
    let _lock = lock_output("--out", &a.out)?;
    let mut files = Vec::with_capacity(a.files.len());
    for path in &a.files {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read {name}: {e}")))?;
        let doc = CampaignDoc::parse(&name, &text).map_err(|e| bad(e.to_string()))?;
        files.push((name, doc));
    }
    let doc: CampaignDoc = merge(&files).map_err(|e| bad(e.to_string()))?;
    print_table(&doc.scenarios);
    print_criteria(&doc.scenarios);
    std::fs::write(&a.out, doc.to_json())
        .with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!(
        "campaign-merge: {} files, {} draws: wrote {}",
        files.len(),
        doc.settings.draws,
        a.out.display()
    );
    if let Some(path) = &a.plot {
        plot_costs(path, &doc.scenarios)?;
        eprintln!("campaign-merge: wrote {}", path.display());
    }
    Ok(())
}

/// Each selected controller's finished draws of an interrupted run, per scenario
/// (`robust 2800/40000 draws, nominal 0/40000 draws (50 Hz, +-3)`).
fn finished_draws(ran: &[ScenarioDraws]) -> String {
    ran.iter()
        .map(|s| {
            let counts: Vec<String> = s
                .controllers
                .iter()
                .map(|c| format!("{} {}/{} draws", c.controller, c.finished, s.draws))
                .collect();
            format!("{} ({})", counts.join(", "), s.name())
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The note under the table of an interrupted run: which controllers are missing from it or
/// hold fewer draws than the run was to do.
fn interrupted_note(ran: &[ScenarioDraws]) -> String {
    let mut missing = Vec::new();
    let mut partial = Vec::new();
    for s in ran {
        for c in &s.controllers {
            let at = format!("{} at {}", c.controller, s.name());
            match c.finished {
                0 => missing.push(at),
                n if n < s.draws => partial.push(format!("{at} ({n} of {} draws)", s.draws)),
                _ => {}
            }
        }
    }
    let list = |v: &[String]| {
        if v.is_empty() {
            "none".to_string()
        } else {
            v.join(", ")
        }
    };
    format!(
        "INTERRUPTED: the table holds only the draws finished. Missing (no draw ran): {}. \
         Incomplete: {}.",
        list(&missing),
        list(&partial)
    )
}

/// A measured value for the tables, or why there is none.
fn measured(v: f64, digits: usize, missing: &str) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        missing.into()
    }
}

fn print_criteria(scenarios: &[ScenarioResult]) {
    for s in scenarios {
        let Some(c) = &s.criteria else { continue };
        println!();
        let (hz, bound) = (s.control_hz, s.torque_bound);
        let (hz, bound) = (hz.unwrap_or(f64::NAN), bound.unwrap_or(f64::NAN));
        println!("Adaptive MPC, {hz} Hz, +-{bound}:");
        println!("| criterion | target | measured | holds |");
        println!("|---|---|---|---|");
        let row_or = |name: &str, target: &str, v: f64, ok: bool, missing: &str| {
            let holds = match (v.is_finite(), ok) {
                (false, _) => "-",
                (true, true) => "yes",
                (true, false) => "**no**",
            };
            println!(
                "| {name} | {target} | {} | {holds} |",
                measured(v, 3, missing)
            )
        };
        let row = |name: &str, target: &str, v: f64, ok: bool| {
            row_or(name, target, v, ok, "not enough draws")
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
        row_or(
            "99% interval coverage at t = 5 s",
            ">= 0.97",
            c.coverage[5],
            c.coverage[5] >= 0.97,
            "no estimate at 5 s (shorter runs)",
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
            let cells: Vec<String> = v
                .iter()
                .map(|x| {
                    if x.is_finite() {
                        format!("{x:.digits$}")
                    } else {
                        "-".into()
                    }
                })
                .collect();
            println!("| {name} | {} |", cells.join(" | "))
        };
        line("coverage of the 99% interval", &c.coverage, 3);
        line("median width of the 99% interval (rad)", &c.width_median, 4);
        line("median ESS", &c.ess_median, 1);
    }
}

fn print_table(scenarios: &[ScenarioResult]) {
    let model = scenarios.iter().any(|s| s.control_hz.is_none());
    if model {
        println!("| run | controller | draws | cost mean | cost median | cost p90 | cost p95 | cost max | failed cycles |");
        println!("|---|---|---|---|---|---|---|---|---|");
    } else {
        println!("| rate, bound | controller | R | draws | cost median | cost mean | cost p90 | cost max | energy mean | fail to rotate |");
        println!("|---|---|---|---|---|---|---|---|---|---|");
    }
    for s in scenarios {
        for (_, c) in s.controllers() {
            let m = &c.summary;
            if model {
                println!(
                    "| {} | {} | {} | {:.5} | {:.5} | {:.5} | {:.5} | {:.5} | {} |",
                    s.name(),
                    c.mode.mode(),
                    m.draws,
                    m.cost_mean,
                    m.cost_median,
                    m.cost_p90,
                    m.cost_p95.unwrap_or(f64::NAN),
                    m.cost_max,
                    m.failed_cycles
                );
                continue;
            }
            println!(
                "| {} | {} | {:.3} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.3} | {:.1}% |",
                s.name(),
                c.mode.mode(),
                c.r_weight.unwrap_or(f64::NAN),
                m.draws,
                m.cost_median,
                m.cost_mean,
                m.cost_p90,
                m.cost_max,
                m.energy_mean.unwrap_or(f64::NAN),
                100.0 * m.fail_fraction.unwrap_or(f64::NAN)
            );
        }
    }
    if !scenarios
        .iter()
        .any(|s| s.controllers().any(|(_, c)| c.violation.is_some()))
    {
        return;
    }
    println!();
    if model {
        println!("| run | controller | draws violating [95% CI] | steps violating [95% CI] | largest excess | softened cycles | infeasible cycles |");
    } else {
        println!("| rate, bound | controller | draws violating [95% CI] | plant steps violating [95% CI] | largest excess | softened cycles | infeasible cycles |");
    }
    println!("|---|---|---|---|---|---|---|");
    for s in scenarios {
        for (_, c) in s.controllers() {
            let Some(v) = &c.violation else { continue };
            println!(
                "| {} | {} | {:.1}% {} | {:.2}% {} | {:.4} | {} | {} |",
                s.name(),
                c.mode.mode(),
                100.0 * v.draws_fraction,
                percent_interval(v.draws_interval, 1),
                100.0 * v.time_fraction,
                percent_interval(v.time_interval, 2),
                v.max_excess,
                v.softened_cycles,
                v.infeasible_cycles
            );
        }
    }
}

/// `[2.1, 3.4]`: an interval in percent with `digits` decimals (empty when absent).
fn percent_interval(interval: Option<Interval>, digits: usize) -> String {
    interval.map_or(String::new(), |i| {
        format!(
            "[{:.digits$}, {:.digits$}]",
            100.0 * i.lower,
            100.0 * i.upper
        )
    })
}
