//! The merge of a campaign's slices (`controller campaign-merge`): the documents of the
//! `--shard K/N` runs joined into exactly the document one run over all draws writes, or the
//! reason they do not join (another campaign's slice, an interrupted one, an overlap, a gap).

use super::document::{
    merge_error, CampaignDoc, ControllerResult, MergeError, ScenarioResult, Settings,
};
use super::kind::Kind;
use super::record::DrawResult;
use super::shard::missing_ranges;
use serde_json::Value;

/// Joins the documents of a campaign's slices (`(file name, document)`) into the document one
/// run over all draws writes: the draws in index order, summaries and criteria computed from
/// them. Refuses documents of different settings, interrupted runs, draws that appear in two
/// documents (overlapping slices) and draws that appear in none (a slice is missing).
pub fn merge(files: &[(String, CampaignDoc)]) -> Result<CampaignDoc, MergeError> {
    let (first_name, first) = files
        .first()
        .ok_or_else(|| merge_error("no campaign documents to merge"))?;
    for (name, doc) in files {
        if doc.interrupted {
            return Err(merge_error(format!(
                "{name} is an interrupted run: it lacks draws; run its slice again"
            )));
        }
        check_same_settings((first_name, first), (name, doc))?;
    }
    let settings = first.settings.clone();
    let scenarios = (0..first.scenarios.len())
        .map(|k| merge_scenario(files, k, &settings))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CampaignDoc {
        settings,
        shard: None,
        interrupted: false,
        draws_run: None,
        scenarios,
    })
}

/// Two documents of the same campaign: equal settings and the same scenarios and controllers.
fn check_same_settings(a: (&str, &CampaignDoc), b: (&str, &CampaignDoc)) -> Result<(), MergeError> {
    let differ = |what: String| {
        merge_error(format!(
            "{} and {} are not slices of one campaign: {what}",
            a.0, b.0
        ))
    };
    for ((key, x), (_, y)) in
        a.1.settings
            .entries()
            .into_iter()
            .zip(b.1.settings.entries())
    {
        if x != y {
            return Err(differ(if key == "config" {
                "their configurations differ".into()
            } else {
                format!("{key} is {x} in one and {y} in the other")
            }));
        }
    }
    let (sa, sb) = (&a.1.scenarios, &b.1.scenarios);
    if sa.len() != sb.len() {
        return Err(differ(format!(
            "{} scenarios against {}",
            sa.len(),
            sb.len()
        )));
    }
    for (x, y) in sa.iter().zip(sb) {
        let shape = |s: &ScenarioResult| {
            let controllers: Vec<(Kind, Option<u64>)> = s
                .controllers()
                .map(|(k, c)| (k, c.r_weight.map(f64::to_bits)))
                .collect();
            (
                s.control_hz.map(f64::to_bits),
                s.torque_bound.map(f64::to_bits),
                s.probability.map(f64::to_bits),
                controllers,
            )
        };
        if shape(x) != shape(y) {
            return Err(differ(match (x.control_hz, x.torque_bound) {
                (Some(hz), Some(bound)) => format!(
                    "the scenario {} Hz, +-{} has other controllers or control weights",
                    Value::from(hz),
                    Value::from(bound)
                ),
                _ => "a run has other controllers".into(),
            }));
        }
    }
    Ok(())
}

/// Scenario `k` of the merged document: the first file's, with every controller's draws from
/// all files and the summaries and criteria computed again.
fn merge_scenario(
    files: &[(String, CampaignDoc)],
    k: usize,
    settings: &Settings,
) -> Result<ScenarioResult, MergeError> {
    let mut s = files[0].1.scenarios[k].clone();
    s.criteria = None;
    for kind in Kind::all() {
        let slot = s.results.slot_mut(kind);
        if let Some(head) = slot.take() {
            let draws = merged_draws(files, k, kind, settings.draws)?;
            let model = settings.model_loop.is_some();
            *slot = Some(ControllerResult::new(
                head.mode,
                head.r_weight,
                draws,
                model,
            ));
        }
    }
    s.criteria = s
        .criteria_of(&settings.config)
        .map_err(|e| merge_error(e.to_string()))?;
    Ok(s)
}

