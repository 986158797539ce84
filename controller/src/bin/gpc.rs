//! `gpc`: offline analysis — Table I, uncertainty propagation, the OCP of section V.B, and the
//! effective configuration.
//!
//! Exit codes: 0 success, 2 bad input (message on stderr naming the problem: a flag, a config
//! key, an output path that cannot be written), 1 other failure.

use clap::{Parser, Subcommand};
use controller::offline::{self, Failure};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "gpc",
    version,
    about = "Offline gPC analysis: Table I, propagation, the robust OCP of section V.B, and the \
             effective configuration",
    after_help = "Exit codes: 0 success, 2 bad input, 1 other failure (`ocp`: the SQP stopped short \
                  of an optimum, or a setpoint model's plan did not converge; the last iterate \
                  is written)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce Table I: both scenarios, PM and LS, decoupled and coupled, d in {2,4,10,20}, q in {3,5,11,21}.
    Table1 {
        /// Monte Carlo samples of the true surface (random for rmse, equispaced for ise).
        #[arg(long, default_value_t = 500, value_name = "N")]
        samples: usize,
        /// Seed of the random samples.
        #[arg(long, default_value_t = 1, value_name = "S")]
        seed: u64,
        /// Output JSON.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Propagate the configured uncertainty through the model's ODE under a constant input
    /// (`[input]`: the drivetrain's torque step, another model's `values`) over `[time]`.
    Propagate {
        /// TOML configuration (defaults: the paper's).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Monte Carlo samples for comparison.
        #[arg(long, value_name = "N")]
        mc: Option<usize>,
        /// Seed of the Monte Carlo samples.
        #[arg(long, default_value_t = 1, value_name = "S")]
        seed: u64,
        /// Output JSON.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// SVG figure like the paper's Fig. 3.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// Solve the robust OCP of section V.B and check both policies by Monte Carlo; for another
    /// model (a setpoint model), the robust and the nominal MPC's OCP from `[initial] state`,
    /// both open-loop plans checked by Monte Carlo over the prior.
    Ocp {
        /// TOML configuration (defaults: the paper's).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Monte Carlo samples of the check.
        #[arg(long, default_value_t = 2000, value_name = "N")]
        samples: usize,
        /// Seed of the Monte Carlo check.
        #[arg(long, default_value_t = 1, value_name = "S")]
        seed: u64,
        /// Output JSON.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// SVG of the paper's Figs. 4 and 5 side by side.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// Print the effective configuration as TOML: every section and key, defaults filled in
    /// (the paper's uncertain rest angle when `[[uncertain]]` is absent). `--config` reads the
    /// output back to the same configuration.
    Config {
        /// TOML configuration (defaults: the paper's).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Table1 { samples, seed, out } => offline::run_table1(samples, seed, &out),
        Command::Propagate {
            config,
            mc,
            seed,
            out,
            plot,
        } => offline::run_propagate(config.as_deref(), mc, seed, &out, plot.as_deref()),
        Command::Ocp {
            config,
            samples,
            seed,
            out,
            plot,
        } => offline::run_ocp(config.as_deref(), samples, seed, &out, plot.as_deref()),
        Command::Config { config } => offline::print_config(config.as_deref()),
    };
    controller::exit::exit_on_error("gpc", result.map_err(Failure::into_error));
}
