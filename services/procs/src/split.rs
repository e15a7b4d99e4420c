//! A scenario split across hosts (`rop run --only` / `--without`): which of its processes
//! this host starts, waiting for the link to the other hosts before they start, and when a
//! host without the plant ends its share of the run.

use std::time::Duration;

use anyhow::bail;

use rop_bus::bus::{Bus, Subscriber};
use rop_bus::clock::Monotonic;
use rop_bus::runtime::Shutdown;
use rop_contracts::msg::{GcsCommand, GcsCommandKind, LinkStatus};
use rop_contracts::names::{GCS_COMMANDS, LINK_STATUS};

/// Every process of a scenario, by the name `--only` and `--without` take.
pub const PROCESSES: [&str; 6] = ["sitl", "autopilot", "interp", "planner", "wdb", "gcs"];

/// The processes this host starts: all of them without `--only` or `--without` (`None`),
/// else those named (`--only`) or the others (`--without`). A split run is real time only.
pub fn chosen(
    only: &[String],
    without: &[String],
    realtime: bool,
) -> anyhow::Result<Option<Vec<&'static str>>> {
    let (flag, names) = match (only.is_empty(), without.is_empty()) {
        (true, true) => return Ok(None),
        (false, true) => ("--only", only),
        (true, false) => ("--without", without),
        (false, false) => bail!("--only and --without: give one of them"),
    };
    if !realtime {
        bail!(
            "{flag}: a lockstep run stays on one host (its processes step by one clock); a \
             scenario split across hosts runs in real time: add --realtime"
        );
    }
    for n in names {
        if !PROCESSES.contains(&n.as_str()) {
            bail!(
                "{flag}: no process {n:?} (the processes are {})",
                PROCESSES.join(", ")
            );
        }
    }
    let named = |p: &&str| names.iter().any(|n| n == p);
    let list: Vec<&'static str> = if flag == "--only" {
        PROCESSES.iter().copied().filter(named).collect()
    } else {
        PROCESSES.iter().copied().filter(|p| !named(p)).collect()
    };
    if list.is_empty() {
        bail!("{flag}: that leaves no process to start on this host");
    }
    Ok(Some(list))
}

/// Waits until the bridge's link is up to `peers` other hosts (by their `rop/health/link`
/// statuses, one per peer), at most `limit`; an error names how many it had.
pub fn await_peers(
    bus: &Bus,
    peers: usize,
    limit: Duration,
    shutdown: &Shutdown,
    bridge_alive: &mut dyn FnMut() -> bool,
) -> anyhow::Result<()> {
    let mut statuses: Subscriber<LinkStatus> = bus.subscriber(&LINK_STATUS)?;
    let mut up: std::collections::BTreeMap<([u8; 16], u16), bool> = Default::default();
    let clock = Monotonic::start();
    loop {
        while let Some(s) = statuses.receive()? {
            let v = s.payload();
            up.insert((v.peer_ip, v.peer_port), v.up == 1);
        }
        let n = up.values().filter(|u| **u).count();
        if n >= peers {
            return Ok(());
        }
        if shutdown.requested() {
            bail!("interrupted while waiting for the link");
        }
        if !bridge_alive() {
            bail!("the bridge ended while rop run waited for its link (see its log)");
        }
        if clock.elapsed() > limit {
            bail!(
                "--await-peers {peers}: the bridge's link was up to {n} hosts after {:.0} s",
                limit.as_secs_f64()
            );
        }
        statuses.wait(Duration::from_millis(50))?;
    }
}

/// The end of a host's share of a run without the plant: the ground station's "mission
/// complete" or "shutdown" on this host's bus (its own, or carried by the bridge), or the
/// scenario's duration by the wall clock.
pub struct EndWatch {
    commands: Subscriber<GcsCommand>,
    clock: Monotonic,
    duration: Duration,
}

impl EndWatch {
    /// Watches from now; `duration_s` is the scenario's.
    pub fn new(bus: &Bus, duration_s: f64) -> anyhow::Result<Self> {
        Ok(Self {
            commands: bus.subscriber(&GCS_COMMANDS)?,
            clock: Monotonic::start(),
            duration: Duration::from_secs_f64(duration_s.max(0.0)),
        })
    }

    /// Why the run ends now, if it does.
    pub fn ended(&mut self) -> anyhow::Result<Option<&'static str>> {
        while let Some(c) = self.commands.receive()? {
            match GcsCommandKind::from_u32(c.payload().kind) {
                Some(GcsCommandKind::MissionComplete) => return Ok(Some("mission complete")),
                Some(GcsCommandKind::Shutdown) => return Ok(Some("shutdown")),
                _ => {}
            }
        }
        if self.clock.elapsed() >= self.duration {
            return Ok(Some("duration"));
        }
        Ok(None)
    }
}
