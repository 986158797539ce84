//! `controller soak`: one `controller run` serves a sequence of `plant-sim` runs (episodes),
//! each with a rest angle drawn from the prior and the reference restarting at t = 0, for as
//! long as asked. Afterwards the recordings are checked (see `controller::runtime::soak`) and
//! every episode is compared with the exact in-process closed loop of the same rest angle.

use super::launch::{
    count, ensure_channel_free, num, read_json, rss_kib, sibling_binary, side_path,
    start_controller, PlantRun,
};
use super::{bad, positive, ControllerOpts};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use controller::config::Config;
use controller::mpc::campaign::{draw_rest_angles, ROTATION_THRESHOLD};
use controller::mpc::{closed_loop, ClosedLoopSpec};
use controller::output::{check_outputs, prepare_dir};
use controller::plot::{self, PlotError};
use controller::progress::Progress;
use controller::runtime::ports::{create_node, latest_value_service};
use controller::runtime::record::read_csv;
use controller::runtime::reference::ramp;
use controller::runtime::signal::{install_shutdown_handler, shutdown_requested};
use controller::runtime::soak::{
    account_states, controller_runs, held_command_regressions, max_error_after, rss_figures, Check,
    ControllerRun, RssFigures, SeqAccount,
};
use controller::runtime::tracking::tracking;
use controller::runtime::Interrupted;
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;
use shm_types::{PlantState, ServiceNames};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The plant's integration and publication rates (plant-sim's defaults, which the soak uses).
const PLANT_HZ: f64 = 1000.0;
const PUBLISH_HZ: f64 = 100.0;

#[derive(Args, Debug)]
pub struct SoakArgs {
    #[command(flatten)]
    opts: ControllerOpts,
    #[command(flatten)]
    plant: super::launch::PlantDisturbance,
    /// Total plant time, seconds (e.g. 3600 for an hour): a whole number of episodes.
    #[arg(long, default_value_t = 600.0, value_name = "S")]
    duration: f64,
    /// Plant time of one episode (one plant-sim run: a new rest angle, the reference restarts).
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    episode: f64,
    /// Seed of the rest angles drawn from the configured prior.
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
    #[arg(long, default_value_t = 0.05, value_name = "F")]
    max_miss_fraction: f64,
    /// Largest angle error allowed after the settle time of each episode, rad. The exact
    /// in-process loop lags by up to 0.41 rad after 5 s at the ends of the prior's support.
    #[arg(long, default_value_t = 0.5, value_name = "RAD")]
    max_angle_error: f64,
    /// Settle time of an episode (the MPC closes the initial offset first), s.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    settle: f64,
    /// Largest angle deviation from the in-process closed loop of the same rest angle, rad.
    #[arg(long, default_value_t = 0.05, value_name = "RAD")]
    max_deviation: f64,
    /// Largest growth of the controller's RSS after the first episode, KiB.
    #[arg(long, default_value_t = 1024, value_name = "KIB")]
    max_rss_growth_kib: u64,
    /// Keep every episode's plant recording (CSV); by default only the JSON files stay.
    #[arg(long)]
    keep_records: bool,
}

/// One episode's figures.
#[derive(Serialize)]
struct Episode {
    rest_angle: f64,
    run_id: u32,
    cost: f64,
    cost_in_process: f64,
    rms_angle: f64,
    max_error_after_settle: f64,
    deviation_from_in_process: f64,
    final_angle: f64,
    states: SeqAccount,
    commands_applied: u64,
    commands_rejected: u64,
    held_command_regressions: u64,
    late_commands: u64,
    overruns: u64,
    steps: u64,
    watchdog_events: u64,
    round_trip_max_us: f64,
}

#[derive(Serialize)]
struct Totals {
    states_published: u64,
    states_answered: u64,
    states_missed: u64,
    states_unaccounted: u64,
    commands_applied: u64,
    commands_lost: u64,
    plant_steps: u64,
    plant_overruns: u64,
    plans_late: u64,
    watchdog_events: u64,
    plant_restarts_seen: u64,
}

