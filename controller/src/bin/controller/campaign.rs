//! `controller campaign`: the closed-loop Monte Carlo campaign: the robust MPC against the
//! nominal MPC, a nominal MPC whose control weight is tuned to spend the same energy, the
//! adaptive MPC and an oracle (a nominal MPC given the true rest angle), optionally with
//! measurement and process noise and a damping mismatch; one slice of it with `--shard K/N`.
//! On a model other than the drivetrain (`[plant] model`), every uncertain parameter drawn, the
//! robust MPC with and without `[[constraint]]`, the nominal MPC and the oracle over the model's
//! closed loop of `--steps` control periods.
//! `controller campaign-merge`: joins the slices' JSON into the document one run gives.
//! The campaign itself (its checks, its run, its merge) is `controller::campaign`; this file
//! parses the flags, prints the tables and plots.

use super::bad;
use anyhow::{Context, Result};
use clap::Args;
use controller::campaign::job::{self, posterior_run};
use controller::campaign::record::ESTIMATE_TIMES;
use controller::campaign::{
    merge, CampaignDoc, CampaignFlags, Hooks, Kind, ScenarioDraws, ScenarioResult, Shard,
};
use controller::config::Config;
use controller::mpc::confidence::Interval;
use controller::output::{check_outputs, lock_output};
use controller::plot::{self, draw_histograms, Histogram, LegendEntry, PlotError};
use controller::progress::Progress;
use controller::runtime::signal::{install_shutdown_handler, shutdown_requested};
use controller::runtime::Interrupted;
use plotters::coord::ranged1d::AsRangedCoord;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// TOML configuration; default: the paper's (the real-time default of `[mpc]`).
    #[arg(long, value_name = "F")]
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
    /// Process noise on the plant: standard deviation of the speed's random walk per sqrt(s).
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    process_noise: f64,
    /// The plant's damping is the configured one times this (a parameter no controller treats
    /// as uncertain).
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    damping_factor: f64,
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
    fn flags(&self) -> CampaignFlags {
        CampaignFlags {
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
            damping_factor: self.damping_factor,
            measurement_noise: self.measurement_noise.clone(),
            input_noise: self.input_noise.clone(),
            noise_seed: self.noise_seed,
            tune_draws: self.tune_draws,
            tune_steps: self.tune_steps,
            probabilities: self.probabilities.clone(),
            posterior_plot: self.posterior_plot.is_some(),
            calibration_plot: self.calibration_plot.is_some(),
        }
    }
}

pub fn campaign(a: CampaignArgs) -> Result<()> {
    let spec = a.flags().spec()?;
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
                    c.mode,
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
                c.mode,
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
                c.mode,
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

/// One controller's tracking costs in a scenario: label, colour, costs.
type CostSet<'a> = (&'a str, RGBColor, Vec<f64>);

fn plot_costs(path: &Path, scenarios: &[ScenarioResult]) -> Result<(), PlotError> {
    let data: Vec<(String, Vec<CostSet>)> = scenarios
        .iter()
        .map(|s| {
            let sets = s
                .controllers()
                .map(|(key, c)| {
                    let costs = c.draws.iter().map(|d| d.cost).collect::<Vec<_>>();
                    (c.mode.as_str(), key.colour(), costs)
                })
                .collect();
            let title = format!("tracking cost, {}", s.name());
            (title, sets)
        })
        .collect();
    let panels: Vec<(&str, Vec<Histogram>)> = data
        .iter()
        .map(|(title, sets)| {
            let hists = sets
                .iter()
                .map(|(label, color, values)| Histogram {
                    label,
                    color: *color,
                    values,
                })
                .collect();
            (title.as_str(), hists)
        })
        .collect();
    let model = scenarios.iter().any(|s| s.control_hz.is_none());
    let label = match model {
        false => "int |x - r|^2 dt",
        true => "tracking cost sum_k w (x_k - r)^2",
    };
    draw_histograms(path, label, 40, true, &panels)
}

/// Coverage of the 99% interval at t = 0, 1, ..., 10 s: the criteria's, or from the adaptive
/// draws when the criteria were not computed (not all four controllers ran).
fn coverage(scenario: &ScenarioResult) -> Option<Vec<f64>> {
    if let Some(c) = &scenario.criteria {
        return Some(c.coverage.clone());
    }
    let a = scenario.get(Kind::Adaptive)?;
    let covered = |k: usize| {
        let hits: Vec<f64> = a
            .draws
            .iter()
            .filter_map(|d| d.estimate.zip(d.rest_angle))
            .map(|(t, x)| f64::from(u8::from(t.low99[k] <= x && x <= t.high99[k])))
            .collect();
        hits.iter().sum::<f64>() / hits.len().max(1) as f64
    };
    Some((0..ESTIMATE_TIMES).map(covered).collect())
}

