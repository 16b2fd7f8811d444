//! The file formats of rbms, shared by its front ends (the `rbms` command
//! line and the Python extension), so a file is the same from either:
//!
//! - [`dataset_file`]: logged transitions as CSV, optionally declaring the
//!   action set on its first line;
//! - [`model_file`]: a fitted model (or a policy-search policy) as JSON,
//!   turned back into a core [`Model`](rbms_core::method::Model) on read;
//! - [`atomic`]: every output is written to a temporary file and renamed
//!   into place.
//!
//! No numerics live here (they are `rbms-core`'s) and no command line.
//! Errors are typed; every reading error names the file (and the line or
//! field), and bad input is an error, never a panic.

pub mod atomic;
pub mod dataset_file;
pub mod model_file;

pub use atomic::{write_atomically, WriteError, WriteFailure};

/// The domain setting that holds a domain's action values, where it is
/// configurable (a rig's own command set).
pub const ACTIONS_KEY: &str = "actions";

/// An error and its causes on one line, as the command line prints them
/// (what the tests match messages against).
#[cfg(test)]
pub(crate) fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text = format!("{text}: {s}");
        source = s.source();
    }
    text
}
