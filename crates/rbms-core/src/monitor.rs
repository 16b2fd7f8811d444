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

/// A later stage of a computation: `monitor` hears its units of work
/// after the `before` units of the stages ahead of it, and is asked
/// whether to stop as before.
pub struct After<'m> {
    /// The monitor of the whole computation.
    pub monitor: &'m dyn Monitor,
    /// Units of work done before this stage.
    pub before: usize,
}

impl Monitor for After<'_> {
    fn advance(&self, done: usize) {
        self.monitor.advance(self.before + done)
    }
    fn should_stop(&self) -> bool {
        self.monitor.should_stop()
    }
}

/// Another computation's stop requests without its progress: for work
/// whose units `monitor` does not count (a job's evaluation rollouts
/// beside its search's evaluations).
pub struct StopOnly<'m>(pub &'m dyn Monitor);

impl Monitor for StopOnly<'_> {
    fn should_stop(&self) -> bool {
        self.0.should_stop()
    }
}

/// A computation stopped because its [`Monitor`] asked it to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A later stage's progress continues the earlier stages' count, and
    /// a stop request reaches it.
    #[test]
    fn a_later_stage_counts_on_from_the_stages_before_it() {
        let heard = AtomicUsize::new(0);
        let whole = |done: usize| heard.store(done, Ordering::SeqCst);
        let stage = After {
            monitor: &whole,
            before: 90,
        };
        stage.advance(3);
        assert_eq!(heard.load(Ordering::SeqCst), 93);
        assert!(!stage.should_stop());
        struct Stop;
        impl Monitor for Stop {
            fn should_stop(&self) -> bool {
                true
            }
        }
        assert!(After {
            monitor: &Stop,
            before: 0
        }
        .should_stop());
    }

    /// `StopOnly` passes a stop request on and no progress.
    #[test]
    fn stop_only_passes_stops_and_no_progress() {
        let heard = AtomicUsize::new(0);
        let whole = |done: usize| heard.store(done, Ordering::SeqCst);
        StopOnly(&whole).advance(7);
        assert_eq!(heard.load(Ordering::SeqCst), 0);
        assert!(!StopOnly(&whole).should_stop());
        struct Stop;
        impl Monitor for Stop {
            fn should_stop(&self) -> bool {
                true
            }
        }
        assert!(StopOnly(&Stop).should_stop());
    }
}
