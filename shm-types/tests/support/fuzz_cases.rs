//! The case counts and the runner of the fuzz tests (`tests/fuzz.rs` of shm-types and of the
//! controller, which includes this file). Each property runs in two tiers: the short one with
//! every `cargo test` (a fixed, small number of cases), the long one `#[ignore]`d, run with
//! `cargo test --release -p controller fuzz -- --ignored` (and `-p shm-types`), with
//! `GPC_FUZZ_CASES` cases for every property when set, else the property's own default.
//!
//! A panic anywhere in a property is a failure (proptest catches it and shrinks the input); so
//! is one input that takes longer than [`HANG_LIMIT`], the bound on the work per input (a
//! limit far above any input's real cost, so that only a hang or a runaway loop reaches it).
//! At the end each property prints on stderr how many cases and inputs (states, commands,
//! messages: a case may be a sequence of them) it tried.

#![allow(dead_code)]

use proptest::strategy::Strategy;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The environment variable that sets the long tier's cases per property.
pub const CASES_ENV: &str = "GPC_FUZZ_CASES";

/// No single input may take this long: a hang, not a slow input.
pub const HANG_LIMIT: Duration = Duration::from_secs(10);

/// Which tier a test runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tier {
    /// With every `cargo test`: `short` cases.
    Short,
    /// `#[ignore]`d: `GPC_FUZZ_CASES`, else `long`.
    Long,
}

impl Tier {
    /// The cases of a property with these defaults in this tier.
    pub fn cases(self, short: u32, long: u32) -> u32 {
        match self {
            Tier::Short => short,
            Tier::Long => match std::env::var(CASES_ENV) {
                Ok(v) => v
                    .trim()
                    .parse()
                    .unwrap_or_else(|_| panic!("{CASES_ENV}={v:?} is not a number of cases")),
                Err(_) => long,
            },
        }
    }
}

/// Inputs tried by one property, counted by its test function.
#[derive(Debug, Default)]
pub struct Inputs(AtomicU64);

impl Inputs {
    /// Counts `n` more inputs.
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }

    fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// Fails the case if `started` is more than [`HANG_LIMIT`] ago (`what`: the input).
pub fn bounded(started: Instant, what: &str) -> Result<(), TestCaseError> {
    let took = started.elapsed();
    if took > HANG_LIMIT {
        return Err(TestCaseError::fail(format!(
            "{what} took {took:?}, over the {HANG_LIMIT:?} bound on one input"
        )));
    }
    Ok(())
}

/// Runs property `name` over `cases` values of `strategy`: `test` checks one value and counts
/// the inputs it fed into `inputs`. Panics with proptest's minimal failing value if a case
/// fails or panics. Prints the cases and inputs tried, and the time.
pub fn run<S: Strategy>(
    name: &str,
    cases: u32,
    strategy: S,
    test: impl Fn(S::Value, &Inputs) -> Result<(), TestCaseError>,
) where
    S::Value: std::fmt::Debug,
{
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let inputs = Inputs::default();
    let started = Instant::now();
    let result = runner.run(&strategy, |value| {
        let t0 = Instant::now();
        test(value, &inputs)?;
        bounded(t0, "the case")
    });
    let secs = started.elapsed().as_secs_f64();
    if let Err(e) = result {
        panic!("fuzz {name}: {e}");
    }
    eprintln!(
        "fuzz {name}: {cases} cases, {} inputs tried, no failure, {secs:.1} s",
        inputs.get()
    );
}

/// Reads the fields of a message from raw bytes (little-endian, zero past the end).
pub struct Bytes<'a>(pub &'a [u8], pub usize);

impl Bytes<'_> {
    /// The next `N` bytes.
    pub fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        for b in &mut out {
            *b = self.0.get(self.1).copied().unwrap_or(0);
            self.1 += 1;
        }
        out
    }
    /// The next `u64`.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    /// The next `u32`.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    /// The next `f64`, any bit pattern.
    pub fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
}

/// Any f64 for both crates' properties: every bit pattern, the special values, and ordinary
/// ones.
pub fn any_f64() -> impl Strategy<Value = f64> {
    proptest::prop_oneof![
        proptest::prelude::any::<f64>(),
        proptest::prelude::any::<u64>().prop_map(f64::from_bits),
        proptest::sample::select(vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            5e-324,
            1e300,
            -1e300,
            1e9,
            -1e9,
        ]),
        -10.0..10.0f64,
    ]
}
