//! What a bridge reports: what it sent, received, refused and lost, and its links.

use std::collections::BTreeMap;

use serde::Serialize;

/// Per service, what went out.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SentService {
    /// Samples sent.
    pub samples: u64,
    /// Samples not sent, by `--rate`.
    pub decimated: u64,
    /// Samples found lost on the way from their publishers to the bridge (sequence gaps:
    /// the bridge fell behind and its subscriber's buffer overflowed).
    pub lost_before_sending: u64,
    /// Bytes sent (CDR messages).
    pub bytes: u64,
    /// Samples sent while no host subscribed to them (no link yet, or nobody wants them):
    /// Zenoh dropped them here.
    pub unmatched: u64,
    /// The Zenoh key it went on.
    pub key: String,
    /// Whether it waits for room on a congested link (else dropped there).
    pub block: bool,
}

/// What the sending side did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Sent {
    /// Samples sent, all services.
    pub samples: u64,
    /// Samples not sent, by `--rate`, all services.
    pub decimated: u64,
    /// Bytes sent.
    pub bytes: u64,
    /// Samples sent while no host subscribed to them, all services.
    pub unmatched: u64,
    /// Samples Zenoh would not take (the session closing); not retried.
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
    /// Samples refused (type, size, check, the local publish failed).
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
    /// Samples from the other hosts (Zenoh's delivery on the subscribed keys).
    pub samples: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Samples whose message is not a rop CDR message (too short, wrong encapsulation,
    /// no type named): refused unread.
    pub malformed: u64,
    /// The first of them: what is wrong.
    pub first_malformed: Option<String>,
    /// Samples published here, all services.
    pub published: u64,
    /// Samples refused, all services (malformed ones included).
    pub refused: u64,
    /// Samples lost, all services.
    pub lost: u64,
    /// Stale samples, all services.
    pub stale: u64,
    /// Per service (including refused ones).
    pub services: BTreeMap<String, ReceivedService>,
}

/// One peer host, as its liveliness token showed it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PeerReport {
    /// The address it advertises (its first listening IP endpoint; `null`: it has none,
    /// it only connects or listens on a serial line).
    pub addr: Option<String>,
    /// Its token was alive when the bridge stopped.
    pub up_at_end: bool,
    /// When it was first heard, s after the bridge started.
    pub first_heard_s: Option<f64>,
    /// Outages: times its token went away (link lost, or its bridge gone).
    pub outages: u64,
    /// Longest outage, s (one still going on at the end included).
    pub longest_outage_s: f64,
    /// It said it hears this host (its `hears` token) when the bridge stopped.
    pub peer_hears_us: bool,
    /// The last round trip of the probe to its bridge (a query and its answer), ms; `null`:
    /// none answered.
    pub rtt_ms: Option<f64>,
}

/// The links to the other hosts.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LinkReport {
    /// Silence after which a link counts as lost (Zenoh's lease), s.
    pub timeout_s: f64,
    /// Any peer was alive when the bridge stopped.
    pub up_at_end: bool,
    /// Outages, all peers.
    pub outages: u64,
    /// Longest outage of any peer, s.
    pub longest_outage_s: f64,
    /// Per peer host.
    pub peers: BTreeMap<String, PeerReport>,
    /// Link status samples published on this host's bus (`rop/health/link`).
    pub status_published: u64,
}

/// The bridge's report.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Run id.
    pub run: String,
    /// The link's name (its keys are `rop/LINK/...`).
    pub link_name: String,
    /// This host's name on the link.
    pub host: String,
    /// Endpoints listened on.
    pub listen: Vec<String>,
    /// Endpoints connected to.
    pub connect: Vec<String>,
    /// `tls` (mutual TLS and access control), `tls+usrpwd` (also user/password
    /// authentication, as where a link is serial) or `insecure` (plain TCP, or serial
    /// with no check).
    pub security: String,
    /// Wall time the bridge ran, s.
    pub wall_s: f64,
    /// The sending side.
    pub sent: Sent,
    /// The receiving side.
    pub received: Received,
    /// The links.
    pub link: LinkReport,
    /// What Zenoh refused before rop saw it (TLS handshakes, access control).
    pub refused_by_zenoh: crate::refusals::Refusals,
}
