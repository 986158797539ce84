//! `plant-sim`: the drivetrain, hardware-in-the-loop style, at a fixed rate.
fn main() {}
