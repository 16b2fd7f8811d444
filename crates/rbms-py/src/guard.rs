//! Running core work from Python: off the GIL, interruptible, and with the
//! first exception raised by a user's callback carried back to the caller.
//!
//! A call ([`Guard::run`]) runs the core on a scoped worker thread while the
//! calling (Python) thread waits *without* the GIL, waking every
//! [`POLL`] to run Python's signal handlers. So no thread ever holds the GIL
//! while it waits for rayon (PyO3's documented deadlock), callbacks can take
//! the GIL from any rayon thread, and Ctrl-C is seen within a poll.
//!
//! A callback that raises stores its exception here and marks the guard
//! failed; every later callback then returns without calling Python, and
//! the core's RBMS search stops at its next check (the guard is its
//! [`Monitor`]). The caller gets the stored exception, traceback intact.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Duration;

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use rbms_core::monitor::Monitor;

/// How often a waiting call runs Python's signal handlers.
const POLL: Duration = Duration::from_millis(20);

thread_local! {
    /// Whether this thread is inside a user's callback: a call into rbms
    /// from there would wait for core work that waits for the callback.
    static IN_CALLBACK: Cell<bool> = const { Cell::new(false) };
}

/// Marks this thread as inside a callback until dropped (also on a panic).
struct InCallback(bool);

impl InCallback {
    fn enter() -> Self {
        Self(IN_CALLBACK.replace(true))
    }
}

impl Drop for InCallback {
    fn drop(&mut self) {
        IN_CALLBACK.set(self.0);
    }
}

/// One domain's call state, shared by its Python callbacks.
#[derive(Default)]
pub struct Guard {
    /// Serialises calls on one domain, so callbacks' errors never mix.
    call: Mutex<()>,
    stopped: AtomicBool,
    error: Mutex<Option<PyErr>>,
    /// Whether the user declared the domain's callbacks safe to run on
    /// several threads at once (`thread_safe=True`).
    thread_safe: bool,
    /// Held through every callback of a domain that is not thread-safe:
    /// the GIL alone does not keep two threads out of one callback, since
    /// a callback may release it (numpy on large arrays, MuJoCo's step).
    callback: Mutex<()>,
}

impl Guard {
    /// The call state of a domain whose callbacks are (`thread_safe`) or
    /// are not safe to run concurrently.
    pub fn new(thread_safe: bool) -> Self {
        Self {
            thread_safe,
            ..Self::default()
        }
    }

    /// Whether the callbacks may run on several threads at once.
    pub fn thread_safe(&self) -> bool {
        self.thread_safe
    }

    /// Run `f` with the GIL and, unless the domain is thread-safe, with its
    /// callback lock, so no two threads are ever inside a callback of the
    /// domain at once. The lock is waited for without the GIL (whoever holds
    /// it may need the GIL to finish).
    pub fn call_python<R>(&self, f: impl FnOnce(Python<'_>) -> R) -> R {
        Python::with_gil(|py| {
            let _held = if self.thread_safe {
                None
            } else {
                Some(loop {
                    match self.callback.try_lock() {
                        Ok(g) => break g,
                        Err(std::sync::TryLockError::Poisoned(p)) => break p.into_inner(),
                        Err(std::sync::TryLockError::WouldBlock) => py.allow_threads(|| {
                            drop(self.callback.lock());
                        }),
                    }
                })
            };
            let _inside = InCallback::enter();
            f(py)
        })
    }

    /// Whether callbacks should stop calling Python (an error or Ctrl-C).
    pub fn stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }

    /// Record a callback's exception (the first one wins) and stop.
    pub fn fail(&self, e: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(e);
        }
        self.stopped.store(true, Ordering::Relaxed);
    }

    /// Run `work` off the GIL; see the module docs. A panic in the core
    /// becomes a `RuntimeError`, never an abort.
    pub fn run<T: Send>(&self, py: Python<'_>, work: impl FnOnce() -> T + Send) -> PyResult<T> {
        if IN_CALLBACK.get() {
            return Err(PyRuntimeError::new_err(
                "rbms cannot be called from inside one of its callbacks (a model class's \
                 predict, a task's reward, a policy's act, ...): that call would wait for \
                 the work that is waiting for the callback",
            ));
        }
        // Wait for another thread's call on this domain without the GIL
        // (its callbacks may need it).
        let _call = loop {
            match self.call.try_lock() {
                Ok(g) => break g,
                Err(std::sync::TryLockError::Poisoned(p)) => break p.into_inner(),
                Err(std::sync::TryLockError::WouldBlock) => {
                    py.allow_threads(|| std::thread::sleep(Duration::from_millis(1)))
                }
            }
        };
        self.stopped.store(false, Ordering::Relaxed);
        *self.error.lock().unwrap_or_else(|p| p.into_inner()) = None;
        let mut interrupt = None;
        let done = Done::default();
        let outcome = std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                // Signals the end on drop, so a panic wakes the caller too.
                let _finished = Finished(&done);
                work()
            });
            // Woken at once when the worker ends, or every POLL to run the
            // signal handlers.
            while !py.allow_threads(|| done.wait(POLL)) {
                if interrupt.is_none() {
                    if let Err(e) = py.check_signals() {
                        interrupt = Some(e);
                        self.stopped.store(true, Ordering::Relaxed);
                    }
                }
            }
            py.allow_threads(|| worker.join())
        });
        if let Some(e) = self.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err(e);
        }
        if let Some(e) = interrupt {
            return Err(e);
        }
        outcome.map_err(|panic| {
            let what = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("unknown");
            PyRuntimeError::new_err(format!("internal error in rbms (please report): {what}"))
        })
    }
}

/// Whether the worker has finished, and a way to wait for it.
#[derive(Default)]
struct Done {
    finished: Mutex<bool>,
    changed: Condvar,
}

impl Done {
    /// Wait up to `timeout`; whether the worker has finished.
    fn wait(&self, timeout: Duration) -> bool {
        let finished = self.finished.lock().unwrap_or_else(|p| p.into_inner());
        let (finished, _) = self
            .changed
            .wait_timeout_while(finished, timeout, |f| !*f)
            .unwrap_or_else(|p| p.into_inner());
        *finished
    }
}

struct Finished<'a>(&'a Done);

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        *self.0.finished.lock().unwrap_or_else(|p| p.into_inner()) = true;
        self.0.changed.notify_all();
    }
}

impl Monitor for Guard {
    fn should_stop(&self) -> bool {
        self.stopped()
    }
}