#[derive(Serialize)]
struct SoakReport {
    duration_s: f64,
    wall_s: f64,
    episodes: usize,
    mode: &'static str,
    seed: u64,
    interrupted: bool,
    passed: bool,
    checks: Vec<Check>,
    totals: Totals,
    cycle_us: serde_json::Value,
    round_trip_max_us: f64,
    rss: Option<RssFigures>,
    worst_episode: Option<usize>,
    episode: Vec<Episode>,
}

/// Validated settings.
struct Plan {
    cfg: Config,
    angles: Vec<f64>,
}

fn check(a: &SoakArgs) -> Result<Plan> {
    let cfg = a.opts.check()?;
    positive("--duration", a.duration)?;
    positive("--episode", a.episode)?;
    positive("--max-angle-error", a.max_angle_error)?;
    positive("--max-deviation", a.max_deviation)?;
    if !(a.max_miss_fraction.is_finite() && (0.0..=1.0).contains(&a.max_miss_fraction)) {
        return Err(bad(format!(
            "--max-miss-fraction must lie in [0, 1], got {}",
            a.max_miss_fraction
        )));
    }
    if !(a.settle.is_finite() && a.settle >= 0.0 && a.settle < a.episode) {
        return Err(bad(format!(
            "--settle must lie in [0, --episode = {}), got {}",
            a.episode, a.settle
        )));
    }
    if a.episode * PLANT_HZ < 1.0 || (a.episode * PUBLISH_HZ).fract().abs() > 1e-9 {
        return Err(bad(format!(
            "--episode must be a whole number of 10 ms state periods, got {}",
            a.episode
        )));
    }
    let episodes = (a.duration / a.episode).round();
    if episodes < 1.0 || (episodes * a.episode - a.duration).abs() > 1e-9 * a.duration {
        return Err(bad(format!(
            "--duration {} s is not a whole number of --episode {} s episodes (the soak runs \
             whole episodes): give a multiple of --episode, or --episode {} (and a --settle \
             below it) for one episode",
            a.duration, a.episode, a.duration
        )));
    }
    let n = episodes as usize;
    if n > 1_000_000 {
        return Err(bad(format!(
            "--duration / --episode gives {n} episodes; at most 1000000"
        )));
    }
    let angles = if cfg.uncertain.iter().any(|u| u.parameter == "rest_angle") {
        draw_rest_angles(&cfg, n, a.seed)?
    } else {
        vec![cfg.plant.rest_angle; n]
    };
    Ok(Plan { cfg, angles })
}

/// What the live part of the soak leaves behind.
struct Live {
    ran: usize,
    rss: Vec<(f64, u64)>,
    warm_up_s: f64,
    wall_s: f64,
    interrupted: bool,
}

/// The soak's files next to its `--out`.
struct SoakFiles {
    episodes: PathBuf,
    ctrl_json: PathBuf,
    ctrl_csv: PathBuf,
}

impl SoakFiles {
    fn next_to(out: &Path) -> Self {
        Self {
            episodes: side_path(out, "episodes"),
            ctrl_json: side_path(out, "controller.json"),
            ctrl_csv: side_path(out, "controller.csv"),
        }
    }

    /// Every output can be written (checked, and the episodes folder created, before anything
    /// starts).
    fn prepare(&self, a: &SoakArgs) -> Result<()> {
        check_outputs([
            ("--out", Some(a.out.as_path())),
            ("--plot", a.plot.as_deref()),
            ("--out", Some(self.ctrl_json.as_path())),
            ("--out", Some(self.ctrl_csv.as_path())),
        ])?;
        prepare_dir("--out", &self.episodes)?;
        check_outputs([(
            "--out",
            Some(episode_path(&self.episodes, 0, "json").as_path()),
        )])?;
        Ok(())
    }
}

