//! `wire-layout`: prints the wire's layout as JSON, for clients in other languages to check
//! their declarations against (`clients/python/tests/test_wire.py` does).
//!
//! For every payload type: its iceoryx2 type name, size, alignment, and each field's name,
//! offset and size in declaration order; then the constants, status flags, solver statuses and
//! service-name suffixes of `shm-types`.

use shm_types::{
    ControllerTelemetry, InputPlan, Measurement, ModelTag, PlantTelemetry, ServiceNames,
    SolverStatus, StatusFlags, ZeroCopySend, DEFAULT_CHANNEL, MAX_CHANNEL_LEN, MAX_INPUTS,
    MAX_KNOTS, MAX_LISTENERS, MAX_MODEL_NAME, MAX_NODES, MAX_NOTIFIERS, MAX_PLAN_VALUES,
    MAX_PUBLISHERS, MAX_STATES, MAX_SUBSCRIBERS, MIN_KNOTS,
};

/// One field: name, offset, size.
struct Field {
    name: &'static str,
    offset: usize,
    size: usize,
}

/// One payload type.
struct Layout {
    rust_name: &'static str,
    type_name: String,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

/// The layout of `$t` with the listed fields, by `offset_of!` and the fields' own sizes.
macro_rules! layout {
    ($t:ty, [$($f:ident),* $(,)?]) => {{
        let v = <$t>::default();
        Layout {
            rust_name: stringify!($t),
            // SAFETY: `type_name` only returns the name given by `#[type_name]`.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() }.to_string(),
            size: std::mem::size_of::<$t>(),
            align: std::mem::align_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($f),
                offset: std::mem::offset_of!($t, $f),
                size: std::mem::size_of_val(&v.$f),
            }),*],
        }
    }};
}

fn layouts() -> Vec<Layout> {
    vec![
        layout!(ModelTag, [id, n_states, n_inputs, name]),
        layout!(
            Measurement,
            [
                seq,
                plant_time,
                timestamp_ns,
                command_seq,
                flags,
                run_id,
                model,
                x,
                u
            ]
        ),
        layout!(
            InputPlan,
            [
                seq,
                answers_state_seq,
                plan_start,
                knot_spacing,
                n_knots,
                solver_status,
                run_id,
                reserved,
                solve_time_us,
                estimate,
                estimate_low,
                estimate_high,
                ess,
                model,
                knots
            ]
        ),
        layout!(
            PlantTelemetry,
            [
                plant_time,
                steps,
                states_published,
                commands_received,
                commands_rejected,
                overruns,
                watchdog_events,
                round_trip_p50_us,
                round_trip_p99_us,
                flags,
                reserved,
                model,
                x,
                u
            ]
        ),
        layout!(
            ControllerTelemetry,
            [
                plant_time,
                states_received,
                states_rejected,
                commands_sent,
                plans_failed,
                plans_late,
                cycle_p50_us,
                cycle_p99_us,
                cycle_max_us,
                plans_softened,
                plans_infeasible
            ]
        ),
    ]
}

/// A JSON string literal (the names here are plain ASCII; quotes and backslashes escaped).
fn q(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn object(entries: &[(String, String)], indent: &str) -> String {
    let inner: Vec<String> = entries
        .iter()
        .map(|(k, v)| format!("{indent}  {}: {v}", q(k)))
        .collect();
    format!("{{\n{}\n{indent}}}", inner.join(",\n"))
}

fn json() -> String {
    let types: Vec<(String, String)> = layouts()
        .iter()
        .map(|l| {
            let fields: Vec<String> = l
                .fields
                .iter()
                .map(|f| {
                    format!(
                        "{{\"name\": {}, \"offset\": {}, \"size\": {}}}",
                        q(f.name),
                        f.offset,
                        f.size
                    )
                })
                .collect();
            let body = object(
                &[
                    ("type_name".into(), q(&l.type_name)),
                    ("size".into(), l.size.to_string()),
                    ("align".into(), l.align.to_string()),
                    (
                        "fields".into(),
                        format!("[\n      {}\n    ]", fields.join(",\n      ")),
                    ),
                ],
                "    ",
            );
            (l.rust_name.to_string(), body)
        })
        .collect();
    let constants: Vec<(String, String)> = [
        ("MAX_KNOTS", MAX_KNOTS),
        ("MIN_KNOTS", MIN_KNOTS),
        ("MAX_STATES", MAX_STATES),
        ("MAX_INPUTS", MAX_INPUTS),
        ("MAX_PLAN_VALUES", MAX_PLAN_VALUES),
        ("MAX_MODEL_NAME", MAX_MODEL_NAME),
        ("MAX_CHANNEL_LEN", MAX_CHANNEL_LEN),
        ("MAX_PUBLISHERS", MAX_PUBLISHERS),
        ("MAX_SUBSCRIBERS", MAX_SUBSCRIBERS),
        ("MAX_NODES", MAX_NODES),
        ("MAX_NOTIFIERS", MAX_NOTIFIERS),
        ("MAX_LISTENERS", MAX_LISTENERS),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .chain(std::iter::once((
        "DEFAULT_CHANNEL".to_string(),
        q(DEFAULT_CHANNEL),
    )))
    .collect();
    let flags: Vec<(String, String)> = StatusFlags::NAMES
        .iter()
        .map(|(f, n)| (n.to_string(), f.0.to_string()))
        .collect();
    let statuses: Vec<(String, String)> = SolverStatus::ALL
        .iter()
        .map(|s| (s.name().to_string(), s.to_u32().to_string()))
        .collect();
    let n = ServiceNames::new("C").expect("a valid channel");
    let suffix = |s: &str| q(s.strip_prefix("C/").expect("channel prefix"));
    let services: Vec<(String, String)> = [
        ("state", n.state.name.as_str()),
        ("state_event", n.state.event_name()),
        ("command", n.command.name.as_str()),
        ("command_event", n.command.event_name()),
        ("plant_telemetry", n.plant_telemetry.name.as_str()),
        ("controller_telemetry", n.controller_telemetry.name.as_str()),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), suffix(v)))
    .collect();
    object(
        &[
            ("types".into(), object(&types, "  ")),
            ("constants".into(), object(&constants, "  ")),
            ("status_flags".into(), object(&flags, "  ")),
            ("solver_status".into(), object(&statuses, "  ")),
            ("service_suffixes".into(), object(&services, "  ")),
        ],
        "",
    )
}

