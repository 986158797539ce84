//! A plant of your own, closed loop in process: a mass-spring-damper `m x'' = -k x - c x' + u`
//! whose stiffness `k` is uncertain, written as a [`Model`], described ([`Describe`]) and run
//! by the robust gPC MPC against plants of three true stiffnesses. The steps of
//! `docs/adding_a_model.md`, working (the registration in `ModelKind`, which the configuration
//! file needs, is the one step a model used from code can skip).
//!
//! It prints where each controller holds the mass (target 1 m): the nominal MPC reaches 1 m where
//! the true stiffness is the nominal 4 N/m and misses by the stiffness error elsewhere; the
//! robust one stops short on every plant, as eq. (25) with `epsilon = 0.5` asks: the open-loop
//! spread of the position over the stiffness grows with the spring's force, and its weight
//! balances the mean's error.
//!
//! `cargo run --release -p controller --example mass_spring`

use controller::config::{AdaptiveSpec, Phases, QpKind};
use controller::model::{Describe, FromParameters, Model, Parameter, Quantity, Real};
use controller::mpc::{run_model_loop, AnyMpc, FirstPlan, Mode, ModelLoopSpec, MpcSettings};
use controller::ocp::{ControlGrid, CostWeights, Setpoint};
use controller::pce::{BasisKind, Distribution, GridKind, Method};
use controller::propagate::Initial;
use controller::setup::{Expansion, ProblemSettings, Uncertainty};

/// Parameters `[m, k, c]`.
#[derive(Clone, Copy, Debug)]
struct MassSpring {
    nominal: [f64; 3],
}

impl Model<2, 1> for MassSpring {
    type Memo<T: Real> = ();
    fn parameter_names(&self) -> &'static [&'static str] {
        &["mass", "stiffness", "damping"]
    }
    fn nominal_parameters(&self) -> Vec<f64> {
        self.nominal.to_vec()
    }
    fn f(&self, x: &[f64; 2], u: [f64; 1], p: &[f64]) -> [f64; 2] {
        [x[1], (u[0] - p[1] * x[0] - p[2] * x[1]) / p[0]]
    }
    fn df_dx(&self, _x: &[f64; 2], _u: [f64; 1], p: &[f64]) -> [[f64; 2]; 2] {
        [[0.0, 1.0], [-p[1] / p[0], -p[2] / p[0]]]
    }
    fn df_du(&self, _x: &[f64; 2], _u: [f64; 1], p: &[f64]) -> [[f64; 1]; 2] {
        [[0.0], [1.0 / p[0]]]
    }
    fn rest_state(&self, _p: &[f64]) -> [f64; 2] {
        [0.0, 0.0]
    }
}

impl Describe<2, 1> for MassSpring {
    const NAME: &'static str = "mass_spring";
    const STATES: [Quantity; 2] = [
        Quantity {
            name: "position",
            unit: "m",
        },
        Quantity {
            name: "velocity",
            unit: "m/s",
        },
    ];
    const INPUTS: [Quantity; 1] = [Quantity {
        name: "force",
        unit: "N",
    }];
    const PARAMETERS: &'static [Parameter] = &[
        Parameter {
            name: "mass",
            unit: "kg",
            nominal: 1.0,
            min: 1e-6,
            max: f64::INFINITY,
        },
        Parameter {
            name: "stiffness",
            unit: "N/m",
            nominal: 4.0,
            min: 0.0,
            max: f64::INFINITY,
        },
        Parameter {
            name: "damping",
            unit: "N s/m",
            nominal: 0.4,
            min: 0.0,
            max: f64::INFINITY,
        },
    ];
}

impl FromParameters for MassSpring {
    fn from_parameters(p: &[f64]) -> Self {
        Self {
            nominal: [p[0], p[1], p[2]],
        }
    }
}

fn main() {
    let model = MassSpring::from_parameters(&[1.0, 4.0, 0.4]);
    // Move the mass to 1 m and hold it there, with the stiffness anywhere in [2, 6] N/m.
    let settings = MpcSettings::<MassSpring, Setpoint<2>, 2, 1> {
        model,
        reference: Setpoint([1.0, 0.0]),
        initial: Initial::rest(),
        first_plan: FirstPlan::Hold([0.0]),
        uncertainty: Uncertainty {
            indices: vec![1],
            dists: vec![Distribution::Uniform {
                low: 2.0,
                high: 6.0,
            }],
            kinds: vec![BasisKind::Askey],
        },
        problem: ProblemSettings {
            expansion: Expansion {
                degree: 3,
                nodes: 5,
                method: Method::Projection,
                grid: GridKind::Tensor,
            },
            grid: ControlGrid {
                horizon: 3.0,
                intervals: 20,
            },
            substeps: 5,
            weights: CostWeights::single_input(0.5, [10.0, 1.0], 1e-4),
            bounds: [(-20.0, 20.0)],
        },
        iterations: 1,
        backtracking: 0,
        input_scale: None,
        qp: QpKind::Box,
        // Linearise after each command for the predicted next state; the state's arrival
        // costs the QP alone.
        phases: Phases::Split,
        constraints: vec![],
        adaptive: AdaptiveSpec::default(),
    };
    let spec = ModelLoopSpec {
        steps: 60,
        period: 0.15,
        plant_substeps: 20,
        noise: Default::default(),
    };
    println!("true stiffness | mode    | position at 3 s | at 9 s  | solve p50 [us]");
    for k in [2.0, 4.0, 6.0] {
        for mode in [Mode::Robust, Mode::Nominal] {
            let mut mpc =
                AnyMpc::<MassSpring, Setpoint<2>, 2, 1, 2, 3>::from_settings(&settings, mode)
                    .expect("a valid problem");
            let truth = [1.0, k, 0.4];
            let run = run_model_loop(
                &mut mpc,
                &MassSpring::from_parameters(&truth),
                &truth,
                [0.0, 0.0],
                &spec,
            );
            let mut solve = run.solve_ms.clone();
            solve.sort_by(f64::total_cmp);
            println!(
                "{k:14} | {:7} | {:15.4} | {:7.4} | {:.1}",
                mode.name(),
                run.x[19][0],
                run.x[59][0],
                solve[solve.len() / 2] * 1e3
            );
        }
    }
}