pub fn soak(mut a: SoakArgs) -> Result<()> {
    a.opts.default_channel("soak");
    let plan = check(&a)?;
    let files = SoakFiles::next_to(&a.out);
    files.prepare(&a)?;
    let plant_bin = sibling_binary("plant-sim")?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
    let _ = std::fs::remove_file(&files.ctrl_json);

    let live = run_episodes(&a, &plan, &plant_bin, &files)?;
    println!("soak: checking {} episodes", live.ran);
    let report = analyse(&a, &plan, &files, &live)?;
    std::fs::write(&a.out, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", a.out.display()))?;
    print_summary(&report);
    println!("soak: wrote {}", a.out.display());
    if let Some(p) = &a.plot {
        plot_soak(p, &report, &live.rss, live.warm_up_s)?;
        println!("soak: wrote {}", p.display());
    }
    if !a.keep_records {
        let _ = std::fs::remove_file(&files.ctrl_csv);
        for i in 0..live.ran + usize::from(live.interrupted) {
            let _ = std::fs::remove_file(episode_path(&files.episodes, i, "csv"));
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

fn episode_path(dir: &Path, i: usize, ext: &str) -> PathBuf {
    dir.join(format!("episode{:05}.{ext}", i + 1))
}

/// Starts the controller, then the episodes one after the other, sampling the controller's
/// RSS every 250 ms, until all ran or SIGINT/SIGTERM (to the soak, or to its whole process
/// group as a terminal's Ctrl-C sends, which reaches the children too). The episode an
/// interruption cuts short is left out.
fn run_episodes(a: &SoakArgs, plan: &Plan, plant_bin: &Path, files: &SoakFiles) -> Result<Live> {
    let names = ServiceNames::new(a.opts.channel()).map_err(|e| bad(e.to_string()))?;
    let node = create_node("soak")?;
    ensure_channel_free(&node, &names)?;
    let state_service = latest_value_service::<PlantState>(&node, &names.state)?;
    let rows = (a.episode * PUBLISH_HZ) as usize * plan.angles.len() + 1024;
    let extra = ["--record-rows".to_string(), rows.to_string()];
    let (ctrl_json, ctrl_csv) = (&files.ctrl_json, &files.ctrl_csv);
    let mut ctrl = start_controller(&state_service, &a.opts, ctrl_json, ctrl_csv, &extra)?;
    let n = plan.angles.len();
    println!(
        "soak: {} mode, {n} episodes of {} s on channel {:?} (controller pid {})",
        a.opts.mode.name(),
        a.episode,
        a.opts.channel(),
        ctrl.pid()
    );
    let t0 = Instant::now();
    let mut rss = Vec::new();
    let mut warm_up_s = f64::NAN;
    let mut ran = 0;
    let mut interrupted = false;
    for (i, &angle) in plan.angles.iter().enumerate() {
        let dir = &files.episodes;
        let (out, record) = (episode_path(dir, i, "json"), episode_path(dir, i, "csv"));
        let mut plant = PlantRun {
            channel: a.opts.channel(),
            config: a.opts.config.as_deref(),
            duration: a.episode,
            rest_angle: Some(angle),
            seed: None,
            out: &out,
            record: &record,
            rt_priority: a.opts.rt_priority,
            mlockall: a.opts.mlockall,
            disturbance: &a.plant,
        }
        .start(plant_bin)?;
        let status = loop {
            if shutdown_requested() {
                interrupted = true;
                break plant.stop(Duration::from_secs(10))?;
            }
            if let Some(s) = plant.try_wait()? {
                break s;
            }
            if let Some(s) = ctrl.try_wait()? {
                if shutdown_requested() {
                    // The group's SIGINT reached it first: the branch above stops the plant.
                    continue;
                }
                plant.stop(Duration::from_secs(10))?;
                bail!("controller run exited during the soak ({s})");
            }
            if let Some(k) = rss_kib(ctrl.pid()) {
                rss.push((t0.elapsed().as_secs_f64(), k));
            }
            std::thread::sleep(Duration::from_millis(250));
        };
        // A plant that the group's SIGINT stopped exits 0 before the soak looks at its flag.
        interrupted |= shutdown_requested();
        if interrupted {
            println!("soak: interrupted during episode {}; it is left out", i + 1);
            break;
        }
        if !status.success() {
            bail!("plant-sim failed in episode {} ({status})", i + 1);
        }
        ran += 1;
        if i == 0 || n == 1 {
            warm_up_s = t0.elapsed().as_secs_f64() * if n == 1 { 0.5 } else { 1.0 };
        }
        print_episode_line(i, n, angle, &out, &rss, t0.elapsed().as_secs_f64());
    }
    let cs = ctrl.stop(Duration::from_secs(30))?;
    if !cs.success() {
        bail!("controller run failed ({cs})");
    }
    drop((state_service, node));
    Ok(Live {
        ran,
        rss,
        warm_up_s,
        wall_s: t0.elapsed().as_secs_f64(),
        interrupted,
    })
}

fn print_episode_line(i: usize, n: usize, angle: f64, out: &Path, rss: &[(f64, u64)], wall: f64) {
    let j = read_json(out).unwrap_or_default();
    println!(
        "soak: episode {:>5}/{n}  wall {:7.1} s  rest angle {angle:.3}  final angle {:6.2}  \
         commands {}/{}  overruns {}  watchdog {}  controller RSS {} KiB",
        i + 1,
        wall,
        num(&j, &["final_angle"]),
        count(&j, &["commands_received"]),
        count(&j, &["states_published"]),
        count(&j, &["overruns"]),
        count(&j, &["watchdog_events"]),
        rss.last().map_or(0, |r| r.1),
    );
}

/// The controller's recording split by plant run.
fn controller_runs_of(ctrl_csv: &Path) -> Result<HashMap<u32, ControllerRun>> {
    let (header, rows) =
        read_csv(ctrl_csv).with_context(|| format!("reading {}", ctrl_csv.display()))?;
    controller_runs(&header, &rows).map_err(|e| anyhow!("{}: {e}", ctrl_csv.display()))
}

/// The controller's figures over the plant runs of the complete episodes (an interrupted
/// episode's cycles, misses and allocations left out).
struct ControllerFigures {
    cycles: u64,
    missed: u64,
    late: u64,
    cycle_allocations_max: f64,
    publish_over_one: u64,
}

impl ControllerFigures {
    fn of<'a>(runs: impl Iterator<Item = &'a ControllerRun>) -> Self {
        let mut f = Self {
            cycles: 0,
            missed: 0,
            late: 0,
            cycle_allocations_max: 0.0,
            publish_over_one: 0,
        };
        for r in runs {
            f.cycles += r.cycles();
            f.missed += r.missed;
            f.late += r.late;
            f.cycle_allocations_max = if r.cycle_allocations_max.is_nan() {
                f64::NAN
            } else {
                f.cycle_allocations_max.max(r.cycle_allocations_max)
            };
            f.publish_over_one += r.publish_over_one;
        }
        f
    }
}

fn analyse(a: &SoakArgs, plan: &Plan, files: &SoakFiles, live: &Live) -> Result<SoakReport> {
    let cj = read_json(&files.ctrl_json)?;
    let runs = controller_runs_of(&files.ctrl_csv)?;
    let progress = Progress::new(live.ran as u64, "soak: in-process reference", "episodes");
    let mode = a.opts.mode.planning();
    let episodes: Vec<Episode> = (0..live.ran)
        .into_par_iter()
        .map(|i| {
            let e = episode(a, plan, &files.episodes, i, &runs, mode);
            progress.inc();
            e
        })
        .collect::<Result<_>>()?;
    progress.finish();
    let ctrl = ControllerFigures::of(episodes.iter().filter_map(|e| runs.get(&e.run_id)));

    let sum = |f: &dyn Fn(&Episode) -> u64| episodes.iter().map(f).sum::<u64>();
    let totals = Totals {
        states_published: sum(&|e| e.states.published),
        states_answered: sum(&|e| e.states.answered),
        states_missed: sum(&|e| e.states.gaps),
        states_unaccounted: sum(&|e| e.states.tail_unaccounted + e.states.not_increasing),
        commands_applied: sum(&|e| e.commands_applied),
        commands_lost: sum(&|e| e.states.published.saturating_sub(e.commands_applied)),
        plant_steps: sum(&|e| e.steps),
        plant_overruns: sum(&|e| e.overruns),
        plans_late: ctrl.late,
        watchdog_events: sum(&|e| e.watchdog_events),
        plant_restarts_seen: count(&cj, &["counters", "plant_restarts"]),
    };
    let rss = rss_figures(&live.rss, live.warm_up_s);
    let checks = checks(a, &plan.cfg, &episodes, &totals, &ctrl, rss.as_ref(), live);
    let worst = episodes
        .iter()
        .enumerate()
        .max_by(|x, y| {
            x.1.max_error_after_settle
                .total_cmp(&y.1.max_error_after_settle)
        })
        .map(|(i, _)| i + 1);
    Ok(SoakReport {
        duration_s: episodes.len() as f64 * a.episode,
        wall_s: live.wall_s,
        episodes: episodes.len(),
        mode: a.opts.mode.name(),
        seed: a.seed,
        interrupted: live.interrupted,
        passed: checks.iter().all(|c| c.passed),
        checks,
        totals,
        cycle_us: cj["cycle_us"].clone(),
        round_trip_max_us: episodes
            .iter()
            .map(|e| e.round_trip_max_us)
            .fold(0.0, f64::max),
        rss,
        worst_episode: worst,
        episode: episodes,
    })
}

/// One episode from its recordings, with the in-process closed loop of the same rest angle.
fn episode(
    a: &SoakArgs,
    plan: &Plan,
    dir: &Path,
    i: usize,
    runs: &HashMap<u32, ControllerRun>,
    mode: controller::mpc::Mode,
) -> Result<Episode> {
    let pj = read_json(&episode_path(dir, i, "json"))?;
    let csv = episode_path(dir, i, "csv");
    let (_, rows) = read_csv(&csv).with_context(|| format!("reading {}", csv.display()))?;
    let run_id = count(&pj, &["run_id"]) as u32;
    let published = count(&pj, &["states_published"]);
    let answered = runs.get(&run_id).map(|r| r.answered.as_slice());
    let states = account_states(answered.into_iter().flatten().copied(), published);
    let samples: Vec<(f64, f64, f64)> = rows.iter().map(|r| (r[0], r[1], r[2])).collect();
    let track = tracking(&samples);
    let reference = closed_loop(
        &plan.cfg,
        mode,
        ClosedLoopSpec {
            duration: a.episode,
            plant_hz: PLANT_HZ,
            control_hz: PUBLISH_HZ,
            rest_angle: plan.angles[i],
        },
    )?;
    // Both loops sample at the state period: compare at equal times.
    let deviation = samples
        .iter()
        .filter_map(|&(t, angle, _)| {
            let k = (t * PUBLISH_HZ).round() as usize;
            reference.samples.get(k).map(|s| (s[1] - angle).abs())
        })
        .fold(0.0, f64::max);
    Ok(Episode {
        rest_angle: plan.angles[i],
        run_id,
        cost: track.cost,
        cost_in_process: reference.cost,
        rms_angle: track.rms_angle,
        max_error_after_settle: max_error_after(
            samples.iter().map(|s| (s.0, s.1)),
            a.settle,
            |t| ramp(t).angle,
        ),
        deviation_from_in_process: deviation,
        final_angle: num(&pj, &["final_angle"]),
        states,
        commands_applied: count(&pj, &["commands_received"]),
        commands_rejected: count(&pj, &["commands_rejected"]),
        held_command_regressions: held_command_regressions(rows.iter().map(|r| r[5] as u64)),
        late_commands: count(&pj, &["late_commands"]),
        overruns: count(&pj, &["overruns"]),
        steps: count(&pj, &["steps"]),
        watchdog_events: count(&pj, &["watchdog_events"]),
        round_trip_max_us: num(&pj, &["round_trip_us", "max"]),
    })
}

/// Allocations one cycle may make upstream (see the README): Clarabel's timer map once per QP
/// solve (the box QP none).
fn upstream_allocations_per_cycle(cfg: &Config) -> u64 {
    u64::from(cfg.mpc.qp != "box") * cfg.mpc.iterations as u64
}

/// The twelve checks over the complete episodes. The controller's own figures (missed states,
/// late plans, allocations) are those of the complete episodes' plant runs, from its per-cycle
/// recording, so that an interrupted episode can fail none of them.
fn checks(
    a: &SoakArgs,
    cfg: &Config,
    episodes: &[Episode],
    t: &Totals,
    ctrl: &ControllerFigures,
    rss: Option<&RssFigures>,
    live: &Live,
) -> Vec<Check> {
    let max_of = |f: &dyn Fn(&Episode) -> f64| episodes.iter().map(f).fold(0.0, f64::max);
    let counted_missed = ctrl.missed;
    let cycles = ctrl.cycles.max(1);
    let regressions: u64 = episodes.iter().map(|e| e.held_command_regressions).sum();
    let rejected: u64 = episodes.iter().map(|e| e.commands_rejected).sum();
    let not_rotated = episodes
        .iter()
        .filter(|e| e.final_angle.is_nan() || e.final_angle <= ROTATION_THRESHOLD)
        .count();
    vec![
        Check::at_most(
            "every_state_answered_or_counted",
            t.states_unaccounted as f64,
            0.0,
            "states neither answered nor counted as missed (after the last answer of a plant \
             run, or answered twice / out of order)",
        ),
        Check::at_most(
            "missed_count_matches",
            (counted_missed as f64 - t.states_missed as f64).abs(),
            0.0,
            format!(
                "the controller's own missed count ({counted_missed}) against the gaps in its \
                 answers ({})",
                t.states_missed
            ),
        ),
        Check::at_most(
            "no_out_of_order_command_applied",
            regressions as f64,
            0.0,
            "times the plant's held command went back to an older one",
        ),
        Check::at_most(
            "no_command_rejected",
            rejected as f64,
            0.0,
            "commands the plant rejected (invalid or not newer)",
        ),
        Check::at_most(
            "plant_deadline_misses",
            t.plant_overruns as f64 / t.plant_steps.max(1) as f64,
            a.max_miss_fraction,
            format!(
                "skipped plant periods / periods ({} of {})",
                t.plant_overruns, t.plant_steps
            ),
        ),
        Check::at_most(
            "controller_deadline_misses",
            t.plans_late as f64 / cycles as f64,
            a.max_miss_fraction,
            format!("plans over budget / cycles ({} of {cycles})", t.plans_late),
        ),
        Check::at_most(
            "tracking_error_after_settle",
            max_of(&|e| e.max_error_after_settle),
            a.max_angle_error,
            format!(
                "largest |angle - r1| after {} s in any episode, rad",
                a.settle
            ),
        ),
        Check::at_most(
            "every_episode_rotates",
            not_rotated as f64,
            0.0,
            "episodes whose final angle stays below 2 pi",
        ),
        if a.plant.args().is_empty() {
            Check::at_most(
                "matches_in_process_loop",
                max_of(&|e| e.deviation_from_in_process),
                a.max_deviation,
                "largest angle gap to the exact in-process closed loop of the same rest angle, \
                 rad",
            )
        } else {
            Check {
                name: "matches_in_process_loop",
                passed: true,
                value: max_of(&|e| e.deviation_from_in_process),
                limit: f64::INFINITY,
                detail: "not checked: the plant has noise or a mismatch that the in-process \
                         loop does not"
                    .into(),
            }
        },
        Check::at_most(
            "no_allocation_in_cycle",
            ctrl.cycle_allocations_max,
            upstream_allocations_per_cycle(cfg) as f64,
            format!(
                "most heap allocations in one cycle (state checks, planner, command) of the \
                 controller process, counting allocator, over {} cycles; the limit is \
                 Clarabel's one per QP solve",
                ctrl.cycles
            ),
        ),
        Check::at_most(
            "publish_allocations",
            ctrl.publish_over_one as f64,
            2.0 * episodes.len() as f64,
            "publications that allocated more than iceoryx2's one loan per sample; allowed: \
             two per plant run (iceoryx2 updates its connections when a plant connects and \
             when it leaves)",
        ),
        match (rss, live.interrupted) {
            (None, true) => Check {
                name: "rss_flat_after_warm_up",
                passed: true,
                value: f64::NAN,
                limit: a.max_rss_growth_kib as f64,
                detail: "not judged: interrupted before a sample after the first episode".into(),
            },
            _ => Check::at_most(
                "rss_flat_after_warm_up",
                rss.map_or(f64::NAN, |r| r.growth_kib as f64),
                a.max_rss_growth_kib as f64,
                "growth of the controller's resident memory after the first episode, KiB",
            ),
        },
    ]
}

fn print_summary(r: &SoakReport) {
    println!(
        "soak: {} episodes, {:.0} s plant time in {:.0} s; states {} published, {} answered, {} \
         missed; commands {} applied, {} lost; plant overruns {} of {} steps; late plans {}; \
         watchdog events {}; cycle max {} us; round trip max {:.0} us",
        r.episodes,
        r.duration_s,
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
        r.cycle_us["max"],
        r.round_trip_max_us,
    );
    if let Some(m) = &r.rss {
        println!(
            "soak: controller RSS {} KiB after the warm-up, {} KiB at the end, growth {} KiB",
            m.after_warm_up_kib, m.end_kib, m.growth_kib
        );
    }
    for c in &r.checks {
        println!(
            "soak: [{}] {:<34} {:>12.6} (limit {}) {}",
            if c.passed { "pass" } else { "FAIL" },
            c.name,
            c.value,
            c.limit,
            c.detail
        );
    }
}

fn plot_soak(
    path: &Path,
    r: &SoakReport,
    rss: &[(f64, u64)],
    warm_up: f64,
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (1000, 800)).into_drawing_area();
    plot::drawing(path, || draw_soak(&root, r, rss, warm_up))
}

fn draw_soak(
    root: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    r: &SoakReport,
    rss: &[(f64, u64)],
    warm_up: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    root.fill(&WHITE)?;
    let panels = root.split_evenly((2, 1));
    let t_end = rss.last().map_or(1.0, |s| s.0).max(1.0);
    let (lo, hi) = rss
        .iter()
        .fold((u64::MAX, 0), |(l, h), s| (l.min(s.1), h.max(s.1)));
    let (lo, hi) = if lo > hi {
        (0.0, 1.0)
    } else {
        (lo as f64, hi as f64)
    };
    let pad = ((hi - lo) * 0.1).max(64.0);
    let mut c = ChartBuilder::on(&panels[0])
        .caption(
            format!("controller RSS over the soak (warm-up ends at {warm_up:.0} s)"),
            ("sans-serif", 16),
        )
        .margin(plot::MARGIN)
        .margin_right(plot::MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
    c.configure_mesh()
        .x_desc("wall time [s]")
        .y_desc("RSS [KiB]")
        .x_label_formatter(&plot::tick)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    c.draw_series(LineSeries::new(
        rss.iter().map(|s| (s.0, s.1 as f64)),
        BLUE.stroke_width(2),
    ))?;

    let n = r.episode.len().max(1) as f64;
    let cmax = r
        .episode
        .iter()
        .map(|x| x.cost.max(x.cost_in_process))
        .fold(0.0, f64::max)
        .max(1e-3);
    let mut c = ChartBuilder::on(&panels[1])
        .caption(
            "tracking cost per episode: two processes (dots) vs in-process loop (line)",
            ("sans-serif", 16),
        )
        .margin(plot::MARGIN)
        .margin_right(plot::MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..n + 1.0, 0.0..cmax * 1.1)?;
    c.configure_mesh()
        .x_desc("episode")
        .y_desc("cost")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&plot::tick)
        .draw()?;
    c.draw_series(LineSeries::new(
        r.episode
            .iter()
            .enumerate()
            .map(|(i, x)| (i as f64 + 1.0, x.cost_in_process)),
        RED.stroke_width(1),
    ))?;
    c.draw_series(
        r.episode
            .iter()
            .enumerate()
            .map(|(i, x)| Circle::new((i as f64 + 1.0, x.cost), 3, BLUE.filled())),
    )?;
    root.present()?;
    Ok(())
}
