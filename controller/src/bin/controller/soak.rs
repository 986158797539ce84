//! `controller soak`: one `controller run` serves a sequence of `plant-sim` runs (episodes),
//! each with a plant drawn from the prior (the drivetrain's rest angle, any other model's
//! uncertain parameters) and its clock restarting at t = 0, for as long as asked; then the
//! recordings are checked. The episodes, the checks and the report are
//! `controller::runtime::soak`; this parses the flags, prints and plots.

use super::{say, ControllerOpts};
use anyhow::{bail, Context, Result};
use clap::Args;
use controller::model::ModelKind;
use controller::output::{check_outputs, lock_output, prepare_dir};
use controller::plot;
use controller::runtime::launch::sibling_binary;
use controller::runtime::report::write_report;
use controller::runtime::signal::{install_shutdown_handler, shutdown_requested};
use controller::runtime::soak::{
    analyse, run_episodes, state_period, ChaosReport, ChaosSettings, SoakFiles, SoakLength,
    SoakLimits, SoakPlan, SoakProcesses, SoakReport,
};
use controller::runtime::Interrupted;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SoakArgs {
    #[command(flatten)]
    opts: ControllerOpts,
    #[command(flatten)]
    plant: super::PlantDisturbanceArgs,
    /// Total plant time in the model's unit (e.g. 3600 s for an hour of the drivetrain): a
    /// whole number of episodes.
    #[arg(long, default_value_t = 600.0, value_name = "T")]
    duration: f64,
    /// Plant time of one episode (one plant-sim run: a new plant, its clock restarts).
    /// Default: 10 s for the drivetrain, 50 control periods for any other model (the CSTR:
    /// 0.25 h, do-mpc's closed loop).
    #[arg(long, value_name = "T")]
    episode: Option<f64>,
    /// Seed of the plants drawn from the configured prior.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Summary JSON; episode outputs go to `<stem>.episodes/` next to it.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// SVG plot: controller RSS over time, and each episode's cost against the in-process loop.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// Deadline misses allowed, as a fraction of plant periods and of controller cycles. The
    /// default 5% is for a shared 2-core VM: 0.15% of the 1 ms plant periods are missed idle,
    /// 1.2% with two CPU-bound jobs beside; a plant that cannot keep its rate misses far more.
    #[arg(long, default_value_t = 0.05, value_name = "FRACTION")]
    max_miss_fraction: f64,
    /// The drivetrain: largest angle error allowed after the settle time of each episode, rad.
    /// Without it, each episode's error may exceed that of the exact in-process loop of the
    /// same rest angle by `--max-deviation` (0.5 rad with plant noise or a mismatch): the loop
    /// itself lags by up to 0.41 rad after 5 s at the ends of the prior's support, and more
    /// under a speed limit.
    #[arg(long, value_name = "RAD")]
    max_angle_error: Option<f64>,
    /// The drivetrain: settle time of an episode (the MPC closes the initial offset first), s
    /// (default 5).
    #[arg(long, value_name = "S")]
    settle: Option<f64>,
    /// Largest deviation from the in-process closed loop of the same plant: the drivetrain's
    /// angle in rad (default 0.05); any other model's states, each as a fraction of its span
    /// in the in-process run (default 0.15: the CSTR's plan reaches the plant 1-2 of the 10
    /// plant steps of a control period after its state, the in-process loop's at once).
    #[arg(long, value_name = "D")]
    max_deviation: Option<f64>,
    /// Any model but the drivetrain: the largest ratio of an episode's setpoint cost
    /// (sum (x - setpoint)^2) to the in-process loop's of the same plant (the CSTR: up to
    /// 1.10 measured, from the same delay).
    #[arg(long, default_value_t = 1.25, value_name = "R")]
    max_cost_ratio: f64,
    /// Largest growth of the controller's RSS after the first episode, KiB.
    #[arg(long, default_value_t = 1024, value_name = "KIB")]
    max_rss_growth_kib: u64,
    /// Keep every episode's plant recording (CSV); by default only the JSON files stay.
    #[arg(long)]
    keep_records: bool,
    /// A chaos soak: faults injected on the schedule of seed S (controller and plant killed
    /// and restarted, frozen 20-1000 ms, a CPU hog on the controller's core, stray processes
    /// on the channel, the recording path made unwritable), each judged from the plant's
    /// recording; `soak.json` gains `chaos` with every fault and a summary per kind.
    #[arg(long, value_name = "S")]
    chaos: Option<u64>,
    /// Chaos faults per minute of wall time (Poisson; with --chaos).
    #[arg(long, default_value_t = 3.0, value_name = "R", requires = "chaos")]
    chaos_rate: f64,
}

