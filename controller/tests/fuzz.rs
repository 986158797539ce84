//! Fuzzed inputs to the controller's public API, in process (no iceoryx2):
//!
//! - **configuration**: the shipped `configs/*.toml` (and the full printed form of the paper's
//!   and the CSTR's) mutated (lines deleted, duplicated, swapped, values replaced by random
//!   numbers, NaN, infinities, huge, negative, strings, arrays, random keys and sections,
//!   truncation, random bytes), small files of random keys, and random text, into
//!   [`Config::from_toml`] and everything that builds typed settings from an accepted one.
//!   Either `Ok` (then the config validates, reads back from its printed form to itself, and
//!   its typed settings hold finite, ordered bounds) or a typed [`ConfigError`] whose message
//!   is not empty.
//! - **the controller cycle** ([`ControllerCycle::on_state`]) of the feed-forward planner, the
//!   drivetrain's robust and adaptive MPC and the CSTR's chance-constrained MPC: sequences of
//!   states out of order, repeated, from restarted plant runs (new run id, sequence numbers
//!   again from 1), stale, of another model, non-finite, huge. Every answer is a valid command
//!   within the input bounds, every refusal a [`StateIssue`] that holds, the counters add up
//!   and never go back.
//! - **the plant core** ([`PlantCore`], built as plant-sim builds it by [`PlantSetup::new`]):
//!   sequences of commands (any sequence numbers and run ids, plans of any length, spacing,
//!   start, values, model) between steps. The applied input is always finite and within the
//!   limits, every refusal a [`PlantRejection`] that holds and is counted.
//! - **telemetry** into the demo's status line ([`StatusSnapshots`], [`status_line`]).
//!
//! Short tier with every `cargo test`; the long one: `cargo test --release -p controller fuzz
//! -- --ignored` (`GPC_FUZZ_CASES` cases per property). Each input is bounded in time
//! ([`fuzz_cases::HANG_LIMIT`]).

#[path = "../../shm-types/tests/support/fuzz_cases.rs"]
mod fuzz_cases;

use controller::config::{Config, ConfigError};
use controller::model::{Cstr, Drivetrain, ModelKind};
use controller::mpc::{Mode, MpcSettings};
use controller::noise::NoiseSpec;
use controller::ocp::Setpoint;
use controller::runtime::cycle::{CycleCounters, StateIssue};
use controller::runtime::planner::model_tag;
use controller::runtime::plant::PlantRejection;
use controller::runtime::plant_loop::{PlantFlags, PlantSetup};
use controller::runtime::reference::ramp;
use controller::runtime::status::{status_line, StatusSnapshots};
use controller::runtime::{
    ControllerCycle, CycleSettings, FeedforwardPlanner, MpcPlanner, Planner,
};
use controller::setup::{time_grid, Expansion, ProblemSettings, Uncertainty};
use fuzz_cases::{any_f64, bounded, run, Bytes, Inputs, Tier};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use shm_types::{
    ControllerTelemetry, InputPlan, Measurement, ModelTag, PlantTelemetry, MAX_KNOTS,
    MAX_PLAN_VALUES, MAX_STATES,
};
use std::time::Instant;

fn ensure(ok: bool, what: impl FnOnce() -> String) -> Result<(), TestCaseError> {
    if ok {
        Ok(())
    } else {
        Err(TestCaseError::fail(what()))
    }
}

// ---------------------------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------------------------

fn configs_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

