//! Fuzzed wire messages: random bytes and random field values (any f64 bit pattern, NaN,
//! infinities, huge values, any count, sequence number and status) for every payload's
//! validation and accessors. Never a panic; every refusal names a reason that holds for the
//! message; every accepted message satisfies what its validation promises (finite values,
//! counts within the wire's limits, a model tag that is its name's).
//!
//! Short tier with every `cargo test`; the long one: `cargo test --release -p shm-types fuzz --
//! --ignored` (`GPC_FUZZ_CASES` cases per property).

#[path = "support/fuzz_cases.rs"]
mod fuzz_cases;

use fuzz_cases::{any_f64, run, Bytes, Tier};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use shm_types::{
    fnv1a, validate_channel, CommandRejection, InputPlan, Measurement, ModelTag, ServiceNames,
    SolverStatus, StateRejection, StatusFlags, MAX_CHANNEL_LEN, MAX_INPUTS, MAX_KNOTS,
    MAX_MODEL_NAME, MAX_PLAN_VALUES, MAX_STATES, MIN_KNOTS,
};

/// Sequence numbers: 0, small, huge, any.
fn any_seq() -> impl Strategy<Value = u64> {
    prop_oneof![Just(0u64), 1..100u64, any::<u64>(), Just(u64::MAX)]
}

/// A model tag's fields from raw bytes.
fn read_tag(r: &mut Bytes) -> ModelTag {
    ModelTag {
        id: r.u64(),
        n_states: r.u32(),
        n_inputs: r.u32(),
        name: r.take(),
    }
}

fn drivetrain() -> ModelTag {
    ModelTag::new("drivetrain", 2, 1).unwrap()
}

fn cstr() -> ModelTag {
    ModelTag::new("cstr", 4, 2).unwrap()
}

/// Model tags: the real models' (most messages then reach the value checks), tags made by
/// [`ModelTag::new`] of any name and dimensions, valid tags with one field changed, raw bytes.
fn any_tag() -> impl Strategy<Value = ModelTag> {
    prop_oneof![
        4 => prop::sample::select(vec![drivetrain(), cstr()]),
        1 => ("[a-z\\x00]{1,8}|.{0,30}", 0..=10usize, 0..=6usize)
            .prop_map(|(name, nx, nu)| ModelTag::new(&name, nx, nu).unwrap_or_default()),
        1 => (prop::sample::select(vec![drivetrain(), cstr()]), 0..4usize, any::<u32>(), any::<u8>())
            .prop_map(|(mut t, field, v, b)| {
                match field {
                    0 => t.id ^= 1 << (v % 64),
                    1 => t.n_states = v % 12,
                    2 => t.n_inputs = v % 7,
                    _ => t.name[(v as usize) % MAX_MODEL_NAME] = b,
                }
                t
            }),
        1 => prop::collection::vec(any::<u8>(), 40).prop_map(|b| read_tag(&mut Bytes(&b, 0))),
    ]
}

/// An array of `N` values: one base value everywhere, then up to four entries set to any f64.
fn values<const N: usize>() -> impl Strategy<Value = [f64; N]> {
    (
        prop_oneof![3 => -10.0..10.0f64, 1 => any_f64()],
        prop::collection::vec((0..N, any_f64()), 0..4),
    )
        .prop_map(|(base, pokes)| {
            let mut v = [base; N];
            for (i, x) in pokes {
                v[i] = x;
            }
            v
        })
}

fn measurements() -> impl Strategy<Value = Measurement> {
    let fields = (
        (any_seq(), any_f64(), any::<u64>(), any_seq(), any::<u32>()),
        (
            any::<u32>(),
            any_tag(),
            values::<MAX_STATES>(),
            values::<MAX_INPUTS>(),
        ),
    )
        .prop_map(
            |((seq, plant_time, timestamp_ns, command_seq, flags), (run_id, model, x, u))| {
                Measurement {
                    seq,
                    plant_time,
                    timestamp_ns,
                    command_seq,
                    flags,
                    run_id,
                    model,
                    x,
                    u,
                }
            },
        );
    let raw =
        prop::collection::vec(any::<u8>(), std::mem::size_of::<Measurement>()).prop_map(|b| {
            let mut r = Bytes(&b, 0);
            Measurement {
                seq: r.u64(),
                plant_time: r.f64(),
                timestamp_ns: r.u64(),
                command_seq: r.u64(),
                flags: r.u32(),
                run_id: r.u32(),
                model: read_tag(&mut r),
                x: std::array::from_fn(|_| r.f64()),
                u: std::array::from_fn(|_| r.f64()),
            }
        });
    prop_oneof![4 => fields, 1 => raw]
}

