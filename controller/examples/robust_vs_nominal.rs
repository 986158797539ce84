//! The robust gPC MPC against the nominal MPC (theta0 = pi/2) in the exact in-process closed
//! loop (1 kHz plant, 100 Hz controller, no IPC), at the real-time default, for rest angles
//! across the support U(pi/4, 3pi/4). Deterministic: the table in the README comes from here.
//!
//! `cargo run --release -p controller --example robust_vs_nominal -- [duration_s] [points]`

use controller::config::Config;
use controller::mpc::{closed_loop, ClosedLoopSpec, Mode};
use controller::ocp::Ramp;
use std::f64::consts::FRAC_PI_4;

fn main() {
    let mut args = std::env::args().skip(1);
    let duration: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10.0);
    let points: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(5);
    let cfg = Config::paper();
    println!(
        "closed loop {duration} s, real-time default; cost = int |x - r|^2 dt, energy = int u^2 dt"
    );
    println!(
        "{:>10} | {:>8} {:>8} {:>8} {:>9} | {:>8} {:>8} {:>8} {:>9}",
        "theta0", "K rob", "rms rob", "E rob", "lag rob", "K nom", "rms nom", "E nom", "lag nom"
    );
    for i in 0..points {
        // Evenly over the support, 0.01 inside its ends.
        let w = if points == 1 {
            0.5
        } else {
            i as f64 / (points - 1) as f64
        };
        let theta0 = FRAC_PI_4 + 0.01 + w * (2.0 * FRAC_PI_4 - 0.02);
        let run = |mode| {
            let spec = ClosedLoopSpec {
                duration,
                plant_hz: 1000.0,
                control_hz: 100.0,
                rest_angle: theta0,
            };
            closed_loop(&cfg, mode, spec).expect("default config")
        };
        let (r, n) = (run(Mode::Robust), run(Mode::Nominal));
        let lag = |a: f64| a - Ramp::angle(duration);
        println!(
            "{:>10.4} | {:>8.4} {:>8.4} {:>8.3} {:>+9.4} | {:>8.4} {:>8.4} {:>8.3} {:>+9.4}",
            theta0,
            r.cost,
            r.rms_angle,
            r.energy,
            lag(r.final_angle),
            n.cost,
            n.rms_angle,
            n.energy,
            lag(n.final_angle)
        );
    }
}