/// A chart of a campaign figure with axes `X` and `Y`.
type PanelChart<'a, 'b, X, Y> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<<X as AsRangedCoord>::CoordDescType, <Y as AsRangedCoord>::CoordDescType>,
>;

/// A panel of the campaign's figures: a 16 pt caption, 10 px margins (the right one
/// [`plot::MARGIN_RIGHT`]), 35 px of x labels and `y_labels` px of y labels, axes `x` and `y`.
fn panel<'a, 'b, X: AsRangedCoord, Y: AsRangedCoord>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: impl AsRef<str>,
    y_labels: u32,
    x: X,
    y: Y,
) -> Result<PanelChart<'a, 'b, X, Y>, DrawingAreaErrorKind<std::io::Error>> {
    ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .margin_right(plot::MARGIN_RIGHT)
        .x_label_area_size(35)
        .y_label_area_size(y_labels)
        .build_cartesian_2d(x, y)
}

/// The mesh of a linear panel: both axes described and ticked with [`plot::tick`].
fn mesh(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&plot::tick)
        .y_label_formatter(&plot::tick)
        .draw()
}

/// A panel's series labels at `position`, framed, on translucent white.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
}

/// Left: coverage of the 99% interval over time; right: the posterior density of one run at
/// t = 0, 1, ..., with the true rest angle.
fn posterior_plot(
    path: &Path,
    scenario: &ScenarioResult,
    run: &controller::mpc::ClosedLoopResult,
    truth: f64,
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (1200, 450)).into_drawing_area();
    let coverage = coverage(scenario);
    plot::drawing(path, || {
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(500);
        let mut chart = panel(
            &left,
            "coverage of the 99% credible interval over the draws",
            50,
            0.0..10.0,
            0.8..1.0,
        )?;
        mesh(
            &mut chart,
            "t (s)",
            "fraction containing the true rest angle",
        )?;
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
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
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
        let mut chart = panel(
            &right,
            format!("posterior of the rest angle over time, one run (true {truth:.3} rad)"),
            60,
            lo..hi,
            (1e-3f64..peak.max(1.0) * 1.5).log_scale(),
        )?;
        chart
            .configure_mesh()
            .x_desc("rest angle (rad)")
            .y_desc("posterior density (log)")
            .x_label_formatter(&plot::tick)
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
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present()?;
        Ok(())
    })
}

/// One point of the calibration plot: the target p, the fraction of steps satisfied with its
/// 95% interval, and the price of safety.
#[derive(Clone, Copy)]
struct CalibrationPoint {
    p: f64,
    satisfied: f64,
    interval: Option<(f64, f64)>,
    price: f64,
}

/// A calibration series: its legend label, its controller's key, its points by p.
type CalibrationSeries = (String, Kind, Vec<CalibrationPoint>);

/// The calibration plot's series, one per controller and `(rate, bound)`, and whether the
/// price is relative (median cost over the unconstrained robust MPC's, the same draws and p)
/// or, without that controller, the median cost itself.
fn calibration_series(
    scenarios: &[ScenarioResult],
    cfg: &Config,
) -> (Vec<CalibrationSeries>, bool) {
    let configured = cfg.constraint.first().map_or(f64::NAN, |c| c.probability);
    let free = |s: &ScenarioResult| {
        s.controllers()
            // As before the controller-kind enum: the flag's spelling against the JSON keys,
            // which never matches (so the price is never drawn relative); kept so that the
            // figure stays the same.
            .find(|(kind, _)| kind.key() == "robust-unconstrained")
            .map(|(_, c)| c.summary.cost_median)
    };
    let relative = scenarios.iter().all(|s| free(s).is_some());
    let mut series: Vec<CalibrationSeries> = Vec::new();
    for s in scenarios {
        let reference = free(s).filter(|_| relative).unwrap_or(1.0);
        for (key, c) in s.controllers() {
            let Some(v) = &c.violation else { continue };
            let label = match (s.control_hz, s.torque_bound) {
                (Some(hz), Some(bound)) => format!("{}, {hz} Hz, +-{bound}", c.mode),
                _ => c.mode.clone(),
            };
            let point = CalibrationPoint {
                p: s.probability.unwrap_or(configured),
                satisfied: 1.0 - v.time_fraction,
                interval: v.time_interval.map(|i| (1.0 - i.upper, 1.0 - i.lower)),
                price: c.summary.cost_median / reference,
            };
            match series.iter_mut().find(|(l, _, _)| *l == label) {
                Some((_, _, pts)) => pts.push(point),
                None => series.push((label, key, vec![point])),
            }
        }
    }
    for (_, _, pts) in &mut series {
        pts.sort_by(|a, b| a.p.total_cmp(&b.p));
    }
    (series, relative)
}

