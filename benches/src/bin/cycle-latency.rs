//! Percentiles of one controller cycle at the real-time default (state in -> command out), in
//! process, without IPC: what `cargo bench --bench controller_cycle` measures, with the tail
//! that criterion does not report. `cycle-latency --help` for the options.

use benches::{closed_loop_states, Replay};
use clap::Parser;
use controller::config::Config;
use controller::mpc::Mode;
use controller::runtime::clock::monotonic_ns;
use controller::runtime::stats::LatencyHistogram;
use controller::runtime::{ControllerCycle, CycleSettings, MpcPlanner};
use std::f64::consts::FRAC_PI_2;

// The command line of cycle-latency (its help text is the `about` below).
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Percentiles of one controller cycle at the real-time default (state in -> command \
             out), in process along a recorded closed loop: p50 / p99 / p99.9 / max per mode and \
             QP solver, as a table or JSON on stdout",
    after_help = "Exit codes: 0 success, 2 bad input (a flag or config key), 1 other failure."
)]
struct Args {
    /// Cycles to time per configuration (after 200 warm-up cycles).
    #[arg(long, default_value_t = 20_000)]
    cycles: u64,
    /// TOML configuration; default: the real-time default of `[mpc]`.
    #[arg(long, value_name = "F")]
    config: Option<std::path::PathBuf>,
    /// Print one JSON object per configuration instead of a table.
    #[arg(long)]
    json: bool,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("cycle-latency: error: {e:#}");
        std::process::exit(controller::runtime::exit_code(&e));
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    if args.cycles == 0 {
        return Err(controller::runtime::BadInput("--cycles must be at least 1".into()).into());
    }
    let base = Config::load(args.config.as_deref())?;
    if !args.json {
        println!("controller cycle, {} cycles each (us)", args.cycles);
        println!(
            "{:<10} {:<9} {:>8} {:>8} {:>8} {:>8}",
            "mode", "qp", "p50", "p99", "p99.9", "max"
        );
    }
    for qp in ["clarabel", "box"] {
        for mode in [Mode::Robust, Mode::Nominal] {
            let mut cfg = base.clone();
            cfg.mpc.qp = qp.into();
            let p = time_cycles(&cfg, mode, args.cycles)?;
            if args.json {
                println!(
                    "{}",
                    serde_json::json!({"mode": mode.name(), "qp": qp, "cycle_us": p})
                );
            } else {
                println!(
                    "{:<10} {:<9} {:>8.1} {:>8.1} {:>8.1} {:>8.1}",
                    mode.name(),
                    qp,
                    p.p50,
                    p.p99,
                    p.p999,
                    p.max
                );
            }
        }
    }
    Ok(())
}

fn time_cycles(
    cfg: &Config,
    mode: Mode,
    cycles: u64,
) -> anyhow::Result<controller::runtime::stats::Percentiles> {
    let mut replay = Replay::new(closed_loop_states(cfg, FRAC_PI_2, 10.0));
    let settings = CycleSettings {
        budget_ns: u64::MAX,
        max_state_age_ns: u64::MAX,
        run_id: 1,
    };
    let mut cycle = ControllerCycle::new(MpcPlanner::from_config(cfg, mode)?, settings);
    let mut hist = LatencyHistogram::new();
    for i in 0..cycles + 200 {
        let t0 = monotonic_ns();
        let s = replay.next_state(t0);
        let ok = cycle.on_state(&s, t0).is_ok();
        let dt = monotonic_ns() - t0;
        anyhow::ensure!(ok, "cycle {i} produced no command");
        if i >= 200 {
            hist.record_ns(dt);
        }
    }
    Ok(hist.percentiles())
}
