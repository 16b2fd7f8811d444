//! The paper's experiments end to end: specs (TOML), the resumable and
//! shardable runner, the SQLite results store, and reports (CSV, plots).

pub mod report;
pub mod runner;
pub mod spec;
pub mod store;
