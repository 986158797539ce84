//! `gpc propagate`: the configured uncertainty through a model's ODE under a constant input,
//! optionally against Monte Carlo ([`PropagateDoc`], the paper's Fig. 3).

use super::{names, Failure};
use crate::config::Config;
use crate::documents::gpc::PropagateDoc;
use crate::model::{Describe, FromParameters, Quantity};
use crate::output::check_outputs;
use crate::propagate::{monte_carlo, propagate, CoeffTrajectory, McDesign, McSamples};
use crate::setup::{self, Uncertainty};
use std::path::Path;

/// What `gpc propagate` was asked: the loaded configuration and its uncertainty, the Monte
/// Carlo comparison (`--mc`, `--seed`) and the outputs.
pub struct PropagateRun<'a> {
    /// The loaded configuration.
    pub cfg: &'a Config,
    /// Its uncertainty.
    pub unc: &'a Uncertainty,
    /// Monte Carlo samples for comparison, if any.
    pub mc: Option<usize>,
    /// Their seed.
    pub seed: u64,
    /// The JSON document.
    pub out: &'a Path,
    /// The figure, if asked.
    pub plot: Option<&'a Path>,
}

/// `gpc propagate`: loads and checks the configuration and the outputs, then
/// [`propagate_model`] on the configured model.
pub fn run_propagate(
    config: Option<&Path>,
    mc: Option<usize>,
    seed: u64,
    out: &Path,
    plot: Option<&Path>,
) -> Result<(), Failure> {
    let cfg = Config::load(config)?;
    let unc = Uncertainty::from_config(&cfg)?;
    if mc == Some(0) {
        return Err(Failure::BadInput("--mc: need at least 1 sample".into()));
    }
    check_outputs([("--out", Some(out)), ("--plot", plot)])?;
    let run = PropagateRun {
        cfg: &cfg,
        unc: &unc,
        mc,
        seed,
        out,
        plot,
    };
    crate::with_model!(cfg.model, propagate_model, (&run))
}

/// `gpc propagate` on model `M`: the configured uncertainty through its ODE under the constant
/// input of `[input]` over `[time]`, decoupled or coupled (`[gpc] coupling`), optionally against
/// Monte Carlo; the JSON (states in the model's order), the SVG and the end-time summary.
pub fn propagate_model<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    run: &PropagateRun,
) -> Result<(), Failure>
where
    M: Describe<NX, NU> + FromParameters,
{
    let cfg = run.cfg;
    let model: M = setup::any_model(cfg);
    let initial = setup::initial_state::<NX>(cfg);
    let expansion = setup::Expansion::propagation(cfg);
    let colloc = setup::collocation(&model, initial, run.unc, expansion)?;
    let tg = setup::time_grid(cfg);
    let input: [f64; NU] = setup::constant_input(cfg);
    let traj = propagate(cfg.gpc.coupling, &model, &colloc, &input, tg);
    let mean: Vec<Vec<f64>> = (0..NX).map(|s| traj.mean_series(s)).collect();
    let std: Vec<Vec<f64>> = (0..NX).map(|s| traj.std_series(s)).collect();
    let mut doc = PropagateDoc {
        basis_size: colloc.basis_len(),
        coupling: cfg.gpc.coupling,
        input: input.to_vec(),
        inputs: names(&M::INPUTS),
        mc_mean: None,
        mc_std: None,
        mean,
        model: M::NAME.into(),
        nodes: colloc.nodes(),
        states: names(&M::STATES),
        std,
        t: traj.t.clone(),
        time_unit: M::TIME_UNIT.into(),
        units: units(&M::STATES),
    };
    let samples = match run.mc {
        Some(n) => {
            let s = monte_carlo(
                &model,
                &model.nominal_parameters(),
                &run.unc.pairs(),
                initial,
                &input,
                tg,
                McDesign::Random { n, seed: run.seed },
            )?;
            doc.mc_mean = Some((0..NX).map(|k| s.mean_series(k)).collect());
            doc.mc_std = Some((0..NX).map(|k| s.std_series(k)).collect());
            Some(s)
        }
        None => None,
    };
    println!(
        "basis size p = {}, nodes q = {}, {} steps",
        colloc.basis_len(),
        colloc.nodes(),
        tg.steps,
    );
    print_end_moments::<M, NX, NU>(&traj, samples.as_ref());
    super::write_json(run.out, &doc)?;
    if let Some(path) = run.plot {
        crate::plot::gpc::moments::<M, NX, NU>(
            path,
            &doc.t,
            &doc.mean,
            &doc.std,
            samples.as_ref(),
        )?;
        super::wrote(path);
    }
    Ok(())
}

/// The units of quantities.
fn units(q: &[Quantity]) -> Vec<String> {
    q.iter().map(|q| q.unit.to_string()).collect()
}

/// The end-time mean and standard deviation of every state, and Monte Carlo's beside them.
fn print_end_moments<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    traj: &CoeffTrajectory,
    mc: Option<&McSamples<NX>>,
) {
    let k = traj.t.len() - 1;
    println!("at t = {} {}:", traj.t[k], M::TIME_UNIT);
    for (s, q) in M::STATES.iter().enumerate() {
        let (m, sd) = (traj.mean(k, s), traj.std_dev(k, s));
        let name = format!("{} [{}]", q.name, q.unit);
        match mc {
            Some(mc) => println!(
                "  {name:<16} gPC mean {m:>12.6} std {sd:>11.4e}   Monte Carlo mean {:>12.6} std {:>11.4e}",
                mc.mean(k, s),
                mc.std_dev(k, s)
            ),
            None => println!("  {name:<16} gPC mean {m:>12.6} std {sd:>11.4e}"),
        }
    }
}