/// The calibration plot: per controller and `(rate, bound)`, the fraction of plant steps inside
/// the windows that satisfy the constraints against the target probability (left, with the
/// diagonal and each point's 95% interval: on or above the diagonal the target holds per
/// step), and the price of safety against p (right: the median cost over the unconstrained
/// robust MPC's when it ran). The legend sits in its own strip below, clear of the data.
fn calibration_plot(
    path: &Path,
    scenarios: &[ScenarioResult],
    cfg: &Config,
) -> Result<(), PlotError> {
    let (series, relative) = calibration_series(scenarios, cfg);
    let all = || series.iter().flat_map(|(_, _, p)| p.iter());
    let p_lo = all().map(|p| p.p).fold(1.0f64, f64::min);
    let sat_lo = all()
        .map(|p| p.interval.map_or(p.satisfied, |i| i.0))
        .fold(p_lo, f64::min);
    let lo = (sat_lo - 0.02).max(0.0);
    let price_lo = all().map(|p| p.price).fold(f64::INFINITY, f64::min);
    let price_hi = all().map(|p| p.price).fold(0.0f64, f64::max);
    let price_range = match relative {
        true => (price_lo.min(1.0) - 0.02).max(0.0)..(price_hi * 1.05).max(1.05),
        false => 0.0..(price_hi * 1.15).max(1e-3),
    };
    let mut entries = vec![LegendEntry::line(
        "target (diagonal); bars: 95% interval",
        RGBColor(128, 128, 128),
    )];
    entries.extend(
        series
            .iter()
            .map(|(l, k, _)| LegendEntry::line(l, k.colour())),
    );
    let strip = plot::legend_rows_height(entries.len(), 3);
    let root = SVGBackend::new(path, (1200, 480 + strip)).into_drawing_area();
    plot::drawing(path, || {
        root.fill(&WHITE)?;
        let panels = plot::with_legend_rows(&root, &entries, 3)?;
        let (left, right) = panels.split_horizontally(600);
        let mut chart = panel(
            &left,
            "plant steps satisfying the constraints against the target",
            55,
            lo..1.0,
            lo..1.0,
        )?;
        mesh(
            &mut chart,
            "target probability p",
            "achieved fraction of steps satisfied",
        )?;
        chart.draw_series(LineSeries::new(vec![(lo, lo), (1.0, 1.0)], BLACK.mix(0.5)))?;
        for (_, key, pts) in &series {
            let c = key.colour();
            chart.draw_series(LineSeries::new(
                pts.iter().map(|p| (p.p, p.satisfied)),
                c.stroke_width(2),
            ))?;
            chart.draw_series(
                pts.iter()
                    .map(|p| Circle::new((p.p, p.satisfied), 3, c.filled())),
            )?;
            chart.draw_series(pts.iter().filter_map(|p| {
                let (a, b) = p.interval?;
                Some(PathElement::new(
                    vec![(p.p, a), (p.p, b)],
                    c.stroke_width(1),
                ))
            }))?;
        }
        let (caption, y) = match relative {
            true => (
                "the price of safety: median cost over the unconstrained robust MPC",
                "median cost / unconstrained robust's",
            ),
            false => (
                "the price of safety: tracking cost against p",
                "median tracking cost",
            ),
        };
        let mut chart = panel(&right, caption, 55, lo..1.0, price_range)?;
        mesh(&mut chart, "target probability p", y)?;
        for (_, key, pts) in &series {
            let c = key.colour();
            chart.draw_series(LineSeries::new(
                pts.iter().map(|p| (p.p, p.price)),
                c.stroke_width(2),
            ))?;
            chart.draw_series(
                pts.iter()
                    .map(|p| Circle::new((p.p, p.price), 3, c.filled())),
            )?;
        }
        root.present()?;
        Ok(())
    })
}
