//! The JSON documents the binaries write, as types: each document is a struct (or enum) with
//! `Serialize` and `Deserialize`, so that the writer and every reader (the tests, scripts in
//! Rust) share one definition of its keys instead of spelling them twice.
//!
//! A home of its own, beside [`crate::output`] (which checks output *paths*, not what goes into
//! them) and apart from the computations that fill the documents ([`crate::offline`]): a
//! reader needs the types without the solvers.
//!
//! [`to_json`] writes every document through a `serde_json::Value`, whose maps (serde_json
//! without `preserve_order`) sort their keys: the key order of a file is alphabetical (byte
//! order: upper case first) whatever the declaration order, as the untyped `json!` documents
//! wrote them. The fields are declared in that order anyway, so that a struct reads as its
//! file. JSON has no NaN: a non-finite number is written as `null` and read back as NaN
//! ([`crate::nan_serde`]).

pub mod gpc;

use serde::Serialize;

/// The pretty-printed JSON text of `doc`, keys in sorted order (see the module docs).
pub fn to_json<T: Serialize>(doc: &T) -> Result<String, serde_json::Error> {
    serde_json::to_string_pretty(&serde_json::to_value(doc)?)
}
