//! The CSTR model against do-mpc's own simulator (CVODES at 1e-10): do-mpc's recorded
//! closed-loop inputs, held over each 0.005 h step as its simulator holds them, replayed
//! through this crate's RK4 on the model's equations, give do-mpc's recorded states.

use controller::model::{Cstr, CstrParams, Model};
use controller::propagate::rk4_step;

#[test]
fn the_cstr_replays_do_mpcs_closed_loops() {
    let doc: serde_json::Value = serde_json::from_str(include_str!(
        "../../compare/do_mpc/results/do_mpc_2026-12-18.json"
    ))
    .unwrap();
    let numbers = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let mut worst = 0.0f64;
    for plant in doc["plants"].as_array().unwrap() {
        let (alpha, beta) = (
            plant["alpha"].as_f64().unwrap(),
            plant["beta"].as_f64().unwrap(),
        );
        let params = CstrParams {
            alpha,
            beta,
            ..CstrParams::default()
        };
        let model = Cstr::new(params);
        let p = model.nominal_parameters();
        for (name, run) in plant["controllers"].as_object().unwrap() {
            let xs: Vec<Vec<f64>> = run["x"].as_array().unwrap().iter().map(numbers).collect();
            let us: Vec<Vec<f64>> = run["u"].as_array().unwrap().iter().map(numbers).collect();
            let mut x = Cstr::INITIAL_STATE;
            let (dt, sub) = (0.005, 200);
            for (k, (u, want)) in us.iter().zip(&xs).enumerate() {
                let hold = [u[0], u[1]];
                for s in 0..sub {
                    let t = k as f64 * dt + s as f64 * dt / sub as f64;
                    x = rk4_step(&model, &x, t, dt / sub as f64, &hold, &p);
                }
                for i in 0..4 {
                    let err = (x[i] - want[i]).abs() / want[i].abs().max(1.0);
                    worst = worst.max(err);
                    assert!(
                        err < 1e-6,
                        "alpha {alpha} beta {beta} {name}, step {k}, state {i}: {} vs do-mpc {}",
                        x[i],
                        want[i]
                    );
                }
            }
        }
    }
    eprintln!("largest relative deviation from do-mpc's states: {worst:.2e}");
}
