//! Ctrl-C and `kill`: the first SIGINT or SIGTERM asks the running command to stop at its next
//! safe point — between files of a batch, before an output is written, between training steps —
//! so that it prints a summary, leaves no temporary file and no half-written output, and exits
//! with 130 (SIGINT) or 143 (SIGTERM). A second signal ends the process at once (the handler is
//! installed with `SA_RESETHAND`). Commands that never poll keep the default behaviour.

use std::sync::atomic::{AtomicI32, Ordering};

static SIGNAL: AtomicI32 = AtomicI32::new(0);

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

#[cfg(unix)]
extern "C" fn on_signal(signal: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    SIGNAL.store(signal, Ordering::SeqCst);
}

/// Install the handlers for SIGINT and SIGTERM (a no-op where there are no POSIX signals).
pub fn install() {
    #[cfg(unix)]
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed `sigaction` is a valid value to fill in; the handler only stores to an
        // atomic; `sigemptyset` and `sigaction` get valid pointers to it.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESETHAND | libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// The signal received so far, if any.
pub fn received() -> Option<Interrupted> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        signal => Some(Interrupted { signal }),
    }
}

/// `Err` once a signal has arrived: call at the safe points of long work.
pub fn check() -> Result<(), Interrupted> {
    received().map_or(Ok(()), Err)
}
