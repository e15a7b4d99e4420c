//! Helpers of the datalink tests that send ground commands: the ground's numbered
//! commands, what the aircraft's bus carried, and waiting for the link's status.
#![allow(dead_code)]

use std::time::Duration;

use rop_bus::bus::{Publisher, Stamp, Subscriber};
use rop_bus::clock::Monotonic;
use rop_contracts::msg::{GcsCommand, GcsCommandKind, LinkStatus};

/// Probes carry ids from here: sent until one arrives, to know the way is open.
pub const PROBE: u64 = 1_000_000;

/// What the aircraft's bus carried: (sequence, command id), in arrival order.
pub struct Aboard {
    pub sub: Subscriber<GcsCommand>,
    pub got: Vec<(u64, u64)>,
}

impl Aboard {
    /// The commands the aircraft's `bus` carries, none read yet.
    pub fn on(bus: &rop_bus::bus::Bus) -> Self {
        Self {
            sub: bus
                .subscriber(&rop_contracts::names::GCS_COMMANDS)
                .expect("subscriber"),
            got: Vec::new(),
        }
    }

    pub fn take(&mut self) {
        while let Some(r) = self.sub.receive().expect("receive") {
            self.got.push((r.header().seq, r.payload().id));
        }
    }

    pub fn has(&mut self, id: u64) -> bool {
        self.take();
        self.got.iter().any(|(_, i)| *i == id)
    }

    /// Waits (at most 60 s) until command `id` is aboard.
    pub fn wait_for(&mut self, id: u64) {
        let clock = Monotonic::start();
        while !self.has(id) {
            assert!(
                clock.elapsed() < Duration::from_secs(60),
                "command {id} never arrived aboard; got {:?}",
                self.got
            );
            rop_bus::clock::sleep(Duration::from_millis(10));
        }
    }
}

/// The ground station's side: its commands, numbered.
pub struct Ground {
    pub publisher: Publisher<GcsCommand>,
    pub probes: u64,
}

impl Ground {
    /// The ground's commands, published on its `bus`.
    pub fn on(bus: &rop_bus::bus::Bus) -> Self {
        Self {
            publisher: bus
                .publisher(&rop_contracts::names::GCS_COMMANDS)
                .expect("publisher"),
            probes: 0,
        }
    }

    pub fn send(&mut self, id: u64) {
        let c = GcsCommand {
            id,
            kind: GcsCommandKind::TrajUpload as u32,
            arg: 0,
        };
        self.publisher
            .send(Stamp::default(), &c)
            .expect("send a command");
    }

    /// Sends probes until one arrives aboard: the link and both bridges' ways are open.
    pub fn open(&mut self, aboard: &mut Aboard) {
        let clock = Monotonic::start();
        loop {
            self.probes += 1;
            let id = PROBE + self.probes;
            self.send(id);
            let sent = Monotonic::start();
            while sent.elapsed() < Duration::from_millis(200) {
                if aboard.has(id) {
                    return;
                }
                rop_bus::clock::sleep(Duration::from_millis(10));
            }
            assert!(
                clock.elapsed() < Duration::from_secs(60),
                "no probe arrived within 60 s"
            );
        }
    }
}

/// Waits (at most 60 s) for a link status `want` describes.
pub fn wait_link(sub: &mut Subscriber<LinkStatus>, what: &str, want: impl Fn(&LinkStatus) -> bool) {
    let clock = Monotonic::start();
    loop {
        while let Some(r) = sub.receive().expect("receive") {
            if want(r.payload()) {
                return;
            }
        }
        assert!(
            clock.elapsed() < Duration::from_secs(60),
            "no link status {what} within 60 s"
        );
        rop_bus::clock::sleep(Duration::from_millis(10));
    }
}
