//! Probe: adaptive vs robust vs nominal vs oracle on a few rest angles, with measurement noise.
use controller::config::Config;
use controller::mpc::{closed_loop_with, oracle_closed_loop, ClosedLoopSpec, Disturbances, Mode};
fn main() {
    let cfg = Config::paper();
    let d = Disturbances {
        seed: 5,
        angle_noise: 1e-3,
        speed_noise: 1e-2,
        ..Disturbances::default()
    };
    for theta0 in [0.80, 1.2, 1.5708, 2.0, 2.33] {
        let spec = ClosedLoopSpec {
            duration: 10.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle: theta0,
        };
        let t = std::time::Instant::now();
        let a = closed_loop_with(&cfg, Mode::Adaptive, spec, &d).unwrap();
        let ta = t.elapsed().as_secs_f64();
        let r = closed_loop_with(&cfg, Mode::Robust, spec, &d).unwrap();
        let n = closed_loop_with(&cfg, Mode::Nominal, spec, &d).unwrap();
        let o = oracle_closed_loop(&cfg, spec, &d).unwrap();
        let e5 = a.estimates.iter().find(|e| e[0] >= 5.0 - 1e-9).unwrap();
        let e1 = a.estimates.iter().find(|e| e[0] >= 1.0 - 1e-9).unwrap();
        println!("theta0 {theta0}: adaptive {:.4} robust {:.4} nominal {:.4} oracle {:.4} | failed {} | est@1s {:?} est@5s {:?} | {ta:.2}s",
            a.cost, r.cost, n.cost, o.cost, a.failed_cycles, e1, e5);
    }
}
