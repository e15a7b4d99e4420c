//! Shutdown on SIGINT/SIGTERM: one flag every process loop checks, so each leaves cleanly.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The environment variable `rop run` sets in the processes it starts: its own pid.
pub const LAUNCHER_PID_ENV: &str = "ROP_LAUNCHER_PID";

/// Set when SIGINT or SIGTERM arrives; every loop checks it and leaves cleanly, dropping
/// its iceoryx2 ports and node so nothing stays in shared memory.
#[derive(Clone, Debug)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Installs the handlers for SIGINT and SIGTERM. The first sets the flag; a second one,
    /// while the flag is set, ends the process at once (exit status 130), so a process
    /// stuck somewhere that does not look at the flag still stops on a second Ctrl-C
    /// (`rop clean` removes what such an exit leaves in shared memory).
    pub fn install() -> std::io::Result<Self> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [SIGINT, SIGTERM] {
            // The exit is registered first: it sees the flag as it was before this signal.
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))?;
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        // Started by `rop run`: leave (SIGTERM, the same orderly exit) when the launcher is
        // gone, even if it could not stop us itself (SIGKILL, or its exit on a second signal).
        if let Some(launcher) = std::env::var(LAUNCHER_PID_ENV)
            .ok()
            .and_then(|v| v.parse::<i32>().ok())
        {
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
            // The launcher may have died before the line above: then nobody will signal us.
            if rustix::process::getppid().map(|p| p.as_raw_nonzero().get()) != Some(launcher) {
                flag.store(true, Ordering::Relaxed);
            }
        }
        Ok(Self(flag))
    }

    /// A flag not tied to signals (tests, embedding).
    pub fn manual() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    /// True once shutdown was requested.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Requests shutdown.
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
}
