//! The command line of `rop bridge`, checked whole before anything starts.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, bail};

use crate::config::{Security, check_endpoint};
use crate::keys::{check_chunk, pattern_key};
use rop_contracts::names::LINK_STATUS;
use rop_record::recorder::matches;

/// Services that never cross hosts: the lockstep protocol of one host's run.
pub const HOST_LOCAL: &str = "rop/clock/";
/// Most services a bridge publishes for its peer (a `--receive` prefix could otherwise let
/// the peer create services without end).
pub const MAX_SERVICES: usize = 64;
/// Most services the report lists by name; the counts of any others go under [`OTHERS`].
pub const MAX_REPORTED: usize = 256;
/// The report's entry for services beyond [`MAX_REPORTED`].
pub const OTHERS: &str = "(other services)";

/// Arguments of `rop bridge`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run id (the run's namespace on this host).
    #[arg(long)]
    pub run: String,
    /// The link's name: its services are keys `rop/LINK/...` (one chunk: letters, digits,
    /// `-`, `_`).
    #[arg(long, default_value = crate::keys::DEFAULT_LINK)]
    pub link: String,
    /// This host's name on the link (its liveliness token; with `--certs`, also the name
    /// of its certificate, `DIR/HOST.pem`).
    #[arg(long)]
    pub host: String,
    /// Zenoh endpoints to listen on (`tls/IP:PORT` or `quic/IP:PORT`, mutual TLS over TCP
    /// or QUIC; `tcp/IP:PORT` with `--insecure`; `serial/DEVICE#baudrate=N`, a serial line
    /// such as a radio modem's, e.g. `serial//dev/ttyUSB0#baudrate=57600`, authenticated
    /// by user and password; comma separated or repeated).
    #[arg(long, value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Zenoh endpoints of the other hosts' bridges to connect to (same form); retried
    /// until they answer, and after a link is lost. Over a serial line the ground host
    /// connects and the aircraft listens (only the listening side learns who the other is).
    #[arg(long, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// The link's certificates (`rop link certs` writes them): `ca.pem`, and this host's
    /// `HOST.pem` and `HOST.key`. Mutual TLS: a peer without a certificate of the same CA
    /// cannot connect. For serial links also this host's credentials, `HOST.password`,
    /// and `HOST.peers`, the passwords of the hosts that may open a link to it.
    #[arg(long, required_unless_present = "insecure")]
    pub certs: Option<PathBuf>,
    /// Common names of the ground's certificates: they may publish commands only
    /// (`rop/gcs/`, `rop/world/edits`).
    #[arg(long, value_delimiter = ',', default_value = "gcs")]
    pub ground_hosts: Vec<String>,
    /// Common names of the aircraft's certificates: they may publish state, trajectories,
    /// the world database and status (`rop/vehicle/`, `rop/plan/`, `rop/world/...`,
    /// `rop/health/`).
    #[arg(long, value_delimiter = ',', default_value = "onboard1,onboard2")]
    pub aircraft_hosts: Vec<String>,
    /// Plain TCP, no certificates, no access control: anyone who reaches the port is a
    /// peer. Only for a bench or a closed test network; logged as a warning.
    #[arg(long, conflicts_with = "certs")]
    pub insecure: bool,
    /// Present and check the serial links' user/password credentials on TLS and QUIC links
    /// too (always on where an endpoint is serial). A bridge with a serial endpoint asks
    /// every peer for them, on every link, so the hosts it links with over TLS or QUIC
    /// need this flag.
    #[arg(long, conflicts_with = "insecure")]
    pub usrpwd: bool,
    /// Services sent to the other hosts (comma separated; a name ending in `/` is a prefix).
    #[arg(long, value_delimiter = ',')]
    pub send: Vec<String>,
    /// Services accepted from the other hosts and published here (same form). Nothing else
    /// is subscribed to.
    #[arg(long, value_delimiter = ',')]
    pub receive: Vec<String>,
    /// Sent services (names or prefixes) whose samples wait for room when the link is
    /// congested instead of being dropped (Zenoh's congestion control `block`). Commands
    /// (`rop/gcs/`) always do, at high priority; other services are dropped under
    /// congestion, the newest sample superseding, by default.
    #[arg(long, value_delimiter = ',')]
    pub block: Vec<String>,
    /// Send at most this many samples a second of a service (`NAME=HZ`, comma separated or
    /// repeated; a name ending in `/` is a prefix of `--send`'s services; where several
    /// match, the exact name, else the longest prefix), counted in the samples' own time
    /// (`time_ns`: simulated time from a lockstep run; samples whose time does not advance
    /// are thinned to the first), per source. The samples kept are numbered anew (1, 2, 3,
    /// ...), so the far side's sequence gaps are the link's losses alone; their tick and
    /// time stay as published.
    #[arg(long, value_delimiter = ',')]
    pub rate: Vec<String>,
    /// Look for new services to send this often, s (only when the run's service files
    /// changed).
    #[arg(long, default_value_t = 0.2)]
    pub discover_every_s: f64,
    /// Call a link lost when its peer has been silent this long, s (Zenoh's link lease;
    /// keepalives go every quarter of it).
    #[arg(long, default_value_t = 1.0)]
    pub link_timeout_s: f64,
    /// Publish no link status (`rop/health/link`) on this host's bus (`rop run` sets it in
    /// lockstep, where only the run's own clock may stamp samples).
    #[arg(long)]
    pub no_status: bool,
    /// Lockstep: send from the run as its lagging participant in this slot (`rop run` sets
    /// it), so the run never outruns the bridge and nothing is lost before sending.
    #[arg(long)]
    pub slot: Option<u32>,
    /// Lockstep: before joining, wait until the participants in slots 0..N have joined
    /// (they create their services first).
    #[arg(long, default_value_t = 0)]
    pub await_slots: u32,
    /// Lockstep: the run may be at most this many ticks ahead of the bridge (1 to 32).
    #[arg(long, default_value_t = rop_contracts::names::MAX_LAG_TICKS, value_parser = clap::value_parser!(u64).range(1..=rop_contracts::names::MAX_LAG_TICKS))]
    pub lag_ticks: u64,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Also write the report (JSON) to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

