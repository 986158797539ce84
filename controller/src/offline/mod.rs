//! The offline flows of `gpc`: Table I ([`run_table1`]), uncertainty propagation
//! ([`run_propagate`]), the OCP ([`run_ocp`]: the section V.B problem in [`drivetrain`], a
//! setpoint model's in [`setpoint`]) and the effective configuration ([`print_config`]).
//!
//! Each flow checks its input and output paths, computes, writes its document
//! ([`crate::documents::gpc`]) and figure ([`crate::plot::gpc`]), and prints its summary on
//! stdout as `gpc` always has (a `gpc: wrote <path>` line per file); the binary holds the
//! flags only. The flows sit above [`crate::ocp`] and use its public items only.

pub mod drivetrain;
pub mod propagate;
pub mod setpoint;

pub use propagate::run_propagate;

use crate::config::{Config, ConfigError, ReferenceKind};
use crate::model::{ModelKind, Quantity};
use crate::output::{check_outputs, OutputError};
use crate::paper::{table1, Table1Row};
use crate::plot::PlotError;
use crate::progress::Progress;
use crate::propagate::{Coupling, McError};
use crate::setup;
use std::path::Path;

/// A failure of a flow, split by exit code.
#[derive(Debug)]
pub enum Failure {
    /// Bad input (exit code 2): a flag, a config key, an output path.
    BadInput(String),
    /// Any other failure (exit code 1).
    Other(String),
}

impl Failure {
    /// As the error [`crate::exit`] maps to the exit code: 2 for bad input, 1 otherwise.
    pub fn into_error(self) -> anyhow::Error {
        match self {
            Failure::BadInput(m) => crate::runtime::BadInput(m).into(),
            Failure::Other(m) => anyhow::Error::msg(m),
        }
    }
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

impl From<OutputError> for Failure {
    fn from(e: OutputError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

/// The design of a Monte Carlo reference is the input's (as before the typed error: bad input).
impl From<McError> for Failure {
    fn from(e: McError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

impl From<PlotError> for Failure {
    fn from(e: PlotError) -> Self {
        Failure::Other(e.to_string())
    }
}

/// Any other failure, from its message.
fn other(e: impl std::fmt::Display) -> Failure {
    Failure::Other(e.to_string())
}

/// Writes the document `doc` to `path` ([`crate::documents::to_json`]) and says so.
pub fn write_json<T: serde::Serialize>(path: &Path, doc: &T) -> Result<(), Failure> {
    let text = crate::documents::to_json(doc).map_err(other)?;
    std::fs::write(path, text)
        .map_err(|e| Failure::Other(format!("cannot write {}: {e}", path.display())))?;
    wrote(path);
    Ok(())
}

/// Says what a command wrote, a line per file, as the controller's commands do.
pub fn wrote(path: &Path) {
    println!("gpc: wrote {}", path.display());
}

/// `gpc config`: prints the effective configuration as TOML.
pub fn print_config(config: Option<&Path>) -> Result<(), Failure> {
    let cfg = Config::load(config)?;
    let text = cfg.to_toml()?;
    // The same text whatever the source, so that the output read back prints itself.
    print!(
        "# The effective configuration: every key with its value (docs/configuration.md).\n\n{text}"
    );
    Ok(())
}

/// `gpc table1`: Table I with `samples` Monte Carlo samples of seed `seed`, printed and
/// written to `out`.
pub fn run_table1(samples: usize, seed: u64, out: &Path) -> Result<(), Failure> {
    if samples < 2 {
        return Err(Failure::BadInput("--samples: need at least 2".into()));
    }
    check_outputs([("--out", Some(out))])?;
    let progress = Progress::new(80, "table I", "rows");
    let rows = table1(samples, seed, &|| progress.inc());
    progress.finish();
    print_table1(&rows);
    let doc = crate::documents::gpc::Table1Doc {
        rows: rows.iter().map(Into::into).collect(),
    };
    write_json(out, &doc)
}

/// Table I on stdout, with the ratio to the published value.
fn print_table1(rows: &[Table1Row]) {
    println!(
        "{:>3} {:>3} {:>10} {:>3} {:>3} {:>11} {:>11} {:>11} {:>7}",
        "sc", "m", "coupling", "d", "q", "rmse", "ise", "paper", "ise/pap"
    );
    for r in rows {
        println!(
            "{:>3} {:>3} {:>10} {:>3} {:>3} {:>11.3e} {:>11.3e} {:>11.3e} {:>7.3}",
            r.scenario,
            r.method,
            r.coupling,
            r.d,
            r.q,
            r.rmse,
            r.ise,
            r.paper,
            r.ise / r.paper
        );
    }
}

/// What `gpc ocp` was asked: the loaded configuration, the Monte Carlo check (`--samples`,
/// `--seed`) and the outputs.
pub struct OcpRun<'a> {
    /// The loaded configuration.
    pub cfg: &'a Config,
    /// Monte Carlo samples of the check.
    pub samples: usize,
    /// Their seed.
    pub seed: u64,
    /// The JSON document.
    pub out: &'a Path,
    /// The figure, if asked.
    pub plot: Option<&'a Path>,
}

/// `gpc ocp`: the section V.B problem for the drivetrain (with `[[constraint]]`: the
/// chance-constrained one; `[ocp] reference = "free"`: section IV.B's), otherwise the setpoint
/// model's robust and nominal plans.
pub fn run_ocp(
    config: Option<&Path>,
    samples: usize,
    seed: u64,
    out: &Path,
    plot: Option<&Path>,
) -> Result<(), Failure> {
    let cfg = Config::load(config)?;
    if samples == 0 {
        return Err(Failure::BadInput("--samples: need at least 1".into()));
    }
    check_outputs([("--out", Some(out)), ("--plot", plot)])?;
    let run = OcpRun {
        cfg: &cfg,
        samples,
        seed,
        out,
        plot,
    };
    if cfg.model != ModelKind::Drivetrain {
        return crate::with_model!(cfg.model, setpoint::setpoint_ocp, (&run));
    }
    if !cfg.constraint.is_empty() {
        check_constrained(&cfg)?;
        return drivetrain::solve_constrained_ocp(&run, setup::offline_ocp(&cfg)?);
    }
    if cfg.ocp.reference == ReferenceKind::Free {
        return drivetrain::solve_offline(&run, setup::offline_free_ocp(&cfg)?);
    }
    match cfg.gpc.coupling {
        Coupling::Decoupled => drivetrain::solve_offline(&run, setup::offline_ocp(&cfg)?),
        Coupling::Coupled => drivetrain::solve_offline(&run, setup::offline_coupled_ocp(&cfg)?),
    }
}

/// `[[constraint]]` is implemented for the decoupled ramp problem only.
fn check_constrained(cfg: &Config) -> Result<(), Failure> {
    if cfg.ocp.reference == ReferenceKind::Free {
        return Err(Failure::BadInput(
            "invalid config: constraint: [[constraint]] is implemented for ocp.reference = \
             \"ramp\" only"
                .into(),
        ));
    }
    if cfg.gpc.coupling != Coupling::Decoupled {
        return Err(Failure::BadInput(
            "invalid config: constraint: [[constraint]] is implemented for gpc.coupling = \
             \"decoupled\" only"
                .into(),
        ));
    }
    Ok(())
}

/// The names of quantities (a model's states or inputs).
fn names(q: &[Quantity]) -> Vec<String> {
    q.iter().map(|q| q.name.to_string()).collect()
}
