//! rop-procs: the processes of a closed-loop run, the launcher and its reports.
//!
//! The processes: `sitl` (plant, lockstep clock master), `autopilot`,
//! `interp`, `planner`, `wdb` and `gcs`. Each wraps a pure library in the same loop:
//! wait for a tick, take the inputs published before it, compute, publish stamped with the
//! tick, acknowledge. [`Ctx`] holds what every one of them needs.

#![forbid(unsafe_code)]

pub mod autopilot;
pub mod gcs;
pub mod interp;
pub mod launch;
pub mod planner;
pub mod report;
pub mod sitl;
pub mod split;
pub mod wdb;

use std::path::PathBuf;

use anyhow::Context;

use rop_bus::bus::{Bus, BusError, InputStats, Publisher, RunId, Subscriber};
use rop_bus::clock::Monotonic;
use rop_bus::lockstep::WaitMode;
use rop_bus::runtime::{Jitter, Shutdown, Tick, Ticker};
use rop_contracts::msg::{Header, Heartbeat, Message, name32};
use rop_contracts::names::HEARTBEAT;
use rop_mission::Scenario;

/// Command-line arguments shared by every process of a run.
#[derive(Clone, Debug, clap::Args)]
pub struct ProcArgs {
    /// Run id (the namespace on the bus).
    #[arg(long)]
    pub run: String,
    /// Scenario file; the built-in flight demonstration when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Directory for this process's report (`NAME.json`) and outputs.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Pace at wall-clock time instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Inject random delays of up to this many µs into each tick (determinism checks).
    #[arg(long, default_value_t = 0)]
    pub jitter_us: u64,
    /// Lockstep slot of this process.
    #[arg(long, default_value_t = 0)]
    pub slot: u32,
    /// Lockstep participants the clock master waits for (sitl only).
    #[arg(long, default_value_t = 0)]
    pub participants: u32,
    /// How lockstep processes wait for each other.
    #[arg(long, value_enum, default_value_t = WaitMode::Hybrid)]
    pub wait: WaitMode,
}

/// What a running process has: its bus, scenario, tick source and shutdown flag.
pub struct Ctx {
    /// This process's bus attachment.
    pub bus: Bus,
    /// The scenario.
    pub scenario: Scenario,
    /// The arguments.
    pub args: ProcArgs,
    /// Set on SIGINT/SIGTERM.
    pub shutdown: Shutdown,
    /// Injected delays.
    pub jitter: Jitter,
    /// Wall clock for reports.
    pub wall: Monotonic,
    /// Heartbeats.
    pub beat: Beat,
}

/// Publishes this process's heartbeat every [`HEARTBEAT_TICKS`] ticks.
pub struct Beat {
    publisher: Publisher<Heartbeat>,
    name: rop_contracts::msg::Name32,
    count: u64,
}

impl Beat {
    /// Called at the end of every tick.
    pub fn tick(&mut self, tick: &Tick, deadline_misses: u64) -> Result<(), BusError> {
        if tick.k.is_multiple_of(HEARTBEAT_TICKS) {
            self.count += 1;
            let hb = Heartbeat {
                name: self.name,
                counter: self.count,
                ticks: tick.k,
                deadline_misses,
                pid: std::process::id(),
                state: 1,
            };
            self.publisher.send(tick.stamp(), &hb)?;
        }
        Ok(())
    }
}

/// A heartbeat goes out every this many ticks (1 s of simulated or wall time at 100 Hz).
pub const HEARTBEAT_TICKS: u64 = 100;

impl Ctx {
    /// Loads the scenario and joins the bus as `name`.
    pub fn new(name: &str, args: ProcArgs) -> anyhow::Result<Self> {
        let shutdown = Shutdown::install().context("installing signal handlers")?;
        let scenario = match &args.scenario {
            Some(p) => Scenario::load(p)?,
            None => Scenario::builtin()?,
        };
        let run = RunId::new(&args.run)?;
        let bus = Bus::new(&run, name)?;
        let jitter = Jitter::new(args.jitter_us, rop_contracts::msg::source_id(name));
        let beat = Beat {
            publisher: bus.publisher(&HEARTBEAT)?,
            name: name32(name),
            count: 0,
        };
        Ok(Self {
            bus,
            scenario,
            args,
            shutdown,
            jitter,
            wall: Monotonic::start(),
            beat,
        })
    }

    /// The tick source of a participant (lockstep slot or real-time pacing).
    pub fn ticker(&self) -> anyhow::Result<Ticker> {
        if self.args.realtime {
            let period = std::time::Duration::from_nanos(self.scenario.tick_ns());
            Ok(Ticker::realtime(self.wall, period))
        } else {
            Ok(Ticker::Lockstep(Box::new(
                rop_bus::lockstep::Participant::join_with(
                    &self.bus,
                    self.args.slot,
                    self.args.wait,
                )?,
            )))
        }
    }

    /// Writes this process's report as `OUT/NAME.json` (nothing without `--out`), with
    /// what its `inputs` lost and refused ([`input_report`]).
    pub fn report(
        &self,
        value: &serde_json::Value,
        inputs: &[&dyn InputStats],
    ) -> anyhow::Result<()> {
        if let Some(dir) = &self.args.out {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let path = dir.join(format!("{}.json", self.bus.name()));
            let mut value = value.clone();
            if let Some(o) = value.as_object_mut() {
                if let serde_json::Value::Object(r) = input_report(inputs) {
                    o.extend(r);
                }
                o.insert(
                    "cpu".into(),
                    serde_json::to_value(rop_bus::cpu::this_process())?,
                );
            }
            std::fs::write(&path, serde_json::to_vec_pretty(&value)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }
}

/// The inputs of tick `tick`: in lockstep everything published before it (canonical
/// order), in real time everything received so far; without the samples that fail their
/// type's check ([`Subscriber::take_before`]).
pub fn inputs<T: Message>(
    sub: &mut Subscriber<T>,
    tick: &Tick,
    realtime: bool,
    out: &mut Vec<(Header, T)>,
) -> Result<(), BusError> {
    out.clear();
    sub.take_before(if realtime { u64::MAX } else { tick.k }, out)
}

/// A report's account of a process's inputs: `messages_lost` (sequence gaps),
/// `messages_refused` (samples that failed their type's check) and `refused`, per service
/// that refused any, its count and the first refused sample with its defect.
pub fn input_report(inputs: &[&dyn InputStats]) -> serde_json::Value {
    let refused: serde_json::Map<String, serde_json::Value> = inputs
        .iter()
        .filter(|i| i.refused() > 0)
        .map(|i| {
            (
                i.topic().to_owned(),
                serde_json::json!({"count": i.refused(), "first": i.first_refusal()}),
            )
        })
        .collect();
    serde_json::json!({
        "messages_lost": inputs.iter().map(|i| i.lost()).sum::<u64>(),
        "messages_refused": inputs.iter().map(|i| i.refused()).sum::<u64>(),
        "refused": refused,
    })
}
