//! The one clock abstraction: every read of the wall clock and every sleep in rop goes here.
//!
//! Processes never ask the OS for the time themselves. In lockstep they get simulated time
//! from the clock master's ticks ([`crate::lockstep`]); in real time a [`Pacer`] paces their
//! loop on the monotonic clock and counts deadline misses. clippy's `disallowed-methods`
//! (see `clippy.toml`) keeps `Instant::now` and `thread::sleep` out of every other module.

#![allow(clippy::disallowed_methods)]

use std::time::{Duration, Instant};

/// Monotonic wall-clock time since a fixed origin.
#[derive(Clone, Copy, Debug)]
pub struct Monotonic {
    origin: Instant,
}

impl Monotonic {
    /// A clock whose zero is now.
    pub fn start() -> Self {
        Self {
            origin: Instant::now(),
        }
    }

    /// Time since the origin.
    pub fn elapsed(&self) -> Duration {
        self.origin.elapsed()
    }

    /// Time since the origin, ns (saturating at u64::MAX, about 584 years).
    pub fn now_ns(&self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// Sleeps the calling thread (the only sleep in rop; used for pacing and injected jitter).
pub fn sleep(d: Duration) {
    std::thread::sleep(d);
}

/// How long ago `path` was last modified, by the wall clock (housekeeping only, e.g.
/// `rop clean`'s settling time; never part of a run's timing). `None` if it cannot be read.
pub fn file_age(path: &std::path::Path) -> Option<Duration> {
    let modified = std::fs::metadata(path).and_then(|m| m.modified()).ok()?;
    Some(
        std::time::SystemTime::now()
            .duration_since(modified)
            .unwrap_or_default(),
    )
}

/// Busy-waits for `d` (used by polling modes and by benchmarks' injected work).
pub fn spin_for(d: Duration) {
    let t0 = Instant::now();
    while t0.elapsed() < d {
        std::hint::spin_loop();
    }
}

/// Paces a real-time loop at a fixed period on the monotonic clock.
///
/// `wait` sleeps until the next release time. A loop whose body overran its release time
/// is a deadline miss: counted, never hidden, and the schedule resynchronises to now instead
/// of bursting to catch up.
#[derive(Debug)]
pub struct Pacer {
    clock: Monotonic,
    period: Duration,
    next: Duration,
    misses: u64,
    ticks: u64,
}

impl Pacer {
    /// A pacer with the given period, first release one period from now.
    pub fn new(clock: Monotonic, period: Duration) -> Self {
        let next = clock.elapsed() + period;
        Self {
            clock,
            period,
            next,
            misses: 0,
            ticks: 0,
        }
    }

    /// Waits for the next release; returns the number of the release (from 1).
    pub fn wait(&mut self) -> u64 {
        let now = self.clock.elapsed();
        if now > self.next {
            self.misses += 1;
            self.next = now + self.period;
        } else {
            sleep(self.next - now);
            self.next += self.period;
        }
        self.ticks += 1;
        self.ticks
    }

    /// Deadline misses so far.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// The loop period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Time on the pacer's clock, ns.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacer_counts_an_overrun_as_a_miss() {
        // A period far longer than any stall of the machine: the first release is not
        // missed; then an overrun of more than a period counts exactly once (the schedule
        // resynchronises instead of counting every period it slept through).
        let mut p = Pacer::new(Monotonic::start(), Duration::from_millis(1_500));
        assert_eq!(p.wait(), 1);
        assert_eq!(p.misses(), 0, "released on time after 1.5 s");
        sleep(Duration::from_millis(3_200));
        assert_eq!(p.wait(), 2);
        assert_eq!(p.misses(), 1, "two periods overrun, one miss");
    }
}

/// The longest duration an option may give, s (about 31.7 years): anything longer is a
/// typing error, and `Duration::from_secs_f64` panics on values it cannot hold.
pub const MAX_OPTION_SECONDS: f64 = 1e9;

/// Parses a command-line duration in seconds (a clap `value_parser`): finite, at least 0,
/// at most [`MAX_OPTION_SECONDS`]; the error says what was given and what is allowed.
pub fn parse_seconds(text: &str) -> Result<f64, String> {
    let s: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number of seconds"))?;
    if !s.is_finite() || !(0.0..=MAX_OPTION_SECONDS).contains(&s) {
        return Err(format!(
            "{text:?} s is out of range: a duration is between 0 and {MAX_OPTION_SECONDS:e} s"
        ));
    }
    Ok(s)
}

/// As [`parse_seconds`], and more than zero (a period or an interval).
pub fn parse_period(text: &str) -> Result<f64, String> {
    let s = parse_seconds(text)?;
    if s <= 0.0 {
        return Err(format!("{text:?} s: a period must be more than 0 s"));
    }
    Ok(s)
}

#[cfg(test)]
mod option_tests {
    use super::*;

    #[test]
    fn durations_on_the_command_line_are_finite_and_in_range() {
        assert_eq!(parse_seconds("2.5"), Ok(2.5));
        assert_eq!(parse_seconds("0"), Ok(0.0));
        for bad in ["-1", "1e20", "inf", "nan", "NaN", "-0.001", "x", ""] {
            let e = parse_seconds(bad).unwrap_err();
            assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
        }
        assert!(parse_period("0").unwrap_err().contains("more than 0"));
        assert_eq!(parse_period("0.25"), Ok(0.25));
        // Whatever passes converts without a panic.
        let _ = Duration::from_secs_f64(parse_seconds("1e9").unwrap());
    }
}
