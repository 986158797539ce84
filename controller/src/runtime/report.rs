//! The JSON reports of the processes and launchers, written and read back as types: the
//! plant's ([`super::plant_loop::PlantReport`], `plant.json`), the controller's
//! ([`super::serve::ControllerRunReport`], `controller.json`), the demo's
//! ([`super::demo::DemoReport`], `run.json`) and the soak's ([`super::soak::SoakReport`],
//! `soak.json`).
//!
//! JSON has no NaN or infinity: `serde_json` writes a non-finite number as `null`, and
//! [`crate::nan_serde`] reads a `null` back as NaN.

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

/// Reads the report `T` from the JSON file at `path`.
pub fn read_report<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// Writes `report` to `path` as pretty-printed JSON with a final newline.
pub fn write_report<T: Serialize>(path: &Path, report: &T) -> Result<()> {
    let json = serde_json::to_string_pretty(report)?;
    std::fs::write(path, json + "\n").with_context(|| format!("writing {}", path.display()))
}
