//! The demo's figure for any model other than the drivetrain, from its recordings; the
//! figure itself is [`controller::plot::demo::model_run`]. The drivetrain keeps its own figure
//! (`demo.rs`).

use anyhow::{Context, Result};
use controller::config::Config;
use controller::runtime::demo::{DemoFiles, DemoReport};
use controller::runtime::plant_loop::PlantRecord;
use controller::runtime::record::read_records;
use controller::runtime::serve::CycleRecord;
use std::path::Path;

/// The figure of a demo of a model other than the drivetrain, from its recordings.
pub fn plot_model_run(
    path: &Path,
    cfg: &Config,
    files: &DemoFiles,
    report: &DemoReport,
) -> Result<()> {
    let plant: Vec<PlantRecord> = read_records(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    let cycles: Vec<CycleRecord> = read_records(&files.ctrl_csv)
        .with_context(|| format!("reading {}", files.ctrl_csv.display()))?;
    let round_trips = controller::runtime::round_trip::join(&plant, &cycles, None);
    controller::plot::demo::model_run(path, cfg, &plant, &cycles, &round_trips, report)?;
    Ok(())
}
