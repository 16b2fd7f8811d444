//! The paper's experiments end to end: specs (TOML), the resumable and
//! shardable runner, the SQLite results store, reports (CSV, plots, their
//! provenance, HTML pages) and the results page (claims checked against
//! report CSVs).

pub mod html;
pub mod provenance;
pub mod report;
pub mod results;
pub mod runner;
pub mod spec;
pub mod store;
pub mod table;
