//! Ctrl-C and `kill`: the first SIGINT or SIGTERM asks the running command to stop at its next
//! safe point — between files of a batch, before an output is written, between training steps —
//! so that it prints a summary, leaves no temporary file and no half-written output, and exits
//! with 130 (SIGINT) or 143 (SIGTERM). A second signal ends the process at once, as the signal's
//! default action would. Commands that never poll keep the default behaviour. The handlers are
//! signal-hook's, which only store to atomics (async-signal-safe).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// Whether a signal has arrived, and which (0: none yet).
struct Received {
    any: Arc<AtomicBool>,
    signal: Arc<AtomicUsize>,
}

static RECEIVED: OnceLock<Received> = OnceLock::new();

/// The run was stopped by a signal (the error a command returns after stopping cleanly).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interrupted {
    /// The signal number (SIGINT = 2, SIGTERM = 15).
    pub signal: i32,
}

impl Interrupted {
    /// The shell's convention: 128 + the signal number.
    pub fn exit_code(self) -> u8 {
        u8::try_from(128 + self.signal).unwrap_or(1)
    }

    fn name(self) -> &'static str {
        match self.signal {
            2 => "SIGINT",
            15 => "SIGTERM",
            _ => "a signal",
        }
    }
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by {}", self.name())
    }
}

impl std::error::Error for Interrupted {}

/// Install the handlers for SIGINT and SIGTERM (a no-op where there are no POSIX signals).
pub fn install() {
    #[cfg(unix)]
    {
        use signal_hook::consts::{SIGINT, SIGTERM};
        use signal_hook::flag;
        let received = RECEIVED.get_or_init(|| Received {
            any: Arc::new(AtomicBool::new(false)),
            signal: Arc::new(AtomicUsize::new(0)),
        });
        for signal in [SIGINT, SIGTERM] {
            // In the order they run: a signal after the first one takes its default action; the
            // first one is only recorded. Registering fails only for signals that cannot be
            // handled, which these two can.
            let installed = flag::register_conditional_default(signal, Arc::clone(&received.any))
                .and_then(|_| flag::register(signal, Arc::clone(&received.any)))
                .and_then(|_| {
                    flag::register_usize(signal, Arc::clone(&received.signal), signal as usize)
                });
            debug_assert!(installed.is_ok(), "{installed:?}");
        }
    }
}

/// The signal received so far, if any.
pub fn received() -> Option<Interrupted> {
    let received = RECEIVED.get()?;
    match received.signal.load(Ordering::SeqCst) {
        0 => None,
        signal => Some(Interrupted {
            signal: i32::try_from(signal).unwrap_or(i32::MAX),
        }),
    }
}

/// `Err` once a signal has arrived: call at the safe points of long work.
pub fn check() -> Result<(), Interrupted> {
    received().map_or(Ok(()), Err)
}