/// Exit code of a failure that is not the input's fault (`controller::exit::FAILURE`).
const FAILURE: i32 = 1;

/// Exit code of a bad argument (`controller::exit::BAD_INPUT`).
const BAD_INPUT: i32 = 2;

/// Why `wire-layout` fails.
#[derive(Debug, PartialEq)]
enum Failure {
    /// A bad argument: [`BAD_INPUT`].
    BadInput(String),
    /// Anything else (stdout cannot be written): [`FAILURE`].
    Other(String),
}

impl Failure {
    /// The exit code.
    fn code(&self) -> i32 {
        match self {
            Failure::BadInput(_) => BAD_INPUT,
            Failure::Other(_) => FAILURE,
        }
    }

    /// The message, without the program's name.
    fn message(&self) -> &str {
        match self {
            Failure::BadInput(m) | Failure::Other(m) => m,
        }
    }
}

/// Ends the process if `result` is an error, as `controller::exit::exit_on_error` ends every
/// other binary of the workspace: `wire-layout: error: MESSAGE` on stderr, then exit code 2 for
/// bad input and 1 otherwise. A copy rather than a call because `shm-types` is the wire, below
/// the controller: it must not depend on the `controller` crate (which depends on it), and the
/// few lines here are all of `controller::exit` that a binary without configuration, ports or
/// signals needs. Keep the two in step.
fn exit_on_error(program: &str, result: Result<(), Failure>) {
    if let Err(e) = result {
        eprintln!("{program}: error: {}", e.message());
        std::process::exit(e.code());
    }
}

/// What the arguments (after the program name) ask for: the help text or the layout.
fn output(mut args: impl Iterator<Item = String>) -> Result<String, Failure> {
    match args.next() {
        None => Ok(json()),
        Some(arg) if arg == "--help" || arg == "-h" => Ok(
            "wire-layout: prints the layout of the shm-types payloads (type names, sizes, \
             alignments, field offsets), constants, flags and service-name suffixes as JSON"
                .into(),
        ),
        Some(arg) => Err(Failure::BadInput(format!(
            "unexpected argument {arg:?} (the only one is --help)"
        ))),
    }
}

fn run() -> Result<(), Failure> {
    use std::io::Write;
    let text = output(std::env::args().skip(1))?;
    writeln!(std::io::stdout().lock(), "{text}")
        .map_err(|e| Failure::Other(format!("cannot write to stdout: {e}")))
}

fn main() {
    exit_on_error("wire-layout", run());
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The listed fields tile each type without gaps: none is forgotten (the types have no
    /// hidden padding).
    #[test]
    fn the_fields_cover_every_byte() {
        for l in layouts() {
            let mut end = 0;
            for f in &l.fields {
                assert_eq!(
                    f.offset, end,
                    "{}.{} does not follow on",
                    l.rust_name, f.name
                );
                end += f.size;
            }
            assert_eq!(end, l.size, "{}: fields missing", l.rust_name);
            // Versioned: `gpc_mpc::Name.vN` (each type's version is asserted in the library).
            let version = l.type_name.rsplit_once(".v").map(|(_, v)| v);
            assert!(
                l.type_name.starts_with("gpc_mpc::")
                    && version
                        .is_some_and(|v| !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit())),
                "{}",
                l.type_name
            );
        }
    }

    #[test]
    fn prints_json_with_every_type() {
        let text = json();
        for name in [
            "ModelTag",
            "Measurement",
            "InputPlan",
            "PlantTelemetry",
            "ControllerTelemetry",
        ] {
            assert!(text.contains(&format!("\"{name}\": {{")), "{text}");
        }
        assert!(text.contains("\"state_event\": \"state/event\""), "{text}");
        assert_eq!(q("a\"b\\c"), "\"a\\\"b\\\\c\"");
    }

    /// `--help` prints the help, an unknown argument is bad input (exit code 2, as
    /// `controller::exit` gives a bad flag), anything else is code 1.
    #[test]
    fn arguments_and_exit_codes() {
        let args = |a: &[&str]| output(a.iter().map(|s| s.to_string()));
        assert!(args(&["--help"])
            .unwrap()
            .starts_with("wire-layout: prints the layout"));
        assert_eq!(args(&["-h"]), args(&["--help"]));
        assert_eq!(args(&[]).unwrap(), json());
        let bad = args(&["--json"]).unwrap_err();
        assert_eq!(bad.code(), 2);
        assert_eq!(
            bad.message(),
            "unexpected argument \"--json\" (the only one is --help)"
        );
        assert_eq!(Failure::Other("stdout".into()).code(), 1);
    }
}
