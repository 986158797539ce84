//! Polynomial chaos maths (section III): no ODEs here.

pub mod distribution;
pub mod family;

pub use distribution::Distribution;
pub use family::Family;
pub mod maps;

pub use maps::Method;
