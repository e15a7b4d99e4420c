//! What a bridge reports: what it sent, received, refused and lost, and the link.

use std::collections::BTreeMap;

use serde::Serialize;

/// Per service, what went out.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SentService {
    /// Samples sent.
    pub samples: u64,
    /// Samples not sent, by `--rate`.
    pub decimated: u64,
    /// Datagrams sent.
    pub datagrams: u64,
    /// Bytes sent (datagrams, UDP payload).
    pub bytes: u64,
}

/// What the sending side did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Sent {
    /// Samples sent, all services.
    pub samples: u64,
    /// Samples not sent, by `--rate`, all services.
    pub decimated: u64,
    /// Datagrams sent (keepalives included).
    pub datagrams: u64,
    /// Bytes sent.
    pub bytes: u64,
    /// Keepalives sent.
    pub keepalives: u64,
    /// Datagrams the socket would not send (e.g. the peer's port unreachable); not retried.
    pub send_errors: u64,
    /// The first of them.
    pub first_send_error: Option<String>,
    /// Samples found lost on the way from their publishers to the bridge (sequence gaps).
    pub lost_before_sending: u64,
    /// Services matched by `--send` that could not be subscribed to, with the reason.
    pub skipped: BTreeMap<String, String>,
    /// Per service.
    pub services: BTreeMap<String, SentService>,
}

/// Per service, what came in.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ReceivedService {
    /// Samples published here.
    pub published: u64,
    /// Samples refused (steps 2 to 4 of the module docs, or the local publish failed).
    pub refused: u64,
    /// The first refusal, with its reason.
    pub first_refusal: Option<String>,
    /// Samples missing between two published ones (sequence gaps, per source).
    pub lost: u64,
    /// Samples not newer than the last published from their source (dropped).
    pub stale: u64,
}

/// What the receiving side did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Received {
    /// Datagrams from the peer (keepalives included).
    pub datagrams: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Datagrams the peer sent that never arrived (gaps in its datagram counter).
    pub datagrams_lost: u64,
    /// Datagrams that did not decode, or contradicted earlier fragments of their sample.
    pub corrupt: u64,
    /// The first of them: what is wrong and where.
    pub first_corrupt: Option<String>,
    /// Datagrams from an address other than `--peer` (refused unread).
    pub foreign: u64,
    /// The first such address.
    pub first_foreign: Option<String>,
    /// Receive errors reporting the peer unreachable (ICMP), not fatal.
    pub peer_unreachable: u64,
    /// Samples dropped with fragments missing (timeout or too many incomplete at once).
    pub incomplete: u64,
    /// Datagrams of samples already complete (the link duplicated them), ignored.
    pub duplicates: u64,
    /// Samples published here, all services.
    pub published: u64,
    /// Samples refused, all services.
    pub refused: u64,
    /// Samples lost, all services.
    pub lost: u64,
    /// Stale samples, all services.
    pub stale: u64,
    /// Per service (including refused ones).
    pub services: BTreeMap<String, ReceivedService>,
}

/// The bridge's report.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Run id.
    pub run: String,
    /// Local address.
    pub bind: String,
    /// Peer address.
    pub peer: String,
    /// Largest datagram.
    pub mtu: usize,
    /// The socket's receive buffer as the kernel granted it, bytes (Linux reports twice
    /// what it counts against the limit).
    pub recv_buffer_bytes: usize,
    /// Wall time the bridge ran, s.
    pub wall_s: f64,
    /// The sending side.
    pub sent: Sent,
    /// The receiving side.
    pub received: Received,
    /// The link to the peer.
    pub link: LinkReport,
}

/// The link, as the keepalives and the peer's data showed it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LinkReport {
    /// Keepalive period, s.
    pub keepalive_s: f64,
    /// Silence after which the link counts as lost, s.
    pub timeout_s: f64,
    /// The peer was heard within the timeout when the bridge stopped.
    pub up_at_end: bool,
    /// When the peer was first heard, s after the bridge started (`null`: never).
    pub first_heard_s: Option<f64>,
    /// Time since the last valid datagram from the peer when the bridge stopped, s
    /// (`null`: never heard).
    pub silent_at_end_s: Option<f64>,
    /// Outages: times the peer went unheard for longer than the timeout.
    pub outages: u64,
    /// Longest outage, s (the one still going on at the end included).
    pub longest_outage_s: f64,
    /// Keepalives received from the peer.
    pub keepalives_received: u64,
    /// Keepalives refused (wrong type or size, or failing the check); the first reason.
    pub keepalives_refused: u64,
    /// The first refused keepalive, and why.
    pub first_refused_keepalive: Option<String>,
    /// The peer's last keepalive said it heard this side.
    pub peer_hears_us: bool,
    /// Datagrams the peer said it received from this side (its last keepalive).
    pub peer_datagrams_received: u64,
    /// Datagrams of this side's the peer said it found missing (its last keepalive).
    pub peer_datagrams_lost: u64,
    /// Round trips of the keepalives measured (a keepalive out, the peer's echo of it back).
    pub round_trips: u64,
    /// Their shortest, last and longest, ms (`null`: none measured).
    pub rtt_min_ms: Option<f64>,
    /// The last.
    pub rtt_last_ms: Option<f64>,
    /// The longest.
    pub rtt_max_ms: Option<f64>,
    /// Link status samples published on this host's bus (`rop/health/link`).
    pub status_published: u64,
}
