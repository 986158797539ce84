//! `controller`: the real-time receding-horizon gPC controller process and the demo launcher.
fn main() {}
