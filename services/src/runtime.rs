//! Process runtime: shutdown on SIGINT/SIGTERM, jitter injection, and the tick source that
//! every process loop runs on (lockstep or real time).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rand::{RngExt, SeedableRng};

use crate::bus::{Bus, BusError, Stamp};
use crate::clock::{Monotonic, Pacer};
use crate::lockstep::{LockstepError, Participant};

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

/// Random delays injected into a process loop to prove that lockstep results do not depend
/// on scheduling (`--jitter-us`).
#[derive(Debug)]
pub struct Jitter {
    max: Duration,
    rng: rand_chacha::ChaCha8Rng,
}

impl Jitter {
    /// Up to `max_us` microseconds per call; `seed` varies the pattern between processes.
    pub fn new(max_us: u64, seed: u64) -> Self {
        Self {
            max: Duration::from_micros(max_us),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Sleeps a random time in `[0, max]` (no-op when `max` is zero).
    pub fn delay(&mut self) {
        if self.max.is_zero() {
            return;
        }
        let us = self.rng.random_range(0..=self.max.as_micros() as u64);
        if us > 0 {
            crate::clock::sleep(Duration::from_micros(us));
        }
    }
}

/// One iteration of a process loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Tick number (lockstep) or release count (real time).
    pub k: u64,
    /// Simulated (lockstep) or monotonic (real time) time, ns.
    pub time_ns: u64,
    /// Nominal tick length, ns.
    pub dt_ns: u64,
    /// Lockstep participants alive (bit per slot); all ones in real time.
    pub live_mask: u64,
}

impl Tick {
    /// The stamp for samples published in this tick.
    pub fn stamp(&self) -> Stamp {
        Stamp {
            tick: self.k,
            time_ns: self.time_ns,
        }
    }
    /// Time in seconds.
    pub fn time_s(&self) -> f64 {
        self.time_ns as f64 * 1e-9
    }
}

/// Where a process's ticks come from.
pub enum Ticker {
    /// From the lockstep clock master; the process acknowledges each tick.
    Lockstep(Box<Participant>),
    /// From the monotonic clock at a fixed period.
    Realtime {
        /// The pacer.
        pacer: Pacer,
        /// Tick count.
        k: u64,
    },
}

/// Errors of the tick source.
#[derive(Debug, thiserror::Error)]
pub enum TickError {
    /// Lockstep protocol failure.
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
    /// Bus failure.
    #[error(transparent)]
    Bus(#[from] BusError),
}

impl Ticker {
    /// A lockstep ticker in slot `slot` of the run.
    pub fn lockstep(bus: &Bus, slot: u32) -> Result<Self, TickError> {
        Ok(Self::Lockstep(Box::new(Participant::join(bus, slot)?)))
    }

    /// A real-time ticker with period `period`.
    pub fn realtime(clock: Monotonic, period: Duration) -> Self {
        Self::Realtime {
            pacer: Pacer::new(clock, period),
            k: 0,
        }
    }

    /// Waits for the next tick; `None` when the run ends (stop tick or shutdown).
    pub fn next(&mut self, shutdown: &Shutdown) -> Result<Option<Tick>, TickError> {
        match self {
            Self::Lockstep(p) => Ok(p.next_tick(shutdown)?.map(|t| Tick {
                k: t.tick,
                time_ns: t.time_ns,
                dt_ns: t.dt_ns,
                live_mask: t.live_mask,
            })),
            Self::Realtime { pacer, k } => {
                if shutdown.requested() {
                    return Ok(None);
                }
                pacer.wait();
                let t = Tick {
                    k: *k,
                    time_ns: pacer.now_ns(),
                    dt_ns: u64::try_from(pacer.period().as_nanos()).unwrap_or(u64::MAX),
                    live_mask: u64::MAX,
                };
                *k += 1;
                Ok(Some(t))
            }
        }
    }

    /// Marks the current tick done (lockstep: acknowledges it to the master).
    pub fn done(&mut self) -> Result<(), TickError> {
        if let Self::Lockstep(p) = self {
            p.done()?;
        }
        Ok(())
    }

    /// Deadline misses (real time); 0 in lockstep, where there are no deadlines.
    pub fn deadline_misses(&self) -> u64 {
        match self {
            Self::Lockstep(_) => 0,
            Self::Realtime { pacer, .. } => pacer.misses(),
        }
    }

    /// Whether samples must wait one tick before they are consumed (the lockstep rule).
    pub fn is_lockstep(&self) -> bool {
        matches!(self, Self::Lockstep(_))
    }
}
