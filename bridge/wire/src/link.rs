//! Link supervision: whether the peer is heard, and for how long it was not.
//!
//! UDP says nothing when the far end is gone: `send_to` on an unconnected socket succeeds
//! whether anybody listens or not. So each bridge sends the other a keepalive at a fixed
//! period (its own view of the link, carried as an ordinary sample), and each side calls the
//! link *up* while anything valid arrives from the peer within a timeout, *lost* once
//! nothing has for longer. [`LinkMonitor`] is that state machine: time comes in as
//! `now_ns` arguments (any monotonic clock), so it is deterministic and testable; the
//! caller decides what to log or publish on each [`LinkEvent`].

/// A change of the link's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkEvent {
    /// The first datagram from the peer.
    Up,
    /// Nothing heard from the peer for longer than the timeout; `silent_ns` since the last
    /// datagram.
    Lost {
        /// Time since the last datagram, ns.
        silent_ns: u64,
    },
    /// Datagrams again after an outage of `outage_ns` (from the last datagram before it).
    Restored {
        /// Time without a datagram, ns.
        outage_ns: u64,
    },
}

/// The link's state as [`LinkMonitor::state`] reports it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkState {
    /// The peer was heard within the timeout.
    pub up: bool,
    /// Ever heard.
    pub heard: bool,
    /// Time since the last datagram, ns (`u64::MAX` if never heard).
    pub silent_ns: u64,
    /// Outages so far (times the link went from up to lost).
    pub outages: u64,
    /// Longest outage that ended, or the current one if longer, ns.
    pub longest_outage_ns: u64,
    /// When the peer was first heard, ns on the caller's clock.
    pub first_heard_ns: Option<u64>,
}

/// Decides from the arrival times of the peer's datagrams whether the link is up.
#[derive(Clone, Debug)]
pub struct LinkMonitor {
    timeout_ns: u64,
    last_ns: Option<u64>,
    first_ns: Option<u64>,
    up: bool,
    outages: u64,
    longest_ns: u64,
}

