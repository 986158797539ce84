//! The wire between controller and plant: `#[repr(C)]` zero-copy payloads, service names, limits.
//! No maths, no allocation.
