//! Every service of rop in one place: its name, its message type and its quality of service.
//!
//! All processes open services through these constants, so the creator's and the openers'
//! settings always agree (iceoryx2 refuses an `open` that asks for more than was created).
//! Each pub-sub service has a companion event service of the same name that publishers
//! notify after `send()`, so subscribers can sleep in a `WaitSet` or on the `Listener`.

use std::marker::PhantomData;

use crate::msg::{
    ActuatorCmd, AltitudeMap, AltitudeMapRequest, ClockAck, ClockTick, ExtMan0, ExtMan1,
    GcsCommand, Heartbeat, LinkStatus, Message, Mission, PlannedSegment, ReplanRequest,
    SensorState, WorldEvent,
};

/// Quality of service of one publish-subscribe service.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late subscriber gets on connect (0: none).
    pub history: usize,
    /// Per-subscriber queue length; with safe overflow the oldest sample is overwritten
    /// (and the subscriber counts the sequence gap as lost).
    pub buffer: usize,
    /// Most publishers.
    pub publishers: usize,
    /// Most subscribers.
    pub subscribers: usize,
    /// Most nodes that may open the service.
    pub nodes: usize,
}

impl Qos {
    /// A state stream: one writer, many readers, the newest sample is what matters.
    pub const fn stream(buffer: usize) -> Self {
        Self {
            history: 1,
            buffer,
            publishers: 2,
            subscribers: 16,
            nodes: 24,
        }
    }
    /// Many writers, one reader (the clock master's acknowledgements).
    pub const fn fan_in(writers: usize, buffer: usize) -> Self {
        Self {
            history: 0,
            buffer,
            publishers: writers,
            subscribers: 4,
            nodes: 80,
        }
    }
}

impl Qos {
    /// Most samples of history a service may keep.
    pub const MAX_HISTORY: usize = 1024;
    /// Longest subscriber queue.
    pub const MAX_BUFFER: usize = 4096;
    /// Most publishers, or subscribers, of one service.
    pub const MAX_PORTS: usize = 256;
    /// Most nodes that may open one service.
    pub const MAX_NODES: usize = 1024;

    /// Whether every setting is in rop's range: QoS read from a file (a recording's
    /// channel metadata) is checked before a service is made with it, since iceoryx2
    /// sizes its shared memory by these numbers. The error names the setting.
    pub fn check(&self) -> Result<(), String> {
        let within = |what: &str, v: usize, lo: usize, hi: usize| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{what} = {v} is outside {lo}..={hi}"))
            }
        };
        within("history", self.history, 0, Self::MAX_HISTORY)?;
        within("buffer", self.buffer, 1, Self::MAX_BUFFER)?;
        within("publishers", self.publishers, 1, Self::MAX_PORTS)?;
        within("subscribers", self.subscribers, 1, Self::MAX_PORTS)?;
        within("nodes", self.nodes, 1, Self::MAX_NODES)
    }
}

/// A typed service: name plus message type plus QoS.
#[derive(Debug)]
pub struct Topic<T: Message> {
    /// Service name inside the run's namespace.
    pub name: &'static str,
    /// Settings every process uses for it.
    pub qos: Qos,
    _t: PhantomData<fn() -> T>,
}

impl<T: Message> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T: Message> Copy for Topic<T> {}

impl<T: Message> Topic<T> {
    /// Declares a topic.
    pub const fn new(name: &'static str, qos: Qos) -> Self {
        Self {
            name,
            qos,
            _t: PhantomData,
        }
    }
}

/// Most lockstep participants (slots in [`crate::msg::ClockTick::live_mask`]).
pub const MAX_PARTICIPANTS: usize = 64;

