//! The figures of `gpc`: the moments against Monte Carlo ([`moments`], the paper's Fig. 3),
//! the section V.B OCP's policies ([`ocp`], Figs. 4 and 5 side by side) and a setpoint model's
//! two open-loop plans ([`setpoint_plans`]).

use super::{draw_grid, draw_grid_in, Band, Panel, PlotError};
use crate::config::{Config, ReferenceKind};
use crate::model::{Describe, Drivetrain, Model};
use crate::mpc::MpcSettings;
use crate::ocp::{Ramp, Setpoint, Trajectory};
use crate::propagate::{simulate, Input, McSamples, PiecewiseLinear, TimeGrid};
use crate::setup;
use plotters::style::{RGBColor, BLACK};
use std::path::Path;

const GREY: RGBColor = RGBColor(90, 90, 90);
const BLUE: RGBColor = RGBColor(30, 90, 200);
const RED: RGBColor = RGBColor(200, 40, 40);
const GREEN: RGBColor = RGBColor(30, 150, 60);
const ORANGE: RGBColor = RGBColor(230, 120, 0);

/// One panel per state of `M` (its name and unit) with the gPC mean and 99% band, and Monte
/// Carlo's band when given (the drivetrain: the paper's Fig. 3).
pub fn moments<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    path: &Path,
    t: &[f64],
    mean: &[Vec<f64>],
    std: &[Vec<f64>],
    mc: Option<&McSamples<NX>>,
) -> Result<(), PlotError> {
    let mc_moments = mc.map(|s| {
        (
            (0..NX).map(|k| s.mean_series(k)).collect::<Vec<_>>(),
            (0..NX).map(|k| s.std_series(k)).collect::<Vec<_>>(),
        )
    });
    let names: Vec<String> = M::STATES
        .iter()
        .map(|q| format!("{} [{}]", state_label::<M, NX, NU>(q.name), q.unit))
        .collect();
    let column: Vec<Panel> = (0..NX)
        .map(|s| {
            let mut series = vec![Band {
                label: "gPC mean, 99% band",
                mean: &mean[s],
                std: Some(&std[s]),
                filled: true,
                color: GREY,
            }];
            if let Some((m, sd)) = &mc_moments {
                series.push(Band {
                    label: "Monte Carlo 99% band",
                    mean: &m[s],
                    std: Some(&sd[s]),
                    filled: false,
                    color: BLACK,
                });
            }
            Panel {
                title: &names[s],
                y_label: &names[s],
                series,
            }
        })
        .collect();
    draw_grid_in(path, t, M::TIME_UNIT, &[column])
}

/// A state's name in the plots: the drivetrain's as the paper's Fig. 3 writes them, any other
/// model's as it names them.
fn state_label<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    name: &'static str,
) -> &'static str {
    match (M::NAME, name) {
        ("drivetrain", "angle") => "angle theta",
        ("drivetrain", "speed") => "speed theta'",
        _ => name,
    }
}

