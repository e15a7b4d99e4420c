//! The datalinks as a host's tools see them: the last [`LinkStatus`] each bridge published
//! on [`rop_contracts::names::LINK_STATUS`], one per peer, what changed, and whether the bridge
//! still speaks at all.
//!
//! The ground station and `rop top` read the statuses; [`LinkBoard`] turns them into news
//! to log and a state to show. A bridge publishes at its keepalive period, at most half its
//! link timeout: no status for longer than the timeout means the bridge itself is gone or
//! stuck, and its last word ("up") no longer holds, so the link is shown *stale*. Several
//! bridges on one host (a ground station with two aircraft) are kept apart by peer. Time
//! comes in as `now_ns` (any monotonic clock of the caller's).

use std::collections::BTreeMap;
use std::net::SocketAddr;

use serde::Serialize;

use rop_contracts::msg::LinkStatus;

/// What changed on a link, to tell the operator.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkNews {
    /// The bridge hears its peer.
    Up(SocketAddr),
    /// The bridge has not heard its peer yet.
    NeverHeard(SocketAddr),
    /// The bridge lost its peer: nothing heard for `silent_s`.
    Lost {
        /// The peer.
        peer: SocketAddr,
        /// Time since the peer was last heard, s.
        silent_s: f64,
    },
    /// Down and up again between two statuses: the outage count rose.
    Outage {
        /// The peer.
        peer: SocketAddr,
        /// Outages so far.
        outages: u64,
    },
    /// No status from the bridge for `quiet_s`, longer than its link timeout.
    Stale {
        /// The peer.
        peer: SocketAddr,
        /// Time since its last status, s.
        quiet_s: f64,
    },
}

impl std::fmt::Display for LinkNews {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Up(p) => write!(f, "datalink to {p} up"),
            Self::NeverHeard(p) => write!(f, "datalink to {p}: nothing heard from it yet"),
            Self::Lost { peer, silent_s } => {
                write!(
                    f,
                    "datalink to {peer} lost: nothing heard for {silent_s:.1} s"
                )
            }
            Self::Outage { peer, outages } => write!(
                f,
                "datalink to {peer} was lost and is back (outages so far: {outages})"
            ),
            Self::Stale { peer, quiet_s } => write!(
                f,
                "datalink to {peer}: no status from its bridge for {quiet_s:.1} s (bridge \
                 gone?); its last state no longer holds"
            ),
        }
    }
}

impl LinkNews {
    /// Whether this is bad news (to log as a warning).
    pub fn is_bad(&self) -> bool {
        !matches!(self, Self::Up(_))
    }
}

/// One link on the board.
#[derive(Clone, Debug, Serialize)]
pub struct LinkEntry {
    /// Its last status.
    pub last: LinkStatus,
    /// When that arrived, ns on the caller's clock.
    #[serde(skip)]
    pub at_ns: u64,
    /// Changes of state seen after the first status: down, up, and an outage between two
    /// statuses as two.
    pub changes: u64,
    /// No status for longer than the link timeout.
    pub stale: bool,
}

impl LinkEntry {
    /// Up by its last status, and that status still fresh.
    pub fn up(&self) -> bool {
        self.last.up == 1 && !self.stale
    }
}

/// The links of a host, by peer.
#[derive(Clone, Debug, Default)]
pub struct LinkBoard {
    links: BTreeMap<SocketAddr, LinkEntry>,
}

impl LinkBoard {
    /// Takes a status that arrived at `now_ns`; returns what changed, if anything.
    pub fn update(&mut self, v: LinkStatus, now_ns: u64) -> Option<LinkNews> {
        let peer = v.peer();
        let news_of = |v: &LinkStatus| {
            if v.up == 1 {
                LinkNews::Up(peer)
            } else if v.silent_ns == u64::MAX {
                LinkNews::NeverHeard(peer)
            } else {
                LinkNews::Lost {
                    peer,
                    silent_s: v.silent_ns as f64 * 1e-9,
                }
            }
        };
        let Some(e) = self.links.get_mut(&peer) else {
            self.links.insert(
                peer,
                LinkEntry {
                    last: v,
                    at_ns: now_ns,
                    changes: 0,
                    stale: false,
                },
            );
            return Some(news_of(&v));
        };
        let was_stale = std::mem::replace(&mut e.stale, false);
        let before = std::mem::replace(&mut e.last, v);
        e.at_ns = now_ns;
        if before.up != v.up {
            e.changes += 1;
            Some(news_of(&v))
        } else if v.up == 1 && v.outages > before.outages {
            e.changes += 2 * (v.outages - before.outages);
            Some(LinkNews::Outage {
                peer,
                outages: v.outages,
            })
        } else if was_stale {
            // The bridge speaks again, in the state it was in.
            Some(news_of(&v))
        } else {
            None
        }
    }

