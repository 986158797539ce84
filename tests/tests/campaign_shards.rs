//! `controller campaign --shard K/N` and `controller campaign-merge`: four slices merged give
//! the very file one run over all draws writes (draws, summaries, criteria, the energy-matched
//! weight); slices that overlap, miss or differ in settings are refused with exit 2.

use controller::campaign::Kind;
use std::path::{Path, PathBuf};
use std::time::Duration;
use system_tests::*;

const LONG: Duration = Duration::from_secs(600);

/// A small campaign with every controller (so that the energy-matched tuning and the adaptive
/// criteria are merged too) and noise (so that the per-draw noise seeds matter).
const CAMPAIGN: [&str; 16] = [
    "campaign",
    "--draws",
    "9",
    "--duration",
    "2",
    "--scenario",
    "50:3",
    "--controllers",
    "robust,nominal,energy-matched,adaptive,oracle",
    "--tune-draws",
    "3",
    "--tune-steps",
    "2",
    "--angle-noise",
    "0.001",
    "--speed-noise=0.01",
];

fn campaign(extra: &[&str], out: &Path) {
    let mut args: Vec<&str> = CAMPAIGN.to_vec();
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    let (s, err) = run_to_end(&bin("controller"), &args, LONG);
    assert!(s.success(), "campaign {extra:?}: {s}\n{err}");
}

fn merge(files: &[&PathBuf], out: &Path, plot: Option<&Path>) -> (Option<i32>, String) {
    let mut args = vec!["campaign-merge".to_string()];
    args.extend(files.iter().map(|f| f.display().to_string()));
    args.extend(["--out".into(), out.display().to_string()]);
    if let Some(p) = plot {
        args.extend(["--plot".into(), p.display().to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (s, err) = run_to_end(&bin("controller"), &args, LONG);
    (s.code(), err)
}

#[test]
fn four_shards_merged_give_the_same_json_as_one_run() {
    let dir = scratch_dir("campaign-shards");
    let whole = dir.join("whole.json");
    campaign(&[], &whole);
    let shards: Vec<PathBuf> = (1..=4)
        .map(|k| dir.join(format!("shard{k}.json")))
        .collect();
    for (k, path) in shards.iter().enumerate() {
        campaign(&["--shard", &format!("{}/4", k + 1)], path);
    }
    let merged = dir.join("merged.json");
    let svg = dir.join("merged.svg");
    // In any order.
    let order = [&shards[2], &shards[0], &shards[3], &shards[1]];
    let (code, err) = merge(&order, &merged, Some(&svg));
    assert_eq!(code, Some(0), "{err}");

    let (a, b) = (read_json(&whole), read_json(&merged));
    assert_eq!(a, b, "merged:\n{b:#}\nwhole:\n{a:#}");
    let text = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(text(&whole), text(&merged), "not byte-identical");
    // What the equality covers: all draws of every controller, the criteria, the tuned R.
    let a = read_campaign(&whole);
    let s = &a.scenarios[0];
    for c in [
        "robust",
        "nominal",
        "nominal_energy_matched",
        "adaptive",
        "oracle",
    ] {
        let result = s
            .controller(c)
            .unwrap_or_else(|| panic!("no {c} in {s:#?}"));
        let index: Vec<usize> = result.draws.iter().map(|d| d.draw).collect();
        assert_eq!(index, (0..9).collect::<Vec<usize>>(), "{c}");
        assert_eq!(result.summary.draws, 9, "{c}");
    }
    assert!(s.criteria.is_some(), "{s:#?}");
    let matched = s.get(Kind::EnergyMatched).expect("energy-matched");
    assert_ne!(matched.r_weight, Some(1.0));
    assert!(a.shard.is_none());
    // Each slice has its part and says which it is.
    let slice = read_campaign(&shards[1]);
    let info = slice.shard.expect("the slice says which it is");
    assert_eq!(info.index, 2);
    assert_eq!((info.first, info.end), (2, 4));
    let robust = slice.scenarios[0].get(Kind::Robust).expect("robust draws");
    assert_eq!(robust.draws.len(), 2);
    assert!(text(&svg).starts_with("<svg"));

    // Refused: a missing slice, an overlap, a slice of another campaign.
    let bad = dir.join("bad.json");
    let (code, err) = merge(&[&shards[0], &shards[1], &shards[3]], &bad, None);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("draws 4..6") && err.contains("missing"),
        "{err}"
    );
    let (code, err) = merge(
        &[&shards[0], &shards[1], &shards[2], &shards[3], &shards[1]],
        &bad,
        None,
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("overlap"), "{err}");
    let other = dir.join("other-seed.json");
    campaign(&["--shard", "3/4", "--seed", "2"], &other);
    let (code, err) = merge(&[&shards[0], &shards[1], &other, &shards[3]], &bad, None);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("seed"), "{err}");
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
