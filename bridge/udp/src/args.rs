//! The command line of `rop bridge`, checked whole before anything starts.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, bail};
use rop_bridge::Encoder;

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
    /// Local UDP address (`IP:PORT`): datagrams from the peer arrive here and go out from
    /// here.
    #[arg(long)]
    pub bind: SocketAddr,
    /// The peer bridge's `--bind` address (`IP:PORT` or `HOST:PORT`, resolved once at
    /// start); datagrams from any other address are refused.
    #[arg(long)]
    pub peer: String,
    /// Services sent to the peer (comma separated; a name ending in `/` is a prefix).
    #[arg(long, value_delimiter = ',')]
    pub send: Vec<String>,
    /// Services accepted from the peer and published here (same form). Nothing else is.
    #[arg(long, value_delimiter = ',')]
    pub receive: Vec<String>,
    /// Send at most this many samples a second of a service (`NAME=HZ`, comma separated or
    /// repeated; a name ending in `/` is a prefix of `--send`'s services; where several
    /// match, the exact name, else the longest prefix), counted in the samples' own time
    /// (`time_ns`: simulated time from a lockstep run; samples whose time does not advance
    /// are thinned to the first), per source. The samples kept are numbered anew (1, 2, 3,
    /// ...), so the far side's sequence gaps are the link's losses alone; their tick and
    /// time stay as published.
    #[arg(long, value_delimiter = ',')]
    pub rate: Vec<String>,
    /// Largest datagram, bytes (256 to 65507; 1200 fits a 1500-byte link MTU).
    #[arg(long, default_value_t = rop_bridge::DEFAULT_MTU)]
    pub mtu: usize,
    /// Look for new services to send this often, s (only when the run's service files
    /// changed).
    #[arg(long, default_value_t = 0.2)]
    pub discover_every_s: f64,
    /// A sample whose fragments have not all arrived this long after the first is dropped
    /// (counted as incomplete), s.
    #[arg(long, default_value_t = 1.0)]
    pub fragment_timeout_s: f64,
    /// Receive buffer of the socket, bytes (a burst of whole segments arrives at once;
    /// the kernel caps it at `net.core.rmem_max`, and the report says what it granted).
    #[arg(long, default_value_t = 4 << 20)]
    pub recv_buffer_bytes: usize,
    /// Send the peer a keepalive (this side's link status) this often, s, so each side
    /// knows whether the link is up even when no data flows.
    #[arg(long, default_value_t = 0.25)]
    pub keepalive_s: f64,
    /// Call the link lost when nothing valid came from the peer for this long, s (at least
    /// twice `--keepalive-s`).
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