impl Args {
    /// How this bridge authenticates its peers.
    pub fn security(&self) -> anyhow::Result<Security> {
        match &self.certs {
            Some(dir) if !self.insecure => Security::from_dir(
                dir,
                &self.host,
                self.ground_hosts.clone(),
                self.aircraft_hosts.clone(),
            ),
            _ => Ok(Security::Insecure),
        }
    }

    /// The address this bridge advertises to its peers: its first listening endpoint's.
    pub fn advertised(&self) -> Option<SocketAddr> {
        self.listen.iter().find_map(|e| {
            Security::protocols(self.insecure)
                .iter()
                .find_map(|p| crate::config::endpoint_addr(p, e))
        })
    }
}

/// Checks one `--send` / `--receive` list.
pub(crate) fn check_patterns(flag: &str, patterns: &[String]) -> anyhow::Result<()> {
    for p in patterns {
        if p.is_empty() {
            bail!("{flag}: an empty service name");
        }
        if p == LINK_STATUS.name {
            bail!(
                "{flag} {p:?}: the link status is each bridge's own, from Zenoh's liveliness \
                 tokens (`link` in its report)"
            );
        }
        // A wider prefix (`rop/`) may include it: those services are skipped.
        if p.starts_with(HOST_LOCAL) {
            bail!(
                "{flag} {p:?}: the lockstep protocol ({HOST_LOCAL}) is one host's own and never \
                 crosses to another"
            );
        }
    }
    Ok(())
}

/// Whether one pattern can match a name the other matches.
pub(crate) fn overlap(a: &str, b: &str) -> bool {
    a == b || (a.ends_with('/') && b.starts_with(a)) || (b.ends_with('/') && a.starts_with(b))
}

/// The `--rate` entries: (name or prefix, least time between two samples kept, ns).
pub(crate) fn rates(args: &Args) -> anyhow::Result<Vec<(String, u64)>> {
    args.rate
        .iter()
        .map(|r| {
            let (name, hz) = r
                .rsplit_once('=')
                .with_context(|| format!("--rate {r:?}: not NAME=HZ"))?;
            if name.is_empty() {
                bail!("--rate {r:?}: an empty service name");
            }
            if !args.send.iter().any(|s| overlap(s, name)) {
                bail!("--rate {r:?}: {name:?} is not among what --send sends");
            }
            let hz: f64 = hz
                .parse()
                .ok()
                .filter(|h: &f64| h.is_finite() && *h > 0.0 && *h <= 1e6)
                .with_context(|| {
                    format!("--rate {r:?}: {hz:?} is not a rate in Hz (above 0, at most 1e6)")
                })?;
            Ok((name.to_owned(), (1e9 / hz).round() as u64))
        })
        .collect()
}