/// Episodes of a model other than the drivetrain by default (do-mpc's closed loop of the CSTR).
const MODEL_EPISODE_PERIODS: f64 = 50.0;

/// The drivetrain's flags refused for another model, naming the flag.
fn refuse_drivetrain_flags(a: &SoakArgs, model: &str) -> Result<()> {
    let given = [
        ("--settle", a.settle.is_some()),
        ("--max-angle-error", a.max_angle_error.is_some()),
        ("--angle-noise", a.plant.angle_noise.is_some()),
        ("--speed-noise", a.plant.speed_noise.is_some()),
        ("--torque-noise", a.plant.torque_noise.is_some()),
        ("--process-noise", a.plant.process_noise.is_some()),
    ];
    match given.iter().find(|g| g.1) {
        Some((flag, _)) => Err(super::bad(format!(
            "{flag} is the drivetrain's; the soak of model \"{model}\" judges each episode \
             against the in-process loop of the same plant (--max-deviation, --max-cost-ratio)"
        ))),
        None => Ok(()),
    }
}

fn plan(a: &SoakArgs) -> Result<SoakPlan> {
    let cfg = a.opts.check()?;
    let drivetrain = cfg.model == ModelKind::Drivetrain;
    if !drivetrain {
        refuse_drivetrain_flags(a, cfg.model.name())?;
    }
    let episode = a.episode.unwrap_or(if drivetrain {
        10.0
    } else {
        MODEL_EPISODE_PERIODS * state_period(&cfg)
    });
    let mut plan = SoakPlan::new(
        cfg,
        a.opts.mode,
        SoakLength {
            duration: a.duration,
            episode,
        },
        a.seed,
        SoakLimits {
            max_miss_fraction: a.max_miss_fraction,
            max_angle_error: a.max_angle_error,
            settle: a.settle.unwrap_or(if drivetrain { 5.0 } else { 0.0 }),
            max_deviation: a
                .max_deviation
                .unwrap_or(if drivetrain { 0.05 } else { 0.15 }),
            max_cost_ratio: a.max_cost_ratio,
            max_rss_growth_kib: a.max_rss_growth_kib,
        },
    )?;
    plan.config_path = a.opts.config.clone();
    plan.disturbance = a.plant.disturbance();
    plan.slow_down = a.plant.slow_down;
    plan.rt_priority = a.opts.rt_priority;
    plan.mlockall = a.opts.mlockall;
    let chaos = a
        .chaos
        .map(|seed| ChaosSettings::new(seed, a.chaos_rate))
        .transpose()?;
    plan.with_chaos(chaos)
}

/// Every output can be written (checked, and the episodes folder created, before anything
/// starts).
fn prepare(a: &SoakArgs, files: &SoakFiles) -> Result<()> {
    check_outputs([
        ("--out", Some(a.out.as_path())),
        ("--plot", a.plot.as_deref()),
        ("--out", Some(files.ctrl_json.as_path())),
        ("--out", Some(files.ctrl_csv.as_path())),
    ])?;
    prepare_dir("--out", &files.episodes)?;
    check_outputs([("--out", Some(files.episode(0, "json").as_path()))])?;
    Ok(())
}

