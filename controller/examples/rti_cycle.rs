//! One real-time Gauss-Newton iteration of the controller's default OCP, repeated: the
//! building block of every control cycle. Prints the cycle-time percentiles.
//!
//! `cargo run --release -p controller --example rti_cycle -- [iterations] [clarabel|box]`

use controller::config::Config;
use controller::mpc::{AnyMpc, Mode};
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(2000);
    let mut cfg = Config::paper();
    if let Some(qp) = args.next() {
        cfg.mpc.qp = clap::ValueEnum::from_str(&qp, false).expect("clarabel | box");
    }
    let mut mpc = AnyMpc::from_config(&cfg, Mode::Robust).expect("default config is valid");
    let mut hist = hdrhistogram::Histogram::<u64>::new(3).expect("histogram");
    let mut failures = 0;
    for k in 0..n {
        // A slowly moving measured state along the ramp, so each cycle has a fresh problem.
        let t = 0.01 * (k % 1000) as f64;
        let x = [
            controller::ocp::Ramp::angle(t) + 0.05,
            controller::ocp::Ramp::speed(t),
        ];
        let start = Instant::now();
        let outcome = mpc.cycle(t, x);
        hist.record(start.elapsed().as_nanos() as u64)
            .expect("in range");
        failures += usize::from(!outcome.solved);
    }
    let us = |q: f64| hist.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{n} cycles ({}): p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us, failed {failures}",
        cfg.mpc.qp.name(),
        us(0.5),
        us(0.99),
        us(0.999),
        hist.max() as f64 / 1e3
    );
}
