//! What Zenoh refuses before rop sees it, counted: connections its TLS or QUIC listener
//! turns away (no certificate, another CA's, garbage on the port) or its handshake refuses
//! (a wrong user or password on a serial link), and messages its access control denies (a
//! peer publishing on a key its role may not).
//!
//! Zenoh has no counter for either; it logs each one (a warning or an error for a refused
//! connection, a trace event for an access-control decision). [`layer`] is a `tracing` layer,
//! with its own filter, that counts those events without printing them, so the bridge's
//! report can say how many there were whatever `RUST_LOG` is. The messages matched are
//! Zenoh 1.10's (the version is pinned); `tests/multiprocess/link_security.rs` fails if a
//! refusal goes uncounted.

use std::cell::RefCell;
use std::fmt::{self, Write as _};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::{Context, Layer};
use tracing_subscriber::registry::LookupSpan;

/// Zenoh's TLS link (its listener's accept loop).
const TLS: &str = "zenoh_link_tls";
/// Zenoh's QUIC links (their listener's accept loop).
const QUIC: &str = "zenoh_link_commons::quic";
/// Zenoh's session handshake on an accepted link (where a wrong user or password of a
/// serial link is refused).
const ACCEPT: &str = "zenoh_transport::unicast::establishment::accept";
/// Zenoh's access control.
const ACL: &str = "zenoh::net::routing::interceptor::access_control";

static CONNECTIONS: AtomicU64 = AtomicU64::new(0);
static PUTS: AtomicU64 = AtomicU64::new(0);
static DECLARATIONS: AtomicU64 = AtomicU64::new(0);
/// The first refusal's message, as Zenoh logged it.
static FIRST: OnceLock<String> = OnceLock::new();

/// What Zenoh refused in this process so far.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Refusals {
    /// Connections refused by the TLS or QUIC listener (handshake failed: no certificate,
    /// one of another CA, not TLS at all) or at the session's opening (a wrong user or
    /// password). A peer that keeps retrying counts each attempt.
    pub connections: u64,
    /// Samples a connected peer put on a key its role may not publish (denied by the
    /// access control on their way in).
    pub puts: u64,
    /// Other messages the access control denied (a subscription, queryable or liveliness
    /// token outside the link's keys).
    pub declarations: u64,
    /// The first refusal, as Zenoh logged it.
    pub first: Option<String>,
}

impl Refusals {
    /// Everything refused.
    pub fn total(&self) -> u64 {
        self.connections + self.puts + self.declarations
    }
}

/// The counts so far (zero unless [`layer`] is installed).
pub fn snapshot() -> Refusals {
    Refusals {
        connections: CONNECTIONS.load(Ordering::Relaxed),
        puts: PUTS.load(Ordering::Relaxed),
        declarations: DECLARATIONS.load(Ordering::Relaxed),
        first: FIRST.get().cloned(),
    }
}

/// The counting layer, filtered to the events it counts (add it to the process's
/// subscriber next to the printing layer; it prints nothing).
pub fn layer<S>() -> impl Layer<S>
where
    S: Subscriber + for<'span> LookupSpan<'span>,
{
    let only = Targets::new()
        .with_target(TLS, LevelFilter::WARN)
        .with_target(QUIC, LevelFilter::WARN)
        .with_target(ACCEPT, LevelFilter::DEBUG)
        .with_target(ACL, LevelFilter::TRACE);
    Counter.with_filter(only)
}

/// What one event is, if it is a refusal.
#[derive(Debug, PartialEq, Eq)]
enum Kind {
    Connection,
    Put,
    Declaration,
}

/// Reads an event's target, level and message into a [`Kind`]. `caching` is the key whose
/// permissions the access control is computing on this thread, if it is: when a peer
/// declares a key, Zenoh decides every kind of message on it in advance ("caching
/// permissions for `KEY`", then one decision per kind). Those decisions refuse nothing;
/// a refusal is a decision applied to a message that came ("Using cached result: …", or
/// one made for a key without a cache).
fn classify(
    caching: &mut Option<String>,
    target: &str,
    level: Level,
    message: &str,
) -> Option<Kind> {
    if target.starts_with(ACL) {
        if let Some((_, rest)) = message.split_once("caching permissions for `") {
            *caching = rest.split_once('`').map(|(k, _)| k.to_owned());
            return None;
        }
        let cached = message.starts_with("Using cached result: ");
        let (denied, what) = match message.split_once(" is unauthorized to ") {
            Some((_, what)) => (true, what),
            None => (false, message.split_once(" is authorized to ")?.1),
        };
        let key = what.rsplit_once(" on ").map_or("", |(_, k)| k);
        if !cached && caching.as_deref() == Some(key) {
            return None; // deciding in advance
        }
        *caching = None;
        if !denied {
            return None;
        }
        return Some(if what.starts_with("Put ") {
            Kind::Put
        } else {
            Kind::Declaration
        });
    }
    if target.starts_with(ACCEPT) {
        let auth = message.contains("Invalid password") || message.contains("Invalid user");
        return auth.then_some(Kind::Connection);
    }
    let link = target.starts_with(TLS) || target.starts_with(QUIC);
    let accept = message.contains("accept")
        || message.contains("Hint: increase the system open file limit")
        || message.contains("client cert");
    (link && level <= Level::WARN && accept).then_some(Kind::Connection)
}