impl LinkMonitor {
    /// A monitor that calls the link lost after `timeout_ns` without a datagram (at least
    /// 1 ns).
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns: timeout_ns.max(1),
            last_ns: None,
            first_ns: None,
            up: false,
            outages: 0,
            longest_ns: 0,
        }
    }

    /// A valid datagram from the peer arrived at `now_ns`. A time earlier than the last one
    /// (a clock the caller did not keep monotonic) counts as the last one.
    pub fn heard(&mut self, now_ns: u64) -> Option<LinkEvent> {
        let now = self.last_ns.map_or(now_ns, |l| now_ns.max(l));
        let event = match self.last_ns {
            None => Some(LinkEvent::Up),
            Some(last) if !self.up || now - last > self.timeout_ns => {
                let outage_ns = now - last;
                if self.up {
                    // Lost and back between two checks: still an outage.
                    self.outages += 1;
                }
                self.longest_ns = self.longest_ns.max(outage_ns);
                Some(LinkEvent::Restored { outage_ns })
            }
            Some(_) => None,
        };
        self.first_ns.get_or_insert(now);
        self.last_ns = Some(now);
        self.up = true;
        event
    }

    /// Checks at `now_ns` whether the peer has been silent for longer than the timeout.
    pub fn check(&mut self, now_ns: u64) -> Option<LinkEvent> {
        let last = self.last_ns?;
        let silent_ns = now_ns.saturating_sub(last);
        if self.up && silent_ns > self.timeout_ns {
            self.up = false;
            self.outages += 1;
            return Some(LinkEvent::Lost { silent_ns });
        }
        None
    }

    /// The state at `now_ns` (call [`check`](Self::check) first for an up-to-date `up`).
    pub fn state(&self, now_ns: u64) -> LinkState {
        let silent_ns = self.last_ns.map_or(u64::MAX, |l| now_ns.saturating_sub(l));
        let current_outage = if self.up || self.last_ns.is_none() {
            0
        } else {
            silent_ns
        };
        LinkState {
            up: self.up,
            heard: self.last_ns.is_some(),
            silent_ns,
            outages: self.outages,
            longest_outage_ns: self.longest_ns.max(current_outage),
            first_heard_ns: self.first_ns,
        }
    }

    /// The timeout, ns.
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn never_heard_is_down_without_an_outage() {
        let mut m = LinkMonitor::new(100 * MS);
        assert_eq!(m.check(10_000 * MS), None);
        let s = m.state(10_000 * MS);
        assert!(!s.up && !s.heard);
        assert_eq!(
            (s.silent_ns, s.outages, s.first_heard_ns),
            (u64::MAX, 0, None)
        );
    }

    #[test]
    fn up_lost_and_restored_in_order_with_their_durations() {
        let mut m = LinkMonitor::new(100 * MS);
        assert_eq!(m.heard(5 * MS), Some(LinkEvent::Up));
        for t in (10..=100).step_by(10) {
            assert_eq!(m.heard(t * MS), None, "at {t} ms");
            assert_eq!(m.check(t * MS + 50 * MS), None);
        }
        // Silent from 100 ms: exactly the timeout is not yet lost, one ns more is.
        assert_eq!(m.check(200 * MS), None);
        assert_eq!(
            m.check(200 * MS + 1),
            Some(LinkEvent::Lost {
                silent_ns: 100 * MS + 1
            })
        );
        assert_eq!(m.check(300 * MS), None, "lost is reported once");
        let s = m.state(350 * MS);
        assert!(!s.up && s.heard);
        assert_eq!((s.outages, s.longest_outage_ns), (1, 250 * MS));
        assert_eq!(
            m.heard(400 * MS),
            Some(LinkEvent::Restored {
                outage_ns: 300 * MS
            })
        );
        let s = m.state(400 * MS);
        assert!(s.up);
        assert_eq!(
            (
                s.outages,
                s.longest_outage_ns,
                s.silent_ns,
                s.first_heard_ns
            ),
            (1, 300 * MS, 0, Some(5 * MS))
        );
    }

    #[test]
    fn an_outage_between_two_checks_still_counts() {
        let mut m = LinkMonitor::new(100 * MS);
        m.heard(0);
        // No check ran during the silence: the next datagram finds it.
        assert_eq!(
            m.heard(500 * MS),
            Some(LinkEvent::Restored {
                outage_ns: 500 * MS
            })
        );
        let s = m.state(500 * MS);
        assert_eq!((s.outages, s.longest_outage_ns), (1, 500 * MS));
        assert!(s.up);
    }

    #[test]
    fn outages_are_the_gaps_longer_than_the_timeout_however_often_it_is_checked() {
        use rand::{RngExt, SeedableRng};
        let timeout = 100 * MS;
        for seed in 0..200u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut m = LinkMonitor::new(timeout);
            let (mut t, mut last): (u64, Option<u64>) = (0, None);
            let (mut gaps, mut longest, mut lost_events) = (0u64, 0u64, 0u64);
            for _ in 0..300 {
                // Mostly short steps, sometimes a silence past the timeout.
                t += if rng.random_bool(0.1) {
                    rng.random_range(timeout..5 * timeout)
                } else {
                    rng.random_range(0..timeout / 2)
                };
                if rng.random_bool(0.6) {
                    let e = m.heard(t);
                    match last {
                        None => assert_eq!(e, Some(LinkEvent::Up), "seed {seed}"),
                        Some(l) if t - l > timeout => {
                            gaps += 1;
                            longest = longest.max(t - l);
                            assert_eq!(
                                e,
                                Some(LinkEvent::Restored { outage_ns: t - l }),
                                "seed {seed}"
                            );
                        }
                        Some(_) => assert_eq!(e, None, "seed {seed}"),
                    }
                    last = Some(t);
                } else if let Some(LinkEvent::Lost { silent_ns }) = m.check(t) {
                    lost_events += 1;
                    assert!(silent_ns > timeout, "seed {seed}");
                }
                let st = m.state(t);
                let silent = last.map(|l| t - l);
                assert_eq!(st.heard, last.is_some(), "seed {seed}");
                // Up unless a check has seen the silence (a check may not have come yet).
                if silent.is_some_and(|s| s <= timeout) {
                    assert!(st.up, "seed {seed}");
                }
                let ongoing = u64::from(!st.up && st.heard);
                assert_eq!(st.outages, gaps + ongoing, "seed {seed} at {t}");
                assert!(lost_events <= st.outages, "seed {seed}");
                let current = if st.up { 0 } else { silent.unwrap_or(0) };
                assert_eq!(st.longest_outage_ns, longest.max(current), "seed {seed}");
            }
        }
    }

    #[test]
    fn a_clock_going_back_is_taken_as_the_last_time() {
        let mut m = LinkMonitor::new(100 * MS);
        m.heard(1_000 * MS);
        assert_eq!(m.heard(10 * MS), None);
        assert_eq!(m.state(1_000 * MS).silent_ns, 0);
        assert_eq!(m.check(1_050 * MS), None);
    }
}