pub fn soak(mut a: SoakArgs) -> Result<()> {
    a.opts.default_channel("soak");
    let plan = plan(&a)?;
    let files = SoakFiles::next_to(&a.out);
    plan.check_plant_flags(a.opts.channel(), &files)?;
    prepare(&a, &files)?;
    // This run owns --out (and the files beside it) until it ends.
    let _lock = lock_output("--out", &a.out)?;
    let plant_bin = sibling_binary("plant-sim")?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
    let _ = std::fs::remove_file(&files.ctrl_json);

    let me = std::env::current_exe().context("locating the controller executable")?;
    let extra = ["--record-rows".to_string(), plan.record_rows().to_string()];
    let slowed = a.opts.slowed(plan.slow_down);
    let run_args = |g: usize| {
        let (json, csv) = files.controller_run(g);
        slowed.run_args(&json, &csv, &extra)
    };
    let processes = SoakProcesses {
        channel: a.opts.channel(),
        controller: (&me, &run_args),
        plant: &plant_bin,
    };
    let live = run_episodes(&plan, &processes, &files, &mut |line| say(&line))?;
    say(&format!("soak: checking {} episodes", live.ran));
    let report = analyse(&plan, &files, &live)?;
    write_report(&a.out, &report)?;
    print_summary(&report);
    say(&format!("soak: wrote {}", a.out.display()));
    if let Some(p) = &a.plot {
        plot::soak::soak(p, &report, &live.rss, live.warm_up_s)?;
        say(&format!("soak: wrote {}", p.display()));
    }
    if !a.keep_records {
        for g in 0..live.controller_starts.len() {
            let _ = std::fs::remove_file(files.controller_run(g).1);
        }
        for i in 0..live.ran + usize::from(live.interrupted) {
            let _ = std::fs::remove_file(files.episode(i, "csv"));
        }
    }
    if !report.passed {
        bail!("soak: checks failed (see {})", a.out.display());
    }
    // Also a Ctrl-C while the episodes were being checked (the checks finish first).
    if live.interrupted || shutdown_requested() {
        return Err(Interrupted(format!(
            "soak interrupted after {} complete episodes; they passed every check (see {})",
            live.ran,
            a.out.display()
        ))
        .into());
    }
    Ok(())
}

fn print_summary(r: &SoakReport) {
    say(&format!(
        "soak: {} episodes, {} {} plant time in {:.0} s; states {} published, {} answered, {} \
         missed; commands {} applied, {} lost; plant overruns {} of {} steps; late plans {}; \
         watchdog events {}; cycle max {} us; round trip max {:.0} us",
        r.episodes,
        r.duration_s,
        r.time_unit,
        r.wall_s,
        r.totals.states_published,
        r.totals.states_answered,
        r.totals.states_missed,
        r.totals.commands_applied,
        r.totals.commands_lost,
        r.totals.plant_overruns,
        r.totals.plant_steps,
        r.totals.plans_late,
        r.totals.watchdog_events,
        r.cycle_us.max,
        r.round_trip_max_us,
    ));
    if let Some(m) = &r.rss {
        say(&format!(
            "soak: controller RSS {} KiB after the warm-up, {} KiB at the end, growth {} KiB",
            m.after_warm_up_kib, m.end_kib, m.growth_kib
        ));
    }
    if let Some(c) = &r.chaos {
        print_chaos(c);
    }
    for c in &r.checks {
        say(&format!(
            "soak: [{}] {:<34} {:>12.6} (limit {}) {}",
            if c.passed { "pass" } else { "FAIL" },
            c.name,
            c.value,
            c.limit,
            c.detail
        ));
    }
}

fn print_chaos(c: &ChaosReport) {
    say(&format!(
        "soak: chaos seed {}, {} faults ({} a minute asked)",
        c.seed,
        c.faults.len(),
        c.rate_per_min
    ));
    say(&format!(
        "soak: {:<22} {:>8} {:>8} {:>9} {:>13} {:>13} {:>11} {:>13}",
        "fault",
        "injected",
        "detected",
        "recovered",
        "recovery p50",
        "recovery max",
        "states lost",
        "commands lost"
    ));
    for k in c.kinds.iter().filter(|k| k.injected > 0) {
        say(&format!(
            "soak: {:<22} {:>8} {:>8} {:>9} {:>10.1} ms {:>10.1} ms {:>11} {:>13}",
            k.kind.name(),
            k.injected,
            k.detected,
            k.recovered,
            k.recovery_ms.p50,
            k.recovery_ms.max,
            k.states_lost,
            k.commands_lost
        ));
    }
    for f in c.faults.iter().filter(|f| !(f.detected && f.recovered)) {
        say(&format!(
            "soak: {} at {:.1} s (episode {}): {}",
            f.kind.name(),
            f.at_s,
            f.episode,
            f.how
        ));
    }
}