/// The two plans' Monte Carlo state bands (mean and 99%) per state, from `runs` (each plan's
/// simulated states, one trajectory per sample on the grid `tg`), with the setpoint and the
/// constraint bounds, and their inputs: one column per plan.
pub fn setpoint_plans<M, const NX: usize, const NU: usize>(
    path: &Path,
    settings: &MpcSettings<M, Setpoint<NX>, NX, NU>,
    plans: [&[f64]; 2],
    runs: &[Vec<Vec<[f64; NX]>>; 2],
    tg: TimeGrid,
) -> Result<(), PlotError>
where
    M: Describe<NX, NU> + Copy,
{
    let t = tg.times();
    struct Column {
        mean: Vec<Vec<f64>>,
        std: Vec<Vec<f64>>,
        inputs: Vec<Vec<f64>>,
    }
    let columns: Vec<Column> = plans
        .iter()
        .zip(runs)
        .map(|(u, states)| {
            let input = PiecewiseLinear {
                start: 0.0,
                spacing: settings.problem.grid.spacing(),
                knots: u,
            };
            let mc = McSamples {
                t: t.clone(),
                xi: vec![],
                states: states.clone(),
            };
            let values: Vec<[f64; NU]> = t.iter().map(|&t| input.value(t)).collect();
            Column {
                mean: (0..NX).map(|s| mc.mean_series(s)).collect(),
                std: (0..NX).map(|s| mc.std_series(s)).collect(),
                inputs: (0..NU)
                    .map(|j| values.iter().map(|v| v[j]).collect())
                    .collect(),
            }
        })
        .collect();
    let setpoints: Vec<Vec<f64>> = (0..NX)
        .map(|s| vec![settings.reference.0[s]; t.len()])
        .collect();
    let bounds: Vec<(usize, String, Vec<f64>)> = settings
        .constraints
        .iter()
        .flat_map(|c| {
            let t = &t;
            [(c.upper, "upper"), (c.lower, "lower")]
                .into_iter()
                .filter_map(move |(b, side)| {
                    let b = b?;
                    let values = t
                        .iter()
                        .map(|&t| if c.active_at(t) { b } else { f64::NAN })
                        .collect();
                    Some((
                        c.state.component(),
                        format!("{side} bound on {}", c.state.name()),
                        values,
                    ))
                })
        })
        .collect();
    let labels: Vec<Vec<String>> = ["robust gPC plan", "nominal plan"]
        .iter()
        .map(|plan| {
            M::STATES
                .iter()
                .map(|q| format!("{plan}: {} [{}]", q.name, q.unit))
                .chain(
                    M::INPUTS
                        .iter()
                        .map(|q| format!("{plan}: {} [{}]", q.name, q.unit)),
                )
                .collect()
        })
        .collect();
    let units: Vec<&str> = M::STATES.iter().chain(&M::INPUTS).map(|q| q.unit).collect();
    let grid: Vec<Vec<Panel>> = columns
        .iter()
        .zip(&labels)
        .map(|(c, labels)| {
            let mut panels: Vec<Panel> = (0..NX)
                .map(|s| {
                    let mut series = vec![Band {
                        label: "Monte Carlo mean, 99% band",
                        mean: &c.mean[s],
                        std: Some(&c.std[s]),
                        filled: true,
                        color: GREY,
                    }];
                    if settings.problem.weights.q[s] > 0.0 {
                        series.push(Band {
                            label: "setpoint",
                            mean: &setpoints[s],
                            std: None,
                            filled: false,
                            color: RED,
                        });
                    }
                    series.extend(bounds.iter().filter(|b| b.0 == s).map(|b| Band {
                        label: &b.1,
                        mean: &b.2,
                        std: None,
                        filled: false,
                        color: ORANGE,
                    }));
                    Panel {
                        title: &labels[s],
                        y_label: units[s],
                        series,
                    }
                })
                .collect();
            panels.extend((0..NU).map(|j| Panel {
                title: &labels[NX + j],
                y_label: units[NX + j],
                series: vec![Band {
                    label: "u(t)",
                    mean: &c.inputs[j],
                    std: None,
                    filled: false,
                    color: GREEN,
                }],
            }));
            panels
        })
        .collect();
    draw_grid_in(path, &t, M::TIME_UNIT, &grid)
}

