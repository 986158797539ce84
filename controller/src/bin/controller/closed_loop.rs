//! `controller closed-loop`: the configured controller against an in-process plant of the
//! configured model (any model), with true parameters set by name; writes the trajectories.

use anyhow::{Context, Result};
use clap::Args;
use controller::config::Config;
use controller::mpc::{model_closed_loop, Mode, ModelLoopResult};
use controller::output::check_outputs;
use controller::runtime::plant_loop::parse_assignment;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ClosedLoopArgs {
    /// TOML configuration (its `[plant] model`); default: the paper's drivetrain.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Planning mode (robust or nominal).
    #[arg(long, value_enum, default_value_t = Mode::Robust)]
    mode: Mode,
    /// A true plant parameter, `NAME=VALUE` (repeatable); the others are the configured ones.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Control periods to run (one per MPC interval of the horizon).
    #[arg(long, default_value_t = 50, value_name = "N")]
    steps: usize,
    /// RK4 steps of the plant per control period.
    #[arg(long, default_value_t = 50, value_name = "N")]
    plant_substeps: usize,
    /// The trajectories and solve times as JSON.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// `NAME=VALUE` pairs, each value finite (plant-sim's `--set` parser).
fn parse_set(specs: &[String]) -> Result<Vec<(String, f64)>> {
    specs
        .iter()
        .map(|s| parse_assignment("--set", s).map(|(name, v)| (name.to_string(), v)))
        .collect()
}

pub fn closed_loop(a: ClosedLoopArgs) -> Result<()> {
    let cfg = Config::load(a.config.as_deref())?;
    let set = parse_set(&a.set)?;
    if a.steps == 0 || a.plant_substeps == 0 {
        return Err(super::bad(
            "--steps and --plant-substeps must be at least 1",
        ));
    }
    if a.mode == Mode::Adaptive {
        return Err(super::bad("--mode: closed-loop runs robust or nominal"));
    }
    check_outputs([("--out", Some(a.out.as_path()))])?;
    let (steps, sub) = (a.steps, a.plant_substeps);
    let run: ModelLoopResult = controller::with_model!(
        cfg.model,
        model_closed_loop,
        (&cfg, a.mode, &set, steps, sub)
    )?;
    let mut solve = run.solve_ms.clone();
    solve.sort_by(f64::total_cmp);
    let doc = serde_json::json!({
        "model": cfg.model.name(),
        "mode": a.mode.name(),
        "states": cfg.model.state_names(),
        "inputs": cfg.model.inputs().iter().map(|q| q.name).collect::<Vec<_>>(),
        "set": set.iter().map(|(n, v)| (n.clone(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
        "solve_ms_p50": solve[solve.len() / 2],
        "solve_ms_max": solve[solve.len() - 1],
        "run": run,
    });
    let text = serde_json::to_string_pretty(&doc)?;
    std::fs::write(&a.out, text).with_context(|| format!("cannot write {}", a.out.display()))?;
    let last = run.x.last().map(|x| format!("{x:.4?}")).unwrap_or_default();
    println!(
        "{} {}: {} steps, solve p50 {:.3} ms, max {:.3} ms, failed {}, softened {}; final state {last}; wrote {}",
        cfg.model.name(),
        a.mode.name(),
        steps,
        solve[solve.len() / 2],
        solve[solve.len() - 1],
        run.failed_cycles,
        run.softened_cycles,
        a.out.display()
    );
    Ok(())
}
