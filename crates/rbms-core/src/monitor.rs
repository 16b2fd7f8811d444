//! How a long computation reports progress and learns it should stop.
//!
//! The core never reads signals or clocks to decide to stop: a front end
//! (the CLI's progress bar, the Python bindings' Ctrl-C and callback-error
//! handling) passes a [`Monitor`], and the RBMS search asks it between
//! batches of evaluations. Any `Fn(usize) + Sync` closure is a monitor that
//! never stops.

/// Receives progress and may ask a computation to stop early.
pub trait Monitor: Sync {
    /// `done` units of work are finished (RBMS: objective evaluations
    /// computed, including those computed ahead of being charged).
    fn advance(&self, _done: usize) {}

    /// Whether the computation should stop at its next check; it then
    /// returns [`Interrupted`] instead of a result.
    fn should_stop(&self) -> bool {
        false
    }
}

impl<F: Fn(usize) + Sync> Monitor for F {
    fn advance(&self, done: usize) {
        self(done)
    }
}

/// A monitor that ignores progress and never stops.
pub const SILENT: &dyn Monitor = &|_: usize| {};

/// A computation stopped because its [`Monitor`] asked it to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;
