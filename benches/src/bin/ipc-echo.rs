//! `ipc-echo KIND WAKE CHANNEL`: the echoing process of the `ipc_round_trip` bench.
//! KIND is `typed` (Measurement in, InputPlan out) or `bare` ([f64; 4] in and out); WAKE is
//! `event` or `poll`. Runs until SIGTERM/SIGINT.

#[path = "../ipc_pingpong.rs"]
mod ipc_pingpong;

use ipc_pingpong::{echo, Kind, WakeBy};

fn main() {
    controller::exit::exit_on_error("ipc-echo", run());
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let parsed = match args.as_slice() {
        [_, k, w, c] => Kind::parse(k)
            .zip(WakeBy::parse(w))
            .map(|(k, w)| (k, w, c.clone())),
        _ => None,
    };
    let Some((kind, wake, channel)) = parsed else {
        return Err(controller::runtime::BadInput(
            "usage: ipc-echo typed|bare event|poll CHANNEL".into(),
        )
        .into());
    };
    controller::runtime::signal::install_shutdown_handler()
        .map_err(|e| anyhow::anyhow!("cannot install the signal handler: {e}"))?;
    echo(kind, wake, &channel);
    Ok(())
}
