//! Models by name in the configuration: `[plant] model`, its keys, and the refusals that keep a
//! configuration of one model from running half-configured as another.

use controller::config::Config;
use controller::model::ModelKind;
use std::process::Command;

const CSTR: &str = include_str!("../../configs/cstr.toml");

fn refused(text: &str, key: &str) {
    match Config::from_toml(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => assert!(e.to_string().contains(key), "{e} does not name {key}"),
    }
}

#[test]
fn the_cstr_reads_its_own_keys_and_prints_them_back() {
    let cfg = Config::from_toml(CSTR).unwrap();
    assert_eq!(cfg.model, ModelKind::Cstr);
    assert_eq!(cfg.uncertain.len(), 2);
    let text = cfg.to_toml().unwrap();
    assert!(text.contains("model = \"cstr\""), "{text}");
    assert!(
        text.contains("k_w = 4032"),
        "every parameter, defaults filled in:\n{text}"
    );
    let again = Config::from_toml(&text).unwrap();
    assert_eq!(again, cfg);
    assert_eq!(again.to_toml().unwrap(), text);
    // Without [[uncertain]] the CSTR's default box: alpha and beta.
    let bare = Config::from_toml(
        "[plant]\nmodel = \"cstr\"\n[mpc]\nq_weights = [0, 1, 0, 0]\ninput_min = [5, -8500]\n\
         input_max = [100, 0]",
    )
    .unwrap();
    let names: Vec<&str> = bare
        .uncertain
        .iter()
        .map(|u| u.parameter.as_str())
        .collect();
    assert_eq!(names, ["alpha", "beta"]);
    // The drivetrain's files are unchanged, and say which model they are when printed.
    let paper = Config::paper().to_toml().unwrap();
    assert!(paper.contains("model = \"drivetrain\""), "{paper}");
    assert_eq!(Config::from_toml(&paper).unwrap(), Config::paper());
}

#[test]
fn keys_of_another_model_or_wrongly_sized_arrays_are_refused_naming_the_key() {
    refused("[plant]\nmodel = \"pendulum\"", "plant.model");
    refused(
        &CSTR.replace("beta = 1.0", "damping = 0.5"),
        "plant.damping",
    );
    refused(&CSTR.replace("alpha = 1.0", "alpha = -1.0"), "plant.alpha");
    refused(
        &CSTR.replace(
            "q_weights = [0.0, 400.0, 0.0, 0.0]",
            "q_weights = [1.0, 1.0]",
        ),
        "mpc.q_weights",
    );
    refused(
        &CSTR.replace("input_max = [100.0, 0.0]", "input_max = [100.0]"),
        "mpc.input_max",
    );
    refused(
        &CSTR.replace("setpoint = { C_b = 0.6 }", "setpoint = { angle = 0.6 }"),
        "mpc.setpoint.angle",
    );
    refused(
        &format!("{CSTR}\n[[constraint]]\nstate = \"speed\"\nupper = 1.0\n"),
        "constraint[1].state",
    );
    refused(
        &CSTR.replace("parameter = \"beta\"", "parameter = \"damping\""),
        "uncertain[1].parameter",
    );
    refused(
        &CSTR.replace("state = [0.8, 0.5, 134.14, 130.0]", "state = [0.8, 0.5]"),
        "initial.state",
    );
    // A constraint on any state of the model, or its error, is accepted: the shipped one on
    // T_R, and one on C_b's deviation from its setpoint.
    let shipped = Config::from_toml(CSTR).unwrap().chance_constraints();
    assert_eq!(
        (shipped[0].state.component, shipped[0].state.error),
        (2, false)
    );
    let error = format!("{CSTR}\n[[constraint]]\nstate = \"C_b_error\"\nupper = 0.1\n");
    let c = Config::from_toml(&error).unwrap().chance_constraints();
    assert_eq!((c[1].state.component, c[1].state.error), (1, true));
    // The drivetrain refuses setpoints: it tracks eq. (29).
    refused("[mpc]\nsetpoint = { angle = 1.0 }", "mpc.setpoint");
}

/// An uncertain parameter's distribution may not draw plants outside the parameter's valid
/// range: a normal damping (which would draw negative dampings) is refused, a uniform one
/// inside the range accepted.
#[test]
fn distributions_reaching_outside_a_parameters_range_are_refused() {
    refused(
        "[[uncertain]]\nparameter = \"damping\"\ndistribution = \"normal\"\nmean = 0.5\nstd = 0.5",
        "uncertain[0].distribution",
    );
    refused(
        "[[uncertain]]\nparameter = \"inertia\"\ndistribution = \"uniform\"\nlow = -0.5\nhigh = 2",
        "uncertain[0].distribution",
    );
    Config::from_toml(
        "[[uncertain]]\nparameter = \"damping\"\ndistribution = \"uniform\"\nlow = 0.1\nhigh = 0.9",
    )
    .unwrap();
}

/// The commands that carry the drivetrain only refuse another model with exit 2, naming
/// `plant.model` and the model; `closed-loop` refuses an unknown true parameter the same way.
#[test]
fn drivetrain_only_commands_refuse_another_model() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
    let out = std::env::temp_dir().join(format!("models-{}.json", std::process::id()));
    let out = out.to_str().unwrap();
    let controller = env!("CARGO_BIN_EXE_controller");
    let cases: [(&str, Vec<&str>, &str); 3] = [
        (
            controller,
            vec!["run", "--config", config, "--mode", "adaptive"],
            "plant.model",
        ),
        (
            controller,
            vec![
                "closed-loop",
                "--config",
                config,
                "--set",
                "gamma=1",
                "--out",
                out,
            ],
            "--set gamma",
        ),
        (
            controller,
            vec![
                "closed-loop",
                "--config",
                config,
                "--set",
                "beta=-2",
                "--out",
                out,
            ],
            "--set beta",
        ),
    ];
    for (exe, args, key) in cases {
        let o = Command::new(exe).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(key), "{args:?}: {err}");
    }
}
