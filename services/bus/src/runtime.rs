//! Process runtime: jitter injection, and the tick source that every process loop runs on
//! (lockstep or real time). Shutdown is [`crate::shutdown`]'s, re-exported here.

use std::time::Duration;

use rand::{RngExt, SeedableRng};

use crate::bus::{Bus, BusError, Stamp};
use crate::clock::{Monotonic, Pacer};
use crate::lockstep::{LockstepError, Participant};

pub use crate::shutdown::{LAUNCHER_PID_ENV, Shutdown};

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
