//! IPC round trip between two processes: this bench pings, a child `ipc-echo` process answers.
//!
//! - `typed/*`: a `Measurement` out and an `InputPlan` back through the production ports
//!   (`controller::runtime::ports`, latest-value services, event notifications);
//! - `bare/*`: a `[f64; 4]` out and back with plain iceoryx2 calls, for comparison;
//!
//! each with event wake-ups (`event`, the production default) and busy-polling (`poll`).
//! Before the criterion measurements it prints hdrhistogram percentiles of individual round
//! trips (p50, p99, p99.9, max), the figures the README reports.
//!
//! `cargo bench -p benches --bench ipc_round_trip` (add `-- --quick` for a short run).

#[path = "../src/ipc_pingpong.rs"]
mod ipc_pingpong;

use criterion::{criterion_group, Criterion};
use ipc_pingpong::{Kind, Pinger, WakeBy};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const VARIANTS: [(Kind, WakeBy); 4] = [
    (Kind::Bare, WakeBy::Event),
    (Kind::Typed, WakeBy::Event),
    (Kind::Bare, WakeBy::Poll),
    (Kind::Typed, WakeBy::Poll),
];

/// The echo child; killed on drop.
struct Echo(Child);

impl Drop for Echo {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start(kind: Kind, wake: WakeBy) -> (Echo, Pinger) {
    let channel = format!(
        "bench/ipc-{}-{}-{}",
        kind.name(),
        wake.name(),
        std::process::id()
    );
    let child = Command::new(env!("CARGO_BIN_EXE_ipc-echo"))
        .args([kind.name(), wake.name(), &channel])
        .stdin(Stdio::null())
        .spawn()
        .expect("starting ipc-echo");
    let echo = Echo(child);
    let mut p = Pinger::new(kind, wake, &channel);
    assert!(
        p.wait_for_echo(Duration::from_secs(30)),
        "ipc-echo did not answer on {channel}"
    );
    // Warm up caches and connections.
    for _ in 0..1000 {
        p.round_trip();
    }
    (echo, p)
}

fn percentiles() {
    let n: usize = std::env::var("IPC_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    println!("IPC round trip, {n} individual round trips per variant (microseconds):");
    println!(
        "{:<20} {:>8} {:>8} {:>8} {:>9} {:>6}",
        "variant", "p50", "p99", "p99.9", "max", "lost"
    );
    for (kind, wake) in VARIANTS {
        let (_echo, mut p) = start(kind, wake);
        let mut h = controller::runtime::stats::LatencyHistogram::new();
        let mut lost = 0;
        for _ in 0..n {
            match p.round_trip() {
                Some(ns) => h.record_ns(ns),
                None => lost += 1,
            }
        }
        row(&format!("{}/{}", kind.name(), wake.name()), &h, lost);
    }
    // At the loop's own rate: one round trip every 10 ms, as the plant publishes at 100 Hz.
    // Between pings both processes sleep, so each wake-up starts from an idle CPU (on a VM a
    // wake-up IPI to a halted vCPU is far dearer than to a busy one).
    let paced: usize = std::env::var("IPC_PACED_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(500);
    for kind in [Kind::Bare, Kind::Typed] {
        let (_echo, mut p) = start(kind, WakeBy::Event);
        let mut h = controller::runtime::stats::LatencyHistogram::new();
        let mut lost = 0;
        for _ in 0..paced {
            std::thread::sleep(Duration::from_millis(10));
            match p.round_trip() {
                Some(ns) => h.record_ns(ns),
                None => lost += 1,
            }
        }
        row(&format!("{}/event@100Hz", kind.name()), &h, lost);
    }
}

fn row(name: &str, h: &controller::runtime::stats::LatencyHistogram, lost: u64) {
    let q = h.percentiles();
    println!(
        "{:<20} {:>8.2} {:>8.2} {:>8.2} {:>9.1} {:>6}",
        name, q.p50, q.p99, q.p999, q.max, lost
    );
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("ipc_round_trip");
    g.measurement_time(Duration::from_secs(5));
    for (kind, wake) in VARIANTS {
        let (_echo, mut p) = start(kind, wake);
        g.bench_function(format!("{}/{}", kind.name(), wake.name()), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let ns = p.round_trip().unwrap_or(ipc_pingpong::ANSWER_TIMEOUT_NS);
                    total += Duration::from_nanos(ns);
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);

fn main() {
    // `cargo test --benches` runs this binary with `--bench` absent: keep that quick.
    let benching = std::env::args().any(|a| a == "--bench");
    if benching {
        percentiles();
    }
    benches();
    criterion::Criterion::default()
        .configure_from_args()
        .final_summary();
}