/// `extman0`: vehicle state as flown (autopilot → interp, planner, gcs, record).
pub const EXTMAN0: Topic<ExtMan0> = Topic::new("rop/vehicle/extman0", Qos::stream(64));
/// `extman1`: trajectory command (interp → autopilot).
pub const EXTMAN1: Topic<ExtMan1> = Topic::new("rop/vehicle/extman1", Qos::stream(64));
/// Plant sensor outputs (sitl → autopilot).
pub const SENSORS: Topic<SensorState> = Topic::new("rop/vehicle/sensors", Qos::stream(64));
/// Surface and throttle commands (autopilot → sitl).
pub const ACTUATORS: Topic<ActuatorCmd> = Topic::new("rop/vehicle/actuators", Qos::stream(64));
/// Planned segments (planner → interp, gcs).
pub const PLANNED_SEGMENT: Topic<PlannedSegment> = Topic::new("rop/plan/segment", Qos::stream(8));
/// Replan requests (gcs, wdb-watchers → planner).
pub const REPLAN: Topic<ReplanRequest> = Topic::new(
    "rop/plan/replan",
    Qos {
        history: 0,
        buffer: 16,
        publishers: 4,
        subscribers: 8,
        nodes: 24,
    },
);
/// The mission (gcs → planner, interp).
pub const MISSION: Topic<Mission> = Topic::new("rop/plan/mission", Qos::stream(4));
/// World database changes (wdb → planner, interp, record).
pub const WORLD_EVENTS: Topic<WorldEvent> = Topic::new(
    "rop/world/events",
    Qos {
        history: 16,
        buffer: 64,
        publishers: 2,
        subscribers: 16,
        nodes: 24,
    },
);
/// World edit requests (gcs → wdb): add, remove, pop up, move an obstacle.
pub const WORLD_EDITS: Topic<WorldEvent> = Topic::new(
    "rop/world/edits",
    Qos {
        history: 0,
        buffer: 32,
        publishers: 4,
        subscribers: 4,
        nodes: 24,
    },
);
/// Altitude map requests (planner → wdb).
pub const MAP_REQUESTS: Topic<AltitudeMapRequest> = Topic::new(
    "rop/world/map_request",
    Qos {
        history: 0,
        buffer: 8,
        publishers: 4,
        subscribers: 4,
        nodes: 24,
    },
);
/// Altitude maps (wdb → planner).
pub const MAP: Topic<AltitudeMap> = Topic::new(
    "rop/world/map",
    Qos {
        history: 0,
        buffer: 2,
        publishers: 2,
        subscribers: 4,
        nodes: 24,
    },
);
/// Operator commands (gcs → planner, interp).
pub const GCS_COMMANDS: Topic<GcsCommand> = Topic::new(
    "rop/gcs/commands",
    Qos {
        history: 0,
        buffer: 32,
        publishers: 2,
        subscribers: 16,
        nodes: 24,
    },
);
/// Lockstep ticks (clock master → every participant). The buffer holds the ticks a lagging
/// participant (the recorder) may fall behind: [`MAX_LAG_TICKS`] and a margin.
pub const CLOCK_TICK: Topic<ClockTick> = Topic::new(
    "rop/clock/tick",
    Qos {
        history: 0,
        buffer: 64,
        publishers: 1,
        subscribers: MAX_PARTICIPANTS,
        nodes: 80,
    },
);
/// Most ticks a lagging lockstep participant may fall behind (`rop record --lag-ticks`):
/// within every service's buffer for one sample per tick and publisher ([`Qos::stream`]
/// services hold 64), with a margin.
pub const MAX_LAG_TICKS: u64 = 32;
/// Event-only service: the clock master wakes lagging participants (the recorder) on it
/// every few ticks, so they neither listen to every tick nor hold the master up.
pub const CLOCK_WAKE: &str = "rop/clock/wake";
/// Settings of [`CLOCK_WAKE`] (`publishers` = notifiers, `subscribers` = listeners).
pub const CLOCK_WAKE_QOS: Qos = Qos {
    history: 0,
    buffer: 1,
    publishers: 2,
    subscribers: MAX_PARTICIPANTS,
    nodes: 80,
};
/// Lockstep acknowledgements (every participant → clock master).
pub const CLOCK_ACK: Topic<ClockAck> =
    Topic::new("rop/clock/ack", Qos::fan_in(MAX_PARTICIPANTS, 256));
/// Heartbeats (every process → supervisors).
pub const HEARTBEAT: Topic<Heartbeat> = Topic::new("rop/health/heartbeat", Qos::fan_in(32, 64));
/// The datalink's state (`rop bridge` → ground station, tools): at the keepalive period and
/// at every change; a late subscriber gets the last one. Never sent to the peer as data: the
/// bridge's keepalive carries it.
pub const LINK_STATUS: Topic<LinkStatus> = Topic::new(
    "rop/health/link",
    Qos {
        history: 1,
        buffer: 16,
        publishers: 4,
        subscribers: 8,
        nodes: 24,
    },
);

/// A service of rop's own, as [`known`] describes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Known {
    /// Service name.
    pub name: &'static str,
    /// Its message type name ([`Message::TYPE_NAME`]).
    pub type_name: &'static str,
    /// Its settings.
    pub qos: Qos,
}

const fn known_of<T: Message>(t: Topic<T>) -> Known {
    Known {
        name: t.name,
        type_name: T::TYPE_NAME,
        qos: t.qos,
    }
}

/// Every publish-subscribe service rop's processes open, with its type and settings: what
/// a process that opens one by name from outside (the bridge) needs to create it exactly as
/// rop's own processes would.
pub const KNOWN: [Known; 16] = [
    known_of(EXTMAN0),
    known_of(EXTMAN1),
    known_of(SENSORS),
    known_of(ACTUATORS),
    known_of(PLANNED_SEGMENT),
    known_of(REPLAN),
    known_of(MISSION),
    known_of(WORLD_EVENTS),
    known_of(WORLD_EDITS),
    known_of(MAP_REQUESTS),
    known_of(MAP),
    known_of(GCS_COMMANDS),
    known_of(CLOCK_TICK),
    known_of(CLOCK_ACK),
    known_of(HEARTBEAT),
    known_of(LINK_STATUS),
];

/// The rop service called `name`, if it is one of [`KNOWN`].
pub fn known(name: &str) -> Option<Known> {
    KNOWN.iter().copied().find(|k| k.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_of_rop_is_within_the_qos_limits_and_the_limits_bite() {
        for k in KNOWN {
            k.qos.check().unwrap_or_else(|e| panic!("{}: {e}", k.name));
        }
        let ok = Qos::stream(8);
        let e = Qos { nodes: 0, ..ok }
            .check()
            .expect_err("no node may open it");
        assert_eq!(e, "nodes = 0 is outside 1..=1024");
        let e = Qos {
            history: Qos::MAX_HISTORY + 1,
            ..ok
        }
        .check()
        .expect_err("too much history");
        assert_eq!(e, "history = 1025 is outside 0..=1024");
    }

    #[test]
    fn known_services_are_unique_and_found_by_name() {
        let mut names: Vec<&str> = KNOWN.iter().map(|k| k.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), KNOWN.len(), "a service listed twice");
        let k = known(EXTMAN0.name).expect("extman0 is known");
        assert_eq!((k.type_name, k.qos), (ExtMan0::TYPE_NAME, EXTMAN0.qos));
        assert_eq!(
            known(PLANNED_SEGMENT.name).map(|k| k.type_name),
            Some(PlannedSegment::TYPE_NAME)
        );
        assert_eq!(known("rop/vehicle/nothing"), None);
    }
}
