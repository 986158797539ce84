//! How every binary of the workspace (`controller`, `gpc`, `plant-sim`, the benches'
//! `cycle-latency` and `ipc-echo`) ends on an error: the message on stderr and one exit code
//! per kind of failure.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | [`BAD_INPUT`] (2) | a bad flag or configuration value, an output path that cannot be written or that a running job owns, a port error of the input (an incompatible service, a channel with a live process in the same role) |
//! | [`INTERRUPTED`] (130) | SIGINT/SIGTERM stopped the run after it wrote what it had |
//! | [`FAILURE`] (1) | anything else |

use crate::config::ConfigError;
use crate::output::OutputError;
use crate::runtime::ports::PortError;
use crate::runtime::{BadInput, Interrupted};

/// Exit code of a failure that is not the input's fault.
pub const FAILURE: i32 = 1;

/// Exit code of bad input: a flag, a config key, an output path, a port of the input.
pub const BAD_INPUT: i32 = 2;

/// Exit code of an interrupted run (128 + SIGINT, as a shell gives a job stopped by Ctrl-C).
pub const INTERRUPTED: i32 = 130;

/// A [`BadInput`] error with `message`, for the binaries' own flag checks.
pub fn bad_input(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(message.into()))
}

/// The exit code for an error: [`INTERRUPTED`] for an [`Interrupted`] anywhere in its chain;
/// [`BAD_INPUT`] for a [`BadInput`], a [`ConfigError`], an [`OutputError`] or a [`PortError`] of
/// the input; [`FAILURE`] for anything else.
pub fn code(e: &anyhow::Error) -> i32 {
    for cause in e.chain() {
        if cause.is::<Interrupted>() {
            return INTERRUPTED;
        }
        if cause.is::<BadInput>() || cause.is::<ConfigError>() || cause.is::<OutputError>() {
            return BAD_INPUT;
        }
        if cause
            .downcast_ref::<PortError>()
            .is_some_and(|p| p.bad_input)
        {
            return BAD_INPUT;
        }
    }
    FAILURE
}

/// Ends the process if `result` is an error: `PROGRAM: error: MESSAGE` on stderr
/// (`PROGRAM: MESSAGE` for an interrupted run, which is not a failure of its own), then the exit
/// code of [`code`]. Returns on success.
pub fn exit_on_error(program: &str, result: anyhow::Result<()>) {
    if let Err(e) = result {
        let code = code(&e);
        if code == INTERRUPTED {
            eprintln!("{program}: {e:#}");
        } else {
            eprintln!("{program}: error: {e:#}");
        }
        std::process::exit(code);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn each_kind_of_failure_has_its_code_wherever_it_is_in_the_chain() {
        let bad: anyhow::Error = BadInput("--draws".into()).into();
        assert_eq!(code(&bad), BAD_INPUT);
        assert_eq!(code(&bad.context("reading the flags")), BAD_INPUT);
        let stop: anyhow::Error = Interrupted("stopped".into()).into();
        assert_eq!(code(&stop), INTERRUPTED);
        let cfg: anyhow::Error = ConfigError::Invalid {
            key: "mpc.qp".into(),
            message: "unknown".into(),
        }
        .into();
        assert_eq!(code(&cfg), BAD_INPUT);
        let other = Err::<(), _>(std::io::Error::other("disk"))
            .context("writing")
            .unwrap_err();
        assert_eq!(code(&other), FAILURE);
    }
}