/// One controller's draws of scenario `k` from every file, in index order; each of the
/// `total` draws exactly once.
fn merged_draws(
    files: &[(String, CampaignDoc)],
    k: usize,
    kind: Kind,
    total: usize,
) -> Result<Vec<DrawResult>, MergeError> {
    let mut slots: Vec<Option<(&DrawResult, &str)>> = vec![None; total];
    for (name, doc) in files {
        let draws = doc.scenarios[k]
            .get(kind)
            .map_or(&[][..], |c| c.draws.as_slice());
        for d in draws {
            let slot = slots.get_mut(d.draw).ok_or_else(|| {
                merge_error(format!(
                    "{name}: draw {} is outside the campaign's {total} draws",
                    d.draw
                ))
            })?;
            if let Some((_, other)) = slot {
                return Err(merge_error(format!(
                    "draw {} is in both {other} and {name}: the slices overlap",
                    d.draw
                )));
            }
            *slot = Some((d, name));
        }
    }
    let missing = missing_ranges(&slots);
    if !missing.is_empty() {
        let list: Vec<String> = missing
            .iter()
            .map(|r| format!("{}..{}", r.start, r.end))
            .collect();
        return Err(merge_error(format!(
            "draws {} (of {}) are in none of the files: a slice is missing",
            list.join(", "),
            kind.key()
        )));
    }
    Ok(slots
        .into_iter()
        .flatten()
        .map(|(d, _)| d.clone())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::job::{run, Hooks};
    use crate::campaign::kind::Selection;
    use crate::campaign::run::ModelRun;
    use crate::campaign::shard::Shard;
    use crate::campaign::spec::CampaignSpec;
    use crate::config::Config;
    use crate::mpc::Disturbances;

    fn spec(draws: usize, shard: Option<Shard>) -> CampaignSpec {
        CampaignSpec {
            cfg: Config::paper(),
            draws,
            seed: 5,
            duration: 1.0,
            scenarios: vec![(50.0, 3.0)],
            probabilities: vec![],
            controllers: "robust,nominal,energy-matched".into(),
            selection: Selection::parse("robust,nominal,energy-matched").unwrap(),
            disturbances: Disturbances::default(),
            tune_draws: 2,
            tune_steps: 2,
            shard,
            model_run: None,
        }
    }

    fn count_loops(spec: &CampaignSpec) -> (CampaignDoc, u64) {
        let n = std::sync::atomic::AtomicU64::new(0);
        let tick = || {
            n.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        let hooks = Hooks {
            tick: &tick,
            stop: &|| false,
        };
        let doc = run(spec, &hooks).unwrap();
        (doc, n.into_inner())
    }

    #[test]
    fn two_slices_merge_into_the_whole_run_and_the_loop_count_is_exact() {
        let whole = spec(3, None);
        let (all, loops) = count_loops(&whole);
        assert_eq!(loops, whole.loops());
        assert!(!all.interrupted);
        assert!(all.draws_run.is_none());
        assert!(!all.to_json().contains("draws_run"));
        let mut files = Vec::new();
        for index in 1..=2 {
            let s = spec(3, Some(Shard { index, count: 2 }));
            let (doc, loops) = count_loops(&s);
            assert_eq!(loops, s.loops(), "slice {index}");
            let name = format!("slice{index}.json");
            let read = CampaignDoc::parse(&name, &doc.to_json()).unwrap();
            files.push((name, read));
        }
        let merged = merge(&files).unwrap();
        assert_eq!(merged.to_json(), all.to_json());
        // The slice without the tuning draws tuned the same weight.
        let r = |d: &CampaignDoc| {
            let matched = d.scenarios[0].get(Kind::EnergyMatched);
            matched.expect("the energy-matched MPC").r_weight
        };
        assert_eq!(r(&files[0].1), r(&files[1].1));

        files.pop();
        let e = merge(&files).unwrap_err().to_string();
        assert!(e.contains("a slice is missing"), "{e}");
        files.push(files[0].clone());
        let e = merge(&files).unwrap_err().to_string();
        assert!(e.contains("overlap"), "{e}");
    }

    #[test]
    fn an_interrupted_run_keeps_its_finished_draws_and_is_marked() {
        let s = spec(4, None);
        let done = std::sync::atomic::AtomicU64::new(0);
        let tick = || {
            done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        // Stop once three closed loops have finished (within the robust MPC's four draws).
        let stop = || done.load(std::sync::atomic::Ordering::Relaxed) >= 3;
        let doc = run(
            &s,
            &Hooks {
                tick: &tick,
                stop: &stop,
            },
        )
        .unwrap();
        assert!(doc.interrupted);
        let robust = doc.scenarios[0].get(Kind::Robust).expect("robust draws");
        // Draws already started when the flag turned finish; none starts after it.
        assert!(robust.draws.len() >= 3, "{}", robust.draws.len());
        assert!(
            doc.scenarios[0].get(Kind::Nominal).is_none(),
            "no nominal draw should start"
        );
        assert_eq!(robust.summary.draws, robust.draws.len());
        assert!(doc.scenarios[0].get(Kind::EnergyMatched).is_none());
        // Every selected controller's count, the unfinished ones too.
        let ran = doc
            .draws_run
            .as_ref()
            .expect("the draws each controller ran");
        assert_eq!(ran.len(), 1);
        assert_eq!(
            (ran[0].control_hz, ran[0].torque_bound),
            (Some(50.0), Some(3.0))
        );
        assert_eq!(ran[0].draws, 4);
        let counts: Vec<(&str, usize)> = ran[0]
            .controllers
            .iter()
            .map(|c| (c.controller.as_str(), c.finished))
            .collect();
        assert_eq!(
            counts,
            [
                ("robust", robust.draws.len()),
                ("nominal", 0),
                ("nominal_energy_matched", 0)
            ]
        );
        let read = CampaignDoc::parse("i.json", &doc.to_json()).unwrap();
        assert!(read.interrupted);
        assert_eq!(read.draws_run, doc.draws_run);
        let e = merge(&[("i.json".into(), read)]).unwrap_err().to_string();
        assert!(e.contains("interrupted"), "{e}");
    }

    /// A small CSTR campaign at p = 0.95: every controller's draws name alpha and beta inside
    /// their supports; each controller's aggregate violation is the one recomputed from the
    /// draws' trajectories (T_R > 140 after a control period); the document has the model's keys
    /// instead of the drivetrain's; two slices merge into the whole run.
    #[test]
    fn a_small_cstr_campaign_runs_and_its_violations_match_its_trajectories() {
        let cfg = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/cstr.toml"
        ))))
        .unwrap();
        let list = "robust,robust-unconstrained,nominal";
        let spec = |shard| CampaignSpec {
            model_run: Some(ModelRun::new(&cfg, 20, 10, Default::default())),
            scenarios: vec![],
            probabilities: vec![0.95],
            controllers: list.into(),
            selection: Selection::parse(list).unwrap(),
            cfg: cfg.clone(),
            ..spec(3, shard)
        };
        let whole = spec(None);
        let (doc, loops) = count_loops(&whole);
        assert_eq!(loops, whole.loops());
        assert_eq!(loops, 9);
        assert_eq!(doc.scenarios.len(), 1);
        let s = &doc.scenarios[0];
        assert_eq!(
            (s.control_hz, s.torque_bound, s.probability),
            (None, None, Some(0.95))
        );
        let keys: Vec<&str> = s.controllers().map(|(k, _)| k.key()).collect();
        assert_eq!(keys, ["robust", "nominal", "robust_unconstrained"]);
        for (kind, c) in s.controllers() {
            let key = kind.key();
            assert_eq!(c.draws.len(), 3, "{key}");
            assert_eq!(c.r_weight, None);
            assert!(c.summary.cost_p95.is_some() && c.summary.energy_mean.is_none());
            let (mut steps, mut over, mut any, mut worst) = (0, 0, 0, 0.0f64);
            for d in &c.draws {
                let (alpha, beta) = (d.parameters["alpha"], d.parameters["beta"]);
                assert!((0.95..=1.05).contains(&alpha), "{key}: alpha {alpha}");
                assert!((0.9..=1.1).contains(&beta), "{key}: beta {beta}");
                let x = &d.trajectory.as_ref().expect("trajectories").x;
                let excess: Vec<f64> = x.iter().map(|x| x[2] - 140.0).collect();
                let n = excess.iter().filter(|e| **e > 0.0).count();
                steps += x.len();
                over += n;
                any += usize::from(n > 0);
                worst = excess.iter().copied().fold(worst, f64::max);
            }
            let v = c.violation.expect("T_R <= 140 measured");
            assert!(
                (v.time_fraction - over as f64 / steps as f64).abs() < 1e-15,
                "{key}"
            );
            assert!((v.draws_fraction - any as f64 / 3.0).abs() < 1e-15, "{key}");
            assert_eq!(v.max_excess, worst.max(0.0), "{key}");
        }
        // The same draws for every controller.
        let drawn = |k: &str| -> Vec<_> {
            let c = s.controller(k).unwrap();
            c.draws.iter().map(|d| d.parameters.clone()).collect()
        };
        assert_eq!(drawn("robust"), drawn("nominal"));
        let json: Value = serde_json::from_str(&doc.to_json()).unwrap();
        for absent in ["duration_s", "disturbances", "tune_draws", "tune_steps"] {
            assert!(json.get(absent).is_none(), "{absent}");
        }
        assert_eq!(json["model_loop"]["model"], "cstr");
        assert_eq!(json["model_loop"]["steps"], 20);
        let d0 = &json["scenarios"][0]["robust"]["draws"][0];
        for absent in ["rest_angle", "energy", "rotated", "trajectory"] {
            assert!(d0.get(absent).is_none(), "{absent}");
        }
        let files: Vec<(String, CampaignDoc)> = (1..=2)
            .map(|index| {
                let (d, _) = count_loops(&spec(Some(Shard { index, count: 2 })));
                let name = format!("cstr{index}.json");
                let read = CampaignDoc::parse(&name, &d.to_json()).unwrap();
                (name, read)
            })
            .collect();
        assert_eq!(merge(&files).unwrap().to_json(), doc.to_json());
    }
}
