//! Helpers for the system tests in `tests/`.