/// The section V.B OCP's two policies (computed torque, the optimum), one column each: the
/// gPC and Monte Carlo bands of both states against the reference and the nominal trajectory,
/// the chance constraints' bounds, and the torque (the paper's Figs. 4 and 5).
pub fn ocp<S: Trajectory>(
    path: &Path,
    shooting: &S,
    model: &Drivetrain,
    params: &[Vec<f64>],
    cfg: &Config,
    policies: [&[f64]; 2],
) -> Result<(), PlotError> {
    let tg = shooting.integrator_grid();
    let t = tg.times();
    let reference = [
        t.iter().map(|&t| Ramp::angle(t)).collect::<Vec<_>>(),
        t.iter().map(|&t| Ramp::speed(t)).collect(),
    ];
    let spacing = shooting.control_grid().spacing();
    // With the free reference, eq. (29) is drawn for comparison only.
    let reference_label = if cfg.ocp.reference == ReferenceKind::Free {
        "eq. (29) ramp (for comparison)"
    } else {
        "reference"
    };
    struct Column {
        mean: [Vec<f64>; 2],
        std: [Vec<f64>; 2],
        mc_mean: [Vec<f64>; 2],
        mc_std: [Vec<f64>; 2],
        nominal: [Vec<f64>; 2],
        torque: Vec<f64>,
    }
    let columns: Vec<Column> = policies
        .iter()
        .map(|u| {
            let traj = shooting.coefficients(u);
            let input = PiecewiseLinear {
                start: 0.0,
                spacing,
                knots: u,
            };
            let runs: Vec<Vec<[f64; 2]>> = params
                .iter()
                .map(|p| simulate(model, p, setup::initial(cfg).state(model, p), &input, tg))
                .collect();
            let mc = McSamples {
                t: t.clone(),
                xi: vec![],
                states: runs,
            };
            let nominal_p = model.nominal_parameters();
            let nom = simulate(
                model,
                &nominal_p,
                setup::initial(cfg).state(model, &nominal_p),
                &input,
                tg,
            );
            Column {
                mean: [traj.mean_series(0), traj.mean_series(1)],
                std: [traj.std_series(0), traj.std_series(1)],
                mc_mean: [mc.mean_series(0), mc.mean_series(1)],
                mc_std: [mc.std_series(0), mc.std_series(1)],
                nominal: [
                    nom.iter().map(|x| x[0]).collect(),
                    nom.iter().map(|x| x[1]).collect(),
                ],
                torque: t.iter().map(|&t| input.scalar(t)).collect(),
            }
        })
        .collect();
    // The chance constraints' bounds (NaN outside their windows), on their state's panel.
    let bounds: Vec<(usize, String, Vec<f64>)> = cfg
        .chance_constraints()
        .iter()
        .flat_map(|c| {
            let sides = [(c.upper, "upper"), (c.lower, "lower")];
            let t = &t;
            sides.into_iter().filter_map(move |(b, side)| {
                let b = b?;
                let s = c.state.component();
                let values = t
                    .iter()
                    .map(|&t| {
                        if !c.active_at(t) {
                            f64::NAN
                        } else if c.state.is_error() {
                            b + [Ramp::angle(t), Ramp::speed(t)][s]
                        } else {
                            b
                        }
                    })
                    .collect();
                let label = format!(
                    "{side} bound on {} ({}, p = {})",
                    c.state.name(),
                    c.method.name(),
                    c.probability
                );
                Some((s, label, values))
            })
        })
        .collect();
    let optimum = if !cfg.constraint.is_empty() {
        [
            "chance-constrained gPC optimum: angle",
            "chance-constrained gPC optimum: speed",
            "chance-constrained gPC optimum: torque",
        ]
    } else if cfg.ocp.reference == ReferenceKind::Free {
        [
            "free-reference optimum (IV.B): angle",
            "free-reference optimum (IV.B): speed",
            "free-reference optimum (IV.B): torque",
        ]
    } else {
        [
            "robust gPC optimum: angle",
            "robust gPC optimum: speed",
            "robust gPC optimum: torque",
        ]
    };
    let titles = [
        [
            "computed torque: angle",
            "computed torque: speed",
            "computed torque: torque",
        ],
        optimum,
    ];
    let grid: Vec<Vec<Panel>> = columns
        .iter()
        .zip(titles)
        .map(|(c, title)| {
            let mut panels: Vec<Panel> = (0..2)
                .map(|s| Panel {
                    title: title[s],
                    y_label: if s == 0 { "rad" } else { "rad/s" },
                    series: vec![
                        Band {
                            label: "gPC mean, 99% band",
                            mean: &c.mean[s],
                            std: Some(&c.std[s]),
                            filled: true,
                            color: GREY,
                        },
                        Band {
                            label: "Monte Carlo 99% band",
                            mean: &c.mc_mean[s],
                            std: Some(&c.mc_std[s]),
                            filled: false,
                            color: BLACK,
                        },
                        Band {
                            label: reference_label,
                            mean: &reference[s],
                            std: None,
                            filled: false,
                            color: RED,
                        },
                        Band {
                            label: "nominal theta0 = pi/2",
                            mean: &c.nominal[s],
                            std: None,
                            filled: false,
                            color: BLUE,
                        },
                    ]
                    .into_iter()
                    .chain(bounds.iter().filter(|b| b.0 == s).map(|b| Band {
                        label: &b.1,
                        mean: &b.2,
                        std: None,
                        filled: false,
                        color: ORANGE,
                    }))
                    .collect(),
                })
                .collect();
            panels.push(Panel {
                title: title[2],
                y_label: "N m",
                series: vec![Band {
                    label: "u(t)",
                    mean: &c.torque,
                    std: None,
                    filled: false,
                    color: GREEN,
                }],
            });
            panels
        })
        .collect();
    draw_grid(path, &t, &grid)
}