    /// Marks stale the links whose bridge has said nothing for longer than their timeout
    /// at `now_ns`; returns the news of each newly stale one.
    pub fn expire(&mut self, now_ns: u64) -> Vec<LinkNews> {
        let mut news = Vec::new();
        for (peer, e) in &mut self.links {
            let quiet = now_ns.saturating_sub(e.at_ns);
            let timeout_ns = u64::from(e.last.timeout_ms.max(1)) * 1_000_000;
            if !e.stale && quiet > timeout_ns {
                e.stale = true;
                news.push(LinkNews::Stale {
                    peer: *peer,
                    quiet_s: quiet as f64 * 1e-9,
                });
            }
        }
        news
    }

    /// The links, by peer.
    pub fn entries(&self) -> impl Iterator<Item = (&SocketAddr, &LinkEntry)> {
        self.links.iter()
    }

    /// One line on every link (`none` without any), for an operator.
    pub fn summary(&self) -> String {
        if self.links.is_empty() {
            return "none".into();
        }
        let all: Vec<String> = self
            .links
            .iter()
            .map(|(p, e)| {
                let state = if e.stale {
                    "stale"
                } else if e.up() {
                    "up"
                } else {
                    "down"
                };
                format!(
                    "{p} {state} (outages {}, peer hears us: {})",
                    e.last.outages,
                    e.last.peer_hears_us == 1
                )
            })
            .collect();
        all.join("; ")
    }

    /// The board as JSON: peer → entry.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::Value::Object(
            self.links
                .iter()
                .map(|(p, e)| (p.to_string(), serde_json::json!(e)))
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn status(port: u16, up: u8, outages: u64) -> LinkStatus {
        LinkStatus {
            peer_ip: std::net::Ipv4Addr::LOCALHOST.to_ipv6_mapped().octets(),
            peer_port: port,
            up,
            outages,
            silent_ns: if up == 1 { 0 } else { 2_000 * MS },
            timeout_ms: 1000,
            ..LinkStatus::default()
        }
    }

    #[test]
    fn news_for_every_change_and_none_for_the_same_state() {
        let mut b = LinkBoard::default();
        let p: SocketAddr = "127.0.0.1:7400".parse().unwrap_or_else(|_| unreachable!());
        let never = LinkStatus {
            silent_ns: u64::MAX,
            ..status(7400, 0, 0)
        };
        assert_eq!(b.update(never, 0), Some(LinkNews::NeverHeard(p)));
        assert_eq!(
            b.update(status(7400, 1, 0), 250 * MS),
            Some(LinkNews::Up(p))
        );
        assert_eq!(b.update(status(7400, 1, 0), 500 * MS), None);
        assert_eq!(
            b.update(status(7400, 0, 1), 750 * MS),
            Some(LinkNews::Lost {
                peer: p,
                silent_s: 2.0
            })
        );
        assert_eq!(
            b.update(status(7400, 1, 1), 1_000 * MS),
            Some(LinkNews::Up(p))
        );
        // Down and up between two statuses: told, and counted as two changes.
        assert_eq!(
            b.update(status(7400, 1, 2), 1_250 * MS),
            Some(LinkNews::Outage {
                peer: p,
                outages: 2
            })
        );
        let (_, e) = b.entries().next().unwrap_or_else(|| unreachable!());
        assert_eq!(e.changes, 5);
        assert!(e.up());
    }

    #[test]
    fn a_bridge_that_falls_silent_makes_its_link_stale_until_it_speaks() {
        let mut b = LinkBoard::default();
        let p: SocketAddr = "127.0.0.1:7400".parse().unwrap_or_else(|_| unreachable!());
        b.update(status(7400, 1, 0), 0);
        assert!(
            b.expire(1_000 * MS).is_empty(),
            "exactly the timeout is not stale"
        );
        let news = b.expire(1_000 * MS + 1);
        assert!(
            matches!(news[..], [LinkNews::Stale { peer, .. }] if peer == p),
            "{news:?}"
        );
        assert!(b.expire(5_000 * MS).is_empty(), "told once");
        let (_, e) = b.entries().next().unwrap_or_else(|| unreachable!());
        assert!(!e.up(), "its last word no longer holds");
        assert_eq!(
            b.update(status(7400, 1, 0), 6_000 * MS),
            Some(LinkNews::Up(p))
        );
        assert_eq!(b.to_json()["127.0.0.1:7400"]["stale"], false);
    }

    #[test]
    fn two_bridges_are_kept_apart() {
        let mut b = LinkBoard::default();
        b.update(status(7400, 1, 0), 0);
        b.update(status(7401, 0, 0), 0);
        // Their statuses interleave: no news, since neither changed.
        for t in 1..10 {
            assert_eq!(b.update(status(7400, 1, 0), t * 250 * MS), None);
            assert_eq!(b.update(status(7401, 0, 0), t * 250 * MS), None);
        }
        let ups: Vec<bool> = b.entries().map(|(_, e)| e.up()).collect();
        assert_eq!(ups, [true, false]);
        assert_eq!(
            b.summary(),
            "127.0.0.1:7400 up (outages 0, peer hears us: false); \
             127.0.0.1:7401 down (outages 0, peer hears us: false)"
        );
        assert_eq!(LinkBoard::default().summary(), "none");
        assert_eq!(b.to_json().as_object().map(|o| o.len()), Some(2));
    }
}