/// The period of the `--rate` rule for `name`: the most specific one that matches (an
/// exact name, else the longest prefix).
pub(crate) fn rate_for(rates: &[(String, u64)], name: &str) -> Option<u64> {
    rates
        .iter()
        .filter(|(p, _)| matches(std::slice::from_ref(p), name))
        .max_by_key(|(p, _)| p.len())
        .map(|(_, ns)| *ns)
}

/// Checks the arguments before anything is opened.
pub(crate) fn check_args(args: &Args) -> anyhow::Result<()> {
    if args.send.is_empty() && args.receive.is_empty() {
        bail!("nothing to bridge: give --send and/or --receive (service names or prefixes)");
    }
    check_chunk("--link", &args.link)?;
    check_chunk("--host", &args.host)?;
    for h in args.ground_hosts.iter().chain(&args.aircraft_hosts) {
        check_chunk("--ground-hosts/--aircraft-hosts", h)?;
    }
    if let Some(h) = args
        .ground_hosts
        .iter()
        .find(|h| args.aircraft_hosts.contains(h))
    {
        bail!("{h:?} is both a ground host and an aircraft host");
    }
    check_patterns("--send", &args.send)?;
    check_patterns("--receive", &args.receive)?;
    for p in args.send.iter().chain(&args.receive) {
        pattern_key(&args.link, p).with_context(|| format!("--send/--receive {p:?}"))?;
    }
    for p in &args.block {
        if !args.send.iter().any(|s| overlap(s, p)) {
            bail!("--block {p:?}: not among what --send sends");
        }
        pattern_key(&args.link, p).with_context(|| format!("--block {p:?}"))?;
    }
    for s in &args.send {
        if let Some(r) = args.receive.iter().find(|r| overlap(s, r)) {
            bail!(
                "--send {s:?} and --receive {r:?} overlap: a service both sent and received \
                 would loop between the hosts"
            );
        }
    }
    if args.listen.is_empty() && args.connect.is_empty() {
        bail!("no link: give --listen and/or --connect (Zenoh endpoints, e.g. tls/127.0.0.1:7447)");
    }
    let protos = Security::protocols(args.insecure);
    for e in &args.listen {
        check_endpoint("--listen", protos, e)?;
    }
    for e in &args.connect {
        check_endpoint("--connect", protos, e)?;
    }
    check_serial_roles(args)?;
    if !(args.discover_every_s.is_finite() && args.discover_every_s > 0.0) {
        bail!(
            "--discover-every-s {}: must be a positive number of seconds",
            args.discover_every_s
        );
    }
    if !(args.link_timeout_s.is_finite() && (0.1..=3600.0).contains(&args.link_timeout_s)) {
        bail!(
            "--link-timeout-s {}: must be a number of seconds from 0.1 to 3600",
            args.link_timeout_s
        );
    }
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d >= 0.0)
    {
        bail!("--duration-s {d}: must be a number of seconds, 0 or more");
    }
    rates(args)?;
    if let Some(slot) = args.slot {
        if !args.receive.is_empty() {
            bail!(
                "--slot {slot} with --receive: a lockstep run takes nothing from another host \
                 (its ticks are its own)"
            );
        }
        if args.send.is_empty() {
            bail!("--slot {slot}: nothing to send (--send)");
        }
        if slot as usize >= rop_contracts::names::MAX_PARTICIPANTS {
            bail!(
                "--slot {slot}: lockstep slots are 0..{}",
                rop_contracts::names::MAX_PARTICIPANTS
            );
        }
    }
    Ok(())
}