/// The texts mutated: every shipped config, the paper's and the CSTR's full printed form (every
/// key of every section), and the empty file.
fn seed_texts() -> Vec<String> {
    let mut texts = vec![String::new(), Config::paper().to_toml().unwrap()];
    let mut paths: Vec<_> = std::fs::read_dir(configs_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    paths.sort();
    assert!(paths.len() >= 5, "configs/*.toml: {paths:?}");
    for p in &paths {
        texts.push(std::fs::read_to_string(p).unwrap());
    }
    let cstr = Config::load(Some(&configs_dir().join("cstr.toml"))).unwrap();
    texts.push(cstr.to_toml().unwrap());
    texts
}

/// Every key the printed configurations use, and the section headers.
fn known_keys(texts: &[String]) -> (Vec<String>, Vec<String>) {
    let mut keys = std::collections::BTreeSet::new();
    let mut sections = std::collections::BTreeSet::new();
    for line in texts.iter().flat_map(|t| t.lines()) {
        let line = line.trim();
        if line.starts_with('[') {
            sections.insert(line.to_string());
        } else if let Some((k, _)) = line.split_once('=') {
            if !k.trim_start().starts_with('#') {
                keys.insert(k.trim().to_string());
            }
        }
    }
    (keys.into_iter().collect(), sections.into_iter().collect())
}

/// A TOML value as text: numbers of every kind (NaN, infinities, huge, negative, integers past
/// i64), the choices' spellings, strings, booleans, arrays, tables, a date, broken text.
fn toml_value() -> impl Strategy<Value = String> {
    let float = any_f64().prop_map(|v| {
        if v.is_nan() {
            "nan".to_string()
        } else if v.is_infinite() {
            if v > 0.0 { "inf" } else { "-inf" }.to_string()
        } else {
            format!("{v:?}")
        }
    });
    let word = prop::sample::select(vec![
        "\"box\"",
        "\"clarabel\"",
        "\"smolyak\"",
        "\"tensor\"",
        "\"uniform\"",
        "\"normal\"",
        "\"beta\"",
        "\"gamma\"",
        "\"cstr\"",
        "\"drivetrain\"",
        "\"rest_angle\"",
        "\"alpha\"",
        "\"speed\"",
        "\"T_R\"",
        "\"gaussian\"",
        "\"cantelli\"",
        "\"nodes\"",
        "\"moment\"",
        "\"free\"",
        "\"coupled\"",
        "\"projection\"",
        "\"\"",
        "true",
        "false",
        "[]",
        "{}",
        "[nan, 1.0]",
        "[1.0, 2.0, 3.0, 4.0, 5.0]",
        "[0.0, 1.0]",
        "[[1.0]]",
        "1979-05-27T07:32:00Z",
        "99999999999999999999999",
        "-9223372036854775808",
        "1e999",
        "0x10",
        "1_000",
        "\"unterminated",
        "[1.0,",
    ])
    .prop_map(str::to_string);
    prop_oneof![
        3 => float,
        2 => any::<i64>().prop_map(|i| i.to_string()),
        2 => (0i64..100).prop_map(|i| i.to_string()),
        2 => word,
        1 => "\"[a-zA-Z_ ]{0,12}\"",
        1 => prop::collection::vec(any_f64(), 0..6).prop_map(|v| {
            let items: Vec<String> = v
                .iter()
                .map(|x| if x.is_finite() { format!("{x:?}") } else { "nan".into() })
                .collect();
            format!("[{}]", items.join(", "))
        }),
    ]
}

/// One edit of a configuration text.
#[derive(Clone, Debug)]
enum Edit {
    /// Deletes line `i` (modulo the line count).
    Delete(usize),
    /// Writes line `i` twice.
    Duplicate(usize),
    /// Exchanges two lines.
    Swap(usize, usize),
    /// Replaces the value of line `i` (the whole line if it has no `=`).
    SetValue(usize, String),
    /// Inserts a line before line `i`.
    Insert(usize, String),
    /// Cuts the text at this byte (the nearest character boundary below).
    Truncate(usize),
    /// Inserts these bytes (as UTF-8, invalid sequences replaced) at this byte.
    Bytes(usize, Vec<u8>),
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = text.split_inclusive('\n').map(str::to_string).collect();
    for e in edits {
        let n = lines.len();
        match e {
            Edit::Delete(i) if n > 0 => {
                lines.remove(i % n);
            }
            Edit::Duplicate(i) if n > 0 => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            Edit::Swap(i, j) if n > 0 => lines.swap(i % n, j % n),
            Edit::SetValue(i, v) if n > 0 => {
                let l = &mut lines[i % n];
                *l = match l.split_once('=') {
                    Some((k, _)) => format!("{k}= {v}\n"),
                    None => format!("{v}\n"),
                };
            }
            Edit::Insert(i, l) => lines.insert(i % (n + 1), format!("{l}\n")),
            Edit::Truncate(at) => {
                let mut all = lines.concat();
                let mut cut = at % (all.len() + 1);
                while !all.is_char_boundary(cut) {
                    cut -= 1;
                }
                all.truncate(cut);
                lines = all.split_inclusive('\n').map(str::to_string).collect();
            }
            Edit::Bytes(at, b) => {
                let mut all = lines.concat();
                let mut at = at % (all.len() + 1);
                while !all.is_char_boundary(at) {
                    at -= 1;
                }
                all.insert_str(at, &String::from_utf8_lossy(b));
                lines = all.split_inclusive('\n').map(str::to_string).collect();
            }
            _ => {}
        }
    }
    lines.concat()
}

fn config_texts() -> impl Strategy<Value = String> {
    let seeds = seed_texts();
    let (keys, sections) = known_keys(&seeds);
    let key = prop_oneof![
        4 => prop::sample::select(keys.clone()),
        1 => "[a-z_]{1,10}",
        1 => prop::sample::select(keys.clone()).prop_map(|k| format!("{k}.x")),
    ];
    let section = prop_oneof![
        4 => prop::sample::select(sections.clone()),
        1 => "\\[[a-z_]{1,8}\\]",
        1 => "\\[\\[[a-z_]{1,10}\\]\\]",
    ];
    let line = prop_oneof![
        4 => (key.clone(), toml_value()).prop_map(|(k, v)| format!("{k} = {v}")),
        1 => section.clone(),
        1 => ".{0,20}",
    ];
    let edit = prop_oneof![
        3 => any::<usize>().prop_map(Edit::Delete),
        2 => any::<usize>().prop_map(Edit::Duplicate),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(i, j)| Edit::Swap(i, j)),
        6 => (any::<usize>(), toml_value()).prop_map(|(i, v)| Edit::SetValue(i, v)),
        3 => (any::<usize>(), line.clone()).prop_map(|(i, l)| Edit::Insert(i, l)),
        1 => any::<usize>().prop_map(Edit::Truncate),
        1 => (any::<usize>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, b)| Edit::Bytes(i, b)),
    ];
    let mutated = (
        prop::sample::select(seeds),
        prop::collection::vec(edit, 1..5),
    )
        .prop_map(|(text, edits)| apply(&text, &edits));
    // A small file from scratch: a few sections, each with a few keys of random values.
    let fresh = prop::collection::vec((section, prop::collection::vec(line, 0..4)), 0..4).prop_map(
        |parts| {
            let mut text = String::new();
            for (header, lines) in parts {
                text += &header;
                text.push('\n');
                for l in lines {
                    text += &l;
                    text.push('\n');
                }
            }
            text
        },
    );
    prop_oneof![
        8 => mutated,
        2 => fresh,
        1 => ".{0,200}",
        1 => prop::collection::vec(any::<u8>(), 0..200)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ]
}

