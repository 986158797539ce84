//! The plant-sim command line. (Also makes `cargo test --workspace` build the plant-sim binary,
//! which the system tests in `tests/` start.)

use std::process::Command;

#[test]
fn help_and_bad_flags() {
    let exe = env!("CARGO_BIN_EXE_plant-sim");
    let help = Command::new(exe).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--rest-angle"));
    let bad = Command::new(exe).args(["--rate-hz", "0"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--rate-hz"));
}