/// Checks who may open a serial link: with authentication, only a ground host connects
/// over one (its peer, the aircraft, checks its password and knows it as the ground; the
/// opener is told nothing it could check, so what an aircraft host would accept from a
/// serial peer it opened could not be known to be the ground's commands), and a host does
/// not both listen and connect over serial (its accepted peers would get the rights of the
/// peer it connected to).
fn check_serial_roles(args: &Args) -> anyhow::Result<()> {
    use crate::serial::is_serial;
    if args.insecure {
        return Ok(());
    }
    let connects = args.connect.iter().find(|e| is_serial(e));
    let listens = args.listen.iter().any(|e| is_serial(e));
    if let Some(e) = connects {
        if !args.ground_hosts.contains(&args.host) {
            bail!(
                "--connect {e:?}: over a serial line the ground host connects and the aircraft \
                 listens ({:?} is not among --ground-hosts): Zenoh's user/password check \
                 authenticates only the side that opens the link, and commands must come \
                 from an authenticated ground",
                args.host
            );
        }
        if listens {
            bail!(
                "--connect {e:?} with a serial --listen: a host connects or listens over serial, \
                 not both (the peer it connects to is known by its link alone)"
            );
        }
    }
    Ok(())
}

/// Whether a sent service waits for room on a congested link (`--block`, and commands).
pub(crate) fn blocks(args_block: &[String], name: &str) -> bool {
    name.starts_with("rop/gcs/") || matches(args_block, name)
}

