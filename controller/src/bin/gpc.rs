//! `gpc`: offline analysis (Table I, propagation, the OCP of section V.B).
fn main() {}