/// Checks one `--send` / `--receive` list.
pub(crate) fn check_patterns(flag: &str, patterns: &[String]) -> anyhow::Result<()> {
    for p in patterns {
        if p.is_empty() {
            bail!("{flag}: an empty service name");
        }
        if p == LINK_STATUS.name {
            bail!(
                "{flag} {p:?}: the link status is each bridge's own; its keepalive carries it \
                 to the peer, which reports it (`link` in its report)"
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

/// Checks the arguments before anything is opened; returns the peer's address.
pub(crate) fn check_args(args: &Args) -> anyhow::Result<SocketAddr> {
    if args.send.is_empty() && args.receive.is_empty() {
        bail!("nothing to bridge: give --send and/or --receive (service names or prefixes)");
    }
    check_patterns("--send", &args.send)?;
    check_patterns("--receive", &args.receive)?;
    for s in &args.send {
        if let Some(r) = args.receive.iter().find(|r| overlap(s, r)) {
            bail!(
                "--send {s:?} and --receive {r:?} overlap: a service both sent and received \
                 would loop between the hosts"
            );
        }
    }
    let peer = resolve(&args.peer, args.bind)?;
    if args.bind == peer {
        bail!("--bind and --peer are the same address ({})", args.bind);
    }
    if !(args.discover_every_s.is_finite() && args.discover_every_s > 0.0) {
        bail!(
            "--discover-every-s {}: must be a positive number of seconds",
            args.discover_every_s
        );
    }
    if !(args.fragment_timeout_s.is_finite() && args.fragment_timeout_s > 0.0) {
        bail!(
            "--fragment-timeout-s {}: must be a positive number of seconds",
            args.fragment_timeout_s
        );
    }
    if !(args.keepalive_s.is_finite() && (0.001..=3600.0).contains(&args.keepalive_s)) {
        bail!(
            "--keepalive-s {}: must be a number of seconds from 0.001 to 3600",
            args.keepalive_s
        );
    }
    if !(args.link_timeout_s.is_finite() && args.link_timeout_s >= 2.0 * args.keepalive_s) {
        bail!(
            "--link-timeout-s {}: must be at least twice --keepalive-s ({} s), or one late \
             keepalive would count as an outage",
            args.link_timeout_s,
            args.keepalive_s
        );
    }
    if args.link_timeout_s > 86_400.0 {
        bail!(
            "--link-timeout-s {}: at most 86400 s (a day)",
            args.link_timeout_s
        );
    }
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d >= 0.0)
    {
        bail!("--duration-s {d}: must be a number of seconds, 0 or more");
    }
    Encoder::new(args.mtu).with_context(|| format!("--mtu {}", args.mtu))?;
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
    Ok(peer)
}

/// The address of `peer` (`IP:PORT` or `HOST:PORT`) in the family of `bind`.
pub(crate) fn resolve(peer: &str, bind: SocketAddr) -> anyhow::Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    let all: Vec<SocketAddr> = peer
        .to_socket_addrs()
        .with_context(|| format!("--peer {peer:?}: not an address (IP:PORT or HOST:PORT)"))?
        .collect();
    all.iter()
        .copied()
        .find(|a| a.is_ipv4() == bind.is_ipv4())
        .with_context(|| {
            format!(
                "--peer {peer:?}: no {} address (found {all:?}) to reach from --bind {bind}",
                if bind.is_ipv4() { "IPv4" } else { "IPv6" }
            )
        })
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
            bind: "127.0.0.1:7000".parse().unwrap_or_else(|_| unreachable!()),
            peer: "127.0.0.1:7001".into(),
            send: send.iter().map(|s| s.to_string()).collect(),
            receive: receive.iter().map(|s| s.to_string()).collect(),
            mtu: rop_bridge::DEFAULT_MTU,
            discover_every_s: 0.2,
            fragment_timeout_s: 1.0,
            recv_buffer_bytes: 1 << 20,
            rate: Vec::new(),
            slot: None,
            await_slots: 0,
            lag_ticks: rop_contracts::names::MAX_LAG_TICKS,
            keepalive_s: 0.25,
            link_timeout_s: 1.0,
            no_status: false,
            duration_s: None,
            report: None,
        }
    }

    fn refused(a: &Args) -> String {
        match check_args(a) {
            Ok(_) => String::new(),
            Err(e) => format!("{e:#}"),
        }
    }

    #[test]
    fn bad_arguments_are_refused_with_the_reason() {
        assert_eq!(refused(&args(&["rop/vehicle/"], &["rop/gcs/commands"])), "");
        let cases: [(Args, &str); 7] = [
            (args(&[], &[]), "nothing to bridge"),
            (args(&["rop/vehicle/"], &["rop/vehicle/extman1"]), "overlap"),
            (args(&["rop/"], &["rop/gcs/"]), "overlap"),
            (args(&["rop/clock/tick"], &[]), "lockstep protocol"),
            (args(&[], &["rop/clock/"]), "lockstep protocol"),
            (args(&[""], &[]), "empty service name"),
            (
                Args {
                    mtu: 10,
                    ..args(&["rop/vehicle/"], &[])
                },
                "--mtu 10",
            ),
        ];
        for (a, want) in cases {
            let got = refused(&a);
            assert!(got.contains(want), "{:?}/{:?}: {got:?}", a.send, a.receive);
        }
        let same = Args {
            peer: "127.0.0.1:7000".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert!(refused(&same).contains("same address"));
        let v = || args(&["rop/vehicle/"], &[]);
        let more: [(Args, &str); 9] = [
            (
                Args {
                    fragment_timeout_s: f64::NAN,
                    ..v()
                },
                "--fragment-timeout-s",
            ),
            (
                Args {
                    link_timeout_s: 0.4,
                    ..v()
                },
                "at least twice --keepalive-s",
            ),
            (
                Args {
                    keepalive_s: 0.0,
                    ..v()
                },
                "--keepalive-s 0",
            ),
            (
                Args {
                    keepalive_s: 1e20,
                    link_timeout_s: 1e21,
                    ..v()
                },
                "from 0.001 to 3600",
            ),
            (
                Args {
                    link_timeout_s: 1e6,
                    ..v()
                },
                "at most 86400 s",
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
                args(&[], &["rop/health/link"]),
                "the link status is each bridge's own",
            ),
        ];
        for (a, want) in more {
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
                ..args(&["rop/vehicle/"], &[])
            };
            let got = refused(&a);
            assert!(got.contains(want), "--rate {rate}: {got:?}");
        }
        let ok = Args {
            rate: vec!["rop/vehicle/extman0=2.5".into(), "rop/vehicle/=50".into()],
            ..args(&["rop/vehicle/"], &[])
        };
        assert_eq!(refused(&ok), "");
        assert_eq!(
            rates(&ok).ok(),
            Some(vec![
                ("rop/vehicle/extman0".into(), 400_000_000),
                ("rop/vehicle/".into(), 20_000_000)
            ])
        );
        let not_an_address = Args {
            peer: "ground station".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert!(refused(&not_an_address).contains("not an address"));
        let other_family = Args {
            peer: "[::1]:7001".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert!(refused(&other_family).contains("no IPv4 address"));
        let by_name = Args {
            peer: "localhost:7001".into(),
            ..args(&["rop/vehicle/"], &[])
        };
        assert_eq!(
            check_args(&by_name).map_err(|e| e.to_string()).ok(),
            Some("127.0.0.1:7001".parse().unwrap_or_else(|_| unreachable!()))
        );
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
