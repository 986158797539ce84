//! The controller command line. (Also makes `cargo test --workspace` build the controller
//! binary, which the system tests in `tests/` start.)

use std::process::Command;

#[test]
fn help_and_bad_flags() {
    let exe = env!("CARGO_BIN_EXE_controller");
    let help = Command::new(exe).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("demo"));
    let bad = Command::new(exe)
        .args(["run", "--mode", "fancy"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}