fn ensure(ok: bool, what: impl FnOnce() -> String) -> Result<(), TestCaseError> {
    if ok {
        Ok(())
    } else {
        Err(TestCaseError::fail(what()))
    }
}

/// Every accessor and the validation of one state; the refusal's reason holds, an accepted
/// state is what validation promises.
fn check_measurement(s: &Measurement) -> Result<(), TestCaseError> {
    let (nx, nu) = (s.model.n_states as usize, s.model.n_inputs as usize);
    ensure(
        s.state().len() <= MAX_STATES && s.inputs().len() <= MAX_INPUTS,
        || format!("accessor lengths {} {}", s.state().len(), s.inputs().len()),
    )?;
    ensure(!s.status().to_string().is_empty(), || "empty flags".into())?;
    match s.validate() {
        Ok(()) => {
            ensure(s.seq != 0, || "accepted seq 0".into())?;
            ensure(s.model.is_valid(), || "accepted a bad model tag".into())?;
            ensure((1..=MAX_STATES).contains(&nx), || format!("n_states {nx}"))?;
            ensure((1..=MAX_INPUTS).contains(&nu), || format!("n_inputs {nu}"))?;
            ensure(s.state().len() == nx && s.inputs().len() == nu, || {
                "accessors disagree with the tag".into()
            })?;
            ensure(s.plant_time.is_finite(), || {
                "accepted a non-finite time".into()
            })?;
            ensure(s.state().iter().all(|v| v.is_finite()), || {
                format!("accepted state {:?}", s.state())
            })?;
            ensure(s.inputs().iter().all(|v| v.is_finite()), || {
                format!("accepted inputs {:?}", s.inputs())
            })?;
        }
        Err(r) => {
            ensure(!r.to_string().is_empty(), || {
                format!("{r:?}: empty message")
            })?;
            let holds = match r {
                StateRejection::ZeroSequence => s.seq == 0,
                StateRejection::BadModel => !s.model.is_valid(),
                StateRejection::NonFiniteTime => !s.plant_time.is_finite(),
                StateRejection::NonFiniteState(i) => {
                    (i as usize) < nx && !s.x[i as usize].is_finite()
                }
                StateRejection::NonFiniteInput(i) => {
                    (i as usize) < nu && !s.u[i as usize].is_finite()
                }
            };
            ensure(holds, || format!("refused as {r:?}, which does not hold"))?;
        }
    }
    Ok(())
}

fn measurement(tier: Tier) {
    run(
        "shm-types Measurement",
        tier.cases(2000, 1_000_000),
        measurements(),
        |s, n| {
            n.add(1);
            check_measurement(&s)
        },
    );
}