/// Bounds of typed settings: finite, ordered.
fn ordered(what: &str, bounds: &[(f64, f64)]) -> Result<(), TestCaseError> {
    ensure(
        bounds
            .iter()
            .all(|(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi),
        || format!("{what} bounds {bounds:?}"),
    )
}

fn typed_error(e: &ConfigError) -> Result<(), TestCaseError> {
    let text = e.to_string();
    ensure(!text.trim().is_empty(), || format!("{e:?}: empty message"))?;
    match e {
        ConfigError::Parse(m) => ensure(!m.trim().is_empty(), || format!("{e:?}")),
        ConfigError::Invalid { key, message } => {
            ensure(!key.is_empty() && !message.trim().is_empty(), || {
                format!("{e:?}")
            })
        }
        ConfigError::Io { .. } => Err(TestCaseError::fail(format!("{e:?} from text"))),
    }
}

/// What builds typed settings from an accepted config of model `M`, as the commands do.
fn model_settings<M, const NX: usize, const NU: usize>(cfg: &Config) -> Result<(), TestCaseError>
where
    M: controller::model::Describe<NX, NU> + controller::model::FromParameters + Copy,
{
    let p = ProblemSettings::<NX, NU>::for_model(cfg);
    ordered("[mpc]", &p.bounds)?;
    ensure(
        p.grid.horizon.is_finite()
            && p.grid.horizon > 0.0
            && (1..MAX_KNOTS).contains(&p.grid.intervals)
            && p.substeps >= 1,
        || format!("[mpc] grid {:?}, {} substeps", p.grid, p.substeps),
    )?;
    let w = &p.weights;
    ensure(
        w.epsilon > 0.0
            && w.epsilon < 1.0
            && w.q
                .iter()
                .chain(&w.r)
                .chain(&w.rate)
                .all(|v| v.is_finite() && *v >= 0.0),
        || format!("[mpc] weights {w:?}"),
    )?;
    let flags = PlantFlags {
        channel: "fuzz/config",
        rest_angle: None,
        seed: None,
        set: &[],
        rate_hz: 1000.0,
        publish_hz: 100.0,
        time_scale: None,
        duration: Some(1.0),
        watchdog_ms: 100.0,
        torque_limit: None,
        process_noise: 0.0,
        noise: NoiseSpec::default(),
        scale: &[],
        record: false,
        hold_until_command: false,
        slow_down: 1.0,
        spin_us: 0.0,
    };
    match PlantSetup::<M, NX, NU>::new(cfg, &flags) {
        Ok(setup) => {
            let u = setup.core.input();
            ensure(u.iter().all(|v| v.is_finite()), || {
                format!("safe input {u:?}")
            })?;
        }
        Err(e) => ensure(!e.to_string().is_empty(), || "empty plant-sim error".into())?,
    }
    Ok(())
}

/// One configuration text: a typed error, or a config whose settings hold.
fn check_config(text: &str) -> Result<(), TestCaseError> {
    let cfg = match Config::from_toml(text) {
        Err(e) => return typed_error(&e),
        Ok(cfg) => cfg,
    };
    cfg.validate()
        .map_err(|e| TestCaseError::fail(format!("accepted, then invalid: {e}")))?;
    let printed = cfg
        .to_toml()
        .map_err(|e| TestCaseError::fail(format!("accepted, not printable: {e}")))?;
    let back = Config::from_toml(&printed)
        .map_err(|e| TestCaseError::fail(format!("its printed form is refused: {e}\n{printed}")))?;
    ensure(back == cfg, || {
        format!("the printed form reads back otherwise:\n{printed}")
    })?;
    let unc = Uncertainty::from_config(&cfg)
        .map_err(|e| TestCaseError::fail(format!("accepted, uncertainty refused: {e}")))?;
    ensure(unc.dists.len() == cfg.uncertain.len(), || {
        "uncertain count".into()
    })?;
    let offline = ProblemSettings::offline(&cfg);
    ordered("[ocp]", &offline.bounds)?;
    let _ = Expansion::propagation(&cfg);
    let grid = time_grid(&cfg);
    ensure(
        grid.steps >= 1 && grid.h.is_finite() && grid.h > 0.0,
        || format!("time grid {grid:?}"),
    )?;
    let u = cfg.constant_input();
    ensure(
        u.len() == cfg.model.inputs().len() && u.iter().all(|v| v.is_finite()),
        || format!("constant input {u:?}"),
    )?;
    ensure(
        cfg.chance_constraints().len() == cfg.constraint.len(),
        || "constraint count".into(),
    )?;
    // Every cross-field rule is the loader's: an accepted config builds its MPC (the box QP
    // with constraints is refused by the loader, not here).
    match cfg.model {
        ModelKind::Drivetrain => {
            MpcSettings::from_config(&cfg)
                .map_err(|e| TestCaseError::fail(format!("accepted, MPC settings refused: {e}")))?;
            model_settings::<Drivetrain, 2, 1>(&cfg)
        }
        ModelKind::Cstr => {
            MpcSettings::<Cstr, Setpoint<4>, 4, 2>::for_model(&cfg)
                .map_err(|e| TestCaseError::fail(format!("accepted, MPC settings refused: {e}")))?;
            model_settings::<Cstr, 4, 2>(&cfg)
        }
    }
}

fn config(tier: Tier) {
    run(
        "controller config",
        tier.cases(500, 100_000),
        config_texts(),
        |text, n| {
            n.add(1);
            check_config(&text)
        },
    );
}

#[test]
fn fuzz_config_from_toml() {
    config(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_config_from_toml_long() {
    config(Tier::Long);
}

// ---------------------------------------------------------------------------------------------
// The controller cycle
// ---------------------------------------------------------------------------------------------

/// How one state of a sequence is made from the previous one.
#[derive(Clone, Debug)]
struct StateStep {
    /// 0: the next seq; 1: the same again; 2: backwards; 3: a jump ahead; 4: seq 0; 5:
    /// u64::MAX; 6: a restarted plant (new run id, seq from 1, time from 0); 7: run id 0.
    seq: u8,
    jump: u64,
    /// 0: on time; 1: stale; 2: stamped after it was received; 3: stamped 0, received now.
    age: u8,
    /// 0: advancing plant time; 1: the same; 2: backwards; 3: any f64.
    time: u8,
    any_time: f64,
    /// Changes of the state: (index, 0 replace / 1 add / 2 scale, value).
    pokes: Vec<(usize, u8, f64)>,
    /// Another model's tag (0: the planner's).
    other_model: u8,
}

fn state_steps() -> impl Strategy<Value = Vec<StateStep>> {
    let step = (
        (
            prop_oneof![6 => Just(0u8), 1 => 1..8u8],
            any::<u64>(),
            prop_oneof![6 => Just(0u8), 1 => 1..4u8],
        ),
        (prop_oneof![6 => Just(0u8), 1 => 1..4u8], any_f64()),
        prop::collection::vec(
            (
                0..MAX_STATES,
                0..3u8,
                prop_oneof![3 => -1.0..1.0f64, 1 => any_f64()],
            ),
            0..3,
        ),
        prop_oneof![12 => Just(0u8), 1 => 1..4u8],
    )
        .prop_map(
            |((seq, jump, age), (time, any_time), pokes, other_model)| StateStep {
                seq,
                jump,
                age,
                time,
                any_time,
                pokes,
                other_model,
            },
        );
    prop::collection::vec(step, 1..24)
}

/// The planners fuzzed, with the state a sequence starts from and the input bounds.
#[derive(Clone, Copy, Debug)]
enum Which {
    Feedforward,
    Robust,
    Adaptive,
    Cstr,
}

fn cstr_config() -> Config {
    Config::load(Some(&configs_dir().join("cstr.toml"))).unwrap()
}

fn planner(which: Which) -> (Box<dyn Planner>, Vec<(f64, f64)>) {
    let paper = Config::paper();
    let torque = vec![(paper.mpc.torque_min, paper.mpc.torque_max)];
    match which {
        Which::Feedforward => (Box::new(FeedforwardPlanner::from_config(&paper)), torque),
        Which::Robust => (
            Box::new(MpcPlanner::from_config(&paper, Mode::Robust).unwrap()),
            torque,
        ),
        Which::Adaptive => (
            Box::new(MpcPlanner::from_config(&paper, Mode::Adaptive).unwrap()),
            torque,
        ),
        Which::Cstr => {
            let cfg = cstr_config();
            let bounds = ProblemSettings::<4, 2>::for_model(&cfg).bounds.to_vec();
            let p =
                MpcPlanner::<Cstr, Setpoint<4>, 4, 2, 4, 5>::for_model(&cfg, Mode::Robust).unwrap();
            (Box::new(p), bounds)
        }
    }
}

/// A plausible state at plant time `t`: on the drivetrain's ramp, or the CSTR's start.
fn base_state(which: Which, t: f64) -> Vec<f64> {
    match which {
        Which::Cstr => vec![0.8, 0.5, 134.14, 130.0],
        _ => {
            let r = ramp(t);
            vec![r.angle, r.speed]
        }
    }
}

const MS: u64 = 1_000_000;

/// Feeds one sequence of states to a cycle of `which`, checking every answer and refusal.
fn check_cycle(which: Which, steps: &[StateStep], n: &Inputs) -> Result<(), TestCaseError> {
    let (p, bounds) = planner(which);
    let tag = p.model();
    let settings = CycleSettings {
        budget_ns: 5 * MS,
        max_state_age_ns: 50 * MS,
        run_id: 7,
    };
    let mut cycle = ControllerCycle::new(p, settings);
    let dt = if matches!(which, Which::Cstr) {
        0.005
    } else {
        0.01
    };
    let (mut seq, mut run_id, mut t, mut now) = (0u64, 1u32, 0.0f64, 1_000 * MS);
    let mut last_cmd_seq = 0u64;
    let mut before = *cycle.counters();
    for (i, step) in steps.iter().enumerate() {
        n.add(1);
        match step.seq {
            0 => seq = seq.wrapping_add(1),
            1 => {}
            2 => seq = seq.saturating_sub(1 + step.jump % 5),
            3 => seq = seq.saturating_add(step.jump),
            4 => seq = 0,
            5 => seq = u64::MAX,
            6 => {
                run_id = run_id.wrapping_add(1).max(1);
                seq = 1;
                t = 0.0;
            }
            _ => run_id = 0,
        }
        t = match step.time {
            0 => t + dt,
            1 => t,
            2 => t - 10.0 * dt,
            _ => step.any_time,
        };
        now += 10 * MS;
        let (timestamp_ns, recv_ns) = match step.age {
            0 => (now - MS, now),
            1 => (now - 200 * MS, now),
            2 => (now + 5 * MS, now),
            _ => (0, now),
        };
        let mut x = base_state(which, if t.is_finite() { t } else { 0.0 });
        let nx = x.len();
        for &(j, how, v) in &step.pokes {
            let j = j % nx;
            match how {
                0 => x[j] = v,
                1 => x[j] += v,
                _ => x[j] *= v,
            }
        }
        let model = match step.other_model {
            0 => tag,
            1 => ModelTag::new("drivetrain", 2, 1).unwrap(),
            2 => ModelTag::new("cstr", 4, 2).unwrap(),
            _ => ModelTag::new("decay", 1, 1).unwrap(),
        };
        let mut s = Measurement {
            seq,
            plant_time: t,
            timestamp_ns,
            run_id,
            model,
            ..Measurement::default()
        };
        s.x[..nx].copy_from_slice(&x);
        let t0 = Instant::now();
        let answer = cycle.on_state(&s, recv_ns).copied();
        bounded(t0, &format!("state {i} {s:?}"))?;
        let k = *cycle.counters();
        match answer {
            Ok(cmd) => {
                ensure(cmd.validate().is_ok(), || {
                    format!("invalid command {cmd:?}")
                })?;
                ensure(cmd.model.matches(&tag), || {
                    "command of another model".into()
                })?;
                ensure(cmd.answers_state_seq == s.seq, || {
                    "answers another state".into()
                })?;
                ensure(cmd.seq > last_cmd_seq, || {
                    format!("command seq {} after {last_cmd_seq}", cmd.seq)
                })?;
                last_cmd_seq = cmd.seq;
                ensure(s.validate().is_ok() && s.model.matches(&tag), || {
                    format!("answered a state it should refuse: {s:?}")
                })?;
                let nu = cmd.n_inputs();
                for (v, j) in cmd.plan().iter().zip((0..nu).cycle()) {
                    let (lo, hi) = bounds[j];
                    let slack = 1e-6 * (hi - lo);
                    ensure(*v >= lo - slack && *v <= hi + slack, || {
                        format!("input {j} = {v} outside [{lo}, {hi}]: {cmd:?}")
                    })?;
                }
            }
            Err(issue) => {
                ensure(!issue.to_string().is_empty(), || {
                    format!("{issue:?}: empty message")
                })?;
                let holds = match issue {
                    StateIssue::Invalid(r) => s.validate() == Err(r),
                    StateIssue::WrongModel { plant, .. } => {
                        plant == s.model && !s.model.matches(&tag)
                    }
                    StateIssue::OutOfOrder { seq, last } => seq == s.seq && seq <= last,
                    StateIssue::Stale { age_ns } => age_ns > settings.max_state_age_ns,
                    StateIssue::NoPlan => k.plans_unbridged == before.plans_unbridged + 1,
                };
                ensure(holds, || {
                    format!("refused as {issue:?}, which does not hold: {s:?}")
                })?;
            }
        }
        // Counters never go back, and every state received is answered, refused or unbridged.
        let pairs = counter_pairs(&before, &k);
        ensure(pairs.iter().all(|(a, b)| b >= a), || {
            format!("a counter went back: {before:?} -> {k:?}")
        })?;
        ensure(k.states_received == i as u64 + 1, || {
            "states_received".into()
        })?;
        ensure(
            k.states_received == k.commands_sent + k.states_rejected() + k.plans_unbridged,
            || format!("counters do not add up: {k:?}"),
        )?;
        before = k;
    }
    Ok(())
}

fn counter_pairs(a: &CycleCounters, b: &CycleCounters) -> Vec<(u64, u64)> {
    vec![
        (a.states_received, b.states_received),
        (a.states_missed, b.states_missed),
        (a.states_rejected_invalid, b.states_rejected_invalid),
        (a.states_rejected_order, b.states_rejected_order),
        (a.states_rejected_stale, b.states_rejected_stale),
        (a.commands_sent, b.commands_sent),
        (a.plans_failed, b.plans_failed),
        (a.plans_late, b.plans_late),
        (a.plans_unbridged, b.plans_unbridged),
        (a.plans_infeasible, b.plans_infeasible),
        (a.plans_softened, b.plans_softened),
        (a.plant_restarts, b.plant_restarts),
    ]
}

fn cycle(which: Which, tier: Tier, short: u32, long: u32) {
    run(
        &format!("controller cycle ({which:?})"),
        tier.cases(short, long),
        state_steps(),
        |steps, n| check_cycle(which, &steps, n),
    );
}

#[test]
fn fuzz_cycle_feedforward() {
    cycle(Which::Feedforward, Tier::Short, 500, 50_000);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_cycle_feedforward_long() {
    cycle(Which::Feedforward, Tier::Long, 500, 50_000);
}

#[test]
fn fuzz_cycle_robust_mpc() {
    cycle(Which::Robust, Tier::Short, 48, 3_000);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_cycle_robust_mpc_long() {
    cycle(Which::Robust, Tier::Long, 48, 3_000);
}

#[test]
fn fuzz_cycle_adaptive_mpc() {
    cycle(Which::Adaptive, Tier::Short, 24, 1_000);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_cycle_adaptive_mpc_long() {
    cycle(Which::Adaptive, Tier::Long, 24, 1_000);
}

#[test]
fn fuzz_cycle_cstr_mpc() {
    cycle(Which::Cstr, Tier::Short, 16, 1_000);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_cycle_cstr_mpc_long() {
    cycle(Which::Cstr, Tier::Long, 16, 1_000);
}

// ---------------------------------------------------------------------------------------------
// The plant core
// ---------------------------------------------------------------------------------------------

/// One event of a plant's run.
#[derive(Clone, Debug)]
enum PlantEvent {
    /// A command made from the previous one.
    Command(CommandStep),
    /// This many plant steps, the wall clock advancing this many ms per step.
    Steps(u32, u64),
    /// A published state.
    Measure,
}

#[derive(Clone, Debug)]
struct CommandStep {
    /// 0: the next seq; 1: the same; 2: backwards; 3: a restarted controller (new run id,
    /// seq from 1); 4: seq 0; 5: u64::MAX; 6: any.
    seq: u8,
    any_seq: u64,
    /// Plan start: 0 at the plant's time, 1 in the past, 2 in the future, 3 any f64.
    start: u8,
    any_start: f64,
    spacing: f64,
    n_knots: u32,
    /// Knot values: a base value (a fraction of the limits' span, may be far outside them)
    /// and single entries set to any f64.
    base: f64,
    pokes: Vec<(usize, f64)>,
    status: u32,
    other_model: u8,
}

fn plant_events() -> impl Strategy<Value = Vec<PlantEvent>> {
    let command = (
        (prop_oneof![6 => Just(0u8), 1 => 1..7u8], any::<u64>()),
        (
            0..4u8,
            any_f64(),
            prop_oneof![4 => 1e-3..0.5f64, 1 => any_f64()],
        ),
        (
            prop_oneof![4 => 2..=21u32, 1 => 0..=70u32, 1 => any::<u32>()],
            prop_oneof![3 => -3.0..3.0f64, 1 => any_f64()],
        ),
        prop::collection::vec((0..MAX_PLAN_VALUES, any_f64()), 0..3),
        (
            prop_oneof![4 => 0..7u32, 1 => any::<u32>()],
            prop_oneof![12 => Just(0u8), 1 => 1..3u8],
        ),
    )
        .prop_map(
            |(
                (seq, any_seq),
                (start, any_start, spacing),
                (n_knots, base),
                pokes,
                (status, other_model),
            )| {
                PlantEvent::Command(CommandStep {
                    seq,
                    any_seq,
                    start,
                    any_start,
                    spacing,
                    n_knots,
                    base,
                    pokes,
                    status,
                    other_model,
                })
            },
        );
    let event = prop_oneof![
        3 => command,
        3 => (1..60u32, prop_oneof![3 => Just(1u64), 1 => 0..500u64]).prop_map(|(k, ms)| PlantEvent::Steps(k, ms)),
        1 => Just(PlantEvent::Measure),
    ];
    prop::collection::vec(event, 1..30)
}

/// Feeds one run of commands and steps to a plant of model `M` built by plant-sim's setup,
/// with `torque_limit` for the drivetrain.
fn check_plant<M, const NX: usize, const NU: usize>(
    cfg: &Config,
    torque_limit: Option<f64>,
    events: &[PlantEvent],
    n: &Inputs,
) -> Result<(), TestCaseError>
where
    M: controller::model::Describe<NX, NU> + controller::model::FromParameters + Copy,
{
    let flags = PlantFlags {
        channel: "fuzz/plant",
        rest_angle: None,
        seed: None,
        set: &[],
        rate_hz: 1000.0,
        publish_hz: 100.0,
        time_scale: None,
        duration: None,
        watchdog_ms: 100.0,
        torque_limit,
        process_noise: 0.0,
        noise: NoiseSpec::default(),
        scale: &[],
        record: false,
        hold_until_command: false,
        slow_down: 1.0,
        spin_us: 0.0,
    };
    let mut plant = PlantSetup::<M, NX, NU>::new(cfg, &flags)
        .map_err(|e| TestCaseError::fail(format!("plant setup: {e}")))?
        .core;
    let limits: [(f64, f64); NU] = match cfg.model {
        ModelKind::Drivetrain => {
            let l = torque_limit.unwrap_or(10.0);
            [(-l, l); NU]
        }
        _ => ProblemSettings::<NX, NU>::for_model(cfg).bounds,
    };
    let tag = model_tag::<M, NX, NU>();
    let (mut seq, mut run_id, mut now) = (0u64, 1u32, 0u64);
    for (i, e) in events.iter().enumerate() {
        let t0 = Instant::now();
        match e {
            PlantEvent::Command(c) => {
                n.add(1);
                match c.seq {
                    0 => seq = seq.wrapping_add(1),
                    1 => {}
                    2 => seq = seq.saturating_sub(1 + c.any_seq % 5),
                    3 => {
                        run_id = run_id.wrapping_add(1).max(1);
                        seq = 1;
                    }
                    4 => seq = 0,
                    5 => seq = u64::MAX,
                    _ => seq = c.any_seq,
                }
                let t = plant.time();
                let plan_start = match c.start {
                    0 => t,
                    1 => t - 0.5,
                    2 => t + 0.5,
                    _ => c.any_start,
                };
                let model = match c.other_model {
                    0 => tag,
                    1 => ModelTag::new("drivetrain", 2, 1).unwrap(),
                    _ => ModelTag::new("cstr", 4, 2).unwrap(),
                };
                let mut cmd = InputPlan {
                    seq,
                    answers_state_seq: plant.counters().states_published,
                    plan_start,
                    knot_spacing: c.spacing,
                    n_knots: c.n_knots,
                    solver_status: c.status,
                    run_id,
                    model,
                    ..InputPlan::default()
                };
                for (j, v) in cmd.knots.iter_mut().enumerate() {
                    let (lo, hi) = limits[j % NU];
                    *v = 0.5 * (lo + hi) + c.base * 0.5 * (hi - lo);
                }
                for &(j, v) in &c.pokes {
                    cmd.knots[j] = v;
                }
                let held = plant.held_seq();
                let k0 = *plant.counters();
                match plant.accept(&cmd, now) {
                    Ok(()) => {
                        ensure(cmd.validate().is_ok() && cmd.model.matches(&tag), || {
                            format!("accepted {cmd:?}")
                        })?;
                        ensure(plant.held_seq() == cmd.seq, || "not held".into())?;
                        ensure(
                            plant.counters().commands_received == k0.commands_received + 1,
                            || "accepted, not counted".into(),
                        )?;
                    }
                    Err(r) => {
                        ensure(!r.to_string().is_empty(), || {
                            format!("{r:?}: empty message")
                        })?;
                        let k = plant.counters();
                        let holds = match r {
                            PlantRejection::Invalid(why) => {
                                cmd.validate() == Err(why)
                                    && k.rejected_invalid == k0.rejected_invalid + 1
                            }
                            PlantRejection::WrongModel { controller, .. } => {
                                controller == cmd.model
                                    && !cmd.model.matches(&tag)
                                    && k.rejected_invalid == k0.rejected_invalid + 1
                            }
                            PlantRejection::NotNewer { seq, held: h } => {
                                seq == cmd.seq
                                    && h == held
                                    && seq <= h
                                    && k.rejected_not_newer == k0.rejected_not_newer + 1
                            }
                        };
                        ensure(holds, || {
                            format!("refused as {r:?}, which does not hold: {cmd:?}")
                        })?;
                        ensure(plant.held_seq() == held, || {
                            "a refused command is held".into()
                        })?;
                        ensure(k.commands_received == k0.commands_received, || {
                            "counted".into()
                        })?;
                    }
                }
            }
            PlantEvent::Steps(k, ms) => {
                for _ in 0..*k {
                    n.add(1);
                    now += ms * MS;
                    let u = plant.step(now);
                    ensure(u == plant.input(), || "applied input".into())?;
                    for (j, (v, (lo, hi))) in u.iter().zip(limits).enumerate() {
                        ensure(v.is_finite() && *v >= lo && *v <= hi, || {
                            format!("applied input {j} = {v} outside [{lo}, {hi}] after event {i}")
                        })?;
                    }
                }
                ensure(plant.time().is_finite(), || "plant time".into())?;
            }
            PlantEvent::Measure => {
                n.add(1);
                let s = plant.measure(now, [0.0; NX], shm_types::StatusFlags::NONE, 3);
                ensure(
                    s.seq == plant.counters().states_published && s.model == tag,
                    || format!("state {s:?}"),
                )?;
                ensure(
                    s.inputs()
                        .iter()
                        .zip(limits)
                        .all(|(v, (lo, hi))| *v >= lo && *v <= hi),
                    || format!("published input {:?}", s.inputs()),
                )?;
            }
        }
        bounded(t0, &format!("event {i}"))?;
    }
    Ok(())
}

fn plant(tier: Tier) {
    let paper = Config::paper();
    let cstr = cstr_config();
    let limit = prop_oneof![Just(None), (1e-3..100.0f64).prop_map(Some)];
    run(
        "plant core",
        tier.cases(500, 50_000),
        (any::<bool>(), limit, plant_events()),
        |(drivetrain, limit, events), n| {
            if drivetrain {
                check_plant::<Drivetrain, 2, 1>(&paper, limit, &events, n)
            } else {
                check_plant::<Cstr, 4, 2>(&cstr, None, &events, n)
            }
        },
    );
}

#[test]
fn fuzz_plant_core() {
    plant(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_plant_core_long() {
    plant(Tier::Long);
}

// ---------------------------------------------------------------------------------------------
// Telemetry
// ---------------------------------------------------------------------------------------------

fn plant_telemetry(b: &[u8]) -> PlantTelemetry {
    let mut r = Bytes(b, 0);
    PlantTelemetry {
        plant_time: r.f64(),
        steps: r.u64(),
        states_published: r.u64(),
        commands_received: r.u64(),
        commands_rejected: r.u64(),
        overruns: r.u64(),
        watchdog_events: r.u64(),
        round_trip_p50_us: r.f64(),
        round_trip_p99_us: r.f64(),
        flags: r.u32(),
        reserved: r.u32(),
        model: ModelTag {
            id: r.u64(),
            n_states: r.u32(),
            n_inputs: r.u32(),
            name: r.take(),
        },
        x: std::array::from_fn(|_| r.f64()),
        u: std::array::from_fn(|_| r.f64()),
    }
}

fn controller_telemetry(b: &[u8]) -> ControllerTelemetry {
    let mut r = Bytes(b, 0);
    ControllerTelemetry {
        plant_time: r.f64(),
        states_received: r.u64(),
        states_rejected: r.u64(),
        commands_sent: r.u64(),
        plans_failed: r.u64(),
        plans_late: r.u64(),
        cycle_p50_us: r.f64(),
        cycle_p99_us: r.f64(),
        cycle_max_us: r.f64(),
        plans_softened: r.u64(),
        plans_infeasible: r.u64(),
    }
}

/// Raw telemetry bytes, with small counts and ordinary times mixed in so that pairs are found.
fn telemetry_bytes(len: usize) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        prop::collection::vec(any::<u8>(), len),
        prop::collection::vec(prop_oneof![Just(0u8), Just(0xffu8), 0..4u8], len),
    ]
}

/// Any telemetry of both processes into the demo's status line: a pair is always a plant
/// sample not after the controller's last answered state, and the line is written for any
/// values (counts of any size, NaN, infinities).
fn telemetry(tier: Tier) {
    let plant_len = std::mem::size_of::<PlantTelemetry>();
    let ctl_len = std::mem::size_of::<ControllerTelemetry>();
    let sample = prop_oneof![
        3 => (telemetry_bytes(plant_len), 0..5u8).prop_map(|(b, t)| (true, b, t)),
        1 => (telemetry_bytes(ctl_len), 0..5u8).prop_map(|(b, t)| (false, b, t)),
    ];
    run(
        "demo telemetry",
        tier.cases(500, 5_000),
        (
            prop::collection::vec(sample, 1..40),
            prop::option::of(any_f64()),
            any::<bool>(),
        ),
        |(samples, r1, cstr), n| {
            let mut snaps = StatusSnapshots::new();
            let model = if cstr {
                ModelKind::Cstr
            } else {
                ModelKind::Drivetrain
            };
            for (is_plant, bytes, time) in samples {
                n.add(1);
                if is_plant {
                    let mut p = plant_telemetry(&bytes);
                    if time > 0 {
                        p.plant_time = f64::from(time);
                    }
                    snaps.push_plant(p);
                } else {
                    let mut c = controller_telemetry(&bytes);
                    if time > 0 {
                        c.plant_time = f64::from(time);
                    }
                    snaps.set_controller(c);
                }
                if let Some((p, c)) = snaps.pair() {
                    ensure(p.plant_time <= c.plant_time, || {
                        format!("paired plant time {} after {}", p.plant_time, c.plant_time)
                    })?;
                    let line = status_line(p, c, model, r1, None);
                    ensure(!line.is_empty(), || "empty status line".into())?;
                    // The plant's skipped periods and the controller's plans, as they are.
                    let field = |key: &str| -> Result<String, TestCaseError> {
                        line.split(key)
                            .nth(1)
                            .and_then(|s| s.split_whitespace().next())
                            .map(str::to_string)
                            .ok_or_else(|| TestCaseError::fail(format!("no {key} in {line:?}")))
                    };
                    let skipped = field("periods skipped=")?;
                    let plans = field("plans late/softened/failed=")?;
                    let want = format!("{}/{}/{}", c.plans_late, c.plans_softened, c.plans_failed);
                    ensure(skipped == p.overruns.to_string() && plans == want, || {
                        format!(
                            "skipped={skipped} plans={plans} of {} overruns and {want}",
                            p.overruns
                        )
                    })?;
                }
            }
            Ok(())
        },
    );
}

#[test]
fn fuzz_demo_telemetry() {
    telemetry(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p controller fuzz -- --ignored"]
fn fuzz_demo_telemetry_long() {
    telemetry(Tier::Long);
}
