//! The closed-loop Monte Carlo campaign (`controller campaign`, `controller campaign-merge`):
//! every uncertain parameter drawn from its prior, each draw run by each selected controller
//! through the exact in-process loop, the statistics, the JSON document, the slices of a long
//! campaign (`--shard K/N`) and their merge. It sits above [`crate::mpc`], which it runs.
//!
//! Its files, each using only the ones before it in this list:
//! - [`kind`]: the controllers ([`Kind`]: names, keys, colours, what each runs) and a set of
//!   them ([`Selection`])
//! - [`args`]: the scenario flag and the flags' errors; [`shard`]: the slices of the draws
//! - [`prior`]: the draws from the priors; [`record`]: what one draw's closed loop records
//! - [`summary`]: statistics over draws; [`run`]: one controller on a set of draws
//! - [`spec`]: what a campaign runs; [`document`]: its JSON document
//! - [`job`]: the run of a campaign; [`merge`](mod@merge): the merge of its slices
//! - [`validate`]: the flags of `controller campaign` checked into a [`CampaignSpec`]

pub mod args;
pub mod document;
pub mod job;
pub mod kind;
pub mod merge;
pub mod prior;
pub mod record;
pub mod run;
pub mod shard;
pub mod spec;
pub mod summary;
pub mod validate;

pub use document::{CampaignDoc, ControllerResult, MergeError, ScenarioDraws, ScenarioResult};
pub use job::Hooks;
pub use kind::{Kind, Selection};
pub use merge::merge;
pub use record::DrawResult;
pub use shard::Shard;
pub use spec::CampaignSpec;
pub use validate::CampaignFlags;