struct Counter;

/// Per thread: the key whose permissions the access control is computing, and the buffer
/// an event's text is read into (reused: Zenoh's access control logs every message it
/// allows, so this runs once per sample on a TLS link).
#[derive(Default)]
struct Local {
    caching: Option<String>,
    text: Message,
}

thread_local! {
    static LOCAL: RefCell<Local> = RefCell::new(Local::default());
}

impl<S: Subscriber> Layer<S> for Counter {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        LOCAL.with_borrow_mut(|l| {
            l.text.0.clear();
            event.record(&mut l.text);
            let counter = match classify(&mut l.caching, meta.target(), *meta.level(), &l.text.0) {
                Some(Kind::Connection) => &CONNECTIONS,
                Some(Kind::Put) => &PUTS,
                Some(Kind::Declaration) => &DECLARATIONS,
                None => return,
            };
            counter.fetch_add(1, Ordering::Relaxed);
            if FIRST.get().is_none() {
                let _ = FIRST.set(l.text.0.clone());
            }
        });
    }
}

/// An event's `message` field, as text.
#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_s_refusals_are_told_from_its_other_events() {
        let acl = "zenoh::net::routing::interceptor::access_control";
        let mut state = None;
        let mut c = |t: &str, l: Level, m: &str| classify(&mut state, t, l, m);
        assert_eq!(
            c(
                acl,
                Level::TRACE,
                "Using cached result: 1a2b is unauthorized to Put (ingress) on rop/l/vehicle/extman1"
            ),
            Some(Kind::Put)
        );
        assert_eq!(
            c(
                acl,
                Level::TRACE,
                "1a2b on ground is unauthorized to Declare Subscriber (ingress) on x/y"
            ),
            Some(Kind::Declaration)
        );
        assert_eq!(
            c(
                acl,
                Level::TRACE,
                "Using cached result: 1a2b is authorized to Put (ingress) on rop/l/gcs/commands"
            ),
            None
        );
        assert_eq!(
            c(
                "zenoh_link_tls::unicast",
                Level::WARN,
                "received corrupt message of type InvalidContentType. Hint: increase the system open file limit."
            ),
            Some(Kind::Connection)
        );
        assert_eq!(
            c(
                "zenoh_link_commons::quic::unicast",
                Level::ERROR,
                "Cannot accept QUIC connection: ConnectionLost"
            ),
            Some(Kind::Connection)
        );
        // Decided in advance when a peer declares a key: not a refusal, but the same
        // decision applied to a sample that came is.
        let key = "rop/l/vehicle/extman0";
        assert_eq!(
            c(
                acl,
                Level::TRACE,
                &format!("ACL (ingress): caching permissions for `{key}` ...")
            ),
            None
        );
        for what in ["Query (ingress)", "Put (ingress)", "Delete (ingress)"] {
            let m = format!("1a2b on gcs is unauthorized to {what} on {key}");
            assert_eq!(c(acl, Level::TRACE, &m), None, "{m}");
        }
        let applied =
            format!("Using cached result: 1a2b is unauthorized to Put (ingress) on {key}");
        assert_eq!(c(acl, Level::TRACE, &applied), Some(Kind::Put));
        // A decision made for a key without a cache is applied at once.
        let direct = format!("1a2b on gcs is unauthorized to Put (ingress) on {key}");
        assert_eq!(c(acl, Level::TRACE, &direct), Some(Kind::Put));
        let accept = "zenoh_transport::unicast::establishment::accept";
        assert_eq!(
            c(
                accept,
                Level::DEBUG,
                "UsrPwd extension - Recv OpenSyn. Invalid password."
            ),
            Some(Kind::Connection)
        );
        assert_eq!(c(accept, Level::DEBUG, "Received a close message"), None);
        // Said at start when names are not verified: not a refusal.
        assert_eq!(
            c(
                "zenoh_link_commons::quic::utils",
                Level::WARN,
                "Skipping name verification of QUIC server"
            ),
            None
        );
        assert_eq!(
            c(
                "zenoh_link_tls::unicast",
                Level::DEBUG,
                "Can not accept TLS connection: x"
            ),
            None
        );
    }

    #[test]
    fn the_layer_counts_events_it_is_given() {
        use tracing_subscriber::prelude::*;
        let before = snapshot();
        let sub = tracing_subscriber::registry().with(layer());
        tracing::subscriber::with_default(sub, || {
            tracing::trace!(
                target: "zenoh::net::routing::interceptor::access_control",
                "Using cached result: {} is unauthorized to {} on {}",
                "1a2b",
                "Put (ingress)",
                "rop/l/vehicle/extman1"
            );
            tracing::warn!(target: "zenoh_link_tls::unicast", "bad. Hint: increase the system open file limit.");
            tracing::warn!(target: "rop_bridge", "unrelated: Put (ingress) is unauthorized to");
        });
        let after = snapshot();
        assert!(after.puts > before.puts, "{before:?} {after:?}");
        assert!(
            after.connections > before.connections,
            "{before:?} {after:?}"
        );
    }
}