#[test]
fn fuzz_measurement_validation() {
    measurement(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p shm-types fuzz -- --ignored"]
fn fuzz_measurement_validation_long() {
    measurement(Tier::Long);
}

fn input_plans() -> impl Strategy<Value = InputPlan> {
    let header = prop_oneof![
        4 => (
            (any_seq(), any_seq(), any_f64(), prop_oneof![2 => 1e-3..1.0f64, 1 => any_f64()]),
            (prop_oneof![3 => 0..=70u32, 1 => any::<u32>()], prop_oneof![3 => 0..8u32, 1 => any::<u32>()], any::<u32>()),
            (any_f64(), any_f64(), any_tag()),
        )
            .prop_map(
                |((seq, answers, plan_start, knot_spacing), (n_knots, status, run_id), (solve, est, model))| {
                    InputPlan {
                        seq,
                        answers_state_seq: answers,
                        plan_start,
                        knot_spacing,
                        n_knots,
                        solver_status: status,
                        run_id,
                        reserved: 0,
                        solve_time_us: solve,
                        estimate: est,
                        estimate_low: est,
                        estimate_high: est,
                        ess: est,
                        model,
                        knots: [0.0; MAX_PLAN_VALUES],
                    }
                },
            ),
        1 => prop::collection::vec(any::<u8>(), 128).prop_map(|b| {
            let mut r = Bytes(&b, 0);
            InputPlan {
                seq: r.u64(),
                answers_state_seq: r.u64(),
                plan_start: r.f64(),
                knot_spacing: r.f64(),
                n_knots: r.u32(),
                solver_status: r.u32(),
                run_id: r.u32(),
                reserved: r.u32(),
                solve_time_us: r.f64(),
                estimate: r.f64(),
                estimate_low: r.f64(),
                estimate_high: r.f64(),
                ess: r.f64(),
                model: read_tag(&mut r),
                knots: [0.0; MAX_PLAN_VALUES],
            }
        }),
    ];
    (header, values::<MAX_PLAN_VALUES>()).prop_map(|(mut c, knots)| {
        c.knots = knots;
        c
    })
}

/// Every accessor and the validation of one command.
fn check_input_plan(c: &InputPlan, k: usize) -> Result<(), TestCaseError> {
    let (n, nu) = (c.n_knots as usize, c.n_inputs());
    let plan = c.plan();
    ensure(plan.len() <= MAX_PLAN_VALUES, || {
        format!("plan of {}", plan.len())
    })?;
    ensure(plan.is_empty() || plan.len() == n * nu, || {
        format!("plan of {} values for {n} knots of {nu} inputs", plan.len())
    })?;
    // Any knot index: its values or nothing, never a panic nor another knot's values.
    let knot = c.knot(k);
    ensure(knot.is_empty() || (k < n && knot.len() == nu), || {
        format!("knot({k}) of {n} knots gave {} values", knot.len())
    })?;
    if k < n && !plan.is_empty() {
        let own = &plan[k * nu..(k + 1) * nu];
        ensure(std::ptr::eq(knot, own), || {
            format!("knot({k}) is not its values")
        })?;
    }
    let _ = c.plan_end();
    if let Some(s) = c.status() {
        ensure(
            s.to_u32() == c.solver_status && !s.name().is_empty(),
            || format!("status {s:?} of {}", c.solver_status),
        )?;
    }
    match c.validate() {
        Ok(()) => {
            ensure(c.seq != 0, || "accepted seq 0".into())?;
            ensure(c.model.is_valid(), || "accepted a bad model tag".into())?;
            ensure((MIN_KNOTS..=MAX_KNOTS).contains(&n), || {
                format!("accepted {n} knots")
            })?;
            ensure((1..=MAX_INPUTS).contains(&nu), || {
                format!("accepted {nu} inputs")
            })?;
            ensure(plan.len() == n * nu, || {
                "accepted plan of the wrong length".into()
            })?;
            ensure(c.knot_spacing.is_finite() && c.knot_spacing > 0.0, || {
                format!("accepted spacing {}", c.knot_spacing)
            })?;
            ensure(c.plan_start.is_finite(), || {
                "accepted a non-finite start".into()
            })?;
            ensure(plan.iter().all(|v| v.is_finite()), || {
                "accepted a non-finite knot".into()
            })?;
            ensure(c.status().is_some(), || "accepted an unknown status".into())?;
            for k in 0..n {
                ensure(c.knot(k).len() == nu, || {
                    format!("knot {k} of an accepted plan")
                })?;
            }
        }
        Err(r) => {
            ensure(!r.to_string().is_empty(), || {
                format!("{r:?}: empty message")
            })?;
            let holds = match r {
                CommandRejection::ZeroSequence => c.seq == 0,
                CommandRejection::BadModel => !c.model.is_valid(),
                CommandRejection::KnotCount(k) => {
                    k == c.n_knots && !(MIN_KNOTS..=MAX_KNOTS).contains(&n)
                }
                CommandRejection::KnotSpacing => {
                    !(c.knot_spacing.is_finite() && c.knot_spacing > 0.0)
                }
                CommandRejection::PlanStart => !c.plan_start.is_finite(),
                CommandRejection::NonFiniteKnot(i) => {
                    (i as usize) < n * nu && !c.knots[i as usize].is_finite()
                }
                CommandRejection::UnknownStatus(s) => {
                    s == c.solver_status && SolverStatus::from_u32(s).is_none()
                }
            };
            ensure(holds, || format!("refused as {r:?}, which does not hold"))?;
        }
    }
    Ok(())
}

fn input_plan(tier: Tier) {
    // Any knot index, with those whose product with an input count wraps around.
    let index = prop_oneof![
        3 => 0..70usize,
        1 => any::<usize>(),
        1 => prop::sample::select(vec![1 << 62, 1 << 63, usize::MAX / 3 + 1, usize::MAX]),
    ];
    run(
        "shm-types InputPlan",
        tier.cases(2000, 1_000_000),
        (input_plans(), index),
        |(c, k), n| {
            n.add(1);
            check_input_plan(&c, k)
        },
    );
}

#[test]
fn fuzz_input_plan_validation() {
    input_plan(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p shm-types fuzz -- --ignored"]
fn fuzz_input_plan_validation_long() {
    input_plan(Tier::Long);
}

/// Model tags of any name and dimensions, and raw tags: a tag [`ModelTag::new`] makes is
/// valid and names its model; a valid tag has dimensions within the wire's limits and its
/// name's identity.
fn model_tag(tier: Tier) {
    let names = prop_oneof![
        "[a-z_]{0,30}",
        ".{0,30}",
        "[a-z]{0,4}\\x00[a-z]{0,4}",
        prop::collection::vec(any::<u8>(), 0..30)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ];
    let raw = prop::collection::vec(any::<u8>(), 40).prop_map(|b| read_tag(&mut Bytes(&b, 0)));
    run(
        "shm-types ModelTag",
        tier.cases(2000, 1_000_000),
        ((names, 0..=12usize, 0..=8usize), raw, any::<u32>()),
        |((name, nx, nu), raw, flags), n| {
            n.add(2);
            if let Some(t) = ModelTag::new(&name, nx, nu) {
                ensure(t.is_valid(), || {
                    format!("ModelTag::new({name:?}, {nx}, {nu}) is not valid")
                })?;
                ensure(t.name() == name && t.matches(&t), || {
                    format!("ModelTag::new({name:?}) names {:?}", t.name())
                })?;
                ensure(!t.to_string().is_empty(), || "empty tag text".into())?;
            } else {
                let fits = !name.is_empty()
                    && name.len() <= MAX_MODEL_NAME
                    && !name.contains('\0')
                    && (1..=MAX_STATES).contains(&nx)
                    && (1..=MAX_INPUTS).contains(&nu);
                ensure(!fits, || {
                    format!("ModelTag::new({name:?}, {nx}, {nu}) refused")
                })?;
            }
            for t in [raw, ModelTag::new(&name, nx, nu).unwrap_or(raw)] {
                let _ = (t.name(), t.to_string(), t.matches(&raw));
                if t.is_valid() {
                    ensure(
                        (1..=MAX_STATES).contains(&(t.n_states as usize))
                            && (1..=MAX_INPUTS).contains(&(t.n_inputs as usize))
                            && t.id == fnv1a(t.name().as_bytes()),
                        || format!("{t:?} is valid"),
                    )?;
                }
            }
            // Any status bits print (a known flag by its name), any status value round-trips.
            let f = StatusFlags(flags);
            ensure(!f.to_string().is_empty(), || "empty flags".into())?;
            if let Some(s) = SolverStatus::from_u32(flags) {
                ensure(s.to_u32() == flags, || format!("status {flags}"))?;
            }
            Ok(())
        },
    );
}

#[test]
fn fuzz_model_tag() {
    model_tag(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p shm-types fuzz -- --ignored"]
fn fuzz_model_tag_long() {
    model_tag(Tier::Long);
}

/// Channel names of any text: accepted ones are what the services can be named after.
fn channel(tier: Tier) {
    let names = prop_oneof![
        "[a-z0-9_./-]{0,12}",
        ".{0,12}",
        "[a-z/]{190,210}",
        prop::collection::vec(any::<u8>(), 0..20)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ];
    run(
        "shm-types channel names",
        tier.cases(2000, 200_000),
        names,
        |name, n| {
            n.add(1);
            match ServiceNames::new(&name) {
                Ok(s) => {
                    ensure(validate_channel(&name).is_ok(), || "two answers".into())?;
                    ensure(
                        !name.is_empty()
                            && name.len() <= MAX_CHANNEL_LEN
                            && name
                                .chars()
                                .all(|c| c.is_ascii_alphanumeric() || "_-./".contains(c))
                            && !name.starts_with('/')
                            && !name.ends_with('/')
                            && !name.contains("//"),
                        || format!("accepted channel {name:?}"),
                    )?;
                    ensure(
                        s.state.name.len() <= 255 && s.command.event_name().len() <= 255,
                        || format!("service names of {name:?} too long"),
                    )?;
                }
                Err(e) => ensure(!e.to_string().is_empty(), || {
                    format!("{name:?}: empty message")
                })?,
            }
            Ok(())
        },
    );
}

#[test]
fn fuzz_channel_names() {
    channel(Tier::Short);
}

#[test]
#[ignore = "long fuzz: cargo test --release -p shm-types fuzz -- --ignored"]
fn fuzz_channel_names_long() {
    channel(Tier::Long);
}