/// Checks a `rop bridge` command line (`argv[0]` = `bridge`) as `rop bridge` would, without
/// opening anything: `rop run --bridge-arg` refuses a bad one before any process starts.
pub fn check(argv: &[String]) -> anyhow::Result<Args> {
    #[derive(clap::Parser)]
    struct Line {
        #[command(flatten)]
        args: Args,
    }
    let line = <Line as clap::Parser>::try_parse_from(argv)
        .map_err(|e| anyhow::anyhow!("{}", e.render().to_string().trim_end()))?;
    check_args(&line.args)?;
    Ok(line.args)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(send: &[&str], receive: &[&str]) -> Args {
        Args {
            run: "r".into(),
            link: "demo".into(),
            host: "gcs".into(),
            listen: vec!["tls/127.0.0.1:7447".into()],
            connect: Vec::new(),
            certs: Some("certs".into()),
            ground_hosts: vec!["gcs".into()],
            aircraft_hosts: vec!["onboard1".into()],
            insecure: false,
            usrpwd: false,
            send: send.iter().map(|s| s.to_string()).collect(),
            receive: receive.iter().map(|s| s.to_string()).collect(),
            block: Vec::new(),
            discover_every_s: 0.2,
            rate: Vec::new(),
            slot: None,
            await_slots: 0,
            lag_ticks: rop_contracts::names::MAX_LAG_TICKS,
            link_timeout_s: 1.0,
            no_status: false,
            duration_s: None,
            report: None,
        }
    }

    fn refused(a: &Args) -> String {
        match check_args(a) {
            Ok(()) => String::new(),
            Err(e) => format!("{e:#}"),
        }
    }

    #[test]
    fn bad_arguments_are_refused_with_the_reason() {
        assert_eq!(refused(&args(&["rop/vehicle/"], &["rop/gcs/commands"])), "");
        let v = || args(&["rop/vehicle/"], &[]);
        let cases: Vec<(Args, &str)> = vec![
            (args(&[], &[]), "nothing to bridge"),
            (args(&["rop/vehicle/"], &["rop/vehicle/extman1"]), "overlap"),
            (args(&["rop/"], &["rop/gcs/"]), "overlap"),
            (args(&["rop/clock/tick"], &[]), "lockstep protocol"),
            (args(&[], &["rop/clock/"]), "lockstep protocol"),
            (args(&[""], &[]), "empty service name"),
            (args(&["other/x"], &[]), "only rop's services"),
            (args(&["rop/alive/"], &[]), "the bridges' own key space"),
            (
                Args {
                    listen: vec!["tcp/127.0.0.1:7447".into()],
                    ..v()
                },
                "plain tcp/ only with --insecure",
            ),
            (
                Args {
                    listen: Vec::new(),
                    ..v()
                },
                "no link",
            ),
            (
                Args {
                    host: "a b".into(),
                    ..v()
                },
                "--host",
            ),
            (
                Args {
                    aircraft_hosts: vec!["gcs".into()],
                    ..v()
                },
                "both a ground host and an aircraft host",
            ),
            (
                Args {
                    block: vec!["rop/plan/".into()],
                    ..v()
                },
                "--block \"rop/plan/\": not among what --send sends",
            ),
            (
                Args {
                    link_timeout_s: 0.0,
                    ..v()
                },
                "--link-timeout-s 0",
            ),
            (
                Args {
                    slot: Some(6),
                    ..args(&["rop/vehicle/"], &["rop/gcs/commands"])
                },
                "takes nothing from another host",
            ),
            (
                Args {
                    slot: Some(64),
                    ..v()
                },
                "lockstep slots are 0..64",
            ),
            (
                args(&["rop/health/link"], &[]),
                "the link status is each bridge's own",
            ),
            (
                Args {
                    listen: vec!["serial//dev/ttyS0#baudrate=0".into()],
                    ..v()
                },
                "baud rate \"0\"",
            ),
            (
                Args {
                    host: "onboard1".into(),
                    listen: Vec::new(),
                    connect: vec!["serial//dev/ttyS0#baudrate=57600".into()],
                    ..v()
                },
                "the ground host connects and the aircraft listens",
            ),
            (
                Args {
                    listen: vec!["serial//dev/ttyS1#baudrate=57600".into()],
                    connect: vec!["serial//dev/ttyS0#baudrate=57600".into()],
                    ..v()
                },
                "connects or listens over serial, not both",
            ),
        ];
        for (a, want) in cases {
            let got = refused(&a);
            assert!(got.contains(want), "{want}: {got:?}");
        }
        for (rate, want) in [
            ("rop/vehicle/extman0", "not NAME=HZ"),
            ("=5", "an empty service name"),
            ("rop/gcs/commands=5", "not among what --send sends"),
            ("rop/vehicle/extman0=0", "is not a rate in Hz"),
            ("rop/vehicle/extman0=fast", "is not a rate in Hz"),
            ("rop/vehicle/extman0=inf", "is not a rate in Hz"),
        ] {
            let a = Args {
                rate: vec![rate.into()],
                ..v()
            };
            let got = refused(&a);
            assert!(got.contains(want), "--rate {rate}: {got:?}");
        }
        let ok = Args {
            rate: vec!["rop/vehicle/extman0=2.5".into(), "rop/vehicle/=50".into()],
            ..v()
        };
        assert_eq!(refused(&ok), "");
        assert_eq!(
            rates(&ok).ok(),
            Some(vec![
                ("rop/vehicle/extman0".into(), 400_000_000),
                ("rop/vehicle/".into(), 20_000_000)
            ])
        );
        assert_eq!(v().advertised(), "127.0.0.1:7447".parse().ok());
        let serial = Args {
            host: "onboard1".into(),
            listen: vec!["serial//dev/ttyS0#baudrate=57600".into()],
            ..v()
        };
        assert_eq!(refused(&serial), "");
        // A serial endpoint has no IP address to advertise.
        assert_eq!(serial.advertised(), None);
        let ground = Args {
            listen: Vec::new(),
            connect: vec!["serial//dev/ttyS0#baudrate=57600".into()],
            ..v()
        };
        assert_eq!(refused(&ground), "");
        let open = Args {
            host: "onboard1".into(),
            listen: Vec::new(),
            connect: vec!["serial//dev/ttyS0#baudrate=57600".into()],
            insecure: true,
            certs: None,
            ..v()
        };
        assert_eq!(refused(&open), "");
        assert!(blocks(&[], "rop/gcs/commands"));
        assert!(!blocks(&[], "rop/vehicle/extman0"));
        assert!(blocks(&["rop/plan/".into()], "rop/plan/segment"));
    }

    #[test]
    fn the_most_specific_rate_applies() {
        let rates = [
            ("rop/vehicle/".to_owned(), 20),
            ("rop/vehicle/extman0".to_owned(), 100),
            ("rop/".to_owned(), 1000),
        ];
        assert_eq!(rate_for(&rates, "rop/vehicle/extman0"), Some(100));
        assert_eq!(rate_for(&rates, "rop/vehicle/extman1"), Some(20));
        assert_eq!(rate_for(&rates, "rop/plan/segment"), Some(1000));
        assert_eq!(rate_for(&rates[..2], "rop/plan/segment"), None);
    }

    #[test]
    fn overlap_is_symmetric_and_exact() {
        assert!(overlap("rop/a/", "rop/a/b"));
        assert!(overlap("rop/a/b", "rop/a/"));
        assert!(overlap("rop/a/b", "rop/a/b"));
        assert!(!overlap("rop/a/b", "rop/a/c"));
        assert!(!overlap("rop/a/", "rop/b/"));
        assert!(!overlap("rop/a", "rop/a/b"));
    }
}
